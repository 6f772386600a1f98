# Quick start: `make run` (sets up .venv with what running needs, runs the main job) and `make test` (adds the test
# extra, runs `make lint`, then the tests).
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
RUN_STAMP := $(VENV)/.installed-run
STAMP := $(VENV)/.installed

.PHONY: run test lint clean

# The native plugin's sources too: pip install -e . rebuilds it when they change.
NATIVE_SOURCES := setup.py $(shell find native -name '*.cpp' -o -name '*.h' -o -name '*.i' -o -name CMakeLists.txt)

# The package and its dependencies alone: enough for `omm-axes run` and for scripts that import omm_axes.
$(RUN_STAMP): pyproject.toml $(NATIVE_SOURCES)
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --upgrade pip
	$(VENV)/bin/python -m pip install --quiet -e .
	touch $(RUN_STAMP)

# Everything: the test extra (pytest, ruff, mypy) with plots, sweeps and validation.
$(STAMP): $(RUN_STAMP)
	$(VENV)/bin/python -m pip install --quiet -e '.[test]'
	$(VENV)/bin/python -m omm_axes.openmm.native  # one line: the native plugin built, or why not
	touch $(STAMP)

run: $(RUN_STAMP)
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
