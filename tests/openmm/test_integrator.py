"""AxisIntegrator inside openmm.app.Simulation: the one-line swap, reporters, checkpoints, refusals."""

from __future__ import annotations

import copy

import mdtraj
import numpy as np
import openmm
import pytest
from openmm import unit
from openmm.app import DCDReporter, Simulation, StateDataReporter

import omm_axes
from omm_axes import AxisDynamics
from omm_axes.models.propane import build_propane

REFERENCE = openmm.Platform.getPlatformByName("Reference")


@pytest.fixture(scope="module")
def propane():
    box = build_propane(cells=2, temperature=300.0, seed=1)
    system, topology, positions = box.to_openmm(cutoff=0.9, switch_distance=0.8)
    return box, system, topology, positions


def _simulation(propane, integrator, velocities=None):
    box, system, topology, positions = propane
    simulation = Simulation(topology, system, integrator, REFERENCE)
    simulation.context.setPositions(positions)
    simulation.context.setVelocities(box.velocities if velocities is None else velocities)
    return simulation


def _positions(simulation):
    return simulation.context.getState(getPositions=True).getPositions(asNumpy=True)._value


def _velocities(simulation):
    return simulation.context.getState(getVelocities=True).getVelocities(asNumpy=True)._value


def _assert_same_state(simulation, reference):
    assert simulation.currentStep == reference.currentStep
    np.testing.assert_array_equal(_positions(simulation), _positions(reference))
    np.testing.assert_array_equal(_velocities(simulation), _velocities(reference))


def _checkpointed(propane, integrator, split, path):
    """(straight, first, resumed): ``split + 10`` steps in one go; ``split`` steps, then an OpenMM
    checkpoint saved to ``path``; a new Simulation of a new ``integrator()``, not yet loaded."""
    straight = _simulation(propane, integrator())
    straight.step(split + 10)
    first = _simulation(propane, integrator())
    first.step(split)
    first.saveCheckpoint(str(path))
    _, system, topology, _ = propane
    return straight, first, Simulation(topology, system, integrator(), REFERENCE)


def _bond_lengths(positions):
    molecules = positions.reshape(-1, 3, 3)
    return np.linalg.norm(molecules[:, [0, 1, 0]] - molecules[:, [1, 2, 2]], axis=-1)


def test_one_line_swap_agrees_with_constrained_verlet_at_small_step(propane):
    h = 0.25 * unit.femtoseconds
    axis = _simulation(propane, omm_axes.AxisIntegrator(h, method="paper"))
    axis.integrator.prepare()  # the rigid start is now in the Context
    state = axis.context.getState(getPositions=True, getVelocities=True)
    start_positions = state.getPositions(asNumpy=True)._value
    verlet_integrator = openmm.VerletIntegrator(h)
    verlet_integrator.setConstraintTolerance(1e-12)
    verlet = _simulation(propane, verlet_integrator, state.getVelocities(asNumpy=True)._value)
    verlet.context.setPositions(start_positions)
    np.testing.assert_array_equal(_positions(verlet), _positions(axis))
    axis.step(100)
    verlet.step(100)
    moved = np.abs(_positions(axis) - start_positions).max()
    assert moved > 1e-3
    assert np.abs(_positions(axis) - _positions(verlet)).max() < 1e-6
    reference_bonds = _bond_lengths(start_positions)
    for simulation in (axis, verlet):
        np.testing.assert_allclose(_bond_lengths(_positions(simulation)), reference_bonds, atol=1e-9)


