"""Analysis of rigid-molecule trajectories as ``compute_*`` functions over :class:`mdtraj.Trajectory`.

Every function takes a trajectory in mdtraj's units (nm, ps) and returns plain float64 NumPy arrays,
mostly one value per frame, in the style of :mod:`mdtraj`.  They answer three kinds of question:

* **How rigid are the stored molecules?**  :func:`compute_geometry_deviation` (all intramolecular
  distances), :func:`compute_bond_length_deviation` and :func:`compute_angle_deviation` (the bonds of
  the topology and the angles they form, for comparison with OpenMM's constraint solvers),
  :func:`compute_rigid_fit_residual` (how far the sites are from the best rigid placement of the
  reference body) and :func:`compute_axis_orthonormality` (how far the principal axes that the sites
  imply are from an orthonormal set).
* **How do the molecules rotate?**  :func:`compute_principal_axes` (the u_k of every molecule with a
  sign convention that is continuous in time) and :func:`compute_orientational_autocorrelation`.
* **Structure and transport**: :func:`compute_site_rdf`, :func:`compute_msd` and
  :func:`compute_diffusion_coefficient`.

Molecules
---------
By default every residue of the topology is one rigid molecule (for :mod:`omm_axes.models.propane` boxes a
residue ``PRP`` with atoms C1 C2 C3); pass ``molecules=`` (a list of atom-index arrays) to choose them
yourself.  Site masses come from the topology's elements (mdtraj element masses, 12.011 for every
carbon); for the united-atom propane model pass ``masses=`` -- either one value per atom or, when all
molecules have the same number of atoms, one value per molecule site, e.g. ``[15.035, 14.027, 15.035]``.

Periodic boxes
--------------
OpenMM's ``DCDReporter`` wraps positions into the box by default for periodic systems (it moves whole
molecules, but only molecules that OpenMM knows from constraints and bonded forces; without
constraints every site is wrapped on its own and molecules can come apart).  Whenever the trajectory
carries a unit cell, the functions here therefore rebuild each molecule from the minimum-image vectors
of its atoms to its first atom, and :func:`compute_msd` unwraps the centres of mass from minimum-image
increments between consecutive frames.  Both assume what is true of any sensible trajectory: molecules
are smaller than half the box, and no centre moves half a box between two stored frames.

Time
----
Lags are in ps from ``traj.time``.  A DCD loaded by mdtraj has ``time = 0, 1, 2, ...`` (frame numbers,
not picoseconds), so pass ``timestep=`` (ps between stored frames) for DCD trajectories.

References
----------
.. [1] J. W. Perram and H. G. Petersen, "New rigid body equations of motion for molecular dynamics",
   Molecular Simulation (1988), eqs. (2.10), (2.14)-(2.15).
.. [2] W. Kabsch, Acta Crystallographica A 32, 922 (1976): the least-squares rotation.
.. [3] M. P. Allen and D. J. Tildesley, *Computer Simulation of Liquids*, 2nd ed. (2017), sections 2.7
   and 8.1: time correlation functions, g(r), block averages and the Einstein relation.
.. [4] V. Calandrini et al., "nMoldyn -- interfacing spectroscopic experiments, molecular dynamics
   simulations and models for time correlation functions", JDN 12, 201 (2011): the FFT MSD algorithm.
"""

from __future__ import annotations

import operator
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import mdtraj as md
import numpy as np
from numpy.typing import ArrayLike, NDArray

from omm_axes.core.correction import constraint_deviation
from omm_axes.core.rigidbody import RigidBody, RigidBodySet
from omm_axes.units import to_md, to_md_array

__all__ = [
    "bond_angle_triplets",
    "compute_angle_deviation",
    "compute_axis_orthonormality",
    "compute_bond_length_deviation",
    "compute_diffusion_coefficient",
    "compute_geometry_deviation",
    "compute_msd",
    "compute_orientational_autocorrelation",
    "compute_principal_axes",
    "compute_rigid_fit_residual",
    "compute_site_rdf",
]

# Frames are processed in chunks of about this many sites, so that float64 copies of long
# trajectories of large systems never have to fit in memory at once.
_CHUNK_SITES = 1 << 20
#: Legendre polynomials available to :func:`compute_orientational_autocorrelation`.
_LEGENDRE_ORDERS = (1, 2)


