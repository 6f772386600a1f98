"""Tests for omm_axes.forces: the backend protocol, the adapters and the NumPy Lennard-Jones backend.

The Lennard-Jones backend is checked against physics and independent references, never against
its own output: finite differences of its energy, a brute-force double loop over pairs and image
shifts written here, and OpenMM's NonbondedForce on the double-precision Reference platform.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from omm_axes.forces import CallableForces, ForceBackend, LennardJonesForces, NoForces, as_force_backend

# A propane-like united-atom molecule: CH3-CH2-CH3, bond 0.154 nm, angle 112 degrees.
BOND = 0.154
HALF_ANGLE = np.deg2rad(112.0) / 2
BODY_SITES = np.array(
    [
        [BOND * np.sin(HALF_ANGLE), BOND * np.cos(HALF_ANGLE), 0.0],
        [0.0, 0.0, 0.0],
        [-BOND * np.sin(HALF_ANGLE), BOND * np.cos(HALF_ANGLE), 0.0],
    ]
)
SITE_SIGMA = np.array([0.3750, 0.3950, 0.3750])  # nm
SITE_EPSILON = np.array([0.8148, 0.3825, 0.8148])  # kJ/mol


def molecules_in_box(rng, n_molecules, box, min_distance=0.3, max_tries=20000):
    """Random rigid 3-site molecules with every intermolecular site pair (any image) >= min_distance.

    Returns positions (3 n_molecules, 3) nm (molecules whole, centres in the box), per-site
    sigma, epsilon and the molecule index of each site.
    """
    box = np.broadcast_to(np.asarray(box, dtype=float), (3,))
    placed = []
    for _ in range(max_tries):
        if len(placed) == n_molecules:
            break
        rotation = Rotation.random(random_state=rng).as_matrix()
        sites = rng.uniform(0.0, 1.0, 3) * box + BODY_SITES @ rotation.T
        if placed:
            others = np.concatenate(placed)
            d = sites[:, None, :] - others[None, :, :]
            d -= box * np.rint(d / box)
            if np.sqrt((d**2).sum(axis=-1)).min() < min_distance:
                continue
        placed.append(sites)
    assert len(placed) == n_molecules, "could not place the molecules; use a larger box"
    positions = np.concatenate(placed)
    return (
        positions,
        np.tile(SITE_SIGMA, n_molecules),
        np.tile(SITE_EPSILON, n_molecules),
        np.repeat(np.arange(n_molecules), 3),
    )


def pair_energy_and_derivative(r, sigma, epsilon, cutoff, switch_distance):
    """phi(r) and dphi/dr of the (switched) LJ pair potential, written out term by term."""
    if r >= cutoff:
        return 0.0, 0.0
    energy = 4 * epsilon * ((sigma / r) ** 12 - (sigma / r) ** 6)
    derivative = 4 * epsilon * (-12 * sigma**12 / r**13 + 6 * sigma**6 / r**7)
    if switch_distance is not None and r > switch_distance:
        width = cutoff - switch_distance
        x = (r - switch_distance) / width
        switch = 1 - 10 * x**3 + 15 * x**4 - 6 * x**5
        switch_derivative = (-30 * x**2 + 60 * x**3 - 30 * x**4) / width
        derivative = derivative * switch + energy * switch_derivative
        energy = energy * switch
    return energy, derivative


def brute_force(positions, sigma, epsilon, box, cutoff, switch_distance, molecules, exclusions=(), image_sum=False):
    """Energy and forces by explicit loops; image_sum sums the lattice over all shifts n."""
    box = np.broadcast_to(np.asarray(box, dtype=float), (3,))
    n = len(positions)
    excluded = {frozenset(p) for p in exclusions}
    excluded |= {frozenset((a, b)) for a in range(n) for b in range(n) if a != b and molecules[a] == molecules[b]}
    energy = 0.0
    forces = np.zeros((n, 3))
    reach = np.ceil(cutoff / box).astype(int) + 1
    for a in range(n):
        for b in range(n):
            if not image_sum and b <= a:
                continue
            s = 0.5 * (sigma[a] + sigma[b])
            e = np.sqrt(epsilon[a] * epsilon[b])
            base = positions[a] - positions[b]
            nearest = -np.rint(base / box).astype(int)
            if image_sum:
                shifts = itertools.product(
                    *[range(nearest[c] - reach[c], nearest[c] + reach[c] + 1) for c in range(3)]
                )
            else:
                shifts = [tuple(nearest)]
            for shift in shifts:
                is_zero = not any(shift)
                if is_zero and (a == b or frozenset((a, b)) in excluded):
                    continue
                if not image_sum and frozenset((a, b)) in excluded:
                    continue
                d = base + np.array(shift) * box
                r = np.sqrt(d @ d)
                phi, dphi = pair_energy_and_derivative(r, s, e, cutoff, switch_distance)
                # Ordered sum with a factor 1/2 in image_sum mode, unordered pairs otherwise.
                weight = 0.5 if image_sum else 1.0
                energy += weight * phi
                force = -dphi * d / r
                forces[a] += weight * force
                forces[b] -= weight * force
    return energy, forces


def relative_error(actual, expected):
    actual, expected = np.asarray(actual), np.asarray(expected)
    return np.linalg.norm(actual - expected) / np.linalg.norm(expected)


def bulk_system(seed=1, n_molecules=20, box=2.2):
    rng = np.random.default_rng(seed)
    return (*molecules_in_box(rng, n_molecules, box), box)


def tiny_system(seed=2):
    """Two molecules in the paper's 0.928 nm box."""
    rng = np.random.default_rng(seed)
    return (*molecules_in_box(rng, 2, 0.928), 0.928)


