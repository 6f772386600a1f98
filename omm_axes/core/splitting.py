"""Symplectic, time-reversible splitting integrator in principal-axis coordinates.

A second-order kick-drift-kick scheme with one force evaluation per step, in the style of
Dullweber, Leimkuhler & McLachlan (1997) and the NO_SQUISH integrator of Miller et al.
(2002), written for the axes u_k of Perram & Petersen. The axes are only ever multiplied by
exact rotations, so u_i.u_j = delta_ij holds by construction and the section-4 correction
has nothing left to remove but round-off.

State
-----
Per body: the centre R, the centre momentum P = m R-dot, the axes u_k (rows of ``axes``,
right-handed) and the body-frame angular momentum L_k = u_k.L, where L is the spin angular
momentum about the centre of mass in the space frame. :class:`SplittingState` also carries
the generalized forces at (R, U), so that each step needs one new force evaluation.

Moments of inertia
------------------
With lambda_k = sum_i m_i x_ik^2 (second moments, *not* moments of inertia) the principal
moments are I_k = sum_{j != k} lambda_j (2.13), which :class:`~omm_axes.core.rigidbody.RigidBodySet`
stores as ``moments_of_inertia``. For a 3-D body all three are positive. A planar body is a
3-D body with lambda_3 = 0: I_1 = lambda_2, I_2 = lambda_1, I_3 = lambda_1 + lambda_2, all
positive, and its u_3 = u_1 x u_2 is carried along by the same rotations. A linear body has
I_1 = 0 and I_2 = I_3 = lambda_1; its L has no component along u_1. A point mass has no axes.

Velocities and angular momentum
-------------------------------
A rigid rotation moves every axis as u_k-dot = omega x u_k. The spin angular momentum is
L = sum_i m_i d_i x v_i with d_i = sum_k x_ik u_k and v_i = sum_k x_ik u_k-dot; since the
x_ik are principal coordinates (sum_i m_i x_ij x_ik = lambda_j delta_jk),

    L = sum_k lambda_k u_k x u_k-dot,                                          (1)

which needs only the dynamical axes. Inserting u_k-dot = omega x u_k,
u_k x (omega x u_k) = omega - (u_k.omega) u_k, so L = sum_k lambda_k (omega - omega_k u_k)
with omega_k = u_k.omega, and the body components are

    L_j = u_j.L = omega_j (sum_k lambda_k - lambda_j) = I_j omega_j.           (2)

Conversely omega_j = L_j / I_j (zero along a linear body's axis, where I_1 = 0),
omega = sum_j omega_j u_j and u_k-dot = omega x u_k for every row, the completed ones
included. For velocities that are not tangent to the constraints, (1) is the mass-metric
projection onto rigid motion (it minimises sum_k lambda_k |u_k-dot - omega x u_k|^2).
The kinetic energy is T = |P|^2 / (2 m) + sum_{I_k > 0} L_k^2 / (2 I_k).

Torque
------
The torque about the centre is tau = sum_i (r_i - R) x f_i. With r_i - R = sum_k x_ik u_k
and F_k = sum_i x_ik f_i (3.8),

    tau = sum_k u_k x (sum_i x_ik f_i) = sum_k u_k x F_k.                      (3)

F_k = -dV/du_k (the derivative at fixed centre and other axes), so (3) is the torque of
the potential V(R, U) itself.

Splitting
---------
H = T(P) + T_rot(L) + V(R, U) is split into V, the translation |P|^2/(2m) and the rotor
terms H_k = L_k^2 / (2 I_k); each piece is integrated exactly:

* kick, flow of V for a time t: P += t F_R, L += t tau (space frame, U fixed), i.e.
  L_j += t u_j.tau in the body frame. For a linear body u_1.tau = 0, and L_1 is kept at 0.
* translation: R += t P / m.
* rotor H_k (3-D and planar bodies): the flow rotates the frame about u_k with the fixed
  angular velocity (L_k / I_k) u_k; L is fixed in space, L_k is constant. With (k, i, j)
  cyclic, u_k x u_i = u_j, and the angle phi = t L_k / I_k,

      u_i <- cos(phi) u_i + sin(phi) u_j,   u_j <- -sin(phi) u_i + cos(phi) u_j,
      L_i <- cos(phi) L_i + sin(phi) L_j,   L_j <- -sin(phi) L_i + cos(phi) L_j,

  the second line because L_i = u_i.L with L fixed (Euler's equations L-dot = L x omega
  in the body frame, with omega = (L_k / I_k) e_k).
* linear rotor: H = |L|^2 / (2 lambda_1) with L perpendicular to u_1 is integrated whole:
  the frame turns about the fixed L by the angle t |L| / lambda_1 (Rodrigues' formula),
  and the body components of L do not change.

One step of length h is

    K(h/2) . [translation(h), R_1(h/2) R_2(h/2) R_3(h) R_2(h/2) R_1(h/2)] . K(h/2)

with the second kick using the forces at the new positions (which the next step reuses).
Every factor is the exact flow of a Hamiltonian, hence symplectic; the composition is
symmetric, hence time-reversible (flipping P and L and stepping again retraces the path)
and of second order. Rotations are applied by multiplying the axes with orthogonal
matrices, so orthonormality drifts only by round-off, and |L| is conserved to round-off by
the free rotor flow.

API
---
:func:`initial_state` builds a :class:`SplittingState` from velocities (one force
evaluation); :func:`splitting_step` advances it by one step; :func:`kick`,
:func:`translate`, :func:`rotor_flow`, :func:`principal_axis_rotation` and
:func:`linear_rotor_rotation` are the sub-flows; :func:`angular_momenta_from_velocities` and
:func:`velocities_from_angular_momenta` convert between u_k-dot and L_k; :func:`torques` is (3);
:func:`generalized_forces_from_sites` adapts a site-force callable. All functions are
vectorised over bodies (the body kinds are handled with boolean masks) and use MD units:
nm, ps, dalton, kJ/mol.

References
----------
J. W. Perram and H. G. Petersen, Mol. Phys. 65, 875 (1988), eqs. (2.13)-(2.15), (3.6), (3.8).
A. Dullweber, B. Leimkuhler and R. McLachlan, J. Chem. Phys. 107, 5840 (1997).
T. F. Miller III, M. Eleftheriou, P. Pattnaik, A. Ndirango, D. Newns and G. J. Martyna,
J. Chem. Phys. 116, 8649 (2002).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from omm_axes.core.rigidbody import RigidBodySet
from omm_axes.core.vectors import cross

__all__ = [
    "ROTOR_SEQUENCE",
    "GeneralizedForces",
    "SplittingState",
    "angular_momenta_from_velocities",
    "generalized_forces_from_sites",
    "initial_state",
    "kick",
    "kinetic_energy",
    "linear_rotor_rotation",
    "principal_axis_rotation",
    "reversed_momenta",
    "rotor_flow",
    "space_angular_momenta",
    "splitting_step",
    "state_velocities",
    "torques",
    "translate",
    "velocities_from_angular_momenta",
]

#: (centers (n, 3) nm, axes (n, 3, 3)) -> (F_R (n, 3) kJ/mol/nm, F_k (n, 3, 3) kJ/mol), eq. (3.8).
GeneralizedForces = Callable[[NDArray, NDArray], tuple[NDArray, NDArray]]

#: The free-rotor composition: (axis index, fraction of the step), symmetric about its middle.
#: Lambdas are sorted in decreasing order, so I_1 <= I_2 <= I_3: the slowest rotation (about
#: u_3) takes the full middle step and the fastest the outer half steps; of the two orderings
#: with this structure it usually has the smaller energy error.
ROTOR_SEQUENCE: tuple[tuple[int, float], ...] = ((0, 0.5), (1, 0.5), (2, 1.0), (1, 0.5), (0, 0.5))


@dataclass(frozen=True)
class SplittingState:
    """State of the splitting integrator (arrays in MD units, one row per body).

    Attributes
    ----------
    centers : ndarray, shape=(n_bodies, 3)
        Centres of mass R (nm).
    center_momenta : ndarray, shape=(n_bodies, 3)
        P = m R-dot (dalton nm/ps).
    axes : ndarray, shape=(n_bodies, 3, 3)
        Principal axes u_k as rows, right-handed and orthonormal.
    body_angular_momenta : ndarray, shape=(n_bodies, 3)
        L_k = u_k.L, spin angular momentum in the body frame (dalton nm^2/ps); zero along a
        linear body's axis and for point masses.
    center_forces : ndarray, shape=(n_bodies, 3)
        F_R at (centers, axes) (kJ/mol/nm).
    axis_forces : ndarray, shape=(n_bodies, 3, 3)
        F_k at (centers, axes) (kJ/mol), eq. (3.8).
    """

    centers: NDArray[np.float64]
    center_momenta: NDArray[np.float64]
    axes: NDArray[np.float64]
    body_angular_momenta: NDArray[np.float64]
    center_forces: NDArray[np.float64]
    axis_forces: NDArray[np.float64]


def _rotors(bodies: RigidBodySet) -> NDArray[np.bool_]:
    """Bodies with three positive moments of inertia: 3-D and planar ones."""
    return bodies.n_axes >= 2


def _linear(bodies: RigidBodySet) -> NDArray[np.bool_]:
    return bodies.n_axes == 1


def torques(axes: NDArray, axis_forces: NDArray) -> NDArray[np.float64]:
    """Torque about each centre, tau = sum_k u_k x F_k = sum_i (r_i - R) x f_i (kJ/mol).

    Parameters
    ----------
    axes, axis_forces : ndarray, shape=(n_bodies, 3, 3)
        u_k as rows and F_k (3.8) (kJ/mol); rows of non-dynamical axes have F_k = 0.

    Returns
    -------
    ndarray, shape=(n_bodies, 3)
        Torque in the space frame (kJ/mol, i.e. kJ/mol/nm times nm).
    """
    return cross(axes, axis_forces).sum(axis=1)


def angular_momenta_from_velocities(axes: NDArray, axes_velocity: NDArray, lambdas: NDArray) -> NDArray[np.float64]:
    """Body-frame spin angular momentum L_j = u_j . sum_k lambda_k u_k x u_k-dot, eqs. (1)-(2).

    Parameters
    ----------
    axes, axes_velocity : ndarray, shape=(n_bodies, 3, 3)
        u_k (rows, orthonormal) and u_k-dot (1/ps); only the dynamical rows are used.
    lambdas : ndarray, shape=(n_bodies, 3)
        Second moments lambda_k (dalton nm^2), zero for non-dynamical axes.

    Returns
    -------
    ndarray, shape=(n_bodies, 3)
        L_j (dalton nm^2/ps); I_j omega_j for a rigid rotation, exactly zero along a linear
        body's axis.
    """
    spin = np.einsum("bk,bkd->bd", lambdas, cross(axes, axes_velocity))
    body = np.einsum("bjd,bd->bj", axes, spin)
    body[(lambdas > 0).sum(axis=1) == 1, 0] = 0.0
    return body


def velocities_from_angular_momenta(
    axes: NDArray, body_angular_momenta: NDArray, moments_of_inertia: NDArray
) -> NDArray[np.float64]:
    """Axis velocities u_k-dot = omega x u_k with omega_j = L_j / I_j (zero where I_j = 0).

    Parameters
    ----------
    axes : ndarray, shape=(n_bodies, 3, 3)
        u_k as rows (orthonormal).
    body_angular_momenta : ndarray, shape=(n_bodies, 3)
        L_j (dalton nm^2/ps).
    moments_of_inertia : ndarray, shape=(n_bodies, 3)
        I_j = sum_{k != j} lambda_k (dalton nm^2).

    Returns
    -------
    ndarray, shape=(n_bodies, 3, 3)
        u_k-dot (1/ps) for every row, the completed ones included.
    """
    inertia = moments_of_inertia
    omega_body = np.divide(body_angular_momenta, inertia, out=np.zeros_like(body_angular_momenta), where=inertia > 0)
    omega = np.einsum("bj,bjd->bd", omega_body, axes)
    return cross(omega[:, None, :], axes)


def space_angular_momenta(axes: NDArray, body_angular_momenta: NDArray) -> NDArray[np.float64]:
    """Spin angular momentum in the space frame, L = sum_j L_j u_j, shape (n_bodies, 3) (dalton nm^2/ps)."""
    return np.einsum("bj,bjd->bd", body_angular_momenta, axes)


def principal_axis_rotation(
    axes: NDArray, body_angular_momenta: NDArray, moments_of_inertia: NDArray, axis: int, duration: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Exact flow of H_k = L_k^2 / (2 I_k) for a time ``duration``: rotation about u_k.

    The frame turns about u_k by phi = duration L_k / I_k; with (k, i, j) cyclic,
    u_i <- c u_i + s u_j, u_j <- -s u_i + c u_j, and L_i, L_j transform alike (L is fixed in
    space). Bodies must have I_k > 0 (3-D and planar bodies).

    Parameters
    ----------
    axes : ndarray, shape=(n, 3, 3)
        u_k as rows.
    body_angular_momenta : ndarray, shape=(n, 3)
        L_j (dalton nm^2/ps).
    moments_of_inertia : ndarray, shape=(n, 3)
        I_j (dalton nm^2), all positive.
    axis : {0, 1, 2}
        Index k of the rotation axis.
    duration : float
        Time t (ps); negative runs the flow backwards.

    Returns
    -------
    axes, body_angular_momenta
        New arrays, shapes (n, 3, 3) and (n, 3).
    """
    i, j = (axis + 1) % 3, (axis + 2) % 3
    angle = duration * body_angular_momenta[:, axis] / moments_of_inertia[:, axis]
    # c = 1 - v with v = 2 sin^2(phi/2): adding small increments to u_i, u_j (instead of
    # forming c u_i, whose c is rounded near 1) leaves less round-off in the frame.
    s = np.sin(angle)
    v = 2.0 * np.sin(0.5 * angle) ** 2
    new_axes = axes.copy()
    u_i, u_j = axes[:, i], axes[:, j]
    new_axes[:, i] += s[:, None] * u_j - v[:, None] * u_i
    new_axes[:, j] -= s[:, None] * u_i + v[:, None] * u_j
    momenta = body_angular_momenta.copy()
    l_i, l_j = body_angular_momenta[:, i], body_angular_momenta[:, j]
    momenta[:, i] += s * l_j - v * l_i
    momenta[:, j] -= s * l_i + v * l_j
    return new_axes, momenta


