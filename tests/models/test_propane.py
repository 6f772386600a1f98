"""Tests for omm_axes.models.propane: the Table 1 model, the BCC start and the OpenMM System/Topology."""

from __future__ import annotations

import math

import numpy as np
import openmm
import openmm.unit as unit
import pytest

from omm_axes.models.propane import DEFAULT_TEMPERATURE, PropaneBox, PropaneModel, build_propane
from omm_axes.units import BOLTZMANN

# Table 1 of Perram & Petersen, typed in again here rather than read from the module.
TABLE1_SIGMA = 0.392
TABLE1_EPSILON = 62.0 * BOLTZMANN
TABLE1_BOND = 0.153
TABLE1_DENSITY = 2.5
MASS_CH3 = 15.035
MASS_CH2 = 14.027


@pytest.fixture(scope="module")
def box16() -> PropaneBox:
    return build_propane(cells=2, temperature=300.0, seed=3)


@pytest.fixture(scope="module")
def big_box() -> PropaneBox:
    return build_propane(cells=6, temperature=250.0, seed=11)


def molecules(array: np.ndarray) -> np.ndarray:
    """(3N, ...) site array -> (N, 3, ...), written independently of PropaneBox.by_molecule."""
    return np.asarray(array).reshape((-1, 3) + np.asarray(array).shape[1:])


def centres_of_mass(box: PropaneBox) -> np.ndarray:
    m = molecules(box.masses)
    return (m[:, :, None] * molecules(box.positions)).sum(axis=1) / m.sum(axis=1)[:, None]


def kinetic_split(box: PropaneBox) -> tuple[float, float, float]:
    """(total, translational, rotational) kinetic energy, the rotational one from L = I omega."""
    m = molecules(box.masses)
    r = molecules(box.positions)
    v = molecules(box.velocities)
    total = 0.5 * np.sum(m[:, :, None] * v * v)
    mass = m.sum(axis=1)
    com_velocity = (m[:, :, None] * v).sum(axis=1) / mass[:, None]
    translational = 0.5 * np.sum(mass * np.sum(com_velocity**2, axis=1))
    d = r - centres_of_mass(box)[:, None, :]
    u = v - com_velocity[:, None, :]
    angular_momentum = np.sum(m[:, :, None] * np.cross(d, u), axis=1)
    inertia = np.einsum("ms,msk,msk->m", m, d, d)[:, None, None] * np.eye(3) - np.einsum("ms,msi,msj->mij", m, d, d)
    omega = np.linalg.solve(inertia, angular_momentum[:, :, None])[:, :, 0]
    rotational = 0.5 * np.sum(omega * angular_momentum)
    return float(total), float(translational), float(rotational)


# ---------------------------------------------------------------- model and geometry


def test_model_defaults_are_table1() -> None:
    model = PropaneModel()
    assert model.sigma == TABLE1_SIGMA
    assert model.epsilon == pytest.approx(TABLE1_EPSILON, rel=1e-14)
    assert model.epsilon == pytest.approx(0.5155, abs=1e-4)
    assert model.bond_length == TABLE1_BOND
    assert model.number_density == TABLE1_DENSITY
    np.testing.assert_array_equal(model.site_masses(), [MASS_CH3, MASS_CH2, MASS_CH3])


@pytest.mark.parametrize("bond_angle", [109.47, 95.0, 150.0])
def test_reference_geometry(bond_angle: float) -> None:
    model = PropaneModel(bond_angle=bond_angle, bond_length=0.16)
    c1, c2, c3 = model.site_geometry()
    assert np.linalg.norm(c1 - c2) == pytest.approx(0.16, abs=1e-14)
    assert np.linalg.norm(c3 - c2) == pytest.approx(0.16, abs=1e-14)
    cosine = np.dot(c1 - c2, c3 - c2) / 0.16**2
    assert math.degrees(math.acos(cosine)) == pytest.approx(bond_angle, abs=1e-10)
    com = (MASS_CH3 * (c1 + c3) + MASS_CH2 * c2) / (2 * MASS_CH3 + MASS_CH2)
    np.testing.assert_allclose(com, 0.0, atol=1e-15)


