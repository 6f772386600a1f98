"""The compiled kernels against the NumPy reference, and the fallback when numba is missing."""

from __future__ import annotations

import importlib
import sys

import numpy as np
import pytest

from omm_axes import AxisDynamics, RigidBody
from omm_axes.core import kernels
from tests.bodies import BODY_SITES, rigid_site_state

pytest.importorskip("numba")

# Round-off agreement: both paths evaluate the same expressions, summed in another order, so each
# step differs by a few ulps (~1e-16 relative, on positions ~1 nm and velocities ~10 nm/ps); over
# 200 steps these add up to ~1e-13 even if they grew linearly with a factor of ten per step's
# sensitivity. 1e-11 leaves two orders of magnitude for the growth of perturbations in these
# short runs and is still seven orders of magnitude below any change of scheme or equation (a
# step of 2.1 fs with another scheme of order 2-7 moves the state by 1e-4 to 1e-6).
TOLERANCE = 1e-11
STEPS = 200

#: The compiled schemes and forms: (method, form).
SCHEMES = [("paper", "lagrangian"), ("paper", "hamiltonian"), ("splitting", "lagrangian"), ("rk4", "lagrangian")]


class Tethers:
    """Sites pulled towards fixed anchors away from the rigid shape, plus a quartic term: forces and torques."""

    def __init__(self, anchors: np.ndarray, stiffness: float = 2000.0, quartic: float = 500.0):
        self.anchors, self.stiffness, self.quartic = anchors, stiffness, quartic

    def compute_forces(self, positions: np.ndarray) -> np.ndarray:
        d = positions - self.anchors
        return -self.stiffness * d - self.quartic * (d * d).sum(axis=1, keepdims=True) * d

    def compute(self, positions: np.ndarray) -> tuple[float, np.ndarray]:
        d = positions - self.anchors
        squares = (d * d).sum(axis=1)
        return float(0.5 * self.stiffness * squares.sum() + 0.25 * self.quartic * (squares**2).sum()), (
            self.compute_forces(positions)
        )


def _bodies(kinds: list[str]) -> list[RigidBody]:
    bodies = []
    for kind in kinds:
        if kind == "point":
            bodies.append(RigidBody.point_mass(14.0))
        else:
            masses, positions, _ = BODY_SITES[kind]
            bodies.append(RigidBody.from_sites(masses, positions))
    return bodies


