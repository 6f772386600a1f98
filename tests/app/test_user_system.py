"""``omm-axes water`` and ``omm-axes run --system``: a water box in one command, and a user's own System."""

from __future__ import annotations

import csv
import json

import mdtraj
import numpy as np
import openmm
import pytest

from omm_axes.app.cli import main
from omm_axes.app.runs import OUTPUT_FILES


@pytest.fixture(scope="module")
def water_run(tmp_path_factory):
    """A tip4pew box of 30 molecules run by ``omm-axes water``: its folder holds system.xml and state0.xml."""
    folder = tmp_path_factory.mktemp("water") / "run"
    status = main(
        "water --model tip4pew --molecules 30 --platform Reference --steps 4 --report-interval 2 --output".split()
        + [str(folder)]
    )
    assert status == 0
    return folder


def test_water_command_builds_and_runs_a_box(water_run):
    assert sorted(p.name for p in water_run.iterdir()) == sorted(OUTPUT_FILES)
    summary = json.loads((water_run / "summary.json").read_text())
    assert summary["molecules"] == 30 and summary["settings"]["water"] == "tip4pew"
    system = openmm.XmlSerializer.deserialize((water_run / "system.xml").read_text())
    assert sum(system.isVirtualSite(i) for i in range(system.getNumParticles())) == 30
    rows = list(csv.DictReader(open(water_run / "energies.csv")))
    assert [int(row["step"]) for row in rows] == [0, 2, 4]
    # Temperature with OpenMM's count: 6 per rigid water minus 3 (CMMotionRemover), no virtual site.
    state = openmm.XmlSerializer.deserialize((water_run / "state0.xml").read_text())
    masses = np.array([system.getParticleMass(i)._value for i in range(system.getNumParticles())])
    kinetic = 0.5 * float(masses @ np.sum(state.getVelocities(asNumpy=True)._value ** 2, axis=1))
    temperature = 2 * kinetic / ((6 * 30 - 3) * openmm.unit.MOLAR_GAS_CONSTANT_R._value / 1000)
    assert float(rows[0]["temperature"]) == pytest.approx(temperature, rel=1e-8)


@pytest.mark.parametrize("integrator", ["paper", "verlet"])
def test_run_takes_a_users_system_and_state(water_run, tmp_path, integrator, capsys):
    folder = tmp_path / "again"
    arguments = ["run", "--system", str(water_run / "system.xml"), "--state", str(water_run / "state0.xml")]
    arguments += ["--pdb", str(water_run / "topology.pdb"), "--platform", "Reference", "--integrator", integrator]
    status = main(arguments + ["--timestep", "1", "--steps", "4", "--report-interval", "2", "--output", str(folder)])
    assert status == 0
    assert "system.xml: 30 molecules" in capsys.readouterr().out
    trajectory = mdtraj.load(str(folder / "trajectory.dcd"), top=str(folder / "topology.pdb"))
    assert trajectory.n_frames == 3 and trajectory.n_atoms == 120
    assert {atom.name for atom in trajectory.topology.atoms} >= {"O", "H1", "H2"}
    rows = list(csv.DictReader(open(folder / "energies.csv")))
    energies = np.array([float(row["total"]) for row in rows])
    assert np.ptp(energies) < 1e-3 * abs(energies.mean())  # 4 steps of 1 fs: no blow-up, no double count


def test_run_without_pdb_writes_a_generic_topology(water_run, tmp_path):
    folder = tmp_path / "plain"
    arguments = ["run", "--system", str(water_run / "system.xml"), "--state", str(water_run / "state0.xml")]
    assert (
        main(arguments + ["--platform", "Reference", "--timestep", "1", "--steps", "2", "--output", str(folder)]) == 0
    )
    trajectory = mdtraj.load(str(folder / "trajectory.dcd"), top=str(folder / "topology.pdb"))
    assert trajectory.n_residues == 30 and trajectory.n_atoms == 120


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--state", None], "--system and --state go together"),
        (["--state", "state0.xml", "--platform", "numpy"], "give --platform CPU"),
        (["--state", "system.xml"], "holds a System, not a State"),
        (["--state", "missing.xml"], "missing.xml: No such file"),
        (["--state", "state0.xml", "--pdb", "bad.pdb"], "has 1 atoms but the System has 120 particles"),
    ],
)
def test_bad_system_runs_are_refused_in_one_line(water_run, tmp_path, capsys, extra, message):
    (tmp_path / "bad.pdb").write_text(
        "ATOM      1  O   HOH A   1       0.000   0.000   0.000  1.00  0.00           O\nEND\n"
    )
    arguments = ["run", "--system", str(water_run / "system.xml")]
    for flag, name in zip(extra[::2], extra[1::2], strict=True):
        if name is not None:
            path = (tmp_path if name.endswith(".pdb") else water_run) / name
            arguments += [flag, name if flag == "--platform" else str(path)]
    assert main(arguments) == 2
    error = capsys.readouterr().err
    assert message in error and error.count("\n") == 1