@pytest.mark.parametrize("bond_angle", [109.47, 100.0])
def test_every_molecule_has_the_model_geometry(bond_angle: float) -> None:
    box = build_propane(cells=2, model=PropaneModel(bond_angle=bond_angle), seed=5)
    r = molecules(box.positions)
    b1 = r[:, 0] - r[:, 1]
    b2 = r[:, 2] - r[:, 1]
    np.testing.assert_allclose(np.linalg.norm(b1, axis=1), TABLE1_BOND, atol=1e-13)
    np.testing.assert_allclose(np.linalg.norm(b2, axis=1), TABLE1_BOND, atol=1e-13)
    law_of_cosines = TABLE1_BOND * math.sqrt(2.0 - 2.0 * math.cos(math.radians(bond_angle)))
    np.testing.assert_allclose(np.linalg.norm(r[:, 0] - r[:, 2], axis=1), law_of_cosines, atol=1e-13)
    angles = np.degrees(np.arccos(np.sum(b1 * b2, axis=1) / TABLE1_BOND**2))
    np.testing.assert_allclose(angles, bond_angle, atol=1e-9)


# ---------------------------------------------------------------- lattice


@pytest.mark.parametrize("cells", [1, 2, 3])
def test_number_of_molecules_and_density(cells: int) -> None:
    box = build_propane(cells=cells)
    n = 2 * cells**3
    assert box.n_molecules == n
    assert box.n_sites == 3 * n
    assert box.positions.shape == (3 * n, 3)
    assert box.box.shape == (3,)
    assert box.box[0] == box.box[1] == box.box[2]
    assert n / np.prod(box.box) == pytest.approx(TABLE1_DENSITY, rel=1e-12)


def test_two_molecule_box_edge() -> None:
    box = build_propane(cells=1)
    assert box.n_molecules == 2
    assert box.box[0] == pytest.approx(0.928, abs=1e-3)


def test_other_density() -> None:
    box = build_propane(cells=2, model=PropaneModel(number_density=1.0))
    assert box.box[0] == pytest.approx(16.0 ** (1 / 3), rel=1e-12)


def test_masses_and_molecule_index(box16: PropaneBox) -> None:
    np.testing.assert_array_equal(molecules(box16.masses), np.tile([MASS_CH3, MASS_CH2, MASS_CH3], (16, 1)))
    np.testing.assert_array_equal(box16.molecule_index, np.repeat(np.arange(16), 3))
    np.testing.assert_array_equal(box16.sigma, np.full(48, TABLE1_SIGMA))
    np.testing.assert_allclose(box16.epsilon, TABLE1_EPSILON, rtol=1e-14)


@pytest.mark.parametrize("cells", [1, 2, 3])
def test_centres_of_mass_on_a_bcc_lattice(cells: int) -> None:
    box = build_propane(cells=cells, seed=cells)
    edge = box.box[0]
    half_a = 0.5 * edge / cells
    com = centres_of_mass(box)
    assert np.all((com >= 0.0) & (com < edge))
    assert np.all((box.positions >= 0.0) & (box.positions < edge))
    steps = (com - com[0]) / half_a
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-10)
    parity = np.round(steps).astype(int) % 2
    # BCC: corner sites have all-even offsets from each other, body centres all-odd from corners.
    assert np.all(parity == parity[:, :1])
    sites = {tuple(s) for s in (np.round(steps).astype(int) % (2 * cells))}
    assert len(sites) == box.n_molecules
    assert np.sum(parity[:, 0] == 0) == np.sum(parity[:, 0] == 1) == cells**3


def test_own_centres_of_mass_helper_agrees(box16: PropaneBox) -> None:
    np.testing.assert_allclose(box16.centres_of_mass(), centres_of_mass(box16), atol=1e-14)
    np.testing.assert_array_equal(box16.by_molecule(box16.positions)[3], box16.positions[box16.molecule_slice(3)])


