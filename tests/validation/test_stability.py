"""The stability ladder (quick form by default, the full one behind --runslow) and what it finds."""

from __future__ import annotations

import json

import pytest
from omm_axes_validation import stability

from omm_axes.app.cli import main


@pytest.fixture(scope="module", params=["quick", pytest.param("full", marks=pytest.mark.slow)])
def measured(request, tmp_path_factory) -> dict:
    quick = request.param == "quick"
    folder = tmp_path_factory.mktemp(f"stability-{request.param}")
    assert main(["stability", *(["--quick"] if quick else []), "--output", str(folder)]) == 0
    assert "| scheme | propane | tip3p | alanine-dipeptide |" in (folder / "stability.md").read_text()
    return json.loads((folder / "stability.json").read_text())


def _row(report: dict, system: str, scheme: str, dt_fs: float) -> dict:
    return next(r for r in report["runs"] if (r["system"], r["scheme"], r["dt_fs"]) == (system, scheme, dt_fs))


def test_every_scheme_is_stable_at_half_a_femtosecond_on_every_system(measured):
    for system in stability.SYSTEMS:
        for scheme in stability.SCHEMES:
            row = _row(measured, system, scheme, 0.5)
            assert row["stable"], row
            assert row["energy_range_over_kinetic"] < stability.ENERGY_RANGE


def test_each_ladder_ends_at_its_first_unstable_step(measured):
    ladder = measured["protocol"]["ladder_fs"]
    for key, entry in measured["largest_stable"].items():
        system, scheme = key.split("/")
        rows = [r for r in measured["runs"] if (r["system"], r["scheme"]) == (system, scheme)]
        assert [r["dt_fs"] for r in rows] == ladder[: len(rows)]
        assert all(r["stable"] for r in rows[:-1])
        if entry["first_unstable_fs"] is None:
            assert rows[-1]["stable"] and len(rows) == len(ladder)
        else:
            assert not rows[-1]["stable"] and rows[-1]["dt_fs"] == entry["first_unstable_fs"]
            assert entry["largest_stable_fs"] == (rows[-2]["dt_fs"] if len(rows) > 1 else None)


def test_splitting_of_free_particles_is_velocity_verlet(measured):
    # The alanine dipeptide without constraints is 22 free particles: no rotors, so the splitting
    # scheme (half kick, drift, half kick) is velocity Verlet, the trajectory of OpenMM's leapfrog
    # VerletIntegrator from the same start. Their energy ranges differ only by the kinetic energy
    # each reports (on-step for the splitting scheme, time-centred for OpenMM): measured 1e-4 apart.
    splitting = _row(measured, "alanine-dipeptide", "splitting", 0.5)["energy_range_over_kinetic"]
    verlet = _row(measured, "alanine-dipeptide", "verlet", 0.5)["energy_range_over_kinetic"]
    assert splitting == pytest.approx(verlet, rel=1e-2)


def test_paper_scheme_diverges_on_flexible_bonds_where_rk5_runs(measured):
    # Gear's single corrector pass is stable only for h omega below about 0.46 (README); an X-H
    # stretch of period near 11 fs (omega = 0.57 / fs) puts the limit near 0.8 fs, while RK5's
    # stability region holds the step where the paper scheme diverges.
    paper = measured["largest_stable"]["alanine-dipeptide/paper"]
    assert paper["first_unstable_diverged"] and 0.5 < paper["first_unstable_fs"] <= 2.0
    assert _row(measured, "alanine-dipeptide", "rk5", paper["first_unstable_fs"])["stable"]


def test_largest_stable_is_the_last_rung_below_the_first_unstable():
    rows = [
        {"system": "s", "scheme": "a", "dt_fs": 1.0, "stable": True, "diverged": False},
        {"system": "s", "scheme": "a", "dt_fs": 2.0, "stable": False, "diverged": True},
        {"system": "s", "scheme": "b", "dt_fs": 1.0, "stable": False, "diverged": False},
        {"system": "s", "scheme": "c", "dt_fs": 1.0, "stable": True, "diverged": False},
    ]
    found = stability.largest_stable(rows)
    assert (found["s/a"]["largest_stable_fs"], found["s/a"]["first_unstable_fs"]) == (1.0, 2.0)
    assert found["s/a"]["first_unstable_diverged"]
    assert (found["s/b"]["largest_stable_fs"], found["s/b"]["first_unstable_fs"]) == (None, 1.0)
    assert (found["s/c"]["largest_stable_fs"], found["s/c"]["first_unstable_fs"]) == (1.0, None)
