"""What a run actually ran with, read back from its OpenMM Context: forces, box, platform, integrator.

:func:`describe_context` is the ``as_run`` section of ``summary.json``: every figure in it is read
from the Context, its System and its integrator (never from the options of a command), so that a
user's System is recorded with its own cutoff, switching, electrostatics and constraints.
:func:`system_ensemble_forces` finds the Forces that set the ensemble of a System (barostats and
OpenMM's ``AndersenThermostat``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["BAROSTATS", "describe_context", "describe_integrator", "system_ensemble_forces"]

#: OpenMM's barostats: a System holding one runs at constant pressure.
BAROSTATS = (
    "MonteCarloBarostat",
    "MonteCarloAnisotropicBarostat",
    "MonteCarloMembraneBarostat",
    "MonteCarloFlexibleBarostat",
)


def system_ensemble_forces(system: Any) -> tuple[Any, Any]:
    """The System's barostat and ``AndersenThermostat`` (each None where it has none)."""
    import openmm

    barostat = thermostat = None
    for force in system.getForces():
        if type(force).__name__ in BAROSTATS:
            barostat = force
        elif isinstance(force, openmm.AndersenThermostat):
            thermostat = force
    return barostat, thermostat


def _value(quantity: Any) -> Any:
    """A Quantity in MD units as a plain number (Vec3: a list)."""
    import openmm.unit as unit

    if unit.is_quantity(quantity):
        quantity = quantity.value_in_unit_system(unit.md_unit_system)
    if hasattr(quantity, "x") and hasattr(quantity, "z"):
        return [float(quantity.x), float(quantity.y), float(quantity.z)]
    return float(quantity)


def _bar(pressure: Any) -> Any:
    """A pressure Quantity (or a Vec3 of them) in bar."""
    import openmm.unit as unit

    value = pressure.value_in_unit(unit.bar)
    return [float(value[0]), float(value[1]), float(value[2])] if hasattr(value, "__len__") else float(value)


_NONBONDED_METHODS = {
    "NonbondedForce": ("NoCutoff", "CutoffNonPeriodic", "CutoffPeriodic", "Ewald", "PME", "LJPME"),
    "CustomNonbondedForce": ("NoCutoff", "CutoffNonPeriodic", "CutoffPeriodic"),
}


def _describe_force(force: Any, context: Any) -> dict[str, Any]:
    """The settings of one Force that change what it computes (nm, K, bar, 1/ps)."""
    import openmm

    name = type(force).__name__
    found: dict[str, Any] = {"force": name}
    if name in _NONBONDED_METHODS:
        found["method"] = _NONBONDED_METHODS[name][force.getNonbondedMethod()]
        found["cutoff_nm"] = _value(force.getCutoffDistance())
        switching = force.getUseSwitchingFunction()
        found["switch_distance_nm"] = _value(force.getSwitchingDistance()) if switching else None
        found["dispersion_correction"] = bool(
            force.getUseDispersionCorrection() if name == "NonbondedForce" else force.getUseLongRangeCorrection()
        )
    if isinstance(force, openmm.NonbondedForce):
        found["particles"] = force.getNumParticles()
        found["exceptions"] = force.getNumExceptions()
        if found["method"] in ("Ewald", "PME", "LJPME"):
            found["ewald_error_tolerance"] = force.getEwaldErrorTolerance()
        if found["method"] in ("PME", "LJPME"):
            alpha, nx, ny, nz = force.getPMEParametersInContext(context)
            found["pme_alpha_per_nm"] = float(alpha)
            found["pme_grid"] = [int(nx), int(ny), int(nz)]
        if found["method"] in ("CutoffPeriodic", "CutoffNonPeriodic"):
            found["reaction_field_dielectric"] = force.getReactionFieldDielectric()
    if name in BAROSTATS:
        found["pressure_bar"] = _bar(force.getDefaultPressure()) if hasattr(force, "getDefaultPressure") else None
        found["temperature_K"] = _value(force.getDefaultTemperature())
        found["frequency_steps"] = force.getFrequency()
    if isinstance(force, openmm.AndersenThermostat):
        found["temperature_K"] = _value(force.getDefaultTemperature())
        found["collision_frequency_per_ps"] = _value(force.getDefaultCollisionFrequency())
    if isinstance(force, openmm.CMMotionRemover):
        found["frequency_steps"] = force.getFrequency()
    return found


def describe_integrator(integrator: Any) -> dict[str, Any]:
    """The class of an integrator and its parameters (ps, K, 1/ps), read from it."""
    found: dict[str, Any] = {"integrator": type(integrator).__name__, "timestep_ps": _value(integrator.getStepSize())}
    for key, getter in (
        ("temperature_K", "getTemperature"),
        ("friction_per_ps", "getFriction"),
        ("relaxation_time_ps", "getRelaxationTime"),
        ("constraint_tolerance", "getConstraintTolerance"),
    ):
        if hasattr(integrator, getter):
            found[key] = _value(getattr(integrator, getter)())
    dynamics = getattr(integrator, "dynamics", None)  # this package's integrators
    if dynamics is not None:
        found["method"] = dynamics.method
        found["form"] = dynamics.form.name
        found["correction"] = dynamics.correction
        found["kernels"] = dynamics.kernels
    return found


def describe_context(context: Any) -> dict[str, Any]:
    """The as-run settings of a Context: platform, precision, particles, box and every Force, and its integrator.

    Returns
    -------
    dict
        ``platform``, ``precision``, ``platform_properties``; ``particles``, ``virtual_sites``,
        ``constraints``; ``box_vectors_nm`` (3 x 3, rows a, b, c, now) and ``volume_nm3``; ``forces``
        (one dict per Force, :func:`_describe_force`); ``integrator`` (:func:`describe_integrator`).
    """
    from omm_axes.openmm.forces import platform_precision

    system = context.getSystem()
    platform = context.getPlatform()
    vectors = np.asarray(
        context.getState().getPeriodicBoxVectors(asNumpy=True).value_in_unit_system(_md_units()), dtype=float
    )
    return {
        "platform": platform.getName(),
        "precision": platform_precision(context),
        "platform_properties": {
            name: platform.getPropertyValue(context, name) for name in platform.getPropertyNames()
        },
        "particles": system.getNumParticles(),
        "virtual_sites": sum(system.isVirtualSite(i) for i in range(system.getNumParticles())),
        "constraints": system.getNumConstraints(),
        "periodic": system.usesPeriodicBoundaryConditions(),
        "box_vectors_nm": vectors.tolist(),
        "volume_nm3": float(abs(np.linalg.det(vectors))),
        "forces": [_describe_force(force, context) for force in system.getForces()],
        "integrator": describe_integrator(context.getIntegrator()),
    }


def _md_units() -> Any:
    import openmm.unit as unit

    return unit.md_unit_system
