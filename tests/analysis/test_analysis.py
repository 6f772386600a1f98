"""Tests for omm_axes.analysis on synthetic propane trajectories whose motion is known analytically."""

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
    compute_diffusion_coefficient,
    compute_geometry_deviation,
    compute_msd,
    compute_orientational_autocorrelation,
    compute_principal_axes,
    compute_rigid_fit_residual,
    compute_site_rdf,
)
from omm_axes.models.propane import build_propane

# United-atom masses of C1 (CH3), C2 (CH2), C3 (CH3), typed in again rather than read from the model.
UA_MASSES = np.array([15.035, 14.027, 15.035])
BOND = 0.153
DT = 0.1  # ps between frames
# float32 storage of coordinates of a few nm: errors of a few 1e-7 nm.
FLOAT32_NM = 2e-6

BOX = build_propane(cells=2, seed=0)
N_MOL = BOX.n_molecules
EDGE = BOX.box.copy()
TOPOLOGY = md.Topology.from_openmm(BOX.to_topology())
SITES0 = BOX.positions.reshape(N_MOL, 3, 3)
CENTRES0 = np.einsum("s,msd->md", UA_MASSES, SITES0) / UA_MASSES.sum()


def rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues' rotation matrix about the unit vector ``axis``."""
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    cross = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * cross + (1 - math.cos(angle)) * cross @ cross


def c1_c3_direction(sites: np.ndarray) -> np.ndarray:
    """Unit vectors C1 -> C3 of molecules given as (n_mol, 3, 3) site arrays."""
    vector = sites[:, 2] - sites[:, 0]
    return vector / np.linalg.norm(vector, axis=-1, keepdims=True)


def plane_normal(sites: np.ndarray) -> np.ndarray:
    normal = np.cross(sites[:, 0] - sites[:, 1], sites[:, 2] - sites[:, 1])
    return normal / np.linalg.norm(normal, axis=-1, keepdims=True)


def rigid_frames(
    n_frames: int, omega: float = 0.0, axes: np.ndarray | None = None, velocities: np.ndarray | None = None
) -> np.ndarray:
    """Sites (n_frames, n_mol, 3, 3): molecule m turns about axes[m] at rate omega and drifts at velocities[m]."""
    axes = plane_normal(SITES0) if axes is None else axes
    velocities = np.zeros((N_MOL, 3)) if velocities is None else velocities
    frames = np.empty((n_frames, N_MOL, 3, 3))
    relative = SITES0 - CENTRES0[:, None]
    for frame in range(n_frames):
        time = frame * DT
        for molecule in range(N_MOL):
            turned = relative[molecule] @ rotation(axes[molecule], omega * time).T
            frames[frame, molecule] = CENTRES0[molecule] + velocities[molecule] * time + turned
    return frames


def trajectory(sites: np.ndarray, unitcell: bool = True) -> md.Trajectory:
    n_frames = sites.shape[0]
    cell = {}
    if unitcell:
        cell = {"unitcell_lengths": np.tile(EDGE, (n_frames, 1)), "unitcell_angles": np.full((n_frames, 3), 90.0)}
    return md.Trajectory(sites.reshape(n_frames, -1, 3), TOPOLOGY, time=np.arange(n_frames) * DT, **cell)


