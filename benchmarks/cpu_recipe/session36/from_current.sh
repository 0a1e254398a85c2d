#!/bin/bash
# Session 36: decoders whose world-model rollout starts from the current slots alone
# (--policy.action_decoder.rollout_from_current=true), on session 32's residual world model and recipe32's slots:
# `slotwm-data imagine --from-current`, then session 33's decoder command (today's configs/cpu/action_decoder.json,
# the instruction token, 10,000 steps) and lerobot-eval at seen 0.05, 200 episodes from seed 1000000 (session 33's wm33_columns.sh).
# Env: ROW (folder name under outputs/wm32/{train,eval}), NUM_FUTURE, EPISODES (default 200), VENV (a venv with
# lerobot; this checkout's code is put first on PYTHONPATH).
set -e
REPO=$(cd "$(dirname "$0")/../../.." && pwd)
R=$REPO/outputs/recipe32 O=$REPO/outputs/wm32 B=${VENV:-/tmp/ci9/.venv}/bin
export PYTHONPATH=$REPO HF_HUB_OFFLINE=1 MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=17179869184 OMP_NUM_THREADS=1 \
  OMP_WAIT_POLICY=PASSIVE
WM=$O/train/world_model_residual/checkpoints/last/pretrained_model
ROW=${ROW:?set ROW} NUM_FUTURE=${NUM_FUTURE:?set NUM_FUTURE}
date
[ -d $O/data/imagined_from_current ] || time $B/slotwm-data imagine --world-model=$WM --dataset-repo-id=local/reproduce_slots --dataset-root=$R/data/slots \
  --repo-id=local/wm32_imagined_from_current --root=$O/data/imagined_from_current --from-current --resume
date
if [ ! -d $O/train/$ROW/checkpoints/010000/pretrained_model ]; then
  rm -rf $O/train/$ROW
  time $B/lerobot-train --config_path=$REPO/configs/cpu/action_decoder.json --output_dir=$O/train/$ROW \
    --dataset.repo_id=local/wm32_imagined_from_current --dataset.root=$O/data/imagined_from_current \
    --policy.init_from=$WM --policy.action_decoder.num_future=$NUM_FUTURE \
    --policy.action_decoder.rollout_from_current=true --steps=10000
fi
date
VENV=${VENV:-/tmp/ci9/.venv} bash "$(dirname "$0")/../session33/wm33_columns.sh" seen_0.05:block2block:4:0.05
