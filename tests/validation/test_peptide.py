"""The alanine-dipeptide validation in its quick form: its figures and the checks that hold at any length."""

from __future__ import annotations

import json
import math

import pytest
from omm_axes_validation import peptide


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> dict:
    folder = tmp_path_factory.mktemp("peptide")
    assert peptide.write(folder, quick=True) == 0
    assert "RATTLE beside rigid water" in (folder / "peptide_quick.md").read_text()
    return json.loads((folder / "peptide_quick.json").read_text())


def test_nve_cases_hold_constraints_and_rigid_water(report):
    cases = report["nve"]["cases"]
    assert [(c["step_fs"], c["hydrogen_mass"]) for c in cases] == [(1.0, None), (2.0, None), (4.0, 4.0)]
    tolerance = report["settings"]["tolerance"]
    for case in cases:
        axis, verlet = case["runs"]["axis"], case["runs"]["verlet"]
        assert axis["constraint_deviation_max"] <= tolerance  # RATTLE at the tolerance
        assert axis["water_distance_error_nm"] < 1e-12  # rigid bodies: round-off, where SETTLE holds the tolerance
        assert all(math.isfinite(axis[k]) for k in ("range_kj_mol", "drift_kj_mol_ps", "drift_error_kj_mol_ps"))
        # The verdict is what its criteria say of the figures.
        assert case["verdict"] == peptide.nve_verdict(axis, verlet, tolerance)


def test_projecting_along_the_drifted_bonds_costs_energy_conservation(report):
    for case in report["projection"]["cases"]:
        runs = case["runs"]
        # RATTLE's projection conserves energy as Verlet + CCMA does; along the drifted bonds it drifts.
        assert runs["rattle"]["range_kj_mol"] < 1.5 * runs["verlet"]["range_kj_mol"]
        assert runs["drifted_bonds"]["range_kj_mol"] > 3 * runs["rattle"]["range_kj_mol"]


def test_nvt_reports_every_figure_with_block_errors(report):
    for system in ("vacuum", "tip3p"):
        part = report["nvt"][system]
        for run in part["runs"].values():
            assert run["samples"] >= 2 * report["settings"]["blocks"]
            mean, error = run["t_solute"]
            assert 100 < mean < 500 and error > 0
            populations = [run["basins"][name][0] for name in peptide.BASINS]
            assert sum(populations) == pytest.approx(1.0)
        assert ("t_solvent" in part["runs"]["axis-langevin"]) == (system == "tip3p")
        assert part["verdict"] == peptide.nvt_verdict(
            part["runs"]["axis-langevin"], part["runs"]["openmm-langevin-middle"]
        )


def test_basins_and_dihedrals():
    import numpy as np

    square = np.array([[1.0, 0, 0], [0, 0, 0], [0, 1.0, 0], [0, 1.0, 1.0]])
    # Looking from atom 1 to atom 2 (+y), the near bond (+x) turns counterclockwise onto the far one (+z): -90 (IUPAC).
    assert peptide.dihedral(square, (0, 1, 2, 3)) == pytest.approx(-90.0)
    cis = np.array([[1.0, 0, 0], [0, 0, 0], [0, 1.0, 0], [1.0, 1.0, 0]])
    assert peptide.dihedral(cis, (0, 1, 2, 3)) == pytest.approx(0.0)
    flags = peptide.basins([-80, -70, 60], [150, -40, 40])
    assert flags.tolist() == [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
