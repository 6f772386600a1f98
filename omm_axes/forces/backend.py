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

from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from omm_axes.units import to_md, to_md_array

__all__ = ["CallableForces", "ForceBackend", "NoForces", "as_force_backend", "forces_only"]


@runtime_checkable
class ForceBackend(Protocol):
    """Anything that turns site positions into a potential energy and site forces."""

    def compute(self, positions: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
        """Potential energy and forces.

        Parameters
        ----------
        positions : ndarray, shape=(n_sites, 3), dtype=float64
            Site positions in nm.

        Returns
        -------
        energy : float
            Potential energy in kJ/mol.
        forces : ndarray, shape=(n_sites, 3), dtype=float64
            Site forces (minus the energy gradient) in kJ/mol/nm.
        """
        ...


def forces_only(backend: ForceBackend, positions: NDArray[np.float64]) -> NDArray[np.float64]:
    """The site forces of ``backend`` at ``positions``, without the energy where it can skip it."""
    compute_forces = getattr(backend, "compute_forces", None)
    return compute_forces(positions) if compute_forces is not None else backend.compute(positions)[1]


def check_positions(positions: Any, n_sites: int | None = None) -> NDArray[np.float64]:
    """``positions`` as a finite float64 (n_sites, 3) array in nm, or a one-line ValueError."""
    positions = to_md_array(positions, "length", "positions")
    if positions.ndim != 2 or positions.shape[1] != 3:
        raise ValueError(f"positions must have shape (n_sites, 3), got {positions.shape}")
    if n_sites is not None and positions.shape[0] != n_sites:
        raise ValueError(f"positions must have shape ({n_sites}, 3) for this backend, got {positions.shape}")
    finite = np.isfinite(positions)
    if not finite.all():
        bad_sites = np.flatnonzero(~finite.all(axis=1))
        raise ValueError(
            f"positions contain NaN or inf at {bad_sites.size} of {positions.shape[0]} sites "
            f"(first bad site index {bad_sites[0]})"
        )
    return positions


class NoForces:
    """The trivial backend: zero energy and zero forces (free rigid bodies).

    Parameters
    ----------
    n_sites : int, optional
        If given, :meth:`compute` checks that positions have ``n_sites`` rows.
    """

    def __init__(self, n_sites: int | None = None) -> None:
        if n_sites is not None and (int(n_sites) != n_sites or n_sites < 0):
            raise ValueError(f"n_sites must be a non-negative integer, got {n_sites!r}")
        self._n_sites = None if n_sites is None else int(n_sites)

    @property
    def n_sites(self) -> int | None:
        """Number of sites checked by :meth:`compute` (``None``: any)."""
        return self._n_sites

    def compute(self, positions: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
        """Return ``(0.0, zeros of shape (n_sites, 3))``; see :meth:`ForceBackend.compute`."""
        positions = check_positions(positions, self._n_sites)
        return 0.0, np.zeros_like(positions)

    def __repr__(self) -> str:
        return "NoForces()" if self._n_sites is None else f"NoForces(n_sites={self._n_sites})"


class CallableForces:
    """Wrap a plain function ``f(positions) -> (energy, forces)`` as a :class:`ForceBackend`.

    The returned energy and forces are checked on every call (a scalar energy, forces of the
    same shape as positions, all finite), so that a broken user function fails loudly at the
    step where it breaks instead of propagating NaN through the integrator.  ``openmm.unit``
    quantities are accepted as return values and converted to kJ/mol and kJ/mol/nm.

    Parameters
    ----------
    function : callable
        ``function(positions)`` with positions an ndarray, shape=(n_sites, 3), dtype=float64, in
        nm, returning ``(energy, forces)``: a float in kJ/mol and an array of shape (n_sites, 3)
        in kJ/mol/nm.
    """

    def __init__(self, function: Callable[[NDArray[np.float64]], tuple[Any, Any]]) -> None:
        if not callable(function):
            raise TypeError(f"CallableForces needs a callable f(positions) -> (energy, forces), got {function!r}")
        self._function = function

    @property
    def function(self) -> Callable[[NDArray[np.float64]], tuple[Any, Any]]:
        """The wrapped callable."""
        return self._function

    def compute(self, positions: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
        """Call the wrapped function and validate its result; see :meth:`ForceBackend.compute`."""
        positions = check_positions(positions)
        name = getattr(self._function, "__name__", type(self._function).__name__)
        result = self._function(positions)
        if not isinstance(result, tuple | list) or len(result) != 2:
            raise ValueError(
                f"force callable {name} must return a tuple (energy, forces), got {type(result).__name__}"
            )
        energy_raw, forces_raw = result
        try:
            energy = to_md(energy_raw, "energy", f"energy returned by {name}")
        except ValueError as exc:
            raise ValueError(f"force callable {name} returned a bad energy: {exc}") from None
        forces = to_md_array(forces_raw, "force", f"forces returned by {name}")
        if forces.shape != positions.shape:
            raise ValueError(
                f"force callable {name} returned forces of shape {forces.shape}, expected {positions.shape} "
                "(one row of kJ/mol/nm per site)"
            )
        if not np.isfinite(forces).all():
            bad = np.flatnonzero(~np.isfinite(forces).all(axis=1))
            raise ValueError(
                f"force callable {name} returned non-finite forces at {bad.size} sites (first bad site index {bad[0]})"
            )
        return energy, forces

    def __repr__(self) -> str:
        return f"CallableForces({self._function!r})"


def as_force_backend(obj: Any) -> ForceBackend:
    """Turn ``obj`` into a :class:`ForceBackend`.

    Parameters
    ----------
    obj : None, backend or callable
        ``None`` gives :class:`NoForces`; an object with a callable ``compute`` method is
        returned unchanged; any other callable is wrapped in :class:`CallableForces`.

    Raises
    ------
    TypeError
        For anything else.
    """
    if obj is None:
        return NoForces()
    if callable(getattr(obj, "compute", None)):
        return obj
    if callable(obj):
        return CallableForces(obj)
    raise TypeError(
        f"cannot use {type(obj).__name__} as a force backend: pass None, an object with "
        "compute(positions) -> (energy, forces), or a callable f(positions) -> (energy, forces)"
    )
