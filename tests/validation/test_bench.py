"""The profiles of validation/bench.py run and report both paths; --smoke never writes into the results."""

from __future__ import annotations

import pytest
from omm_axes_validation import bench


def test_core_profile_reports_both_paths_of_every_scheme():
    pytest.importorskip("numba")
    text = bench.profile_core(molecules_cells=2, steps=5, rounds=1)
    for method, form in bench.CORE_SCHEMES:
        assert f"| {method} | {form} |" in text
        for kernels in ("numba", "numpy"):
            assert f"## cProfile of 5 steps: {method}, {form}, {kernels}" in text
    assert "load average" in text


def test_smoke_refuses_the_results_folder():
    with pytest.raises(SystemExit):
        bench.main(["--smoke", "--output", str(bench.RESULTS)])
