"""Rigid-body thermostats for ``openmm.app.Simulation``: Langevin (BAOAB) and stochastic velocity rescaling.

Both are :class:`~omm_axes.openmm.integrator.AxisIntegrator` with ``method="splitting"`` and
the middle O step of :mod:`omm_axes.core.thermostats` (derivation there)::

    integrator = omm_axes.AxisLangevinIntegrator(300*kelvin, 1/picosecond, 4*femtoseconds)
    # was LangevinMiddleIntegrator(300*kelvin, 1/picosecond, 4*femtoseconds) with rigid constraints
    integrator = omm_axes.AxisCSVRIntegrator(300*kelvin, 0.1*picoseconds, 4*femtoseconds)

Parameters and seeds live in global variables of the CustomIntegrator, so that
``saveCheckpoint``/``loadCheckpoint`` (and ``saveState``/``loadState``) carry them: the
temperature, the frictions or relaxation time, and the seed in use. The random draws of a step
are keyed by that seed and OpenMM's step count (NumPy's Philox, a counter-based generator),
so a checkpoint continues bit-identically on Reference without any generator state. Seed 0
(the default) picks a random seed when set, as OpenMM does; ``getRandomNumberSeed`` returns
the seed as given, the one in use is kept in the integrator (and its checkpoints).
``setTemperature`` and the other setters take effect at the next ``step``.

What is reported. The Context's velocities (so ``getState``, ``StateDataReporter``, OpenMM's
kinetic energy), :meth:`computeSystemTemperature` and :meth:`diagnostics` are those of the
half-step momenta P' = P - (h/2) F_R, L'_k = L_k - (h/2) u_k.tau at the step's positions
(:mod:`omm_axes.core.schemes.thermostatted`, eq. (1)), as ``LangevinMiddleIntegrator`` reports
its half-step velocities: Maxwell-distributed at any stable step for a harmonic system, where the
step-boundary momenta read low by (omega h)^2 / 4 (``diagnostics()`` gives both). The integrator
keeps its own boundary state; velocities handed in (``setVelocities``,
``setVelocitiesToTemperature``, a foreign State) are taken as half-step ones. A
``CMMotionRemover`` zeroes the total momentum of the reported velocities; a
``MonteCarloBarostat`` keeps the boundary momenta.

A step too large. The relative difference of the two, delta = 1 - T_boundary / T_half, is for a
harmonic mode (omega h)^2 / 4 exactly, so over the kinetic degrees of freedom of translation or of
rotation it measures an effective (omega h)^2 = 4 delta, the mean square frequency of the motion
times h^2 (112/ps for TIP4P-Ew's librations, measured at 1-8 fs). Every
:data:`MONITOR_INTERVAL` steps the integrator adds both kinetic energies to running sums; once
:data:`MONITOR_SAMPLES` are in, it warns once (:class:`StepSizeWarning`) when either part's
effective omega h = 2 sqrt(delta) exceeds :data:`OMEGA_H_WARNING` = 0.8 by more than three standard
errors. 0.8 is TIP4P-Ew's rotational omega h at 7 fs, the largest step at which Davidchack,
Ouldridge & Tretyakov (2015) find accurate averages for rigid TIP4P with Langevin integrators of
this order, and 40 % of the harmonic stability bound omega h = 2: the top of a vibrational band
lies near 1.7 times its root-mean-square frequency (water's librations: about 190/ps against
112/ps), so the fastest modes are then near 70 % of their bound, the fraction at which they find
the averages cease to be accurate.
``diagnostics()`` gives the running ``omega_h_translational`` and ``omega_h_rotational``.

The stochastic velocity rescaling counts the degrees of freedom as
:attr:`AxisIntegrator.degrees_of_freedom` does (6 per non-linear body, 5 per linear, 3 per free
particle, minus 3 with a ``CMMotionRemover``).
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np
import openmm
import openmm.unit as unit

from omm_axes.core.thermostats import CSVRThermostat, LangevinThermostat, choose_seed
from omm_axes.openmm.integrator import AxisIntegrator
from omm_axes.units import to_md

__all__ = [
    "MONITOR_INTERVAL",
    "MONITOR_SAMPLES",
    "OMEGA_H_WARNING",
    "AxisCSVRIntegrator",
    "AxisLangevinIntegrator",
    "StepSizeWarning",
]

#: Steps between two samples of the step-size monitor (module docstring).
MONITOR_INTERVAL = 10
#: Samples the monitor takes before it may warn.
MONITOR_SAMPLES = 20
#: Effective omega h above which the monitor warns.
OMEGA_H_WARNING = 0.8


class StepSizeWarning(UserWarning):
    """The step is too large for accurate thermodynamics of this system (module docstring)."""


_SEED = "axes_random_seed"  # the seed in use (never 0)
_TEMPERATURE = "axes_temperature"  # K


def _rate(value: Any, name: str) -> float:
    """A rate (1/ps) from a Quantity of inverse time or a number in 1/ps."""
    if unit.is_quantity(value):
        try:
            value = value.value_in_unit(unit.picosecond**-1)
        except TypeError as error:
            raise ValueError(f"{name} must be a rate (1/ps), got {value}") from error
    rate = float(value)
    if not rate >= 0:
        raise ValueError(f"{name} must be a non-negative rate (1/ps), got {rate}")
    return rate


class _ThermostattedIntegrator(AxisIntegrator):
    """An AxisIntegrator whose splitting has a thermostat, with its parameters in global variables."""

    def __init__(
        self,
        timestep: Any,
        thermostat: LangevinThermostat | CSVRThermostat,
        seed: int,
        rotation: str = "composition",
        **options: Any,
    ) -> None:
        options["method_options"] = {"thermostat": thermostat, "rotation": rotation}
        super().__init__(timestep, method="splitting", **options)
        self._thermostat = thermostat
        self._requested_seed = 0
        self.addGlobalVariable(_SEED, float(thermostat.seed))
        self.addGlobalVariable(_TEMPERATURE, thermostat.temperature)
        self.setRandomNumberSeed(seed)
        # Per part (translation, rotation): sums of the half-step and the boundary kinetic energies, of the
        # per-sample delta and of its square.
        self._monitor = np.zeros((4, 2))
        self._monitor_samples = 0
        self._monitor_timestep = 0.0
        self._warned = False

    # -- OpenMM's thermostat protocol ---------------------------------------------------------------

    def getTemperature(self) -> unit.Quantity:  # OpenMM's name
        """The heat bath's temperature."""
        return self.getGlobalVariableByName(_TEMPERATURE) * unit.kelvin

    def setTemperature(self, temperature: Any) -> None:  # OpenMM's name
        """Set the heat bath's temperature (K or a Quantity); takes effect at the next step."""
        value = to_md(temperature, "temperature", "temperature")
        if value < 0:
            raise ValueError(f"temperature must be non-negative (K), got {value}")
        self.setGlobalVariableByName(_TEMPERATURE, value)

    def getRandomNumberSeed(self) -> int:  # OpenMM's name
        """The seed as set (0: a random one was chosen, see :attr:`seed_in_use`)."""
        return self._requested_seed

    def setRandomNumberSeed(self, seed: int) -> None:  # OpenMM's name
        """Key the random draws by ``seed`` (0 chooses one at random); takes effect at the next step."""
        seed = int(seed)
        self._requested_seed = seed
        openmm.CustomIntegrator.setRandomNumberSeed(self, seed)
        in_use = choose_seed() if seed == 0 else seed
        self.setGlobalVariableByName(_SEED, float(in_use))
        self._thermostat.seed = in_use

    @property
    def seed_in_use(self) -> int:
        """The seed the draws are keyed by (restored from a checkpoint with the rest of the run)."""
        return int(self.getGlobalVariableByName(_SEED))

    # -- stepping -------------------------------------------------------------------------------------

    def _pull_parameters(self) -> None:
        """Copy the global variables (set, or restored from a checkpoint) into the core thermostat."""
        self._thermostat.seed = self.seed_in_use
        self._thermostat.temperature = self.getGlobalVariableByName(_TEMPERATURE)

    def step(self, steps: int) -> None:
        """Advance ``steps`` steps with the thermostat's current parameters."""
        self._pull_parameters()
        super().step(steps)

    # -- the step-size monitor (module docstring) -------------------------------------------------------

    def _after_step(self, step_count: int) -> None:
        if step_count % MONITOR_INTERVAL:
            return
        dynamics = self.dynamics
        if dynamics.timestep != self._monitor_timestep:  # a new step size starts the sums again
            self._monitor[...] = 0.0
            self._monitor_samples = 0
            self._monitor_timestep = dynamics.timestep
        half, boundary = dynamics.reported_kinetic_energies(), dynamics.kinetic_energies()
        parts = ("kinetic_translational", "kinetic_rotational")
        half_values = np.array([half[part] for part in parts])
        boundary_values = np.array([boundary[part] for part in parts])
        delta = np.divide(boundary_values, half_values, out=np.ones(2), where=half_values > 0)
        self._monitor += np.array([half_values, boundary_values, 1.0 - delta, (1.0 - delta) ** 2])
        self._monitor_samples += 1
        if self._warned or self._monitor_samples < MONITOR_SAMPLES:
            return
        omega_h, error = self._omega_h()
        exceeded = omega_h - 3.0 * error > OMEGA_H_WARNING
        if exceeded.any():
            self._warned = True
            part = ("translational", "rotational")[int(np.argmax(omega_h - OMEGA_H_WARNING))]
            k = parts.index(f"kinetic_{part}")
            h_fs = 1000 * self.getStepSize().value_in_unit(unit.picosecond)
            warnings.warn(
                f"{type(self).__name__} at {h_fs:g} fs: the {part} kinetic temperature of the step boundary is "
                f"{100 * (1 - self._monitor[1, k] / self._monitor[0, k]):.0f} % below the half-step one, an "
                f"effective omega h of {omega_h[k]:.2f} > {OMEGA_H_WARNING}: the step is too large for accurate "
                f"thermodynamics of this system; use at most {h_fs * OMEGA_H_WARNING / omega_h[k]:.1f} fs",
                StepSizeWarning,
                stacklevel=4,
            )

    def _omega_h(self) -> tuple[np.ndarray, np.ndarray]:
        """Effective omega h = 2 sqrt(1 - sum K_boundary / sum K_half) of translation and rotation, and its error.

        The error is that of 2 sqrt(delta), d(delta) / sqrt(delta), with d(delta) the standard
        deviation of the per-sample delta over sqrt(samples) (samples MONITOR_INTERVAL steps apart
        are nearly independent in a liquid; the error guards small systems against false alarms).
        """
        n = max(self._monitor_samples, 1)
        total_half, total_boundary, total_delta, squares = self._monitor
        delta = np.clip(1.0 - np.divide(total_boundary, total_half, out=np.ones(2), where=total_half > 0), 0, None)
        omega_h = 2.0 * np.sqrt(delta)
        spread = np.sqrt(np.clip(squares / n - (total_delta / n) ** 2, 0, None)) / math.sqrt(n)
        error = np.divide(spread, np.sqrt(delta), out=2.0 * np.sqrt(spread), where=delta > spread)
        return omega_h, error

    def diagnostics(self) -> dict[str, Any]:
        """:meth:`AxisIntegrator.diagnostics` and the step-size monitor's running effective omega h of each part."""
        result = super().diagnostics()
        omega_h, _ = self._omega_h()
        result["omega_h_translational"] = float(omega_h[0]) if self._monitor_samples else float("nan")
        result["omega_h_rotational"] = float(omega_h[1]) if self._monitor_samples else float("nan")
        return result


