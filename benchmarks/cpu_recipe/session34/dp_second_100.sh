#!/bin/bash
# Session 34: Diffusion Policy's (sessions 29-30, outputs/dp29) second 100 episodes of a column, seeds 1000100..1000199
# (lerobot-eval gives episode i of a run from --seed=S the seed S + i), so that with the first 100 (seeds
# 1000000..1000099) the cell has the 200 episodes of the other rows. The policy's sampling noise comes from the other
# --seed, so the 200 are not bit-identical to one run of 200. Args: name:task:blocks:threshold, as wm33_columns.sh.
set -e
O=/work/main/outputs/dp29 B=/tmp/ci1/.venv/bin
export HF_HUB_OFFLINE=1 MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=17179869184 OMP_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE
for spec in "$@"; do
  IFS=: read -r name task blocks threshold <<< "$spec"
  date
  [ -f $O/eval/diffusion_second_100/$name/eval_info.json ] || time $B/lerobot-eval \
    --policy.path=$O/train/diffusion/checkpoints/last/pretrained_model --env.type=language_table \
    --env.observation_height=64 --env.observation_width=64 --env.task=$task --env.blocks=$blocks \
    --env.success_threshold=$threshold --env.episode_length=200 --seed=1000100 --eval.n_episodes=100 \
    --eval.batch_size=10 --eval.use_async_envs=true --output_dir=$O/eval/diffusion_second_100/$name
done
date
