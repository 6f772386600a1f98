"""What a run needs to continue bit-identically, and the shape of a scheme's history.

:class:`HistoryLayout` says how much history a scheme keeps (known from its settings alone,
before any scheme is built, so that an adapter can size its storage); :class:`SchemeHistory`
is that history; :class:`DynamicsCheckpoint` is everything
:meth:`~omm_axes.core.dynamics.AxisDynamics.restore` needs: time, counters, the state and
the history in compact form, and the settings that must match to continue.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

__all__ = ["DynamicsCheckpoint", "HistoryLayout", "HistoryVectors", "SchemeHistory"]

#: What a history vector is like: the whole state y (``"state"``) or only its positions (R, U)
#: of a second-order layout (``"positions"``).
HistoryVectors = Literal["state", "positions"]


@dataclass(frozen=True)
class HistoryLayout:
    """How much history a scheme holds at most.

    Attributes
    ----------
    rows : int
        Most history vectors held at any time (0 for a one-step method).
    vectors : {"state", "positions"}
        Whether each row is like the state y or like its positions (R, U) only.
    """

    rows: int = 0
    vectors: HistoryVectors = "state"

    def __post_init__(self) -> None:
        if self.rows < 0:
            raise ValueError(f"a history has a non-negative number of rows, got {self.rows}")
        if self.vectors not in ("state", "positions"):
            raise ValueError(f"history vectors are 'state' or 'positions', got {self.vectors!r}")

    @property
    def values_per_site(self) -> int:
        """Most numbers per site in a compact row: 6 for a state vector, 3 for a positions vector.

        A body of M sites has at most M - 1 dynamical axes, so (R, U) carries at most 3 M
        numbers and (R, R-dot, U, U-dot) at most 6 M (:meth:`~omm_axes.core.forms.Form.compact`).
        """
        return 3 if self.vectors == "positions" else 6


@dataclass(frozen=True)
class SchemeHistory:
    """A scheme's history: what it must remember beyond the state to continue bit-identically.

    Attributes
    ----------
    steps_taken : int
        Steps taken so far (the start of a multistep scheme counts them).
    start_derivatives : tuple of ndarray
        The start's kept derivatives, oldest first, each like the layout's vectors.
    nordsieck : ndarray, shape=(order + 1, n) or None
        The Nordsieck vector once the multistep phase has begun, else None.
    """

    steps_taken: int = 0
    start_derivatives: tuple[NDArray[np.float64], ...] = ()
    nordsieck: NDArray[np.float64] | None = None

    @property
    def rows(self) -> list[NDArray[np.float64]]:
        """The history as a list of vectors: the Nordsieck rows once it exists, else the start derivatives."""
        return list(self.start_derivatives) if self.nordsieck is None else list(self.nordsieck)

    @classmethod
    def from_rows(cls, steps_taken: int, rows: list[NDArray[np.float64]], nordsieck: bool) -> SchemeHistory:
        """Inverse of :attr:`rows`: ``nordsieck`` says whether the rows are a Nordsieck vector."""
        if nordsieck:
            return cls(int(steps_taken), (), np.array(rows, dtype=float))
        return cls(int(steps_taken), tuple(np.asarray(row, dtype=float) for row in rows), None)

    def map(self, function: Callable[[NDArray[np.float64]], NDArray[np.float64]]) -> SchemeHistory:
        """The same history with ``function`` applied to each start derivative and to the Nordsieck vector.

        ``function`` acts on the last dimension (as :meth:`~omm_axes.core.forms.Form.compact` does).
        """
        return SchemeHistory(
            self.steps_taken,
            tuple(function(d) for d in self.start_derivatives),
            None if self.nordsieck is None else function(self.nordsieck),
        )


@dataclass(frozen=True)
class DynamicsCheckpoint:
    """Everything needed to continue a run bit-identically (MD units).

    Arrays hold only the informative components (:meth:`~omm_axes.core.forms.Form.compact`),
    at most 6 numbers per site per vector, so that they fit the per-particle storage of an
    OpenMM checkpoint.

    Attributes
    ----------
    time : float
        ps.
    step_count : int
    state : ndarray, shape=(n_compact,)
        The compact state vector.
    history : SchemeHistory
        The scheme's history, rows in compact form.
    max_deviation, max_deviation_before : float
        Largest constraint deviation so far, stored and before the correction.
    force_evaluations : int
    method, variant, form : str, str or None, str
        The settings the checkpoint was made with; they must match to continue.
    timestep : float
        Step of the main scheme (ps); must match to continue.
    """

    time: float
    step_count: int
    state: NDArray[np.float64]
    history: SchemeHistory
    max_deviation: float
    max_deviation_before: float
    force_evaluations: int
    method: str
    variant: str | None
    form: str
    timestep: float

    def mismatch(self, method: str, variant: str | None, form: str, timestep: float) -> str | None:
        """Why these settings cannot continue the checkpoint (one line), or None if they can."""
        if self.method != method:
            return (
                f"the checkpoint was made with method {self.method!r}, this dynamics uses {method!r}: "
                f"make it with method={self.method!r}"
            )
        if self.variant != variant:
            return (
                f"the checkpoint was made with the {self.variant} scheme, this dynamics uses {variant}: "
                f"make it with method_options={{'variant': {self.variant!r}}}"
            )
        if self.form != form:
            return (
                f"the checkpoint was made with the {self.form} form, this dynamics uses {form}: "
                f"make it with form={self.form!r}"
            )
        if self.timestep != timestep:
            return (
                f"the checkpoint was made with timestep {self.timestep} ps, this dynamics uses {timestep} ps: "
                f"make it with timestep={self.timestep}"
            )
        return None
