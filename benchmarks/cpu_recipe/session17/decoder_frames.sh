#!/bin/bash
# The recipe's action decoder (no world model row), 600 steps, in two checkouts alternating, two rounds (1 thread):
# one that asks LeRobot for the world model's 6-frame history of every observation feature (as main does), one that
# asks for the current frame only (a39892f, reverted in 295750a: no gain). Their logged losses must agree (same
# samples, same model); `data_s` is the point.
#   bash benchmarks/cpu_recipe/session17/decoder_frames.sh <old checkout> <new checkout> outputs/recipe13
# Each checkout needs its own .venv (an editable install runs its own checkout's code).
set -euo pipefail
OLD=$(realpath "$1") NEW=$(realpath "$2") RECIPE=$(realpath "$3")
export OMP_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE HF_HUB_OFFLINE=1 MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=17179869184
OUT=$(mktemp -d)
for round in 1 2; do
  for side in old new; do
    repo=$OLD; [ "$side" = new ] && repo=$NEW
    echo "=== $side ($(git -C "$repo" log --oneline -1 | cut -c1-7)) round $round $(date +%T)"
    /usr/bin/time -f "wall %e user %U sys %S" "$repo/.venv/bin/lerobot-train" \
      --config_path="$repo/configs/cpu/action_decoder.json" \
      --dataset.repo_id=local/reproduce_slots --dataset.root="$RECIPE/data/slots" \
      --policy.init_from="$RECIPE/train/world_model/checkpoints/last/pretrained_model" \
      --policy.action_decoder.num_future=0 --policy.action_decoder.use_instruction=true \
      --steps=600 --log_freq=100 --output_dir="$OUT/${side}_$round" --save_checkpoint=false 2>&1 | tr '\r' '\n' \
      | grep -E "step:|^wall " | sed -E 's/.*(step:[^ ]+).*(loss:[^ ]+).*(updt_s:[^ ]+).*(data_s:[^ ]+).*/\1 \2 \3 \4/'
  done
done
rm -rf "$OUT"
