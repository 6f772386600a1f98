"""Checkpoints and --resume: a run killed mid-way and resumed gives the files of an uninterrupted run."""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys
import time

import mdtraj
import numpy as np
import pytest

from omm_axes.app.cli import main
from omm_axes.app.runs import OUTPUT_FILES, PropaneRun, run_propane

TINY = ["--cells", "1", "--cutoff", "0.45", "--switch-distance", "0.3", "--report-interval", "20"]
DCD_HEADER = 276  # bytes of DCDFile's header for this topology; its title holds the time of writing


def _frames(path):
    data = path.read_bytes()
    return data[:180], data[DCD_HEADER:]  # header without the title's date; the frames


@pytest.fixture
def interrupt_at_checkpoint(monkeypatch):
    """Runs end with KeyboardInterrupt right after writing a checkpoint (``.undo()`` ends that)."""
    import omm_axes.app.runs as runs

    original = runs._save_checkpoint

    def interrupt_after_saving(*args):
        original(*args)
        raise KeyboardInterrupt

    monkeypatch.setattr(runs, "_save_checkpoint", interrupt_after_saving)
    return monkeypatch


def _kill_after_first_checkpoint(tmp_path, arguments):
    command = [sys.executable, "-m", "omm_axes.app.cli", "run", *arguments, "--output", str(tmp_path / "run")]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not list(tmp_path.glob("run.partial-*/checkpoint.npz")):
        assert process.poll() is None and time.monotonic() < deadline, "the run ended before its first checkpoint"
        time.sleep(0.005)
    process.send_signal(signal.SIGKILL)
    process.wait()
    (partial,) = tmp_path.glob("run.partial-*")
    first_line = process.stderr.readline().strip()
    assert (
        first_line
        == f"omm-axes run: writing into {partial}; if killed, continue with: omm-axes run --resume {partial} "
        f"(interrupted, it moves to {tmp_path / 'run'}.incomplete and says so)"
    )
    return partial


@pytest.mark.parametrize("platform, integrator", [("numpy", "paper"), ("Reference", "paper"), ("Reference", "verlet")])
def test_a_killed_run_resumed_is_bit_identical_to_an_uninterrupted_one(tmp_path, platform, integrator):
    arguments = [*TINY, "--platform", platform, "--integrator", integrator, "--steps", "1000"]
    partial = _kill_after_first_checkpoint(tmp_path, [*arguments, "--checkpoint-interval", "100"])
    assert not (tmp_path / "run").exists()
    rows_at_kill = (partial / "energies.csv").read_text().count("\n") - 1
    assert rows_at_kill < 51  # killed mid-way
    assert main(["run", "--resume", str(partial)]) == 0
    assert not partial.exists()
    assert main(["run", *arguments, "--output", str(tmp_path / "whole")]) == 0
    resumed, whole = tmp_path / "run", tmp_path / "whole"
    assert sorted(p.name for p in resumed.iterdir()) == sorted(OUTPUT_FILES)
    assert (resumed / "energies.csv").read_bytes() == (whole / "energies.csv").read_bytes()
    assert (resumed / "energies.csv").read_text().count("\n") == 52  # header + steps 0, 20, ..., 1000
    assert _frames(resumed / "trajectory.dcd") == _frames(whole / "trajectory.dcd")
    for name in ("topology.pdb", "system.xml", "state0.xml"):
        assert (resumed / name).read_bytes() == (whole / name).read_bytes()
    summary, reference = (json.loads((folder / "summary.json").read_text()) for folder in (resumed, whole))
    assert summary["resumed_at_steps"] and summary["resumed_at_steps"][0] % 100 == 0
    for key in ("energy_variation_percent", "max_constraint_deviation", "temperature_final"):
        assert summary[key] == reference[key]


