"""What :class:`~omm_axes.core.dynamics.AxisDynamics` asks of a time-stepping scheme."""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from omm_axes.core.checkpoint import HistoryLayout, SchemeHistory

__all__ = ["Derivative", "Scheme"]

#: y -> f(y) for y' = f(y): one force evaluation per call; returns a new array, never ``y`` or a view of it.
Derivative = Callable[[NDArray[np.float64]], NDArray[np.float64]]


class Scheme(Protocol):
    """A fixed-step scheme for y' = f(y) on a flat float64 state vector.

    One step is ``y_raw = advance(f, y)``, then the caller's correction, then
    ``accept(y_corrected)``; a multistep scheme keeps its history between steps and hands it
    out through :meth:`get_history` so that a run can continue bit-identically.

    """

    @property
    def name(self) -> str:
        """The registry name (``"paper"``, ``"rk5"``, ``"rk4"``)."""
        ...

    @property
    def variant(self) -> str | None:
        """The predictor-corrector's variant (``"gear"``, ``"adams"``), None for a one-step method."""
        ...

    @property
    def timestep(self) -> float:
        """Step of the main scheme (ps)."""
        ...

    @property
    def next_timestep(self) -> float:
        """Size of the step the next :meth:`advance` will take (ps)."""
        ...

    @property
    def history_layout(self) -> HistoryLayout:
        """Most history vectors the scheme holds, and whether they are like y or like its positions."""
        ...

    def advance(self, derivative: Derivative, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """The uncorrected state one step ahead of ``y``, shape like ``y``."""
        ...

    def accept(self, y: NDArray[np.float64]) -> None:
        """Take note of the corrected state of the step just advanced."""
        ...

    def get_history(self, copy: bool = True) -> SchemeHistory:
        """The history needed to continue bit-identically (arrays copied unless ``copy`` is False)."""
        ...

    def set_history(self, history: SchemeHistory) -> None:
        """Continue from :meth:`get_history` output of a scheme with the same settings."""
        ...

    def shift_history(self, offset: NDArray[np.float64], rate: NDArray[np.float64]) -> None:
        """The trajectory behind the history changes by delta(t) = offset + (t - t_n) rate (vectors like y).

        Called between steps for a change that maps solutions onto solutions (a Galilean boost:
        offset the centre velocities or momenta, rate the velocity), so that the history stays exact.
        """
        ...

    def positions_changed(self, y: NDArray[np.float64]) -> bool:
        """The stored state became ``y`` by a move that is no solution (a barostat's scaling).

        Update the history at ``y`` and return True, or return False to be built afresh.
        """
        ...

    def velocities_changed(self, y: NDArray[np.float64], selected: NDArray[np.bool_]) -> bool:
        """The ``selected`` bodies' velocities in the stored state became those of ``y`` (a thermostat's redraw).

        Update the history at ``y`` and return True, or return False to be built afresh.
        """
        ...