def linear_rotor_rotation(
    axes: NDArray, body_angular_momenta: NDArray, lambdas: NDArray, duration: float
) -> NDArray[np.float64]:
    """Exact free flow of linear bodies: the frame turns about L by duration |L| / lambda_1.

    The body components of L (with L_1 = 0) are constants of this flow, so only the axes
    change.

    Parameters
    ----------
    axes : ndarray, shape=(n, 3, 3)
        u_1 and its completion u_2, u_3 as rows.
    body_angular_momenta : ndarray, shape=(n, 3)
        L_j (dalton nm^2/ps), L_1 = 0.
    lambdas : ndarray, shape=(n,)
        lambda_1 (dalton nm^2), the moment of inertia about any axis perpendicular to u_1.
    duration : float
        Time t (ps).

    Returns
    -------
    ndarray, shape=(n, 3, 3)
        The rotated axes.
    """
    size = np.hypot(body_angular_momenta[:, 1], body_angular_momenta[:, 2])
    moving = size > 0
    a = np.divide(body_angular_momenta[:, 1], size, out=np.zeros_like(size), where=moving)
    b = np.divide(body_angular_momenta[:, 2], size, out=np.zeros_like(size), where=moving)
    angle = duration * size / lambdas
    s = np.sin(angle)
    v = 2.0 * np.sin(0.5 * angle) ** 2
    # In the body frame the rotation about n = (0, a, b) by phi acts on the rows as
    # B^T = I - s [n]_x - v (I - n n^T); only the increment (B^T - I) U is formed.
    increment = np.empty((size.size, 3, 3))
    increment[:, 0, 0] = -v
    increment[:, 0, 1] = s * b
    increment[:, 0, 2] = -s * a
    increment[:, 1, 0] = -s * b
    increment[:, 1, 1] = -v * b * b
    increment[:, 1, 2] = v * a * b
    increment[:, 2, 0] = s * a
    increment[:, 2, 1] = v * a * b
    increment[:, 2, 2] = -v * a * a
    return axes + increment @ axes


