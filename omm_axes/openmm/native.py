"""The native backend: the axis integrators of the C++ OpenMM plugin (``native/``) behind the package's API.

``omm_axes.AxisIntegrator(..., backend="auto" | "native" | "python")`` and its thermostatted siblings
return one of the classes here when the native backend is chosen (``backend="native"``; ``"auto"`` takes
the Python backend for now, see :data:`AUTO_METHODS`). Each is the SWIG class of the plugin (an ``openmm.Integrator``
stepped by OpenMM's own C++ ``step``) with the package's Python API on top; ``isinstance(x,
omm_axes.AxisIntegrator)`` holds for both backends.

Binding. The Context is made after the integrator (``openmm.app.Simulation``), and OpenMM hands the
integrator only its C++ side; so, as the Python backend does, the first ``step`` (or :meth:`bind`,
:meth:`prepare`, a getter that needs the bodies) finds the Context that holds this integrator, takes the
rigid bodies from its System once (:func:`~omm_axes.openmm.system.bodies_from_system`: constraint
clusters, virtual sites as massless body-fixed sites, linear, planar and 3-D bodies, free particles),
and hands their arrays to the plugin (``setBodies``). From then on every step runs in C++: OpenMM's
``updateContextState`` (so ``CMMotionRemover`` and ``MonteCarloBarostat`` act as for OpenMM's own
integrators), the Context's force evaluation, the splitting's per-body work over OpenMM's thread pool,
virtual sites placed by OpenMM. The bodies travel in checkpoints and serialized copies, so those step
without this module. Detection stays in Python rather than being written again in C++: one
implementation of the body rules (tested against OpenMM's constraint solver) serves both backends.

Nothing here imports numba.
"""

from __future__ import annotations

import gc
import importlib
import os
import sys
import weakref
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import openmm
import openmm.unit as unit

from omm_axes.core.dynamics import IntegrationError
from omm_axes.units import BOLTZMANN, to_md

__all__ = [
    "BACKENDS",
    "DEFAULT_BACKEND",
    "AUTO_METHODS",
    "NATIVE_METHODS",
    "NativeIntegrationError",
    "native_available",
    "native_status",
    "resolve_backend",
]

#: The choices of ``backend=``.
BACKENDS = ("auto", "native", "python")
#: The schemes the plugin implements (the others: backend="python").
NATIVE_METHODS = ("splitting", "paper")
#: The schemes ``backend="auto"`` takes natively: none for now. "auto" takes the native backend only where
#: it has every feature the Python one has for the settings, and the integrator is made before its System
#: is known: the native backend does not yet hold flexible constraint clusters (HBonds methyls, which the
#: Python backend moves by RATTLE inside the splitting step), so any System might need the Python backend.
#: The splitting, the paper scheme and the thermostats run natively when asked for (``backend="native"``),
#: on Systems whose constraint clusters are all rigid bodies.
AUTO_METHODS: tuple[str, ...] = ()

#: The backend of integrators made without ``backend=``: ``$OMM_AXES_BACKEND``, else "auto".
DEFAULT_BACKEND = os.environ.get("OMM_AXES_BACKEND", "auto")

_LIBRARY_DIR = Path(__file__).resolve().parent.parent / "_native"
_PLUGIN = "libOmmAxesPluginReference.so"
_announced = False


@lru_cache(maxsize=1)
def _load() -> tuple[Any, str]:
    """(the SWIG module or None, why not): the plugin loaded into OpenMM once per process."""
    info = _LIBRARY_DIR / "build_info.txt"
    if not (_LIBRARY_DIR / _PLUGIN).exists() or not info.exists():
        log = _LIBRARY_DIR / "build_log.txt"
        detail = f" (its build log: {log})" if log.exists() else ""
        return None, f"the native plugin is not built{detail}"
    built_against = info.read_text().split()[0]
    if built_against != openmm.__version__:
        return None, (
            f"the native plugin was built against OpenMM {built_against}, this is {openmm.__version__}: "
            "reinstall omm_axes (pip install -e .) to rebuild it"
        )
    try:
        module = importlib.import_module("omm_axes._native.omm_axes_native")  # built by setup.py, not typed

        openmm.Platform.loadPluginLibrary(str(_LIBRARY_DIR / _PLUGIN))
    except (ImportError, openmm.OpenMMException, OSError) as error:
        return None, f"the native plugin cannot be loaded ({error})"
    return module, ""


