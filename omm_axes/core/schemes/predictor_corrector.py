"""Time-stepping schemes for first-order systems y' = f(y) (Perram & Petersen, section 5).

The schemes know nothing of rigid bodies: they advance a flat float64 state vector with a
``derivative`` callable (one force evaluation per call), and leave the section-4
correction to the caller, which hands the corrected state back through ``accept``. Both
forms of the equations of motion are first-order systems (Lagrangian: (R, R-dot, u, u-dot);
Hamiltonian: (R, P, u, p)), so the Runge-Kutta and Adams schemes work with either; Gear's
needs the Lagrangian form's (q, v) pairs (a :class:`SecondOrderLayout` says where they are).
A ``derivative`` must return a new array, not its argument or a view of it.

Schemes
-------
``rk4``
    Classical fourth-order Runge-Kutta, 4 evaluations per step.
``rk5``
    Butcher's six-stage fifth-order Runge-Kutta (Butcher 1964; Hairer, Norsett & Wanner,
    *Solving ODEs I*, sec. II.5), 6 evaluations per step.
``paper``
    The paper's scheme: ``start_steps`` (7) RK5 steps of ``start_timestep`` (0.52 fs), then a
    seventh-order predictor-corrector at ``timestep`` (2.1 fs): Gear's, for second-order
    equations, with one force evaluation per step (``variant="gear"``, the default), or the
    order-7 Adams method for first-order systems (``variant="adams"``).

The predictor-correctors, and why these forms
---------------------------------------------
The paper names only "a seventh order predictor-corrector algorithm" started from 7 RK
steps, i.e. from 8 start values at spacing h0, followed by a larger step h. Both variants
carry their history in Nordsieck form (Nordsieck 1962; Gear 1971; HNW III.6), a vector of
scaled derivatives at the current time, which fits the paper's protocol exactly: the start
values give the vector directly, and changing the step from h0 to h is a rescaling
z_j -> (h/h0)^j z_j, which a multistep method in difference form cannot do. The start step
h0 must not be much smaller than h: rescaling multiplies the error of the j-th component
by (h/h0)^j (h/h0 = 4 in the paper).

One step (PEC, or P(EC)^m with ``corrector_iterations`` = m):

    predict   z~ = P z            (P the Pascal matrix: Taylor shift by one step)
    evaluate  f at the predicted state
    correct   z = z~ + l * residual

Gear (second-order, the default). The Lagrangian form is y'' = a(q, v) with q = (R, u_k);
the history is z = (q, h q', h^2 q''/2!, ..., h^7 q^(7)/7!), eight values, the forces are
evaluated at the predicted (q, v = z~_1 / h), the residual is h^2 a / 2 - z~_2, and l holds
Gear's coefficients (:data:`GEAR_SECOND_ORDER`). It is the classic "Gear predictor-corrector"
of molecular dynamics, of order 7 (8 on the undamped oscillator). Its single pass is stable
on y'' = -omega^2 y up to h omega of about 0.45 (where the spectral radius of its linear
step map exceeds 1); velocity-dependent accelerations, such as the multipliers' terms in
u-dot, lower the bound.

Adams (first-order). z = (y, h y', ..., h^7 y^(7)/7!) represents the polynomial p of degree
q with p(t_n) = y_n and p'(t_{n-j}) = f_{n-j}, j = 0..q-1; the residual is h f - z~_1 and l
holds the coefficients of Lambda(x) / Lambda'(0), Lambda(x) = int_{-1}^{x} prod_{j=1}^{q-1}
(s + j) ds: the corrected z is the implicit Adams (Adams-Moulton) step of order q, with the
explicit Adams step as predictor. It serves the Hamiltonian form, whose state (R, P, u, p) is
not a (q, v) pair. Its single pass is stable on an oscillator only up to h omega of about
0.028, a sixteenth of Gear's bound, so it defaults to P(EC)^2, two evaluations per step.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from math import factorial
from typing import Any

import numpy as np
from numpy.polynomial import polynomial as poly
from numpy.typing import NDArray

from omm_axes.core.checkpoint import HistoryLayout, HistoryVectors, SchemeHistory
from omm_axes.core.schemes.protocol import Derivative
from omm_axes.core.schemes.runge_kutta import RK5, ButcherTableau, runge_kutta_step

__all__ = [
    "GEAR_SECOND_ORDER",
    "AdamsPredictorCorrector",
    "GearPredictorCorrector",
    "PredictorCorrector",
    "SecondOrderLayout",
    "adams_nordsieck_vector",
    "predict_in_place",
    "stormer_nordsieck_vector",
]


def adams_nordsieck_vector(order: int) -> NDArray[np.float64]:
    """Correction vector l of the order-q Adams-Moulton method in Nordsieck form, length q + 1."""
    integrand = np.array([1.0])
    for j in range(1, order):
        integrand = poly.polymul(integrand, [float(j), 1.0])
    antiderivative = poly.polyint(integrand, lbnd=-1.0)
    return antiderivative / factorial(order - 1)


#: Gear's corrector coefficients for y'' = f(y) in Nordsieck form, q + 1 values (Gear 1971;
#: Allen & Tildesley, *Computer Simulation of Liquids*, app. E, which also gives l_0 = 3/20
#: instead of 3/16 for 6 values when f depends on y'). Entries 2..q are those of the implicit
#: Stormer-Cowell polynomial (:func:`stormer_nordsieck_vector` derives them, and the tests
#: compare); l_1 is what order q requires once the velocity is carried in the history, and
#: l_0, which the order leaves free, is Gear's choice for stability.
GEAR_SECOND_ORDER: dict[int, tuple[Fraction, ...]] = {
    q: tuple(Fraction(c) for c in values.split())
    for q, values in {
        3: "1/6 5/6 1 1/3",
        4: "19/120 3/4 1 1/2 1/12",
        5: "3/16 251/360 1 11/18 1/6 1/60",
        6: "863/6048 665/1008 1 25/36 35/144 1/24 1/360",
        7: "1925/14112 19087/30240 1 137/180 5/16 17/240 1/120 1/2520",
    }.items()
}


def stormer_nordsieck_vector(order: int) -> NDArray[np.float64]:
    """Correction vector of the implicit Stormer-Cowell method for y'' = f in Nordsieck form.

    The correction adds c(x) = delta * sum_j l_j x^j (x = (t - t_n) / h) to the predicted
    polynomial so that it keeps its values at t_{n-1}, t_{n-2} and its second derivative at
    t_{n-1} .. t_{n-q+2}: c(-1) = c(-2) = 0, c'' proportional to prod_{j=1}^{q-2} (x + j),
    and l_2 = 1 (the corrected z_2 = h^2 y''/2 is the evaluated one).
    """
    second = np.array([1.0])
    for j in range(1, order - 1):
        second = poly.polymul(second, [float(j), 1.0])
    c = poly.polyint(second, m=2)
    # c + a + b x vanishes at x = -1 and x = -2
    a, b = np.linalg.solve([[1.0, -1.0], [1.0, -2.0]], [-poly.polyval(-1.0, c), -poly.polyval(-2.0, c)])
    c = np.asarray(c, dtype=float).copy()
    c[0] += a
    c[1] += b
    return c / c[2]


def predict_in_place(nordsieck: NDArray) -> None:
    """z <- P z, the Taylor shift of a Nordsieck history by one step, by repeated row additions.

    The same as multiplying by the Pascal matrix (P_ij = C(j, i)), without the temporaries of
    a matrix product or its BLAS threads, which would compete with the force backend's threads.

    Parameters
    ----------
    nordsieck : ndarray, shape=(q + 1, n)
        The history, shifted in place.
    """
    last = nordsieck.shape[0] - 1
    for k in range(last):
        for j in range(last - 1, k - 1, -1):
            nordsieck[j] += nordsieck[j + 1]


@dataclass(frozen=True)
class SecondOrderLayout:
    """Where a first-order state y holds the positions q and the velocities v of y'' = a(q, v).

    ``positions`` and ``velocities`` are lists of (start, stop) blocks of y, in matching order,
    so that the derivative f(y) holds v where y holds q. The default, for a state of size 2m,
    is y = (q, v) by halves.
    """

    positions: tuple[tuple[int, int], ...]
    velocities: tuple[tuple[int, int], ...]

    @classmethod
    def halves(cls, size: int) -> SecondOrderLayout:
        """y = (q, v) by halves, for a state of even ``size``."""
        if size % 2:
            raise ValueError(f"a second-order scheme needs y = (q, v) of even size, got {size}")
        return cls(((0, size // 2),), ((size // 2, size),))

    def check(self, size: int) -> None:
        """Raise unless the blocks cover 0..size exactly once, with as many positions as velocities."""
        covered = np.zeros(size, dtype=int)
        for start, stop in self.positions + self.velocities:
            covered[start:stop] += 1
        n_q = sum(stop - start for start, stop in self.positions)
        n_v = sum(stop - start for start, stop in self.velocities)
        if n_q != n_v or not np.all(covered == 1) or n_q + n_v != size:
            raise ValueError(
                f"the second-order layout must cover a state of size {size} exactly once with as many "
                f"positions as velocities; got {n_q} positions and {n_v} velocities"
            )

    def gather(self, y: NDArray, blocks: tuple[tuple[int, int], ...]) -> NDArray:
        """The ``blocks`` of ``y`` (``positions`` or ``velocities``) as one new vector."""
        if len(blocks) == 1:
            return y[blocks[0][0] : blocks[0][1]].copy()
        return np.concatenate([y[start:stop] for start, stop in blocks])

    def assemble(self, q: NDArray, v: NDArray, size: int) -> NDArray:
        """The state of length ``size`` holding positions ``q`` and velocities ``v``; inverse of :meth:`gather`."""
        y = np.empty(size)
        for blocks, part in ((self.positions, q), (self.velocities, v)):
            offset = 0
            for start, stop in blocks:
                y[start:stop] = part[offset : offset + stop - start]
                offset += stop - start
        return y


class PredictorCorrector:
    """Common part of the predictor-correctors: the Runge-Kutta start, the history, the state.

    Subclasses define ``start_from_history`` (history from the start values), ``_history_needed``
    (how many start derivatives it takes), ``_corrector_vector``, ``_step`` and ``accept``. The
    history holds vectors like ``history_vectors``: ``"state"`` (like y) or ``"positions"``
    (like q of a second-order layout). Parameters as for :class:`GearPredictorCorrector`;
    ``corrector_iterations`` defaults to the variant's ``default_corrector_iterations``.
    """

    name = "paper"
    variant: str = ""
    #: Whether the step may run the form's compiled kernels (``compiled``): Gear's and Adams' steps
    #: declare True; any other subclass gets False unless it declares its own value, so that a
    #: changed step is never replaced by the compiled one of its parent.
    compiled_kernels = False

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        cls.compiled_kernels = bool(cls.__dict__.get("compiled_kernels", False))

    history_vectors: HistoryVectors = "state"
    default_corrector_iterations = 1
    _least_start_steps = 0  # the least start_steps is order + this

    def __init__(
        self,
        timestep: float,
        start_timestep: float,
        start_steps: int = 7,
        order: int = 7,
        corrector_iterations: int | None = None,
        start_tableau: ButcherTableau = RK5,
        layout: SecondOrderLayout | None = None,
        compiled: Any = None,
    ):
        start_steps, order, corrector_iterations = self._checked(start_steps, order, corrector_iterations)
        self.timestep = float(timestep)
        self.start_timestep = float(start_timestep)
        self.start_steps = start_steps
        self.order = order
        self.corrector_iterations = corrector_iterations
        self.start_tableau = start_tableau
        self.layout = layout  # used by second-order variants
        # The form's compiled kernels (omm_axes.core.kernels.CompiledForm), or None for the NumPy steps.
        self.compiled = compiled
        self._layout_checked = False
        self._l = self._corrector_vector()
        self._start_derivatives: list[NDArray] = []
        self._steps_taken = 0
        self._nordsieck: NDArray | None = None
        self._pending: NDArray | None = None  # predicted-corrected history awaiting the corrected y

    @staticmethod
    def _orders() -> tuple[int, ...]:
        return tuple(range(2, 13))

    @classmethod
    def _checked(cls, start_steps: int, order: int, corrector_iterations: int | None) -> tuple[int, int, int]:
        """The settings as ints, corrector_iterations defaulted; raises on values the scheme cannot use."""
        if corrector_iterations is None:
            corrector_iterations = cls.default_corrector_iterations
        if order not in cls._orders():
            raise ValueError(f"{cls.variant} predictor-corrector order must be one of {cls._orders()}, got {order}")
        least = order + cls._least_start_steps
        if start_steps < least:
            raise ValueError(
                f"start_steps must be at least {least} to fill the order-{order} history, got {start_steps}"
            )
        if corrector_iterations < 1:
            raise ValueError(f"corrector_iterations must be at least 1, got {corrector_iterations}")
        return int(start_steps), int(order), int(corrector_iterations)

    @classmethod
    def layout_for(
        cls, start_steps: int = 7, order: int = 7, corrector_iterations: int | None = None
    ) -> HistoryLayout:
        """The history layout of a scheme with these settings, without building it (checks them as it would).

        The start keeps one derivative per start step, the multistep phase the order + 1
        Nordsieck rows: at most max(order + 1, start_steps) vectors.
        """
        start_steps, order, _ = cls._checked(start_steps, order, corrector_iterations)
        return HistoryLayout(max(order + 1, start_steps), cls.history_vectors)

    @property
    def history_layout(self) -> HistoryLayout:
        """Most history vectors held at any time (start derivatives, then the Nordsieck rows), and their kind."""
        return HistoryLayout(max(self.order + 1, self.start_steps), self.history_vectors)

    @property
    def next_timestep(self) -> float:
        """Size of the step the next ``advance`` will take (ps): h0 during the start, then h."""
        return self.timestep if self._steps_taken >= self.start_steps else self.start_timestep

    def _keep(self, first_stage: NDArray) -> NDArray:
        """What the start keeps of a step's first stage f(y_j)."""
        return first_stage

    def advance(self, derivative: Derivative, y: NDArray) -> NDArray:
        """Return the (uncorrected) state one step ahead of ``y``; :meth:`accept` must follow."""
        if self._steps_taken < self.start_steps:
            y_new, first_stage = runge_kutta_step(self.start_tableau, derivative, y, self.start_timestep)
            self._start_derivatives.append(self._keep(first_stage))
            return y_new
        if self._nordsieck is None:
            history = [self._keep(derivative(y))] + self._start_derivatives[::-1]
            self.start_from_history(y, np.array(history[: self._history_needed()]), self.start_timestep)
        return self._step(derivative, y)

    def start_from_history(self, y: NDArray, derivatives: NDArray, spacing: float) -> None:
        raise NotImplementedError

    def _history_needed(self) -> int:
        raise NotImplementedError

    def _corrector_vector(self) -> NDArray[np.float64]:
        raise NotImplementedError

    def _step(self, derivative: Derivative, y: NDArray) -> NDArray:
        raise NotImplementedError

    def accept(self, y: NDArray) -> None:
        """Take the corrected state ``y`` of the step just advanced into the history."""
        raise NotImplementedError

    def _history(self) -> NDArray:
        if self._nordsieck is None:
            raise RuntimeError("the multistep phase has not begun: call start_from_history or advance from the start")
        return self._nordsieck

    def _began(self, nordsieck: NDArray) -> None:
        self._nordsieck = nordsieck
        self._steps_taken = max(self._steps_taken, self.start_steps)
        self._start_derivatives = []

    def get_history(self, copy: bool = True) -> SchemeHistory:
        """History needed to continue bit-identically (arrays copied unless ``copy`` is False)."""

        def take(array: NDArray) -> NDArray:
            return array.copy() if copy else array

        return SchemeHistory(
            self._steps_taken,
            tuple(take(d) for d in self._start_derivatives),
            None if self._nordsieck is None else take(self._nordsieck),
        )

    def set_history(self, history: SchemeHistory) -> None:
        """Continue from :meth:`get_history` output of a scheme with the same settings (arrays copied)."""
        self._steps_taken = int(history.steps_taken)
        self._start_derivatives = [np.array(d, dtype=float) for d in history.start_derivatives]
        nordsieck = history.nordsieck
        self._nordsieck = None if nordsieck is None else np.array(nordsieck, dtype=float)
        self._pending = None

    def _row(self, vector: NDArray) -> NDArray:
        """What a Nordsieck row holds of a state-like ``vector`` (all of it; Gear's: its positions)."""
        return vector

    def shift_history(self, offset: NDArray, rate: NDArray) -> None:
        """Shift the history for a trajectory changed by delta(t) = offset + (t - t_n) rate (vectors like y).

        delta is linear in t, so of the Nordsieck vector (z_j = h^j y^(j)(t_n) / j!) only z_0 and
        z_1 change, by offset and h rate; a kept start derivative f(y_j) = y'(t_j) changes by rate
        (what the variant keeps of it: Gear keeps the accelerations, which a boost leaves alone).
        Exact, not an approximation, for a delta that maps solutions onto solutions (a boost).
        """
        if self._pending is not None:
            raise RuntimeError("shift_history() between advance() and accept(): shift the history between steps")
        if self._nordsieck is not None:
            self._nordsieck[0] += self._row(offset)
            self._nordsieck[1] += self.timestep * self._row(rate)
        if self._start_derivatives:
            change = self._keep(rate)
            for derivative in self._start_derivatives:
                derivative += change

    def positions_changed(self, y: NDArray) -> bool:
        """False: a multistep history holds the past of a trajectory that a move of the positions ends; restart."""
        return False

    def velocities_changed(self, y: NDArray, selected: NDArray) -> bool:
        """False: a multistep history holds the past of a trajectory that new velocities end; restart."""
        return False


