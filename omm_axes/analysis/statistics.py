"""Means of correlated time series with their standard errors from block averages."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["block_average"]


def block_average(values: ArrayLike, blocks: int = 5) -> tuple[float, float]:
    """Mean of a time series and its standard error from the means of ``blocks`` contiguous blocks.

    The error is std(block means, ddof=1) / sqrt(blocks) (Flyvbjerg & Petersen 1989): valid when the
    blocks are longer than the correlation time of the series, so that their means are independent.
    ``np.array_split`` cuts the blocks, so lengths differ by at most one sample.

    Parameters
    ----------
    values : array_like, shape=(n_samples,)
    blocks : int
        At least 2; a series of fewer samples than ``blocks`` has no error (NaN).

    Returns
    -------
    (float, float)
        The mean over all samples and its standard error.
    """
    series = np.asarray(values, dtype=float).ravel()
    if blocks < 2:
        raise ValueError(f"blocks must be at least 2, got {blocks}")
    if series.size == 0:
        return float("nan"), float("nan")
    if series.size < blocks:
        return float(series.mean()), float("nan")
    means = np.array([chunk.mean() for chunk in np.array_split(series, blocks)])
    return float(series.mean()), float(means.std(ddof=1) / math.sqrt(blocks))
