"""Rigid bodies found in an openmm.System."""

from __future__ import annotations

import numpy as np
import openmm
import pytest

from omm_axes import AxisIntegrator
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


def test_flexible_cluster_is_point_bodies_with_its_constraints_and_unsupported_particles_are_named():
    system = openmm.System()
    for _ in range(3):
        system.addParticle(12.0)
    system.addConstraint(0, 1, 0.15)
    system.addConstraint(1, 2, 0.15)
    positions = np.array([[0, 0, 0], [0.15, 0, 0], [0.2, 0.14, 0]])
    found = bodies_from_system(system, positions)  # two constraints on three sites: bending is free
    assert [str(body.kind) for body in found.bodies] == ["point"] * 3
    assert found.flexible_pairs.tolist() == [[0, 1], [1, 2]] and found.flexible_distances.tolist() == [0.15, 0.15]
    assert found.molecules.tolist() == [0, 0, 0]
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


def _constrained_system(masses, constraints):
    system = openmm.System()
    for mass in masses:
        system.addParticle(mass)
    for i, j, distance in constraints:
        system.addConstraint(i, j, distance)
    return system


def _pair_distances(body, pairs):
    sites = body.site_positions(body.center, body.axes)
    return np.array([np.linalg.norm(sites[i] - sites[j]) for i, j in pairs])


def test_explicit_groups_take_the_constraint_distances():
    """A group's constrained distances come from the System, its other distances from the positions."""
    system = _constrained_system([12.0, 1.0, 1.0, 16.0], [(0, 1, 0.109), (0, 2, 0.109), (1, 2, 0.178)])
    positions = np.array([[0.0, 0.0, 0.0], [0.1, 0.02, 0.0], [-0.03, 0.1, 0.01], [0.05, 0.05, 0.12]])
    found = bodies_from_system(system, positions, groups=[[0, 1, 2, 3]])
    body = found.bodies[0]
    np.testing.assert_allclose(_pair_distances(body, [(0, 1), (0, 2), (1, 2)]), [0.109, 0.109, 0.178], atol=1e-12)
    start = np.linalg.norm(positions[3] - positions[:3], axis=1)
    assert np.abs(_pair_distances(body, [(3, 0), (3, 1), (3, 2)]) - start).max() < 0.02  # nearest shape


def test_axis_integrator_with_groups_keeps_the_constraint_distances():
    system = _constrained_system([12.0, 1.0, 1.0], [(0, 1, 0.109), (0, 2, 0.109), (1, 2, 0.178)])
    positions = np.array([[0.0, 0.0, 0.0], [0.1, 0.02, 0.0], [-0.03, 0.1, 0.01]])
    integrator = AxisIntegrator(0.001, groups=[[0, 1, 2]])
    context = openmm.Context(system, integrator, openmm.Platform.getPlatformByName("Reference"))
    context.setPositions(positions)
    integrator.step(5)
    sites = context.getState(getPositions=True).getPositions(asNumpy=True)._value
    distances = [np.linalg.norm(sites[i] - sites[j]) for i, j in ((0, 1), (0, 2), (1, 2))]
    np.testing.assert_allclose(distances, [0.109, 0.109, 0.178], atol=1e-9)


def test_axis_integrator_bodies_is_the_deprecated_name_of_groups():
    system = _constrained_system([12.0, 1.0, 1.0], [(0, 1, 0.109), (0, 2, 0.109), (1, 2, 0.178)])
    positions = np.array([[0.0, 0.0, 0.0], [0.1, 0.02, 0.0], [-0.03, 0.1, 0.01]])
    runs = []
    for integrator in (AxisIntegrator(0.001, groups=[[0, 1, 2]]), None):
        if integrator is None:
            with pytest.warns(DeprecationWarning, match="groups="):
                integrator = AxisIntegrator(0.001, bodies=[[0, 1, 2]])
        context = openmm.Context(system, integrator, openmm.Platform.getPlatformByName("Reference"))
        context.setPositions(positions)
        integrator.step(3)
        runs.append(context.getState(getPositions=True).getPositions(asNumpy=True)._value)
    np.testing.assert_array_equal(runs[0], runs[1])  # the same groups whichever name gave them
    with pytest.raises(ValueError, match="groups="):
        AxisIntegrator(0.001, groups=[[0, 1, 2]], bodies=[[0, 1, 2]])


