#!/bin/bash
# Session 32: recipe32's future_1 row with the residual world model (outputs/wm32.sh) instead of the absolute one:
# reproduce_table1.py's imagine, decoder and evaluation commands, with --policy.world_model.residual=true.
set -e
R=/work/main/outputs/recipe32 O=/work/main/outputs/wm32 B=/tmp/ci/.venv/bin
export HF_HUB_OFFLINE=1 MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=17179869184 OMP_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE
WM=$O/train/world_model_residual/checkpoints/last/pretrained_model
ROW=${ROW:-future_1} NUM_FUTURE=${NUM_FUTURE:-1}
date
[ -d $O/data/imagined ] || time $B/slotwm-data imagine --world-model=$WM --dataset-repo-id=local/reproduce_slots \
  --dataset-root=$R/data/slots --repo-id=local/wm32_imagined --root=$O/data/imagined --resume
date
if [ ! -d $O/train/$ROW/checkpoints/010000/pretrained_model ]; then
  rm -rf $O/train/$ROW
  time $B/lerobot-train --config_path=/tmp/ci/configs/cpu/action_decoder.json --output_dir=$O/train/$ROW \
    --dataset.repo_id=local/wm32_imagined --dataset.root=$O/data/imagined --log_freq=50 --save_freq=1000 \
    --policy.init_from=$WM --policy.action_decoder.num_future=$NUM_FUTURE --policy.world_model.residual=true \
    --steps=10000 $DECODER_FLAGS
fi
date
[ -f $O/eval/$ROW/seen_0.05/eval_info.json ] || time $B/lerobot-eval \
  --policy.path=$O/train/$ROW/checkpoints/last/pretrained_model --env.type=language_table \
  --env.observation_height=64 --env.observation_width=64 --env.task=block2block --env.blocks=4 \
  --env.success_threshold=0.05 --env.episode_length=200 --seed=1000000 --eval.n_episodes=${EPISODES:-200} \
  --eval.batch_size=10 --eval.use_async_envs=true --output_dir=$O/eval/$ROW/seen_0.05
date
