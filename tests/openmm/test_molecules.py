"""Rigid molecules other than water, from their constraints: linear, symmetric top, planar ring, a mixture with ions.

How an OpenMM user holds a linear triatomic (CO2) rigid, and what this integrator makes of it:

* supported: mass on the two ends, one constraint between them, the middle site a massless
  ``TwoParticleAverageSite`` (the usual rigid CO2 of OpenMM, since three collinear constrained
  particles have no stable constraint solution): a linear body of 5 degrees of freedom;
* supported: three massive particles with the two bond constraints, listed as one rigid group
  (``AxisIntegrator(groups=...)``): a rigid rod (OpenMM's own integrators would let it bend);
* refused, with the fix in the message: three massive particles with bond constraints only and no
  group (not rigid: bending is free), or with the end-to-end constraint too (a straight triangle,
  dependent constraints on which OpenMM's solver returns NaN).
"""

from __future__ import annotations

import numpy as np
import openmm
import openmm.unit as unit
import pytest

from omm_axes import AxisIntegrator
from omm_axes.openmm.system import bodies_from_system

CO = 0.116  # C=O bond, nm


class _Builder:
    """A System of molecules placed at given centres, with charges and Lennard-Jones, no cutoff."""

    def __init__(self) -> None:
        self.system = openmm.System()
        self.nonbonded = openmm.NonbondedForce()
        self.nonbonded.setNonbondedMethod(openmm.NonbondedForce.NoCutoff)
        self.system.addForce(self.nonbonded)
        self.positions: list[np.ndarray] = []
        self.rng = np.random.default_rng(11)

    def _rotation(self) -> np.ndarray:
        q, r = np.linalg.qr(self.rng.normal(size=(3, 3)))
        q = q * np.sign(np.diag(r))
        return q if np.linalg.det(q) > 0 else -q

    def molecule(self, masses, sites, charges, constraints, center, virtual=()) -> list[int]:
        """Add one molecule: sites (nm, its own frame), constrained pairs (local), virtual sites (local parents)."""
        first = self.system.getNumParticles()
        rotation = self._rotation()
        placed = np.asarray(sites, dtype=float) @ rotation.T + center
        for mass, charge, site in zip(masses, charges, placed, strict=True):
            self.system.addParticle(mass)
            self.nonbonded.addParticle(charge, 0.3, 0.4 if mass > 0 else 0.0)
            self.positions.append(site)
        for i, j in constraints:
            self.system.addConstraint(first + i, first + j, float(np.linalg.norm(placed[i] - placed[j])))
        for local, make in virtual:
            self.system.setVirtualSite(first + local, make(first))
        members = list(range(first, first + len(masses)))
        for a in members:
            for b in members:
                if a < b:
                    self.nonbonded.addException(a, b, 0.0, 1.0, 0.0)
        return members

    def co2_virtual_carbon(self, center) -> list[int]:
        return self.molecule(
            [22.0, 0.0, 22.0],  # the carbon's mass on the oxygens: the molecule's mass kept (its moment is not)
            [[-CO, 0, 0], [0, 0, 0], [CO, 0, 0]],
            [-0.35, 0.7, -0.35],
            [(0, 2)],
            center,
            virtual=[(1, lambda f: openmm.TwoParticleAverageSite(f, f + 2, 0.5, 0.5))],
        )

    def co2_massive(self, center, end_to_end: bool = False) -> list[int]:
        pairs = [(0, 1), (1, 2)] + ([(0, 2)] if end_to_end else [])
        return self.molecule(
            [16.0, 12.0, 16.0], [[-CO, 0, 0], [0, 0, 0], [CO, 0, 0]], [-0.35, 0.7, -0.35], pairs, center
        )

    def ammonia(self, center) -> list[int]:
        # N above a triangle of H: a symmetric top (I_1 = I_2), all 6 distances constrained (3M - 6 = 6).
        ring = [[0.0939 * np.cos(a), 0.0939 * np.sin(a), -0.0381] for a in (0, 2 * np.pi / 3, 4 * np.pi / 3)]
        sites = [[0.0, 0.0, 0.0], *ring]
        pairs = [(i, j) for i in range(4) for j in range(i + 1, 4)]
        return self.molecule([14.0, 1.0, 1.0, 1.0], sites, [-0.9, 0.3, 0.3, 0.3], pairs, center)

    def benzene(self, center) -> list[int]:
        # United-atom CH ring: a planar hexagon held by all 15 pair distances.
        sites = [[0.14 * np.cos(a), 0.14 * np.sin(a), 0.0] for a in np.arange(6) * np.pi / 3]
        pairs = [(i, j) for i in range(6) for j in range(i + 1, 6)]
        return self.molecule([13.0] * 6, sites, [0.1, -0.1] * 3, pairs, center)

    def water4(self, center) -> list[int]:
        sites = [[0, 0, 0], [0.09572, 0, 0], [-0.0240, 0.0927, 0], [0, 0, 0]]
        return self.molecule(
            [16.0, 1.008, 1.008, 0.0],
            sites,
            [0.0, 0.52, 0.52, -1.04],
            [(0, 1), (0, 2), (1, 2)],
            center,
            virtual=[(3, lambda f: openmm.ThreeParticleAverageSite(f, f + 1, f + 2, 0.786, 0.107, 0.107))],
        )

    def ion(self, center, mass, charge) -> list[int]:
        return self.molecule([mass], [[0.0, 0.0, 0.0]], [charge], [], center)

    def context(self, integrator) -> openmm.Context:
        context = openmm.Context(self.system, integrator, openmm.Platform.getPlatformByName("Reference"))
        context.setPositions(np.array(self.positions))
        context.computeVirtualSites()
        # Maxwell velocities at 300 K drawn here: setVelocitiesToTemperature applies OpenMM's velocity
        # constraints, which return NaN for the dependent constraints of a planar ring. The integrator
        # projects them onto rigid motion.
        masses = np.array(
            [self.system.getParticleMass(i).value_in_unit(unit.dalton) for i in range(len(self.positions))]
        )
        kt = unit.MOLAR_GAS_CONSTANT_R.value_in_unit(unit.kilojoule_per_mole / unit.kelvin) * 300.0
        scale = np.sqrt(np.divide(kt, masses, out=np.zeros_like(masses), where=masses > 0))
        context.setVelocities(self.rng.normal(size=(len(masses), 3)) * scale[:, None])
        return context


