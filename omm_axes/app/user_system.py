"""A user's own OpenMM System of rigid molecules (or a water box) as a run of ``omm-axes run``.

:func:`load_system_box` reads a System and a State written by ``openmm.XmlSerializer`` (and, for
the trajectory's atom names, a PDB file of the same particles); :func:`water_system_box` builds a
water box with :func:`~omm_axes.models.water.build_water_box`. Either gives a :class:`SystemBox`,
which hands the run engines what they need (:meth:`SystemBox.run_model`): the rigid bodies of the
System (:func:`~omm_axes.openmm.system.bodies_from_system`, virtual sites included), the start,
and the System itself. The forces are the System's, on an OpenMM platform (there is no NumPy
backend for an arbitrary System).

The run's files (energies.csv, trajectory.dcd wrapped molecule by molecule, summary.json) need
each molecule's particles consecutive in the System (in any order within it), as ``Modeller`` and
``ForceField`` make them; a System whose molecules are interleaved is refused with a one-line error.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from omm_axes.app.engines import RunModel
from omm_axes.openmm.system import SystemBodies, bodies_from_system

__all__ = ["SystemBox", "default_method", "load_system_box", "water_system_box"]


@dataclass
class SystemBox:
    """An OpenMM System of rigid molecules with its start, in the shape the runs use.

    Attributes
    ----------
    system : openmm.System
    topology : openmm.app.Topology
    positions, velocities : ndarray, shape=(n_particles, 3), dtype=float64
        nm and nm/ps.
    found : SystemBodies
        Its rigid bodies (free particles as point masses).
    label : str
        What the run is, for the printed report ("system.xml", "tip4pew water").
    """

    system: Any
    topology: Any
    positions: NDArray[np.float64]
    velocities: NDArray[np.float64]
    found: SystemBodies
    label: str

    @property
    def n_molecules(self) -> int:
        """Rigid bodies and free particles."""
        return len(self.found.bodies)

    @property
    def box(self) -> NDArray[np.float64]:
        """Edges of the rectangular periodic box (nm), shape (3,)."""
        vectors = self.system.getDefaultPeriodicBoxVectors()
        return np.array([vectors[i][i].value_in_unit_system(_md()) for i in range(3)])

    def to_topology(self) -> Any:
        return self.topology

    def write_pdb(self, path: Path) -> None:
        import openmm.app as app
        import openmm.unit as unit

        with open(path, "w") as stream:
            app.PDBFile.writeFile(self.topology, self.positions * unit.nanometer, stream)

    def run_model(self) -> RunModel:
        """What the run engines need: bodies in particle order, the start, and the System."""
        return RunModel(
            bodies=self.found.bodies,
            positions=self.positions,
            velocities=self.velocities,
            openmm_system=partial(_system_topology_positions, self),
            write_pdb=self.write_pdb,
            topology=self.to_topology,
            numpy_forces=None,
            angle_error=None,
            constraint_solver="OpenMM's (SETTLE for water, CCMA otherwise)",
            molecule_sizes=self.molecule_sizes,
            flexible_constraints=self.found.n_flexible_constraints,
        )

    @property
    def molecule_sizes(self) -> list[int] | None:
        """Particles per bonded molecule (bonds and constraints joined), for the trajectory's wrapping.

        None where the System has no flexible molecules (the bodies are the molecules) or where a
        bonded molecule's particles are not consecutive.
        """
        if self.found.molecules is None:
            return None
        import openmm
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        system = self.system
        pairs = [system.getConstraintParameters(k)[:2] for k in range(system.getNumConstraints())]
        for force in system.getForces():
            if isinstance(force, openmm.HarmonicBondForce):
                pairs.extend(force.getBondParameters(k)[:2] for k in range(force.getNumBonds()))
        for index in range(system.getNumParticles()):  # a virtual site belongs to its first parent's molecule
            if system.isVirtualSite(index):
                pairs.append((index, system.getVirtualSite(index).getParticle(0)))
        n = system.getNumParticles()
        edges = np.array(pairs, dtype=np.int64).reshape(-1, 2)
        graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
        labels = connected_components(graph, directed=False)[1]
        starts = np.flatnonzero(np.r_[True, labels[1:] != labels[:-1]])
        if len(starts) != labels.max() + 1:
            return None
        return np.diff(np.r_[starts, n]).astype(int).tolist()

    @property
    def default_method(self) -> str:
        """The scheme ``AxisIntegrator`` chooses when its method is left unset (:mod:`omm_axes.openmm.hybrid`)."""
        from omm_axes.openmm.hybrid import bonded_point_particles

        flexible = self.found.n_flexible_constraints or bonded_point_particles(self.system, self.found).size
        return "splitting" if flexible else "paper"


def _system_topology_positions(box: SystemBox) -> tuple[Any, Any, NDArray[np.float64]]:
    return box.system, box.topology, box.positions


def _md() -> Any:
    import openmm.unit as unit

    return unit.md_unit_system


def _generic_topology(system, found: SystemBodies) -> Any:
    """One residue per body, atoms named by particle index; for the trajectory when no PDB is given."""
    import openmm.app as app

    topology = app.Topology()
    chain = topology.addChain()
    start = 0
    for body in found.bodies:
        residue = topology.addResidue("MOL" if body.n_sites > 1 else "ION", chain)
        for site in range(start, start + body.n_sites):
            topology.addAtom(f"X{site % 10000}", None, residue)
        start += body.n_sites
    topology.setPeriodicBoxVectors(_box_vectors(system))
    return topology


def _box_vectors(system) -> Any:
    """The System's default box vectors as the one Quantity a Topology takes."""
    import openmm.unit as unit

    vectors = system.getDefaultPeriodicBoxVectors()
    return unit.Quantity([v.value_in_unit(unit.nanometer) for v in vectors], unit.nanometer)


