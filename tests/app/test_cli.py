"""The command line: output, files, and one-line errors with a non-zero status."""

from __future__ import annotations

import json
import re

import pytest

from omm_axes.app.cli import main
from omm_axes.app.runs import OUTPUT_FILES


def test_run_end_to_end_on_16_molecules(tmp_path, capsys):
    folder = tmp_path / "run"
    status = main(
        ["run", "--platform", "Reference", "--steps", "30", "--report-interval", "10", "--output", str(folder)]
    )
    assert status == 0
    printed = capsys.readouterr().out
    assert "16 molecules" in printed and "max |u_i.u_j - delta_ij| stored" in printed
    assert sorted(p.name for p in folder.iterdir()) == sorted(OUTPUT_FILES)
    assert json.loads((folder / "summary.json").read_text())["settings"]["steps"] == 30


@pytest.mark.parametrize(
    "arguments, message",
    [
        (["--platform", "Metal"], "unknown platform 'Metal'"),
        (["--platform", "Reference", "--cutoff", "1.2"], "exceeds half the box edge"),
        (["--method-typo"], "unrecognized arguments"),
        (["--integrator", "rk7"], "unknown integrator 'rk7'"),
        (["--platform", "Reference", "--image-sum"], "--image-sum is a numpy-platform option"),
        (["--platform", "Reference", "--start-timestep", "0.3"], "--start-timestep is a numpy-platform option"),
        (["--cutoff", "1.0"], "--cutoff 1.0 nm exceeds half the box edge (0.928 nm)"),
        (["--cutoff", "1.0"], "or --image-sum on the numpy platform"),
        (["--switch-distance", "0.95"], "--switch-distance 0.95 nm must lie below --cutoff 0.9 nm"),
        (["--platform", "Reference", "--switch-distance", "0.95"], "--switch-distance 0.95 nm"),
        (["--density", "0"], "--density must be positive"),
        (["--timestep", "-1"], "--timestep must be positive"),
        (["--temperature", "-5"], "--temperature must not be negative"),
    ],
)
def test_bad_options_get_one_line_errors(arguments, message, capsys):
    assert main(["run", "--steps", "5", *arguments]) == 2
    error = capsys.readouterr().err.strip()
    assert message in error and "\n" not in error and "Traceback" not in error
    # The command line's flags, not the Python API's argument names (image_sum=True, number_density).
    assert not re.search(r"[a-z]_[a-z]", error), error


def test_paper_figures_are_printed_for_the_paper_protocol_only(capsys):
    assert main(["run"]) == 0
    printed = capsys.readouterr().out
    assert "(paper: 1e-08 %)" in printed and "(paper: 1e-13)" in printed
    assert main(["run", "--steps", "100"]) == 0
    assert "paper:" not in capsys.readouterr().out


def test_zero_steps_and_unwritable_output(tmp_path, capsys):
    assert main(["run", "--steps", "0"]) == 2
    assert "--steps: must be at least 1, got 0" in capsys.readouterr().err
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    assert main(["run", "--steps", "5", "--output", str(blocker / "run")]) == 2
    assert "cannot create output folder" in capsys.readouterr().err
    assert not (blocker.parent / "run").exists()
