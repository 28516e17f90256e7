# Every target bootstraps .venv from pyproject.toml; `make venv` is quick when nothing changed.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed

.PHONY: venv test demo bench clean

venv: $(STAMP)

$(STAMP): pyproject.toml setup.py src/dem_strain/_kernel.c src/dem_strain/_pow5.h src/dem_strain/_kernel_frames.h
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test,mpi,dask]"
	touch $(STAMP)

test: venv
	$(BIN)/python -m pytest -q

demo: venv
	$(BIN)/dem-strain demo

clean:
	rm -rf $(VENV) build src/*.egg-info

bench: venv
	$(BIN)/python -m pip install --quiet -e ".[test,mpi,dask,bench]"
	$(BIN)/dem-strain bench --json docs/bench/benchmarks.json
