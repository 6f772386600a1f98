"""The comparison with OpenMM's Verlet (from the ``validation`` run) and what it claims."""

from __future__ import annotations

import json

from omm_axes_validation.compare import INTEGRATORS, largest_stable, scan_run


def test_comparison_writes_runs_and_figures(validation):
    report = json.loads((validation.folder / "compare.json").read_text())
    assert report["quick"] == validation.quick
    assert {row["integrator"] for row in report["runs"]} == set(INTEGRATORS)
    measured = {"rel_energy_range", "rel_drift_per_ns", "max_constraint_error", "steps_per_s"}
    for row in report["runs"]:
        # A run that blew up says why instead of what it measured.
        outcome = {"reason"} if "reason" in row else measured
        assert {"integrator", "molecules", "dt_fs", "steps"} | outcome <= set(row)
    assert (validation.folder / "compare_energy.png").stat().st_size > 1000
    agreement = report["short_time_agreement"]
    assert agreement["max_site_difference_nm"][1] < 1e-6  # the common trajectory at 0.25 fs


def test_verlet_energy_error_is_second_order_in_the_timestep():
    """With the leapfrog half-step handled, Verlet's energy range scales as dt^2."""
    coarse = scan_run("verlet", 2, "Reference", 1.0, 0.05)
    fine = scan_run("verlet", 2, "Reference", 0.5, 0.05)
    assert 2.5 < coarse["rel_energy_range"] / fine["rel_energy_range"] < 6.0
    assert coarse["max_constraint_error"] < 1e-6 and coarse["max_angle_error_rad"] < 1e-5


def test_largest_stable_picks_the_largest_passing_timestep():
    runs = [
        {"integrator": "a", "molecules": 16, "dt_fs": 1.0, "failed": False, "rel_energy_range": 1e-6},
        {"integrator": "a", "molecules": 16, "dt_fs": 2.0, "failed": False, "rel_energy_range": 1e-5},
        {"integrator": "a", "molecules": 16, "dt_fs": 4.0, "failed": False, "rel_energy_range": 1e-3},
        {"integrator": "a", "molecules": 16, "dt_fs": 8.0, "failed": True},
    ]
    assert [r["dt_fs"] for r in largest_stable(runs)] == [2.0]
