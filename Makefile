PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-all install clean bench bench-deps

$(STAMP): pyproject.toml
	@command -v $(PY) >/dev/null 2>&1 || { echo "error: $(PY) not found; set PY=/path/to/python3.11" >&2; exit 2; }
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e ".[all]"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/ghho-dwa demo

# make test compiles XLA's CPU kernels at LLVM level 0 (tests/conftest.py); test-all keeps level 1,
# which the bit-identity checks among the slow tests need
test: $(STAMP)
	GHHO_JAX_TEST_XLA_OPT=0 $(BIN)/python -m pytest -n 2 -q --durations=20 -m "not suite and not e2e and not slow"

test-all: $(STAMP)
	$(BIN)/python -m pytest -n 2 -q --durations=20

bench: $(STAMP)
	$(BIN)/python eval/bench_reference.py

# the peers the benchmarks compare against (eval/bench_global.py: mealpy's HHO). mealpy pins
# numpy<=1.26 and would downgrade numpy, so it goes in without its dependencies, then the ones
# it needs besides numpy/scipy/matplotlib (mealpy 3.0.3 runs on numpy 2)
bench-deps: $(STAMP)
	$(BIN)/python -m pip install --no-deps mealpy==3.0.3
	$(BIN)/python -m pip install pandas opfunu

clean:
	rm -rf $(VENV) results .pytest_cache
