#!/bin/bash
# Does keeping freed memory in the process (glibc: no mmap for big blocks, no trim) speed lerobot-train up?
# SAVi 60 steps and its fine-tune 20 steps, glibc's default then kept memory, alternating, two rounds.
#   bash benchmarks/cpu_recipe/session15/malloc.sh outputs/recipe9   (a `make recipe` output: its demos and SAVi)
set -euo pipefail
RECIPE=$(realpath "$1")
REPO=$(realpath "$(dirname "$0")/../../..")
export OMP_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE HF_HUB_OFFLINE=1
OUT=$(mktemp -d)
for round in 1 2; do
  for mode in default kept; do
    for stage in savi fine_tune; do
      if [ "$stage" = savi ]; then
        args=(--config_path="$REPO/configs/cpu/savi.json" --steps=60 --log_freq=20)
      else
        args=(--config_path="$REPO/configs/cpu/savi_long_clips.json" --steps=20 --log_freq=5
              --policy.init_from="$RECIPE/train/savi/checkpoints/last/pretrained_model")
      fi
      malloc=()
      [ "$mode" = kept ] && malloc=(MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=17179869184)
      echo "=== $stage $mode round $round $(date +%T)"
      env "${malloc[@]}" /usr/bin/time -f "wall %e user %U sys %S minflt %R" "$REPO/.venv/bin/lerobot-train" "${args[@]}" \
        --output_dir="$OUT/${stage}_${mode}_${round}" --dataset.repo_id=local/reproduce_demos \
        --dataset.root="$RECIPE/data/demos" --save_checkpoint=false 2>&1 | tr '\r' '\n' | grep -E "step:|^wall " \
        | sed -E 's/.*(step:[^ ]+).*(updt_s:[^ ]+).*(data_s:[^ ]+).*/\1 \2 \3/'
    done
  done
done
rm -rf "$OUT"
