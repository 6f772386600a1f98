"""Boxes of rigid water from OpenMM's own force fields, built with ``openmm.app.Modeller``.

The water models are those ``openmm.app`` ships (:data:`WATER_MODELS`, :func:`available_water_models`):
three-site models held rigid by SETTLE's triangle of constraints (tip3p, tip3pfb, spce, opc3),
four-site models with a massless charge site M on the HOH bisector (tip4pew, tip4pfb, opc:
``ThreeParticleAverageSite``), and TIP5P with two massless lone pairs out of the molecular plane
(``OutOfPlaneSite``). With :class:`~omm_axes.AxisIntegrator` each molecule is one planar rigid
body whose virtual sites are massless body-fixed sites.

:func:`build_water_box` solvates an empty box with ``Modeller.addSolvent`` (the water box that
OpenMM's model of the same geometry comes with, replicated and cut), optionally adds Na+ and Cl-
ions (force fields of ``amber14/`` carry their parameters; TIP5P's has none), builds the System
with PME and ``rigidWater=True``, and minimizes the energy with OpenMM's ``LocalEnergyMinimizer``
(SETTLE keeping the molecules rigid), since a cut and replicated box holds close contacts that
no integrator at a femtosecond step survives. The positions returned put every virtual site
exactly where its definition does (``Context.computeVirtualSites``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from omm_axes.units import to_md

__all__ = ["WATER_MODELS", "WaterBox", "WaterModel", "available_water_models", "build_water_box"]


@dataclass(frozen=True)
class WaterModel:
    """Where OpenMM keeps a water model: force-field files (the first that exists is used) and Modeller's name.

    Attributes
    ----------
    forcefields : tuple of str
        ``ForceField`` files, the ones with ion parameters first.
    solvent : str
        ``Modeller.addSolvent(model=...)``: the water box of the same number of sites.
    virtual_sites : int
        Massless sites per molecule.
    """

    forcefields: tuple[str, ...]
    solvent: str
    virtual_sites: int


#: The water models of ``openmm.app``.
WATER_MODELS: dict[str, WaterModel] = {
    "tip3p": WaterModel(("amber14/tip3p.xml", "tip3p.xml"), "tip3p", 0),
    "tip3pfb": WaterModel(("amber14/tip3pfb.xml", "tip3pfb.xml"), "tip3p", 0),
    "spce": WaterModel(("amber14/spce.xml", "spce.xml"), "spce", 0),
    "opc3": WaterModel(("amber14/opc3.xml", "opc3.xml"), "tip3p", 0),
    "tip4pew": WaterModel(("amber14/tip4pew.xml", "tip4pew.xml"), "tip4pew", 1),
    "tip4pfb": WaterModel(("amber14/tip4pfb.xml", "tip4pfb.xml"), "tip4pew", 1),
    "opc": WaterModel(("amber14/opc.xml", "opc.xml"), "tip4pew", 1),
    "tip5p": WaterModel(("tip5p.xml",), "tip5p", 2),
}


def _data_folder() -> str:
    import openmm.app

    return os.path.join(os.path.dirname(openmm.app.__file__), "data")


def _forcefield_file(model: str) -> str | None:
    folder = _data_folder()
    return next((f for f in WATER_MODELS[model].forcefields if os.path.exists(os.path.join(folder, f))), None)


def available_water_models() -> list[str]:
    """The names in :data:`WATER_MODELS` whose force field this OpenMM installation ships."""
    return [model for model in WATER_MODELS if _forcefield_file(model) is not None]


@dataclass(frozen=True)
class WaterBox:
    """A minimized periodic box of rigid water, ready for ``Simulation``.

    Attributes
    ----------
    model : str
    system : openmm.System
        PME electrostatics, rigid water (SETTLE), a ``CMMotionRemover``.
    topology : openmm.app.Topology
    positions : ndarray, shape=(n_particles, 3), dtype=float64
        nm; virtual sites exactly where their definitions put them.
    n_molecules : int
        Water molecules.
    n_ions : int
        Na+ plus Cl- ions (free point masses for the rigid-body integrator).
    """

    model: str
    system: Any
    topology: Any
    positions: NDArray[np.float64]
    n_molecules: int
    n_ions: int

    @property
    def box_vectors(self) -> NDArray[np.float64]:
        """Periodic box vectors as rows (nm), shape (3, 3)."""
        return np.array([v.value_in_unit_system(_md()) for v in self.system.getDefaultPeriodicBoxVectors()])

    def positions_quantity(self) -> Any:
        """The positions as an ``openmm.unit.Quantity`` (nm), what ``Context.setPositions`` takes."""
        import openmm.unit as unit

        return self.positions * unit.nanometer


def _md() -> Any:
    import openmm.unit as unit

    return unit.md_unit_system


def build_water_box(
    model: str = "tip4pew",
    n_molecules: int = 216,
    *,
    ion_pairs: int = 0,
    cutoff: Any = None,
    minimize: bool = True,
    max_iterations: int = 0,
    platform: str = "CPU",
) -> WaterBox:
    """A cubic box of ``n_molecules`` rigid waters of ``model`` (and ``ion_pairs`` Na+/Cl- pairs) with PME.

    Parameters
    ----------
    model : str
        A name of :data:`WATER_MODELS` that :func:`available_water_models` lists.
    n_molecules : int
        Water molecules (at least 8). The box is cut from OpenMM's equilibrated water box at its density.
    ion_pairs : int
        Na+/Cl- pairs replacing waters' places (Modeller's ``ionicStrength`` is not exact in count,
        so the pairs are asked for through ``numAdded`` and a matching ionic strength).
    cutoff : float or Quantity, optional
        Direct-space cutoff (nm); default the smaller of 0.9 nm and 0.49 times the box edge (PME needs
        at most half the edge).
    minimize : bool
        Minimize the energy (``LocalEnergyMinimizer``, tolerance 10 kJ/mol/nm) with rigid water.
    max_iterations : int
        Iterations of the minimizer; 0: until converged (a few hundred iterations remove the close
        contacts already).
    platform : str
        OpenMM platform of the minimization.

    Raises
    ------
    ValueError
        For an unknown or not installed model, fewer than 8 molecules, ions with TIP5P, or a cutoff over half the box.
    """
    import openmm
    import openmm.app as app
    import openmm.unit as unit

    if model not in WATER_MODELS:
        raise ValueError(f"unknown water model {model!r}; choose one of {', '.join(WATER_MODELS)}")
    forcefield_file = _forcefield_file(model)
    if forcefield_file is None:
        raise ValueError(f"this OpenMM does not ship the {model} water model; available: {available_water_models()}")
    n_molecules, ion_pairs = int(n_molecules), int(ion_pairs)
    if n_molecules < 8:
        raise ValueError(f"a water box needs at least 8 molecules, got {n_molecules}")
    if ion_pairs < 0 or (ion_pairs and not forcefield_file.startswith("amber14/")):
        raise ValueError(f"ion_pairs must be >= 0, and {model} has no ion parameters in OpenMM; use ion_pairs=0")
    forcefield = app.ForceField(forcefield_file)
    modeller = app.Modeller(app.Topology(), [])
    total = n_molecules + 2 * ion_pairs
    # OpenMM's boxes hold 33.4 waters/nm^3; the ionic strength gives the pairs within the volume it chooses.
    volume = total / 33.4
    molar = ion_pairs / (volume * 1e-24 * 6.02214076e23) if ion_pairs else 0.0
    modeller.addSolvent(
        forcefield,
        model=WATER_MODELS[model].solvent,
        numAdded=total,
        neutralize=False,
        ionicStrength=molar * unit.molar,
        positiveIon="Na+",
        negativeIon="Cl-",
    )
    edge = min(v[i] for i, v in enumerate(modeller.topology.getPeriodicBoxVectors())).value_in_unit(unit.nanometer)
    cutoff_nm = min(0.9, 0.49 * edge) if cutoff is None else to_md(cutoff, "length", "cutoff")
    if cutoff_nm > 0.5 * edge:
        raise ValueError(
            f"cutoff {cutoff_nm} nm exceeds half the box edge {edge:.3f} nm; add molecules or cut shorter"
        )
    system = forcefield.createSystem(
        modeller.topology, nonbondedMethod=app.PME, nonbondedCutoff=cutoff_nm * unit.nanometer, rigidWater=True
    )
    # One CPU thread: the minimized box is then the same in every process (several threads sum forces in
    # varying order), so fixed-seed runs from it repeat.
    properties = {"Threads": "1"} if platform == "CPU" else {}
    context = openmm.Context(
        system, openmm.VerletIntegrator(1e-3), openmm.Platform.getPlatformByName(platform), properties
    )
    context.setPositions(modeller.positions)
    context.computeVirtualSites()
    if minimize:
        openmm.LocalEnergyMinimizer.minimize(context, 10.0, int(max_iterations))
    context.computeVirtualSites()
    positions = context.getState(getPositions=True).getPositions(asNumpy=True).value_in_unit(unit.nanometer)
    residues = [residue.name for residue in modeller.topology.residues()]
    waters = sum(name == "HOH" for name in residues)
    return WaterBox(model, system, modeller.topology, np.array(positions), waters, len(residues) - waters)
