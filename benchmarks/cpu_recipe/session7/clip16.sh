#!/bin/bash
# Session 7: recipe4's fine-tuned SAVi fine-tuned again on 16-frame clips (500 steps, lr 3e-4), then scored.
# Needs make reproduce's outputs/reproduce (its demos and its fine-tuned SAVi, train/savi_long_clips).
set -euo pipefail
cd "$(dirname "$0")/../../.."  # the repository root; outputs/ below it
export OMP_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE HF_HUB_OFFLINE=1
R=outputs/clip16
s=$(date +%s)
if [ -d $R/train/savi/checkpoints/last ]; then
  .venv/bin/lerobot-train --resume=true --config_path=$R/train/savi/checkpoints/last/pretrained_model/train_config.json
else
  .venv/bin/lerobot-train --config_path=configs/cpu/savi_long_clips.json --output_dir=$R/train/savi \
    --dataset.repo_id=local/reproduce_demos --dataset.root=outputs/reproduce/data/demos --log_freq=50 \
    --policy.init_from=outputs/reproduce/train/savi_long_clips/checkpoints/last/pretrained_model \
    --policy.savi.clip_len=16 --steps=500 --save_freq=100
fi
echo "savi $(( $(date +%s) - s )) s" >> $R/times.txt
s=$(date +%s)
.venv/bin/slotwm-quality savi --checkpoint=$R/train/savi/checkpoints/last/pretrained_model --out=$R/quality/savi --episodes=10 --device=cpu
echo "quality $(( $(date +%s) - s )) s" >> $R/times.txt