# ------------------------------------------------------------------------------------------- 1
@pytest.mark.parametrize("switch_distance", [None, 0.8])
@pytest.mark.parametrize(
    ("kind", "image_sum", "cutoff"),
    [("bulk", False, 1.0), ("bulk", True, 1.0), ("tiny", True, 0.98), ("tiny", True, 1.9)],
)
def test_forces_are_minus_the_energy_gradient(kind, image_sum, cutoff, switch_distance):
    positions, sigma, epsilon, molecules, box = bulk_system() if kind == "bulk" else tiny_system()
    lj = LennardJonesForces(
        sigma, epsilon, box, cutoff, molecule_index=molecules, switch_distance=switch_distance, image_sum=image_sum
    )
    _, forces = lj.compute(positions)
    rng = np.random.default_rng(7)
    h = 1.0e-5
    for _ in range(3):
        direction = rng.normal(size=positions.shape)
        direction /= np.linalg.norm(direction)
        e_plus, _ = lj.compute(positions + h * direction)
        e_minus, _ = lj.compute(positions - h * direction)
        numeric = (e_plus - e_minus) / (2 * h)
        analytic = -np.sum(forces * direction)
        assert abs(numeric - analytic) <= 1e-6 * np.linalg.norm(forces)
    # Single Cartesian components too, for a few sites.
    for site, axis in [(0, 0), (1, 2), (len(positions) - 1, 1)]:
        step = np.zeros_like(positions)
        step[site, axis] = h
        numeric = (lj.compute(positions + step)[0] - lj.compute(positions - step)[0]) / (2 * h)
        assert abs(numeric + forces[site, axis]) <= 1e-6 * max(1.0, abs(forces[site, axis]))


# ------------------------------------------------------------------------------------------- 2
@pytest.mark.parametrize("switch_distance", [None, 0.85])
def test_image_sum_equals_minimum_image_below_half_box(switch_distance):
    positions, sigma, epsilon, molecules, box = bulk_system(seed=3, n_molecules=30, box=2.5)
    # Unwrap some molecules by whole box vectors: neither mode may care.
    positions = positions + np.repeat(np.random.default_rng(4).integers(-3, 4, (30, 3)), 3, axis=0) * box
    kwargs = dict(molecule_index=molecules, switch_distance=switch_distance)
    e_min, f_min = LennardJonesForces(sigma, epsilon, box, 1.2, **kwargs).compute(positions)
    e_sum, f_sum = LennardJonesForces(sigma, epsilon, box, 1.2, image_sum=True, **kwargs).compute(positions)
    assert e_sum == pytest.approx(e_min, rel=1e-12)
    assert relative_error(f_sum, f_min) < 1e-12


