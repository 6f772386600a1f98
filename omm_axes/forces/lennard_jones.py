"""Force backends: the :class:`ForceBackend` protocol, a NumPy Lennard-Jones backend and adapters.

Every backend maps site positions to a potential energy and site forces::

    energy, forces = backend.compute(positions)   # (n_sites, 3) nm -> kJ/mol, (n_sites, 3) kJ/mol/nm

The integrators only ever see this one method, so OpenMM Contexts, the NumPy
:class:`LennardJonesForces` and any user callable are interchangeable. A backend may also
offer ``compute_forces(positions)``, the forces alone, where leaving out the energy saves
work (OpenMM computes energies only on request); :func:`forces_only` uses it when present.

This module does not import OpenMM; quantities from :mod:`openmm.unit` are converted at the
constructors through :mod:`omm_axes.units`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from omm_axes.forces.backend import check_positions
from omm_axes.units import to_md, to_md_array

__all__ = ["LennardJonesForces"]

# Relative slack on the k-d tree search radius: the tree measures distances between wrapped
# coordinates, the exact cutoff test is then done on the float64 displacements of the original
# positions, so a pair sitting on the cutoff up to round-off is never lost.
_SEARCH_SLACK = 1.0e-9


def _fmt_pair(a: float, b: float) -> tuple[str, str]:
    """Format two lengths with three decimals, or more if three would make them look equal."""
    for digits in range(3, 16):
        sa, sb = f"{a:.{digits}f}", f"{b:.{digits}f}"
        if sa != sb:
            return sa, sb
    return repr(a), repr(b)


def _molecule_index(molecule_index: ArrayLike | None) -> NDArray[np.int64] | None:
    if molecule_index is None:
        return None
    molecules = np.asarray(molecule_index)
    if molecules.ndim != 1:
        raise ValueError(f"molecule_index must be a 1-d array of ints (n_sites,), got shape {molecules.shape}")
    integral = np.issubdtype(molecules.dtype, np.integer) or molecules.size == 0
    if not integral and np.issubdtype(molecules.dtype, np.floating):
        integral = bool(np.all(molecules == np.round(molecules)))
    if not integral:
        raise ValueError(f"molecule_index must contain integers, got dtype {molecules.dtype}")
    return molecules.astype(np.int64)


def _per_site_parameters(
    sigma: ArrayLike, epsilon: ArrayLike, molecules: NDArray[np.int64] | None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per-site sigma (nm) and epsilon (kJ/mol), broadcasting scalars to the number of sites."""
    sigma = to_md_array(sigma, "length", "sigma")
    epsilon = to_md_array(epsilon, "energy", "epsilon")
    n_sites = None
    for name, array in (("sigma", sigma), ("epsilon", epsilon)):
        if array.ndim > 1:
            raise ValueError(f"{name} must be a scalar or a 1-d per-site array, got shape {array.shape}")
        if array.ndim == 1:
            if n_sites is not None and array.size != n_sites:
                raise ValueError(f"sigma has {n_sites} sites but epsilon has {array.size}; give one value per site")
            n_sites = array.size
    if molecules is not None:
        if n_sites is not None and molecules.size != n_sites:
            raise ValueError(
                f"molecule_index has {molecules.size} entries but sigma/epsilon have {n_sites}; give one per site"
            )
        n_sites = molecules.size
    if n_sites is None:
        raise ValueError(
            "cannot tell the number of sites: sigma and epsilon are scalars and molecule_index is None; "
            "pass per-site arrays or molecule_index"
        )
    sigma = np.broadcast_to(sigma, (n_sites,)).astype(np.float64)
    epsilon = np.broadcast_to(epsilon, (n_sites,)).astype(np.float64)
    for name, array in (("sigma", sigma), ("epsilon", epsilon)):
        bad = np.flatnonzero(~np.isfinite(array))
        if bad.size:
            raise ValueError(f"{name} must be finite, got {array[bad[0]]} at site {bad[0]}")
        negative = np.flatnonzero(array < 0)
        if negative.size:
            raise ValueError(f"{name} must be >= 0, got {array[negative[0]]} at site {negative[0]}")
    return sigma, epsilon


