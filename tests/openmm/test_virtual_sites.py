"""Virtual sites of every OpenMM kind as massless body-fixed sites of the body of their parents."""

from __future__ import annotations

import numpy as np
import openmm
import openmm.unit as unit
import pytest

from omm_axes import AxisIntegrator
from omm_axes.core.rigidbody import RigidBodySet
from omm_axes.openmm.forces import OpenMMForces
from omm_axes.openmm.system import bodies_from_system

#: One water-like triangle (O, H, H; nm) and its virtual sites: every kind, off the plane too, and one
#: site whose parent is another virtual site.
TRIANGLE = np.array([[0.0, 0.0, 0.0], [0.09572, 0.0, 0.0], [-0.0240, 0.0927, 0.0]])


def _virtual_sites(first: int) -> list[openmm.VirtualSite]:
    o, h1, h2 = first, first + 1, first + 2
    return [
        openmm.TwoParticleAverageSite(o, h1, 0.3, 0.7),
        openmm.ThreeParticleAverageSite(o, h1, h2, 0.6, 0.2, 0.2),
        openmm.OutOfPlaneSite(o, h1, h2, 0.2, 0.3, 6.0),
        openmm.LocalCoordinatesSite([o, h1, h2], [1, 0, 0], [-1, 1, 0], [-1, 0, 1], openmm.Vec3(0.02, 0.03, -0.04)),
        openmm.TwoParticleAverageSite(first + 4, o, 0.5, 0.5),  # parent: the three-particle average
    ]


def _system(n_molecules: int = 3, seed: int = 0) -> tuple[openmm.System, np.ndarray]:
    """Molecules of 3 massive particles (SETTLE-like triangle of constraints) and 5 virtual sites, with
    charges on every site (neutral molecules), Lennard-Jones on the first, no cutoff."""
    rng = np.random.default_rng(seed)
    system = openmm.System()
    nonbonded = openmm.NonbondedForce()
    nonbonded.setNonbondedMethod(openmm.NonbondedForce.NoCutoff)
    positions = []
    charges = [-0.6, 0.3, 0.3, 0.4, -0.5, 0.2, -0.3, 0.2]
    for m in range(n_molecules):
        first = system.getNumParticles()
        for mass in (16.0, 1.0, 1.0):
            system.addParticle(mass)
        for _ in range(5):
            system.addParticle(0.0)
        for i, j in ((0, 1), (0, 2), (1, 2)):
            system.addConstraint(first + i, first + j, float(np.linalg.norm(TRIANGLE[i] - TRIANGLE[j])))
        for k, site in enumerate(_virtual_sites(first)):
            system.setVirtualSite(first + 3 + k, site)
        for k, charge in enumerate(charges):
            nonbonded.addParticle(charge, 0.315 if k == 0 else 1.0, 0.65 if k == 0 else 0.0)
        angle = rng.normal(size=3)
        theta = np.linalg.norm(angle)
        kx = np.array([[0, -angle[2], angle[1]], [angle[2], 0, -angle[0]], [-angle[1], angle[0], 0]]) / theta
        rotation = np.eye(3) + np.sin(theta) * kx + (1 - np.cos(theta)) * kx @ kx
        triangle = TRIANGLE @ rotation.T + [0.33 * m, 0.05 * m, 0.0]
        positions += list(triangle) + [np.zeros(3)] * 5
    for m in range(n_molecules):
        for i in range(8):
            for j in range(i + 1, 8):
                nonbonded.addException(8 * m + i, 8 * m + j, 0.0, 1.0, 0.0)
    system.addForce(nonbonded)
    return system, _placed(system, np.array(positions))


def _placed(system: openmm.System, positions: np.ndarray) -> np.ndarray:
    """The positions with every virtual site computed by OpenMM."""
    context = openmm.Context(system, openmm.VerletIntegrator(1e-3), openmm.Platform.getPlatformByName("Reference"))
    context.setPositions(positions)
    context.computeVirtualSites()
    return context.getState(getPositions=True).getPositions(asNumpy=True).value_in_unit(unit.nanometer)


def test_virtual_sites_join_their_parents_body_at_their_definitions():
    system, positions = _system()
    found = bodies_from_system(system, positions)
    assert [str(b.kind) for b in found.bodies] == ["planar"] * 3
    assert [b.n_massless for b in found.bodies] == [5] * 3
    np.testing.assert_array_equal(found.order, np.arange(24))
    bodies = RigidBodySet(found.bodies)
    centers, axes, _, _ = bodies.project_site_state(positions[found.order])
    # The body puts each virtual site where OpenMM's computeVirtualSites does (independent code).
    np.testing.assert_allclose(bodies.site_positions(centers, axes), positions[found.order], atol=1e-14)