def native_status() -> tuple[bool, str]:
    """(whether the native backend can be used, a one-line reason when it cannot)."""
    module, reason = _load()
    return module is not None, reason


def native_available() -> bool:
    """Whether the compiled plugin is built for this OpenMM and loaded."""
    return native_status()[0]


def _announce(reason: str) -> None:
    global _announced
    if not _announced:
        _announced = True
        print(f"omm_axes: {reason}; the Python backend is used", file=sys.stderr)


def _unsupported(method: str, form: str, method_options: Any, correction: Any = "paper") -> str | None:
    """What of these settings the native backend lacks, or None."""
    if method not in NATIVE_METHODS:
        return f"method {method!r} (it has {', '.join(repr(m) for m in NATIVE_METHODS)})"
    if form != "lagrangian":
        return f"the {form} form (it integrates the Lagrangian form)"
    if method_options:
        return f"method_options {sorted(method_options)}"
    if method == "paper" and correction != "paper":
        return f"correction={correction!r} for the paper scheme (it applies the paper's section-4 correction)"
    return None


def resolve_backend(
    backend: str,
    method: str = "splitting",
    form: str = "lagrangian",
    method_options: Any = None,
    correction: Any = "paper",
) -> str:
    """``"native"`` or ``"python"`` for a choice of :data:`BACKENDS`; raises ValueError naming the fix."""
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; choose one of: {', '.join(BACKENDS)}")
    if backend == "python":
        return "python"
    missing = _unsupported(method, form, method_options, correction)
    if backend == "native":
        if missing is not None:
            raise ValueError(f"the native backend has no {missing}: use backend='python'")
        available, reason = native_status()
        if not available:
            raise ValueError(f"backend='native' cannot be used: {reason}; or use backend='python'")
        return "native"
    if missing is not None or method not in AUTO_METHODS:
        return "python"
    available, reason = native_status()
    if not available:
        _announce(reason)
        return "python"
    return "native"


def _module() -> Any:
    module, reason = _load()
    if module is None:
        raise RuntimeError(f"{reason}; use backend='python'")
    return module


class NativeIntegrationError(IntegrationError, openmm.OpenMMException):
    """A blown-up native step: an IntegrationError (a FloatingPointError) and an ``openmm.OpenMMException``.

    The plugin has undone the step: the Context holds the last good state. ``step`` is the failed step.
    """

    def __init__(self, message: str, step: int):
        FloatingPointError.__init__(self, message)
        self.step, self.detail = step, message


