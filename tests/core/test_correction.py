"""Section 4: the drift correction, the exact orthonormalization, and the diagnostics."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import polar

from omm_axes.core import correction as corr
from tests.bodies import random_rotation


def _frames(n, rng):
    return np.array([random_rotation(rng).T for _ in range(n)])


def _perturbed(frames, size, rng):
    return frames + size * rng.normal(size=frames.shape)


ALL = np.ones((8, 3), dtype=bool)


def test_paper_correction_reaches_machine_precision():
    rng = np.random.default_rng(0)
    axes = _perturbed(_frames(8, rng), 1e-9, rng)
    assert corr.constraint_deviation(axes, ALL).max() > 1e-10
    corrected = corr.correct_axes(axes, ALL)
    assert corr.constraint_deviation(corrected, ALL).max() <= 1e-14


def test_paper_correction_residual_is_second_order():
    rng = np.random.default_rng(1)
    frames = _frames(8, rng)
    noise = rng.normal(size=frames.shape)
    residuals = [
        corr.constraint_deviation(corr.correct_axes(frames + e * noise, ALL), ALL).max() for e in (1e-3, 1e-4)
    ]
    assert residuals[0] / residuals[1] == pytest.approx(100, rel=0.3)


def test_paper_correction_agrees_with_exact_orthonormalization_to_second_order():
    rng = np.random.default_rng(2)
    frames = _frames(8, rng)
    noise = rng.normal(size=frames.shape)
    differences = []
    for size in (1e-3, 1e-4):
        axes = frames + size * noise
        differences.append(np.abs(corr.correct_axes(axes, ALL) - corr.orthonormalize_axes(axes, ALL)).max())
    assert differences[0] / differences[1] == pytest.approx(100, rel=0.3)


def test_exact_orthonormalization_is_the_closest_frame():
    """(U U^T)^(-1/2) U is the orthogonal factor of the polar decomposition of U (an independent solution)."""
    rng = np.random.default_rng(3)
    axes = _perturbed(_frames(8, rng), 0.1, rng)
    result = corr.orthonormalize_axes(axes, ALL)
    for b in range(8):
        orthogonal, _ = polar(axes[b], side="left")
        np.testing.assert_allclose(result[b], orthogonal, atol=1e-13)
    assert corr.constraint_deviation(result, ALL).max() < 1e-14


def test_velocity_correction_makes_velocities_tangent():
    rng = np.random.default_rng(4)
    axes = corr.orthonormalize_axes(_perturbed(_frames(8, rng), 1e-6, rng), ALL)
    omega = rng.normal(size=(8, 1, 3))
    velocity = np.cross(omega, axes) + 1e-6 * rng.normal(size=axes.shape)
    assert corr.velocity_constraint_deviation(axes, velocity, ALL).max() > 1e-8
    corrected = corr.correct_axes_velocity(axes, velocity, ALL)
    assert corr.velocity_constraint_deviation(axes, corrected, ALL).max() <= 1e-14
    # Only the non-tangent part is removed: a tangent velocity is left alone.
    tangent = np.cross(omega, axes)
    np.testing.assert_allclose(corr.correct_axes_velocity(axes, tangent, ALL), tangent, atol=1e-15)


def test_only_dynamical_axes_are_corrected_and_completion_rebuilds_the_rest():
    rng = np.random.default_rng(5)
    frames = _frames(4, rng)
    n_axes = np.array([3, 2, 1, 2])
    dynamical = np.arange(3)[None, :] < n_axes[:, None]
    axes = frames + 1e-9 * rng.normal(size=frames.shape)
    axes[~dynamical] = rng.normal(size=(int((~dynamical).sum()), 3))  # junk in non-dynamical rows
    corrected = corr.correct_axes(axes, dynamical)
    assert corr.constraint_deviation(corrected, dynamical).max() <= 1e-14
    omega = rng.normal(size=(4, 3))
    velocity = np.cross(omega[:, None, :], corrected)
    completed, completed_velocity = corr.complete_axes(corrected, n_axes, velocity)
    np.testing.assert_allclose(
        np.einsum("bij,bkj->bik", completed, completed), np.tile(np.eye(3), (4, 1, 1)), atol=1e-14
    )
    np.testing.assert_allclose(np.linalg.det(completed), 1.0, atol=1e-14)
    np.testing.assert_allclose(completed[dynamical], corrected[dynamical])
    # Completed velocities are those of a rigid rotation of the whole frame (finite difference of the frame).
    h = 1e-7
    for b in np.flatnonzero(n_axes < 3):
        moved = corrected[b] + h * velocity[b]
        moved_completed, _ = corr.complete_axes(
            corr.orthonormalize_axes(moved[None], dynamical[b][None]), n_axes[b : b + 1]
        )
        k = n_axes[b]
        if k == 2:  # planar: the normal follows u_1 x u_2 exactly
            fd = (moved_completed[0, 2] - completed[b, 2]) / h
            np.testing.assert_allclose(completed_velocity[b, 2], fd, atol=1e-5)
        # linear and planar: the completed frame stays a rigid rotation, u_k-dot . u_l antisymmetric
        products = completed_velocity[b] @ completed[b].T
        np.testing.assert_allclose(products + products.T, 0.0, atol=1e-12)


def test_repeated_correction_reaches_round_off_after_a_large_error():
    """After a step across a force discontinuity the deviation can be ~1e-4; one pass leaves ~1e-8."""
    rng = np.random.default_rng(6)
    axes = _perturbed(_frames(8, rng), 1e-4, rng)
    assert corr.constraint_deviation(corr.correct_axes(axes, ALL), ALL).max() > 1e-10
    assert corr.constraint_deviation(corr.correct_axes_to_round_off(axes, ALL), ALL).max() <= 1e-15


def test_max_constraint_deviation_is_the_largest_per_body_deviation():
    rng = np.random.default_rng(4)
    axes = np.eye(3) + 1e-6 * rng.normal(size=(7, 3, 3))
    dynamical = rng.random((7, 3)) < 0.6
    per_body = corr.constraint_deviation(axes, dynamical)
    assert corr.max_constraint_deviation(axes, dynamical) == per_body.max() > 0
    assert corr.max_constraint_deviation(axes[:0], dynamical[:0]) == 0.0
