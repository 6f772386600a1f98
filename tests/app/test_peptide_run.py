"""``omm-axes peptide`` writes the alanine-dipeptide System; ``omm-axes run --system`` runs it (HBonds: RATTLE)."""

from __future__ import annotations

import csv
import json

import pytest

from omm_axes.app.cli import main


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("peptide")
    assert main(["peptide", "--waters", "150", "--output", str(folder)]) == 0
    return folder


@pytest.mark.parametrize("ensemble", ["nve", "npt"])
def test_run_takes_the_solvated_peptide(files, tmp_path, ensemble):
    out = tmp_path / "run"
    arguments = ["run", "--system", str(files / "system.xml"), "--state", str(files / "state.xml")]
    arguments += ["--pdb", str(files / "peptide.pdb"), "--steps", "40", "--timestep", "2", "--output", str(out)]
    assert main([*arguments, "--ensemble", ensemble]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert "splitting" in json.dumps(summary)  # the default with flexible parts, NVE included
    with open(out / "energies.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 5
    import openmm

    system = openmm.XmlSerializer.deserialize((files / "system.xml").read_text())
    dof = 3 * system.getNumParticles() - system.getNumConstraints()  # OpenMM's count (no CMMotionRemover)
    for row in rows:  # the reported temperature is the kinetic energy over OpenMM's degrees of freedom
        kinetic = float(row["kinetic_translational"]) + float(row["kinetic_rotational"])
        assert float(row["temperature"]) == pytest.approx(2 * kinetic / (dof * 0.00831446261815324), rel=1e-9)
