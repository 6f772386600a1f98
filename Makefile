# Quick start: `make run` (sets up .venv, runs the main job) and `make test` (sets up .venv, runs `make lint`, then the tests).
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
STAMP := $(VENV)/.installed

.PHONY: run test lint clean

# The native plugin's sources too: pip install -e . rebuilds it when they change.
NATIVE_SOURCES := setup.py $(shell find native -name '*.cpp' -o -name '*.h' -o -name '*.i' -o -name CMakeLists.txt)

$(STAMP): pyproject.toml $(NATIVE_SOURCES)
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --upgrade pip
	$(VENV)/bin/python -m pip install --quiet -e '.[test]'
	$(VENV)/bin/python -m omm_axes.openmm.native  # one line: the native plugin built, or why not
	touch $(STAMP)

run: $(STAMP)
	$(VENV)/bin/omm-axes run

LINTED := omm_axes tests validation

test: lint
	$(VENV)/bin/python -m pytest -q

lint: $(STAMP)
	$(VENV)/bin/ruff check $(LINTED)
	$(VENV)/bin/ruff format --check $(LINTED)
	$(VENV)/bin/mypy  # the files of [tool.mypy] in pyproject.toml

clean:
	rm -rf $(VENV) build *.egg-info
