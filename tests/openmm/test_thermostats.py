"""AxisLangevinIntegrator and AxisCSVRIntegrator inside openmm.app.Simulation: protocol, seeds, checkpoints."""

from __future__ import annotations

import io

import numpy as np
import openmm
import pytest
from openmm import unit
from openmm.app import Simulation, StateDataReporter

import omm_axes
from omm_axes.models.propane import build_propane
from omm_axes.openmm import AxisCSVRIntegrator, AxisLangevinIntegrator
from omm_axes.units import BOLTZMANN

REFERENCE = openmm.Platform.getPlatformByName("Reference")


@pytest.fixture(autouse=True)
def _on_each_backend(backend, monkeypatch):
    """Every test here runs on both backends: integrators made without backend= take the test's."""
    from omm_axes.openmm import native

    monkeypatch.setattr(native, "DEFAULT_BACKEND", backend)


@pytest.fixture(scope="module")
def propane():
    box = build_propane(cells=2, temperature=300.0, seed=1)
    system, topology, positions = box.to_openmm(cutoff=0.9, switch_distance=0.8)
    return box, system, topology, positions


def _simulation(propane, integrator, system=None):
    box, default_system, topology, positions = propane
    simulation = Simulation(topology, system or default_system, integrator, REFERENCE)
    simulation.context.setPositions(positions)
    simulation.context.setVelocities(box.velocities)
    return simulation


def _state(simulation):
    state = simulation.context.getState(getPositions=True, getVelocities=True)
    return state.getPositions(asNumpy=True)._value, state.getVelocities(asNumpy=True)._value


def test_exports_and_openmm_shaped_getters_and_setters():
    assert omm_axes.AxisLangevinIntegrator is AxisLangevinIntegrator
    assert omm_axes.AxisCSVRIntegrator is AxisCSVRIntegrator
    integrator = AxisLangevinIntegrator(300 * unit.kelvin, 2 / unit.picosecond, 4 * unit.femtoseconds, seed=7)
    assert integrator.getTemperature() == 300 * unit.kelvin
    assert integrator.getFriction() == 2 / unit.picosecond
    assert integrator.rotational_friction == 2 / unit.picosecond
    assert integrator.getStepSize() == 0.004 * unit.picosecond
    assert integrator.getRandomNumberSeed() == 7 and integrator.seed_in_use == 7
    integrator.setTemperature(310.0)
    integrator.setFriction(0.5 * unit.femtosecond**-1)
    integrator.rotational_friction = 3.0
    assert integrator.getTemperature() == 310 * unit.kelvin
    assert integrator.getFriction().value_in_unit(unit.picosecond**-1) == pytest.approx(500.0)
    assert integrator.rotational_friction == 3 / unit.picosecond
    integrator.setRandomNumberSeed(0)
    assert integrator.getRandomNumberSeed() == 0 and integrator.seed_in_use > 0
    csvr = AxisCSVRIntegrator(250.0, 0.1 * unit.picosecond, 0.002)
    assert csvr.getRelaxationTime() == 0.1 * unit.picosecond
    with pytest.raises(ValueError, match="relaxationTime must be positive"):
        csvr.setRelaxationTime(0.0)
    with pytest.raises(ValueError, match="friction must be a non-negative rate"):
        integrator.setFriction(-1.0)
    with pytest.raises(ValueError, match="must be a rate"):
        integrator.setFriction(1 * unit.picosecond)


def test_langevin_in_a_simulation_with_state_data_reporter(propane):
    integrator = AxisLangevinIntegrator(300 * unit.kelvin, 5 / unit.picosecond, 4 * unit.femtoseconds, seed=3)
    simulation = _simulation(propane, integrator)
    log = io.StringIO()
    simulation.reporters.append(StateDataReporter(log, 10, step=True, temperature=True, kineticEnergy=True))
    simulation.step(50)
    rows = [line.split(",") for line in log.getvalue().splitlines()[1:]]
    assert [int(row[0]) for row in rows] == [10, 20, 30, 40, 50]
    diagnostics = integrator.diagnostics()
    assert float(rows[-1][2]) == pytest.approx(diagnostics["temperature"], rel=1e-5)
    # Each part's temperature with its own count: 48 translational (16 bodies, no CMMotionRemover), 48 rotational.
    assert diagnostics["degrees_of_freedom_translational"] == 48
    assert diagnostics["degrees_of_freedom_rotational"] == 48
    for part in ("translational", "rotational"):
        expected = 2 * diagnostics[f"kinetic_{part}"] / (48 * BOLTZMANN)
        assert diagnostics[f"temperature_{part}"] == pytest.approx(expected, rel=1e-12)
    total = diagnostics["temperature_translational"] + diagnostics["temperature_rotational"]
    assert diagnostics["temperature"] == pytest.approx(total / 2, rel=1e-12)
    assert diagnostics["max_constraint_deviation"] < 1e-13


def test_same_seed_same_run_other_seed_other_run(propane):
    def run(seed):
        simulation = _simulation(propane, AxisLangevinIntegrator(300, 5, 0.004, seed=seed))
        simulation.step(20)
        return _state(simulation)[0]

    first, again, other = run(11), run(11), run(12)
    np.testing.assert_array_equal(first, again)
    assert np.abs(first - other).max() > 1e-6


