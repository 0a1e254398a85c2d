#!/bin/bash
# Session 35: action error against the oracle, on its states and on the policy's own, of the decoders without the world
# model (session35/no_world_model_decoder.sh) and with 1 / 10 / 5 future steps (wm32, + token); 100 episodes per
# driver from seed 1000000, the phase report printed at the end of each run. Args: other rows (folders under
# outputs/wm32/train) instead, e.g. session 36's future_10_from_current future_5_from_current. Env: VENV.
set -e
REPO=$(cd "$(dirname "$0")/../../.." && pwd)
O=$REPO/outputs/wm32/train
export PYTHONPATH=$REPO HF_HUB_OFFLINE=1 MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=17179869184 OMP_NUM_THREADS=1 \
  OMP_WAIT_POLICY=PASSIVE
date
for row in ${@:-no_world_model future_1_instruction future_10_instruction future_5_instruction}; do
  [ -f $REPO/outputs/ope35/$row.json ] || time ${VENV:-/tmp/ci9/.venv}/bin/python $REPO/benchmarks/on_policy_action_error.py \
    --episodes 100 --out $REPO/outputs/ope35/$row.json --policy $O/$row/checkpoints/last/pretrained_model
  date
done