def _run(context: openmm.Context, integrator, steps: int) -> np.ndarray:
    energies = []
    for _ in range(steps):
        integrator.step(1)
        state = context.getState(getEnergy=True)
        energies.append((state.getPotentialEnergy() + state.getKineticEnergy()).value_in_unit(unit.kilojoule_per_mole))
    return np.array(energies)


def _exact_virtual_sites(context: openmm.Context) -> float:
    before = context.getState(getPositions=True).getPositions(asNumpy=True).value_in_unit(unit.nanometer)
    context.computeVirtualSites()
    after = context.getState(getPositions=True).getPositions(asNumpy=True).value_in_unit(unit.nanometer)
    return float(np.abs(after - before).max())


def _grid(n: int) -> list[np.ndarray]:
    return [np.array([0.55 * (k % 3), 0.55 * ((k // 3) % 3), 0.55 * (k // 9)]) for k in range(n)]


def test_linear_co2_with_a_virtual_carbon_is_a_linear_body_of_five_degrees_of_freedom():
    builder = _Builder()
    for center in _grid(4):
        builder.co2_virtual_carbon(center)
    found = bodies_from_system(builder.system, np.array(builder.positions))
    assert [str(b.kind) for b in found.bodies] == ["linear"] * 4
    integrator = AxisIntegrator(1.0 * unit.femtoseconds, method="paper")
    context = builder.context(integrator)
    energies = _run(context, integrator, 40)
    assert integrator.degrees_of_freedom == 4 * 5 == 4 * (3 * 2 - 1)  # OpenMM's count: 2 massive, 1 constraint
    assert _exact_virtual_sites(context) < 1e-13
    # Consistent forces (no cutoff) and a seventh-order scheme at 1 fs: E kept to ~1e-8 of the exchange.
    assert np.ptp(energies) < 1e-6 * np.abs(energies).max() + 1e-8


def test_linear_co2_of_three_massive_sites_is_a_rod_only_as_a_group():
    builder = _Builder()
    molecules = [builder.co2_massive(center) for center in _grid(3)]
    positions = np.array(builder.positions)
    assert bodies_from_system(builder.system, positions).n_flexible_constraints == 2 * 3  # bending free: RATTLE
    integrator = AxisIntegrator(1.0 * unit.femtoseconds, method="splitting", groups=molecules)
    context = builder.context(integrator)
    energies = _run(context, integrator, 40)
    assert integrator.degrees_of_freedom == 3 * 5
    final = context.getState(getPositions=True).getPositions(asNumpy=True).value_in_unit(unit.nanometer)
    for first, middle, last in molecules:  # straight and of its length
        np.testing.assert_allclose(final[first] + final[last] - 2 * final[middle], 0.0, atol=1e-13)
        assert np.linalg.norm(final[last] - final[first]) == pytest.approx(2 * CO, rel=1e-12)
    assert np.ptp(energies) < 1e-3 * np.abs(energies).max()
    straight = _Builder()
    straight.co2_massive(np.zeros(3), end_to_end=True)
    with pytest.raises(ValueError, match="fit only a straight triangle"):
        bodies_from_system(straight.system, np.array(straight.positions))


def test_ammonia_is_a_symmetric_top_and_benzene_a_planar_body():
    builder = _Builder()
    builder.ammonia(np.zeros(3))
    builder.benzene(np.array([0.6, 0.0, 0.0]))
    found = bodies_from_system(builder.system, np.array(builder.positions))
    top, ring = found.bodies
    assert str(top.kind) == "3d" and top.moments_of_inertia[0] == pytest.approx(top.moments_of_inertia[1], rel=1e-10)
    assert str(ring.kind) == "planar" and not found.constraints_independent  # 15 distances, 3M - 6 = 12 free


@pytest.mark.parametrize("method", ["paper", "splitting"])
def test_a_mixture_of_molecule_kinds_and_ions_runs_in_one_system(method):
    """Water with a charge site, CO2 with a virtual carbon, ammonia, benzene and two free ions together."""
    builder = _Builder()
    places = iter(_grid(9))
    for _ in range(2):
        builder.water4(next(places))
    builder.co2_virtual_carbon(next(places))
    builder.ammonia(next(places))
    builder.benzene(next(places))
    builder.ion(next(places), 22.99, 1.0)
    builder.ion(next(places), 35.45, -1.0)
    builder.system.addForce(openmm.CMMotionRemover())
    found = bodies_from_system(builder.system, np.array(builder.positions))
    assert [str(b.kind) for b in found.bodies] == ["planar", "planar", "linear", "3d", "planar", "point", "point"]
    integrator = AxisIntegrator(0.5 * unit.femtoseconds, method=method)
    context = builder.context(integrator)
    energies = _run(context, integrator, 60)
    assert integrator.degrees_of_freedom == 6 + 6 + 5 + 6 + 6 + 3 + 3 - 3
    assert _exact_virtual_sites(context) < 1e-13
    # Kinetic energy ~ 35 kJ/mol exchanged; paper scheme (order 7) keeps E to round-off level, the
    # second-order splitting to ~(h omega)^2 ~ 1e-4 of it at 0.5 fs and omega ~ 20/ps (hydrogens).
    tolerance = {"paper": 1e-6, "splitting": 2e-3}[method]
    assert np.ptp(energies) < tolerance * 35
