"""RATTLE's projections (omm_axes.core.constraints) and the hybrid splitting step (omm_axes.core.schemes.hybrid)."""

from __future__ import annotations

import numpy as np
import pytest

from omm_axes import AxisDynamics, RigidBody
from omm_axes.core.constraints import DENSE_BLOCK_SIZE, BondConstraints, ConstraintError
from omm_axes.core.schemes.hybrid import HybridSplittingScheme

MASSES = np.array([12.0, 1.008, 1.008, 1.008, 14.0])
BOND = 0.109


def _methyl():
    """A CH3 (three C-H constraints: flexible) and a heavy atom, with positions (nm)."""
    positions = np.array(
        [
            [0, 0, 0],
            [BOND, 0, 0],
            [-BOND / 3, BOND * 0.94, 0],
            [-BOND / 3, -BOND * 0.47, BOND * 0.82],
            [-0.1, -0.05, -0.1],
        ]
    )
    pairs = np.array([[0, 1], [0, 2], [0, 3]])
    distances = np.linalg.norm(positions[pairs[:, 0]] - positions[pairs[:, 1]], axis=1)
    return positions, pairs, distances


SPRINGS = [(1, 2, 300.0, 0.178), (2, 3, 300.0, 0.178), (1, 3, 300.0, 0.178), (0, 4, 2e5, 0.15), (1, 4, 500.0, 0.2)]


def _springs(x):
    energy, forces = 0.0, np.zeros_like(x)
    for i, j, k, r0 in SPRINGS:
        r = x[i] - x[j]
        length = np.linalg.norm(r)
        energy += 0.5 * k * (length - r0) ** 2
        pull = k * (length - r0) * r / length
        forces[i] -= pull
        forces[j] += pull
    return energy, forces


def _dynamics(timestep, tolerance=1e-12, rigid=False, **options):
    positions, pairs, distances = _methyl()
    bodies = [RigidBody.point_mass(m) for m in MASSES]
    forces = _springs
    if rigid:  # and a rigid triatomic beside it, held by a spring to the heavy atom
        water = np.array([[0.3, 0.0, 0.0], [0.39, 0.02, 0.0], [0.28, 0.09, 0.01]])
        bodies.append(RigidBody.from_sites([16.0, 1.0, 1.0], water))

        def forces(x):
            energy, f = _springs(x[:5])
            r = x[5] - x[4]
            length = np.linalg.norm(r)
            pull = 800.0 * (length - 0.35) * r / length
            f_all = np.zeros_like(x)
            f_all[:5] = f
            f_all[4] += pull
            f_all[5] -= pull
            return energy + 400.0 * (length - 0.35) ** 2, f_all

        positions = np.vstack([positions, water])
    constraints = BondConstraints(pairs, distances, MASSES, tolerance)
    dynamics = AxisDynamics(
        bodies, forces, method="splitting", timestep=timestep, method_options={"constraints": constraints, **options}
    )
    velocities = np.random.default_rng(1).normal(size=positions.shape) * 2.0
    dynamics.set_site_state(positions, velocities)
    return dynamics, constraints


def test_shake_of_one_bond_is_the_root_of_its_quadratic():
    """Two particles: q_i = q_i* +- nu s / m_i, so |r* + nu (1/m1 + 1/m2) s| = d, a quadratic in nu."""
    rng = np.random.default_rng(4)
    masses = np.array([12.0, 1.0])
    old = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]])
    new = old + 0.01 * rng.normal(size=old.shape)
    constraints = BondConstraints([[0, 1]], [0.1], masses, 1e-14)
    held = constraints.shake(old, new)
    s, r = old[0] - old[1], new[0] - new[1]
    a, b, c = s @ s, 2 * r @ s, r @ r - 0.01
    mu = (-b + np.sqrt(b * b - 4 * a * c)) / (2 * a)  # the root nearest zero (b > 0 here)
    nu = mu / (1 / masses[0] + 1 / masses[1])
    np.testing.assert_allclose(held[0], new[0] + nu * s / masses[0], atol=1e-14)
    np.testing.assert_allclose(held[1], new[1] - nu * s / masses[1], atol=1e-14)


