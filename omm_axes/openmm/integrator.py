"""``AxisIntegrator``: the principal-axis integrator as a drop-in for ``openmm.app.Simulation``.

Swap one line of an ordinary OpenMM script::

    integrator = omm_axes.AxisIntegrator(2.1*femtoseconds, method="paper")  # was VerletIntegrator(2.1*femtoseconds)
    simulation = Simulation(topology, system, integrator, platform)

How it works. ``AxisIntegrator`` is an ``openmm.CustomIntegrator`` whose ``step`` is done in
Python: on the first call it finds its Context (automatically; ``bind(context)`` does it
explicitly), takes the rigid bodies from the System's constraint clusters, with their virtual
sites as massless body-fixed sites (:func:`~omm_axes.openmm.system.bodies_from_system`; clusters
that their constraints do not make rigid move by RATTLE in the splitting step,
:mod:`~omm_axes.openmm.hybrid`), and drives an :class:`~omm_axes.core.dynamics.AxisDynamics`
whose forces come from that same Context, on its platform. After every ``step`` the Context
holds the true site positions and velocities, its virtual sites lie exactly where their
definitions put them (written from the bodies, not recomputed), time and step count have
advanced exactly as a ``VerletIntegrator``'s would, so every reporter sees true values;
``computeSystemTemperature`` counts 6 degrees of freedom per non-linear body, 5 per linear
body, 3 per free particle, minus one per constraint of the flexible molecules, minus 3 with a
``CMMotionRemover``.

Whatever state the Context holds when a ``step`` begins, if it is not what this integrator
wrote (``setPositions``, ``setVelocitiesToTemperature``, a minimization, ``loadState``), it is
first constrained by OpenMM's own solver (``applyConstraints``, ``applyVelocityConstraints`` at
the integrator's constraint tolerance) and then projected onto rigid motion, so that this
integrator and OpenMM's constrained integrators start from the same state; the scheme's history
starts again. "What this integrator wrote" is the exact positions and velocities of its last write
(the Context's velocities are those it reports, see Thermostats).

Between-step Forces. ``CMMotionRemover``, ``MonteCarloBarostat`` and ``AndersenThermostat``,
which OpenMM's own integrators apply at the start of each step, are applied by this integrator
before each step, for rigid bodies (:mod:`~omm_axes.openmm.between_steps`); the other barostats
are refused at the first step with one line naming the Force.

Checkpoints. The integrator keeps its exact state and its scheme's history (the Runge-Kutta
start values or the predictor-corrector's Nordsieck vector), that is the
:class:`~omm_axes.core.checkpoint.DynamicsCheckpoint` of its dynamics, in per-particle and
global variables of the CustomIntegrator, which OpenMM writes into checkpoints:
``simulation.saveCheckpoint`` / ``loadCheckpoint`` continue a run bit-identically on the same
platform (on the CPU platform with one thread: with several, OpenMM's own force summation order
varies between calls). The number of variables comes from the scheme's
:class:`~omm_axes.core.checkpoint.HistoryLayout`, known from the settings alone.

The paper scheme and OpenMM's step. One ``step`` is always one step of the integrator's step
size h, so that time and step count match a ``VerletIntegrator``. The Runge-Kutta start therefore
uses ``start_substeps`` RK5 substeps of h / ``start_substeps`` per step (4: 0.525 fs at 2.1 fs,
the paper's 0.52 fs) for ``start_intervals`` steps (2: 8 start values, the paper uses 7 + the
initial one), then the seventh-order predictor-corrector at h.

Thermostats. :class:`~omm_axes.openmm.thermostats.AxisLangevinIntegrator` and
:class:`~omm_axes.openmm.thermostats.AxisCSVRIntegrator` are this integrator with
``method="splitting"`` and a rigid-body thermostat in the middle of the step
(:mod:`omm_axes.core.thermostats`); :meth:`AxisIntegrator.diagnostics` splits the temperature
into translation and rotation. They write the half-step velocities into the Context
(:meth:`~omm_axes.core.dynamics.AxisDynamics.reported_velocities`, eq. (1) of
:mod:`omm_axes.core.schemes.thermostatted`) and keep the step-boundary state themselves; what
they wrote is what the check above compares, so reading it back is no foreign state, and velocities
that are foreign are taken as half-step ones (the boundary state is rebuilt from them at the
positions, :meth:`~omm_axes.core.dynamics.AxisDynamics.take_half_step_velocities`).

What OpenMM cannot see. The dynamics live in Python: stepping this integrator from C++ (inside a
``CompoundIntegrator``, or a copy made by an XML round trip) cannot work. Its OpenMM-side program
therefore sets all velocities to 1e200, so that kinetic energies become infinite (a
``StateDataReporter`` stops with "Energy is infinite"), and the next Python ``step`` raises.
Copying or pickling the integrator raises TypeError.
"""

