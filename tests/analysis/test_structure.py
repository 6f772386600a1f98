"""Tests for omm_axes.analysis.structure: site-site radial distribution function."""

from __future__ import annotations

import numpy as np
import pytest

from omm_axes.analysis import compute_site_rdf
from tests.analysis.trajectories import BOND, EDGE, N_MOL, rigid_frames, trajectory


def test_ideal_gas_rdf_is_one():
    rng = np.random.default_rng(2)
    n_frames, n_bins, n_blocks = 400, 18, 10
    traj = trajectory(rng.uniform(0, EDGE, size=(n_frames, N_MOL, 3, 3)))
    r, g, g_err = compute_site_rdf(traj, "C1-C2", r_range=(0.0, 0.9), n_bins=n_bins, n_blocks=n_blocks)
    assert r.shape == g.shape == g_err.shape == (n_bins,)
    np.testing.assert_allclose(r, (np.arange(n_bins) + 0.5) * 0.05, rtol=1e-12)
    far = r > 0.3
    assert np.all(np.abs(g[far] - 1) < 0.15)
    assert abs(g[far].mean() - 1) < 0.02
    # The block error matches counting statistics: relative error 1 / sqrt(expected counts).
    pairs = N_MOL * N_MOL - N_MOL  # C1-C2 pairs on different molecules
    shells = 4 / 3 * np.pi * ((r + 0.025) ** 3 - (r - 0.025) ** 3)
    poisson = 1 / np.sqrt(pairs * n_frames * shells / np.prod(EDGE))
    ratio = np.median(g_err[far] / poisson[far])
    assert 0.5 < ratio < 2.0


def test_rdf_excludes_the_bond():
    traj = trajectory(rigid_frames(3, omega=1.0))
    bins = dict(r_range=(0.0, 0.9), n_bins=90)
    r, with_bond, no_error = compute_site_rdf(traj, "C1-C2", exclude_intramolecular=False, **bins)
    _, without_bond, _ = compute_site_rdf(traj, ("name C1", "name C2"), **bins)
    assert no_error is None
    at_bond = int(np.searchsorted(r + 0.005, BOND))
    # One C2 at the bond length for each C1: g dV N_pairs / V = N_mol in that shell.
    shell = 4 / 3 * np.pi * ((r[at_bond] + 0.005) ** 3 - (r[at_bond] - 0.005) ** 3)
    assert with_bond[at_bond] * shell * N_MOL * N_MOL / np.prod(EDGE) == pytest.approx(N_MOL, rel=1e-6)
    assert np.all(without_bond[r < 0.3] == 0)


def test_rdf_explicit_pairs_and_warning():
    traj = trajectory(rigid_frames(2))
    explicit = np.array([[0, 3], [3, 6], [0, 6]])
    r, g, _ = compute_site_rdf(traj, explicit, r_range=(0.0, 0.9), n_bins=30)
    _, g_names, _ = compute_site_rdf(traj, ([0, 3], [3, 6]), r_range=(0.0, 0.9), n_bins=30)
    assert g.shape == r.shape == (30,)
    np.testing.assert_allclose(g, g_names)
    with pytest.warns(UserWarning, match="half the smallest box width"):
        compute_site_rdf(traj, "C1-C1", r_range=(0.0, 1.0))


def test_dcd_trajectory(loaded_dcd):
    r, g, g_err = compute_site_rdf(loaded_dcd, "C1-C3", r_range=(0, 0.9), n_bins=45, n_blocks=4)
    assert r.shape == g.shape == g_err.shape == (45,)


def test_bad_input_is_rejected():
    traj = trajectory(rigid_frames(3))
    with pytest.raises(ValueError, match="two atom names"):
        compute_site_rdf(traj, "C1", r_range=(0, 0.9))
    with pytest.raises(ValueError, match="no atom is named"):
        compute_site_rdf(traj, "C1-C9", r_range=(0, 0.9))
    with pytest.raises(ValueError, match="bad mdtraj selection"):
        compute_site_rdf(traj, ("nme C1", "name C2"), r_range=(0, 0.9))
    with pytest.raises(ValueError, match="no atom pairs"):
        compute_site_rdf(traj, ([0], [1]), r_range=(0, 0.9))
    with pytest.raises(ValueError, match="unit cell"):
        compute_site_rdf(trajectory(rigid_frames(2), unitcell=False), "C1-C1")


def test_pairs_must_be_named():
    # No pair of site names is right for every model, so there is no default.
    with pytest.raises(TypeError, match="pairs"):
        compute_site_rdf(trajectory(rigid_frames(2)))
