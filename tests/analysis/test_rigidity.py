"""Tests for omm_axes.analysis.rigidity: geometry, bond and angle deviations, principal axes and rigid fits."""

from __future__ import annotations

import math

import mdtraj as md
import numpy as np
import pytest

from omm_axes.analysis import (
    bond_angle_triplets,
    compute_angle_deviation,
    compute_axis_orthonormality,
    compute_bond_length_deviation,
    compute_geometry_deviation,
    compute_principal_axes,
    compute_rigid_fit_residual,
)
from tests.analysis.trajectories import (
    BOND,
    BOX,
    CENTRES0,
    DT,
    EDGE,
    FLOAT32_NM,
    N_MOL,
    SITES0,
    TOPOLOGY,
    UA_MASSES,
    c1_c3_direction,
    plane_normal,
    rigid_frames,
    rotation,
    trajectory,
)

# ------------------------------------------------------------------------------------------------
# Geometry, bonds and angles
# ------------------------------------------------------------------------------------------------


def test_rigid_frames_have_no_geometry_error(spinning):
    traj = trajectory(spinning[0])
    for deviation in (
        compute_geometry_deviation(traj),
        compute_bond_length_deviation(traj),
        compute_angle_deviation(traj),
    ):
        assert deviation.shape == (traj.n_frames,) and deviation.dtype == np.float64
        assert deviation.max() < FLOAT32_NM * 10  # the angle in radians is ~ 1e-6 nm / 0.15 nm


def test_geometry_against_the_model_geometry(spinning):
    traj = trajectory(spinning[0])
    assert compute_geometry_deviation(traj, reference=BOX.model.site_geometry()).max() < FLOAT32_NM
    assert compute_bond_length_deviation(traj, reference=BOND).max() < FLOAT32_NM
    assert compute_angle_deviation(traj, reference=math.radians(109.47)).max() < 1e-5


def test_stretched_bond_is_measured():
    sites = rigid_frames(5, omega=1.0)
    c2, c3 = sites[3, 7, 1], sites[3, 7, 2]
    sites[3, 7, 2] = c3 + 0.01 * (c3 - c2) / np.linalg.norm(c3 - c2)
    traj = trajectory(sites)
    geometry = compute_geometry_deviation(traj)
    bonds = compute_bond_length_deviation(traj)
    angles = compute_angle_deviation(traj)
    expected = np.array([0, 0, 0, 0.01, 0])
    # Moving C3 along the C2-C3 bond changes C1-C3 by less than 0.01 and leaves the angle alone.
    np.testing.assert_allclose(geometry, expected, atol=FLOAT32_NM)
    np.testing.assert_allclose(bonds, expected, atol=FLOAT32_NM)
    assert angles.max() < 1e-5


def test_bent_angle_is_measured():
    delta = 0.05
    sites = rigid_frames(3)
    c1, c2, c3 = sites[1, 2].copy()
    sites[1, 2, 2] = c2 + (c3 - c2) @ rotation(plane_normal(sites[1, 2][None])[0], delta).T
    traj = trajectory(sites)
    theta = math.acos(np.dot(c1 - c2, c3 - c2) / np.linalg.norm(c1 - c2) / np.linalg.norm(c3 - c2))
    bent = sites[1, 2, 2] - c2
    new_theta = math.acos(np.dot(c1 - c2, bent) / np.linalg.norm(c1 - c2) / np.linalg.norm(bent))
    assert abs(new_theta - theta) == pytest.approx(delta, rel=1e-9)  # an in-plane turn changes the angle by delta
    np.testing.assert_allclose(compute_angle_deviation(traj), [0, delta, 0], atol=1e-5)
    np.testing.assert_allclose(compute_bond_length_deviation(traj), 0, atol=FLOAT32_NM)
    span = math.sqrt(2 * BOND**2 * (1 - math.cos(new_theta))) - math.sqrt(2 * BOND**2 * (1 - math.cos(theta)))
    np.testing.assert_allclose(compute_geometry_deviation(traj), [0, abs(span), 0], atol=FLOAT32_NM)


def test_bond_angle_triplets_of_propane():
    triplets = bond_angle_triplets(TOPOLOGY)
    assert triplets.shape == (N_MOL, 3)
    np.testing.assert_array_equal(triplets, 3 * np.arange(N_MOL)[:, None] + [0, 1, 2])


# ------------------------------------------------------------------------------------------------
# Principal axes, rigid fit, orthonormality
# ------------------------------------------------------------------------------------------------


