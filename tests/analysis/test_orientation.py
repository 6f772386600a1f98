"""Tests for omm_axes.analysis.orientation: orientational time correlation of the principal axes."""

from __future__ import annotations

import numpy as np
import pytest

from omm_axes.analysis import compute_orientational_autocorrelation
from tests.analysis.trajectories import DT, SITES0, UA_MASSES, c1_c3_direction, rigid_frames, trajectory


def test_in_plane_rotation_gives_cosine():
    omega = 1.3
    traj = trajectory(rigid_frames(60, omega))
    lags, c1 = compute_orientational_autocorrelation(traj, axis=0, order=1, masses=UA_MASSES)
    _, c2 = compute_orientational_autocorrelation(traj, axis=1, order=2, masses=UA_MASSES, max_lag=30)
    _, normal = compute_orientational_autocorrelation(traj, axis=2, order=1, masses=UA_MASSES)
    np.testing.assert_allclose(lags, np.arange(60) * DT, rtol=1e-12)
    np.testing.assert_allclose(c1, np.cos(omega * lags), atol=1e-5)
    np.testing.assert_allclose(c2, 1.5 * np.cos(omega * lags[:31]) ** 2 - 0.5, atol=1e-5)
    np.testing.assert_allclose(normal, 1.0, atol=1e-5)  # the rotation axis is the plane normal


@pytest.mark.parametrize("order", [1, 2])
def test_rotation_about_random_axes(spinning, order):
    # For a unit vector u at angle acos(c) to the rotation axis, u(0).u(t) = c^2 + (1 - c^2) cos(omega t).
    sites, axes_of_rotation, omega = spinning
    lags, correlation = compute_orientational_autocorrelation(trajectory(sites), axis=0, order=order, masses=UA_MASSES)
    c = np.einsum("md,md->m", axes_of_rotation, c1_c3_direction(SITES0))
    projection = c[None] ** 2 + (1 - c[None] ** 2) * np.cos(omega * lags)[:, None]
    legendre = projection if order == 1 else 1.5 * projection**2 - 0.5
    np.testing.assert_allclose(correlation, legendre.mean(axis=1), atol=1e-5)


def test_dcd_trajectory_with_timestep(loaded_dcd):
    n = loaded_dcd.n_frames
    lags, c2 = compute_orientational_autocorrelation(loaded_dcd, order=2, timestep=DT)
    np.testing.assert_allclose(lags, np.arange(n) * DT, rtol=1e-12)
    assert c2.shape == (n,) and c2[0] == pytest.approx(1.0)


def test_bad_input_is_rejected():
    traj = trajectory(rigid_frames(3))
    with pytest.raises(ValueError, match="at least 2 atoms"):
        compute_orientational_autocorrelation(traj, molecules=[[0], [1, 2]])
    with pytest.raises(ValueError, match="axis must be"):
        compute_orientational_autocorrelation(traj, axis=3)
    with pytest.raises(ValueError, match="order must be"):
        compute_orientational_autocorrelation(traj, order=3)
