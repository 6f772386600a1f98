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
up to h omega = 0.46 for y'' = -omega^2 y; velocity-dependent accelerations lower the bound
(measured: 0.19 for a damping ratio of 0.1, 0.12 for a point kept on a circle by
a = -|v|^2 q / |q|^2, the kind of term the multipliers add), while propane at 300 K and 2.1 fs
has h |u-dot| of about 0.02-0.03 (largest over 2 ps of 16 molecules: 0.024). On 16 propane
molecules at 2.1 fs it conserves the energy better than the Adams P(EC)^2 with half the force
evaluations.

Adams (first-order). z = (y, h y', ..., h^7 y^(7)/7!) represents the polynomial p of degree
q with p(t_n) = y_n and p'(t_{n-j}) = f_{n-j}, j = 0..q-1; the residual is h f - z~_1 and l
holds the coefficients of Lambda(x) / Lambda'(0), Lambda(x) = int_{-1}^{x} prod_{j=1}^{q-1}
(s + j) ds: the corrected z is the implicit Adams (Adams-Moulton) step of order q, with the
explicit Adams step as predictor. It serves the Hamiltonian form, whose state (R, P, u, p) is
not a (q, v) pair. Its single pass is unstable above h omega = 0.029 on an oscillator, which
propane at 300 K and 2.1 fs comes close to (and it was measured to diverge there), so it
defaults to P(EC)^2, two evaluations per step.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from omm_axes.core.schemes.predictor_corrector import (
    GEAR_SECOND_ORDER,
    AdamsPredictorCorrector,
    GearPredictorCorrector,
    PredictorCorrector,
    SecondOrderLayout,
    adams_nordsieck_vector,
    predict_in_place,
    stormer_nordsieck_vector,
)
from omm_axes.core.schemes.runge_kutta import RK4, RK5, ButcherTableau, RungeKutta

__all__ = [
    "GEAR_SECOND_ORDER",
    "METHODS",
    "PREDICTOR_CORRECTORS",
    "RK4",
    "RK5",
    "AdamsPredictorCorrector",
    "ButcherTableau",
    "GearPredictorCorrector",
    "PredictorCorrector",
    "RungeKutta",
    "SecondOrderLayout",
    "adams_nordsieck_vector",
    "make_method",
    "predict_in_place",
    "stormer_nordsieck_vector",
]


#: The predictor-correctors by variant.
PREDICTOR_CORRECTORS = {"gear": GearPredictorCorrector, "adams": AdamsPredictorCorrector}


def _rk4(timestep: float, **_: Any) -> RungeKutta:
    return RungeKutta(RK4, timestep)


def _rk5(timestep: float, **_: Any) -> RungeKutta:
    return RungeKutta(RK5, timestep)


def _paper(
    timestep: float, start_timestep: float, start_steps: int = 7, variant: str = "gear", **options: Any
) -> GearPredictorCorrector | AdamsPredictorCorrector:
    if variant not in PREDICTOR_CORRECTORS:
        raise ValueError(f"unknown predictor-corrector variant {variant!r}; choose one of: gear, adams")
    return PREDICTOR_CORRECTORS[variant](timestep, start_timestep, start_steps, **options)


#: Factories by name: ``METHODS[name](timestep, start_timestep=..., start_steps=...)``.
METHODS: dict[str, Callable[..., RungeKutta | PredictorCorrector]] = {"paper": _paper, "rk5": _rk5, "rk4": _rk4}


def make_method(name: str, timestep: float, **options: Any) -> RungeKutta | PredictorCorrector:
    """Build a scheme from the registry; unknown names get a one-line error listing the choices."""
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}; choose one of: {', '.join(METHODS)}")
    return METHODS[name](timestep, **options)
