"""Structure: site-site radial distribution functions with block-average errors.

References
----------
.. [1] M. P. Allen and D. J. Tildesley, *Computer Simulation of Liquids*, 2nd ed. (2017), sections 2.7
   and 8.1: g(r) and block averages.
"""

from __future__ import annotations

import operator
import warnings
from collections.abc import Sequence
from typing import Any

import mdtraj as md
import numpy as np
from numpy.typing import ArrayLike, NDArray

from omm_axes.analysis._layout import _box_vectors, _check_frames, _molecule_layout

__all__ = ["compute_site_rdf"]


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
                raise ValueError(f"pairs={pairs!r}: expected two atom names joined by '-', such as 'O-O'")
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
    layout = _molecule_layout(traj, molecules)
    labels = layout.n_molecules + np.arange(traj.n_atoms)
    labels[layout.order] = layout.site_molecule
    return labels


def compute_site_rdf(
    traj: md.Trajectory,
    pairs: Any,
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
    pairs : str, pair of str or index arrays, or ndarray
        Which sites: ``"A-B"``, atoms named A with atoms named B (``"O-O"``, ``"C1-C2"``); a pair of
        mdtraj selection strings or atom-index arrays, e.g. ``("name C1 or name C3", "name C2")``;
        or an integer ndarray of explicit pairs, shape=(n_pairs, 2).  Each unordered pair of
        distinct atoms is counted once.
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
    box = _box_vectors(traj, slice(None))
    if box is None:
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
    widths = np.linalg.det(box)[:, None] / np.linalg.norm(np.cross(box[:, [1, 2, 0]], box[:, [2, 0, 1]]), axis=-1)
    if r_max > 0.5 * widths.min():
        warnings.warn(
            f"r_max = {r_max:g} nm exceeds half the smallest box width ({0.5 * widths.min():.4g} nm); "
            "g(r) beyond it is cut off by the minimum-image convention",
            stacklevel=2,
        )
    blocks = np.array_split(np.arange(traj.n_frames), n_blocks)
    block_values = []
    weights = []
    for frames in blocks:
        part = traj[frames]
        radii, g_part = md.compute_rdf(part, site_pairs, r_range=(r_min, r_max), n_bins=n_bins, periodic=True)
        block_values.append(g_part)
        weights.append(np.sum(1.0 / part.unitcell_volumes))
    block_g = np.array(block_values, dtype=np.float64)
    g_r = np.average(block_g, axis=0, weights=np.array(weights))
    g_err = block_g.std(axis=0, ddof=1) / np.sqrt(n_blocks) if n_blocks > 1 else None
    return np.asarray(radii, dtype=np.float64), g_r, g_err