def test_orientations_look_uniform(big_box: PropaneBox) -> None:
    r = molecules(big_box.positions)
    along = r[:, 2] - r[:, 0]
    along /= np.linalg.norm(along, axis=1, keepdims=True)
    apex = r[:, 1] - 0.5 * (r[:, 0] + r[:, 2])
    apex /= np.linalg.norm(apex, axis=1, keepdims=True)
    normal = np.cross(along, apex)
    n = big_box.n_molecules
    for axis in (along, apex, normal):
        # Each component of a uniform unit vector has mean 0, variance 1/3: 5 sigma bounds.
        assert np.all(np.abs(axis.mean(axis=0)) < 5.0 / math.sqrt(3 * n))
        np.testing.assert_allclose(np.mean(axis**2, axis=0), 1 / 3, atol=5.0 * math.sqrt(4 / 45 / n))


# ---------------------------------------------------------------- velocities


def test_velocities_are_rigid(box16: PropaneBox) -> None:
    r = molecules(box16.positions)
    v = molecules(box16.velocities)
    for i, j in ((0, 1), (1, 2), (0, 2)):
        rate = np.sum((v[:, i] - v[:, j]) * (r[:, i] - r[:, j]), axis=1)
        np.testing.assert_allclose(rate, 0.0, atol=1e-12)
    assert np.max(np.abs(box16.velocities)) > 0.1


def test_zero_total_momentum(box16: PropaneBox) -> None:
    momentum = box16.masses @ box16.velocities
    np.testing.assert_allclose(momentum, 0.0, atol=1e-11)


@pytest.mark.parametrize("temperature", [300.0, 42.5, 0.0])
def test_instantaneous_temperature_is_exact(temperature: float) -> None:
    box = build_propane(cells=2, temperature=temperature, seed=7)
    n = box.n_molecules
    assert box.degrees_of_freedom() == 6 * n - 3
    kinetic = 0.5 * np.sum(box.masses[:, None] * box.velocities**2)
    assert 2 * kinetic / ((6 * n - 3) * BOLTZMANN) == pytest.approx(temperature, rel=1e-12, abs=1e-12)
    assert box.instantaneous_temperature() == pytest.approx(temperature, rel=1e-12, abs=1e-12)
    assert box.temperature == temperature
    if temperature == 0.0:
        np.testing.assert_array_equal(box.velocities, 0.0)


def test_equipartition_of_the_sampling(big_box: PropaneBox) -> None:
    total, translational, rotational = kinetic_split(big_box)
    assert translational + rotational == pytest.approx(total, rel=1e-12)  # rigid: no internal motion
    n = big_box.n_molecules
    share = 1.5 * n * BOLTZMANN * 250.0
    # With the total fixed, the translational fraction is ~Beta(3N/2, 3N/2): relative spread 1/sqrt(3N).
    tolerance = 4.0 / math.sqrt(3 * n)
    assert translational == pytest.approx(share, rel=tolerance)
    assert rotational == pytest.approx(share, rel=tolerance)


def test_default_temperature() -> None:
    assert DEFAULT_TEMPERATURE == 300.0
    assert build_propane(cells=1).instantaneous_temperature() == pytest.approx(300.0, rel=1e-12)


def test_seed_reproducibility() -> None:
    first = build_propane(cells=2, seed=123)
    again = build_propane(cells=2, seed=123)
    other = build_propane(cells=2, seed=124)
    np.testing.assert_array_equal(first.positions, again.positions)
    np.testing.assert_array_equal(first.velocities, again.velocities)
    assert not np.allclose(first.positions, other.positions)
    assert not np.allclose(first.velocities, other.velocities)
    # Same lattice whatever the seed.
    np.testing.assert_allclose(centres_of_mass(first), centres_of_mass(other), atol=1e-13)


# ---------------------------------------------------------------- OpenMM


