"""Rigid bodies of an ``openmm.System``: each connected cluster of constrained particles is a body.

A cluster's shape is taken from its constraint distances: starting from the given positions,
Gauss-Newton steps (minimum-norm, so the nearest such shape is found and its handedness kept)
make every constrained distance exact. Identical molecules of up to three sites (same masses,
same constraints; such shapes are achiral) share one shape, computed once. Particles in no
cluster are free point masses. Explicit groups of particles can be given instead; their shape is
the positions given, with every constraint inside the group made exact in the same way.

What is refused, before any constraint solver sees the System (one-line ValueError naming the
particles):

* a constrained triangle whose distances fit only a straight (degenerate) triangle, or none:
  its three constraints are dependent and OpenMM's solver returns NaN;
* a cluster whose particles lie on a line and whose constraints fix bond lengths only: bending
  is free, so it is not a rigid body (list it in explicit groups to move it as a rigid rod);
* a cluster that its constraints do not make rigid (:func:`~omm_axes.core.rigidbody.check_rigid`,
  which accepts planar clusters held by all pair distances, or more generally by trilateration);
* shapes that :meth:`~omm_axes.core.rigidbody.RigidBody.from_sites` refuses (nearly linear).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from omm_axes.core.rigidbody import RigidBody, check_rigid, rigidity_matrix, spanned_dimension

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
    constraints_independent : bool
        False when the constraints of some body are dependent at its shape (a planar cluster of
        4 or more sites, or more constraints than 3M - 6 in 3-D). OpenMM's constraint solver
        returns NaN for such constraints from any state that violates them, so a state must then
        be made rigid by the projection onto rigid motion alone.
    """

    bodies: list[RigidBody]
    order: NDArray[np.int64]
    n_particles: int
    removed_degrees_of_freedom: int
    constraints_independent: bool = True

    @property
    def identity_order(self) -> bool:
        return bool(np.array_equal(self.order, np.arange(self.n_particles)))


#: Relative singular value of a solved shape below which it is completed in its plane or line. The default
#: tolerance leaves up to about 1e-6 of the size off the plane; a shape this flat has lambda_3 near the
#: threshold at which RigidBody counts it as zero, and it is flattened only where the distances allow.
_FLAT_SHAPE = 1e-5


def constrained_shape(positions: NDArray, pairs: NDArray, distances: NDArray, tolerance: float = 1e-13) -> NDArray:
    """Positions nearest to ``positions`` that satisfy every constrained distance exactly.

    Out of the plane of a planar solution (off the line of a linear one) a squared distance
    changes only quadratically, so Gauss-Newton converges there only linearly and stops with
    the sites up to about sqrt(tolerance) times the size off the plane. A solution that flat is
    therefore projected onto its plane (line) and solved again there, where the steps stay; the
    flat solution is kept if it satisfies the distances, the first one otherwise.

    Parameters
    ----------
    positions : ndarray, shape=(M, 3)
        Starting positions (nm).
    pairs : ndarray of int, shape=(n, 2)
    distances : ndarray, shape=(n,)
        Constraint distances (nm).
    tolerance : float
        Every constrained distance is made exact to ``tolerance / 2`` times the largest one.

    Returns
    -------
    ndarray, shape=(M, 3), dtype=float64
    """
    shape = _gauss_newton(np.array(positions, dtype=float), pairs, distances, tolerance)
    center = shape.mean(axis=0)
    _, spread, directions = np.linalg.svd(shape - center)
    flat = int(np.count_nonzero(spread > _FLAT_SHAPE * max(spread[0], 1e-300)))
    if flat == 3 or np.all(spread[flat:] == 0.0):
        return shape
    basis = directions[:flat]
    try:
        return _gauss_newton(center + (shape - center) @ basis.T @ basis, pairs, distances, tolerance)
    except ValueError:
        return shape


def _gauss_newton(shape: NDArray, pairs: NDArray, distances: NDArray, tolerance: float) -> NDArray:
    rows = np.arange(len(pairs))
    for _ in range(50):
        bond = shape[pairs[:, 0]] - shape[pairs[:, 1]]
        residual = np.einsum("ij,ij->i", bond, bond) - distances**2
        # |r_k| = |d_k'^2 - d_k^2| ~ 2 d_k |d_k' - d_k|: every distance exact to tolerance * d_max / 2, short ones too.
        if np.all(np.abs(residual) <= tolerance * distances * max(distances.max(initial=1.0), 1e-300)):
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


