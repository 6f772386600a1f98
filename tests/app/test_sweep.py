"""``omm-axes sweep``: tasks on a 2-worker LocalCluster, failures recorded, interrupted sweeps resumed."""

from __future__ import annotations

import csv
import json
import math
import sys

import pytest

from omm_axes.app.cli import main
from omm_axes.app.output import LOCK_FILE
from omm_axes.app.runs import run_propane
from omm_axes.app.sweep import (
    RESULT_FILE,
    TIMING_COLUMNS,
    IntegratorChoice,
    SweepSpec,
    load_spec,
    local_cluster,
    run_sweep,
    table_differences,
)

#: 16 molecules, Reference platform, two seeds: paper and Verlet at 2.1 fs (they run) and 30 fs (the paper
#: scheme blows up there, Verlet does not), and a variant whose cutoff exceeds half the 0.928 nm box (an error).
DESCRIPTION = """
integrators = ["paper", "verlet", {name = "too-long-cutoff", integrator = "paper", cutoff = 1.0}]
timesteps_fs = [2.1, 30.0]
molecules = [16]
seeds = [0, 1]
steps = 40
platform = "Reference"

[settings]
report_interval = 10
"""


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    """The sweep of DESCRIPTION run in this process, one task after another."""
    folder = tmp_path_factory.mktemp("sweep")
    (folder / "sweep.toml").write_text(DESCRIPTION)
    run_sweep(load_spec(folder / "sweep.toml"), folder / "out", workers=0, plots=False)
    return folder


def _rows(folder):
    return {row["task"]: row for row in json.loads((folder / "sweep.json").read_text())["rows"]}


def test_two_workers_record_the_failures_and_an_interrupted_sweep_resumes_with_the_missing_tasks(serial, tmp_path):
    spec = load_spec(serial / "sweep.toml")

    def interrupt_after_one(done, total, failed):
        if done >= 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt, match="rerun the sweep into it"):
        run_sweep(spec, tmp_path / "out", workers=2, progress=interrupt_after_one)
    tasks = tmp_path / "out" / "tasks"
    done = sorted(p.name for p in tasks.iterdir() if ".partial-" not in p.name)
    # the tasks running when it stopped may still finish (one per worker), the queued ones do not start
    assert 1 <= len(done) < 12
    # a task stopped halfway by a killed worker: an in-progress folder whose lock is free
    (tasks / "verlet-n16-dt30fs-seed0.partial-killed").mkdir()
    (tasks / "verlet-n16-dt30fs-seed0.partial-killed" / LOCK_FILE).write_text("{}")
    stamps = {name: (tasks / name / RESULT_FILE).stat().st_mtime_ns for name in done}
    with local_cluster(2) as address:  # resumed on a running cluster, as with a remote one
        assert main(["sweep", "--resume", "--scheduler", address, "--output", str(tmp_path / "out")]) == 0

    result = json.loads((tmp_path / "out" / "sweep.json").read_text())
    assert (result["workers"], result["scheduler"], result["tasks"], result["failed"]) == (2, address, 12, 6)
    assert sorted(result["reused"]) == done
    assert sorted(result["ran"]) == sorted(set(_rows(serial / "out")) - set(done))
    assert {name: (tasks / name / RESULT_FILE).stat().st_mtime_ns for name in done} == stamps  # not run again
    rows = _rows(tmp_path / "out")
    assert list(rows) == [
        f"{name}-n16-dt{dt}fs-seed{seed}"
        for name in ("paper", "verlet", "too-long-cutoff")
        for seed in (0, 1)
        for dt in ("2.1", "30")
    ]
    blow_up = rows["paper-n16-dt30fs-seed0"]
    assert blow_up["failed"] and blow_up["error_type"] == "AxisIntegrationError"
    assert "diverged" in blow_up["error"] and "\n" not in blow_up["error"]
    for dt in ("2.1", "30"):
        error = rows[f"too-long-cutoff-n16-dt{dt}fs-seed1"]
        assert error["failed"] and "exceeds half the box edge" in error["error"]
    for key in ("paper-n16-dt2.1fs-seed0", "verlet-n16-dt2.1fs-seed0", "verlet-n16-dt30fs-seed0"):
        assert not rows[key]["failed"] and math.isfinite(rows[key]["rel_energy_range"])
        other_seed = rows[key.replace("seed0", "seed1")]
        assert other_seed["energy_mean"] != rows[key]["energy_mean"]  # another start
    # the table of the workers, interrupted and resumed, is the serial one apart from the measured times
    assert table_differences(result["rows"], list(_rows(serial / "out").values())) == []
    assert set(TIMING_COLUMNS) <= set(result["rows"][0])

    # every task wrote into its own folder only, renamed when done; no in-progress folder is left
    assert sorted(p.name for p in tasks.iterdir()) == sorted(rows)
    assert sorted(p.name for p in (tasks / "paper-n16-dt2.1fs-seed0").iterdir()) == ["result.json", "run"]
    assert (tasks / "paper-n16-dt2.1fs-seed0" / "run" / "energies.csv").read_text().count("\n") == 6  # 0..40 by 10
    assert sorted(p.name for p in (tasks / "paper-n16-dt30fs-seed0").iterdir()) == ["result.json"]
    with open(tmp_path / "out" / "sweep.csv", newline="") as stream:
        table = list(csv.DictReader(stream))
    assert [row["task"] for row in table] == list(rows)
    assert float(table[0]["rel_energy_range"]) == rows["paper-n16-dt2.1fs-seed0"]["rel_energy_range"]
    assert (tmp_path / "out" / "sweep_energy.png").stat().st_size > 1000


