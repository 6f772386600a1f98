"""AxisDynamics: conservation laws, constraint behaviour with and without the correction, input handling."""

from __future__ import annotations

import dataclasses

import numpy as np
import openmm.unit as unit
import pytest

from omm_axes import AxisDynamics, RigidBody, RigidBodySet
from omm_axes.core.correction import velocity_constraint_deviation
from omm_axes.core.forms import FORMS as FORMS_BY_NAME
from omm_axes.core.forms import Form
from omm_axes.forces import NoForces
from omm_axes.models.propane import build_propane
from tests.bodies import BODY_SITES, checkpoint_round_trip, mixed_system, rigid_site_state

FORMS = ("lagrangian", "hamiltonian")


def _free_system(rng):
    """One body of every kind, moving freely with random rigid velocities."""
    bodies = [RigidBody.from_sites(m, p) for m, p, _ in BODY_SITES.values()]
    states = [rigid_site_state(body, rng, speed=0.3) for body in bodies]
    return bodies, np.vstack([s[0] for s in states]), np.vstack([s[1] for s in states])


@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("method", ["paper", "rk5", "rk4"])
def test_free_bodies_conserve_energy_and_momenta(method, form):
    rng = np.random.default_rng(21)
    bodies, positions, velocities = _free_system(rng)
    dynamics = AxisDynamics(bodies, None, method=method, timestep=0.0005, start_timestep=0.000125, form=form)
    dynamics.set_site_state(positions, velocities)
    energy, momentum, angular = dynamics.energies()["total"], dynamics.linear_momentum(), dynamics.angular_momentum()
    # Site-level kinetic energy, computed without the package's energy functions.
    masses = np.concatenate([b.masses for b in bodies])
    assert energy == pytest.approx(0.5 * masses @ np.sum(velocities**2, axis=1), rel=1e-12)
    dynamics.step(400)
    tolerance = {"paper": 1e-10, "rk5": 1e-8, "rk4": 1e-6}[method]
    assert dynamics.energies()["total"] == pytest.approx(energy, rel=tolerance)
    np.testing.assert_allclose(dynamics.linear_momentum(), momentum, atol=1e-12)
    np.testing.assert_allclose(dynamics.angular_momentum(), angular, atol=tolerance * np.abs(angular).max())
    assert dynamics.diagnostics()["max_constraint_deviation"] <= 1e-14
    # Sites still form the same rigid bodies.
    sites = dynamics.site_positions()
    start = 0
    for body in bodies:
        block = sites[start : start + body.n_sites]
        original = positions[start : start + body.n_sites]
        distances = np.linalg.norm(block[:, None] - block[None], axis=-1)
        np.testing.assert_allclose(distances, np.linalg.norm(original[:, None] - original[None], axis=-1), atol=1e-13)
        start += body.n_sites


@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("method, order", [("rk4", 4), ("rk5", 5)])
def test_uncorrected_constraint_error_converges_with_the_method_order(method, order, form):
    """Without the correction the analytic multipliers keep the deviation at the truncation error."""
    body = RigidBody.from_sites(*BODY_SITES["spatial"][:2])
    rng = np.random.default_rng(1)
    positions, velocities, *_ = rigid_site_state(body, rng, speed=0.5)
    deviations = []
    for h in (0.004, 0.002):
        dynamics = AxisDynamics([body], None, method=method, timestep=h, form=form, correction=None)
        dynamics.set_site_state(positions, velocities)
        dynamics.step(int(round(0.4 / h)))
        deviations.append(dynamics.diagnostics()["max_constraint_deviation"])
    measured = np.log2(deviations[0] / deviations[1])
    assert measured == pytest.approx(order, abs=0.6)
    assert deviations[1] < 1e-6


@pytest.mark.parametrize("form", FORMS)
def test_correction_on_propane_keeps_constraints_at_machine_precision(form):
    box = build_propane(cells=1, temperature=300.0, seed=2)
    dynamics = AxisDynamics(box.rigid_bodies(), box.lennard_jones(0.98, 0.78, image_sum=True), form=form)
    dynamics.set_site_state(box.positions, box.velocities)
    energy = dynamics.energies()["total"]
    dynamics.step(300)
    diagnostics = dynamics.diagnostics()
    assert diagnostics["max_constraint_deviation"] <= 1e-14
    assert 0 < diagnostics["max_constraint_deviation_before_correction"] < 1e-6
    state = dynamics.state
    dynamical = dynamics.bodies.dynamical
    assert velocity_constraint_deviation(state.axes, state.axes_velocity, dynamical).max() <= 1e-13
    assert dynamics.energies()["total"] == pytest.approx(energy, rel=1e-6)
    assert dynamics.time == pytest.approx(7 * 0.00052 + 293 * 0.0021)