class AxisLangevinIntegrator(_ThermostattedIntegrator):
    """Langevin dynamics of rigid bodies in principal-axis coordinates, shaped like ``LangevinMiddleIntegrator``.

    One step is B(h/2) A(h/2) O(h) A(h/2) B(h/2) on the centres, axes and body-frame angular
    momenta (:mod:`omm_axes.core.thermostats`, eq. (1)), with the exact Ornstein-Uhlenbeck O on the
    centre-of-mass momenta (friction ``frictionCoeff``) and on the principal components of the
    angular momenta, each with its own moment of inertia (friction ``rotational_friction``);
    one force evaluation per step.

    Parameters
    ----------
    temperature : float or Quantity
        Heat bath temperature (K).
    frictionCoeff : float or Quantity
        Translational friction gamma (1/ps).
    stepSize : float or Quantity
        Step h (ps).
    rotational_friction : float or Quantity, optional
        Rotational friction gamma_r (1/ps); by default ``frictionCoeff``.
    seed : int
        Random number seed; 0 picks one at random.
    rotation : {"composition", "exact"}
        The free-rotor flow of each A(h/2): the 1-2-3-2-1 composition, or the exact flow of
        :mod:`omm_axes.core.rotor` (:class:`~omm_axes.core.schemes.splitting.SplittingScheme`).
    groups, constraint_tolerance, kernels, backend
        As for :class:`~omm_axes.openmm.integrator.AxisIntegrator`.

    Examples
    --------
    >>> from openmm import unit
    >>> integrator = AxisLangevinIntegrator(300 * unit.kelvin, 1 / unit.picosecond, 4 * unit.femtoseconds)
    >>> integrator.getFriction()
    Quantity(value=1.0, unit=/picosecond)
    """

    _FRICTION = "axes_friction"
    _ROTATIONAL_FRICTION = "axes_rotational_friction"  # -1: the translational friction

    def __init__(
        self,
        temperature: Any,
        frictionCoeff: Any,
        stepSize: Any,
        *,
        rotational_friction: Any = None,
        seed: int = 0,
        rotation: str = "composition",
        groups: Any = None,
        constraint_tolerance: float = 1e-10,
        kernels: str = "auto",
        backend: str | None = None,  # chosen in AxisIntegrator.__new__
    ):
        thermostat = LangevinThermostat(
            to_md(temperature, "temperature", "temperature"),
            _rate(frictionCoeff, "frictionCoeff"),
            None if rotational_friction is None else _rate(rotational_friction, "rotational_friction"),
            seed=1,
        )
        super().__init__(
            stepSize,
            thermostat,
            seed,
            rotation,
            groups=groups,
            constraint_tolerance=constraint_tolerance,
            kernels=kernels,
        )
        self.addGlobalVariable(self._FRICTION, thermostat.friction)
        self.addGlobalVariable(
            self._ROTATIONAL_FRICTION, -1.0 if rotational_friction is None else thermostat.rotational_rate
        )

    def getFriction(self) -> unit.Quantity:  # OpenMM's name
        """The translational friction coefficient."""
        return self.getGlobalVariableByName(self._FRICTION) / unit.picosecond

    def setFriction(self, friction: Any) -> None:  # OpenMM's name
        """Set the translational friction (1/ps or a Quantity); takes effect at the next step."""
        self.setGlobalVariableByName(self._FRICTION, _rate(friction, "friction"))

    @property
    def rotational_friction(self) -> unit.Quantity:
        """The rotational friction gamma_r (the translational one unless set)."""
        value = self.getGlobalVariableByName(self._ROTATIONAL_FRICTION)
        return (self.getGlobalVariableByName(self._FRICTION) if value < 0 else value) / unit.picosecond

    @rotational_friction.setter
    def rotational_friction(self, friction: Any) -> None:
        """Set gamma_r (1/ps or a Quantity); None follows the translational friction."""
        self.setGlobalVariableByName(
            self._ROTATIONAL_FRICTION, -1.0 if friction is None else _rate(friction, "rotational_friction")
        )

    def _pull_parameters(self) -> None:
        super()._pull_parameters()
        thermostat = self._thermostat
        assert isinstance(thermostat, LangevinThermostat)
        thermostat.friction = self.getGlobalVariableByName(self._FRICTION)
        rotational = self.getGlobalVariableByName(self._ROTATIONAL_FRICTION)
        thermostat.rotational_friction = None if rotational < 0 else rotational


