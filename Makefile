# dualspin: the two commands of the README.
#   make demo   create .venv, install dualspin, run `dualspin reproduce`
#   make test   install the test extras into .venv and run the whole suite
#   make docs   install the docs extras into .venv and build the site into docs/_build/html
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   ?= .venv
BIN    := $(VENV)/bin

.PHONY: demo test docs install install-test install-docs bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

install: $(BIN)/python
	$(BIN)/python -m pip install --quiet -e .

install-test: $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[test,dask]'

install-docs: $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[docs]'

demo: install
	$(BIN)/dualspin reproduce

test: install-test
	$(BIN)/python -m pytest -q

docs: install-docs
	MPLBACKEND=Agg $(BIN)/sphinx-build -W --keep-going -b html docs docs/_build/html

bench: install
	$(BIN)/python benchmarks/run_all.py

clean:
	rm -rf $(VENV) build src/*.egg-info .pytest_cache .hypothesis docs/_build docs/api/generated
