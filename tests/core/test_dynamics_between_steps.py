"""AxisDynamics between steps: Galilean boosts (centre-of-mass motion removed) and scaled centres (barostat moves).

No OpenMM: the forces are a smooth pair repulsion between the sites of different bodies, which
depends only on relative positions, so a uniform boost maps solutions onto solutions exactly.
"""

from __future__ import annotations

import numpy as np
import pytest

from omm_axes import AxisDynamics, RigidBody, RigidBodySet
from tests.bodies import BODY_SITES, rigid_site_state

#: (method, form): Gear's and Adams' predictor-correctors (Nordsieck vectors and RK start values),
#: the splitting scheme (a row of forces and angular momenta), a Runge-Kutta scheme (no history).
SCHEMES = [("paper", "lagrangian"), ("paper", "hamiltonian"), ("splitting", "lagrangian"), ("rk4", "lagrangian")]
H = 0.001  # ps


def _bodies() -> list[RigidBody]:
    """One body of every kind and a free point mass."""
    return [RigidBody.from_sites(m, p) for m, p, _ in BODY_SITES.values()] + [RigidBody.point_mass(12.0)]


class _PairRepulsion:
    """U = A sum_{i<j, other bodies} exp(-|r_ij|^2 / s^2): translation invariant, smooth, vectorized."""

    def __init__(self, site_body: np.ndarray, strength: float = 40.0, width: float = 0.5):
        self.other = site_body[:, None] != site_body[None, :]
        self.strength, self.width = strength, width

    def __call__(self, positions: np.ndarray) -> tuple[float, np.ndarray]:
        separation = positions[:, None, :] - positions[None, :, :]
        weight = self.strength * np.exp(-np.sum(separation**2, axis=-1) / self.width**2) * self.other
        energy = 0.5 * float(weight.sum())
        forces = (2.0 / self.width**2) * np.einsum("ij,ijd->id", weight, separation)
        return energy, forces


def _start(method: str, form: str, seed: int = 3) -> AxisDynamics:
    bodies = _bodies()
    rng = np.random.default_rng(seed)
    states = [rigid_site_state(body, rng, speed=0.4) for body in bodies]
    positions = np.vstack([s[0] for s in states])
    velocities = np.vstack([s[1] for s in states])
    forces = _PairRepulsion(RigidBodySet(bodies).site_body)
    dynamics = AxisDynamics(bodies, forces, method=method, timestep=H, start_timestep=H / 4, form=form)
    dynamics.set_site_state(positions, velocities)
    return dynamics


@pytest.mark.parametrize("boost_after", [3, 20], ids=["during-start", "multistep"])
@pytest.mark.parametrize("method, form", SCHEMES)
def test_a_boost_between_steps_is_the_same_run_seen_from_a_moving_frame(method, form, boost_after):
    """Boosted after n1 steps == boosted from the start, shifted by v t1: the history is transformed exactly.

    Run B starts with every centre velocity + v; by translation invariance its numerical
    trajectory is run A's plus v t (the schemes are linear in the state's history). Run A is
    boosted only at t1, after ``boost_after`` steps (in the paper scheme's Runge-Kutta start, or
    in its multistep phase), so R_A(t) = R_B(t) - v t1 and all velocities agree. A restart of the
    history instead, or a shift missed in one of its rows, leaves differences of the order of the
    schemes' truncation errors (far above the round-off tolerance here).
    """
    velocity = np.array([0.7, -0.4, 0.25])
    moved = _start(method, form)
    moved.step(boost_after)
    boost_time = moved.time
    moved.boost(velocity)
    moved.step(40 - boost_after)

    reference = _start(method, form)
    state = reference.state
    reference.set_state(
        type(state)(
            state.time, state.centers, state.center_velocities + velocity, state.axes, state.axes_velocity, None
        )
    )
    reference.step(40)
    assert moved.time == pytest.approx(reference.time, rel=1e-14)
    a, b = moved.state, reference.state
    np.testing.assert_allclose(a.centers, b.centers - velocity * boost_time, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.center_velocities, b.center_velocities, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.axes, b.axes, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.axes_velocity, b.axes_velocity, rtol=0, atol=1e-11)


