#!/bin/bash
# Session 7: SAVi with the residual predictor (slot + LSTM correction), otherwise recipe4 (make reproduce's stages
# on the same 200 demos). Each step leaves $R/<step>.done; a rerun skips finished steps, resumes lerobot-train.
# Needs make reproduce's outputs/reproduce/data/demos (python benchmarks/reproduce_table1.py --out outputs/reproduce).
set -euo pipefail
cd "$(dirname "$0")/../../.."  # the repository root; outputs/ below it
export OMP_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE HF_HUB_OFFLINE=1
B=.venv/bin
R=outputs/residual
FLAG=--policy.savi.predictor_residual=true
DEMOS="--dataset.repo_id=local/reproduce_demos --dataset.root=outputs/reproduce/data/demos"
SLOTS="--dataset.repo_id=local/residual_slots --dataset.root=$R/data/slots"
ckpt() { echo $R/train/$1/checkpoints/last/pretrained_model; }
step() {  # step NAME command...: run once, record its wall time
  local name=$1; shift
  [ -f $R/$name.done ] && return 0
  local s=$(date +%s); "$@"; echo "$name $(( $(date +%s) - s )) s" >> $R/times.txt; touch $R/$name.done
}
train() {  # train NAME args...: lerobot-train, resumed from its last checkpoint if one exists
  local name=$1; shift
  if [ -d $R/train/$name/checkpoints/last ] && [ ! -f $R/$name.done ]; then
    step $name $B/lerobot-train --resume=true --config_path=$(ckpt $name)/train_config.json
  else
    step $name $B/lerobot-train --output_dir=$R/train/$name --log_freq=50 "$@"
  fi
}
evaluate() {
  step eval_$1 $B/lerobot-eval --policy.path=$(ckpt $1) --env.type=language_table --env.observation_height=64 \
    --env.observation_width=64 --env.task=block2block --env.blocks=4 --env.success_threshold=0.05 \
    --env.episode_length=200 --seed=1000000 --eval.n_episodes=200 --eval.batch_size=10 --eval.use_async_envs=false \
    --output_dir=$R/eval/$1
}
train savi --config_path=configs/cpu/savi.json $DEMOS --steps=6000 $FLAG
step quality_savi $B/slotwm-quality savi --checkpoint=$(ckpt savi) --out=$R/quality/savi --episodes=10 --device=cpu
train savi_long_clips --config_path=configs/cpu/savi_long_clips.json $DEMOS --policy.init_from=$(ckpt savi) --steps=1000 $FLAG
step quality_savi_long_clips $B/slotwm-quality savi --checkpoint=$(ckpt savi_long_clips) --out=$R/quality/savi_long_clips --episodes=10 --device=cpu
step extract_slots $B/slotwm-data extract-slots --savi=$(ckpt savi_long_clips) --dataset-repo-id=local/reproduce_demos \
  --dataset-root=outputs/reproduce/data/demos --repo-id=local/residual_slots --root=$R/data/slots --resume
train world_model --config_path=configs/cpu/world_model.json $SLOTS --policy.init_from=$(ckpt savi_long_clips) --steps=800 $FLAG
step quality_world_model $B/slotwm-quality world-model --checkpoint=$(ckpt world_model) --out=$R/quality/world_model --episodes=10 --device=cpu
AD="--config_path=configs/cpu/action_decoder.json $SLOTS --policy.init_from=$(ckpt world_model) --policy.action_decoder.num_future=10 --steps=1000 $FLAG"
train ours $AD &
train instruction_queries $AD --policy.action_decoder.instruction_queries=2 --policy.action_decoder.slot_identity=true
wait
evaluate ours &
evaluate instruction_queries
wait
