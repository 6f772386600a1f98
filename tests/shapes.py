"""Hypothesis strategies for site sets of every shape class, near-degenerate ones included."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from tests.bodies import random_rotation


@st.composite
def site_sets(draw, max_sites: int = 6):
    """(masses, positions): masses 0.5..200 dalton; linear, planar, 3-D or nearly linear/planar; any orientation."""
    n_sites = draw(st.integers(2, max_sites))
    masses = np.array(draw(st.lists(st.floats(0.5, 200.0), min_size=n_sites, max_size=n_sites)))
    shape = draw(st.sampled_from(["linear", "planar", "3d", "near_linear", "near_planar"]))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    local = np.zeros((n_sites, 3))
    local[:, 0] = np.sort(rng.uniform(-0.2, 0.2, n_sites))
    if shape in ("planar", "3d", "near_planar"):
        local[:, 1] = rng.uniform(-0.2, 0.2, n_sites)
    if shape == "3d":
        local[:, 2] = rng.uniform(-0.2, 0.2, n_sites)
    if shape.startswith("near"):
        offset = 10.0 ** draw(st.floats(-9.0, -2.0))
        local[draw(st.integers(0, n_sites - 1)), 1 if shape == "near_linear" else 2] += offset
    center = rng.uniform(-5.0, 5.0, 3)
    return masses, center + local @ random_rotation(rng).T
