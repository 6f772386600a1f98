"""The per-body kernels, compiled with numba (imported only where numba is installed).

Every kernel is one loop over the bodies, each body's work done in registers and small local
arrays, on C-contiguous float64 arrays. State vectors are passed flat with the offsets of their
blocks (for n bodies: centres at ``c``, the axes at ``u``, as in the layouts of
:mod:`omm_axes.core.forms`), so one compiled version serves every layout. The equations are those
of the NumPy reference, whose modules derive them: site positions (2.14) and generalized forces
(3.8) of :mod:`omm_axes.core.rigidbody`; accelerations (3.11), (3.13)-(3.14) and Hamilton's
equations (3.21) of :mod:`omm_axes.core.equations`; the correction (4.1)-(4.4) and the completion of
:mod:`omm_axes.core.correction`; the sub-flows of :mod:`omm_axes.core.splitting`. Only the order
of the floating-point sums differs from the reference, so results agree to round-off.

``cache=True``: the machine code is written next to this module on first use and loaded from
there afterwards, so only the first run of an installation pays the compilation.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = [
    "adams_correct",
    "adams_predict_sites",
    "finish_step",
    "gear_correct",
    "gear_predict_sites",
    "generalized_forces",
    "hamiltonian_derivative",
    "kick",
    "lagrangian_derivative",
    "rotor_translation_flow",
    "site_positions",
    "splitting_output",
    "splitting_state",
]

_jit = numba.njit(cache=True, nogil=True)
# The per-body helpers are inlined into the kernels (numba's own inlining): a call of a compiled
# function with array arguments counts references on every array, which inside a loop over the
# bodies costs more than the helper's arithmetic.
_helper = numba.njit(cache=True, nogil=True, inline="always")

#: The paper correction stops below this deviation (as ``correction.ROUND_OFF_DEVIATION``).
_ROUND_OFF = 1e-15
#: The largest finite float64: |x| <= this is False exactly for NaN and infinities.
_LARGEST = np.finfo(np.float64).max


@_helper
def _shift(z):
    """z <- P z, the Taylor shift by one step (Pascal matrix) of a Nordsieck history, in place.

    Row by row over all columns, as ``predict_in_place``: the inner loop runs over contiguous
    memory and vectorizes, several times faster than shifting column by column.
    """
    last = z.shape[0] - 1
    size = z.shape[1]
    if last == 7:
        # The paper's order: each column's eight values in registers, the same additions in the same
        # order (bit for bit), one pass over memory instead of 28, about four times faster.
        for i in range(size):
            a0, a1, a2, a3 = z[0, i], z[1, i], z[2, i], z[3, i]
            a4, a5, a6, a7 = z[4, i], z[5, i], z[6, i], z[7, i]
            a6 += a7
            a5 += a6
            a4 += a5
            a3 += a4
            a2 += a3
            a1 += a2
            a0 += a1
            a6 += a7
            a5 += a6
            a4 += a5
            a3 += a4
            a2 += a3
            a1 += a2
            a6 += a7
            a5 += a6
            a4 += a5
            a3 += a4
            a2 += a3
            a6 += a7
            a5 += a6
            a4 += a5
            a3 += a4
            a6 += a7
            a5 += a6
            a4 += a5
            a6 += a7
            a5 += a6
            a6 += a7
            z[0, i], z[1, i], z[2, i], z[3, i] = a0, a1, a2, a3
            z[4, i], z[5, i], z[6, i] = a4, a5, a6
        return
    for k in range(last):
        for j in range(last - 1, k - 1, -1):
            for i in range(size):
                z[j, i] += z[j + 1, i]


@_jit
def site_positions(centers, c, axes, u, coordinates, site_start, sites):
    """Site positions (2.14) of all bodies from the flat vectors holding R (at ``c``) and U (at ``u``)."""
    for b in range(site_start.size - 1):
        cb = c + 3 * b
        ub = u + 9 * b
        for s in range(site_start[b], site_start[b + 1]):
            x0, x1, x2 = coordinates[s, 0], coordinates[s, 1], coordinates[s, 2]
            for d in range(3):
                sites[s, d] = centers[cb + d] + (x0 * axes[ub + d] + x1 * axes[ub + 3 + d] + x2 * axes[ub + 6 + d])


@_helper
def _body_forces(b, site_forces, coordinates, site_start, center_force, axis_force):
    """F_R = sum_i f_i and F_k = sum_i x_ik f_i (3.8) of body ``b`` into the local arrays."""
    for d in range(3):
        center_force[d] = 0.0
        for k in range(3):
            axis_force[k, d] = 0.0
    for s in range(site_start[b], site_start[b + 1]):
        for d in range(3):
            f = site_forces[s, d]
            center_force[d] += f
            for k in range(3):
                axis_force[k, d] += coordinates[s, k] * f


@_jit
def generalized_forces(site_forces, coordinates, site_start, center_forces, axis_forces):
    """F_R (n, 3) and F_k (n, 3, 3) of all bodies (3.8)."""
    center = np.empty(3)
    axis = np.empty((3, 3))
    for b in range(site_start.size - 1):
        _body_forces(b, site_forces, coordinates, site_start, center, axis)
        for d in range(3):
            center_forces[b, d] = center[d]
            for k in range(3):
                axis_forces[b, k, d] = axis[k, d]


@_helper
def _lagrangian_body(b, q, ua, p, va, divisor, site_forces, coordinates, site_start, cv, cfi, cfk, inverse_lambdas):
    """F_R (3.8) and u_i-ddot (3.11), (3.13)-(3.14) of body ``b`` in scalars: a 12-tuple (F_R, then u-ddot by rows).

    The axes are ``q[ua:ua + 9]`` (rows u_k), the axis velocities ``p[va:va + 9] / divisor``;
    u_i-ddot = (F_i - sum_k mu_ik u_k) / lambda_i with the multipliers (3.13), zero on non-dynamical
    rows (their coefficients and 1 / lambda_i are zero); kept in registers.
    """
    f0 = f1 = f2 = 0.0
    F00 = F01 = F02 = F10 = F11 = F12 = F20 = F21 = F22 = 0.0
    for s in range(site_start[b], site_start[b + 1]):
        x0, x1, x2 = coordinates[s, 0], coordinates[s, 1], coordinates[s, 2]
        g0, g1, g2 = site_forces[s, 0], site_forces[s, 1], site_forces[s, 2]
        f0 += g0
        f1 += g1
        f2 += g2
        F00 += x0 * g0
        F01 += x0 * g1
        F02 += x0 * g2
        F10 += x1 * g0
        F11 += x1 * g1
        F12 += x1 * g2
        F20 += x2 * g0
        F21 += x2 * g1
        F22 += x2 * g2
    u00, u01, u02, u10, u11, u12 = q[ua], q[ua + 1], q[ua + 2], q[ua + 3], q[ua + 4], q[ua + 5]
    u20, u21, u22 = q[ua + 6], q[ua + 7], q[ua + 8]
    v00, v01, v02 = p[va] / divisor, p[va + 1] / divisor, p[va + 2] / divisor
    v10, v11, v12 = p[va + 3] / divisor, p[va + 4] / divisor, p[va + 5] / divisor
    v20, v21, v22 = p[va + 6] / divisor, p[va + 7] / divisor, p[va + 8] / divisor
    # u_i . u_k-dot products and u_i . F_k
    w00 = v00 * v00 + v01 * v01 + v02 * v02
    w11 = v10 * v10 + v11 * v11 + v12 * v12
    w22 = v20 * v20 + v21 * v21 + v22 * v22
    w01 = v00 * v10 + v01 * v11 + v02 * v12
    w02 = v00 * v20 + v01 * v21 + v02 * v22
    w12 = v10 * v20 + v11 * v21 + v12 * v22
    a00 = u00 * F00 + u01 * F01 + u02 * F02  # a_ik = u_i . F_k
    a01 = u00 * F10 + u01 * F11 + u02 * F12
    a02 = u00 * F20 + u01 * F21 + u02 * F22
    a10 = u10 * F00 + u11 * F01 + u12 * F02
    a11 = u10 * F10 + u11 * F11 + u12 * F12
    a12 = u10 * F20 + u11 * F21 + u12 * F22
    a20 = u20 * F00 + u21 * F01 + u22 * F02
    a21 = u20 * F10 + u21 * F11 + u22 * F12
    a22 = u20 * F20 + u21 * F21 + u22 * F22
    # mu_ik = cv_ik v_i.v_k + cfi_ik u_k.F_i + cfk_ik u_i.F_k  (3.13)
    m00 = cv[b, 0, 0] * w00 + cfi[b, 0, 0] * a00 + cfk[b, 0, 0] * a00
    m01 = cv[b, 0, 1] * w01 + cfi[b, 0, 1] * a10 + cfk[b, 0, 1] * a01
    m02 = cv[b, 0, 2] * w02 + cfi[b, 0, 2] * a20 + cfk[b, 0, 2] * a02
    m10 = cv[b, 1, 0] * w01 + cfi[b, 1, 0] * a01 + cfk[b, 1, 0] * a10
    m11 = cv[b, 1, 1] * w11 + cfi[b, 1, 1] * a11 + cfk[b, 1, 1] * a11
    m12 = cv[b, 1, 2] * w12 + cfi[b, 1, 2] * a21 + cfk[b, 1, 2] * a12
    m20 = cv[b, 2, 0] * w02 + cfi[b, 2, 0] * a02 + cfk[b, 2, 0] * a20
    m21 = cv[b, 2, 1] * w12 + cfi[b, 2, 1] * a12 + cfk[b, 2, 1] * a21
    m22 = cv[b, 2, 2] * w22 + cfi[b, 2, 2] * a22 + cfk[b, 2, 2] * a22
    i0, i1, i2 = inverse_lambdas[b, 0], inverse_lambdas[b, 1], inverse_lambdas[b, 2]
    return (
        f0,
        f1,
        f2,
        (F00 - (m00 * u00 + m01 * u10 + m02 * u20)) * i0,
        (F01 - (m00 * u01 + m01 * u11 + m02 * u21)) * i0,
        (F02 - (m00 * u02 + m01 * u12 + m02 * u22)) * i0,
        (F10 - (m10 * u00 + m11 * u10 + m12 * u20)) * i1,
        (F11 - (m10 * u01 + m11 * u11 + m12 * u21)) * i1,
        (F12 - (m10 * u02 + m11 * u12 + m12 * u22)) * i1,
        (F20 - (m20 * u00 + m21 * u10 + m22 * u20)) * i2,
        (F21 - (m20 * u01 + m21 * u11 + m22 * u21)) * i2,
        (F22 - (m20 * u02 + m21 * u12 + m22 * u22)) * i2,
    )


@_jit
def lagrangian_derivative(y, site_forces, coordinates, site_start, masses, cv, cfi, cfk, inverse_lambdas, out):
    """f(y) of the Lagrangian form, y = (R, R-dot, U, U-dot): (R-dot, F_R / m, U-dot, U-ddot)."""
    n = masses.size
    for b in range(n):
        ua = 6 * n + 9 * b
        result = _lagrangian_body(
            b, y, ua, y, 9 * n + ua, 1.0, site_forces, coordinates, site_start, cv, cfi, cfk, inverse_lambdas
        )
        for d in range(3):
            out[3 * b + d] = y[3 * n + 3 * b + d]
            out[3 * n + 3 * b + d] = result[d] / masses[b]
        for j in range(9):
            out[ua + j] = y[9 * n + ua + j]
            out[9 * n + ua + j] = result[3 + j]


@_jit
def gear_predict_sites(z, coordinates, site_start, sites):
    """Gear's prediction z <- P z of the history of q = (R, U), and the sites at the predicted q.

    ``z`` has shape (order + 1, 12 n): R of body b at columns 3b.., its axes at 3n + 9b...
    """
    n = site_start.size - 1
    _shift(z)
    site_positions(z[0], 0, z[0], 3 * n, coordinates, site_start, sites)


@_jit
def gear_correct(z, corrector, h, site_forces, coordinates, site_start, masses, cv, cfi, cfk, inverse_lambdas, y):
    """Gear's correction with the accelerations at the predicted state, and the state y it gives.

    With the predicted (q, v = z_1 / h) and the accelerations a there, the residual is
    h^2 a / 2 - z_2 and every row gets z_j += l_j * residual; y = (R, R-dot, U, U-dot) of the
    corrected z_0 and z_1 / h (the Lagrangian layout).
    """
    n = masses.size
    half = 0.5 * h * h
    rows = z.shape[0]
    residuals = np.empty(z.shape[1])
    l0 = corrector[0]
    l1 = corrector[1]
    q0 = z[0]
    q1 = z[1]
    for b in range(n):
        ua = 3 * n + 9 * b
        result = _lagrangian_body(
            b, q0, ua, q1, ua, h, site_forces, coordinates, site_start, cv, cfi, cfk, inverse_lambdas
        )
        for d in range(3):
            column = 3 * b + d
            residual = half * (result[d] / masses[b]) - z[2, column]
            residuals[column] = residual
            y[column] = z[0, column] + l0 * residual
            y[3 * n + column] = (z[1, column] + l1 * residual) / h
        for j in range(9):
            column = ua + j
            residual = half * result[3 + j] - z[2, column]
            residuals[column] = residual
            y[6 * n + 9 * b + j] = z[0, column] + l0 * residual
            y[15 * n + 9 * b + j] = (z[1, column] + l1 * residual) / h
    # The history rows take the residuals row by row (contiguous, vectorized), as z_j += l_j * residual.
    for j in range(rows):
        coefficient = corrector[j]
        for i in range(z.shape[1]):
            z[j, i] += coefficient * residuals[i]


@_jit
def hamiltonian_derivative(y, site_forces, coordinates, site_start, masses, lambdas, n_axes, weights, out):
    """f(y) of the Hamiltonian form, y = (R, P, U, p): (P / m, F_R, dH*/dp, -dH*/du), eq. (3.21).

    ``weights`` are the pair weights 1 / (lambda_i + lambda_k) of distinct dynamical axes; the
    normal terms of planar and linear bodies are those of ``equations._normal_terms``.
    """
    n = masses.size
    center = np.empty(3)
    force = np.empty((3, 3))
    u = np.empty((3, 3))
    p = np.empty((3, 3))
    coupling = np.empty((3, 3))
    grad_p = np.empty((3, 3))
    grad_u = np.empty((3, 3))
    normal = np.empty(3)
    for b in range(n):
        _body_forces(b, site_forces, coordinates, site_start, center, force)
        for d in range(3):
            out[3 * b + d] = y[3 * n + 3 * b + d] / masses[b]
            out[3 * n + 3 * b + d] = center[d]
        for k in range(3):
            for d in range(3):
                u[k, d] = y[6 * n + 9 * b + 3 * k + d]
                p[k, d] = y[15 * n + 9 * b + 3 * k + d]
                grad_p[k, d] = 0.0
                grad_u[k, d] = 0.0
        for i in range(3):
            for k in range(3):
                pu_ik = 0.0
                pu_ki = 0.0
                for d in range(3):
                    pu_ik += p[i, d] * u[k, d]
                    pu_ki += p[k, d] * u[i, d]
                coupling[i, k] = (pu_ik - pu_ki) * weights[b, i, k]
        m = n_axes[b]
        if m == 2:
            normal[0] = u[0, 1] * u[1, 2] - u[0, 2] * u[1, 1]
            normal[1] = u[0, 2] * u[1, 0] - u[0, 0] * u[1, 2]
            normal[2] = u[0, 0] * u[1, 1] - u[0, 1] * u[1, 0]
            for i in range(2):
                along = p[i, 0] * normal[0] + p[i, 1] * normal[1] + p[i, 2] * normal[2]
                scaled = along / lambdas[b, i]
                for d in range(3):
                    grad_p[i, d] = scaled * normal[d]
                # d(p.(u0 x u1))/du0 = u1 x p ; d(p.(u0 x u1))/du1 = p x u0
                grad_u[0, 0] += scaled * (u[1, 1] * p[i, 2] - u[1, 2] * p[i, 1])
                grad_u[0, 1] += scaled * (u[1, 2] * p[i, 0] - u[1, 0] * p[i, 2])
                grad_u[0, 2] += scaled * (u[1, 0] * p[i, 1] - u[1, 1] * p[i, 0])
                grad_u[1, 0] += scaled * (p[i, 1] * u[0, 2] - p[i, 2] * u[0, 1])
                grad_u[1, 1] += scaled * (p[i, 2] * u[0, 0] - p[i, 0] * u[0, 2])
                grad_u[1, 2] += scaled * (p[i, 0] * u[0, 1] - p[i, 1] * u[0, 0])
        elif m == 1:
            inverse = 1.0 / lambdas[b, 0]
            uu = u[0, 0] * u[0, 0] + u[0, 1] * u[0, 1] + u[0, 2] * u[0, 2]
            pp = p[0, 0] * p[0, 0] + p[0, 1] * p[0, 1] + p[0, 2] * p[0, 2]
            pu = p[0, 0] * u[0, 0] + p[0, 1] * u[0, 1] + p[0, 2] * u[0, 2]
            for d in range(3):
                grad_p[0, d] = (uu * p[0, d] - pu * u[0, d]) * inverse
                grad_u[0, d] = (pp * u[0, d] - pu * p[0, d]) * inverse
        for i in range(3):
            for d in range(3):
                velocity = grad_p[i, d]
                rate = force[i, d] - grad_u[i, d]
                for k in range(3):
                    velocity += coupling[i, k] * u[k, d]
                    rate += coupling[i, k] * p[k, d]
                if i >= m:
                    velocity = 0.0
                    rate = 0.0
                out[6 * n + 9 * b + 3 * i + d] = velocity
                out[15 * n + 9 * b + 3 * i + d] = rate


@_jit
def adams_predict_sites(z, predicted, coordinates, site_start, sites):
    """predicted = P z (the Adams prediction of the whole state history) and the sites at its state row."""
    n = site_start.size - 1
    rows, size = z.shape
    for j in range(rows):
        for i in range(size):
            predicted[j, i] = z[j, i]
    _shift(predicted)
    site_positions(predicted[0], 0, predicted[0], 6 * n, coordinates, site_start, sites)


@_jit
def adams_correct(predicted, corrector, h, derivative, corrected, coordinates, site_start, sites):
    """corrected = predicted + l (h f - predicted_1), and the sites at its state row (either form: R, U at 0, 6n)."""
    n = site_start.size - 1
    rows, size = predicted.shape
    residuals = np.empty(size)
    for i in range(size):
        residuals[i] = h * derivative[i] - predicted[1, i]
    for j in range(rows):
        coefficient = corrector[j]
        for i in range(size):
            corrected[j, i] = predicted[j, i] + coefficient * residuals[i]
    site_positions(corrected[0], 0, corrected[0], 6 * n, coordinates, site_start, sites)


@_helper
def _correct_body_axes(a, m, gram, delta, new):
    """(4.1)-(4.2) on the first ``m`` rows of ``a`` in place; ``gram`` holds u_i.u_j on entry and on return."""
    for i in range(m):
        for j in range(m):
            target = 1.0 if i == j else 0.0
            delta[i, j] = (target - gram[i, j]) / (gram[i, i] + gram[j, j])
    # Only the dynamical rows move (delta is zero elsewhere; the completion rebuilds the others).
    for i in range(m):
        for d in range(3):
            total = a[i, d]
            for k in range(m):
                total += delta[i, k] * a[k, d]
            new[i, d] = total
    for i in range(m):
        for d in range(3):
            a[i, d] = new[i, d]
    for i in range(m):
        for j in range(m):
            gram[i, j] = a[i, 0] * a[j, 0] + a[i, 1] * a[j, 1] + a[i, 2] * a[j, 2]


@_helper
def _deviation(gram, m):
    worst = 0.0
    for i in range(m):
        for j in range(m):
            value = abs(gram[i, j] - (1.0 if i == j else 0.0))
            if value > worst:
                worst = value
    return worst


@_helper
def _correct_body(a, v, m, correct, lagrangian, gram, delta, scratch, eps, work):
    """Deviation of the axes ``a`` (first ``m`` rows), then (4.1)-(4.2) to round-off and in the Lagrangian
    form (4.3)-(4.4) on ``v``, in place; returns the deviations before and after."""
    for i in range(m):
        for j in range(m):
            gram[i, j] = a[i, 0] * a[j, 0] + a[i, 1] * a[j, 1] + a[i, 2] * a[j, 2]
    first = _deviation(gram, m)
    deviation = first
    if correct:
        for _ in range(4):
            _correct_body_axes(a, m, gram, delta, scratch)
            deviation = _deviation(gram, m)
            if deviation <= _ROUND_OFF:
                break
        if lagrangian:
            # (4.3)-(4.4): eps_ij = -(u_i.u_j-dot + u_j.u_i-dot) / 2 over dynamical pairs.
            for i in range(m):
                for j in range(m):
                    eps[i, j] = -0.5 * (
                        a[i, 0] * v[j, 0]
                        + a[i, 1] * v[j, 1]
                        + a[i, 2] * v[j, 2]
                        + a[j, 0] * v[i, 0]
                        + a[j, 1] * v[i, 1]
                        + a[j, 2] * v[i, 2]
                    )
            for i in range(m):
                for d in range(3):
                    extra = 0.0
                    for k in range(m):
                        extra += eps[i, k] * a[k, d]
                    work[d] = extra
                for d in range(3):
                    v[i, d] += work[d]
    return first, deviation


@_helper
def _cross_into(a, b, out):
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@_helper
def _finite(x):
    """False exactly for NaN and infinities."""
    return abs(x) <= _LARGEST


@_helper
def _finish_planar(raw, old, out, o, q, radius, correct, lagrangian):
    """:func:`finish_step` for one planar body (two dynamical axes), in scalars.

    The axes' rows start at ``o``, their rates' at ``q``; returns (raw finite, radius * ||change||,
    deviation before, deviation after, corrected finite). The same arithmetic as the general
    path, written out so that it stays in registers (several times faster than small arrays).
    """
    finite = True
    for j in range(9):
        finite &= _finite(raw[o + j]) and _finite(raw[q + j])
    u00, u01, u02, u10, u11, u12 = raw[o], raw[o + 1], raw[o + 2], raw[o + 3], raw[o + 4], raw[o + 5]
    v00, v01, v02, v10, v11, v12 = raw[q], raw[q + 1], raw[q + 2], raw[q + 3], raw[q + 4], raw[q + 5]
    change = (
        (u00 - old[o]) ** 2
        + (u01 - old[o + 1]) ** 2
        + (u02 - old[o + 2]) ** 2
        + (u10 - old[o + 3]) ** 2
        + (u11 - old[o + 4]) ** 2
        + (u12 - old[o + 5]) ** 2
    )
    g00 = u00 * u00 + u01 * u01 + u02 * u02
    g11 = u10 * u10 + u11 * u11 + u12 * u12
    g01 = u00 * u10 + u01 * u11 + u02 * u12
    first = max(abs(g00 - 1.0), abs(g11 - 1.0), abs(g01))
    deviation = first
    if correct:
        for _ in range(4):
            # (4.2): delta_ij = (delta_ij - u_i.u_j) / (|u_i|^2 + |u_j|^2); (4.1): u_i += sum_k delta_ik u_k.
            d00 = (1.0 - g00) / (g00 + g00)
            d11 = (1.0 - g11) / (g11 + g11)
            d01 = (0.0 - g01) / (g00 + g11)
            u00, u01, u02, u10, u11, u12 = (
                u00 + (d00 * u00 + d01 * u10),
                u01 + (d00 * u01 + d01 * u11),
                u02 + (d00 * u02 + d01 * u12),
                u10 + (d01 * u00 + d11 * u10),
                u11 + (d01 * u01 + d11 * u11),
                u12 + (d01 * u02 + d11 * u12),
            )
            g00 = u00 * u00 + u01 * u01 + u02 * u02
            g11 = u10 * u10 + u11 * u11 + u12 * u12
            g01 = u00 * u10 + u01 * u11 + u02 * u12
            deviation = max(abs(g00 - 1.0), abs(g11 - 1.0), abs(g01))
            if deviation <= _ROUND_OFF:
                break
        if lagrangian:
            # (4.3)-(4.4): eps_ij = -(u_i.u_j-dot + u_j.u_i-dot) / 2, u_i-dot += sum_k eps_ik u_k.
            e00 = -(u00 * v00 + u01 * v01 + u02 * v02)
            e11 = -(u10 * v10 + u11 * v11 + u12 * v12)
            e01 = -0.5 * ((u00 * v10 + u01 * v11 + u02 * v12) + (u10 * v00 + u11 * v01 + u12 * v02))
            v00, v01, v02, v10, v11, v12 = (
                v00 + (e00 * u00 + e01 * u10),
                v01 + (e00 * u01 + e01 * u11),
                v02 + (e00 * u02 + e01 * u12),
                v10 + (e01 * u00 + e11 * u10),
                v11 + (e01 * u01 + e11 * u11),
                v12 + (e01 * u02 + e11 * u12),
            )
    # Completion: u_3 = u_1 x u_2 and, in the Lagrangian form, u_3-dot = u_1-dot x u_2 + u_1 x u_2-dot.
    out[o], out[o + 1], out[o + 2], out[o + 3], out[o + 4], out[o + 5] = u00, u01, u02, u10, u11, u12
    out[o + 6] = u01 * u12 - u02 * u11
    out[o + 7] = u02 * u10 - u00 * u12
    out[o + 8] = u00 * u11 - u01 * u10
    if lagrangian:
        out[q], out[q + 1], out[q + 2], out[q + 3], out[q + 4], out[q + 5] = v00, v01, v02, v10, v11, v12
        out[q + 6] = (v01 * u12 - v02 * u11) + (u01 * v12 - u02 * v11)
        out[q + 7] = (v02 * u10 - v00 * u12) + (u02 * v10 - u00 * v12)
        out[q + 8] = (v00 * u11 - v01 * u10) + (u00 * v11 - u01 * v10)
    else:
        for j in range(9):
            out[q + j] = raw[q + j]
    finite_out = True
    for j in range(9):
        finite_out &= _finite(out[o + j]) and _finite(out[q + j])
    return finite, radius * math.sqrt(change), first, deviation, finite_out


@_helper
def _finish_spatial(raw, old, out, o, q, radius, correct, lagrangian):
    """:func:`finish_step` for one 3-D body (three dynamical axes), in scalars; as :func:`_finish_planar`."""
    finite = True
    for j in range(9):
        finite &= _finite(raw[o + j]) and _finite(raw[q + j])
    u00, u01, u02, u10, u11, u12 = raw[o], raw[o + 1], raw[o + 2], raw[o + 3], raw[o + 4], raw[o + 5]
    u20, u21, u22 = raw[o + 6], raw[o + 7], raw[o + 8]
    v00, v01, v02, v10, v11, v12 = raw[q], raw[q + 1], raw[q + 2], raw[q + 3], raw[q + 4], raw[q + 5]
    v20, v21, v22 = raw[q + 6], raw[q + 7], raw[q + 8]
    change = 0.0
    for j in range(9):
        change += (raw[o + j] - old[o + j]) ** 2
    g00 = u00 * u00 + u01 * u01 + u02 * u02
    g11 = u10 * u10 + u11 * u11 + u12 * u12
    g22 = u20 * u20 + u21 * u21 + u22 * u22
    g01 = u00 * u10 + u01 * u11 + u02 * u12
    g02 = u00 * u20 + u01 * u21 + u02 * u22
    g12 = u10 * u20 + u11 * u21 + u12 * u22
    first = max(abs(g00 - 1.0), abs(g11 - 1.0), abs(g22 - 1.0), abs(g01), abs(g02), abs(g12))
    deviation = first
    if correct:
        for _ in range(4):
            d00 = (1.0 - g00) / (g00 + g00)
            d11 = (1.0 - g11) / (g11 + g11)
            d22 = (1.0 - g22) / (g22 + g22)
            d01 = (0.0 - g01) / (g00 + g11)
            d02 = (0.0 - g02) / (g00 + g22)
            d12 = (0.0 - g12) / (g11 + g22)
            u00, u01, u02, u10, u11, u12, u20, u21, u22 = (
                u00 + (d00 * u00 + d01 * u10 + d02 * u20),
                u01 + (d00 * u01 + d01 * u11 + d02 * u21),
                u02 + (d00 * u02 + d01 * u12 + d02 * u22),
                u10 + (d01 * u00 + d11 * u10 + d12 * u20),
                u11 + (d01 * u01 + d11 * u11 + d12 * u21),
                u12 + (d01 * u02 + d11 * u12 + d12 * u22),
                u20 + (d02 * u00 + d12 * u10 + d22 * u20),
                u21 + (d02 * u01 + d12 * u11 + d22 * u21),
                u22 + (d02 * u02 + d12 * u12 + d22 * u22),
            )
            g00 = u00 * u00 + u01 * u01 + u02 * u02
            g11 = u10 * u10 + u11 * u11 + u12 * u12
            g22 = u20 * u20 + u21 * u21 + u22 * u22
            g01 = u00 * u10 + u01 * u11 + u02 * u12
            g02 = u00 * u20 + u01 * u21 + u02 * u22
            g12 = u10 * u20 + u11 * u21 + u12 * u22
            deviation = max(abs(g00 - 1.0), abs(g11 - 1.0), abs(g22 - 1.0), abs(g01), abs(g02), abs(g12))
            if deviation <= _ROUND_OFF:
                break
        if lagrangian:
            m00 = u00 * v00 + u01 * v01 + u02 * v02
            m11 = u10 * v10 + u11 * v11 + u12 * v12
            m22 = u20 * v20 + u21 * v21 + u22 * v22
            m01 = u00 * v10 + u01 * v11 + u02 * v12
            m10 = u10 * v00 + u11 * v01 + u12 * v02
            m02 = u00 * v20 + u01 * v21 + u02 * v22
            m20 = u20 * v00 + u21 * v01 + u22 * v02
            m12 = u10 * v20 + u11 * v21 + u12 * v22
            m21 = u20 * v10 + u21 * v11 + u22 * v12
            e00, e11, e22 = -m00, -m11, -m22
            e01, e02, e12 = -0.5 * (m01 + m10), -0.5 * (m02 + m20), -0.5 * (m12 + m21)
            v00, v01, v02, v10, v11, v12, v20, v21, v22 = (
                v00 + (e00 * u00 + e01 * u10 + e02 * u20),
                v01 + (e00 * u01 + e01 * u11 + e02 * u21),
                v02 + (e00 * u02 + e01 * u12 + e02 * u22),
                v10 + (e01 * u00 + e11 * u10 + e12 * u20),
                v11 + (e01 * u01 + e11 * u11 + e12 * u21),
                v12 + (e01 * u02 + e11 * u12 + e12 * u22),
                v20 + (e02 * u00 + e12 * u10 + e22 * u20),
                v21 + (e02 * u01 + e12 * u11 + e22 * u21),
                v22 + (e02 * u02 + e12 * u12 + e22 * u22),
            )
    out[o], out[o + 1], out[o + 2], out[o + 3], out[o + 4], out[o + 5] = u00, u01, u02, u10, u11, u12
    out[o + 6], out[o + 7], out[o + 8] = u20, u21, u22
    out[q], out[q + 1], out[q + 2], out[q + 3], out[q + 4], out[q + 5] = v00, v01, v02, v10, v11, v12
    out[q + 6], out[q + 7], out[q + 8] = v20, v21, v22
    finite_out = True
    for j in range(9):
        finite_out &= _finite(out[o + j]) and _finite(out[q + j])
    return finite, radius * math.sqrt(change), first, deviation, finite_out


@_jit
def finish_step(raw, old, radii, n_axes, correct, lagrangian, out, figures):
    """The checks, the section-4 correction and the completion of a step's raw result, in one pass.

    ``raw`` and ``old`` are states (R, rate, U, axis rate) of the same layout, the scheme's raw
    result and the stored state before the step; ``out`` receives the corrected, completed state.
    ``correct``: apply (4.1)-(4.2) repeatedly to round-off (at most 4 times per body), and in the
    Lagrangian form (4.3)-(4.4); otherwise the completion only. ``lagrangian``: the axis rate is
    u-dot (corrected and completed); otherwise it is the momenta p, left as they are.

    ``figures`` receives: [0] 0 if every entry of ``raw`` is finite, else NaN, [1] the largest
    |R - R_old| component, [2] the largest radius * ||change of the dynamical rows||, [3] the
    deviation max |u_i.u_j - delta_ij| of the raw axes, [4] that of the stored axes, [5] as [0]
    for ``out``. Planar and 3-D bodies go through scalar versions of the same arithmetic
    (:func:`_finish_planar`, :func:`_finish_spatial`), linear bodies and points through small arrays.
    """
    n = radii.size
    finite = True
    finite_out = True
    moved = 0.0
    turned = 0.0
    before = 0.0
    after = 0.0
    a = np.empty((3, 3))
    v = np.empty((3, 3))
    gram = np.empty((3, 3))
    delta = np.empty((3, 3))
    scratch = np.empty((3, 3))
    eps = np.empty((3, 3))
    work = np.empty(3)
    omega = np.empty(3)
    for b in range(n):
        for d in range(3):
            i = 3 * b + d
            finite &= _finite(raw[i]) and _finite(raw[3 * n + i])
            step = abs(raw[i] - old[i])
            if step > moved:
                moved = step
            out[i] = raw[i]
            out[3 * n + i] = raw[3 * n + i]
            finite_out &= _finite(out[i]) and _finite(out[3 * n + i])
        m = n_axes[b]
        if m >= 2:
            # Planar and 3-D bodies, the usual molecules, in scalars; linear bodies and points below.
            o = 6 * n + 9 * b
            if m == 2:
                ok, rotated, first, deviation, ok_out = _finish_planar(
                    raw, old, out, o, 9 * n + o, radii[b], correct, lagrangian
                )
            else:
                ok, rotated, first, deviation, ok_out = _finish_spatial(
                    raw, old, out, o, 9 * n + o, radii[b], correct, lagrangian
                )
            finite &= ok
            finite_out &= ok_out
            turned = max(turned, rotated)
            before = max(before, first)
            after = max(after, deviation)
            continue
        change = 0.0
        for k in range(3):
            for d in range(3):
                i = 6 * n + 9 * b + 3 * k + d
                a[k, d] = raw[i]
                v[k, d] = raw[9 * n + i]
                finite &= _finite(a[k, d]) and _finite(v[k, d])
                if k < m:
                    change += (a[k, d] - old[i]) ** 2
        rotated = radii[b] * math.sqrt(change)
        if rotated > turned:
            turned = rotated
        # The body's kind as a constant: the inlined helper's loops then have fixed lengths and unroll.
        if m == 1:
            first, deviation = _correct_body(a, v, 1, correct, lagrangian, gram, delta, scratch, eps, work)
        else:
            first, deviation = 0.0, 0.0
        if first > before:
            before = first
        if deviation > after:
            after = deviation
        # Completion of the non-dynamical rows (correction.complete_axes).
        if m == 2:
            _cross_into(a[0], a[1], a[2])
            if lagrangian:
                _cross_into(v[0], a[1], work)
                x0, x1, x2 = work[0], work[1], work[2]
                _cross_into(a[0], v[1], work)
                v[2, 0] = x0 + work[0]
                v[2, 1] = x1 + work[1]
                v[2, 2] = x2 + work[2]
        elif m == 1:
            along = a[1, 0] * a[0, 0] + a[1, 1] * a[0, 1] + a[1, 2] * a[0, 2]
            for d in range(3):
                work[d] = a[1, d] - along * a[0, d]
            size = math.sqrt(work[0] ** 2 + work[1] ** 2 + work[2] ** 2)
            if not size > 0.5:
                # The coordinate axis least aligned with u_1 (the first of equals, as np.argmin).
                best = 0
                for d in range(1, 3):
                    if abs(a[0, d]) < abs(a[0, best]):
                        best = d
                along = a[0, best]
                for d in range(3):
                    work[d] = (1.0 if d == best else 0.0) - along * a[0, d]
                size = math.sqrt(work[0] ** 2 + work[1] ** 2 + work[2] ** 2)
            for d in range(3):
                a[1, d] = work[d] / size
            _cross_into(a[0], a[1], a[2])
            if lagrangian:
                _cross_into(a[0], v[0], omega)
                _cross_into(omega, a[1], v[1])
                _cross_into(omega, a[2], v[2])
        elif m == 0:
            for k in range(3):
                for d in range(3):
                    a[k, d] = 1.0 if k == d else 0.0
                    if lagrangian:
                        v[k, d] = 0.0
        for k in range(3):
            for d in range(3):
                i = 6 * n + 9 * b + 3 * k + d
                out[i] = a[k, d]
                out[9 * n + i] = v[k, d]
                finite_out &= _finite(a[k, d]) and _finite(v[k, d])
    figures[0] = 0.0 if finite else math.nan
    figures[1] = moved
    figures[2] = turned
    figures[3] = before
    figures[4] = after
    figures[5] = 0.0 if finite_out else math.nan


@_jit
def splitting_state(y, row, masses, n_axes, centers, momenta, axes, angular, center_forces, axis_forces):
    """The splitting scheme's state from the corrected y = (R, R-dot, U, U-dot) and its history row.

    P = m R-dot; the forces and L_k from the row (F_R, L, F_k, 0); a linear body's frame is rebuilt
    from u_1 alone (as ``complete_axes`` does from a frame without u_2) and its row holds L in the
    space frame, whose body components are taken in that frame.
    """
    n = masses.size
    space = np.empty(3)
    for b in range(n):
        for d in range(3):
            centers[b, d] = y[3 * b + d]
            momenta[b, d] = y[3 * n + 3 * b + d] * masses[b]
            center_forces[b, d] = row[3 * b + d]
            angular[b, d] = row[3 * n + 3 * b + d]
            for k in range(3):
                axes[b, k, d] = y[6 * n + 9 * b + 3 * k + d]
                axis_forces[b, k, d] = row[6 * n + 9 * b + 3 * k + d]
        if n_axes[b] == 1:
            best = 0
            for d in range(1, 3):
                if abs(axes[b, 0, d]) < abs(axes[b, 0, best]):
                    best = d
            along = axes[b, 0, best]
            for d in range(3):
                axes[b, 1, d] = (1.0 if d == best else 0.0) - along * axes[b, 0, d]
            size = math.sqrt(axes[b, 1, 0] ** 2 + axes[b, 1, 1] ** 2 + axes[b, 1, 2] ** 2)
            for d in range(3):
                axes[b, 1, d] /= size
            _cross_into(axes[b, 0], axes[b, 1], axes[b, 2])
            for d in range(3):
                space[d] = angular[b, d]
            for j in range(3):
                angular[b, j] = axes[b, j, 0] * space[0] + axes[b, j, 1] * space[1] + axes[b, j, 2] * space[2]
            angular[b, 0] = 0.0


@_jit
def kick(momenta, angular, axes, center_forces, axis_forces, n_axes, duration):
    """Flow of the potential for a time t at fixed (R, U): P += t F_R, L_j += t u_j.tau, tau = sum_k u_k x F_k."""
    tau = np.empty(3)
    for b in range(momenta.shape[0]):
        for d in range(3):
            momenta[b, d] += duration * center_forces[b, d]
        for d in range(3):
            tau[d] = 0.0
        for k in range(3):
            tau[0] += axes[b, k, 1] * axis_forces[b, k, 2] - axes[b, k, 2] * axis_forces[b, k, 1]
            tau[1] += axes[b, k, 2] * axis_forces[b, k, 0] - axes[b, k, 0] * axis_forces[b, k, 2]
            tau[2] += axes[b, k, 0] * axis_forces[b, k, 1] - axes[b, k, 1] * axis_forces[b, k, 0]
        for j in range(3):
            angular[b, j] += duration * (axes[b, j, 0] * tau[0] + axes[b, j, 1] * tau[1] + axes[b, j, 2] * tau[2])
        if n_axes[b] == 1:
            angular[b, 0] = 0.0
        elif n_axes[b] == 0:
            for j in range(3):
                angular[b, j] = 0.0


@_helper
def _principal_rotation(axes, angular, inertia, b, axis, duration):
    """Rotation about u_k by duration L_k / I_k (``splitting.principal_axis_rotation``) of body ``b``."""
    i = (axis + 1) % 3
    j = (axis + 2) % 3
    angle = duration * angular[b, axis] / inertia[b, axis]
    s = math.sin(angle)
    v = 2.0 * math.sin(0.5 * angle) ** 2
    for d in range(3):
        u_i = axes[b, i, d]
        u_j = axes[b, j, d]
        axes[b, i, d] = u_i + (s * u_j - v * u_i)
        axes[b, j, d] = u_j - (s * u_i + v * u_j)
    l_i = angular[b, i]
    l_j = angular[b, j]
    angular[b, i] = l_i + (s * l_j - v * l_i)
    angular[b, j] = l_j - (s * l_i + v * l_j)


@_jit
def rotor_translation_flow(centers, momenta, axes, angular, masses, inertia, lambdas, n_axes, sequence, duration):
    """Free flow for ``duration``: R += t P / m, and the rotor flows (``splitting.rotor_flow``) of every body.

    ``sequence`` (n_rotations, 2) holds the axis index and the fraction of the step of each rotation
    of 3-D and planar bodies; linear bodies turn about L by t |L| / lambda_1 (Rodrigues).
    """
    increment = np.empty((3, 3))
    rotated = np.empty((3, 3))
    for b in range(masses.size):
        for d in range(3):
            centers[b, d] = centers[b, d] + duration * momenta[b, d] / masses[b]
        m = n_axes[b]
        if m >= 2:
            for r in range(sequence.shape[0]):
                _principal_rotation(axes, angular, inertia, b, int(sequence[r, 0]), sequence[r, 1] * duration)
        elif m == 1:
            size = math.hypot(angular[b, 1], angular[b, 2])
            a = angular[b, 1] / size if size > 0 else 0.0
            c = angular[b, 2] / size if size > 0 else 0.0
            angle = duration * size / lambdas[b, 0]
            s = math.sin(angle)
            v = 2.0 * math.sin(0.5 * angle) ** 2
            increment[0, 0] = -v
            increment[0, 1] = s * c
            increment[0, 2] = -s * a
            increment[1, 0] = -s * c
            increment[1, 1] = -v * c * c
            increment[1, 2] = v * a * c
            increment[2, 0] = s * a
            increment[2, 1] = v * a * c
            increment[2, 2] = -v * a * a
            for k in range(3):
                for d in range(3):
                    total = 0.0
                    for q in range(3):
                        total += increment[k, q] * axes[b, q, d]
                    rotated[k, d] = axes[b, k, d] + total
            for k in range(3):
                for d in range(3):
                    axes[b, k, d] = rotated[k, d]


@_jit
def splitting_output(centers, momenta, axes, angular, center_forces, axis_forces, masses, inertia, n_axes, y, row):
    """y = (R, P / m, U, u_k-dot = omega x u_k) with omega_j = L_j / I_j, and the history row (F_R, L, F_k, 0).

    The row holds a linear body's L in the space frame, sum_j L_j u_j.
    """
    n = masses.size
    omega = np.empty(3)
    for b in range(n):
        for d in range(3):
            y[3 * b + d] = centers[b, d]
            y[3 * n + 3 * b + d] = momenta[b, d] / masses[b]
            row[3 * b + d] = center_forces[b, d]
        for d in range(3):
            omega[d] = 0.0
        for j in range(3):
            rate = angular[b, j] / inertia[b, j] if inertia[b, j] > 0 else 0.0
            for d in range(3):
                omega[d] += rate * axes[b, j, d]
        for k in range(3):
            base = 6 * n + 9 * b + 3 * k
            y[base + 0] = axes[b, k, 0]
            y[base + 1] = axes[b, k, 1]
            y[base + 2] = axes[b, k, 2]
            y[9 * n + base + 0] = omega[1] * axes[b, k, 2] - omega[2] * axes[b, k, 1]
            y[9 * n + base + 1] = omega[2] * axes[b, k, 0] - omega[0] * axes[b, k, 2]
            y[9 * n + base + 2] = omega[0] * axes[b, k, 1] - omega[1] * axes[b, k, 0]
            for d in range(3):
                row[base + d] = axis_forces[b, k, d]
                row[9 * n + base + d] = 0.0
        if n_axes[b] == 1:
            for d in range(3):
                row[3 * n + 3 * b + d] = (
                    angular[b, 0] * axes[b, 0, d] + angular[b, 1] * axes[b, 1, d] + angular[b, 2] * axes[b, 2, d]
                )
        else:
            for d in range(3):
                row[3 * n + 3 * b + d] = angular[b, d]