class _NativeAxes:
    """The package's API on top of a plugin integrator (mixed into the SWIG classes below)."""

    _groups: list[list[int]] | None
    _context_ref: weakref.ReferenceType[openmm.Context] | None

    def _init_native(self, groups: Any) -> None:
        self._groups = None if groups is None else [list(map(int, group)) for group in groups]
        self._context_ref = None

    # -- copying is refused: OpenMM's way to copy an integrator is XmlSerializer -----------------------

    def __copy__(self, *args: Any) -> Any:
        raise TypeError(
            f"{type(self).__name__} cannot be copied or pickled; copy it with openmm.XmlSerializer "
            "(serialize/deserialize), or make a new one"
        )

    __deepcopy__ = __reduce__ = __reduce_ex__ = __copy__

    @property
    def backend(self) -> str:
        """``"native"``: this integrator steps in the compiled plugin."""
        return "native"

    # -- binding --------------------------------------------------------------------------------------

    def bind(self, context: openmm.Context) -> None:
        """Attach to ``context`` and hand it the bodies of its System (done automatically on the first ``step``)."""
        if not _same(context.getIntegrator(), self):
            raise ValueError("this context was built with another integrator")
        self._context_ref = weakref.ref(context)
        if not self.hasBodies():  # type: ignore[attr-defined]
            self._hand_over_bodies(context)

    def _context(self) -> openmm.Context:
        context = None if self._context_ref is None else self._context_ref()
        if context is None:
            for referrer in gc.get_referrers(self):
                if isinstance(referrer, openmm.Context) and _same(referrer.getIntegrator(), self):
                    context = referrer
                    break
        if context is None:
            raise RuntimeError(
                f"{type(self).__name__} is not attached to a Context; create one with Simulation(...) or "
                "openmm.Context(system, integrator), or call integrator.bind(context)"
            )
        self._context_ref = weakref.ref(context)
        return context

    def _hand_over_bodies(self, context: openmm.Context) -> None:
        from omm_axes.openmm.system import bodies_from_system

        state = context.getState(getPositions=True)
        positions = state.getPositions(asNumpy=True).value_in_unit(unit.nanometer)
        found = bodies_from_system(context.getSystem(), np.asarray(positions), self._groups)
        if found.n_flexible_constraints:
            from omm_axes.openmm.system import describe_particles

            flexible = describe_particles(found.flexible_particles)
            raise ValueError(
                f"the native backend has no flexible constraint clusters, and {flexible} "
                f"are held by {found.n_flexible_constraints} constraints that do not make them rigid: "
                "make the integrator with backend='python'"
            )
        bodies = found.bodies
        counts = np.array([body.n_sites for body in bodies])
        site_start = np.concatenate([[0], np.cumsum(counts)]).astype(float)
        self.setApplyConstraints(bool(found.constraints_independent))  # type: ignore[attr-defined]
        self.setBodies(  # type: ignore[attr-defined]
            np.array([body.mass for body in bodies], dtype=float),
            np.array([int((np.asarray(body.lambdas) > 0).sum()) for body in bodies], dtype=float),
            np.concatenate([np.asarray(body.lambdas, dtype=float) for body in bodies]),
            site_start,
            np.ascontiguousarray(np.concatenate([body.body_coordinates for body in bodies]), dtype=float).ravel(),
            np.concatenate([body.masses for body in bodies]).astype(float),
            np.asarray(found.order, dtype=float),
        )

    def _bound(self) -> openmm.Context:
        context = self._context()
        if not self.hasBodies():  # type: ignore[attr-defined]
            self._hand_over_bodies(context)
        return context

    # -- the OpenMM protocol --------------------------------------------------------------------------

    def step(self, steps: int) -> None:
        """Advance ``steps`` steps of the step size inside OpenMM; time and step count advance as for Verlet."""
        steps = int(steps)
        if steps < 0:
            raise ValueError(f"steps must be non-negative, got {steps}")
        if self._context_ref is None or not self.hasBodies():  # type: ignore[attr-defined]
            self._bound()
        try:
            super().step(steps)  # type: ignore[misc]
        except openmm.OpenMMException as error:
            if "diverged" not in str(error):
                raise
            raise NativeIntegrationError(str(error), self._context().getStepCount() + 1) from None

    def computeSystemTemperature(self) -> unit.Quantity:  # OpenMM's name (its reporters call it)
        """Instantaneous temperature with the rigid bodies' degrees of freedom (used by StateDataReporter)."""
        kinetic = sum(self._kinetic_parts())
        return 2.0 * kinetic / (self.degrees_of_freedom * BOLTZMANN) * unit.kelvin

    # -- the package's own API -------------------------------------------------------------------------

    def prepare(self) -> None:
        """Find the bodies and take the Context's state now rather than at the first ``step``."""
        self._bound()
        self.getBodyState()  # type: ignore[attr-defined]

    @property
    def dynamics(self) -> Any:
        raise AttributeError(
            "the native backend keeps its state in the plugin, not in an AxisDynamics: use diagnostics(), "
            "kinetic_energies(), or backend='python' for the Python engine"
        )

    @property
    def degrees_of_freedom(self) -> int:
        """6 per non-linear body, 5 per linear body, 3 per free particle, minus 3 with a CMMotionRemover."""
        self._bound()
        return int(self.getDegreesOfFreedom())  # type: ignore[attr-defined]

    def _kinetic_parts(self, boundary: bool = False) -> tuple[float, float]:
        """(translational, rotational) of the reported momenta (half-step for the thermostats) or the boundary's."""
        self._bound()
        parts = self.getKineticEnergies()  # type: ignore[attr-defined]
        translational, rotational = parts[2:4] if boundary else parts[0:2]
        return float(translational), float(rotational)

    @property
    def reports_half_step(self) -> bool:
        """Whether the Context holds half-step velocities (the thermostats: thermostatted.py, eq. (1))."""
        return int(self.getThermostatKind()) != 0  # type: ignore[attr-defined]

    def kinetic_energies(self) -> dict[str, float]:
        """Translational, rotational and total kinetic energy of the velocities in the Context (kJ/mol).

        The half-step ones for the thermostatted integrators (:attr:`reports_half_step`), as on the Python backend.
        """
        translational, rotational = self._kinetic_parts()
        return {
            "kinetic_translational": translational,
            "kinetic_rotational": rotational,
            "kinetic": translational + rotational,
        }

    def body_state(self) -> dict[str, np.ndarray]:
        """The plugin's body state: centres (n, 3) nm, momenta (n, 3), axes (n, 3, 3), angular (n, 3) body frame."""
        self._bound()
        flat = np.asarray(self.getBodyState())  # type: ignore[attr-defined]
        n = int(self.getNumBodies())  # type: ignore[attr-defined]
        sizes = [3 * n, 3 * n, 9 * n, 3 * n]
        parts = np.split(flat, np.cumsum(sizes)[:-1])
        return {
            "centers": parts[0].reshape(n, 3),
            "momenta": parts[1].reshape(n, 3),
            "axes": parts[2].reshape(n, 3, 3),
            "angular": parts[3].reshape(n, 3),
        }

    def diagnostics(self) -> dict[str, Any]:
        """Kinetic energy split, temperatures and degrees of freedom, as :meth:`AxisIntegrator.diagnostics`.

        ``constraint_deviation`` is max |u_i.u_j - delta_ij| of the axes now, ``max_constraint_deviation``
        its largest after any step since the start (the splitting keeps the axes orthonormal by construction:
        round-off); the plugin has no section-4 correction to report on.
        """
        context = self._bound()
        deviation, max_deviation = self.getConstraintDeviations()  # type: ignore[attr-defined]
        n_bodies = int(self.getNumBodies())  # type: ignore[attr-defined]
        kinetic = self.kinetic_energies()
        removed = int(self.getRemovedDegreesOfFreedom())  # type: ignore[attr-defined]
        total_dof = int(self.getDegreesOfFreedom()) + removed  # type: ignore[attr-defined]
        result: dict[str, Any] = {
            "backend": "native",
            "method": self.getMethod(),  # type: ignore[attr-defined]
            "constraint_deviation": float(deviation),
            "max_constraint_deviation": float(max_deviation),
            "step_count": context.getStepCount(),
            **kinetic,
            "temperature": self.computeSystemTemperature().value_in_unit(unit.kelvin),
        }
        counts = {"translational": 3 * n_bodies - removed, "rotational": total_dof - 3 * n_bodies}
        for part, dof in counts.items():
            result[f"degrees_of_freedom_{part}"] = dof
            result[f"temperature_{part}"] = (
                2.0 * kinetic[f"kinetic_{part}"] / (dof * BOLTZMANN) if dof > 0 else float("nan")
            )
        if self.reports_half_step:
            boundary = dict(zip(counts, self._kinetic_parts(boundary=True), strict=True))
            result["temperature_boundary"] = 2.0 * sum(boundary.values()) / (self.degrees_of_freedom * BOLTZMANN)
            for part, dof in counts.items():
                result[f"temperature_boundary_{part}"] = (
                    2.0 * boundary[part] / (dof * BOLTZMANN) if dof > 0 else float("nan")
                )
        return result