@pytest.mark.parametrize("method, form", SCHEMES)
def test_removing_the_centre_of_mass_motion_leaves_zero_momentum_and_a_conserved_energy(method, form):
    """P = 0 to round-off after the removal; E drops by exactly P^2 / 2M and is conserved as before.

    Kinetic energy splits into |P|^2 / 2M plus the energy in the centre-of-mass frame, so the
    removal lowers E by |P|^2 / 2M and nothing else; repeated removals (every step, as
    ``CMMotionRemover(1)``) then find nothing to remove and must not disturb the conservation:
    the energy stays as close to its value after the removal as the unremoved run does to its own.
    """
    free = _start(method, form)
    removed = _start(method, form)
    momentum = removed.linear_momentum()
    total_mass = removed.bodies.masses.sum()
    assert np.linalg.norm(momentum) > 1.0  # the random start carries momentum
    energy = removed.energies()["total"]
    velocity = removed.remove_center_of_mass_motion()
    np.testing.assert_allclose(velocity, momentum / total_mass, rtol=1e-14)
    scale = removed.bodies.masses @ np.linalg.norm(removed.state.center_velocities, axis=1)
    assert np.abs(removed.linear_momentum()).max() <= 1e-14 * max(scale, 1.0)
    after = removed.energies()["total"]
    assert after == pytest.approx(energy - momentum @ momentum / (2 * total_mass), rel=1e-13)
    free_energy = free.energies()["total"]
    for _ in range(40):
        removed.remove_center_of_mass_motion()
        removed.step(1)
        free.step(1)
        assert np.abs(removed.linear_momentum()).max() <= 1e-12 * max(scale, 1.0)
    drift_free = abs(free.energies()["total"] - free_energy)
    drift_removed = abs(removed.energies()["total"] - after)
    assert drift_removed <= 1.01 * drift_free + 1e-10 * abs(after)


def test_a_removal_keeps_the_rotations():
    dynamics = _start("splitting", "lagrangian")
    dynamics.step(5)
    before = dynamics.state
    spin = dynamics.angular_momentum() - np.cross(before.centers, before.center_velocities).T @ dynamics.bodies.masses
    dynamics.remove_center_of_mass_motion()
    after = dynamics.state
    np.testing.assert_array_equal(after.axes, before.axes)
    np.testing.assert_array_equal(after.axes_velocity, before.axes_velocity)
    np.testing.assert_array_equal(after.centers, before.centers)
    after_spin = (
        dynamics.angular_momentum() - np.cross(after.centers, after.center_velocities).T @ dynamics.bodies.masses
    )
    np.testing.assert_allclose(after_spin, spin, atol=1e-13)


@pytest.mark.parametrize("method, form", SCHEMES)
def test_scaled_centres_continue_as_a_fresh_start_from_the_scaled_state(method, form):
    """After scale_centers the run continues as one started at the scaled state (new forces, same velocities).

    R -> s R exactly, axes and velocities unchanged. The splitting scheme keeps its angular
    momenta and recomputes its forces at the new positions: the same step as a fresh start
    (which takes L from u-dot, the same to round-off). The predictor-corrector restarts with
    its Runge-Kutta start, a Runge-Kutta scheme needs nothing: both bit for bit a fresh start.
    Forces kept from before the move would make the next half kick differ by h/2 (F(sR) - F(R)).
    """
    scale = 1.02
    moved = _start(method, form)
    moved.step(12)
    before = moved.state
    moved.scale_centers(scale)
    after = moved.state
    np.testing.assert_array_equal(after.centers, scale * before.centers)
    np.testing.assert_array_equal(after.axes, before.axes)
    np.testing.assert_array_equal(after.center_velocities, before.center_velocities)
    np.testing.assert_allclose(after.axes_velocity, before.axes_velocity, atol=1e-15)

    fresh = _start(method, form)
    fresh.set_state(after)
    fresh.step(10)
    moved.step(10)
    assert moved.time == pytest.approx(fresh.time, rel=1e-14)
    np.testing.assert_allclose(moved.site_positions(), fresh.site_positions(), rtol=0, atol=1e-12)
    np.testing.assert_allclose(moved.site_velocities(), fresh.site_velocities(), rtol=0, atol=1e-11)


