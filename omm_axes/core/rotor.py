"""Exact flow of the free rigid rotor: Jacobi elliptic functions and Carlson's symmetric integrals.

The free rotor H = sum_k L_k^2 / (2 I_k) is integrable, and its flow for a time t can be written
in closed form (Jacobi 1849; van Zon & Schofield 2007; Celledoni, Fasso, Safstrom & Zanna 2008).
:func:`exact_rotor_flow` evaluates it for many bodies at once, as a drop-in replacement of the
splitting's composition :func:`~omm_axes.core.splitting.rotor_flow`.

Conventions
-----------
As in :mod:`omm_axes.core.splitting`: the rows of ``axes`` are the principal axes u_k, the
body-frame angular momentum is L_k = u_k.L, and I_1 <= I_2 <= I_3 (the second moments lambda_k
are sorted in decreasing order). In the body frame Euler's equations read

    dL/dt = L x omega,      omega_k = L_k / I_k,      du_k/dt = omega x u_k,             (1)

with omega = sum_k omega_k u_k in space; |L|^2 and 2E = sum_k L_k^2 / I_k are constant.

Angular momentum (case A: E < |L|^2 / (2 I_2), L circles u_3)
-----------------------------------------------------------------
Write everything in differences, so that no cancellation enters:

    2 E I_3 - |L|^2 = L_1^2 (I_3 - I_1) / I_1 + L_2^2 (I_3 - I_2) / I_2,
    |L|^2 - 2 E I_1 = L_2^2 (I_2 - I_1) / I_2 + L_3^2 (I_3 - I_1) / I_3,
    D = |L|^2 - 2 E I_2 = L_3^2 (I_3 - I_2) / I_3 - L_1^2 (I_2 - I_1) / I_1.

For D > 0 (Landau & Lifshitz, Mechanics, sec. 37)

    L_1 = A_1 cn(u),  L_2 = s A_2 sn(u),  L_3 = s A_3 dn(u),  u = u_0 + nu t,           (2)

    A_1^2 = L_1^2 + L_2^2 I_1 (I_3 - I_2) / (I_2 (I_3 - I_1)),
    A_2^2 = L_2^2 + L_1^2 I_2 (I_3 - I_1) / (I_1 (I_3 - I_2)),
    A_3^2 = L_3^2 + L_2^2 I_3 (I_2 - I_1) / (I_2 (I_3 - I_1)),
    nu^2 = (I_3 - I_2) (|L|^2 - 2 E I_1) / (I_1 I_2 I_3),
    m = k^2 = (I_2 - I_1) (2 E I_3 - |L|^2) / ((I_3 - I_2) (|L|^2 - 2 E I_1)),

with s = sign(L_3) (dn > 0, so L_3 keeps its sign). Inserting (2) into (1), the first
component gives -A_1 nu sn dn = -s^2 A_2 A_3 (I_3 - I_2) / (I_2 I_3) sn dn, and the other two
alike: the signs in (2) are the only ones (1) allows for nu > 0. The start u_0 is F(phi_0 | m),
the incomplete integral of the first kind at the amplitude phi_0 = atan2(s L_2 / A_2, L_1 / A_1)
(am u_0 = phi_0); m < 1 exactly when D > 0. The half turns of the body frame about u_1 and u_2
(L -> (L_1, -L_2, -L_3), (-L_1, L_2, -L_3)) map solutions of (1) onto solutions, so the flow is
evaluated with L_1, L_3 >= 0 (s = 1, |phi_0| <= pi/2) and mapped back; near the separatrix this
keeps u away from the far end of the long period 4K, where the elliptic functions lose accuracy.

Case B (D < 0, L circles u_1) is case A in the right-handed frame u'_1 = u_3, u'_2 = -u_2,
u'_3 = u_1 (L' = P L, I' = (I_3, I_2, I_1), P the proper rotation that swaps the first and
last components and flips the middle one): in the primed frame every coefficient of (1) has the
opposite sign of case A, which is case A run backwards, u = u_0 - nu t. All the products of
differences above keep their signs under the swap, so the same expressions serve. D = 0 is the
separatrix, m = 1, where cn = dn = sech and sn = tanh: the formulas hold there as they stand.

Orientation
-----------
Let T(t) be the rotation with rows f_1, f_2, f_3 (in body coordinates)

    f_3 = L / |L|,  f_1 = (L_2, -L_1, 0) / rho,  f_2 = f_3 x f_1 = (L_1 L_3, L_2 L_3, -rho^2) / (|L| rho),

rho^2 = L_1^2 + L_2^2, so that T L = |L| e_z. With Q = U^T (body to space) and L_space = Q L
constant, Q(t) = R_0 R_z(psi(t)) T(t) for a constant R_0 and an angle psi about L. From
Q^T Q' = [omega]_x: omega = psi' f_3 + nu_T with [nu_T]_x = T^T T', and
nu_T . f_3 = f_1 . f_2' = -f_1' . f_2 = -L_3 (L_1 L_2' - L_2 L_1') / (|L| rho^2). With (1),
L_1 L_2' - L_2 L_1' = L_3 (L_1^2 / I_1 + L_2^2 / I_2 - rho^2 / I_3), and psi' = omega.f_3 - nu_T.f_3
collapses to Landau's

    psi' = |L| (L_1^2 / I_1 + L_2^2 / I_2) / rho^2 = |L| [1 / I_1 + (n - 1) (1/I_1 - 1/I_2) sn^2 / (1 - n sn^2)],

using L_1^2 / rho^2 = cn^2 / (1 - n sn^2) with the characteristic n = 1 - A_2^2 / A_1^2 =
-I_3 (I_2 - I_1) / (I_1 (I_3 - I_2)) <= 0, a constant of the body. With du = nu dt,

    psi(t) - psi(0) = |L| [t / I_1 - c (G(phi(t)) - G(phi_0)) / (sigma nu)],
    c = (I_2 - I_1)(I_3 - I_1) / (I_1^2 (I_3 - I_2)),

sigma = +1 in case A and -1 in case B, and G the elliptic integral of the third kind minus the
first, G(phi) = int_0^phi sin^2 th / ((1 - n sin^2 th) sqrt(1 - m sin^2 th)) d th = (Pi(n; phi | m)
- F(phi | m)) / n. By DLMF 19.25.14 it is G(phi) = (s^3 / 3) R_J(c^2, 1 - m s^2, 1, 1 - n s^2)
(s = sin phi, c = cos phi) for |phi| <= pi/2, free of the 1/n of the symmetric limit, and
G(phi + j pi) = G(phi) + 2 j G(pi/2) beyond, G(pi/2) = R_J(0, 1 - m, 1, 1 - n) / 3; n <= 0 keeps
the fourth argument >= 1 (no principal value). The new axes are

    U(t) = T(t)^T R_z(-(psi(t) - psi(0))) T(0) U(0).                                      (3)

Closed forms
------------
* Symmetric tops (I_1 = I_2 = I_b, unique I_a = I_3, oblate; or I_2 = I_3 = I_b, unique I_a = I_1,
  prolate): omega = L / I_b + Omega u_a with Omega = L_a (1/I_a - 1/I_b), and the two parts commute:
  the frame turns about the fixed L by t |L| / I_b and about u_a by t Omega; L circles u_a in the
  body frame at the constant rate -Omega. A spherical top has Omega = 0.
* A rotation about one principal axis (L along u_k) is stationary: the frame turns about u_k by
  t L_k / I_k.
* Linear rotors (I_1 = 0, I_2 = I_3 = lambda_1, L_1 = 0) turn about L by t |L| / lambda_1, as in
  :func:`~omm_axes.core.splitting.linear_rotor_rotation`.
* Planar bodies are 3-D bodies with I_3 = I_1 + I_2 and need nothing of their own.

References
----------
C. G. J. Jacobi, J. reine angew. Math. 39, 293 (1849).
L. D. Landau and E. M. Lifshitz, Mechanics, 3rd ed. (Pergamon, 1976), sec. 37.
R. van Zon and J. Schofield, J. Comput. Phys. 225, 145 (2007).
E. Celledoni, F. Fasso, N. Safstrom and A. Zanna, SIAM J. Sci. Comput. 30, 2084 (2008).
B. C. Carlson, Numer. Algorithms 10, 13 (1995); NIST DLMF 19.25.14.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import ellipj, ellipkinc, ellipkm1, elliprj

from omm_axes.core.rigidbody import RigidBodySet
from omm_axes.core.splitting import linear_rotor_rotation, rotor_flow

__all__ = ["ROTATIONS", "SYMMETRY_TOLERANCE", "RotorFlow", "check_rotation", "exact_free_rotation", "exact_rotor_flow"]

#: Relative difference of two moments of inertia below which a body is treated as a symmetric top.
#: The closed form then differs from the exact asymmetric flow by about this fraction of the angle.
SYMMETRY_TOLERANCE = 1e-12

# The proper rotation of case B, P = P^T = P^-1: (x, y, z) -> (z, -y, x).
_SWAP = np.array([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])


def _rotate_about(axes: NDArray, direction: NDArray, angle: NDArray) -> NDArray[np.float64]:
    """Rows u_k turned about the space unit vectors ``direction`` (n, 3) by ``angle`` (n,) (Rodrigues)."""
    s = np.sin(angle)[:, None, None]
    v = (2.0 * np.sin(0.5 * angle) ** 2)[:, None, None]
    n = direction[:, None, :]
    along = np.einsum("bkd,bd->bk", axes, direction)[:, :, None]
    # u + s n x u - v (u - (n.u) n): the increment is formed apart from u, as in splitting.py.
    return axes + s * np.cross(n, axes) - v * (axes - along * n)


def _turn_about_body_axis(axes: NDArray, momenta: NDArray, axis: NDArray, angle: NDArray) -> None:
    """In place: the frame turns about its own axis u_a (a per body) by ``angle``; L is fixed in space.

    With (a, i, j) cyclic, u_i <- c u_i + s u_j, u_j <- -s u_i + c u_j, and L_i, L_j alike
    (:func:`~omm_axes.core.splitting.principal_axis_rotation` for one angle per body).
    """
    rows = np.arange(axes.shape[0])
    i, j = (axis + 1) % 3, (axis + 2) % 3
    s = np.sin(angle)
    v = 2.0 * np.sin(0.5 * angle) ** 2
    u_i, u_j = axes[rows, i].copy(), axes[rows, j].copy()
    axes[rows, i] = u_i + (s[:, None] * u_j - v[:, None] * u_i)
    axes[rows, j] = u_j - (s[:, None] * u_i + v[:, None] * u_j)
    l_i, l_j = momenta[rows, i].copy(), momenta[rows, j].copy()
    momenta[rows, i] = l_i + (s * l_j - v * l_i)
    momenta[rows, j] = l_j - (s * l_i + v * l_j)


def _symmetric_top(axes: NDArray, momenta: NDArray, inertia: NDArray, unique: NDArray, t: NDArray) -> None:
    """In place: closed-form flow of symmetric (and spherical) tops with the unique axis index ``unique``."""
    rows = np.arange(axes.shape[0])
    other = np.where(unique == 0, 1, 0)
    i_a, i_b = inertia[rows, unique], inertia[rows, other]
    space = np.einsum("bj,bjd->bd", momenta, axes)
    size = np.linalg.norm(space, axis=1)
    direction = np.divide(space, size[:, None], out=np.zeros_like(space), where=size[:, None] > 0)
    axes[...] = _rotate_about(axes, direction, t * size / i_b)
    # The body components of L do not change under the turn about L; the turn about u_a moves them.
    _turn_about_body_axis(axes, momenta, unique, t * momenta[rows, unique] * (1.0 / i_a - 1.0 / i_b))


def _third_kind_minus_first(phi: NDArray, m: NDArray, n: NDArray) -> NDArray[np.float64]:
    """G(phi | m, n) = int_0^phi sin^2 / ((1 - n sin^2) sqrt(1 - m sin^2)) for any real phi, n <= 0, m < 1."""
    turns = np.round(phi / np.pi)
    rest = phi - turns * np.pi
    s, c = np.sin(rest), np.cos(rest)
    partial = s**3 / 3.0 * elliprj(c * c, 1.0 - m * s * s, 1.0, 1.0 - n * s * s)
    whole = np.zeros_like(phi)
    wrap = turns != 0
    if wrap.any():
        whole[wrap] = 2.0 * turns[wrap] * elliprj(0.0, 1.0 - m[wrap], 1.0, 1.0 - n[wrap]) / 3.0
    return whole + partial


def _frame(momenta: NDArray, size: NDArray) -> NDArray[np.float64]:
    """T with rows f_1 = (L_2, -L_1, 0)/rho, f_2 = f_3 x f_1, f_3 = L/|L| (module docstring), shape (n, 3, 3)."""
    l1, l2, l3 = momenta[:, 0], momenta[:, 1], momenta[:, 2]
    rho = np.hypot(l1, l2)
    frame = np.empty((momenta.shape[0], 3, 3))
    frame[:, 0, 0], frame[:, 0, 1], frame[:, 0, 2] = l2 / rho, -l1 / rho, 0.0
    frame[:, 1, 0], frame[:, 1, 1], frame[:, 1, 2] = l1 * l3 / (size * rho), l2 * l3 / (size * rho), -rho / size
    frame[:, 2] = momenta / size[:, None]
    return frame


def _asymmetric_top(
    axes: NDArray, momenta: NDArray, inertia: NDArray, t: NDArray, sigma: NDArray
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Flow (2)-(3) of case A for I_1 < I_2 < I_3 (run backwards where sigma = -1, case B in its frame)."""
    # The half turns about u_1, u_2 (diag(1, -1, -1), diag(-1, 1, -1)) map solutions of (1) onto solutions;
    # one of them brings L_1, L_3 >= 0, so that phi_0 lies in [-pi/2, pi/2], which keeps the near-separatrix
    # orbits away from the far end of their long period, where the elliptic functions lose accuracy.
    flips = np.where(momenta < 0, -1.0, 1.0)
    flips[:, 1] = flips[:, 0] * flips[:, 2]
    momenta = momenta * flips
    axes = axes * flips[:, :, None]
    i1, i2, i3 = inertia[:, 0], inertia[:, 1], inertia[:, 2]
    l1, l2, l3 = momenta[:, 0], momenta[:, 1], momenta[:, 2]
    d21, d31, d32 = i2 - i1, i3 - i1, i3 - i2
    a1 = np.sqrt(l1**2 + l2**2 * (i1 * d32) / (i2 * d31))
    a2 = np.sqrt(l2**2 + l1**2 * (i2 * d31) / (i1 * d32))
    a3 = np.sqrt(l3**2 + l2**2 * (i3 * d21) / (i2 * d31))
    low = l2**2 * d21 / i2 + l3**2 * d31 / i3  # |L|^2 - 2 E I_1
    high = l1**2 * d31 / i1 + l2**2 * d32 / i2  # 2 E I_3 - |L|^2
    rate = np.sqrt(d32 * low / (i1 * i2 * i3))
    # 1 - m = (I_3 - I_1) D / ((I_3 - I_2)(|L|^2 - 2 E I_1)) without cancellation; kept above zero, so that
    # the separatrix (within round-off of it) is a very long period rather than a divergent one.
    separation = l3**2 * d32 / i3 - l1**2 * d21 / i1
    complement = np.maximum(d31 * separation / (d32 * low), np.finfo(float).eps)
    m = np.minimum(d21 * high / (d32 * low), 1.0 - complement)
    n = -i3 * d21 / (i1 * d32)
    sign = np.where(l3 < 0, -1.0, 1.0)
    phi0 = np.arctan2(sign * l2 / a2, l1 / a1)
    u = ellipkinc(phi0, m) + sigma * rate * t
    # sn, cn, dn have the period 4K and am(u + 4K j) = am(u) + 2 pi j: reducing u keeps the elliptic
    # functions at round-off (and E with them) however long the flow.
    period = 4.0 * ellipkm1(complement)
    turns = np.round(u / period)
    sn, cn, dn, phi = ellipj(u - turns * period, m)
    phi = phi + 2.0 * np.pi * turns
    new_momenta = np.stack([a1 * cn, sign * a2 * sn, sign * a3 * dn], axis=1)
    size = np.linalg.norm(momenta, axis=1)
    coefficient = d21 * d31 / (i1 * i1 * d32)
    growth = _third_kind_minus_first(phi, m, n) - _third_kind_minus_first(phi0, m, n)
    angle = size * (t / i1 - coefficient * growth / (sigma * rate))
    c, s = np.cos(angle), np.sin(angle)
    turn = np.zeros((axes.shape[0], 3, 3))  # R_z(-angle)
    turn[:, 0, 0], turn[:, 0, 1], turn[:, 1, 0], turn[:, 1, 1], turn[:, 2, 2] = c, s, -s, c, 1.0
    # Each frame is normalised by its own |L|, so that it is orthonormal to round-off whatever the
    # elliptic functions' error in |L(t)|.
    new_frame = _frame(new_momenta, np.linalg.norm(new_momenta, axis=1))
    rotation = np.swapaxes(new_frame, 1, 2) @ turn @ _frame(momenta, size)
    return (rotation @ axes) * flips[:, :, None], new_momenta * flips