@pytest.mark.parametrize("bend", [0.0, 0.02])
def test_constrained_straight_triangle_is_refused_before_any_solver(bend):
    """Distances 0.1 + 0.1 = 0.2 fit only a degenerate triangle; OpenMM's solver would return NaN."""
    system = _constrained_system([12.0, 12.0, 12.0], [(0, 1, 0.1), (1, 2, 0.1), (0, 2, 0.2)])
    positions = np.array([[0.0, 0.0, 0.0], [0.1, bend, 0.0], [0.2, 0.0, 0.0]])
    with pytest.raises(ValueError, match=r"^particles \[0, 1, 2\]: .* fit only a straight triangle") as error:
        bodies_from_system(system, positions)
    assert "\n" not in str(error.value) and "remove the constraint between particles 0 and 2" in str(error.value)
    integrator = AxisIntegrator(0.001)
    context = openmm.Context(system, integrator, openmm.Platform.getPlatformByName("Reference"))
    context.setPositions(positions)
    with pytest.raises(ValueError, match="fit only a straight triangle"):
        integrator.step(1)


def test_straight_chains_with_bond_constraints_are_flexible_not_frozen():
    """Bonds alone leave a straight chain free to bend, as a VerletIntegrator shows; it is not a rigid body."""
    chain = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.2, 0.0, 0.0], [0.3, 0.0, 0.0]])
    system = _constrained_system([12.0] * 4, [(0, 1, 0.1), (1, 2, 0.1), (2, 3, 0.1)])
    found = bodies_from_system(system, chain)
    assert found.n_flexible_constraints == 3 and all(body.n_sites == 1 for body in found.bodies)
    three = _constrained_system([16.0, 12.0, 16.0], [(0, 1, 0.1), (1, 2, 0.1)])
    assert bodies_from_system(three, chain[:3]).n_flexible_constraints == 2
    # Declared rigid, the same chain is a rigid rod with the constrained bond lengths.
    rod = bodies_from_system(three, chain[:3] + [[0, 0, 0], [0.01, 0, 0], [0, 0, 0]], groups=[[0, 1, 2]]).bodies[0]
    assert rod.kind == "linear"
    np.testing.assert_allclose(_pair_distances(rod, [(0, 1), (1, 2)]), [0.1, 0.1], atol=1e-12)


@pytest.mark.parametrize("noise", [0.0, 1e-3])
def test_planar_clusters_with_all_distances_constrained_are_bodies(noise):
    shape = np.array([[0.0, 0.0, 0.0], [0.14, 0.0, 0.0], [0.16, 0.13, 0.0], [0.02, 0.12, 0.0], [0.08, 0.2, 0.0]])
    pairs = [(i, j) for i in range(5) for j in range(i + 1, 5)]
    distances = [float(np.linalg.norm(shape[i] - shape[j])) for i, j in pairs]
    system = _constrained_system(
        [12.0, 1.0, 14.0, 16.0, 1.0], [(i, j, d) for (i, j), d in zip(pairs, distances, strict=True)]
    )
    start = shape + noise * np.random.default_rng(3).normal(size=shape.shape)
    found = bodies_from_system(system, start)
    assert [str(body.kind) for body in found.bodies] == ["planar"]
    np.testing.assert_allclose(_pair_distances(found.bodies[0], pairs), distances, atol=1e-12)
    assert not found.constraints_independent  # OpenMM's solver cannot take 10 constraints on 5 planar sites
