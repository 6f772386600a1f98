"""Complete runs: energy statistics, both backends, both integrators, the output folder."""

from __future__ import annotations

import json

import mdtraj
import numpy as np
import openmm
import pytest

from omm_axes.app.runs import (
    ENERGY_COLUMNS,
    OUTPUT_FILES,
    PropaneRun,
    energy_statistics,
    paper_figures,
    run_propane,
)
from omm_axes.models.propane import PAPER_TABLES, build_propane
from omm_axes.units import BOLTZMANN


def test_energy_statistics_of_a_known_series():
    times = np.linspace(0.0, 2.0, 201)
    energies = -100.0 + 0.5 * times + 0.01 * np.sin(7 * times)  # drift 0.5 kJ/mol/ps on |mean| ~ 99.5
    stats = energy_statistics(times, energies)
    assert stats["relative_drift_per_ps"] == pytest.approx(0.5 / abs(energies.mean()), rel=1e-2)
    assert stats["energy_variation_percent"] == pytest.approx(100 * np.ptp(energies) / abs(energies.mean()))
    assert stats["relative_std"] == pytest.approx(energies.std() / abs(energies.mean()))


def test_short_numpy_run_conserves_energy_and_constraints():
    result = run_propane(PropaneRun(cells=2, steps=60, report_interval=20))
    assert result.molecules == 16
    assert result.times.shape == (4,)
    assert result.times[-1] == pytest.approx(7 * 0.00052 + 53 * 0.0021)
    assert result.statistics["energy_variation_percent"] < 1e-3
    assert result.diagnostics["max_constraint_deviation"] <= 1e-14
    assert result.summary()["settings"]["integrator"] == "paper"


@pytest.mark.parametrize("integrator", ["paper", "verlet"])
def test_openmm_run_writes_a_complete_output_folder(tmp_path, integrator):
    folder = tmp_path / "run"
    settings = PropaneRun(cells=2, steps=40, report_interval=10, platform="Reference", integrator=integrator)
    result = run_propane(settings, folder)
    assert sorted(p.name for p in folder.iterdir()) == sorted(OUTPUT_FILES)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # no temporary folder left
    rows = np.genfromtxt(folder / "energies.csv", delimiter=",", names=True)
    assert rows.dtype.names == ENERGY_COLUMNS
    np.testing.assert_array_equal(rows["step"], [0, 10, 20, 30, 40])
    np.testing.assert_allclose(
        rows["total"], rows["potential"] + rows["kinetic_translational"] + rows["kinetic_rotational"]
    )
    # The builder's 300 K counts 6N - 3 degrees of freedom (zero total momentum); energies.csv counts
    # OpenMM's 6N, the System having no CMMotionRemover.
    assert rows["temperature"][0] == pytest.approx(300.0 * (6 * 16 - 3) / (6 * 16), rel=1e-6)
    trajectory = mdtraj.load(str(folder / "trajectory.dcd"), top=str(folder / "topology.pdb"))
    assert trajectory.n_frames == 5 and trajectory.n_residues == 16  # frame 0 is the start
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["platform"] == "Reference" and summary["precision"] == "double"
    assert summary["versions"]["openmm"] == openmm.__version__
    assert summary["energy_variation_percent"] == pytest.approx(result.statistics["energy_variation_percent"])
    # The start can be rerun with plain OpenMM from the XML files.
    system = openmm.XmlSerializer.deserialize((folder / "system.xml").read_text())
    state = openmm.XmlSerializer.deserialize((folder / "state0.xml").read_text())
    context = openmm.Context(system, openmm.VerletIntegrator(0.001), openmm.Platform.getPlatformByName("Reference"))
    context.setState(state)
    positions = context.getState(getPositions=True).getPositions(asNumpy=True)._value
    bonds = np.linalg.norm(positions[0::3] - positions[1::3], axis=1)
    np.testing.assert_allclose(bonds, 0.153, atol=1e-8)
    if integrator == "paper":
        assert summary["max_constraint_deviation"] <= 1e-14
    else:
        assert summary["max_constraint_deviation"] < 1e-7  # bond-length error of SETTLE, nm


@pytest.mark.parametrize(
    "settings, message",
    [
        (dict(steps=0), "steps must be at least 1"),
        (dict(platform="Metal"), "unknown platform 'Metal'; available: numpy, Reference, CPU"),
        (dict(platform="Reference", cutoff=1.0), r"cutoff 1.0 nm exceeds half the box edge \(0.928 nm\)"),
        (dict(integrator="verlet"), "--integrator verlet needs an OpenMM platform"),
        (dict(integrator="leapfrog"), "unknown integrator 'leapfrog'"),
    ],
)
def test_bad_settings_fail_before_anything_is_written(tmp_path, settings, message):
    with pytest.raises(ValueError, match=message):
        run_propane(PropaneRun(**settings), tmp_path / "out")
    assert list(tmp_path.iterdir()) == []


