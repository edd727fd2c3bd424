# rsbench: every target creates the virtual environment when it is missing, so on a fresh
# machine `make test` and `make bench TASK=<task>` are the only set-up commands needed.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

TASK    ?= reach
METHODS ?= all
SEEDS   ?= 0-2
PROFILE ?= quick
WORKERS ?= 2
# pytest processes for `make test`; each test file runs whole in one of them (fixtures that
# start a Ray head or a server stay per file). 2 on the 2-core machine: 8 min, against 15 in one.
TEST_WORKERS ?= 2

.PHONY: setup setup-ray browser test test-fast lint bench report figures reproduce latency compare-sb3 speed clean-venv

setup: $(STAMP)

# The CPU build of torch goes in first: with no torch installed, the range in
# pyproject.toml would otherwise pull a multi-GB CUDA build.
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

# Debian's Chromium, which the report's browser test (tests/benchmark/harness/test_report.py)
# drives through Playwright (installed with [dev]; `playwright install` is never run: it
# downloads browsers). CI runs this target; as root it installs the package, otherwise it
# says what to install.
browser: $(STAMP)
	command -v chromium > /dev/null || { apt-get update -qq && \
		DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium > /dev/null; }
	chromium --version

# A static site over stored runs (rsbench report): make report OUT=site
OUT ?= site
report: $(STAMP)
	MUJOCO_GL=egl $(BIN)/rsbench report results/runs --out $(OUT)

# Ray and the redis client (the [ray] extra), for `rsbench sweep --executor ray`, the Redis FM
# cache and tests/benchmark/harness/test_ray.py, which also needs the redis-server binary (Debian: redis-server).
RAY_STAMP := $(VENV)/.installed-ray
setup-ray: $(RAY_STAMP)

$(RAY_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[dev,ray]'
	touch $(RAY_STAMP)

lint: $(STAMP)
	$(BIN)/ruff check benchmark methods envs tests paper
	$(BIN)/lint-imports
	$(BIN)/mypy

# Lint, the one-way import contract (pyproject.toml), the type check of the floor, the harness
# and methods/core, then the tests.
test: $(STAMP)
	$(BIN)/ruff check benchmark methods envs tests paper
	$(BIN)/lint-imports
	$(BIN)/mypy
	MUJOCO_GL=egl $(BIN)/python -m pytest -n $(TEST_WORKERS) --dist loadgroup

# As `make test` (its lint steps are `make lint`), less the tests marked slow: end-to-end
# sweeps, replays and many-process tests of a minute or more each (pyproject.toml's markers).
test-fast: lint
	MUJOCO_GL=egl $(BIN)/python -m pytest -n $(TEST_WORKERS) --dist loadgroup -m "not slow"

bench: $(STAMP)
	MUJOCO_GL=egl $(BIN)/rsbench sweep --tasks $(TASK) --methods $(METHODS) \
		--seeds $(SEEDS) --profile $(PROFILE) --workers $(WORKERS)

figures: $(STAMP)
	MUJOCO_GL=egl $(BIN)/rsbench figures

# Re-runs the committed runs of TASK from the committed cassettes (--fm-mode replay, empty
# local cache) and compares each new evals.csv with the stored one; non-zero on any change.
# METHODS, SEEDS and PROFILE, when given, pick a part (default: TASK's runs of every profile
# but the studies', budget and learning; PROFILE=learning replays that study's).
reproduce: $(STAMP)
	MUJOCO_GL=egl $(BIN)/rsbench reproduce --task $(TASK) --workers $(WORKERS) \
		$(if $(filter command line,$(origin METHODS)),--methods $(METHODS)) \
		$(if $(filter command line,$(origin SEEDS)),--seeds $(SEEDS)) \
		$(if $(filter command line,$(origin PROFILE)),--profile $(PROFILE))

# Times the deployed policies of the runs under RUNS (folders with a local checkpoint) at
# batch 1 on one core, then one forward pass of a VLA-sized transformer (benchmark/studies).
RUNS ?= results/runs/quick/$(TASK)
latency: $(STAMP)
	MUJOCO_GL=egl $(BIN)/rsbench latency --run $(RUNS)
	$(BIN)/python -m benchmark.studies.vla_latency

# The suite's sac against stable-baselines3 SAC+HER, side by side (installs the extra).
STEPS ?= 5000
compare-sb3: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[dev,compare]'
	MUJOCO_GL=egl $(BIN)/python -m benchmark.studies.compare_sb3 --steps $(STEPS)

# Env steps/s of each method family at the quick profile's sizes on one core, beside the
# env-only rate and SB3 SAC+HER (installs the extra); about 15 min with the defaults. Options
# go in SPEED_ARGS, e.g. make speed SPEED_ARGS="--tasks maze --methods sac,hier --steps 2000".
SPEED_ARGS ?=
speed: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[dev,compare]'
	MUJOCO_GL=egl $(BIN)/rsbench speed $(SPEED_ARGS)

clean-venv:
	rm -rf $(VENV)
