"""An ordinary OpenMM script of 16 rigid propane molecules, stepped by the principal-axis integrator."""

import openmm
from openmm import unit
from openmm.app import DCDReporter, Simulation, StateDataReporter

import omm_axes
from omm_axes.models.propane import build_propane

box = build_propane(cells=2, temperature=300.0, seed=0)  # or any System of rigid constraint clusters
system, topology, positions = box.to_openmm(cutoff=0.9, switch_distance=0.6)
integrator = omm_axes.AxisIntegrator(2.1 * unit.femtoseconds, method="paper")  # was VerletIntegrator(2.1 fs)
simulation = Simulation(topology, system, integrator, openmm.Platform.getPlatformByName("CPU"))
simulation.context.setPositions(positions)
simulation.context.setVelocitiesToTemperature(300 * unit.kelvin)
simulation.reporters.append(DCDReporter("traj.dcd", 10))
simulation.reporters.append(StateDataReporter("log.csv", 10, step=True, totalEnergy=True, temperature=True))
simulation.step(100)
print(integrator.diagnostics())  # constraint deviation (stored, before correction), kinetic energy split, T
