"""The drop-in promise: settings a user changes are honoured, foreign states load, blow-ups stop cleanly.

Each test runs a tiny propane box on the Reference platform (double precision, deterministic), the
blow-up on the CPU platform too.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import openmm
import pytest
from openmm import unit
from openmm.app import Simulation

from omm_axes import AxisIntegrator
from omm_axes.models.propane import build_propane
from omm_axes.openmm import IntegrationError, load_state

SCHEMES = [("paper", "lagrangian"), ("paper", "hamiltonian"), ("rk4", "lagrangian")]


def _integrator(backend: str, timestep, **options) -> AxisIntegrator:
    """The backend's integrator: the paper scheme on the Python backend, the splitting (its only one) natively."""
    return AxisIntegrator(timestep, "paper" if backend == "python" else "splitting", backend=backend, **options)


def _simulation(integrator, cells: int = 1, seed: int = 0, platform: str = "Reference") -> tuple[Simulation, object]:
    box = build_propane(cells=cells, temperature=300.0, seed=seed)
    system, topology, positions = box.to_openmm(cutoff=0.4 if cells == 1 else 0.9, switch_distance=None)
    simulation = Simulation(topology, system, integrator, openmm.Platform.getPlatformByName(platform))
    simulation.context.setPositions(positions)
    simulation.context.setVelocities(box.velocities)
    return simulation, box


def _site_state(simulation: Simulation) -> tuple[np.ndarray, np.ndarray, float]:
    state = simulation.context.getState(getPositions=True, getVelocities=True)
    return (
        state.getPositions(asNumpy=True)._value,
        state.getVelocities(asNumpy=True)._value,
        state.getTime().value_in_unit(unit.picosecond),
    )


def _total_energy(simulation: Simulation) -> float:
    state = simulation.context.getState(getEnergy=True)
    return (state.getPotentialEnergy() + state.getKineticEnergy()).value_in_unit(unit.kilojoule_per_mole)


