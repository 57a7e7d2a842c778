# monopose: `make demo` and `make test` set everything up on a fresh machine.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test bench clean venv

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e ".[test,distributed]"
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/monopose data
	$(BIN)/monopose train-moe --action walking
	$(BIN)/monopose eval-moe --model build/models/walking.h5

test: $(STAMP)
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/python -m monopose_cli.bench

clean:
	rm -rf build bench.json
