#!/usr/bin/env bash
# Session 10: the 62 % decoder (tracking slots of 2,000 noisy demos, no world model, instruction queries, 10k steps)
# on Table 1's other columns, 100 episodes each (seeds 1000000..), the env flags of reproduce_table1's COLUMNS.
set -euo pipefail
export OMP_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE HF_HUB_OFFLINE=1
P=outputs/ad_variants/train/tracking_demos2000_iq_nowm_10k/checkpoints/last/pretrained_model
E=outputs/ad_variants/eval/tracking_demos2000_iq_nowm_10k
declare -A FLAGS=(
  [unseen_blocks]="--env.task=block2block --env.blocks=4-unseen --env.success_threshold=0.05"
  [t1_pole]="--env.task=block2pole --env.blocks=4 --env.success_threshold=0.05"
  [t2_absolute]="--env.task=block2absolute --env.blocks=4 --env.success_threshold=0.05"
  [t3_block_relative]="--env.task=block2blockrelative --env.blocks=4 --env.success_threshold=0.05"
  [seen_0.1]="--env.task=block2block --env.blocks=4 --env.success_threshold=0.1"
  [seen_0.075]="--env.task=block2block --env.blocks=4 --env.success_threshold=0.075"
)
for column in unseen_blocks t1_pole t2_absolute t3_block_relative seen_0.1 seen_0.075; do
  [ -f "$E/$column/eval_info.json" ] && continue
  rm -rf "$E/$column"
  .venv/bin/lerobot-eval --policy.path=$P --env.type=language_table --env.observation_height=64 \
    --env.observation_width=64 ${FLAGS[$column]} --env.episode_length=200 --seed=1000000 --eval.n_episodes=100 \
    --eval.batch_size=10 --eval.use_async_envs=false --output_dir="$E/$column"
  python3 -c "import json; d=json.load(open('$E/$column/eval_info.json'))['overall']; print('$column', d['pc_success'], d['n_episodes'], d['eval_s'])"
done
