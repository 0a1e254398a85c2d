#!/bin/bash
# Session 35: the row without the world model (today's configs/cpu/ + num_future=0) on recipe32's slots, from session
# 32's residual world model: the 0-step peer of the future-step decoders in outputs/wm32/train.
set -e
R=/work/main/outputs/recipe32 O=/work/main/outputs/wm32 B=/tmp/ci9/.venv/bin
export HF_HUB_OFFLINE=1 MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=17179869184 OMP_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE
WM=$O/train/world_model_residual/checkpoints/last/pretrained_model
date
[ -d $O/train/no_world_model/checkpoints/010000/pretrained_model ] || time $B/lerobot-train \
  --config_path=/tmp/ci9/configs/cpu/action_decoder.json --output_dir=$O/train/no_world_model \
  --dataset.repo_id=local/reproduce_slots --dataset.root=$R/data/slots --log_freq=50 --save_freq=1000 \
  --policy.init_from=$WM --policy.action_decoder.num_future=0 --steps=10000
date
