"""AxisDynamics with method="splitting": order, reversibility, long-step stability, checkpoints, settings."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from omm_axes import AxisDynamics, RigidBody
from omm_axes.core.dynamics import IntegrationError
from omm_axes.models.propane import build_propane
from tests.bodies import BODY_SITES, checkpoint_round_trip, mixed_system, rigid_site_state


def _mixed_system():
    return mixed_system(method="splitting", timestep=0.002)


def test_splitting_agrees_with_rk5_to_second_order():
    make = _mixed_system()
    duration = 0.04
    reference = make(method="rk5", timestep=0.0005)
    reference.step(round(duration / 0.0005))
    errors = []
    for h in (0.004, 0.002, 0.001):
        dynamics = make(timestep=h)
        dynamics.step(round(duration / h))
        errors.append(np.abs(dynamics.site_positions() - reference.site_positions()).max())
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert errors[-1] < 1e-4
    np.testing.assert_allclose(ratios, 4.0, rtol=0.25)


def test_splitting_is_time_reversible_through_the_dynamics():
    make = _mixed_system()
    dynamics = make(timestep=0.004)
    start = dynamics.site_positions()
    dynamics.step(60)
    assert np.abs(dynamics.site_positions() - start).max() > 0.05
    state = dynamics.state
    dynamics.set_state(
        dataclasses.replace(state, center_velocities=-state.center_velocities, axes_velocity=-state.axes_velocity)
    )
    dynamics.step(60)
    assert np.abs(dynamics.site_positions() - start).max() < 1e-9


def test_free_bodies_of_every_kind_keep_their_angular_momentum():
    rng = np.random.default_rng(5)
    bodies = [RigidBody.from_sites(m, p) for m, p, _ in BODY_SITES.values()]
    states = [rigid_site_state(body, rng, speed=0.3) for body in bodies]
    dynamics = AxisDynamics(bodies, None, method="splitting", timestep=0.01)
    dynamics.set_site_state(np.vstack([s[0] for s in states]), np.vstack([s[1] for s in states]))
    before = dynamics.angular_momentum()
    energy = dynamics.energies()["total"]
    dynamics.step(300)
    np.testing.assert_allclose(dynamics.angular_momentum(), before, rtol=0, atol=1e-11 * np.abs(before).max())
    assert abs(dynamics.energies()["total"] - energy) < 1e-2 * energy
    assert dynamics.diagnostics()["max_constraint_deviation_before_correction"] < 1e-13


def _energy_series(method, timestep, duration, samples=40):
    box = build_propane(cells=2)
    dynamics = AxisDynamics(box.rigid_bodies(), box.lennard_jones(0.9, 0.6), method=method, timestep=timestep)
    dynamics.set_site_state(box.positions, box.velocities)
    steps = round(duration / timestep)
    energies = [dynamics.energies()["total"]]
    for _ in range(samples):
        dynamics.step(steps // samples)
        energies.append(dynamics.energies()["total"])
    return np.array(energies), dynamics


def test_energy_stays_bounded_on_propane_at_long_steps():
    # Measured over 2 ps: relative energy range 2.7e-4 at 2.1 fs and 7.8e-3 at 10.5 fs, where
    # the paper scheme diverges.
    energies, dynamics = _energy_series("splitting", 0.0021, 1.0)
    assert np.ptp(energies) < 5e-4 * abs(energies[0])
    assert dynamics.form.force_evaluations == dynamics.step_count + 1  # one per step, one to start
    energies, _ = _energy_series("splitting", 0.0105, 4.0)
    assert np.ptp(energies) < 1.5e-2 * abs(energies[0])
    halves = energies[1:].reshape(2, -1).mean(axis=1)
    assert abs(halves[1] - halves[0]) < 3e-3 * abs(energies[0])
    with pytest.raises(IntegrationError):
        _energy_series("paper", 0.0105, 2.0)


@pytest.mark.parametrize("split", [0, 1, 20])
def test_splitting_checkpoint_continues_bit_identically(split):
    straight, resumed, saved = checkpoint_round_trip(_mixed_system(), split)
    assert np.array_equal(resumed.site_positions(), straight.site_positions())
    assert np.array_equal(resumed.site_velocities(), straight.site_velocities())
    assert resumed.form.force_evaluations == straight.form.force_evaluations
    assert resumed.history_layout.rows == 1 and len(saved.history.rows) == min(split, 1)


def test_splitting_settings():
    with pytest.raises(ValueError, match="form='lagrangian'"):
        AxisDynamics([RigidBody.point_mass(1.0)], None, method="splitting", form="hamiltonian")
    with pytest.raises(TypeError, match="no options"):
        AxisDynamics([RigidBody.point_mass(1.0)], None, method="splitting", method_options={"order": 3})
    dynamics = AxisDynamics([RigidBody.point_mass(1.0)], None, method="splitting")
    assert (dynamics.method, dynamics.variant, dynamics.settings.history_layout.rows) == ("splitting", None, 1)
