"""Run engines: one run of a model (NVE, NVT or NPT), stepped and observed the same way whatever integrates it.

:class:`RunEngine` is the interface the runs drive (``step``, ``observe``, ``positions_velocities``,
``diagnostics``, ``write_start``, ``save_checkpoint``, ``load_checkpoint``); there is one class per kind of
run:

:class:`NumpyEngine`
    :class:`~omm_axes.core.dynamics.AxisDynamics` with the model's NumPy force backend.
:class:`AxisIntegratorEngine`
    :class:`~omm_axes.openmm.integrator.AxisIntegrator` in an OpenMM ``Simulation``.
:class:`VerletEngine`
    OpenMM's ``VerletIntegrator`` (NVE) or ``LangevinMiddleIntegrator`` (NVT; with a
    ``MonteCarloBarostat`` for NPT) with the System's constraints, started at the leapfrog
    velocities of the same rigid state.

The ensemble of a run is an :class:`Ensemble`: for the principal-axis engines NVT is the splitting
with the Langevin or the stochastic-velocity-rescaling thermostat of
:mod:`omm_axes.core.thermostats` (``AxisLangevinIntegrator``, ``AxisCSVRIntegrator`` on OpenMM
platforms).

What an engine needs from the model is a :class:`RunModel`. Temperatures follow OpenMM's count of
degrees of freedom (:func:`degrees_of_freedom`), the one ``StateDataReporter`` and
``AxisIntegrator.computeSystemTemperature`` use.

Checkpoints are dictionaries of arrays (saved with :func:`numpy.savez`): OpenMM's own checkpoint of
the Context for the OpenMM engines (the AxisIntegrator keeps its scheme's history in it), the fields
of :class:`~omm_axes.core.checkpoint.DynamicsCheckpoint` for the NumPy engine. Loaded into an engine
built with the same settings, the run continues bit-identically on the same platform (on CPU with
one thread).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from omm_axes.core.checkpoint import DynamicsCheckpoint, SchemeHistory
from omm_axes.core.correction import max_constraint_deviation
from omm_axes.core.dynamics import AxisDynamics
from omm_axes.core.rigidbody import RigidBody, RigidBodySet
from omm_axes.forces import ForceBackend
from omm_axes.units import BOLTZMANN

__all__ = [
    "ENSEMBLES",
    "THERMOSTATS",
    "AxisIntegratorEngine",
    "Ensemble",
    "NumpyEngine",
    "RunEngine",
    "RunModel",
    "VerletEngine",
    "add_barostat",
    "degrees_of_freedom",
    "dynamics_checkpoint_arrays",
    "leapfrog_start",
]


#: Ensembles of a run and the thermostats of its principal-axis engines.
ENSEMBLES = ("nve", "nvt", "npt")
THERMOSTATS = ("langevin", "csvr")


@dataclass(frozen=True)
class Ensemble:
    """The ensemble of a run (MD units).

    Attributes
    ----------
    kind : {"nve", "nvt", "npt"}
    thermostat : {"langevin", "csvr", "andersen"}
        Langevin (translational and rotational friction ``friction``) or stochastic velocity
        rescaling (relaxation time 1 / ``friction``) in the integrator; ``"andersen"``: the System's
        own ``AndersenThermostat``, which every integrator applies between steps (none is added).
    temperature : float
        Heat bath (K).
    friction : float
        1/ps.
    pressure : float or None
        bar (NPT).
    seed : int
        Random number seed of the thermostat (non-zero: a run and its resumption draw alike).
    """

    kind: str = "nve"
    thermostat: str = "langevin"
    temperature: float = 300.0
    friction: float = 1.0
    pressure: float | None = None
    seed: int = 1

    @property
    def thermostatted(self) -> bool:
        """Whether the integrator brings the heat bath (NVT or NPT without the System's AndersenThermostat)."""
        return self.kind != "nve" and self.thermostat != "andersen"

    def core_thermostat(self) -> Any:
        """The core thermostat of the principal-axis engines (None for NVE)."""
        from omm_axes.core.thermostats import CSVRThermostat, LangevinThermostat

        if not self.thermostatted:
            return None
        if self.thermostat == "csvr":
            return CSVRThermostat(self.temperature, 1.0 / self.friction, seed=self.seed)
        return LangevinThermostat(self.temperature, self.friction, seed=self.seed)

    def axis_integrator(self, timestep: float) -> Any:
        """The OpenMM integrator of the principal-axis engine for a thermostatted ensemble."""
        from omm_axes.openmm.thermostats import AxisCSVRIntegrator, AxisLangevinIntegrator

        # The run engine reads the Python engine's state (integrator.dynamics): the Python backend.
        if self.thermostat == "csvr":
            return AxisCSVRIntegrator(
                self.temperature, 1.0 / self.friction, timestep, seed=self.seed, backend="python"
            )
        return AxisLangevinIntegrator(self.temperature, self.friction, timestep, seed=self.seed, backend="python")


def add_barostat(system: Any, ensemble: Ensemble) -> None:
    """Add OpenMM's ``MonteCarloBarostat`` at the ensemble's pressure (1 bar if None) and temperature (NPT only).

    Every 25 steps (OpenMM's default); its seed follows the ensemble's, so a run is reproducible. A System
    that holds a barostat already keeps it alone.
    """
    import openmm

    from omm_axes.app.as_run import system_ensemble_forces

    if ensemble.kind != "npt" or system_ensemble_forces(system)[0] is not None:
        return
    barostat = openmm.MonteCarloBarostat(1.0 if ensemble.pressure is None else ensemble.pressure, ensemble.temperature)
    barostat.setRandomNumberSeed(ensemble.seed)
    system.addForce(barostat)


@dataclass(frozen=True)
class RunModel:
    """What a run engine needs from a model of rigid molecules.

    Attributes
    ----------
    bodies : list of RigidBody
        One per molecule, sites in particle order.
    positions, velocities : ndarray, shape=(n_sites, 3), dtype=float64
        The start: site positions (nm) and velocities (nm/ps).
    openmm_system : callable
        ``() -> (system, topology, positions)``: the OpenMM System of the run (forces and
        constraints), its Topology and positions.
    write_pdb : callable
        ``(path) -> None``: writes the start as a PDB file.
    topology : callable
        ``() -> openmm.app.Topology``, for the trajectory.
    numpy_forces : callable or None
        ``() -> ForceBackend``: the NumPy force backend of the run, where the model has one.
    angle_error : callable or None
        ``(positions) -> float``: the largest error of the molecules' angles (rad), for runs that
        keep them by constraints.
    constraint_solver : str
        What OpenMM's integrators use for the model's constraints (for the summary).
    numpy_forces_settings : dict
        The settings the NumPy force backend is built with (for the summary of a numpy-platform run).
    molecule_sizes : list of int, optional
        Sites of each molecule in particle order, for the trajectory's wrapping, where molecules are
        not the bodies (a flexible molecule is several point bodies); None: one molecule per body.
    flexible_constraints : int
        Constraints of the flexible molecules (held by RATTLE; each removes a degree of freedom).
    """

    bodies: list[RigidBody]
    positions: NDArray[np.float64]
    velocities: NDArray[np.float64]
    openmm_system: Callable[[], tuple[Any, Any, Any]]
    write_pdb: Callable[[Path], None]
    topology: Callable[[], Any]
    numpy_forces: Callable[[], ForceBackend] | None = None
    angle_error: Callable[[NDArray], float] | None = None
    constraint_solver: str = "OpenMM's constraint solver"
    numpy_forces_settings: Mapping[str, Any] | None = None
    molecule_sizes: list[int] | None = None
    flexible_constraints: int = 0


class RunEngine(Protocol):
    """One run, stepped and observed; :func:`~omm_axes.app.runs.run_propane` drives it.

    Attributes: ``timestep`` (ps), ``step_count``, ``time`` (ps), ``precision`` (of the forces) and ``dof``
    (the degrees of freedom of the temperature, :func:`degrees_of_freedom`).
    """

    timestep: float
    step_count: int
    time: float
    precision: str
    dof: int

    def step(self, steps: int) -> None:
        """Advance by ``steps`` steps."""

    def observe(self) -> dict[str, float]:
        """One row of energies.csv: step, time_ps, energies (kJ/mol), temperature (K), constraint deviation."""

    def positions_velocities(self) -> tuple[NDArray, NDArray]:
        """Site positions (nm) and velocities (nm/ps) now, shape=(n_sites, 3) each."""

    def box_edges(self) -> NDArray | None:
        """The edges of the rectangular periodic box now (nm), shape=(3,), or None where it never changes."""

    def diagnostics(self) -> dict[str, Any]:
        """Constraint figures of the run so far, for the summary."""

    def as_run(self) -> dict[str, Any]:
        """Platform, precision, particles, box, forces and integrator as run (:mod:`omm_axes.app.as_run`)."""

    def write_start(self, folder: Path) -> None:
        """topology.pdb, system.xml and state0.xml in ``folder``: the start, rerunnable with plain OpenMM."""

    def save_checkpoint(self) -> dict[str, NDArray]:
        """Everything needed to continue bit-identically, as arrays for :func:`numpy.savez`."""

    def load_checkpoint(self, arrays: Mapping[str, NDArray]) -> None:
        """Continue from :meth:`save_checkpoint` output of an engine built with the same settings."""


def degrees_of_freedom(bodies: RigidBodySet, system=None) -> int:
    """Degrees of freedom as OpenMM counts them for the temperature.

    6 per non-linear body, 5 per linear body, 3 per free particle (3 per particle minus the
    constraints), minus 3 where the total momentum is removed, that is where ``system`` has a
    ``CMMotionRemover``. :class:`~omm_axes.core.dynamics.AxisDynamics` alone never removes it
    (``system=None``).
    """
    removed = 0
    if system is not None:
        import openmm

        removed = 3 if any(isinstance(force, openmm.CMMotionRemover) for force in system.getForces()) else 0
    return bodies.degrees_of_freedom - removed


def leapfrog_start(context, timestep: float, tolerance: float) -> None:
    """Turn the on-step velocities v(0) in ``context`` into a leapfrog start v(-h/2) = v(0) - (h/2) a(0).

    OpenMM's VerletIntegrator takes the Context's velocities as half a step behind the positions
    (and reports the kinetic energy of v + (h/2) a); shifting them back, tangent to the
    constraints, makes it start from the same state as an integrator with on-step velocities.
    """
    state = context.getState(getVelocities=True, getForces=True)
    system = context.getSystem()
    masses = np.array([system.getParticleMass(i)._value for i in range(system.getNumParticles())])[:, None]
    forces = state.getForces(asNumpy=True)._value
    acceleration = np.divide(forces, masses, out=np.zeros_like(forces), where=masses > 0)  # virtual sites: none
    context.setVelocities(state.getVelocities(asNumpy=True)._value - 0.5 * timestep * acceleration)
    context.applyVelocityConstraints(tolerance)


def _row(engine, potential: float, kinetic_parts: Mapping[str, float], deviation: float) -> dict[str, float]:
    """One row of energies.csv; ``kinetic_parts`` has ``kinetic_translational`` and ``kinetic_rotational`` (kJ/mol)."""
    translational = kinetic_parts["kinetic_translational"]
    rotational = kinetic_parts["kinetic_rotational"]
    kinetic = translational + rotational
    return {
        "step": engine.step_count,
        "time_ps": engine.time,
        "potential": potential,
        "kinetic_translational": translational,
        "kinetic_rotational": rotational,
        "total": potential + kinetic,
        "temperature": 2.0 * kinetic / (engine.dof * BOLTZMANN),
        "constraint_deviation": deviation,
    }


def _write_start(folder: Path, model: RunModel, timestep: float, positions: NDArray, velocities: NDArray) -> None:
    import openmm

    model.write_pdb(folder / "topology.pdb")
    system, _, _ = model.openmm_system()
    context = openmm.Context(system, openmm.VerletIntegrator(timestep), openmm.Platform.getPlatformByName("Reference"))
    context.setPositions(positions)
    context.setVelocities(velocities)
    state = context.getState(getPositions=True, getVelocities=True)
    (folder / "system.xml").write_text(openmm.XmlSerializer.serialize(system))
    (folder / "state0.xml").write_text(openmm.XmlSerializer.serialize(state))


def _stored_deviation(dynamics: AxisDynamics) -> float:
    """max |u_i.u_j - delta_ij| of the stored state, the ``constraint_deviation`` of ``dynamics.diagnostics()``."""
    return max_constraint_deviation(dynamics.state.axes, dynamics.form.pairs)


def _axis_diagnostics(dynamics: AxisDynamics) -> dict[str, Any]:
    found = dynamics.diagnostics()
    keys = ("max_constraint_deviation", "max_constraint_deviation_before_correction", "force_evaluations")
    return {key: found[key] for key in keys}


def dynamics_checkpoint_arrays(checkpoint: DynamicsCheckpoint) -> dict[str, NDArray]:
    """A :class:`~omm_axes.core.checkpoint.DynamicsCheckpoint` as arrays for :func:`numpy.savez` (exact)."""
    history = checkpoint.history
    fields = {
        "time": np.float64(checkpoint.time),
        "step_count": np.int64(checkpoint.step_count),
        "state": np.asarray(checkpoint.state, dtype=np.float64),
        "steps_taken": np.int64(history.steps_taken),
        "start_derivatives": (
            np.array(history.start_derivatives, dtype=np.float64) if history.start_derivatives else np.zeros((0, 0))
        ),
        "max_deviation": np.float64(checkpoint.max_deviation),
        "max_deviation_before": np.float64(checkpoint.max_deviation_before),
        "force_evaluations": np.int64(checkpoint.force_evaluations),
        "method": np.str_(checkpoint.method),
        "variant": np.str_("" if checkpoint.variant is None else checkpoint.variant),
        "form": np.str_(checkpoint.form),
        "timestep": np.float64(checkpoint.timestep),
    }
    arrays = {key: np.asarray(value) for key, value in fields.items()}
    if history.nordsieck is not None:
        arrays["nordsieck"] = np.asarray(history.nordsieck, dtype=np.float64)
    return arrays


def _dynamics_checkpoint(arrays: Mapping[str, NDArray]) -> DynamicsCheckpoint:
    """Inverse of :func:`dynamics_checkpoint_arrays`."""
    history = SchemeHistory(
        int(arrays["steps_taken"]),
        tuple(np.array(row) for row in arrays["start_derivatives"]),
        np.array(arrays["nordsieck"]) if "nordsieck" in arrays else None,
    )
    return DynamicsCheckpoint(
        time=float(arrays["time"]),
        step_count=int(arrays["step_count"]),
        state=np.array(arrays["state"]),
        history=history,
        max_deviation=float(arrays["max_deviation"]),
        max_deviation_before=float(arrays["max_deviation_before"]),
        force_evaluations=int(arrays["force_evaluations"]),
        method=str(arrays["method"]),
        variant=str(arrays["variant"]) or None,
        form=str(arrays["form"]),
        timestep=float(arrays["timestep"]),
    )


def _save_context(simulation) -> dict[str, NDArray]:
    return {"openmm_checkpoint": np.frombuffer(simulation.context.createCheckpoint(), dtype=np.uint8)}


def _load_context(engine, arrays: Mapping[str, NDArray]) -> None:
    context = engine.simulation.context
    context.loadCheckpoint(np.asarray(arrays["openmm_checkpoint"], dtype=np.uint8).tobytes())
    engine.step_count = context.getStepCount()
    engine.time = context.getState().getTime()._value


class NumpyEngine:
    """:class:`~omm_axes.core.dynamics.AxisDynamics` with the model's NumPy force backend (double precision).

    Parameters
    ----------
    model : RunModel
        Must have ``numpy_forces``.
    method, form, correction
        As for :class:`~omm_axes.core.dynamics.AxisDynamics`.
    timestep, start_timestep : float
        ps; ``start_timestep`` is the RK5 start of the paper scheme.
    ensemble : Ensemble, optional
        NVT: the splitting with the ensemble's thermostat (``method`` must be ``"splitting"``).
    """

    precision = "double"

    def __init__(
        self,
        model: RunModel,
        method: str,
        timestep: float,
        start_timestep: float,
        form: str = "lagrangian",
        correction: str | None = "paper",
        ensemble: Ensemble | None = None,
    ):
        if model.numpy_forces is None:
            raise ValueError("this model has no NumPy force backend; choose an OpenMM platform")
        self.model = model
        self.timestep = timestep
        self.dynamics = AxisDynamics(
            model.bodies,
            model.numpy_forces(),
            method=method,
            timestep=timestep,
            start_timestep=start_timestep,
            form=form,
            correction=correction,
            method_options=(
                None if ensemble is None or not ensemble.thermostatted else {"thermostat": ensemble.core_thermostat()}
            ),
        )
        self.dynamics.set_site_state(model.positions, model.velocities)
        self.dof = degrees_of_freedom(self.dynamics.bodies)
        self.step_count = 0
        self.time = 0.0

    def step(self, steps: int) -> None:
        self.dynamics.step(steps)
        self.time = self.dynamics.time
        self.step_count += steps

    def positions_velocities(self) -> tuple[NDArray, NDArray]:
        return self.dynamics.site_positions(), self.dynamics.site_velocities()

    def box_edges(self) -> NDArray | None:
        return None  # no barostat without OpenMM (NPT needs an OpenMM platform)

    def observe(self) -> dict[str, float]:
        energies = self.dynamics.energies()
        return _row(self, energies["potential"], energies, _stored_deviation(self.dynamics))

    def diagnostics(self) -> dict[str, Any]:
        return _axis_diagnostics(self.dynamics)

    def as_run(self) -> dict[str, Any]:
        dynamics = self.dynamics
        integrator: dict[str, Any] = {
            "integrator": "AxisDynamics",
            "timestep_ps": dynamics.timestep,
            "method": dynamics.method,
            "form": dynamics.form.name,
            "correction": dynamics.correction,
            "kernels": dynamics.kernels,
        }
        thermostat = dynamics.settings.method_options.get("thermostat")
        if thermostat is not None:
            integrator["thermostat"] = type(thermostat).__name__
            integrator.update(
                {key: getattr(thermostat, key) for key in ("temperature", "friction") if hasattr(thermostat, key)}
            )
        return {
            "platform": "numpy",
            "precision": self.precision,
            "particles": int(dynamics.bodies.n_sites),
            "constraints": None,
            "periodic": True,
            "forces": [
                {"force": "LennardJonesForces (NumPy backend)", **dict(self.model.numpy_forces_settings or {})}
            ],
            "integrator": integrator,
        }

    def write_start(self, folder: Path) -> None:
        _write_start(folder, self.model, self.timestep, *self.positions_velocities())

    def save_checkpoint(self) -> dict[str, NDArray]:
        return dynamics_checkpoint_arrays(self.dynamics.checkpoint())

    def load_checkpoint(self, arrays: Mapping[str, NDArray]) -> None:
        self.dynamics.restore(_dynamics_checkpoint(arrays))
        self.step_count = self.dynamics.step_count
        self.time = self.dynamics.time


class _SimulationEngine:
    """Stepping and reading of the engines that run an OpenMM ``Simulation`` (``self.simulation``)."""

    simulation: Any
    step_count: int
    time: float

    def step(self, steps: int) -> None:
        self.simulation.step(steps)
        self.time = self.simulation.context.getState().getTime()._value
        self.step_count += steps

    def positions_velocities(self) -> tuple[NDArray, NDArray]:
        state = self.simulation.context.getState(getPositions=True, getVelocities=True)
        return state.getPositions(asNumpy=True)._value, state.getVelocities(asNumpy=True)._value

    def box_edges(self) -> NDArray:
        vectors = self.simulation.context.getState().getPeriodicBoxVectors(asNumpy=True)._value
        return np.diag(np.asarray(vectors, dtype=float)).copy()

    def as_run(self) -> dict[str, Any]:
        from omm_axes.app.as_run import describe_context

        return describe_context(self.simulation.context)


class AxisIntegratorEngine(_SimulationEngine):
    """:class:`~omm_axes.openmm.integrator.AxisIntegrator` in a ``Simulation`` on an OpenMM platform.

    Parameters
    ----------
    model : RunModel
    platform : str
        An OpenMM platform name.
    method, form, correction
        As for :class:`~omm_axes.openmm.integrator.AxisIntegrator`.
    timestep : float
        ps.
    ensemble : Ensemble, optional
        NVT: ``AxisLangevinIntegrator`` or ``AxisCSVRIntegrator`` (``method`` must be ``"splitting"``);
        NPT: with a ``MonteCarloBarostat`` (:func:`add_barostat`), where the integrator honours it.
    """

    def __init__(
        self,
        model: RunModel,
        platform: str,
        method: str,
        timestep: float,
        form: str = "lagrangian",
        correction: str | None = "paper",
        ensemble: Ensemble | None = None,
    ):
        from omm_axes.app.simulation import make_simulation
        from omm_axes.openmm.forces import platform_precision
        from omm_axes.openmm.integrator import AxisIntegrator

        self.model = model
        self.timestep = timestep
        system, topology, positions = model.openmm_system()
        if ensemble is not None and ensemble.thermostatted:
            integrator = ensemble.axis_integrator(timestep)
            add_barostat(system, ensemble)
        else:
            integrator = AxisIntegrator(timestep, method=method, form=form, correction=correction, backend="python")
        self.simulation = make_simulation(
            system, topology, integrator, platform, positions=positions, velocities=model.velocities
        )
        integrator.prepare()
        self.integrator = integrator
        self.dof = integrator.degrees_of_freedom  # the bodies', the flexible constraints', the CMMotionRemover's
        self.precision = platform_precision(self.simulation.context)
        self.step_count = 0
        self.time = 0.0

    def observe(self) -> dict[str, float]:
        potential = self.simulation.context.getState(getEnergy=True).getPotentialEnergy()._value
        return _row(self, potential, self.integrator.kinetic_energies(), _stored_deviation(self.integrator.dynamics))

    def diagnostics(self) -> dict[str, Any]:
        return _axis_diagnostics(self.integrator.dynamics)

    def write_start(self, folder: Path) -> None:
        _write_start(folder, self.model, self.timestep, *self.positions_velocities())

    def save_checkpoint(self) -> dict[str, NDArray]:
        return _save_context(self.simulation)

    def load_checkpoint(self, arrays: Mapping[str, NDArray]) -> None:
        _load_context(self, arrays)


class VerletEngine(_SimulationEngine):
    """OpenMM's ``VerletIntegrator`` (or ``LangevinMiddleIntegrator``) with the System's constraints, same start.

    The start is made rigid by OpenMM's own solver and shifted to the leapfrog velocities v(-h/2)
    (:func:`leapfrog_start`). The kinetic energy observed is the time-centred, constraint-projected
    one OpenMM reports for this integrator, split into translation and rotation; the constraint
    deviation is the largest bond-length error (nm) over the System's constraints.

    Parameters
    ----------
    model : RunModel
    platform : str
        An OpenMM platform name.
    timestep : float
        ps.
    constraint_tolerance : float
        OpenMM's constraint tolerance.
    ensemble : Ensemble, optional
        NVT: ``LangevinMiddleIntegrator`` at the ensemble's temperature and friction (its velocities,
        like Verlet's, are half a step behind the positions); NPT: with a ``MonteCarloBarostat``
        at its pressure and temperature (every 25 steps, OpenMM's default). Langevin only.
    """

    def __init__(
        self,
        model: RunModel,
        platform: str,
        timestep: float,
        constraint_tolerance: float = 1e-10,
        ensemble: Ensemble | None = None,
    ):
        import openmm

        from omm_axes.app.simulation import make_simulation
        from omm_axes.openmm.forces import platform_precision

        self.model = model
        self.timestep = timestep
        self.constraint_tolerance = constraint_tolerance
        self.bodies = RigidBodySet(model.bodies)
        system, topology, positions = model.openmm_system()
        if ensemble is not None and ensemble.thermostatted:
            if ensemble.thermostat != "langevin":
                raise ValueError(
                    f"OpenMM has no {ensemble.thermostat} integrator for --integrator verlet: "
                    "use --thermostat langevin"
                )
            integrator = openmm.LangevinMiddleIntegrator(ensemble.temperature, ensemble.friction, timestep)
            integrator.setRandomNumberSeed(ensemble.seed)
            add_barostat(system, ensemble)
        else:
            integrator = openmm.VerletIntegrator(timestep)
        integrator.setConstraintTolerance(constraint_tolerance)
        self.simulation = make_simulation(
            system, topology, integrator, platform, positions=positions, velocities=model.velocities
        )
        context = self.simulation.context
        context.applyConstraints(constraint_tolerance)
        context.applyVelocityConstraints(constraint_tolerance)
        leapfrog_start(context, timestep, constraint_tolerance)
        constraints = [system.getConstraintParameters(i) for i in range(system.getNumConstraints())]
        self._pairs = np.array([(i, j) for i, j, _ in constraints], dtype=int).reshape(-1, 2)
        self._lengths = np.array([d._value if hasattr(d, "_value") else d for _, _, d in constraints])
        self.dof = degrees_of_freedom(self.bodies, system) - model.flexible_constraints
        self.precision = platform_precision(context)
        self.step_count = 0
        self.time = 0.0
        self.max_angle_error = 0.0

    def observe(self) -> dict[str, float]:
        state = self.simulation.context.getState(getEnergy=True, getPositions=True, getVelocities=True, getForces=True)
        positions = state.getPositions(asNumpy=True)._value
        # Leapfrog velocities are half a step behind: shift them by (h/2) a and take the rigid part
        # (the mass-weighted projection, as OpenMM's velocity constraints do) - the kinetic energy
        # OpenMM itself reports for VerletIntegrator, split in two.
        velocities = state.getVelocities(asNumpy=True)._value
        forces = state.getForces(asNumpy=True)._value
        masses = self.bodies.site_masses[:, None]
        velocities = velocities + 0.5 * self.timestep * np.divide(
            forces, masses, out=np.zeros_like(forces), where=masses > 0
        )  # massless virtual sites carry no velocity of their own
        _, _, center_velocities, axes_velocity = self.bodies.project_site_state(positions, velocities)
        rigid = self.bodies.site_velocities(center_velocities, axes_velocity)
        kinetic = 0.5 * float(self.bodies.site_masses @ np.sum(rigid**2, axis=1))
        translational = 0.5 * float(self.bodies.masses @ np.sum(center_velocities**2, axis=1))
        bonds = np.linalg.norm(positions[self._pairs[:, 0]] - positions[self._pairs[:, 1]], axis=1)
        deviation = float(np.abs(bonds - self._lengths).max(initial=0.0))
        if self.model.angle_error is not None:
            self.max_angle_error = max(self.max_angle_error, self.model.angle_error(positions))
        potential = state.getPotentialEnergy()._value
        kinetic_parts = {"kinetic_translational": translational, "kinetic_rotational": kinetic - translational}
        return _row(self, potential, kinetic_parts, deviation)

    def diagnostics(self) -> dict[str, Any]:
        found: dict[str, Any] = {
            "constraint_solver": self.model.constraint_solver,
            "constraint_tolerance": self.constraint_tolerance,
        }
        if self.model.angle_error is not None:
            found["max_angle_error_rad"] = self.max_angle_error
        return found

    def write_start(self, folder: Path) -> None:
        _write_start(folder, self.model, self.timestep, *self.positions_velocities())

    def save_checkpoint(self) -> dict[str, NDArray]:
        return {**_save_context(self.simulation), "max_angle_error": np.array(self.max_angle_error)}

    def load_checkpoint(self, arrays: Mapping[str, NDArray]) -> None:
        _load_context(self, arrays)
        self.max_angle_error = float(arrays["max_angle_error"])
