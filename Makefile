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
	$(BIN)/monopose render --clip walker/turn_left1 --loops 2 --out data/demo_walk
	$(BIN)/monopose predict-moe data/demo_walk/truth.h5 --camera data/demo_walk/camera.json \
	    --model build/models/walking.h5 --out build/demo_walk_moe.h5

test: $(STAMP)
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/python -m monopose_cli.bench

clean:
	rm -rf build bench.json
