"""Systems with flexible parts: which scheme an :class:`~omm_axes.AxisIntegrator` runs, and what it refuses.

A System built with ``constraints=HBonds`` (or ``AllBonds``, ``HAngles``) holds constraint
clusters that are not rigid bodies (a CH3 group, an HBonds chain); body detection
(:func:`~omm_axes.openmm.system.bodies_from_system`) makes their particles point bodies and
keeps their constraints, which the splitting scheme holds by RATTLE
(:mod:`omm_axes.core.schemes.hybrid`); rigid clusters (water) stay rigid bodies.

The rule for the scheme, applied when the integrator takes up its Context:

* ``method=None`` (the default, so also a mechanical swap ``VerletIntegrator(h)`` ->
  ``AxisIntegrator(h)``): the splitting scheme when the System has flexible parts, that is a
  flexible constraint cluster or a free particle in a bond or angle term (``HarmonicBondForce``,
  ``HarmonicAngleForce``, ``CustomBondForce``, ``CustomAngleForce``); the paper's
  predictor-corrector otherwise (rigid bodies and unbonded free particles, as in the paper).
  The splitting is velocity Verlet for those particles, so it is stable wherever a
  ``VerletIntegrator`` at the same step is; the seventh-order predictor-corrector is not (its
  stability interval on a stiff bond vibration is far shorter than Verlet's).
* ``method="paper"``, ``"rk4"`` or ``"rk5"`` on a System with flexible constraint clusters:
  refused (these schemes hold no constraints), naming ``method="splitting"``; on bonded free
  particles they run as asked.
* ``method_options={"constraint_reference": "current"}`` projects the flexible particles'
  positions along their drifted bonds, as ``Context.applyConstraints`` would, instead of RATTLE's
  pre-drift bonds: a measurement of what that costs (validation), not for production.
* An ``AndersenThermostat`` with flexible constraint clusters is refused (its per-particle
  redraw is not tangent to the constraints): use ``AxisLangevinIntegrator``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import openmm

from omm_axes.core.settings import DynamicsSettings, validate_settings
from omm_axes.openmm.system import SystemBodies, describe_particles

__all__ = ["bonded_point_particles", "hybrid_settings"]

#: Forces whose terms make the particles they join a flexible molecule, with the number of particles per term.
_BONDED_FORCES: tuple[tuple[type, int], ...] = (
    (openmm.HarmonicBondForce, 2),
    (openmm.HarmonicAngleForce, 3),
    (openmm.CustomBondForce, 2),
    (openmm.CustomAngleForce, 3),
)


def _term_particles(force: openmm.Force, n_per_term: int) -> list[int]:
    if isinstance(force, openmm.HarmonicBondForce | openmm.CustomBondForce):
        count, read = force.getNumBonds(), force.getBondParameters
    else:
        count, read = force.getNumAngles(), force.getAngleParameters
    particles: list[int] = []
    for k in range(count):
        particles.extend(read(k)[:n_per_term])
    return particles


def bonded_point_particles(system: openmm.System, found: SystemBodies) -> np.ndarray:
    """Particles that move as point bodies (free or flexible) and appear in a bond or angle term."""
    is_point = np.zeros(found.n_particles, dtype=bool)
    site_start = 0
    for body in found.bodies:
        if body.n_sites == 1 and body.n_axes == 0:
            is_point[found.order[site_start]] = True
        site_start += body.n_sites
    if not is_point.any():
        return np.zeros(0, dtype=np.int64)
    bonded = np.zeros(found.n_particles, dtype=bool)
    for force in system.getForces():
        for kind, n_per_term in _BONDED_FORCES:
            if isinstance(force, kind):
                terms = _term_particles(force, n_per_term)
                if terms:
                    bonded[np.asarray(terms, dtype=np.int64)] = True
    return np.flatnonzero(bonded & is_point)


def hybrid_settings(
    settings: DynamicsSettings, found: SystemBodies, system: openmm.System, integrator: Any, defaulted: bool
) -> tuple[DynamicsSettings, dict[str, Any]]:
    """The settings and scheme options for the bodies ``found`` in ``system`` (module docstring's rule).

    Parameters
    ----------
    settings : DynamicsSettings
        The integrator's (``"paper"`` when its method was left at None).
    found : SystemBodies
    system : openmm.System
    integrator : openmm.Integrator
        Its ``getConstraintTolerance()`` is the tolerance of the flexible constraints.
    defaulted : bool
        Whether the method was left at None.

    Returns
    -------
    settings, method_options
        The options hold ``constraints`` (:class:`~omm_axes.core.constraints.BondConstraints`) when
        there are flexible constraints.

    Raises
    ------
    ValueError
        One line naming the scheme that works, or the Force to replace.
    """
    method = settings.method
    options = {key: value for key, value in settings.method_options.items() if key != "constraints"}
    flexible = found.n_flexible_constraints > 0
    if defaulted:
        wanted = "splitting" if flexible or bonded_point_particles(system, found).size else "paper"
        if wanted != method:
            method = wanted
            options = {} if wanted == "splitting" else options
    elif flexible and method != "splitting":
        raise ValueError(
            f"method={method!r} moves rigid bodies and free particles only, and "
            f"{describe_particles(found.flexible_particles)} "
            f"are held by {found.n_flexible_constraints} constraints that do not make them rigid: use "
            "method='splitting' (or leave method unset), which holds them by RATTLE"
        )
    if flexible and any(isinstance(force, openmm.AndersenThermostat) for force in system.getForces()):
        raise ValueError(
            "the System holds an AndersenThermostat, whose per-particle redraws would break the constraints of "
            f"{describe_particles(found.flexible_particles)}: remove it and use AxisLangevinIntegrator"
        )
    if flexible:
        options["constraints"] = found.bond_constraints(float(integrator.getConstraintTolerance()))
    resolved = validate_settings(
        method,
        settings.form,
        settings.correction,
        settings.timestep,
        settings.start_timestep,
        settings.start_steps,
        options,
    )
    return resolved, options