def _orthorhombic_box(box: ArrayLike) -> NDArray[np.float64]:
    """Box edge lengths (3,) in nm from a scalar, three lengths or diagonal box vectors."""
    if isinstance(box, list | tuple):
        # System.getDefaultPeriodicBoxVectors() gives a list of three Vec3 Quantities.
        box = [to_md_array(vector, "length", "box") for vector in box]
    box = to_md_array(box, "length", "box")
    if box.shape == (3, 3):
        if np.any(box - np.diag(np.diag(box))):
            raise ValueError("box vectors must be orthorhombic (a diagonal 3x3 matrix); triclinic is not supported")
        box = np.diag(box).copy()
    elif box.ndim == 0:
        box = np.full(3, float(box))
    if box.shape != (3,):
        raise ValueError(f"box must be a scalar, 3 edge lengths or diagonal (3, 3) box vectors, got shape {box.shape}")
    if not np.isfinite(box).all() or (box <= 0).any():
        raise ValueError(f"box edge lengths must be positive and finite, got {box.tolist()} nm")
    return box


def _exclusion_keys(exclusions: ArrayLike | None, n_sites: int) -> NDArray[np.int64]:
    """Sorted unique keys ``min(i, j) * n_sites + max(i, j)`` of the listed excluded pairs."""
    if exclusions is None:
        return np.empty(0, dtype=np.int64)
    pairs = np.asarray(exclusions)
    if pairs.size == 0:
        return np.empty(0, dtype=np.int64)
    if pairs.ndim != 2 or pairs.shape[1] != 2:
        raise ValueError(f"exclusions must have shape (n_pairs, 2), got {pairs.shape}")
    if not np.issubdtype(pairs.dtype, np.integer):
        raise ValueError(f"exclusions must contain integer site indices, got dtype {pairs.dtype}")
    pairs = pairs.astype(np.int64)
    if pairs.min() < 0 or pairs.max() >= n_sites:
        raise ValueError(f"exclusions contain site indices outside [0, {n_sites}); indices are 0-based")
    self_pairs = np.flatnonzero(pairs[:, 0] == pairs[:, 1])
    if self_pairs.size:
        raise ValueError(f"exclusions row {self_pairs[0]} pairs a site with itself ({pairs[self_pairs[0]].tolist()})")
    return np.unique(pairs.min(axis=1) * n_sites + pairs.max(axis=1))


