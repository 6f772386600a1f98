"""Analyse the DCD of a short run with mdtraj and omm_axes.analysis."""

import mdtraj
import openmm
from openmm import unit
from openmm.app import DCDReporter, PDBFile, Simulation

import omm_axes
from omm_axes.analysis import compute_axis_orthonormality, compute_geometry_deviation, compute_msd
from omm_axes.models.propane import build_propane

# A short run to analyse: 16 propane molecules, a frame every 5 steps of 2 fs.
box = build_propane(cells=2, temperature=300.0, seed=0)
system, topology, positions = box.to_openmm(cutoff=0.9, switch_distance=0.6)
simulation = Simulation(
    topology, system, omm_axes.AxisIntegrator(2 * unit.femtoseconds), openmm.Platform.getPlatformByName("CPU")
)
simulation.context.setPositions(positions)
simulation.context.setVelocitiesToTemperature(300 * unit.kelvin)
PDBFile.writeFile(topology, positions, open("top.pdb", "w"))
simulation.reporters.append(DCDReporter("traj.dcd", 5))
simulation.step(100)

traj = mdtraj.load("traj.dcd", top="top.pdb")
masses = [15.035, 14.027, 15.035]  # united-atom CH3, CH2, CH3: one value per site of each molecule
geometry = compute_geometry_deviation(traj)  # nm, one value per frame: how far from the first frame's shape
axes = compute_axis_orthonormality(traj, masses=masses)  # max |u_i.u_j - delta_ij| per frame
lags, msd = compute_msd(traj, masses=masses, timestep=0.010)  # ps between frames: 5 steps of 2 fs
print(f"{traj.n_frames} frames; largest geometry deviation {geometry.max():.1e} nm, axes {axes.max():.1e}")
print(f"MSD of the centres of mass at {lags[-1]:.2f} ps: {msd[-1]:.2e} nm^2")
