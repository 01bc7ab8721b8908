# Two entry points for a fresh clone: `make serve` and `make test`. Both create .venv first.
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: serve test test-slow lint format bench data clean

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

clean:
	rm -rf $(VENV) build *.egg-info
