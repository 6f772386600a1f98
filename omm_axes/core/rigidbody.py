"""Rigid-body geometry in principal-axis coordinates (Perram & Petersen, section 2).

A rigid body of M sites with masses m_i and positions r_i is described by its centre of
mass R (2.6b), the symmetric matrix A = sum_i m_i (r_i - R)(r_i - R)^T (2.10), whose
eigenvalues lambda_k and orthonormal eigenvectors u_k (the principal axes) are computed
once, and the time-independent body coordinates x_ik = (r_i - R).u_k (2.15), so that

    r_i = R + sum_k x_ik u_k                                                    (2.14)

Only axes with lambda_k > 0 are dynamical. A planar body (one lambda zero, e.g. propane)
has x_i3 = 0 and u_3 = u_1 x u_2; a linear body (two lambdas zero) has only u_1, and any
orthonormal completion serves as u_2, u_3.

Which shapes are accepted (:meth:`RigidBody.from_sites`):

* a lambda below ``ZERO_LAMBDA_TOLERANCE`` times trace A counts as zero only if dropping its
  axis moves no site by more than ``SNAP_DISTANCE`` (1e-12 nm); sites that are linear or
  planar only approximately are refused rather than silently flattened;
* a non-linear body whose smallest principal moment of inertia I_1 = lambda_2 + lambda_3 is
  below ``NEAR_LINEAR_TOLERANCE`` (1e-4) times its largest, I_3 = lambda_1 + lambda_2, is
  refused. Its spin about the long axis has angular velocity omega_1 = L_1 / I_1 (at
  temperature T, sqrt(k_B T / I_1) by equipartition), so the largest stable step of any
  explicit scheme shrinks like sqrt(I_1) as the body approaches a line: a 0.3 nm three-site
  body bent by 1e-3 nm (I_1 / I_3 ~ 1.5e-5) needs steps below about 0.5 fs at 300 K and
  diverges at 2.1 fs. Such a body is a linear body with noise in its coordinates: make it
  exactly linear (two dynamical moments fewer), or give it a clearly bent shape. A body
  with a tiny lambda_3 but a proper lambda_2 (nearly planar) has no small moment of inertia
  and is kept as a 3-D body.

Massless sites (the virtual sites of OpenMM: a water model's charge site, lone pairs) are
body-fixed sites of zero mass, added with :meth:`RigidBody.with_massless_sites`: they take no
part in the centre of mass, in A or in the degrees of freedom, only their positions r_i =
R + sum_k x_ik u_k are carried. A linear body carries them on its line only (its orientation
about the line is not defined). A planar body may carry them off its plane (TIP5P's lone pairs,
x_i3 != 0): their position then depends on u_3 = u_1 x u_2, so :meth:`RigidBodySet.site_positions`
builds u_3 from the dynamical axes for such bodies, and :meth:`RigidBodySet.generalized_forces`
passes the force on u_3, F_3 = sum_i x_i3 f_i, to the dynamical axes by the chain rule:
dV = -F_3 . (du_1 x u_2 + u_1 x du_2), so F_1 += u_2 x F_3 and F_2 += F_3 x u_1 (the torque
u_3 x F_3 is unchanged).

Conventions used throughout the package:

* eigenvalues sorted in decreasing order, so the dynamical axes are always the first
  ``n_axes`` rows of ``axes``; non-dynamical lambdas are stored as exact zeros;
* ``axes`` has the u_k as rows and is right-handed (det = +1);
* all arrays float64 in MD units (nm, ps, dalton, kJ/mol).

:class:`RigidBody` describes one body; :class:`RigidBodySet` stacks many bodies into
arrays so that every per-step operation is a handful of vectorized NumPy calls.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import numpy as np
from numpy.typing import NDArray

from omm_axes.core.vectors import cross
from omm_axes.units import to_md_array

__all__ = [
    "BodyKind",
    "RigidBody",
    "RigidBodySet",
    "check_rigid",
    "rigidity_matrix",
    "spanned_dimension",
]

#: Relative size below which an eigenvalue of A counts as zero (lambda_k < tol * trace A).
ZERO_LAMBDA_TOLERANCE = 1e-10
#: Largest site displacement (nm) that treating a vanishing lambda as exactly zero may cause.
SNAP_DISTANCE = 1e-12
#: Smallest accepted ratio of the smallest to the largest principal moment of a non-linear body.
NEAR_LINEAR_TOLERANCE = 1e-4
#: Sites closer than this (nm) are taken to coincide.
COINCIDENT_DISTANCE = 1e-6
#: Relative singular value of the centred sites below which they span fewer dimensions.
FLAT_TOLERANCE = 1e-8


class BodyKind(StrEnum):
    """Shape class of a rigid body, by the number of vanishing principal moments of A."""

    POINT = "point"  # a single site: a free point mass, no axes
    LINEAR = "linear"  # two zero lambdas: one dynamical axis
    PLANAR = "planar"  # one zero lambda: two dynamical axes
    SPATIAL = "3d"  # no zero lambda: three dynamical axes

    @property
    def n_axes(self) -> int:
        """Number of dynamical axes (lambda_k > 0)."""
        return {BodyKind.POINT: 0, BodyKind.LINEAR: 1, BodyKind.PLANAR: 2, BodyKind.SPATIAL: 3}[self]

    @property
    def degrees_of_freedom(self) -> int:
        """Translational plus rotational degrees of freedom of a free body of this kind."""
        return {BodyKind.POINT: 3, BodyKind.LINEAR: 5}.get(self, 6)


def _validated_sites(masses: Any, positions: Any) -> tuple[NDArray, NDArray]:
    masses = to_md_array(masses, "mass", "masses")
    positions = to_md_array(positions, "length", "positions")
    if masses.ndim != 1:
        raise ValueError(f"masses must be a 1-D array of site masses, got shape {masses.shape}")
    if masses.size < 2:
        raise ValueError(f"a rigid body needs at least 2 sites, got {masses.size}; treat single sites as point masses")
    if positions.shape != (masses.size, 3):
        raise ValueError(f"positions must have shape ({masses.size}, 3) to match the masses, got {positions.shape}")
    if not np.all(np.isfinite(masses)) or np.any(masses <= 0):
        bad = int(np.flatnonzero(~(np.isfinite(masses) & (masses > 0)))[0])
        raise ValueError(f"site masses must be positive and finite; site {bad} has mass {masses[bad]}")
    if not np.all(np.isfinite(positions)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(positions), axis=1))[0])
        raise ValueError(f"positions must be finite; site {bad} is {positions[bad].tolist()}")
    distances = np.linalg.norm(positions[:, None, :] - positions[None, :, :], axis=-1)
    i, j = np.triu_indices(masses.size, k=1)
    close = distances[i, j] < COINCIDENT_DISTANCE
    if np.any(close):
        a, b = int(i[close][0]), int(j[close][0])
        raise ValueError(
            f"sites {a} and {b} coincide (distance {distances[a, b]:.3g} nm); a rigid body needs distinct sites"
        )
    return masses, positions


def _principal_frame(masses: NDArray, relative: NDArray) -> tuple[NDArray, NDArray]:
    """Eigen-decomposition of A (2.10): lambdas in decreasing order, axes as right-handed rows."""
    a_matrix = np.einsum("i,ia,ib->ab", masses, relative, relative)
    lambdas, vectors = np.linalg.eigh(a_matrix)
    lambdas, axes = lambdas[::-1].copy(), vectors[:, ::-1].T.copy()
    lambdas[lambdas < ZERO_LAMBDA_TOLERANCE * max(lambdas.sum(), np.finfo(float).tiny)] = 0.0
    n_axes = int(np.count_nonzero(lambdas))
    if n_axes == 2:
        axes[2] = cross(axes[0], axes[1])
    elif np.linalg.det(axes) < 0:
        axes[2] *= -1.0
    return lambdas, axes


def _check_shape(lambdas: NDArray, body_coordinates: NDArray, n_axes: int) -> None:
    """Refuse shapes that the principal-axis description would change or could not integrate."""
    dropped = float(np.abs(body_coordinates[:, n_axes:]).max(initial=0.0))
    if dropped > SNAP_DISTANCE:
        shape = "a line" if n_axes == 1 else "a plane"
        raise ValueError(
            f"the sites lie within {dropped:.2g} nm of {shape} but not on it, more than the {SNAP_DISTANCE:g} nm "
            f"a principal-axis body may move them; place them exactly on {shape} or give them a clearly "
            f"{'bent' if n_axes == 1 else 'non-planar'} shape"
        )
    if n_axes >= 2:
        smallest, largest = lambdas[1] + lambdas[2], lambdas[0] + lambdas[1]
        ratio = smallest / largest
        if ratio < NEAR_LINEAR_TOLERANCE:
            raise ValueError(
                f"the body is nearly linear: its smallest principal moment of inertia is {ratio:.2g} times its "
                f"largest, below the {NEAR_LINEAR_TOLERANCE:g} for which its spin about the long axis stays "
                "integrable at ordinary timesteps; place the sites exactly on a line or give them a clearly bent shape"
            )


@dataclass(frozen=True, eq=False)
class RigidBody:
    """One rigid body in its principal-axis description.

    Attributes
    ----------
    masses : ndarray, shape=(M,), dtype=float64
        Site masses (dalton).
    mass : float
        Total mass m (2.6a).
    center : ndarray, shape=(3,)
        Centre of mass R of the reference configuration (nm).
    lambdas : ndarray, shape=(3,)
        Eigenvalues of A (2.10) in decreasing order (dalton nm^2); exact zeros for non-dynamical axes.
    axes : ndarray, shape=(3, 3)
        Principal axes u_k as rows of a right-handed orthonormal matrix, reference configuration.
    body_coordinates : ndarray, shape=(M, 3)
        x_ik = (r_i - R).u_k (2.15) (nm); columns of non-dynamical axes are zero.
    kind : BodyKind
        Linear, planar or 3-D.
    """

    masses: NDArray[np.float64]
    mass: float
    center: NDArray[np.float64]
    lambdas: NDArray[np.float64]
    axes: NDArray[np.float64]
    body_coordinates: NDArray[np.float64]
    kind: BodyKind

    @classmethod
    def from_sites(cls, masses: Any, positions: Any, constraints: Any = None) -> RigidBody:
        """Build the principal-axis description of a rigid body from its sites.

        Parameters
        ----------
        masses : array_like, shape=(M,)
            Site masses, dalton or an ``openmm.unit`` mass quantity. M >= 2.
        positions : array_like, shape=(M, 3)
            Site positions in the reference configuration, nm or a length quantity.
        constraints : array_like of int, shape=(n_constraints, 2), optional
            Pairs of sites whose distances are held fixed. If given, the body must be rigid
            under them (:func:`check_rigid`), otherwise a ValueError names the sites.

        Raises
        ------
        ValueError
            For bad masses or positions, coincident sites, sites that are linear or planar only
            to within more than ``SNAP_DISTANCE``, and nearly linear bodies (smallest principal
            moment below ``NEAR_LINEAR_TOLERANCE`` times the largest; see the module docstring).

        References
        ----------
        Perram & Petersen eqs. (2.6), (2.9)-(2.10), (2.14)-(2.15).
        """
        masses, positions = _validated_sites(masses, positions)
        if constraints is not None:
            check_rigid(positions, constraints)
        mass = float(masses.sum())
        center = masses @ positions / mass
        relative = positions - center
        lambdas, axes = _principal_frame(masses, relative)
        body_coordinates = relative @ axes.T
        n_axes = int(np.count_nonzero(lambdas))
        _check_shape(lambdas, body_coordinates, n_axes)
        body_coordinates[:, n_axes:] = 0.0
        kind = {1: BodyKind.LINEAR, 2: BodyKind.PLANAR, 3: BodyKind.SPATIAL}[n_axes]
        for array in (masses, center, lambdas, axes, body_coordinates):
            array.setflags(write=False)
        return cls(masses, mass, center, lambdas, axes, body_coordinates, kind)

    @classmethod
    def from_principal_frame(cls, masses: Any, lambdas: Any, body_coordinates: Any) -> RigidBody:
        """Rebuild a body from its masses, lambdas and body coordinates (e.g. as stored in a checkpoint).

        The reference configuration is the principal frame itself (R = 0, axes = identity), and the
        arrays are taken bit for bit, so a restored body moves exactly like the original.
        """
        masses = np.array(masses, dtype=float)
        lambdas = np.array(lambdas, dtype=float)
        body_coordinates = np.array(body_coordinates, dtype=float)
        if masses.size == 1:
            return cls.point_mass(masses[0])
        if np.count_nonzero(masses > 0) < 2 or np.any(masses < 0):
            raise ValueError(f"a rigid body needs at least 2 sites of positive mass, got masses {masses.tolist()}")
        if lambdas.shape != (3,) or body_coordinates.shape != (masses.size, 3):
            raise ValueError(f"need 3 lambdas and ({masses.size}, 3) body coordinates for {masses.size} sites")
        n_axes = int(np.count_nonzero(lambdas))
        if n_axes == 0 or np.any(lambdas[:n_axes] <= 0) or np.any(lambdas[n_axes:] != 0):
            raise ValueError(f"lambdas must be positive, decreasing, then zero; got {lambdas.tolist()}")
        kind = {1: BodyKind.LINEAR, 2: BodyKind.PLANAR, 3: BodyKind.SPATIAL}[n_axes]
        arrays = (masses, np.zeros(3), lambdas, np.eye(3), body_coordinates)
        for array in arrays:
            array.setflags(write=False)
        masses, center, lambdas, axes, body_coordinates = arrays
        return cls(masses, float(masses.sum()), center, lambdas, axes, body_coordinates, kind)

    @classmethod
    def point_mass(cls, mass: Any) -> RigidBody:
        """A free point mass (one site, no axes): the translation part of the equations only."""
        mass = float(to_md_array(mass, "mass", "mass"))
        if not np.isfinite(mass) or mass <= 0:
            raise ValueError(f"a point mass must be positive and finite, got {mass}")
        arrays = (np.array([mass]), np.zeros(3), np.zeros(3), np.eye(3), np.zeros((1, 3)))
        for array in arrays:
            array.setflags(write=False)
        masses, center, lambdas, axes, body_coordinates = arrays
        return cls(masses, mass, center, lambdas, axes, body_coordinates, BodyKind.POINT)

    @property
    def n_sites(self) -> int:
        return int(self.masses.size)

    @property
    def n_massless(self) -> int:
        """Number of massless (virtual) sites (the last ones of a body made by :meth:`with_massless_sites`)."""
        return int(np.count_nonzero(self.masses == 0))

    def with_massless_sites(self, positions: Any) -> RigidBody:
        """This body with massless body-fixed sites appended after its sites.

        Parameters
        ----------
        positions : array_like, shape=(n, 3)
            Positions of the new sites (nm or a length quantity) in the frame of the reference
            configuration (:attr:`center`, :attr:`axes`); their body coordinates are
            x_ik = (r_i - R).u_k (2.15). The centre, A and the kind of the body are unchanged.

        Raises
        ------
        ValueError
            For a point mass, non-finite positions, or a site off the line of a linear body by
            more than ``SNAP_DISTANCE`` (such a site has no defined position).
        """
        positions = to_md_array(positions, "length", "positions").reshape(-1, 3)
        if self.kind is BodyKind.POINT:
            raise ValueError("a point mass cannot carry massless sites; they need a rigid body of 2 or more sites")
        if not np.all(np.isfinite(positions)):
            raise ValueError("massless site positions must be finite")
        coordinates = (positions - self.center) @ self.axes.T
        if self.kind is BodyKind.LINEAR:
            off = float(np.abs(coordinates[:, 1:]).max(initial=0.0))
            if off > SNAP_DISTANCE:
                raise ValueError(
                    f"a massless site lies {off:.3g} nm off the line of a linear body, where its position is not "
                    "defined (the body's orientation about its line is not); place it on the line"
                )
            coordinates[:, 1:] = 0.0
        arrays = (
            np.concatenate([self.masses, np.zeros(len(positions))]),
            self.center.copy(),
            self.lambdas.copy(),
            self.axes.copy(),
            np.concatenate([self.body_coordinates, coordinates]),
        )
        for array in arrays:
            array.setflags(write=False)
        masses, center, lambdas, axes, body_coordinates = arrays
        return RigidBody(masses, self.mass, center, lambdas, axes, body_coordinates, self.kind)

    @property
    def n_axes(self) -> int:
        """Number of dynamical axes."""
        return self.kind.n_axes

    @property
    def moments_of_inertia(self) -> NDArray[np.float64]:
        """Principal moments I_k = sum_{j != k} lambda_j (2.13), dalton nm^2."""
        return self.lambdas.sum() - self.lambdas

    def site_positions(self, center: Any, axes: Any) -> NDArray[np.float64]:
        """Sites r_i = R + sum_k x_ik u_k (2.14) for a given centre and axes (rows u_k)."""
        return np.asarray(center, dtype=float) + self.body_coordinates @ np.asarray(axes, dtype=float)

    def generalized_forces(self, site_forces: Any) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Force on the centre, F_R = sum_i f_i, and on each axis, F_k = sum_i x_ik f_i (3.8).

        For a planar body with massless sites off its plane, row 3 holds F_3, which
        :meth:`RigidBodySet.generalized_forces` passes on to u_1 and u_2.
        """
        site_forces = np.asarray(site_forces, dtype=float)
        return site_forces.sum(axis=0), self.body_coordinates.T @ site_forces


