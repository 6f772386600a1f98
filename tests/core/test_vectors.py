"""The small vector helpers against NumPy's own routines."""

from __future__ import annotations

import numpy as np

from omm_axes.core.vectors import cross, row_dots


def test_cross_matches_numpy_with_and_without_out():
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(2, 5, 4, 3))
    expected = np.cross(a, b)
    np.testing.assert_allclose(cross(a, b), expected, rtol=1e-15, atol=1e-15)
    out = np.full_like(a, np.nan)
    assert cross(a, b, out=out) is out
    np.testing.assert_array_equal(out, cross(a, b))


def test_row_dots_is_the_product_with_the_transpose():
    rng = np.random.default_rng(2)
    a, b = rng.normal(size=(2, 6, 3, 3))
    np.testing.assert_allclose(row_dots(a, b), np.einsum("nid,nkd->nik", a, b), rtol=1e-14, atol=1e-15)
