"""Synthetic propane trajectories whose motion is known analytically, shared by the analysis tests."""

from __future__ import annotations

import math

import mdtraj as md
import numpy as np

from omm_axes.models.propane import build_propane

# United-atom masses of C1 (CH3), C2 (CH2), C3 (CH3), typed in again rather than read from the model.
UA_MASSES = np.array([15.035, 14.027, 15.035])
BOND = 0.153
DT = 0.1  # ps between frames
# float32 storage of coordinates of a few nm: errors of a few 1e-7 nm.
FLOAT32_NM = 2e-6

BOX = build_propane(cells=2, seed=0)
N_MOL = BOX.n_molecules
EDGE = BOX.box.copy()
TOPOLOGY = md.Topology.from_openmm(BOX.to_topology())
SITES0 = BOX.positions.reshape(N_MOL, 3, 3)
CENTRES0 = np.einsum("s,msd->md", UA_MASSES, SITES0) / UA_MASSES.sum()


def rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues' rotation matrix about the unit vector ``axis``."""
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    cross = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * cross + (1 - math.cos(angle)) * cross @ cross


def c1_c3_direction(sites: np.ndarray) -> np.ndarray:
    """Unit vectors C1 -> C3 of molecules given as (n_mol, 3, 3) site arrays."""
    vector = sites[:, 2] - sites[:, 0]
    return vector / np.linalg.norm(vector, axis=-1, keepdims=True)


def plane_normal(sites: np.ndarray) -> np.ndarray:
    """Unit normals of the C1-C2-C3 planes of molecules given as (n_mol, 3, 3) site arrays."""
    normal = np.cross(sites[:, 0] - sites[:, 1], sites[:, 2] - sites[:, 1])
    return normal / np.linalg.norm(normal, axis=-1, keepdims=True)


def rigid_frames(
    n_frames: int, omega: float = 0.0, axes: np.ndarray | None = None, velocities: np.ndarray | None = None
) -> np.ndarray:
    """Sites (n_frames, n_mol, 3, 3): molecule m turns about axes[m] at rate omega and drifts at velocities[m]."""
    axes = plane_normal(SITES0) if axes is None else axes
    velocities = np.zeros((N_MOL, 3)) if velocities is None else velocities
    frames = np.empty((n_frames, N_MOL, 3, 3))
    relative = SITES0 - CENTRES0[:, None]
    for frame in range(n_frames):
        time = frame * DT
        for molecule in range(N_MOL):
            turned = relative[molecule] @ rotation(axes[molecule], omega * time).T
            frames[frame, molecule] = CENTRES0[molecule] + velocities[molecule] * time + turned
    return frames


def trajectory(sites: np.ndarray, unitcell: bool = True) -> md.Trajectory:
    """An mdtraj trajectory of the sites (n_frames, n_mol, 3, 3), nm, with the box of BOX unless unitcell=False."""
    n_frames = sites.shape[0]
    cell = {}
    if unitcell:
        cell = {"unitcell_lengths": np.tile(EDGE, (n_frames, 1)), "unitcell_angles": np.full((n_frames, 3), 90.0)}
    return md.Trajectory(sites.reshape(n_frames, -1, 3), TOPOLOGY, time=np.arange(n_frames) * DT, **cell)