def rotor_flow(
    axes: NDArray,
    body_angular_momenta: NDArray,
    bodies: RigidBodySet,
    duration: float,
    sequence: Sequence[tuple[int, float]] = ROTOR_SEQUENCE,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Free-rotor flow for a time ``duration``: the symmetric composition for 3-D and planar bodies, exact for linear.

    Parameters
    ----------
    axes : ndarray, shape=(n_bodies, 3, 3)
    body_angular_momenta : ndarray, shape=(n_bodies, 3)
        L_j (dalton nm^2/ps).
    bodies : RigidBodySet
    duration : float
        Time (ps).
    sequence : sequence of (axis, fraction)
        Rotations about principal axes applied in order, each for ``fraction * duration``;
        must be a palindrome for time reversibility (default :data:`ROTOR_SEQUENCE`).

    Returns
    -------
    axes, body_angular_momenta
        New arrays; point masses are left as they are.
    """
    axes = axes.copy()
    momenta = body_angular_momenta.copy()
    rotors = _rotors(bodies)
    if rotors.any():
        rotor_axes, rotor_momenta = axes[rotors], momenta[rotors]
        inertia = bodies.moments_of_inertia[rotors]
        for axis, fraction in sequence:
            rotor_axes, rotor_momenta = principal_axis_rotation(
                rotor_axes, rotor_momenta, inertia, axis, fraction * duration
            )
        axes[rotors], momenta[rotors] = rotor_axes, rotor_momenta
    linear = _linear(bodies)
    if linear.any():
        axes[linear] = linear_rotor_rotation(axes[linear], momenta[linear], bodies.lambdas[linear, 0], duration)
    return axes, momenta


def translate(centers: NDArray, center_momenta: NDArray, masses: NDArray, duration: float) -> NDArray[np.float64]:
    """Free translation R + duration P / m, shape (n_bodies, 3) (nm)."""
    return centers + duration * center_momenta / masses[:, None]


def kick(
    center_momenta: NDArray,
    body_angular_momenta: NDArray,
    axes: NDArray,
    center_forces: NDArray,
    axis_forces: NDArray,
    bodies: RigidBodySet,
    duration: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Exact flow of the potential for a time ``duration`` at fixed (R, U).

    P += duration F_R and L_j += duration u_j.tau with tau = sum_k u_k x F_k (3); the
    component along a linear body's axis stays zero.

    Returns
    -------
    center_momenta, body_angular_momenta
        New arrays, shapes (n_bodies, 3) and (n_bodies, 3).
    """
    momenta = center_momenta + duration * center_forces
    angular = body_angular_momenta + duration * np.einsum("bjd,bd->bj", axes, torques(axes, axis_forces))
    angular[_linear(bodies), 0] = 0.0
    angular[bodies.n_axes == 0] = 0.0
    return momenta, angular


def splitting_step(
    state: SplittingState,
    generalized_forces: GeneralizedForces,
    bodies: RigidBodySet,
    timestep: float,
    sequence: Sequence[tuple[int, float]] = ROTOR_SEQUENCE,
    rotation: Callable[[NDArray, NDArray, RigidBodySet, float], tuple[NDArray, NDArray]] | None = None,
) -> SplittingState:
    """One step K(h/2) D(h) K(h/2) of the splitting scheme; one call of ``generalized_forces``.

    Parameters
    ----------
    state : SplittingState
        State at time t, with the forces at its positions.
    generalized_forces : callable
        (centers (n, 3) nm, axes (n, 3, 3)) -> (F_R kJ/mol/nm, F_k kJ/mol), eq. (3.8).
    bodies : RigidBodySet
    timestep : float
        h (ps); a negative h steps backwards.
    sequence : sequence of (axis, fraction)
        Free-rotor composition (:data:`ROTOR_SEQUENCE`).
    rotation : callable, optional
        (axes, body angular momenta, bodies, duration) -> (axes, body angular momenta): the free-rotor
        flow in place of the composition, e.g. :func:`omm_axes.core.rotor.exact_rotor_flow`.

    Returns
    -------
    SplittingState
        State at t + h with the forces there.
    """
    half = 0.5 * timestep
    momenta, angular = kick(
        state.center_momenta,
        state.body_angular_momenta,
        state.axes,
        state.center_forces,
        state.axis_forces,
        bodies,
        half,
    )
    centers = translate(state.centers, momenta, bodies.masses, timestep)
    if rotation is None:
        axes, angular = rotor_flow(state.axes, angular, bodies, timestep, sequence)
    else:
        axes, angular = rotation(state.axes, angular, bodies, timestep)
    center_forces, axis_forces = generalized_forces(centers, axes)
    momenta, angular = kick(momenta, angular, axes, center_forces, axis_forces, bodies, half)
    return SplittingState(centers, momenta, axes, angular, center_forces, axis_forces)


def initial_state(
    bodies: RigidBodySet,
    centers: NDArray,
    center_velocities: NDArray,
    axes: NDArray,
    axes_velocity: NDArray,
    generalized_forces: GeneralizedForces,
) -> SplittingState:
    """A :class:`SplittingState` from centres, axes and their velocities; one force evaluation.

    Parameters
    ----------
    bodies : RigidBodySet
    centers, center_velocities : ndarray, shape=(n_bodies, 3)
        R (nm) and R-dot (nm/ps).
    axes, axes_velocity : ndarray, shape=(n_bodies, 3, 3)
        u_k (orthonormal rows) and u_k-dot (1/ps); non-tangent velocities are projected by (1).
    generalized_forces : callable
        As for :func:`splitting_step`.
    """
    centers = np.array(centers, dtype=float)
    axes = np.array(axes, dtype=float)
    momenta = np.asarray(center_velocities, dtype=float) * bodies.masses[:, None]
    angular = angular_momenta_from_velocities(axes, np.asarray(axes_velocity, dtype=float), bodies.lambdas)
    center_forces, axis_forces = generalized_forces(centers, axes)
    return SplittingState(centers, momenta, axes, angular, center_forces, axis_forces)


def state_velocities(state: SplittingState, bodies: RigidBodySet) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(R-dot (n_bodies, 3) nm/ps, u_k-dot (n_bodies, 3, 3) 1/ps) of a state."""
    return (
        state.center_momenta / bodies.masses[:, None],
        velocities_from_angular_momenta(state.axes, state.body_angular_momenta, bodies.moments_of_inertia),
    )


def kinetic_energy(state: SplittingState, bodies: RigidBodySet) -> NDArray[np.float64]:
    """|P|^2 / (2 m) + sum_{I_k > 0} L_k^2 / (2 I_k) per body, shape (n_bodies,) (kJ/mol)."""
    inertia = bodies.moments_of_inertia
    squares = state.body_angular_momenta**2
    rotational = np.divide(squares, 2.0 * inertia, out=np.zeros_like(squares), where=inertia > 0).sum(axis=1)
    return 0.5 * np.einsum("bd,bd->b", state.center_momenta, state.center_momenta) / bodies.masses + rotational


def generalized_forces_from_sites(
    bodies: RigidBodySet, site_forces: Callable[[NDArray], NDArray]
) -> GeneralizedForces:
    """Adapt site positions (n_sites, 3) nm -> site forces (n_sites, 3) kJ/mol/nm to (3.8)."""

    def evaluate(centers: NDArray, axes: NDArray) -> tuple[NDArray, NDArray]:
        return bodies.generalized_forces(site_forces(bodies.site_positions(centers, axes)), axes)

    return evaluate


def reversed_momenta(state: SplittingState) -> SplittingState:
    """The same state with P and L reversed (for reversibility checks)."""
    return replace(state, center_momenta=-state.center_momenta, body_angular_momenta=-state.body_angular_momenta)