class GearPredictorCorrector(PredictorCorrector):
    """The paper's scheme: RK5 start, then Gear's predictor-corrector for y'' = a(q, v).

    Parameters
    ----------
    timestep : float
        Step h of the predictor-corrector (ps).
    start_timestep : float
        Step h0 of the Runge-Kutta start (ps).
    start_steps : int
        Number of start steps; at least ``order - 2`` (with the evaluation that ends the start,
        they give the order - 1 accelerations of the history).
    order : int
        Gear's order q (q + 1 values; 7 in the paper).
    corrector_iterations : int, optional
        Evaluate-correct passes per step; default 1 (PEC, one force evaluation per step).
    start_tableau : ButcherTableau
        Runge-Kutta method of the start (RK5).
    layout : SecondOrderLayout, optional
        Where y holds q and v; by default y = (q, v) by halves.
    """

    variant = "gear"
    history_vectors = "positions"
    compiled_kernels = True
    _least_start_steps = -2

    def _corrector_vector(self) -> NDArray[np.float64]:
        return np.array([float(c) for c in GEAR_SECOND_ORDER[self.order]])

    @staticmethod
    def _orders() -> tuple[int, ...]:
        return tuple(GEAR_SECOND_ORDER)

    def _layout(self, size: int) -> SecondOrderLayout:
        if self.layout is None:
            self.layout = SecondOrderLayout.halves(size)
        if not self._layout_checked:
            self.layout.check(size)
            self._layout_checked = True
        return self.layout

    def _keep(self, first_stage: NDArray) -> NDArray:
        layout = self._layout(first_stage.size)
        return layout.gather(first_stage, layout.velocities)  # the accelerations

    def _row(self, vector: NDArray) -> NDArray:
        layout = self._layout(vector.size)
        return layout.gather(vector, layout.positions)

    def _history_needed(self) -> int:
        return self.order - 1

    def start_from_history(self, y: NDArray, derivatives: NDArray, spacing: float) -> None:
        """Begin from y_n and the accelerations a_n, a_{n-1}, ... (newest first) at the given spacing.

        ``derivatives`` has shape (order - 1, len(q)). The Nordsieck vector is the polynomial
        p of degree q with p(t_n) = q_n, p'(t_n) = v_n and p''(t_{n-j}) = a_{n-j},
        j = 0..q-2; it is then rescaled from the spacing h0 to the step h.
        """
        layout = self._layout(y.size)
        accelerations = np.asarray(derivatives, dtype=float)
        positions = layout.gather(y, layout.positions)
        if accelerations.shape != (self.order - 1, positions.size):
            raise ValueError(
                f"need {self.order - 1} accelerations of length {positions.size}, got shape {accelerations.shape}"
            )
        # p''(t_n + s h0) / h0^2-scaled: a(s) = sum_m c_m s^m through s = 0, -1, ..., -(q-2).
        nodes = -np.arange(self.order - 1, dtype=float)
        coefficients = np.linalg.solve(np.vander(nodes, self.order - 1, increasing=True), accelerations)
        ratio = self.timestep / spacing
        nordsieck = np.empty((self.order + 1, positions.size))
        nordsieck[0] = positions
        nordsieck[1] = self.timestep * layout.gather(y, layout.velocities)
        powers = np.arange(2, self.order + 1)
        scale = spacing**2 / (powers * (powers - 1)) * ratio**powers
        nordsieck[2:] = coefficients * scale[:, None]
        self._began(nordsieck)

    def _step(self, derivative: Derivative, y: NDArray) -> NDArray:
        if self._pending is not None:
            raise RuntimeError("advance() again before accept(): the history is updated in place; make a new scheme")
        layout, h = self._layout(y.size), self.timestep
        z = self._history()  # updated in place: predicted, then corrected
        if self.compiled is not None and self.compiled_kernels and self.corrector_iterations == 1:
            # The same PEC step, prediction and correction each one compiled pass over the bodies.
            raw = self.compiled.gear_step(z, self._l, h)
            self._pending = z
            return raw
        predict_in_place(z)
        predicted = z.copy() if self.corrector_iterations > 1 else z
        for iteration in range(self.corrector_iterations):
            state = layout.assemble(z[0], z[1] / h, y.size)
            residual = layout.gather(derivative(state), layout.velocities)
            residual *= 0.5 * h * h
            residual -= predicted[2]
            if iteration:
                z[...] = predicted
            for row, coefficient in zip(z, self._l, strict=True):
                row += coefficient * residual
        self._pending = z
        return layout.assemble(z[0], z[1] / h, y.size)

    def accept(self, y: NDArray) -> None:
        """Take the corrected state ``y`` of the step just advanced into the history."""
        if self._pending is not None:
            layout = self._layout(y.size)
            # Block by block into the rows, without the temporaries of gather (the same values).
            for row, blocks in ((self._pending[0], layout.positions), (self._pending[1], layout.velocities)):
                offset = 0
                for start, stop in blocks:
                    target = row[offset : offset + stop - start]
                    if blocks is layout.positions:
                        target[...] = y[start:stop]
                    else:
                        np.multiply(y[start:stop], self.timestep, out=target)
                    offset += stop - start
            self._nordsieck, self._pending = self._pending, None
        self._steps_taken += 1


