"""The Forces that OpenMM applies between the steps of its own integrators, applied to rigid bodies.

OpenMM's integrators call ``ContextImpl::updateContextState`` at the start of every step, before
the forces of that step are computed, and each Force's implementation may then change the
state: ``CMMotionRemover`` removes the centre-of-mass velocity, ``MonteCarloBarostat`` tries a
volume move, ``AndersenThermostat`` redraws velocities. An :class:`~omm_axes.AxisIntegrator`
steps in Python, so OpenMM never calls them for it; this module does the same for rigid bodies,
in the System's order of Forces, before every step (:func:`between_step_actions` builds them,
each action's ``apply(step_count)`` is called with the Context's step count before the step).

Doing it here rather than letting OpenMM do it is forced: OpenMM's kernels change the site
positions and velocities (a barostat scales each molecule's geometric centre, a thermostat
redraws each atom), which for rigid bodies must become a change of the centres, the axes' rates
and the scheme's history, and only the integrator knows those.

* ``CMMotionRemover(frequency)``: when the step count is a multiple of the frequency (OpenMM's
  ``stepCount % frequency == 0``, so at the first step too), the centre-of-mass velocity
  sum m_i v_i / sum m_i is subtracted from every body's centre velocity; rotations are
  untouched. The velocities are those the integrator reports (the half-step ones of the
  thermostatted integrators, as OpenMM removes the motion of ``LangevinMiddleIntegrator``'s), so
  the total momentum of what the Context shows is zero after it. A uniform boost maps solutions
  onto solutions, so the scheme's history is shifted exactly
  (:meth:`~omm_axes.core.dynamics.AxisDynamics.boost`), no restart.
* ``MonteCarloBarostat(pressure, temperature, frequency)``: OpenMM's algorithm
  (``MonteCarloBarostatImpl::updateContextState``): every ``frequency``-th step an isotropic
  volume move V' = V + dV, dV uniform in [-s, s), each rigid body's centre of mass and each free
  particle scaled by (V'/V)^(1/3) with the box, axes and velocities unchanged, accepted with the
  Metropolis probability min(1, exp(-w / kT)),

      w = U(V') - U(V) + P dV - N kT ln(V' / V),   N = number of bodies (molecules) and free particles,

  with P and T read from the Context parameters ``MonteCarloPressure`` (bar) and
  ``MonteCarloTemperature`` (K) at each attempt, so ``context.setParameter`` works as with
  OpenMM. The momenta kept are those of the step boundary, not the half-step ones that a
  thermostatted integrator reports, which are correlated with the positions
  (:mod:`omm_axes.core.schemes.thermostatted`). The volume scale s starts at 0.01 V and adapts
  as OpenMM's: after every 10 attempts,
  below 25 % accepted it is divided by 1.1, above 75 % multiplied by 1.1 (at most 0.3 V), and
  the counts restart. A flexible molecule (a constraint cluster held by RATTLE) is scaled
  whole, by its centre of mass, and counts once in N. After an accepted move the splitting
  scheme recomputes its forces at the new positions (one force evaluation), a Runge-Kutta
  scheme needs nothing, and the paper's predictor-corrector starts again with its Runge-Kutta
  start (its Nordsieck vector holds the derivatives of a trajectory that the move has ended; no
  transformation of it is exact). The
  restart is correct but costs the start's evaluations (``start_substeps`` x 6 x
  ``start_intervals`` and one to switch over: with the defaults 47 more than the 2 steps it
  spans) per accepted move: use ``method="splitting"`` for NPT.
  ``setScaleMoleculesAsRigid(False)`` (scaling every particle) cannot keep bodies rigid and is
  refused. With bonds between bodies OpenMM's molecules are the bonded clusters; here each body
  is scaled on its own, which is a valid move with its own N.
* ``AndersenThermostat(temperature, collisionFrequency)``: the rigid-body equivalent
  (:class:`AndersenCollisions`): each body collides with probability 1 - exp(-nu h) per step and
  redraws its centre velocity and body-frame angular momenta from Maxwell-Boltzmann at the
  Context parameter ``AndersenTemperature``. With it and a ``MonteCarloBarostat`` the integrator
  samples NPT. Refused with the paper scheme (its history would restart at nearly every step).
* ``MonteCarloAnisotropicBarostat``, ``MonteCarloMembraneBarostat``,
  ``MonteCarloFlexibleBarostat``, ``RPMDMonteCarloBarostat`` and any other Force named a
  barostat or thermostat: refused when the integrator takes up its Context (the first step),
  with one line naming the Force.

Random numbers and checkpoints. OpenMM's generators cannot be reproduced from Python; each
action draws from NumPy's PCG64 seeded by (seed, number of attempts or draws so far), so that
the whole state of the barostat and the thermostat, seeds, adaptive scale and counters, lives
in global variables of the integrator (:data:`GLOBAL_VARIABLES`) which OpenMM writes into
checkpoints: ``loadCheckpoint`` continues the same sequence of moves. A seed of 0 (OpenMM's
default) picks one at random.
"""

