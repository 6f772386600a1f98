"""Between-step Forces: CMMotionRemover and MonteCarloBarostat honoured as OpenMM does, the others refused.

Reference platform throughout (double precision, deterministic).
"""

from __future__ import annotations

import math

import numpy as np
import openmm
import pytest
from openmm import unit
from openmm.app import Simulation

import omm_axes
from omm_axes.models.propane import build_propane
from omm_axes.openmm.between_steps import BAR, MonteCarloVolumeMove
from omm_axes.units import BOLTZMANN


def AxisIntegrator(*args, **kwargs):  # noqa: N802 (stands for the class)
    """The Python backend, whose between-step actions (omm_axes.openmm.between_steps) this module tests.

    On the native backend OpenMM applies these Forces itself (tests/openmm/test_native.py).
    """
    return omm_axes.AxisIntegrator(*args, backend="python", **kwargs)


REFERENCE = "Reference"


def _platform() -> openmm.Platform:
    return openmm.Platform.getPlatformByName(REFERENCE)


def _propane(*forces: openmm.Force, cells: int = 2, cutoff: float = 0.8, seed: int = 0, temperature: float = 300.0):
    box = build_propane(cells=cells, temperature=temperature, seed=seed)
    system, topology, positions = box.to_openmm(cutoff=cutoff, switch_distance=None)
    for force in forces:
        system.addForce(force)
    return box, system, topology, positions


def _simulation(
    integrator, *forces: openmm.Force, cells: int = 2, cutoff: float = 0.8, velocities=None, temperature=300.0
):
    box, system, topology, positions = _propane(*forces, cells=cells, cutoff=cutoff, temperature=temperature)
    simulation = Simulation(topology, system, integrator, _platform())
    simulation.context.setPositions(positions)
    simulation.context.setVelocities(box.velocities if velocities is None else velocities)
    return simulation, box


def _masses(system: openmm.System) -> np.ndarray:
    return np.array([system.getParticleMass(i).value_in_unit(unit.dalton) for i in range(system.getNumParticles())])


def _momentum(simulation: Simulation) -> np.ndarray:
    velocities = simulation.context.getState(getVelocities=True).getVelocities(asNumpy=True)._value
    return _masses(simulation.system) @ velocities


def _volume(simulation: Simulation) -> float:
    return simulation.context.getState().getPeriodicBoxVolume().value_in_unit(unit.nanometer**3)


def _kicked_velocities(box, kick=(3.0, -2.0, 1.5)) -> np.ndarray:
    return box.velocities + np.asarray(kick)


# -- CMMotionRemover ------------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["paper", "splitting"])
def test_a_kicked_systems_momentum_is_removed_at_the_first_step_as_by_openmm(method):
    box = build_propane(cells=2, temperature=300.0, seed=0)
    kicked = _kicked_velocities(box)
    for integrator in (AxisIntegrator(2.1 * unit.femtoseconds, method), openmm.VerletIntegrator(0.0021)):
        simulation, _ = _simulation(integrator, openmm.CMMotionRemover(1), velocities=kicked)
        scale = _masses(simulation.system) @ np.linalg.norm(kicked, axis=1)
        assert np.abs(_momentum(simulation)).max() > 0.1 * scale  # the kick is there before the step
        for _ in range(5):
            simulation.step(1)
            # Round-off of sum m v over 48 sites; OpenMM's Verlet (single removal, then its own
            # momentum-conserving steps) is held to the same bound.
            assert np.abs(_momentum(simulation)).max() <= 1e-13 * scale


