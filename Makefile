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

.PHONY: install run test test-fast lint bench scenarios results results-numerics clean clean-numba constraints rllib-venv test-rllib

$(STAMP): pyproject.toml constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# the CPU build of torch first: a bare `torch` requirement would pull a multi-GB CUDA build
	$(PY) -m pip install --quiet torch==2.13.0
	# the exact versions the published results used (constraints.txt); the ranges are in pyproject.toml
	$(PY) -m pip install --quiet -c constraints.txt -e ".[train,dev,ray]"
	# numba's first compilation of the kernels (most of a minute), once, into its on-disk cache
	$(PY) tests/warm_kernels.py
	touch $(STAMP)

install: $(STAMP)

run: install
	$(VENV)/bin/deform run --scenario corridor --policy deform --seed 0 --out runs

# the whole suite, in two worker processes (pytest-xdist)
test: install
	$(PY) -m pytest -q -n 2 --dist worksteal --durations=25

# every test not marked slow (see the marker in pyproject.toml)
test-fast: install
	$(PY) -m pytest -q -n 2 --dist worksteal -m "not slow"

lint: install
	$(VENV)/bin/ruff check .

bench: install
	$(PY) benchmarks/env_throughput.py

scenarios: install
	$(VENV)/bin/deform scenarios --render docs/scenarios

# Regenerate docs/results, in order: Table II and Table III (20 seeds for every method), the
# documents' table blocks, the robustness sweep and the trace of each of its failures, the
# figures and the learning results.  Every
# step resumes where the last run stopped (finished runs are on disk as they end; only runs
# missing for the running code version are made), so rerun `make results` until it is done;
# the README's "Paper reproductions" gives the runtime measured for each step.  The learning step
# evaluates the shipped models (pretrained:corridor, pretrained:general, with and without the
# safety filter) on the evaluation seeds 900-919 and rewrites docs/results/learning.md's block;
# it does not train (each model's .json sidecar holds its training commands and cost).
# A row is reproduced bit for bit only with the numerics it records (its `numerics` field: the
# OpenBLAS kernel and NumPy's SIMD level; README, "Bit for bit on one set of numerics"), and a
# resumed sweep reuses only the rows of the running numerics.  Both follow the CPU by default, so
# `make results` fixes them to what every x86-64 CPU with AVX2 and FMA runs (Intel since 2013, AMD
# since 2015): OpenBLAS's Haswell kernel and NumPy's AVX2 loops (its AVX-512 ones switched off).
# A sweep run in chunks on different machines then stays one set of numerics.
# `make results RESULTS_BLAS= RESULTS_NPY=` keeps the machine's own.
RESULTS_BLAS ?= $(shell grep -qs avx2 /proc/cpuinfo && grep -qs fma /proc/cpuinfo && echo Haswell)
RESULTS_NPY ?= $(if $(RESULTS_BLAS),X86_V4 AVX512_ICL AVX512_SPR)
ifneq ($(RESULTS_BLAS),)
results results-numerics: export OPENBLAS_CORETYPE := $(RESULTS_BLAS)
endif
ifneq ($(RESULTS_NPY),)
results results-numerics: export NPY_DISABLE_CPU_FEATURES := $(RESULTS_NPY)
endif
# the numerics `make results` runs with here (tests/test_results_numerics.py)
results-numerics:
	@$(PY) -c "from deform_env.provenance import numerics; print(numerics())"
results: install
	$(VENV)/bin/deform bench table2 --repeats 20 --out docs/results --resume
	$(VENV)/bin/deform bench table3 --episodes 20 --out docs/results --resume
	$(VENV)/bin/deform bench table2 --render-only --out docs/results
	$(VENV)/bin/deform bench table3 --render-only --out docs/results
	$(PY) benchmarks/expert_robustness.py --reuse
	$(PY) benchmarks/trace_failures.py
	$(VENV)/bin/deform bench figures --out docs/results --resume
	$(PY) benchmarks/learning.py

clean:
	rm -rf $(VENV) runs .pytest_cache
	find . -path ./.venv -prune -o \( -name "*.nbi" -o -name "*.nbc" \) -print | xargs rm -f

# numba's on-disk caches: a cached kernel does not notice a changed compiled callee in another file
clean-numba:
	find . -path ./.venv -prune -o \( -name "*.nbi" -o -name "*.nbc" \) -print | xargs rm -f

# rewrite constraints.txt from the venv (after an upgrade you mean to publish results with)
constraints: install
	{ head -3 constraints.txt; $(PY) -m pip freeze | grep -v -e "^-e" -e "^deform" | sed 's/+cpu$$//'; } > constraints.txt.new && mv constraints.txt.new constraints.txt

# RLlib pins an exact Gymnasium (ray 2.61: gymnasium 1.2.2, older than constraints.txt's), so it
# gets its own environment, with this package installed in it (editable) against that Gymnasium
RLLIB_VENV ?= .venv-rllib
RLLIB_STAMP := $(RLLIB_VENV)/.installed
$(RLLIB_STAMP): pyproject.toml constraints-rllib.txt
	test -x $(RLLIB_VENV)/bin/python || $(PYTHON) -m venv $(RLLIB_VENV)
	$(RLLIB_VENV)/bin/python -m pip install --quiet --upgrade pip
	$(RLLIB_VENV)/bin/python -m pip install --quiet torch==2.13.0
	$(RLLIB_VENV)/bin/python -m pip install --quiet -c constraints-rllib.txt "ray[rllib]==2.61.0" -e ".[train,dev]"
	touch $(RLLIB_STAMP)

rllib-venv: $(RLLIB_STAMP)

# the RLlib tests, in the RLlib environment
test-rllib: rllib-venv
	$(RLLIB_VENV)/bin/python -m pytest -q tests/test_rllib.py