from __future__ import annotations

import math
import secrets
from collections.abc import Sequence
from typing import Protocol

import numpy as np
import openmm

from omm_axes.core.dynamics import AxisDynamics, scaled_centers
from omm_axes.units import BOLTZMANN

__all__ = [
    "BAR",
    "GLOBAL_VARIABLES",
    "REFUSED_FORCES",
    "AndersenCollisions",
    "BetweenStepAction",
    "CenterOfMassMotionRemoval",
    "GlobalVariables",
    "MonteCarloVolumeMove",
    "between_step_actions",
]

#: 1 bar in kJ/mol/nm^3: 1e5 J/m^3 = 1e-22 J/nm^3, times N_A / 1000 (OpenMM's AVOGADRO * 1e-25).
BAR = 6.02214076e23 * 1e-25

_BAROSTAT_STEP = "axes_barostat_step"
_BAROSTAT_SCALE = "axes_barostat_volume_scale"
_BAROSTAT_ATTEMPTED = "axes_barostat_attempted"
_BAROSTAT_ACCEPTED = "axes_barostat_accepted"
_BAROSTAT_TOTAL_ATTEMPTED = "axes_barostat_total_attempted"
_BAROSTAT_TOTAL_ACCEPTED = "axes_barostat_total_accepted"
_BAROSTAT_SEED = "axes_barostat_seed"
_ANDERSEN_SEED = "axes_andersen_seed"
_ANDERSEN_DRAWS = "axes_andersen_draws"

#: The integrator's global variables that hold the between-step state (all start at 0).
GLOBAL_VARIABLES: tuple[str, ...] = (
    _BAROSTAT_STEP,
    _BAROSTAT_SCALE,
    _BAROSTAT_ATTEMPTED,
    _BAROSTAT_ACCEPTED,
    _BAROSTAT_TOTAL_ATTEMPTED,
    _BAROSTAT_TOTAL_ACCEPTED,
    _BAROSTAT_SEED,
    _ANDERSEN_SEED,
    _ANDERSEN_DRAWS,
)

#: Forces that OpenMM applies between steps and this integrator refuses, with the reason.
REFUSED_FORCES: dict[str, str] = {
    "MonteCarloAnisotropicBarostat": "use an isotropic MonteCarloBarostat",
    "MonteCarloMembraneBarostat": "use an isotropic MonteCarloBarostat",
    "MonteCarloFlexibleBarostat": "use an isotropic MonteCarloBarostat",
    "RPMDMonteCarloBarostat": "it belongs to RPMDIntegrator",
}


class GlobalVariables(Protocol):
    """Where an action keeps its state: a CustomIntegrator's global variables (OpenMM's names)."""

    def getGlobalVariableByName(self, name: str) -> float: ...  # OpenMM's name

    def setGlobalVariableByName(self, name: str, value: float) -> None: ...  # OpenMM's name


class BetweenStepAction(Protocol):
    """A Force applied between steps: ``apply`` runs before each step, with the step count before it."""

    force_name: str

    def apply(self, step_count: int) -> None:
        """Act (or not, by the Force's frequency) before the step that starts at ``step_count``."""
        ...


class CenterOfMassMotionRemoval:
    """``CMMotionRemover``: the centre-of-mass velocity removed when ``step_count % frequency == 0``.

    Parameters
    ----------
    force : openmm.CMMotionRemover
    dynamics : AxisDynamics
        Its centre velocities are boosted by minus the centre-of-mass velocity
        (:meth:`~omm_axes.core.dynamics.AxisDynamics.remove_center_of_mass_motion`).
    """

    force_name = "CMMotionRemover"

    def __init__(self, force: openmm.CMMotionRemover, dynamics: AxisDynamics):
        self.frequency = int(force.getFrequency())
        self.dynamics = dynamics

    def apply(self, step_count: int) -> None:
        """Remove the centre-of-mass velocity at multiples of the frequency (as OpenMM, before the step)."""
        if self.frequency > 0 and step_count % self.frequency == 0:
            self.dynamics.remove_center_of_mass_motion()


