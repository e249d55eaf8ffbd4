# bayespelvis: `make run` (set up + main job), `make test` (set up + test suite).
# A Python >= 3.12 is found by .ci/find-python (pyenv versions first), so a fresh machine needs nothing by hand.
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
OUT ?= out
export OPENBLAS_NUM_THREADS ?= 1
export MPLBACKEND ?= Agg

.PHONY: setup run test test-slow sbc bench lint format clean

$(STAMP): pyproject.toml
	@test -x $(PY) || { p=$$(.ci/find-python) && echo "creating $(VENV) with $$p" && $$p -m venv $(VENV); }
	$(PY) -m pip install --quiet --disable-pip-version-check --upgrade pip
	$(PY) -m pip install --quiet --disable-pip-version-check -e '.[dev]'
	@touch $(STAMP)

setup: $(STAMP)

run: $(STAMP)
	$(VENV)/bin/bayespelvis demo --case 7 --out $(OUT)

test: $(STAMP)
	$(PY) -m pytest -q

test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow

sbc: $(STAMP)
	$(PY) analysis/bayes_sbc.py --replications 100 --workers 2 --out $(OUT)/sbc

bench: $(STAMP)
	$(PY) -m pytest -q tests/benchmarks --benchmark-enable --benchmark-warmup=on --benchmark-columns=min,median,max,rounds

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy

format: $(STAMP)
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache .mypy_cache .ruff_cache .benchmarks
