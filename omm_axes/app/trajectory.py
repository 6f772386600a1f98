"""The trajectory of a run: a DCD file of whole molecules wrapped into the periodic box.

Frame k holds the positions at step k * report_interval (frame 0 is the start, so the DCD has as
many frames as energies.csv has rows), the last frame the final step. Each molecule is shifted by
whole box vectors so that its centre of mass lies in the box [0, L) and the molecule stays whole,
as ``DCDReporter(enforcePeriodicBox=True)`` does: coordinates stay of the size of the box, and the
float32 of the DCD keeps bond lengths to its precision however far the molecules travel.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path
from typing import BinaryIO

import numpy as np
from numpy.typing import NDArray

__all__ = ["TrajectoryWriter", "truncate_dcd", "wrap_molecules"]


def wrap_molecules(
    positions: NDArray[np.float64], site_masses: NDArray[np.float64], molecule_sizes: list[int], box: NDArray
) -> NDArray[np.float64]:
    """Shift each molecule by whole box edges so that its centre of mass lies in [0, L); molecules stay whole.

    Parameters
    ----------
    positions : ndarray, shape=(n_sites, 3), dtype=float64
        Site positions (nm), molecules' sites consecutive, in the order of ``molecule_sizes``.
    site_masses : ndarray, shape=(n_sites,)
        amu.
    molecule_sizes : list of int
        Sites per molecule.
    box : ndarray, shape=(3,)
        Edges of the rectangular box (nm).

    Returns
    -------
    ndarray, shape=(n_sites, 3), dtype=float64
    """
    positions = np.asarray(positions, dtype=float)
    box = np.asarray(box, dtype=float)
    molecule = np.repeat(np.arange(len(molecule_sizes)), molecule_sizes)
    mass = np.bincount(molecule, weights=site_masses)
    moments = np.stack([np.bincount(molecule, weights=site_masses * positions[:, d]) for d in range(3)], axis=1)
    centers = moments / mass[:, None]
    shifts = np.floor(centers / box) * box
    return positions - shifts[molecule]


def _cut(stream: BinaryIO, frames: int, size: int, interval: int) -> None:
    """Cut an open DCD file to ``size`` bytes and set its header to ``frames`` frames (as DCDFile writes it)."""
    stream.truncate(size)
    # The header's frame count and last step, as DCDFile writes them (offsets 8 and 20).
    stream.seek(8)
    stream.write(struct.pack("<i", frames))
    stream.seek(20)
    stream.write(struct.pack("<i", max(frames - 1, 0) * interval))
    stream.flush()


def truncate_dcd(path: Path, frames: int, size: int, interval: int) -> None:
    """Keep the first ``frames`` frames (``size`` bytes) of a DCD file of :class:`TrajectoryWriter`, readable."""
    with open(path, "r+b") as stream:
        _cut(stream, frames, size, interval)


class TrajectoryWriter:
    """A DCD file of wrapped frames, new or continued after ``frames`` frames.

    Parameters
    ----------
    path : Path
    topology : openmm.app.Topology
        With the periodic box.
    timestep : float
        ps.
    interval : int
        Steps between frames.
    site_masses, molecule_sizes, box
        As for :func:`wrap_molecules`.
    keep : tuple of (int, int), optional
        Continue an existing file: ``(frames, size)``, the frames and bytes to keep (the rest,
        written after a checkpoint, is cut off).
    """

    def __init__(
        self,
        path: Path,
        topology,
        timestep: float,
        interval: int,
        site_masses: NDArray[np.float64],
        molecule_sizes: list[int],
        box: NDArray,
        keep: tuple[int, int] | None = None,
    ):
        from openmm.app import DCDFile

        self._wrap = (np.asarray(site_masses, dtype=float), list(molecule_sizes), np.asarray(box, dtype=float))
        if keep is None:
            self.stream: BinaryIO = open(path, "wb")  # closed by close()
            self.dcd = DCDFile(self.stream, topology, timestep, 0, interval)
            return
        frames, size = keep
        if not path.is_file() or path.stat().st_size < size:
            raise ValueError(f"{path} is shorter than at the checkpoint; the folder cannot be resumed")
        self.stream = open(path, "r+b")
        _cut(self.stream, frames, size, interval)
        self.dcd = DCDFile(self.stream, topology, timestep, 0, interval, append=True)

    def write(self, positions: NDArray[np.float64], box: NDArray | None = None) -> None:
        """Append one frame (site positions, nm, unwrapped).

        ``box``: the edges of the rectangular box of this frame (nm), where a barostat changes it;
        by default the box given at construction. Molecules are wrapped into it and it is the frame's
        unit cell in the file.
        """
        masses, sizes, fixed = self._wrap
        edges = fixed if box is None else np.asarray(box, dtype=float)
        from openmm import Vec3

        cell = Vec3(*(float(edge) for edge in edges))  # nm
        self.dcd.writeModel(wrap_molecules(positions, masses, sizes, edges), unitCellDimensions=cell)

    def size(self) -> int:
        """Bytes written so far, all flushed."""
        self.stream.flush()
        return os.fstat(self.stream.fileno()).st_size

    def close(self) -> None:
        self.stream.close()
