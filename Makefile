# One entry point for set-up, tests, the reproduction and the benchmarks.
# A fresh machine needs only python3 with venv and pip: every target builds .venv itself.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
RUNS   ?= runs

.PHONY: all install bytecode test reproduce results sweep bench mutants clean

all: install

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

# reinstall whenever the project's own dependency list changes
$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e ".[dev,bench]"
	touch $(STAMP)

install: bytecode

# flexid's own bytecode, as `pip install` of a wheel writes it: an editable install leaves it to
# the first import, which cannot write it under PYTHONDONTWRITEBYTECODE=1 (CI images often set
# it), and then every command compiles its modules again (~0.1 s; docs/performance.md).
# Quick when nothing changed (compileall checks each file's time stamp).
bytecode: $(STAMP)
	$(BIN)/python -m compileall -q flexid

# The numerical regression pin and the determinism tests (marker cpu_variant) run a second time on
# the arithmetic of another x86-64 CPU: numpy without its AVX/FMA kernels and OpenBLAS' Prescott
# (SSE3) kernels, so a test pinned to this machine's last bits fails here before it fails on a
# user's machine (docs/testing.md). Only on x86-64, where these feature names exist.
CPU_VARIANT := NPY_DISABLE_CPU_FEATURES="AVX2 FMA3 AVX F16C AVX512F AVX512CD AVX512_SKX" OPENBLAS_CORETYPE=Prescott

# the suite on every core (pytest-xdist); the cpu_variant pass below is short and runs serially
test: bytecode
	MPLBACKEND=Agg $(BIN)/python -m pytest -q -n auto
	@if [ "$$(uname -m)" = x86_64 ]; then \
		echo 'cpu_variant tests on an emulated older CPU: $(CPU_VARIANT)'; \
		$(CPU_VARIANT) MPLBACKEND=Agg $(BIN)/python -m pytest -q -m cpu_variant; \
	else echo "cpu_variant tests skipped: the emulated CPU is an x86-64 one, this machine is $$(uname -m)"; fi

reproduce: bytecode
	MPLBACKEND=Agg $(BIN)/flexid run configs/paper.yaml --runs-dir $(RUNS)
	MPLBACKEND=Agg $(BIN)/flexid run configs/recommended.yaml --runs-dir $(RUNS)

# the README's results section and docs/results/*.png, from the last `make reproduce`
results: bytecode
	MPLBACKEND=Agg $(BIN)/python scripts/readme_results.py

# GA vs PSO over 20 seeds on configs/recommended.yaml, on a local dask cluster (docs/sweep.md)
sweep: bytecode
	MPLBACKEND=Agg $(BIN)/flexid sweep configs/sweeps/seeds.yaml --runs-dir $(RUNS)/sweeps

bench: bytecode
	MPLBACKEND=Agg $(BIN)/python benchmarks/run_all.py

# mutation check of flexid/{plant,ident,control,optim} with mutmut (docs/testing.md); not part of
# `make test` or CI. Budget per package in minutes; the tool lives in the optional `mutation` extra.
MUTANTS_MINUTES ?= 8
mutants: $(STAMP)
	$(BIN)/python -m pip install --quiet -e ".[dev,bench,mutation]"
	MPLBACKEND=Agg $(BIN)/python scripts/mutants.py --minutes $(MUTANTS_MINUTES)

clean:
	rm -rf $(VENV) *.egg-info
