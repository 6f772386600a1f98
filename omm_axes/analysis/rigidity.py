"""How rigid the stored molecules are, and their principal axes.

:func:`compute_geometry_deviation` (all intramolecular distances), :func:`compute_bond_length_deviation`
and :func:`compute_angle_deviation` (the bonds of the topology and the angles they form, for comparison
with OpenMM's constraint solvers), :func:`compute_rigid_fit_residual` (how far the sites are from the
best rigid placement of the reference body), :func:`compute_axis_orthonormality` (how far the principal
axes that the sites imply are from an orthonormal set) and :func:`compute_principal_axes` (the u_k of
every molecule with a sign convention that is continuous in time).

References
----------
.. [1] J. W. Perram and H. G. Petersen, "New rigid body equations of motion for molecular dynamics",
   Molecular Simulation (1988), eqs. (2.10), (2.14)-(2.15).
.. [2] W. Kabsch, Acta Crystallographica A 32, 922 (1976): the least-squares rotation.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import partial
from typing import Any

import mdtraj as md
import numpy as np
from numpy.typing import ArrayLike, NDArray

from omm_axes.analysis._layout import (
    _box_vectors,
    _check_frames,
    _fitted_frames,
    _frame_chunks,
    _Layout,
    _minimum_image,
    _molecule_layout,
    _molecule_sum,
    _principal_axes,
    _reference_sites,
    _rigid_setup,
    _whole_positions,
)
from omm_axes.core.correction import constraint_deviation
from omm_axes.units import to_md_array

__all__ = [
    "bond_angle_triplets",
    "compute_angle_deviation",
    "compute_axis_orthonormality",
    "compute_bond_length_deviation",
    "compute_geometry_deviation",
    "compute_principal_axes",
    "compute_rigid_fit_residual",
]


def _intramolecular_pairs(layout: _Layout) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """All site pairs within each molecule, as ordered-site indices."""
    first, second = [], []
    for size in np.unique(layout.sizes):
        if size < 2:
            continue
        starts = layout.site_start[layout.sizes == size]
        i, j = np.triu_indices(int(size), k=1)
        first.append((starts[:, None] + i).reshape(-1))
        second.append((starts[:, None] + j).reshape(-1))
    if not first:
        raise ValueError("no molecule has two or more atoms; there are no intramolecular distances")
    return np.concatenate(first), np.concatenate(second)


def compute_geometry_deviation(
    traj: md.Trajectory, reference: Any = None, molecules: Sequence[ArrayLike] | None = None
) -> NDArray[np.float64]:
    """Largest change of any intramolecular site-site distance, per frame.

    For every frame the maximum over molecules and over all pairs (i, j) of sites of one molecule of
    ``|d_ij(frame) - d_ij(reference)|``.  Zero for rigid motion; it measures every internal degree
    of freedom, not only the constrained ones.

    Parameters
    ----------
    traj : mdtraj.Trajectory
    reference : None, mdtraj.Trajectory or array_like, optional
        The rigid geometry: frame 0 of ``traj`` (default), frame 0 of another trajectory with the same
        atoms, an ``(n_atoms, 3)`` configuration, or one molecule's ``(n_sites_in_molecule, 3)`` geometry
        (nm) shared by all molecules, e.g. ``box.model.site_geometry()``.
    molecules : list of array_like of int, optional
        Atom indices of each molecule; one molecule per residue by default.

    Returns
    -------
    deviation : ndarray, shape=(n_frames,), dtype=float64
        nm.
    """
    _check_frames(traj)
    layout = _molecule_layout(traj, molecules)
    first, second = _intramolecular_pairs(layout)
    sites = _reference_sites(traj, layout, reference)
    reference_distances = np.linalg.norm(sites[first] - sites[second], axis=-1)
    deviation = np.empty(traj.n_frames)
    for frames in _frame_chunks(traj.n_frames, layout.n_sites):
        whole = _whole_positions(traj, layout, frames)
        distances = np.linalg.norm(whole[:, first] - whole[:, second], axis=-1)
        deviation[frames] = np.abs(distances - reference_distances).max(axis=1)
    return deviation


def _bond_pairs(traj: md.Trajectory) -> NDArray[np.intp]:
    if traj.topology is None or traj.topology.n_bonds == 0:
        raise ValueError("the trajectory's topology has no bonds")
    return np.array([[bond[0].index, bond[1].index] for bond in traj.topology.bonds], dtype=np.intp)


def bond_angle_triplets(topology: md.Topology) -> NDArray[np.intp]:
    """The angles formed by pairs of bonds sharing an atom, in the order :func:`compute_angle_deviation` uses.

    Parameters
    ----------
    topology : mdtraj.Topology

    Returns
    -------
    triplets : ndarray, shape=(n_angles, 3), dtype=intp
        Rows ``(a, b, c)`` with b the shared (vertex) atom and a < c, sorted by vertex then by a, c.
        For propane: ``(C1, C2, C3)``.
    """
    neighbours: dict[int, set[int]] = {}
    for bond in topology.bonds:
        a, b = bond[0].index, bond[1].index
        neighbours.setdefault(a, set()).add(b)
        neighbours.setdefault(b, set()).add(a)
    triplets = [
        (a, vertex, c)
        for vertex in sorted(neighbours)
        for position, a in enumerate(sorted(neighbours[vertex]))
        for c in sorted(neighbours[vertex])[position + 1 :]
    ]
    return np.array(triplets, dtype=np.intp).reshape(-1, 3)


def _frame_values(values: Any, count: int, name: str, kind: str | None) -> NDArray[np.float64]:
    array = to_md_array(values, kind, name) if kind else np.asarray(values, dtype=np.float64)
    try:
        return np.broadcast_to(array, (count,)).astype(np.float64)
    except ValueError:
        raise ValueError(f"{name} must be one value or {count} values, got shape {array.shape}") from None


def _bond_lengths(traj: md.Trajectory, frames: slice, pairs: NDArray) -> NDArray[np.float64]:
    xyz = np.asarray(traj.xyz[frames], dtype=np.float64)
    vectors = _minimum_image(xyz[:, pairs[:, 1]] - xyz[:, pairs[:, 0]], _box_vectors(traj, frames))
    return np.linalg.norm(vectors, axis=-1)


def _bond_angles(traj: md.Trajectory, frames: slice, triplets: NDArray) -> NDArray[np.float64]:
    xyz = np.asarray(traj.xyz[frames], dtype=np.float64)
    box = _box_vectors(traj, frames)
    first = _minimum_image(xyz[:, triplets[:, 0]] - xyz[:, triplets[:, 1]], box)
    second = _minimum_image(xyz[:, triplets[:, 2]] - xyz[:, triplets[:, 1]], box)
    # atan2 keeps full precision near 0 and pi, where arccos of the cosine does not.
    return np.arctan2(np.linalg.norm(np.cross(first, second), axis=-1), np.einsum("fad,fad->fa", first, second))


def _largest_deviation(
    traj: md.Trajectory,
    reference: Any,
    measure: Callable[[md.Trajectory, slice], NDArray[np.float64]],
    count: int,
    kind: str | None,
) -> NDArray[np.float64]:
    """max over the ``count`` values that ``measure(traj, frames)`` gives of |value - reference value|, per frame.

    The reference values are those of frame 0 of ``traj`` (``reference=None``), of frame 0 of another
    trajectory with the same atoms, or given (one value or ``count``; a quantity of ``kind``). Frames
    are read in chunks sized for two vectors per value.
    """
    if reference is None or isinstance(reference, md.Trajectory):
        source = traj if reference is None else reference
        if source.n_atoms != traj.n_atoms:
            raise ValueError(f"reference has {source.n_atoms} atoms, the trajectory {traj.n_atoms}")
        reference_values = measure(source, slice(0, 1))[0]
    else:
        reference_values = _frame_values(reference, count, "reference", kind)
    deviation = np.empty(traj.n_frames)
    for frames in _frame_chunks(traj.n_frames, 2 * count):
        deviation[frames] = np.abs(measure(traj, frames) - reference_values).max(axis=1)
    return deviation


def compute_bond_length_deviation(traj: md.Trajectory, reference: Any = None) -> NDArray[np.float64]:
    """Largest deviation of any bond length of the topology from its reference, per frame.

    The bonds are those of ``traj.topology`` (for propane C1-C2 and C2-C3), which are what OpenMM
    constrains for a molecule with bond constraints; compare with its constraint tolerance.

    Parameters
    ----------
    traj : mdtraj.Trajectory
    reference : None, mdtraj.Trajectory, float or array_like, optional
        Frame 0 of ``traj`` (default), frame 0 of another trajectory with the same atoms, or the
        reference lengths in nm: one value for all bonds or one per bond in the order of
        ``traj.topology.bonds``.

    Returns
    -------
    deviation : ndarray, shape=(n_frames,), dtype=float64
        ``max_b |l_b(frame) - l_b(reference)|``, nm.

    Raises
    ------
    ValueError
        If the topology has no bonds or the reference does not match them.
    """
    _check_frames(traj)
    pairs = _bond_pairs(traj)
    return _largest_deviation(traj, reference, partial(_bond_lengths, pairs=pairs), len(pairs), "length")


def compute_angle_deviation(traj: md.Trajectory, reference: Any = None) -> NDArray[np.float64]:
    """Largest deviation of any bond angle from its reference, per frame.

    The angles are those formed by two bonds of the topology sharing an atom
    (:func:`bond_angle_triplets`; for propane C1-C2-C3).  OpenMM holds such an angle only through a
    constraint on the 1-3 distance (for propane SETTLE on the C1-C2-C3 triangle), so this is the error
    to watch besides :func:`compute_bond_length_deviation`.

    Parameters
    ----------
    traj : mdtraj.Trajectory
    reference : None, mdtraj.Trajectory, float or array_like, optional
        Frame 0 of ``traj`` (default), frame 0 of another trajectory with the same atoms, or the
        reference angles in radians: one value for all or one per angle in the order of
        ``bond_angle_triplets(traj.topology)``.

    Returns
    -------
    deviation : ndarray, shape=(n_frames,), dtype=float64
        ``max_a |theta_a(frame) - theta_a(reference)|``, radians.

    Raises
    ------
    ValueError
        If no two bonds share an atom or the reference does not match the angles.
    """
    _check_frames(traj)
    if traj.topology is None:
        raise ValueError("the trajectory has no topology to take bonds from")
    triplets = bond_angle_triplets(traj.topology)
    if len(triplets) == 0:
        raise ValueError("no two bonds of the topology share an atom, so there are no bond angles")
    return _largest_deviation(traj, reference, partial(_bond_angles, triplets=triplets), len(triplets), None)


def compute_principal_axes(
    traj: md.Trajectory,
    masses: Any = None,
    molecules: Sequence[ArrayLike] | None = None,
    reference: Any = None,
) -> NDArray[np.float64]:
    """Principal axes u_k of every molecule in every frame, with signs continuous in time.

    The reference body (centre, eigenvalues lambda_k and body coordinates x_ik of A, eq. (2.10) and
    (2.15) of [1]_, as :meth:`RigidBody.from_sites` orders and signs them) is built from the reference
    geometry, by default frame 0.  In each frame its axes are rotated onto the stored sites by the
    mass-weighted least-squares (Kabsch) rotation Q, ``u_k(t) = Q(t) u_k(ref)``
    (:meth:`RigidBodySet.project_site_state`).  Unlike per-frame eigenvectors, whose signs and (for
    degenerate moments) directions are arbitrary, these axes follow the molecule continuously and
    form a right-handed orthonormal set in every frame.

    Parameters
    ----------
    traj : mdtraj.Trajectory
    masses : array_like, optional
        Site masses in dalton, one per atom or one per molecule site (see :mod:`omm_axes.analysis`); element
        masses by default.  The masses decide the principal axes of bodies without symmetry.
    molecules : list of array_like of int, optional
        Atom indices of each molecule (at least 2 atoms each); one molecule per residue by default.
    reference : None, mdtraj.Trajectory or array_like, optional
        Reference geometry as in :func:`compute_geometry_deviation`; frame 0 by default.

    Returns
    -------
    axes : ndarray, shape=(n_frames, n_molecules, 3, 3), dtype=float64
        ``axes[t, m, k]`` is u_k of molecule m in frame t (unit vectors, rows, decreasing lambda_k).
        For a planar molecule u_3 = u_1 x u_2 is the plane normal; for a linear one only u_1 has a
        meaning.

    Raises
    ------
    ValueError
        If the topology has no residues (and no ``molecules`` are given) or a molecule has fewer than 2
        atoms.

    References
    ----------
    .. [1] Perram & Petersen (1988), eqs. (2.10), (2.14)-(2.15); Kabsch (1976).
    """
    return _principal_axes(traj, masses, molecules, reference)[0]


def compute_rigid_fit_residual(
    traj: md.Trajectory,
    masses: Any = None,
    molecules: Sequence[ArrayLike] | None = None,
    reference: Any = None,
) -> NDArray[np.float64]:
    """Distance of the stored sites from the best rigid placement of the reference body, per frame.

    For each molecule the reference body is placed at the frame's centre of mass with the Kabsch
    rotation Q that minimises ``sum_i m_i |r_i - R - Q x_i|^2``; the residual is the mass-weighted
    root-mean-square ``sqrt(sum_i m_i |r_i - R - Q x_i|^2 / sum_i m_i)``.  It is zero exactly when the
    molecule is a rigid copy of the reference, and unlike the site-site distances it is a single
    number per molecule in units of length.  For a molecule uniformly scaled by ``1 + s`` it is
    ``|s| R_g``, with R_g the mass-weighted radius of gyration of the reference. Massless (virtual)
    sites take no part in the fit; the largest distance of one from its place in the fitted body is
    a second term, and a molecule's residual is the larger of the two, so a virtual site off its
    definition shows at its full distance.

    Parameters
    ----------
    traj, masses, molecules, reference
        As in :func:`compute_principal_axes`.

    Returns
    -------
    residual : ndarray, shape=(n_frames,), dtype=float64
        Maximum over molecules of the RMS residual (or of a virtual site's distance), nm.
    """
    layout, bodies = _rigid_setup(traj, masses, molecules, reference)
    residual = np.empty(traj.n_frames)
    massless = bodies.site_masses == 0
    for frame, positions, centers, axes in _fitted_frames(traj, layout, bodies):
        misfit = positions - bodies.site_positions(centers, axes)
        distance2 = np.einsum("sd,sd->s", misfit, misfit)
        squared = np.add.reduceat(bodies.site_masses * distance2, layout.site_start)
        residual[frame] = np.sqrt(squared / bodies.masses).max()
        if massless.any():
            residual[frame] = max(residual[frame], float(np.sqrt(distance2[massless].max())))
    return residual


def compute_axis_orthonormality(
    traj: md.Trajectory,
    masses: Any = None,
    molecules: Sequence[ArrayLike] | None = None,
    reference: Any = None,
) -> NDArray[np.float64]:
    """How far the axes implied by the stored sites are from orthonormal, per frame.

    Axes recomputed from each frame by an eigen-decomposition, or fitted by a rotation, are
    orthonormal by construction and show nothing.  Here the axes are instead obtained by inverting
    r_i = R + sum_k x_ik u_k (eq. (2.14) of [1]_) for the u_k by mass-weighted least squares, with the
    reference body coordinates x_ik held fixed:

        u_k = sum_i m_i x_ik (r_i - R) / lambda_k        (lambda_k = sum_i m_i x_ik^2, eq. (2.15))

    for the dynamical axes (lambda_k > 0).  For a rigid copy of the reference these are exactly the
    molecule's orthonormal principal axes; a distorted geometry gives axes that are stretched and
    skewed.  The measure is ``max |u_i.u_j - delta_ij|`` over the pairs of dynamical axes (i = j
    included), which is what an integrator that carries the u_k as its variables (and the paper's
    correction step) controls.  For a molecule uniformly scaled by ``1 + s`` it is ``(1 + s)^2 - 1``.

    Parameters
    ----------
    traj, masses, molecules, reference
        As in :func:`compute_principal_axes`.

    Returns
    -------
    deviation : ndarray, shape=(n_frames,), dtype=float64
        Maximum over molecules, dimensionless.

    References
    ----------
    .. [1] Perram & Petersen (1988), eqs. (2.14)-(2.15).
    """
    layout, bodies = _rigid_setup(traj, masses, molecules, reference)
    site_masses = bodies.site_masses[None, :, None]
    weighted_coordinates = bodies.site_masses[:, None] * bodies.body_coordinates
    lambdas = np.where(bodies.dynamical, bodies.lambdas, 1.0)
    deviation = np.empty(traj.n_frames)
    for frames in _frame_chunks(traj.n_frames, 3 * layout.n_sites):
        positions = _whole_positions(traj, layout, frames)
        centers = _molecule_sum(site_masses * positions, layout) / bodies.masses[None, :, None]
        relative = positions - centers[:, layout.site_molecule]
        moments = _molecule_sum(weighted_coordinates[None, :, :, None] * relative[:, :, None, :], layout)
        axes = moments / lambdas[None, :, :, None]
        n_frames = axes.shape[0]
        per_body = constraint_deviation(axes.reshape(-1, 3, 3), np.tile(bodies.dynamical, (n_frames, 1)))
        deviation[frames] = per_body.reshape(n_frames, -1).max(axis=1)
    return deviation
