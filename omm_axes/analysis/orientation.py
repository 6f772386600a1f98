"""How the molecules rotate: orientational time correlation of the principal axes.

References
----------
.. [1] M. P. Allen and D. J. Tildesley, *Computer Simulation of Liquids*, 2nd ed. (2017), section 8.1:
   time correlation functions.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import mdtraj as md
import numpy as np
from numpy.typing import ArrayLike, NDArray

from omm_axes.analysis._layout import _lag_times, _lagged_sums, _principal_axes

__all__ = ["compute_orientational_autocorrelation"]

#: Legendre polynomials available to :func:`compute_orientational_autocorrelation`.
_LEGENDRE_ORDERS = (1, 2)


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
    times = _lag_times(traj, max_lag, timestep)
    lag = times.size - 1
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
    return times, correlation
