"""Equations of motion for the principal axes, Lagrangian and Hamiltonian forms.

Pure array functions, vectorized over bodies. Shapes: ``axes``, ``axes_velocity``,
``momenta`` and ``axis_forces`` are (n_bodies, n_axes, dim) with the u_k as rows;
``lambdas`` and ``dynamical`` are (n_bodies, n_axes). ``dim`` is 3 for molecules and 2 for
the planar example of section 3.3. Rows of non-dynamical axes (lambda_k = 0) are carried
along but get zero rates; :mod:`omm_axes.core.correction` rebuilds them from the dynamical ones.

Derivation (the printed equations (3.12), (3.13), (3.18), (3.21), (3.24), (3.27), (3.28)
have lost dots, indices or signs; what follows is derived from (3.6), (3.8), (3.11) and
(3.15)-(3.20), and is what the tests check against independent solutions):

Lagrangian form. With T = m|R-dot|^2/2 + sum_k lambda_k |u_k-dot|^2/2 (3.6) and the
constraints u_i.u_j = delta_ij (2.16) with symmetric multipliers mu_ij,

    lambda_i u_i-ddot = F_i - sum_k mu_ik u_k,                                  (3.11)

where F_i = sum_s x_si f_s (3.8). Differentiating the constraints twice gives

    u_i-ddot.u_j + 2 u_i-dot.u_j-dot + u_i.u_j-ddot = 0,                        (3.12)

and inserting (3.11) with u_i.u_j = delta_ij, then multiplying by lambda_i lambda_j,

    mu_ij = (2 lambda_i lambda_j u_i-dot.u_j-dot + lambda_j u_j.F_i + lambda_i u_i.F_j)
            / (lambda_i + lambda_j).                                             (3.13)

Pairs with a non-dynamical axis k drop out: lambda_k = 0 and F_k = 0 make mu_ik = 0.
The translation is m R-ddot = F_R.

Hamiltonian form. L* = T - phi + sum_ij gamma_ij (u_i-dot.u_j + u_i.u_j-dot)/2 (3.15)
gives mu = gamma-dot (3.16) and momenta p_i = lambda_i u_i-dot + sum_k gamma_ik u_k (3.17).
Projecting p_i on u_j and p_j on u_i and using u_i-dot.u_j = -u_i.u_j-dot,

    gamma_ij = (lambda_j u_j.p_i + lambda_i u_i.p_j) / (lambda_i + lambda_j),   (3.18)
    u_k.u_i-dot = w_ik / (lambda_i + lambda_k),   w_ik = p_i.u_k - p_k.u_i.

For a body with three dynamical axes u_i-dot = sum_k (u_k.u_i-dot) u_k, and T_rot becomes

    H*_rot = sum_{i<k} w_ik^2 / (2 (lambda_i + lambda_k)).                      (3.20)

For a planar body u_i-dot also has a component along the normal n = u_1 x u_2, equal to
(p_i.n)/lambda_i, which adds sum_i (p_i.n)^2 / (2 lambda_i) with n = u_1 x u_2 as a
function of the axes; for a linear body the whole perpendicular part counts and
H*_rot = |p_1 x u_1|^2 / (2 lambda_1). Hamilton's equations of these H* are

    u_i-dot = dH*/dp_i = sum_k w_ik u_k / (lambda_i + lambda_k) + normal terms, (3.21b)
    p_i-dot = -dH*/du_i = F_i + sum_k w_ik p_k / (lambda_i + lambda_k) + normal terms. (3.21a)

(The printed (3.21) has w with the opposite sign.) The flow keeps the Gram matrix of the
axes isospectral, so u_i.u_j = delta_ij is conserved exactly, and u_i-dot is tangent to the
constraints by construction. The momenta are defined up to p_i -> p_i + sum_k s_ik u_k with
s symmetric, which changes nothing observable; :func:`momenta_from_velocities` takes
gamma = 0, i.e. p_i = lambda_i u_i-dot.

Section 3.3 (d = 2): with u_1 = (cos w, sin w), u_2 = (-sin w, cos w), (3.11) reduces to
(lambda_1 + lambda_2) w-ddot = F_1.u_2 - F_2.u_1 (3.26), and (3.21b) to
w-dot = (p_1.u_2 - p_2.u_1) / (lambda_1 + lambda_2) (3.28, corrected).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from omm_axes.core.vectors import cross, row_dots

__all__ = [
    "MultiplierCoefficients",
    "angular_momentum",
    "axis_multipliers",
    "hamiltonian_kinetic_energy",
    "hamiltonian_rates",
    "lagrangian_axes_acceleration",
    "momenta_from_velocities",
    "multiplier_coefficients",
    "pair_weights",
    "rotational_kinetic_energy",
    "translational_kinetic_energy",
]


def pair_weights(lambdas: NDArray, dynamical: NDArray) -> NDArray:
    """1 / (lambda_i + lambda_k) for pairs of distinct dynamical axes, 0 elsewhere."""
    both = dynamical[:, :, None] & dynamical[:, None, :]
    both &= ~np.eye(lambdas.shape[1], dtype=bool)
    total = lambdas[:, :, None] + lambdas[:, None, :]
    return np.divide(1.0, total, out=np.zeros_like(total), where=both)


@dataclass(frozen=True)
class MultiplierCoefficients:
    """The lambda-only factors of (3.13) and (3.14), computed once for a set of bodies.

    ``velocity`` = 2 lambda_i lambda_k / (lambda_i + lambda_k), ``force_of_i`` = lambda_k / (lambda_i + lambda_k)
    (the factor of u_k.F_i), ``force_of_k`` = lambda_i / (lambda_i + lambda_k), all zero unless both axes
    are dynamical; ``inverse_lambdas`` = 1 / lambda_i, zero for non-dynamical axes.
    """

    velocity: NDArray[np.float64]
    force_of_i: NDArray[np.float64]
    force_of_k: NDArray[np.float64]
    inverse_lambdas: NDArray[np.float64]


def multiplier_coefficients(lambdas: NDArray, dynamical: NDArray) -> MultiplierCoefficients:
    """The coefficients of :func:`axis_multipliers` for bodies with these lambdas."""
    lam_i = lambdas[:, :, None]
    lam_k = lambdas[:, None, :]
    both = dynamical[:, :, None] & dynamical[:, None, :]
    total = lam_i + lam_k
    inverse_total = np.divide(1.0, total, out=np.zeros_like(total), where=both)
    inverse_lambdas = np.divide(1.0, lambdas, out=np.zeros_like(lambdas), where=dynamical)
    return MultiplierCoefficients(
        2.0 * lam_i * lam_k * inverse_total, lam_k * inverse_total, lam_i * inverse_total, inverse_lambdas
    )


def axis_multipliers(
    axes: NDArray,
    axes_velocity: NDArray,
    lambdas: NDArray,
    axis_forces: NDArray,
    dynamical: NDArray,
    coefficients: MultiplierCoefficients | None = None,
) -> NDArray[np.float64]:
    """Analytic Lagrange multipliers mu_ij, Perram & Petersen eq. (3.13) (with its dots restored).

    ``coefficients`` (from :func:`multiplier_coefficients`) saves recomputing the lambda factors.

    Returns
    -------
    ndarray, shape=(n_bodies, n_axes, n_axes)
        Symmetric in i, j; zero where either axis is non-dynamical (kJ/mol).
    """
    c = multiplier_coefficients(lambdas, dynamical) if coefficients is None else coefficients
    velocity_products = row_dots(axes_velocity, axes_velocity)
    axis_dot_force = row_dots(axes, axis_forces)  # [i, k] = u_i . F_k
    multipliers = c.velocity * velocity_products
    multipliers += c.force_of_i * np.ascontiguousarray(np.swapaxes(axis_dot_force, 1, 2))
    multipliers += c.force_of_k * axis_dot_force
    return multipliers


def lagrangian_axes_acceleration(
    axes: NDArray,
    axes_velocity: NDArray,
    lambdas: NDArray,
    axis_forces: NDArray,
    dynamical: NDArray,
    coefficients: MultiplierCoefficients | None = None,
) -> NDArray[np.float64]:
    """Axis accelerations with analytic multipliers, Perram & Petersen eqs. (3.11), (3.13)-(3.14).

    u_i-ddot = (F_i - sum_k mu_ik u_k) / lambda_i for dynamical axes, zero for the others.

    Parameters
    ----------
    axes, axes_velocity : ndarray, shape=(n_bodies, n_axes, dim)
        u_k (rows) and their time derivatives (1/ps).
    lambdas : ndarray, shape=(n_bodies, n_axes)
        Eigenvalues of A (dalton nm^2).
    axis_forces : ndarray, shape=(n_bodies, n_axes, dim)
        F_k = sum_i x_ik f_i (kJ/mol).
    dynamical : ndarray of bool, shape=(n_bodies, n_axes)
    coefficients : MultiplierCoefficients, optional
        Precomputed lambda factors (:func:`multiplier_coefficients`).

    Returns
    -------
    ndarray, shape=(n_bodies, n_axes, dim)
        u_k-ddot (1/ps^2).
    """
    c = multiplier_coefficients(lambdas, dynamical) if coefficients is None else coefficients
    multipliers = axis_multipliers(axes, axes_velocity, lambdas, axis_forces, dynamical, c)
    generalized = axis_forces - multipliers @ axes
    generalized *= c.inverse_lambdas[:, :, None]
    return generalized


def _normal_terms(axes: NDArray, momenta: NDArray, lambdas: NDArray, dynamical: NDArray):
    """Contributions of the non-dynamical directions of planar and linear bodies (dim = 3).

    Returns (kinetic, dH/dp, dH/du) of H*_normal: sum_i (p_i.n)^2 / (2 lambda_i) with
    n = u_1 x u_2 for planar bodies, |p_1 x u_1|^2 / (2 lambda_1) for linear ones.
    """
    n_axes = dynamical.sum(axis=1)
    kinetic = np.zeros(axes.shape[0])
    grad_p = np.zeros_like(axes)
    grad_u = np.zeros_like(axes)
    if axes.shape[2] != 3 or axes.shape[1] != 3:
        return kinetic, grad_p, grad_u
    inverse = np.divide(1.0, lambdas, out=np.zeros_like(lambdas), where=dynamical)

    planar = n_axes == 2
    if np.any(planar):
        u0, u1, p, inv = axes[planar, 0], axes[planar, 1], momenta[planar, :2], inverse[planar, :2]
        normal = cross(u0, u1)
        along = np.einsum("bid,bd->bi", p, normal)  # p_i . n
        scaled = along * inv  # (p_i . n) / lambda_i
        kinetic[planar] = 0.5 * np.sum(along * scaled, axis=1)
        grad_p[planar, :2] = scaled[:, :, None] * normal[:, None, :]
        # d(p.(u0 x u1))/du0 = u1 x p ; d(p.(u0 x u1))/du1 = p x u0
        grad_u[planar, 0] = np.einsum("bi,bid->bd", scaled, cross(u1[:, None, :], p))
        grad_u[planar, 1] = np.einsum("bi,bid->bd", scaled, cross(p, u0[:, None, :]))

    linear = n_axes == 1
    if np.any(linear):
        u, p, inv = axes[linear, 0], momenta[linear, 0], inverse[linear, 0]
        uu = np.einsum("bd,bd->b", u, u)
        pp = np.einsum("bd,bd->b", p, p)
        pu = np.einsum("bd,bd->b", p, u)
        kinetic[linear] = 0.5 * (pp * uu - pu**2) * inv
        grad_p[linear, 0] = (uu[:, None] * p - pu[:, None] * u) * inv[:, None]
        grad_u[linear, 0] = (pp[:, None] * u - pu[:, None] * p) * inv[:, None]
    return kinetic, grad_p, grad_u


def hamiltonian_rates(
    axes: NDArray,
    momenta: NDArray,
    lambdas: NDArray,
    axis_forces: NDArray,
    dynamical: NDArray,
    weights: NDArray | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Hamilton's equations for the axes, Perram & Petersen eq. (3.21) (signs corrected).

    Parameters
    ----------
    axes, momenta, axis_forces : ndarray, shape=(n_bodies, n_axes, dim)
        u_k, their conjugate momenta p_k (dalton nm^2/ps) and F_k (kJ/mol).
    lambdas, dynamical : ndarray, shape=(n_bodies, n_axes)
    weights : ndarray, shape=(n_bodies, n_axes, n_axes), optional
        :func:`pair_weights` of these lambdas, if already computed.

    Returns
    -------
    axes_velocity, momenta_rate : ndarray, shape=(n_bodies, n_axes, dim)
        u_k-dot = dH*/dp_k and p_k-dot = -dH*/du_k; zero for non-dynamical axes.
    """
    projections = row_dots(momenta, axes)  # [i, k] = p_i . u_k
    weights = pair_weights(lambdas, dynamical) if weights is None else weights
    coupling = (projections - np.swapaxes(projections, 1, 2)) * weights
    _, grad_p, grad_u = _normal_terms(axes, momenta, lambdas, dynamical)
    axes_velocity = coupling @ axes + grad_p
    momenta_rate = axis_forces + coupling @ momenta - grad_u
    axes_velocity[~dynamical] = 0.0
    momenta_rate[~dynamical] = 0.0
    return axes_velocity, momenta_rate


