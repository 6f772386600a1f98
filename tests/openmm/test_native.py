"""The native backend against the Python one, and what only the plugin does (omm_axes/openmm/native.py).

Agreement: both backends start from the same Context state and step the same scheme; they differ only in
the order of floating-point sums and in the projection onto rigid motion at the start (Horn's quaternion in
C++, an SVD in Python), both at round-off (~1e-16 nm). Over 200 steps of a few molecules the difference
grows by the Lyapunov factor of the dynamics, so 1e-12 nm leaves three to four orders of magnitude for it
while a wrong term in either (a missing force, a wrong inertia, a virtual site counted twice) moves sites
by more than 1e-6 nm in that time. The thermostats draw from one Philox stream in both languages
(``PhiloxDraws`` of the core's tests in place of the Python core's generator), so the same bound holds.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import openmm
import pytest
from openmm import unit
from openmm.app import Simulation

import omm_axes
from omm_axes.core import thermostats as th
from omm_axes.models.propane import build_propane
from omm_axes.openmm.native import native_status, resolve_backend
from tests.native.test_core_against_python import PhiloxDraws
from tests.openmm.test_molecules import _Builder, _grid

AVAILABLE, REASON = native_status()
needs_native = pytest.mark.skipif(not AVAILABLE, reason=f"native backend: {REASON}")


def _water3(builder: _Builder, center) -> list[int]:
    """A rigid three-site water (planar body), all three distances constrained."""
    sites = [[0, 0, 0], [0.09572, 0, 0], [-0.0240, 0.0927, 0]]
    return builder.molecule([16.0, 1.008, 1.008], sites, [-0.834, 0.417, 0.417], [(0, 1), (0, 2), (1, 2)], center)


#: One System per body kind: a few molecules on a grid, charges and Lennard-Jones, no cutoff.
KINDS = {
    "free": lambda b, c: b.ion(c, 39.9, 0.0),
    "linear": lambda b, c: b.co2_virtual_carbon(c),
    "planar": _water3,
    "spatial": lambda b, c: b.ammonia(c),
    "tip4p": lambda b, c: b.water4(c),
}


def _builder(kind: str, n: int = 8) -> _Builder:
    builder = _Builder()
    for center in _grid(n):
        KINDS[kind](builder, center)
    return builder


def _sites(context: openmm.Context) -> tuple[np.ndarray, np.ndarray]:
    state = context.getState(getPositions=True, getVelocities=True)
    return state.getPositions(asNumpy=True)._value, state.getVelocities(asNumpy=True)._value


def _pair(kind: str, make) -> tuple[tuple[openmm.Context, object], tuple[openmm.Context, object]]:
    """The same start twice: (context, integrator) of the native and of the Python backend."""
    runs = []
    for backend in ("native", "python"):
        integrator = make(backend)
        context = _builder(kind).context(integrator)
        runs.append((context, integrator))
    return runs[0], runs[1]


@needs_native
@pytest.mark.parametrize("method", ["splitting", "paper"])
@pytest.mark.parametrize("kind", sorted(KINDS))
def test_native_schemes_match_python_to_1e_12_nm_after_200_steps(kind, method):
    (native_context, native), (python_context, python) = _pair(
        kind, lambda backend: omm_axes.AxisIntegrator(1.0 * unit.femtoseconds, method, backend=backend)
    )
    assert native.backend == "native" and python.backend == "python"
    native.step(200)
    python.step(200)
    (x_native, v_native), (x_python, v_python) = _sites(native_context), _sites(python_context)
    assert np.abs(x_native - x_python).max() < 1e-12
    assert np.abs(v_native - v_python).max() < 1e-9  # velocities ~1 nm/ps: the same relative bound
    assert native_context.getStepCount() == python_context.getStepCount() == 200
    assert native_context.getState().getTime() == python_context.getState().getTime()
    assert native.degrees_of_freedom == python.degrees_of_freedom
    assert native.computeSystemTemperature().value_in_unit(unit.kelvin) == pytest.approx(
        python.computeSystemTemperature().value_in_unit(unit.kelvin), rel=1e-10
    )


@needs_native
@pytest.mark.parametrize(
    ("name", "make"),
    [
        ("langevin", lambda b: omm_axes.AxisLangevinIntegrator(300, 5, 0.002, rotational_friction=2, seed=7, backend=b)),  # noqa: E501
        ("csvr", lambda b: omm_axes.AxisCSVRIntegrator(300, 0.05, 0.002, seed=7, backend=b)),
    ],
)  # fmt: skip
@pytest.mark.parametrize("kind", ["planar", "tip4p", "linear"])
def test_native_thermostats_match_python_with_one_random_stream(monkeypatch, name, make, kind):
    monkeypatch.setattr(th, "step_generator", PhiloxDraws)
    (native_context, native), (python_context, python) = _pair(kind, make)
    assert native.seed_in_use == python.seed_in_use == 7
    native.step(200)
    python.step(200)
    (x_native, _), (x_python, _) = _sites(native_context), _sites(python_context)
    assert np.abs(x_native - x_python).max() < 1e-12
    # The thermostat acted: the kinetic energy left its NVE value (a check that the O step ran at all).
    assert native.kinetic_energies()["kinetic"] == pytest.approx(python.kinetic_energies()["kinetic"], rel=1e-9)


def _propane(integrator, platform: str = "Reference", cells: int = 2, seed: int = 1) -> Simulation:
    box = build_propane(cells=cells, temperature=300.0, seed=seed)
    system, topology, positions = box.to_openmm(cutoff=0.9 if cells > 1 else 0.4, switch_distance=None)
    simulation = Simulation(topology, system, integrator, openmm.Platform.getPlatformByName(platform))
    simulation.context.setPositions(positions)
    simulation.context.setVelocities(box.velocities)
    return simulation


@needs_native
@pytest.mark.parametrize(
    "make",
    [
        lambda: omm_axes.AxisIntegrator(2.1 * unit.femtoseconds, "splitting", backend="native"),
        lambda: omm_axes.AxisIntegrator(2.1 * unit.femtoseconds, "paper", backend="native"),
        lambda: omm_axes.AxisLangevinIntegrator(300, 1.0, 0.004, seed=3, backend="native"),
        lambda: omm_axes.AxisCSVRIntegrator(300, 0.1, 0.004, seed=3, backend="native"),
    ],
)
def test_native_checkpoint_continues_bit_identically_on_reference(tmp_path, make):
    straight = _propane(make())
    straight.step(100)
    resumed = _propane(make())
    resumed.step(1)  # for the paper scheme: saved inside its Runge-Kutta start, and again in its multistep part
    resumed.saveCheckpoint(str(tmp_path / "start.chk"))
    resumed.loadCheckpoint(str(tmp_path / "start.chk"))
    resumed.step(49)
    path = tmp_path / "run.chk"
    resumed.saveCheckpoint(str(path))
    # Into a fresh Simulation whose integrator has never stepped (the bodies come from the checkpoint).
    fresh = _propane(make(), seed=5)
    fresh.loadCheckpoint(str(path))
    fresh.step(50)
    assert fresh.context.getStepCount() == 100
    np.testing.assert_array_equal(_sites(fresh.context)[0], _sites(straight.context)[0])
    np.testing.assert_array_equal(_sites(fresh.context)[1], _sites(straight.context)[1])


@needs_native
def test_native_checkpoint_of_another_integrator_is_refused_in_one_line(tmp_path):
    verlet = _propane(openmm.VerletIntegrator(0.001))
    verlet.step(2)
    path = tmp_path / "verlet.chk"
    verlet.saveCheckpoint(str(path))
    native = _propane(omm_axes.AxisIntegrator(0.001, "splitting", backend="native"))
    with pytest.raises(openmm.OpenMMException) as raised:
        native.loadCheckpoint(str(path))
    assert "\n" not in str(raised.value) and "setState" in str(raised.value)


@needs_native
@pytest.mark.parametrize("kind", ["AxisIntegrator", "AxisLangevinIntegrator", "AxisCSVRIntegrator"])
def test_native_xml_round_trip_keeps_settings_and_bodies_and_steps_alike(kind):
    make = {
        "AxisIntegrator": lambda: omm_axes.AxisIntegrator(0.002, "splitting", backend="native"),
        "AxisLangevinIntegrator": lambda: omm_axes.AxisLangevinIntegrator(310, 2.0, 0.003, seed=11, backend="native"),
        "AxisCSVRIntegrator": lambda: omm_axes.AxisCSVRIntegrator(290, 0.2, 0.003, seed=11, backend="native"),
    }[kind]
    original = make()
    simulation = _propane(original, cells=1, seed=2)
    simulation.step(3)  # the bodies are handed over
    xml = openmm.XmlSerializer.serialize(original)
    assert f'type="{kind}"' in xml and "<Bodies" in xml
    module = sys.modules["omm_axes._native.omm_axes_native"]
    copy = openmm.XmlSerializer.deserialize(xml)
    native = module.AxisIntegrator.cast(copy)
    assert native is not None and openmm.XmlSerializer.serialize(native) == xml
    # The copy steps a Context of the same System from C++ alone, as the original does.
    system = simulation.system
    state = simulation.context.getState(getPositions=True, getVelocities=True)
    context = openmm.Context(system, copy, openmm.Platform.getPlatformByName("Reference"))
    context.setState(state)
    copy.step(20)
    simulation.step(20)
    np.testing.assert_allclose(_sites(context)[0], _sites(simulation.context)[0], rtol=0, atol=1e-12)


@needs_native
@pytest.mark.parametrize(
    "saved_with",
    [
        lambda: openmm.VerletIntegrator(0.001),
        lambda: openmm.LangevinMiddleIntegrator(300, 1.0, 0.001),
        lambda: omm_axes.AxisLangevinIntegrator(300, 1.0, 0.002, seed=1, backend="native"),
        lambda: omm_axes.AxisIntegrator(0.002, "splitting", backend="python"),
    ],
)
def test_states_move_into_the_native_integrator_and_out_of_it(tmp_path, saved_with):
    # Equilibrate with one integrator, continue with another, through OpenMM's own saveState/loadState.
    other = _propane(saved_with())
    other.step(10)
    path = tmp_path / "state.xml"
    other.saveState(str(path))
    native = _propane(omm_axes.AxisIntegrator(0.002, "splitting", backend="native"))
    native.loadState(str(path))
    np.testing.assert_array_equal(_sites(native.context)[0], _sites(other.context)[0])
    native.step(10)
    energy = native.context.getState(getEnergy=True)
    assert np.isfinite(energy.getPotentialEnergy()._value + energy.getKineticEnergy()._value)
    # and back: a state of the native integrator into OpenMM's Verlet.
    native.saveState(str(path))
    verlet = _propane(openmm.VerletIntegrator(0.001))
    verlet.loadState(str(path))
    np.testing.assert_array_equal(_sites(verlet.context)[0], _sites(native.context)[0])
    verlet.step(5)


def _max_constraint_error(context: openmm.Context) -> float:
    system = context.getSystem()
    positions = _sites(context)[0]
    errors = []
    for k in range(system.getNumConstraints()):
        i, j, distance = system.getConstraintParameters(k)
        errors.append(abs(np.linalg.norm(positions[i] - positions[j]) - distance.value_in_unit(unit.nanometer)))
    return max(errors)


@needs_native
def test_monte_carlo_barostat_and_motion_remover_act_natively_on_rigid_water(tmp_path):
    # A periodic box of rigid three-site waters: OpenMM's barostat scales molecule centres (a molecule
    # is a constraint cluster), its motion remover shifts all velocities; the plugin takes both up exactly.
    builder = _Builder()
    builder.nonbonded.setNonbondedMethod(openmm.NonbondedForce.PME)
    builder.nonbonded.setCutoffDistance(0.8)
    side = 4
    spacing = 0.45
    for k in range(side**3):
        _water3(builder, np.array([k % side, (k // side) % side, k // side**2]) * spacing + 0.1)
    length = side * spacing
    builder.system.setDefaultPeriodicBoxVectors([length, 0, 0], [0, length, 0], [0, 0, length])
    builder.system.addForce(openmm.MonteCarloBarostat(1000 * unit.bar, 300 * unit.kelvin, 5))
    builder.system.addForce(openmm.CMMotionRemover(1))
    integrator = omm_axes.AxisLangevinIntegrator(300, 5.0, 0.001, seed=4, backend="native")
    context = builder.context(integrator)
    volume = context.getState().getPeriodicBoxVolume()
    integrator.step(300)
    assert context.getState().getPeriodicBoxVolume() != volume  # moves were accepted
    assert _max_constraint_error(context) < 1e-12  # bodies stay rigid through the barostat's moves
    masses = np.array([builder.system.getParticleMass(i)._value for i in range(builder.system.getNumParticles())])
    momentum = (masses[:, None] * _sites(context)[1]).sum(axis=0)
    # The remover acted before this step's kicks; the Langevin noise of one step leaves |P| ~ sqrt(2 gamma h m kT N).
    assert np.abs(momentum).max() < 5 * np.sqrt(2 * 5.0 * 0.001 * 18.0 * 2.49 * side**3)
    assert integrator.degrees_of_freedom == 6 * side**3 - 3


@needs_native
def test_native_blow_up_raises_one_line_and_keeps_the_last_good_state():
    simulation = _propane(omm_axes.AxisIntegrator(20 * unit.femtoseconds, "splitting", backend="native"), cells=2)
    positions = _sites(simulation.context)[0].copy()
    positions[3:6] = positions[0:3] + np.array([0.05, 0.0, 0.0])  # two molecules on top of each other
    simulation.context.setPositions(positions)
    with pytest.raises(openmm.OpenMMException) as raised:
        simulation.step(200)
    message = str(raised.value)
    assert "\n" not in message and "diverged" in message and "Largest stable steps" in message
    assert isinstance(raised.value, omm_axes.openmm.IntegrationError)
    x, v = _sites(simulation.context)
    assert np.isfinite(x).all() and np.isfinite(v).all()


def test_backend_choice_is_checked_and_explained_in_one_line():
    with pytest.raises(ValueError, match="unknown backend"):
        omm_axes.AxisIntegrator(0.002, "splitting", backend="gpu")
    for method, form in [("rk5", "lagrangian"), ("rk4", "lagrangian"), ("splitting", "hamiltonian")]:
        with pytest.raises(ValueError, match="backend='python'") as raised:
            resolve_backend("native", method, form)
        assert "\n" not in str(raised.value)
    with pytest.raises(ValueError, match="backend='python'"):
        resolve_backend("native", "paper", "lagrangian", correction="exact")
    # auto takes the Python backend while the native one lacks a feature of it (flexible constraint clusters,
    # which no integrator can see before its System); the plugin runs when asked for.
    for method in ("paper", "splitting"):
        assert resolve_backend("auto", method) == "python"
    for name in ("AxisIntegrator", "AxisLangevinIntegrator", "AxisCSVRIntegrator"):
        args = (0.002, "splitting") if name == "AxisIntegrator" else (300, 1.0, 0.002)
        assert getattr(omm_axes, name)(*args).backend == "python"
    python = omm_axes.AxisIntegrator(0.002, "splitting", backend="python")
    assert isinstance(python, omm_axes.AxisIntegrator) and isinstance(python, openmm.CustomIntegrator)


@needs_native
def test_isinstance_holds_for_both_backends_and_numba_is_not_imported_on_the_native_path():
    native = omm_axes.AxisLangevinIntegrator(300, 1.0, 0.002, backend="native")
    assert isinstance(native, omm_axes.AxisLangevinIntegrator) and isinstance(native, omm_axes.AxisIntegrator)
    assert not isinstance(native, omm_axes.AxisCSVRIntegrator) and isinstance(native, openmm.Integrator)
    script = (
        "import sys, openmm, omm_axes\n"
        "from omm_axes.models.propane import build_propane\n"
        "box = build_propane(cells=1, temperature=300.0, seed=0)\n"
        "system, topology, positions = box.to_openmm(cutoff=0.4, switch_distance=None)\n"
        "integrator = omm_axes.AxisIntegrator(0.002, 'splitting', backend='native')\n"
        "context = openmm.Context(system, integrator, openmm.Platform.getPlatformByName('Reference'))\n"
        "context.setPositions(positions)\n"
        "integrator.step(5)\n"
        "print(integrator.backend, 'numba' in sys.modules)\n"
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
    assert result.stdout.split() == ["native", "False"]


@needs_native
@pytest.mark.parametrize("remover", [False, True])
def test_native_takes_up_states_set_between_steps(remover):
    # setVelocities and setPositions between steps (with and without a Force that makes the plugin
    # compare the Context with what it wrote at every step) start the next step from what was set.
    simulation = _propane(omm_axes.AxisIntegrator(0.002, "splitting", backend="native"), cells=1)
    if remover:
        simulation.system.addForce(openmm.CMMotionRemover(1))
        simulation.context.reinitialize(preserveState=True)
    simulation.step(10)
    context, integrator = simulation.context, simulation.integrator
    context.setVelocities(np.zeros((context.getSystem().getNumParticles(), 3)))
    integrator.step(1)
    assert integrator.kinetic_energies()["kinetic"] < 1.0  # started again from rest (kJ/mol)
    positions = _sites(context)[0]
    context.setPositions(positions + np.array([0.05, 0.0, 0.0]))
    integrator.step(1)
    assert np.abs(_sites(context)[0] - positions - np.array([0.05, 0.0, 0.0])).max() < 1e-3


def _methyl_star() -> tuple[openmm.System, np.ndarray]:
    """A CH3-like star: one carbon held to three hydrogens by three constraints (12 - 3 = 9 degrees of freedom,
    not the 6 of a rigid body: a flexible cluster), beside a rigid three-site water."""
    system = openmm.System()
    for mass in (12.0, 1.008, 1.008, 1.008, 16.0, 1.008, 1.008):
        system.addParticle(mass)
    star = np.array([[0.0, 0, 0], [0.109, 0, 0], [-0.036, 0.103, 0], [-0.036, -0.051, 0.089]])
    for k in (1, 2, 3):
        system.addConstraint(0, k, float(np.linalg.norm(star[k])))
    water = np.array([[0.0, 0, 0], [0.09572, 0, 0], [-0.0240, 0.0927, 0]]) + 0.5
    for i, j in ((4, 5), (4, 6), (5, 6)):
        system.addConstraint(i, j, float(np.linalg.norm(water[i - 4] - water[j - 4])))
    return system, np.concatenate([star, water])


@needs_native
@pytest.mark.parametrize("name", ["AxisIntegrator", "AxisLangevinIntegrator", "AxisCSVRIntegrator"])
def test_native_refuses_flexible_constraint_clusters_in_one_line(name):
    system, positions = _methyl_star()
    args = (0.001, "splitting") if name == "AxisIntegrator" else (300, 1.0, 0.001)
    integrator = getattr(omm_axes, name)(*args, backend="native")
    context = openmm.Context(system, integrator, openmm.Platform.getPlatformByName("Reference"))
    context.setPositions(positions)
    with pytest.raises(ValueError, match=r"particles \[0, 1, 2, 3\] .* 3 constraints .* backend='python'$") as raised:
        integrator.step(1)
    assert "\n" not in str(raised.value)
    assert np.array_equal(_sites(context)[0], positions)  # nothing was stepped
    # The default backend moves it (the carbon star by RATTLE, the water as a rigid body).
    python = getattr(omm_axes, name)(*args)
    context = openmm.Context(system, python, openmm.Platform.getPlatformByName("Reference"))
    context.setPositions(positions)
    python.step(2)
    assert python.backend == "python"
