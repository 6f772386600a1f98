"""The energy scan: measured orders, the timestep of the paper's figure, the long-range case (``validation`` run)."""

from __future__ import annotations

import json
import math

import pytest
from omm_axes_validation import energy_conservation
from omm_axes_validation.report import energy_scan_section


def test_orders_and_paper_timestep_of_a_power_law():
    timesteps = [4.2, 2.1, 1.05, 0.525]
    variations = [3e-4 * (dt / 4.2) ** 7 for dt in timesteps]
    orders = energy_conservation.orders(timesteps, variations)
    assert [(o["from_fs"], o["to_fs"]) for o in orders] == [(4.2, 2.1), (2.1, 1.05), (1.05, 0.525)]
    assert all(o["order"] == pytest.approx(7.0) for o in orders)
    dt, bracket = energy_conservation.timestep_at(1e-8, timesteps, variations)
    assert dt == pytest.approx(4.2 * (1e-8 / 3e-4) ** (1 / 7))
    assert bracket == [1.05, 0.525]
    assert energy_conservation.timestep_at(1e-12, timesteps, variations) is None  # no extrapolation
    assert energy_conservation.orders([2.1, 1.05], [1e-6, 0.0])[0]["order"] is None


def test_scan_includes_the_long_range_case_with_finite_orders(validation):
    scan = json.loads((validation.folder / "energy_conservation.json").read_text())
    assert scan["quick"] == validation.quick
    assert (validation.folder / "energy_conservation.png").stat().st_size > 1000
    long_range = scan["long_range"]
    assert (long_range["image_sum"], long_range["cutoff"], long_range["switch_distance"]) == (True, 1.8, 1.0)
    assert long_range["temperature"] == 300.0 and len(long_range["timesteps_fs"]) >= 2
    assert long_range in scan["series"]
    assert any(r["settings"]["image_sum"] for r in scan["runs"])
    assert len(long_range["orders"]) == len(long_range["timesteps_fs"]) - 1
    assert all(o["order"] is not None and math.isfinite(o["order"]) for o in long_range["orders"])
    section = "\n".join(energy_scan_section(scan))
    assert "all images, cutoff 1.8 nm, switched from 1.0 nm" in section