def rigidity_matrix(positions: Any, constraints: Any) -> NDArray[np.float64]:
    """Gradients of the constrained distances, one row per constraint (i, j).

    Row (i, j) holds r_i - r_j in the three columns of site i and r_j - r_i in those of j: it
    is half the gradient of |r_i - r_j|^2, so a displacement d of the sites keeps every
    constrained distance to first order exactly when ``matrix @ d.ravel() == 0``.

    Parameters
    ----------
    positions : array_like, shape=(M, 3)
        Site positions (nm).
    constraints : array_like of int, shape=(n_constraints, 2)
        Constrained pairs, indices into ``positions``.

    Returns
    -------
    ndarray, shape=(n_constraints, 3 M), dtype=float64
    """
    positions = np.asarray(positions, dtype=float)
    pairs = np.asarray(constraints, dtype=int).reshape(-1, 2)
    bond = positions[pairs[:, 0]] - positions[pairs[:, 1]]
    matrix = np.zeros((len(pairs), positions.size))
    rows = np.arange(len(pairs))
    for axis in range(3):
        matrix[rows, 3 * pairs[:, 0] + axis] = bond[:, axis]
        matrix[rows, 3 * pairs[:, 1] + axis] = -bond[:, axis]
    return matrix


def spanned_dimension(positions: NDArray) -> int:
    """Dimension of the affine hull of the sites (0 to 3), to relative ``FLAT_TOLERANCE``.

    Parameters
    ----------
    positions : ndarray, shape=(M, 3)
        Site positions (nm).
    """
    if len(positions) < 2:
        return 0
    spread = np.linalg.svd(positions - positions.mean(axis=0), compute_uv=False)
    return int(np.count_nonzero(spread > FLAT_TOLERANCE * max(spread[0], 1e-300)))


