"""Fixtures of the analysis tests: a spinning propane box, and the same frames read back from DCD."""

from __future__ import annotations

import mdtraj as md
import numpy as np
import pytest

from tests.analysis.trajectories import BOX, N_MOL, rigid_frames, trajectory


@pytest.fixture(scope="module")
def spinning() -> tuple[np.ndarray, np.ndarray, float]:
    """40 frames of every molecule turning about its own random axis through more than a full turn."""
    rng = np.random.default_rng(7)
    axes = rng.normal(size=(N_MOL, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    omega = 2.0  # rad/ps: 0.2 rad per frame, 7.8 rad in all
    return rigid_frames(40, omega, axes), axes, omega


@pytest.fixture(scope="module")
def loaded_dcd(tmp_path_factory, spinning) -> md.Trajectory:
    """The spinning frames saved as DCD with a PDB topology and loaded again by mdtraj (time in frames)."""
    folder = tmp_path_factory.mktemp("dcd")
    dcd, pdb = folder / "propane.dcd", folder / "propane.pdb"
    trajectory(spinning[0]).save_dcd(str(dcd))
    BOX.write_pdb(pdb)
    loaded = md.load(str(dcd), top=str(pdb))
    assert loaded.n_frames == 40 and loaded.unitcell_vectors is not None
    return loaded