def test_run_takes_a_system_of_linear_molecules_and_ions(tmp_path):
    """CO2 with a virtual carbon (5 degrees of freedom each) and two ions, periodic, from XmlSerializer files."""
    from tests.openmm.test_molecules import _Builder, _grid

    builder = _Builder()
    for center in _grid(6):
        builder.co2_virtual_carbon(center + 0.3)
    builder.ion(np.array([0.3, 1.4, 1.2]), 22.99, 1.0)
    builder.ion(np.array([1.4, 0.3, 1.2]), 35.45, -1.0)
    builder.nonbonded.setNonbondedMethod(openmm.NonbondedForce.CutoffPeriodic)
    builder.nonbonded.setCutoffDistance(0.8)
    builder.system.setDefaultPeriodicBoxVectors(openmm.Vec3(1.7, 0, 0), openmm.Vec3(0, 1.7, 0), openmm.Vec3(0, 0, 1.7))
    context = builder.context(openmm.VerletIntegrator(1e-3))
    (tmp_path / "system.xml").write_text(openmm.XmlSerializer.serialize(builder.system))
    state = context.getState(getPositions=True, getVelocities=True)
    (tmp_path / "state.xml").write_text(openmm.XmlSerializer.serialize(state))
    folder = tmp_path / "run"
    arguments = ["run", "--system", str(tmp_path / "system.xml"), "--state", str(tmp_path / "state.xml")]
    arguments += ["--platform", "Reference", "--integrator", "splitting", "--timestep", "1", "--steps", "10"]
    assert main(arguments + ["--report-interval", "5", "--output", str(folder)]) == 0
    rows = list(csv.DictReader(open(folder / "energies.csv")))
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["molecules"] == 8
    # Temperature over 6 x 5 + 2 x 3 = 36 degrees of freedom (no CMMotionRemover).
    kinetic = float(rows[0]["kinetic_translational"]) + float(rows[0]["kinetic_rotational"])
    gas_constant = openmm.unit.MOLAR_GAS_CONSTANT_R._value / 1000
    assert float(rows[0]["temperature"]) == pytest.approx(2 * kinetic / (36 * gas_constant), rel=1e-10)


def test_interleaved_molecules_are_refused_in_one_line(tmp_path):
    from omm_axes.app.user_system import load_system_box

    system = openmm.System()
    for _ in range(4):
        system.addParticle(14.0)
    system.addConstraint(0, 2, 0.11)  # two diatomics whose particles alternate: 0 2 | 1 3
    system.addConstraint(1, 3, 0.11)
    system.setDefaultPeriodicBoxVectors(openmm.Vec3(2, 0, 0), openmm.Vec3(0, 2, 0), openmm.Vec3(0, 0, 2))
    nonbonded = openmm.NonbondedForce()
    nonbonded.setNonbondedMethod(openmm.NonbondedForce.CutoffPeriodic)
    for _ in range(4):
        nonbonded.addParticle(0.0, 0.3, 0.5)
    system.addForce(nonbonded)
    positions = np.array([[0.5, 0.5, 0.5], [1.5, 1.5, 1.5], [0.61, 0.5, 0.5], [1.61, 1.5, 1.5]])
    context = openmm.Context(system, openmm.VerletIntegrator(1e-3), openmm.Platform.getPlatformByName("Reference"))
    context.setPositions(positions)
    (tmp_path / "system.xml").write_text(openmm.XmlSerializer.serialize(system))
    (tmp_path / "state.xml").write_text(openmm.XmlSerializer.serialize(context.getState(getPositions=True)))
    with pytest.raises(
        ValueError, match=r"particles of each molecule must be consecutive \(molecule of particles \[0, 2\]"
    ):
        load_system_box(tmp_path / "system.xml", tmp_path / "state.xml")


def test_water_command_runs_npt_with_the_ensemble_options_of_run(tmp_path, capsys):
    folder = tmp_path / "npt"
    arguments = "water --model tip3p --molecules 30 --platform Reference --steps 4 --report-interval 2".split()
    arguments += ["--ensemble", "npt", "--pressure", "500", "--friction", "2", "--output", str(folder)]
    assert main(arguments) == 0
    assert "splitting (lagrangian), NPT at 300 K (langevin, friction 2/ps)" in capsys.readouterr().out
    settings = json.loads((folder / "summary.json").read_text())["settings"]
    assert (settings["ensemble"], settings["thermostat"], settings["friction"], settings["pressure"]) == (
        "npt",
        "langevin",
        2.0,
        500.0,
    )
    system = openmm.XmlSerializer.deserialize((folder / "system.xml").read_text())
    (barostat,) = [f for f in system.getForces() if isinstance(f, openmm.MonteCarloBarostat)]
    assert barostat.getDefaultPressure().value_in_unit(openmm.unit.bar) == pytest.approx(500.0)
    assert barostat.getDefaultTemperature().value_in_unit(openmm.unit.kelvin) == pytest.approx(300.0)


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--pressure", "10"], "--pressure applies to --ensemble npt"),
        (["--ensemble", "nve", "--thermostat", "csvr"], "--thermostat and --friction apply to --ensemble nvt or npt"),
        (["--ensemble", "nvt", "--integrator", "paper"], "use --integrator splitting"),
        (["--ensemble", "nvx"], "unknown ensemble 'nvx'"),
    ],
)
def test_water_command_refuses_bad_ensemble_options_in_one_line(extra, message, capsys):
    assert main(["water", "--molecules", "30", "--platform", "Reference", "--steps", "2", *extra]) == 2
    error = capsys.readouterr().err
    assert message in error and error.count("\n") == 1
