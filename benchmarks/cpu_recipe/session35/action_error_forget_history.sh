#!/bin/bash
# Session 35: the 10-future-step decoder with --forget-history (the world model rolls out from the current slots alone).
set -e
O=/work/main/outputs/wm32/train
export HF_HUB_OFFLINE=1 MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=17179869184 OMP_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE
date
for row in future_10_instruction; do
  [ -f /work/main/outputs/ope35/${row}_forget_history.json ] || time /tmp/ci9/.venv/bin/python \
    /work/main/benchmarks/on_policy_action_error.py --forget-history --episodes 100 \
    --out /work/main/outputs/ope35/${row}_forget_history.json --policy $O/$row/checkpoints/last/pretrained_model
  date
done
