"""The compute_* helpers on water trajectories, virtual sites included (they ride on their molecule's body)."""

from __future__ import annotations

import mdtraj as md
import numpy as np
import openmm
import openmm.unit as unit
import pytest

from omm_axes import AxisIntegrator
from omm_axes.analysis import compute_principal_axes, compute_rigid_fit_residual, compute_site_rdf
from omm_axes.models.water import build_water_box


@pytest.fixture(scope="module")
def water_trajectory() -> md.Trajectory:
    """Ten frames of 30 TIP4P-Ew waters (with their M sites) from the principal-axis integrator, double precision."""
    box = build_water_box("tip4pew", 30, max_iterations=100)
    integrator = AxisIntegrator(1.0 * unit.femtoseconds, method="splitting")
    context = openmm.Context(box.system, integrator, openmm.Platform.getPlatformByName("Reference"))
    context.setPositions(box.positions)
    context.setVelocitiesToTemperature(300 * unit.kelvin, 1)
    frames = []
    for _ in range(10):
        integrator.step(2)
        frames.append(context.getState(getPositions=True).getPositions(asNumpy=True).value_in_unit(unit.nanometer))
    topology = md.Topology.from_openmm(box.topology)
    edge = box.box_vectors.diagonal()
    return md.Trajectory(
        np.array(frames), topology, unitcell_lengths=np.tile(edge, (10, 1)), unitcell_angles=np.full((10, 3), 90.0)
    )


def test_rigid_fit_of_water_with_its_virtual_site_is_exact(water_trajectory):
    # mdtraj stores float32 coordinates: a rigid placement fits to their rounding, ~1e-7 nm at 1-2 nm.
    assert compute_rigid_fit_residual(water_trajectory).max() < 3e-7
    moved = water_trajectory.xyz.copy()
    moved[5, 3] += [0.001, 0.0, 0.0]  # the first molecule's M site off its definition in frame 5
    displaced = md.Trajectory(
        moved,
        water_trajectory.topology,
        unitcell_lengths=water_trajectory.unitcell_lengths,
        unitcell_angles=water_trajectory.unitcell_angles,
    )
    residual = compute_rigid_fit_residual(displaced)
    # The massless site does not pull the fit, so the residual is its displacement (float32 rounding aside).
    assert residual[5] == pytest.approx(1e-3, rel=1e-3) and np.delete(residual, 5).max() < 3e-7


def test_principal_axes_and_rdf_of_water(water_trajectory):
    axes = compute_principal_axes(water_trajectory)
    assert axes.shape == (10, 30, 3, 3)
    np.testing.assert_allclose(
        np.einsum("fmij,fmkj->fmik", axes, axes), np.broadcast_to(np.eye(3), axes.shape), atol=1e-5
    )
    radii, g, _ = compute_site_rdf(water_trajectory, "O-O", r_range=(0.0, 0.45), n_bins=45)
    assert radii[np.argmax(g)] == pytest.approx(0.28, abs=0.02)  # the first-shell peak of liquid water