def test_steps_time_reporters_and_temperature(propane, tmp_path):
    h = 2.1 * unit.femtoseconds
    axis = _simulation(propane, omm_axes.AxisIntegrator(h))
    log = tmp_path / "log.csv"
    axis.reporters.append(
        StateDataReporter(str(log), 10, step=True, time=True, kineticEnergy=True, totalEnergy=True, temperature=True)
    )
    axis.reporters.append(DCDReporter(str(tmp_path / "traj.dcd"), 10))
    verlet = _simulation(propane, openmm.VerletIntegrator(h))
    axis.step(35)
    verlet.step(35)
    assert axis.currentStep == 35
    axis_time = axis.context.getState().getTime()
    assert axis_time == verlet.context.getState().getTime()  # the same float accumulation as Verlet
    rows = np.loadtxt(log, delimiter=",", skiprows=1)
    np.testing.assert_array_equal(rows[:, 0], [10, 20, 30])
    integrator = axis.integrator
    kinetic = integrator.kinetic_energies()["kinetic"]
    dof = 6 * 16 - 0  # no CMMotionRemover in the builder's System
    assert integrator.degrees_of_freedom == dof
    expected = 2 * kinetic / (dof * omm_axes.units.BOLTZMANN)
    assert integrator.computeSystemTemperature().value_in_unit(unit.kelvin) == pytest.approx(expected)
    state = axis.context.getState(getEnergy=True)
    assert state.getKineticEnergy().value_in_unit(unit.kilojoule_per_mole) == pytest.approx(kinetic, rel=1e-12)
    # the DCD holds rigid molecules to its float32 precision
    box, *_ = propane
    pdb = tmp_path / "top.pdb"
    box.write_pdb(pdb)
    trajectory = mdtraj.load(str(tmp_path / "traj.dcd"), top=str(pdb))
    assert trajectory.n_frames == 3 and trajectory.n_residues == 16
    bonds = np.array([_bond_lengths(frame.astype(float)) for frame in trajectory.xyz])
    assert np.abs(bonds - bonds[0]).max() < 1e-6


def test_agrees_with_the_numpy_backend_for_100_steps(propane):
    box, *_ = propane
    axis = _simulation(propane, omm_axes.AxisIntegrator(2.1 * unit.femtoseconds))
    axis.step(100)
    numpy_run = AxisDynamics(
        box.rigid_bodies(),
        box.lennard_jones(0.9, 0.8),
        timestep=0.0021,
        start_timestep=0.0021 / 4,
        start_steps=8,
    )
    numpy_run.set_site_state(box.positions, box.velocities)
    numpy_run.step(8 + 98)  # 2 OpenMM steps of 4 RK5 substeps, then 98 predictor-corrector steps
    assert np.abs(_positions(axis) - numpy_run.site_positions()).max() < 1e-9


@pytest.mark.parametrize("variant", ["gear", "adams"])  # histories of positions (3 per site) or states (6)
@pytest.mark.parametrize("split", [1, 12])  # during the Runge-Kutta start and in the multistep phase
def test_checkpoint_continues_bit_identically(propane, split, variant, tmp_path):
    def integrator():
        return omm_axes.AxisIntegrator(2.1 * unit.femtoseconds, method_options={"variant": variant})

    path = tmp_path / "run.chk"
    straight, first, resumed = _checkpointed(propane, integrator, split, path)
    first.step(3)  # the original goes on; loading must not be confused by that
    resumed.loadCheckpoint(str(path))
    resumed.step(10)
    first.loadCheckpoint(str(path))
    first.step(10)
    for simulation in (resumed, first):
        _assert_same_state(simulation, straight)


def test_new_velocities_are_projected_and_restart_the_scheme(propane):
    axis = _simulation(propane, omm_axes.AxisIntegrator(2.1 * unit.femtoseconds))
    axis.step(12)
    axis.context.setVelocitiesToTemperature(200 * unit.kelvin, 5)
    axis.step(1)
    velocities = axis.context.getState(getVelocities=True).getVelocities(asNumpy=True)._value
    positions = _positions(axis)
    molecules, rates = positions.reshape(-1, 3, 3), velocities.reshape(-1, 3, 3)
    for i, j in ((0, 1), (1, 2), (0, 2)):
        bond_rate = np.einsum("md,md->m", molecules[:, i] - molecules[:, j], rates[:, i] - rates[:, j])
        assert np.abs(bond_rate).max() < 1e-10  # rigid velocities
    assert axis.integrator.dynamics.next_timestep < 0.0021  # the paper scheme started again


def _hand_built_system():
    """A 4-site non-planar body, a linear 2-site body and a free particle, with a soft external trap."""
    tetra = np.array([[0.0, 0.0, 0.0], [0.12, 0.01, 0.0], [0.02, 0.15, 0.01], [0.03, 0.04, 0.11]])
    linear = np.array([[0.5, 0.5, 0.5], [0.61, 0.52, 0.47]])
    free = np.array([[-0.4, 0.3, 0.2]])
    positions = np.vstack([tetra, linear, free])
    masses = [12.0, 1.0, 14.0, 16.0, 12.0, 16.0, 40.0]
    system = openmm.System()
    for mass in masses:
        system.addParticle(mass)
    for i in range(4):
        for j in range(i + 1, 4):
            system.addConstraint(i, j, float(np.linalg.norm(tetra[i] - tetra[j])))
    system.addConstraint(4, 5, float(np.linalg.norm(linear[0] - linear[1])))
    trap = openmm.CustomExternalForce("k*(x^2 + 2*y^2 + 3*z^2) + c*x*y")
    trap.addGlobalParameter("k", 50.0)
    trap.addGlobalParameter("c", 20.0)
    for i in range(len(masses)):
        trap.addParticle(i, [])
    system.addForce(trap)
    return system, positions