def test_a_task_measures_what_the_run_measures(serial):
    (task,) = [task for task in load_spec(serial / "sweep.toml").tasks() if task.key == "verlet-n16-dt2.1fs-seed0"]
    settings = task.settings
    direct = run_propane(settings)
    row = _rows(serial / "out")["verlet-n16-dt2.1fs-seed0"]
    assert row["rel_energy_range"] == direct.statistics["energy_variation_percent"] / 100
    assert row["max_constraint_error"] == direct.diagnostics["max_constraint_deviation"]
    assert row["temperature_final"] == direct.extra["temperature_final"]


def test_rerunning_into_a_folder_runs_nothing_and_refuses_other_settings(serial, capsys):
    out = serial / "out"
    spec = load_spec(serial / "sweep.toml")
    again = run_sweep(spec, out, workers=0, plots=False)
    assert again.ran == [] and len(again.reused) == 12
    assert table_differences(again.rows, list(_rows(out).values())) == []
    assert main(["sweep", str(serial / "sweep.toml"), "--steps", "50", "--output", str(out)]) == 2
    error = capsys.readouterr().err.strip()
    assert error.startswith("omm-axes sweep: error: ") and "steps 40 there, 50 here" in error
    assert "\n" not in error


def test_descriptions_are_checked_before_anything_runs(tmp_path, capsys):
    cases = [
        (["--molecules", "20"], "a BCC propane box holds 2*cells^3 molecules, not 20"),
        (["--integrators", "rk7"], "unknown integrator 'rk7'"),
        (["--platform", "Metal"], "unknown platform 'Metal'"),
        (["--timesteps", "-1"], "--timestep must be positive"),
        (["--workers", "2", "--scheduler", "tcp://127.0.0.1:9"], "--workers sizes a local cluster"),
        (["--timesteps", "2.1", "2.1"], "task paper-n16-dt2.1fs-seed0 comes twice"),
    ]
    for arguments, message in cases:
        assert main(["sweep", *arguments, "--output", str(tmp_path / "out")]) == 2
        assert message in capsys.readouterr().err
    (tmp_path / "bad.toml").write_text('integrators = ["paper"]\nsteps = 10\ncutof = 0.8\n')
    assert main(["sweep", str(tmp_path / "bad.toml"), "--output", str(tmp_path / "out")]) == 2
    assert "unknown key cutof" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    assert main(["sweep", "--steps", "10", "--output", str(tmp_path / "other")]) == 2
    assert "holds no sweep" in capsys.readouterr().err


def test_a_description_in_json_with_time_and_variants():
    spec = SweepSpec.from_mapping(
        {
            "integrators": [
                {"name": "rk4-uncorrected", "integrator": "rk4", "correction": "none"},  # TOML has no null
                {"name": "verlet-loose", "integrator": "verlet", "constraint_tolerance": 1e-5},
            ],
            "timesteps_fs": [0.5, 2.0],
            "molecules": [16, 54],
            "time_ps": 0.1,
            "settings": {"switch_distance": 0},  # no switching
        }
    )
    tasks = spec.tasks()
    assert len(tasks) == 8
    loose = [task for task in tasks if task.integrator == "verlet-loose"]
    assert {task.settings.constraint_tolerance for task in loose} == {1e-5}
    assert {(task.molecules, task.settings.cells) for task in tasks} == {(16, 2), (54, 3)}
    assert {task.dt_fs: task.settings.steps for task in tasks} == {0.5: 200, 2.0: 50}  # equal simulated time
    assert {task.settings.switch_distance for task in tasks} == {None}
    assert {task.settings.correction for task in tasks if task.integrator == "rk4-uncorrected"} == {None}
    assert SweepSpec.from_mapping(json.loads(json.dumps(spec.to_json()))) == spec
    assert spec.integrators[1] == IntegratorChoice.parse(spec.to_json()["integrators"][1])


def test_without_distributed_the_command_says_what_to_install(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed raises ImportError
    assert (
        main(["sweep", "--integrators", "paper", "--timesteps", "2.1", "--steps", "10", "--output", str(tmp_path)])
        == 2
    )
    assert "pip install 'omm_axes[sweeps]'" in capsys.readouterr().err
