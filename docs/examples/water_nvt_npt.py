"""Rigid TIP3P water in NVT, then NPT with OpenMM's MonteCarloBarostat, on the CPU platform."""

import openmm
from openmm import app, unit

import omm_axes
from omm_axes.models.water import build_water_box

box = build_water_box("tip3p", 64)  # Modeller.addSolvent, PME, rigidWater=True, minimized
platform = openmm.Platform.getPlatformByName("CPU")

# NVT: the rigid-body Langevin integrator in place of LangevinMiddleIntegrator with SETTLE.
integrator = omm_axes.AxisLangevinIntegrator(300 * unit.kelvin, 1 / unit.picosecond, 2 * unit.femtoseconds)
simulation = app.Simulation(box.topology, box.system, integrator, platform)
simulation.context.setPositions(box.positions_quantity())
simulation.context.setVelocitiesToTemperature(300 * unit.kelvin)
simulation.step(20)
print("NVT temperature (K):", integrator.computeSystemTemperature().value_in_unit(unit.kelvin))
state = simulation.context.getState(getPositions=True, getVelocities=True)

# NPT: the same System with a barostat, continued from the NVT state.
system = box.system
system.addForce(openmm.MonteCarloBarostat(1 * unit.bar, 300 * unit.kelvin, 25))
integrator = omm_axes.AxisLangevinIntegrator(300 * unit.kelvin, 1 / unit.picosecond, 2 * unit.femtoseconds)
simulation = app.Simulation(box.topology, system, integrator, platform)
simulation.context.setPositions(state.getPositions())
simulation.context.setVelocities(state.getVelocities())
simulation.step(50)
volume = simulation.context.getState().getPeriodicBoxVolume().value_in_unit(unit.nanometer**3)
print(f"NPT volume {volume:.3f} nm^3;", integrator.diagnostics()["barostat_attempted"], "barostat moves attempted")