# ------------------------------------------------------------------------------------------- 3
def test_minimum_image_matches_brute_force():
    rng = np.random.default_rng(5)
    positions, sigma, epsilon, molecules = molecules_in_box(rng, 5, 1.7)
    positions[3:6] += np.array([1.7, -3.4, 0.0])  # one molecule in another periodic cell
    exclusions = np.array([[0, 4], [10, 7], [4, 0]])
    lj = LennardJonesForces(
        sigma, epsilon, 1.7, 0.85, molecule_index=molecules, exclusions=exclusions, switch_distance=0.7
    )
    energy, forces = lj.compute(positions)
    expected_energy, expected_forces = brute_force(positions, sigma, epsilon, 1.7, 0.85, 0.7, molecules, exclusions)
    assert energy == pytest.approx(expected_energy, rel=1e-12)
    assert relative_error(forces, expected_forces) < 1e-12


@pytest.mark.parametrize(
    ("box", "cutoff", "switch_distance"),
    [(0.928, 0.98, None), (0.928, 0.98, 0.85), (np.array([1.0, 1.1, 1.25]), 1.3, 1.1)],
)
def test_image_sum_matches_brute_force_lattice_sum(box, cutoff, switch_distance):
    rng = np.random.default_rng(6)
    positions, sigma, epsilon, molecules = molecules_in_box(rng, 2, box)
    positions[:3] -= 2 * np.broadcast_to(box, (3,))  # molecules whole but not in the box
    exclusions = [[0, 5]]
    lj = LennardJonesForces(
        sigma,
        epsilon,
        box,
        cutoff,
        molecule_index=molecules,
        exclusions=exclusions,
        switch_distance=switch_distance,
        image_sum=True,
    )
    energy, forces = lj.compute(positions)
    expected_energy, expected_forces = brute_force(
        positions, sigma, epsilon, box, cutoff, switch_distance, molecules, exclusions, image_sum=True
    )
    assert energy == pytest.approx(expected_energy, rel=1e-12)
    assert relative_error(forces, expected_forces) < 1e-11


def test_image_sum_of_a_single_site_is_the_lattice_self_energy():
    # One site in a cube: energy (1/2) sum over n != 0 of phi(|n| L), zero force.
    box, cutoff, sigma, epsilon = 0.5, 1.2, 0.35, 1.0
    lj = LennardJonesForces([sigma], [epsilon], box, cutoff, image_sum=True)
    energy, forces = lj.compute(np.array([[0.1, -0.7, 2.3]]))
    expected = 0.0
    for shift in itertools.product(range(-3, 4), repeat=3):
        r = box * np.sqrt(np.dot(shift, shift))
        if 0 < r < cutoff:
            expected += 0.5 * 4 * epsilon * ((sigma / r) ** 12 - (sigma / r) ** 6)
    assert energy == pytest.approx(expected, rel=1e-13)
    np.testing.assert_array_equal(forces, 0.0)


