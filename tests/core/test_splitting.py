"""Splitting integrator: exact sub-flows, conversions, conservation, reversibility, order, agreement with RK5."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from omm_axes import AxisDynamics, RigidBody
from omm_axes.core import splitting as sp
from omm_axes.core.dynamics import RigidState
from omm_axes.core.rigidbody import RigidBodySet
from tests.bodies import BODY_SITES, random_rotation, rigid_site_state

KINDS = ("linear2", "linear3", "planar", "spatial", "symmetric_top")


def _no_forces(centers, axes):
    return np.zeros_like(centers), np.zeros_like(axes)


def _gram_deviation(axes):
    """max |u_i.u_j - delta_ij| over all three rows (the completions included) of every body."""
    return float(np.abs(np.einsum("bid,bjd->bij", axes, axes) - np.eye(3)).max())


def _placed(bodies, rng, speed=0.3):
    """Random centres, axes, centre velocities and angular velocities, built from rotations alone."""
    centers, axes, velocities, omegas = [], [], [], []
    for body in bodies:
        if body.kind == "point":
            centers.append(rng.normal(size=3))
            axes.append(np.eye(3))
            velocities.append(speed * rng.normal(size=3))
            omegas.append(np.zeros(3))
            continue
        _, _, center, axes_, velocity, omega = rigid_site_state(body, rng, speed=speed)
        centers.append(center)
        axes.append(axes_)
        velocities.append(velocity)
        omegas.append(omega)
    centers, axes, velocities, omegas = map(np.array, (centers, axes, velocities, omegas))
    return centers, axes, velocities, omegas, np.cross(omegas[:, None, :], axes)


def _free_rotor_reference(body_set, axes, spin, duration, only_axis=None):
    """DOP853 of u_k-dot = omega x u_k with omega = sum_j (L.u_j / I_j) u_j and L fixed in space.

    ``only_axis`` keeps one term of omega: the flow of L_k^2 / (2 I_k) alone.
    """
    inertia = body_set.moments_of_inertia

    def rate(_, y):
        u = y.reshape(-1, 3, 3)
        projections = np.einsum("bjd,bd->bj", u, spin)
        omega_body = np.divide(projections, inertia, out=np.zeros_like(projections), where=inertia > 0)
        if only_axis is not None:
            keep = np.zeros(3)
            keep[only_axis] = 1.0
            omega_body = omega_body * keep
        omega = np.einsum("bj,bjd->bd", omega_body, u)
        return np.cross(omega[:, None, :], u).ravel()

    solution = solve_ivp(rate, (0.0, duration), axes.ravel(), method="DOP853", rtol=1e-13, atol=1e-13)
    return solution.y[:, -1].reshape(-1, 3, 3)


def _bodies_of_every_kind():
    return [RigidBody.from_sites(*BODY_SITES[name][:2]) for name in KINDS] + [RigidBody.point_mass(5.0)]


class _TetheredSoftSpheres:
    """Sites tethered harmonically to anchors, plus a Gaussian repulsion between sites of different bodies."""

    def __init__(self, body_set, anchors, stiffness=200.0, height=5.0, width=0.3):
        self.anchors = anchors
        self.stiffness = stiffness
        self.height = height
        self.width = width
        self.other = body_set.site_body[:, None] != body_set.site_body[None, :]
        self.calls = 0

    def __call__(self, positions):
        self.calls += 1
        return self.energy_and_forces(positions)[1]

    def energy_and_forces(self, positions):
        stretch = positions - self.anchors
        energy = 0.5 * self.stiffness * np.sum(stretch**2)
        forces = -self.stiffness * stretch
        separation = positions[:, None, :] - positions[None, :, :]
        gauss = self.height * np.exp(-np.sum(separation**2, axis=-1) / (2 * self.width**2)) * self.other
        energy += 0.5 * gauss.sum()
        forces += np.sum((gauss / self.width**2)[:, :, None] * separation, axis=1)
        return energy, forces


def _forced_system(seed=3, bodies=None):
    rng = np.random.default_rng(seed)
    bodies = _bodies_of_every_kind() if bodies is None else bodies
    body_set = RigidBodySet(bodies)
    centers, axes, velocities, _, axes_velocity = _placed(bodies, rng)
    anchors = body_set.site_positions(centers, axes) + 0.02 * rng.normal(size=(body_set.n_sites, 3))
    model = _TetheredSoftSpheres(body_set, anchors)
    forces = sp.generalized_forces_from_sites(body_set, model)
    state = sp.initial_state(body_set, centers, velocities, axes, axes_velocity, forces)
    return body_set, model, forces, state


def _site_energy(body_set, model, state):
    """Total energy from site positions and site velocities only."""
    velocities = body_set.site_velocities(*sp.state_velocities(state, body_set))
    kinetic = 0.5 * body_set.site_masses @ np.sum(velocities**2, axis=1)
    return kinetic + model.energy_and_forces(body_set.site_positions(state.centers, state.axes))[0]


def _run(state, forces, body_set, timestep, steps):
    for _ in range(steps):
        state = sp.splitting_step(state, forces, body_set, timestep)
    return state


# -- identities and conversions --------------------------------------------------------------


def test_torque_from_generalized_forces_equals_site_torque(body):
    rng = np.random.default_rng(7)
    body_set = RigidBodySet([body])
    axes = (body.axes @ random_rotation(rng).T)[None]
    center = rng.normal(size=(1, 3))
    sites = body_set.site_positions(center, axes)
    site_forces = rng.normal(size=sites.shape)
    _, axis_forces = body_set.generalized_forces(site_forces)
    expected = np.cross(sites - center, site_forces).sum(axis=0)
    np.testing.assert_allclose(sp.torques(axes, axis_forces)[0], expected, rtol=0, atol=1e-14)


def test_angular_momentum_and_velocities_convert_both_ways(body):
    rng = np.random.default_rng(11)
    body_set = RigidBodySet([body])
    positions, velocities, center, axes, _, omega = rigid_site_state(body, rng)
    axes, axes_velocity = axes[None], np.cross(omega, axes)[None]
    momenta = sp.angular_momenta_from_velocities(axes, axes_velocity, body_set.lambdas)
    # Site-level spin angular momentum, in the body frame.
    spin = body.masses @ np.cross(positions - center, velocities - velocities.T @ body.masses / body.mass)
    np.testing.assert_allclose(momenta[0], axes[0] @ spin, rtol=1e-12, atol=1e-14)
    # L_k = I_k omega_k with the moments of each kind (planar: lambda_2, lambda_1, lambda_1 + lambda_2).
    lam = body.lambdas
    inertia = {"linear": [0, lam[0], lam[0]], "planar": [lam[1], lam[0], lam[0] + lam[1]]}.get(
        body.kind, [lam[1] + lam[2], lam[0] + lam[2], lam[0] + lam[1]]
    )
    np.testing.assert_allclose(momenta[0], np.multiply(inertia, axes[0] @ omega), rtol=1e-12, atol=1e-14)
    if body.kind == "linear":
        assert momenta[0, 0] == 0.0
    back = sp.velocities_from_angular_momenta(axes, momenta, body_set.moments_of_inertia)
    np.testing.assert_allclose(back, axes_velocity, rtol=0, atol=1e-12 * np.abs(axes_velocity).max())
    state = sp.initial_state(body_set, center[None], np.zeros((1, 3)), axes, axes_velocity, _no_forces)
    site_kinetic = 0.5 * body.masses @ np.sum((velocities - velocities.T @ body.masses / body.mass) ** 2, axis=1)
    assert sp.kinetic_energy(state, body_set)[0] == pytest.approx(site_kinetic, rel=1e-12)


# -- exact sub-flows ---------------------------------------------------------------------------


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("name", ["planar", "spatial"])
def test_principal_axis_rotation_is_the_exact_flow_of_its_term(name, axis):
    rng = np.random.default_rng(axis)
    body_set = RigidBodySet([RigidBody.from_sites(*BODY_SITES[name][:2])])
    _, axes, _, _, axes_velocity = _placed(body_set.bodies, rng, speed=1.0)
    momenta = sp.angular_momenta_from_velocities(axes, axes_velocity, body_set.lambdas)
    spin = sp.space_angular_momenta(axes, momenta)
    duration = 0.37
    new_axes, new_momenta = sp.principal_axis_rotation(axes, momenta, body_set.moments_of_inertia, axis, duration)
    reference = _free_rotor_reference(body_set, axes, spin, duration, only_axis=axis)
    assert abs(duration * momenta[0, axis] / body_set.moments_of_inertia[0, axis]) > 1.0  # a large angle
    np.testing.assert_allclose(new_axes, reference, rtol=0, atol=1e-11)
    np.testing.assert_allclose(new_momenta, np.einsum("bjd,bd->bj", new_axes, spin), rtol=0, atol=1e-12)
    np.testing.assert_allclose(sp.space_angular_momenta(new_axes, new_momenta), spin, rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", ["linear2", "linear3"])
def test_linear_rotor_is_exact_for_any_step(name):
    """Against DOP853 of the free linear rotor's own equation u-ddot = -|u-dot|^2 u."""
    rng = np.random.default_rng(5)
    body_set = RigidBodySet([RigidBody.from_sites(*BODY_SITES[name][:2])])
    _, axes, _, _, axes_velocity = _placed(body_set.bodies, rng, speed=1.0)
    state = sp.initial_state(body_set, np.zeros((1, 3)), np.zeros((1, 3)), axes, axes_velocity, _no_forces)
    duration = 0.8
    state = _run(state, _no_forces, body_set, duration / 3, 3)

    def rate(_, y):
        u, velocity = y[:3], y[3:]
        return np.concatenate([velocity, -np.dot(velocity, velocity) * u])

    start = np.concatenate([axes[0, 0], axes_velocity[0, 0]])
    reference = solve_ivp(rate, (0.0, duration), start, method="DOP853", rtol=1e-13, atol=1e-13).y[:, -1]
    assert np.linalg.norm(axes_velocity[0, 0]) * duration > 2.0  # more than two radians in three steps
    np.testing.assert_allclose(state.axes[0, 0], reference[:3], rtol=0, atol=1e-11)
    _, velocity = sp.state_velocities(state, body_set)
    np.testing.assert_allclose(velocity[0, 0], reference[3:], rtol=0, atol=1e-10)
    assert _gram_deviation(state.axes) < 1e-14
    assert np.linalg.det(state.axes[0]) == pytest.approx(1.0, abs=1e-14)


