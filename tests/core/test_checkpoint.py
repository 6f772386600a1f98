"""Checkpoint types: the history layout known from the settings, the history's rows, settings that must match."""

from __future__ import annotations

import numpy as np
import pytest

from omm_axes import AxisDynamics, RigidBody
from omm_axes.core.checkpoint import HistoryLayout, SchemeHistory
from omm_axes.core.schemes import history_layout, make_method
from omm_axes.core.settings import validate_settings
from tests.bodies import BODY_SITES

SETTINGS = [
    ("rk4", {}),
    ("rk5", {}),
    ("paper", {"variant": "gear"}),
    ("paper", {"variant": "adams"}),
    ("paper", {"variant": "gear", "order": 5, "start_steps": 3}),
    ("paper", {"variant": "adams", "order": 4, "start_steps": 9, "corrector_iterations": 1}),
]


def _oscillator(y):
    return np.array([y[1], -y[0]])


@pytest.mark.parametrize("name, options", SETTINGS)
def test_layout_from_the_settings_is_the_most_history_a_run_holds(name, options):
    options = dict(options)
    start_steps = options.pop("start_steps", 7)
    layout = history_layout(name, 0.01, start_timestep=0.0025, start_steps=start_steps, **options)
    scheme = make_method(name, 0.01, start_timestep=0.0025, start_steps=start_steps, **options)
    assert scheme.history_layout == layout
    held, y = [], np.array([1.0, 0.0])
    for _ in range(start_steps + 5):
        y = scheme.advance(_oscillator, y)
        scheme.accept(y)
        held.append(len(scheme.get_history().rows))
    assert max(held) == layout.rows
    vectors = {"gear": "positions", "adams": "state"}.get(options.get("variant"), "state")
    assert layout.vectors == vectors


@pytest.mark.parametrize(
    "options, error, message",
    [
        ({"orderr": 7}, TypeError, "orderr"),
        ({"order": 9, "start_steps": 9}, ValueError, "order must be one of"),
        ({"start_steps": 4}, ValueError, "start_steps must be at least 5"),
        ({"corrector_iterations": 0}, ValueError, "corrector_iterations must be at least 1"),
        ({"variant": "milne"}, ValueError, "unknown predictor-corrector variant 'milne'"),
    ],
)
def test_layout_refuses_what_the_scheme_refuses(options, error, message):
    for probe in (history_layout, make_method):
        with pytest.raises(error, match=message):
            probe("paper", 0.002, start_timestep=0.0005, **options)


def test_history_rows_round_trip():
    rng = np.random.default_rng(0)
    start = SchemeHistory(3, tuple(rng.normal(size=4) for _ in range(3)))
    nordsieck = SchemeHistory(9, (), rng.normal(size=(8, 4)))
    for history, is_nordsieck in ((start, False), (nordsieck, True), (SchemeHistory(), False)):
        again = SchemeHistory.from_rows(history.steps_taken, history.rows, is_nordsieck)
        assert again.steps_taken == history.steps_taken
        assert len(again.rows) == len(history.rows)
        assert all(np.array_equal(a, b) for a, b in zip(again.rows, history.rows, strict=True))
        assert (again.nordsieck is None) == (history.nordsieck is None)


def test_history_layout_values_per_site_and_refusals():
    assert HistoryLayout(8, "positions").values_per_site == 3
    assert HistoryLayout(8, "state").values_per_site == 6
    with pytest.raises(ValueError, match="non-negative number of rows, got -1"):
        HistoryLayout(-1)
    with pytest.raises(ValueError, match="'state' or 'positions', got 'velocities'"):
        HistoryLayout(1, "velocities")


def test_compact_rows_fit_the_values_per_site():
    """A body of M sites has at most M - 1 dynamical axes: compact rows hold at most 3 or 6 numbers per site."""
    bodies = [RigidBody.from_sites(m, p) for m, p, _ in BODY_SITES.values()]
    n_sites = sum(body.n_sites for body in bodies)
    for form, variant in (("lagrangian", "gear"), ("hamiltonian", "adams")):
        dynamics = AxisDynamics(bodies, None, form=form, timestep=0.001, start_timestep=0.00025)
        dynamics.step(12)
        checkpoint = dynamics.checkpoint()
        layout = dynamics.history_layout
        assert checkpoint.variant == variant
        assert checkpoint.state.size <= 6 * n_sites
        assert checkpoint.history.nordsieck is not None
        assert all(row.size <= layout.values_per_site * n_sites for row in checkpoint.history.rows)


@pytest.mark.parametrize(
    "other, message",
    [
        ({"method": "rk5"}, "made with method 'paper', this dynamics uses 'rk5': make it with method='paper'"),
        ({"form": "hamiltonian"}, "made with the gear scheme, this dynamics uses adams"),
        ({"timestep": 0.001}, "made with timestep 0.002 ps, this dynamics uses 0.001 ps: make it with timestep=0.002"),
    ],
)
def test_a_checkpoint_of_other_settings_is_refused(other, message):
    body = RigidBody.from_sites(*BODY_SITES["spatial"][:2])
    settings = dict(method="paper", timestep=0.002, start_timestep=0.0005)
    made = AxisDynamics([body], **settings)
    made.step(9)
    settings.update(other)
    with pytest.raises(ValueError, match=message):
        AxisDynamics([body], **settings).restore(made.checkpoint())


def test_a_form_mismatch_is_named():
    body = RigidBody.from_sites(*BODY_SITES["spatial"][:2])
    made = AxisDynamics([body], form="hamiltonian", method_options={"variant": "adams"})
    made.step(9)
    other = AxisDynamics([body], form="lagrangian", method_options={"variant": "adams"})
    with pytest.raises(ValueError, match="made with the hamiltonian form, this dynamics uses lagrangian"):
        other.restore(made.checkpoint())


def test_validate_settings_resolves_the_variant_for_the_form():
    def settings(form, **options):
        return validate_settings("paper", form, "paper", 0.002, 0.0005, 7, options)

    assert settings("lagrangian").variant == "gear"
    assert settings("hamiltonian").variant == "adams"
    assert settings("lagrangian").history_layout == HistoryLayout(8, "positions")
    assert validate_settings("rk4", "hamiltonian", None, 0.002, 0.0005, 7).variant is None
    with pytest.raises(ValueError, match="the hamiltonian form is first-order: use form='lagrangian'"):
        settings("hamiltonian", variant="gear")
    with pytest.raises(ValueError, match="timesteps must be positive"):
        validate_settings("rk4", "lagrangian", None, float("nan"), 0.0005, 7)
