"""The time-stepping schemes: measured orders, Nordsieck exactness, registry, continuation."""

from __future__ import annotations

from math import comb

import numpy as np
import pytest

from omm_axes.core.checkpoint import SchemeHistory
from omm_axes.core.schemes import (
    GEAR_SECOND_ORDER,
    METHODS,
    AdamsPredictorCorrector,
    GearPredictorCorrector,
    Scheme,
    SecondOrderLayout,
    adams_nordsieck_vector,
    make_method,
    predict_in_place,
    stormer_nordsieck_vector,
)


def _oscillator(y):
    return np.array([y[1], -y[0]])


def _error(scheme, t_end=5.0):
    y, t = np.array([1.0, 0.0]), 0.0
    while t < t_end - 1e-12:
        h = scheme.next_timestep
        y = scheme.advance(_oscillator, y)
        scheme.accept(y)
        t += h
    return np.hypot(y[0] - np.cos(t), y[1] + np.sin(t))


def _measured_order(errors, ratio=2.0):
    return np.log(errors[0] / errors[1]) / np.log(ratio)


@pytest.mark.parametrize("name, order", [("rk4", 4), ("rk5", 5)])
def test_runge_kutta_orders(name, order):
    errors = [_error(make_method(name, h)) for h in (0.05, 0.025)]
    assert _measured_order(errors) == pytest.approx(order, abs=0.2)


def test_adams_nordsieck_vectors_match_known_methods():
    np.testing.assert_allclose(adams_nordsieck_vector(2), [1 / 2, 1, 1 / 2])  # trapezoidal rule
    np.testing.assert_allclose(adams_nordsieck_vector(3), [5 / 12, 1, 3 / 4, 1 / 6])  # HNW Table III.6.1
    for q in range(2, 9):
        l_vector = adams_nordsieck_vector(q)
        assert l_vector[1] == pytest.approx(1.0)  # the corrected derivative is the evaluated one


def _exact_history(order, h, derivative_of_t):
    return np.array([derivative_of_t(-j * h) for j in range(order)])


def test_prediction_is_the_pascal_matrix_product():
    z = np.random.default_rng(0).normal(size=(8, 5))
    pascal = np.array([[comb(j, i) for j in range(8)] for i in range(8)], dtype=float)
    expected = pascal @ z
    predict_in_place(z)
    np.testing.assert_allclose(z, expected, rtol=1e-13, atol=1e-13)


def test_gear_table_agrees_with_the_stormer_polynomial():
    """Gear's published l_2..l_q are the Stormer-Cowell correction polynomial's (a check of the table)."""
    for q, coefficients in GEAR_SECOND_ORDER.items():
        gear = np.array([float(c) for c in coefficients])
        assert gear.size == q + 1 and gear[2] == 1
        np.testing.assert_allclose(gear[2:], stormer_nordsieck_vector(q)[2:], rtol=1e-13)


@pytest.mark.parametrize("iterations", [1, 2])
def test_adams_is_exact_for_polynomials_of_its_order(iterations):
    """y' = g(t) with g of degree q - 1 is integrated exactly (the defining property of order q)."""
    order, h = 7, 0.1
    coefficients = np.array([0.3, -1.0, 0.5, 0.2, -0.1, 0.05, 0.02])  # degree 6

    def rhs(y):
        t = y[1]
        return np.array([np.polynomial.polynomial.polyval(t, coefficients), 1.0])

    def exact(t):
        return np.polynomial.polynomial.polyval(t, np.polynomial.polynomial.polyint(coefficients))

    scheme = AdamsPredictorCorrector(h, h, order=order, corrector_iterations=iterations)
    scheme.start_from_history(
        np.array([exact(0.0), 0.0]), _exact_history(order, h, lambda t: rhs(np.array([0, t]))), h
    )
    y = np.array([exact(0.0), 0.0])
    for _ in range(40):
        y = scheme.advance(rhs, y)
        scheme.accept(y)
    assert y[0] == pytest.approx(exact(y[1]), rel=1e-12)


