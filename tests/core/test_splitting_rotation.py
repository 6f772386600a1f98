"""The splitting scheme with the exact free-rotor flow (method_options={"rotation": "exact"})."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from omm_axes import AxisDynamics, RigidBody
from omm_axes.core import splitting as sp
from omm_axes.core.rotor import exact_free_rotation
from omm_axes.core.thermostats import LangevinThermostat
from tests.bodies import BODY_SITES, mixed_system, rigid_site_state
from tests.core.test_kernels import Tethers, _bodies, _start

EXACT = {"rotation": "exact"}


def _free_bodies(kernels: str, timestep: float, rotation: str):
    rng = np.random.default_rng(5)
    bodies = [RigidBody.from_sites(m, p) for m, p, _ in BODY_SITES.values()] + [RigidBody.point_mass(12.0)]
    states = [rigid_site_state(body, rng, speed=0.3) for body in bodies[:-1]]
    positions = np.vstack([s[0] for s in states] + [[[0.1, 0.2, 0.3]]])
    velocities = np.vstack([s[1] for s in states] + [[[0.3, -0.2, 0.1]]])
    dynamics = AxisDynamics(
        bodies, None, method="splitting", timestep=timestep, method_options={"rotation": rotation}, kernels=kernels
    )
    dynamics.set_site_state(positions, velocities)
    return dynamics


@pytest.mark.parametrize("kernels", ["numpy", "numba"])
def test_free_bodies_follow_the_exact_flow_at_any_step(kernels):
    """Without forces a step is the exact free flow: 40 steps of 20 fs (several turns of every body) are
    one flow for 0.8 ps, and energy is kept to round-off, which the composition misses by far."""
    if kernels == "numba":
        pytest.importorskip("numba")
    h, steps = 0.02, 40
    dynamics = _free_bodies(kernels, h, "exact")
    start = dynamics.state
    bodies = dynamics.bodies
    momenta = sp.angular_momenta_from_velocities(start.axes, start.axes_velocity, bodies.lambdas)
    expected_axes, _ = exact_free_rotation(start.axes, momenta, bodies.moments_of_inertia, h * steps)
    energy = dynamics.energies()["total"]
    dynamics.step(steps)
    rotating = bodies.n_axes > 0
    found = dynamics.state.axes[rotating][:, 0]  # u_1: the axis every rotating kind carries
    np.testing.assert_allclose(found, expected_axes[rotating][:, 0], rtol=0, atol=1e-11)
    np.testing.assert_allclose(dynamics.state.centers, start.centers + h * steps * start.center_velocities, atol=1e-12)
    assert abs(dynamics.energies()["total"] - energy) < 1e-12 * energy
    composition = _free_bodies(kernels, h, "composition")
    composition.step(steps)
    assert abs(composition.energies()["total"] - energy) > 1e-6 * energy


@pytest.mark.parametrize("thermostat", [False, True])
def test_compiled_exact_rotation_agrees_with_numpy(thermostat):
    """The compiled stages with the exact flow between them are the NumPy step with it (NVE and Langevin)."""
    pytest.importorskip("numba")
    make = mixed_system(method="splitting", timestep=0.004)

    def run(kernels):
        options = dict(EXACT)
        if thermostat:
            options["thermostat"] = LangevinThermostat(300.0, 20.0, 5.0, seed=11)
        dynamics = make(method_options=options, kernels=kernels)
        dynamics.step(100)
        return dynamics

    reference, compiled = run("numpy"), run("numba")
    for name in ("centers", "center_velocities", "axes", "axes_velocity"):
        expected, found = getattr(reference.state, name), getattr(compiled.state, name)
        assert np.abs(found - expected).max() < 1e-11, name
    # The option acts: the composition ends elsewhere.
    bath = {"thermostat": LangevinThermostat(300.0, 20.0, 5.0, seed=11)} if thermostat else {}
    composition = make(method_options=bath)
    composition.step(100)
    assert np.abs(composition.state.axes - compiled.state.axes).max() > 1e-8


def _tethered(**options):
    bodies = _bodies(["planar", "spatial", "symmetric_top", "linear2", "point"])
    positions, velocities, anchors = _start(bodies)
    dynamics = AxisDynamics(bodies, Tethers(anchors), **options)
    dynamics.set_site_state(positions, velocities)
    return dynamics


def test_exact_rotation_agrees_with_rk5_to_second_order_and_is_reversible():
    """Bodies of every kind on springs (forces and torques): second order against RK5, and time-reversible."""
    duration = 0.04
    reference = _tethered(method="rk5", timestep=0.0001)
    reference.step(round(duration / 0.0001))
    errors = []
    for h in (0.004, 0.002, 0.001):
        dynamics = _tethered(method="splitting", timestep=h, method_options=EXACT)
        dynamics.step(round(duration / h))
        errors.append(np.abs(dynamics.site_positions() - reference.site_positions()).max())
    assert errors[-1] < 1e-3
    np.testing.assert_allclose(np.array(errors[:-1]) / np.array(errors[1:]), 4.0, rtol=0.25)
    dynamics = _tethered(method="splitting", timestep=0.004, method_options=EXACT)
    start = dynamics.site_positions()
    dynamics.step(60)
    assert np.abs(dynamics.site_positions() - start).max() > 0.01
    state = dynamics.state
    dynamics.set_state(
        dataclasses.replace(state, center_velocities=-state.center_velocities, axes_velocity=-state.axes_velocity)
    )
    dynamics.step(60)
    assert np.abs(dynamics.site_positions() - start).max() < 1e-9


def test_exact_rotation_removes_the_composition_error_of_free_rotation():
    """On the mixed test system, whose bodies feel no force within 40 fs, the exact option matches RK5 to
    round-off at any step, where the composition's error is second order in the step."""
    make = mixed_system(method="splitting", timestep=0.002)
    reference = make(method="rk5", timestep=0.0005)
    reference.step(80)
    for h in (0.004, 0.002):
        exact = make(timestep=h, method_options=EXACT)
        exact.step(round(0.04 / h))
        composition = make(timestep=h)
        composition.step(round(0.04 / h))
        assert np.abs(exact.site_positions() - reference.site_positions()).max() < 1e-12
        assert np.abs(composition.site_positions() - reference.site_positions()).max() > 1e-8


