# Two entry points, each doing all set-up on a fresh machine:
#   make demo   -> venv + install + `flowviz serve --seq 09` (synthetic twin, shipped checkpoint)
#   make test   -> venv + install (with test extras) + pytest
# torch is pinned to 2.13.0 first so pip takes the CPU wheel, never an open-range CUDA build.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-$(shell cat pyproject.toml | sha1sum | cut -c1-12)

.PHONY: demo test setup lint

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e '.[test]'
	rm -f $(VENV)/.installed-* && touch $@

setup: $(STAMP)

demo: $(STAMP)
	$(BIN)/flowviz serve --seq 09

test: $(STAMP)
	$(BIN)/ruff check flowcore app tests examples
	$(BIN)/python -m pytest

lint: $(STAMP)
	$(BIN)/ruff check flowcore app tests examples
	$(BIN)/ruff format --check flowcore app tests examples