def test_rotation_about_a_principal_axis_is_stationary_and_exact():
    body_set = RigidBodySet([RigidBody.from_sites(*BODY_SITES["spatial"][:2])])
    rng = np.random.default_rng(2)
    axes = random_rotation(rng)[None]
    inertia = body_set.moments_of_inertia
    for axis in range(3):
        momenta = np.zeros((1, 3))
        momenta[0, axis] = 3.0 * inertia[0, axis]  # omega = 3 / ps
        state = sp.SplittingState(
            np.zeros((1, 3)), np.zeros((1, 3)), axes, momenta, *_no_forces(np.zeros((1, 3)), axes)
        )
        state = _run(state, _no_forces, body_set, 0.25, 4)  # 3 rad in four large steps
        reference = _free_rotor_reference(body_set, axes, sp.space_angular_momenta(axes, momenta), 1.0)
        np.testing.assert_allclose(state.axes, reference, rtol=0, atol=1e-11)
        np.testing.assert_array_equal(state.body_angular_momenta, momenta)


@pytest.mark.parametrize("name", ["spatial", "symmetric_top", "planar"])
def test_free_rotor_converges_to_euler_equations_at_second_order(name):
    body_set = RigidBodySet([RigidBody.from_sites(*BODY_SITES[name][:2])])
    rng = np.random.default_rng(9)
    _, axes, _, _, axes_velocity = _placed(body_set.bodies, rng, speed=0.5)
    momenta = sp.angular_momenta_from_velocities(axes, axes_velocity, body_set.lambdas)
    duration = 0.5
    reference = _free_rotor_reference(body_set, axes, sp.space_angular_momenta(axes, momenta), duration)
    errors = []
    for steps in (20, 40, 80):
        state = sp.SplittingState(
            np.zeros((1, 3)), np.zeros((1, 3)), axes, momenta, *_no_forces(np.zeros((1, 3)), axes)
        )
        state = _run(state, _no_forces, body_set, duration / steps, steps)
        errors.append(np.abs(state.axes - reference).max())
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    np.testing.assert_allclose(ratios, 4.0, rtol=0.1)


