# One command sets up and runs the main job, one sets up and runs the tests.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
export RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER := 0
export OMP_NUM_THREADS := 1

.PHONY: setup run test test-fast lint bench results clean clean-cache pogema-venv

# constraints.txt pins the tested version of every dependency (pyproject.toml states ranges).
$(BIN)/mapper-pbt: pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet "torch==2.13.0"
	$(BIN)/python -m pip install --quiet -c constraints.txt -e ".[dev]"
	touch $(BIN)/mapper-pbt

setup: $(BIN)/mapper-pbt

run: setup
	$(BIN)/mapper-pbt train jobs/smoke.yaml

lint: setup
	$(BIN)/ruff check mapper_pbt tests analysis jobs docs/experiments
	$(BIN)/lint-imports
	$(BIN)/shellcheck -x --severity=warning docs/experiments/*.sh docs/experiments/*/*.sh .ci/run

# TEST_WORKERS processes share the tests (pytest-xdist), a module to a process (--dist loadscope: a module's
# fixtures, such as a fault test's control run, are made once); TEST_WORKERS=0 runs them in this process.
TEST_WORKERS ?= 2
test: lint
	$(BIN)/python -m pytest -q --durations=30 $(if $(filter 0,$(TEST_WORKERS)),,-n $(TEST_WORKERS) --dist loadscope)

# The edit-test loop: everything but the Ray, subprocess and notebook tests (markers in pyproject.toml).
test-fast: lint
	$(BIN)/python -m pytest -q -m "not ray and not subprocess and not notebook"

# docs/results.md, its figures and executed notebooks, from the compact eval rows committed in docs/results/
# (packed there with `mapper-pbt report <eval run> --pack docs/results`). The wait heat maps replay the worst
# episode of every setting and method (minutes for learned policies on the large maps): WAIT_MAPS=0 skips them.
WAIT_MAPS ?= 1
results: setup
	$(BIN)/mapper-pbt report docs/results --output docs/results --markdown docs/results.md --wait-maps $(WAIT_MAPS)

bench: setup
	$(BIN)/mapper-pbt bench env --map 32_32 --agents 20 --dynamic 30 --seconds 10

# numba's on-disk cache does not notice when a kernel another file calls has changed (numba issue #1833):
# after editing a planner kernel, drop the cache.
clean-cache:
	find mapper_pbt -name '*.nbi' -delete -o -name '*.nbc' -delete

clean: clean-cache
	rm -rf $(VENV)

pogema-venv:
	test -x .venv-pogema/bin/python || $(PYTHON) -m venv .venv-pogema
	.venv-pogema/bin/python -m pip install --quiet pogema
