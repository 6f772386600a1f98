"""Principal-axis geometry, force mapping and projection onto rigid motion (section 2, eq. 3.8)."""

from __future__ import annotations

import numpy as np
import openmm.unit as unit
import pytest

from omm_axes import AxisDynamics, RigidBody, RigidBodySet
from omm_axes.core.rigidbody import check_rigid
from tests.bodies import BODY_SITES, random_rotation, rigid_site_state


def test_principal_frame_diagonalizes_the_inertia_tensor(body_sites):
    name, masses, positions, kind = body_sites
    body = RigidBody.from_sites(masses, positions)
    assert body.kind == kind
    relative = positions - masses @ positions / masses.sum()
    inertia = np.einsum("i,ij->", masses, relative**2) * np.eye(3) - np.einsum(
        "i,ia,ib->ab", masses, relative, relative
    )
    # Independent check of (2.13): moments of inertia about the axes are the eigenvalues of the inertia tensor.
    np.testing.assert_allclose(np.sort(body.moments_of_inertia), np.linalg.eigvalsh(inertia), atol=1e-12)
    np.testing.assert_allclose(body.axes @ body.axes.T, np.eye(3), atol=1e-14)
    assert np.linalg.det(body.axes) == pytest.approx(1.0)
    np.testing.assert_allclose(body.axes @ inertia @ body.axes.T, np.diag(body.moments_of_inertia), atol=1e-12)


def test_body_coordinates_reproduce_sites_and_satisfy_2_17_and_3_4(body_sites):
    _, masses, positions, _ = body_sites
    body = RigidBody.from_sites(masses, positions)
    np.testing.assert_allclose(body.site_positions(body.center, body.axes), positions, atol=1e-14)  # (2.14)
    x = body.body_coordinates
    np.testing.assert_allclose(masses @ x, 0.0, atol=1e-14)  # (2.17)
    np.testing.assert_allclose(np.einsum("i,ik,il->kl", masses, x, x), np.diag(body.lambdas), atol=1e-14)  # (3.4)
    assert np.all(x[:, body.n_axes :] == 0.0)


def test_kinds_and_degeneracies():
    assert RigidBody.from_sites(*BODY_SITES["linear3"][:2]).kind == "linear"
    assert RigidBody.from_sites(*BODY_SITES["planar"][:2]).kind == "planar"
    top = RigidBody.from_sites(*BODY_SITES["symmetric_top"][:2])
    assert top.lambdas[0] == pytest.approx(top.lambdas[1])  # degenerate pair handled
    assert top.kind.degrees_of_freedom == 6
    assert RigidBody.from_sites(*BODY_SITES["linear2"][:2]).kind.degrees_of_freedom == 5


@pytest.mark.parametrize("name", sorted(BODY_SITES))
def test_generalized_forces_are_minus_gradients(name):
    """F_R and F_k of (3.8) equal -dphi/dR and -dphi/du_k, by central finite differences."""
    masses, positions, _ = BODY_SITES[name]
    body = RigidBody.from_sites(masses, positions)
    rng = np.random.default_rng(3)
    field = rng.normal(size=(body.n_sites, 3))
    curvature = rng.uniform(0.5, 2.0, size=body.n_sites)

    def potential(sites):
        return float(np.sum(field * np.sin(3 * sites)) + np.sum(curvature * np.sum(sites**2, axis=1)))

    def site_forces(sites):
        return -(3 * field * np.cos(3 * sites) + 2 * curvature[:, None] * sites)

    center, axes = rng.normal(size=3), body.axes @ random_rotation(rng).T
    center_force, axis_forces = body.generalized_forces(site_forces(body.site_positions(center, axes)))
    step = 1e-6
    for k in range(3):
        e = np.eye(3)[k] * step
        derivative = (
            potential(body.site_positions(center + e, axes)) - potential(body.site_positions(center - e, axes))
        ) / (2 * step)
        assert center_force[k] == pytest.approx(-derivative, rel=1e-7, abs=1e-7)
        for axis in range(3):
            shifted_plus, shifted_minus = axes.copy(), axes.copy()
            shifted_plus[axis, k] += step
            shifted_minus[axis, k] -= step
            derivative = (
                potential(body.site_positions(center, shifted_plus))
                - potential(body.site_positions(center, shifted_minus))
            ) / (2 * step)
            assert axis_forces[axis, k] == pytest.approx(-derivative, rel=1e-7, abs=1e-7)