def _trilateration_closure(positions: NDArray, neighbours: list[set[int]], seed: tuple[int, ...]) -> set[int]:
    """Sites held rigid with a constrained triangle: repeatedly add a site constrained to 3 non-collinear ones."""
    rigid = set(seed)
    grown = True
    while grown:
        grown = False
        for site in range(len(positions)):
            if site in rigid:
                continue
            anchors = sorted(neighbours[site] & rigid)
            if len(anchors) >= 3 and spanned_dimension(positions[anchors]) >= 2:
                rigid.add(site)
                grown = True
    return rigid


def _rigid_part(positions: NDArray, pairs: NDArray) -> set[int]:
    """The largest set of sites that trilateration from a constrained triangle proves rigid."""
    neighbours: list[set[int]] = [set() for _ in range(len(positions))]
    for i, j in pairs:
        neighbours[i].add(int(j))
        neighbours[j].add(int(i))
    best: set[int] = set()
    covered: set[int] = set()
    for i, j in pairs:
        for k in neighbours[i] & neighbours[j]:
            if {int(i), int(j), k} <= covered or spanned_dimension(positions[[i, j, k]]) < 2:
                continue
            rigid = _trilateration_closure(positions, neighbours, (int(i), int(j), k))
            covered |= rigid
            if len(rigid) > len(best):
                best = rigid
            if len(best) == len(positions):
                return best
    return best


