# The two commands of the README: `make demo` and `make test`. Both create .venv when missing.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
# Re-install when the packaging or the set of plugin packages changes (an editable install maps
# top-level packages when it is made).
STAMP := $(VENV)/.granflow-installed
PLUGIN_PACKAGES := $(wildcard plugins/*/__init__.py)

.PHONY: install demo test test-slow test-portable lint format bench clean

# The scenes whose kernels an install compiles ahead of time (`granflow compile`), so that the
# first `granflow reproduce` or `granflow simulate examples/mn01.toml` does not wait for numba,
# and builds as extension modules, so that their runs start without importing numba
# (plugins/granflow_dem/ahead.py; docs/performance.md, "Start-up"):
# the embedded preset's effect set, with the contact stress measured as the reproduction runs it,
# and the benchmark scene's (docs/performance.md).
COMPILE_SCENES := granflow/presets/mn01_paper.toml examples/mn01.toml

$(STAMP): pyproject.toml $(PLUGIN_PACKAGES)
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[test]"
	$(VENV)/bin/granflow compile $(COMPILE_SCENES)
	@touch $@

install: $(STAMP)

# The full reproduction took 80-117 s on 2 cores here on 2026-12-17 (93-117 s at 17:51-17:58 UTC,
# 108.8 s at 19:40, 80.5 s at 22:20, 81.2 s at 22:55), and 73.3 s on 2026-12-18 at 00:01 with the
# Verlet skin's new default of 0.1 sigma, and 69.7 s at 04:03 (the simulation 58.7 s); 59-100 s
# of it the simulation (README). `granflow
# reproduce --quick` is the short version.
demo: $(STAMP)
	$(VENV)/bin/granflow $(DEMO_ARGS) reproduce -o results

# The fast tier on every core (pytest-xdist): a scope per worker at a time, a test file or the
# files that share kernel variants (tests/conftest.py), costliest first; the kernel cache is
# safe to share between workers (docs/performance.md, "The test suite's compiles").
TEST_WORKERS ?= auto
XDIST := -n $(TEST_WORKERS) --dist loadgroup --no-loadscope-reorder

test: $(STAMP)
	$(VENV)/bin/ruff check granflow plugins tests benchmarks examples
	$(PY) -m pytest $(XDIST)

test-slow: $(STAMP)
	$(PY) -m pytest $(XDIST) -m slow

# The fast tier as another x86_64 machine would run it: numba compiling for a generic x86-64
# CPU (no AVX) into empty caches, and OpenBLAS's kernels of another CPU (no FMA), so that a
# test whose outcome depends on the CPU or the BLAS fails here (README, "The test tiers").
test-portable: $(STAMP)
	@cache=$$(mktemp -d) && trap 'rm -rf "$$cache"' EXIT && \
	mkdir "$$cache/kernels" "$$cache/numba" && \
	NUMBA_CPU_NAME=generic OPENBLAS_CORETYPE=Sandybridge \
	GRANFLOW_KERNEL_CACHE="$$cache/kernels" NUMBA_CACHE_DIR="$$cache/numba" \
	$(PY) -m pytest $(XDIST) -p no:cacheprovider

lint: $(STAMP)
	$(VENV)/bin/ruff check granflow plugins tests benchmarks examples
	$(VENV)/bin/ruff format --check granflow plugins tests benchmarks examples

format: $(STAMP)
	$(VENV)/bin/ruff format granflow plugins tests benchmarks examples
	$(VENV)/bin/ruff check --fix granflow plugins tests benchmarks examples

bench: $(STAMP)
	$(VENV)/bin/granflow bench -o results/bench

clean:
	rm -rf build dist *.egg-info .pytest_cache .ruff_cache