class MonteCarloVolumeMove:
    """``MonteCarloBarostat``: OpenMM's isotropic Monte Carlo volume move for rigid bodies (module docstring).

    Parameters
    ----------
    force : openmm.MonteCarloBarostat
        Frequency and seed; pressure and temperature are read from the Context at each attempt.
    context : openmm.Context
        Its box vectors are scaled; its parameters give P and T.
    dynamics : AxisDynamics
        Its forces evaluate the energies (through the same Context); its centres are scaled.
    variables : GlobalVariables
        The integrator, whose global variables (:data:`GLOBAL_VARIABLES`) hold the state.
    adaptive : bool
        Adapt the volume scale as OpenMM does (the default). False keeps the scale fixed: then the
        moves form a Markov chain whose stationary distribution is exactly the NPT one. OpenMM's
        adaptation looks at the past acceptance and caps the scale at 0.3 V of the volume at that
        time, so the proposal depends on the chain's history; in a liquid of hundreds of molecules
        (relative volume fluctuations of a few per cent) that is immaterial, but in a system of a
        few molecules it biases the volume (validation/results/npt.md gives the measured size).
    """

    force_name = "MonteCarloBarostat"

    def __init__(
        self,
        force: openmm.MonteCarloBarostat,
        context: openmm.Context,
        dynamics: AxisDynamics,
        variables: GlobalVariables,
        adaptive: bool = True,
    ):
        if not force.getScaleMoleculesAsRigid():
            raise ValueError(
                "the System's MonteCarloBarostat scales every particle (setScaleMoleculesAsRigid(False)), which "
                "cannot keep rigid bodies rigid: call setScaleMoleculesAsRigid(True) to scale the molecules' centres"
            )
        self.frequency = int(force.getFrequency())
        self.seed = int(force.getRandomNumberSeed())
        self.context = context
        self.dynamics = dynamics
        self.variables = variables
        self.adaptive = bool(adaptive)

    def _get(self, name: str) -> float:
        return float(self.variables.getGlobalVariableByName(name))

    def _set(self, name: str, value: float) -> None:
        self.variables.setGlobalVariableByName(name, float(value))

    def _random(self, attempt: int) -> tuple[float, float]:
        """The two uniform numbers in [0, 1) of attempt number ``attempt`` (the volume change, the acceptance)."""
        # OpenMM's seed 0: a random one, kept so that a checkpoint continues the same sequence.
        generator = np.random.Generator(np.random.PCG64([_seed(self.variables, _BAROSTAT_SEED, self.seed), attempt]))
        first, second = generator.random(2)
        return float(first), float(second)

    def box_volume(self) -> float:
        """V = a_x b_y c_z of the Context's box (nm^3), as OpenMM reads it."""
        box = self.context.getState().getPeriodicBoxVectors(asNumpy=True)._value
        return float(box[0, 0] * box[1, 1] * box[2, 2])

    def apply(self, step_count: int) -> None:
        """Every ``frequency``-th call (counted by the barostat, as OpenMM's), one volume move."""
        if self.frequency <= 0:
            return
        counted = self._get(_BAROSTAT_STEP) + 1
        if counted < self.frequency:
            self._set(_BAROSTAT_STEP, counted)
            return
        self._set(_BAROSTAT_STEP, 0)
        self.attempt()

    def attempt(self) -> bool:
        """One Metropolis volume move now; returns whether it was accepted."""
        box = self.context.getState().getPeriodicBoxVectors(asNumpy=True)._value
        volume = float(box[0, 0] * box[1, 1] * box[2, 2])
        scale = self._get(_BAROSTAT_SCALE)
        if scale == 0.0:
            scale = 0.01 * volume
        total_attempted = int(self._get(_BAROSTAT_TOTAL_ATTEMPTED))
        change_draw, acceptance_draw = self._random(total_attempted)

        delta_volume = scale * 2.0 * (change_draw - 0.5)
        new_volume = volume + delta_volume
        # A volume <= 0 has zero probability: rejected (OpenMM would take the log of it; the scale
        # is capped at 0.3 V, so only a volume that has shrunk since the cap can reach it).
        accepted = new_volume > 0.0 and self._metropolis(box, volume, new_volume, acceptance_draw)
        attempted_now = self._get(_BAROSTAT_ATTEMPTED) + 1
        accepted_now = self._get(_BAROSTAT_ACCEPTED) + accepted
        if self.adaptive and attempted_now >= 10:
            if accepted_now < 0.25 * attempted_now:
                scale /= 1.1
                attempted_now = accepted_now = 0
            elif accepted_now > 0.75 * attempted_now:
                scale = min(scale * 1.1, volume * 0.3)
                attempted_now = accepted_now = 0
        self._set(_BAROSTAT_SCALE, scale)
        self._set(_BAROSTAT_ATTEMPTED, attempted_now)
        self._set(_BAROSTAT_ACCEPTED, accepted_now)
        self._set(_BAROSTAT_TOTAL_ATTEMPTED, total_attempted + 1)
        self._set(_BAROSTAT_TOTAL_ACCEPTED, self._get(_BAROSTAT_TOTAL_ACCEPTED) + accepted)
        return accepted

    def _metropolis(self, box: np.ndarray, volume: float, new_volume: float, acceptance_draw: float) -> bool:
        """Scale the box and the centres to ``new_volume``; keep the move by Metropolis or undo it."""
        context, dynamics = self.context, self.dynamics
        # Evaluated afresh (not the dynamics' cached energy): the box may have changed since it was cached.
        initial_energy, _ = dynamics.forces.compute(dynamics.site_positions())
        length_scale = (new_volume / volume) ** (1.0 / 3.0)
        state = dynamics.state
        trial_sites = dynamics.bodies.site_positions(
            scaled_centers(state.centers, dynamics.bodies.masses, dynamics.molecules, length_scale), state.axes
        )
        context.setPeriodicBoxVectors(*(length_scale * box))
        try:
            final_energy, _ = dynamics.forces.compute(trial_sites)
        except BaseException:
            # OpenMM's own refusal (a box smaller than twice the cutoff) or an interrupt: leave the box as it was.
            context.setPeriodicBoxVectors(*box)
            raise
        pressure = context.getParameter(openmm.MonteCarloBarostat.Pressure()) * BAR
        kt = BOLTZMANN * context.getParameter(openmm.MonteCarloBarostat.Temperature())
        molecules = dynamics.molecules
        n_molecules = dynamics.bodies.n_bodies if molecules is None else int(np.unique(molecules).size)
        w = (
            final_energy
            - initial_energy
            + pressure * (new_volume - volume)
            - n_molecules * kt * math.log(new_volume / volume)
        )
        if w > 0 and acceptance_draw > math.exp(-w / kt):
            context.setPeriodicBoxVectors(*box)
            return False
        dynamics.scale_centers(length_scale)
        return True

    def statistics(self) -> dict[str, float]:
        """Attempts and acceptances so far, and the current volume scale s (nm^3)."""
        return {
            "barostat_attempted": self._get(_BAROSTAT_TOTAL_ATTEMPTED),
            "barostat_accepted": self._get(_BAROSTAT_TOTAL_ACCEPTED),
            "barostat_volume_scale": self._get(_BAROSTAT_SCALE),
        }


