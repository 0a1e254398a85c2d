#!/bin/bash
# Session 37: the residual world model trained longer. Session 32's (outputs/wm32) had 800 steps, a quarter of an
# epoch of recipe32's slots, its loss still falling when the cosine schedule ended; is its rollout too weak to help
# the decoder? The same command (today's configs/cpu/world_model.json, residual) for STEPS steps, scored by
# slotwm-quality, its rollouts stored, then the 1-future-step decoder (today's configs/cpu/action_decoder.json: the
# instruction token, 10,000 steps, session 33's 66.0 % row) and lerobot-eval at seen 0.05 (session 33's wm33_columns.sh).
# Each stage is skipped when done; an interrupted world-model training resumes from its last checkpoint.
# Env: STEPS (default 3000), ROW (decoder folder, default future_1_instruction), NUM_FUTURE (default 1),
# VENV (a venv with lerobot; this checkout's code is put first on PYTHONPATH), R (the run whose data/slots and
# train/savi it reads, default outputs/recipe32; `make recipe RECIPE_OUT=...` makes the same slots).
set -e
REPO=$(cd "$(dirname "$0")/../../.." && pwd)
STEPS=${STEPS:-3000} ROW=${ROW:-future_1_instruction} NUM_FUTURE=${NUM_FUTURE:-1} VENV=${VENV:-/tmp/ci9/.venv}
R=${R:-$REPO/outputs/recipe32} O=$REPO/outputs/wm37_$STEPS B=$VENV/bin
export PYTHONPATH=$REPO HF_HUB_OFFLINE=1 MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=17179869184 OMP_NUM_THREADS=1 \
  OMP_WAIT_POLICY=PASSIVE
TRAIN=$O/train/world_model_residual
WM=$TRAIN/checkpoints/last/pretrained_model
date
if [ ! -d $TRAIN/checkpoints/$(printf %06d $STEPS)/pretrained_model ]; then
  if [ -f $WM/train_config.json ]; then
    time $B/lerobot-train --config_path=$WM/train_config.json --resume=true
  else
    rm -rf $TRAIN
    time $B/lerobot-train --config_path=$REPO/configs/cpu/world_model.json --output_dir=$TRAIN \
      --dataset.repo_id=local/reproduce_slots --dataset.root=$R/data/slots --save_freq=500 \
      --policy.init_from=$R/train/savi/checkpoints/last/pretrained_model --steps=$STEPS
  fi
fi
date
[ -d $O/quality/world_model_residual ] || time $B/slotwm-quality world-model --checkpoint=$WM \
  --out=$O/quality/world_model_residual --episodes=10 --device=cpu
date
[ -d $O/data/imagined ] || time $B/slotwm-data imagine --world-model=$WM \
  --dataset-repo-id=local/reproduce_slots --dataset-root=$R/data/slots --repo-id=local/wm37_imagined \
  --root=$O/data/imagined --resume
date
if [ ! -d $O/train/$ROW/checkpoints/010000/pretrained_model ]; then
  rm -rf $O/train/$ROW
  time $B/lerobot-train --config_path=$REPO/configs/cpu/action_decoder.json --output_dir=$O/train/$ROW \
    --dataset.repo_id=local/wm37_imagined --dataset.root=$O/data/imagined --policy.init_from=$WM \
    --policy.action_decoder.num_future=$NUM_FUTURE --steps=10000
fi
date
O=$O ROW=$ROW VENV=$VENV bash "$REPO/benchmarks/cpu_recipe/session33/wm33_columns.sh" seen_0.05:block2block:4:0.05