def test_gear_start_and_prediction_are_exact_for_polynomials():
    """x'' = g(t), g of degree q - 2, from the exact accelerations at a spacing h0 != h: exact."""
    order, h, h0 = 7, 0.1, 0.025
    g = np.array([0.3, -1.0, 0.5, 0.2, -0.1, 0.05])  # degree 5
    x = np.polynomial.polynomial.polyint(g, m=2, k=[0.7, -0.2])  # x(0) = -0.2, x'(0) = 0.7
    v = np.polynomial.polynomial.polyder(x)

    def rhs(y):  # y = (x, t, x', t')
        return np.array([y[2], y[3], np.polynomial.polynomial.polyval(y[1], g), 0.0])

    scheme = GearPredictorCorrector(h, h0, order=order)
    accelerations = _exact_history(order - 1, h0, lambda t: np.array([np.polynomial.polynomial.polyval(t, g), 0]))
    y = np.array([x[0], 0.0, v[0], 1.0])
    scheme.start_from_history(y, accelerations, h0)
    for _ in range(40):
        y = scheme.advance(rhs, y)
        scheme.accept(y)
    t = y[1]
    assert t == pytest.approx(4.0, rel=1e-13)
    assert y[0] == pytest.approx(np.polynomial.polynomial.polyval(t, x), rel=1e-12)
    assert y[2] == pytest.approx(np.polynomial.polynomial.polyval(t, v), rel=1e-12)


def _damped(damping):
    """y'' = -y - 2 zeta y' (velocity-dependent, like the multipliers' u-dot terms): rhs and exact solution."""
    w = np.sqrt(1 - damping**2)

    def rhs(y):
        return np.array([y[1], -y[0] - 2 * damping * y[1]])

    def exact(t):
        e = np.exp(-damping * t)
        x = e * (np.cos(w * t) + damping / w * np.sin(w * t))
        return np.array([x, -e * np.sin(w * t) / w])

    return rhs, exact


@pytest.mark.parametrize("damping", [0.0, 0.2])
def test_gear_has_order_seven_with_velocity_dependent_forces(damping):
    rhs, exact = _damped(damping)
    errors = []
    for h in (0.1, 0.05):
        scheme = GearPredictorCorrector(h, h)
        scheme.start_from_history(exact(0.0), _exact_history(6, h, lambda t: rhs(exact(t))[1:]), h)
        y, t = exact(0.0), 0.0
        for _ in range(round(5.0 / h)):
            y = scheme.advance(rhs, y)
            scheme.accept(y)
            t += h
        errors.append(np.abs(y - exact(t)).max())
    assert _measured_order(errors) > 6.7


def test_adams_has_order_seven():
    errors = []
    for h in (0.1, 0.05):
        scheme = AdamsPredictorCorrector(h, h, corrector_iterations=2)
        history = _exact_history(7, h, lambda t: np.array([-np.sin(t), -np.cos(t)]))
        scheme.start_from_history(np.array([1.0, 0.0]), history, h)
        errors.append(_error(scheme))
    assert _measured_order(errors) == pytest.approx(7, abs=0.3)


def _amplitude_after(scheme, h, steps):
    rhs, exact = _damped(0.0)
    if scheme.variant == "gear":
        scheme.start_from_history(exact(0.0), _exact_history(6, h, lambda t: rhs(exact(t))[1:]), h)
    else:
        scheme.start_from_history(exact(0.0), _exact_history(7, h, lambda t: rhs(exact(t))), h)
    y = exact(0.0)
    for _ in range(steps):
        y = scheme.advance(rhs, y)
        scheme.accept(y)
    return float(np.hypot(*y))


@pytest.mark.filterwarnings("ignore:overflow", "ignore:invalid value")
def test_single_pass_stability_gear_versus_adams():
    """Why the paper scheme is Gear's: one evaluation per step is stable at h omega = 0.4 (bound about 0.45);
    the order-7 Adams PEC already diverges at h omega = 0.1 (bound about 0.028)."""
    assert 0.9 < _amplitude_after(GearPredictorCorrector(0.4, 0.4), 0.4, 3000) < 1.0
    assert not _amplitude_after(GearPredictorCorrector(0.5, 0.5), 0.5, 3000) < 10  # NaN or large
    assert not _amplitude_after(AdamsPredictorCorrector(0.1, 0.1, corrector_iterations=1), 0.1, 3000) < 10
    assert _amplitude_after(AdamsPredictorCorrector(0.1, 0.1, corrector_iterations=2), 0.1, 3000) < 1.01


@pytest.mark.parametrize("variant", ["gear", "adams"])
def test_paper_scheme_converges_with_rk5_start(variant):
    """RK5 start at h/4 then the order-7 corrector: the start's O(h^6) error bounds the observed order."""
    errors = [_error(make_method("paper", h, start_timestep=h / 4, variant=variant)) for h in (0.04, 0.02)]
    assert 5.5 < _measured_order(errors) < 8.5


