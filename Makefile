# jaxtele: two commands on a fresh machine.
#   make demo   create .venv, install jaxtele, run the main job on embedded defaults
#   make test   install the test extra into the same venv and run the test suite
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
PIP := $(BIN)/python -m pip

.PHONY: demo test test-slow install install-test lint bench clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(PIP) install -q --upgrade pip

$(VENV)/.installed: $(BIN)/python pyproject.toml
	$(PIP) install -q -e .
	touch $@

$(VENV)/.installed-test: $(VENV)/.installed pyproject.toml
	$(PIP) install -q -e ".[test]"
	touch $@

install: $(VENV)/.installed
install-test: $(VENV)/.installed-test

demo: install
	$(BIN)/jaxtele demo

test: install-test
	$(BIN)/python -m pytest -q

test-slow: install-test
	$(BIN)/python -m pytest -q -m slow

lint: install-test
	$(BIN)/ruff check jaxtele sim tuning tests benchmarks

bench: install-test
	$(BIN)/python benchmarks/kinematics.py
	$(BIN)/python benchmarks/ik.py
	$(BIN)/python benchmarks/dmp.py

clean:
	rm -rf $(VENV) build *.egg-info