def test_openmm_returns_undistributed_virtual_forces_that_the_backend_removes():
    """OpenMM adds the force on a virtual site to its parents and still reports it in the site's row."""
    system, positions = _system(2)
    backend = OpenMMForces(system, "Reference")
    _, forces = backend.compute(positions)
    raw = (
        backend.context.getState(getForces=True)
        .getForces(asNumpy=True)
        .value_in_unit(unit.kilojoule_per_mole / unit.nanometer)
    )
    virtual = [i for i in range(system.getNumParticles()) if system.isVirtualSite(i)]
    assert np.abs(raw[virtual]).max() > 1.0  # what OpenMM returns
    assert np.all(forces[virtual] == 0.0)
    np.testing.assert_array_equal(np.delete(forces, virtual, axis=0), np.delete(raw, virtual, axis=0))


def _rotation(angle: np.ndarray) -> np.ndarray:
    theta = np.linalg.norm(angle)
    k = angle / theta
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * kx + (1 - np.cos(theta)) * kx @ kx


def test_generalized_forces_match_finite_differences_of_the_energy_in_rigid_body_coordinates():
    """F_R and the torque from the dynamical axes' F_k against central differences of OpenMM's energy.

    Each body (its three massive particles) is translated along e_a or rotated about e_a through its
    centre of mass; OpenMM then places the virtual sites itself (computeVirtualSites), so the energy
    is independent of this package's body coordinates. With the virtual sites' rows summed too (what
    getState returns), the forces on them would count twice and the test fails.
    """
    system, positions = _system(3, seed=2)
    found = bodies_from_system(system, positions)
    bodies = RigidBodySet(found.bodies)
    backend = OpenMMForces(system, "Reference")
    _, forces = backend.compute(positions)
    centers, axes, _, _ = bodies.project_site_state(positions[found.order])
    center_forces, axis_forces = bodies.generalized_forces(forces[found.order], axes)
    torques = np.cross(axes[:, 0], axis_forces[:, 0]) + np.cross(axes[:, 1], axis_forces[:, 1])
    raw = backend.context.getState(getForces=True).getForces(asNumpy=True)._value
    raw_center, raw_axis = bodies.generalized_forces(np.ascontiguousarray(raw)[found.order], axes)
    context = openmm.Context(system, openmm.VerletIntegrator(1e-3), openmm.Platform.getPlatformByName("Reference"))

    def energy(moved: np.ndarray) -> float:
        context.setPositions(moved)
        context.computeVirtualSites()
        return context.getState(getEnergy=True).getPotentialEnergy().value_in_unit(unit.kilojoule_per_mole)

    step = 1e-5
    for b in range(3):
        massive = np.arange(8 * b, 8 * b + 3)
        for a in range(3):
            shift = np.zeros(3)
            shift[a] = step
            moved = [positions.copy(), positions.copy()]
            moved[0][massive] += shift
            moved[1][massive] -= shift
            fd_force = -(energy(moved[0]) - energy(moved[1])) / (2 * step)
            for sign, target in ((1.0, moved[0]), (-1.0, moved[1])):
                target[massive] = centers[b] + (positions[massive] - centers[b]) @ _rotation(sign * shift).T
            fd_torque = -(energy(moved[0]) - energy(moved[1])) / (2 * step)
            # Central differences of a smooth Coulomb energy: error ~ step^2 |E'''| ~ 1e-10 * 1e4 kJ/mol/nm^3.
            assert center_forces[b, a] == pytest.approx(fd_force, rel=1e-6, abs=1e-5)
            assert torques[b, a] == pytest.approx(fd_torque, rel=1e-6, abs=1e-5)
        assert not np.allclose(raw_center[b], center_forces[b], rtol=1e-3)  # the double count


