"""The command line: output, files, and one-line errors with a non-zero status."""

from __future__ import annotations

import json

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
    ],
)
def test_bad_options_get_one_line_errors(arguments, message, capsys):
    assert main(["run", "--steps", "5", *arguments]) == 2
    error = capsys.readouterr().err.strip()
    assert message in error and "\n" not in error and "Traceback" not in error


def test_zero_steps_and_unwritable_output(tmp_path, capsys):
    assert main(["run", "--steps", "0"]) == 2
    assert "--steps: must be at least 1, got 0" in capsys.readouterr().err
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    assert main(["run", "--steps", "5", "--output", str(blocker / "run")]) == 2
    assert "cannot create output folder" in capsys.readouterr().err
    assert not (blocker.parent / "run").exists()
