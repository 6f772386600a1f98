"""Every water model that openmm.app ships, with PME, through Simulation and the one-line swap."""

from __future__ import annotations

import numpy as np
import openmm
import openmm.app as app
import openmm.unit as unit
import pytest

from omm_axes import AxisIntegrator
from omm_axes.models.water import WATER_MODELS, available_water_models, build_water_box

MODELS = available_water_models()
STEPS = 12
#: One model of each geometry in the default run (3 sites, a charge site M, two lone pairs); the rest with --runslow.
QUICK = {"tip3p", "tip4pew", "tip5p"}


@pytest.fixture(
    scope="module",
    params=[model if model in QUICK else pytest.param(model, marks=pytest.mark.slow) for model in MODELS],
)
def water_box(request):
    return build_water_box(request.param, 30, max_iterations=200)


@pytest.fixture(scope="module")
def verlet_energies(water_box):
    return _run(water_box, openmm.VerletIntegrator(1.0 * unit.femtoseconds))[1]


def _energy(simulation: app.Simulation) -> float:
    state = simulation.context.getState(getEnergy=True)
    return (state.getPotentialEnergy() + state.getKineticEnergy()).value_in_unit(unit.kilojoule_per_mole)


def _run(box, integrator) -> tuple[app.Simulation, np.ndarray]:
    simulation = app.Simulation(box.topology, box.system, integrator, openmm.Platform.getPlatformByName("Reference"))
    simulation.context.setPositions(box.positions)
    simulation.context.setVelocitiesToTemperature(300 * unit.kelvin, 5)
    # Without net momentum: Verlet's CMMotionRemover would take it out at its first step (a jump in E).
    velocities = simulation.context.getState(getVelocities=True).getVelocities(asNumpy=True)._value
    masses = np.array([box.system.getParticleMass(i)._value for i in range(box.system.getNumParticles())])
    simulation.context.setVelocities(velocities - masses @ velocities / masses.sum())
    energies = []
    for _ in range(STEPS):
        simulation.step(1)
        energies.append(_energy(simulation))
    return simulation, np.array(energies)


def test_the_installed_openmm_ships_the_usual_models():
    assert {"tip3p", "spce", "tip4pew", "tip5p"} <= set(MODELS)


def test_box_has_the_molecules_virtual_sites_and_pme(water_box):
    box = water_box
    sites = 3 + WATER_MODELS[box.model].virtual_sites
    assert box.n_molecules == 30 and box.system.getNumParticles() == 30 * sites
    virtual = sum(box.system.isVirtualSite(i) for i in range(box.system.getNumParticles()))
    assert virtual == 30 * WATER_MODELS[box.model].virtual_sites
    nonbonded = next(f for f in box.system.getForces() if isinstance(f, openmm.NonbondedForce))
    assert nonbonded.getNonbondedMethod() == openmm.NonbondedForce.PME


@pytest.mark.parametrize("method", ["paper", "splitting"])
def test_water_runs_rigid_with_exact_virtual_sites_and_conserves_energy(water_box, verlet_energies, method):
    box = water_box
    simulation, energies = _run(box, AxisIntegrator(1.0 * unit.femtoseconds, method=method))
    context = simulation.context
    positions = context.getState(getPositions=True).getPositions(asNumpy=True).value_in_unit(unit.nanometer)
    # Rigid: every constrained distance (SETTLE's triangle) exact to round-off.
    for k in range(box.system.getNumConstraints()):
        i, j, distance = box.system.getConstraintParameters(k)
        assert np.linalg.norm(positions[i] - positions[j]) == pytest.approx(
            distance.value_in_unit(unit.nanometer), rel=1e-12
        )
    context.computeVirtualSites()
    moved = context.getState(getPositions=True).getPositions(asNumpy=True).value_in_unit(unit.nanometer) - positions
    assert np.abs(moved).max() < 1e-12
    # Degrees of freedom as OpenMM counts them: 3 per massive particle, minus constraints, minus 3 (CMMotionRemover).
    massive = sum(box.system.getParticleMass(i) > 0 * unit.dalton for i in range(box.system.getNumParticles()))
    assert simulation.integrator.degrees_of_freedom == 3 * massive - box.system.getNumConstraints() - 3
    # Against Verlet+SETTLE from the same start. In a box this small (cutoff 0.47 nm, no switch, PME at
    # OpenMM's default tolerance) the energy range of every integrator at 1 fs is set by the forces'
    # inconsistency with the energy (Verlet: about 1e-3 relative over 12 steps), not by the scheme: the paper
    # scheme measured 0.5-1.2 times Verlet's range, the splitting scheme 0.99-1.0 times. Double-counted or
    # lost virtual-site forces make it orders of magnitude larger.
    assert np.ptp(energies) < 2 * np.ptp(verlet_energies)


def test_checkpoint_of_a_water_run_continues_bit_identically(water_box):
    """The shapes with their massless sites travel in the checkpoint (Reference platform)."""
    box = water_box

    def simulation() -> app.Simulation:
        integrator = AxisIntegrator(1.0 * unit.femtoseconds, method="paper")
        return app.Simulation(box.topology, box.system, integrator, openmm.Platform.getPlatformByName("Reference"))

    first = simulation()
    first.context.setPositions(box.positions)
    first.context.setVelocitiesToTemperature(300 * unit.kelvin, 2)
    first.step(3)
    checkpoint = first.context.createCheckpoint()
    first.step(3)
    second = simulation()
    second.context.loadCheckpoint(checkpoint)
    second.step(3)
    positions = [s.context.getState(getPositions=True).getPositions(asNumpy=True)._value for s in (first, second)]
    np.testing.assert_array_equal(positions[0], positions[1])