# ------------------------------------------------------------------------------------------- 4
def openmm_reference(positions, sigma, epsilon, molecules, box, cutoff, switch_distance, exclusions=()):
    openmm = pytest.importorskip("openmm")
    unit = openmm.unit
    system = openmm.System()
    force = openmm.NonbondedForce()
    force.setNonbondedMethod(openmm.NonbondedForce.CutoffPeriodic)
    force.setCutoffDistance(cutoff)
    force.setUseDispersionCorrection(False)
    if switch_distance is not None:
        force.setUseSwitchingFunction(True)
        force.setSwitchingDistance(switch_distance)
    for s, e in zip(sigma, epsilon, strict=True):
        system.addParticle(12.0)
        force.addParticle(0.0, s, e)
    pairs = {tuple(sorted(p)) for p in exclusions}
    n = len(positions)
    pairs |= {(a, b) for a in range(n) for b in range(a + 1, n) if molecules[a] == molecules[b]}
    for a, b in sorted(pairs):
        force.addException(a, b, 0.0, 1.0, 0.0)
    system.addForce(force)
    system.setDefaultPeriodicBoxVectors(
        openmm.Vec3(box[0], 0, 0), openmm.Vec3(0, box[1], 0), openmm.Vec3(0, 0, box[2])
    )
    context = openmm.Context(system, openmm.VerletIntegrator(0.001), openmm.Platform.getPlatformByName("Reference"))
    context.setPositions(positions)
    state = context.getState(getEnergy=True, getForces=True)
    energy = state.getPotentialEnergy().value_in_unit(unit.kilojoule_per_mole)
    forces = state.getForces(asNumpy=True).value_in_unit(unit.kilojoule_per_mole / unit.nanometer)
    return energy, np.asarray(forces), system


@pytest.mark.parametrize("switch_distance", [None, 1.0])
def test_agrees_with_openmm_nonbonded_force(switch_distance):
    rng = np.random.default_rng(8)
    box = np.array([2.6, 2.8, 2.7])
    positions, sigma, epsilon, molecules = molecules_in_box(rng, 30, box)
    positions[30:45] += box * np.array([1, -2, 0])
    exclusions = [[0, 3], [7, 20]]
    expected_energy, expected_forces, system = openmm_reference(
        positions, sigma, epsilon, molecules, box, 1.2, switch_distance, exclusions
    )
    lj = LennardJonesForces(
        sigma, epsilon, box, 1.2, molecule_index=molecules, exclusions=exclusions, switch_distance=switch_distance
    )
    energy, forces = lj.compute(positions)
    assert energy == pytest.approx(expected_energy, rel=1e-9)
    assert relative_error(forces, expected_forces) < 1e-9

    # openmm.unit quantities at the edge: box vectors straight from the System, lengths in angstrom.
    unit = pytest.importorskip("openmm.unit")
    lj_units = LennardJonesForces(
        sigma * 10 * unit.angstrom,
        epsilon / 4.184 * unit.kilocalorie_per_mole,
        system.getDefaultPeriodicBoxVectors(),
        12.0 * unit.angstrom,
        molecule_index=molecules,
        exclusions=exclusions,
        switch_distance=None if switch_distance is None else switch_distance * unit.nanometer,
    )
    energy_units, forces_units = lj_units.compute(positions * unit.nanometer)
    np.testing.assert_allclose(lj_units.box, box, rtol=1e-15)
    assert energy_units == pytest.approx(expected_energy, rel=1e-9)
    assert relative_error(forces_units, expected_forces) < 1e-9


