"""Output folders: unique temporary names, nothing of the user's deleted, checks before the run, taken names."""

from __future__ import annotations

import os

import pytest

from omm_axes.app.cli import main
from omm_axes.app.output import OutputFolder, check_output
from omm_axes.app.runs import OUTPUT_FILES, PropaneRun, run_propane

TINY = dict(cells=1, cutoff=0.45, switch_distance=0.3, steps=20, report_interval=10)


def test_a_users_folder_named_like_the_temporary_one_is_kept(tmp_path):
    mine = tmp_path / "run.partial"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    run_propane(PropaneRun(**TINY), tmp_path / "run")
    assert (mine / "notes.txt").read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run", "run.partial"]


def test_a_failed_run_removes_only_what_it_created(tmp_path):
    mine = tmp_path / "run.partial"
    mine.mkdir()

    def fail(done, total):
        raise FloatingPointError("stop")

    with pytest.raises(FloatingPointError):
        run_propane(PropaneRun(**TINY), tmp_path / "deeper" / "run", progress=fail)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.partial"]  # "deeper" was made by the run: gone


def test_a_second_run_into_the_same_folder_goes_beside_it(tmp_path):
    """Run B starts, run A starts and finishes into the folder while B runs; B must not touch A's folder."""
    folder = tmp_path / "run"
    seen = []

    def other_run(done, total):
        if done == 10:
            temporaries = [p for p in tmp_path.iterdir() if p.name.startswith("run.partial-")]
            seen.append(len(temporaries))
            run_propane(PropaneRun(**TINY, seed=1), folder)
            seen.append(len([p for p in tmp_path.iterdir() if p.name.startswith("run.partial-")]))

    notices = []
    result = run_propane(PropaneRun(**TINY), folder, progress=other_run, notify=notices.append)
    assert seen == [1, 1]  # A wrote into its own temporary folder beside B's
    assert result.folder == tmp_path / "run.1"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run", "run.1"]
    assert '"seed": 1' in (folder / "summary.json").read_text()  # A's results, untouched
    assert '"seed": 0' in (tmp_path / "run.1" / "summary.json").read_text()
    assert notices == [f"{folder} was taken by another run meanwhile; this run's results are in {tmp_path / 'run.1'}"]


def test_the_command_line_says_where_the_results_went(tmp_path, capsys, monkeypatch):
    folder = tmp_path / "run"
    original = OutputFolder.finish

    def taken_meanwhile(self, internal=()):
        folder.mkdir()
        (folder / "other").write_text("")
        return original(self, internal)

    monkeypatch.setattr(OutputFolder, "finish", taken_meanwhile)
    arguments = ["--cells", "1", "--cutoff", "0.45", "--switch-distance", "0.3", "--steps", "10"]
    assert main(["run", *arguments, "--output", str(folder)]) == 0
    captured = capsys.readouterr()
    assert captured.err.strip() == (
        f"omm-axes run: {folder} was taken by another run meanwhile; this run's results are in {folder}.1"
    )
    assert f"wrote {folder}.1/" in captured.out
    assert sorted(p.name for p in (tmp_path / "run.1").iterdir()) == sorted(OUTPUT_FILES)


def test_an_existing_empty_folder_is_taken(tmp_path):
    (tmp_path / "run").mkdir()
    result = run_propane(PropaneRun(**TINY), tmp_path / "run")
    assert result.folder == tmp_path / "run"
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == sorted(OUTPUT_FILES)


def _blocked_parent(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    return blocker / "run", f"cannot create output folder {blocker / 'run'}: {blocker} is a file, not a folder"


@pytest.mark.parametrize(
    "make, message",
    [
        (_blocked_parent, None),
        (lambda t: (t / "x").write_text("") or t / "x", "is a file, not a folder; choose another --output"),
        (lambda t: (t / "x").mkdir() or (t / "x" / "y").write_text("") or t / "x", "exists and is not empty"),
    ],
)
def test_unusable_outputs_are_refused_before_the_run(tmp_path, capsys, make, message):
    made = make(tmp_path)
    if isinstance(made, tuple):
        made, message = made
    before = sorted(p.name for p in tmp_path.rglob("*"))
    assert main(["run", "--steps", "5", "--output", str(made)]) == 2
    error = capsys.readouterr().err.strip()
    assert message in error and "\n" not in error and "Errno" not in error and str(made) in error
    assert sorted(p.name for p in tmp_path.rglob("*")) == before


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write anywhere")
def test_an_empty_folder_under_a_read_only_parent_is_refused_by_name(tmp_path, capsys):
    parent = tmp_path / "parent"
    (parent / "run").mkdir(parents=True)
    parent.chmod(0o555)
    try:
        assert main(["run", "--steps", "5", "--output", str(parent / "run")]) == 2
        error = capsys.readouterr().err.strip()
    finally:
        parent.chmod(0o755)
    assert error == (
        f"omm-axes run: error: cannot write in {parent}: the run writes beside run under a temporary name and "
        "renames it when complete; choose an --output in a folder you may write to"
    )


def test_check_output_creates_nothing(tmp_path):
    check_output(tmp_path / "a" / "b" / "run")
    assert list(tmp_path.iterdir()) == []


def test_a_failed_final_rename_keeps_the_results_and_names_them(tmp_path, monkeypatch):
    import errno

    import omm_axes.app.output as output

    def busy(source, target):
        raise OSError(errno.EBUSY, "Device or resource busy")

    monkeypatch.setattr(output.os, "rename", busy)
    notices = []
    result = run_propane(PropaneRun(**TINY), tmp_path / "run", notify=notices.append)
    monkeypatch.undo()
    assert result.folder.name.startswith("run.partial-")
    assert sorted(p.name for p in result.folder.iterdir()) == sorted(OUTPUT_FILES)
    assert notices == [f"could not rename {result.folder} to {tmp_path / 'run'}; the results are in {result.folder}"]
