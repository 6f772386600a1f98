"""Half-step momenta of the thermostatted splitting: Maxwell-distributed where the boundary momenta are not.

For a harmonic well of frequency omega, BAOAB's stationary density is a Gaussian whose covariance
solves the discrete Lyapunov equation C = M C M^T + Q Q^T of the linear step map; the tests solve it
here with scipy, independently of the code, and compare both estimators with it (module docstring of
:mod:`omm_axes.core.schemes.thermostatted`, eq. (1)).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import solve_discrete_lyapunov

from omm_axes import AxisDynamics, RigidBody
from omm_axes.core import splitting as sp
from omm_axes.core.rigidbody import RigidBodySet
from omm_axes.core.thermostats import LangevinThermostat
from omm_axes.units import BOLTZMANN
from tests.bodies import BODY_SITES

TEMPERATURE = 300.0
KT = BOLTZMANN * TEMPERATURE


def baoab_stationary(omega_h: float, gamma_h: float) -> tuple[float, float]:
    """<p^2> / (m kT) at the step boundary and at the half step for a harmonic mode (m = kT = omega = 1)."""
    h = omega_h
    kick = np.array([[1.0, 0.0], [-0.5 * h, 1.0]])
    drift = np.array([[1.0, 0.5 * h], [0.0, 1.0]])
    c = math.exp(-gamma_h)
    step = kick @ drift @ np.diag([1.0, c]) @ drift @ kick
    noise = kick @ drift @ np.array([[0.0], [math.sqrt(1.0 - c * c)]])
    boundary = solve_discrete_lyapunov(step, noise @ noise.T)
    back = np.array([[1.0, 0.0], [0.5 * h, 1.0]])  # p' = p - (h/2) F = p + (h/2) q
    return float(boundary[1, 1]), float((back @ boundary @ back.T)[1, 1])


def test_lyapunov_solution_is_the_closed_form_of_baoab():
    # <q^2> = kT / omega^2 exactly, boundary <p^2> = 1 - (omega h)^2 / 4, half-step <p^2> = 1, for any friction.
    for omega_h in (0.3, 1.0, 1.7):
        for gamma_h in (0.05, 1.0):
            boundary, half = baoab_stationary(omega_h, gamma_h)
            assert boundary == pytest.approx(1.0 - omega_h**2 / 4.0, rel=1e-10)
            assert half == pytest.approx(1.0, rel=1e-10)


def _anchored(bodies, anchors, stiffness):
    """U = (kappa / 2) sum_i m_i |r_i - r_i^0|^2: omega^2 = kappa for the three translations and, to
    second order in the angle, for the three rotations about the principal axes (the moments cancel)."""
    weights = stiffness * bodies.site_masses[:, None]

    def forces(positions):
        displacement = positions - anchors
        return 0.5 * float((weights * displacement**2).sum()), -weights * displacement

    return forces


@pytest.mark.parametrize("omega_h", [0.5, 1.0])
def test_half_step_temperatures_are_the_bath_temperature_and_boundary_ones_are_low(omega_h):
    # 1500 water-shaped bodies in the anchored well, omega h = 0.5 and 1, gamma h = 0.5 (correlation
    # of a few steps), small angles (theta_rms ~ 0.03 rad: the anharmonic part is ~1e-3 relative).
    # 400 samples after 100 steps; 20 block means give the standard error sigma of each mean
    # temperature (~0.3 K here); the bounds are 5 sigma of the block error plus the anharmonic
    # 1e-3 relative. Expected: half step T (exactly, eq. (1)); boundary T (1 - (omega h)^2 / 4)
    # from the Lyapunov solution, 0.94 T and 0.75 T: the boundary one fails the first check by
    # 60 to 250 sigma.
    body = RigidBody.from_sites(*BODY_SITES["planar"][:2])
    n = 1500
    h = 0.002
    omega = omega_h / h
    bodies = RigidBodySet([body] * n)
    rng = np.random.default_rng(3)
    centers = rng.uniform(0, 20, (n, 3))
    anchors = bodies.site_positions(centers, bodies.reference_axes)
    dynamics = AxisDynamics(
        [body] * n,
        _anchored(bodies, anchors, omega**2),
        method="splitting",
        timestep=h,
        method_options={"thermostat": LangevinThermostat(TEMPERATURE, 0.5 / h, seed=11)},
    )
    dynamics.set_site_state(anchors)
    dynamics.step(100)
    samples = []
    for _ in range(400):
        dynamics.step(1)
        half, boundary = dynamics.reported_kinetic_energies(), dynamics.kinetic_energies()
        samples.append([half["kinetic_translational"], half["kinetic_rotational"]])
        samples[-1] += [boundary["kinetic_translational"], boundary["kinetic_rotational"]]
    temperatures = np.array(samples) * 2.0 / (3 * n * BOLTZMANN)
    blocks = np.array([chunk.mean(axis=0) for chunk in np.array_split(temperatures, 20)])
    means, errors = blocks.mean(axis=0), blocks.std(axis=0, ddof=1) / math.sqrt(20)
    boundary_ratio, half_ratio = baoab_stationary(omega_h, 0.5)
    expected = TEMPERATURE * np.array([half_ratio, half_ratio, boundary_ratio, boundary_ratio])
    assert np.all(np.abs(means - expected) < 5 * errors + 1e-3 * TEMPERATURE), (means, errors, expected)
    assert np.all(np.abs(means[2:] - TEMPERATURE) > 20 * errors[2:])


def test_half_step_velocities_invert_exactly_and_leave_the_state_alone():
    # (1) and its inverse: taking the reported velocities back as half-step ones rebuilds the
    # boundary state to round-off; reading them changes nothing stored.
    body = RigidBody.from_sites(*BODY_SITES["planar"][:2])
    linear = RigidBody.from_sites(*BODY_SITES["linear2"][:2])
    bodies_list = [body, linear] * 5
    rng = np.random.default_rng(5)
    dynamics = AxisDynamics(
        bodies_list,
        lambda positions: (0.0, -50.0 * (positions - 1.0) ** 3),
        method="splitting",
        timestep=0.003,
        method_options={"thermostat": LangevinThermostat(TEMPERATURE, 2.0, seed=4)},
    )
    sites = dynamics.site_positions() + rng.normal(scale=0.02, size=(dynamics.bodies.n_sites, 3))
    dynamics.set_site_state(sites, rng.normal(size=sites.shape))
    dynamics.step(5)
    before = dynamics.checkpoint()
    stored = dynamics.site_velocities()
    reported = dynamics.reported_site_velocities()
    assert not np.allclose(reported, stored)
    np.testing.assert_array_equal(dynamics.checkpoint().state, before.state)
    positions = dynamics.site_positions()
    dynamics.set_site_state(positions, reported)
    dynamics.take_half_step_velocities()
    np.testing.assert_allclose(dynamics.site_velocities(), stored, rtol=0, atol=1e-12)
    np.testing.assert_allclose(dynamics.reported_site_velocities(), reported, rtol=0, atol=1e-12)


def test_half_step_momenta_are_a_backward_half_kick():
    # P' = P - (h/2) F_R and L'_k = L_k - (h/2) u_k.(sum_i d_i x f_i), the torque from the site forces directly.
    body = RigidBody.from_sites(*BODY_SITES["spatial"][:2])
    rng = np.random.default_rng(8)
    field = rng.normal(size=(3, 3))

    def forces(positions):
        return 0.0, positions @ field  # a non-conservative but position-only field is enough for (1)

    h = 0.004
    dynamics = AxisDynamics(
        [body] * 3,
        forces,
        method="splitting",
        timestep=h,
        method_options={"thermostat": LangevinThermostat(TEMPERATURE, 1.0, seed=2)},
    )
    sites = dynamics.site_positions() + rng.normal(scale=0.05, size=(dynamics.bodies.n_sites, 3))
    dynamics.set_site_state(sites, rng.normal(size=sites.shape))
    dynamics.step(3)
    state = dynamics.state
    bodies = dynamics.bodies
    site_forces = forces(dynamics.site_positions())[1]
    arms = dynamics.site_positions() - state.centers[bodies.site_body]
    force = np.zeros((3, 3))
    torque = np.zeros((3, 3))
    np.add.at(force, bodies.site_body, site_forces)
    np.add.at(torque, bodies.site_body, np.cross(arms, site_forces))
    spin = sp.angular_momenta_from_velocities(state.axes, state.axes_velocity, bodies.lambdas)
    expected_spin = spin - 0.5 * h * np.einsum("bjd,bd->bj", state.axes, torque)
    center_velocities, axes_velocity = dynamics.reported_velocities()
    np.testing.assert_allclose(center_velocities, state.center_velocities - 0.5 * h * force / bodies.masses[:, None])
    np.testing.assert_allclose(
        sp.angular_momenta_from_velocities(state.axes, axes_velocity, bodies.lambdas), expected_spin, atol=1e-12
    )
