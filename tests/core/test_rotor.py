"""Exact free-rotor flow: agreement with DOP853 on Euler's equations, conservation, the flow property, reversal."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from omm_axes import RigidBody
from omm_axes.core import splitting as sp
from omm_axes.core.rigidbody import RigidBodySet
from omm_axes.core.rotor import exact_free_rotation, exact_rotor_flow
from tests.bodies import BODY_SITES, random_rotation


def _separation(momenta, inertia):
    """D = |L|^2 - 2 E I_2 in its difference form: > 0 circles u_3, < 0 circles u_1."""
    return (
        momenta[2] ** 2 * (inertia[2] - inertia[1]) / inertia[2]
        - momenta[0] ** 2 * (inertia[1] - inertia[0]) / inertia[0]
    )


def _on_separatrix(inertia, l1, l2, offset=0.0):
    """L with D = offset * |L_1|: L_3 chosen from L_1 (and L_2 free)."""
    i1, i2, i3 = inertia
    l3 = np.sqrt((l1**2 * (i2 - i1) / i1 + offset * abs(l1)) * i3 / (i3 - i2))
    return np.array([l1, l2, l3])


def _cases():
    """(name, I, L): a fixed random set of asymmetric tops on both sides of the separatrix, near it and on it,
    symmetric tops (oblate I_1 = I_2, prolate I_2 = I_3), a sphere and stationary rotations."""
    rng = np.random.default_rng(20070415)
    cases = []
    for index in range(8):
        inertia = np.sort(rng.uniform(0.5, 3.0, size=3))
        momenta = rng.normal(size=3)
        side = "u3" if _separation(momenta, inertia) > 0 else "u1"
        cases.append((f"random{index}-{side}", inertia, momenta))
    inertia = np.array([1.0, 2.0, 3.0])
    cases += [
        ("near-separatrix-u3", inertia, _on_separatrix(inertia, 0.4, 0.9, 1e-6)),
        ("near-separatrix-u1", inertia, _on_separatrix(inertia, 0.4, -0.9, -1e-6)),
        ("separatrix", inertia, _on_separatrix(inertia, 0.4, 0.9)),
        ("oblate", np.array([1.2, 1.2, 2.5]), np.array([0.3, -0.8, 0.6])),
        ("prolate", np.array([0.7, 1.9, 1.9]), np.array([-0.5, 0.4, 0.9])),
        ("sphere", np.array([1.3, 1.3, 1.3]), np.array([0.2, 0.5, -0.7])),
        ("stationary-u2", inertia, np.array([0.0, -1.1, 0.0])),
        ("stationary-u3", inertia, np.array([0.0, 0.0, 0.8])),
        ("planar", np.array([0.8, 1.7, 2.5]), np.array([0.6, 0.5, -0.4])),
    ]
    return cases


CASES = _cases()
IDS = [name for name, _, _ in CASES]


def _euler_reference(axes, momenta, inertia, duration):
    """DOP853 (rtol 1e-12) on dL/dt = L x omega (body frame) and du_k/dt = omega x u_k (space frame)."""

    def rhs(_, y):
        body = y[:3]
        rows = y[3:].reshape(3, 3)
        omega_body = body / inertia
        omega = omega_body @ rows
        return np.concatenate([np.cross(body, omega_body), np.cross(omega[None, :], rows).ravel()])

    solution = solve_ivp(
        rhs, (0.0, duration), np.concatenate([momenta, axes.ravel()]), method="DOP853", rtol=1e-12, atol=1e-14
    )
    assert solution.success
    end = solution.y[:, -1]
    return end[3:].reshape(3, 3), end[:3]


def _energy(momenta, inertia):
    return 0.5 * np.sum(momenta**2 / inertia, axis=-1)


@pytest.mark.parametrize(("name", "inertia", "momenta"), CASES, ids=IDS)
@pytest.mark.parametrize("duration", [0.3, 4.0, -2.5])
def test_exact_flow_agrees_with_euler_equations(name, inertia, momenta, duration):
    """L(t) and U(t) of the elliptic solution match a tight DOP853 solution to 1e-9 (a few turns, |L| ~ 1)."""
    rng = np.random.default_rng(IDS.index(name))
    axes = random_rotation(rng).T  # rows u_k
    new_axes, new_momenta = exact_free_rotation(axes[None], momenta[None], inertia[None], duration)
    ref_axes, ref_momenta = _euler_reference(axes, momenta, inertia, duration)
    np.testing.assert_allclose(new_momenta[0], ref_momenta, rtol=0, atol=1e-9)
    np.testing.assert_allclose(new_axes[0], ref_axes, rtol=0, atol=1e-9)


def test_all_cases_at_once_match_each_alone():
    """The masks that group the bodies by case give, for a mixed batch, what each body gives alone."""
    inertia = np.array([case[1] for case in CASES])
    momenta = np.array([case[2] for case in CASES])
    rng = np.random.default_rng(5)
    axes = np.array([random_rotation(rng).T for _ in CASES])
    durations = rng.uniform(-3.0, 3.0, size=len(CASES))
    together = exact_free_rotation(axes, momenta, inertia, durations)
    for b in range(len(CASES)):
        alone = exact_free_rotation(axes[b : b + 1], momenta[b : b + 1], inertia[b : b + 1], durations[b])
        np.testing.assert_array_equal(together[0][b], alone[0][0])
        np.testing.assert_array_equal(together[1][b], alone[1][0])


@pytest.mark.parametrize(("name", "inertia", "momenta"), CASES, ids=IDS)
def test_long_flow_conserves_energy_and_space_angular_momentum(name, inertia, momenta):
    """Over 1e4 time units (thousands of turns) E, |L|, the space L and u_i.u_j = delta_ij hold to round-off."""
    rng = np.random.default_rng(11)
    axes = random_rotation(rng).T
    space = momenta @ axes
    new_axes, new_momenta = exact_free_rotation(axes[None], momenta[None], inertia[None], 1.0e4)
    scale = np.linalg.norm(momenta)
    assert abs(_energy(new_momenta[0], inertia) - _energy(momenta, inertia)) <= 1e-13 * _energy(momenta, inertia)
    # The space L is the flow's L_k mapped by the flow's axes: it checks L(t) and U(t) together.
    np.testing.assert_allclose(new_momenta[0] @ new_axes[0], space, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(new_axes[0] @ new_axes[0].T, np.eye(3), rtol=0, atol=1e-14)
    assert np.linalg.det(new_axes[0]) == pytest.approx(1.0, abs=1e-14)


@pytest.mark.parametrize(("name", "inertia", "momenta"), CASES, ids=IDS)
def test_flow_property_and_time_reversal(name, inertia, momenta):
    """phi(t1 + t2) = phi(t2) o phi(t1), and phi(-t) o phi(t) is the identity."""
    rng = np.random.default_rng(13)
    axes = random_rotation(rng).T[None]
    start = momenta[None]
    first = exact_free_rotation(axes, start, inertia[None], 1.7)
    composed = exact_free_rotation(*first, inertia[None], 2.9)
    whole = exact_free_rotation(axes, start, inertia[None], 4.6)
    np.testing.assert_allclose(composed[0], whole[0], rtol=0, atol=1e-11)
    np.testing.assert_allclose(composed[1], whole[1], rtol=0, atol=1e-11)
    back = exact_free_rotation(*whole, inertia[None], -4.6)
    np.testing.assert_allclose(back[0], axes, rtol=0, atol=1e-11)
    np.testing.assert_allclose(back[1], start, rtol=0, atol=1e-11)
    # Reversing the momenta and flowing forward retraces the path (H is even in L).
    reversed_back = exact_free_rotation(whole[0], -whole[1], inertia[None], 4.6)
    np.testing.assert_allclose(reversed_back[0], axes, rtol=0, atol=1e-11)
    np.testing.assert_allclose(reversed_back[1], -start, rtol=0, atol=1e-11)


def _rotor_state(bodies, rng, speed=1.0):
    axes, momenta = [], []
    for body in bodies.bodies:
        axes.append(random_rotation(rng).T)
        spin = speed * rng.normal(size=3) * np.sqrt(np.maximum(np.sum(body.lambdas) - body.lambdas, 0.0))
        if body.kind == "linear":
            spin[0] = 0.0
        momenta.append(spin)
    return np.array(axes), np.array(momenta)


@pytest.mark.parametrize("kind", sorted(BODY_SITES))
def test_body_kinds_agree_with_kinematics(kind):
    """Each body kind of RigidBodySet: the flow matches du_k/dt = omega x u_k with omega = sum_j (L_j / I_j) u_j,
    integrated by DOP853 together with Euler's equations of its nonzero moments (a linear body's L is fixed)."""
    masses, positions, expected = BODY_SITES[kind]
    body = RigidBody.from_sites(masses, positions)
    assert body.kind == expected
    bodies = RigidBodySet([body])
    rng = np.random.default_rng(17)
    axes, momenta = _rotor_state(bodies, rng)
    inertia = bodies.moments_of_inertia[0]
    omega_scale = np.abs(momenta[0][inertia > 0] / inertia[inertia > 0]).max()
    duration = 6.0 / omega_scale  # about a turn
    new_axes, new_momenta = exact_rotor_flow(axes, momenta, bodies, duration)

    def rhs(_, y):
        body_l = y[:3]
        rows = y[3:].reshape(3, 3)
        omega_body = np.divide(body_l, inertia, out=np.zeros(3), where=inertia > 0)
        omega = omega_body @ rows
        return np.concatenate([np.cross(body_l, omega_body), np.cross(omega[None, :], rows).ravel()])

    solution = solve_ivp(
        rhs, (0.0, duration), np.concatenate([momenta[0], axes[0].ravel()]), method="DOP853", rtol=1e-12, atol=1e-14
    )
    end = solution.y[:, -1]
    scale = np.linalg.norm(momenta[0])
    np.testing.assert_allclose(new_axes[0], end[3:].reshape(3, 3), rtol=0, atol=1e-9)
    np.testing.assert_allclose(new_momenta[0], end[:3], rtol=0, atol=1e-9 * scale)


def test_point_masses_and_resting_bodies_are_left_alone():
    masses, positions, _ = BODY_SITES["spatial"]
    inertia = np.array([[0.0, 0.0, 0.0], RigidBody.from_sites(masses, positions).moments_of_inertia])
    axes = np.array([np.eye(3), random_rotation(np.random.default_rng(3)).T])
    new_axes, new_momenta = exact_free_rotation(axes, np.zeros((2, 3)), inertia, 1.5)
    np.testing.assert_array_equal(new_axes, axes)
    np.testing.assert_array_equal(new_momenta, np.zeros((2, 3)))


@pytest.mark.parametrize(("name", "inertia", "momenta"), CASES[:8] + CASES[-1:], ids=IDS[:8] + IDS[-1:])
def test_composition_converges_to_the_exact_flow_at_second_order(name, inertia, momenta):
    """The splitting's 1-2-3-2-1 composition, repeated over [0, t] in n pieces, has a global error ~ n^-2
    against the exact flow: halving the piece divides it by about four."""
    rng = np.random.default_rng(19)
    axes = random_rotation(rng).T[None]
    duration = 2.0
    exact = exact_free_rotation(axes, momenta[None], inertia[None], duration)
    errors = []
    for pieces in (64, 128, 256):
        rows, spin = axes.copy(), momenta[None].copy()
        for _ in range(pieces):
            for axis, fraction in sp.ROTOR_SEQUENCE:
                rows, spin = sp.principal_axis_rotation(rows, spin, inertia[None], axis, fraction * duration / pieces)
        errors.append(np.abs(rows - exact[0]).max() + np.abs(spin - exact[1]).max())
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    np.testing.assert_allclose(orders, 2.0, atol=0.1)