@pytest.mark.parametrize(
    ("method", "form"),
    [("paper", "lagrangian"), ("paper", "hamiltonian"), ("splitting", "lagrangian"), ("rk4", "lagrangian")],
)
def test_integrator_keeps_virtual_sites_exact_and_conserves_energy(method, form):
    system, positions = _system(3, seed=4)
    integrator = AxisIntegrator(0.5 * unit.femtoseconds, method=method, form=form)
    context = openmm.Context(system, integrator, openmm.Platform.getPlatformByName("Reference"))
    context.setPositions(positions)
    context.setVelocitiesToTemperature(300.0, 1)
    energies = []
    for _ in range(40):
        integrator.step(1)
        state = context.getState(getEnergy=True, getPositions=True)
        energies.append((state.getPotentialEnergy() + state.getKineticEnergy()).value_in_unit(unit.kilojoule_per_mole))
    written = state.getPositions(asNumpy=True).value_in_unit(unit.nanometer)
    context.computeVirtualSites()
    recomputed = context.getState(getPositions=True).getPositions(asNumpy=True).value_in_unit(unit.nanometer)
    assert np.abs(recomputed - written).max() < 1e-13  # nothing moves beyond round-off
    for m in range(3):
        sides = [np.linalg.norm(written[8 * m + i] - written[8 * m + j]) for i, j in ((0, 1), (0, 2), (1, 2))]
        np.testing.assert_allclose(
            sides, [np.linalg.norm(TRIANGLE[i] - TRIANGLE[j]) for i, j in ((0, 1), (0, 2), (1, 2))], rtol=1e-12
        )
    # 9 rotational + 9 translational degrees of freedom, no virtual site counted
    # (OpenMM's rule: 3 per massive particle, 27, minus 9 constraints).
    assert integrator.degrees_of_freedom == 3 * 9 - 9
    kinetic = state.getKineticEnergy().value_in_unit(unit.kilojoule_per_mole)
    expected = 2 * kinetic / (18 * unit.MOLAR_GAS_CONSTANT_R.value_in_unit(unit.kilojoule_per_mole / unit.kelvin))
    assert integrator.computeSystemTemperature().value_in_unit(unit.kelvin) == pytest.approx(expected, rel=1e-10)
    # Energy exchanged between kinetic and potential is ~10 kJ/mol; at 0.5 fs both schemes hold E to < 1e-3 of it.
    assert np.ptp(energies) < 1e-2


def _two_molecules_and_an_ion() -> tuple[openmm.System, np.ndarray]:
    system, positions = _system(2)
    system.addParticle(23.0)
    positions = np.vstack([positions, [[1.0, 1.0, 1.0]]])
    force = next(f for f in system.getForces() if isinstance(f, openmm.NonbondedForce))
    force.addParticle(0.0, 1.0, 0.0)
    system.addParticle(0.0)
    force.addParticle(0.0, 1.0, 0.0)
    positions = np.vstack([positions, [[0.0, 0.0, 0.0]]])
    return system, positions


@pytest.mark.parametrize(
    ("site", "message"),
    [
        ((openmm.TwoParticleAverageSite, 0, 8, 0.5, 0.5), "virtual site 17 .* several bodies"),
        ((openmm.TwoParticleAverageSite, 0, 16, 0.5, 0.5), "virtual site 17 .* several bodies"),
        ((openmm.TwoParticleAverageSite, 16, 16, 0.5, 0.5), "virtual site 17 .* a free particle"),
        ((openmm.TwoParticleAverageSite, 0, 1, 0.5, 0.6), "virtual site 17 .* not 1"),
        (
            (openmm.SymmetrySite, 0, *(openmm.Vec3(*row) for row in np.eye(3)), openmm.Vec3(0, 0, 0), False),
            "virtual site 17 is a .*, which is not fixed in a rigid body",
        ),
    ],
)
def test_virtual_sites_no_body_carries_are_refused_with_their_name(site, message):
    system, positions = _two_molecules_and_an_ion()
    system.setVirtualSite(17, site[0](*site[1:]))
    with pytest.raises(ValueError, match=message) as error:
        bodies_from_system(system, positions)
    assert "\n" not in str(error.value)


def test_refusal_reaches_the_integrator_before_any_step():
    system, positions = _two_molecules_and_an_ion()
    system.setVirtualSite(17, openmm.TwoParticleAverageSite(0, 8, 0.5, 0.5))
    integrator = AxisIntegrator(1 * unit.femtoseconds)
    context = openmm.Context(system, integrator, openmm.Platform.getPlatformByName("Reference"))
    context.setPositions(positions)
    with pytest.raises(ValueError, match="virtual site 17"):
        integrator.step(1)


def test_explicit_groups_carry_the_virtual_sites_of_their_particles():
    system, positions = _system(2)
    plain = bodies_from_system(system, positions, groups=[[0, 1, 2], [8, 9, 10]])
    listed = bodies_from_system(system, positions, groups=[list(range(8)), list(range(8, 16))])
    for found in (plain, listed):
        assert [b.n_massless for b in found.bodies] == [5, 5]
        np.testing.assert_array_equal(found.order, np.arange(16))
    np.testing.assert_allclose(plain.bodies[0].body_coordinates, listed.bodies[0].body_coordinates, atol=1e-15)
    with pytest.raises(ValueError, match="virtual site 3 is listed in rigid group 1"):
        bodies_from_system(system, positions, groups=[[0, 1, 2], [8, 9, 10, 3]])
