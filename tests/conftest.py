"""Shared fixtures: rigid bodies of every kind, and the --runslow switch."""

from __future__ import annotations

import pytest

from omm_axes import RigidBody
from tests.bodies import BODY_SITES


def pytest_addoption(parser):
    parser.addoption("--runslow", action="store_true", default=False, help="also run tests marked slow")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--runslow"):
        return
    skip = pytest.mark.skip(reason="slow; run with --runslow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(params=sorted(BODY_SITES))
def body_sites(request):
    """(name, masses, positions, kind) for each kind of body."""
    masses, positions, kind = BODY_SITES[request.param]
    return request.param, masses, positions, kind


@pytest.fixture
def body(body_sites) -> RigidBody:
    _, masses, positions, _ = body_sites
    return RigidBody.from_sites(masses, positions)


@pytest.fixture(params=["python", "native"])
def backend(request) -> str:
    """Each integrator backend; the native one is skipped, with the reason, where the plugin is not built."""
    if request.param == "native":
        from omm_axes.openmm.native import native_status

        available, reason = native_status()
        if not available:
            pytest.skip(f"native backend: {reason}")
    return request.param
