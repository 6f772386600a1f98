"""Rigid bodies found in an openmm.System."""

from __future__ import annotations

import numpy as np
import openmm
import pytest

from omm_axes.models.propane import build_propane
from omm_axes.openmm.system import bodies_from_system, constrained_shape


def test_propane_clusters_become_planar_bodies_with_the_constrained_shape():
    box = build_propane(cells=1, seed=0)
    system, _, _ = box.to_openmm(cutoff=0.45)
    noisy = box.positions + 1e-3 * np.random.default_rng(0).normal(size=box.positions.shape)
    found = bodies_from_system(system, noisy)
    assert [str(b.kind) for b in found.bodies] == ["planar", "planar"]
    assert found.identity_order and found.removed_degrees_of_freedom == 0
    body = found.bodies[0]
    sites = body.site_positions(body.center, body.axes)
    distances = [np.linalg.norm(sites[i] - sites[j]) for i, j in ((0, 1), (1, 2), (0, 2))]
    np.testing.assert_allclose(distances, box.model.site_distances(), rtol=1e-13)  # exact, despite the noise


def test_scattered_clusters_free_particles_and_groups():
    system = openmm.System()
    for mass in (1.0, 2.0, 3.0, 4.0, 5.0):
        system.addParticle(mass)
    system.addConstraint(0, 3, 0.1)  # a linear body made of particles 0 and 3
    system.addForce(openmm.CMMotionRemover())
    positions = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.1, 0, 0], [0, 0, 1.0]])
    found = bodies_from_system(system, positions)
    assert [str(b.kind) for b in found.bodies] == ["linear", "point", "point", "point"]
    np.testing.assert_array_equal(found.order, [0, 3, 1, 2, 4])
    assert found.removed_degrees_of_freedom == 3
    grouped = bodies_from_system(system, positions, groups=[[0, 3, 2]])
    assert [str(b.kind) for b in grouped.bodies] == ["planar", "point", "point"]
    with pytest.raises(ValueError, match="joins two rigid groups"):
        bodies_from_system(system, positions, groups=[[0, 1], [3, 4]])
    with pytest.raises(ValueError, match="more than one rigid group"):
        bodies_from_system(system, positions, groups=[[0, 3], [3, 4]])


def test_flexible_cluster_and_unsupported_particles_are_named():
    system = openmm.System()
    for _ in range(3):
        system.addParticle(12.0)
    system.addConstraint(0, 1, 0.15)
    system.addConstraint(1, 2, 0.15)
    positions = np.array([[0, 0, 0], [0.15, 0, 0], [0.2, 0.14, 0]])
    with pytest.raises(ValueError, match=r"particles \[0, 1, 2\]: .*not rigid under their 2 constraints"):
        bodies_from_system(system, positions)
    system.setParticleMass(2, 0.0)
    with pytest.raises(ValueError, match=r"particles \[2\] have zero mass"):
        bodies_from_system(system, positions)


def test_constrained_shape_is_the_nearest_exact_shape():
    rng = np.random.default_rng(1)
    shape = rng.normal(size=(5, 3)) * 0.1
    pairs = np.array([(i, j) for i in range(5) for j in range(i + 1, 5)])
    distances = np.linalg.norm(shape[pairs[:, 0]] - shape[pairs[:, 1]], axis=1)
    result = constrained_shape(shape + 1e-4 * rng.normal(size=shape.shape), pairs, distances)
    np.testing.assert_allclose(
        np.linalg.norm(result[pairs[:, 0]] - result[pairs[:, 1]], axis=1), distances, rtol=1e-12
    )
    assert np.abs(result - shape).max() < 1e-3  # handedness and placement kept
