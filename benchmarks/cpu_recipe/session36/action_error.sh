#!/bin/bash
# Session 36: session 35's action error against the oracle (100 episodes per driver from seed 1000000) for the
# decoders of from_current.sh; the phase report is printed at the end of each run (and by --report).
# Args: the rows (folders under outputs/wm32/train), e.g. future_10_from_current.
set -e
REPO=$(cd "$(dirname "$0")/../../.." && pwd)
O=$REPO/outputs/wm32/train
export PYTHONPATH=$REPO HF_HUB_OFFLINE=1 MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=17179869184 OMP_NUM_THREADS=1 \
  OMP_WAIT_POLICY=PASSIVE
for row in "$@"; do
  date
  [ -f $REPO/outputs/ope35/$row.json ] || time ${VENV:-/tmp/ci9/.venv}/bin/python $REPO/benchmarks/on_policy_action_error.py \
    --episodes 100 --out $REPO/outputs/ope35/$row.json --policy $O/$row/checkpoints/last/pretrained_model
done
date