def _same(integrator: Any, native: Any) -> bool:
    """Whether ``integrator`` (as OpenMM returns it) is the C++ object of ``native``."""
    return integrator is native or (hasattr(integrator, "this") and int(integrator.this) == int(native.this))


def _time(value: Any, name: str) -> float:
    h = to_md(value, "time", name)
    if not h > 0:
        raise ValueError(f"{name} must be positive, got {h} ps")
    return h


def _rate(value: Any, name: str) -> float:
    from omm_axes.openmm.thermostats import _rate as rate

    return rate(value, name)


def _classes() -> tuple[type, type, type]:
    module = _module()
    axis_base: Any = module.AxisIntegrator
    langevin_base: Any = module.AxisLangevinIntegrator
    csvr_base: Any = module.AxisCSVRIntegrator

    class NativeAxisIntegrator(_NativeAxes, axis_base):
        """:class:`omm_axes.AxisIntegrator` on the native backend (methods ``"splitting"`` and ``"paper"``)."""

        def __init__(self, timestep: Any, method: str = "paper", *, groups: Any = None,
                     constraint_tolerance: float = 1e-10, start_substeps: int = 4,
                     start_intervals: int = 2) -> None:  # fmt: skip
            if int(start_substeps) < 1 or int(start_intervals) < 1:
                raise ValueError("start_substeps and start_intervals must be at least 1")
            module.AxisIntegrator.__init__(
                self, _time(timestep, "timestep"), method, int(start_substeps), int(start_intervals)
            )
            self.setConstraintTolerance(float(constraint_tolerance))
            self._init_native(groups)

    class NativeAxisLangevinIntegrator(_NativeAxes, langevin_base):
        """:class:`omm_axes.AxisLangevinIntegrator` on the native backend."""

        def __init__(self, temperature: Any, frictionCoeff: Any, stepSize: Any, *, rotational_friction: Any = None,
                     seed: int = 0, groups: Any = None, constraint_tolerance: float = 1e-10) -> None:  # fmt: skip
            module.AxisLangevinIntegrator.__init__(
                self,
                to_md(temperature, "temperature", "temperature"),
                _rate(frictionCoeff, "frictionCoeff"),
                _time(stepSize, "stepSize"),
            )
            self.rotational_friction = rotational_friction
            self.setRandomNumberSeed(int(seed))
            self.setConstraintTolerance(float(constraint_tolerance))
            self._init_native(groups)

        def getTemperature(self) -> unit.Quantity:  # OpenMM's name
            return module.AxisLangevinIntegrator.getTemperature(self) * unit.kelvin

        def setTemperature(self, temperature: Any) -> None:  # OpenMM's name
            module.AxisLangevinIntegrator.setTemperature(self, to_md(temperature, "temperature", "temperature"))

        def getFriction(self) -> unit.Quantity:  # OpenMM's name
            return module.AxisLangevinIntegrator.getFriction(self) / unit.picosecond

        def setFriction(self, friction: Any) -> None:  # OpenMM's name
            module.AxisLangevinIntegrator.setFriction(self, _rate(friction, "friction"))

        def _get_rotational_friction(self) -> unit.Quantity:
            value = self.getRotationalFriction()
            return (module.AxisLangevinIntegrator.getFriction(self) if value < 0 else value) / unit.picosecond

        def _set_rotational_friction(self, friction: Any) -> None:
            self.setRotationalFriction(-1.0 if friction is None else _rate(friction, "rotational_friction"))

        rotational_friction = property(
            _get_rotational_friction, _set_rotational_friction, doc="gamma_r (the translational friction unless set)."
        )

        @property
        def seed_in_use(self) -> int:
            return int(self.getSeedInUse())

    class NativeAxisCSVRIntegrator(_NativeAxes, csvr_base):
        """:class:`omm_axes.AxisCSVRIntegrator` on the native backend."""

        def __init__(self, temperature: Any, relaxationTime: Any, stepSize: Any, *, seed: int = 0,
                     groups: Any = None, constraint_tolerance: float = 1e-10) -> None:  # fmt: skip
            module.AxisCSVRIntegrator.__init__(
                self,
                to_md(temperature, "temperature", "temperature"),
                to_md(relaxationTime, "time", "relaxationTime"),
                _time(stepSize, "stepSize"),
            )
            self.setRandomNumberSeed(int(seed))
            self.setConstraintTolerance(float(constraint_tolerance))
            self._init_native(groups)

        def getTemperature(self) -> unit.Quantity:  # OpenMM's name
            return module.AxisCSVRIntegrator.getTemperature(self) * unit.kelvin

        def setTemperature(self, temperature: Any) -> None:  # OpenMM's name
            module.AxisCSVRIntegrator.setTemperature(self, to_md(temperature, "temperature", "temperature"))

        def getRelaxationTime(self) -> unit.Quantity:
            return module.AxisCSVRIntegrator.getRelaxationTime(self) * unit.picosecond

        def setRelaxationTime(self, relaxation_time: Any) -> None:
            value = to_md(relaxation_time, "time", "relaxationTime")
            if not value > 0:
                raise ValueError(f"relaxationTime must be positive (ps), got {value}")
            module.AxisCSVRIntegrator.setRelaxationTime(self, value)

        @property
        def seed_in_use(self) -> int:
            return int(self.getSeedInUse())

    return NativeAxisIntegrator, NativeAxisLangevinIntegrator, NativeAxisCSVRIntegrator


