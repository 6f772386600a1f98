"""Alanine dipeptide (ACE-ALA-NME) with amber14, in vacuum, implicit solvent or a box of rigid water.

The coordinates ship with the package (``data/alanine_dipeptide.pdb``); they were made once by
:func:`generate_coordinates` (``python -m omm_axes.models.peptide``): the heavy atoms from
standard internal geometry (bond lengths and angles of Engh & Huber, trans peptide bonds,
phi = -80 deg, psi = 150 deg, L-alanine), the hydrogens by ``Modeller.addHydrogens``, then the
energy minimized in vacuum with amber14.

:func:`build_alanine_dipeptide` builds a System from them the way an ordinary OpenMM script
does: ``ForceField("amber14-all.xml", <water>)``, ``constraints=HBonds`` (three C-H constraints
per methyl group: flexible clusters, not rigid bodies), ``rigidWater=True``, optionally
``hydrogenMass``; solvated by ``Modeller.addSolvent`` with PME, or in vacuum
(``NoCutoff``), or in OBC2 implicit solvent (``implicit/obc2.xml``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "PEPTIDE_PDB",
    "PeptideSystem",
    "build_alanine_dipeptide",
    "dihedral_indices",
    "generate_coordinates",
    "write_peptide_files",
]

#: The shipped coordinates of ACE-ALA-NME (22 atoms).
PEPTIDE_PDB = os.path.join(os.path.dirname(__file__), "data", "alanine_dipeptide.pdb")

_WATER_FORCEFIELDS = {"tip3p": "amber14/tip3p.xml", "tip4pew": "amber14/tip4pew.xml"}


@dataclass
class PeptideSystem:
    """An alanine-dipeptide System and its start.

    Attributes
    ----------
    topology : openmm.app.Topology
    system : openmm.System
    positions : ndarray, shape=(n_particles, 3)
        nm; minimized when the builder was asked to.
    solute : ndarray of int
        The peptide's 22 atoms.
    phi, psi : tuple of int
        The atoms of the backbone dihedrals C-N-CA-C and N-CA-C-N.
    """

    topology: Any
    system: Any
    positions: NDArray[np.float64]
    solute: NDArray[np.int64]
    phi: tuple[int, int, int, int]
    psi: tuple[int, int, int, int]

    @property
    def n_waters(self) -> int:
        return sum(1 for residue in self.topology.residues() if residue.name == "HOH")


def _place(a: NDArray, b: NDArray, c: NDArray, bond: float, angle: float, torsion: float) -> NDArray:
    """The atom d with |cd| = bond, angle bcd and torsion abcd (degrees): natural extension reference frame."""
    bc = c - b
    bc /= np.linalg.norm(bc)
    n = np.cross(b - a, bc)
    n /= np.linalg.norm(n)
    m = np.cross(n, bc)
    theta, phi = np.radians(angle), np.radians(torsion)
    local = np.array([-bond * np.cos(theta), bond * np.sin(theta) * np.cos(phi), bond * np.sin(theta) * np.sin(phi)])
    return c + local[0] * bc + local[1] * m + local[2] * n


def _heavy_atoms(phi: float, psi: float) -> dict[tuple[str, str], NDArray]:
    """Heavy-atom positions (nm) of ACE-ALA-NME by residue and atom name."""
    ch3 = np.array([0.0, 0.0, 0.0])
    c0 = np.array([0.152, 0.0, 0.0])
    n1 = _place(np.array([0.0, 0.1, 0.0]), ch3, c0, 0.133, 116.2, 180.0)
    ca = _place(ch3, c0, n1, 0.146, 121.7, 180.0)  # omega
    c1 = _place(c0, n1, ca, 0.152, 111.2, phi)
    n2 = _place(n1, ca, c1, 0.133, 116.2, psi)
    c2 = _place(ca, c1, n2, 0.146, 121.7, 180.0)  # omega
    o0 = _place(ca, n1, c0, 0.123, 122.7, 0.0)
    o1 = _place(c2, n2, c1, 0.123, 122.7, 0.0)
    cb = _place(c1, n1, ca, 0.153, 110.5, -122.5)
    return {
        ("ACE", "CH3"): ch3,
        ("ACE", "C"): c0,
        ("ACE", "O"): o0,
        ("ALA", "N"): n1,
        ("ALA", "CA"): ca,
        ("ALA", "CB"): cb,
        ("ALA", "C"): c1,
        ("ALA", "O"): o1,
        ("NME", "N"): n2,
        ("NME", "C"): c2,
    }


def generate_coordinates(path: str = PEPTIDE_PDB, phi: float = -80.0, psi: float = 150.0) -> None:
    """Write the peptide's PDB: heavy atoms from internal geometry, hydrogens by Modeller, minimized in vacuum."""
    import openmm
    import openmm.app as app
    import openmm.unit as unit

    atoms = _heavy_atoms(phi, psi)
    topology = app.Topology()
    chain = topology.addChain()
    positions = []
    elements = {"C": app.element.carbon, "N": app.element.nitrogen, "O": app.element.oxygen}
    for residue_name in ("ACE", "ALA", "NME"):
        residue = topology.addResidue(residue_name, chain)
        for (name_of_residue, atom_name), position in atoms.items():
            if name_of_residue == residue_name:
                topology.addAtom(atom_name, elements[atom_name[0]], residue)
                positions.append(position)
    topology.createStandardBonds()
    forcefield = app.ForceField("amber14-all.xml")
    modeller = app.Modeller(topology, np.array(positions) * unit.nanometer)
    modeller.addHydrogens(forcefield)
    system = forcefield.createSystem(modeller.topology, nonbondedMethod=app.NoCutoff, constraints=None)
    context = openmm.Context(system, openmm.VerletIntegrator(0.001), openmm.Platform.getPlatformByName("Reference"))
    context.setPositions(modeller.positions)
    openmm.LocalEnergyMinimizer.minimize(context, 1e-3)
    minimized = context.getState(getPositions=True).getPositions()
    with open(path, "w") as handle:
        app.PDBFile.writeFile(modeller.topology, minimized, handle, keepIds=False)


