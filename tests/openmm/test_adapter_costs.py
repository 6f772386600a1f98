"""What one AxisIntegrator.step() call asks of the Context: forces only, one read, one write."""

from __future__ import annotations

import numpy as np
import openmm
import pytest
from openmm import unit

import omm_axes
from omm_axes.app.simulation import make_simulation
from omm_axes.models.propane import build_propane
from omm_axes.openmm.forces import OpenMMForces


@pytest.fixture(scope="module")
def propane():
    box = build_propane(cells=1, temperature=300.0, seed=4)
    system, topology, positions = box.to_openmm(cutoff=0.45, switch_distance=0.35)
    return box, system, topology, positions


def _simulation(propane, method, kernels="auto"):
    box, system, topology, positions = propane
    # What the Python backend asks of the Context (the native one steps inside OpenMM).
    integrator = omm_axes.AxisIntegrator(2.1 * unit.femtoseconds, method=method, kernels=kernels, backend="python")
    return make_simulation(system, topology, integrator, "Reference", positions=positions, velocities=box.velocities)


class _Counter:
    """Counts the calls of a Context method (and, for getState, which data each asked for)."""

    def __init__(self, monkeypatch, name):
        self.calls: list[dict] = []
        original = getattr(openmm.Context, name)

        def counted(context, *args, **kwargs):
            self.calls.append(kwargs)
            return original(context, *args, **kwargs)

        monkeypatch.setattr(openmm.Context, name, counted)


@pytest.mark.parametrize("method", ["paper", "splitting", "rk4"])
def test_a_step_call_asks_for_no_energy(propane, monkeypatch, method):
    simulation = _simulation(propane, method)
    simulation.step(12)  # past the paper scheme's Runge-Kutta start

    def refuse(*_):
        raise AssertionError("the integrator asked OpenMM for the energy")

    monkeypatch.setattr(OpenMMForces, "compute", refuse)
    get_state = _Counter(monkeypatch, "getState")
    simulation.step(5)
    assert get_state.calls and not any(call.get("energy") or call.get("getEnergy") for call in get_state.calls)
    # The energy is still there when a reporter asks: OpenMM computes it at that report only.
    monkeypatch.undo()
    energy = simulation.context.getState(getEnergy=True).getPotentialEnergy()
    assert np.isfinite(energy.value_in_unit(unit.kilojoule_per_mole))


@pytest.mark.parametrize("steps", [1, 10])
def test_one_read_and_one_write_per_step_call(propane, monkeypatch, steps):
    simulation = _simulation(propane, "paper")
    simulation.step(12)
    integrator = simulation.integrator
    evaluations = integrator.dynamics.form.force_evaluations
    counters = {name: _Counter(monkeypatch, name) for name in ("getState", "setPositions", "setVelocities")}
    integrator.step(steps)
    evaluations = integrator.dynamics.form.force_evaluations - evaluations
    assert evaluations == steps  # Gear's scheme: one force evaluation per step
    reads = [call for call in counters["getState"].calls if call.get("getPositions") or call.get("getVelocities")]
    assert len(reads) == 1  # the check for outside changes
    assert len(counters["getState"].calls) == 1 + evaluations  # the rest are force evaluations
    assert len(counters["setVelocities"].calls) == 1
    assert len(counters["setPositions"].calls) == 1 + evaluations  # the write, and the trial positions


def test_outside_changes_are_still_taken_up(propane):
    """The read is what sees setVelocities and setPositions, which leave no other trace in the Context."""
    simulation = _simulation(propane, "paper")
    simulation.step(12)
    context = simulation.context
    context.setVelocities(np.zeros((context.getSystem().getNumParticles(), 3)))
    simulation.integrator.step(1)
    assert simulation.integrator.kinetic_energies()["kinetic"] < 1.0  # started again from rest (kJ/mol)
    positions = context.getState(getPositions=True).getPositions(asNumpy=True)._value
    context.setPositions(positions + np.array([0.05, 0.0, 0.0]))
    simulation.integrator.step(1)
    moved = context.getState(getPositions=True).getPositions(asNumpy=True)._value
    assert np.abs(moved - positions - np.array([0.05, 0.0, 0.0])).max() < 1e-3