# --------------------------------------------------------------------------------------------------
# Molecules, masses, boxes
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Layout:
    """The molecules' atoms laid out molecule-major ("ordered sites"), as RigidBodySet expects."""

    order: NDArray[np.intp]  # atom index of each ordered site
    site_start: NDArray[np.intp]  # first ordered site of each molecule
    site_molecule: NDArray[np.intp]  # molecule of each ordered site
    sizes: NDArray[np.intp]  # atoms per molecule

    @property
    def n_molecules(self) -> int:
        return int(self.sizes.size)

    @property
    def n_sites(self) -> int:
        return int(self.order.size)


def _layout(traj: md.Trajectory, molecules: Sequence[ArrayLike] | None, min_size: int = 1) -> _Layout:
    if molecules is None:
        topology = traj.topology
        if topology is None or topology.n_residues == 0:
            raise ValueError("the trajectory has no residues to take molecules from; pass molecules= (atom indices)")
        groups = [np.array([atom.index for atom in residue.atoms], dtype=np.intp) for residue in topology.residues]
        groups = [group for group in groups if group.size]
    else:
        if isinstance(molecules, np.ndarray) and molecules.ndim == 1 and molecules.dtype != object:
            raise ValueError("molecules must be a list of atom-index arrays, one per molecule, not one flat array")
        groups = [np.asarray(group).reshape(-1) for group in molecules]
        if not groups:
            raise ValueError("molecules is empty; give one atom-index array per molecule")
        for number, group in enumerate(groups):
            if group.size == 0 or not np.issubdtype(group.dtype, np.integer):
                raise ValueError(f"molecules[{number}] must be a non-empty array of integer atom indices")
        groups = [group.astype(np.intp) for group in groups]
    order = np.concatenate(groups)
    if order.min() < 0 or order.max() >= traj.n_atoms:
        raise ValueError(f"molecule atom indices must lie in 0..{traj.n_atoms - 1}")
    if np.unique(order).size != order.size:
        raise ValueError("an atom belongs to more than one molecule; each atom may appear in one molecule only")
    sizes = np.array([group.size for group in groups], dtype=np.intp)
    small = np.flatnonzero(sizes < min_size)
    if small.size:
        raise ValueError(
            f"molecule {int(small[0])} has {int(sizes[small[0]])} atom(s); orientations need at least "
            f"{min_size} atoms per molecule (pass molecules= to choose the rigid molecules)"
        )
    site_start = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.intp)
    site_molecule = np.repeat(np.arange(sizes.size), sizes)
    return _Layout(order, site_start, site_molecule, sizes)


def _site_masses(traj: md.Trajectory, layout: _Layout, masses: Any) -> NDArray[np.float64]:
    """Masses of the ordered sites (dalton)."""
    if masses is None:
        if traj.topology is None:
            raise ValueError("the trajectory has no topology to take element masses from; pass masses=")
        atoms = list(traj.topology.atoms)
        values = np.array([atom.element.mass if atom.element is not None else 0.0 for atom in atoms])
        missing = np.flatnonzero(~(values[layout.order] > 0))
        if missing.size:
            atom = atoms[int(layout.order[missing[0]])]
            raise ValueError(f"atom {atom} has no element mass (virtual site or unknown element); pass masses=")
        return values[layout.order]
    values = to_md_array(masses, "mass", "masses").reshape(-1)
    if values.size == traj.n_atoms:
        site = values[layout.order]
    elif np.all(layout.sizes == values.size):
        site = np.tile(values, layout.n_molecules)
    else:
        raise ValueError(
            f"masses must have one value per atom ({traj.n_atoms}) or, for molecules of equal size, one per "
            f"molecule site; got {values.size}"
        )
    if not np.all(np.isfinite(site) & (site > 0)):
        raise ValueError("masses must be positive and finite")
    return site


def _box_vectors(traj: md.Trajectory, frames: slice | NDArray) -> NDArray[np.float64] | None:
    """Box vectors (rows a, b, c) of the frames in nm, or None without a unit cell."""
    if traj.unitcell_vectors is None:
        return None
    box = np.asarray(traj.unitcell_vectors[frames], dtype=np.float64)
    volumes = np.linalg.det(box)
    if not np.all(np.isfinite(volumes) & (volumes > 0)):
        raise ValueError("the trajectory's unit cell is degenerate (zero or non-finite volume) in some frame")
    return box


def _minimum_image(vectors: NDArray, box: NDArray | None) -> NDArray[np.float64]:
    """Shift vectors of shape (F, ..., 3) by lattice vectors of their frame's box (F, 3, 3) to |fraction| <= 1/2.

    Rounding the fractional coordinates recovers any vector whose fractional components lie within
    1/2 of zero, which is all that making molecules whole and unwrapping steps needs.
    """
    if box is None:
        return vectors
    flat = vectors.reshape(vectors.shape[0], -1, 3)
    fractional = flat @ np.linalg.inv(box)
    return (flat - np.round(fractional) @ box).reshape(vectors.shape)


