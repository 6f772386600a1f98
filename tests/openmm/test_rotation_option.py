"""The exact free-rotor flow through the OpenMM integrators (method_options={"rotation": "exact"}, rotation=...)."""

from __future__ import annotations

import numpy as np
import openmm
import pytest
from openmm.app import Simulation

from omm_axes.models.propane import build_propane
from omm_axes.openmm import AxisCSVRIntegrator, AxisIntegrator, AxisLangevinIntegrator

REFERENCE = openmm.Platform.getPlatformByName("Reference")


@pytest.fixture(scope="module")
def propane():
    box = build_propane(cells=2, temperature=300.0, seed=1)
    system, topology, positions = box.to_openmm(cutoff=0.9, switch_distance=0.8)
    return box, system, topology, positions


def _positions_after(propane, integrator, steps=25):
    box, system, topology, positions = propane
    simulation = Simulation(topology, system, integrator, REFERENCE)
    simulation.context.setPositions(positions)
    simulation.context.setVelocities(box.velocities)
    simulation.step(steps)
    return simulation.context.getState(getPositions=True).getPositions(asNumpy=True)._value


def test_the_rotation_reaches_the_scheme(propane):
    """The option changes the steps of AxisIntegrator and AxisLangevinIntegrator (the exact flow against the
    composition differs by the composition's rotor error, ~h^3 per step)."""
    h = 0.004
    runs = {}
    for rotation in ("composition", "exact"):
        nve = AxisIntegrator(h, "splitting", method_options={"rotation": rotation})
        runs["nve", rotation] = _positions_after(propane, nve)
        bath = AxisLangevinIntegrator(300, 0, h, seed=3, rotation=rotation)
        runs["bath", rotation] = _positions_after(propane, bath)
    for kind in ("nve", "bath"):
        assert np.abs(runs[kind, "exact"] - runs[kind, "composition"]).max() > 1e-9


def test_csvr_takes_the_rotation_and_bad_names_are_refused_in_one_line(propane):
    positions = _positions_after(propane, AxisCSVRIntegrator(300, 0.1, 0.004, seed=3, rotation="exact"), steps=5)
    assert np.isfinite(positions).all()
    message = "unknown rotation 'elliptic'; choose one of: composition, exact"
    with pytest.raises(ValueError, match=message):
        AxisIntegrator(0.002, "splitting", method_options={"rotation": "elliptic"})
    with pytest.raises(ValueError, match=message):
        AxisLangevinIntegrator(300, 1, 0.002, rotation="elliptic")