# -- free rotors: conservation and reversibility ------------------------------------------------


def test_orthonormality_is_kept_by_construction_for_ten_thousand_steps():
    rng = np.random.default_rng(4)
    bodies = [RigidBody.from_sites(*BODY_SITES[name][:2]) for name in KINDS]
    body_set = RigidBodySet(bodies)
    centers, axes, velocities, _, axes_velocity = _placed(bodies, rng)
    state = sp.initial_state(body_set, centers, velocities, axes, axes_velocity, _no_forces)
    assert _gram_deviation(axes) < 1e-15
    state = _run(state, _no_forces, body_set, 0.005, 10_000)
    # Round-off only: each step applies five rotations; a random walk of ~eps per rotation.
    assert _gram_deviation(state.axes) < 3e-14
    np.testing.assert_allclose(np.linalg.det(state.axes), 1.0, rtol=0, atol=1e-13)


def _asymmetric_rotor(seed=8):
    body_set = RigidBodySet([RigidBody.from_sites(*BODY_SITES["spatial"][:2])])
    rng = np.random.default_rng(seed)
    _, axes, _, _, axes_velocity = _placed(body_set.bodies, rng, speed=1.0)
    state = sp.initial_state(body_set, np.zeros((1, 3)), np.zeros((1, 3)), axes, axes_velocity, _no_forces)
    return body_set, state