def _frame_chunks(n_frames: int, n_sites: int) -> Iterator[slice]:
    step = max(1, _CHUNK_SITES // max(n_sites, 1))
    for start in range(0, n_frames, step):
        yield slice(start, min(start + step, n_frames))


def _whole_positions(traj: md.Trajectory, layout: _Layout, frames: slice) -> NDArray[np.float64]:
    """Ordered-site positions (F, n_sites, 3) in float64 nm, each molecule made whole around its first atom."""
    xyz = np.asarray(traj.xyz[frames][:, layout.order], dtype=np.float64)
    anchor = xyz[:, layout.site_start][:, layout.site_molecule]
    return anchor + _minimum_image(xyz - anchor, _box_vectors(traj, frames))


def _reference_sites(traj: md.Trajectory, layout: _Layout, reference: Any) -> NDArray[np.float64]:
    """The reference geometry as whole ordered-site positions (n_sites, 3), nm."""
    if reference is None:
        return _whole_positions(traj, layout, slice(0, 1))[0]
    if isinstance(reference, md.Trajectory):
        if reference.n_atoms != traj.n_atoms:
            raise ValueError(f"reference has {reference.n_atoms} atoms, the trajectory {traj.n_atoms}")
        return _whole_positions(reference, layout, slice(0, 1))[0]
    geometry = to_md_array(reference, "length", "reference")
    if geometry.shape == (traj.n_atoms, 3):
        sites = geometry[layout.order]
        anchor = sites[layout.site_start][layout.site_molecule]
        box = _box_vectors(traj, slice(0, 1))
        return anchor + _minimum_image((sites - anchor)[None], box)[0]
    if geometry.ndim == 2 and geometry.shape[1] == 3 and np.all(layout.sizes == geometry.shape[0]):
        return np.tile(geometry, (layout.n_molecules, 1))
    raise ValueError(
        f"reference must be a Trajectory, an (n_atoms, 3) = ({traj.n_atoms}, 3) configuration or one molecule's "
        f"(n_sites_in_molecule, 3) geometry; got shape {geometry.shape}"
    )


def _rigid_bodies(reference_sites: NDArray, site_masses: NDArray, layout: _Layout) -> RigidBodySet:
    bounds = np.append(layout.site_start, layout.n_sites)
    return RigidBodySet(
        [
            RigidBody.from_sites(site_masses[start:stop], reference_sites[start:stop])
            for start, stop in zip(bounds[:-1], bounds[1:], strict=True)
        ]
    )


def _molecule_sum(values: NDArray, layout: _Layout) -> NDArray:
    """Sum over the sites of each molecule along axis 1 of (F, n_sites, ...) arrays."""
    return np.add.reduceat(values, layout.site_start, axis=1)


def _check_frames(traj: md.Trajectory) -> None:
    if traj.n_frames == 0:
        raise ValueError("the trajectory has no frames")


def _timestep(traj: md.Trajectory, timestep: Any) -> float:
    """Time between stored frames in ps (0 for a single frame)."""
    if timestep is not None:
        value = to_md(timestep, "time", "timestep")
        if not value > 0:
            raise ValueError(f"timestep must be positive, got {value} ps")
        return value
    if traj.n_frames == 1:
        return 0.0
    steps = np.diff(np.asarray(traj.time, dtype=np.float64))
    step = float(steps[0])
    if not step > 0 or not np.allclose(steps, step, rtol=1e-4, atol=0.0):
        raise ValueError("traj.time is not evenly increasing; pass timestep= (ps between stored frames)")
    return step


def _max_lag(n_frames: int, max_lag: Any) -> int:
    if max_lag is None:
        return n_frames - 1
    try:
        lag = operator.index(max_lag)
    except TypeError:
        raise ValueError(f"max_lag must be an integer number of frames, got {max_lag!r}") from None
    if not 0 <= lag < n_frames:
        raise ValueError(f"max_lag must lie in 0..{n_frames - 1} (frames), got {lag}")
    return lag


# --------------------------------------------------------------------------------------------------
# Rigidity of the stored geometry
# --------------------------------------------------------------------------------------------------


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
    layout = _layout(traj, molecules)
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


def _bond_lengths(traj: md.Trajectory, pairs: NDArray, frames: slice) -> NDArray[np.float64]:
    xyz = np.asarray(traj.xyz[frames], dtype=np.float64)
    vectors = _minimum_image(xyz[:, pairs[:, 1]] - xyz[:, pairs[:, 0]], _box_vectors(traj, frames))
    return np.linalg.norm(vectors, axis=-1)


def _bond_angles(traj: md.Trajectory, triplets: NDArray, frames: slice) -> NDArray[np.float64]:
    xyz = np.asarray(traj.xyz[frames], dtype=np.float64)
    box = _box_vectors(traj, frames)
    first = _minimum_image(xyz[:, triplets[:, 0]] - xyz[:, triplets[:, 1]], box)
    second = _minimum_image(xyz[:, triplets[:, 2]] - xyz[:, triplets[:, 1]], box)
    # atan2 keeps full precision near 0 and pi, where arccos of the cosine does not.
    return np.arctan2(np.linalg.norm(np.cross(first, second), axis=-1), np.einsum("fad,fad->fa", first, second))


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
    if reference is None or isinstance(reference, md.Trajectory):
        source = traj if reference is None else reference
        if source.n_atoms != traj.n_atoms:
            raise ValueError(f"reference has {source.n_atoms} atoms, the trajectory {traj.n_atoms}")
        reference_lengths = _bond_lengths(source, pairs, slice(0, 1))[0]
    else:
        reference_lengths = _frame_values(reference, len(pairs), "reference", "length")
    deviation = np.empty(traj.n_frames)
    for frames in _frame_chunks(traj.n_frames, len(pairs)):
        deviation[frames] = np.abs(_bond_lengths(traj, pairs, frames) - reference_lengths).max(axis=1)
    return deviation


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
    if reference is None or isinstance(reference, md.Trajectory):
        source = traj if reference is None else reference
        if source.n_atoms != traj.n_atoms:
            raise ValueError(f"reference has {source.n_atoms} atoms, the trajectory {traj.n_atoms}")
        reference_angles = _bond_angles(source, triplets, slice(0, 1))[0]
    else:
        reference_angles = _frame_values(reference, len(triplets), "reference", None)
    deviation = np.empty(traj.n_frames)
    for frames in _frame_chunks(traj.n_frames, 2 * len(triplets)):
        deviation[frames] = np.abs(_bond_angles(traj, triplets, frames) - reference_angles).max(axis=1)
    return deviation


# --------------------------------------------------------------------------------------------------
# Principal axes and rigid fits
# --------------------------------------------------------------------------------------------------


def _rigid_setup(
    traj: md.Trajectory, masses: Any, molecules: Sequence[ArrayLike] | None, reference: Any
) -> tuple[_Layout, RigidBodySet]:
    _check_frames(traj)
    layout = _layout(traj, molecules, min_size=2)
    site_masses = _site_masses(traj, layout, masses)
    return layout, _rigid_bodies(_reference_sites(traj, layout, reference), site_masses, layout)


def _fitted_frames(
    traj: md.Trajectory, layout: _Layout, bodies: RigidBodySet
) -> Iterator[tuple[int, NDArray, NDArray, NDArray]]:
    """(frame, whole ordered-site positions, centres, Kabsch axes) for every frame."""
    for frames in _frame_chunks(traj.n_frames, layout.n_sites):
        for offset, positions in enumerate(_whole_positions(traj, layout, frames)):
            centers, axes, _, _ = bodies.project_site_state(positions)
            yield frames.start + offset, positions, centers, axes


def _principal_axes(
    traj: md.Trajectory, masses: Any, molecules: Sequence[ArrayLike] | None, reference: Any
) -> tuple[NDArray[np.float64], RigidBodySet]:
    layout, bodies = _rigid_setup(traj, masses, molecules, reference)
    axes = np.empty((traj.n_frames, layout.n_molecules, 3, 3))
    for frame, _, _, frame_axes in _fitted_frames(traj, layout, bodies):
        axes[frame] = frame_axes
    return axes, bodies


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
        Site masses in dalton, one per atom or one per molecule site (see the module notes); element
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
    ``|s| R_g``, with R_g the mass-weighted radius of gyration of the reference.

    Parameters
    ----------
    traj, masses, molecules, reference
        As in :func:`compute_principal_axes`.

    Returns
    -------
    residual : ndarray, shape=(n_frames,), dtype=float64
        Maximum over molecules of the RMS residual, nm.
    """
    layout, bodies = _rigid_setup(traj, masses, molecules, reference)
    residual = np.empty(traj.n_frames)
    for frame, positions, centers, axes in _fitted_frames(traj, layout, bodies):
        misfit = positions - bodies.site_positions(centers, axes)
        squared = np.add.reduceat(bodies.site_masses * np.einsum("sd,sd->s", misfit, misfit), layout.site_start)
        residual[frame] = np.sqrt(squared / bodies.masses).max()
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


# --------------------------------------------------------------------------------------------------
# Correlation functions
# --------------------------------------------------------------------------------------------------


def _lagged_sums(series: NDArray, max_lag: int) -> NDArray[np.float64]:
    """sum_{t0} a(t0) a(t0 + lag) along axis 0 for lag = 0..max_lag, by zero-padded FFT."""
    n_frames = series.shape[0]
    size = 1 << int(2 * n_frames - 1).bit_length()
    spectrum = np.fft.rfft(series, n=size, axis=0)
    return np.fft.irfft(spectrum * spectrum.conj(), n=size, axis=0)[: max_lag + 1]


def compute_orientational_autocorrelation(
    traj: md.Trajectory,
    axis: int = 0,
    order: int = 1,
    masses: Any = None,
    molecules: Sequence[ArrayLike] | None = None,
    max_lag: int | None = None,
    timestep: Any = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Orientational time correlation C_l(t) = < P_l(u_k(t0) . u_k(t0 + t)) > of a principal axis.

    The average runs over all molecules and all time origins t0 (``n_frames - lag`` of them at each
    lag, so long lags are noisy).  Sums over origins are evaluated by FFT; for l = 2 through the
    tensor products u_a u_b, because <(u(0).u(t))^2> = sum_ab <u_a u_b(0) u_a u_b(t)>.  The axes are
    those of :func:`compute_principal_axes`; C_1 depends on their sign convention being continuous in
    time, C_2 does not.

    Parameters
    ----------
    traj : mdtraj.Trajectory
    axis : {0, 1, 2}, default 0
        Principal axis k (0 is the axis of largest lambda_k, for propane the C1-C3 direction; 2 is the
        normal of a planar molecule).
    order : {1, 2}, default 1
        Legendre order l: P_1(x) = x, P_2(x) = (3 x^2 - 1) / 2.
    masses, molecules
        As in :func:`compute_principal_axes`.
    max_lag : int, optional
        Largest lag in frames; ``n_frames - 1`` by default.
    timestep : float or Quantity, optional
        Time between stored frames, ps; from ``traj.time`` by default (give it for DCD files).

    Returns
    -------
    lags : ndarray, shape=(max_lag + 1,), dtype=float64
        ps.
    correlation : ndarray, shape=(max_lag + 1,), dtype=float64
        C_l at each lag; 1 at lag 0.

    Raises
    ------
    ValueError
        For an axis other than 0, 1, 2 (or other than 0 for linear molecules) or an order other than
        1, 2, besides the errors of :func:`compute_principal_axes`.
    """
    if isinstance(axis, bool) or not isinstance(axis, int | np.integer) or axis not in (0, 1, 2):
        raise ValueError(f"axis must be 0, 1 or 2 (the principal axis u_k), got {axis!r}")
    if isinstance(order, bool) or not isinstance(order, int | np.integer) or order not in _LEGENDRE_ORDERS:
        raise ValueError(f"order must be 1 or 2 (Legendre P_1 or P_2), got {order!r}")
    _check_frames(traj)
    lag = _max_lag(traj.n_frames, max_lag)
    step = _timestep(traj, timestep)
    axes, bodies = _principal_axes(traj, masses, molecules, None)
    if axis > 0 and np.any(bodies.n_axes == 1):
        raise ValueError(f"axis={axis} is undefined for linear molecules, which have only the axis 0")
    vectors = axes[:, :, int(axis), :]
    if order == 2:
        vectors = vectors[..., :, None] * vectors[..., None, :]
    sums = _lagged_sums(vectors.reshape(traj.n_frames, -1), lag).sum(axis=1)
    origins = (traj.n_frames - np.arange(lag + 1)) * vectors.shape[1]
    mean = sums / origins
    correlation = mean if order == 1 else 1.5 * mean - 0.5
    return np.arange(lag + 1) * step, correlation


def _unwrapped_centers(traj: md.Trajectory, masses: Any, molecules: Sequence[ArrayLike] | None) -> NDArray:
    _check_frames(traj)
    layout = _layout(traj, molecules)
    site_masses = _site_masses(traj, layout, masses)
    molecule_masses = np.add.reduceat(site_masses, layout.site_start)
    centers = np.empty((traj.n_frames, layout.n_molecules, 3))
    for frames in _frame_chunks(traj.n_frames, layout.n_sites):
        positions = _whole_positions(traj, layout, frames)
        centers[frames] = _molecule_sum(site_masses[None, :, None] * positions, layout) / molecule_masses[:, None]
    box = _box_vectors(traj, slice(1, None))
    if box is not None and traj.n_frames > 1:
        steps = _minimum_image(np.diff(centers, axis=0), box)
        centers = np.concatenate([centers[:1], centers[0] + np.cumsum(steps, axis=0)])
    return centers


def compute_msd(
    traj: md.Trajectory,
    masses: Any = None,
    molecules: Sequence[ArrayLike] | None = None,
    max_lag: int | None = None,
    timestep: Any = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Mean square displacement of the molecular centres of mass.

    ``MSD(t) = < |R(t0 + t) - R(t0)|^2 >`` over molecules and time origins, by the FFT algorithm of
    [1]_.  With a unit cell the centres are unwrapped first: the displacement between consecutive
    frames is taken as its minimum image, so periodic jumps (from wrapped output) drop out as long as
    no centre moves half a box between stored frames.  The centre of mass of the whole system is not
    removed.

    Parameters
    ----------
    traj : mdtraj.Trajectory
    masses, molecules
        As in :func:`compute_principal_axes`; molecules of one atom are allowed here.
    max_lag : int, optional
        Largest lag in frames; ``n_frames - 1`` by default.
    timestep : float or Quantity, optional
        Time between stored frames, ps; from ``traj.time`` by default (give it for DCD files).

    Returns
    -------
    lags : ndarray, shape=(max_lag + 1,), dtype=float64
        ps.
    msd : ndarray, shape=(max_lag + 1,), dtype=float64
        nm^2.

    References
    ----------
    .. [1] Calandrini et al., JDN 12, 201 (2011), section 4.2.
    """
    _check_frames(traj)
    lag = _max_lag(traj.n_frames, max_lag)
    step = _timestep(traj, timestep)
    centers = _unwrapped_centers(traj, masses, molecules)
    # The MSD does not change under a constant shift; centring keeps the FFT's cancellation small.
    centers = (centers - centers.mean(axis=0)).reshape(traj.n_frames, -1)
    n_frames = traj.n_frames
    lags = np.arange(lag + 1)
    squares = (centers**2).reshape(n_frames, -1, 3).sum(axis=2)
    prefix = np.concatenate([np.zeros((1, squares.shape[1])), np.cumsum(squares, axis=0)])
    # sum over origins of |R(t0)|^2 + |R(t0 + lag)|^2
    square_sums = prefix[n_frames - lags] + prefix[n_frames] - prefix[lags]
    cross_sums = _lagged_sums(centers, lag).reshape(lag + 1, -1, 3).sum(axis=2)
    msd = (square_sums - 2.0 * cross_sums).mean(axis=1) / (n_frames - lags)
    return lags * step, np.maximum(msd, 0.0)


def compute_diffusion_coefficient(
    lags: ArrayLike, msd: ArrayLike, fit_range: tuple[float, float] | None = None
) -> tuple[float, float]:
    """Self-diffusion coefficient from the Einstein relation MSD = 6 D t + c, by a straight-line fit.

    Parameters
    ----------
    lags : array_like, shape=(n_lags,)
        Lag times, ps (from :func:`compute_msd`).
    msd : array_like, shape=(n_lags,)
        Mean square displacements, nm^2.
    fit_range : (float, float), optional
        Lag times (t_min, t_max) in ps, inclusive, to fit.  By default 10% to 50% of the largest lag:
        short lags are ballistic, long ones average over few time origins.

    Returns
    -------
    diffusion : float
        D = slope / 6, nm^2/ps (1 nm^2/ps = 1e-5 m^2/s).
    stderr : float
        Standard error of D from the least-squares fit alone.  Successive MSD values are strongly
        correlated, so this understates the statistical error; compare independent runs or blocks
        for that.

    Raises
    ------
    ValueError
        If the arrays do not match or fewer than 3 lags fall inside the fit range.
    """
    times = np.asarray(lags, dtype=np.float64)
    values = np.asarray(msd, dtype=np.float64)
    if times.ndim != 1 or times.shape != values.shape:
        raise ValueError(f"lags and msd must be 1-D arrays of equal length, got {times.shape} and {values.shape}")
    if fit_range is None:
        longest = float(np.max(times, initial=0.0))
        low, high = 0.1 * longest, 0.5 * longest
    else:
        low, high = (float(value) for value in fit_range)
    inside = (times >= low) & (times <= high) & np.isfinite(times) & np.isfinite(values)
    if np.count_nonzero(inside) < 3:
        raise ValueError(f"need at least 3 MSD points with lags in [{low:g}, {high:g}] ps to fit, got {inside.sum()}")
    t, y = times[inside], values[inside]
    t_offset = t - t.mean()
    spread = float(t_offset @ t_offset)
    slope = float(t_offset @ (y - y.mean())) / spread
    residuals = y - y.mean() - slope * t_offset
    slope_error = np.sqrt(float(residuals @ residuals) / (t.size - 2) / spread)
    return slope / 6.0, float(slope_error) / 6.0


# --------------------------------------------------------------------------------------------------
# Radial distribution function
# --------------------------------------------------------------------------------------------------


def _atom_group(topology: md.Topology | None, spec: Any, n_atoms: int, pairs: Any) -> NDArray[np.intp]:
    if isinstance(spec, str):
        if topology is None:
            raise ValueError(f"pairs={pairs!r} selects atoms by name, but the trajectory has no topology")
        try:
            group = topology.select(spec)
        except Exception as error:  # mdtraj raises several types for a bad selection
            raise ValueError(f"pairs={pairs!r}: bad mdtraj selection {spec!r} ({error})") from None
    else:
        group = np.asarray(spec).reshape(-1)
        if group.size and not np.issubdtype(group.dtype, np.integer):
            raise ValueError(f"pairs={pairs!r}: atom groups must be selection strings or integer indices")
    group = np.asarray(group, dtype=np.intp)
    if group.size == 0:
        raise ValueError(f"pairs={pairs!r}: the selection {spec!r} matches no atoms")
    if group.min() < 0 or group.max() >= n_atoms:
        raise ValueError(f"pairs={pairs!r}: atom indices must lie in 0..{n_atoms - 1}")
    return group


def _site_pairs(traj: md.Trajectory, pairs: Any) -> NDArray[np.intp]:
    """Unique unordered atom pairs (i != j) described by ``pairs``."""
    topology = traj.topology
    if isinstance(pairs, np.ndarray) and pairs.ndim == 2:
        if pairs.shape[1] != 2 or not np.issubdtype(pairs.dtype, np.integer):
            raise ValueError(f"an explicit pairs array must be integer with shape (n_pairs, 2), got {pairs.shape}")
        explicit = pairs.astype(np.intp)
        if explicit.size and (explicit.min() < 0 or explicit.max() >= traj.n_atoms):
            raise ValueError(f"pair atom indices must lie in 0..{traj.n_atoms - 1}")
        first, second = explicit[:, 0], explicit[:, 1]
    else:
        if isinstance(pairs, str):
            names = pairs.split("-")
            if len(names) != 2 or not all(name.strip() for name in names):
                raise ValueError(f"pairs={pairs!r}: expected two atom names joined by '-', such as 'C1-C1'")
            if topology is None:
                raise ValueError(f"pairs={pairs!r} selects atoms by name, but the trajectory has no topology")
            groups = []
            for name in (name.strip() for name in names):
                group = np.array([atom.index for atom in topology.atoms if atom.name == name], dtype=np.intp)
                if group.size == 0:
                    raise ValueError(f"pairs={pairs!r}: no atom is named {name!r}")
                groups.append(group)
        elif isinstance(pairs, Sequence | np.ndarray) and len(pairs) == 2:
            groups = [_atom_group(topology, spec, traj.n_atoms, pairs) for spec in pairs]
        else:
            raise ValueError(
                f"pairs must be 'NAME-NAME', two selection strings or index arrays, or an (n_pairs, 2) array; "
                f"got {pairs!r}"
            )
        first, second = (grid.reshape(-1) for grid in np.meshgrid(groups[0], groups[1], indexing="ij"))
    distinct = first != second
    ordered = np.sort(np.stack([first[distinct], second[distinct]], axis=1), axis=1)
    return np.unique(ordered, axis=0)


def _atom_molecules(traj: md.Trajectory, molecules: Sequence[ArrayLike] | None) -> NDArray[np.intp]:
    """Molecule number of every atom; atoms outside the given molecules are molecules of their own."""
    layout = _layout(traj, molecules)
    labels = layout.n_molecules + np.arange(traj.n_atoms)
    labels[layout.order] = layout.site_molecule
    return labels


def compute_site_rdf(
    traj: md.Trajectory,
    pairs: Any = "C1-C1",
    r_range: tuple[float, float] = (0.0, 1.0),
    n_bins: int = 100,
    exclude_intramolecular: bool = True,
    n_blocks: int = 1,
    molecules: Sequence[ArrayLike] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64] | None]:
    """Site-site radial distribution function g(r), optionally with a block-average error.

    Distances are minimum-image distances (:func:`mdtraj.compute_rdf`), normalised by the number of
    pairs, the shell volumes and the mean inverse box volume, so an uncorrelated (ideal-gas)
    arrangement gives g = 1.  Pairs within one molecule are left out by default, so the bonded peaks
    do not appear and g counts only neighbours on other molecules.  Minimum-image distances cover
    full spheres only up to half the shortest box width; beyond it g falls off (a warning says so).

    Parameters
    ----------
    traj : mdtraj.Trajectory
        Must have a unit cell.
    pairs : str, pair of str or index arrays, or ndarray, default "C1-C1"
        ``"A-B"``: atoms named A with atoms named B (for propane "C1-C1", "C1-C2", ...); a pair of
        mdtraj selection strings or atom-index arrays, e.g. ``("name C1 or name C3", "name C2")``;
        or an integer ndarray of explicit pairs, shape (n_pairs, 2).  Each unordered pair of distinct
        atoms is counted once.
    r_range : (float, float), default (0, 1.0)
        Range of r, nm.
    n_bins : int, default 100
        Number of bins of equal width.
    exclude_intramolecular : bool, default True
        Leave out pairs within one molecule (molecules from residues or ``molecules``).
    n_blocks : int, default 1
        With more than one block the frames are split into ``n_blocks`` contiguous blocks and the
        standard error of the mean of the block g(r) is returned; blocks must be longer than the
        correlation time for this to be a fair error.
    molecules : list of array_like of int, optional
        Atom indices of each molecule, for the exclusion; one molecule per residue by default.

    Returns
    -------
    r : ndarray, shape=(n_bins,), dtype=float64
        Bin centres, nm.
    g_r : ndarray, shape=(n_bins,), dtype=float64
        g(r) of the whole trajectory (the block values combined with their weights).
    g_err : ndarray, shape=(n_bins,), dtype=float64, or None
        Standard error of g over blocks, ``std(g_block, ddof=1) / sqrt(n_blocks)``; None if
        ``n_blocks == 1``.

    Raises
    ------
    ValueError
        For a bad pairs selection, no pairs left after the exclusion, no unit cell, or bad
        ``r_range``, ``n_bins`` or ``n_blocks``.
    """
    _check_frames(traj)
    if traj.unitcell_vectors is None:
        raise ValueError("compute_site_rdf needs a unit cell (traj.unitcell_vectors is None) to normalise g(r)")
    r_min, r_max = (float(value) for value in r_range)
    if not 0.0 <= r_min < r_max:
        raise ValueError(f"r_range must satisfy 0 <= r_min < r_max, got {r_range!r}")
    try:
        n_bins = operator.index(n_bins)
        n_blocks = operator.index(n_blocks)
    except TypeError:
        raise ValueError("n_bins and n_blocks must be integers") from None
    if n_bins < 1:
        raise ValueError(f"n_bins must be at least 1, got {n_bins}")
    if not 1 <= n_blocks <= traj.n_frames:
        raise ValueError(f"n_blocks must lie in 1..n_frames = 1..{traj.n_frames}, got {n_blocks}")
    site_pairs = _site_pairs(traj, pairs)
    if exclude_intramolecular:
        labels = _atom_molecules(traj, molecules)
        site_pairs = site_pairs[labels[site_pairs[:, 0]] != labels[site_pairs[:, 1]]]
    if len(site_pairs) == 0:
        raise ValueError(f"pairs={pairs!r} leaves no atom pairs (after excluding intramolecular pairs)")
    box = _box_vectors(traj, slice(None))
    widths = np.linalg.det(box)[:, None] / np.linalg.norm(np.cross(box[:, [1, 2, 0]], box[:, [2, 0, 1]]), axis=-1)
    if r_max > 0.5 * widths.min():
        warnings.warn(
            f"r_max = {r_max:g} nm exceeds half the smallest box width ({0.5 * widths.min():.4g} nm); "
            "g(r) beyond it is cut off by the minimum-image convention",
            stacklevel=2,
        )
    blocks = np.array_split(np.arange(traj.n_frames), n_blocks)
    block_g = []
    weights = []
    for frames in blocks:
        part = traj[frames]
        radii, g_part = md.compute_rdf(part, site_pairs, r_range=(r_min, r_max), n_bins=n_bins, periodic=True)
        block_g.append(g_part)
        weights.append(np.sum(1.0 / part.unitcell_volumes))
    block_g = np.array(block_g, dtype=np.float64)
    g_r = np.average(block_g, axis=0, weights=np.array(weights))
    g_err = block_g.std(axis=0, ddof=1) / np.sqrt(n_blocks) if n_blocks > 1 else None
    return np.asarray(radii, dtype=np.float64), g_r, g_err
