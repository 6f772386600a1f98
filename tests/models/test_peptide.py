"""The shipped alanine dipeptide: its geometry, and the Systems the builder makes of it."""

from __future__ import annotations

import numpy as np
import openmm.app as app
import pytest

from omm_axes.models.peptide import PEPTIDE_PDB, build_alanine_dipeptide


def test_shipped_coordinates_are_l_alanine_with_amber_names():
    pdb = app.PDBFile(PEPTIDE_PDB)
    assert [residue.name for residue in pdb.topology.residues()] == ["ACE", "ALA", "NME"]
    assert pdb.topology.getNumAtoms() == 22
    x = np.array(pdb.positions._value)  # nm
    index = {(atom.residue.name, atom.name): atom.index for atom in pdb.topology.atoms()}
    ca = x[index["ALA", "CA"]]
    c, cb, n = (x[index["ALA", name]] - ca for name in ("C", "CB", "N"))
    # L: seen from HA, CO -> CB -> N runs clockwise ("CORN"), i.e. (C x CB) . N > 0.
    assert np.cross(c, cb) @ n > 0
    for first, second, length in ((("ALA", "N"), ("ALA", "CA"), 0.146), (("ALA", "CA"), ("ALA", "C"), 0.152)):
        assert np.linalg.norm(x[index[first]] - x[index[second]]) == pytest.approx(length, abs=0.005)


@pytest.mark.parametrize(
    "solvent, constraints, expected",
    [("vacuum", "HBonds", 12), ("obc2", "HBonds", 12), ("vacuum", "AllBonds", 21), ("vacuum", "None", 0)],
)
def test_builder_makes_the_systems_a_script_would(solvent, constraints, expected):
    peptide = build_alanine_dipeptide(solvent, constraints=constraints, minimize=False)
    assert peptide.system.getNumParticles() == 22 and peptide.system.getNumConstraints() == expected
    assert not peptide.system.usesPeriodicBoundaryConditions()
    assert len(peptide.phi) == len(peptide.psi) == 4


def test_solvated_builder_with_hydrogen_mass_repartitioning():
    peptide = build_alanine_dipeptide("tip3p", n_waters=120, hydrogen_mass=4.0, minimize=False)
    assert peptide.n_waters == 120 and peptide.system.usesPeriodicBoundaryConditions()
    hydrogens = [atom.index for atom in peptide.topology.atoms() if atom.element.symbol == "H"]
    solute_h = [i for i in hydrogens if i in set(peptide.solute.tolist())]
    assert all(peptide.system.getParticleMass(i)._value == pytest.approx(4.0) for i in solute_h)
    total = sum(peptide.system.getParticleMass(i)._value for i in peptide.solute)
    assert total == pytest.approx(144.17, abs=0.05)  # repartitioning keeps the molecule's mass (ACE-ALA-NME)
