#!/usr/bin/env bash
# Session 8: an action decoder variant on recipe4's slots and world model (outputs/reproduce): the ours row's
# training (configs/cpu/action_decoder.json, 10 future steps) with extra --policy.action_decoder.* flags,
# then lerobot-eval on seen block2block at 0.05 with Table 1's seeds.
#   bash benchmarks/cpu_recipe/session8/ad_variant.sh NAME [FLAG ...]
#   e.g. ad_variant.sh ours_state --policy.action_decoder.use_state=true
# SLOTS=<slots dataset root> SLOTS_REPO_ID=<its repo id> STEPS=<steps> train on another slots dataset (default:
# recipe4's 200 demos, outputs/reproduce/data/slots, 1,000 steps); RECIPE=<a reproduce_table1.py --out folder> takes
# its world model (default: outputs/reproduce, recipe4's; a SAVi variant's flags must then be among the FLAGs);
# EPISODES=<n> evaluates n episodes instead of 200.
# Run from the repository root; each step is skipped once its result exists, an interrupted training resumes.
set -euo pipefail
export OMP_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE HF_HUB_OFFLINE=1
NAME=${1:?usage: ad_variant.sh NAME [FLAG ...]}
shift
RECIPE=${RECIPE:-outputs/reproduce}
SLOTS=${SLOTS:-$RECIPE/data/slots}
SLOTS_REPO_ID=${SLOTS_REPO_ID:-local/reproduce_slots}
STEPS=${STEPS:-1000}
EPISODES=${EPISODES:-200}
TRAIN=outputs/ad_variants/train/$NAME
EVAL=outputs/ad_variants/eval/$NAME/seen_0.05
if [ ! -f "$TRAIN/checkpoints/$(printf %06d "$STEPS")/pretrained_model/model.safetensors" ]; then
  if [ -d "$TRAIN/checkpoints/last" ]; then
    .venv/bin/lerobot-train --resume=true --config_path="$TRAIN/checkpoints/last/pretrained_model/train_config.json"
  else
    rm -rf "$TRAIN"
    .venv/bin/lerobot-train --config_path=configs/cpu/action_decoder.json --output_dir="$TRAIN" \
      --dataset.repo_id="$SLOTS_REPO_ID" --dataset.root="$SLOTS" --log_freq=50 \
      --policy.init_from=$RECIPE/train/world_model/checkpoints/last/pretrained_model \
      --policy.action_decoder.num_future=10 --steps="$STEPS" "$@"
  fi
fi
if [ ! -f "$EVAL/eval_info.json" ]; then
  rm -rf "$EVAL"
  .venv/bin/lerobot-eval --policy.path="$TRAIN/checkpoints/last/pretrained_model" --env.type=language_table \
    --env.observation_height=64 --env.observation_width=64 --env.task=block2block --env.blocks=4 \
    --env.success_threshold=0.05 --env.episode_length=200 --seed=1000000 --eval.n_episodes="$EPISODES" \
    --eval.batch_size=10 --eval.use_async_envs=false --output_dir="$EVAL"
fi
python3 -c "import json; print('$NAME success at 0.05:', json.load(open('$EVAL/eval_info.json'))['overall']['pc_success'], '%')"