def check_rigid(positions: Any, constraints: Any) -> None:
    """Raise ValueError unless the distance constraints make the sites a rigid body.

    The decision is by what the constraints fix, not by the first-order count alone.

    * Non-planar sites are rigid when the rigidity matrix (:func:`rigidity_matrix`) has rank
      3M - 6: then only rigid motions keep every constrained distance to first order, and
      infinitesimal rigidity implies rigidity.
    * Planar sites (M >= 4) are never infinitesimally rigid: every row of the rigidity matrix
      lies in the plane, so each of the M out-of-plane displacements z_i n keeps all
      constrained distances to first order, and only 3 of them are rigid motions. They change a
      squared distance at second order only, by (z_i - z_j)^2, and may or may not be real
      motions. A site whose distances to three non-collinear sites of a rigid set are
      constrained is fixed up to the reflection in their plane, a discrete choice, and fixed
      outright when it lies in that plane; so the sites are rigid when, starting from a
      constrained triangle, such steps reach all of them. Every pair distance constrained is
      the simplest case (the distance matrix fixes the shape up to rigid motion and
      reflection). Non-planar sites that fail the rank test are accepted by the same argument.
    * Collinear sites (M >= 3) are refused: bond constraints alone leave bending free, and a
      constrained triangle of collinear sites is degenerate, its three distance constraints are
      dependent and no constraint solver can hold them. Such a rod is rigid only by
      declaration: build it with :meth:`RigidBody.from_sites` without constraints.

    Parameters
    ----------
    positions : array_like, shape=(M, 3)
        Site positions (nm).
    constraints : array_like of int, shape=(n_constraints, 2)
        Constrained pairs, indices into ``positions``.
    """
    positions = np.asarray(positions, dtype=float)
    n_sites = positions.shape[0]
    pairs = np.asarray(constraints, dtype=int).reshape(-1, 2)
    if pairs.size and (pairs.min() < 0 or pairs.max() >= n_sites):
        raise ValueError(f"constraint indices must lie in 0..{n_sites - 1}, got {pairs.tolist()}")
    sites = list(range(n_sites))
    dimension = spanned_dimension(positions)
    if dimension <= 1:
        constrained = {tuple(sorted(map(int, pair))) for pair in pairs}
        if n_sites == 2:
            if (0, 1) not in constrained:
                raise ValueError("sites [0, 1] are not rigid under their 0 constraints: constrain their distance")
            return
        neighbours = [{j for pair in constrained for j in pair if i in pair} - {i} for i in sites]
        triangle = next(
            ((i, j, k) for i, j in sorted(constrained) for k in sorted(neighbours[i] & neighbours[j]) if k > j), None
        )
        if triangle is not None:
            raise ValueError(
                f"sites {sites} lie on a line, so the constrained triangle {list(triangle)} is degenerate and its "
                "three distance constraints are dependent; constrain only the bonds and declare the rod rigid"
            )
        raise ValueError(
            f"sites {sites} lie on a line and their {len(pairs)} constraints fix only bond lengths, not bending, "
            "so they are not a rigid body; declare the rod rigid explicitly if it is meant to be one"
        )
    matrix = rigidity_matrix(positions, pairs)
    scale = max(float(np.abs(matrix).max(initial=0.0)), 1e-300)
    rank = int(np.linalg.matrix_rank(matrix, tol=1e-8 * scale)) if len(pairs) else 0
    needed = 3 * n_sites - 6
    if rank >= needed:
        return
    rigid = _rigid_part(positions, pairs)
    if len(rigid) == n_sites:
        return
    if dimension == 2 and n_sites >= 4:
        loose = [site for site in sites if site not in rigid]
        raise ValueError(
            f"sites {sites} are not rigid under their {len(pairs)} constraints: they are planar, and sites {loose} "
            f"are not held by constrained distances to three non-collinear sites of the rigid part {sorted(rigid)}, "
            "so the shape can fold out of its plane; constrain such distances (e.g. all pair distances)"
        )
    raise ValueError(
        f"sites {sites} are not rigid under their {len(pairs)} constraints: "
        f"{needed - rank} internal degree(s) of freedom left free; add constraints between them"
    )