@pytest.mark.parametrize(("method", "form"), SCHEMES)
def test_set_step_size_takes_effect_at_once(method, form):
    # After 20 steps at 2.1 fs, setStepSize(1 fs): the next 20 steps must be the run a fresh 1 fs
    # integrator makes from the state reached, not 20 more steps of 2.1 fs.
    changed, _ = _simulation(AxisIntegrator(2.1 * unit.femtoseconds, method, form=form))
    changed.step(20)
    positions, velocities, time = _site_state(changed)
    changed.integrator.setStepSize(1.0 * unit.femtoseconds)
    changed.step(20)
    reference, _ = _simulation(AxisIntegrator(1.0 * unit.femtoseconds, method, form=form))
    reference.context.setPositions(positions)
    reference.context.setVelocities(velocities)
    reference.context.setTime(time)
    reference.step(20)
    got, want = _site_state(changed), _site_state(reference)
    assert got[2] == pytest.approx(20 * 0.0021 + 20 * 0.0010, abs=1e-15)
    assert got[2] == pytest.approx(want[2], abs=1e-15)
    np.testing.assert_allclose(got[0], want[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(got[1], want[1], rtol=0, atol=1e-9)
    assert changed.integrator.getStepSize().value_in_unit(unit.femtoseconds) == pytest.approx(1.0)


def test_set_step_size_before_the_first_step(backend):
    changed, _ = _simulation(_integrator(backend, 2.1 * unit.femtoseconds))
    changed.integrator.setStepSize(1.0 * unit.femtoseconds)
    changed.step(10)
    reference, _ = _simulation(_integrator(backend, 1.0 * unit.femtoseconds))
    reference.step(10)
    np.testing.assert_array_equal(_site_state(changed)[0], _site_state(reference)[0])


@pytest.mark.parametrize(
    "other", [dict(timestep=1.0), dict(method="rk5"), dict(form="hamiltonian"), dict(method="rk4", form="hamiltonian")]
)
def test_checkpoint_loaded_with_other_settings_continues_from_its_state(tmp_path, other):
    # The stored rigid state is valid whatever the settings; only the scheme's history is not.
    first, _ = _simulation(AxisIntegrator(2.1 * unit.femtoseconds, "paper"))
    first.step(30)
    before = _total_energy(first)
    path = tmp_path / "run.chk"
    first.saveCheckpoint(str(path))
    timestep = other.pop("timestep", 2.1)
    second, _ = _simulation(AxisIntegrator(timestep * unit.femtoseconds, **other))
    second.loadCheckpoint(str(path))
    assert _total_energy(second) == pytest.approx(before, rel=1e-12)
    second.step(30)
    # NVE from the same state: the energy stays where it was (the jump was to 5x its value).
    assert _total_energy(second) == pytest.approx(before, rel=1e-4)
    assert _site_state(second)[2] == pytest.approx(30 * 0.0021 + 30 * timestep * 1e-3, abs=1e-12)


@pytest.mark.parametrize("saved_with", ["verlet", "langevin"])
def test_state_of_another_integrator_loads(tmp_path, saved_with, backend):
    # Equilibrate with OpenMM's integrator, save the state, continue with this one.
    if saved_with == "verlet":
        integrator = openmm.VerletIntegrator(1.0 * unit.femtoseconds)
    else:
        integrator = openmm.LangevinMiddleIntegrator(300 * unit.kelvin, 1 / unit.picosecond, 1 * unit.femtoseconds)
    other, _ = _simulation(integrator)
    other.step(10)
    path = tmp_path / "state.xml"
    other.saveState(str(path))
    positions, velocities, time = _site_state(other)
    simulation, _ = _simulation(_integrator(backend, 2.1 * unit.femtoseconds))
    load_state(simulation.context, str(path))
    got = _site_state(simulation)
    np.testing.assert_array_equal(got[0], positions)
    assert got[2] == pytest.approx(time)
    simulation.step(5)
    assert math.isfinite(_total_energy(simulation))


def _overlapping(integrator) -> Simulation:
    simulation, box = _simulation(integrator, cells=2)
    positions = box.positions.copy()
    # Molecule 1 placed 0.05 nm from molecule 0: the Lennard-Jones repulsion is enormous.
    positions[3:6] = positions[0:3] + np.array([0.05, 0.0, 0.0])
    simulation.context.setPositions(positions)
    return simulation


def test_blow_up_raises_one_error_and_keeps_the_last_good_state(backend):
    simulation = _overlapping(_integrator(backend, 2.1 * unit.femtoseconds))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no RuntimeWarning of NumPy on the way
        with pytest.raises(IntegrationError) as raised:
            simulation.step(200)
    message = str(raised.value)
    assert "\n" not in message
    assert "step" in message and "ps" in message
    assert isinstance(raised.value, openmm.OpenMMException) and isinstance(raised.value, FloatingPointError)
    positions, velocities, _ = _site_state(simulation)
    assert np.isfinite(positions).all() and np.isfinite(velocities).all()
    failed_at = simulation.context.getStepCount()
    # Going on raises again (or runs), but never writes non-finite numbers into the Context.
    with pytest.raises(IntegrationError):
        simulation.step(200)
    assert simulation.context.getStepCount() >= failed_at
    assert np.isfinite(_site_state(simulation)[0]).all()


def test_too_large_a_step_on_cpu_keeps_the_last_good_state(backend):
    # 16 molecules at 20 fs, ten times the paper's step: the scheme diverges within a few steps
    # (OpenMM's step 10 with this start). Stepped one at a time, the failing call must leave in the
    # Context exactly what it held before it (positions, velocities, step count), all finite. The
    # splitting (the native backend's) is stable at 20 and 30 fs here and diverges at 40 fs (step 58).
    h = (20 if backend == "python" else 40) * unit.femtoseconds
    simulation, _ = _simulation(_integrator(backend, h), cells=2, platform="CPU")
    for _ in range(100):
        before = _site_state(simulation)
        steps_before = simulation.context.getStepCount()
        try:
            simulation.step(1)
        except IntegrationError:
            break
    else:
        pytest.fail("100 steps of 20 fs did not diverge: the case no longer tests the failure path")
    after = _site_state(simulation)
    np.testing.assert_array_equal(after[0], before[0])
    np.testing.assert_array_equal(after[1], before[1])
    assert after[2] == before[2] and simulation.context.getStepCount() == steps_before
    assert math.isfinite(_total_energy(simulation))
    # A run of many steps in one call stops at the same last good step, with nothing non-finite.
    simulation, _ = _simulation(_integrator(backend, h), cells=2, platform="CPU")
    with pytest.raises(IntegrationError) as raised:
        simulation.step(100)
    assert simulation.context.getStepCount() == steps_before
    # The message sends the user to the README's table of measured stable steps, which exists.
    assert "table 'Largest stable steps'" in str(raised.value)
    assert "\n### Largest stable steps\n" in (Path(__file__).parents[2] / "README.md").read_text()
    positions, velocities, _ = _site_state(simulation)
    assert np.isfinite(positions).all() and np.isfinite(velocities).all() and math.isfinite(_total_energy(simulation))


@pytest.mark.parametrize("platform", ["Reference", "CPU"])
def test_checkpoint_continuation_by_platform(tmp_path, platform, backend):
    # Reference continues bit for bit. OpenMM does not promise that on the CPU platform, for its own
    # VerletIntegrator neither (differences near 1e-8 nm after 200 steps have been seen), so there the
    # continuation is held to agree with the uninterrupted run as closely as Verlet's does.
    def run(integrator, split=None):
        box = build_propane(cells=2, temperature=300.0, seed=1)
        system, topology, positions = box.to_openmm(cutoff=0.9, switch_distance=0.6)
        properties = {"Threads": "1"} if platform == "CPU" else {}
        simulation = Simulation(topology, system, integrator, openmm.Platform.getPlatformByName(platform), properties)
        simulation.context.setPositions(positions)
        simulation.context.setVelocities(box.velocities)
        if split is None:
            simulation.step(200)
        else:
            simulation.step(split)
            simulation.saveCheckpoint(str(tmp_path / "run.chk"))
            simulation.loadCheckpoint(str(tmp_path / "run.chk"))
            simulation.step(200 - split)
        return _site_state(simulation)[0]

    straight = run(_integrator(backend, 2.1 * unit.femtoseconds))
    resumed = run(_integrator(backend, 2.1 * unit.femtoseconds), split=100)
    difference = float(np.abs(straight - resumed).max())
    if platform == "Reference":
        assert difference == 0.0
    else:
        verlet = float(
            np.abs(
                run(openmm.VerletIntegrator(2.1 * unit.femtoseconds))
                - run(openmm.VerletIntegrator(2.1 * unit.femtoseconds), split=100)
            ).max()
        )
        assert difference < 1e-6 and verlet < 1e-6


@pytest.mark.parametrize(
    "force",
    [
        lambda: openmm.MonteCarloAnisotropicBarostat(openmm.Vec3(1, 1, 1) * unit.bar, 300 * unit.kelvin),
    ],
)
def test_between_step_forces_are_refused_not_ignored(force):
    box = build_propane(cells=1, temperature=300.0, seed=0)
    system, topology, positions = box.to_openmm(cutoff=0.4)
    made = force()
    system.addForce(made)
    # The Python backend's limit: the native one leaves every barostat to OpenMM (tests/openmm/test_native.py).
    integrator = AxisIntegrator(2.1 * unit.femtoseconds, backend="python")
    simulation = Simulation(topology, system, integrator, openmm.Platform.getPlatformByName("Reference"))
    simulation.context.setPositions(positions)
    with pytest.raises(ValueError, match=type(made).__name__) as raised:
        simulation.step(1)
    assert "\n" not in str(raised.value)
