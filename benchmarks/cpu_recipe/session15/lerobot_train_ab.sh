#!/bin/bash
# Two settings of lerobot-train alternating, two rounds each, on a `make recipe` output's data (1 thread):
#   malloc:          SAVi 60 steps and its fine-tune 20 steps, glibc's default vs freed memory kept in the process
#   decoder_workers: the recipe's action decoder (no world model row) 600 steps, 1 vs 2 loader workers
#   later_malloc:    the world model 100 steps and that decoder 600 steps, glibc's default vs freed memory kept
#   bash benchmarks/cpu_recipe/session15/lerobot_train_ab.sh malloc|decoder_workers|later_malloc outputs/recipe9
set -euo pipefail
EXPERIMENT=$1
RECIPE=$(realpath "$2")
REPO=$(realpath "$(dirname "$0")/../../..")
export OMP_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE HF_HUB_OFFLINE=1
OUT=$(mktemp -d)
KEPT=(MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=17179869184)

train() {  # <label> <env assignments...> -- <lerobot-train flags...>
  local label=$1 envs=()
  shift
  while [ "$1" != -- ]; do envs+=("$1"); shift; done
  shift
  echo "=== $label $(date +%T)"
  env "${envs[@]}" /usr/bin/time -f "wall %e user %U sys %S minflt %R" "$REPO/.venv/bin/lerobot-train" "$@" \
    --output_dir="$OUT/${label// /_}" --save_checkpoint=false 2>&1 | tr '\r' '\n' | grep -E "step:|^wall " \
    | sed -E 's/.*(step:[^ ]+).*(loss:[^ ]+).*(updt_s:[^ ]+).*(data_s:[^ ]+).*/\1 \2 \3 \4/'
}

DEMOS=(--dataset.repo_id=local/reproduce_demos --dataset.root="$RECIPE/data/demos")
SLOTS=(--dataset.repo_id=local/reproduce_slots --dataset.root="$RECIPE/data/slots")
DECODER=(--config_path="$REPO/configs/cpu/action_decoder.json" "${SLOTS[@]}"
  --policy.init_from="$RECIPE/train/world_model/checkpoints/last/pretrained_model"
  --policy.action_decoder.num_future=0 --policy.action_decoder.use_instruction=true)
for round in 1 2; do
  case $EXPERIMENT in
    malloc)
      for mode in default kept; do
        envs=(); [ "$mode" = kept ] && envs=("${KEPT[@]}")
        train "savi $mode round $round" "${envs[@]}" -- --config_path="$REPO/configs/cpu/savi.json" "${DEMOS[@]}" \
          --steps=60 --log_freq=20
        train "fine_tune $mode round $round" "${envs[@]}" -- --config_path="$REPO/configs/cpu/savi_long_clips.json" \
          "${DEMOS[@]}" --steps=20 --log_freq=5 --policy.init_from="$RECIPE/train/savi/checkpoints/last/pretrained_model"
      done ;;
    decoder_workers)
      for workers in 1 2; do
        train "workers $workers round $round" -- "${DECODER[@]}" --steps=600 --log_freq=100 --num_workers="$workers"
      done ;;
    later_malloc)
      for mode in default kept; do
        envs=(); [ "$mode" = kept ] && envs=("${KEPT[@]}")
        train "world_model $mode round $round" "${envs[@]}" -- --config_path="$REPO/configs/cpu/world_model.json" \
          "${SLOTS[@]}" --policy.init_from="$RECIPE/train/savi_long_clips/checkpoints/last/pretrained_model" \
          --steps=100 --log_freq=25
        train "decoder $mode round $round" "${envs[@]}" -- "${DECODER[@]}" --steps=600 --log_freq=100
      done ;;
    *) echo "usage: $0 malloc|decoder_workers|later_malloc <make recipe output>" >&2; exit 2 ;;
  esac
done
rm -rf "$OUT"