def test_paper_scheme_uses_start_steps_then_main_step():
    scheme = make_method("paper", 0.002, start_timestep=0.0005, start_steps=7)
    steps = []
    y = np.array([1.0, 0.0])
    for _ in range(10):
        steps.append(scheme.next_timestep)
        y = scheme.advance(_oscillator, y)
        scheme.accept(y)
    assert steps == [0.0005] * 7 + [0.002] * 3


def _counting(count):
    def derivative(y):
        count.append(1)
        return _oscillator(y)

    return derivative


@pytest.mark.parametrize("name, expected", [("rk4", 4), ("rk5", 6)])
def test_runge_kutta_evaluations_per_step(name, expected):
    count = []
    make_method(name, 0.01).advance(_counting(count), np.array([1.0, 0.0]))
    assert len(count) == expected


@pytest.mark.parametrize("variant, expected", [("gear", 1), ("adams", 2)])
def test_predictor_corrector_evaluations_per_step(variant, expected):
    scheme = make_method("paper", 0.01, start_timestep=0.0025, variant=variant)
    y = np.array([1.0, 0.0])
    for _ in range(8):
        y = scheme.advance(_oscillator, y)
        scheme.accept(y)
    count = []
    scheme.advance(_counting(count), y)
    assert len(count) == expected  # Gear's PEC: one; Adams' P(EC)^2: two


@pytest.mark.parametrize("variant", ["gear", "adams"])
@pytest.mark.parametrize("saved_at", [4, 12])  # during the start, and in the multistep phase
def test_state_round_trip_continues_bit_identically(variant, saved_at):
    scheme = make_method("paper", 0.01, start_timestep=0.0025, variant=variant)
    y = np.array([1.0, 0.0])
    for _ in range(saved_at):
        y = scheme.advance(_oscillator, y)
        scheme.accept(y)
    saved, y_saved = scheme.get_history(), y.copy()
    for _ in range(8):
        y = scheme.advance(_oscillator, y)
        scheme.accept(y)
    other = make_method("paper", 0.01, start_timestep=0.0025, variant=variant)
    other.set_history(saved)
    y2 = y_saved
    for _ in range(8):
        y2 = other.advance(_oscillator, y2)
        other.accept(y2)
    assert np.array_equal(y, y2)


def test_registry_and_errors():
    assert set(METHODS) == {"paper", "rk5", "rk4", "splitting"}
    with pytest.raises(ValueError, match="unknown method 'rk7'; choose one of: paper, rk5, rk4, splitting"):
        make_method("rk7", 0.001)
    with pytest.raises(ValueError, match="build it with system=<Lagrangian form>"):
        make_method("splitting", 0.001)
    with pytest.raises(ValueError, match="start_steps must be at least 5 to fill the order-7 history, got 3"):
        make_method("paper", 0.002, start_timestep=0.0005, start_steps=3)
    with pytest.raises(ValueError, match="start_steps must be at least 6"):
        make_method("paper", 0.002, start_timestep=0.0005, start_steps=5, variant="adams")
    with pytest.raises(ValueError, match="unknown predictor-corrector variant 'milne'; choose one of: gear, adams"):
        make_method("paper", 0.002, start_timestep=0.0005, variant="milne")
    with pytest.raises(ValueError, match=r"gear predictor-corrector order must be one of \(3, 4, 5, 6, 7\), got 9"):
        make_method("paper", 0.002, start_timestep=0.0005, order=9, start_steps=9)
    with pytest.raises(ValueError, match="a second-order scheme needs y = \\(q, v\\) of even size, got 3"):
        SecondOrderLayout.halves(3)


@pytest.mark.parametrize("variant, start_steps", [("gear", 5), ("adams", 6)])
def test_the_least_start_fills_the_history(variant, start_steps):
    """The smallest start allowed gives the full order: same error as the paper's 7 start steps, to 1e-9."""
    errors = [
        _error(make_method("paper", 0.04, start_timestep=0.01, start_steps=n, variant=variant))
        for n in (start_steps, 7)
    ]
    assert errors[0] == pytest.approx(errors[1], rel=0.5, abs=1e-9)


def test_a_derivative_that_returns_its_argument():
    """y' = y by the identity function: the stage buffer must not be aliased (RK5 gives e to ~1e-7)."""
    scheme = make_method("rk5", 0.1)
    y = np.array([1.0])
    for _ in range(10):
        y = scheme.advance(lambda state: state, y)
    assert y[0] == pytest.approx(np.e, rel=1e-7)


