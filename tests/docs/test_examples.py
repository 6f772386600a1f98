"""Every example of the documentation runs: the scripts and shell commands in docs/examples, in a fresh folder.

Each runs on a tiny system for a few steps, on the CPU or Reference platform as the example names it; what
each one prints is checked against what its page says it shows.
"""

from __future__ import annotations

import ast
import os
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "docs" / "examples"


def _run(command: list[str], folder: Path, timeout: float = 120) -> str:
    environment = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    environment.pop("MAKEFLAGS", None)
    done = subprocess.run(command, cwd=folder, capture_output=True, text=True, timeout=timeout, env=environment)
    assert done.returncode == 0, done.stdout + done.stderr
    return done.stdout


def _script(name: str, folder: Path) -> str:
    shutil.copy(EXAMPLES / name, folder / name)
    return _run([sys.executable, name], folder)


def test_every_example_is_shown_on_a_page():
    pages = "".join(path.read_text() for path in (ROOT / "docs").rglob("*.md") if "_generated" not in path.parts)
    for example in sorted(EXAMPLES.iterdir()):
        assert f"examples/{example.name}" in pages, f"{example.name} is on no page"


def test_switching_an_openmm_script(tmp_path):
    printed = _script("switch_openmm_script.py", tmp_path)
    # The axes stay orthonormal to round-off after the correction, and the run wrote its reporters' files.
    diagnostics = ast.literal_eval(printed.strip().splitlines()[-1])  # a dict of floats, ints and strings
    assert diagnostics["steps"] == 100 and diagnostics["max_constraint_deviation"] < 1e-12
    assert (tmp_path / "traj.dcd").stat().st_size > 0 and len((tmp_path / "log.csv").read_text().splitlines()) == 11


def test_rigid_water_in_nvt_then_npt(tmp_path):
    printed = _script("water_nvt_npt.py", tmp_path)
    # 50 NPT steps with the barostat every 25 steps: two volume moves attempted.
    assert re.search(r"NPT volume [0-9.]+ nm\^3; 2(\.0)? barostat moves attempted", printed), printed


def test_your_own_system_from_the_command_line(tmp_path):
    shutil.copy(EXAMPLES / "own_system.py", tmp_path)
    printed = _run(["bash", "-e", str(EXAMPLES / "own_system.sh")], tmp_path)
    for name in ("system.xml", "state0.xml", "trajectory.dcd", "energies.csv", "summary.json", "topology.pdb"):
        assert name in printed.split(), name
    assert "splitting (lagrangian), dt = 2.0 fs, 40 steps" in printed


def test_a_sweep_from_the_command_line(tmp_path):
    printed = _run(["bash", "-e", str(EXAMPLES / "sweep.sh")], tmp_path)
    rows = printed.strip().splitlines()[-4:]
    assert [row.split(",")[0] for row in rows] == [
        f"{name}-n16-dt{dt}fs-seed0" for name in ("paper", "splitting") for dt in ("1", "2.1")
    ]


@pytest.mark.slow
def test_a_sweep_on_a_dask_cluster(tmp_path):
    pytest.importorskip("distributed")
    printed = _script("sweep_cluster.py", tmp_path)
    rows = printed.strip().splitlines()
    assert len(rows) == 4 and all("relative energy range" in row for row in rows), printed


def test_analysing_the_dcd(tmp_path):
    printed = _script("analysis.py", tmp_path)
    found = re.search(r"(\d+) frames; largest geometry deviation (\S+) nm, axes (\S+)", printed)
    frames, geometry, axes = found.groups()
    # 100 steps with a frame every 5: 20 frames (DCDReporter writes none at step 0); DCD stores single precision,
    # so rigid molecules read back rigid to ~1e-6 of their size, not to round-off.
    assert int(frames) == 20 and float(geometry) < 1e-5 and float(axes) < 1e-4


def test_the_quick_start_commands_are_the_makefile_targets():
    commands = [line.split("#")[0].split() for line in (EXAMPLES / "make_commands.sh").read_text().splitlines()]
    assert commands == [["make", "run"], ["make", "test"]]
    if shutil.which("make") is None:
        pytest.skip("make is not installed")
    for _, target in commands:  # -n: print what would run, -B: as from scratch
        _run(["make", "--no-print-directory", "-n", "-B", target], ROOT)


def test_the_pip_commands_name_extras_that_exist():
    extras = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"])
    named = re.findall(r"\.\[(\w+)\]", (EXAMPLES / "pip_install.sh").read_text())
    table = re.findall(r"^\| `(\w+)` \|", (ROOT / "docs" / "installation.md").read_text(), re.M)
    assert named and set(named) <= extras and set(table) == extras


def test_the_highlighted_line_is_the_swap():
    lines = (EXAMPLES / "switch_openmm_script.py").read_text().splitlines()
    for page in ("quickstart.md", "tutorials/switching.md"):
        number = int(re.search(r":emphasize-lines: (\d+)", (ROOT / "docs" / page).read_text()).group(1))
        assert "omm_axes.AxisIntegrator(" in lines[number - 1], page