def test_an_interrupted_run_keeps_its_folder_and_says_how_to_resume(tmp_path, capsys, interrupt_at_checkpoint):
    folder = tmp_path / "run"
    assert main(["run", *TINY, "--steps", "100", "--checkpoint-interval", "40", "--output", str(folder)]) == 130
    kept = tmp_path / "run.incomplete"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.incomplete"]
    error = capsys.readouterr().err.strip().splitlines()[-1]
    assert error == (
        f"omm-axes run: interrupted at step 40 of 100; the trajectory and energies to step 40 are kept in {kept}; "
        f"continue from its checkpoint at step 40 with: omm-axes run --resume {kept}"
    )
    summary = json.loads((kept / "summary.json").read_text())
    assert (summary["complete"], summary["stopped_at_step"], summary["checkpoint_step"]) == (False, 40, 40)
    assert summary["resume"] == f"omm-axes run --resume {kept}"
    interrupt_at_checkpoint.undo()
    assert main(["run", "--resume", str(kept)]) == 0
    assert not kept.exists()
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["resumed_at_steps"] == [40] and summary["complete"] is True


def _rows(folder):
    with open(folder / "energies.csv") as stream:
        return list(csv.DictReader(stream))


def _assert_whole_to_the_same_step(kept, stopped_at):
    """energies.csv and trajectory.dcd end at the same report, ``stopped_at``; the DCD reads back frame for frame."""
    rows = _rows(kept)
    assert int(rows[-1]["step"]) == stopped_at
    trajectory = mdtraj.load(str(kept / "trajectory.dcd"), top=str(kept / "topology.pdb"))
    assert trajectory.n_frames == len(rows)
    assert np.isfinite(trajectory.xyz).all()
    summary = json.loads((kept / "summary.json").read_text())
    assert summary["complete"] is False and summary["stopped_at_step"] == stopped_at
    return rows, trajectory


def test_an_interrupted_run_without_a_checkpoint_keeps_what_it_wrote(tmp_path, capsys, monkeypatch):
    # A reporter (the progress display) that raises KeyboardInterrupt at step 60, as Ctrl-C would there.
    import omm_axes.app.cli as cli

    def interrupt_at_60(stream):
        def show(done, total):
            if done == 60:
                raise KeyboardInterrupt

        return show

    monkeypatch.setattr(cli, "_progress_printer", interrupt_at_60)
    arguments = ["run", *TINY, "--report-interval", "10", "--steps", "100", "--output", str(tmp_path / "run")]
    assert main(arguments) == 130
    kept = tmp_path / "run.incomplete"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.incomplete"]
    error = capsys.readouterr().err.strip()
    assert error == (
        f"omm-axes run: interrupted at step 60 of 100; the trajectory and energies to step 60 are kept in {kept}; "
        "it saved no checkpoint to continue from (--checkpoint-interval N makes a run resumable)"
    )
    rows, _ = _assert_whole_to_the_same_step(kept, 60)
    assert [int(row["step"]) for row in rows] == list(range(0, 70, 10))
    assert json.loads((kept / "summary.json").read_text())["resume"] is None
    for name in ("topology.pdb", "system.xml", "state0.xml"):
        assert (kept / name).is_file()


def test_an_interruption_inside_a_report_cuts_both_files_to_the_last_whole_one(tmp_path, monkeypatch):
    # Ctrl-C after the row of step 30 was written but before its frame: both files end at step 20.
    from omm_axes.app.trajectory import TrajectoryWriter

    original, calls = TrajectoryWriter.write, []

    def write(self, positions, box=None):
        calls.append(1)
        if len(calls) == 4:
            raise KeyboardInterrupt
        original(self, positions, box)

    monkeypatch.setattr(TrajectoryWriter, "write", write)
    settings = PropaneRun(cells=1, cutoff=0.45, switch_distance=0.3, steps=100, report_interval=10)
    with pytest.raises(KeyboardInterrupt, match="at step 20 of 100"):
        run_propane(settings, tmp_path / "run")
    _assert_whole_to_the_same_step(tmp_path / "run.incomplete", 20)