@pytest.mark.parametrize("kind", ["langevin", "csvr"])
def test_checkpoint_continues_bit_identically_with_a_random_seed(propane, kind, tmp_path):
    # Seed 0: each integrator picks its own seed; the checkpoint carries the one in use, so the
    # continuation in a new Simulation (whose integrator picked another) repeats the original's draws.
    def integrator():
        if kind == "langevin":
            return AxisLangevinIntegrator(300, 5, 0.004, rotational_friction=2.0)
        return AxisCSVRIntegrator(300, 0.05, 0.004)

    first = _simulation(propane, integrator())
    first.step(10)
    path = tmp_path / "run.chk"
    first.saveCheckpoint(str(path))
    first.step(10)
    expected = _state(first)
    resumed = _simulation(propane, integrator())
    assert resumed.integrator.seed_in_use != first.integrator.seed_in_use
    resumed.loadCheckpoint(str(path))
    resumed.step(10)
    assert resumed.integrator.seed_in_use == first.integrator.seed_in_use
    assert resumed.context.getStepCount() == 20
    for got, want in zip(_state(resumed), expected, strict=True):
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize(
    "saver, loader",
    [
        (lambda: omm_axes.AxisIntegrator(0.004, method="splitting"), lambda: AxisLangevinIntegrator(300, 5, 0.004)),
        (lambda: AxisLangevinIntegrator(300, 5, 0.004), lambda: AxisCSVRIntegrator(300, 0.05, 0.004)),
        (lambda: AxisCSVRIntegrator(300, 0.05, 0.004), lambda: omm_axes.AxisIntegrator(0.004, method="splitting")),
    ],
)
def test_a_checkpoint_of_another_kind_of_integrator_is_refused_in_one_line(propane, saver, loader):
    # OpenMM restores the integrator's variables by position: another class's variables would be
    # read as this one's (zeros where shapes belong), so the load is refused, naming the fix.
    first = _simulation(propane, saver())
    first.step(3)
    checkpoint = first.context.createCheckpoint()
    other = _simulation(propane, loader())
    # The Python backend refuses at the next step, the native one as the checkpoint is loaded.
    with pytest.raises((ValueError, openmm.OpenMMException), match="saved with another kind of integrator") as error:
        other.context.loadCheckpoint(checkpoint)
        other.step(1)
    assert "\n" not in str(error.value)


def test_set_temperature_takes_effect(propane):
    # CSVR with tau = 0.02 ps: after setTemperature(500 K) the mean over 0.8 ps (40 tau) is near 500 K.
    # 96 dof: relative fluctuation sqrt(2/96) = 14%, ~20 independent samples, standard error ~3%:
    # 10% (50 K) is > 3 standard errors, and 300 K is 8 of them away.
    integrator = AxisCSVRIntegrator(300, 0.02, 0.004, seed=4)
    simulation = _simulation(propane, integrator)
    simulation.step(50)
    integrator.setTemperature(500 * unit.kelvin)
    simulation.step(50)
    temperatures = []
    for _ in range(40):
        simulation.step(5)
        temperatures.append(integrator.computeSystemTemperature().value_in_unit(unit.kelvin))
    assert np.mean(temperatures) == pytest.approx(500.0, rel=0.1)


def test_csvr_counts_the_degrees_of_freedom_of_the_integrator(propane):
    box, system, topology, positions = propane
    with_remover = openmm.XmlSerializer.clone(system)
    with_remover.addForce(openmm.CMMotionRemover())
    integrator = AxisCSVRIntegrator(300, 0.1, 0.004, seed=1)
    simulation = _simulation(propane, integrator, with_remover)
    simulation.step(1)
    assert integrator.degrees_of_freedom == 6 * 16 - 3
    if integrator.backend == "python":
        assert integrator._thermostat.degrees_of_freedom == 6 * 16 - 3  # the count the Python step uses
    assert integrator.diagnostics()["degrees_of_freedom_translational"] == 45


def test_langevin_water_with_virtual_sites_keeps_them_in_place():
    # TIP4P-Ew: a massless M site per molecule rides on its body under the thermostat too; after the
    # run OpenMM's own computeVirtualSites moves nothing, and the water stays near the bath temperature
    # (30 molecules, 177 dof with the CMMotionRemover: T fluctuates by ~10 %; the bound is generous).
    from omm_axes.models.water import build_water_box

    box = build_water_box("tip4pew", 30)
    integrator = AxisLangevinIntegrator(300, 20, 0.002, seed=2)
    simulation = Simulation(box.topology, box.system, integrator, REFERENCE)
    simulation.context.setPositions(box.positions)
    simulation.context.setVelocitiesToTemperature(300 * unit.kelvin, 1)
    temperatures = []
    for _ in range(10):
        simulation.step(20)
        temperatures.append(integrator.computeSystemTemperature().value_in_unit(unit.kelvin))
    positions = _state(simulation)[0]
    simulation.context.computeVirtualSites()
    np.testing.assert_allclose(_state(simulation)[0], positions, rtol=0, atol=1e-12)
    assert 200 < np.mean(temperatures[5:]) < 400
    assert integrator.diagnostics()["degrees_of_freedom_rotational"] == 90