def test_frictionless_langevin_with_the_exact_flow_is_the_nve_step():
    """With no friction the O step is the identity and B A(h/2) O A(h/2) B is B A(h/2) A(h/2) B; the exact flow
    composes, A(h/2) A(h/2) = A(h), so the thermostatted step retraces the NVE step to round-off, which the
    composition (not a flow: its two halves are not its whole) does not."""
    ends = {}
    for rotation in ("composition", "exact"):
        for bath in (None, LangevinThermostat(300.0, 0.0, 0.0, seed=1)):
            options = {"rotation": rotation} | ({} if bath is None else {"thermostat": bath})
            dynamics = _tethered(method="splitting", timestep=0.004, method_options=options)
            dynamics.step(50)
            ends[rotation, bath is None] = dynamics.site_positions()
    assert np.abs(ends["exact", True] - ends["exact", False]).max() < 1e-11
    assert np.abs(ends["composition", True] - ends["composition", False]).max() > 1e-8


def test_rotation_option_is_checked():
    body = RigidBody.from_sites(*BODY_SITES["spatial"][:2])
    with pytest.raises(ValueError, match="unknown rotation 'elliptic'; choose one of: composition, exact"):
        AxisDynamics([body], None, method="splitting", method_options={"rotation": "elliptic"})
    with pytest.raises(TypeError, match="takes no options but a thermostat, constraints and a rotation"):
        AxisDynamics([body], None, method="splitting", method_options={"order": 3})
