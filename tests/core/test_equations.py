"""Equations of motion checked against independent solutions (Euler's equations, H* by finite
differences, the generalized-coordinate equation of section 3.3 solved by DOP853, the other form)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from omm_axes import AxisDynamics, RigidBody
from omm_axes.core import correction as corr
from omm_axes.core import equations as eq
from omm_axes.core.schemes import RK5, RungeKutta
from omm_axes.models.propane import build_propane
from tests.bodies import BODY_SITES, random_rotation, rigid_site_state


def _batch(*arrays):
    return tuple(np.asarray(a, dtype=float)[None] for a in arrays)


def test_lagrangian_acceleration_matches_euler_equations(body):
    """(3.11)-(3.14) give u_k-ddot = alpha x u_k + omega x (omega x u_k) with I alpha = tau - omega x I omega."""
    rng = np.random.default_rng(11)
    positions, _, center, axes, _, omega = rigid_site_state(body, rng)
    site_forces = rng.normal(size=positions.shape) * 50
    _, axis_forces = body.generalized_forces(site_forces)
    relative = positions - center
    inertia = np.einsum("i,ij->", body.masses, relative**2) * np.eye(3)
    inertia -= np.einsum("i,ia,ib->ab", body.masses, relative, relative)
    torque = np.cross(relative, site_forces).sum(axis=0)
    alpha = np.linalg.lstsq(inertia, torque - np.cross(omega, inertia @ omega), rcond=1e-12)[0]
    expected = np.cross(alpha, axes) + np.cross(omega, np.cross(omega, axes))
    axes_velocity = np.cross(omega, axes)
    acceleration = eq.lagrangian_axes_acceleration(
        *_batch(axes, axes_velocity, body.lambdas, axis_forces), (body.lambdas > 0)[None]
    )[0]
    n = body.n_axes
    np.testing.assert_allclose(acceleration[:n], expected[:n], rtol=1e-10, atol=1e-9 * np.abs(expected).max())
    assert np.all(acceleration[n:] == 0)


def test_multipliers_are_symmetric_and_vanish_for_non_dynamical_axes(body):
    rng = np.random.default_rng(2)
    positions, _, _, axes, _, omega = rigid_site_state(body, rng)
    _, axis_forces = body.generalized_forces(rng.normal(size=positions.shape))
    mu = eq.axis_multipliers(
        *_batch(axes, np.cross(omega, axes), body.lambdas, axis_forces), (body.lambdas > 0)[None]
    )[0]
    np.testing.assert_allclose(mu, mu.T, atol=1e-12)
    assert np.all(mu[body.n_axes :] == 0) and np.all(mu[:, body.n_axes :] == 0)


def _random_momenta(body, axes, rng, gauge=True):
    """p_k = lambda_k u_k-dot + sum_l s_kl u_l (s symmetric): any gauge of (3.17)."""
    omega = 10 * rng.normal(size=3)
    if body.kind == "linear":
        omega -= omega.dot(axes[0]) * axes[0]
    velocity = np.cross(omega, axes)
    n = body.n_axes
    momenta = body.lambdas[:, None] * velocity
    if gauge:
        s = rng.normal(size=(n, n))
        momenta[:n] += ((s + s.T) @ axes[:n]) * body.lambdas.max()
    momenta[n:] = 0
    return momenta, velocity, omega


def test_hamiltonian_kinetic_energy_equals_site_kinetic_energy_in_any_gauge(body):
    rng = np.random.default_rng(4)
    axes = body.axes @ random_rotation(rng).T
    momenta, velocity, omega = _random_momenta(body, axes, rng)
    dynamical = (body.lambdas > 0)[None]
    relative = body.body_coordinates @ axes
    site_kinetic = 0.5 * body.masses @ np.sum(np.cross(omega, relative) ** 2, axis=1)
    assert eq.hamiltonian_kinetic_energy(*_batch(axes, momenta, body.lambdas), dynamical)[0] == pytest.approx(
        site_kinetic, rel=1e-12
    )
    rates, _ = eq.hamiltonian_rates(*_batch(axes, momenta, body.lambdas, np.zeros((3, 3))), dynamical)
    n = body.n_axes
    np.testing.assert_allclose(rates[0, :n], velocity[:n], atol=1e-10 * np.abs(velocity).max())
    spin = eq.angular_momentum(*_batch(axes, velocity, body.lambdas))[0]
    np.testing.assert_allclose(np.cross(axes, momenta).sum(axis=0), spin, atol=1e-12 * np.abs(spin).max())


def test_hamiltonian_rates_are_gradients_of_h_star(body):
    """u-dot = dH*/dp and p-dot = F - dH*/du, by central differences of H* (3.20) off the gauge origin."""
    rng = np.random.default_rng(6)
    axes = body.axes @ random_rotation(rng).T
    momenta, _, _ = _random_momenta(body, axes, rng)
    lambdas, dynamical = body.lambdas[None], (body.lambdas > 0)[None]
    forces = rng.normal(size=(3, 3))
    forces[body.n_axes :] = 0

    def h_star(u, p):
        return eq.hamiltonian_kinetic_energy(u[None], p[None], lambdas, dynamical)[0]

    velocity, momenta_rate = eq.hamiltonian_rates(axes[None], momenta[None], lambdas, forces[None], dynamical)
    step = 1e-6
    for k in range(body.n_axes):
        for d in range(3):
            e = np.zeros((3, 3))
            e[k, d] = step
            dh_dp = (h_star(axes, momenta + e) - h_star(axes, momenta - e)) / (2 * step)
            dh_du = (h_star(axes + e, momenta) - h_star(axes - e, momenta)) / (2 * step)
            assert velocity[0, k, d] == pytest.approx(dh_dp, rel=1e-6, abs=1e-6)
            assert momenta_rate[0, k, d] == pytest.approx(forces[k, d] - dh_du, rel=1e-6, abs=1e-5)


# -- Section 3.3: a planar rigid body in a potential of its angle ------------------------------------------


# phi = -a u_1.e_1 - b (u_2.e_1)^2 = -a cos(w) - b sin(w)^2 for u_1 = (cos w, sin w), u_2 = (-sin w, cos w).
PLANAR_LAMBDAS = np.array([0.7, 0.3])  # dalton nm^2
FIELD_A, FIELD_B = 2.0, 1.5  # kJ/mol


def _planar_axis_forces(axes):
    """F_k = -dphi/du_k for axes of shape (n, 2, 2): F_1 = a e_1, F_2 = 2 b (u_2.e_1) e_1."""
    forces = np.zeros_like(axes)
    forces[:, 0, 0] = FIELD_A
    forces[:, 1, 0] = 2 * FIELD_B * axes[:, 1, 0]
    return forces


def _generalized_angle(theta0, omega0, times):
    """w(t) of (lambda_1 + lambda_2) w'' = -dphi/dw = -a sin w + 2 b sin w cos w, by DOP853."""

    def rates(_, z):
        return [z[1], (-FIELD_A * np.sin(z[0]) + FIELD_B * np.sin(2 * z[0])) / PLANAR_LAMBDAS.sum()]

    solution = solve_ivp(rates, (times[0], times[-1]), [theta0, omega0], "DOP853", times, rtol=1e-13, atol=1e-13)
    assert solution.success
    return solution.y[0]


def _axis_angle(form, theta0, omega0, h, steps):
    """w(t) from the axis equations (3.24) or (3.27) in d = 2: RK5 and the section-4 correction."""
    lambdas, dynamical = PLANAR_LAMBDAS[None], np.ones((1, 2), dtype=bool)
    c, s = np.cos(theta0), np.sin(theta0)
    axes = np.array([[[c, s], [-s, c]]])
    velocity = omega0 * np.array([[[-s, c], [-c, -s]]])
    second = velocity if form == "lagrangian" else eq.momenta_from_velocities(velocity, lambdas)

    def derivative(y):
        u, p = y[:4].reshape(1, 2, 2), y[4:].reshape(1, 2, 2)
        if form == "lagrangian":
            acceleration = eq.lagrangian_axes_acceleration(u, p, lambdas, _planar_axis_forces(u), dynamical)
            return np.concatenate([p.ravel(), acceleration.ravel()])
        return np.concatenate(
            [r.ravel() for r in eq.hamiltonian_rates(u, p, lambdas, _planar_axis_forces(u), dynamical)]
        )

    scheme = RungeKutta(RK5, h)
    y = np.concatenate([axes.ravel(), second.ravel()])
    angles = [theta0]
    for _ in range(steps):
        y = scheme.advance(derivative, y)
        u, p = y[:4].reshape(1, 2, 2), y[4:].reshape(1, 2, 2)
        u = corr.correct_axes_to_round_off(u, dynamical)
        if form == "lagrangian":
            p = corr.correct_axes_velocity(u, p, dynamical)
        y = np.concatenate([u.ravel(), p.ravel()])
        angles.append(np.arctan2(u[0, 0, 1], u[0, 0, 0]))
    return np.unwrap(angles)


def test_planar_axis_forces_give_the_generalized_coordinate_torque():
    """(3.26) in the paper's force form, F_1.u_2 - F_2.u_1, equals -dphi/dw."""
    thetas = np.linspace(-3.0, 3.0, 25)
    frames = np.array([[[np.cos(t), np.sin(t)], [-np.sin(t), np.cos(t)]] for t in thetas])
    forces = _planar_axis_forces(frames)
    torque = np.einsum("bd,bd->b", forces[:, 0], frames[:, 1]) - np.einsum("bd,bd->b", forces[:, 1], frames[:, 0])
    np.testing.assert_allclose(torque, -FIELD_A * np.sin(thetas) + FIELD_B * np.sin(2 * thetas), atol=1e-12)