def test_openmm_system(box16: PropaneBox) -> None:
    system, topology, positions = box16.to_openmm(cutoff=0.9, switch_distance=0.8)
    n = box16.n_molecules
    edge = box16.box[0]
    assert system.getNumParticles() == 3 * n
    for i in range(3 * n):
        assert system.getParticleMass(i).value_in_unit(unit.dalton) == box16.masses[i]
    vectors = np.array([v.value_in_unit(unit.nanometer) for v in system.getDefaultPeriodicBoxVectors()])
    np.testing.assert_allclose(vectors, edge * np.eye(3), rtol=1e-14)

    assert system.getNumConstraints() == 3 * n
    expected = {
        frozenset((0, 1)): TABLE1_BOND,
        frozenset((1, 2)): TABLE1_BOND,
        frozenset((0, 2)): TABLE1_BOND * math.sqrt(2 - 2 * math.cos(math.radians(109.47))),
    }
    for k in range(system.getNumConstraints()):
        i, j, distance = system.getConstraintParameters(k)
        assert i // 3 == j // 3
        assert distance.value_in_unit(unit.nanometer) == pytest.approx(expected[frozenset((i % 3, j % 3))], abs=1e-12)

    (nonbonded,) = [f for f in system.getForces() if isinstance(f, openmm.NonbondedForce)]
    assert nonbonded.getNonbondedMethod() == openmm.NonbondedForce.CutoffPeriodic
    assert nonbonded.getCutoffDistance().value_in_unit(unit.nanometer) == pytest.approx(0.9)
    assert nonbonded.getUseSwitchingFunction()
    assert nonbonded.getSwitchingDistance().value_in_unit(unit.nanometer) == pytest.approx(0.8)
    assert not nonbonded.getUseDispersionCorrection()
    for i in range(3 * n):
        charge, sigma, epsilon = nonbonded.getParticleParameters(i)
        assert charge.value_in_unit(unit.elementary_charge) == 0.0
        assert sigma.value_in_unit(unit.nanometer) == pytest.approx(TABLE1_SIGMA)
        assert epsilon.value_in_unit(unit.kilojoule_per_mole) == pytest.approx(TABLE1_EPSILON)
    pairs = set()
    for k in range(nonbonded.getNumExceptions()):
        i, j, charge_product, _, epsilon = nonbonded.getExceptionParameters(k)
        assert charge_product.value_in_unit(unit.elementary_charge**2) == 0.0
        assert epsilon.value_in_unit(unit.kilojoule_per_mole) == 0.0
        pairs.add(frozenset((i, j)))
    intramolecular = {frozenset((3 * m + a, 3 * m + b)) for m in range(n) for a, b in ((0, 1), (1, 2), (0, 2))}
    assert pairs == intramolecular

    np.testing.assert_allclose(np.array(positions.value_in_unit(unit.nanometer)), box16.positions, atol=1e-15)


def test_openmm_options(box16: PropaneBox) -> None:
    system, _, _ = box16.to_openmm(constraints=False)
    assert system.getNumConstraints() == 0
    (nonbonded,) = [f for f in system.getForces() if isinstance(f, openmm.NonbondedForce)]
    assert not nonbonded.getUseSwitchingFunction()
    assert nonbonded.getNumExceptions() == 3 * box16.n_molecules


def test_openmm_energy_matches_an_independent_lennard_jones_sum(box16: PropaneBox) -> None:
    cutoff = 0.9
    system, _, positions = box16.to_openmm(cutoff=cutoff)
    context = openmm.Context(system, openmm.VerletIntegrator(0.001), openmm.Platform.getPlatformByName("Reference"))
    context.setPositions(positions)
    energy = context.getState(getEnergy=True).getPotentialEnergy().value_in_unit(unit.kilojoule_per_mole)

    r = box16.positions
    edge = box16.box[0]
    i, j = np.triu_indices(len(r), k=1)
    keep = i // 3 != j // 3
    d = r[i[keep]] - r[j[keep]]
    d -= edge * np.round(d / edge)
    distance = np.linalg.norm(d, axis=1)
    distance = distance[distance < cutoff]
    x6 = (TABLE1_SIGMA / distance) ** 6
    reference = np.sum(4 * TABLE1_EPSILON * (x6 * x6 - x6))
    assert energy == pytest.approx(reference, rel=1e-9)
    assert energy < 0.0


