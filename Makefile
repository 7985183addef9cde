# The two commands: `make run` (the whole application, embedded mode) and `make test`.
# `make run` installs the runtime lock only; `make test` adds the development lock.
# `make lock` regenerates both locks from pyproject.toml (pip-tools, with hashes).
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
DEV_STAMP := $(VENV)/.installed-dev
RUNTIME_LOCK := requirements/runtime.txt
DEV_LOCK     := requirements/dev.txt
PIP_COMPILE  := $(BIN)/pip-compile --quiet --generate-hashes --strip-extras --newline=lf \
	--no-emit-find-links --no-emit-index-url --no-emit-trusted-host
UI     := backend/static/index.html
UI_SRC := $(shell find frontend/src -type f 2>/dev/null) frontend/package-lock.json frontend/openapi.json frontend/index.html frontend/vite.config.ts

.PHONY: run test lint typecheck pytest install install-dev lock ui openapi bench mutants clean

# runtime: the application's dependencies, hash-checked, and the package (editable here;
# the image installs it as a wheel)
$(STAMP): $(RUNTIME_LOCK) pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet --require-hashes --no-deps -r $(RUNTIME_LOCK)
	$(BIN)/pip install --quiet --no-deps -e .
	touch $(STAMP)

# development: tests, linters, type checker, pip-tools, on top of the runtime
$(DEV_STAMP): $(STAMP) $(DEV_LOCK)
	$(BIN)/pip install --quiet --require-hashes --no-deps -r $(DEV_LOCK)
	touch $(DEV_STAMP)

install: $(STAMP)

install-dev: $(DEV_STAMP)

# both locks from pyproject.toml; the dev lock is constrained to the runtime lock's pins
lock: $(DEV_STAMP)
	$(PIP_COMPILE) -o $(RUNTIME_LOCK) pyproject.toml
	$(PIP_COMPILE) --extra dev -c $(RUNTIME_LOCK) -o $(DEV_LOCK) pyproject.toml

$(UI): $(UI_SRC)
	cd frontend && npm ci --no-audit --no-fund && npm run build

ui: $(UI)

run: install ui
	$(BIN)/rehab serve

lint: install-dev
	$(BIN)/ruff check backend sim tests migrations examples
	$(BIN)/ruff format --check backend sim tests migrations examples

typecheck: install-dev
	$(BIN)/mypy

pytest: install-dev ui
	$(BIN)/pytest -q -p no:cacheprovider

test: lint typecheck pytest

openapi: install
	$(BIN)/rehab openapi > frontend/openapi.json

bench: install
	$(BIN)/rehab bench --json

# mutation testing of sim/safety.py ([tool.mutmut] in pyproject.toml, docs/SAFETY.md), in a
# copy of the tracked and new files under var/ so the tree is never mutated. The e-stop path's
# hand mutations: $(BIN)/python tests/mutation/estop_mutants.py (about half an hour).
MUT_DIR := var/mutants
mutants: install-dev
	rm -rf $(MUT_DIR) && mkdir -p $(MUT_DIR)
	git ls-files -z --cached --others --exclude-standard \
		| tar --null --ignore-failed-read -T - -cf - | tar -xf - -C $(MUT_DIR)
	cd $(MUT_DIR) && $(CURDIR)/$(BIN)/mutmut run >/dev/null
	cd $(MUT_DIR) && $(CURDIR)/$(BIN)/mutmut results

clean:
	rm -rf $(VENV) frontend/node_modules backend/static var
