# Quick start: `make demo` and `make test`. Both install into .venv first (idempotent).
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
PIP    := $(PY) -m pip
STAMP  := $(VENV)/.installed

.PHONY: install demo test test-fast bench lint format clean install-rllib test-rllib bench-rllib docs dist typecheck check-package

$(PY):
	$(PYTHON) -m venv $(VENV)

# torch is pinned and installed first: 2.13.0 is the CPU build on these machines, so
# stable-baselines3 never pulls a multi-GB CUDA build.
$(STAMP): pyproject.toml | $(PY)
	$(PIP) install -q --upgrade pip
	$(PIP) install -q torch==2.13.0
	$(PIP) install -q -e ".[all]"
	touch $(STAMP)

install: $(STAMP)

demo: install
	$(VENV)/bin/swarm-envs demo

# Two pytest workers on two cores: one BLAS thread each (oversubscribed OpenBLAS made
# a 3030×50 QR 100× slower under -n 2).
TEST_ENV := OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1

# The type check, the whole suite (wheel, docs build and notebooks included), then the
# RLlib path in its own venv (ray pins an older gymnasium).
test: install install-rllib
	$(VENV)/bin/mypy
	$(TEST_ENV) $(PY) -m pytest -q -n 2 --durations=15
	$(TEST_ENV) $(RLLIB_PY) -m pytest -q tests_rllib -p no:cacheprovider --durations=5

test-fast: install
	$(TEST_ENV) $(PY) -m pytest -q -n 2 -m "not slow"

bench: install
	$(PY) benchmarks/bench_core.py
	@for f in benchmarks/bench_*.py; do [ "$$f" = benchmarks/bench_core.py ] || $(PY) $$f; done

lint: install
	$(VENV)/bin/ruff format --check src tests tests_rllib benchmarks baselines
	$(VENV)/bin/ruff check src tests tests_rllib benchmarks baselines

format: install
	$(VENV)/bin/ruff format src tests tests_rllib benchmarks baselines
	$(VENV)/bin/ruff check --fix src tests tests_rllib benchmarks baselines

# RLlib in a second venv: ray[rllib] pins an older gymnasium than the main install
# (ray 2.61: gymnasium 1.2.2). Its tests live in tests_rllib/, which the main venv's
# pytest does not collect. Install measured at 93 s on the loaded 2-core machine.
RLLIB_VENV  := .venv-rllib
RLLIB_PY    := $(RLLIB_VENV)/bin/python
RLLIB_STAMP := $(RLLIB_VENV)/.installed

$(RLLIB_STAMP): pyproject.toml
	$(PYTHON) -m venv $(RLLIB_VENV)
	$(RLLIB_PY) -m pip install -q --upgrade pip
	$(RLLIB_PY) -m pip install -q torch==2.13.0
	$(RLLIB_PY) -m pip install -q -e ".[rllib]" "pytest>=7"
	touch $(RLLIB_STAMP)

install-rllib: $(RLLIB_STAMP)

test-rllib: install-rllib
	$(TEST_ENV) $(RLLIB_PY) -m pytest -q tests_rllib -p no:cacheprovider --durations=5

bench-rllib: install-rllib
	$(RLLIB_PY) benchmarks/bench_rllib.py

# The documentation site, offline, with warnings as errors and nitpicky references
# (docs/_build/html/index.html). SWARM_ENVS_DOCS_EXECUTE=1 also executes the
# notebooks at small size so that their figures appear.
docs: install
	$(TEST_ENV) $(PY) -m sphinx -b html -n -W --keep-going docs docs/_build/html

# The sdist and wheel in dist/, checked as PyPI would check them.
dist: install
	rm -rf dist
	$(PY) -m build --outdir dist .
	$(PY) -m twine check --strict dist/*

# The static type check of src/ (configured in pyproject.toml).
typecheck: install
	$(VENV)/bin/mypy

# For `make test`: the type check (the wheel, the throwaway venv and the docs build
# are tests/test_packaging.py, run by pytest).
check-package: typecheck

clean:
	rm -rf $(VENV) $(RLLIB_VENV) build dist *.egg-info src/*.egg-info .pytest_cache runs docs/_build docs/_generated