def _seed(variables: GlobalVariables, name: str, seed: int) -> int:
    """The seed kept in global ``name``: the Force's, or for its 0 a random one, stored on first use."""
    kept = float(variables.getGlobalVariableByName(name))
    if kept == 0.0:
        kept = float(seed if seed != 0 else 1 + secrets.randbelow(2**52 - 1))
        variables.setGlobalVariableByName(name, kept)
    return int(kept)


class AndersenCollisions:
    """``AndersenThermostat`` for rigid bodies: whole-body collisions with a heat bath before each step.

    Each body (a rigid molecule or a free particle) collides with probability
    p = 1 - exp(-nu h) per step (nu the collision frequency, h the step; OpenMM's probability
    per constraint group), and a colliding body gets a new centre velocity and new body-frame
    angular momenta drawn from the Maxwell-Boltzmann distribution at T:

        R-dot ~ N(0, kT / m) per component,   L_j ~ N(0, kT I_j) for each principal moment I_j > 0,

    which is the canonical distribution of a rigid body's momenta (kinetic energy
    |P|^2 / 2m + sum_j L_j^2 / 2 I_j, the L_j canonical momenta up to a Jacobian that depends on
    the orientation only); a linear body draws its two perpendicular components, a free particle
    only R-dot. OpenMM's own kernel redraws every atom of the group and projects onto the
    constraints, which gives the same distribution. T and nu are read from the Context parameters
    ``AndersenTemperature`` and ``AndersenCollisionFrequency`` at every step, so
    ``context.setParameter`` works.

    A collision changes some bodies' velocities, which no transformation of a multistep history
    follows: the paper's predictor-corrector would restart at nearly every step and never leave
    its Runge-Kutta start, so it is refused with this thermostat; the splitting scheme keeps its
    forces and takes the new spins, the Runge-Kutta schemes need nothing.

    Parameters
    ----------
    force : openmm.AndersenThermostat
    context : openmm.Context
    dynamics : AxisDynamics
    variables : GlobalVariables
        The integrator: the seed and the count of draws live in its global variables.
    """

    force_name = "AndersenThermostat"

    def __init__(
        self,
        force: openmm.AndersenThermostat,
        context: openmm.Context,
        dynamics: AxisDynamics,
        variables: GlobalVariables,
    ):
        if dynamics.method == "paper":
            raise ValueError(
                "the System holds an AndersenThermostat, whose collisions would restart the paper scheme's "
                'predictor-corrector at nearly every step: use method="splitting" (or "rk4", "rk5")'
            )
        self.seed = int(force.getRandomNumberSeed())
        self.context = context
        self.dynamics = dynamics
        self.variables = variables
        bodies = dynamics.bodies
        self._mass_sigma = 1.0 / np.sqrt(bodies.masses)[:, None]
        self._inertia_sigma = np.sqrt(bodies.moments_of_inertia)  # zero where I_j = 0: nothing drawn there

    def apply(self, step_count: int) -> None:
        """Collide each body with probability 1 - exp(-nu h) and redraw its momenta at the bath's temperature."""
        context, dynamics = self.context, self.dynamics
        frequency = context.getParameter(openmm.AndersenThermostat.CollisionFrequency())
        temperature = context.getParameter(openmm.AndersenThermostat.Temperature())
        probability = -math.expm1(-frequency * dynamics.timestep)
        draws = int(self.variables.getGlobalVariableByName(_ANDERSEN_DRAWS))
        generator = np.random.Generator(np.random.PCG64([_seed(self.variables, _ANDERSEN_SEED, self.seed), draws]))
        self.variables.setGlobalVariableByName(_ANDERSEN_DRAWS, draws + 1)
        selected = generator.random(dynamics.bodies.n_bodies) < probability
        count = int(selected.sum())
        if count == 0:
            return
        sigma = math.sqrt(BOLTZMANN * temperature)
        velocities = generator.standard_normal((count, 3)) * (sigma * self._mass_sigma[selected])
        spins = generator.standard_normal((count, 3)) * (sigma * self._inertia_sigma[selected])
        dynamics.set_body_velocities(selected, velocities, spins)


