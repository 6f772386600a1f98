"""Tests for omm_axes.openmm.forces: the OpenMM Context backend.

The backend is checked against the independent NumPy Lennard-Jones backend of the same propane box
(double-precision Reference platform), against finite differences of its own energy, against the
Reference platform on the CPU platform's single-precision nonbonded kernels, and inside a rigid-body
MD run.  Configurations are the BCC box after random rigid moves of every molecule.
"""

from __future__ import annotations

import numpy as np
import openmm
import openmm.unit as unit
import pytest
from scipy.spatial.transform import Rotation

import omm_axes.openmm.forces as openmm_forces
from omm_axes import AxisDynamics, ForceBackend
from omm_axes.forces import forces_only
from omm_axes.models.propane import build_propane
from omm_axes.openmm.forces import OpenMMForces, available_platforms, platform_precision

CUTOFF = 0.9  # nm; the 16-molecule box has L = 1.857 nm, so this is just below L / 2
SWITCH = 0.8  # nm


def relative_error(actual, expected):
    return np.linalg.norm(np.asarray(actual) - np.asarray(expected)) / np.linalg.norm(expected)


@pytest.fixture(scope="module")
def box():
    """The paper's 16-molecule BCC propane box."""
    return build_propane(cells=2, temperature=300.0, seed=3)


def rigidly_displaced(box, rng, angle=0.15, shift=0.03):
    """Site positions after a random rigid move of each molecule and a random shift of the whole box.

    Each molecule is rotated about its centre of mass by a random rotation vector (components of
    standard deviation ``angle`` rad) and translated by up to ``shift`` nm per component; the
    whole configuration is then translated by up to one box edge, so that sites leave the box.
    """
    centres = box.centres_of_mass()
    relative = box.by_molecule(box.positions) - centres[:, None, :]
    rotations = Rotation.from_rotvec(rng.normal(scale=angle, size=(box.n_molecules, 3))).as_matrix()
    moved = np.einsum("mij,msj->msi", rotations, relative) + centres[:, None, :]
    moved += rng.uniform(-shift, shift, size=(box.n_molecules, 1, 3))
    return moved.reshape(-1, 3) + rng.uniform(-1.0, 1.0, size=3) * box.box


def configurations(box, count=3, seed=11):
    rng = np.random.default_rng(seed)
    return [box.positions] + [rigidly_displaced(box, rng) for _ in range(count)]


@pytest.fixture(scope="module", params=[None, SWITCH], ids=["truncated", "switched"])
def switch_distance(request):
    return request.param


@pytest.fixture(scope="module")
def reference_backend(box, switch_distance):
    system, _, _ = box.to_openmm(CUTOFF, switch_distance)
    return OpenMMForces(system, "Reference")


# ------------------------------------------------------------------------------------------- 1
def test_reference_platform_agrees_with_numpy_backend(box, switch_distance, reference_backend):
    numpy_backend = box.lennard_jones(CUTOFF, switch_distance)
    assert reference_backend.platform_name == "Reference"
    assert reference_backend.n_sites == box.n_sites == 48
    for positions in configurations(box):
        energy, forces = reference_backend.compute(positions)
        expected_energy, expected_forces = numpy_backend.compute(positions)
        assert isinstance(energy, float)
        assert forces.shape == (48, 3) and forces.dtype == np.float64
        assert energy == pytest.approx(expected_energy, rel=1e-9)
        assert relative_error(forces, expected_forces) < 1e-9
        # Pair forces only: Newton's third law makes them sum to zero.
        np.testing.assert_allclose(forces.sum(axis=0), 0.0, atol=1e-10 * np.abs(forces).max())
        # The forces-only path (no energy asked of OpenMM) gives the same forces.
        np.testing.assert_array_equal(reference_backend.compute_forces(positions), forces)
        np.testing.assert_array_equal(forces_only(numpy_backend, positions), expected_forces)


