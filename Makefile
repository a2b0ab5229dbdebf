# deform-env: `make run` (set up + main job) and `make test` (set up + test suite).
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
export SDL_VIDEODRIVER ?= dummy
export MPLBACKEND ?= Agg

.PHONY: install run test bench scenarios clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# the CPU build of torch first: a bare `torch` requirement would pull a multi-GB CUDA build
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e ".[train,dev]"
	touch $(STAMP)

install: $(STAMP)

run: install
	$(VENV)/bin/deform run --scenario corridor --policy deform --seed 0 --out runs

test: install
	$(PY) -m pytest -q

bench: install
	$(PY) benchmarks/env_throughput.py

scenarios: install
	$(VENV)/bin/deform scenarios --render docs/scenarios

clean:
	rm -rf $(VENV) runs .pytest_cache