class RigidBodySet:
    """Many rigid bodies stacked into arrays, sites in the order the bodies were given.

    Every per-step operation (site reconstruction, force mapping, projection of a site
    state onto rigid motion) is a few vectorized NumPy calls over all bodies at once.

    Parameters
    ----------
    bodies : sequence of RigidBody
        The bodies; body b owns the contiguous block of sites ``site_slices[b]``.

    Attributes
    ----------
    masses : ndarray, shape=(n_bodies,)
        Total body masses (dalton).
    lambdas : ndarray, shape=(n_bodies, 3)
        Eigenvalues of A per body (decreasing, zeros for non-dynamical axes).
    dynamical : ndarray of bool, shape=(n_bodies, 3)
        Which axes are dynamical (lambda_k > 0); always the leading ones.
    n_axes : ndarray of int, shape=(n_bodies,)
        Number of dynamical axes per body.
    site_masses : ndarray, shape=(n_sites,)
    site_body : ndarray of int, shape=(n_sites,)
        Body index of each site.
    body_coordinates : ndarray, shape=(n_sites, 3)
        x_ik of each site in its body (nm).
    """

    def __init__(self, bodies: list[RigidBody] | tuple[RigidBody, ...]):
        bodies = list(bodies)
        if not bodies:
            raise ValueError("at least one rigid body is needed")
        if not all(isinstance(body, RigidBody) for body in bodies):
            raise TypeError(
                "bodies must be RigidBody objects; build them with RigidBody.from_sites(masses, positions)"
            )
        self.bodies = bodies
        counts = np.array([body.n_sites for body in bodies])
        self.site_start = np.concatenate([[0], np.cumsum(counts)[:-1]])
        self.site_body = np.repeat(np.arange(len(bodies)), counts)
        self.site_masses = np.concatenate([body.masses for body in bodies])
        self.body_coordinates = np.concatenate([body.body_coordinates for body in bodies])
        self.masses = np.array([body.mass for body in bodies])
        self.lambdas = np.array([body.lambdas for body in bodies])
        self.dynamical = self.lambdas > 0
        self.n_axes = self.dynamical.sum(axis=1)
        self.reference_centers = np.array([body.center for body in bodies])
        self.reference_axes = np.array([body.axes for body in bodies])
        # Bodies with equal site counts (the usual case) take a reshape instead of gathers and reduceat.
        self._sites_per_body = int(counts[0]) if np.all(counts == counts[0]) else None
        if self._sites_per_body is not None:
            self._coordinates_by_body = self.body_coordinates.reshape(len(bodies), self._sites_per_body, 3)
            self._coordinates_by_body_t = np.ascontiguousarray(np.swapaxes(self._coordinates_by_body, 1, 2))
        # Rotational moments in the body frame, I_k = sum_{j != k} lambda_j (2.13).
        self.moments_of_inertia = self.lambdas.sum(axis=1, keepdims=True) - self.lambdas
        # Planar bodies with massless sites off their plane: u_3 = u_1 x u_2 enters their positions.
        off_plane = np.zeros(len(bodies), dtype=bool)
        np.logical_or.at(off_plane, self.site_body, self.body_coordinates[:, 2] != 0.0)
        self.off_plane_bodies = np.flatnonzero(off_plane & (self.n_axes == 2))
        for array in (
            self.site_start,
            self.site_body,
            self.site_masses,
            self.body_coordinates,
            self.masses,
            self.lambdas,
            self.dynamical,
            self.n_axes,
            self.moments_of_inertia,
            self.off_plane_bodies,
        ):
            array.setflags(write=False)

    @property
    def n_bodies(self) -> int:
        return int(self.masses.size)

    @property
    def n_sites(self) -> int:
        return int(self.site_masses.size)

    @property
    def degrees_of_freedom(self) -> int:
        """Sum of the bodies' degrees of freedom: 6 per non-linear body, 5 per linear body, 3 per point mass."""
        return int(np.select([self.n_axes == 0, self.n_axes == 1], [3, 5], 6).sum())

    def _sum_over_sites(self, values: NDArray) -> NDArray:
        return np.add.reduceat(values, self.site_start, axis=0)

    def site_positions(self, centers: NDArray, axes: NDArray) -> NDArray[np.float64]:
        """Site positions r_i = R + sum_k x_ik u_k (2.14), shape (n_sites, 3), nm.

        For planar bodies with massless sites off their plane, u_3 is taken as u_1 x u_2 (not the
        third row given), so that every site is a function of the dynamical axes alone.
        """
        if self.off_plane_bodies.size:
            axes = axes.copy()
            off = self.off_plane_bodies
            axes[off, 2] = cross(axes[off, 0], axes[off, 1])
        return self._combine(centers, axes)

    def _combine(self, centers: NDArray, axes: NDArray) -> NDArray[np.float64]:
        if self._sites_per_body is not None:
            return (centers[:, None, :] + self._coordinates_by_body @ axes).reshape(-1, 3)
        return centers[self.site_body] + (self.body_coordinates[:, None, :] @ axes[self.site_body])[:, 0]

    def site_velocities(self, center_velocities: NDArray, axes_velocity: NDArray) -> NDArray[np.float64]:
        """Site velocities v_i = R-dot + sum_k x_ik u_k-dot, shape (n_sites, 3), nm/ps.

        ``axes_velocity`` must hold the completed rates (u_3-dot of a planar body included).
        """
        return self._combine(center_velocities, axes_velocity)

    def generalized_forces(
        self, site_forces: NDArray, axes: NDArray | None = None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """F_R = sum_i f_i, shape (n_bodies, 3), and F_k = sum_i x_ik f_i (3.8), shape (n_bodies, 3, 3).

        Rows of F for non-dynamical axes vanish because their body coordinates do, except for
        planar bodies with massless sites off their plane: there F_3 is passed to the dynamical
        axes by the chain rule through u_3 = u_1 x u_2, F_1 += u_2 x F_3, F_2 += F_3 x u_1, and
        row 3 is set to zero. That needs ``axes`` (n_bodies, 3, 3), the axes at which the site
        forces were computed; without it such bodies raise ValueError.
        """
        center_forces, axis_forces = self._generalized_forces(site_forces)
        off = self.off_plane_bodies
        if off.size:
            if axes is None:
                raise ValueError(
                    "bodies with massless sites off their plane need the axes to map their forces; "
                    "call generalized_forces(site_forces, axes)"
                )
            normal_force = axis_forces[off, 2].copy()
            axis_forces[off, 0] += cross(axes[off, 1], normal_force)
            axis_forces[off, 1] += cross(normal_force, axes[off, 0])
            axis_forces[off, 2] = 0.0
        return center_forces, axis_forces

    def _generalized_forces(self, site_forces: NDArray) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        if self._sites_per_body is not None:
            by_body = site_forces.reshape(self.n_bodies, self._sites_per_body, 3)
            center_forces = by_body[:, 0].copy()
            for site in range(1, self._sites_per_body):
                center_forces += by_body[:, site]
            return center_forces, self._coordinates_by_body_t @ by_body
        center_forces = self._sum_over_sites(site_forces)
        axis_forces = self._sum_over_sites(self.body_coordinates[:, :, None] * site_forces[:, None, :])
        return center_forces, axis_forces

    def project_site_state(
        self, positions: NDArray, velocities: NDArray | None = None
    ) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """Least-squares rigid motion closest (mass-weighted) to a given site state.

        Positions: R is the centre of mass, and the axes are the proper rotation Q that
        minimises sum_i m_i |r_i - R - Q x_i|^2 (mass-weighted Kabsch, by SVD), axes = Q^T.
        Velocities: R-dot is the centre-of-mass velocity and omega minimises
        sum_i m_i |v_i - R-dot - omega x d_i|^2, i.e. I omega = L about the centre of mass
        (solved in the principal frame, where I is diagonal; the component along a linear
        body's axis is zero); then u_k-dot = omega x u_k. This is the mass-metric projection
        onto rigid motion, the same one a RATTLE-type velocity constraint makes.

        Parameters
        ----------
        positions : ndarray, shape=(n_sites, 3)
            Site positions (nm), in body order.
        velocities : ndarray, shape=(n_sites, 3), optional
            Site velocities (nm/ps); zero if omitted.

        Returns
        -------
        centers, axes, center_velocities, axes_velocity
            Shapes (n_bodies, 3), (n_bodies, 3, 3), (n_bodies, 3), (n_bodies, 3, 3).
        """
        weights = self.site_masses[:, None]
        centers = self._sum_over_sites(weights * positions) / self.masses[:, None]
        relative = positions - centers[self.site_body]
        # M = sum_i m_i d_i x_i^T; the rotation Q maximises tr(Q^T M).
        moment = self._sum_over_sites(weights[:, :, None] * relative[:, :, None] * self.body_coordinates[:, None, :])
        left, _, right_t = np.linalg.svd(moment)
        sign = np.sign(np.linalg.det(left @ right_t))
        sign[sign == 0] = 1.0
        left[:, :, 2] *= sign[:, None]
        rotation = left @ right_t
        axes = np.swapaxes(rotation, 1, 2).copy()
        if velocities is None:
            return centers, axes, np.zeros_like(centers), np.zeros_like(axes)
        center_velocities = self._sum_over_sites(weights * velocities) / self.masses[:, None]
        rigid_relative = np.einsum("sk,skd->sd", self.body_coordinates, axes[self.site_body])
        momentum = self._sum_over_sites(
            weights * cross(rigid_relative, velocities - center_velocities[self.site_body])
        )
        momentum_body = np.einsum("bkd,bd->bk", axes, momentum)
        inertia = self.moments_of_inertia
        omega_body = np.divide(momentum_body, inertia, out=np.zeros_like(momentum_body), where=inertia > 0)
        omega = np.einsum("bk,bkd->bd", omega_body, axes)
        axes_velocity = cross(omega[:, None, :], axes)
        return centers, axes, center_velocities, axes_velocity
