"""Time-stepping schemes and their registry.

:data:`METHODS` maps a name to a factory: ``paper`` (RK5 start, then the seventh-order Gear or
Adams predictor-corrector, :mod:`~omm_axes.core.schemes.predictor_corrector`), ``splitting`` (the
symplectic scheme of :mod:`~omm_axes.core.splitting`; with the option ``thermostat`` its
Langevin or stochastic-velocity-rescaling form of :mod:`~omm_axes.core.thermostats`; with the option
``constraints`` (:class:`~omm_axes.core.constraints.BondConstraints` between point bodies) the flexible
molecules by RATTLE in the same step, :mod:`~omm_axes.core.schemes.hybrid`; with the option
``rotation="exact"`` the exact free-rotor flow of :mod:`~omm_axes.core.rotor` in place of the composition),
``rk5`` and ``rk4`` (:mod:`~omm_axes.core.schemes.runge_kutta`). Every scheme satisfies the :class:`Scheme` protocol
(:mod:`~omm_axes.core.schemes.protocol`); the derivation of the predictor-correctors is in their
module's docstring.
"""

from __future__ import annotations

import dataclasses
import inspect
from typing import Any, Protocol

from omm_axes.core.checkpoint import HistoryLayout
from omm_axes.core.constraints import BondConstraints
from omm_axes.core.rotor import check_rotation
from omm_axes.core.schemes.hybrid import HybridSplittingScheme
from omm_axes.core.schemes.predictor_corrector import (
    GEAR_SECOND_ORDER,
    AdamsPredictorCorrector,
    GearPredictorCorrector,
    PredictorCorrector,
    SecondOrderLayout,
    adams_nordsieck_vector,
    predict_in_place,
    stormer_nordsieck_vector,
)
from omm_axes.core.schemes.protocol import Derivative, Scheme
from omm_axes.core.schemes.runge_kutta import RK4, RK5, ButcherTableau, RungeKutta
from omm_axes.core.schemes.splitting import SplittingScheme, SplittingSystem
from omm_axes.core.schemes.thermostatted import ThermostattedSplittingScheme
from omm_axes.core.thermostats import Thermostat

__all__ = [
    "GEAR_SECOND_ORDER",
    "METHODS",
    "PREDICTOR_CORRECTORS",
    "RK4",
    "RK5",
    "AdamsPredictorCorrector",
    "ButcherTableau",
    "Derivative",
    "GearPredictorCorrector",
    "HybridSplittingScheme",
    "MethodFactory",
    "PredictorCorrector",
    "RungeKutta",
    "Scheme",
    "SecondOrderLayout",
    "SplittingScheme",
    "SplittingSystem",
    "ThermostattedSplittingScheme",
    "adams_nordsieck_vector",
    "history_layout",
    "make_method",
    "predict_in_place",
    "stormer_nordsieck_vector",
    "system_arguments",
]


#: The predictor-correctors by variant.
PREDICTOR_CORRECTORS: dict[str, type[GearPredictorCorrector] | type[AdamsPredictorCorrector]] = {
    "gear": GearPredictorCorrector,
    "adams": AdamsPredictorCorrector,
}


class MethodFactory(Protocol):
    """An entry of :data:`METHODS`: builds a scheme, or tells its history layout without building it."""

    def __call__(self, *args: Any, **options: Any) -> Scheme:
        """The scheme: ``(timestep, start_timestep=..., start_steps=..., **options)``."""
        ...

    def history_layout(self, *args: Any, **options: Any) -> HistoryLayout:
        """Its history layout, from the same arguments, without building it."""
        ...

    def system_arguments(self, system: Any, **options: Any) -> dict[str, Any]:
        """Keyword arguments the scheme takes from the dynamics' form ``system``, given its options."""
        ...


class _RungeKuttaMethod:
    """A Runge-Kutta method of the registry; it takes no options and ignores the paper scheme's."""

    def __init__(self, tableau: ButcherTableau):
        self.tableau = tableau

    def __call__(self, timestep: float, **_: Any) -> RungeKutta:
        return RungeKutta(self.tableau, timestep)

    def history_layout(self, timestep: float, **_: Any) -> HistoryLayout:
        return RungeKutta.layout_for()

    def system_arguments(self, system: Any, **_: Any) -> dict[str, Any]:
        return {}


def _variant(variant: str) -> type[GearPredictorCorrector] | type[AdamsPredictorCorrector]:
    if variant not in PREDICTOR_CORRECTORS:
        raise ValueError(f"unknown predictor-corrector variant {variant!r}; choose one of: gear, adams")
    return PREDICTOR_CORRECTORS[variant]