@pytest.mark.parametrize("copies", [1, DENSE_BLOCK_SIZE])  # dense blocks; one block larger than dense: sparse LU
def test_shake_holds_every_distance_along_the_old_bonds(copies):
    rng = np.random.default_rng(2)
    positions, pairs, distances = _methyl()
    if copies > 1:  # a chain of methyls joined by constraints between their carbons: one block of 3n + n - 1
        positions = np.concatenate([positions[:4] + [0.3 * k, 0, 0] for k in range(copies)])
        pairs = np.concatenate(
            [pairs + 4 * k for k in range(copies)] + [[[4 * k, 4 * k + 4]] for k in range(copies - 1)]
        )
        masses = np.tile(MASSES[:4], copies)
    else:
        masses = MASSES
    distances = np.linalg.norm(positions[pairs[:, 0]] - positions[pairs[:, 1]], axis=1)
    constraints = BondConstraints(pairs, distances, masses, 1e-11)
    assert constraints._dense == (copies == 1)
    drifted = positions + 0.004 * rng.normal(size=positions.shape)
    held = constraints.shake(positions, drifted)
    assert constraints.relative_deviation(held) <= 1e-11
    # The displacement is M^-1 C^T (s . nu): solve for nu by least squares, nothing must be left over.
    old_bonds = constraints.bonds(positions)
    basis = np.zeros((held.size, len(pairs)))
    for k, (i, j) in enumerate(pairs):
        basis[3 * i : 3 * i + 3, k] = old_bonds[k] / masses[i]
        basis[3 * j : 3 * j + 3, k] = -old_bonds[k] / masses[j]
    move = (held - drifted).ravel()
    nu, *_ = np.linalg.lstsq(basis, move, rcond=None)
    assert np.abs(basis @ nu - move).max() < 1e-13


def test_momentum_projection_is_the_mass_metric_projection_onto_the_tangent_space():
    rng = np.random.default_rng(3)
    positions, pairs, distances = _methyl()
    constraints = BondConstraints(pairs, distances, MASSES)
    momenta = rng.normal(size=positions.shape)
    projected = constraints.project_momenta(positions, momenta)
    assert constraints.velocity_deviation(positions, projected / MASSES[:, None]) < 1e-13
    # Independent: the tangent space as the null space of G (by SVD); p - p' is M-orthogonal to it.
    jacobian = np.zeros((len(pairs), positions.size))
    for k, (i, j) in enumerate(pairs):
        r = positions[i] - positions[j]
        jacobian[k, 3 * i : 3 * i + 3] = r
        jacobian[k, 3 * j : 3 * j + 3] = -r
    tangent = np.linalg.svd(jacobian)[2][len(pairs) :]
    removed = (momenta - projected).ravel()  # (v - v')^T M u = (p - p') . u
    assert np.abs(tangent @ removed).max() < 1e-12
    kinetic = lambda p: 0.5 * np.sum(p**2 / MASSES[:, None])  # noqa: E731
    assert kinetic(projected) <= kinetic(momenta)


def test_dependent_constraints_are_refused():
    square = np.array([[0.0, 0, 0], [0.1, 0, 0], [0.1, 0.1, 0], [0.0, 0.1, 0]])
    pairs = np.array([(i, j) for i in range(4) for j in range(i + 1, 4)])  # 6 distances on a planar 4-ring
    distances = np.linalg.norm(square[pairs[:, 0]] - square[pairs[:, 1]], axis=1)
    constraints = BondConstraints(pairs, distances, np.ones(4))
    with pytest.raises(ConstraintError, match="dependent"):
        constraints.project_momenta(square, np.ones((4, 3)))


@pytest.mark.parametrize("rigid", [False, True])
def test_hybrid_step_holds_constraints_conserves_energy_and_is_second_order(rigid):
    errors = []
    for h in (0.0008, 0.0004, 0.0002):
        dynamics, constraints = _dynamics(h, rigid=rigid)
        assert isinstance(dynamics._method, HybridSplittingScheme)
        energies = []
        for _ in range(round(0.08 / h)):
            dynamics.step(1)
            energies.append(dynamics.energies()["total"])
        sites = dynamics.site_positions()[:5]
        assert constraints.relative_deviation(sites) < 1e-11
        assert constraints.velocity_deviation(sites, dynamics.site_velocities()[:5]) < 1e-10
        errors.append(np.ptp(energies))
    # A symplectic second-order step: the energy error is bounded and scales as h^2.
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    np.testing.assert_allclose(ratios, 4.0, rtol=0.15)


@pytest.mark.parametrize("rigid", [False, True])
def test_hybrid_step_is_time_reversible(rigid):
    """Forward n steps, momenta reversed, n steps: back at the start to the projection's tolerance."""
    dynamics, _ = _dynamics(0.001, tolerance=1e-13, rigid=rigid)
    dynamics.step(5)
    start_positions, start_velocities = dynamics.site_positions(), dynamics.site_velocities()
    dynamics.step(300)
    assert np.abs(dynamics.site_positions() - start_positions).max() > 0.01
    dynamics.set_site_state(dynamics.site_positions(), -dynamics.site_velocities())
    dynamics.step(300)
    np.testing.assert_allclose(dynamics.site_positions(), start_positions, atol=1e-10)
    np.testing.assert_allclose(dynamics.site_velocities(), -start_velocities, atol=1e-8)


