#!/bin/bash
# Session 33: more columns of one decoder of wm33.sh, 200 episodes each (reproduce_table1.py's evaluation command).
# Env: ROW (default future_1_instruction), VENV (default /tmp/ci/.venv), O (default outputs/wm32), then the columns as arguments: name:task:blocks:threshold, e.g.
#   bash wm33_columns.sh t1_pole:block2pole:4:0.05 unseen_blocks:block2block:4-unseen:0.05
set -e
O=${O:-/work/main/outputs/wm32} B=${VENV:-/tmp/ci/.venv}/bin
export HF_HUB_OFFLINE=1 MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=17179869184 OMP_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE
ROW=${ROW:-future_1_instruction}
for spec in "$@"; do
  IFS=: read -r name task blocks threshold <<< "$spec"
  date
  [ -f $O/eval/$ROW/$name/eval_info.json ] || time $B/lerobot-eval \
    --policy.path=$O/train/$ROW/checkpoints/last/pretrained_model --env.type=language_table \
    --env.observation_height=64 --env.observation_width=64 --env.task=$task --env.blocks=$blocks \
    --env.success_threshold=$threshold --env.episode_length=200 --seed=1000000 --eval.n_episodes=${EPISODES:-200} \
    --eval.batch_size=10 --eval.use_async_envs=true --output_dir=$O/eval/$ROW/$name
done
date
