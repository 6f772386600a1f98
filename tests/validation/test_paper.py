"""The paper-table reproduction (from the ``validation`` run) reports what the paper reports."""

from __future__ import annotations

import json

from omm_axes_validation.paper import BACKENDS, EQUAL_COST_STEP_FS, run_table


def test_tables_have_the_requested_shape(validation):
    report = json.loads((validation.folder / "paper.json").read_text())
    assert report["quick"] == validation.quick
    rows = report["tables"]
    # The largest variation and deviation before the correction are RK4's at equal cost: 0.0126 % and
    # 7.6e-6 over the full 1000 steps of Table 3 (validation/results/paper.json); the quick runs are
    # ten times shorter.
    largest_variation, largest_raw_deviation = (1e-2, 1e-6) if validation.quick else (2e-2, 1e-5)
    assert {(r["table"], r["backend"], r["method"]) for r in rows} == {
        (t, b.name, m) for t in (2, 3) for b in BACKENDS for m in ("paper", "rk4", "rk5")
    }
    for row in rows:
        assert row["molecules"] == (2 if row["table"] == 2 else 16)
        assert row["max_scalar_product_deviation"] <= 1e-14
        assert 0 < row["max_scalar_product_deviation_before_correction"] < largest_raw_deviation
        assert row["energy_variation_percent"] < largest_variation
        assert set(row["paper"]) == {"energy_variation_percent", "max_scalar_product_deviation"}
    assert "| 3 | 16 | **paper** |" in (validation.folder / "paper.md").read_text()


def test_equal_cost_means_equal_force_evaluations_per_simulated_time():
    numpy_backend = BACKENDS[0]
    paper = run_table(3, numpy_backend, "paper", steps=60)
    rk4 = run_table(3, numpy_backend, "rk4", steps=60)
    assert rk4["timestep_fs"] == EQUAL_COST_STEP_FS["rk4"] == 4 * paper["timestep_fs"]
    # Beyond its start (7 RK5 steps of 6 evaluations instead of 1, and one switch-over evaluation),
    # the paper scheme spends 1 evaluation per 2.1 fs, RK4 4 per 8.4 fs: the same count for 60 steps' time.
    start_extra = 7 * 6 + 1 - 7 * 1
    assert paper["force_evaluations"] - start_extra == rk4["force_evaluations"] == 4 * 15