def test_body_set_matches_single_bodies_and_projects_rigid_states():
    rng = np.random.default_rng(5)
    bodies = [RigidBody.from_sites(m, p) for m, p, _ in BODY_SITES.values()]
    body_set = RigidBodySet(bodies)
    states = [rigid_site_state(body, rng) for body in bodies]
    positions = np.vstack([s[0] for s in states])
    velocities = np.vstack([s[1] for s in states])
    centers, axes, center_velocities, axes_velocity = body_set.project_site_state(positions, velocities)
    np.testing.assert_allclose(centers, [s[2] for s in states], atol=1e-13)
    np.testing.assert_allclose(center_velocities, [s[4] for s in states], atol=1e-12)
    for b, body in enumerate(bodies):
        n = body.n_axes
        np.testing.assert_allclose(axes[b, :n], states[b][3][:n], atol=1e-12)
        expected_velocity = np.cross(states[b][5], states[b][3])
        np.testing.assert_allclose(axes_velocity[b, :n], expected_velocity[:n], atol=1e-11)
    np.testing.assert_allclose(body_set.site_positions(centers, axes), positions, atol=1e-13)
    np.testing.assert_allclose(body_set.site_velocities(center_velocities, axes_velocity), velocities, atol=1e-11)
    forces = rng.normal(size=positions.shape)
    center_forces, axis_forces = body_set.generalized_forces(forces)
    for b, body in enumerate(bodies):
        sl = slice(body_set.site_start[b], body_set.site_start[b] + body.n_sites)
        fr, fk = body.generalized_forces(forces[sl])
        np.testing.assert_allclose(center_forces[b], fr, atol=1e-13)
        np.testing.assert_allclose(axis_forces[b], fk, atol=1e-13)


def test_projection_is_the_weighted_least_squares_optimum():
    """Perturbing the projected rigid motion can only increase the mass-weighted residual."""
    rng = np.random.default_rng(8)
    masses, positions, _ = BODY_SITES["spatial"]
    body = RigidBody.from_sites(masses, positions)
    body_set = RigidBodySet([body])
    noisy_positions = positions + 0.01 * rng.normal(size=positions.shape)
    noisy_velocities = rng.normal(size=positions.shape)
    centers, axes, center_velocities, axes_velocity = body_set.project_site_state(noisy_positions, noisy_velocities)

    def residual(c, a, v, av):
        dp = body_set.site_positions(c, a) - noisy_positions
        dv = body_set.site_velocities(v, av) - noisy_velocities
        return masses @ np.sum(dp**2, axis=1), masses @ np.sum(dv**2, axis=1)

    best_position, best_velocity = residual(centers, axes, center_velocities, axes_velocity)
    for _ in range(20):
        small = 1e-3 * rng.normal(size=3)
        rotation = np.eye(3) + np.cross(np.eye(3), small)  # first-order rotation, then made orthogonal
        u, _, vt = np.linalg.svd(rotation)
        rotated = axes @ (u @ vt).T
        omega = 1e-2 * rng.normal(size=3)
        perturbed_velocity = axes_velocity + np.cross(omega, axes)
        p, v = residual(centers + 1e-4 * rng.normal(size=(1, 3)), rotated, center_velocities, perturbed_velocity)
        assert p >= best_position and v >= best_velocity


def test_check_rigid():
    masses, positions, _ = BODY_SITES["planar"]
    check_rigid(positions, [(0, 1), (1, 2), (0, 2)])
    with pytest.raises(ValueError, match=r"sites \[0, 1, 2\] are not rigid under their 2 constraints"):
        check_rigid(positions, [(0, 1), (1, 2)])
    with pytest.raises(ValueError, match="not rigid"):
        RigidBody.from_sites(masses, positions, constraints=[(0, 1)])
    tetra = BODY_SITES["spatial"][1]
    all_pairs = [(i, j) for i in range(4) for j in range(i + 1, 4)]
    check_rigid(tetra, all_pairs)
    with pytest.raises(ValueError, match="1 internal degree"):
        check_rigid(tetra, all_pairs[:-1])
    check_rigid(BODY_SITES["linear2"][1], [(0, 1)])
    with pytest.raises(ValueError, match="not rigid"):
        check_rigid(BODY_SITES["linear2"][1], [])