@pytest.fixture(scope="module")
def spinning() -> tuple[np.ndarray, np.ndarray, float]:
    """40 frames of every molecule turning about its own random axis through more than a full turn."""
    rng = np.random.default_rng(7)
    axes = rng.normal(size=(N_MOL, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    omega = 2.0  # rad/ps: 0.2 rad per frame, 7.8 rad in all
    return rigid_frames(40, omega, axes), axes, omega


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


# ------------------------------------------------------------------------------------------------
# Orientational correlation
# ------------------------------------------------------------------------------------------------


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


# ------------------------------------------------------------------------------------------------
# Translation: MSD and diffusion
# ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("wrap", ["none", "molecules", "sites"])
def test_ballistic_msd(wrap):
    velocities = np.random.default_rng(5).normal(scale=0.8, size=(N_MOL, 3))
    sites = rigid_frames(50, omega=0.7, velocities=velocities)
    assert np.abs(velocities).max() * 49 * DT > EDGE.max()  # molecules do cross the box
    if wrap == "molecules":
        centres = np.einsum("s,tmsd->tmd", UA_MASSES, sites) / UA_MASSES.sum()
        sites = sites - (EDGE * np.floor(centres / EDGE))[:, :, None]
    elif wrap == "sites":
        sites = sites - EDGE * np.floor(sites / EDGE)
    lags, msd = compute_msd(trajectory(sites), masses=UA_MASSES)
    expected = (velocities**2).sum(axis=1).mean() * lags**2
    np.testing.assert_allclose(lags, np.arange(50) * DT, rtol=1e-12)
    np.testing.assert_allclose(msd, expected, rtol=1e-5, atol=1e-9)


def test_unwrapped_jump_without_unit_cell_is_seen():
    # Without a unit cell a jump by a box edge is real motion.
    sites = rigid_frames(4)
    sites[2:, 0] += [EDGE[0], 0, 0]
    lags, msd = compute_msd(trajectory(sites, unitcell=False), masses=UA_MASSES, max_lag=2)
    # Molecule 0 is displaced by L for the origin pairs (0,2), (0,3), (1,2), (1,3).
    np.testing.assert_allclose(msd, EDGE[0] ** 2 / N_MOL * np.array([0.0, 1 / 3, 2 / 2]), rtol=1e-6)
    assert lags.shape == (3,)


def test_random_walk_diffusion_coefficient():
    diffusion = 0.05  # nm^2/ps
    rng = np.random.default_rng(11)
    n_frames = 2000
    steps = rng.normal(scale=math.sqrt(2 * diffusion * DT), size=(n_frames - 1, N_MOL, 3))
    displacement = np.concatenate([np.zeros((1, N_MOL, 3)), np.cumsum(steps, axis=0)])
    sites = SITES0[None] + displacement[:, :, None]
    traj = trajectory(sites - EDGE * np.floor(sites / EDGE))
    lags, msd = compute_msd(traj, max_lag=40)
    estimate, error = compute_diffusion_coefficient(lags, msd, fit_range=(DT, 20 * DT))
    assert abs(estimate - diffusion) < 0.1 * diffusion
    assert 0 < error < 0.1 * diffusion


def test_diffusion_coefficient_of_a_linear_msd():
    lags = np.arange(200) * 0.5
    msd = 6 * 0.0123 * lags + 0.04
    diffusion, error = compute_diffusion_coefficient(lags, msd)
    assert diffusion == pytest.approx(0.0123, rel=1e-12)
    assert error < 1e-12
    diffusion, _ = compute_diffusion_coefficient(lags, msd, fit_range=(50.0, 99.5))
    assert diffusion == pytest.approx(0.0123, rel=1e-12)


# ------------------------------------------------------------------------------------------------
# Radial distribution function
# ------------------------------------------------------------------------------------------------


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


# ------------------------------------------------------------------------------------------------
# Files and bad input
# ------------------------------------------------------------------------------------------------


def test_dcd_round_trip(tmp_path, spinning):
    sites, _, _ = spinning
    dcd, pdb = tmp_path / "propane.dcd", tmp_path / "propane.pdb"
    trajectory(sites).save_dcd(str(dcd))
    BOX.write_pdb(pdb)
    loaded = md.load(str(dcd), top=str(pdb))
    assert loaded.n_frames == 40 and loaded.unitcell_vectors is not None
    n = loaded.n_frames
    assert compute_geometry_deviation(loaded).shape == (n,)
    assert compute_bond_length_deviation(loaded).max() < FLOAT32_NM
    assert compute_angle_deviation(loaded).shape == (n,)
    assert compute_principal_axes(loaded).shape == (n, N_MOL, 3, 3)
    assert compute_rigid_fit_residual(loaded).max() < FLOAT32_NM
    assert compute_axis_orthonormality(loaded).max() < 1e-5
    lags, c2 = compute_orientational_autocorrelation(loaded, order=2, timestep=DT)
    np.testing.assert_allclose(lags, np.arange(n) * DT, rtol=1e-12)
    assert c2.shape == (n,) and c2[0] == pytest.approx(1.0)
    assert compute_msd(loaded, timestep=DT)[1].shape == (n,)
    r, g, g_err = compute_site_rdf(loaded, "C1-C3", r_range=(0, 0.9), n_bins=45, n_blocks=4)
    assert r.shape == g.shape == g_err.shape == (45,)


def test_bad_input_is_rejected():
    traj = trajectory(rigid_frames(3))
    no_topology = md.Trajectory(traj.xyz, None)
    with pytest.raises(ValueError, match="no residues"):
        compute_principal_axes(no_topology)
    with pytest.raises(ValueError, match="at least 2 atoms"):
        compute_orientational_autocorrelation(traj, molecules=[[0], [1, 2]])
    with pytest.raises(ValueError, match="axis must be"):
        compute_orientational_autocorrelation(traj, axis=3)
    with pytest.raises(ValueError, match="order must be"):
        compute_orientational_autocorrelation(traj, order=3)
    with pytest.raises(ValueError, match="max_lag"):
        compute_msd(traj, max_lag=3)
    with pytest.raises(ValueError, match="masses"):
        compute_principal_axes(traj, masses=[1.0, 2.0])
    with pytest.raises(ValueError, match="two atom names"):
        compute_site_rdf(traj, "C1", r_range=(0, 0.9))
    with pytest.raises(ValueError, match="no atom is named"):
        compute_site_rdf(traj, "C1-C9", r_range=(0, 0.9))
    with pytest.raises(ValueError, match="bad mdtraj selection"):
        compute_site_rdf(traj, ("nme C1", "name C2"), r_range=(0, 0.9))
    with pytest.raises(ValueError, match="no atom pairs"):
        compute_site_rdf(traj, ([0], [1]), r_range=(0, 0.9))
    with pytest.raises(ValueError, match="unit cell"):
        compute_site_rdf(trajectory(rigid_frames(2), unitcell=False))
    with pytest.raises(ValueError, match="reference"):
        compute_geometry_deviation(traj, reference=np.zeros((5, 3)))
    with pytest.raises(ValueError, match="at least 3"):
        compute_diffusion_coefficient([0.0, 1.0], [0.0, 6.0])