class LennardJonesForces:
    """Periodic Lennard-Jones sites with Lorentz-Berthelot mixing, a cutoff and an optional switch.

    The pair potential is ``phi(r) = 4 eps_ij ((sigma_ij / r)**12 - (sigma_ij / r)**6) S(r)`` for
    ``r < cutoff`` and zero beyond, with ``sigma_ij = (sigma_i + sigma_j) / 2``,
    ``eps_ij = sqrt(eps_i eps_j)``.  Without a switch ``S = 1`` (the energy is truncated, not
    shifted).  With ``switch_distance`` r_s, ``S = 1 - 10 x**3 + 15 x**4 - 6 x**5`` with
    ``x = (r - r_s) / (cutoff - r_s)`` for ``r_s < r < cutoff``, and the forces are the exact
    negative gradient of the switched energy.  This is OpenMM's ``NonbondedForce`` with
    ``CutoffPeriodic``, ``setUseSwitchingFunction(True)``, zero charges and
    ``setUseDispersionCorrection(False)``; the long-range dispersion correction is a constant
    for a fixed volume and does not change forces, so it is left out.

    Two summation modes:

    * ``image_sum=False`` (default, like OpenMM): minimum image; needs
      ``cutoff <= min(box) / 2``.  Excluded pairs never interact.
    * ``image_sum=True``: the full lattice sum
      ``E = 1/2 sum_i sum_j sum_n' phi(|r_i - r_j + n L|)`` over all integer shift vectors n,
      where the prime drops only the terms with ``n = 0`` and ``i == j`` or (i, j) excluded.
      Any cutoff works, also one larger than the box: sites see periodic images of other
      molecules, of their own molecule (n != 0) and of themselves (a constant energy, zero
      force).  ``n = 0`` refers to the positions as passed, so molecules must be whole
      (not wrapped site by site) for the intramolecular exclusions to hit the right image.
      For ``cutoff < min(box) / 2`` both modes give the same result.

    Parameters
    ----------
    sigma : float or array_like, shape=(n_sites,)
        LJ diameters in nm (or an openmm.unit length); a scalar applies to every site.
    epsilon : float or array_like, shape=(n_sites,)
        LJ well depths in kJ/mol (or an openmm.unit energy); a scalar applies to every site.
    box : float or array_like, shape=(3,) or (3, 3)
        Orthorhombic box edge lengths in nm; a scalar for a cube, or diagonal box vectors.
    cutoff : float
        Cutoff distance in nm; pairs with ``r >= cutoff`` do not interact.
    molecule_index : array_like of int, shape=(n_sites,), optional
        Molecule of each site; all pairs within one molecule are excluded.  Also fixes
        ``n_sites`` when ``sigma`` and ``epsilon`` are scalars.
    exclusions : array_like of int, shape=(n_pairs, 2), optional
        Further excluded site pairs (order within a pair does not matter).
    switch_distance : float, optional
        Distance in nm where the switch starts, ``0 < switch_distance < cutoff``.
    image_sum : bool
        Sum over all periodic images within the cutoff instead of the minimum image.

    Notes
    -----
    Pairs are found with :class:`scipy.spatial.cKDTree` (periodic tree for the minimum image,
    one non-periodic query against the needed image points for ``image_sum``), so the cost is
    O(n_sites) per call for a fixed density and cutoff.  Displacements are recomputed in
    float64 from the original (unwrapped) positions.

    Examples
    --------
    >>> import numpy as np
    >>> lj = LennardJonesForces(0.3930, 0.4656, box=3.0, cutoff=1.0, switch_distance=0.9,
    ...                         molecule_index=[0, 0, 1, 1])
    >>> energy, forces = lj.compute(np.array([[0, 0, 0], [0.15, 0, 0], [0.5, 0, 0], [0.65, 0, 0]]))
    >>> forces.shape
    (4, 3)
    """

    def __init__(
        self,
        sigma: ArrayLike,
        epsilon: ArrayLike,
        box: ArrayLike,
        cutoff: float,
        *,
        molecule_index: ArrayLike | None = None,
        exclusions: ArrayLike | None = None,
        switch_distance: float | None = None,
        image_sum: bool = False,
    ) -> None:
        molecules = _molecule_index(molecule_index)
        sigma, epsilon = _per_site_parameters(sigma, epsilon, molecules)
        n_sites = sigma.size
        box = _orthorhombic_box(box)
        cutoff = to_md(cutoff, "length", "cutoff")
        if cutoff <= 0:
            raise ValueError(f"cutoff must be positive, got {cutoff} nm")
        if switch_distance is not None:
            switch_distance = to_md(switch_distance, "length", "switch_distance")
            if not 0 < switch_distance < cutoff:
                raise ValueError(
                    f"switch_distance must lie in (0, cutoff) = (0, {cutoff}) nm, got {switch_distance} nm; "
                    "pass switch_distance=None for a plain truncation"
                )
        image_sum = bool(image_sum)
        half_box = 0.5 * float(box.min())
        if not image_sum and cutoff > half_box:
            c, h = _fmt_pair(cutoff, half_box)
            raise ValueError(
                f"cutoff {c} nm exceeds half the smallest box edge ({h} nm); use a cutoff <= {h} nm or image_sum=True"
            )
        excluded_keys = _exclusion_keys(exclusions, n_sites)

        self._n_sites = int(n_sites)
        self._sigma = sigma
        self._epsilon = epsilon
        self._half_sigma = 0.5 * sigma
        self._sqrt_epsilon = np.sqrt(epsilon)
        self._four_sqrt_epsilon = 4.0 * self._sqrt_epsilon
        self._molecules = molecules
        self._excluded_keys = excluded_keys
        self._box = box
        self._inverse_box = 1.0 / box
        self._cutoff = float(cutoff)
        self._switch_distance = switch_distance
        self._image_sum = image_sum
        self._search_radius = self._cutoff * (1.0 + _SEARCH_SLACK)
        self._shifts = self._half_space_shifts() if image_sum else np.zeros((0, 3), dtype=np.int64)
        for array in (self._sigma, self._epsilon, self._box, self._molecules, self._excluded_keys):
            if array is not None:
                array.setflags(write=False)

    # ----------------------------------------------------------------- read-only attributes
    @property
    def n_sites(self) -> int:
        """Number of sites."""
        return self._n_sites

    @property
    def box(self) -> NDArray[np.float64]:
        """Box edge lengths, shape=(3,), dtype=float64, nm (read-only)."""
        return self._box

    @property
    def cutoff(self) -> float:
        """Cutoff distance in nm."""
        return self._cutoff

    @property
    def switch_distance(self) -> float | None:
        """Switching distance in nm, or ``None`` for a plain truncation."""
        return self._switch_distance

    @property
    def image_sum(self) -> bool:
        """Whether all periodic images within the cutoff are summed (else minimum image)."""
        return self._image_sum

    @property
    def sigma(self) -> NDArray[np.float64]:
        """Per-site sigma, shape=(n_sites,), dtype=float64, nm (read-only)."""
        return self._sigma

    @property
    def epsilon(self) -> NDArray[np.float64]:
        """Per-site epsilon, shape=(n_sites,), dtype=float64, kJ/mol (read-only)."""
        return self._epsilon

    def __repr__(self) -> str:
        return (
            f"LennardJonesForces(n_sites={self._n_sites}, box={self._box.tolist()}, cutoff={self._cutoff}, "
            f"switch_distance={self._switch_distance}, image_sum={self._image_sum})"
        )

    # ----------------------------------------------------------------- pair search
    def _half_space_shifts(self) -> NDArray[np.int64]:
        """Nonzero integer shifts n, one of each pair {n, -n}, whose images can come within the cutoff.

        With both sites wrapped into [0, L) each displacement component lies in (-L, L), so a
        shift n can only matter if the distance from the origin to the cell
        ``prod_c (n_c L_c - L_c, n_c L_c + L_c)`` is below the cutoff.
        """
        n_max = np.floor(self._search_radius / self._box).astype(np.int64) + 1
        axes = [np.arange(-m, m + 1) for m in n_max]
        shifts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        gap = np.maximum(np.abs(shifts) - 1, 0) * self._box
        reachable = np.einsum("ij,ij->i", gap, gap) < self._search_radius**2
        positive = (shifts[:, 0] > 0) | ((shifts[:, 0] == 0) & (shifts[:, 1] > 0))
        positive |= (shifts[:, 0] == 0) & (shifts[:, 1] == 0) & (shifts[:, 2] > 0)
        return shifts[reachable & positive]

    def _is_excluded(self, i: NDArray[np.int64], j: NDArray[np.int64]) -> NDArray[np.bool_]:
        """Whether each pair (i[k], j[k]), i != j, is excluded (same molecule or listed)."""
        excluded = np.zeros(i.shape, dtype=bool)
        if self._molecules is not None:
            excluded |= self._molecules[i] == self._molecules[j]
        keys_table = self._excluded_keys
        if keys_table.size:
            keys = np.minimum(i, j) * self._n_sites + np.maximum(i, j)
            slot = np.minimum(np.searchsorted(keys_table, keys), keys_table.size - 1)
            excluded |= keys_table[slot] == keys
        return excluded

    def _wrap(self, positions: NDArray[np.float64]) -> NDArray[np.float64]:
        """Positions folded into [0, L) as cKDTree's boxsize requires."""
        wrapped = np.mod(positions, self._box)
        # np.mod of a tiny negative number rounds up to exactly L, which the periodic tree rejects.
        wrapped[wrapped >= self._box] = 0.0
        return wrapped

    def _minimum_image_terms(self, positions: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray]:
        box = self._box
        # An unbalanced tree builds in half the time and, for the uniform fluids met here, queries faster.
        tree = cKDTree(self._wrap(positions), boxsize=box, balanced_tree=False, compact_nodes=False)
        pairs = tree.query_pairs(self._search_radius, output_type="ndarray")
        i = pairs[:, 0].astype(np.int64, copy=False)
        j = pairs[:, 1].astype(np.int64, copy=False)
        excluded = self._is_excluded(i, j)
        if excluded.any():
            i, j = i[~excluded], j[~excluded]
        displacement = np.take(positions, i, axis=0)
        displacement -= np.take(positions, j, axis=0)
        image = np.rint(displacement * self._inverse_box)
        image *= box
        displacement -= image
        return i, j, displacement

    def _image_sum_terms(self, positions: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray]:
        box, radius = self._box, self._search_radius
        wrapped = self._wrap(positions)
        # Integer cell offset of each site: wrapped = positions + offset * box exactly in integers.
        offset = np.rint((wrapped - positions) / box)
        tree = cKDTree(wrapped, balanced_tree=False, compact_nodes=False)

        # n = 0 among the wrapped sites: unordered pairs i < j.
        pairs = tree.query_pairs(radius, output_type="ndarray")
        i0 = pairs[:, 0].astype(np.int64, copy=False)
        j0 = pairs[:, 1].astype(np.int64, copy=False)
        shift0 = np.zeros((i0.size, 3))

        # n in one half space: all ordered (i, image of j), including i == j.  Together with the
        # n = 0 pairs this visits each term of the ordered lattice sum once per {(i, j, n), (j, i, -n)}.
        i_list, j_list, shift_list = [i0], [j0], [shift0]
        if self._shifts.size:
            images = wrapped[None, :, :] + (self._shifts * box)[:, None, :]
            near = np.all((images > -radius) & (images < box + radius), axis=2)
            shift_index, site_index = np.nonzero(near)
            if site_index.size:
                image_tree = cKDTree(images[shift_index, site_index], balanced_tree=False, compact_nodes=False)
                found = tree.sparse_distance_matrix(image_tree, radius, output_type="ndarray")
                k = found["j"].astype(np.int64, copy=False)
                i_list.append(found["i"].astype(np.int64, copy=False))
                j_list.append(site_index[k])
                shift_list.append(self._shifts[shift_index[k]].astype(np.float64))
        i = np.concatenate(i_list)
        j = np.concatenate(j_list)
        # The tree displacement is wrapped_i - (wrapped_j + n L) = r_i - r_j + m L with
        # m = offset_i - offset_j - n; recompute it from the original positions in float64.
        cell = offset[i] - offset[j] - np.concatenate(shift_list)
        displacement = np.take(positions, i, axis=0)
        displacement -= np.take(positions, j, axis=0)
        displacement += cell * box

        # Exclusions remove only the m = 0 term of a pair (n = 0 in the positions as given).
        candidates = np.flatnonzero(~np.any(cell, axis=1) & (i != j))
        keep = np.ones(i.size, dtype=bool)
        keep[candidates[self._is_excluded(i[candidates], j[candidates])]] = False
        return i[keep], j[keep], displacement[keep]

    def interacting_pairs(
        self, positions: ArrayLike
    ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
        """The pair terms that contribute to the energy, each unordered term once.

        Parameters
        ----------
        positions : array_like, shape=(n_sites, 3)
            Site positions in nm.

        Returns
        -------
        i, j : ndarray, shape=(n_terms,), dtype=int64
            Site indices of each term.  In minimum-image mode ``i < j`` and every pair appears
            at most once; with ``image_sum`` a pair can appear once per image and ``i == j``
            marks a site interacting with its own image.
        displacement : ndarray, shape=(n_terms, 3), dtype=float64
            ``r_i - r_j + n L`` in nm, with ``|displacement| < cutoff``.
        """
        positions = check_positions(positions, self._n_sites)
        i, j, displacement, _ = self._pair_terms(positions)
        return i, j, displacement

    def _pair_terms(self, positions: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """Pair terms within the cutoff: i, j, displacement r_i - r_j + n L (nm) and its square."""
        if self._image_sum:
            i, j, displacement = self._image_sum_terms(positions)
        else:
            i, j, displacement = self._minimum_image_terms(positions)
        r2 = np.einsum("ij,ij->i", displacement, displacement)
        beyond = r2 >= self._cutoff**2
        if beyond.any():
            inside = ~beyond
            i, j, displacement, r2 = i[inside], j[inside], displacement[inside], r2[inside]
        return i, j, displacement, r2

    # ----------------------------------------------------------------- energy and forces
    def compute(self, positions: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
        """Lennard-Jones energy and site forces.

        Parameters
        ----------
        positions : ndarray, shape=(n_sites, 3), dtype=float64
            Site positions in nm (or an openmm.unit quantity); need not be wrapped into the box.

        Returns
        -------
        energy : float
            Potential energy in kJ/mol.
        forces : ndarray, shape=(n_sites, 3), dtype=float64
            Site forces in kJ/mol/nm; they sum to zero.
        """
        positions = check_positions(positions, self._n_sites)
        i, j, displacement, r2 = self._pair_terms(positions)
        n = self._n_sites

        sigma2 = np.take(self._half_sigma, i)
        sigma2 += np.take(self._half_sigma, j)
        sigma2 *= sigma2
        four_eps = np.take(self._four_sqrt_epsilon, i)
        four_eps *= np.take(self._sqrt_epsilon, j)
        inv_r2 = np.reciprocal(r2)
        sr6 = sigma2
        sr6 *= inv_r2
        sr6 **= 3
        sr12 = sr6 * sr6
        pair_energy = sr12 - sr6
        pair_energy *= four_eps
        # -(dphi/dr) / r, so that the force on i is f_over_r * (r_i - r_j + n L).
        f_over_r = sr12
        f_over_r *= 2.0
        f_over_r -= sr6
        f_over_r *= four_eps
        f_over_r *= 6.0
        f_over_r *= inv_r2

        if self._switch_distance is not None:
            r_s, r_c = self._switch_distance, self._cutoff
            switched = np.flatnonzero(r2 > r_s * r_s)
            if switched.size:
                r = np.sqrt(r2[switched])
                x = (r - r_s) / (r_c - r_s)
                s = 1.0 + x * x * x * (-10.0 + x * (15.0 - 6.0 * x))
                ds_dr = x * x * (-30.0 + x * (60.0 - 30.0 * x)) / (r_c - r_s)
                u = pair_energy[switched]
                f_over_r[switched] = f_over_r[switched] * s - u * ds_dr / r
                pair_energy[switched] = u * s

        energy = float(pair_energy.sum())
        pair_force = displacement
        pair_force *= f_over_r[:, None]
        forces = np.empty((n, 3))
        for axis in range(3):
            component = pair_force[:, axis]
            forces[:, axis] = np.bincount(i, component, minlength=n) - np.bincount(j, component, minlength=n)
        return energy, forces
