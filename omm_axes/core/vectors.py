"""Small vector helpers for arrays of 3-vectors (last axis of length 3)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["cross", "row_dots"]


def cross(a: NDArray, b: NDArray, out: NDArray | None = None) -> NDArray[np.float64]:
    """a x b over the last axis, with broadcasting; the same as ``np.cross`` without its axis juggling.

    ``out`` (not overlapping a or b) receives the result in place.
    """
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    if out is None:
        return np.stack((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=-1)
    np.subtract(a1 * b2, a2 * b1, out=out[..., 0])
    np.subtract(a2 * b0, a0 * b2, out=out[..., 1])
    np.subtract(a0 * b1, a1 * b0, out=out[..., 2])
    return out


def row_dots(a: NDArray, b: NDArray) -> NDArray[np.float64]:
    """out[..., i, k] = a[..., i, :] . b[..., k, :] for stacks of small matrices.

    The transpose is made contiguous first: batched matmul with a strided operand is
    several times slower for stacks of 3 x 3 matrices.
    """
    return a @ np.ascontiguousarray(np.swapaxes(b, -1, -2))
