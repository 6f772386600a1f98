"""Analysis of rigid-molecule trajectories as ``compute_*`` functions over :class:`mdtraj.Trajectory`.

Every function takes a trajectory in mdtraj's units (nm, ps) and returns plain float64 NumPy arrays,
mostly one value per frame, in the style of :mod:`mdtraj`.  They answer three kinds of question:

* **How rigid are the stored molecules?**  :func:`compute_geometry_deviation` (all intramolecular
  distances), :func:`compute_bond_length_deviation` and :func:`compute_angle_deviation` (the bonds of
  the topology and the angles they form, for comparison with OpenMM's constraint solvers),
  :func:`compute_rigid_fit_residual` (how far the sites are from the best rigid placement of the
  reference body) and :func:`compute_axis_orthonormality` (how far the principal axes that the sites
  imply are from an orthonormal set).
* **How do the molecules rotate?**  :func:`compute_principal_axes` (the u_k of every molecule with a
  sign convention that is continuous in time) and :func:`compute_orientational_autocorrelation`.
* **Structure and transport**: :func:`compute_site_rdf`, :func:`compute_msd` and
  :func:`compute_diffusion_coefficient`, with :func:`finite_size_corrected_diffusion` for the
  periodic box's hydrodynamic self-interaction (Yeh & Hummer).
* **Which temperature do the configurations have?** :func:`compute_configurational_temperature`
  (forces and torques with finite-difference Laplacians) and :func:`configurational_temperatures`,
  an independent check of a thermostat's kinetic temperature.

The functions live in one module per concern: :mod:`~omm_axes.analysis.rigidity` (geometry, bonds,
angles, principal axes, rigid fits), :mod:`~omm_axes.analysis.orientation`,
:mod:`~omm_axes.analysis.transport`, :mod:`~omm_axes.analysis.structure` and
:mod:`~omm_axes.analysis.temperature`; all are importable from
here.

Molecules
---------
By default every residue of the topology is one rigid molecule (for :mod:`omm_axes.models.propane` boxes a
residue ``PRP`` with atoms C1 C2 C3); pass ``molecules=`` (a list of atom-index arrays) to choose them
yourself.  Site masses come from the topology's elements (mdtraj element masses, 12.011 for every
carbon); for the united-atom propane model pass ``masses=`` -- either one value per atom or, when all
molecules have the same number of atoms, one value per molecule site, e.g. ``[15.035, 14.027, 15.035]``.

Periodic boxes
--------------
OpenMM's ``DCDReporter`` wraps positions into the box by default for periodic systems (it moves whole
molecules, but only molecules that OpenMM knows from constraints and bonded forces; without
constraints every site is wrapped on its own and molecules can come apart).  Whenever the trajectory
carries a unit cell, the functions here therefore rebuild each molecule from the minimum-image vectors
of its atoms to its first atom, and :func:`compute_msd` unwraps the centres of mass from minimum-image
increments between consecutive frames.  Both assume what is true of any sensible trajectory: molecules
are smaller than half the box, and no centre moves half a box between two stored frames.

Time
----
Lags are in ps from ``traj.time``.  A DCD loaded by mdtraj has ``time = 0, 1, 2, ...`` (frame numbers,
not picoseconds), so pass ``timestep=`` (ps between stored frames) for DCD trajectories.

References
----------
.. [1] J. W. Perram and H. G. Petersen, "New rigid body equations of motion for molecular dynamics",
   Molecular Simulation (1988), eqs. (2.10), (2.14)-(2.15).
.. [2] W. Kabsch, Acta Crystallographica A 32, 922 (1976): the least-squares rotation.
.. [3] M. P. Allen and D. J. Tildesley, *Computer Simulation of Liquids*, 2nd ed. (2017), sections 2.7
   and 8.1: time correlation functions, g(r), block averages and the Einstein relation.
.. [4] V. Calandrini et al., "nMoldyn -- interfacing spectroscopic experiments, molecular dynamics
   simulations and models for time correlation functions", JDN 12, 201 (2011): the FFT MSD algorithm.
"""

from omm_axes.analysis.orientation import compute_orientational_autocorrelation
from omm_axes.analysis.rigidity import (
    bond_angle_triplets,
    compute_angle_deviation,
    compute_axis_orthonormality,
    compute_bond_length_deviation,
    compute_geometry_deviation,
    compute_principal_axes,
    compute_rigid_fit_residual,
)
from omm_axes.analysis.structure import compute_site_rdf
from omm_axes.analysis.temperature import compute_configurational_temperature, configurational_temperatures
from omm_axes.analysis.transport import compute_diffusion_coefficient, compute_msd, finite_size_corrected_diffusion

__all__ = [
    "bond_angle_triplets",
    "compute_angle_deviation",
    "compute_axis_orthonormality",
    "compute_bond_length_deviation",
    "compute_configurational_temperature",
    "compute_diffusion_coefficient",
    "compute_geometry_deviation",
    "compute_msd",
    "compute_orientational_autocorrelation",
    "compute_principal_axes",
    "compute_rigid_fit_residual",
    "compute_site_rdf",
    "configurational_temperatures",
    "finite_size_corrected_diffusion",
]