from __future__ import annotations

import dataclasses
import gc
import sys
import warnings
import weakref
import zlib
from collections.abc import Mapping
from typing import Any, NoReturn

import numpy as np
import openmm
import openmm.unit as unit
from numpy.typing import NDArray

from omm_axes.core.checkpoint import DynamicsCheckpoint, SchemeHistory
from omm_axes.core.dynamics import AxisDynamics, IntegrationError
from omm_axes.core.forms import FORMS
from omm_axes.core.kernels import resolve_kernels
from omm_axes.core.rigidbody import RigidBody
from omm_axes.core.schemes import METHODS, PREDICTOR_CORRECTORS
from omm_axes.core.settings import validate_settings
from omm_axes.openmm.between_steps import GLOBAL_VARIABLES as _BETWEEN_STEP_VARIABLES
from omm_axes.openmm.between_steps import BetweenStepAction, MonteCarloVolumeMove, between_step_actions
from omm_axes.openmm.forces import _HAS_DIRECT_COPY, OpenMMForces
from omm_axes.openmm.hybrid import hybrid_settings
from omm_axes.openmm.system import SystemBodies, bodies_from_system
from omm_axes.units import BOLTZMANN, to_md

__all__ = ["AxisIntegrator"]

_KIND = "axes_kind"  # which integrator, with which variables, wrote the variables (always the first)
_NATIVE = "axes_native_steps"
_SERIAL = "axes_serial"
_STEPS_TAKEN = "axes_steps_taken"
_N_HISTORY = "axes_history_rows"
_HAS_NORDSIECK = "axes_has_nordsieck"
_MAX_DEVIATION = "axes_max_deviation"
_MAX_DEVIATION_BEFORE = "axes_max_deviation_before"
_FORCE_EVALUATIONS = "axes_force_evaluations"
# The settings a checkpoint must match to continue: names as 1 + their index in the registry
# (0: none, for the variant of a Runge-Kutta method), and the step (ps).
_METHOD = "axes_method"
_VARIANT = "axes_variant"
_FORM = "axes_form"
_TIMESTEP = "axes_timestep"
_STORE = "axes_store{}"
_BODY_COORDINATES = "axes_body_coordinates"  # x_ik of every site
_LAMBDAS = "axes_lambdas"  # lambda_k of each body, on its first site
_EXACT_ROUND_TRIP = {"Reference", "CPU"}  # platforms that return positions exactly as set


def _code(name: str | None, registry: Mapping[str, Any]) -> float:
    """A registry name as a number for a global variable: 1 + its index, 0 for None."""
    return 0.0 if name is None else float(list(registry).index(name) + 1)


def _name(code: float, registry: Mapping[str, Any]) -> str | None:
    """Inverse of :func:`_code`; a code outside the registry reads as its number, which matches nothing."""
    names = list(registry)
    index = int(code) - 1
    if index < 0:
        return None
    return names[index] if index < len(names) else f"#{int(code)}"


class AxisIntegrationError(IntegrationError, openmm.OpenMMException):
    """A blown-up integration: both an :class:`~omm_axes.core.dynamics.IntegrationError` (a
    ``FloatingPointError``) and an ``openmm.OpenMMException``, as OpenMM's own integrators raise.

    The message names OpenMM's step count; the Context holds the last good state.
    """

    def __init__(self, error: IntegrationError, step: int):
        super().__init__(step, error.time, error.timestep, error.detail, error.speed)


