"""Rigid bodies of an ``openmm.System``: each connected cluster of constrained particles is a body.

A cluster's shape is taken from its constraint distances: starting from the given positions,
Gauss-Newton steps (minimum-norm, so the nearest such shape is found and its handedness kept)
make every constrained distance exact. Identical molecules of up to three sites (same masses,
same constraints; such shapes are achiral) share one shape, computed once. Particles in no
cluster are free point masses. Explicit groups of particles can be given instead; their shape is then
the positions given.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from omm_axes.core.rigidbody import RigidBody, check_rigid

__all__ = ["SystemBodies", "bodies_from_system", "constrained_shape"]


@dataclass(frozen=True)
class SystemBodies:
    """The rigid bodies of a System and how their sites map onto its particles.

    Attributes
    ----------
    bodies : list of RigidBody
        In order of their first particle.
    order : ndarray of int, shape=(n_particles,)
        ``order[s]`` is the particle of site ``s`` (sites in body order).
    n_particles : int
    removed_degrees_of_freedom : int
        3 if the System has a CMMotionRemover, else 0.
    """

    bodies: list[RigidBody]
    order: NDArray[np.int64]
    n_particles: int
    removed_degrees_of_freedom: int

    @property
    def identity_order(self) -> bool:
        return bool(np.array_equal(self.order, np.arange(self.n_particles)))


def constrained_shape(positions: NDArray, pairs: NDArray, distances: NDArray, tolerance: float = 1e-13) -> NDArray:
    """Positions nearest to ``positions`` that satisfy every constrained distance exactly.

    Parameters
    ----------
    positions : ndarray, shape=(M, 3)
        Starting positions (nm).
    pairs : ndarray of int, shape=(n, 2)
    distances : ndarray, shape=(n,)
        Constraint distances (nm).
    """
    shape = np.array(positions, dtype=float)
    rows = np.arange(len(pairs))
    for _ in range(50):
        bond = shape[pairs[:, 0]] - shape[pairs[:, 1]]
        residual = np.einsum("ij,ij->i", bond, bond) - distances**2
        if np.abs(residual).max(initial=0.0) <= tolerance * max(distances.max(initial=1.0), 1e-300) ** 2:
            return shape
        jacobian = np.zeros((len(pairs), shape.size))
        for axis in range(3):
            jacobian[rows, 3 * pairs[:, 0] + axis] = 2 * bond[:, axis]
            jacobian[rows, 3 * pairs[:, 1] + axis] = -2 * bond[:, axis]
        step = np.linalg.lstsq(jacobian, -residual, rcond=None)[0]
        shape += step.reshape(shape.shape)
    raise ValueError("the constraint distances of a cluster cannot all be satisfied; check the System's constraints")


def _particle_masses(system) -> NDArray:
    import openmm.unit as unit

    masses = np.array([system.getParticleMass(i).value_in_unit(unit.dalton) for i in range(system.getNumParticles())])
    virtual = [i for i in range(system.getNumParticles()) if system.isVirtualSite(i)]
    if virtual:
        raise ValueError(f"particles {virtual[:10]} are virtual sites, which are not supported; remove them")
    massless = np.flatnonzero(masses <= 0)
    if massless.size:
        raise ValueError(
            f"particles {massless[:10].tolist()} have zero mass (fixed particles are not supported); give them a mass"
        )
    return masses


def bodies_from_system(system, positions: Any, groups: Sequence[Sequence[int]] | None = None) -> SystemBodies:
    """Find the rigid bodies of ``system``.

    Parameters
    ----------
    system : openmm.System
    positions : ndarray, shape=(n_particles, 3)
        Current positions (nm); they fix the handedness of each shape.
    groups : sequence of sequences of int, optional
        Explicit rigid groups of particles; the others are free point masses. Without it,
        bodies are the clusters of constrained particles.

    Raises
    ------
    ValueError
        For a cluster that is not rigid (the message names its particles), overlapping or
        out-of-range groups, massless particles and virtual sites.
    """
    import openmm

    n_particles = system.getNumParticles()
    positions = np.asarray(positions, dtype=float).reshape(n_particles, 3)
    masses = _particle_masses(system)
    # One constraint at a time: a list of them all (with a Quantity each) costs tens of MB at 10^4 molecules.
    n_constraints = system.getNumConstraints()
    pairs = np.empty((n_constraints, 2), dtype=np.int64)
    distances = np.empty(n_constraints)
    for k in range(n_constraints):
        i, j, distance = system.getConstraintParameters(k)
        pairs[k] = i, j
        distances[k] = distance.value_in_unit(openmm.unit.nanometer)

    if groups is None:
        graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n_particles, n_particles))
        _, labels = connected_components(graph, directed=False)
        members = np.argsort(labels, kind="stable")
        clusters = np.split(members, np.flatnonzero(np.diff(labels[members])) + 1)
    else:
        clusters = [np.asarray(group, dtype=np.int64) for group in groups]
        flat = np.concatenate(clusters) if clusters else np.array([], dtype=np.int64)
        if flat.size and (flat.min() < 0 or flat.max() >= n_particles):
            raise ValueError(f"group particle indices must lie in 0..{n_particles - 1}")
        if np.unique(flat).size != flat.size:
            raise ValueError("a particle appears in more than one rigid group; groups must not overlap")
        covered = np.zeros(n_particles, dtype=bool)
        covered[flat] = True
        clusters += [np.array([i]) for i in np.flatnonzero(~covered)]
    clusters.sort(key=lambda c: int(c.min()))

    # Constraints of each cluster, in local indices.
    cluster_of = np.empty(n_particles, dtype=np.int64)
    local_index = np.empty(n_particles, dtype=np.int64)
    for c, cluster in enumerate(clusters):
        cluster_of[cluster] = c
        local_index[cluster] = np.arange(cluster.size)
    if groups is not None and len(pairs):
        crossing = cluster_of[pairs[:, 0]] != cluster_of[pairs[:, 1]]
        if np.any(crossing):
            i, j = pairs[np.flatnonzero(crossing)[0]]
            raise ValueError(f"the constraint between particles {i} and {j} joins two rigid groups; merge the groups")
    constraint_cluster = cluster_of[pairs[:, 0]] if len(pairs) else np.array([], dtype=np.int64)
    by_cluster = np.argsort(constraint_cluster, kind="stable")
    bounds = np.searchsorted(constraint_cluster[by_cluster], np.arange(len(clusters) + 1))

    shapes: dict[tuple, RigidBody] = {}
    bodies = []
    for c, cluster in enumerate(clusters):
        if cluster.size == 1:
            bodies.append(RigidBody.point_mass(masses[cluster[0]]))
            continue
        mine = by_cluster[bounds[c] : bounds[c + 1]]
        local = local_index[pairs[mine]]
        key = (tuple(np.round(masses[cluster], 12)), tuple(map(tuple, local)), tuple(np.round(distances[mine], 12)))
        # Shapes with at most three sites are achiral, so identical clusters can share one.
        shareable = groups is None and cluster.size <= 3
        body = shapes.get(key) if shareable else None
        if body is None:
            sites = positions[cluster]
            try:
                if groups is None:
                    check_rigid(sites, local)
                    sites = constrained_shape(sites, local, distances[mine])
                body = RigidBody.from_sites(masses[cluster], sites)
            except ValueError as error:
                raise ValueError(f"particles {cluster.tolist()}: {error}") from None
            if shareable:
                shapes[key] = body
        bodies.append(body)

    removed = 3 if any(isinstance(f, openmm.CMMotionRemover) for f in system.getForces()) else 0
    order = np.concatenate(clusters).astype(np.int64)
    return SystemBodies(bodies, order, n_particles, removed)