def _start(bodies: list[RigidBody], seed: int = 3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    positions, velocities = [], []
    for body in bodies:
        if body.n_sites == 1:
            positions.append(rng.normal(size=(1, 3)))
            velocities.append(rng.normal(size=(1, 3)))
            continue
        p, v, *_ = rigid_site_state(body, rng, speed=0.5)
        positions.append(p)
        velocities.append(v)
    positions_all = np.concatenate(positions)
    anchors = positions_all + 0.02 * rng.normal(size=positions_all.shape)
    return positions_all, np.concatenate(velocities), anchors


def _run(kinds: list[str], method: str, form: str, implementation: str) -> AxisDynamics:
    bodies = _bodies(kinds)
    positions, velocities, anchors = _start(bodies)
    dynamics = AxisDynamics(bodies, Tethers(anchors), method=method, form=form, kernels=implementation)
    assert dynamics.kernels == implementation
    dynamics.set_site_state(positions, velocities)
    dynamics.step(STEPS)
    return dynamics


#: Every body kind alone (several copies, so that the loops over bodies run), and all of them mixed.
KINDS = {
    "linear": ["linear2", "linear3", "linear2"],
    "planar": ["planar"] * 3,
    "3d": ["spatial", "symmetric_top", "spatial"],
    "points": ["point"] * 3,
    "mixture": ["planar", "point", "linear3", "spatial", "linear2", "symmetric_top", "point", "planar"],
}


@pytest.mark.parametrize("method, form", SCHEMES)
@pytest.mark.parametrize("kinds", list(KINDS))
def test_compiled_steps_agree_with_numpy_to_round_off(method, form, kinds):
    reference = _run(KINDS[kinds], method, form, "numpy")
    compiled = _run(KINDS[kinds], method, form, "numba")
    # The same number of force evaluations: the compiled path is the same scheme, not another.
    assert compiled.form.force_evaluations == reference.form.force_evaluations
    for name in ("centers", "center_velocities", "axes", "axes_velocity"):
        expected, found = getattr(reference.state, name), getattr(compiled.state, name)
        assert np.abs(found - expected).max() < TOLERANCE, name
    if form == "hamiltonian":
        assert np.abs(compiled.state.axes_momenta - reference.state.axes_momenta).max() < TOLERANCE
    np.testing.assert_allclose(compiled.site_velocities(), reference.site_velocities(), rtol=0, atol=TOLERANCE)
    # The bodies moved (a test of a state at rest would pass for any kernel).
    start, _, _ = _start(_bodies(KINDS[kinds]))
    assert np.abs(compiled.site_positions() - start).max() > 1e-3
    found, expected = compiled.diagnostics(), reference.diagnostics()
    for key in ("max_constraint_deviation", "constraint_deviation_before_correction"):
        assert abs(found[key] - expected[key]) <= max(1e-14, 1e-3 * expected[key]), key


@pytest.mark.parametrize("thermostat", ["langevin", "csvr"])
@pytest.mark.parametrize("kinds", list(KINDS))
def test_compiled_thermostatted_steps_agree_with_numpy_to_round_off(thermostat, kinds):
    """The compiled stages with the thermostat's update between them are the NumPy thermostatted step."""
    from omm_axes.core.thermostats import CSVRThermostat, LangevinThermostat

    def run(implementation: str) -> AxisDynamics:
        bodies = _bodies(KINDS[kinds])
        positions, velocities, anchors = _start(bodies)
        # Strong coupling (friction 20/ps, tau 0.05 ps) so that the thermostat's stage matters within the run.
        bath = (
            LangevinThermostat(300.0, 20.0, 5.0, seed=11)
            if thermostat == "langevin"
            else CSVRThermostat(300.0, 0.05, seed=11)
        )
        dynamics = AxisDynamics(
            bodies, Tethers(anchors), method="splitting", method_options={"thermostat": bath}, kernels=implementation
        )
        dynamics.set_site_state(positions, velocities)
        dynamics.step(STEPS)
        return dynamics

    reference, compiled = run("numpy"), run("numba")
    assert compiled.form.force_evaluations == reference.form.force_evaluations
    for name in ("centers", "center_velocities", "axes", "axes_velocity"):
        expected, found = getattr(reference.state, name), getattr(compiled.state, name)
        assert np.abs(found - expected).max() < TOLERANCE, name
    # The bath acted: the same run without it ends elsewhere.
    plain = _run(KINDS[kinds], "splitting", "lagrangian", "numba")
    assert np.abs(plain.state.center_velocities - compiled.state.center_velocities).max() > 1e-3


@pytest.mark.parametrize("form", ["lagrangian", "hamiltonian"])
@pytest.mark.parametrize("correction", [None, "exact"])
def test_compiled_steps_with_other_corrections_agree(correction, form):
    """No correction (the completion alone, compiled) and the exact one (NumPy's, after compiled steps)."""
    kinds = KINDS["mixture"]
    positions, velocities, anchors = _start(_bodies(kinds))
    runs = []
    for implementation in ("numpy", "numba"):
        dynamics = AxisDynamics(
            _bodies(kinds), Tethers(anchors), form=form, correction=correction, kernels=implementation
        )
        dynamics.set_site_state(positions, velocities)
        dynamics.step(50)
        runs.append(dynamics)
    reference, compiled = runs
    np.testing.assert_allclose(compiled.site_positions(), reference.site_positions(), rtol=0, atol=TOLERANCE)
    np.testing.assert_allclose(compiled.site_velocities(), reference.site_velocities(), rtol=0, atol=TOLERANCE)
    found, expected = compiled.diagnostics()["constraint_deviation"], reference.diagnostics()["constraint_deviation"]
    if correction is None:
        # Without the correction the drift stays: both see the same deviation grow.
        assert found > 1e-14 and found == pytest.approx(expected, rel=1e-3)
    else:
        assert found < 1e-14


def test_compiled_step_reports_divergence_like_numpy():
    """A blow-up raises the same IntegrationError and keeps the last good state."""
    from omm_axes.core.dynamics import IntegrationError

    kinds = KINDS["planar"]
    bodies = _bodies(kinds)
    positions, velocities, anchors = _start(bodies)
    messages = []
    for implementation in ("numpy", "numba"):
        dynamics = AxisDynamics(bodies, Tethers(anchors, stiffness=1e9), timestep=0.01, kernels=implementation)
        dynamics.set_site_state(positions, velocities)
        before = dynamics.site_positions()
        with pytest.raises(IntegrationError) as error:
            dynamics.step(100)
        messages.append(str(error.value).split(":")[1])
        assert np.isfinite(dynamics.site_positions()).all()
        assert dynamics.step_count < 100
        assert dynamics.step_count > 0 or np.array_equal(dynamics.site_positions(), before)
    assert messages[0] == messages[1]


def test_numpy_is_used_when_numba_cannot_be_imported(monkeypatch):
    """The import failure is simulated: 'auto' falls back to NumPy, 'numba' says what to install."""
    monkeypatch.setitem(sys.modules, "numba", None)  # import numba now raises ImportError
    monkeypatch.delitem(sys.modules, "omm_axes.core.kernels._compiled", raising=False)
    monkeypatch.setattr(kernels, "_module", None)
    with pytest.raises(ImportError):
        importlib.import_module("omm_axes.core.kernels._compiled")
    assert not kernels.numba_available()
    assert kernels.resolve_kernels("auto") == "numpy"
    with pytest.raises(ValueError, match="pip install numba"):
        kernels.resolve_kernels("numba")
    dynamics = _run(KINDS["mixture"][:3], "paper", "lagrangian", "numpy")
    fallback = AxisDynamics(_bodies(KINDS["mixture"][:3]), None)
    assert fallback.kernels == "numpy" and fallback.form.compiled is None
    assert dynamics.step_count == STEPS


def test_unknown_kernels_are_refused():
    with pytest.raises(ValueError, match="choose one of: auto, numba, numpy"):
        AxisDynamics(_bodies(["planar"]), None, kernels="cuda")


def test_a_changed_scheme_is_not_replaced_by_the_compiled_step():
    """A subclass (a thermostat's stage between the kicks) runs its own step until it declares compiled stages."""
    from omm_axes.core.schemes import AdamsPredictorCorrector, GearPredictorCorrector, SplittingScheme

    class Thermostatted(SplittingScheme):
        calls = 0

        def advance(self, derivative, y):
            Thermostatted.calls += 1
            return super().advance(derivative, y)

    class Declared(SplittingScheme):
        compiled_kernels = True

    assert SplittingScheme.compiled_kernels and GearPredictorCorrector.compiled_kernels
    assert AdamsPredictorCorrector.compiled_kernels and Declared.compiled_kernels
    assert not Thermostatted.compiled_kernels
    assert not type("Changed", (GearPredictorCorrector,), {}).compiled_kernels
    bodies = _bodies(KINDS["planar"])
    positions, velocities, anchors = _start(bodies)
    dynamics = AxisDynamics(bodies, Tethers(anchors), method="splitting", kernels="numba")
    dynamics.set_site_state(positions, velocities)
    reference = AxisDynamics(bodies, Tethers(anchors), method="splitting", kernels="numpy")
    reference.set_site_state(positions, velocities)
    dynamics._method = Thermostatted(dynamics.timestep, dynamics.form)
    compiled = dynamics.form.compiled
    stages = []
    compiled.splitting_step = lambda *arguments: stages.append(arguments)  # must not be called
    dynamics.step(5)
    reference.step(5)
    assert Thermostatted.calls == 5 and not stages
    np.testing.assert_allclose(dynamics.site_positions(), reference.site_positions(), rtol=0, atol=TOLERANCE)


@pytest.mark.parametrize("rows", [8, 6])
def test_compiled_prediction_is_the_pascal_shift_bit_for_bit(rows):
    """The prediction adds in the order of predict_in_place (the paper's order unrolled, others row by row)."""
    from omm_axes.core.kernels import _compiled
    from omm_axes.core.schemes import predict_in_place

    rng = np.random.default_rng(5)
    bodies = _bodies(KINDS["mixture"])
    n = len(bodies)
    z = rng.normal(size=(rows, 12 * n))
    expected = z.copy()
    predict_in_place(expected)
    coordinates = np.concatenate([body.body_coordinates for body in bodies])
    site_start = np.cumsum([0] + [body.n_sites for body in bodies]).astype(np.int64)
    sites = np.empty((len(coordinates), 3))
    _compiled.gear_predict_sites(z, coordinates, site_start, sites)
    assert np.array_equal(z, expected)
    centers, axes = expected[0, : 3 * n].reshape(n, 3), expected[0, 3 * n :].reshape(n, 3, 3)
    body_of_site = np.repeat(np.arange(n), [body.n_sites for body in bodies])
    reference = centers[body_of_site] + np.einsum("sk,skd->sd", coordinates, axes[body_of_site])
    np.testing.assert_allclose(sites, reference, rtol=0, atol=1e-14)
