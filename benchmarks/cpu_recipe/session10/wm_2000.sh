#!/usr/bin/env bash
# Session 10: the 62 % decoder's settings WITH the world model (10 future steps, its rollouts stored by
# slotwm-data imagine), same 2,000 noisy demos' tracking slots, 10k steps, streamed; then seen 0.05, 100 episodes.
set -euo pipefail
export OMP_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE HF_HUB_OFFLINE=1
[ -d outputs/tracking/data/imagined_2000 ] || .venv/bin/slotwm-data imagine \
  --world-model outputs/tracking/train/world_model/checkpoints/last/pretrained_model \
  --dataset-repo-id local/tracking_slots_2000 --dataset-root outputs/tracking/data/slots_2000 \
  --repo-id local/tracking_imagined_2000 --root outputs/tracking/data/imagined_2000
TRAIN=outputs/ad_variants/train/tracking_demos2000_iq_wm_10k
EVAL=outputs/ad_variants/eval/tracking_demos2000_iq_wm_10k/seen_0.05
echo "train start $(date -Is)"
if [ ! -f "$TRAIN/checkpoints/010000/pretrained_model/model.safetensors" ]; then
  if [ -d "$TRAIN/checkpoints/last" ]; then
    .venv/bin/lerobot-train --resume=true --config_path="$TRAIN/checkpoints/last/pretrained_model/train_config.json"
  else
    .venv/bin/lerobot-train --config_path=configs/cpu/action_decoder.json --output_dir=$TRAIN \
      --dataset.repo_id=local/tracking_imagined_2000 --dataset.root=outputs/tracking/data/imagined_2000 \
      --policy.init_from=outputs/tracking/train/world_model/checkpoints/last/pretrained_model \
      --policy.action_decoder.num_future=10 --policy.action_decoder.instruction_queries=2 \
      --policy.action_decoder.slot_identity=true --policy.optimizer_lr=5e-4 --steps=10000 --save_freq=1000 --log_freq=100
  fi
fi
echo "train end $(date -Is)"
if [ ! -f "$EVAL/eval_info.json" ]; then
  rm -rf "$EVAL"
  .venv/bin/lerobot-eval --policy.path="$TRAIN/checkpoints/last/pretrained_model" --env.type=language_table \
    --env.observation_height=64 --env.observation_width=64 --env.task=block2block --env.blocks=4 \
    --env.success_threshold=0.05 --env.episode_length=200 --seed=1000000 --eval.n_episodes=100 \
    --eval.batch_size=10 --eval.use_async_envs=false --output_dir="$EVAL"
fi
python3 -c "import json; d=json.load(open('$EVAL/eval_info.json'))['overall']; print('wm_10k', d['pc_success'], d['n_episodes'], d['eval_s'])"