class _PermutedForces:
    """A Context's forces for sites ordered body by body (particles of a body may be scattered)."""

    def __init__(self, backend: OpenMMForces, order: NDArray[np.intp]):
        self.backend = backend
        self.order = order
        self._positions = np.empty((order.size, 3))

    def compute(self, positions: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
        self._positions[self.order] = positions
        energy, forces = self.backend.compute(self._positions)
        return energy, forces[self.order]

    def compute_forces(self, positions: NDArray[np.float64]) -> NDArray[np.float64]:
        self._positions[self.order] = positions
        return self.backend.compute_forces(self._positions)[self.order]


# The public classes that choose their backend when made (omm_axes.openmm.native): (module, name).
_BACKEND_CLASSES = {
    ("omm_axes.openmm.integrator", "AxisIntegrator"),
    ("omm_axes.openmm.thermostats", "AxisLangevinIntegrator"),
    ("omm_axes.openmm.thermostats", "AxisCSVRIntegrator"),
}


class _Backends(type(openmm.CustomIntegrator)):  # type: ignore[misc]
    """isinstance and issubclass count the native backend's classes as the public ones they stand for."""

    def __instancecheck__(cls, instance: Any) -> bool:
        return type.__instancecheck__(cls, instance) or _stands_for(cls, type(instance))

    def __subclasscheck__(cls, subclass: Any) -> bool:
        return type.__subclasscheck__(cls, subclass) or _stands_for(cls, subclass)


def _stands_for(public: type, candidate: type) -> bool:
    native = sys.modules.get("omm_axes.openmm.native")  # no native class exists before it is imported
    return native is not None and native.stands_for(public, candidate)


class AxisIntegrator(openmm.CustomIntegrator, metaclass=_Backends):
    """Rigid-body dynamics in principal-axis coordinates (Perram & Petersen) for ``openmm.app.Simulation``.

    Parameters
    ----------
    timestep : float or Quantity
        Step size h (ps, or a time quantity), as for ``VerletIntegrator``.
    method : {None, "paper", "rk5", "rk4", "splitting"}
        None (the default): ``"paper"`` for a System of rigid bodies and free particles, ``"splitting"``
        where it has flexible parts (:mod:`omm_axes.openmm.hybrid`), decided when the Context is taken up.
        ``"paper"``: RK5 start, then the seventh-order predictor-corrector (Gear's in the
        Lagrangian form, one force evaluation per step; see :mod:`omm_axes.core.schemes`).
        ``"splitting"``: the symplectic, time-reversible second-order splitting with exact
        rotor flows (:mod:`omm_axes.core.splitting`), one force evaluation per step, stable at
        longer steps; Lagrangian form only.
    form : {"lagrangian", "hamiltonian"}
        Equations (3.11)-(3.14) or (3.17)-(3.21).
    correction : {"paper", "exact", None}
        Section-4 correction after every step ((4.1)-(4.4)), exact orthonormalization, or none.
    groups : sequence of sequences of int, optional
        Explicit rigid groups of particle indices; by default the constraint clusters of the
        System (as for :func:`~omm_axes.openmm.system.bodies_from_system`). ``bodies`` elsewhere in
        the package means :class:`~omm_axes.core.rigidbody.RigidBody` objects.
    bodies : sequence of sequences of int, optional
        Deprecated name of ``groups`` (a ``DeprecationWarning``; removed in the next release).
    start_substeps, start_intervals : int
        RK5 start of the paper scheme: substeps of h / start_substeps for start_intervals steps.
    constraint_tolerance : float
        Tolerance of OpenMM's constraint solver when a foreign state is first made rigid.
    method_options : dict, optional
        Passed to the scheme (e.g. ``{"variant": "adams", "corrector_iterations": 2}``).
    kernels : {"auto", "numba", "numpy"}
        The per-step work compiled with numba or the NumPy reference (see
        :class:`~omm_axes.core.dynamics.AxisDynamics`); ``"auto"`` takes numba when it can be imported.
    backend : {"auto", "native", "python"}
        ``"native"``: the compiled OpenMM plugin steps inside OpenMM (:mod:`omm_axes.openmm.native`;
        method ``"splitting"``, Lagrangian form); ``"python"``: this CustomIntegrator driven from Python;
        ``"auto"``: the Python backend for now (the native one does not yet hold flexible constraint
        clusters, and the System is not known when the integrator is made). Not given:
        ``$OMM_AXES_BACKEND``, else ``"auto"``.

    Examples
    --------
    >>> from openmm import unit
    >>> integrator = AxisIntegrator(2.1 * unit.femtoseconds, method="paper")
    >>> integrator.getStepSize()
    Quantity(value=0.0021, unit=picosecond)
    """

    def __init__(
        self,
        timestep: Any,
        method: str | None = None,
        *,
        form: str = "lagrangian",
        correction: str | None = "paper",
        groups: Any = None,
        start_substeps: int = 4,
        start_intervals: int = 2,
        constraint_tolerance: float = 1e-10,
        method_options: dict[str, Any] | None = None,
        bodies: Any = None,
        kernels: str = "auto",
        backend: str | None = None,  # chosen in __new__
    ):
        resolve_kernels(kernels)  # refuses a bad choice before anything is built
        self._kernels = kernels
        if bodies is not None:
            if groups is not None:
                raise ValueError("give the rigid groups once, as groups=...: bodies= is its deprecated name")
            warnings.warn(
                "AxisIntegrator(bodies=...) is renamed AxisIntegrator(groups=...); bodies= goes in the next release",
                DeprecationWarning,
                stacklevel=2,
            )
            groups = bodies
        h = to_md(timestep, "time", "timestep")
        if h <= 0:
            raise ValueError(f"timestep must be positive, got {h} ps")
        if int(start_substeps) < 1 or int(start_intervals) < 1:
            raise ValueError("start_substeps and start_intervals must be at least 1")
        # Everything is checked before anything is built.
        self._method_defaulted = method is None
        method = "paper" if method is None else method
        self._settings = validate_settings(
            method,
            form,
            correction,
            h,
            h / int(start_substeps),
            int(start_substeps) * int(start_intervals),
            method_options,
        )
        layout = self._settings.history_layout
        # Per particle, the compact state holds at most 6 numbers (two Vec3 variables), a history
        # row 6 too, or 3 for a history of positions only (Gear's).
        self._row_slots = layout.values_per_site // 3
        super().__init__(h)
        self.setConstraintTolerance(float(constraint_tolerance))
        for name in (
            _KIND,
            _NATIVE,
            _SERIAL,
            _STEPS_TAKEN,
            _N_HISTORY,
            _HAS_NORDSIECK,
            _MAX_DEVIATION,
            _MAX_DEVIATION_BEFORE,
            _FORCE_EVALUATIONS,
            _METHOD,
            _VARIANT,
            _FORM,
            _TIMESTEP,
            *_BETWEEN_STEP_VARIABLES,  # the barostat's state, so that checkpoints continue it
        ):
            self.addGlobalVariable(name, 0.0)
        # The bodies' shapes, so that a restored run uses them bit for bit. They come first: OpenMM
        # restores variables by position, and these sit at the same place whatever the settings.
        self.addPerDofVariable(_BODY_COORDINATES, 0.0)
        self.addPerDofVariable(_LAMBDAS, 0.0)
        self._n_store = 2 + self._row_slots * layout.rows
        for k in range(self._n_store):
            self.addPerDofVariable(_STORE.format(k), 0.0)
        # Run only if OpenMM steps this integrator itself: make that impossible to miss.
        self.addComputeGlobal(_NATIVE, f"{_NATIVE} + 1")
        self.addComputePerDof("v", "1e200")
        self._start_substeps = int(start_substeps)
        self._groups = None if groups is None else [list(map(int, group)) for group in groups]
        self._context_ref: weakref.ReferenceType[openmm.Context] | None = None
        self._dynamics: AxisDynamics | None = None
        self._system_bodies: SystemBodies | None = None
        self._serial: float | None = None
        self._written: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
        self._check_buffers: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
        self._exact_round_trip = False
        self._shapes_stored = False
        self._between_steps: list[BetweenStepAction] = []

    #: The native backend's classes (omm_axes.openmm.native) say "native".
    backend = "python"

    def __new__(cls, *args: Any, **kwargs: Any) -> Any:
        if (cls.__module__, cls.__qualname__) in _BACKEND_CLASSES:
            from omm_axes.openmm.native import make_native

            integrator = make_native(cls.__qualname__, args, kwargs)
            if integrator is not None:
                return integrator  # the plugin's class: __init__ below is not called
        return super().__new__(cls)

    # -- copying is refused: the Python state cannot travel -------------------------------------

    def __copy__(self, *args: Any) -> NoReturn:
        raise TypeError("AxisIntegrator cannot be copied or serialized: its dynamics run in Python; make a new one")

    __deepcopy__ = __getstate__ = __reduce__ = __reduce_ex__ = __copy__

    def _engine(self) -> tuple[AxisDynamics, SystemBodies]:
        """The dynamics and the bodies found in the System, once built."""
        if self._dynamics is None or self._system_bodies is None:
            raise RuntimeError("the integrator has not taken up its Context yet: call prepare() or step()")
        return self._dynamics, self._system_bodies

    # -- binding -----------------------------------------------------------------------------------

    def bind(self, context: openmm.Context) -> None:
        """Attach to ``context`` (done automatically on the first ``step``)."""
        if context.getIntegrator() is not self:
            raise ValueError("this context was built with another integrator")
        self._context_ref = weakref.ref(context)
        self._dynamics = None
        self._serial = None

    def _context(self) -> openmm.Context:
        self._check_not_stepped_natively()
        context = None if self._context_ref is None else self._context_ref()
        if context is None:
            for referrer in gc.get_referrers(self):
                if isinstance(referrer, openmm.Context) and referrer.getIntegrator() is self:
                    self.bind(referrer)
                    context = referrer
                    break
        if context is None:
            raise RuntimeError(
                "AxisIntegrator is not attached to a Context; create one with Simulation(...) or "
                "openmm.Context(system, integrator), or call integrator.bind(context)"
            )
        return context

    def _build(
        self, context: openmm.Context, positions: NDArray[np.float64], shapes_from_checkpoint: bool = False
    ) -> None:
        system = context.getSystem()
        if not positions.any():  # a Context reads as all zeros until setPositions; no body has that shape
            raise openmm.OpenMMException(
                "Particle positions have not been set: call context.setPositions(...) "
                "(simulation.context.setPositions) before step()"
            )
        found = bodies_from_system(system, positions, self._groups)
        if shapes_from_checkpoint:
            found = self._stored_shapes(found)
        settings, method_options = hybrid_settings(self._settings, found, system, self, self._method_defaulted)
        self._settings = settings
        self._row_slots = settings.history_layout.values_per_site // 3
        self._system_bodies = found
        backend = OpenMMForces(None, context=context)
        forces = backend if found.identity_order else _PermutedForces(backend, found.order)
        self._dynamics = AxisDynamics(
            found.bodies,
            forces,
            method=settings.method,
            timestep=settings.timestep,
            start_timestep=settings.start_timestep,
            start_steps=settings.start_steps,
            form=settings.form,
            correction=settings.correction,
            method_options=method_options,
            kernels=self._kernels,
        )
        self._dynamics.molecules = found.molecules
        try:
            # CMMotionRemover, MonteCarloBarostat, AndersenThermostat: applied before each step; others refused here.
            self._between_steps = between_step_actions(system.getForces(), context, self._dynamics, self)
        except ValueError:
            self._dynamics = None
            raise
        self._exact_round_trip = context.getPlatform().getName() in _EXACT_ROUND_TRIP
        self._shapes_stored = False

    def _store_shapes(self) -> None:
        dynamics, found = self._engine()
        bodies, order = found.bodies, found.order
        coordinates = np.zeros((order.size, 3))
        lambdas = np.zeros((order.size, 3))
        coordinates[order] = np.concatenate([body.body_coordinates for body in bodies])
        first_sites = order[dynamics.bodies.site_start]
        lambdas[first_sites] = np.array([body.lambdas for body in bodies])
        self.setPerDofVariableByName(_BODY_COORDINATES, coordinates)
        self.setPerDofVariableByName(_LAMBDAS, lambdas)
        self._shapes_stored = True

    def _stored_shapes(self, found: SystemBodies) -> SystemBodies:
        """The bodies of ``found`` with the shapes a checkpoint carries (same clusters, same order)."""
        coordinates = np.asarray(self.getPerDofVariableByName(_BODY_COORDINATES))[found.order]
        lambdas = np.asarray(self.getPerDofVariableByName(_LAMBDAS))[found.order]
        bodies, start = [], 0
        for body in found.bodies:
            stop = start + body.n_sites
            bodies.append(RigidBody.from_principal_frame(body.masses, lambdas[start], coordinates[start:stop]))
            start = stop
        return dataclasses.replace(found, bodies=bodies)

    # -- state exchange with the Context ---------------------------------------------------------

    def _read(
        self, context: openmm.Context, out: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], openmm.State]:
        """Positions (nm) and velocities (nm/ps) of the Context in one ``getState``, into ``out`` if given.

        The arrays are filled by the wrapper's own ``memcpy`` (as :mod:`omm_axes.openmm.forces`
        reads forces), without the Quantity wrapping of ``asNumpy=True``.
        """
        state = context.getState(getPositions=True, getVelocities=True)
        n = context.getSystem().getNumParticles() if out is None else len(out[0])
        positions, velocities = (np.empty((n, 3)), np.empty((n, 3))) if out is None else out
        if _HAS_DIRECT_COPY:
            state._getVectorAsNumpy(openmm.State.Positions, positions)
            state._getVectorAsNumpy(openmm.State.Velocities, velocities)
        else:
            positions[...] = state.getPositions(asNumpy=True)._value
            velocities[...] = state.getVelocities(asNumpy=True)._value
        return positions, velocities, state

    def _check_not_stepped_natively(self) -> None:
        if self.getGlobalVariableByName(_NATIVE) != 0:
            raise RuntimeError(
                "this AxisIntegrator was stepped by OpenMM itself (inside a CompoundIntegrator, or an XML copy); "
                "its rigid-body dynamics run in Python, so that state is invalid: use it directly in a Simulation"
            )

    def _synchronize(self, context: openmm.Context) -> float:
        """Take up whatever changed in the Context since the last write; returns the Context's time (ps)."""
        self._check_not_stepped_natively()
        # One read per call, into buffers kept for it: setPositions, setVelocities (and so
        # setVelocitiesToTemperature, minimizeEnergy, applyConstraints) leave no other trace in the
        # Context, neither in its step count and time nor in the integrator's variables.
        if self._check_buffers is None or len(self._check_buffers[0]) != context.getSystem().getNumParticles():
            n = context.getSystem().getNumParticles()
            self._check_buffers = (np.empty((n, 3)), np.empty((n, 3)))
        positions, velocities, state = self._read(context, self._check_buffers)
        serial = self.getGlobalVariableByName(_SERIAL)
        restoring = serial != self._serial and serial > 0
        if restoring:
            self._check_kind()
        if self._dynamics is None:
            self._build(context, positions.copy(), shapes_from_checkpoint=restoring)
        if restoring:
            self._restore(context)
        elif (
            serial != self._serial
            or self._written is None
            or not (np.array_equal(positions, self._written[0]) and np.array_equal(velocities, self._written[1]))
        ):
            self._project(context)
        return state.getTime().value_in_unit(unit.picosecond)  # neither restoring nor projecting changes it

    def _kind_code(self) -> float:
        """A number for this class and its global variables, so that a checkpoint of another is recognised.

        The per-particle variables are left out: their first ones (the shapes and the state) sit at
        the same place whatever the method, and a checkpoint of other settings continues from them.
        """
        layout = f"{type(self).__qualname__}:{self.getNumGlobalVariables()}"
        return float(zlib.crc32(layout.encode()))

    def _check_kind(self) -> None:
        """Refuse variables (a checkpoint or state file) written by another kind of integrator."""
        if self.getGlobalVariableByName(_KIND) != self._kind_code():
            raise ValueError(
                f"this checkpoint or state was saved with another kind of integrator than this {type(self).__name__} "
                "(or another version): load it into the integrator that saved it, or take only positions and "
                "velocities from a state file with context.setState"
            )

    def _project(self, context: openmm.Context) -> None:
        """Make the Context's state rigid with OpenMM's solver, then project it onto rigid motion."""
        tolerance = self.getConstraintTolerance()
        _, found = self._engine()
        # OpenMM's solver returns NaN for dependent constraints (all pair distances of a planar or
        # larger cluster); the projection onto the exact constrained shapes makes such starts rigid alone.
        if context.getSystem().getNumConstraints() and found.constraints_independent:
            context.applyConstraints(tolerance)
            context.applyVelocityConstraints(tolerance)
        positions, velocities, state = self._read(context)
        dynamics, found = self._engine()
        order = found.order
        dynamics.set_site_state(positions[order], velocities[order])
        if dynamics.reports_half_step:
            dynamics.take_half_step_velocities()  # velocities handed in are half-step ones, as reported
        dynamics.time = state.getTime().value_in_unit(unit.picosecond)
        dynamics.step_count = context.getStepCount()
        # The Context shows the rigid start at once (reporters, getState before the first step).
        self._write(context, dynamics.time, dynamics.step_count)

    def _store(self, context: openmm.Context) -> None:
        """Write the dynamics' checkpoint into the CustomIntegrator's variables (they go into OpenMM's checkpoints)."""
        if not self._shapes_stored:
            self._store_shapes()
        dynamics, found = self._engine()
        checkpoint = dynamics.checkpoint()
        rows = checkpoint.history.rows
        n_particles = found.n_particles
        slot = 0
        for vector, slots in [(checkpoint.state, 2)] + [(row, self._row_slots) for row in rows]:
            if vector.size == 3 * slots * n_particles and vector.flags.c_contiguous:
                padded = vector  # fills its slots exactly (e.g. planar three-site bodies): no copy
            else:
                padded = np.zeros(3 * slots * n_particles)
                padded[: vector.size] = vector
            for part in padded.reshape(slots, n_particles, 3):
                self.setPerDofVariableByName(_STORE.format(slot), part)
                slot += 1
        self.setGlobalVariableByName(_STEPS_TAKEN, checkpoint.history.steps_taken)
        self.setGlobalVariableByName(_N_HISTORY, len(rows))
        self.setGlobalVariableByName(_HAS_NORDSIECK, 1.0 if checkpoint.history.nordsieck is not None else 0.0)
        self.setGlobalVariableByName(_MAX_DEVIATION, checkpoint.max_deviation)
        self.setGlobalVariableByName(_MAX_DEVIATION_BEFORE, checkpoint.max_deviation_before)
        self.setGlobalVariableByName(_FORCE_EVALUATIONS, checkpoint.force_evaluations)
        self.setGlobalVariableByName(_METHOD, _code(checkpoint.method, METHODS))
        self.setGlobalVariableByName(_VARIANT, _code(checkpoint.variant, PREDICTOR_CORRECTORS))
        self.setGlobalVariableByName(_FORM, _code(checkpoint.form, FORMS))
        self.setGlobalVariableByName(_TIMESTEP, checkpoint.timestep)

    def _restore(self, context: openmm.Context) -> None:
        """Continue from the checkpoint that OpenMM put into the integrator's variables."""
        dynamics, _ = self._engine()
        form = dynamics.form
        self._serial = self.getGlobalVariableByName(_SERIAL)
        settings = dict(
            method=str(_name(self.getGlobalVariableByName(_METHOD), METHODS)),
            variant=_name(self.getGlobalVariableByName(_VARIANT), PREDICTOR_CORRECTORS),
            form=str(_name(self.getGlobalVariableByName(_FORM), FORMS)),
            timestep=self.getGlobalVariableByName(_TIMESTEP),
        )
        if (settings["method"], settings["variant"], settings["form"], settings["timestep"]) != (
            dynamics.method,
            dynamics.variant,
            form.name,
            dynamics.timestep,
        ):
            # Made with other settings: the rigid state it holds is valid, the scheme's history is not.
            # Continue from the state in the Context (the sites as that integrator wrote them).
            self._project(context)
            return

        def vector(first: int, slots: int, size: int) -> NDArray[np.float64]:
            parts = [np.asarray(self.getPerDofVariableByName(_STORE.format(first + j))).ravel() for j in range(slots)]
            return np.concatenate(parts)[:size]

        n_rows = int(self.getGlobalVariableByName(_N_HISTORY))
        row_size = form.compact_size(dynamics.history_layout.vectors)
        rows = [vector(2 + k * self._row_slots, self._row_slots, row_size) for k in range(n_rows)]
        state = context.getState()
        checkpoint = DynamicsCheckpoint(
            time=state.getTime().value_in_unit(unit.picosecond),
            step_count=context.getStepCount(),
            state=vector(0, 2, form.compact_size()),
            history=SchemeHistory.from_rows(
                int(self.getGlobalVariableByName(_STEPS_TAKEN)),
                rows,
                nordsieck=self.getGlobalVariableByName(_HAS_NORDSIECK) > 0,
            ),
            max_deviation=self.getGlobalVariableByName(_MAX_DEVIATION),
            max_deviation_before=self.getGlobalVariableByName(_MAX_DEVIATION_BEFORE),
            force_evaluations=int(self.getGlobalVariableByName(_FORCE_EVALUATIONS)),
            **settings,
        )
        dynamics.restore(checkpoint)
        positions, velocities, _ = self._read(context)
        self._written = (positions, velocities)

    def _write(self, context: openmm.Context, time: float, step_count: int) -> None:
        dynamics, found = self._engine()
        if found.identity_order:
            positions, velocities = dynamics.site_positions(), dynamics.reported_site_velocities()
        else:
            order = found.order
            positions = np.empty((order.size, 3))
            velocities = np.empty((order.size, 3))
            positions[order] = dynamics.site_positions()
            velocities[order] = dynamics.reported_site_velocities()
        context.setPositions(positions)
        context.setVelocities(velocities)
        context.setTime(time)
        context.setStepCount(step_count)
        self._store(context)
        self.setGlobalVariableByName(_KIND, self._kind_code())
        self._serial = (self._serial or 0.0) + 1.0
        self.setGlobalVariableByName(_SERIAL, self._serial)
        if self._exact_round_trip:
            self._written = (positions, velocities)
        else:
            read_positions, read_velocities, _ = self._read(context)
            self._written = (read_positions, read_velocities)

    # -- the OpenMM protocol ------------------------------------------------------------------------

    def step(self, steps: int) -> None:
        """Advance ``steps`` steps of the step size; time and step count advance as for VerletIntegrator."""
        steps = int(steps)
        if steps < 0:
            raise ValueError(f"steps must be non-negative, got {steps}")
        context = self._context()
        time = self._synchronize(context)
        dynamics, _ = self._engine()
        h = self.getStepSize().value_in_unit(unit.picosecond)
        step_count = context.getStepCount()
        if h != dynamics.settings.timestep:
            # setStepSize() since the last step: the scheme restarts from the current state at the new step.
            dynamics.set_timestep(h, h / self._start_substeps)
            self._settings = dynamics.settings
        try:
            for _ in range(steps):
                for action in self._between_steps:  # as OpenMM's updateContextState, before the step
                    action.apply(step_count)
                substeps = max(1, int(round(h / dynamics.next_timestep)))
                dynamics.step(substeps)
                time += h
                step_count += 1
                self._after_step(step_count)
        except IntegrationError as error:
            dynamics.step_count = step_count
            self._write(context, dynamics.time, step_count)
            raise AxisIntegrationError(error, step_count + 1) from error
        except BaseException:
            # The force evaluations left their trial positions in the Context: show the last
            # stored state instead, so that going on starts from it (at the time it has reached).
            dynamics.step_count = step_count
            self._write(context, dynamics.time, step_count)
            raise
        dynamics.time, dynamics.step_count = time, step_count
        self._write(context, time, step_count)

    def _after_step(self, step_count: int) -> None:
        """Called after every step with the step count reached (a monitor's hook); nothing here."""

    def computeSystemTemperature(self) -> unit.Quantity:  # OpenMM's name (its reporters call it)
        """Instantaneous temperature with the rigid bodies' degrees of freedom (used by StateDataReporter)."""
        kinetic = self.kinetic_energies()["kinetic"]
        return 2.0 * kinetic / (self.degrees_of_freedom * BOLTZMANN) * unit.kelvin

    # -- the package's own API -----------------------------------------------------------------------

    @property
    def dynamics(self) -> AxisDynamics:
        """The underlying engine (after the first ``step`` or :meth:`prepare`)."""
        if self._dynamics is None:
            self.prepare()
        return self._engine()[0]

    def prepare(self) -> None:
        """Find the bodies and take the Context's state now rather than at the first ``step``."""
        self._synchronize(self._context())

    @property
    def degrees_of_freedom(self) -> int:
        """6 per non-linear body, 5 per linear body, 3 per free or flexible particle, minus 1 per constraint of the
        flexible molecules, minus 3 with a CMMotionRemover: OpenMM's count."""
        dynamics = self.dynamics
        found = self._engine()[1]
        return dynamics.bodies.degrees_of_freedom - found.removed_degrees_of_freedom - found.n_flexible_constraints

    def _part_degrees_of_freedom(self) -> dict[str, int]:
        """Degrees of freedom of translation (3 per body, minus 1 per constraint of the flexible molecules, minus 3
        with a CMMotionRemover) and rotation."""
        dynamics, found = self._engine()
        n_bodies = dynamics.bodies.n_bodies
        return {
            "translational": 3 * n_bodies - found.removed_degrees_of_freedom - found.n_flexible_constraints,
            "rotational": dynamics.bodies.degrees_of_freedom - 3 * n_bodies,
        }

    def _temperatures(self, kinetic: Mapping[str, float]) -> dict[str, float]:
        """2 K / (n k_B) of the whole and of each part (K; NaN for a part without degrees of freedom)."""
        result = {"temperature": 2.0 * kinetic["kinetic"] / (self.degrees_of_freedom * BOLTZMANN)}
        for part, dof in self._part_degrees_of_freedom().items():
            result[f"temperature_{part}"] = (
                2.0 * kinetic[f"kinetic_{part}"] / (dof * BOLTZMANN) if dof > 0 else float("nan")
            )
        return result

    def kinetic_energies(self) -> dict[str, float]:
        """Translational, rotational and total kinetic energy of the velocities in the Context (kJ/mol).

        Those of :meth:`~omm_axes.core.dynamics.AxisDynamics.reported_velocities`: the state's for
        the NVE schemes, the half-step ones for the thermostatted integrators.
        """
        self._synchronize(self._context())
        return self._engine()[0].reported_kinetic_energies()

    def diagnostics(self) -> dict[str, Any]:
        """Constraint deviation (stored and before the correction), kinetic energy split, temperatures, counters.

        ``kinetic_translational`` and ``kinetic_rotational`` (kJ/mol) split the kinetic energy;
        ``temperature_translational`` and ``temperature_rotational`` (K) are 2 K / (n k_B) of each
        part with its own count ``degrees_of_freedom_translational`` (3 per body, minus 3 with a
        ``CMMotionRemover``) and ``degrees_of_freedom_rotational`` (3 per non-linear body, 2 per
        linear one); ``temperature`` is that of the whole (:meth:`computeSystemTemperature`).
        All are of the velocities in the Context (:meth:`kinetic_energies`); where those are
        half-step ones (the thermostatted integrators), ``temperature_boundary``,
        ``temperature_boundary_translational`` and ``temperature_boundary_rotational`` are the same of
        the step-boundary momenta, which read low by O((omega h)^2).
        With a MonteCarloBarostat also its attempts, acceptances and volume scale (nm^3).
        """
        self._synchronize(self._context())
        dynamics, found = self._engine()
        result: dict[str, Any] = dict(dynamics.diagnostics())
        kinetic = dynamics.reported_kinetic_energies()
        result.update(kinetic)
        temperatures = self._temperatures(kinetic)
        result["temperature"] = temperatures["temperature"]
        for part in ("translational", "rotational"):
            result[f"degrees_of_freedom_{part}"] = self._part_degrees_of_freedom()[part]
            result[f"temperature_{part}"] = temperatures[f"temperature_{part}"]
        if dynamics.reports_half_step:
            for name, value in self._temperatures(dynamics.kinetic_energies()).items():
                result[name.replace("temperature", "temperature_boundary")] = value
        for action in self._between_steps:
            if isinstance(action, MonteCarloVolumeMove):
                result.update(action.statistics())
        return result