def test_section_3_3_lagrangian_hamiltonian_and_generalized_coordinate_agree():
    """(3.24) and (3.27) on the axes of a planar body, integrated by RK5, against (3.26) solved by DOP853."""
    h, steps, theta0, omega0 = 0.01, 2000, 0.3, 1.0
    reference = _generalized_angle(theta0, omega0, np.arange(steps + 1) * h)
    crossings = np.sum(np.diff(np.sign(np.gradient(reference))) != 0)
    assert crossings >= 6, "the test should cover several oscillation periods"
    for form in ("lagrangian", "hamiltonian"):
        assert np.abs(_axis_angle(form, theta0, omega0, h, steps) - reference).max() < 1e-9


# -- The two forms agree on whole trajectories ---------------------------------------------------------------


def _trap(positions):
    """An anharmonic external trap: smooth, with torques on any body."""
    energy = np.sum(2.0 * positions**2 + 0.5 * positions**4) + np.sum(3.0 * positions[:, 0] * positions[:, 1])
    forces = -(4.0 * positions + 2.0 * positions**3)
    forces[:, 0] -= 3.0 * positions[:, 1]
    forces[:, 1] -= 3.0 * positions[:, 0]
    return float(energy), forces


@pytest.mark.parametrize("name", ["spatial", "planar", "linear2"])
def test_forms_agree_on_a_body_in_a_trap(name):
    masses, positions, _ = BODY_SITES[name]
    body = RigidBody.from_sites(masses, positions)
    rng = np.random.default_rng(9)
    sites, velocities, *_ = rigid_site_state(body, rng, speed=0.5)
    trajectories = {}
    for form in ("lagrangian", "hamiltonian"):
        dynamics = AxisDynamics([body], _trap, method="rk5", timestep=0.0005, form=form)
        dynamics.set_site_state(sites, velocities)
        dynamics.step(2000)
        trajectories[form] = dynamics.site_positions()
    assert np.abs(trajectories["lagrangian"] - trajectories["hamiltonian"]).max() < 1e-9


def test_forms_agree_on_propane():
    box = build_propane(cells=2, temperature=300.0, seed=3)
    sites = {}
    for form in ("lagrangian", "hamiltonian"):
        dynamics = AxisDynamics(
            box.rigid_bodies(), box.lennard_jones(0.9, 0.7), method="rk5", timestep=0.001, form=form
        )
        dynamics.set_site_state(box.positions, box.velocities)
        dynamics.step(200)
        sites[form] = dynamics.site_positions()
    assert np.abs(sites["lagrangian"] - sites["hamiltonian"]).max() < 1e-9