@pytest.mark.parametrize("method", ["paper", "rk5", "rk4"])
def test_generic_rigid_molecules_from_a_hand_built_system(method):
    system, positions = _hand_built_system()
    integrator = omm_axes.AxisIntegrator(1.0 * unit.femtoseconds, method=method)
    context = openmm.Context(system, integrator, REFERENCE)
    context.setPositions(positions)
    context.setVelocitiesToTemperature(300 * unit.kelvin, 2)
    integrator.prepare()
    kinds = sorted(str(body.kind) for body in integrator.dynamics.bodies.bodies)
    assert kinds == ["3d", "linear", "point"]
    assert integrator.degrees_of_freedom == 6 + 5 + 3

    def total_energy():
        state = context.getState(getEnergy=True)
        return (state.getPotentialEnergy() + state.getKineticEnergy()).value_in_unit(unit.kilojoule_per_mole)

    energy = total_energy()
    integrator.step(300)
    assert total_energy() == pytest.approx(energy, rel={"paper": 1e-9, "rk5": 1e-8, "rk4": 1e-6}[method])
    final = context.getState(getPositions=True).getPositions(asNumpy=True)._value
    for k in range(system.getNumConstraints()):
        i, j, distance = system.getConstraintParameters(k)
        assert np.linalg.norm(final[i] - final[j]) == pytest.approx(distance.value_in_unit(unit.nanometer), abs=1e-12)
    assert integrator.diagnostics()["max_constraint_deviation"] <= 1e-14


def test_non_rigid_cluster_moves_by_rattle_and_the_paper_scheme_is_refused_naming_splitting():
    system, positions = _hand_built_system()
    system.removeConstraint(0)  # the tetrahedron loses one edge: a flexible cluster
    integrator = omm_axes.AxisIntegrator(1.0 * unit.femtoseconds)  # method left unset: the splitting scheme
    context = openmm.Context(system, integrator, REFERENCE)
    context.setPositions(positions)
    integrator.step(5)
    assert integrator.dynamics.method == "splitting"
    paper = omm_axes.AxisIntegrator(1.0 * unit.femtoseconds, method="paper")
    context = openmm.Context(system, paper, REFERENCE)
    context.setPositions(positions)
    with pytest.raises(ValueError, match=r"^method='paper' .*particles \[0, 1, 2, 3\] .* use method='splitting'"):
        paper.prepare()


def test_stepping_from_openmm_itself_is_refused(propane):
    box, system, topology, positions = propane
    compound = openmm.CompoundIntegrator()
    axis = omm_axes.AxisIntegrator(2.1 * unit.femtoseconds)
    compound.addIntegrator(axis)
    context = openmm.Context(system, compound, REFERENCE)
    context.setPositions(positions)
    compound.step(1)  # runs the C++ program, not the Python dynamics
    kinetic = context.getState(getEnergy=True).getKineticEnergy().value_in_unit(unit.kilojoule_per_mole)
    assert not np.isfinite(kinetic)
    with pytest.raises(RuntimeError, match="stepped by OpenMM itself"):
        axis.step(1)
    with pytest.raises(TypeError, match="cannot be copied"):
        copy.deepcopy(omm_axes.AxisIntegrator(1.0))


def test_bad_arguments():
    with pytest.raises(ValueError, match="unknown method 'leapfrog'"):
        omm_axes.AxisIntegrator(1.0 * unit.femtoseconds, method="leapfrog")
    with pytest.raises(ValueError, match="unknown correction 'shake'"):
        omm_axes.AxisIntegrator(1.0 * unit.femtoseconds, correction="shake")
    with pytest.raises(ValueError, match="timestep must be positive"):
        omm_axes.AxisIntegrator(0.0)
    with pytest.raises(RuntimeError, match="not attached to a Context"):
        omm_axes.AxisIntegrator(1.0 * unit.femtoseconds).step(1)


