"""Shared machinery of the analysis modules: molecule layout, site masses, boxes and frame chunks.

The molecules' atoms are laid out molecule-major ("ordered sites"), as :class:`RigidBodySet` expects;
every function here takes and returns float64 NumPy arrays in nm, ps and dalton.  Nothing here is
public: the ``compute_*`` functions of :mod:`omm_axes.analysis` document the arguments these
functions check.
"""

from __future__ import annotations

import operator
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import mdtraj as md
import numpy as np
from numpy.typing import ArrayLike, NDArray

from omm_axes.core.rigidbody import RigidBody, RigidBodySet
from omm_axes.units import to_md, to_md_array

# Frames are processed in chunks of about this many sites, so that float64 copies of long
# trajectories of large systems never have to fit in memory at once.
_CHUNK_SITES = 1 << 20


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


def _molecule_layout(traj: md.Trajectory, molecules: Sequence[ArrayLike] | None, min_size: int = 1) -> _Layout:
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
        site = values[layout.order]
        _check_massless(site, layout, lambda s: f"atom {atoms[int(layout.order[s])]} has no element mass")
        return site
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
    if not np.all(np.isfinite(site) & (site >= 0)):
        raise ValueError("masses must be positive and finite (zero for the virtual sites of a molecule)")
    _check_massless(site, layout, lambda s: f"site {s} has mass 0")
    return site


def _check_massless(site: NDArray, layout: _Layout, name: Any) -> None:
    """Massless sites (virtual sites, elements "EP"/None) are accepted as the trailing sites of molecules
    with at least two massive ones: they ride on their molecule's body (RigidBody.with_massless_sites)."""
    bounds = np.append(layout.site_start, layout.n_sites)
    for start, stop in zip(bounds[:-1], bounds[1:], strict=True):
        massive = site[start:stop] > 0
        n_massive = int(massive.sum())
        if n_massive == massive.size:
            continue
        bad = int(start + np.flatnonzero(~massive)[0])
        if n_massive < 2 or massive[n_massive:].any():
            raise ValueError(
                f"{name(bad)} (virtual site or unknown element): massless sites must follow at least two massive "
                "sites of their molecule; pass masses="
            )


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
    bodies = []
    for start, stop in zip(bounds[:-1], bounds[1:], strict=True):
        massive = start + int(np.count_nonzero(site_masses[start:stop] > 0))
        body = RigidBody.from_sites(site_masses[start:massive], reference_sites[start:massive])
        bodies.append(body.with_massless_sites(reference_sites[massive:stop]) if massive < stop else body)
    return RigidBodySet(bodies)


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


def _lag_times(traj: md.Trajectory, max_lag: Any, timestep: Any) -> NDArray[np.float64]:
    """Times (ps) of the lags 0..max_lag frames of a time correlation (``n_frames - 1`` by default)."""
    _check_frames(traj)
    lag = _max_lag(traj.n_frames, max_lag)
    return np.arange(lag + 1, dtype=np.float64) * _timestep(traj, timestep)


def _rigid_setup(
    traj: md.Trajectory, masses: Any, molecules: Sequence[ArrayLike] | None, reference: Any
) -> tuple[_Layout, RigidBodySet]:
    _check_frames(traj)
    layout = _molecule_layout(traj, molecules, min_size=2)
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


def _lagged_sums(series: NDArray, max_lag: int) -> NDArray[np.float64]:
    """sum_{t0} a(t0) a(t0 + lag) along axis 0 for lag = 0..max_lag, by zero-padded FFT."""
    n_frames = series.shape[0]
    size = 1 << int(2 * n_frames - 1).bit_length()
    spectrum = np.fft.rfft(series, n=size, axis=0)
    return np.fft.irfft(spectrum * spectrum.conj(), n=size, axis=0)[: max_lag + 1]