def test_principal_axes_follow_the_rotation(spinning):
    sites, axes_of_rotation, omega = spinning
    axes = compute_principal_axes(trajectory(sites), masses=UA_MASSES)
    assert axes.shape == (40, N_MOL, 3, 3) and axes.dtype == np.float64
    # Frame 0: u_1 along C1-C3, u_3 normal to the plane, right-handed.
    assert np.allclose(np.abs(np.einsum("md,md->m", axes[0, :, 0], c1_c3_direction(SITES0))), 1, atol=1e-6)
    assert np.allclose(np.abs(np.einsum("md,md->m", axes[0, :, 2], plane_normal(SITES0))), 1, atol=1e-6)
    assert np.allclose(np.linalg.det(axes), 1.0, atol=1e-9)
    # Every later frame: u_k(t) = Rot(t) u_k(0), with no sign flips over the 1.2 turns.
    for frame in range(40):
        for molecule in range(N_MOL):
            turned = axes[0, molecule] @ rotation(axes_of_rotation[molecule], omega * frame * DT).T
            np.testing.assert_allclose(axes[frame, molecule], turned, atol=1e-5)


def test_element_masses_give_the_same_axis_directions(spinning):
    # C1 and C3 have equal masses either way, so the symmetry fixes the axis directions.
    traj = trajectory(spinning[0])
    united, element = compute_principal_axes(traj, masses=np.tile(UA_MASSES, N_MOL)), compute_principal_axes(traj)
    np.testing.assert_allclose(np.abs(np.einsum("tmkd,tmkd->tmk", united, element)), 1.0, atol=1e-5)


def test_rigid_frames_fit_exactly(spinning):
    traj = trajectory(spinning[0])
    assert compute_rigid_fit_residual(traj, masses=UA_MASSES).max() < FLOAT32_NM
    orthonormality = compute_axis_orthonormality(traj, masses=UA_MASSES)
    assert orthonormality.shape == (40,)
    assert orthonormality.max() < 1e-5


def scaled_frames(scale: float) -> tuple[md.Trajectory, float]:
    """Rigid frames with molecule 4 of frame 2 blown up by (1 + scale) about its centre of mass."""
    sites = rigid_frames(4, omega=1.5)
    molecule = sites[2, 4]
    centre = UA_MASSES @ molecule / UA_MASSES.sum()
    sites[2, 4] = centre + (1 + scale) * (molecule - centre)
    relative = SITES0[4] - CENTRES0[4]
    radius_of_gyration = math.sqrt(UA_MASSES @ (relative**2).sum(axis=1) / UA_MASSES.sum())
    return trajectory(sites), radius_of_gyration


@pytest.mark.parametrize("scale", [0.02, -0.01])
def test_distortion_residual_and_orthonormality(scale):
    traj, radius_of_gyration = scaled_frames(scale)
    residual = compute_rigid_fit_residual(traj, masses=UA_MASSES)
    orthonormality = compute_axis_orthonormality(traj, masses=UA_MASSES)
    np.testing.assert_allclose(residual, [0, 0, abs(scale) * radius_of_gyration, 0], atol=FLOAT32_NM)
    np.testing.assert_allclose(orthonormality, [0, 0, abs((1 + scale) ** 2 - 1), 0], atol=1e-5)
    # All distances grow by the same factor; the largest is C1-C3.
    c1_c3 = np.linalg.norm(SITES0[4, 2] - SITES0[4, 0])
    np.testing.assert_allclose(compute_geometry_deviation(traj), [0, 0, abs(scale) * c1_c3, 0], atol=FLOAT32_NM)


def test_broken_molecules_are_made_whole():
    # Wrapping every site into the box on its own splits molecules across the faces.
    velocities = np.random.default_rng(3).normal(scale=1.0, size=(N_MOL, 3))
    sites = rigid_frames(30, omega=2.0, velocities=velocities)
    wrapped = sites - EDGE * np.floor(sites / EDGE)
    assert np.any(np.linalg.norm(wrapped[:, :, 0] - wrapped[:, :, 1], axis=-1) > 0.5)
    traj = trajectory(wrapped)
    assert compute_geometry_deviation(traj).max() < FLOAT32_NM
    assert compute_bond_length_deviation(traj).max() < FLOAT32_NM
    assert compute_rigid_fit_residual(traj, masses=UA_MASSES).max() < FLOAT32_NM


def test_dcd_trajectory(loaded_dcd):
    n = loaded_dcd.n_frames
    assert compute_geometry_deviation(loaded_dcd).shape == (n,)
    assert compute_bond_length_deviation(loaded_dcd).max() < FLOAT32_NM
    assert compute_angle_deviation(loaded_dcd).shape == (n,)
    assert compute_principal_axes(loaded_dcd).shape == (n, N_MOL, 3, 3)
    assert compute_rigid_fit_residual(loaded_dcd).max() < FLOAT32_NM
    assert compute_axis_orthonormality(loaded_dcd).max() < 1e-5


def test_bad_input_is_rejected():
    traj = trajectory(rigid_frames(3))
    no_topology = md.Trajectory(traj.xyz, None)
    with pytest.raises(ValueError, match="no residues"):
        compute_principal_axes(no_topology)
    with pytest.raises(ValueError, match="masses"):
        compute_principal_axes(traj, masses=[1.0, 2.0])
    with pytest.raises(ValueError, match="reference"):
        compute_geometry_deviation(traj, reference=np.zeros((5, 3)))