def test_after_a_failed_step_the_context_shows_the_stored_state_and_the_run_goes_on(propane):
    axis = _simulation(propane, omm_axes.AxisIntegrator(2.1 * unit.femtoseconds))
    axis.step(5)
    forces = axis.integrator.dynamics.forces
    compute_forces, calls = forces.compute_forces, []

    def failing(positions):
        calls.append(1)
        if len(calls) == 3:
            raise RuntimeError("force failure")
        return compute_forces(positions)

    forces.compute_forces = failing
    with pytest.raises(RuntimeError, match="force failure"):
        axis.step(5)
    stored = axis.integrator.dynamics.site_positions()
    assert axis.context.getStepCount() == 5 + 2
    np.testing.assert_array_equal(_positions(axis), stored)  # not the trial positions of the failed evaluation
    forces.compute_forces = compute_forces
    axis.step(3)  # restarts the scheme from the stored state
    assert axis.context.getStepCount() == 10
    assert axis.integrator.dynamics.diagnostics()["max_constraint_deviation"] < 1e-14


@pytest.mark.parametrize(
    "options, message",
    [
        ({"form": "newton"}, "unknown form 'newton'"),
        ({"form": "hamiltonian", "method_options": {"variant": "gear"}}, "the hamiltonian form is first-order"),
        ({"method_options": {"order": 9}}, "order must be one of"),
        ({"method": "splitting", "form": "hamiltonian"}, "use form='lagrangian'"),
    ],
)
def test_the_same_settings_check_as_the_dynamics(options, message):
    body = omm_axes.RigidBody.from_sites([1.0, 2.0, 3.0], [[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0.05]])
    with pytest.raises(ValueError, match=message):
        omm_axes.AxisIntegrator(0.002, **options)
    with pytest.raises(ValueError, match=message):
        AxisDynamics([body], timestep=0.002, **options)


@pytest.mark.parametrize(
    "method, variant", [("paper", "gear"), ("paper", "adams"), ("rk4", None), ("splitting", None)]
)
def test_storage_is_sized_from_the_settings(method, variant):
    """2 state slots, plus per history row 1 slot (positions, 3 per particle) or 2 (states, 6)."""
    options = {} if variant is None else {"method_options": {"variant": variant}}
    integrator = omm_axes.AxisIntegrator(0.002, method=method, backend="python", **options)  # its CustomIntegrator
    names = [integrator.getPerDofVariableName(k) for k in range(integrator.getNumPerDofVariables())]
    stores = [name for name in names if name.startswith("axes_store")]
    rows = {"gear": 8, "adams": 8, None: 1 if method == "splitting" else 0}[variant]  # max(8, 4 * 2)
    assert len(stores) == 2 + {"gear": 1, "adams": 2, None: 2}[variant] * rows


def test_splitting_runs_in_a_simulation(propane, backend):
    integrator = omm_axes.AxisIntegrator(4.2 * unit.femtoseconds, method="splitting", backend=backend)
    simulation = _simulation(propane, integrator)
    energies = []
    for _ in range(4):
        simulation.step(5)
        state = simulation.context.getState(getEnergy=True)
        total = state.getKineticEnergy() + state.getPotentialEnergy()
        energies.append(total.value_in_unit(unit.kilojoule_per_mole))
    assert simulation.currentStep == 20 and simulation.integrator.diagnostics()["method"] == "splitting"
    if backend == "python":
        assert simulation.integrator.dynamics.diagnostics()["force_evaluations"] == 21
    assert np.ptp(energies) < 2e-3 * abs(energies[0])
    np.testing.assert_allclose(_bond_lengths(_positions(simulation)), _bond_lengths(propane[0].positions), atol=1e-12)


@pytest.mark.parametrize("split", [1, 12])
def test_splitting_continues_bit_identically_from_an_openmm_checkpoint(propane, split, tmp_path):
    def integrator():
        return omm_axes.AxisIntegrator(4.2 * unit.femtoseconds, method="splitting")

    path = tmp_path / "run.chk"
    straight, _, resumed = _checkpointed(propane, integrator, split, path)
    resumed.loadCheckpoint(str(path))
    resumed.step(10)
    _assert_same_state(resumed, straight)
