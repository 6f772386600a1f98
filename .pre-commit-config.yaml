# The same checks as `make lint`, run on commit: `pre-commit install` once, after `make test` has built .venv.
# Local hooks call the tools of .venv, so the versions are those pinned by the test extra and no hook
# repository has to be downloaded.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: .venv/bin/ruff check --force-exclude
        language: system
        types_or: [python, pyi]
        files: ^(omm_axes|tests|validation)/
      - id: ruff-format
        name: ruff format
        entry: .venv/bin/ruff format --force-exclude
        language: system
        types_or: [python, pyi]
        files: ^(omm_axes|tests|validation)/
      - id: mypy
        name: mypy (omm_axes/core)
        entry: .venv/bin/mypy omm_axes/core
        language: system
        pass_filenames: false
        files: ^omm_axes/
        types_or: [python, pyi]
