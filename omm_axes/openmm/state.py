"""Loading a saved State into a Context whatever integrator saved it.

OpenMM stores the integrator's parameters in a State; a ``CustomIntegrator`` (this package's
integrator is one) cannot read those of ``VerletIntegrator`` or ``LangevinMiddleIntegrator``, so
``Simulation.loadState`` of their files fails with "Unknown property 'version' in node
'IntegratorParameters'". :func:`load_state` takes what belongs to the physical state instead.
"""

from __future__ import annotations

import os
from typing import Any

import openmm

__all__ = ["load_state"]


def load_state(context: openmm.Context, state: openmm.State | str | os.PathLike[str]) -> None:
    """Put a saved State (an ``openmm.State`` or the path of a ``saveState`` XML file) into ``context``.

    A State this integrator saved is loaded whole (``context.setState``: its per-particle variables
    continue the run exactly). A State of another integrator gives the box vectors, positions,
    velocities, time, step count and the Context's parameters; its integrator parameters are left
    out, since they belong to that integrator.

    Examples
    --------
    Equilibrate with Langevin dynamics, then continue with this integrator::

        equilibration.saveState("equilibrated.xml")
        load_state(simulation.context, "equilibrated.xml")  # instead of simulation.loadState(...)
    """
    if not isinstance(state, openmm.State):
        with open(state) as file:
            state = openmm.XmlSerializer.deserialize(file.read())
    try:
        context.setState(state)
        return
    except openmm.OpenMMException as error:
        if "IntegratorParameters" not in str(error):
            raise
    context.setPeriodicBoxVectors(*state.getPeriodicBoxVectors())
    context.setPositions(state.getPositions())
    _if_present(lambda: context.setVelocities(state.getVelocities()))
    context.setTime(state.getTime())
    _if_present(lambda: context.setStepCount(state.getStepCount()))
    for name, value in _parameters(state).items():
        context.setParameter(name, value)


def _if_present(action: Any) -> None:
    try:
        action()
    except openmm.OpenMMException as error:  # the State was saved without that part
        if "was not requested" not in str(error) and "not contain" not in str(error):
            raise


def _parameters(state: openmm.State) -> dict[str, float]:
    try:
        return dict(state.getParameters())
    except openmm.OpenMMException:
        return {}
