#!/usr/bin/env bash
# Session 10: the 62 % decoder (ad_variant.sh tracking_demos2000_iq_nowm_10k) retrained the way configs/cpu/ now trains (streamed), same data and flags; seen 0.05, 200 episodes.
set -euo pipefail
export OMP_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE HF_HUB_OFFLINE=1
TRAIN=outputs/ad_variants/train/tracking_demos2000_iq_nowm_10k_streamed
EVAL=outputs/ad_variants/eval/tracking_demos2000_iq_nowm_10k_streamed/seen_0.05
echo "train start $(date -Is)"
if [ ! -f "$TRAIN/checkpoints/010000/pretrained_model/model.safetensors" ]; then
  if [ -d "$TRAIN/checkpoints/last" ]; then
    .venv/bin/lerobot-train --resume=true --config_path="$TRAIN/checkpoints/last/pretrained_model/train_config.json"
  else
    .venv/bin/lerobot-train --config_path=configs/cpu/action_decoder.json --output_dir=$TRAIN \
      --dataset.repo_id=local/tracking_slots_2000 --dataset.root=outputs/tracking/data/slots_2000 \
      --policy.init_from=outputs/tracking/train/world_model/checkpoints/last/pretrained_model \
      --policy.action_decoder.num_future=0 --policy.action_decoder.use_instruction=true --policy.action_decoder.instruction_queries=2 \
      --policy.action_decoder.slot_identity=true --policy.optimizer_lr=5e-4 --steps=10000 --save_freq=1000 --log_freq=100
  fi
fi
echo "train end $(date -Is)"
if [ ! -f "$EVAL/eval_info.json" ]; then
  rm -rf "$EVAL"
  .venv/bin/lerobot-eval --policy.path="$TRAIN/checkpoints/last/pretrained_model" --env.type=language_table \
    --env.observation_height=64 --env.observation_width=64 --env.task=block2block --env.blocks=4 \
    --env.success_threshold=0.05 --env.episode_length=200 --seed=1000000 --eval.n_episodes=200 \
    --eval.batch_size=10 --eval.use_async_envs=false --output_dir="$EVAL"
fi
python3 -c "import json; d=json.load(open('$EVAL/eval_info.json'))['overall']; print('nowm_10k_streamed', d['pc_success'], d['n_episodes'], d['eval_s'])"