def _degenerate_triangle(pairs: NDArray, distances: NDArray) -> tuple[list[int], list[float]] | None:
    """A triangle of mutually constrained sites whose distances fit only a straight triangle, or none."""
    length = {}
    for (i, j), distance in zip(pairs.tolist(), distances.tolist(), strict=True):
        length[min(i, j), max(i, j)] = distance
    neighbours: dict[int, set[int]] = {}
    for i, j in length:
        neighbours.setdefault(i, set()).add(j)
        neighbours.setdefault(j, set()).add(i)
    for i, j in sorted(length):
        for k in sorted(neighbours[i] & neighbours[j]):
            if k <= j:
                continue
            sides = sorted([length[i, j], length[j, k], length[i, k]])
            if sides[0] + sides[1] - sides[2] <= _DEGENERATE_TRIANGLE * sides[2]:
                return [i, j, k], [length[i, j], length[j, k], length[i, k]]
    return None


#: A constrained triangle is degenerate when its two shorter sides exceed the longest by less than this, relatively.
_DEGENERATE_TRIANGLE = 1e-8


def bodies_from_system(system, positions: Any, groups: Sequence[Sequence[int]] | None = None) -> SystemBodies:
    """Find the rigid bodies of ``system``.

    Parameters
    ----------
    system : openmm.System
    positions : ndarray, shape=(n_particles, 3)
        Current positions (nm); they fix the handedness of each shape.
    groups : sequence of sequences of int, optional
        Explicit rigid groups of particles; the others are free point masses. Without it,
        bodies are the clusters of constrained particles. A group's shape is its positions
        with the constraints inside the group made exact (:func:`constrained_shape`).

    Raises
    ------
    ValueError
        For a cluster that is not rigid, a straight chain held by bond constraints only, a
        constrained triangle that only a straight triangle fits, a nearly linear shape (the
        message names the particles), overlapping or out-of-range groups, massless particles and
        virtual sites.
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

    shapes: dict[tuple, tuple[RigidBody, bool]] = {}
    bodies = []
    all_independent = True
    for c, cluster in enumerate(clusters):
        if cluster.size == 1:
            bodies.append(RigidBody.point_mass(masses[cluster[0]]))
            continue
        mine = by_cluster[bounds[c] : bounds[c + 1]]
        local = local_index[pairs[mine]]
        key = (tuple(np.round(masses[cluster], 12)), tuple(map(tuple, local)), tuple(np.round(distances[mine], 12)))
        # Shapes with at most three sites are achiral, so identical clusters can share one.
        shareable = groups is None and cluster.size <= 3
        shared = shapes.get(key) if shareable else None
        if shared is None:
            shared = _cluster_body(masses[cluster], positions[cluster], local, distances[mine], cluster, groups)
            if shareable:
                shapes[key] = shared
        body, independent = shared
        all_independent &= independent
        bodies.append(body)

    removed = 3 if any(isinstance(f, openmm.CMMotionRemover) for f in system.getForces()) else 0
    order = np.concatenate(clusters).astype(np.int64)
    return SystemBodies(bodies, order, n_particles, removed, all_independent)


def _cluster_body(
    masses: NDArray, sites: NDArray, local: NDArray, distances: NDArray, cluster: NDArray, groups: Any
) -> tuple[RigidBody, bool]:
    """The body of one cluster or group, and whether its constraints are independent at its shape."""
    particles = cluster.tolist()
    triangle = _degenerate_triangle(local, distances)
    if triangle is not None:
        corners, sides = triangle
        names = [particles[c] for c in corners]
        raise ValueError(
            f"particles {particles}: the constrained distances {', '.join(f'{d:.6g}' for d in sides)} nm between "
            f"particles {names} fit only a straight triangle, or none, so the three constraints are dependent and "
            f"OpenMM's constraint solver returns NaN; remove the constraint between particles {names[0]} and "
            f"{names[2]} and list the particles as one rigid group (AxisIntegrator(groups=...)) to keep them straight"
        )
    if groups is None and len(particles) >= 3 and spanned_dimension(sites) <= 1:
        raise ValueError(
            f"particles {particles} lie on a line and their {len(local)} constraints fix only bond lengths, not "
            "bending, so they are not a rigid body; integrate the flexible chain with an OpenMM integrator, or "
            "list the particles as one rigid group (AxisIntegrator(groups=...)) to move them as a rigid rod"
        )
    try:
        if groups is None:
            check_rigid(sites, local)
        if len(local):
            sites = constrained_shape(sites, local, distances)
        body = RigidBody.from_sites(masses, sites)
    except ValueError as error:
        raise ValueError(f"particles {particles}: {error}") from None
    if not len(local):
        return body, True
    matrix = rigidity_matrix(sites, local)
    rank = int(np.linalg.matrix_rank(matrix, tol=1e-8 * float(np.abs(matrix).max())))
    return body, rank == len(local)
