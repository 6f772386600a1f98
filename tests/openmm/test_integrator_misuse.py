"""Misuse of AxisIntegrator that must fail at once, in one line: stepping a Context whose positions were never set."""

from __future__ import annotations

import openmm
import pytest
from openmm import unit

import omm_axes

REFERENCE = openmm.Platform.getPlatformByName("Reference")


def _three_site_molecule() -> openmm.System:
    system = openmm.System()
    for mass in (12.0, 1.0, 1.0):
        system.addParticle(mass)
    system.addConstraint(0, 1, 0.1)
    system.addConstraint(0, 2, 0.1)
    system.addConstraint(1, 2, 0.15)
    return system


def test_step_without_positions_says_they_are_unset():
    # OpenMM's own integrators refuse this with "Particle positions have not been set"; the Context
    # then reads as all zeros, which the body search would take for a degenerate (collinear) molecule.
    system = _three_site_molecule()
    verlet_context = openmm.Context(system, openmm.VerletIntegrator(1e-3), REFERENCE)
    with pytest.raises(openmm.OpenMMException, match="Particle positions have not been set"):
        verlet_context.getIntegrator().step(1)
    integrator = omm_axes.AxisIntegrator(1.0 * unit.femtoseconds)
    context = openmm.Context(system, integrator, REFERENCE)  # noqa: F841 (kept alive: the integrator finds it)
    with pytest.raises(openmm.OpenMMException) as raised:
        integrator.step(1)
    message = str(raised.value)
    assert "positions have not been set" in message and "setPositions" in message
    assert "\n" not in message and "line" not in message
