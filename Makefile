# Two entry points for a fresh clone: `make serve` and `make test`. Both create .venv first.
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: serve test test-slow lint format bench bench-gpu data clean

$(STAMP): pyproject.toml package.json package-lock.json
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip==25.3
	$(BIN)/pip install -q -e '.[dev,text,train]'
	npm ci --no-audit --no-fund --loglevel=error  # glTF validator, playwright-core, three/swagger-ui-dist
	touch $(STAMP)

serve: $(STAMP)
	$(BIN)/omniskel serve

test: $(STAMP)
	$(BIN)/ruff check . && $(BIN)/ruff format --check .
	$(BIN)/python -m pytest -q

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow

lint: $(STAMP)
	$(BIN)/ruff check --fix . && $(BIN)/ruff format .

data: $(STAMP)
	$(BIN)/omniskel data build

# Every GPU figure of issue 21 in one JSON (omniskel/bench/gpu.py); builds the dataset first if it is missing.
bench-gpu: $(STAMP)
	test -d data/skelemotion/train || $(BIN)/omniskel data build
	$(BIN)/omniskel bench gpu --device cuda --out runs/bench-gpu.json

clean:
	rm -rf $(VENV) build *.egg-info