def test_energy_split_and_temperature_match_the_builder():
    box = build_propane(cells=2, temperature=250.0, seed=4)
    dynamics = AxisDynamics(box.rigid_bodies(), box.lennard_jones(0.9, 0.8))
    dynamics.set_site_state(box.positions, box.velocities)
    energies = dynamics.energies()
    assert energies["kinetic"] == pytest.approx(box.kinetic_energy(), rel=1e-12)
    assert dynamics.temperature() == pytest.approx(250.0, rel=1e-12)
    np.testing.assert_allclose(dynamics.site_positions(), box.positions, atol=1e-13)
    np.testing.assert_allclose(dynamics.site_velocities(), box.velocities, atol=1e-12)
    energy, _ = box.lennard_jones(0.9, 0.8).compute(box.positions)
    assert energies["potential"] == pytest.approx(energy)


def test_hamiltonian_function_is_conserved_on_propane():
    box = build_propane(cells=1, temperature=200.0, seed=5)
    dynamics = AxisDynamics(box.rigid_bodies(), box.lennard_jones(0.98, 0.78, image_sum=True), form="hamiltonian")
    dynamics.set_site_state(box.positions, box.velocities)
    start = dynamics.energies()
    assert start["hamiltonian"] == pytest.approx(start["total"], rel=1e-13)
    dynamics.step(200)
    assert dynamics.energies()["hamiltonian"] == pytest.approx(start["hamiltonian"], rel=1e-7)


def test_force_evaluations_are_counted():
    box = build_propane(cells=1, seed=0)
    calls = []
    backend = box.lennard_jones(0.45)

    def counting(positions):
        calls.append(1)
        return backend.compute(positions)

    dynamics = AxisDynamics(box.rigid_bodies(), counting, method="paper")
    dynamics.set_site_state(box.positions, box.velocities)
    dynamics.step(10)
    # 7 RK5 start steps (6 each), the switch-over evaluation, then 3 steps of Gear's PEC.
    assert dynamics.diagnostics()["force_evaluations"] == len(calls) == 7 * 6 + 1 + 3


def test_quantities_and_plain_numbers_are_equivalent():
    body = RigidBody.from_sites(*BODY_SITES["planar"][:2])
    plain = AxisDynamics([body], timestep=0.002, start_timestep=0.0005)
    quantity = AxisDynamics([body], timestep=2 * unit.femtoseconds, start_timestep=0.5 * unit.femtoseconds)
    assert plain.timestep == quantity.timestep
    positions = BODY_SITES["planar"][1]
    quantity.set_site_state(positions * 10 * unit.angstrom, np.ones((3, 3)) * unit.nanometer / unit.picosecond)
    plain.set_site_state(positions, np.ones((3, 3)))
    np.testing.assert_allclose(quantity.site_velocities(), plain.site_velocities())


@pytest.mark.parametrize(
    "options, message",
    [
        ({"method": "verlet"}, "unknown method 'verlet'; choose one of: paper, rk5, rk4"),
        ({"form": "newton"}, "unknown form 'newton'"),
        ({"correction": "shake"}, "unknown correction 'shake'"),
        ({"timestep": -0.001}, "timesteps must be positive"),
        ({"timestep": 2 * unit.kelvin}, "timestep must be a time"),
    ],
)
def test_bad_options_are_refused(options, message):
    body = RigidBody.from_sites(*BODY_SITES["planar"][:2])
    with pytest.raises(ValueError, match=message):
        AxisDynamics([body], **options)


def test_bad_site_state_leaves_the_state_untouched():
    body = RigidBody.from_sites(*BODY_SITES["planar"][:2])
    dynamics = AxisDynamics([body, body], method="rk4", timestep=0.001)
    rng = np.random.default_rng(0)
    positions, velocities, *_ = rigid_site_state(body, rng)
    dynamics.set_site_state(np.vstack([positions, positions + 1]), np.vstack([velocities, velocities]))
    before = dynamics.site_positions()
    bad = np.vstack([positions, positions + 1])
    bad[4, 1] = np.nan
    with pytest.raises(ValueError, match="positions must be finite; site 4"):
        dynamics.set_site_state(bad)
    with pytest.raises(ValueError, match=r"positions must have shape \(6, 3\)"):
        dynamics.set_site_state(positions)
    np.testing.assert_array_equal(dynamics.site_positions(), before)
    with pytest.raises(TypeError, match="RigidBody"):
        AxisDynamics([positions])


@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("split", [3, 20])  # during the Runge-Kutta start and in the multistep phase
def test_checkpoint_continues_bit_identically(form, split):
    straight, resumed, saved = checkpoint_round_trip(mixed_system(form=form), split)
    assert np.array_equal(resumed.site_positions(), straight.site_positions())
    assert np.array_equal(resumed.site_velocities(), straight.site_velocities())
    assert resumed.time == straight.time and resumed.step_count == straight.step_count
    assert saved.state.size <= 6 * len(straight.site_positions())


