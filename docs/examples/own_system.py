"""Write a System and a State as XmlSerializer files, the input of ``omm-axes run --system``."""

import openmm
from openmm import unit

from omm_axes.models.water import build_water_box

box = build_water_box("tip3p", 64)
integrator = openmm.LangevinMiddleIntegrator(300 * unit.kelvin, 1 / unit.picosecond, 2 * unit.femtoseconds)
context = openmm.Context(box.system, integrator, openmm.Platform.getPlatformByName("CPU"))
context.setPositions(box.positions_quantity())
context.setVelocitiesToTemperature(300 * unit.kelvin)
integrator.step(10)
with open("system.xml", "w") as stream:
    stream.write(openmm.XmlSerializer.serialize(box.system))
with open("state.xml", "w") as stream:
    stream.write(openmm.XmlSerializer.serialize(context.getState(getPositions=True, getVelocities=True)))