def test_free_asymmetric_rotor_conserves_angular_momentum_and_bounds_the_energy_error():
    body_set, start = _asymmetric_rotor()
    spin = sp.space_angular_momenta(start.axes, start.body_angular_momenta)
    energy = sp.kinetic_energy(start, body_set)[0]
    largest = []
    for timestep in (0.004, 0.002):
        state, errors = start, []
        for _ in range(int(4.0 / timestep)):
            state = sp.splitting_step(state, _no_forces, body_set, timestep)
            errors.append(sp.kinetic_energy(state, body_set)[0] - energy)
        errors = np.abs(errors)
        final_spin = sp.space_angular_momenta(state.axes, state.body_angular_momenta)
        np.testing.assert_allclose(final_spin, spin, rtol=0, atol=1e-13 * np.linalg.norm(spin))
        assert np.linalg.norm(state.body_angular_momenta) == pytest.approx(np.linalg.norm(spin), rel=1e-14)
        half = errors.size // 2
        assert errors[half:].max() < 1.2 * errors[:half].max()  # bounded: no drift
        largest.append(errors.max())
    assert largest[0] / largest[1] == pytest.approx(4.0, rel=0.15)
    assert largest[0] < 1e-3 * energy


def test_free_rotor_is_time_reversible():
    body_set, start = _asymmetric_rotor()
    forward = _run(start, _no_forces, body_set, 0.01, 1000)
    back = _run(sp.reversed_momenta(forward), _no_forces, body_set, 0.01, 1000)
    np.testing.assert_allclose(back.axes, start.axes, rtol=0, atol=1e-12)
    np.testing.assert_allclose(back.body_angular_momenta, -start.body_angular_momenta, rtol=0, atol=1e-12)


def test_point_masses_only_translate():
    body_set = RigidBodySet([RigidBody.point_mass(2.0), RigidBody.point_mass(3.0)])
    centers, momenta = np.array([[0.0, 1.0, 2.0], [1.0, 0.0, 0.0]]), np.array([[1.0, 0.0, -2.0], [0.0, 3.0, 0.0]])
    axes = np.tile(np.eye(3), (2, 1, 1))
    state = sp.SplittingState(centers, momenta, axes, np.zeros((2, 3)), *_no_forces(centers, axes))
    state = _run(state, _no_forces, body_set, 0.1, 10)
    np.testing.assert_allclose(state.centers, centers + momenta / body_set.masses[:, None], rtol=0, atol=1e-14)
    np.testing.assert_array_equal(state.axes, axes)
    np.testing.assert_array_equal(state.body_angular_momenta, 0.0)


