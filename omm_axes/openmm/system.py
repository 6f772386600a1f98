"""Rigid bodies of an ``openmm.System``: each connected cluster of constrained particles is a body.

A cluster's shape is taken from its constraint distances: starting from the given positions,
Gauss-Newton steps (minimum-norm, so the nearest such shape is found and its handedness kept)
make every constrained distance exact. Identical molecules of up to three sites (same masses,
same constraints; such shapes are achiral) share one shape, computed once. Particles in no
cluster are free point masses. Explicit groups of particles can be given instead; their shape is
the positions given, with every constraint inside the group made exact in the same way.

Virtual sites (``TwoParticleAverageSite``, ``ThreeParticleAverageSite``, ``OutOfPlaneSite``,
``LocalCoordinatesSite``) whose parents all lie in one body become massless body-fixed sites of
that body (:meth:`~omm_axes.core.rigidbody.RigidBody.with_massless_sites`), placed after its
massive sites: the principal frame comes from the massive sites alone, and each virtual site's
body coordinates from its definition evaluated at the body's rigid shape, so that the body puts
it exactly where OpenMM's ``computeVirtualSites`` would. A virtual site may have virtual parents
(its body is theirs). Each of these definitions is unchanged by rigid motions when its weights
allow it: average sites need weights that add to 1 (OpenMM already demands that of the origin
weights of a local-coordinates site, and x and y weights that add to 0).

Flexible clusters. A cluster that its constraints do not make rigid (a CH3 held by three C-H
constraints, an HBonds star or chain, a straight chain held by bond constraints: fewer than
3M - 6 constraints, or :func:`~omm_axes.core.rigidbody.check_rigid` refuses it) is *flexible*: each
of its particles is a point body, and its constraints are held by RATTLE in the step
(:mod:`omm_axes.core.constraints`, :mod:`omm_axes.core.schemes.hybrid`); a rigid part inside such a
molecule (a constrained triangle on a flexible chain) is held the same way. They are
:attr:`SystemBodies.flexible_pairs` (body indices) and :attr:`SystemBodies.flexible_distances`; each
flexible cluster is one molecule of :attr:`SystemBodies.molecules` (a barostat moves it whole).
Explicit groups are always rigid.

What is refused, before any constraint solver sees the System (one-line ValueError naming a
few particles and their count):

* a constrained triangle whose distances fit only a straight (degenerate) triangle, or none:
  its three constraints are dependent and OpenMM's solver returns NaN;
* a flexible cluster whose constraints are dependent (a planar ring held by all its pair
  distances inside a flexible molecule): no projection onto them is defined;
* a virtual site whose parents are flexible particles;
* shapes that :meth:`~omm_axes.core.rigidbody.RigidBody.from_sites` refuses (nearly linear);
* a virtual site whose parents span several bodies or free particles, of another kind
  (``SymmetrySite``), with weights a rigid motion would not carry along, in a constraint, with a
  mass, or off the line of a linear body.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from omm_axes.core.constraints import BondConstraints
from omm_axes.core.rigidbody import RigidBody, check_rigid, rigidity_matrix, spanned_dimension

__all__ = [
    "SystemBodies",
    "VirtualSiteDefinition",
    "bodies_from_system",
    "constrained_shape",
    "describe_particles",
    "virtual_site_definitions",
]


@dataclass(frozen=True)
class SystemBodies:
    """The rigid bodies of a System and how their sites map onto its particles.

    Attributes
    ----------
    bodies : list of RigidBody
        In order of their first particle (a flexible cluster's particles are point bodies).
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
    flexible_pairs : ndarray of int, shape=(n_flexible_constraints, 2)
        The constraints of the flexible clusters, as pairs of body indices (point bodies).
    flexible_distances : ndarray, shape=(n_flexible_constraints,)
        Their distances (nm).
    molecules : ndarray of int, shape=(n_bodies,) or None
        A molecule label per body: the bodies of one flexible cluster share one; None: every body its own.
    """

    bodies: list[RigidBody]
    order: NDArray[np.int64]
    n_particles: int
    removed_degrees_of_freedom: int
    constraints_independent: bool = True
    flexible_pairs: NDArray[np.int64] = field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64))
    flexible_distances: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    molecules: NDArray[np.int64] | None = None

    @property
    def identity_order(self) -> bool:
        return bool(np.array_equal(self.order, np.arange(self.n_particles)))

    @property
    def n_flexible_constraints(self) -> int:
        """Constraints held by RATTLE; each removes one degree of freedom."""
        return len(self.flexible_pairs)

    @property
    def flexible_particles(self) -> NDArray[np.int64]:
        """The System's particles in flexible clusters."""
        return self.order[np.unique(self.flexible_pairs)] if self.n_flexible_constraints else np.zeros(0, np.int64)

    def bond_constraints(self, tolerance: float) -> BondConstraints | None:
        """The flexible clusters' constraints between bodies at ``tolerance`` (relative), None without any."""
        if not self.n_flexible_constraints:
            return None
        masses = np.array([body.mass for body in self.bodies])
        return BondConstraints(self.flexible_pairs, self.flexible_distances, masses, tolerance)


def describe_particles(particles: Any, shown: int = 6) -> str:
    """``particles [0, 1, 2, 3]`` or, for many, ``particles [0, 1, 2, 3, 4, 5, ...] (1234 in all)``."""
    listed = [int(p) for p in particles]
    if len(listed) <= shown + 2:
        return f"particles {listed}"
    head = ", ".join(map(str, listed[:shown]))
    return f"particles [{head}, ...] ({len(listed)} in all)"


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


def _particle_masses(system, virtual: NDArray) -> NDArray:
    import openmm.unit as unit

    masses = np.array([system.getParticleMass(i).value_in_unit(unit.dalton) for i in range(system.getNumParticles())])
    heavy = virtual[masses[virtual] != 0] if virtual.size else virtual
    if heavy.size:
        raise ValueError(
            f"virtual site {int(heavy[0])} has mass {masses[heavy[0]]} dalton; OpenMM requires virtual sites to be "
            "massless: set its mass to 0"
        )
    massless = np.flatnonzero(masses <= 0)
    massless = massless[~np.isin(massless, virtual)]
    if massless.size:
        raise ValueError(
            f"particles {massless[:10].tolist()} have zero mass (fixed particles are not supported); give them a mass"
        )
    return masses


@dataclass(frozen=True)
class VirtualSiteDefinition:
    """One OpenMM virtual site as this package evaluates it: r = sum_j w_j r_j (+ the site's frame terms).

    Attributes
    ----------
    particle : int
        The virtual site's particle index.
    kind : str
        The OpenMM class name.
    parents : tuple of int
        Particles it is defined by.
    parameters : tuple of float
        Weights (and local position) in OpenMM's order, for comparing definitions.
    """

    particle: int
    kind: str
    parents: tuple[int, ...]
    parameters: tuple[float, ...]

    def position(self, parent_positions: NDArray) -> NDArray[np.float64]:
        """The site's position from its parents' (shape (n_parents, 3), nm), as OpenMM computes it.

        Two/three-particle averages: sum_j w_j r_j. Out of plane: r_1 + w12 r_12 + w13 r_13 +
        wcross (r_12 x r_13) with r_1j = r_j - r_1. Local coordinates: origin sum_j o_j r_j, axes
        x = sum_j x_j r_j and y = sum_j y_j r_j, z = x x y; then x and z normalized, y = z x x, and
        r = origin + p_1 x + p_2 y + p_3 z.
        """
        p = np.asarray(parent_positions, dtype=float)
        w = np.asarray(self.parameters)
        if self.kind in ("TwoParticleAverageSite", "ThreeParticleAverageSite"):
            return w @ p
        if self.kind == "OutOfPlaneSite":
            r12, r13 = p[1] - p[0], p[2] - p[0]
            return p[0] + w[0] * r12 + w[1] * r13 + w[2] * np.cross(r12, r13)
        n = len(p)
        origin, x_weights, y_weights, local = w[:n], w[n : 2 * n], w[2 * n : 3 * n], w[3 * n :]
        x_dir, y_dir = x_weights @ p, y_weights @ p
        z_dir = np.cross(x_dir, y_dir)
        x_dir = x_dir / np.linalg.norm(x_dir)
        z_dir = z_dir / np.linalg.norm(z_dir)
        y_dir = np.cross(z_dir, x_dir)
        return origin @ p + local[0] * x_dir + local[1] * y_dir + local[2] * z_dir


#: Weights of an average site must add to 1 within this for the site to move with its body.
_WEIGHT_SUM_TOLERANCE = 1e-9


def virtual_site_definitions(system) -> list[VirtualSiteDefinition]:
    """The virtual sites of ``system`` in particle order, refusing those a rigid motion does not carry.

    Raises
    ------
    ValueError
        For a kind other than the four body-fixed ones (``SymmetrySite``), and average sites whose
        weights do not add to 1 (a translation would move them differently from their parents).
    """
    import openmm

    definitions = []
    for i in range(system.getNumParticles()):
        if not system.isVirtualSite(i):
            continue
        site = system.getVirtualSite(i)
        kind = type(site).__name__
        parents = tuple(site.getParticle(j) for j in range(site.getNumParticles()))
        if isinstance(site, openmm.TwoParticleAverageSite | openmm.ThreeParticleAverageSite):
            parameters: tuple[float, ...] = tuple(site.getWeight(j) for j in range(len(parents)))
            if abs(sum(parameters) - 1.0) > _WEIGHT_SUM_TOLERANCE:
                raise ValueError(
                    f"virtual site {i} ({kind}) has weights {list(parameters)} adding to {sum(parameters):.12g}, "
                    "not 1, so it does not move with its parents as a rigid body; make its weights add to 1"
                )
        elif isinstance(site, openmm.OutOfPlaneSite):
            parameters = (site.getWeight12(), site.getWeight13(), site.getWeightCross())
        elif isinstance(site, openmm.LocalCoordinatesSite):
            local = site.getLocalPosition().value_in_unit(openmm.unit.nanometer)
            parameters = (
                *site.getOriginWeights(),
                *site.getXWeights(),
                *site.getYWeights(),
                *(float(v) for v in local),
            )
        else:
            raise ValueError(
                f"virtual site {i} is a {kind}, which is not fixed in a rigid body; only TwoParticleAverageSite, "
                "ThreeParticleAverageSite, OutOfPlaneSite and LocalCoordinatesSite are supported"
            )
        definitions.append(VirtualSiteDefinition(i, kind, parents, tuple(float(v) for v in parameters)))
    return definitions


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
        Current positions (nm); they fix the handedness of each shape (virtual sites' positions
        are not used: their definitions place them).
    groups : sequence of sequences of int, optional
        Explicit rigid groups of particles; the others are free point masses. Without it,
        bodies are the clusters of constrained particles. A group's shape is its positions
        with the constraints inside the group made exact (:func:`constrained_shape`). Virtual
        sites join the body of their parents whether or not a group lists them.

    Raises
    ------
    ValueError
        For a cluster that is not rigid, a straight chain held by bond constraints only, a
        constrained triangle that only a straight triangle fits, a nearly linear shape (the
        message names the particles), overlapping or out-of-range groups, massless particles that
        are not virtual sites, and virtual sites that cannot be body-fixed (see the module docstring).
    """
    import openmm

    n_particles = system.getNumParticles()
    positions = np.asarray(positions, dtype=float).reshape(n_particles, 3)
    definitions = virtual_site_definitions(system)
    virtual = np.array([d.particle for d in definitions], dtype=np.int64)
    is_virtual = np.zeros(n_particles, dtype=bool)
    is_virtual[virtual] = True
    masses = _particle_masses(system, virtual)
    # One constraint at a time: a list of them all (with a Quantity each) costs tens of MB at 10^4 molecules.
    n_constraints = system.getNumConstraints()
    pairs = np.empty((n_constraints, 2), dtype=np.int64)
    distances = np.empty(n_constraints)
    for k in range(n_constraints):
        i, j, distance = system.getConstraintParameters(k)
        pairs[k] = i, j
        distances[k] = distance.value_in_unit(openmm.unit.nanometer)
    if n_constraints and np.any(is_virtual[pairs]):
        k = int(np.flatnonzero(is_virtual[pairs].any(axis=1))[0])
        site = int(pairs[k][is_virtual[pairs[k]]][0])
        raise ValueError(
            f"virtual site {site} is in the constraint between particles {pairs[k][0]} and {pairs[k][1]}; "
            "a virtual site is placed by its definition: remove the constraint"
        )

    if groups is None:
        graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n_particles, n_particles))
        _, labels = connected_components(graph, directed=False)
        members = np.argsort(labels, kind="stable")
        clusters = np.split(members, np.flatnonzero(np.diff(labels[members])) + 1)
        clusters = [cluster for cluster in clusters if not is_virtual[cluster[0]]]
    else:
        clusters = [np.asarray(group, dtype=np.int64) for group in groups]
        flat = np.concatenate(clusters) if clusters else np.array([], dtype=np.int64)
        if flat.size and (flat.min() < 0 or flat.max() >= n_particles):
            raise ValueError(f"group particle indices must lie in 0..{n_particles - 1}")
        if np.unique(flat).size != flat.size:
            raise ValueError("a particle appears in more than one rigid group; groups must not overlap")
        listed_virtual = {int(i): g for g, group in enumerate(clusters) for i in group if is_virtual[i]}
        clusters = [group[~is_virtual[group]] for group in clusters]
        covered = is_virtual.copy()
        covered[flat] = True
        clusters = [group for group in clusters if group.size] + [np.array([i]) for i in np.flatnonzero(~covered)]
    clusters.sort(key=lambda c: int(c.min()))

    # Constraints of each cluster, in local indices.
    cluster_of = np.full(n_particles, -1, dtype=np.int64)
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

    carried = _virtual_sites_by_cluster(definitions, cluster_of, [cluster.size for cluster in clusters])
    if groups is not None:
        for site, group in listed_virtual.items():
            owner = cluster_of[site]
            if not np.isin(np.asarray(groups[group], dtype=np.int64), clusters[owner]).any():
                raise ValueError(
                    f"virtual site {site} is listed in rigid group {group} but its parents lie in another body; "
                    "list it with its parents or leave it out (it joins its parents' body)"
                )

    shapes: dict[tuple, tuple[RigidBody, bool]] = {}
    bodies: list[RigidBody] = []
    order_parts = []
    all_independent = True
    flexible_pairs: list[NDArray] = []
    flexible_distances: list[NDArray] = []
    molecules: list[int] = []
    for c, cluster in enumerate(clusters):
        sites_of = carried.get(c, [])
        if cluster.size == 1:
            order_parts.append(np.concatenate([cluster, [d.particle for d in sites_of]]).astype(np.int64))
            bodies.append(RigidBody.point_mass(masses[cluster[0]]))
            molecules.append(c)
            continue
        mine = by_cluster[bounds[c] : bounds[c + 1]]
        local = local_index[pairs[mine]]
        if groups is None:
            _refuse_degenerate_triangle(cluster.tolist(), local, distances[mine])
        if groups is None and _is_flexible(positions[cluster], local):
            _check_flexible(cluster, positions[cluster], local, sites_of)
            first = len(bodies)
            for particle in cluster:
                order_parts.append(np.array([particle], dtype=np.int64))
                bodies.append(RigidBody.point_mass(masses[particle]))
                molecules.append(c)
            flexible_pairs.append(first + local)
            flexible_distances.append(distances[mine])
            continue
        order_parts.append(np.concatenate([cluster, [d.particle for d in sites_of]]).astype(np.int64))
        molecules.append(c)
        for k, definition in enumerate(sites_of):
            local_index[definition.particle] = cluster.size + k
        key = (
            tuple(np.round(masses[cluster], 12)),
            tuple(map(tuple, local)),
            tuple(np.round(distances[mine], 12)),
            tuple((d.kind, tuple(int(local_index[p]) for p in d.parents), d.parameters) for d in sites_of),
        )
        # Shapes with at most three sites are achiral, so identical clusters can share one.
        shareable = groups is None and cluster.size <= 3
        shared = shapes.get(key) if shareable else None
        if shared is None:
            shared = _cluster_body(masses[cluster], positions[cluster], local, distances[mine], cluster, groups)
            if sites_of:
                shared = (_with_virtual_sites(shared[0], cluster, sites_of, local_index), shared[1])
            if shareable:
                shapes[key] = shared
        body, independent = shared
        all_independent &= independent
        bodies.append(body)

    removed = 3 if any(isinstance(f, openmm.CMMotionRemover) for f in system.getForces()) else 0
    order = np.concatenate(order_parts).astype(np.int64)
    if not flexible_pairs:
        return SystemBodies(bodies, order, n_particles, removed, all_independent)
    return SystemBodies(
        bodies,
        order,
        n_particles,
        removed,
        all_independent,
        np.concatenate(flexible_pairs).astype(np.int64),
        np.concatenate(flexible_distances),
        np.array(molecules, dtype=np.int64),
    )


#: Largest flexible cluster (in constraints) whose constraints are checked for independence at detection:
#: the dense rank costs O(n^2 M); a larger one's dependence shows as a singular projection in the first step.
_RANK_CHECKED_CONSTRAINTS = 400


def _is_flexible(sites: NDArray, local: NDArray) -> bool:
    """Whether a cluster's constraints leave it flexible (it is then held by RATTLE, not moved as a body).

    Fewer than 3M - 6 distance constraints never make M >= 3 sites rigid (every solution set of
    n equations in 3M unknowns has dimension at least 3M - n, and rigid motions take only 6 of
    them; trilateration, the planar case of :func:`check_rigid`, needs 3 per site beyond a triangle);
    a collinear chain (M >= 3) bends freely; otherwise :func:`check_rigid` decides.
    """
    n_sites = len(sites)
    if n_sites <= 2:
        return False
    if len(local) < 3 * n_sites - 6 or spanned_dimension(sites) <= 1:
        return True
    try:
        check_rigid(sites, local)
    except ValueError:
        return True
    return False


def _check_flexible(cluster: NDArray, sites: NDArray, local: NDArray, sites_of: list[VirtualSiteDefinition]) -> None:
    """Refuse a flexible cluster RATTLE cannot hold: dependent constraints, virtual sites on it."""
    who = describe_particles(cluster)
    if sites_of:
        raise ValueError(
            f"virtual sites {[d.particle for d in sites_of][:6]} sit on {who}, whose constraints do not make them "
            "rigid; this integrator places virtual sites on rigid bodies only: constrain that molecule rigid or "
            "integrate this System with an OpenMM integrator"
        )
    if len(local) > _RANK_CHECKED_CONSTRAINTS:
        return
    matrix = rigidity_matrix(sites, local)
    rank = int(np.linalg.matrix_rank(matrix, tol=1e-8 * float(np.abs(matrix).max())))
    if rank == len(local):
        return
    raise ValueError(
        f"{who}: their {len(local)} constraints are dependent (a rigid part held by more distances than it needs, "
        "such as a planar ring with all its pair distances, inside a flexible molecule), so no constraint solver "
        "can hold them; remove the redundant constraints (keep bonds and independent angles)"
    )


def _virtual_sites_by_cluster(
    definitions: list[VirtualSiteDefinition], cluster_of: NDArray, cluster_sizes: list[int]
) -> dict[int, list[VirtualSiteDefinition]]:
    """The virtual sites each body carries, in an order where parents come first; sets ``cluster_of`` for them."""
    pending = list(definitions)
    carried: dict[int, list[VirtualSiteDefinition]] = {}
    while pending:
        waiting = []
        for definition in pending:
            owners = cluster_of[list(definition.parents)]
            if np.any(owners < 0):  # a virtual parent not placed yet
                waiting.append(definition)
                continue
            if np.unique(owners).size > 1 or cluster_sizes[owners[0]] < 2:
                what = "several bodies or free particles" if np.unique(owners).size > 1 else "a free particle"
                raise ValueError(
                    f"virtual site {definition.particle} ({definition.kind}) has parents {list(definition.parents)} "
                    f"in {what}, so no rigid body carries it; constrain its parents into one rigid molecule"
                )
            cluster_of[definition.particle] = owners[0]
            carried.setdefault(int(owners[0]), []).append(definition)
        if len(waiting) == len(pending):
            raise ValueError(f"virtual sites {[d.particle for d in waiting][:10]} depend on each other in a cycle")
        pending = waiting
    return carried


def _with_virtual_sites(
    body: RigidBody, cluster: NDArray, sites_of: list[VirtualSiteDefinition], local_index: NDArray
) -> RigidBody:
    """``body`` with its virtual sites appended, each placed by its definition at the body's rigid shape."""
    shape = list(body.site_positions(body.center, body.axes))
    for definition in sites_of:
        shape.append(definition.position(np.array([shape[local_index[p]] for p in definition.parents])))
    try:
        return body.with_massless_sites(np.array(shape[cluster.size :]))
    except ValueError as error:
        raise ValueError(
            f"virtual sites {[d.particle for d in sites_of][:6]} of {describe_particles(cluster)}: {error}"
        ) from None


def _refuse_degenerate_triangle(particles: list[int], local: NDArray, distances: NDArray) -> None:
    """Raise for a constrained triangle that only a straight triangle fits (its constraints are dependent)."""
    triangle = _degenerate_triangle(local, distances)
    if triangle is not None:
        corners, sides = triangle
        names = [particles[c] for c in corners]
        raise ValueError(
            f"{describe_particles(particles)}: the constrained distances {', '.join(f'{d:.6g}' for d in sides)} nm "
            f"between particles {names} fit only a straight triangle, or none, so the three constraints are dependent "
            f"and OpenMM's constraint solver returns NaN; remove the constraint between particles {names[0]} and "
            f"{names[2]} and list the particles as one rigid group (AxisIntegrator(groups=...)) to keep them straight"
        )


def _cluster_body(
    masses: NDArray, sites: NDArray, local: NDArray, distances: NDArray, cluster: NDArray, groups: Any
) -> tuple[RigidBody, bool]:
    """The body of one cluster or group, and whether its constraints are independent at its shape."""
    particles = cluster.tolist()
    who = describe_particles(particles)
    _refuse_degenerate_triangle(particles, local, distances)
    if groups is None and len(particles) >= 3 and spanned_dimension(sites) <= 1:
        raise ValueError(
            f"{who} lie on a line and their {len(local)} constraints fix only bond lengths, not "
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
        raise ValueError(f"{who}: {error}") from None
    if not len(local):
        return body, True
    matrix = rigidity_matrix(sites, local)
    rank = int(np.linalg.matrix_rank(matrix, tol=1e-8 * float(np.abs(matrix).max())))
    return body, rank == len(local)
