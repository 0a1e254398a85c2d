#!/bin/bash
# Session 34: does configs/cpu/'s residual world model change the row without the world model? Two 30-step runs of
# that decoder (num_future=0), one from recipe32's absolute world model, one from outputs/wm32's residual one;
# their action decoders' weights are compared (bit-identical: the row reads no world model). Runs in a clone
# at 9214bdc (/tmp/ci8, its .venv).
set -e
cd /tmp/ci8
export HF_HUB_OFFLINE=1 MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=17179869184 OMP_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE
R=/work/main/outputs/recipe32 W=/work/main/outputs/wm32
run() {  # name, world model checkpoint, residual
  rm -rf /tmp/nowm34/$1
  .venv/bin/lerobot-train --config_path=configs/cpu/action_decoder.json --output_dir=/tmp/nowm34/$1 \
    --dataset.repo_id=local/reproduce_slots --dataset.root=$R/data/slots --log_freq=10 --save_freq=30 \
    --policy.init_from=$2 --policy.world_model.residual=$3 --policy.action_decoder.num_future=0 --steps=30
}
run absolute $R/train/world_model/checkpoints/last/pretrained_model false
run residual $W/train/world_model_residual/checkpoints/last/pretrained_model true
.venv/bin/python - <<'PY'
from safetensors.torch import load_file
a = load_file("/tmp/nowm34/absolute/checkpoints/last/pretrained_model/model.safetensors")
b = load_file("/tmp/nowm34/residual/checkpoints/last/pretrained_model/model.safetensors")
keys = [k for k in a if k.startswith("action_decoder.")]
same = all((a[k] == b[k]).all() for k in keys)
print(f"action_decoder tensors: {len(keys)}, bit-identical after 30 steps: {same}")
print("world_model tensors differ:", any(not (a[k] == b[k]).all() for k in a if k.startswith("world_model.")))
PY