# ------------------------------------------------------------------------------------------- 5
def test_switched_energy_goes_smoothly_to_zero_at_the_cutoff():
    sigma, epsilon, cutoff, switch_distance = 0.38, 0.9, 1.0, 0.8
    lj = LennardJonesForces(sigma, epsilon, 5.0, cutoff, molecule_index=[0, 1], switch_distance=switch_distance)
    plain = LennardJonesForces(sigma, epsilon, 5.0, cutoff, molecule_index=[0, 1])

    def energy_and_force(backend, r):
        energy, forces = backend.compute(np.array([[1.0, 1.0, 1.0], [1.0 + r, 1.0, 1.0]]))
        return energy, forces[1, 0]

    full = 4 * epsilon * ((sigma / 0.79) ** 12 - (sigma / 0.79) ** 6)
    assert energy_and_force(lj, 0.79)[0] == pytest.approx(full, rel=1e-14)  # untouched below r_s
    for delta in (1e-2, 1e-3, 1e-4):
        energy, force = energy_and_force(lj, cutoff - delta)
        unswitched = 4 * epsilon * ((sigma / cutoff) ** 12 - (sigma / cutoff) ** 6)
        # S ~ 10 x'^3 with x' = delta / (r_c - r_s): energy ~ delta^3 and force ~ delta^2.
        assert abs(energy) <= 11 * abs(unswitched) * (delta / (cutoff - switch_distance)) ** 3
        assert abs(force) <= 100 * abs(unswitched) * delta**2 / (cutoff - switch_distance) ** 3
    assert energy_and_force(lj, cutoff) == (0.0, 0.0)
    assert energy_and_force(lj, cutoff + 1e-3) == (0.0, 0.0)
    # Without a switch the potential is truncated, not shifted.
    just_inside = cutoff * (1 - 1e-12)
    assert energy_and_force(plain, just_inside)[0] == pytest.approx(
        4 * epsilon * ((sigma / just_inside) ** 12 - (sigma / just_inside) ** 6), rel=1e-12
    )
    assert energy_and_force(plain, cutoff) == (0.0, 0.0)


@pytest.mark.parametrize("image_sum", [False, True])
def test_newtons_third_law(image_sum):
    positions, sigma, epsilon, molecules, box = bulk_system(seed=9, n_molecules=25, box=2.4)
    lj = LennardJonesForces(
        sigma, epsilon, box, 1.1, molecule_index=molecules, switch_distance=0.9, image_sum=image_sum
    )
    _, forces = lj.compute(positions)
    assert np.abs(forces.sum(axis=0)).max() < 1e-12 * np.abs(forces).sum()
    _, tiny_forces = LennardJonesForces(
        *tiny_system()[1:3], 0.928, 1.5, molecule_index=tiny_system()[3], image_sum=True
    ).compute(tiny_system()[0])
    assert np.abs(tiny_forces.sum(axis=0)).max() < 1e-12 * np.abs(tiny_forces).sum()


# ------------------------------------------------------------------------------------------- 6
def test_no_forces_and_callable_backends():
    positions = np.random.default_rng(10).normal(size=(5, 3))
    backend = as_force_backend(None)
    assert isinstance(backend, NoForces) and isinstance(backend, ForceBackend)
    energy, forces = backend.compute(positions)
    assert energy == 0.0 and forces.shape == (5, 3) and not forces.any()
    with pytest.raises(ValueError, match=r"shape \(4, 3\)"):
        NoForces(n_sites=4).compute(positions)

    def harmonic(x):
        return 0.5 * float(np.sum(x**2)), -x

    wrapped = as_force_backend(harmonic)
    assert isinstance(wrapped, CallableForces) and wrapped.function is harmonic
    energy, forces = wrapped.compute(positions)
    assert energy == pytest.approx(0.5 * np.sum(positions**2))
    np.testing.assert_array_equal(forces, -positions)

    lj = LennardJonesForces(0.3, 0.5, 3.0, 1.0, molecule_index=[0, 1])
    assert as_force_backend(lj) is lj
    assert as_force_backend(wrapped) is wrapped
    assert isinstance(lj, ForceBackend)


def test_callable_backend_accepts_openmm_quantities():
    unit = pytest.importorskip("openmm.unit")

    def in_kcal(x):
        return 1.0 * unit.kilocalorie_per_mole, np.ones_like(x) * unit.kilocalorie_per_mole / unit.angstrom

    energy, forces = CallableForces(in_kcal).compute(np.zeros((2, 3)))
    assert energy == pytest.approx(4.184)
    np.testing.assert_allclose(forces, 41.84)