def test_openmm_verlet_keeps_molecules_rigid(box16: PropaneBox) -> None:
    system, _, positions = box16.to_openmm(cutoff=0.9)
    integrator = openmm.VerletIntegrator(0.5 * unit.femtosecond)
    integrator.setConstraintTolerance(1e-8)
    context = openmm.Context(system, integrator, openmm.Platform.getPlatformByName("Reference"))
    context.setPositions(positions)
    context.setVelocities(box16.velocities_quantity())
    integrator.step(20)
    r = context.getState(getPositions=True).getPositions(asNumpy=True).value_in_unit(unit.nanometer)
    r = molecules(np.asarray(r))
    assert not np.allclose(r.reshape(-1, 3), box16.positions, atol=1e-4)  # it moved
    c13 = TABLE1_BOND * math.sqrt(2 - 2 * math.cos(math.radians(109.47)))
    np.testing.assert_allclose(np.linalg.norm(r[:, 0] - r[:, 1], axis=1), TABLE1_BOND, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(r[:, 1] - r[:, 2], axis=1), TABLE1_BOND, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(r[:, 0] - r[:, 2], axis=1), c13, atol=1e-6)


def test_topology(box16: PropaneBox) -> None:
    _, topology, _ = box16.to_openmm()
    n = box16.n_molecules
    residues = list(topology.residues())
    assert topology.getNumChains() == 1
    assert len(residues) == n
    assert all(res.name == "PRP" for res in residues)
    assert all([a.name for a in res.atoms()] == ["C1", "C2", "C3"] for res in residues)
    assert all(a.element.symbol == "C" for a in topology.atoms())
    bonds = [(a.index, b.index) for a, b in topology.bonds()]
    assert len(bonds) == 2 * n
    assert {frozenset(b) for b in bonds} == {frozenset((3 * m + k, 3 * m + k + 1)) for m in range(n) for k in (0, 1)}
    vectors = np.array(topology.getPeriodicBoxVectors().value_in_unit(unit.nanometer))
    np.testing.assert_allclose(vectors, box16.box[0] * np.eye(3), rtol=1e-14)


def test_write_pdb_reads_back_with_mdtraj(tmp_path, box16: PropaneBox) -> None:
    import mdtraj

    path = tmp_path / "propane.pdb"
    box16.write_pdb(path)
    assert "CRYST1" in path.read_text()
    traj = mdtraj.load(str(path))
    assert traj.n_residues == box16.n_molecules
    assert traj.n_atoms == box16.n_sites
    assert [r.name for r in traj.topology.residues] == ["PRP"] * box16.n_molecules
    np.testing.assert_allclose(traj.unitcell_lengths[0], box16.box, atol=1e-4)
    np.testing.assert_allclose(traj.xyz[0], box16.positions, atol=1e-4)


def test_write_pdb_for_the_two_molecule_box(tmp_path) -> None:
    import mdtraj

    box = build_propane(cells=1)
    box.write_pdb(tmp_path / "two.pdb")
    traj = mdtraj.load(str(tmp_path / "two.pdb"))
    assert traj.n_residues == 2
    np.testing.assert_allclose(traj.unitcell_lengths[0], box.box, atol=1e-4)


# ---------------------------------------------------------------- units and errors


def test_quantities_are_accepted() -> None:
    box = build_propane(cells=2, temperature=300 * unit.kelvin, seed=1)
    plain = build_propane(cells=2, temperature=300.0, seed=1)
    np.testing.assert_allclose(box.velocities, plain.velocities, rtol=1e-14)
    assert box.instantaneous_temperature() == pytest.approx(300.0, rel=1e-12)
    system, _, _ = box.to_openmm(cutoff=9 * unit.angstrom, switch_distance=8 * unit.angstrom)
    (nonbonded,) = [f for f in system.getForces() if isinstance(f, openmm.NonbondedForce)]
    assert nonbonded.getCutoffDistance().value_in_unit(unit.nanometer) == pytest.approx(0.9)
    assert nonbonded.getSwitchingDistance().value_in_unit(unit.nanometer) == pytest.approx(0.8)
    model = PropaneModel(sigma=3.92 * unit.angstrom, bond_angle=0.5 * math.pi * unit.radian)
    assert model.sigma == pytest.approx(TABLE1_SIGMA)
    assert model.bond_angle == pytest.approx(90.0)