_CLASSES: tuple[type, type, type] | None = None


def native_classes() -> tuple[type, type, type]:
    """(NativeAxisIntegrator, NativeAxisLangevinIntegrator, NativeAxisCSVRIntegrator), made once."""
    global _CLASSES
    if _CLASSES is None:
        _CLASSES = _classes()
    return _CLASSES


def __getattr__(name: str) -> Any:
    names = ("NativeAxisIntegrator", "NativeAxisLangevinIntegrator", "NativeAxisCSVRIntegrator")
    if name in names:
        return native_classes()[names.index(name)]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def make_native(public_name: str, args: tuple, kwargs: dict[str, Any]) -> Any:
    """The native integrator for the public class ``public_name`` with its own arguments, or None for Python.

    ``kwargs`` holds ``backend`` (default :data:`DEFAULT_BACKEND`); options that only the Python backend
    has (``kernels``, ``form``, ``correction``, the paper scheme's start) are accepted where their values
    change nothing in the
    splitting, and refused otherwise with one line naming the Python backend.
    """
    kwargs = dict(kwargs)
    backend = kwargs.pop("backend", None) or DEFAULT_BACKEND
    kernels = kwargs.pop("kernels", "auto")
    from omm_axes.core.kernels import KERNELS

    if kernels not in KERNELS:
        raise ValueError(f"unknown kernels {kernels!r}; choose one of: {', '.join(KERNELS)}")
    if public_name == "AxisIntegrator":
        method = args[1] if len(args) > 1 else kwargs.get("method", "paper")
        form = kwargs.pop("form", "lagrangian")
        method_options = kwargs.pop("method_options", None)
        # The splitting's axes are orthonormal by construction: its correction changes only round-off.
        correction = kwargs.pop("correction", "paper")
        if resolve_backend(backend, method, form, method_options, correction if method == "paper" else "paper") == (
            "python"
        ):
            return None
        if kwargs.pop("bodies", None) is not None:
            raise ValueError("give the rigid groups as groups=...: bodies= is a deprecated name of the Python backend")
        return native_classes()[0](*args, **kwargs)
    rotation = kwargs.pop("rotation", "composition")
    options = None if rotation == "composition" else {"rotation": rotation}
    if resolve_backend(backend, method_options=options) == "python":
        return None
    index = {"AxisLangevinIntegrator": 1, "AxisCSVRIntegrator": 2}[public_name]
    return native_classes()[index](*args, **kwargs)


def stands_for(public: type, candidate: type) -> bool:
    """Whether ``candidate`` is a native class that stands for the public class ``public``."""
    if _CLASSES is None or not isinstance(candidate, type):
        return False
    name = (public.__module__, public.__qualname__)
    if name == ("omm_axes.openmm.integrator", "AxisIntegrator"):
        return issubclass(candidate, _NativeAxes)
    if name == ("omm_axes.openmm.thermostats", "AxisLangevinIntegrator"):
        return issubclass(candidate, _CLASSES[1])
    if name == ("omm_axes.openmm.thermostats", "AxisCSVRIntegrator"):
        return issubclass(candidate, _CLASSES[2])
    return False


def main() -> int:
    """``python -m omm_axes.openmm.native``: one line saying whether the native backend can be used."""
    available, reason = native_status()
    print(
        "omm_axes: the native plugin is built and loaded"
        if available
        else f"omm_axes: {reason}; the Python backend is used"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
