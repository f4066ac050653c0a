# Two entry points, each doing all set-up on a fresh machine:
#   make demo   -> venv + locked install + `flowviz serve --seq 09` (synthetic twin, shipped checkpoint)
#   make test   -> venv + locked install (test extras included) + pytest
# Every dependency comes from requirements.lock at an exact version (torch==2.13.0 is the CPU
# wheel on disk; an open range would pull a multi-GB CUDA build). pyproject.toml keeps ranges
# for people installing the package into their own environment. docs/dependencies.md.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-$(shell cat pyproject.toml requirements.lock | sha1sum | cut -c1-12)
# The emulated AVX2 machine (no AVX-512, no bf16), for the numerics-sensitive tests.
AVX2_ENV := ATEN_CPU_CAPABILITY=avx2 ONEDNN_MAX_CPU_ISA=AVX2

.PHONY: demo test test-avx2 test-numerics-avx2 setup lint lock

$(STAMP): pyproject.toml requirements.lock
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q pip==26.3.1
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -r requirements.lock
	$(BIN)/pip install -q --no-deps -e .
	$(BIN)/pip check
	rm -f $(VENV)/.installed-* && touch $@

setup: $(STAMP)

demo: $(STAMP)
	$(BIN)/flowviz serve --seq 09

test: $(STAMP)
	$(BIN)/ruff check flowcore app tests examples
	$(BIN)/python -m pytest

# The whole suite on the emulated AVX2 CPU (issue 15: a test must hold on either CPU).
test-avx2: $(STAMP)
	$(AVX2_ENV) $(BIN)/python -m pytest

# Only the tests marked `numerics` (a trained network's numbers), on the emulated AVX2 CPU;
# .ci/run runs these after `make test`.
test-numerics-avx2: $(STAMP)
	$(AVX2_ENV) $(BIN)/python -m pytest -m numerics

lint: $(STAMP)
	$(BIN)/ruff check flowcore app tests examples
	$(BIN)/ruff format --check flowcore app tests examples

# Refresh the lock: a throw-away venv resolves pyproject.toml's ranges afresh, and its
# `pip freeze` becomes requirements.lock. Then run `make test test-avx2` before committing.
lock:
	rm -rf .venv-lock && $(PY) -m venv .venv-lock
	.venv-lock/bin/pip install -q torch==2.13.0
	.venv-lock/bin/pip install -q '.[test]'
	(awk '/^#/{print; next} {exit}' requirements.lock; \
	 .venv-lock/bin/pip freeze --exclude flowviz | grep -v '^#' | sed 's/^torch==.*/torch==2.13.0/' | sort -f) > requirements.lock.new
	mv requirements.lock.new requirements.lock && rm -rf .venv-lock
