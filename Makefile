# deform-env: `make run` (set up + main job) and `make test` (set up + test suite).
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
export SDL_VIDEODRIVER ?= dummy
export MPLBACKEND ?= Agg
# one thread per numerical library: the tests and sweeps run one process per core
export OMP_NUM_THREADS ?= 1
export OPENBLAS_NUM_THREADS ?= 1
export MKL_NUM_THREADS ?= 1

.PHONY: install run test test-fast lint bench scenarios clean constraints

$(STAMP): pyproject.toml constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# the CPU build of torch first: a bare `torch` requirement would pull a multi-GB CUDA build
	$(PY) -m pip install --quiet torch==2.13.0
	# the exact versions the published results used (constraints.txt); the ranges are in pyproject.toml
	$(PY) -m pip install --quiet -c constraints.txt -e ".[train,dev,ray]"
	touch $(STAMP)

install: $(STAMP)

run: install
	$(VENV)/bin/deform run --scenario corridor --policy deform --seed 0 --out runs

# the whole suite, in two worker processes (pytest-xdist)
test: install
	$(PY) -m pytest -q -n 2 --dist worksteal

# every test not marked slow (see the marker in pyproject.toml)
test-fast: install
	$(PY) -m pytest -q -n 2 --dist worksteal -m "not slow"

lint: install
	$(VENV)/bin/ruff check .

bench: install
	$(PY) benchmarks/env_throughput.py

scenarios: install
	$(VENV)/bin/deform scenarios --render docs/scenarios

clean:
	rm -rf $(VENV) runs .pytest_cache

# rewrite constraints.txt from the venv (after an upgrade you mean to publish results with)
constraints: install
	{ head -3 constraints.txt; $(PY) -m pip freeze | grep -v -e "^-e" -e "^deform" | sed 's/+cpu$$//'; } > constraints.txt.new && mv constraints.txt.new constraints.txt
