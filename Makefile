PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

# The workbench runs many small dense factorizations; on small machines a multi-threaded BLAS
# spends more time synchronizing its threads than computing. Override on the command line.
export OPENBLAS_NUM_THREADS ?= 1
export OMP_NUM_THREADS ?= 1
# Test processes (pytest-xdist; the test files are spread over them whole, so a file's fixtures run once,
# the dearest first: tests/conftest.py COST_ORDER).
TEST_WORKERS ?= 2

.PHONY: demo lint test quick bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	MPLBACKEND=Agg $(BIN)/workbench demo --out out/demo

# ruff, the import contracts ([tool.importlinter]) and the type checker ([tool.mypy]), all in make test
lint: $(STAMP)
	$(BIN)/python -m ruff check .
	$(BIN)/lint-imports
	$(BIN)/python -m mypy

test: lint
	MPLBACKEND=Agg $(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder --durations=10

quick: $(STAMP)
	MPLBACKEND=Agg $(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder -m "not slow"

$(VENV)/.bench-installed: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[test,bench]'
	touch $@

bench: $(VENV)/.bench-installed
	MPLBACKEND=Agg $(BIN)/python -m bench.run

clean:
	rm -rf out build *.egg-info