def exact_free_rotation(
    axes: ArrayLike, body_angular_momenta: ArrayLike, moments_of_inertia: ArrayLike, duration: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Exact free-rotor flow for a time ``duration``: the new axes and body-frame angular momenta.

    Parameters
    ----------
    axes : ndarray, shape=(n_bodies, 3, 3)
        u_k as rows (orthonormal, right-handed).
    body_angular_momenta : ndarray, shape=(n_bodies, 3)
        L_k = u_k.L (dalton nm^2/ps); L_1 = 0 for a linear body.
    moments_of_inertia : ndarray, shape=(n_bodies, 3)
        I_1 <= I_2 <= I_3 (dalton nm^2): all positive for 3-D and planar bodies, I_1 = 0 < I_2 = I_3
        for linear bodies, all zero for point masses (left as they are).
    duration : float or ndarray, shape=(n_bodies,)
        Time t (ps); negative runs the flow backwards.

    Returns
    -------
    axes, body_angular_momenta : ndarray, shapes (n_bodies, 3, 3) and (n_bodies, 3)
        New arrays.

    Notes
    -----
    Each body is handled by its case (module docstring), chosen with masks: asymmetric tops by
    (2)-(3) on either side of the separatrix, symmetric and spherical tops, stationary rotations
    about a principal axis and linear rotors in closed form.
    """
    axes = np.array(axes, dtype=float)
    momenta = np.array(body_angular_momenta, dtype=float)
    inertia = np.asarray(moments_of_inertia, dtype=float)
    n_bodies = axes.shape[0]
    t = np.broadcast_to(np.asarray(duration, dtype=float), (n_bodies,))
    if n_bodies == 0:
        return axes, momenta
    linear = (inertia[:, 0] == 0) & (inertia[:, 1] > 0)
    rotor = (inertia > 0).all(axis=1) & (momenta != 0).any(axis=1)
    if linear.any():
        axes[linear] = linear_rotor_rotation(axes[linear], momenta[linear], inertia[linear, 1], t[linear])
    scale = SYMMETRY_TOLERANCE * inertia[:, 2]
    prolate = inertia[:, 2] - inertia[:, 1] <= scale  # I_2 = I_3 (and spheres): unique axis u_1
    oblate = ~prolate & (inertia[:, 1] - inertia[:, 0] <= scale)  # I_1 = I_2: unique axis u_3
    stationary = (momenta != 0).sum(axis=1) == 1
    symmetric = rotor & (prolate | oblate | stationary)
    if symmetric.any():
        # A stationary rotation about u_k is the symmetric top's flow with u_k as its unique axis.
        unique = np.where(prolate, 0, 2)
        unique = np.where(stationary, np.argmax(momenta != 0, axis=1), unique)[symmetric]
        sym_axes, sym_momenta = axes[symmetric], momenta[symmetric]
        _symmetric_top(sym_axes, sym_momenta, inertia[symmetric], unique, t[symmetric])
        axes[symmetric], momenta[symmetric] = sym_axes, sym_momenta
    asymmetric = rotor & ~symmetric
    if asymmetric.any():
        spin, i = momenta[asymmetric], inertia[asymmetric]
        separation = spin[:, 2] ** 2 * (i[:, 2] - i[:, 1]) / i[:, 2] - spin[:, 0] ** 2 * (i[:, 1] - i[:, 0]) / i[:, 0]
        case_b = separation < 0
        # Case B in the frame P U with I' = (I_3, I_2, I_1); P is its own inverse.
        frame_axes = np.where(case_b[:, None, None], _SWAP @ axes[asymmetric], axes[asymmetric])
        frame_momenta = np.where(case_b[:, None], spin @ _SWAP, spin)
        frame_inertia = np.where(case_b[:, None], i[:, ::-1], i)
        sigma = np.where(case_b, -1.0, 1.0)
        new_axes, new_momenta = _asymmetric_top(frame_axes, frame_momenta, frame_inertia, t[asymmetric], sigma)
        axes[asymmetric] = np.where(case_b[:, None, None], _SWAP @ new_axes, new_axes)
        momenta[asymmetric] = np.where(case_b[:, None], new_momenta @ _SWAP, new_momenta)
    return axes, momenta


def exact_rotor_flow(
    axes: NDArray, body_angular_momenta: NDArray, bodies: RigidBodySet, duration: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The exact free-rotor flow of every body, with the signature of :func:`~omm_axes.core.splitting.rotor_flow`.

    Parameters
    ----------
    axes : ndarray, shape=(n_bodies, 3, 3)
    body_angular_momenta : ndarray, shape=(n_bodies, 3)
        L_j (dalton nm^2/ps).
    bodies : RigidBodySet
        Its ``moments_of_inertia`` (I_1 <= I_2 <= I_3, I_1 = 0 for linear bodies).
    duration : float
        Time (ps).

    Returns
    -------
    axes, body_angular_momenta
        New arrays; point masses are left as they are.
    """
    return exact_free_rotation(axes, body_angular_momenta, bodies.moments_of_inertia, duration)


#: (axes (n, 3, 3), body angular momenta (n, 3), bodies, duration ps) -> (axes, body angular momenta).
RotorFlow = Callable[[NDArray, NDArray, RigidBodySet, float], tuple[NDArray, NDArray]]


def _composition(axes: NDArray, body_angular_momenta: NDArray, bodies: RigidBodySet, duration: float):
    return rotor_flow(axes, body_angular_momenta, bodies, duration)


#: The free-rotor flows of the splitting scheme by name (its option ``rotation``): ``composition``, the
#: symmetric 1-2-3-2-1 product of rotations about the principal axes (second order in the step), and
#: ``exact``, :func:`exact_rotor_flow`.
ROTATIONS: dict[str, RotorFlow] = {"composition": _composition, "exact": exact_rotor_flow}


def check_rotation(rotation: object) -> str:
    """``rotation`` if it names a flow of :data:`ROTATIONS`; a one-line ValueError otherwise."""
    if not isinstance(rotation, str) or rotation not in ROTATIONS:
        raise ValueError(f"unknown rotation {rotation!r}; choose one of: {', '.join(ROTATIONS)}")
    return rotation