def test_callable_backend_rejects_bad_returns():
    positions = np.zeros((4, 3))

    def wrong_shape(x):
        return 0.0, np.zeros((3, 3))

    def not_a_pair(x):
        return 1.0

    def nan_forces(x):
        forces = np.zeros_like(x)
        forces[2, 1] = np.nan
        return 0.0, forces

    def inf_energy(x):
        return np.inf, np.zeros_like(x)

    with pytest.raises(ValueError, match=r"wrong_shape returned forces of shape \(3, 3\), expected \(4, 3\)"):
        CallableForces(wrong_shape).compute(positions)
    with pytest.raises(ValueError, match="must return a tuple"):
        CallableForces(not_a_pair).compute(positions)
    with pytest.raises(ValueError, match="non-finite forces at 1 sites.*index 2"):
        CallableForces(nan_forces).compute(positions)
    with pytest.raises(ValueError, match="bad energy"):
        CallableForces(inf_energy).compute(positions)
    with pytest.raises(TypeError, match="cannot use int as a force backend"):
        as_force_backend(42)
    with pytest.raises(TypeError, match="needs a callable"):
        CallableForces("not callable")


# ------------------------------------------------------------------------------------------- 7
SIGMA3 = [0.3, 0.3, 0.3]
EPS3 = [0.5, 0.5, 0.5]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(box=-1.0), "box edge lengths must be positive"),
        (dict(box=[2.0, np.nan, 2.0]), "box edge lengths must be positive and finite"),
        (dict(box=[2.0, 2.0]), r"got shape \(2,\)"),
        (dict(box=[[2.0, 0.1, 0], [0, 2.0, 0], [0, 0, 2.0]]), "orthorhombic"),
        (dict(cutoff=0.0), "cutoff must be positive"),
        (dict(cutoff=-0.5), "cutoff must be positive"),
        (dict(switch_distance=0.0), r"switch_distance must lie in \(0, cutoff\)"),
        (dict(switch_distance=0.9), r"switch_distance must lie in \(0, cutoff\)"),
        (dict(switch_distance=1.2), r"switch_distance must lie in \(0, cutoff\)"),
        (dict(sigma=[0.3, -0.3, 0.3]), "sigma must be >= 0, got -0.3 at site 1"),
        (dict(epsilon=[0.5, 0.5, -1.0]), "epsilon must be >= 0"),
        (dict(sigma=[0.3, 0.3]), "sigma has 2 sites but epsilon has 3"),
        (dict(sigma=[[0.3, 0.3, 0.3]]), "1-d per-site array"),
        (dict(molecule_index=[0, 0]), "molecule_index has 2 entries but sigma/epsilon have 3"),
        (dict(sigma=0.3, epsilon=0.5), "cannot tell the number of sites"),
        (dict(exclusions=[[0, 3]]), r"outside \[0, 3\)"),
        (dict(exclusions=[[1, 1]]), "pairs a site with itself"),
        (dict(exclusions=[0, 1]), r"shape \(n_pairs, 2\)"),
    ],
)
def test_constructor_rejects_bad_input(kwargs, message):
    arguments = dict(sigma=SIGMA3, epsilon=EPS3, box=2.0, cutoff=0.9)
    arguments.update(kwargs)
    with pytest.raises(ValueError, match=message):
        LennardJonesForces(**arguments)


def test_cutoff_beyond_half_box_needs_image_sum():
    expected = (
        r"cutoff 0.980 nm exceeds half the smallest box edge \(0.464 nm\); "
        r"use a cutoff <= 0.464 nm or image_sum=True"
    )
    with pytest.raises(ValueError, match=expected):
        LennardJonesForces(SIGMA3, EPS3, [0.928, 1.5, 1.5], 0.98)
    with pytest.raises(ValueError, match=r"cutoff 0.4641 nm exceeds .*\(0.4640 nm\)"):
        LennardJonesForces(SIGMA3, EPS3, 0.928, 0.4641)
    assert LennardJonesForces(SIGMA3, EPS3, 0.928, 0.98, image_sum=True).cutoff == 0.98
    assert LennardJonesForces(SIGMA3, EPS3, 0.928, 0.464).cutoff == 0.464  # exactly half is fine