@pytest.mark.parametrize(
    "masses, positions, message",
    [
        ([1.0], [[0, 0, 0]], "at least 2 sites"),
        ([1.0, 1.0], [[0, 0, 0], [0, 0, 0]], "sites 0 and 1 coincide"),
        ([1.0, 0.0], [[0, 0, 0], [0.1, 0, 0]], "site 1 has mass 0"),
        ([1.0, -2.0], [[0, 0, 0], [0.1, 0, 0]], "must be positive"),
        ([1.0, 1.0], [[0, 0, 0], [np.nan, 0, 0]], "site 1 is"),
        ([1.0, 1.0], [[0, 0, 0]], r"shape \(2, 3\)"),
    ],
)
def test_bad_sites_are_refused(masses, positions, message):
    with pytest.raises(ValueError, match=message):
        RigidBody.from_sites(masses, positions)


def test_quantities_are_accepted():
    masses, positions, _ = BODY_SITES["planar"]
    plain = RigidBody.from_sites(masses, positions)
    with_units = RigidBody.from_sites(masses * unit.dalton, (positions * 10) * unit.angstrom)
    np.testing.assert_allclose(with_units.lambdas, plain.lambdas, rtol=1e-14)


def test_point_mass_is_a_body_without_axes():
    point = RigidBody.point_mass(4.0 * unit.dalton)
    assert point.kind == "point" and point.n_axes == 0 and point.kind.degrees_of_freedom == 3
    body_set = RigidBodySet([point, RigidBody.from_sites(*BODY_SITES["planar"][:2])])
    assert body_set.degrees_of_freedom == 9
    positions = np.vstack([[[1.0, 2.0, 3.0]], BODY_SITES["planar"][1]])
    velocities = np.vstack([[[0.5, 0.0, -0.5]], np.zeros((3, 3))])
    centers, axes, center_velocities, axes_velocity = body_set.project_site_state(positions, velocities)
    np.testing.assert_allclose(body_set.site_positions(centers, axes), positions, atol=1e-14)
    np.testing.assert_allclose(center_velocities[0], [0.5, 0.0, -0.5])
    with pytest.raises(ValueError, match="positive"):
        RigidBody.point_mass(0.0)


def test_equal_site_counts_take_the_same_results_as_single_bodies():
    """Bodies of equal size use reshapes instead of gathers; compare with the single-body formulas."""
    rng = np.random.default_rng(12)
    bodies = [RigidBody.from_sites(*BODY_SITES[name][:2]) for name in ("spatial", "symmetric_top", "spatial")]
    body_set = RigidBodySet(bodies)
    centers = rng.normal(size=(3, 3))
    axes = np.array([body.axes @ random_rotation(rng).T for body in bodies])
    sites = body_set.site_positions(centers, axes)
    forces = rng.normal(size=sites.shape)
    center_forces, axis_forces = body_set.generalized_forces(forces)
    for b, body in enumerate(bodies):
        block = slice(4 * b, 4 * b + 4)
        np.testing.assert_allclose(sites[block], body.site_positions(centers[b], axes[b]), atol=1e-14)
        fr, fk = body.generalized_forces(forces[block])
        np.testing.assert_allclose(center_forces[b], fr, atol=1e-13)
        np.testing.assert_allclose(axis_forces[b], fk, atol=1e-13)


def _thermal_velocities(masses, rng, temperature=300.0):
    kt = 0.00831446261815324 * temperature
    return rng.normal(size=(masses.size, 3)) * np.sqrt(kt / masses)[:, None]


@pytest.mark.parametrize("offset", [1e-7, 1e-6, 1e-5, 1e-4, 1e-3])
def test_nearly_linear_bodies_are_integrated_stably_or_refused(offset):
    """Three sites 0.3 nm long, the middle one off the axis: never silently straightened, never diverging."""
    masses = np.array([12.0, 14.0, 16.0])
    positions = (
        np.array([[0.0, 0.0, 0.0], [0.15, offset, 0.0], [0.3, 0.0, 0.0]]) @ random_rotation(np.random.default_rng(1)).T
    )
    try:
        body = RigidBody.from_sites(masses, positions)
    except ValueError as error:
        message = str(error)
        assert "\n" not in message
        assert ("1e-12 nm" in message and "exactly on a line" in message) or (
            "nearly linear" in message and "below the 0.0001" in message
        )
        return
    np.testing.assert_allclose(body.site_positions(body.center, body.axes), positions, rtol=0, atol=1e-12)
    dynamics = AxisDynamics([body], None, method="paper", timestep=0.0021, start_timestep=0.000525)
    dynamics.set_site_state(positions, _thermal_velocities(masses, np.random.default_rng(2)))
    energy = dynamics.energies()["total"]
    dynamics.step(500)
    assert dynamics.energies()["total"] == pytest.approx(energy, rel=1e-6)