def dihedral_indices(topology: Any) -> tuple[tuple[int, int, int, int], tuple[int, int, int, int]]:
    """(phi, psi) atoms of the alanine residue: C(ACE)-N-CA-C and N-CA-C-N(NME)."""
    index = {(atom.residue.name, atom.name): atom.index for atom in topology.atoms() if atom.residue.name != "HOH"}
    phi = (index["ACE", "C"], index["ALA", "N"], index["ALA", "CA"], index["ALA", "C"])
    psi = (index["ALA", "N"], index["ALA", "CA"], index["ALA", "C"], index["NME", "N"])
    return phi, psi


def build_alanine_dipeptide(
    solvent: str = "tip3p",
    *,
    n_waters: int | None = 650,
    hydrogen_mass: float | None = None,
    constraints: str = "HBonds",
    cutoff: float = 0.9,
    barostat: bool = False,
    cm_motion_remover: bool = False,
    minimize: bool = True,
    max_iterations: int = 1000,
    platform: str = "CPU",
) -> PeptideSystem:
    """ACE-ALA-NME in ``solvent`` with amber14: a System as an ordinary OpenMM script builds it.

    Parameters
    ----------
    solvent : {"tip3p", "tip4pew", "vacuum", "obc2"}
        Explicit rigid water (PME, ``Modeller.addSolvent``), vacuum (``NoCutoff``) or OBC2
        implicit solvent (``amber14-all.xml`` + ``implicit/obc2.xml``, ``NoCutoff``).
    n_waters : int
        With water: ``addSolvent(numAdded=n_waters)`` in a cubic box.
    hydrogen_mass : float, optional
        ``createSystem(hydrogenMass=...)`` (dalton): hydrogen mass repartitioning.
    constraints : {"HBonds", "AllBonds", "HAngles", "None"}
        ``createSystem(constraints=...)``.
    cutoff : float
        PME real-space cutoff (nm).
    barostat, cm_motion_remover : bool
        Add a MonteCarloBarostat (1 bar, 300 K) / keep the CMMotionRemover ``createSystem`` adds.
    minimize : bool
        Minimize the energy with OpenMM's minimizer (constraints held) on ``platform``, at most
        ``max_iterations`` iterations (addSolvent's box has only mild contacts).

    Returns
    -------
    PeptideSystem
    """
    import openmm
    import openmm.app as app
    import openmm.unit as unit

    pdb = app.PDBFile(PEPTIDE_PDB)
    constraint_kinds = {"HBonds": app.HBonds, "AllBonds": app.AllBonds, "HAngles": app.HAngles, "None": None}
    if constraints not in constraint_kinds:
        raise ValueError(f"constraints must be one of {', '.join(constraint_kinds)}, got {constraints!r}")
    options: dict[str, Any] = dict(constraints=constraint_kinds[constraints], rigidWater=True)
    options["removeCMMotion"] = bool(cm_motion_remover)
    if hydrogen_mass is not None:
        options["hydrogenMass"] = float(hydrogen_mass) * unit.amu
    if solvent in _WATER_FORCEFIELDS:
        forcefield = app.ForceField("amber14-all.xml", _WATER_FORCEFIELDS[solvent])
        modeller = app.Modeller(pdb.topology, pdb.positions)
        modeller.addSolvent(forcefield, model=solvent, numAdded=int(n_waters or 650), boxShape="cube")
        topology, positions = modeller.topology, modeller.positions
        system = forcefield.createSystem(
            topology,
            nonbondedMethod=app.PME,
            nonbondedCutoff=cutoff * unit.nanometer,
            ewaldErrorTolerance=5e-4,
            **options,
        )
    elif solvent in ("vacuum", "obc2"):
        files = ["amber14-all.xml"] + (["implicit/obc2.xml"] if solvent == "obc2" else [])
        forcefield = app.ForceField(*files)
        topology, positions = pdb.topology, pdb.positions
        system = forcefield.createSystem(topology, nonbondedMethod=app.NoCutoff, **options)
    else:
        raise ValueError(f"solvent must be tip3p, tip4pew, vacuum or obc2, got {solvent!r}")
    if barostat:
        system.addForce(openmm.MonteCarloBarostat(1.0 * unit.bar, 300.0 * unit.kelvin, 25))
    xyz = np.array(positions.value_in_unit(unit.nanometer))
    if minimize:
        context = openmm.Context(system, openmm.VerletIntegrator(0.001), openmm.Platform.getPlatformByName(platform))
        context.setPositions(xyz)
        context.applyConstraints(1e-10)
        openmm.LocalEnergyMinimizer.minimize(context, 10.0, int(max_iterations))
        context.computeVirtualSites()
        xyz = context.getState(getPositions=True).getPositions(asNumpy=True).value_in_unit(unit.nanometer)
        del context
    solute = np.array([atom.index for atom in topology.atoms() if atom.residue.name != "HOH"], dtype=np.int64)
    phi, psi = dihedral_indices(topology)
    return PeptideSystem(topology, system, np.asarray(xyz, dtype=float), solute, phi, psi)


def write_peptide_files(folder: Any, solvent: str = "tip3p", **options: Any) -> list[Any]:
    """Build the peptide (:func:`build_alanine_dipeptide` with ``options``) and write system.xml, state.xml
    (positions and box) and peptide.pdb into ``folder``, the files of ``omm-axes run --system --state --pdb``."""
    from pathlib import Path

    import openmm
    import openmm.app as app
    import openmm.unit as unit

    peptide = build_alanine_dipeptide(solvent, **options)
    folder = Path(folder)
    paths = [folder / "system.xml", folder / "state.xml", folder / "peptide.pdb"]
    paths[0].write_text(openmm.XmlSerializer.serialize(peptide.system))
    context = openmm.Context(
        peptide.system, openmm.VerletIntegrator(0.001), openmm.Platform.getPlatformByName("Reference")
    )
    context.setPositions(peptide.positions)
    paths[1].write_text(openmm.XmlSerializer.serialize(context.getState(getPositions=True)))
    with open(paths[2], "w") as handle:
        app.PDBFile.writeFile(peptide.topology, peptide.positions * unit.nanometer, handle)
    return paths


if __name__ == "__main__":
    generate_coordinates()