def test_removal_happens_before_the_steps_whose_step_count_is_a_multiple_of_the_frequency():
    """CMMotionRemover(4): removed before the steps at counts 0, 4, 8 (OpenMM's stepCount % frequency == 0)."""
    box = build_propane(cells=2, temperature=300.0, seed=0)
    patterns = []
    for integrator in (AxisIntegrator(2.1 * unit.femtoseconds, "splitting"), openmm.VerletIntegrator(0.0021)):
        simulation, _ = _simulation(integrator, openmm.CMMotionRemover(4), velocities=_kicked_velocities(box))
        pattern = []
        for step in range(10):
            if step in (1, 5):  # a new kick after the removals at counts 0 and 4
                velocities = simulation.context.getState(getVelocities=True).getVelocities(asNumpy=True)._value
                simulation.context.setVelocities(velocities + np.array([1.0, 0.5, -0.5]))
            simulation.step(1)
            pattern.append(bool(np.abs(_momentum(simulation)).max() < 1e-8))
        patterns.append(pattern)
    expected = [True, False, False, False, True, False, False, False, True, True]
    assert patterns[0] == patterns[1] == expected


@pytest.mark.parametrize("method", ["paper", "splitting"])
def test_the_removal_does_not_disturb_an_nve_run(method):
    """With the remover, the run is the one started from the velocities in the centre-of-mass frame.

    The first removal (at step count 0) takes out the kick; every later one finds the momentum
    at round-off and changes nothing beyond it, and the scheme's history is shifted exactly,
    so positions and the total energy follow the unremoved run from the same frame to round-off.
    """
    box = build_propane(cells=2, temperature=300.0, seed=1)
    kicked = _kicked_velocities(box)
    removed, _ = _simulation(
        AxisIntegrator(2.1 * unit.femtoseconds, method), openmm.CMMotionRemover(1), velocities=kicked
    )
    masses = _masses(removed.system)
    frame = kicked - (masses @ kicked) / masses.sum()
    plain, _ = _simulation(AxisIntegrator(2.1 * unit.femtoseconds, method), velocities=frame)
    energies = []
    for simulation in (removed, plain):
        simulation.step(100)
        state = simulation.context.getState(getPositions=True, getEnergy=True)
        energies.append((state.getKineticEnergy() + state.getPotentialEnergy())._value)
        simulation.positions = state.getPositions(asNumpy=True)._value
    np.testing.assert_allclose(removed.positions, plain.positions, rtol=0, atol=1e-10)
    assert energies[0] == pytest.approx(energies[1], rel=1e-10)


def test_temperature_counts_openmm_degrees_of_freedom_with_the_remover():
    integrator = AxisIntegrator(2.1 * unit.femtoseconds, "splitting")
    simulation, box = _simulation(integrator, openmm.CMMotionRemover(1))
    simulation.step(3)
    kinetic = simulation.context.getState(getEnergy=True).getKineticEnergy().value_in_unit(unit.kilojoule_per_mole)
    n_molecules = len(box.rigid_bodies())
    expected = 2 * kinetic / ((6 * n_molecules - 3) * BOLTZMANN)
    assert integrator.computeSystemTemperature().value_in_unit(unit.kelvin) == pytest.approx(expected, rel=1e-9)


# -- MonteCarloBarostat: the exact ideal gas ------------------------------------------------------


def _ideal_gas(
    n_molecules: int = 4, n_free: int = 2, pressure: float | None = 100.0, seed: int = 5, n_linear: int = 0
):
    """Rigid three-site (and two-site) molecules and free particles in a periodic box, with a zero Force."""
    system = openmm.System()
    edge = 2.0
    system.setDefaultPeriodicBoxVectors(openmm.Vec3(edge, 0, 0), openmm.Vec3(0, edge, 0), openmm.Vec3(0, 0, edge))
    rng = np.random.default_rng(seed)
    shape = np.array([[0.0, 0.0, 0.0], [0.15, 0.0, 0.0], [0.0, 0.12, 0.03]])
    positions = []
    for _ in range(n_molecules):
        first = system.getNumParticles()
        for mass in (15.0, 14.0, 15.0):
            system.addParticle(mass)
        for i, j in ((0, 1), (0, 2), (1, 2)):
            system.addConstraint(first + i, first + j, float(np.linalg.norm(shape[i] - shape[j])))
        positions.extend(rng.uniform(0, edge, 3) + shape)
    for _ in range(n_linear):
        first = system.getNumParticles()
        system.addParticle(12.0)
        system.addParticle(16.0)
        system.addConstraint(first, first + 1, 0.113)
        positions.extend(rng.uniform(0, edge, 3) + np.array([[0.0, 0.0, 0.0], [0.113, 0.0, 0.0]]))
    for _ in range(n_free):
        system.addParticle(20.0)
        positions.append(rng.uniform(0, edge, 3))
    # Periodic (a barostat needs a periodic System), zero, and a cutoff far below any box edge reached.
    zero = openmm.CustomNonbondedForce("0")
    zero.setNonbondedMethod(openmm.CustomNonbondedForce.CutoffPeriodic)
    zero.setCutoffDistance(0.02)
    for _ in range(system.getNumParticles()):
        zero.addParticle([])
    system.addForce(zero)
    if pressure is None:
        return system, np.array(positions), None
    barostat = openmm.MonteCarloBarostat(pressure * unit.bar, 300 * unit.kelvin, 1)
    barostat.setRandomNumberSeed(seed)
    system.addForce(barostat)
    return system, np.array(positions), barostat