def test_nearly_linear_refusal_states_the_ratio_and_the_remedy():
    masses = np.array([12.0, 14.0, 16.0])
    with pytest.raises(ValueError, match=r"1\.5e-05 times its largest, below the 0\.0001 .* exactly on a line"):
        RigidBody.from_sites(masses, [[0.0, 0.0, 0.0], [0.15, 1e-3, 0.0], [0.3, 0.0, 0.0]])
    with pytest.raises(ValueError, match=r"within 6\.6e-08 nm of a line but not on it"):
        RigidBody.from_sites(masses, [[0.0, 0.0, 0.0], [0.15, 1e-7, 0.0], [0.3, 0.0, 0.0]])
    bent = RigidBody.from_sites(masses, [[0.0, 0.0, 0.0], [0.15, 0.03, 0.0], [0.3, 0.0, 0.0]])
    assert bent.kind == "planar"


@pytest.mark.parametrize("offset, kind", [(1e-7, None), (1e-4, "3d")])
def test_nearly_planar_bodies_are_kept_or_refused_but_never_flattened(offset, kind):
    """A tiny lambda_3 leaves every moment of inertia proper; only flattening it would change the shape."""
    masses = np.array([12.0, 14.0, 16.0, 1.0])
    positions = np.array([[0.0, 0.0, 0.0], [0.15, 0.1, 0.0], [0.3, 0.0, 0.0], [0.1, 0.05, offset]])
    if kind is None:
        with pytest.raises(ValueError, match="of a plane but not on it"):
            RigidBody.from_sites(masses, positions)
        return
    body = RigidBody.from_sites(masses, positions)
    assert body.kind == kind
    dynamics = AxisDynamics([body], None, method="paper", timestep=0.0021, start_timestep=0.000525)
    dynamics.set_site_state(positions, _thermal_velocities(masses, np.random.default_rng(4)))
    energy = dynamics.energies()["total"]
    dynamics.step(500)
    assert dynamics.energies()["total"] == pytest.approx(energy, rel=1e-6)


def _all_pairs(n):
    return [(i, j) for i in range(n) for j in range(i + 1, n)]


def test_planar_sites_are_rigid_when_the_constraints_fix_them():
    """Planar frameworks are never infinitesimally rigid in 3-D; trilateration decides."""
    quad = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.1, 0.12, 0.0], [0.0, 0.1, 0.0]])
    check_rigid(quad, _all_pairs(4))
    # A fifth site held by three non-collinear sites of the rigid quadrilateral.
    check_rigid(np.vstack([quad, [[0.05, 0.2, 0.0]]]), _all_pairs(4) + [(4, 1), (4, 2), (4, 3)])
    # The quadrilateral with one diagonal folds about it (a butterfly).
    butterfly = [(0, 1), (1, 2), (2, 3), (3, 0), (0, 2)]
    with pytest.raises(ValueError, match=r"sites \[3\] are not held .* part \[0, 1, 2\], .*fold out"):
        check_rigid(quad, butterfly)
    # Tilted out of the coordinate planes, the same decisions.
    tilted = quad @ random_rotation(np.random.default_rng(6)).T
    check_rigid(tilted, _all_pairs(4))
    with pytest.raises(ValueError, match="fold out of its plane"):
        check_rigid(tilted, butterfly)


def test_collinear_sites_are_not_rigid_under_distance_constraints():
    chain = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.2, 0.0, 0.0], [0.3, 0.0, 0.0]])
    with pytest.raises(ValueError, match="fix only bond lengths, not bending"):
        check_rigid(chain, [(0, 1), (1, 2), (2, 3)])
    with pytest.raises(ValueError, match="fix only bond lengths, not bending"):
        check_rigid(chain[:3], [(0, 1), (1, 2)])
    with pytest.raises(ValueError, match=r"triangle \[0, 1, 2\] is degenerate"):
        check_rigid(chain[:3], _all_pairs(3))