# -- with forces -------------------------------------------------------------------------------------


def test_one_force_evaluation_per_step():
    body_set, model, forces, state = _forced_system()
    assert model.calls == 1
    _run(state, forces, body_set, 0.002, 7)
    assert model.calls == 8


def test_trajectory_error_is_second_order():
    body_set, _, forces, start = _forced_system()
    duration = 0.2
    reference = _run(start, forces, body_set, duration / 1600, 1600)
    reference_sites = body_set.site_positions(reference.centers, reference.axes)
    errors = []
    for steps in (25, 50, 100):
        state = _run(start, forces, body_set, duration / steps, steps)
        errors.append(np.abs(body_set.site_positions(state.centers, state.axes) - reference_sites).max())
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    np.testing.assert_allclose(ratios, 4.0, rtol=0.1)


def test_energy_error_is_bounded_and_second_order_with_forces():
    body_set, model, forces, start = _forced_system()
    energy = _site_energy(body_set, model, start)
    largest = []
    for timestep, steps in ((0.004, 2500), (0.002, 5000)):
        state, errors = start, []
        for step in range(steps):
            state = sp.splitting_step(state, forces, body_set, timestep)
            if step % 10 == 0:
                errors.append(abs(_site_energy(body_set, model, state) - energy))
        errors = np.array(errors)
        half = errors.size // 2
        assert errors[half:].max() < 1.3 * errors[:half].max()  # no drift over 10 ps
        largest.append(errors.max())
    assert largest[0] / largest[1] == pytest.approx(4.0, rel=0.2)
    assert largest[1] < 1e-4 * energy
    assert _gram_deviation(state.axes) < 1e-13


def test_time_reversible_with_forces():
    body_set, _, forces, start = _forced_system()
    forward = _run(start, forces, body_set, 0.002, 500)
    back = sp.reversed_momenta(
        _run(sp.reversed_momenta(forward), forces, body_set, 0.002, 500),
    )
    np.testing.assert_allclose(back.centers, start.centers, rtol=0, atol=1e-12)
    np.testing.assert_allclose(back.axes, start.axes, rtol=0, atol=1e-12)
    np.testing.assert_allclose(back.center_momenta, start.center_momenta, rtol=0, atol=1e-11)
    np.testing.assert_allclose(back.body_angular_momenta, start.body_angular_momenta, rtol=0, atol=1e-11)


def test_agrees_with_rk5_on_propane_like_bodies():
    """The same trajectory as AxisDynamics' RK5 from the same velocities, converging at second order."""
    masses, positions, _ = BODY_SITES["planar"]
    bodies = [RigidBody.from_sites(masses, positions) for _ in range(4)] + [
        RigidBody.from_sites(*BODY_SITES["linear3"][:2]),
        RigidBody.from_sites(*BODY_SITES["spatial"][:2]),
    ]
    body_set, model, forces, start = _forced_system(seed=12, bodies=bodies)
    center_velocities, axes_velocity = sp.state_velocities(start, body_set)
    duration = 0.1
    rk5 = AxisDynamics(
        bodies, lambda x: model.energy_and_forces(x), method="rk5", timestep=duration / 400, correction="exact"
    )
    rk5.set_state(RigidState(0.0, start.centers, center_velocities, start.axes, axes_velocity))
    rk5.step(400)
    reference = rk5.site_positions()
    reference_velocities = rk5.site_velocities()
    errors = []
    for steps in (25, 50, 100):
        state = _run(start, forces, body_set, duration / steps, steps)
        errors.append(np.abs(body_set.site_positions(state.centers, state.axes) - reference).max())
    velocities = body_set.site_velocities(*sp.state_velocities(state, body_set))
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    np.testing.assert_allclose(ratios, 4.0, rtol=0.15)
    assert errors[-1] < 1e-5
    np.testing.assert_allclose(
        velocities, reference_velocities, rtol=0, atol=1e-5 * np.abs(reference_velocities).max()
    )
