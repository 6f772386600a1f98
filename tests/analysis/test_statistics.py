"""block_average against the analytic standard error of the mean of an AR(1) series."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

from omm_axes.analysis.statistics import block_average


def test_block_error_matches_the_analytic_error_of_an_ar1_mean():
    # x_t = phi x_{t-1} + e_t with unit innovations: var x = 1 / (1 - phi^2), and the variance of the mean of
    # n samples is (var x / n) (1 + phi) / (1 - phi) for n >> 1 / (1 - phi). With 20 blocks of 5000 samples
    # (correlation time ~ 10 samples) the block error itself scatters by 1 / sqrt(2 * 19) = 16 % around it;
    # over 40 seeded series the mean of the ratio is within 3 x 16 % / sqrt(40) = 8 % of 1.
    phi, n, blocks = 0.8, 100_000, 20
    expected = np.sqrt(1 / (1 - phi**2) / n * (1 + phi) / (1 - phi))
    ratios, means = [], []
    for seed in range(40):
        noise = np.random.default_rng(seed).standard_normal(n)
        noise[0] /= np.sqrt(1 - phi**2)  # the stationary start
        series = lfilter([1.0], [1.0, -phi], noise)
        mean, error = block_average(series, blocks)
        ratios.append(error / expected)
        means.append(mean)
    assert np.mean(ratios) == pytest.approx(1.0, abs=0.08)
    # The means themselves scatter by the analytic error (chi-square of 40 values within its 99.9 % range).
    assert 0.4 < np.std(means) / expected < 1.6


def test_too_few_samples_and_bad_blocks():
    assert block_average([1.0, 2.0], 5) == (1.5, pytest.approx(float("nan"), nan_ok=True))
    with pytest.raises(ValueError, match="blocks must be at least 2"):
        block_average([1.0, 2.0, 3.0], 1)