@pytest.mark.parametrize(
    "signal_number, status, word", [(signal.SIGINT, 130, "interrupted"), (signal.SIGTERM, 143, "terminated")]
)
def test_a_run_sent_a_signal_keeps_what_it_wrote(tmp_path, signal_number, status, word):
    command = [sys.executable, "-m", "omm_axes.app.cli", "run", *TINY, "--report-interval", "10", "--steps", "1000000"]
    process = subprocess.Popen(
        [*command, "--output", str(tmp_path / "run")], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )
    deadline = time.monotonic() + 120
    while sum(1 for path in tmp_path.glob("run.partial-*/energies.csv") for _ in open(path)) < 6:
        assert process.poll() is None and time.monotonic() < deadline, "the run did not get going"
        time.sleep(0.01)
    process.send_signal(signal_number)
    assert process.wait(60) == status
    kept = tmp_path / "run.incomplete"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.incomplete"]
    summary = json.loads((kept / "summary.json").read_text())
    stopped = summary["stopped_at_step"]
    _assert_whole_to_the_same_step(kept, stopped)
    assert stopped >= 40 and summary["steps_requested"] == 1000000
    (line,) = process.stderr.read().strip().splitlines()
    assert line.startswith(f"omm-axes run: {word} at step {stopped} of 1000000; ") and str(kept) in line


def test_resume_errors_are_one_line(tmp_path, capsys):
    def fails(arguments, message):
        assert main(["run", *arguments]) == 2
        error = capsys.readouterr().err.strip()
        assert message in error and "\n" not in error, error

    fails(["--resume", str(tmp_path / "nowhere")], "no such folder; give the folder that the run named at its start")
    fails(["--resume", str(tmp_path)], "not an in-progress folder of omm-axes run (no run.json)")
    fails(["--resume", str(tmp_path), "--steps", "5", "--platform", "CPU"], "drop --platform, --steps")
    fails(["--steps", "50", "--checkpoint-interval", "25"], "--checkpoint-interval saves into the output folder")
    fails(
        [*TINY, "--checkpoint-interval", "30", "--output", str(tmp_path / "x")],
        "--checkpoint-interval 30 must be a positive multiple of --report-interval 20",
    )
    assert not (tmp_path / "x").exists()


@pytest.mark.usefixtures("interrupt_at_checkpoint")
def test_resume_before_the_first_checkpoint_is_refused_and_keeps_the_folder(tmp_path, capsys):
    settings = PropaneRun(
        cells=1, cutoff=0.45, switch_distance=0.3, steps=60, report_interval=20, checkpoint_interval=20
    )
    with pytest.raises(KeyboardInterrupt):
        run_propane(settings, tmp_path / "run")
    partial = tmp_path / "run.incomplete"
    (partial / "checkpoint.npz").unlink()  # as if killed before the first checkpoint
    assert main(["run", "--resume", str(partial)]) == 2
    assert "stopped before its first checkpoint; start it again and remove this folder" in capsys.readouterr().err
    assert partial.is_dir() and (partial / "energies.csv").is_file()


@pytest.mark.parametrize(
    "flags, named", [(["--form", "hamiltonian"], "--form"), (["--no-correction"], "--no-correction")]
)
def test_verlet_refuses_the_axis_integrators_options(flags, named, capsys):
    assert main(["run", "--platform", "Reference", "--integrator", "verlet", "--steps", "5", *flags]) == 2
    error = capsys.readouterr().err.strip()
    assert error == (
        f"omm-axes run: error: {named} apply to the principal-axis integrators, not to --integrator verlet: drop them"
    )
    with pytest.raises(ValueError, match=named):
        settings = {"form": "hamiltonian"} if named == "--form" else {"correction": None}
        PropaneRun(platform="Reference", integrator="verlet", **settings).validate()
