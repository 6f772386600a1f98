"""Massless body-fixed sites: frame from the massive sites, positions, and the chain rule through u_3 = u_1 x u_2."""

from __future__ import annotations

import numpy as np
import pytest

from omm_axes import AxisDynamics, RigidBody, RigidBodySet
from omm_axes.core.dynamics import RigidState
from tests.bodies import BODY_SITES, random_rotation


def _planar_with_lone_pairs() -> RigidBody:
    masses, positions, _ = BODY_SITES["planar"]
    body = RigidBody.from_sites(masses, positions)
    normal = body.axes[2]
    # Two sites off the plane (TIP5P-like) and one in it (TIP4P-like).
    extra = body.center + np.array([0.03 * normal + 0.01 * body.axes[0], -0.04 * normal, 0.02 * body.axes[1]])
    return body.with_massless_sites(extra)


def test_massless_sites_leave_the_frame_and_mass_unchanged():
    masses, positions, _ = BODY_SITES["spatial"]
    body = RigidBody.from_sites(masses, positions)
    extra = np.array([[0.3, -0.2, 0.1], [0.05, 0.05, 0.05]])
    carried = body.with_massless_sites(extra)
    assert carried.n_sites == body.n_sites + 2 and carried.n_massless == 2
    assert carried.mass == body.mass and np.array_equal(carried.lambdas, body.lambdas)
    np.testing.assert_allclose(carried.site_positions(body.center, body.axes)[-2:], extra, atol=1e-15)
    # Moved rigidly with the body: r_i = R + sum_k x_ik u_k for any rotation Q (axes = axes0 Q^T).
    rotation = random_rotation(np.random.default_rng(1))
    center = np.array([1.0, 2.0, 3.0])
    moved = carried.site_positions(center, body.axes @ rotation.T)
    np.testing.assert_allclose(moved[-2:], center + (extra - body.center) @ rotation.T, atol=1e-14)


def test_linear_body_carries_massless_sites_on_its_line_only():
    masses, positions, _ = BODY_SITES["linear2"]
    body = RigidBody.from_sites(masses, positions)
    midpoint = positions.mean(axis=0)
    assert body.with_massless_sites(midpoint[None]).n_massless == 1
    with pytest.raises(ValueError, match="off the line of a linear body"):
        body.with_massless_sites(midpoint[None] + [0.0, 0.0, 0.01])
    with pytest.raises(ValueError, match="point mass cannot carry"):
        RigidBody.point_mass(1.0).with_massless_sites([[0.0, 0.0, 0.0]])


def test_off_plane_sites_use_u1_cross_u2_not_a_stale_third_axis():
    body = _planar_with_lone_pairs()
    bodies = RigidBodySet([body])
    axes = body.axes[None].copy()
    exact = bodies.site_positions(body.center[None], axes)
    stale = axes.copy()
    stale[0, 2] += 0.1  # a third row off u_1 x u_2, as inside a scheme's stage
    np.testing.assert_array_equal(bodies.site_positions(body.center[None], stale), exact)


def test_generalized_forces_of_off_plane_sites_are_minus_gradients_in_the_dynamical_axes():
    """F_R, and the torque from the dynamical rows F_1, F_2 alone, against central differences of phi.

    phi is a smooth external field on every site, the massless ones included; the body is
    translated along e_a and rotated about e_a (about its centre), with u_3 following as u_1 x u_2.
    Without the chain rule through u_3 the force on the off-plane sites would be lost from F_1, F_2.
    """
    body = _planar_with_lone_pairs()
    bodies = RigidBodySet([body])
    rng = np.random.default_rng(7)
    field = rng.normal(size=(body.n_sites, 3))

    def potential(sites):
        return float(np.sum(field * np.sin(4 * sites)) + np.sum(sites**2))

    def site_forces(sites):
        return -(4 * field * np.cos(4 * sites) + 2 * sites)

    rotation = random_rotation(rng)
    center, axes = np.array([[0.3, -0.1, 0.2]]), (body.axes @ rotation.T)[None]
    center_force, axis_forces = bodies.generalized_forces(site_forces(bodies.site_positions(center, axes)), axes)
    assert np.all(axis_forces[0, 2] == 0.0)
    torque = np.cross(axes[0, 0], axis_forces[0, 0]) + np.cross(axes[0, 1], axis_forces[0, 1])
    step = 1e-6
    for a in range(3):
        shift = np.zeros((1, 3))
        shift[0, a] = step
        fd_force = -(
            potential(bodies.site_positions(center + shift, axes))
            - potential(bodies.site_positions(center - shift, axes))
        ) / (2 * step)
        angle = np.zeros(3)
        angle[a] = step
        plus, minus = _rotated(axes, angle), _rotated(axes, -angle)
        fd_torque = -(
            potential(bodies.site_positions(center, plus)) - potential(bodies.site_positions(center, minus))
        ) / (2 * step)
        # Central differences: error ~ step^2 * phi''' ~ 1e-12 * 64 |field|; round-off ~ 1e-16 / step.
        assert center_force[0, a] == pytest.approx(fd_force, abs=1e-8)
        assert torque[a] == pytest.approx(fd_torque, abs=1e-8)
    with pytest.raises(ValueError, match="need the axes"):
        bodies.generalized_forces(site_forces(bodies.site_positions(center, axes)))


def _rotated(axes, angle):
    """Axes (1, 3, 3) rotated by the rotation vector ``angle`` (Rodrigues)."""
    theta = np.linalg.norm(angle)
    k = angle / theta
    cross_matrix = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    rotation = np.eye(3) + np.sin(theta) * cross_matrix + (1 - np.cos(theta)) * cross_matrix @ cross_matrix
    return axes @ rotation.T


@pytest.mark.parametrize("method", ["paper", "splitting"])
def test_dynamics_with_off_plane_massless_sites_conserves_energy(method):
    """Two planar bodies with lone pairs interacting through their massless sites only (harmonic springs):
    all the torque comes through the chain rule, and the energy is conserved to the scheme's accuracy."""
    body = _planar_with_lone_pairs()
    n = body.n_sites

    def forces(sites):
        # Springs between corresponding massless sites of the two bodies, rest length 0.3 nm.
        a, b = sites[3:n], sites[n + 3 :]
        d = a - b
        r = np.linalg.norm(d, axis=1, keepdims=True)
        f = -500.0 * (r - 0.3) * d / r
        out = np.zeros_like(sites)
        out[3:n], out[n + 3 :] = f, -f
        return float(250.0 * np.sum((r - 0.3) ** 2)), out

    dynamics = AxisDynamics([body, body], forces, method=method, timestep=1e-3, start_timestep=2.5e-4, start_steps=8)
    rng = np.random.default_rng(3)
    centers = np.array([[0.0, 0.0, 0.0], [0.35, 0.05, 0.0]])
    axes = np.array([body.axes, body.axes @ random_rotation(rng).T])
    omega = rng.normal(size=(2, 3)) * 2.0
    dynamics.set_state(
        RigidState(0.0, centers, rng.normal(size=(2, 3)) * 0.2, axes, np.cross(omega[:, None, :], axes))
    )
    energies = []
    for _ in range(200):
        dynamics.step()
        energies.append(dynamics.energies()["total"])
    energies = np.array(energies)
    # Rotational kinetic energy of order 0.5 I omega^2 ~ 1e-2 kJ/mol exchanged with the springs; at 1 fs
    # and omega ~ 2/ps (h omega ~ 2e-3) a second-order scheme keeps E to ~(h omega)^2 ~ 1e-5 relative.
    scale = np.abs(energies).max()
    assert np.ptp(energies) / scale < 1e-4
