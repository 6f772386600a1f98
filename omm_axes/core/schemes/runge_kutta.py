"""Explicit Runge-Kutta schemes: classical RK4 and Butcher's six-stage RK5."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from omm_axes.core.checkpoint import HistoryLayout, SchemeHistory
from omm_axes.core.schemes.protocol import Derivative

__all__ = ["RK4", "RK5", "ButcherTableau", "RungeKutta", "runge_kutta_step"]


@dataclass(frozen=True)
class ButcherTableau:
    """Coefficients of an explicit Runge-Kutta method."""

    name: str
    order: int
    a: tuple[tuple[float, ...], ...]  # strictly lower-triangular rows
    b: tuple[float, ...]


RK4 = ButcherTableau(
    "rk4",
    4,
    a=((), (0.5,), (0.0, 0.5), (0.0, 0.0, 1.0)),
    b=(1 / 6, 1 / 3, 1 / 3, 1 / 6),
)

RK5 = ButcherTableau(
    "rk5",
    5,
    a=(
        (),
        (1 / 4,),
        (1 / 8, 1 / 8),
        (0.0, -1 / 2, 1.0),
        (3 / 16, 0.0, 0.0, 9 / 16),
        (-3 / 7, 2 / 7, 12 / 7, -12 / 7, 8 / 7),
    ),
    b=(7 / 90, 0.0, 32 / 90, 12 / 90, 32 / 90, 7 / 90),
)


def runge_kutta_step(tableau: ButcherTableau, derivative: Derivative, y: NDArray, h: float) -> tuple[NDArray, NDArray]:
    """One explicit RK step; returns (y_new, f(y)) so that callers can keep the first stage."""
    stages: list[NDArray] = []
    argument = np.empty_like(y)  # one buffer for the stages' arguments
    for row in tableau.a:
        argument[...] = y
        for coefficient, stage in zip(row, stages, strict=False):
            if coefficient:
                argument += (h * coefficient) * stage
        stage = derivative(argument)
        stages.append(stage.copy() if np.may_share_memory(stage, argument) else stage)
    y_new = y.copy()
    for weight, stage in zip(tableau.b, stages, strict=True):
        if weight:
            y_new += (h * weight) * stage
    return y_new, stages[0]


class RungeKutta:
    """Explicit Runge-Kutta scheme with a fixed step.

    Parameters
    ----------
    tableau : ButcherTableau
    timestep : float
        Step h (ps).
    """

    variant: str | None = None

    def __init__(self, tableau: ButcherTableau, timestep: float):
        self.tableau = tableau
        self.name = tableau.name
        self.timestep = float(timestep)

    @classmethod
    def layout_for(cls) -> HistoryLayout:
        """A one-step method keeps no history."""
        return HistoryLayout(0, "state")

    @property
    def history_layout(self) -> HistoryLayout:
        """No history: 0 rows."""
        return self.layout_for()

    @property
    def next_timestep(self) -> float:
        """Size of the step the next ``advance`` will take (ps)."""
        return self.timestep

    def advance(self, derivative: Derivative, y: NDArray) -> NDArray:
        """Return the (uncorrected) state one step ahead of ``y``."""
        return runge_kutta_step(self.tableau, derivative, y, self.timestep)[0]

    def accept(self, y: NDArray) -> None:
        """Take note of the corrected state (nothing to remember for a one-step method)."""

    def get_history(self, copy: bool = True) -> SchemeHistory:
        """An empty history (a one-step method needs none to continue)."""
        return SchemeHistory()

    def set_history(self, history: SchemeHistory) -> None:
        """Accept an empty history; one with start values or a Nordsieck vector belongs to another scheme."""
        if history.start_derivatives or history.nordsieck is not None:
            raise ValueError(
                f"a {self.name} scheme keeps no history, got one of {len(history.rows)} rows: "
                "restore it into a dynamics with the method it was made with"
            )

    def shift_history(self, offset: NDArray, rate: NDArray) -> None:
        """Nothing to shift: a one-step method keeps no history."""

    def positions_changed(self, y: NDArray) -> bool:
        """Nothing to update: the next step starts from ``y`` alone."""
        return True

    def velocities_changed(self, y: NDArray, selected: NDArray) -> bool:
        """Nothing to update: the next step starts from ``y`` alone."""
        return True