def _openmm_rerun(folder, integrator, steps, interval):
    """Rerun an output folder's start with plain OpenMM and a StateDataReporter; returns its temperatures (K)."""
    import io

    from openmm.app import StateDataReporter

    from omm_axes.app.simulation import make_simulation

    system = openmm.XmlSerializer.deserialize((folder / "system.xml").read_text())
    state = openmm.XmlSerializer.deserialize((folder / "state0.xml").read_text())
    topology = openmm.app.PDBFile(str(folder / "topology.pdb")).topology
    simulation = make_simulation(system, topology, integrator, "Reference")
    simulation.context.setState(state)
    stream = io.StringIO()
    simulation.reporters.append(StateDataReporter(stream, interval, step=True, temperature=True))
    simulation.step(steps)
    rows = np.genfromtxt(io.StringIO(stream.getvalue()), delimiter=",", skip_header=1)
    return simulation, rows[:, 1]


@pytest.mark.parametrize("integrator", ["paper", "verlet"])
def test_energies_csv_temperature_is_the_one_openmm_reports(tmp_path, integrator):
    """2 KE / (dof k_B) with OpenMM's dof (6 per rigid molecule, no CMMotionRemover): StateDataReporter's."""
    from omm_axes import AxisIntegrator

    folder = tmp_path / "run"
    settings = PropaneRun(cells=2, steps=20, report_interval=10, platform="Reference", integrator=integrator)
    run_propane(settings, folder)
    rows = np.genfromtxt(folder / "energies.csv", delimiter=",", names=True)
    if integrator == "paper":
        rerun = AxisIntegrator(2.1 * openmm.unit.femtoseconds, method="paper")
    else:
        rerun = openmm.VerletIntegrator(2.1 * openmm.unit.femtoseconds)
        rerun.setConstraintTolerance(1e-10)
    simulation, reported = _openmm_rerun(folder, rerun, 20, 10)
    np.testing.assert_allclose(rows["temperature"][1:], reported, rtol=1e-7)
    system = simulation.system
    assert not any(isinstance(force, openmm.CMMotionRemover) for force in system.getForces())
    dof = 3 * system.getNumParticles() - system.getNumConstraints()
    kinetic = rows["kinetic_translational"] + rows["kinetic_rotational"]
    np.testing.assert_allclose(rows["temperature"], 2 * kinetic / (dof * BOLTZMANN), rtol=1e-12)


def test_numpy_run_counts_degrees_of_freedom_as_the_integrator_does():
    """The same start on the NumPy backend and in an AxisIntegrator: the same temperature."""
    from omm_axes import AxisIntegrator
    from omm_axes.app.simulation import make_simulation

    numpy_run = run_propane(PropaneRun(cells=2, steps=1, report_interval=1))
    box = build_propane(cells=2, temperature=300.0, seed=0)
    system, topology, positions = box.to_openmm(0.9, 0.6)
    integrator = AxisIntegrator(2.1 * openmm.unit.femtoseconds, method="paper")
    simulation = make_simulation(
        system, topology, integrator, "Reference", positions=positions, velocities=box.velocities
    )
    expected = simulation.integrator.computeSystemTemperature().value_in_unit(openmm.unit.kelvin)
    assert numpy_run.energies["temperature"][0] == pytest.approx(expected, rel=1e-10)


def test_start_timestep_is_honoured_on_the_numpy_platform():
    result = run_propane(PropaneRun(cells=2, steps=10, report_interval=10, start_timestep_fs=0.26))
    assert result.times[-1] == pytest.approx(7 * 0.00026 + 3 * 0.0021)


@pytest.mark.parametrize(
    "changes, table",
    [
        (dict(), 3),
        (dict(cells=1, steps=3000, cutoff=0.98, image_sum=True, switch_distance=0.5), 2),
        (dict(start_timestep_fs=0.52), 3),
        (dict(platform="Reference"), 3),
        (dict(steps=999), None),
        (dict(timestep_fs=1.05), None),
        (dict(integrator="rk5"), None),
        (dict(integrator="verlet", platform="Reference"), None),
        (dict(correction=None), None),
        (dict(density=2.0), None),
        (dict(cells=3), None),
    ],
)
def test_paper_figures_only_for_the_paper_protocol(changes, table):
    settings = PropaneRun(**changes)
    molecules = 2 * settings.cells**3
    assert paper_figures(settings, molecules) == (None if table is None else PAPER_TABLES[table])
