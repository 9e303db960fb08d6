# PRLP — the two set-up commands are `make demo` and `make test`; each builds .venv itself.
SHELL := /bin/bash
PYTHON ?= python3.11
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.prlp-installed
WHEELS ?= /opt/wheels
FIND_LINKS := $(if $(wildcard $(WHEELS)),--find-links $(WHEELS),)
export MLFLOW_DISABLE_TELEMETRY := true
export DVC_NO_ANALYTICS := 1
export PREFECT_SERVER_ANALYTICS_ENABLED := false
export DO_NOT_TRACK := 1
# One BLAS/OpenMP thread per process: deterministic sums, and no spinning workers on 2 cores.
export OMP_NUM_THREADS ?= 1
export MKL_NUM_THREADS ?= 1
export OPENBLAS_NUM_THREADS ?= 1
export NUMEXPR_NUM_THREADS ?= 1
export VECLIB_MAXIMUM_THREADS ?= 1
export PYTHONDONTWRITEBYTECODE :=

UV_VERSION ?= 0.13.15
# the core library (DESIGN.md layer 1) is what mypy checks: the file list is [tool.mypy] files

.PHONY: venv lock demo test test-fast bench lint format clean repro

venv: $(STAMP)

# uv installs in seconds (pip takes minutes). The venv is exactly the committed lock: `uv sync
# --frozen` installs every package at its uv.lock version (no resolution) plus prlp itself
# (editable) and the dev tools. uv ignores pip's config: torch's CPU wheel comes from the local
# wheel folder ([tool.uv] find-links; WHEELS overrides it). Bytecode is compiled so that imports
# stay fast although this environment sets PYTHONDONTWRITEBYTECODE.
$(STAMP): pyproject.toml uv.lock
	@command -v $(PYTHON) >/dev/null || { echo "make: $(PYTHON) not found (PRLP needs Python 3.11)"; exit 1; }
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	@$(BIN)/python -m pip --version >/dev/null 2>&1 || $(BIN)/python -m ensurepip -q
	@$(BIN)/python -m pip install -q --disable-pip-version-check uv==$(UV_VERSION)
	UV_PROJECT_ENVIRONMENT=$(abspath $(VENV)) $(BIN)/uv sync --frozen --inexact --extra dev \
		--compile-bytecode --python $(BIN)/python $(FIND_LINKS)
	@touch $@

# Re-resolve uv.lock after a dependency change in pyproject.toml (then commit both).
lock:
	$(BIN)/uv lock $(FIND_LINKS)

# The main job end to end on embedded stores (workspace .prlp/demo, recreated each run), e.g.
# `make demo DEMO_ARGS="--data kitti ../shared/data/kitti-tracking"` for a public dataset.
demo: venv
	$(BIN)/prlp demo $(DEMO_ARGS)

# The DVC pipeline (dvc.yaml). Stage commands run the first python/prlp on PATH: the venv's.
repro: venv
	PATH="$(abspath $(BIN)):$$PATH" DVC_SITE_CACHE_DIR="$${DVC_SITE_CACHE_DIR:-$(abspath .prlp/dvc-site-cache)}" $(BIN)/dvc repro $(REPRO_ARGS)

test: venv
	$(BIN)/python -m pytest -q $(PYTEST_ARGS)

bench: venv
	$(BIN)/python -m benchmarks $(BENCH_ARGS)

# Style, the layer contract (.importlinter: core < operations < flows < CLI) and the type check
# of the core library ([tool.mypy] in pyproject.toml).
lint: venv
	$(BIN)/ruff check prlp flows tests benchmarks
	$(BIN)/ruff format --check prlp flows tests benchmarks
	$(BIN)/lint-imports
	$(BIN)/mypy

format: venv
	$(BIN)/ruff check --fix prlp flows tests benchmarks
	$(BIN)/ruff format prlp flows tests benchmarks

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .prlp