def test_periodic_images_and_system_constraints_do_not_matter(box, switch_distance, reference_backend):
    """A molecule moved by a lattice vector feels the same forces; the System's SETTLE constraints are ignored."""
    positions = rigidly_displaced(box, np.random.default_rng(5))
    energy, forces = reference_backend.compute(positions)

    imaged = positions.copy()
    imaged[box.molecule_slice(5)] += np.array([1.0, 0.0, -2.0]) * box.box
    imaged_energy, imaged_forces = reference_backend.compute(imaged)
    assert imaged_energy == pytest.approx(energy, rel=1e-12)
    assert relative_error(imaged_forces, forces) < 1e-12

    # The same System without constraints gives bitwise the same forces: nothing is projected.
    system, _, _ = box.to_openmm(CUTOFF, switch_distance, constraints=False)
    assert system.getNumConstraints() == 0 and reference_backend.context.getSystem().getNumConstraints() == 48
    unconstrained_energy, unconstrained_forces = OpenMMForces(system, "Reference").compute(positions)
    assert unconstrained_energy == energy
    np.testing.assert_array_equal(unconstrained_forces, forces)
    # The positions of the Context are exactly the ones given (no constraint was applied to them).
    stored = reference_backend.context.getState(positions=True).getPositions(asNumpy=True)
    np.testing.assert_array_equal(stored.value_in_unit(unit.nanometer), imaged)


# ------------------------------------------------------------------------------------------- 2
def test_cpu_platform_agrees_with_reference_to_single_precision(box, switch_distance, reference_backend):
    system, _, _ = box.to_openmm(CUTOFF, switch_distance)
    single_thread = OpenMMForces(system, "CPU", {"Threads": 1})
    threaded = OpenMMForces(system, "cpu", {"Threads": 2})
    for cpu in (single_thread, threaded):
        assert cpu.platform_name == "CPU" and cpu.precision == "mixed"
    assert reference_backend.precision == "double"
    assert single_thread.context.getPlatform().getPropertyValue(single_thread.context, "Threads") == "1"
    for positions in configurations(box, count=2, seed=21):
        expected_energy, expected_forces = reference_backend.compute(positions)
        for cpu in (single_thread, threaded):
            energy, forces = cpu.compute(positions)
            assert energy == pytest.approx(expected_energy, rel=1e-5)
            # Single-precision nonbonded kernels: well within 1e-5, and visibly not double precision.
            assert 1e-10 < relative_error(forces, expected_forces) < 1e-5
        # One thread sums in a fixed order: the same positions give bitwise the same forces.
        np.testing.assert_array_equal(single_thread.compute(positions)[1], single_thread.compute(positions)[1])


def test_platform_precision_of_names_platforms_and_property_platforms():
    assert platform_precision("Reference") == "double"
    assert platform_precision("cpu") == "mixed"
    assert platform_precision(openmm.Platform.getPlatformByName("Reference")) == "double"

    class GpuLikePlatform:
        """Stands in for CUDA/OpenCL, which keep their precision in a "Precision" property."""

        def getName(self):
            return "CUDA"

        def getPropertyNames(self):
            return ("DeviceIndex", "Precision")

        def getPropertyDefaultValue(self, name):
            return {"Precision": "single"}[name]

        def getPropertyValue(self, context, name):
            return context.properties[name]

    class GpuLikeContext:
        properties = {"Precision": "Mixed"}

        def getPlatform(self):
            return GpuLikePlatform()

    assert platform_precision(GpuLikeContext()) == "mixed"
    assert platform_precision(GpuLikePlatform()) == "single"


# ------------------------------------------------------------------------------------------- 3
def test_forces_are_minus_the_energy_gradient(box):
    system, _, _ = box.to_openmm(CUTOFF, SWITCH)
    backend = OpenMMForces(system, "Reference")
    positions = rigidly_displaced(box, np.random.default_rng(7))
    _, forces = backend.compute(positions)
    h = 1e-5  # nm
    for site, axis in [(0, 0), (17, 1), (46, 2), (30, 0)]:
        plus, minus = positions.copy(), positions.copy()
        plus[site, axis] += h
        minus[site, axis] -= h
        derivative = (backend.compute(plus)[0] - backend.compute(minus)[0]) / (2 * h)
        assert -derivative == pytest.approx(forces[site, axis], rel=1e-6, abs=1e-6 * np.abs(forces).max())


# ------------------------------------------------------------------------------------------- 4
def test_is_a_force_backend_and_drives_axis_dynamics_like_the_numpy_backend(box):
    system, _, _ = box.to_openmm(CUTOFF, SWITCH)
    backend = OpenMMForces(system, "Reference")
    assert isinstance(backend, ForceBackend)
    trajectories = []
    for forces in (backend, box.lennard_jones(CUTOFF, SWITCH)):
        dynamics = AxisDynamics(box.rigid_bodies(), forces, method="rk4", timestep=0.001)
        dynamics.set_site_state(box.positions, box.velocities)
        dynamics.step(20)
        trajectories.append(dynamics.site_positions())
    openmm_positions, numpy_positions = trajectories
    assert np.abs(openmm_positions - box.positions).max() > 1e-3  # the molecules did move
    np.testing.assert_allclose(openmm_positions, numpy_positions, rtol=0, atol=1e-9)