class AdamsPredictorCorrector(PredictorCorrector):
    """RK5 start, then the order-q Adams predictor-corrector in Nordsieck form, for y' = f(y).

    The first-order alternative to :class:`GearPredictorCorrector`, for states that are not
    (q, v) pairs (the Hamiltonian form). Parameters as there, except that ``start_steps`` must
    be at least ``order - 1`` and the default is P(EC)^2: a single pass (PEC) of the order-7
    method is stable on an oscillator only for h omega below about 0.028.
    """

    variant = "adams"
    default_corrector_iterations = 2
    compiled_kernels = True
    _least_start_steps = -1

    def _corrector_vector(self) -> NDArray[np.float64]:
        return adams_nordsieck_vector(self.order)

    def _history_needed(self) -> int:
        return self.order

    def start_from_history(self, y: NDArray, derivatives: NDArray, spacing: float) -> None:
        """Begin the multistep phase from y_n and the derivatives f_n, f_{n-1}, ... at the given spacing.

        ``derivatives`` has shape (order, len(y)), newest first. The RK start calls this
        itself; it is public so that an exact history can be supplied.
        """
        derivatives = np.asarray(derivatives, dtype=float)
        if derivatives.shape != (self.order, y.size):
            raise ValueError(f"need {self.order} derivatives of length {y.size}, got shape {derivatives.shape}")
        # p'(t_n + s h0) = sum_m c_m s^m through s = 0, -1, ..., -(q-1).
        nodes = -np.arange(self.order, dtype=float)
        coefficients = np.linalg.solve(np.vander(nodes, self.order, increasing=True), derivatives)
        nordsieck = np.empty((self.order + 1, y.size))
        nordsieck[0] = y
        powers = np.arange(1, self.order + 1)
        scale = (self.timestep / spacing) ** powers * spacing / powers
        nordsieck[1:] = coefficients * scale[:, None]
        self._began(nordsieck)

    def _step(self, derivative: Derivative, y: NDArray) -> NDArray:
        if self.compiled is not None and self.compiled_kernels:
            corrected = self.compiled.adams_step(self._history(), self._l, self.timestep, self.corrector_iterations)
            self._pending = corrected
            return corrected[0].copy()
        predicted = self._history().copy()
        predict_in_place(predicted)
        corrected = predicted
        for _ in range(self.corrector_iterations):
            residual = self.timestep * derivative(corrected[0]) - predicted[1]
            corrected = predicted + np.outer(self._l, residual)
        self._pending = corrected
        return corrected[0].copy()

    def accept(self, y: NDArray) -> None:
        """Take the corrected state ``y`` of the step just advanced into the history."""
        if self._pending is not None:
            self._pending[0] = y
            self._nordsieck, self._pending = self._pending, None
        self._steps_taken += 1