@pytest.mark.parametrize("cells", [0, -1, 1.5, "2", True, None])
def test_bad_cells(cells) -> None:
    with pytest.raises(ValueError, match="cells must be an integer >= 1"):
        build_propane(cells=cells)


@pytest.mark.parametrize(
    ("temperature", "message"),
    [(-1.0, "non-negative"), (float("nan"), "finite"), (float("inf"), "finite"), (5 * unit.nanometer, "temperature")],
)
def test_bad_temperature(temperature, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        build_propane(cells=1, temperature=temperature)


@pytest.mark.parametrize("bond_angle", [0.0, -10.0, 180.0, 200.0])
def test_bad_bond_angle(bond_angle: float) -> None:
    with pytest.raises(ValueError, match="bond_angle must lie strictly between 0 and 180 degrees"):
        PropaneModel(bond_angle=bond_angle)


@pytest.mark.parametrize("name", ["sigma", "bond_length", "epsilon_over_kb", "number_density", "mass_ch3"])
@pytest.mark.parametrize("value", [-1.0, 0.0, float("nan")])
def test_bad_model_values(name: str, value: float) -> None:
    with pytest.raises(ValueError, match=name):
        PropaneModel(**{name: value})


def test_cutoff_too_large_for_the_box() -> None:
    box = build_propane(cells=1)
    with pytest.raises(ValueError, match=r"cutoff 0\.900 nm exceeds half the box edge \(0\.464 nm\).*more cells"):
        box.to_openmm()
    with pytest.raises(ValueError, match="exceeds half the box edge"):
        box.to_openmm(cutoff=5 * unit.angstrom)
    system, _, _ = box.to_openmm(cutoff=0.46)
    assert system.getNumParticles() == 6


@pytest.mark.parametrize("switch_distance", [0.0, -0.1, 0.9, 1.0])
def test_bad_switch_distance(box16: PropaneBox, switch_distance: float) -> None:
    with pytest.raises(ValueError, match=r"switch_distance must lie in \(0, cutoff\)"):
        box16.to_openmm(cutoff=0.9, switch_distance=switch_distance)


def test_bad_cutoff(box16: PropaneBox) -> None:
    with pytest.raises(ValueError, match="cutoff must be positive"):
        box16.to_openmm(cutoff=0.0)


def test_unequal_bonds_give_an_exact_geometry_in_its_principal_frame() -> None:
    model = PropaneModel(outer_bond_length=0.160)
    geometry = model.site_geometry()
    c1_c3 = np.sqrt(0.153**2 + 0.160**2 - 2 * 0.153 * 0.160 * np.cos(np.radians(109.47)))
    np.testing.assert_allclose(model.site_distances(), [0.153, 0.160, c1_c3], rtol=1e-12)
    masses = model.site_masses()
    np.testing.assert_allclose(masses @ geometry, 0.0, atol=1e-15)
    relative = geometry
    inertia = np.einsum("i,ij->", masses, relative**2) * np.eye(3) - np.einsum(
        "i,ia,ib->ab", masses, relative, relative
    )
    np.testing.assert_allclose(inertia - np.diag(np.diag(inertia)), 0.0, atol=1e-14)
    assert geometry[2, 0] > geometry[0, 0]  # x runs from C1 towards C3
    box = build_propane(cells=1, seed=3, model=model)
    system, _, _ = box.to_openmm(cutoff=0.45)
    lengths = sorted(system.getConstraintParameters(k)[2].value_in_unit(unit.nanometer) for k in range(3))
    np.testing.assert_allclose(lengths, sorted([0.153, 0.160, c1_c3]), rtol=1e-12)
    assert box.instantaneous_temperature() == pytest.approx(300.0)
