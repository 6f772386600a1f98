"""Force backends behind one protocol: site positions in, energy and site forces out.

:mod:`~omm_axes.forces.backend` defines :class:`ForceBackend` and the small adapters (no
forces, any callable); :mod:`~omm_axes.forces.lennard_jones` is the NumPy Lennard-Jones
backend. The OpenMM Context backend lives with the OpenMM adapter
(:mod:`omm_axes.openmm.forces`). Nothing here imports OpenMM.
"""

from omm_axes.forces.backend import CallableForces, ForceBackend, NoForces, as_force_backend, forces_only
from omm_axes.forces.lennard_jones import LennardJonesForces

__all__ = ["CallableForces", "ForceBackend", "LennardJonesForces", "NoForces", "as_force_backend", "forces_only"]
