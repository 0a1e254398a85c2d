#!/bin/bash
# Session 32: today's configs/cpu/ (recipe28's command) with the rows that read the world model's rollouts.
cd /tmp/ci
export HF_HUB_OFFLINE=1 MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=17179869184 OMP_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE
date
time .venv/bin/python benchmarks/reproduce_table1.py --out /work/main/outputs/recipe32 --savi-steps 6000 \
  --savi-long-clips-steps 0 --savi-threads 2 --rows future_1 --columns seen_0.05 "$@"
date
