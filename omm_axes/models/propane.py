"""The three-centre Lennard-Jones propane model of Perram & Petersen and its BCC starting box.

The paper's numerical example (section 5) simulates 2 and 16 rigid propane molecules, each three
Lennard-Jones sites (CH3-CH2-CH3) held at fixed bond lengths, started from a BCC lattice at the number
density of Table 1.  This module provides

* :class:`PropaneModel`, the Table 1 parameters (every value can be changed);
* :func:`build_propane`, a BCC box of ``2 * cells**3`` randomly oriented rigid molecules with
  Maxwell-Boltzmann rigid-body velocities at an exact instantaneous temperature;
* :meth:`PropaneBox.to_openmm`, the matching ``openmm.System``, ``openmm.app.Topology`` and positions,
  and :meth:`PropaneBox.write_pdb`.

Everything is plain float64 NumPy in MD units (nm, ps, dalton, kJ/mol, K); OpenMM is imported only
inside the methods that build OpenMM objects.

References
----------
.. [1] J. W. Perram and H. G. Petersen, "New rigid body equations of motion for molecular dynamics",
   Molecular Simulation (1988), section 5 and Table 1.
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass, field, fields
from os import PathLike
from typing import TYPE_CHECKING, Any, cast

import numpy as np
from numpy.typing import NDArray

from omm_axes.core.rigidbody import RigidBody
from omm_axes.forces import LennardJonesForces
from omm_axes.units import BOLTZMANN, to_md, to_md_array

if TYPE_CHECKING:
    import openmm
    import openmm.app
    import openmm.unit

__all__ = [
    "DEFAULT_TEMPERATURE",
    "PAPER_TABLES",
    "SITE_NAMES",
    "RESIDUE_NAME",
    "PropaneModel",
    "PropaneBox",
    "build_propane",
]

#: Starting temperature in K.  The paper states none; 300 K is a conventional room-temperature choice.
DEFAULT_TEMPERATURE = 300.0
#: The published results of [1]_ for this model (section 5, Tables 2 and 3), by table number.  Protocol:
#: BCC start, Table 1 parameters, RK5 steps of ``start_timestep_fs`` for the start, then the
#: seventh-order predictor-corrector at ``timestep_fs``, NVE.  ``energy_variation_percent`` is the
#: paper's "percentage variation in energy" over the run, ``max_scalar_product_deviation`` the
#: largest |u_i.u_j - delta_ij| it reports; ``molecules`` and ``steps`` are the size and length of the run.
PAPER_TABLES = {
    2: {
        "molecules": 2,
        "steps": 3000,
        "timestep_fs": 2.1,
        "start_timestep_fs": 0.52,
        "energy_variation_percent": 3e-8,
        "max_scalar_product_deviation": 1e-14,
    },
    3: {
        "molecules": 16,
        "steps": 1000,
        "timestep_fs": 2.1,
        "start_timestep_fs": 0.52,
        "energy_variation_percent": 1e-8,
        "max_scalar_product_deviation": 1e-13,
    },
}
#: Atom names of the three sites of one molecule, in site order (C1 = CH3, C2 = CH2, C3 = CH3).
SITE_NAMES = ("C1", "C2", "C3")
#: Residue name of one propane molecule in the Topology and PDB output.
RESIDUE_NAME = "PRP"

# Offsets (in units of the lattice constant) of the two BCC sites of a cubic cell.  A quarter cell
# shift keeps every centre of mass, and with Table 1 every site, strictly inside [0, L).
_BCC_OFFSETS = np.array([[0.25, 0.25, 0.25], [0.75, 0.75, 0.75]])
_SITES_PER_MOLECULE = 3
# Site pairs of one molecule that are excluded from the Lennard-Jones sum and constrained in OpenMM.
_INTRAMOLECULAR_PAIRS = ((0, 1), (1, 2), (0, 2))
# Physical dimension of each PropaneModel field, for unit conversion.
_MODEL_KINDS = {
    "epsilon_over_kb": "temperature",
    "sigma": "length",
    "bond_length": "length",
    "bond_angle": "angle",
    "number_density": "density",
    "mass_ch3": "mass",
    "mass_ch2": "mass",
    "outer_bond_length": "length",
}


@dataclass(frozen=True)
class PropaneModel:
    """Parameters of the rigid three-centre Lennard-Jones propane model (Table 1 of [1]_).

    Every field accepts a plain number in MD units or an ``openmm.unit`` quantity; values are stored as
    floats in MD units.

    Parameters
    ----------
    epsilon_over_kb : float or Quantity, default 62.0
        Lennard-Jones well depth divided by Boltzmann's constant, K (Table 1).
    sigma : float or Quantity, default 0.392
        Lennard-Jones diameter, nm (Table 1).  The same for CH3 and CH2 sites.
    bond_length : float or Quantity, default 0.153
        C-C bond length, nm (Table 1).
    bond_angle : float or Quantity, default 109.47
        C1-C2-C3 angle, degrees.  **Not given in the paper**; the tetrahedral angle is used as the
        default.  Must lie strictly between 0 and 180 (the molecule is a non-linear rigid body).
    number_density : float or Quantity, default 2.5
        Molecules per nm^3 (Table 1).
    mass_ch3 : float or Quantity, default 15.035
        Mass of a CH3 united atom (sites C1 and C3), dalton.  The paper gives no masses; these are the
        standard united-atom values.
    mass_ch2 : float or Quantity, default 14.027
        Mass of the CH2 united atom (site C2), dalton.
    outer_bond_length : float or Quantity, optional
        The C2-C3 bond, nm; equal to ``bond_length`` by default (then OpenMM treats each molecule
        with SETTLE). A different value makes the triangle one that SETTLE does not take, so OpenMM
        uses CCMA: the way to compare against both of its solvers.

    Raises
    ------
    ValueError
        If a value is not a finite positive number or the bond angle is outside (0, 180) degrees.

    References
    ----------
    .. [1] J. W. Perram and H. G. Petersen, Molecular Simulation (1988), Table 1.
    """

    epsilon_over_kb: float = 62.0
    sigma: float = 0.392
    bond_length: float = 0.153
    bond_angle: float = 109.47
    number_density: float = 2.5
    mass_ch3: float = 15.035
    mass_ch2: float = 14.027
    outer_bond_length: float | None = None

    def __post_init__(self) -> None:
        for item in fields(self):
            if item.name == "outer_bond_length" and self.outer_bond_length is None:
                object.__setattr__(self, item.name, to_md(self.bond_length, "length", "PropaneModel.bond_length"))
                continue
            value = to_md(getattr(self, item.name), _MODEL_KINDS[item.name], f"PropaneModel.{item.name}")
            if item.name == "bond_angle" and not 0.0 < value < 180.0:
                raise ValueError(f"PropaneModel.bond_angle must lie strictly between 0 and 180 degrees, got {value}")
            if value <= 0.0:
                raise ValueError(f"PropaneModel.{item.name} must be positive, got {value}")
            object.__setattr__(self, item.name, value)

    @property
    def epsilon(self) -> float:
        """Lennard-Jones well depth ``BOLTZMANN * epsilon_over_kb``, kJ/mol."""
        return BOLTZMANN * self.epsilon_over_kb

    @property
    def molecule_mass(self) -> float:
        """Total mass of one molecule, dalton."""
        return float(self.site_masses().sum())

    def site_masses(self) -> NDArray[np.float64]:
        """Masses of the sites C1 (CH3), C2 (CH2), C3 (CH3).

        Returns
        -------
        ndarray, shape=(3,), dtype=float64
            Dalton.
        """
        return np.array([self.mass_ch3, self.mass_ch2, self.mass_ch3])

    def site_geometry(self) -> NDArray[np.float64]:
        """Reference site positions of one molecule in its centre-of-mass principal-axis frame.

        C2 is the apex; x points from C1 to C3, y along the bisector of the bond angle towards C2 and
        z is normal to the molecular plane.  Because C1 and C3 have equal masses these axes are the
        principal axes of inertia and the centre of mass is at the origin.

        Returns
        -------
        ndarray, shape=(3, 3), dtype=float64
            Rows are the sites C1, C2, C3; nm.
        """
        if self.outer_bond_length != self.bond_length:
            return self._asymmetric_geometry()
        half_angle = math.radians(self.bond_angle) / 2.0
        half_span = self.bond_length * math.sin(half_angle)
        height = self.bond_length * math.cos(half_angle)
        # Centre of mass on the bisector: 2 m3 y_end + m2 (y_end + height) = 0.
        y_end = -self.mass_ch2 * height / (2.0 * self.mass_ch3 + self.mass_ch2)
        return np.array(
            [
                [-half_span, y_end, 0.0],
                [0.0, y_end + height, 0.0],
                [half_span, y_end, 0.0],
            ]
        )

    def _asymmetric_geometry(self) -> NDArray[np.float64]:
        """Unequal bonds: the triangle in its centre-of-mass principal frame (x roughly C1 -> C3, z normal)."""
        half_angle = math.radians(self.bond_angle) / 2.0
        # __post_init__ replaces a None outer_bond_length with bond_length, so it is a float here.
        outer_bond_length = cast(float, self.outer_bond_length)
        sites = np.array(
            [
                [-self.bond_length * math.sin(half_angle), -self.bond_length * math.cos(half_angle), 0.0],
                [0.0, 0.0, 0.0],
                [outer_bond_length * math.sin(half_angle), -outer_bond_length * math.cos(half_angle), 0.0],
            ]
        )
        masses = self.site_masses()
        sites -= masses @ sites / masses.sum()
        _, vectors = np.linalg.eigh(_inertia_tensor(masses, sites)[:2, :2])
        x_axis = vectors[:, np.argmax(np.abs(vectors.T @ (sites[2, :2] - sites[0, :2])))]
        x_axis *= np.sign(x_axis @ (sites[2, :2] - sites[0, :2]))
        frame = np.array([[x_axis[0], x_axis[1], 0.0], [-x_axis[1], x_axis[0], 0.0], [0.0, 0.0, 1.0]])
        return sites @ frame.T

    def site_distances(self) -> NDArray[np.float64]:
        """Distances C1-C2, C2-C3 and C1-C3 of the rigid molecule (law of cosines for C1-C3).

        Returns
        -------
        ndarray, shape=(3,), dtype=float64
            nm, in the pair order C1-C2, C2-C3, C1-C3.
        """
        geometry = self.site_geometry()
        return np.array([np.linalg.norm(geometry[i] - geometry[j]) for i, j in _INTRAMOLECULAR_PAIRS])

    def principal_moments(self) -> NDArray[np.float64]:
        """Principal moments of inertia along the x, y, z axes of :meth:`site_geometry`.

        Returns
        -------
        ndarray, shape=(3,), dtype=float64
            dalton nm^2; all positive for a non-linear molecule.
        """
        inertia = _inertia_tensor(self.site_masses(), self.site_geometry())
        return np.diag(inertia).copy()


@dataclass
class PropaneBox:
    """A periodic cubic box of rigid propane molecules (positions and velocities of all sites).

    Sites are stored molecule-major: site ``3*m + 0`` is C1 of molecule ``m``, ``3*m + 1`` its C2 and
    ``3*m + 2`` its C3.  Molecules are kept whole (site positions are not wrapped into the box).

    Parameters
    ----------
    model : PropaneModel
        The molecular model.
    n_molecules : int
        Number of molecules N.
    box : ndarray, shape=(3,), dtype=float64
        Edge lengths of the orthorhombic (here cubic) box, nm.
    masses : ndarray, shape=(3*N,), dtype=float64
        Site masses, dalton.
    positions : ndarray, shape=(3*N, 3), dtype=float64
        Site positions, nm.
    velocities : ndarray, shape=(3*N, 3), dtype=float64
        Site velocities, nm/ps; rigid-body velocities ``v_i = V + omega x (r_i - R)``.
    molecule_index : ndarray, shape=(3*N,), dtype=int64
        Molecule of each site.
    temperature : float
        Target temperature the velocities were drawn at, K.
    seed : int or None
        Seed of ``numpy.random.default_rng`` used to build the box.
    """

    model: PropaneModel
    n_molecules: int
    box: NDArray[np.float64]
    masses: NDArray[np.float64]
    positions: NDArray[np.float64]
    velocities: NDArray[np.float64]
    molecule_index: NDArray[np.int64]
    temperature: float = DEFAULT_TEMPERATURE
    seed: int | None = field(default=None)

    def __post_init__(self) -> None:
        self.n_molecules = operator.index(self.n_molecules)
        n_sites = _SITES_PER_MOLECULE * self.n_molecules
        self.box = to_md_array(self.box, "length", "box")
        self.masses = to_md_array(self.masses, "mass", "masses")
        self.positions = to_md_array(self.positions, "length", "positions")
        self.velocities = to_md_array(self.velocities, "velocity", "velocities")
        self.temperature = to_md(self.temperature, "temperature", "temperature")
        self.molecule_index = np.asarray(self.molecule_index, dtype=np.int64)
        expected = {
            "box": (self.box, (3,)),
            "masses": (self.masses, (n_sites,)),
            "positions": (self.positions, (n_sites, 3)),
            "velocities": (self.velocities, (n_sites, 3)),
            "molecule_index": (self.molecule_index, (n_sites,)),
        }
        for name, (array, shape) in expected.items():
            if array.shape != shape:
                raise ValueError(f"PropaneBox.{name} must have shape {shape} for {self.n_molecules} molecules")

    @property
    def n_sites(self) -> int:
        """Number of Lennard-Jones sites, ``3 * n_molecules``."""
        return _SITES_PER_MOLECULE * self.n_molecules

    @property
    def sigma(self) -> NDArray[np.float64]:
        """Per-site Lennard-Jones sigma, shape=(n_sites,), dtype=float64, nm."""
        return np.full(self.n_sites, self.model.sigma)

    @property
    def epsilon(self) -> NDArray[np.float64]:
        """Per-site Lennard-Jones epsilon, shape=(n_sites,), dtype=float64, kJ/mol."""
        return np.full(self.n_sites, self.model.epsilon)

    @property
    def box_vectors(self) -> NDArray[np.float64]:
        """Periodic box vectors as rows, shape=(3, 3), dtype=float64, nm."""
        return np.diag(self.box)

    @property
    def volume(self) -> float:
        """Box volume, nm^3."""
        return float(np.prod(self.box))

    def molecule_slice(self, molecule: int) -> slice:
        """The slice of the site arrays that holds molecule ``molecule``."""
        start = _SITES_PER_MOLECULE * operator.index(molecule)
        return slice(start, start + _SITES_PER_MOLECULE)

    def by_molecule(self, site_array: NDArray) -> NDArray:
        """View a per-site array molecule by molecule.

        Parameters
        ----------
        site_array : ndarray, shape=(n_sites, ...)
            For example :attr:`positions` or :attr:`masses`.

        Returns
        -------
        ndarray, shape=(n_molecules, 3, ...)
            A reshaped view (no copy) when possible.
        """
        site_array = np.asarray(site_array)
        return site_array.reshape((self.n_molecules, _SITES_PER_MOLECULE) + site_array.shape[1:])

    def centres_of_mass(self) -> NDArray[np.float64]:
        """Centre of mass of each molecule, shape=(n_molecules, 3), dtype=float64, nm."""
        masses = self.by_molecule(self.masses)
        return np.einsum("ms,msk->mk", masses, self.by_molecule(self.positions)) / masses.sum(axis=1)[:, None]

    def degrees_of_freedom(self) -> int:
        """Degrees of freedom: 6 per non-linear rigid molecule minus 3 for the zero total momentum.

        :class:`PropaneModel` requires a bond angle below 180 degrees, so every molecule is a non-linear
        rigid body with 3 translational and 3 rotational degrees of freedom.
        """
        return 6 * self.n_molecules - 3

    def kinetic_energy(self) -> float:
        """Total kinetic energy ``sum_i m_i v_i^2 / 2`` of the sites, kJ/mol."""
        return 0.5 * float(np.einsum("i,ik,ik->", self.masses, self.velocities, self.velocities))

    def instantaneous_temperature(self) -> float:
        """Instantaneous temperature ``2 KE / (dof k_B)`` from the site velocities, K."""
        return 2.0 * self.kinetic_energy() / (self.degrees_of_freedom() * BOLTZMANN)

    def rigid_bodies(self) -> list[RigidBody]:
        """One :class:`~omm_axes.core.rigidbody.RigidBody` per molecule, in site order, for :class:`AxisDynamics`.

        All molecules share the model's geometry, so one body object serves them all; start the
        dynamics from this box with ``dynamics.set_site_state(box.positions, box.velocities)``.
        """
        body = RigidBody.from_sites(self.model.site_masses(), self.model.site_geometry(), _INTRAMOLECULAR_PAIRS)
        return [body] * self.n_molecules

    def lennard_jones(self, cutoff: Any = 0.9, switch_distance: Any = None, *, image_sum: bool = False):
        """The NumPy :class:`~omm_axes.forces.LennardJonesForces` of this box (intramolecular pairs excluded).

        With the same ``cutoff`` and ``switch_distance`` it computes what :meth:`to_openmm`'s
        NonbondedForce computes; ``image_sum=True`` sums over all periodic images, for cutoffs beyond
        half the box (the paper's "truly periodic" boundary conditions).
        """
        return LennardJonesForces(
            self.sigma,
            self.epsilon,
            self.box,
            cutoff,
            molecule_index=self.molecule_index,
            switch_distance=switch_distance,
            image_sum=image_sum,
        )

    def to_topology(self) -> openmm.app.Topology:
        """An OpenMM Topology: one chain, one residue ``PRP`` per molecule with atoms C1 C2 C3.

        Each residue has the bonds C1-C2 and C2-C3 and all atoms are carbon; the periodic box vectors
        are set.
        """
        import openmm.app as app
        import openmm.unit as unit
        from openmm import Vec3

        topology = app.Topology()
        chain = topology.addChain()
        carbon = app.element.carbon
        for _ in range(self.n_molecules):
            residue = topology.addResidue(RESIDUE_NAME, chain)
            atoms = [topology.addAtom(name, carbon, residue) for name in SITE_NAMES]
            topology.addBond(atoms[0], atoms[1])
            topology.addBond(atoms[1], atoms[2])
        topology.setPeriodicBoxVectors([Vec3(*row) for row in self.box_vectors] * unit.nanometer)
        return topology

    def positions_quantity(self) -> openmm.unit.Quantity:
        """Site positions as a Quantity (list of ``Vec3``) in nm, ready for ``Context.setPositions``."""
        return _vec3_quantity(self.positions, "nanometer")

    def velocities_quantity(self) -> openmm.unit.Quantity:
        """Site velocities as a Quantity (list of ``Vec3``) in nm/ps, ready for ``Context.setVelocities``."""
        return _vec3_quantity(self.velocities, "nanometer/picosecond")

    def to_openmm(
        self,
        cutoff: float | openmm.unit.Quantity = 0.9,
        switch_distance: float | openmm.unit.Quantity | None = None,
        *,
        constraints: bool = True,
    ) -> tuple[openmm.System, openmm.app.Topology, openmm.unit.Quantity]:
        """Build the OpenMM System, Topology and positions of this box.

        The System has one particle per site and a ``NonbondedForce`` with ``CutoffPeriodic``, zero
        charges and the model's sigma and epsilon, and no long-range dispersion correction (the paper
        uses none, and the project's NumPy backend compares against this force).  The three
        intramolecular pairs C1-C2, C2-C3, C1-C3 of each molecule are excluded (exceptions with zero
        charge product and zero epsilon).  Without a switching function OpenMM truncates the
        Lennard-Jones potential at the cutoff without shifting it.

        Parameters
        ----------
        cutoff : float or Quantity, default 0.9
            Lennard-Jones cutoff, nm.  Must not exceed half the box edge (OpenMM's minimum-image
            requirement); the 2-molecule box (``cells=1``, L = 0.928 nm) needs a cutoff of at most 0.464 nm.
        switch_distance : float or Quantity or None, default None
            If given, OpenMM's switching function is used from this distance to the cutoff, nm; must lie
            in (0, cutoff).
        constraints : bool, default True
            Add distance constraints C1-C2, C2-C3 and C1-C3 for each molecule at the model's distances,
            so that OpenMM's own integrators keep the molecules rigid.  Because two of the three
            constraint lengths are equal OpenMM treats each triangle with SETTLE (which also needs the
            equal end masses that C1 and C3 have), not with CCMA.

        Returns
        -------
        system : openmm.System
        topology : openmm.app.Topology
            See :meth:`to_topology`.
        positions : openmm.unit.Quantity
            List of ``Vec3`` in nm, shape (n_sites, 3).

        Raises
        ------
        ValueError
            If the cutoff exceeds half the box edge or the switching distance is outside (0, cutoff).
        """
        cutoff = to_md(cutoff, "length", "cutoff")
        half_edge = 0.5 * float(self.box.min())
        if cutoff <= 0.0:
            raise ValueError(f"cutoff must be positive, got {cutoff} nm")
        if cutoff > half_edge:
            raise ValueError(
                f"cutoff {cutoff:.3f} nm exceeds half the box edge ({half_edge:.3f} nm) of this "
                f"{self.n_molecules}-molecule box; use a cutoff of at most {half_edge:.3f} nm or build a "
                "larger box with more cells"
            )
        if switch_distance is not None:
            switch_distance = to_md(switch_distance, "length", "switch_distance")
            if not 0.0 < switch_distance < cutoff:
                raise ValueError(
                    f"switch_distance must lie in (0, cutoff) = (0, {cutoff:.3f}) nm, got {switch_distance:.3f} nm"
                )

        import openmm
        import openmm.unit as unit

        system = openmm.System()
        system.setDefaultPeriodicBoxVectors(*[openmm.Vec3(*row) * unit.nanometer for row in self.box_vectors])
        for mass in self.masses:
            system.addParticle(float(mass))

        nonbonded = openmm.NonbondedForce()
        nonbonded.setNonbondedMethod(openmm.NonbondedForce.CutoffPeriodic)
        nonbonded.setCutoffDistance(cutoff)
        nonbonded.setUseDispersionCorrection(False)
        if switch_distance is None:
            nonbonded.setUseSwitchingFunction(False)
        else:
            nonbonded.setUseSwitchingFunction(True)
            nonbonded.setSwitchingDistance(switch_distance)
        for sigma, epsilon in zip(self.sigma, self.epsilon, strict=True):
            nonbonded.addParticle(0.0, float(sigma), float(epsilon))
        distances = self.model.site_distances()
        for molecule in range(self.n_molecules):
            first = _SITES_PER_MOLECULE * molecule
            for (i, j), distance in zip(_INTRAMOLECULAR_PAIRS, distances, strict=True):
                nonbonded.addException(first + i, first + j, 0.0, self.model.sigma, 0.0)
                if constraints:
                    system.addConstraint(first + i, first + j, float(distance))
        system.addForce(nonbonded)
        return system, self.to_topology(), self.positions_quantity()

    def write_pdb(self, path: str | PathLike[str]) -> None:
        """Write the box as a PDB file (with a CRYST1 record for the box) via ``openmm.app.PDBFile``.

        Parameters
        ----------
        path : str or path-like
            Output file.  Coordinates are written with PDB precision (0.001 Angstrom).
        """
        import openmm.app as app

        with open(path, "w") as handle:
            app.PDBFile.writeFile(self.to_topology(), self.positions_quantity(), handle)


def build_propane(
    cells: int = 2,
    temperature: float | openmm.unit.Quantity = DEFAULT_TEMPERATURE,
    *,
    seed: int | None = 0,
    model: PropaneModel | None = None,
) -> PropaneBox:
    """A BCC box of randomly oriented rigid propane molecules with Maxwell-Boltzmann velocities.

    The box holds ``N = 2 * cells**3`` molecules (``cells=1`` is the paper's 2-molecule system,
    ``cells=2`` its 16-molecule system) in a cube of edge ``L = (N / number_density)**(1/3)``.  Centres
    of mass sit exactly on the BCC sites ``(i, j, k) a`` and ``(i + 1/2, j + 1/2, k + 1/2) a`` with
    ``a = L / cells``, all shifted by ``a/4`` so that nothing lies on a box face.  Orientations are
    uniform over SO(3) (normalised Gaussian quaternions).

    Velocities are rigid-body velocities ``v_i = V + omega x (r_i - R)``: the centre-of-mass velocity
    components are drawn from N(0, kT/M) and the angular velocity components along the principal axes
    from N(0, kT/I_k).  The total linear momentum is then removed and all velocities are scaled by one
    common factor so that :meth:`PropaneBox.instantaneous_temperature` (with ``6N - 3`` degrees of
    freedom) equals ``temperature`` exactly.  ``temperature=0`` gives zero velocities.

    Parameters
    ----------
    cells : int, default 2
        Number of cubic BCC cells along each edge, at least 1.
    temperature : float or Quantity, default DEFAULT_TEMPERATURE
        Temperature of the velocities, K; finite and non-negative.
    seed : int or None, default 0
        Seed for ``numpy.random.default_rng``; the same seed gives the identical box.
    model : PropaneModel, optional
        Molecular model; Table 1 of the paper by default.

    Returns
    -------
    PropaneBox

    Raises
    ------
    ValueError
        If ``cells`` is not an integer >= 1 or ``temperature`` is negative or not finite.

    References
    ----------
    .. [1] J. W. Perram and H. G. Petersen, Molecular Simulation (1988), section 5.

    Examples
    --------
    >>> box = build_propane(cells=1, temperature=300.0, seed=1)
    >>> box.n_molecules, round(float(box.box[0]), 3)
    (2, 0.928)
    """
    if isinstance(cells, bool):
        raise ValueError(f"cells must be an integer >= 1, got {cells!r}")
    try:
        cells = operator.index(cells)
    except TypeError:
        raise ValueError(f"cells must be an integer >= 1, got {cells!r}") from None
    if cells < 1:
        raise ValueError(f"cells must be an integer >= 1, got {cells}")
    temperature = to_md(temperature, "temperature", "temperature")
    if temperature < 0.0:
        raise ValueError(f"temperature must be non-negative, got {temperature} K")
    model = PropaneModel() if model is None else model
    if not isinstance(model, PropaneModel):
        raise ValueError(f"model must be a PropaneModel, got {type(model).__name__}")
    rng = np.random.default_rng(seed)

    n_molecules = 2 * cells**3
    edge = (n_molecules / model.number_density) ** (1.0 / 3.0)
    lattice_constant = edge / cells
    cell_origins = np.stack(np.meshgrid(*(np.arange(cells),) * 3, indexing="ij"), axis=-1).reshape(-1, 1, 3)
    centres = ((cell_origins + _BCC_OFFSETS) * lattice_constant).reshape(n_molecules, 3)

    site_masses = model.site_masses()
    molecule_mass = float(site_masses.sum())
    body = model.site_geometry()
    moments = model.principal_moments()
    rotations = _quaternion_to_matrix(rng.standard_normal((n_molecules, 4)))
    relative = np.einsum("mij,sj->msi", rotations, body)

    kt = BOLTZMANN * temperature
    centre_velocities = rng.standard_normal((n_molecules, 3)) * math.sqrt(kt / molecule_mass)
    body_angular_velocities = rng.standard_normal((n_molecules, 3)) * np.sqrt(kt / moments)
    angular_velocities = np.einsum("mij,mj->mi", rotations, body_angular_velocities)
    site_velocities = centre_velocities[:, None, :] + np.cross(angular_velocities[:, None, :], relative)

    masses = np.tile(site_masses, n_molecules)
    velocities = site_velocities.reshape(-1, 3)
    # A uniform shift keeps the velocities rigid; the common scale factor keeps them rigid too.
    velocities -= (masses @ velocities) / masses.sum()

    box = PropaneBox(
        model=model,
        n_molecules=n_molecules,
        box=np.full(3, edge),
        masses=masses,
        positions=(centres[:, None, :] + relative).reshape(-1, 3),
        velocities=velocities,
        molecule_index=np.repeat(np.arange(n_molecules, dtype=np.int64), _SITES_PER_MOLECULE),
        temperature=temperature,
        seed=seed,
    )
    drawn_temperature = box.instantaneous_temperature()
    if drawn_temperature > 0.0:
        box.velocities *= math.sqrt(temperature / drawn_temperature)
    else:
        box.velocities[:] = 0.0
    return box


def _inertia_tensor(masses: NDArray[np.float64], relative: NDArray[np.float64]) -> NDArray[np.float64]:
    """Inertia tensor ``sum_i m_i (|d_i|^2 1 - d_i d_i^T)`` about the origin, shape=(3, 3), dalton nm^2."""
    squared = np.einsum("i,ik,ik->", masses, relative, relative)
    return squared * np.eye(3) - np.einsum("i,ij,ik->jk", masses, relative, relative)


def _quaternion_to_matrix(quaternions: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation matrices of (not necessarily normalised) quaternions ``(w, x, y, z)``.

    Normalised standard-normal quaternions are uniform on the 3-sphere, hence the rotations are uniform
    (Haar) on SO(3).

    Parameters
    ----------
    quaternions : ndarray, shape=(n, 4), dtype=float64

    Returns
    -------
    ndarray, shape=(n, 3, 3), dtype=float64
        ``matrix @ body_vector`` gives the lab-frame vector.
    """
    q = quaternions / np.linalg.norm(quaternions, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
        ],
        axis=1,
    )


def _vec3_quantity(array: NDArray[np.float64], unit_name: str) -> openmm.unit.Quantity:
    """An (n, 3) array as a Quantity wrapping a list of ``Vec3``."""
    import openmm.unit as unit
    from openmm import Vec3

    units = {"nanometer": unit.nanometer, "nanometer/picosecond": unit.nanometer / unit.picosecond}
    return unit.Quantity([Vec3(*map(float, row)) for row in np.asarray(array)], units[unit_name])