@pytest.mark.parametrize("method, form", SCHEMES)
def test_new_body_velocities_are_the_drawn_motion_and_the_run_continues_as_a_fresh_start(method, form):
    """set_body_velocities: selected bodies move with the given V and L_j, the others keep their state.

    Checked on the sites, independently of the package's equations: the site velocities of a
    selected body are V + omega x (r_i - R) with omega = sum_j (L_j / I_j) u_j, so its site
    kinetic energy is m|V|^2/2 + sum_j L_j^2 / 2 I_j and its spin sum m_i (r_i - R) x (v_i - V)
    is sum_j L_j u_j (components with I_j = 0 dropped). The run then continues as a fresh start
    from that state (the splitting scheme keeps its forces and takes the new spins).
    """
    dynamics = _start(method, form)
    dynamics.step(12)
    before = dynamics.state
    bodies = dynamics.bodies
    selected = np.zeros(bodies.n_bodies, dtype=bool)
    selected[[0, 2, 3, 5]] = True  # a linear, the planar, the 3-D body and the point mass
    rng = np.random.default_rng(8)
    velocities = rng.normal(size=(4, 3))
    spins = rng.normal(size=(4, 3))
    dynamics.set_body_velocities(selected, velocities, spins)
    after = dynamics.state
    np.testing.assert_array_equal(after.centers, before.centers)
    np.testing.assert_array_equal(after.axes[~selected], before.axes[~selected])
    np.testing.assert_array_equal(after.center_velocities[~selected], before.center_velocities[~selected])
    np.testing.assert_array_equal(after.axes_velocity[~selected], before.axes_velocity[~selected])
    np.testing.assert_allclose(after.center_velocities[selected], velocities, rtol=1e-14)
    site_velocities = dynamics.site_velocities()
    sites = dynamics.site_positions()
    inertia = bodies.moments_of_inertia
    for index, body in enumerate(np.flatnonzero(selected)):
        mine = bodies.site_body == body
        masses = bodies.site_masses[mine]
        relative, moving = sites[mine] - after.centers[body], site_velocities[mine] - velocities[index]
        dropped = np.where(inertia[body] > 0, spins[index], 0.0)
        kinetic = 0.5 * masses @ np.sum(site_velocities[mine] ** 2, axis=1)
        expected = 0.5 * bodies.masses[body] * velocities[index] @ velocities[index]
        expected += 0.5 * np.sum(np.divide(dropped**2, inertia[body], out=np.zeros(3), where=inertia[body] > 0))
        assert kinetic == pytest.approx(expected, rel=1e-12)
        spin = np.sum(masses[:, None] * np.cross(relative, moving), axis=0)
        np.testing.assert_allclose(spin, dropped @ after.axes[body], atol=1e-12)

    fresh = _start(method, form)
    fresh.set_state(after)
    fresh.step(10)
    dynamics.step(10)
    np.testing.assert_allclose(dynamics.site_positions(), fresh.site_positions(), rtol=0, atol=1e-12)
    np.testing.assert_allclose(dynamics.site_velocities(), fresh.site_velocities(), rtol=0, atol=1e-11)


def test_bad_boosts_and_scales_are_refused():
    dynamics = _start("splitting", "lagrangian")
    with pytest.raises(ValueError, match="velocity must have shape"):
        dynamics.boost([1.0, 2.0])
    with pytest.raises(ValueError, match="positive finite"):
        dynamics.scale_centers(0.0)
    with pytest.raises(ValueError, match="positive finite"):
        dynamics.scale_centers(float("nan"))
