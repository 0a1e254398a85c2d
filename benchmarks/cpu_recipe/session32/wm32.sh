#!/bin/bash
# Session 32: the residual world model (--policy.world_model.residual=true) on recipe32's slots, beside its
# absolute one: the same command as reproduce_table1.py's world-model stage otherwise.
set -e
R=/work/main/outputs/recipe32 O=/work/main/outputs/wm32 B=/tmp/ci/.venv/bin
export HF_HUB_OFFLINE=1 MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=17179869184 OMP_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE
while [ ! -d $R/data/slots ]; do sleep 30; done
date
WM=$O/train/world_model_residual
if [ ! -d $WM/checkpoints/000800/pretrained_model ]; then
  time $B/lerobot-train --config_path=/tmp/ci/configs/cpu/world_model.json --output_dir=$WM \
    --dataset.repo_id=local/reproduce_slots --dataset.root=$R/data/slots --log_freq=50 --save_freq=200 \
    --policy.init_from=$R/train/savi/checkpoints/last/pretrained_model --steps=800 --policy.world_model.residual=true
fi
date
[ -d $O/quality/world_model_residual ] || time $B/slotwm-quality world-model \
  --checkpoint=$WM/checkpoints/last/pretrained_model --out=$O/quality/world_model_residual --episodes=10 --device=cpu
date
