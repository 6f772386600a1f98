"""The thermostatted splitting of :mod:`omm_axes.core.thermostats` as a :class:`~omm_axes.core.schemes.Scheme`.

It keeps the state and history of :class:`~omm_axes.core.schemes.splitting.SplittingScheme`
(one row: the forces and the angular momenta at the end of the last step), so checkpoints,
restarts and step changes work as for the NVE splitting. Its random draws are keyed by the
thermostat's seed and the step number that :meth:`ThermostattedSplittingScheme.begin_step`
announces before each step (the dynamics' step count), so a restored run draws what the
uninterrupted run drew.

Half-step momenta
-----------------
Two steps of (1) of :mod:`omm_axes.core.thermostats` run as ... A O A B(h/2) | B(h/2) A O A ...:
joined across the step boundary, the two half kicks are one full kick B(h) at the positions of
the boundary, and the sequence is B(h) A O A repeated, the "velocity, position, O, position" step
of OpenMM's ``LangevinMiddleIntegrator``. The momenta between A O A and the next B(h) are

    P' = P - (h/2) F_R,      L'_k = L_k - (h/2) u_k.tau,                               (1)

with P, L_k those of the step boundary and F_R, tau the force and torque at its positions. B does
not move R or U, so (1) is exactly inverted by P = P' + (h/2) F_R, L_k = L'_k + (h/2) u_k.tau.
For a harmonic potential of frequency omega, BAOAB samples the positions exactly and P' from
exactly the Maxwell distribution at every stable step (omega h < 2), whereas the boundary
momenta have <P^2> = m kT (1 - (omega h)^2 / 4) (Leimkuhler & Matthews 2013, sec. 4; the
tests solve the stationary covariance of the linear map independently). :meth:`half_step_momenta`
gives (1) and :meth:`take_half_step_velocities` inverts it for velocities handed in as half-step
ones. The scheme's state stays the step boundary's. A move of the positions between steps (a
Monte Carlo barostat) keeps the boundary momenta, not P', L': in the harmonic case the boundary's
positions and momenta are uncorrelated (a product density, which a Metropolis move of the
positions alone leaves in place), while cov(q, P') = (h/2) kT (per unit mass) is not zero.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from omm_axes.core import splitting as sp
from omm_axes.core.schemes.protocol import Derivative
from omm_axes.core.schemes.splitting import SplittingScheme, SplittingSystem
from omm_axes.core.thermostats import Thermostat, thermostatted_step
from omm_axes.core.vectors import cross

__all__ = ["HalfStepVelocities", "ThermostattedSplittingScheme"]


class HalfStepVelocities(SplittingScheme):
    """The half-step momenta (1) of a splitting step that ends in B(h/2): reported, and taken in.

    A scheme whose momenta are constrained after that kick (:mod:`~omm_axes.core.schemes.hybrid`)
    overrides :meth:`_project_momenta`, so that the reported and the restored momenta lie on the
    constraints' tangent space as the step's own do.
    """

    #: Whether the velocities this scheme reports are the half-step ones (1).
    reports_half_step = True

    def _project_momenta(self, centers: NDArray, momenta: NDArray) -> NDArray[np.float64]:
        """The momenta as a step leaves them after its last kick (unconstrained here)."""
        return momenta

    def _install_row(self, state: sp.SplittingState) -> None:
        """Keep ``state``'s forces and angular momenta as the history row (space frame for linear bodies)."""
        angular = state.body_angular_momenta
        if self._linear.any():
            angular = angular.copy()
            angular[self._linear] = sp.space_angular_momenta(state.axes[self._linear], angular[self._linear])
        self._row = self.system.pack(state.center_forces, angular, state.axis_forces, np.zeros_like(state.axis_forces))

    def _check_between_steps(self, what: str) -> None:
        if self._raw is not None or self._pending_row is not None:
            raise RuntimeError(f"{what} between advance() and accept(): call it between steps")

    def _boundary_state(self, y: NDArray[np.float64]) -> sp.SplittingState:
        """The state at y with the forces at its positions; without a row they are evaluated once and kept."""
        state = self._state(y)
        if self._row is None:
            self._install_row(state)
        return state

    def half_step_momenta(self, y: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """P' and L'_k of (1) at the state ``y`` of a step boundary.

        Returns
        -------
        center_momenta, body_angular_momenta : ndarray, shape=(n_bodies, 3)
            P' (dalton nm/ps) and L'_k (dalton nm^2/ps, in the frame of the axes the step uses: for a
            linear body the frame completed from u_1, :meth:`_state`).
        """
        self._check_between_steps("half_step_momenta()")
        state = self._boundary_state(y)
        momenta, angular = sp.kick(
            state.center_momenta,
            state.body_angular_momenta,
            state.axes,
            state.center_forces,
            state.axis_forces,
            self.bodies,
            -0.5 * self.timestep,
        )
        return self._project_momenta(state.centers, momenta), angular

    def half_step_velocities(self, y: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """R-dot' = P' / m (n_bodies, 3) nm/ps and u_k-dot' = omega' x u_k (n_bodies, 3, 3) 1/ps of (1), y's axes."""
        momenta, angular = self.half_step_momenta(y)
        return momenta / self.bodies.masses[:, None], self._axes_velocity(y, angular)

    def _axes_velocity(self, y: NDArray[np.float64], body_angular_momenta: NDArray) -> NDArray[np.float64]:
        """omega x u_k for every row of y's axes, omega = sum_j (L_j / I_j) u_j in the frame of :meth:`_state`."""
        frames = self._frames(self.system.unpack(y)[2])
        inertia = self.bodies.moments_of_inertia
        omega_body = np.divide(
            body_angular_momenta, inertia, out=np.zeros_like(body_angular_momenta), where=inertia > 0
        )
        omega = np.einsum("bj,bjd->bd", omega_body, frames)
        _, _, axes, _ = self.system.unpack(y)
        return cross(omega[:, None, :], axes)

    def _set_boundary(
        self, y: NDArray[np.float64], state: sp.SplittingState, momenta: NDArray, angular: NDArray
    ) -> None:
        """Write the boundary momenta (P, L_k) into y's velocities and the row, with ``state``'s forces."""
        _, center_velocities, _, axes_velocity = self.system.unpack(y)
        center_velocities[...] = momenta / self.bodies.masses[:, None]
        axes_velocity[...] = self._axes_velocity(y, angular)
        self._install_row(
            sp.SplittingState(state.centers, momenta, state.axes, angular, state.center_forces, state.axis_forces)
        )

    def take_half_step_velocities(self, y: NDArray[np.float64]) -> None:
        """Read y's velocities as the half-step ones (1) and turn them, in place, into the boundary's.

        The forces at y's positions are those of the row, or evaluated once (and kept) without one.
        """
        self._check_between_steps("take_half_step_velocities()")
        _, center_velocities, _, axes_velocity = self.system.unpack(y)
        frames = self._frames(self.system.unpack(y)[2])
        momenta = center_velocities * self.bodies.masses[:, None]
        angular = sp.angular_momenta_from_velocities(frames, axes_velocity, self.bodies.lambdas)
        if self._row is None:
            state = self._state(y)
        else:
            row_state = self._state(y)
            state = sp.SplittingState(
                row_state.centers, momenta, row_state.axes, angular, row_state.center_forces, row_state.axis_forces
            )
        momenta, angular = sp.kick(
            momenta, angular, state.axes, state.center_forces, state.axis_forces, self.bodies, 0.5 * self.timestep
        )
        momenta = self._project_momenta(state.centers, momenta)
        self._set_boundary(y, state, momenta, angular)


class ThermostattedSplittingScheme(HalfStepVelocities):
    """B(h/2) A(h/2) O(h) A(h/2) B(h/2) with the O of ``thermostat``; one force evaluation per step.

    Parameters
    ----------
    timestep : float
        h (ps).
    system : SplittingSystem
        The Lagrangian form.
    thermostat : Thermostat
        The middle factor; read at every step, so changes to its parameters take effect at the next one.
    rotation : {"composition", "exact"}
        The free-rotor flow of each A(h/2), as for :class:`~omm_axes.core.schemes.splitting.SplittingScheme`.
    """

    #: The compiled stages of the splitting run this scheme's step too, with the thermostat's
    #: NumPy update of the momenta between them (:meth:`advance`).
    compiled_kernels = True

    def __init__(
        self, timestep: float, system: SplittingSystem, thermostat: Thermostat, rotation: str = "composition"
    ):
        super().__init__(timestep, system, rotation)
        self.thermostat = thermostat
        self._step_number: int | None = None

    def begin_step(self, step_number: int) -> None:
        """The number of the step the next :meth:`advance` takes (the counter of its random draws)."""
        self._step_number = int(step_number)

    def advance(self, derivative: Derivative, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """y one step ahead; without :meth:`begin_step` the draws are keyed by the steps this scheme took."""
        step = self._steps_taken if self._step_number is None else self._step_number
        self._step_number = None
        compiled = getattr(self.system, "compiled", None)
        if compiled is not None and self._row is not None:
            # The same factors as thermostatted_step, each stage one compiled pass over the bodies.
            def middle(buffers) -> None:
                momenta, angular = self.thermostat.apply(
                    buffers.momenta, buffers.angular, self.bodies, self.timestep, step
                )
                buffers.momenta[...] = momenta
                buffers.angular[...] = angular

            raw_y, self._pending_row = compiled.splitting_step(
                y, self._row, self.timestep, self._sequence, middle, rotation=self._compiled_rotation()
            )
            self._raw = None
            return raw_y
        if self._rotor_flow is None:
            raw = thermostatted_step(
                self._state(y), self.system.generalized_forces, self.bodies, self.timestep, self.thermostat, step
            )
        else:
            raw = self._step_with_rotation(self._state(y), step)
        self._raw = raw
        center_velocities, axes_velocity = sp.state_velocities(raw, self.bodies)
        return self.system.pack(raw.centers, center_velocities, raw.axes, axes_velocity)

    def _step_with_rotation(self, state: sp.SplittingState, step: int) -> sp.SplittingState:
        """:func:`~omm_axes.core.thermostats.thermostatted_step` with this scheme's free-rotor flow in each A(h/2)."""
        assert self._rotor_flow is not None
        return thermostatted_step(
            state,
            self.system.generalized_forces,
            self.bodies,
            self.timestep,
            self.thermostat,
            step,
            rotation=self._rotor_flow,
        )