# ------------------------------------------------------------------------------------------- inputs
def test_inputs_of_any_layout_and_units_give_the_same_forces(box, reference_backend, monkeypatch):
    positions = rigidly_displaced(box, np.random.default_rng(9))
    original = positions.copy()
    energy, forces = reference_backend.compute(positions)
    np.testing.assert_array_equal(positions, original)
    variants = {
        "fortran order": np.asfortranarray(positions),
        "strided view": np.repeat(positions, 2, axis=1)[:, ::2],
        "big endian": positions.astype(">f8"),
        "angstrom quantity": (positions * 10.0) * unit.angstrom,
        "list of Vec3": [openmm.Vec3(*row) for row in positions.tolist()] * unit.nanometer,
    }
    for name, variant in variants.items():
        variant_energy, variant_forces = reference_backend.compute(variant)
        assert variant_energy == pytest.approx(energy, rel=1e-14), name
        np.testing.assert_allclose(variant_forces, forces, rtol=1e-13, atol=1e-13, err_msg=name)
    # Every call returns a new array, so an integrator may keep earlier stages.
    again_energy, again_forces = reference_backend.compute(positions)
    assert again_forces is not forces and again_energy == energy
    np.testing.assert_array_equal(again_forces, forces)
    # The public getForces(asNumpy=True) path gives bitwise the same forces as the direct copy.
    monkeypatch.setattr(openmm_forces, "_HAS_DIRECT_COPY", False)
    public_energy, public_forces = reference_backend.compute(positions)
    assert public_energy == energy
    np.testing.assert_array_equal(public_forces, forces)


def test_existing_context_and_fastest_platform(box):
    system, _, _ = box.to_openmm(CUTOFF, SWITCH)
    context = openmm.Context(system, openmm.VerletIntegrator(0.002), openmm.Platform.getPlatformByName("Reference"))
    given = OpenMMForces(None, context=context)
    assert given.context is context and given.platform_name == "Reference"
    reference_energy, reference_forces = OpenMMForces(system).compute(box.positions)
    energy, forces = given.compute(box.positions)
    assert energy == reference_energy
    np.testing.assert_array_equal(forces, reference_forces)

    fastest = OpenMMForces(system, None)
    assert fastest.platform_name in available_platforms()
    assert fastest.precision in {"single", "mixed", "double"}
    fastest_energy, fastest_forces = fastest.compute(box.positions)
    assert fastest_energy == pytest.approx(reference_energy, rel=1e-5)
    assert relative_error(fastest_forces, reference_forces) < 1e-5


# ------------------------------------------------------------------------------------------- 5
def test_clear_errors(box, reference_backend):
    system, _, _ = box.to_openmm(CUTOFF, SWITCH)
    with pytest.raises(
        ValueError, match=r"unknown OpenMM platform 'NoSuchPlatform'; available platforms: .*Reference"
    ):
        OpenMMForces(system, "NoSuchPlatform")
    with pytest.raises(ValueError, match="unknown OpenMM platform"):
        platform_precision("NoSuchPlatform")
    with pytest.raises(ValueError, match=r"cannot create an OpenMM Context on platform CPU: .*NoSuchProperty"):
        OpenMMForces(system, "CPU", {"NoSuchProperty": 1})
    with pytest.raises(ValueError, match="platform properties need an explicit platform"):
        OpenMMForces(system, None, {"Threads": 1})
    with pytest.raises(ValueError, match="needs an openmm.System"):
        OpenMMForces(None)
    smaller, _, _ = build_propane(cells=1, seed=0).to_openmm(0.45)
    with pytest.raises(ValueError, match="system has 6 particles but the context's System has 48"):
        OpenMMForces(smaller, context=reference_backend.context)

    for shape in [(47, 3), (48, 2), (48,), (2, 48, 3)]:
        with pytest.raises(ValueError, match=r"positions must have shape \(48, 3\) for this OpenMM System"):
            reference_backend.compute(np.zeros(shape))
    for bad in (np.nan, np.inf):
        positions = box.positions.copy()
        positions[[4, 20], 1] = bad
        with pytest.raises(
            ValueError, match=r"positions contain NaN or inf at 2 of 48 sites \(first bad site index 4\)"
        ):
            reference_backend.compute(positions)
    with pytest.raises(ValueError, match="positions must be in units of length"):
        reference_backend.compute(box.positions * unit.picosecond)
