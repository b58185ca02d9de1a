# dualspin: the two commands of the README.
#   make demo   create .venv, install dualspin, compile its numba code once (python -m dualspin.warm),
#               run `dualspin reproduce`
#   make test   install the test extras into .venv and run the whole suite (in parallel: pytest-xdist)
#   make quick  the same without the tests marked slow (a developer's run; `make test` runs them all)
#   make bench  run every benchmark and the baselines, writing benchmarks/results.json
#   make docs   install the docs extras into .venv and build the site into docs/_build/html
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   ?= .venv
BIN    := $(VENV)/bin

.PHONY: demo test quick docs install install-test install-docs bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

install: $(BIN)/python
	$(BIN)/python -m pip install --quiet -e .

# The test extras are installed again only when pyproject.toml changes (the install is editable: the
# sources are read in place): pip's check of an installed venv alone took 5 s of every `make test`.
$(VENV)/.installed-test: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[test,dask]'
	touch $@

install-test: $(VENV)/.installed-test

install-docs: $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[docs]'

demo: install
	$(BIN)/python -m dualspin.warm
	$(BIN)/dualspin reproduce

# -n: one worker per core (TEST_WORKERS=0 runs in this process); loadgroup keeps a module's tests on one
# worker (tests/conftest.py), --no-loadscope-reorder keeps conftest's longest-first order. Bytecode is
# written (__pycache__, ignored by git) even where PYTHONDONTWRITEBYTECODE is set: else every one of the
# suite's ~150 `dualspin` processes and each worker compiles the package and the tests again.
TEST_WORKERS ?= auto
XDIST := -n $(TEST_WORKERS) --dist loadgroup --no-loadscope-reorder

test: install-test
	env -u PYTHONDONTWRITEBYTECODE $(BIN)/python -m pytest -q $(XDIST)

quick: install-test
	env -u PYTHONDONTWRITEBYTECODE $(BIN)/python -m pytest -q $(XDIST) -m "not slow"

docs: install-docs
	MPLBACKEND=Agg $(BIN)/sphinx-build -W --keep-going -b html docs docs/_build/html

bench: install
	$(BIN)/python benchmarks/run_all.py

clean:
	rm -rf $(VENV) build src/*.egg-info .pytest_cache .hypothesis docs/_build docs/api/generated