def _refusal(force: openmm.Force) -> str | None:
    """Why ``force`` cannot be honoured, or None for a Force that is no between-step Force or is honoured."""
    name = type(force).__name__
    if name in REFUSED_FORCES:
        return REFUSED_FORCES[name]
    honoured = ("MonteCarloBarostat", "CMMotionRemover", "AndersenThermostat")
    if name not in honoured and ("Barostat" in name or "Thermostat" in name):
        return "this integrator does not apply it"
    return None


def between_step_actions(
    forces: Sequence[openmm.Force], context: openmm.Context, dynamics: AxisDynamics, variables: GlobalVariables
) -> list[BetweenStepAction]:
    """The actions for the System's ``forces``, in their order; raises ValueError naming a refused Force.

    Parameters
    ----------
    forces : sequence of openmm.Force
        The System's Forces (``system.getForces()``).
    context : openmm.Context
    dynamics : AxisDynamics
    variables : GlobalVariables
        Holder of :data:`GLOBAL_VARIABLES` (the integrator).
    """
    actions: list[BetweenStepAction] = []
    barostats = 0
    for force in forces:
        reason = _refusal(force)
        if reason is not None:
            raise ValueError(
                f"the System holds a {type(force).__name__}, which OpenMM applies between the steps of its own "
                f"integrators and this integrator does not: remove it ({reason})"
            )
        if isinstance(force, openmm.CMMotionRemover):
            actions.append(CenterOfMassMotionRemoval(force, dynamics))
        elif isinstance(force, openmm.AndersenThermostat):
            actions.append(AndersenCollisions(force, context, dynamics, variables))
        elif isinstance(force, openmm.MonteCarloBarostat):
            barostats += 1
            if barostats > 1:
                raise ValueError("the System holds more than one MonteCarloBarostat: keep one")
            actions.append(MonteCarloVolumeMove(force, context, dynamics, variables))
    return actions
