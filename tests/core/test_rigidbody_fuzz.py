"""Property test of RigidBody.from_sites: every site set becomes an exact body or a one-line refusal."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings

from omm_axes import RigidBody
from tests.shapes import site_sets


@settings(max_examples=200, deadline=None)
@given(site_sets())
def test_sites_are_reproduced_exactly_or_refused_in_one_line(sites):
    masses, positions = sites
    try:
        body = RigidBody.from_sites(masses, positions)
    except ValueError as error:
        assert "\n" not in str(error)
        return
    np.testing.assert_allclose(body.site_positions(body.center, body.axes), positions, rtol=0, atol=1e-12)
    assert np.all(body.lambdas[: body.n_axes] > 0) and np.all(body.lambdas[body.n_axes :] == 0)