def test_paper_scheme_variant_follows_the_form():
    body = RigidBody.from_sites(*BODY_SITES["spatial"][:2])
    assert AxisDynamics([body], form="lagrangian")._method.variant == "gear"
    assert AxisDynamics([body], form="hamiltonian")._method.variant == "adams"
    with pytest.raises(ValueError, match="the hamiltonian form is first-order: use form='lagrangian'"):
        AxisDynamics([body], form="hamiltonian", method_options={"variant": "gear"})


@pytest.mark.parametrize("failure", [RuntimeError, KeyboardInterrupt])
def test_a_failed_step_leaves_the_stored_state_and_restarts_the_scheme(failure):
    box = build_propane(cells=1, seed=7)
    forces = box.lennard_jones(0.45)
    calls = []

    def flaky(sites):
        calls.append(1)
        if len(calls) == 50:  # inside the multistep phase
            raise failure("backend failure")
        return forces.compute(sites)

    dynamics = AxisDynamics(box.rigid_bodies(), flaky)
    dynamics.set_site_state(box.positions, box.velocities)
    with pytest.raises(failure, match="backend failure"):
        dynamics.step(20)
    completed = dynamics.step_count
    reference = AxisDynamics(box.rigid_bodies(), forces)
    reference.set_site_state(box.positions, box.velocities)
    reference.step(completed)
    assert 7 < completed < 20
    assert np.array_equal(dynamics.site_positions(), reference.site_positions())
    # Going on means a new start from the stored state, as a fresh dynamics would make.
    fresh = AxisDynamics(box.rigid_bodies(), forces)
    fresh.set_state(dynamics.state)
    dynamics.step(12)
    fresh.step(12)
    assert np.array_equal(dynamics.site_positions(), fresh.site_positions())


def test_a_checkpoint_of_another_variant_is_refused():
    box = build_propane(cells=1, seed=7)
    adams = AxisDynamics(box.rigid_bodies(), box.lennard_jones(0.45), method_options={"variant": "adams"})
    adams.set_site_state(box.positions, box.velocities)
    adams.step(10)
    gear = AxisDynamics(box.rigid_bodies(), box.lennard_jones(0.45))
    with pytest.raises(ValueError, match="made with the adams scheme, this dynamics uses gear"):
        gear.restore(adams.checkpoint())


def test_form_is_abstract_and_each_form_defines_what_the_engine_calls():
    body_set = RigidBodySet([RigidBody.from_sites(*BODY_SITES["spatial"][:2])])
    with pytest.raises(TypeError, match="abstract"):
        Form(body_set, NoForces())
    for form in FORMS_BY_NAME.values():
        assert not form.__abstractmethods__
        form(body_set, NoForces())


def test_the_state_carries_momenta_only_in_the_hamiltonian_form():
    body = RigidBody.from_sites(*BODY_SITES["spatial"][:2])
    rng = np.random.default_rng(8)
    positions, velocities, *_ = rigid_site_state(body, rng, speed=0.4)
    states = {}
    for form in FORMS:
        dynamics = AxisDynamics([body], None, method="rk4", timestep=0.001, form=form)
        dynamics.set_site_state(positions, velocities)
        states[form] = dynamics.state
        assert ("hamiltonian" in dynamics.energies()) == (form == "hamiltonian")
    assert states["lagrangian"].axes_momenta is None
    # p_k = lambda_k u_k-dot (the gauge of momenta_from_velocities) for the start state
    expected = body.lambdas[None, :, None] * states["hamiltonian"].axes_velocity
    np.testing.assert_allclose(states["hamiltonian"].axes_momenta, expected, atol=1e-13)
    # given momenta are taken as they are: a state made from them shows them again
    other = AxisDynamics([body], None, method="rk4", timestep=0.001, form="hamiltonian")
    other.set_state(states["hamiltonian"])
    np.testing.assert_array_equal(other.state.axes_momenta, states["hamiltonian"].axes_momenta)


def test_a_bad_rigid_state_is_named():
    body = RigidBody.from_sites(*BODY_SITES["planar"][:2])
    dynamics = AxisDynamics([body, body], method="rk4", timestep=0.001)
    state = dynamics.state
    centers = state.centers.copy()
    centers[1, 2] = np.inf
    with pytest.raises(ValueError, match=r"centers must be finite; body 1 is \[.*, inf\]"):
        dynamics.set_state(dataclasses.replace(state, centers=centers))
    with pytest.raises(ValueError, match=r"axes_velocity must have shape \(2, 3, 3\), got \(2, 3\)"):
        dynamics.set_state(dataclasses.replace(state, axes_velocity=np.zeros((2, 3))))
