# Every target bootstraps the local virtual environment from pyproject.toml.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install demo test lint bench clean

install: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test,lint,cluster,mcap,teleop,urdf]"
	touch $(STAMP)

demo: install
	$(BIN)/bilateral run ch2-autotune-sim

test: install
	MPLBACKEND=Agg $(BIN)/python -m pytest

lint: install
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

bench: install
	$(BIN)/python -m pip install --quiet -e ".[test,bench]"
	$(BIN)/bilateral bench --json runs/bench.json

clean:
	rm -rf $(VENV) runs build src/*.egg-info
