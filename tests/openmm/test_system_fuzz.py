"""Property test of bodies_from_system with every pair distance of the sites constrained."""

from __future__ import annotations

import numpy as np
import openmm
from hypothesis import given, settings

from omm_axes.openmm.system import bodies_from_system
from tests.shapes import site_sets


@settings(max_examples=2000, deadline=None)
@given(site_sets(max_sites=5))
def test_fully_constrained_sites_become_the_constrained_body_or_a_one_line_refusal(sites):
    masses, positions = sites
    system = openmm.System()
    for mass in masses:
        system.addParticle(float(mass))
    pairs = [(i, j) for i in range(len(masses)) for j in range(i + 1, len(masses))]
    distances = np.array([np.linalg.norm(positions[i] - positions[j]) for i, j in pairs])
    for (i, j), distance in zip(pairs, distances, strict=True):
        system.addConstraint(i, j, float(distance))
    try:
        found = bodies_from_system(system, positions)
    except ValueError as error:
        assert "\n" not in str(error)
        return
    assert len(found.bodies) == 1 and found.bodies[0].n_sites == len(masses)
    body = found.bodies[0]
    sites = body.site_positions(body.center, body.axes)
    np.testing.assert_allclose([np.linalg.norm(sites[i] - sites[j]) for i, j in pairs], distances, rtol=0, atol=1e-12)
    # Placed where the sites are; a shape planar or linear to within 1e-5 of its size may be completed in its
    # plane or line, where the distances hold it as exactly (they change only quadratically off the plane).
    size = np.ptp(positions, axis=0).max()
    np.testing.assert_allclose(sites, positions, rtol=0, atol=max(1e-12, 1e-5 * size))
