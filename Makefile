# The two commands: `make run` (the whole application, embedded mode) and `make test`.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
UI     := backend/static/index.html
UI_SRC := $(shell find frontend/src -type f 2>/dev/null) frontend/package-lock.json frontend/openapi.json frontend/index.html frontend/vite.config.ts

.PHONY: run test lint typecheck pytest install ui openapi bench clean

$(STAMP): requirements.lock pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -r requirements.lock
	$(BIN)/pip install --quiet --no-deps -e .
	touch $(STAMP)

install: $(STAMP)

$(UI): $(UI_SRC)
	cd frontend && npm ci --no-audit --no-fund && npm run build

ui: $(UI)

run: install ui
	$(BIN)/rehab serve

lint: install
	$(BIN)/ruff check backend sim tests migrations examples
	$(BIN)/ruff format --check backend sim tests migrations examples

typecheck: install
	$(BIN)/mypy

pytest: install ui
	$(BIN)/pytest -q -p no:cacheprovider

test: lint typecheck pytest

openapi: install
	$(BIN)/rehab openapi > frontend/openapi.json

bench: install
	$(BIN)/rehab bench --json

clean:
	rm -rf $(VENV) frontend/node_modules backend/static var
