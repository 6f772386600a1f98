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
