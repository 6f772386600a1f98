"""The water validation in its quick form, and its O-O g(r) on an ideal gas."""

from __future__ import annotations

import json

import numpy as np
from omm_axes_validation import water


def test_rdf_of_uniform_points_is_one():
    """Uncorrelated points: g(r) = 1 within its statistics (each bin's count is Poisson; 4-sigma bound)."""
    rng = np.random.default_rng(0)
    edge = 2.0
    frames = rng.uniform(0.0, edge, size=(40, 200, 3))
    radii, g, error = water._rdf(frames, edge, n_bins=20)
    pairs = 200 * 199 / 2
    shell = 4 / 3 * np.pi * np.diff(np.linspace(0, edge / 2, 21) ** 3)
    expected_counts = 40 * pairs * shell / edge**3
    sigma = 1 / np.sqrt(expected_counts)  # relative Poisson error of a bin
    assert np.all(np.abs(g - 1.0) < 4 * sigma + 1e-12)
    assert radii[0] > 0 and radii[-1] < edge / 2 and error.shape == g.shape


def test_quick_water_validation_of_one_model(tmp_path):
    assert water.write(tmp_path, quick=True, models=["tip3p"]) == 0
    result = json.loads((tmp_path / "water_quick.json").read_text())
    (model,) = result["models"]
    assert model["model"] == "tip3p" and model["molecules"] == 30
    assert set(model["largest_stable_fs"]) == {"paper", "splitting", "verlet"}
    for run in model["runs"]:
        if "relative_range" in run:
            assert run["stable"] == (run["relative_range"] < water.STABLE_RANGE)
    for name, largest in model["largest_stable_fs"].items():
        stable = [r["timestep_fs"] for r in model["runs"] if r["integrator"] == name and r["stable"]]
        assert largest == (max(stable) if stable else None)
    assert "| tip3p |" in (tmp_path / "water_quick.md").read_text()
