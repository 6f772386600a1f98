"""The two commands of the quick start: `make run` installs what running needs, `make test` everything."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _dry_run(target: str) -> list[str]:
    """The commands `make` would run for ``target`` from scratch (-B: everything out of date; -n: print only)."""
    if shutil.which("make") is None:
        pytest.skip("make is not installed")
    environment = {key: value for key, value in os.environ.items() if key not in ("MAKEFLAGS", "MAKELEVEL", "MFLAGS")}
    printed = subprocess.run(
        ["make", "--no-print-directory", "-n", "-B", target],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
        env=environment,
    )
    return printed.stdout.splitlines()


def test_make_run_installs_only_what_running_needs():
    installs = [line for line in _dry_run("run") if "pip install" in line and "--upgrade pip" not in line]
    assert installs and all(line.rstrip().endswith(" -e .") for line in installs), installs
    assert _dry_run("run")[-1].endswith("omm-axes run")


def test_make_test_installs_the_test_extra_and_lints_first():
    commands = _dry_run("test")
    assert any("pip install" in line and ".[test]" in line for line in commands)
    assert commands[-1].endswith("pytest -q")
    assert any("ruff check" in line for line in commands) and any("bin/mypy" in line for line in commands)


def test_readme_quick_start_is_two_commands_and_says_how_to_use_the_package():
    readme = (ROOT / "README.md").read_text()
    quick_start = readme.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    block = re.search(r"```sh\n(.*?)```", quick_start, re.S).group(1)
    assert [line.split("#")[0].strip() for line in block.strip().splitlines()] == ["make run", "make test"]
    assert "source .venv/bin/activate" in quick_start and "pip install ." in quick_start


def test_ci_runs_make_test():
    assert "make test" in (ROOT / ".ci" / "run").read_text()
