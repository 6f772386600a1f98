"""The splitting integrator of :mod:`omm_axes.core.splitting` as a :class:`~omm_axes.core.schemes.Scheme`.

The scheme advances the Lagrangian state y = (R, R-dot, u, u-dot) but integrates its own
variables: R, P = m R-dot, the axes and the body-frame angular momenta L_k, with the
generalized forces at (R, U) kept from the end of the last step. Between steps its state is
a function of the stored y and one history row, so that a run continues bit-identically:

* R, R-dot and the axes are read from the corrected y handed to :meth:`SplittingScheme.accept`
  (P = m R-dot);
* the row, like y in its layout, holds F_R where R sits, the angular momenta where R-dot
  sits, F_k where the axes sit, and zeros where u-dot sits; only the dynamical rows of F_k
  are non-zero, so the row survives :meth:`~omm_axes.core.forms.Form.compact`.

The u-dot of y is an output (u_k-dot = omega x u_k with omega_j = L_j / I_j); it is read only
when the scheme starts without a history (its first step, after a change of state), which
costs one extra force evaluation. The section-4 correction removes only round-off from the
axes, but for a linear body it rebuilds the completion axes u_2, u_3 (as does a restore from a
checkpoint, which keeps only u_1): the row holds a linear body's angular momentum in the space
frame, L = sum_j L_j u_j, and each step takes its body components L_j = u_j.L in a frame
completed from u_1 alone. The other bodies' rows hold L_k.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from omm_axes.core import splitting as sp
from omm_axes.core.checkpoint import HistoryLayout, SchemeHistory
from omm_axes.core.correction import complete_axes
from omm_axes.core.rigidbody import RigidBodySet
from omm_axes.core.rotor import ROTATIONS, check_rotation, exact_free_rotation
from omm_axes.core.schemes.protocol import Derivative

__all__ = ["SplittingScheme", "SplittingSystem"]


class SplittingSystem(Protocol):
    """What the splitting scheme needs of a form: its bodies, forces at (R, U), and y's layout."""

    bodies: RigidBodySet

    def generalized_forces(self, centers: NDArray, axes: NDArray) -> tuple[NDArray, NDArray]:
        """(F_R (n, 3) kJ/mol/nm, F_k (n, 3, 3) kJ/mol) at (R, U): one force evaluation."""
        ...

    def unpack(self, y: NDArray) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """Views of (R, R-dot, U, U-dot) into ``y``."""
        ...

    @staticmethod
    def pack(*parts: NDArray) -> NDArray:
        """The state vector of (R, R-dot, U, U-dot)."""
        ...


