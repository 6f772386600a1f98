"""The splitting scheme with flexible constrained molecules: rigid bodies and RATTLE in one step.

Rigid bodies (rigid molecules, rigid constraint clusters) move by the principal-axis splitting
of :mod:`omm_axes.core.splitting`; the particles of constraint clusters that are not rigid
(a CH3 held by three C-H constraints, HBonds chains) are point bodies of the same
:class:`~omm_axes.core.rigidbody.RigidBodySet`, so the same kick and drift move them by velocity
Verlet, and their constraints are held by RATTLE (:mod:`omm_axes.core.constraints`):

    NVE:     B(h/2) A(h) S(h) B(h/2) P                                          (1)
    thermo:  B(h/2) A(h/2) S(h/2) P O P A(h/2) S(h/2) B(h/2) P                  (2)

B the kick, A the free flow (translation; rotor composition of the rigid bodies), S the
position projection along the bonds before the drift that A just took (its displacement, over
the drift's duration, goes into the momenta: RATTLE's lambda), P the projection of the
momenta onto the constraints' tangent space (RATTLE's mu), O the thermostat. (1) is RATTLE for
the flexible particles and the splitting for the bodies, one force evaluation per step; both
are symplectic and reversible and act on separate variables between the kicks, so (1) is
symplectic and time-reversible. In (2) each A S is RATTLE's drift (the geodesic drift of
Leimkuhler & Matthews 2016); O is linear in the momenta, so the tangent Gaussian it leaves
after P is the canonical distribution of the constrained momenta (Langevin), and the kinetic
energy a global rescaling sees is that of the tangent momenta (P before O). The rigid bodies
see exactly the steps of :class:`~omm_axes.core.schemes.splitting.SplittingScheme` and
:class:`~omm_axes.core.schemes.thermostatted.ThermostattedSplittingScheme`.

History and checkpoints are those of the splitting scheme (one row: forces and angular
momenta), the point bodies' rows holding their forces.

References
----------
B. Leimkuhler and C. Matthews, Proc. R. Soc. A 472, 20160138 (2016).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from omm_axes.core import splitting as sp
from omm_axes.core.constraints import BondConstraints
from omm_axes.core.schemes.protocol import Derivative
from omm_axes.core.schemes.splitting import SplittingSystem
from omm_axes.core.schemes.thermostatted import HalfStepVelocities
from omm_axes.core.thermostats import Thermostat

__all__ = ["HybridSplittingScheme"]


class HybridSplittingScheme(HalfStepVelocities):
    """(1) or, with a thermostat, (2); one force evaluation per step.

    Parameters
    ----------
    timestep : float
        h (ps).
    system : SplittingSystem
        The Lagrangian form of all bodies, the flexible particles among them as point bodies.
    constraints : BondConstraints
        Their constraints, indices into the bodies (``constraints.masses`` is ignored: the bodies' masses are used).
    thermostat : Thermostat, optional
        The O factor of (2).
    """

    compiled_kernels = False  # the projections sit between the compiled stages

    def __init__(
        self,
        timestep: float,
        system: SplittingSystem,
        constraints: BondConstraints,
        thermostat: Thermostat | None = None,
    ):
        super().__init__(timestep, system)
        masses = system.bodies.masses
        self.particles = np.unique(constraints.pairs)
        if self.particles.size and np.any(system.bodies.n_axes[self.particles] != 0):
            raise ValueError("constrained flexible particles must be point bodies")
        full = BondConstraints(
            constraints.pairs, constraints.distances, masses, constraints.tolerance, constraints.reference
        )
        self.constraints = full.subset(self.particles)
        self.thermostat = thermostat
        self._step_number: int | None = None

    @property
    def reports_half_step(self) -> bool:  # type: ignore[override]
        """With a thermostat, the half-step momenta of (2) projected as its last P leaves them (LangevinMiddle's
        convention); in NVE (1) the state's."""
        return self.thermostat is not None

    def _project_momenta(self, centers: NDArray, momenta: NDArray) -> NDArray[np.float64]:
        return self._project(centers, momenta)

    def begin_step(self, step_number: int) -> None:
        """The number of the step the next :meth:`advance` takes (the counter of a thermostat's draws)."""
        self._step_number = int(step_number)

    def _shake(self, old: NDArray, new: NDArray, momenta: NDArray, duration: float) -> None:
        """S: the flexible particles' positions along the pre-drift bonds, the momenta taking up the move."""
        index = self.particles
        if not index.size:
            return
        drifted = new[index]
        held = self.constraints.shake(old[index], drifted)
        momenta[index] += self.bodies.masses[index, None] * (held - drifted) / duration
        new[index] = held

    def _project(self, centers: NDArray, momenta: NDArray) -> NDArray[np.float64]:
        """P: the flexible particles' momenta onto the constraints' tangent space."""
        index = self.particles
        if index.size:
            momenta = momenta.copy()
            momenta[index] = self.constraints.project_momenta(centers[index], momenta[index])
        return momenta

    def _start(self, y: NDArray) -> sp.SplittingState:
        state = self._state(y)
        if self._row is None:  # a new start: its velocities onto the constraints
            return sp.SplittingState(
                state.centers,
                self._project(state.centers, state.center_momenta),
                state.axes,
                state.body_angular_momenta,
                state.center_forces,
                state.axis_forces,
            )
        return state

    def advance(self, derivative: Derivative, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """y one step ahead by (1) or (2)."""
        step = self._steps_taken if self._step_number is None else self._step_number
        self._step_number = None
        state = self._start(y)
        bodies, h = self.bodies, self.timestep
        half = 0.5 * h
        momenta, angular = sp.kick(
            state.center_momenta,
            state.body_angular_momenta,
            state.axes,
            state.center_forces,
            state.axis_forces,
            bodies,
            half,
        )
        if self.thermostat is None:
            centers = sp.translate(state.centers, momenta, bodies.masses, h)
            axes, angular = sp.rotor_flow(state.axes, angular, bodies, h)
            self._shake(state.centers, centers, momenta, h)
        else:
            middle = sp.translate(state.centers, momenta, bodies.masses, half)
            axes, angular = sp.rotor_flow(state.axes, angular, bodies, half)
            self._shake(state.centers, middle, momenta, half)
            momenta = self._project(middle, momenta)
            momenta, angular = self.thermostat.apply(momenta, angular, bodies, h, step)
            momenta = self._project(middle, momenta)
            centers = sp.translate(middle, momenta, bodies.masses, half)
            axes, angular = sp.rotor_flow(axes, angular, bodies, half)
            self._shake(middle, centers, momenta, half)
        center_forces, axis_forces = self.system.generalized_forces(centers, axes)
        momenta, angular = sp.kick(momenta, angular, axes, center_forces, axis_forces, bodies, half)
        momenta = self._project(centers, momenta)
        raw = sp.SplittingState(centers, momenta, axes, angular, center_forces, axis_forces)
        self._raw = raw
        center_velocities, axes_velocity = sp.state_velocities(raw, bodies)
        return self.system.pack(raw.centers, center_velocities, raw.axes, axes_velocity)
