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

test: bytecode
	MPLBACKEND=Agg $(BIN)/python -m pytest -q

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