class AxisCSVRIntegrator(_ThermostattedIntegrator):
    """Rigid-body dynamics with Bussi-Donadio-Parrinello stochastic velocity rescaling (canonical, global).

    One step is B(h/2) A(h/2) O(h) A(h/2) B(h/2) with O the exact rescaling of the total kinetic
    energy, translation and rotation together, towards ``temperature`` with relaxation time
    ``relaxationTime`` (:mod:`omm_axes.core.thermostats`, eq. (8)); the degrees of freedom are
    :attr:`~omm_axes.openmm.integrator.AxisIntegrator.degrees_of_freedom`.

    Parameters
    ----------
    temperature : float or Quantity
        Heat bath temperature (K).
    relaxationTime : float or Quantity
        tau (ps), positive.
    stepSize : float or Quantity
        Step h (ps).
    seed : int
        Random number seed; 0 picks one at random.
    rotation : {"composition", "exact"}
        The free-rotor flow of each A(h/2): the 1-2-3-2-1 composition, or the exact flow of
        :mod:`omm_axes.core.rotor` (:class:`~omm_axes.core.schemes.splitting.SplittingScheme`).
    groups, constraint_tolerance, kernels, backend
        As for :class:`~omm_axes.openmm.integrator.AxisIntegrator`.
    """

    _RELAXATION_TIME = "axes_relaxation_time"  # ps

    def __init__(
        self,
        temperature: Any,
        relaxationTime: Any,
        stepSize: Any,
        *,
        seed: int = 0,
        rotation: str = "composition",
        groups: Any = None,
        constraint_tolerance: float = 1e-10,
        kernels: str = "auto",
        backend: str | None = None,  # chosen in AxisIntegrator.__new__
    ):
        thermostat = CSVRThermostat(
            to_md(temperature, "temperature", "temperature"),
            to_md(relaxationTime, "time", "relaxationTime"),
            seed=1,
        )
        super().__init__(
            stepSize,
            thermostat,
            seed,
            rotation,
            groups=groups,
            constraint_tolerance=constraint_tolerance,
            kernels=kernels,
        )
        self.addGlobalVariable(self._RELAXATION_TIME, thermostat.relaxation_time)

    def getRelaxationTime(self) -> unit.Quantity:
        """The relaxation time tau of the kinetic energy."""
        return self.getGlobalVariableByName(self._RELAXATION_TIME) * unit.picosecond

    def setRelaxationTime(self, relaxation_time: Any) -> None:
        """Set tau (ps or a Quantity), positive; takes effect at the next step."""
        value = to_md(relaxation_time, "time", "relaxationTime")
        if not value > 0:
            raise ValueError(f"relaxationTime must be positive (ps), got {value}")
        self.setGlobalVariableByName(self._RELAXATION_TIME, value)

    def _pull_parameters(self) -> None:
        super()._pull_parameters()
        thermostat = self._thermostat
        assert isinstance(thermostat, CSVRThermostat)
        thermostat.relaxation_time = self.getGlobalVariableByName(self._RELAXATION_TIME)
        thermostat.degrees_of_freedom = self.degrees_of_freedom