def _ideal_gas_move(adaptive: bool, scale: float | None = None, **options):
    system, positions, barostat = _ideal_gas(**options)
    integrator = AxisIntegrator(4 * unit.femtoseconds, "splitting")
    context = openmm.Context(system, integrator, _platform())
    context.setPositions(positions)
    context.setVelocitiesToTemperature(300 * unit.kelvin, 1)
    move = MonteCarloVolumeMove(barostat, context, integrator.dynamics, integrator, adaptive=adaptive)
    if scale is not None:
        integrator.setGlobalVariableByName("axes_barostat_volume_scale", scale)
    return move, integrator, context


def _block_error(samples: np.ndarray, blocks: int = 20) -> float:
    means = samples[: samples.size // blocks * blocks].reshape(blocks, -1).mean(axis=1)
    return float(means.std(ddof=1) / math.sqrt(blocks))


def test_ideal_gas_volume_has_the_gamma_distribution_of_npt():
    """N molecules without interactions at pressure P: p(V) ~ V^N exp(-PV/kT), a gamma distribution.

    Shape N + 1, scale kT/P: <V> = (N + 1) kT / P and var V = (N + 1) (kT/P)^2. N counts every
    scaled unit: 4 rigid molecules and 2 free particles, N = 6 (counting the molecules alone, or
    dropping the Jacobian N kT ln(V'/V), moves <V> by 14 % or more). The chain is run with a
    fixed volume scale, whose Markov chain has exactly this stationary distribution (OpenMM's
    adaptation does not, see MonteCarloVolumeMove). Tolerances: the mean within 4 block errors
    (20 blocks of 200 correlated attempts; the error estimate itself is uncertain by
    1/sqrt(2*19) = 16 %, so 4 estimated sigma is at least 3.4 true ones); the variance within 4
    block errors of the squared deviations.
    """
    pressure = 100.0
    move, integrator, _ = _ideal_gas_move(adaptive=False, scale=1.0, pressure=pressure)
    n = 6
    kt_over_p = BOLTZMANN * 300.0 / (pressure * BAR)
    volumes = []
    for _ in range(4200):
        move.attempt()
        volumes.append(move.box_volume())
    volumes = np.array(volumes[200:])  # from 8 nm^3, <V> = 2.9 nm^3: about 20 attempts to get there
    mean = (n + 1) * kt_over_p
    variance = (n + 1) * kt_over_p**2
    assert abs(volumes.mean() - mean) < 4 * _block_error(volumes)
    squares = (volumes - volumes.mean()) ** 2
    assert abs(squares.mean() - variance) < 4 * _block_error(squares)
    accepted = integrator.getGlobalVariableByName("axes_barostat_total_accepted") / 4200
    assert 0.2 < accepted < 0.9  # a scale of 1 nm^3 against a standard deviation of 1.1 nm^3


def test_the_volume_scale_adapts_as_openmms():
    """Tiny moves (0.01 V) in an ideal gas are almost all accepted: 1.1 times larger after each 10 attempts.

    Then 4000 free particles at their mean volume offered moves of up to 0.3 V reject nearly all:
    w / kT = N (x - ln(1 + x)) ~ N x^2 / 2 for V' = V (1 + x), so only |x| below about
    sqrt(2 / N) = 0.02 of the range 0.3 passes (acceptance ~7 %, 3 or more of 10 with
    probability 3 %): 1.1 times smaller after 10 attempts.
    """
    move, integrator, context = _ideal_gas_move(adaptive=True, pressure=100.0)
    start = move.box_volume()
    for _ in range(30):
        move.attempt()
    assert integrator.getGlobalVariableByName("axes_barostat_total_accepted") >= 28
    assert integrator.getGlobalVariableByName("axes_barostat_volume_scale") == pytest.approx(0.01 * start * 1.1**3)
    assert integrator.getGlobalVariableByName("axes_barostat_attempted") == 0  # counts restart at each change

    n = 4000
    pressure = (n + 1) * BOLTZMANN * 300.0 / 8.0 / BAR  # <V> = 8 nm^3, the start box
    move, integrator, context = _ideal_gas_move(adaptive=True, n_molecules=0, n_free=n, pressure=pressure)
    volume = move.box_volume()
    integrator.setGlobalVariableByName("axes_barostat_volume_scale", 0.3 * volume)
    for _ in range(10):
        move.attempt()
    assert integrator.getGlobalVariableByName("axes_barostat_total_accepted") <= 2
    assert integrator.getGlobalVariableByName("axes_barostat_volume_scale") == pytest.approx(0.3 * volume / 1.1)


# -- MonteCarloBarostat on propane, beside OpenMM's ------------------------------------------------


def _volumes(simulation: Simulation, attempts: int, frequency: int) -> np.ndarray:
    volumes = []
    for _ in range(attempts):
        simulation.step(frequency)
        volumes.append(_volume(simulation))
    return np.array(volumes)


def test_propane_box_volume_changes_and_adapts_as_with_openmms_verlet():
    """1000 bar on 16 molecules: both integrators move the volume and adapt; the molecules stay rigid."""
    frequency, attempts = 5, 40
    runs = {}
    for name, integrator in (
        ("axes", AxisIntegrator(2.1 * unit.femtoseconds, "splitting")),
        ("verlet", openmm.VerletIntegrator(0.0021)),
    ):
        barostat = openmm.MonteCarloBarostat(1000 * unit.bar, 300 * unit.kelvin, frequency)
        barostat.setRandomNumberSeed(11)
        simulation, box = _simulation(integrator, barostat)
        start = _volume(simulation)
        volumes = _volumes(simulation, attempts, frequency)
        runs[name] = (start, volumes, simulation, integrator)
    for start, volumes, *_ in runs.values():
        changes = np.count_nonzero(np.diff(np.concatenate([[start], volumes])))
        assert 0.3 * attempts <= changes <= attempts  # both barostats act: most of 40 moves at 16 molecules accepted
        assert volumes.min() < start  # 1000 bar compresses the box
    start, volumes, simulation, integrator = runs["axes"]
    diagnostics = integrator.diagnostics()
    assert diagnostics["barostat_attempted"] == attempts
    assert diagnostics["barostat_accepted"] == np.count_nonzero(np.diff(np.concatenate([[start], volumes])))
    # The scale moved from 0.01 V0 by whole factors of 1.1 (or to the cap 0.3 V, never reached here).
    factors = math.log(diagnostics["barostat_volume_scale"] / (0.01 * start)) / math.log(1.1)
    assert factors != 0 and factors == pytest.approx(round(factors), abs=1e-9)
    # Molecules are scaled as rigid bodies: every constrained distance holds.
    positions = simulation.context.getState(getPositions=True).getPositions(asNumpy=True)._value
    system = simulation.system
    for k in range(system.getNumConstraints()):
        i, j, distance = system.getConstraintParameters(k)
        assert np.linalg.norm(positions[i] - positions[j]) == pytest.approx(distance.value_in_unit(unit.nanometer))


@pytest.mark.parametrize("method", ["paper", "splitting"])
def test_a_checkpoint_continues_the_barostat(method):
    """The scale, counters and random sequences live in the integrator's globals: a checkpoint repeats the run.

    With the splitting scheme an AndersenThermostat runs too, its draws continued by the checkpoint.
    """
    barostat = openmm.MonteCarloBarostat(1000 * unit.bar, 300 * unit.kelvin, 2)
    barostat.setRandomNumberSeed(0)  # a random seed, kept in the checkpoint
    forces = [barostat]
    if method == "splitting":
        forces.append(openmm.AndersenThermostat(300 * unit.kelvin, 20 / unit.picosecond))  # seed 0 too
    simulation, _ = _simulation(AxisIntegrator(2.1 * unit.femtoseconds, method), *forces)
    simulation.step(21)  # an odd count: the barostat's own step counter is mid-interval
    checkpoint = simulation.context.createCheckpoint()
    first = _volumes(simulation, 10, 3)
    positions = simulation.context.getState(getPositions=True).getPositions(asNumpy=True)._value
    simulation.context.loadCheckpoint(checkpoint)
    again = _volumes(simulation, 10, 3)
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(
        positions, simulation.context.getState(getPositions=True).getPositions(asNumpy=True)._value
    )
    assert np.count_nonzero(np.diff(first)) > 0


def test_pressure_and_temperature_are_read_from_the_context_parameters():
    """context.setParameter('MonteCarloPressure', ...) works as with OpenMM: a huge pressure compresses at once."""
    finals = []
    for pressure in (None, 20000.0):
        barostat = openmm.MonteCarloBarostat(1 * unit.bar, 300 * unit.kelvin, 1)
        barostat.setRandomNumberSeed(4)
        simulation, _ = _simulation(AxisIntegrator(2 * unit.femtoseconds, "splitting"), barostat, cutoff=0.6)
        if pressure is not None:
            simulation.context.setParameter(openmm.MonteCarloBarostat.Pressure(), pressure)
        start = _volume(simulation)
        simulation.step(30)
        finals.append(_volume(simulation) / start)
    assert finals[1] < finals[0] - 0.01


def test_same_seed_same_moves_and_seed_zero_differs():
    def run(seed):
        barostat = openmm.MonteCarloBarostat(1000 * unit.bar, 300 * unit.kelvin, 1)
        barostat.setRandomNumberSeed(seed)
        simulation, _ = _simulation(AxisIntegrator(2.1 * unit.femtoseconds, "splitting"), barostat)
        return _volumes(simulation, 8, 1)

    np.testing.assert_array_equal(run(7), run(7))
    assert not np.array_equal(run(0), run(0))


def test_a_barostat_that_scales_particles_or_a_second_barostat_is_refused():
    particles = openmm.MonteCarloBarostat(1 * unit.bar, 300 * unit.kelvin)
    particles.setScaleMoleculesAsRigid(False)
    simulation, _ = _simulation(AxisIntegrator(2 * unit.femtoseconds), particles)
    with pytest.raises(ValueError, match="setScaleMoleculesAsRigid") as raised:
        simulation.step(1)
    assert "\n" not in str(raised.value)
    two = [openmm.MonteCarloBarostat(1 * unit.bar, 300 * unit.kelvin) for _ in range(2)]
    simulation, _ = _simulation(AxisIntegrator(2 * unit.femtoseconds), *two)
    with pytest.raises(ValueError, match="more than one MonteCarloBarostat"):
        simulation.step(1)


# -- AndersenThermostat -------------------------------------------------------------------------------


def _molecule_kinetic_energies(context: openmm.Context, system: openmm.System, groups: list[list[int]]):
    """(translational, rotational) kinetic energy of each group of particles, from the site velocities (kJ/mol)."""
    velocities = context.getState(getVelocities=True).getVelocities(asNumpy=True)._value
    masses = _masses(system)
    translational, rotational = [], []
    for group in groups:
        m, v = masses[group], velocities[group]
        total = 0.5 * m @ np.sum(v**2, axis=1)
        momentum = m @ v
        translational.append(0.5 * momentum @ momentum / m.sum())
        rotational.append(total - translational[-1])
    return np.array(translational), np.array(rotational)


def test_andersen_collisions_draw_maxwell_boltzmann_momenta_for_every_body_kind():
    """At nu h >> 1 every body is redrawn before every step: independent samples of the canonical momenta.

    Free bodies (the Force is zero) keep their kinetic energies through a step, so after each
    step, from the site velocities: translation 3/2 kT per body, rotation 3/2 kT per non-linear
    body, kT per linear body, nothing for a free particle. A sum of k squared Gaussians has
    mean k kT / 2 and standard deviation sqrt(k / 2) kT; means over n independent samples are
    held to 4 standard errors. The second half runs after context.setParameter sets 200 K.
    """
    system, positions, _ = _ideal_gas(n_molecules=6, n_free=4, n_linear=6, pressure=None)
    system.addForce(openmm.AndersenThermostat(300 * unit.kelvin, 1e6 / unit.picosecond))
    integrator = AxisIntegrator(2 * unit.femtoseconds, "splitting")
    context = openmm.Context(system, integrator, _platform())
    context.setPositions(positions)
    groups = [[3 * i, 3 * i + 1, 3 * i + 2] for i in range(6)]
    groups += [[18 + 2 * i, 19 + 2 * i] for i in range(6)]
    groups += [[30 + i] for i in range(4)]
    kinds = {"planar": slice(0, 6), "linear": slice(6, 12), "free": slice(12, 16)}
    rotations = {"planar": 3, "linear": 2, "free": 0}
    for temperature in (300.0, 200.0):
        context.setParameter(openmm.AndersenThermostat.Temperature(), temperature)
        translational, rotational = [], []
        for _ in range(150):
            integrator.step(1)
            t, r = _molecule_kinetic_energies(context, system, groups)
            translational.append(t)
            rotational.append(r)
        translational, rotational = np.array(translational), np.array(rotational)
        kt = BOLTZMANN * temperature
        n = translational.size
        assert abs(translational.mean() - 1.5 * kt) < 4 * math.sqrt(1.5) * kt / math.sqrt(n)
        for kind, part in kinds.items():
            k = rotations[kind]
            samples = rotational[:, part]
            if k == 0:
                assert np.abs(samples).max() < 1e-9 * kt
                continue
            assert abs(samples.mean() - 0.5 * k * kt) < 4 * math.sqrt(k / 2) * kt / math.sqrt(samples.size)


def test_andersen_thermostat_cools_a_hot_start_to_its_temperature():
    """600 K start, Andersen(300 K, 50/ps): after 1 ps (50 collisions per body) the mean temperature is 300 K.

    16 molecules, 96 degrees of freedom: an instantaneous temperature fluctuates by
    sqrt(2/96) = 14 %; the mean over the last 0.5 ps (about 25 collision times) has an error
    near 3 %, held to 13 % (40 K).
    """
    integrator = AxisIntegrator(2 * unit.femtoseconds, "splitting")
    thermostat = openmm.AndersenThermostat(300 * unit.kelvin, 50 / unit.picosecond)
    thermostat.setRandomNumberSeed(9)
    simulation, _ = _simulation(integrator, thermostat, temperature=600.0)
    assert integrator.computeSystemTemperature().value_in_unit(unit.kelvin) > 550.0
    simulation.step(250)
    temperatures = []
    for _ in range(50):
        simulation.step(5)
        temperatures.append(integrator.computeSystemTemperature().value_in_unit(unit.kelvin))
    assert abs(np.mean(temperatures) - 300.0) < 40.0


def test_andersen_thermostat_with_the_paper_scheme_is_refused():
    simulation, _ = _simulation(
        AxisIntegrator(2.1 * unit.femtoseconds, "paper"), openmm.AndersenThermostat(300, 50 / unit.picosecond)
    )
    with pytest.raises(ValueError, match='AndersenThermostat.*method="splitting"') as raised:
        simulation.step(1)
    assert "\n" not in str(raised.value)


# -- refused Forces ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "force",
    [
        lambda: openmm.MonteCarloAnisotropicBarostat(openmm.Vec3(1, 1, 1) * unit.bar, 300 * unit.kelvin),
        lambda: openmm.MonteCarloMembraneBarostat(
            1 * unit.bar,
            0 * unit.bar * unit.nanometer,
            300 * unit.kelvin,
            openmm.MonteCarloMembraneBarostat.XYIsotropic,
            openmm.MonteCarloMembraneBarostat.ZFree,
        ),
        lambda: openmm.MonteCarloFlexibleBarostat(1 * unit.bar, 300 * unit.kelvin),
    ],
    ids=["Anisotropic", "Membrane", "Flexible"],
)
def test_other_between_step_forces_are_refused_at_the_first_step(force):
    made = force()
    simulation, _ = _simulation(AxisIntegrator(2.1 * unit.femtoseconds), made)
    with pytest.raises(ValueError, match=type(made).__name__) as raised:
        simulation.step(1)
    assert "\n" not in str(raised.value)
    assert simulation.context.getStepCount() == 0


