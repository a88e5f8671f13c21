# sb3-uduc developer commands. `make install` then `make test` on a fresh machine.
VENV ?= .venv
PY := $(VENV)/bin/python
PIP := $(PY) -m pip
export MUJOCO_GL ?= egl

.PHONY: install test test-slow lint format type eval bench cartpole clean

# `make eval` options (empty = the CLI's small default sweep); e.g.
#   make eval TASK=walker_walk ALGOS="nll l2 fdiv uduc" SEEDS=5 EPISODES=100 CONFIG=paper
TASK ?=
ALGOS ?=
SEEDS ?=
EPISODES ?=
CONFIG ?=
OUT ?=
BACKEND ?=
ARGS ?=

install:
	python3 -m venv $(VENV)
	$(PIP) install --upgrade pip
	# The CPU wheel of torch lies on disk; install it first so nothing pulls a CUDA build.
	$(PIP) install torch==2.13.0
	$(PIP) install -e ".[dev]"

test:
	$(PY) -m pytest -m "not slow" -x -q --timeout=900

test-slow:
	$(PY) -m pytest -m slow -q

lint:
	$(PY) -m ruff check sb3_uduc tests benchmarks
	$(PY) -m ruff format --check sb3_uduc tests benchmarks

format:
	$(PY) -m ruff format sb3_uduc tests benchmarks
	$(PY) -m ruff check --fix sb3_uduc tests benchmarks

type:
	$(PY) -m mypy sb3_uduc

eval:
	$(PY) -m sb3_uduc eval $(if $(TASK),--task $(TASK)) $(if $(ALGOS),--algos $(ALGOS)) \
		$(if $(SEEDS),--seeds $(SEEDS)) $(if $(EPISODES),--episodes $(EPISODES)) \
		$(if $(CONFIG),--config $(CONFIG)) $(if $(OUT),--out $(OUT)) $(if $(BACKEND),--backend $(BACKEND)) $(ARGS)

cartpole:
	$(PY) -m sb3_uduc cartpole $(ARGS)

bench:
	for b in benchmarks/*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf build dist *.egg-info .pytest_cache .mypy_cache .ruff_cache