class SplittingScheme:
    """Symplectic, time-reversible second-order splitting, one force evaluation per step.

    Parameters
    ----------
    timestep : float
        Step h (ps).
    system : SplittingSystem
        The Lagrangian form of the dynamics (bodies, generalized forces, layout of y).
    rotation : {"composition", "exact"}
        The free-rotor flow (:data:`~omm_axes.core.rotor.ROTATIONS`): the 1-2-3-2-1 composition of
        rotations about the principal axes, or the exact flow of :mod:`~omm_axes.core.rotor`. The
        compiled step runs the exact flow in NumPy between its compiled stages.
    """

    name = "splitting"
    variant: str | None = None
    #: Whether :meth:`advance` may run the form's compiled step. A subclass that changes the step
    #: (a thermostat's stage between the kicks) gets False unless it declares its own value, so that
    #: the compiled step, which knows only this scheme's stages, never replaces its step silently.
    compiled_kernels = True

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        cls.compiled_kernels = bool(cls.__dict__.get("compiled_kernels", False))

    def __init__(self, timestep: float, system: SplittingSystem, rotation: str = "composition"):
        self.rotation = check_rotation(rotation)
        self.timestep = float(timestep)
        self.system = system
        self.bodies = system.bodies
        self._linear = system.bodies.n_axes == 1
        self._row: NDArray[np.float64] | None = None  # (F_R, L_k, F_k, 0) at the start of the next step
        self._raw: sp.SplittingState | None = None  # the uncorrected end of the step just advanced
        self._pending_row: NDArray[np.float64] | None = None  # the row of a compiled step just advanced
        self._sequence = np.array(sp.ROTOR_SEQUENCE, dtype=float)
        self._rotor_flow = None if self.rotation == "composition" else ROTATIONS[self.rotation]
        self._rotors = np.flatnonzero(system.bodies.n_axes >= 2)
        if self._rotor_flow is not None:
            self._sequence = np.zeros((0, 2))  # the compiled flow then translates (and turns linear bodies) only
        self._steps_taken = 0

    def _compiled_rotation(self) -> Any:
        """The free-rotor flow of the 3-D and planar bodies in place on a compiled step's buffers, or None."""
        if self._rotor_flow is None:
            return None
        rotors = self._rotors
        inertia = self.bodies.moments_of_inertia[rotors]

        def rotate(buffers: Any, duration: float) -> None:
            axes, angular = exact_free_rotation(buffers.axes[rotors], buffers.angular[rotors], inertia, duration)
            buffers.axes[rotors], buffers.angular[rotors] = axes, angular

        return rotate

    @classmethod
    def layout_for(cls) -> HistoryLayout:
        """One row like the state y: (F_R, L_k, F_k, 0)."""
        return HistoryLayout(1, "state")

    @property
    def history_layout(self) -> HistoryLayout:
        """One state-like row."""
        return self.layout_for()

    @property
    def next_timestep(self) -> float:
        """Size of the step the next ``advance`` will take (ps)."""
        return self.timestep

    def _frames(self, axes: NDArray) -> NDArray:
        """The axes a step uses: ``axes`` itself, or a copy with each linear body's frame completed from u_1 alone."""
        linear = self._linear
        if not linear.any():
            return axes
        frames = np.zeros((int(linear.sum()), 3, 3))
        frames[:, 0] = axes[linear, 0]
        complete_axes(frames, np.ones(len(frames), dtype=int), in_place=True)
        axes = axes.copy()
        axes[linear] = frames
        return axes

    def _state(self, y: NDArray) -> sp.SplittingState:
        """The state at y: from y and the history row, or from y alone (one force evaluation) without one.

        A linear body's frame is rebuilt from u_1 alone, so that the step does not depend on
        the completion axes y happens to carry.
        """
        centers, center_velocities, axes, axes_velocity = self.system.unpack(y)
        linear = self._linear
        axes = self._frames(axes)
        if self._row is None:
            return sp.initial_state(
                self.bodies, centers, center_velocities, axes, axes_velocity, self.system.generalized_forces
            )
        center_forces, angular, axis_forces, _ = self.system.unpack(self._row)
        if linear.any():
            angular = angular.copy()
            angular[linear] = np.einsum("bjd,bd->bj", axes[linear], angular[linear])
            angular[linear, 0] = 0.0
        momenta = center_velocities * self.bodies.masses[:, None]
        return sp.SplittingState(centers, momenta, axes, angular, center_forces, axis_forces)

    def advance(self, derivative: Derivative, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """y one step ahead (u-dot from the new L_k); ``derivative`` is not used, the system's forces are.

        With the system's compiled kernels (``system.compiled``) and a history row, the same step
        runs as one compiled pass per stage (:meth:`~omm_axes.core.kernels.CompiledForm.splitting_step`).
        """
        compiled = getattr(self.system, "compiled", None)
        if compiled is not None and self._row is not None and self.compiled_kernels:
            raw_y, self._pending_row = compiled.splitting_step(
                y, self._row, self.timestep, self._sequence, rotation=self._compiled_rotation()
            )
            self._raw = None
            return raw_y
        raw = sp.splitting_step(
            self._state(y), self.system.generalized_forces, self.bodies, self.timestep, rotation=self._rotor_flow
        )
        self._raw = raw
        center_velocities, axes_velocity = sp.state_velocities(raw, self.bodies)
        return self.system.pack(raw.centers, center_velocities, raw.axes, axes_velocity)

    def accept(self, y: NDArray[np.float64]) -> None:
        """Keep the step's forces and angular momenta (in the space frame for linear bodies) as the history row."""
        if self._pending_row is not None:
            self._row, self._pending_row = self._pending_row, None
            self._steps_taken += 1
            return
        if self._raw is None:
            raise RuntimeError("accept() follows advance(): there is no step to accept")
        raw, self._raw = self._raw, None
        angular = raw.body_angular_momenta
        if self._linear.any():
            angular = angular.copy()
            angular[self._linear] = sp.space_angular_momenta(raw.axes[self._linear], angular[self._linear])
        self._row = self.system.pack(raw.center_forces, angular, raw.axis_forces, np.zeros_like(raw.axis_forces))
        self._steps_taken += 1

    def get_history(self, copy: bool = True) -> SchemeHistory:
        """The row (F_R, L_k, F_k, 0), packed like y, once a step has been accepted; else no rows."""
        if self._row is None:
            return SchemeHistory(self._steps_taken)
        return SchemeHistory(self._steps_taken, (self._row.copy() if copy else self._row,), None)

    def set_history(self, history: SchemeHistory) -> None:
        """Continue from :meth:`get_history` output; R, R-dot and the axes come from the next ``advance``'s y."""
        if history.nordsieck is not None or len(history.start_derivatives) > 1:
            raise ValueError(
                f"a splitting scheme keeps one history row, got {len(history.rows)}: "
                "restore it into a dynamics with the method it was made with"
            )
        rows = history.start_derivatives
        self._row = np.array(rows[0], dtype=float) if rows else None
        self._raw = None
        self._pending_row = None
        self._steps_taken = int(history.steps_taken)

    def shift_history(self, offset: NDArray, rate: NDArray) -> None:
        """Nothing to shift for a boost: the row holds forces and angular momenta, which it leaves alone.

        The centre velocities are read from the next ``advance``'s y, which the caller has shifted.
        """

    def positions_changed(self, y: NDArray[np.float64]) -> bool:
        """Recompute the row's forces F_R, F_k at the positions of ``y`` (one force evaluation); keep the L_k.

        The angular momenta are velocities, which a move of the positions leaves alone; the forces
        are those at the new positions, as the first half kick of the next step needs them.
        """
        if self._raw is not None or self._pending_row is not None:
            raise RuntimeError("positions_changed() between advance() and accept(): move the positions between steps")
        if self._row is None:
            return True  # the next advance starts from y alone
        centers, _, axes, _ = self.system.unpack(y)
        center_forces, axis_forces = self.system.generalized_forces(centers, axes)
        _, angular, _, _ = self.system.unpack(self._row)
        self._row = self.system.pack(center_forces, angular, axis_forces, np.zeros_like(axis_forces))
        return True

    def velocities_changed(self, y: NDArray[np.float64], selected: NDArray[np.bool_]) -> bool:
        """Take the ``selected`` bodies' spins from the u-dot of ``y``; the forces (of the positions) are kept.

        L_j = u_j . sum_k lambda_k u_k x u_k-dot (in the space frame for linear bodies, as the row holds them).
        """
        if self._raw is not None or self._pending_row is not None:
            raise RuntimeError("velocities_changed() between advance() and accept(): change velocities between steps")
        if self._row is None:
            return True  # the next advance starts from y alone
        _, _, axes, axes_velocity = self.system.unpack(y)
        spins = sp.angular_momenta_from_velocities(
            axes[selected], axes_velocity[selected], self.bodies.lambdas[selected]
        )
        linear = self._linear[selected]
        if linear.any():
            spins[linear] = sp.space_angular_momenta(axes[selected][linear], spins[linear])
        row = self._row.copy()
        _, angular, _, _ = self.system.unpack(row)
        angular[selected] = spins
        self._row = row
        return True


def make_splitting(
    timestep: float, system: SplittingSystem | None = None, rotation: str = "composition", **_: Any
) -> SplittingScheme:
    """Build a :class:`SplittingScheme`; ``system`` is the Lagrangian form (required)."""
    if system is None:
        raise ValueError("the splitting scheme needs the form's forces: build it with system=<Lagrangian form>")
    return SplittingScheme(timestep, system, rotation)
