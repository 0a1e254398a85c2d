#!/bin/bash
# Session 35: action error against the oracle, on its states and on the policy's own, of the decoders without the world
# model (session35/no_world_model_decoder.sh) and with 1 / 10 / 5 future steps (wm32, + token).
set -e
O=/work/main/outputs/wm32/train
export HF_HUB_OFFLINE=1 MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=17179869184 OMP_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE
date
for row in no_world_model future_1_instruction future_10_instruction future_5_instruction; do
  [ -f /work/main/outputs/ope35/$row.json ] || time /tmp/ci9/.venv/bin/python /work/main/benchmarks/on_policy_action_error.py \
    --episodes 100 --out /work/main/outputs/ope35/$row.json --policy $O/$row/checkpoints/last/pretrained_model
  date
done