def _start_velocities(
    system, positions: NDArray, velocities: NDArray | None, temperature: float, seed: int
) -> NDArray:
    """The velocities of the start: the State's, or Maxwell-Boltzmann at ``temperature`` made rigid by OpenMM."""
    if velocities is not None:
        return velocities
    import openmm

    context = openmm.Context(system, openmm.VerletIntegrator(1e-3), openmm.Platform.getPlatformByName("Reference"))
    context.setPositions(positions)
    context.setVelocitiesToTemperature(temperature, seed)
    drawn = context.getState(getVelocities=True).getVelocities(asNumpy=True).value_in_unit_system(_md())
    # OpenMM leaves the drawn velocities with a net momentum, which a CMMotionRemover takes out at
    # OpenMM's first step but this package's integrator conserves: start both from zero momentum.
    masses = np.array([system.getParticleMass(i).value_in_unit_system(_md()) for i in range(system.getNumParticles())])
    drawn = drawn - (masses @ drawn) / masses.sum()
    drawn[masses == 0] = 0.0
    return drawn


def _make_box(system, topology, positions, velocities, temperature, seed, label) -> SystemBox:
    if not system.usesPeriodicBoundaryConditions():
        raise ValueError(f"{label}: the System is not periodic; the run writes a trajectory wrapped into its box")
    found = _in_particle_order(bodies_from_system(system, positions), label)
    velocities = _start_velocities(system, positions, velocities, temperature, seed)
    return SystemBox(system, topology, np.asarray(positions, dtype=float), np.asarray(velocities), found, label)


