# `make test` and `make demo` set everything up on a fresh machine: they create .venv with Python 3.12 when it is
# missing (lerobot 0.6.1 needs >= 3.12) and install this package with its test extra into it.
# The first python3.12 that really runs (pyenv's shim exits non-zero when 3.12 is not its global version).
PYTHON312 ?= $(firstword $(shell for p in python3.12 $$HOME/.pyenv/versions/3.12*/bin/python3.12; do \
	"$$p" -c 'import sys; assert sys.version_info[:2] == (3, 12)' 2>/dev/null && echo "$$p"; done))
VENV := .venv
PY := $(VENV)/bin/python
PIP_FLAGS := --timeout 20 --retries 10
STAMP := $(VENV)/.installed
# The bench extra (diffusers, for LeRobot's Diffusion Policy row of make reproduce) on top of the test set-up.
BENCH_STAMP := $(VENV)/.installed-bench
# Idle OpenMP threads sleep instead of spinning: on 2 cores shared with simulator processes, spinning threads made
# torch 10-40x slower (benchmarks/RESULTS_speed.md).
export OMP_WAIT_POLICY := PASSIVE
# Torch threads of every command of `make reproduce` / `make recipe`. 2 ran lerobot-train's SAVi steps 1.42x faster
# than 1 in 100-step runs, but `make recipe` with 2 (recipe10) took about as long as with 1: its SAVi 1.04x faster, its
# extract-slots slower (benchmarks/RESULTS_cpu_recipe.md, Session 14). So 1 until that is understood.
TORCH_THREADS ?= 1
# glibc hands big tensors back to the kernel at every free and page-faults them in again at the next step: kept in the
# process instead (no mmap for big blocks, no trimming), lerobot-train's SAVi steps ran 1.23x and its fine-tune's 1.25x
# faster, with 4-5x fewer page faults (benchmarks/RESULTS_cpu_recipe.md, Session 15). A process's memory then stays
# at its peak until it exits.
KEEP_FREED_MEMORY := MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=17179869184

.PHONY: install lint test demo reproduce recipe clean

$(STAMP): pyproject.toml
	@test -x $(PY) || { test -n "$(PYTHON312)" || { echo "error: python3.12 not found (lerobot 0.6.1 needs Python >= 3.12)"; exit 1; }; \
	  echo "creating $(VENV) with $(PYTHON312)"; "$(PYTHON312)" -m venv $(VENV); }
	$(PY) -m pip install $(PIP_FLAGS) -q --upgrade pip
	$(PY) -m pip install $(PIP_FLAGS) -e '.[test]'
	@touch $(STAMP)

install: $(STAMP)

$(BENCH_STAMP): $(STAMP)
	$(PY) -m pip install $(PIP_FLAGS) -e '.[test,bench]'
	@touch $(BENCH_STAMP)

# Style first (seconds): pyproject.toml's [tool.ruff] rules and formatting; `ruff format .` fixes the latter.
lint: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

test: lint
	HF_HUB_OFFLINE=1 $(PY) -m pytest -q tests

demo: $(STAMP)
	HF_HUB_OFFLINE=1 $(KEEP_FREED_MEMORY) $(PY) -m lerobot_slotwm.demo

# Issue 5's whole experiment (hours on 2 CPU cores; rerun the same command to continue an interrupted one). Flags:
# make reproduce REPRODUCE_FLAGS="--episodes 50 --out outputs/reproduce50" (see benchmarks/reproduce_table1.py --help).
reproduce: $(BENCH_STAMP)
	HF_HUB_OFFLINE=1 $(KEEP_FREED_MEMORY) OMP_NUM_THREADS=$(TORCH_THREADS) $(PY) benchmarks/reproduce_table1.py $(REPRODUCE_FLAGS)

# The CPU recipe (benchmarks/RESULTS_cpu_recipe.md, Sessions 11-18): the whole pipeline from 2,000 demos collected
# with action noise (reproduce_table1.py's defaults) to the 200-episode evaluation, with configs/cpu/, for the row
# that succeeds on a CPU (no world model: the current slots + the instruction's queries over them). Measured at seen
# 0.05 with SAVi's 6,000 steps: with today's configs/cpu/ (the static slot draws the empty scene) 52.0 % in 102 minutes
# from a fresh clone, .venv included, on a quiet host (recipe28), 70.5 % run stage by stage with a 1-thread SAVi
# (recipe23); with session 21's (a learned static slot) 48.5 % in 119 minutes from a
# fresh clone on an AMD EPYC, .venv included, another job beside it (recipe17); before the static slot 40.0 % in 101
# minutes (recipe14); with SAVi's fine-tune 43.5 % in 134 minutes (recipe12), and 54.0 % (recipe8, resumed across two
# sessions). Fewer SAVi steps: RECIPE_SAVI_STEPS=4000 with today's configs 46.5 % in 105.5 minutes (recipe24; 60.0 %
# with the decoder's seed 2000, against 66.5 % for 6,000 steps with it);
# RECIPE_SAVI_STEPS=3000 with the fine-tune 19.5 % in 97 minutes (recipe7).
# Its table: $(RECIPE_OUT)/RESULTS.md (`make recipe RECIPE_OUT=...` writes elsewhere; rerun to continue).
RECIPE_OUT ?= outputs/recipe
RECIPE_SAVI_STEPS ?= 6000
# SAVi's fine-tune on 8-frame clips (configs/cpu/savi_long_clips.json) took 24 of recipe12's 134 minutes for FG-ARI
# 0.586 against the 6,000-step SAVi's 0.572 and 43.5 % against 40.0 % success (1 standard error): 0 skips it.
RECIPE_FINE_TUNE_STEPS ?= 0
# SAVi's steps with 2 torch threads on 2 cores: 1.13x faster than with 1 (benchmarks/RESULTS_cpu_recipe.md, Session
# 27); the other stages keep TORCH_THREADS.
RECIPE_SAVI_THREADS ?= 2
RECIPE_FLAGS := --out $(RECIPE_OUT) --savi-steps $(RECIPE_SAVI_STEPS) --savi-long-clips-steps $(RECIPE_FINE_TUNE_STEPS) \
	--savi-threads $(RECIPE_SAVI_THREADS) --rows no_world_model --columns seen_0.05
recipe: $(STAMP)
	HF_HUB_OFFLINE=1 $(KEEP_FREED_MEMORY) OMP_NUM_THREADS=$(TORCH_THREADS) $(PY) benchmarks/reproduce_table1.py $(RECIPE_FLAGS)

clean:
	rm -rf $(VENV) build *.egg-info