def test_water_with_virtual_sites_and_ions_under_the_barostat_and_the_remover():
    """TIP4P-Ew (a massless M site on each body) with ions: volume moves scale the centres of mass, the
    M sites stay where their definitions put them, the remover keeps the momentum at zero."""
    from omm_axes.models.water import build_water_box

    water = build_water_box("tip4pew", 30, ion_pairs=1, max_iterations=100, platform="Reference")
    assert any(isinstance(force, openmm.CMMotionRemover) for force in water.system.getForces())
    barostat = openmm.MonteCarloBarostat(1 * unit.bar, 300 * unit.kelvin, 2)
    barostat.setRandomNumberSeed(5)
    water.system.addForce(barostat)
    integrator = AxisIntegrator(2 * unit.femtoseconds, "splitting")
    simulation = Simulation(water.topology, water.system, integrator, _platform())
    simulation.context.setPositions(water.positions)
    simulation.context.setVelocitiesToTemperature(300 * unit.kelvin, 2)
    velocities = simulation.context.getState(getVelocities=True).getVelocities(asNumpy=True)._value
    simulation.context.setVelocities(velocities + np.array([1.0, 0.0, 0.0]))  # a kick of 1 nm/ps
    masses = _masses(simulation.system)
    start = _volume(simulation)
    simulation.step(40)
    assert integrator.diagnostics()["barostat_accepted"] > 0 and _volume(simulation) != start
    # Removed before each step; PME's forces do not sum to zero, so one step leaves h * sum F of momentum
    # (about 1e-3 here), six orders below the kick's sum m = 550 dalton nm/ps.
    velocities = simulation.context.getState(getVelocities=True).getVelocities(asNumpy=True)._value
    assert np.abs(masses @ velocities).max() < 1e-5 * masses.sum()
    positions = simulation.context.getState(getPositions=True).getPositions(asNumpy=True)._value
    simulation.context.computeVirtualSites()
    placed = simulation.context.getState(getPositions=True).getPositions(asNumpy=True)._value
    np.testing.assert_allclose(positions, placed, rtol=0, atol=1e-12)


@pytest.mark.parametrize("method", ["paper", "splitting"])
def test_an_accepted_move_restarts_the_paper_scheme_and_only_refreshes_the_splitting_forces(method):
    barostat = openmm.MonteCarloBarostat(1000 * unit.bar, 300 * unit.kelvin, 1000)  # no move within the steps
    barostat.setRandomNumberSeed(6)
    integrator = AxisIntegrator(2.1 * unit.femtoseconds, method)
    simulation, _ = _simulation(integrator, barostat)
    simulation.step(5)  # past the paper scheme's start
    dynamics = integrator.dynamics
    assert dynamics.next_timestep == pytest.approx(0.0021)
    move = MonteCarloVolumeMove(barostat, simulation.context, dynamics, integrator)
    evaluations = dynamics.diagnostics()["force_evaluations"]
    while not move.attempt():
        pass
    after = dynamics.diagnostics()["force_evaluations"]
    if method == "paper":
        assert dynamics.next_timestep == pytest.approx(0.0021 / 4) and after == evaluations
    else:
        assert dynamics.next_timestep == pytest.approx(0.0021) and after == evaluations + 1