def test_thermostatted_hybrid_keeps_the_constraints_and_samples_the_tangent_temperature():
    """Free methyls (no forces) under Langevin: kinetic energy is (3N - n_c) kT / 2 on average."""
    from omm_axes.core.thermostats import LangevinThermostat

    positions, pairs, distances = _methyl()
    n = 40
    sites = np.concatenate([positions[:4] + [0.5 * k, 0, 0] for k in range(n)])
    all_pairs = np.concatenate([pairs + 4 * k for k in range(n)])
    masses = np.tile(MASSES[:4], n)
    constraints = BondConstraints(all_pairs, np.tile(distances, n), masses, 1e-12)
    thermostat = LangevinThermostat(300.0, 5.0, seed=7)
    dynamics = AxisDynamics(
        [RigidBody.point_mass(m) for m in masses],
        None,
        method="splitting",
        timestep=0.001,
        method_options={"constraints": constraints, "thermostat": thermostat},
    )
    dynamics.set_site_state(sites, np.zeros_like(sites))
    dynamics.step(500)
    kinetic = []
    for _ in range(60):
        dynamics.step(20)
        kinetic.append(dynamics.kinetic_energies()["kinetic"])
    x = dynamics.site_positions()
    assert constraints.relative_deviation(x) < 1e-11
    assert constraints.velocity_deviation(x, dynamics.site_velocities()) < 1e-10
    dof = 3 * masses.size - len(all_pairs)  # 360 degrees of freedom
    expected = 0.5 * dof * 0.0083144626 * 300.0
    # Samples 20 steps (0.1 friction times) apart are nearly independent: the mean of 60 has a relative
    # standard error sqrt(2 / dof / 60) = 1 %; 4 % is four of them.
    assert np.mean(kinetic) == pytest.approx(expected, rel=0.04)


def test_thermostatted_hybrid_reports_the_half_step_momenta_at_the_bath_temperature():
    """Constrained dimers whose sites are tied to one anchor by springs k_i = m_i omega^2, under Langevin.

    The centre of mass of each dimer is then a harmonic oscillator of frequency omega, and the spring
    forces on the relative motion point along the bond, where the constraint takes them up: the
    rotation is free. BAOAB samples the oscillator's half-step momenta from the Maxwell
    distribution, while its step-boundary momenta have <P^2> = M kT (1 - (omega h)^2 / 4)
    (Leimkuhler & Matthews 2013); the free rotation is the same in both. At omega h = 1 the
    boundary kinetic energy is (3 * 3/4 + 2) / 5 = 0.85 of the bath's, the half-step one all of it.
    """
    from omm_axes.core.thermostats import LangevinThermostat

    n, h, omega, bond = 400, 0.002, 500.0, 0.1
    masses = np.tile([12.0, 1.008], n)
    rng = np.random.default_rng(3)
    anchors = np.repeat(rng.uniform(0.0, 5.0, size=(n, 3)), 2, axis=0)
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    sites = anchors.copy()
    sites[1::2] += bond * direction
    pairs = np.arange(2 * n).reshape(n, 2)
    constraints = BondConstraints(pairs, np.full(n, bond), masses, 1e-12)
    springs = masses[:, None] * omega**2

    def forces(x):
        return 0.5 * float(np.sum(springs * (x - anchors) ** 2)), -springs * (x - anchors)

    dynamics = AxisDynamics(
        [RigidBody.point_mass(m) for m in masses],
        forces,
        method="splitting",
        timestep=h,
        method_options={"constraints": constraints, "thermostat": LangevinThermostat(300.0, 10.0, seed=11)},
    )
    dynamics.set_site_state(sites, np.zeros_like(sites))
    assert dynamics.reports_half_step
    dynamics.step(3000)
    half, boundary = [], []
    for _ in range(100):
        dynamics.step(30)
        half.append(dynamics.reported_kinetic_energies()["kinetic"])
        boundary.append(dynamics.kinetic_energies()["kinetic"])
    x = dynamics.site_positions()
    assert constraints.velocity_deviation(x, dynamics.reported_site_velocities()) < 1e-9
    bath = 0.5 * (5 * n) * 0.0083144626 * 300.0
    # 100 samples 30 steps (0.6 friction times) apart, 2000 degrees of freedom: the relative standard error
    # of each mean is about sqrt(2 / 2000 / 100) = 0.3 %; 1.5 % is five of them.
    assert np.mean(half) == pytest.approx(bath, rel=0.015)
    assert np.mean(boundary) == pytest.approx(0.85 * bath, rel=0.015)