def test_gear_refuses_a_second_advance_before_accept_and_a_bad_layout():
    scheme = GearPredictorCorrector(0.1, 0.1)
    rhs, exact = _damped(0.0)
    scheme.start_from_history(exact(0.0), _exact_history(6, 0.1, lambda t: rhs(exact(t))[1:]), 0.1)
    scheme.advance(rhs, exact(0.0))
    with pytest.raises(RuntimeError, match="advance\\(\\) again before accept\\(\\)"):
        scheme.advance(rhs, exact(0.0))
    bad = GearPredictorCorrector(0.1, 0.1, layout=SecondOrderLayout(((0, 1),), ((2, 3),)))
    with pytest.raises(ValueError, match="must cover a state of size 3 exactly once"):
        bad.start_from_history(np.zeros(3), np.zeros((6, 1)), 0.1)


def _on_a_circle(h, steps=3000):
    """|v| after uniform motion on the unit circle, a = -|v|^2 q / |q|^2 (the multipliers' kind of term),
    integrated by Gear's PEC with the positions projected back onto the circle after each step."""

    def rhs(y):
        q, v = y[:2], y[2:]
        return np.r_[v, -(v @ v) / (q @ q) * q]

    def exact(t):
        return np.array([np.cos(t), np.sin(t), -np.sin(t), np.cos(t)])

    scheme = GearPredictorCorrector(h, h)
    scheme.start_from_history(exact(0.0), np.array([rhs(exact(-j * h))[2:] for j in range(6)]), h)
    y = exact(0.0)
    for _ in range(steps):
        y = scheme.advance(rhs, y)
        if not np.all(np.isfinite(y)):
            return np.inf
        q = y[:2] / np.linalg.norm(y[:2])
        y = np.r_[q, y[2:] - (y[2:] @ q) * q]
        scheme.accept(y)
    return float(np.linalg.norm(y[2:]))


@pytest.mark.filterwarnings("ignore:overflow", "ignore:invalid value")
def test_velocity_dependent_stability_bound_of_gear():
    """Velocity-dependent accelerations lower Gear's bound: for the multipliers' kind of term it is stable at
    h omega = 0.11, not at 0.13, well below the oscillator's 0.45."""
    assert _on_a_circle(0.11) == pytest.approx(1.0, abs=1e-4)
    assert not _on_a_circle(0.13) < 10


def _step_map_spectral_radius(scheme, h_omega):
    """Spectral radius of one multistep step on the oscillator, as a linear map of the Nordsieck vector.

    Gear's integrates q'' = -omega^2 q (history of q), Adams' the rotation y' = omega (y_2, -y_1)
    (history of y); h = 1, omega = h_omega.
    """
    if scheme.variant == "gear":

        def rhs(y):
            return np.array([y[1], -(h_omega**2) * y[0]])

        width = 1
    else:

        def rhs(y):
            return np.array([h_omega * y[1], -h_omega * y[0]])

        width = 2
    size = (scheme.order + 1) * width
    matrix = np.empty((size, size))
    for k in range(size):
        z = np.zeros(size)
        z[k] = 1.0
        nordsieck = z.reshape(scheme.order + 1, width)
        scheme.set_history(SchemeHistory(scheme.start_steps, (), nordsieck))
        y = np.r_[nordsieck[0], nordsieck[1]] if width == 1 else nordsieck[0].copy()
        scheme.accept(scheme.advance(rhs, y))
        matrix[:, k] = scheme.get_history().nordsieck.ravel()
    return float(np.abs(np.linalg.eigvals(matrix)).max())


@pytest.mark.parametrize("variant, stable, unstable", [("gear", 0.45, 0.46), ("adams", 0.028, 0.029)])
def test_single_pass_stability_bounds_from_the_step_map(variant, stable, unstable):
    """The bounds the module docs give: the linear step map's spectral radius passes 1 between these h omega."""
    scheme = make_method("paper", 1.0, start_timestep=1.0, variant=variant, corrector_iterations=1)
    assert _step_map_spectral_radius(scheme, stable) <= 1 + 1e-12
    assert _step_map_spectral_radius(scheme, unstable) > 1 + 1e-4


@pytest.mark.parametrize(
    "name, options", [("rk4", {}), ("rk5", {}), ("paper", {"variant": "gear"}), ("paper", {"variant": "adams"})]
)
def test_every_scheme_has_what_the_protocol_names(name, options):
    scheme = make_method(name, 0.01, start_timestep=0.0025, **options)
    members = [m for m in vars(Scheme) if not m.startswith("_")]
    assert {"advance", "accept", "get_history", "set_history", "history_layout", "next_timestep"} <= set(members)
    for member in members:
        assert hasattr(scheme, member), member
    assert scheme.name == name and scheme.variant == options.get("variant")
