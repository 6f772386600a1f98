"""The DCD of a run: frame 0, a frame per row of energies.csv, molecules whole and in the box."""

from __future__ import annotations

import mdtraj
import numpy as np
import pytest

from omm_axes.app.runs import PropaneRun, run_propane
from omm_axes.app.trajectory import wrap_molecules


def test_wrapping_moves_whole_molecules_by_box_edges():
    box = np.array([1.0, 2.0, 3.0])
    rng = np.random.default_rng(0)
    positions = rng.uniform(-10, 10, size=(3, 3)).repeat(3, axis=0) + rng.normal(scale=0.1, size=(9, 3))
    masses = np.array([15.0, 14.0, 15.0] * 3)
    wrapped = wrap_molecules(positions, masses, [3, 3, 3], box)
    shifts = (wrapped - positions) / box
    np.testing.assert_allclose(shifts, np.round(shifts), atol=1e-12)  # whole box edges
    np.testing.assert_array_equal(np.round(shifts)[0::3], np.round(shifts)[1::3])  # molecules stay whole
    centers = np.einsum("ms,msd->md", masses.reshape(3, 3), wrapped.reshape(3, 3, 3)) / 44.0
    assert np.all((centers >= 0) & (centers < box))


@pytest.mark.parametrize("platform, integrator", [("numpy", "paper"), ("Reference", "verlet")])
def test_dcd_frames_match_energies_and_stay_in_the_box(tmp_path, platform, integrator):
    # Hot and long enough for the molecules to cross the 0.93 nm box several times.
    settings = PropaneRun(
        cells=1,
        cutoff=0.45,
        switch_distance=0.3,
        temperature=3000.0,
        timestep_fs=1.0,
        steps=4000,
        report_interval=100,
        platform=platform,
        integrator=integrator,
    )
    run_propane(settings, tmp_path / "run")
    rows = np.genfromtxt(tmp_path / "run" / "energies.csv", delimiter=",", names=True)
    trajectory = mdtraj.load(str(tmp_path / "run" / "trajectory.dcd"), top=str(tmp_path / "run" / "topology.pdb"))
    assert trajectory.n_frames == rows.size == 41
    state0 = mdtraj.load(str(tmp_path / "run" / "topology.pdb"))
    np.testing.assert_allclose(trajectory.xyz[0], state0.xyz[0], atol=1e-3)  # frame 0 is the start
    masses = np.array([15.035, 14.027, 15.035])
    xyz = trajectory.xyz.astype(float).reshape(trajectory.n_frames, -1, 3, 3)
    centers = np.einsum("s,fmsd->fmd", masses, xyz) / masses.sum()
    edge = trajectory.unitcell_lengths[0]
    assert np.all(centers >= 0) and np.all(centers < edge)
    bonds = np.linalg.norm(xyz[:, :, [0, 2]] - xyz[:, :, [1]], axis=-1)
    tolerance = 1e-7 if integrator == "paper" else 1e-6  # nm; float32 near 1 nm, + SETTLE's 1e-10 tolerance
    assert np.abs(bonds - 0.153).max() < 4 * tolerance
