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
	$(BIN)/monopose infer data/demo_walk/video.avi --camera data/demo_walk/camera.json \
	    --background data/demo_walk/background.png --model walking --out build/demo_walk
	$(BIN)/monopose eval build/demo_walk --truth data/demo_walk/truth.h5

test: $(STAMP)
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/python -m monopose_cli.bench

clean:
	rm -rf build bench.json
