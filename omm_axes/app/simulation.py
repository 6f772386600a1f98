"""One place where the app layer and the validation set up an OpenMM ``Simulation``."""

from __future__ import annotations

from typing import Any

__all__ = ["make_simulation"]


def make_simulation(
    system,
    topology,
    integrator,
    platform_name: str,
    properties: dict[str, str] | None = None,
    *,
    positions: Any = None,
    velocities: Any = None,
):
    """An ``openmm.app.Simulation`` of ``system`` on the named platform, optionally with its start set.

    Parameters
    ----------
    system : openmm.System
    topology : openmm.app.Topology
    integrator : openmm.Integrator
        Any OpenMM integrator, :class:`~omm_axes.openmm.integrator.AxisIntegrator` included.
    platform_name : str
        An OpenMM platform (``Reference``, ``CPU``, ``CUDA``, ``OpenCL``).
    properties : dict of str to str, optional
        Platform properties, e.g. ``{"Threads": "1"}``.
    positions, velocities : array-like or Quantity, shape=(n_particles, 3), optional
        Site positions (nm) and velocities (nm/ps) to put into the Context.

    Returns
    -------
    openmm.app.Simulation
    """
    import openmm
    from openmm.app import Simulation

    platform = openmm.Platform.getPlatformByName(platform_name)
    simulation = Simulation(topology, system, integrator, platform, properties)
    if positions is not None:
        simulation.context.setPositions(positions)
    if velocities is not None:
        simulation.context.setVelocities(velocities)
    return simulation
