#!/bin/bash
# The recipe's action decoder (no world model row) 600 steps with 1 and 2 loader workers, alternating, two rounds.
#   bash benchmarks/cpu_recipe/session15/decoder_workers.sh outputs/recipe9
set -euo pipefail
RECIPE=$(realpath "$1")
REPO=$(realpath "$(dirname "$0")/../../..")
export OMP_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE HF_HUB_OFFLINE=1
OUT=$(mktemp -d)
for round in 1 2; do
  for workers in 1 2; do
    echo "=== workers $workers round $round $(date +%T)"
    /usr/bin/time -f "wall %e user %U sys %S" "$REPO/.venv/bin/lerobot-train" \
      --config_path="$REPO/configs/cpu/action_decoder.json" --output_dir="$OUT/${workers}_${round}" \
      --dataset.repo_id=local/reproduce_slots --dataset.root="$RECIPE/data/slots" \
      --policy.init_from="$RECIPE/train/world_model/checkpoints/last/pretrained_model" \
      --policy.action_decoder.num_future=0 --policy.action_decoder.use_instruction=true --steps=600 --log_freq=100 \
      --save_checkpoint=false --num_workers="$workers" 2>&1 | tr '\r' '\n' | grep -E "step:|^wall " \
      | sed -E 's/.*(step:[^ ]+).*(loss:[^ ]+).*(updt_s:[^ ]+).*(data_s:[^ ]+).*/\1 \2 \3 \4/'
  done
done
rm -rf "$OUT"