def hamiltonian_kinetic_energy(axes: NDArray, momenta: NDArray, lambdas: NDArray, dynamical: NDArray) -> NDArray:
    """Rotational part of H* (3.20) per body, kJ/mol, shape (n_bodies,)."""
    projections = row_dots(momenta, axes)
    antisymmetric = projections - np.swapaxes(projections, 1, 2)
    pairs = 0.25 * np.sum(antisymmetric**2 * pair_weights(lambdas, dynamical), axis=(1, 2))
    kinetic, _, _ = _normal_terms(axes, momenta, lambdas, dynamical)
    return pairs + kinetic


def momenta_from_velocities(axes_velocity: NDArray, lambdas: NDArray) -> NDArray[np.float64]:
    """Momenta p_k = lambda_k u_k-dot, the choice gamma = 0 in (3.17); consistent with (3.18)."""
    return lambdas[:, :, None] * axes_velocity


def rotational_kinetic_energy(axes_velocity: NDArray, lambdas: NDArray) -> NDArray[np.float64]:
    """sum_k lambda_k |u_k-dot|^2 / 2 per body (3.6), kJ/mol, shape (n_bodies,)."""
    return 0.5 * np.einsum("bk,bkd,bkd->b", lambdas, axes_velocity, axes_velocity)


def translational_kinetic_energy(masses: NDArray, center_velocities: NDArray) -> NDArray[np.float64]:
    """m |R-dot|^2 / 2 per body (3.6), kJ/mol, shape (n_bodies,)."""
    return 0.5 * masses * np.einsum("bd,bd->b", center_velocities, center_velocities)


def angular_momentum(axes: NDArray, axes_velocity: NDArray, lambdas: NDArray) -> NDArray[np.float64]:
    """Spin angular momentum about each centre of mass, L = sum_k lambda_k u_k x u_k-dot (dim 3).

    Follows from L = sum_i m_i d_i x v_i with d_i = sum_k x_ik u_k and (3.4).
    Equals sum_k u_k x p_k in the Hamiltonian form for any gauge gamma.
    """
    return np.einsum("bk,bkd->bd", lambdas, cross(axes, axes_velocity))