def _in_particle_order(found: SystemBodies, label: str) -> SystemBodies:
    """The bodies with their sites in particle order (a virtual site between its parents, CO2's carbon).

    Raises ValueError where a molecule's particles are not consecutive in the System.
    """
    if found.identity_order:
        return found
    bodies, start = [], 0
    for body in found.bodies:
        block = found.order[start : start + body.n_sites]
        if not np.array_equal(np.sort(block), np.arange(start, start + body.n_sites)):
            raise ValueError(
                f"{label}: the particles of each molecule must be consecutive (molecule of particles "
                f"{sorted(block.tolist())[:6]} is not); reorder the System, e.g. build it with Modeller"
            )
        permutation = np.argsort(block)
        arrays = (body.masses[permutation], body.body_coordinates[permutation])
        for array in arrays:
            array.setflags(write=False)
        bodies.append(replace(body, masses=arrays[0], body_coordinates=arrays[1]))
        start += body.n_sites
    return replace(found, bodies=bodies, order=np.arange(found.n_particles, dtype=np.int64))


def load_system_box(
    system_path: str | Path,
    state_path: str | Path,
    pdb_path: str | Path | None = None,
    temperature: float = 300.0,
    seed: int = 0,
) -> SystemBox:
    """A System and State written by ``XmlSerializer`` (and a PDB for atom names) as a run.

    The State gives the positions and box vectors, and the velocities if it holds them; otherwise
    they are drawn at ``temperature`` with ``seed`` (OpenMM's ``setVelocitiesToTemperature``).

    Raises
    ------
    ValueError
        For unreadable files, a PDB or State whose particle count differs from the System's, a
        non-periodic System, interleaved molecules, and whatever :func:`bodies_from_system` refuses.
    """
    import openmm
    import openmm.app as app

    system = _deserialize(system_path, openmm.System, "--system")
    state = _deserialize(state_path, openmm.State, "--state")
    n = system.getNumParticles()
    positions = state.getPositions(asNumpy=True).value_in_unit_system(_md())
    if len(positions) != n:
        raise ValueError(f"--state {state_path} has {len(positions)} particles but the System has {n}")
    system.setDefaultPeriodicBoxVectors(*state.getPeriodicBoxVectors())
    try:
        velocities = state.getVelocities(asNumpy=True).value_in_unit_system(_md())
    except openmm.OpenMMException:
        velocities = None
    if pdb_path is not None:
        topology = app.PDBFile(str(pdb_path)).topology
        if topology.getNumAtoms() != n:
            raise ValueError(f"--pdb {pdb_path} has {topology.getNumAtoms()} atoms but the System has {n} particles")
        topology.setPeriodicBoxVectors(_box_vectors(system))
    else:
        topology = None
    box = _make_box(system, topology, positions, velocities, temperature, seed, Path(system_path).name)
    if box.topology is None:
        box.topology = _generic_topology(system, box.found)
    return box


def default_method(system_path: str | Path, state_path: str | Path) -> str:
    """The scheme of an NVE run of this System when none is asked for: AxisIntegrator's default for it."""
    return load_system_box(system_path, state_path).default_method


def _deserialize(path: str | Path, kind: type, flag: str) -> Any:
    import openmm

    try:
        text = Path(path).read_text()
    except OSError as error:
        raise ValueError(f"{flag} {path}: {error.strerror or error}") from None
    try:
        value = openmm.XmlSerializer.deserialize(text)
    except Exception as error:  # OpenMM raises its own exception or a parse error
        raise ValueError(f"{flag} {path}: not an OpenMM XML file ({' '.join(str(error).split())})") from None
    if not isinstance(value, kind):
        raise ValueError(f"{flag} {path} holds a {type(value).__name__}, not a {kind.__name__}")
    return value


def water_system_box(
    model: str, n_molecules: int, ion_pairs: int = 0, temperature: float = 300.0, seed: int = 0
) -> SystemBox:
    """A minimized water box of :func:`~omm_axes.models.water.build_water_box` as a run, started at ``temperature``."""
    from omm_axes.models.water import build_water_box

    water = build_water_box(model, n_molecules, ion_pairs=ion_pairs, platform="CPU")
    label = f"{model} water, {water.n_molecules} molecules" + (f", {water.n_ions} ions" if water.n_ions else "")
    return _make_box(water.system, water.topology, water.positions, None, temperature, seed, label)
