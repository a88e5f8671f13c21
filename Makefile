# sb3-uduc developer commands. `make install` then `make test` on a fresh machine.
VENV ?= .venv
PY := $(VENV)/bin/python
PIP := $(PY) -m pip
# Headless MuJoCo rendering for every target (tests, eval, benchmarks); set MUJOCO_GL=glfw for a window.
export MUJOCO_GL ?= egl
# Optional package index for the torch wheel of `make install`, e.g. the CPU-only build:
#   make install TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu
# Empty (the default): torch comes from pip's configured indexes like every other package.
TORCH_INDEX_URL ?=

.PHONY: install test test-slow test-ray test-stats test-gpu lint format type eval results bench cartpole cartpole-regime clean

# `make eval` options (empty = the CLI's default sweep: walker_stand, nll uduc sac, the CPU zoo entry, 4 parameters
# x 10 values x 10 episodes; about 50 min on 2 idle cores, 2.5 h on a host with 4x slower GEMM, from its cells'
# measured times); e.g.
#   make eval ARGS=--quick                                    # smoke test (--config tiny), seconds
#   make eval CONFIG=study OUT=../results/study-walker_stand  # Fig. 5 on walker_stand, 3 seeds: 5-16 h (resumable)
#   make eval OUT=../results/study-walker_stand ARGS=--report-only   # tables and figures from its cells.jsonl
#   make eval TASK=walker_walk ALGOS="nll l2 fdiv uduc" SEEDS=5 EPISODES=100 CONFIG=paper
TASK ?=
ALGOS ?=
SEEDS ?=
EPISODES ?=
CONFIG ?=
OUT ?=
BACKEND ?=
ARGS ?=

# `make install` installs torch first, on its own, so that the package install after it finds torch satisfied
# and pulls no other build. WHICH build that is depends on pip's indexes: on the project's development and CI
# machines pip is configured with a local wheel folder that holds the CPU build; on a normal Linux machine a
# plain `pip install torch==2.13.0` takes PyPI's default Linux build, the large CUDA one (several GB with its
# nvidia-* wheels; macOS and Windows get CPU builds from PyPI). For the CPU build on Linux:
#   make install TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu
# or export PIP_EXTRA_INDEX_URL=https://download.pytorch.org/whl/cpu before it (pip then prefers 2.13.0+cpu;
# not PIP_INDEX_URL for the whole target: that index lacks this package's other dependencies).
install:
	python3 -m venv $(VENV)
	$(PIP) install --upgrade pip
	$(PIP) install torch==2.13.0 $(if $(TORCH_INDEX_URL),--index-url $(TORCH_INDEX_URL))
	$(PIP) install -e ".[dev]" -c constraints.txt

# Per-test time limit (pytest-timeout, fixture setup included) of the test targets, in seconds. The slowest
# tests of `make test` take well under 60 s on an idle 2-core machine (`--durations=20` lists them); 300 s leaves
# about 5x for a loaded machine and still stops a hung test within minutes. The slow tests have no limit.
TEST_TIMEOUT ?= 300

test:
	$(PY) -m pytest -m "not slow" -x -q --timeout=$(TEST_TIMEOUT) --durations=20

test-slow:
	$(PY) -m pytest -m slow -q

# The Ray sweep backend (`make eval BACKEND=ray`): installs the [ray] extra into the venv, then runs its test
# (skipped by `make test` without ray). Measured times: docs/install.md "Make targets".
test-ray:
	$(PIP) install -e ".[ray]" -c constraints.txt
	$(PY) -c "import ray"  # the test below would only be skipped without it
	$(PY) -m pytest tests/test_sweep.py -k ray -q -rs --timeout=$(TEST_TIMEOUT)

# The rliable aggregate of the sweep (the [stats] extra; its tests are skipped without it).
test-stats:
	$(PIP) install -e ".[stats]" -c constraints.txt
	$(PY) -c "import rliable.library"  # the tests below would only be skipped without it
	$(PY) -m pytest tests/test_rliable_stats.py -q -rs --timeout=$(TEST_TIMEOUT)

# The device-parametrized tests (networks, ensembles, buffers, the fast SAC update; tests/conftest.py) on CUDA
# only; stops with one line where torch sees no CUDA device. Needs a CUDA build of torch (docs/install.md).
test-gpu:
	SB3_UDUC_REQUIRE_CUDA=1 $(PY) -m pytest -m device -q -x --timeout=$(TEST_TIMEOUT)

lint:
	$(PY) -m ruff check sb3_uduc tests benchmarks tools
	$(PY) -m ruff format --check sb3_uduc tests benchmarks tools

format:
	$(PY) -m ruff format sb3_uduc tests benchmarks tools
	$(PY) -m ruff check --fix sb3_uduc tests benchmarks tools

type:
	$(PY) -m mypy sb3_uduc

eval:
	$(PY) -m sb3_uduc eval $(if $(TASK),--task $(TASK)) $(if $(ALGOS),--algos $(ALGOS)) \
		$(if $(SEEDS),--seeds $(SEEDS)) $(if $(EPISODES),--episodes $(EPISODES)) \
		$(if $(CONFIG),--config $(CONFIG)) $(if $(OUT),--out $(OUT)) $(if $(BACKEND),--backend $(BACKEND)) $(ARGS)

# Recompute the tables and figures of every committed study (docs/results/*/cells.jsonl: walker sweeps and the
# cart-pole regime study) in place; the tables must come out unchanged (`git diff docs/results`;
# tests/test_committed_results.py checks the same).
results:
	for d in docs/results/*/; do \
		if [ -f $$d/sweep.json ]; then $(PY) -m sb3_uduc eval --report-only --no-progress --out $$d || exit 1; fi; \
		if [ -f $$d/regime.json ]; then $(PY) -m sb3_uduc cartpole-regime --report-only --out $$d || exit 1; fi; \
	done

# The cart-pole regime study (issue 14: members' noise x epochs, 3 seeds, paired differences, ablations);
# resumable: rerun to continue. make cartpole-regime ARGS=--quick for a smoke test.
cartpole-regime:
	$(PY) -m sb3_uduc cartpole-regime $(if $(OUT),--out $(OUT)) $(ARGS)

cartpole:
	$(PY) -m sb3_uduc cartpole $(ARGS)

bench:
	for b in benchmarks/*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf build dist *.egg-info .pytest_cache .mypy_cache .ruff_cache
