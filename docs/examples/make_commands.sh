make run    # creates .venv, installs the package and what running needs, runs 1000 steps of 16-molecule propane
make test   # adds the test extra (pytest, ruff, mypy, plots, sweeps, validation, docs), runs lint and type check, then the tests