class _PaperMethod:
    """The paper's scheme: the Runge-Kutta start, then the predictor-corrector of ``variant``."""

    def __call__(
        self, timestep: float, start_timestep: float, start_steps: int = 7, variant: str = "gear", **options: Any
    ) -> PredictorCorrector:
        return _variant(variant)(timestep, start_timestep, start_steps, **options)

    def history_layout(
        self, timestep: float, start_timestep: float, start_steps: int = 7, variant: str = "gear", **options: Any
    ) -> HistoryLayout:
        scheme = _variant(variant)
        # The same TypeError as the constructor for options it does not take, and its defaults for the rest.
        arguments = inspect.signature(scheme).bind(timestep, start_timestep, start_steps, **options)
        arguments.apply_defaults()
        given = arguments.arguments
        return scheme.layout_for(given["start_steps"], given["order"], given["corrector_iterations"])

    def system_arguments(self, system: Any, variant: str = "gear", **_: Any) -> dict[str, Any]:
        """Gear's scheme takes the form's (q, v) layout; both take the form's compiled kernels (None: NumPy)."""
        compiled = {"compiled": getattr(system, "compiled", None)}
        return {"layout": system.second_order_layout, **compiled} if variant == "gear" else compiled


class _SplittingMethod:
    """The splitting scheme: it takes the form (bodies, generalized forces) and an optional ``thermostat``,
    ignores the paper scheme's options."""

    def __call__(
        self,
        timestep: float,
        system: SplittingSystem | None = None,
        thermostat: Thermostat | None = None,
        constraints: BondConstraints | None = None,
        constraint_reference: str | None = None,
        rotation: str = "composition",
        **options: Any,
    ) -> SplittingScheme:
        unknown = set(options) - {"start_timestep", "start_steps"}
        if unknown:
            raise TypeError(
                "the splitting scheme takes no options but a thermostat, constraints and a rotation, "
                f"got {', '.join(sorted(unknown))}"
            )
        if system is None:
            raise ValueError("the splitting scheme integrates a form's bodies: build it with system=<Lagrangian form>")
        if constraints is not None and constraints.n_constraints:
            if check_rotation(rotation) != "composition":
                raise ValueError(
                    f"rotation={rotation!r} is not available with flexible molecules: use rotation='composition'"
                )
            if constraint_reference is not None:  # RATTLE's bonds or the drifted ones (a measurement)
                constraints = dataclasses.replace(constraints, reference=constraint_reference)
            return HybridSplittingScheme(timestep, system, constraints, thermostat)
        if thermostat is not None:
            return ThermostattedSplittingScheme(timestep, system, thermostat, rotation)
        return SplittingScheme(timestep, system, rotation)

    def history_layout(self, timestep: float, **options: Any) -> HistoryLayout:
        unknown = set(options) - {
            "start_timestep",
            "start_steps",
            "system",
            "thermostat",
            "constraints",
            "constraint_reference",
            "rotation",
        }
        if unknown:
            raise TypeError(
                "the splitting scheme takes no options but a thermostat, constraints and a rotation, "
                f"got {', '.join(sorted(unknown))}"
            )
        if "rotation" in options:
            check_rotation(options["rotation"])
        constraints = options.get("constraints")
        if constraints is not None and not isinstance(constraints, BondConstraints):
            raise TypeError(f"constraints must be a BondConstraints, got {constraints!r}")
        thermostat = options.get("thermostat")
        if thermostat is not None and not callable(getattr(thermostat, "apply", None)):
            raise TypeError(f"thermostat must have an apply(...) method like LangevinThermostat, got {thermostat!r}")
        return SplittingScheme.layout_for()

    def system_arguments(self, system: Any, **_: Any) -> dict[str, Any]:
        return {"system": system}


#: Factories by name: ``METHODS[name](timestep, start_timestep=..., start_steps=...)`` builds a
#: scheme, ``METHODS[name].history_layout(...)`` (same arguments) tells its history layout.
METHODS: dict[str, MethodFactory] = {
    "paper": _PaperMethod(),
    "rk5": _RungeKuttaMethod(RK5),
    "rk4": _RungeKuttaMethod(RK4),
    "splitting": _SplittingMethod(),
}


def _factory(name: str) -> MethodFactory:
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}; choose one of: {', '.join(METHODS)}")
    return METHODS[name]


def make_method(name: str, timestep: float, **options: Any) -> Scheme:
    """Build a scheme from the registry; unknown names get a one-line error listing the choices."""
    return _factory(name)(timestep, **options)


def history_layout(name: str, timestep: float, **options: Any) -> HistoryLayout:
    """The history layout of ``make_method(name, timestep, **options)``, without building it.

    Raises as ``make_method`` would on an unknown name, variant, option or a bad value.
    """
    return _factory(name).history_layout(timestep, **options)


def system_arguments(name: str, system: Any, **options: Any) -> dict[str, Any]:
    """What ``make_method(name, ...)`` takes from the form ``system`` (Gear's layout, the splitting's forces)."""
    return _factory(name).system_arguments(system, **options)