def test_compute_rejects_bad_positions():
    lj = LennardJonesForces(0.3, 0.5, 2.0, 0.9, molecule_index=[0, 0, 1, 1, 2, 2])
    positions = np.random.default_rng(11).uniform(0, 2, (6, 3))
    with pytest.raises(ValueError, match=r"shape \(6, 3\) for this backend, got \(5, 3\)"):
        lj.compute(positions[:5])
    with pytest.raises(ValueError, match=r"shape \(n_sites, 3\), got \(18,\)"):
        lj.compute(positions.ravel())
    bad = positions.copy()
    bad[4, 0] = np.nan
    bad[5, 2] = np.inf
    with pytest.raises(ValueError, match="NaN or inf at 2 of 6 sites \\(first bad site index 4\\)"):
        lj.compute(bad)


def test_attributes_are_read_only():
    lj = LennardJonesForces(SIGMA3, EPS3, [2.0, 2.1, 2.2], 0.9, switch_distance=0.8)
    assert (lj.n_sites, lj.cutoff, lj.switch_distance, lj.image_sum) == (3, 0.9, 0.8, False)
    np.testing.assert_array_equal(lj.box, [2.0, 2.1, 2.2])
    with pytest.raises(AttributeError):
        lj.cutoff = 1.0
    with pytest.raises(ValueError, match="read-only"):
        lj.box[0] = 5.0


# ------------------------------------------------------------------------------------------- 8
def test_pair_search_finds_exactly_the_pairs_within_the_cutoff():
    rng = np.random.default_rng(12)
    box = np.array([3.0, 3.2, 3.4])
    positions = rng.uniform(-1.0, 4.0, (300, 3))  # also outside the box
    positions[0] = [0.0, 0.0, 0.0]  # on a box face
    positions[1] = [-1e-17, 3.2, 6.8]  # folds to the box edge up to round-off
    molecules = np.repeat(np.arange(100), 3)
    lj = LennardJonesForces(0.3, 0.5, box, 1.2, molecule_index=molecules)
    i, j, displacement = lj.interacting_pairs(positions)

    d = positions[:, None, :] - positions[None, :, :]
    d -= box * np.rint(d / box)
    distance = np.sqrt((d**2).sum(axis=-1))
    upper = np.triu(np.ones((300, 300), dtype=bool), k=1)
    expected = upper & (distance < 1.2) & (molecules[:, None] != molecules[None, :])
    assert i.size == expected.sum()
    assert set(zip(i.tolist(), j.tolist(), strict=True)) == set(zip(*np.nonzero(expected), strict=True))
    np.testing.assert_allclose(displacement, d[i, j], rtol=0, atol=1e-14)


def test_image_sum_finds_every_lattice_term_once():
    rng = np.random.default_rng(13)
    box = np.array([1.0, 1.2, 1.4])
    cutoff = 1.5
    positions = rng.uniform(0.0, 1.0, (12, 3)) * box
    molecules = np.repeat(np.arange(4), 3)
    lj = LennardJonesForces(0.3, 0.5, box, cutoff, molecule_index=molecules, image_sum=True)
    i, j, displacement = lj.interacting_pairs(positions)

    ordered = 0
    for a, b in itertools.product(range(12), repeat=2):
        for shift in itertools.product(range(-3, 4), repeat=3):
            if not any(shift) and (a == b or molecules[a] == molecules[b]):
                continue
            ordered += np.linalg.norm(positions[a] - positions[b] + np.array(shift) * box) < cutoff
    assert 2 * i.size == ordered
    assert (np.linalg.norm(displacement, axis=1) < cutoff).all()
    # Each term once: no (i, j, d) repeated, and never both (i, j, d) and (j, i, -d).
    keys = {(a, b, *np.round(v, 9)) for a, b, v in zip(i, j, displacement, strict=True)}
    mirrored = {(b, a, *np.round(-v, 9) + 0.0) for a, b, v in zip(i, j, displacement, strict=True)}
    assert len(keys) == i.size
    assert not keys & mirrored
