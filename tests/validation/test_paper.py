"""The paper-table reproduction runs (quick mode) and reports what the paper reports."""

from __future__ import annotations

import json

from omm_axes_validation.paper import BACKENDS, EQUAL_COST_STEP_FS, run_table

from omm_axes.app.cli import main


def test_quick_tables_have_the_requested_shape(tmp_path, capsys):
    assert main(["paper", "--quick", "--output", str(tmp_path)]) == 0
    report = json.loads((tmp_path / "paper.json").read_text())
    rows = report["tables"]
    assert {(r["table"], r["backend"], r["method"]) for r in rows} == {
        (t, b.name, m) for t in (2, 3) for b in BACKENDS for m in ("paper", "rk4", "rk5")
    }
    for row in rows:
        assert row["molecules"] == (2 if row["table"] == 2 else 16)
        assert row["max_scalar_product_deviation"] <= 1e-14
        assert 0 < row["max_scalar_product_deviation_before_correction"] < 1e-6
        assert row["energy_variation_percent"] < 1e-2
        assert set(row["paper"]) == {"energy_variation_percent", "max_scalar_product_deviation"}
    assert "| 3 | 16 | **paper** |" in (tmp_path / "paper.md").read_text()
    assert "openmm-reference" in capsys.readouterr().out


def test_equal_cost_means_equal_force_evaluations_per_simulated_time():
    numpy_backend = BACKENDS[0]
    paper = run_table(3, numpy_backend, "paper", steps=60)
    rk4 = run_table(3, numpy_backend, "rk4", steps=60)
    assert rk4["timestep_fs"] == EQUAL_COST_STEP_FS["rk4"] == 4 * paper["timestep_fs"]
    # Beyond its start (7 RK5 steps of 6 evaluations instead of 1, and one switch-over evaluation),
    # the paper scheme spends 1 evaluation per 2.1 fs, RK4 4 per 8.4 fs: the same count for 60 steps' time.
    start_extra = 7 * 6 + 1 - 7 * 1
    assert paper["force_evaluations"] - start_extra == rk4["force_evaluations"] == 4 * 15
