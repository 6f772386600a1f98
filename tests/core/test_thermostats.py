"""Rigid-body thermostats: the exact O steps, canonical kinetic energies, reduction to NVE, seeds, checkpoints."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from scipy import stats

from omm_axes import AxisDynamics, RigidBody
from omm_axes.core import splitting as sp
from omm_axes.core import thermostats as th
from omm_axes.core.rigidbody import RigidBodySet
from omm_axes.models.propane import build_propane
from omm_axes.units import BOLTZMANN
from tests.bodies import BODY_SITES, rigid_site_state

TEMPERATURE = 300.0
KT = BOLTZMANN * TEMPERATURE


def _free_bodies(copies: int = 8) -> RigidBodySet:
    """``copies`` each of a planar, a 3-D and a linear body and a point mass."""
    kinds = [RigidBody.from_sites(*BODY_SITES[name][:2]) for name in ("planar", "spatial", "linear2")]
    return RigidBodySet((kinds + [RigidBody.point_mass(20.0)]) * copies)


def _rest_state(bodies: RigidBodySet, rng: np.random.Generator) -> sp.SplittingState:
    """Bodies at rest at random places and orientations (the thermostat has to heat them)."""
    axes = []
    for body in bodies.bodies:
        if body.kind == "point":
            axes.append(np.eye(3))
        else:
            axes.append(rigid_site_state(body, rng)[3])
    n = bodies.n_bodies
    zeros = np.zeros((n, 3))
    return sp.SplittingState(rng.normal(size=(n, 3)), zeros, np.array(axes), zeros, zeros, np.zeros((n, 3, 3)))


def _no_forces(centers, axes):
    return np.zeros_like(centers), np.zeros_like(axes)


def _kinetic_parts(state: sp.SplittingState, bodies: RigidBodySet) -> tuple[float, float]:
    translational = float(0.5 * (state.center_momenta**2).sum(axis=1) @ (1.0 / bodies.masses))
    return translational, float(sp.kinetic_energy(state, bodies).sum() - translational)


def test_ornstein_uhlenbeck_step_has_the_exact_mean_and_variance_of_the_process():
    # After k steps of h from a fixed P0 the exact OU solution has mean c^k P0 and variance
    # (1 - c^(2k)) m kT (eq. (5)); ditto for L_k with I_k (eq. (6)). With M independent copies
    # the sample mean has standard error sqrt(var / M) and the sample variance relative error
    # sqrt(2 / M); the bounds are 5 of those (fixed seed).
    m = 50_000
    masses = np.full(m, 40.0)
    inertia = np.tile([0.0, 0.3, 0.7], (m, 1))  # a linear-like zero component must stay zero
    bodies = SimpleNamespace(masses=masses, moments_of_inertia=inertia)
    p0, l0 = np.full((m, 3), 3.0), np.tile([0.0, 1.0, -2.0], (m, 1))
    gamma, gamma_r, h, k = 7.0, 3.0, 0.01, 5
    p, angular = p0, l0
    for step in range(k):
        p, angular = th.ornstein_uhlenbeck(
            p, angular, bodies, h, TEMPERATURE, gamma, gamma_r, th.step_generator(11, step)
        )  # type: ignore[arg-type]
    c, c_r = math.exp(-gamma * h * k), math.exp(-gamma_r * h * k)
    var_p = (1 - c**2) * 40.0 * KT
    np.testing.assert_allclose(p.mean(axis=0), c * 3.0, atol=5 * math.sqrt(var_p / m))
    np.testing.assert_allclose(p.var(axis=0), var_p, rtol=5 * math.sqrt(2 / m))
    var_l = (1 - c_r**2) * inertia[0, 1:] * KT
    assert np.all(np.abs(angular[:, 1:].mean(axis=0) - c_r * l0[0, 1:]) < 5 * np.sqrt(var_l / m))
    assert np.all(np.abs(angular[:, 1:].var(axis=0) / var_l - 1) < 5 * math.sqrt(2 / m))
    assert np.all(angular[:, 0] == 0.0)


@pytest.mark.parametrize("rotational_friction", [None, 150.0])
def test_langevin_free_bodies_reach_equipartition(rotational_friction):
    # Free bodies: translation is exact and the free-rotor composition keeps T to O((omega h)^2)
    # ~ 1e-4 here, so the kinetic energies are canonical: K_trans ~ (kT/2) chi2(d_t) with
    # d_t = 3 n, K_rot ~ (kT/2) chi2(d_r) with d_r = 3 n_rotors + 2 n_linear. Sampled every
    # 10 steps (momentum correlation c^10 <= exp(-3), energy correlation <= exp(-6) for gamma h = 0.5
    # and gamma_r h >= 0.3) the samples are independent; the mean of M of them has relative
    # standard error sqrt(2 / (d M)). Bound: 4 standard errors (fixed seed).
    bodies = _free_bodies(32)
    thermostat = th.LangevinThermostat(TEMPERATURE, 250.0, rotational_friction, seed=5)
    state = _rest_state(bodies, np.random.default_rng(1))
    h, every, samples = 0.002, 10, 300
    translational, rotational = [], []
    for step in range(every * (samples + 2)):
        state = th.thermostatted_step(state, _no_forces, bodies, h, thermostat, step)
        if step >= 2 * every and step % every == 0:
            t, r = _kinetic_parts(state, bodies)
            translational.append(t)
            rotational.append(r)
    d_t = 3 * bodies.n_bodies
    d_r = int((bodies.moments_of_inertia > 0).sum())
    assert d_r == 3 * 64 + 2 * 32
    for values, dof in ((translational, d_t), (rotational, d_r)):
        mean = np.mean(values) / (0.5 * dof * KT)
        assert mean == pytest.approx(1.0, abs=4 * math.sqrt(2 / (dof * len(values))))
    # Each principal component alone: <L_k^2 / I_k> = kT (the per-component moments are honoured).
    inertia = bodies.moments_of_inertia
    ratio = np.divide(state.body_angular_momenta**2, inertia, out=np.zeros_like(inertia), where=inertia > 0)
    assert np.all(state.body_angular_momenta[inertia == 0] == 0.0)
    assert ratio[inertia > 0].mean() / KT == pytest.approx(1.0, abs=4 * math.sqrt(2 / d_r))


def test_bussi_kinetic_energy_step_samples_the_gamma_distribution():
    # Iterating (8) alone with c = 0.5 and taking every 12th value (correlation 0.5^12 = 2e-4)
    # gives independent draws of K; against gamma(N_f / 2, kT) a KS test is passed at p > 1e-3
    # (a correct formula fails with probability 1e-3 for a random seed; this seed is fixed), while
    # the same draws reject a gamma of 10% fewer degrees of freedom (the test has power).
    dof, target, kinetic = 40, 0.5 * 40 * KT, 0.01
    values = []
    for step in range(12 * 2000):
        kinetic = th.rescaled_kinetic_energy(kinetic, target, dof, 0.5, th.step_generator(3, step))
        if step % 12 == 11:
            values.append(kinetic)
    assert stats.kstest(values, stats.gamma(0.5 * dof, scale=KT).cdf).pvalue > 1e-3
    assert stats.kstest(values, stats.gamma(0.5 * 36, scale=KT).cdf).pvalue < 1e-6


def test_csvr_free_bodies_have_the_canonical_total_kinetic_energy():
    # CSVR moves K exactly along (7): sampled every 8 tau (correlation exp(-8) in K) the total
    # kinetic energy of free bodies is gamma(N_f / 2, kT); KS at p > 1e-3 as above, and the
    # rescaling keeps the zero total momentum and the zero L_1 of linear bodies.
    bodies = _free_bodies(4)
    thermostat = th.CSVRThermostat(TEMPERATURE, 0.002, seed=9)
    state = _rest_state(bodies, np.random.default_rng(2))
    momenta = np.random.default_rng(0).normal(size=(bodies.n_bodies, 3))
    state = sp.SplittingState(
        state.centers,
        momenta - bodies.masses[:, None] * (momenta.sum(axis=0) / bodies.masses.sum()),
        state.axes,
        np.where(bodies.moments_of_inertia > 0, 0.1, 0.0),
        state.center_forces,
        state.axis_forces,
    )
    h, every = 0.002, 8
    values = []
    for step in range(every * 600):
        state = th.thermostatted_step(state, _no_forces, bodies, h, thermostat, step)
        if step % every == every - 1 and step > 2 * every:
            values.append(float(sp.kinetic_energy(state, bodies).sum()))
    dof = bodies.degrees_of_freedom
    assert stats.kstest(values, stats.gamma(0.5 * dof, scale=KT).cdf).pvalue > 1e-3
    assert stats.kstest(values, stats.gamma(0.5 * (dof - 6), scale=KT).cdf).pvalue < 1e-3
    np.testing.assert_allclose(state.center_momenta.sum(axis=0), 0.0, atol=1e-12)
    assert np.all(state.body_angular_momenta[bodies.moments_of_inertia == 0] == 0.0)


def _propane_dynamics(thermostat=None, cells=1, seed=2, timestep=0.002):
    box = build_propane(cells=cells, temperature=TEMPERATURE, seed=seed)
    options = None if thermostat is None else {"thermostat": thermostat}
    dynamics = AxisDynamics(
        box.rigid_bodies(),
        box.lennard_jones(0.45 if cells == 1 else 0.9, 0.35 if cells == 1 else 0.8),
        method="splitting",
        timestep=timestep,
        method_options=options,
    )
    dynamics.set_site_state(box.positions, box.velocities)
    return dynamics


def test_zero_friction_is_the_nve_splitting_with_two_half_rotor_flows():
    # With gamma = 0 the O step is the identity (c = 1, no noise), so (1) is the splitting with A(h)
    # replaced by A(h/2) A(h/2): the rotor sequence of h/2 taken twice, whose adjacent rotations about
    # u_1 merge exactly. Agreement to round-off over 50 steps of propane.
    half = [(axis, fraction / 2) for axis, fraction in sp.ROTOR_SEQUENCE]
    doubled = tuple(half + half)
    dynamics = _propane_dynamics()
    bodies, forces = dynamics.bodies, dynamics.form.generalized_forces
    centers, velocities, axes, axes_velocity = (
        dynamics.state.centers,
        dynamics.state.center_velocities,
        dynamics.state.axes,
        dynamics.state.axes_velocity,
    )
    start = sp.initial_state(bodies, centers, velocities, axes, axes_velocity, forces)
    nve, langevin = start, start
    thermostat = th.LangevinThermostat(TEMPERATURE, 0.0, seed=1)
    for step in range(50):
        nve = sp.splitting_step(nve, forces, bodies, 0.004, doubled)
        langevin = th.thermostatted_step(langevin, forces, bodies, 0.004, thermostat, step)
    np.testing.assert_allclose(langevin.centers, nve.centers, rtol=0, atol=1e-12)
    np.testing.assert_allclose(langevin.axes, nve.axes, rtol=0, atol=1e-12)
    np.testing.assert_allclose(langevin.center_momenta, nve.center_momenta, rtol=0, atol=1e-9)
    np.testing.assert_allclose(langevin.body_angular_momenta, nve.body_angular_momenta, rtol=0, atol=1e-10)
    # and the NVE energy is conserved as by the splitting itself (a few 1e-5 relative at 4 fs)
    assert abs(sp.kinetic_energy(langevin, bodies).sum() - sp.kinetic_energy(start, bodies).sum()) < 5.0
    # A small friction perturbs the run by O(sqrt(gamma h)) noise, not more: the limit is continuous.
    weak = th.LangevinThermostat(TEMPERATURE, 1e-8, seed=1)
    perturbed = start
    for step in range(50):
        perturbed = th.thermostatted_step(perturbed, forces, bodies, 0.004, weak, step)
    assert 0 < np.abs(perturbed.centers - langevin.centers).max() < 1e-5


def test_same_seed_same_run_other_seed_other_run_and_checkpoint_continues():
    def run(seed, steps=20):
        dynamics = _propane_dynamics(th.LangevinThermostat(TEMPERATURE, 5.0, 2.0, seed=seed))
        dynamics.step(steps)
        return dynamics

    a, b, c = run(4), run(4), run(5)
    np.testing.assert_array_equal(a.site_positions(), b.site_positions())
    assert np.abs(a.site_positions() - c.site_positions()).max() > 1e-6
    # Checkpoint at step 20, continue 20 steps in a fresh dynamics: bit-identical to 40 in one go.
    checkpoint = a.checkpoint()
    whole = run(4, 40)
    resumed = _propane_dynamics(th.LangevinThermostat(TEMPERATURE, 5.0, 2.0, seed=4))
    resumed.restore(checkpoint)
    resumed.step(20)
    np.testing.assert_array_equal(resumed.site_positions(), whole.site_positions())
    np.testing.assert_array_equal(resumed.site_velocities(), whole.site_velocities())


def test_changed_temperature_takes_effect_at_the_next_step():
    # The scheme reads the thermostat at every step: a run heated from 300 K to 600 K settles at 600 K.
    thermostat = th.CSVRThermostat(TEMPERATURE, 0.01, seed=3)
    dynamics = _propane_dynamics(thermostat)
    dynamics.step(100)
    thermostat.temperature = 600.0
    temperatures = []
    for _ in range(40):
        dynamics.step(10)
        temperatures.append(dynamics.temperature(removed_degrees_of_freedom=0))
    # 2 molecules, 12 dof: T fluctuates by sqrt(2/12) ~ 40%; the mean of 30 samples 10 tau... apart
    # has a standard error ~ 600 * 0.41 / sqrt(30) = 45 K; 300 K is 6 of those away.
    assert np.mean(temperatures[10:]) == pytest.approx(600.0, abs=4 * 45.0)


def test_seed_zero_chooses_a_seed_and_bad_parameters_are_refused():
    assert th.LangevinThermostat(TEMPERATURE, 1.0).seed != 0
    with pytest.raises(ValueError, match="friction must be"):
        th.LangevinThermostat(TEMPERATURE, -1.0)
    with pytest.raises(ValueError, match="relaxation_time must be positive"):
        th.CSVRThermostat(TEMPERATURE, 0.0)
    with pytest.raises(TypeError, match="thermostat must have an apply"):
        AxisDynamics(_free_bodies(1).bodies, None, method="splitting", method_options={"thermostat": 3})


def _propane_part_temperatures(thermostat, timestep, equilibration, samples, every):
    """Translational and rotational temperatures (3N dof each) of 16 propane molecules, every ``every`` steps."""
    dynamics = _propane_dynamics(thermostat, cells=2, seed=3, timestep=timestep)
    dynamics.step(equilibration)
    n, parts = dynamics.bodies.n_bodies, []
    for _ in range(samples):
        dynamics.step(every)
        kinetic = dynamics.kinetic_energies()
        parts.append([kinetic["kinetic_translational"], kinetic["kinetic_rotational"]])
    return 2 * np.array(parts) / (3 * n * BOLTZMANN)


def _block_means(values, blocks=20):
    means = np.asarray(values).reshape(blocks, -1).mean(axis=1)
    return means.mean(), means.std(ddof=1) / math.sqrt(blocks)


def test_langevin_propane_mean_temperature_within_three_block_errors():
    # 16 propane molecules (Lennard-Jones, NumPy backend), Langevin at 300 K, gamma = 10/ps, 2 fs:
    # after 1 ps of equilibration, 2000 steps in 20 blocks of 0.2 ps (longer than the 0.05 ps
    # relaxation time of T under this friction); the mean temperature, and that of translation and
    # of rotation each (48 dof each), are within 3 block errors of 300 K (the O(h^2) bias of BAOAB's
    # kinetic temperature is far below them at 2 fs).
    parts = _propane_part_temperatures(th.LangevinThermostat(TEMPERATURE, 10.0, seed=21), 0.002, 500, 2000, 1)
    mean, error = _block_means(parts.mean(axis=1))
    assert abs(mean - TEMPERATURE) < 3 * error
    assert error < 10.0  # the test can fail: 96 dof give block errors of a few K
    for part in parts.T:
        mean, error = _block_means(part)
        assert abs(mean - TEMPERATURE) < 3 * error


@pytest.mark.slow
def test_long_langevin_propane_has_both_temperatures_within_three_block_errors():
    # 160 ps at 4 fs sampled every 0.1 ps: 1600 samples in 20 blocks of 8 ps; the block errors are
    # about 1.5 K (0.5 %, measured), so a bias of translation against rotation of 1.5 % would be seen.
    parts = _propane_part_temperatures(th.LangevinThermostat(TEMPERATURE, 10.0, seed=8), 0.004, 2000, 1600, 25)
    for part in parts.T:
        mean, error = _block_means(part)
        assert error < 3.0 and abs(mean - TEMPERATURE) < 3 * error


@pytest.mark.slow
def test_long_csvr_propane_holds_the_total_temperature_and_shares_it_slowly():
    # CSVR acts on the total kinetic energy only: its mean is held (block error ~1.3 K, measured), while
    # translation and rotation share it through the collisions alone, which on 16 molecules is slow (block
    # errors of the parts ~6 K with 8 ps blocks, measured): each part is only checked within 3 of them.
    parts = _propane_part_temperatures(th.CSVRThermostat(TEMPERATURE, 0.1, seed=8), 0.004, 2000, 1600, 25)
    mean, error = _block_means(parts.mean(axis=1))
    assert error < 3.0 and abs(mean - TEMPERATURE) < 3 * error
    for part in parts.T:
        mean, error = _block_means(part)
        assert abs(mean - TEMPERATURE) < 3 * error
