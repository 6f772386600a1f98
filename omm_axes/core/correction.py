"""Removal of constraint drift after each step (Perram & Petersen, section 4), and diagnostics.

After an integration step the axes u_i^o are orthonormal only up to the integrator's
error. The paper's correction writes u_i = u_i^o + sum_k Delta_ik u_k^o with Delta
symmetric (4.1); keeping first order in Delta and in the deviation of u^o from
orthonormality, u_i.u_j = delta_ij gives

    Delta_ij = (delta_ij - u_i^o.u_j^o) / (|u_i^o|^2 + |u_j^o|^2).              (4.2)

The residual is second order in the deviation, so a deviation of 1e-9 is left at
~1e-18, below round-off. For the velocities u_i-dot = u_i-dot^o + sum_k eps_ik u_k (4.3)
with eps symmetric, and u_i.u_j-dot + u_j.u_i-dot = 0 gives

    eps_ij = -(u_i.u_j-dot^o + u_j.u_i-dot^o) / 2                               (4.4)

(the printed (4.4) lost the dots). Exact alternative: the symmetric (Loewdin)
orthonormalization U <- (U U^T)^(-1/2) U (rows u_k), the orthonormal frame closest to U;
(4.1)-(4.2) agree with it to second order in the deviation.

Only dynamical axes are corrected; the non-dynamical ones are then rebuilt from them
(:func:`complete_axes`): u_3 = u_1 x u_2 for planar bodies, a minimally rotated
completion for linear bodies.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Literal, overload

import numpy as np
from numpy.typing import NDArray

from omm_axes.core.vectors import cross, row_dots

__all__ = [
    "CORRECTIONS",
    "PositionCorrection",
    "complete_axes",
    "constraint_deviation",
    "max_constraint_deviation",
    "correct_axes",
    "correct_axes_to_round_off",
    "correct_axes_velocity",
    "orthonormalize_axes",
    "pair_mask",
    "velocity_constraint_deviation",
]


def pair_mask(dynamical: NDArray) -> NDArray:
    """The (n, k, k) mask of pairs of dynamical axes; every function here also accepts it as ``dynamical``."""
    if dynamical.ndim == 3:
        return dynamical
    return dynamical[:, :, None] & dynamical[:, None, :]


@functools.cache
def _identity(size: int) -> NDArray[np.float64]:
    identity = np.eye(size)
    identity.flags.writeable = False
    return identity


def _gram(axes: NDArray) -> NDArray:
    return row_dots(axes, axes)


def constraint_deviation(axes: NDArray, dynamical: NDArray, gram: NDArray | None = None) -> NDArray[np.float64]:
    """max_ij |u_i.u_j - delta_ij| over the dynamical axes of each body, shape (n_bodies,).

    ``gram`` (u_i.u_j, if already computed) saves its recomputation.
    """
    eye = _identity(axes.shape[1])
    deviation = np.abs((_gram(axes) if gram is None else gram) - eye) * pair_mask(dynamical)
    return deviation.max(axis=(1, 2))


def max_constraint_deviation(axes: NDArray, dynamical: NDArray, gram: NDArray | None = None) -> float:
    """The largest |u_i.u_j - delta_ij| over all bodies: ``constraint_deviation(...).max()`` in one reduction."""
    eye = _identity(axes.shape[1])
    return float((np.abs((_gram(axes) if gram is None else gram) - eye) * pair_mask(dynamical)).max(initial=0.0))


def velocity_constraint_deviation(axes: NDArray, axes_velocity: NDArray, dynamical: NDArray) -> NDArray[np.float64]:
    """max_ij |u_i.u_j-dot + u_j.u_i-dot| per body (1/ps), the time derivative of the constraints."""
    mixed = row_dots(axes, axes_velocity)
    return (np.abs(mixed + np.swapaxes(mixed, 1, 2)) * pair_mask(dynamical)).max(axis=(1, 2))


def correct_axes(axes: NDArray, dynamical: NDArray, gram: NDArray | None = None) -> NDArray[np.float64]:
    """Symmetric first-order orthonormalization of the dynamical axes, eqs. (4.1)-(4.2)."""
    gram = _gram(axes) if gram is None else gram
    norms = np.diagonal(gram, axis1=1, axis2=2)
    mask = pair_mask(dynamical)
    total = norms[:, :, None] + norms[:, None, :]
    delta = np.divide(_identity(axes.shape[1]) - gram, total, out=np.zeros_like(gram), where=mask)
    return axes + delta @ axes


#: Deviation below which the repeated paper correction stops (a few units of round-off).
ROUND_OFF_DEVIATION = 1e-15


@overload
def correct_axes_to_round_off(
    axes: NDArray,
    dynamical: NDArray,
    gram: NDArray | None = None,
    max_iterations: int = 4,
    return_deviation: Literal[False] = False,
) -> NDArray[np.float64]: ...


@overload
def correct_axes_to_round_off(
    axes: NDArray,
    dynamical: NDArray,
    gram: NDArray | None = None,
    max_iterations: int = 4,
    *,
    return_deviation: Literal[True],
) -> tuple[NDArray[np.float64], float]: ...


def correct_axes_to_round_off(
    axes: NDArray,
    dynamical: NDArray,
    gram: NDArray | None = None,
    max_iterations: int = 4,
    return_deviation: bool = False,
) -> NDArray[np.float64] | tuple[NDArray[np.float64], float]:
    """(4.1)-(4.2), repeated while the deviation exceeds round-off (at most ``max_iterations`` times).

    One application leaves a residual of second order in the deviation: enough after a smooth
    step (deviation ~1e-9 -> ~1e-18), not after a step across a force discontinuity (e.g. a
    plain cutoff, deviation ~1e-4), where the quadratic convergence needs one or two more.
    With ``return_deviation``, also the largest deviation of the result, measured on the way.
    """
    deviation = math.inf
    for _ in range(max_iterations):
        axes = correct_axes(axes, dynamical, gram)
        gram = _gram(axes)
        deviation = max_constraint_deviation(axes, dynamical, gram)
        if deviation <= ROUND_OFF_DEVIATION:
            break
    return (axes, deviation) if return_deviation else axes


def orthonormalize_axes(axes: NDArray, dynamical: NDArray, gram: NDArray | None = None) -> NDArray[np.float64]:
    """Exact symmetric orthonormalization (U U^T)^(-1/2) U of the dynamical axes."""
    eye = np.eye(axes.shape[1])
    gram = np.where(pair_mask(dynamical), _gram(axes) if gram is None else gram, eye)
    values, vectors = np.linalg.eigh(gram)
    inverse_root = np.einsum("bik,bk,bjk->bij", vectors, 1.0 / np.sqrt(values), vectors)
    return inverse_root @ axes


def correct_axes_velocity(axes: NDArray, axes_velocity: NDArray, dynamical: NDArray) -> NDArray[np.float64]:
    """Make the axis velocities tangent to the constraints, eqs. (4.3)-(4.4); ``axes`` already corrected."""
    mixed = row_dots(axes, axes_velocity)  # [i, j] = u_i . u_j-dot
    epsilon = np.where(pair_mask(dynamical), -0.5 * (mixed + np.swapaxes(mixed, 1, 2)), 0.0)
    return axes_velocity + epsilon @ axes


def _selection(mask: NDArray) -> NDArray | slice | None:
    """Index for the bodies in ``mask``: None if none, a slice if all (no gather), else the mask."""
    if not mask.any():
        return None
    return slice(None) if mask.all() else mask


def complete_axes(
    axes: NDArray, n_axes: NDArray, axes_velocity: NDArray | None = None, in_place: bool = False
) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
    """Rebuild the non-dynamical axes (and their velocities) from the dynamical ones (dim 3).

    Planar bodies: u_3 = u_1 x u_2 and u_3-dot = u_1-dot x u_2 + u_1 x u_2-dot.
    Linear bodies: u_2 is the previous u_2 made orthogonal to u_1 (Gram-Schmidt), u_3 = u_1 x u_2,
    and both turn with the angular velocity omega = u_1 x u_1-dot, perpendicular to u_1.
    Point masses: the identity frame, at rest.

    Parameters
    ----------
    axes : ndarray, shape=(n_bodies, 3, 3)
        Axes with corrected (orthonormal) dynamical rows.
    n_axes : ndarray of int, shape=(n_bodies,)
    axes_velocity : ndarray, shape=(n_bodies, 3, 3), optional

    in_place : bool
        Complete the given arrays instead of copies.

    Returns
    -------
    axes, axes_velocity
        New arrays (the given ones if ``in_place``); ``axes_velocity`` is None if none was given.
    """
    if not in_place:
        axes = axes.copy()
        axes_velocity = None if axes_velocity is None else axes_velocity.copy()
    velocity = axes_velocity
    planar = _selection(n_axes == 2)
    if isinstance(planar, slice):  # all planar: write in place
        cross(axes[:, 0], axes[:, 1], out=axes[:, 2])
        if velocity is not None:
            np.add(cross(velocity[:, 0], axes[:, 1]), cross(axes[:, 0], velocity[:, 1]), out=velocity[:, 2])
    elif planar is not None:
        axes[planar, 2] = cross(axes[planar, 0], axes[planar, 1])
        if velocity is not None:
            velocity[planar, 2] = cross(velocity[planar, 0], axes[planar, 1]) + cross(
                axes[planar, 0], velocity[planar, 1]
            )
    linear = _selection(n_axes == 1)
    if linear is not None:
        u0, u1 = axes[linear, 0], axes[linear, 1]
        u1 = u1 - np.einsum("bd,bd->b", u1, u0)[:, None] * u0
        # Where the old u_2 no longer defines a direction (e.g. a state restored without it),
        # start from the coordinate axis least aligned with u_1.
        lost = ~(np.linalg.norm(u1, axis=1) > 0.5)
        if np.any(lost):
            fallback = np.eye(3)[np.argmin(np.abs(u0[lost]), axis=1)]
            u1[lost] = fallback - np.einsum("bd,bd->b", fallback, u0[lost])[:, None] * u0[lost]
        u1 /= np.linalg.norm(u1, axis=1, keepdims=True)
        axes[linear, 1] = u1
        axes[linear, 2] = cross(u0, u1)
        if velocity is not None:
            omega = cross(u0, velocity[linear, 0])
            velocity[linear, 1] = cross(omega, u1)
            velocity[linear, 2] = cross(omega, axes[linear, 2])
    points = _selection(n_axes == 0)
    if points is not None:
        axes[points] = np.eye(3)
        if velocity is not None:
            velocity[points] = 0.0
    return axes, velocity


#: (axes (n, 3, 3), pair mask (n, 3, 3), Gram matrix u_i.u_j or None) -> corrected axes (n, 3, 3).
PositionCorrection = Callable[[NDArray, NDArray, NDArray | None], NDArray[np.float64]]

#: Position corrections by name; None switches the correction off (for studies of drift).
CORRECTIONS: dict[str | None, PositionCorrection | None] = {
    "paper": correct_axes_to_round_off,
    "exact": orthonormalize_axes,
    None: None,
}
