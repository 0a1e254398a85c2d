#!/bin/bash
# Session 33: a future-step decoder that also reads the instruction token (use_instruction=true, the no-world-model
# row's one extra input) on session 32's residual world model's stored rollouts (outputs/wm32): session 32's
# wm32b.sh (decoder, then lerobot-eval at seen 0.05) with that flag and a training seed.
# Env: ROW (folder name), NUM_FUTURE, EPISODES (default 200), SEED (decoder's training seed, default lerobot's).
set -e
ROW=${ROW:?set ROW} NUM_FUTURE=${NUM_FUTURE:?set NUM_FUTURE} \
  DECODER_FLAGS="--policy.action_decoder.use_instruction=true${SEED:+ --seed=$SEED}" \
  bash "$(dirname "$0")/../session32/wm32b.sh"
