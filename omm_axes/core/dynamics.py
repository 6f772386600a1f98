"""The principal-axis integrator: rigid bodies, a force backend, a form and a scheme.

:class:`AxisDynamics` holds the state of all bodies as one flat float64 vector, so that the
schemes of :mod:`omm_axes.core.schemes` can advance it; a *form* (Lagrangian or Hamiltonian)
knows the layout of that vector, its time derivative, and the section-4 correction. Each
step is: the scheme's force evaluations, the constraint deviation of the raw result, the
correction, the deviation of what is stored.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from omm_axes.core import correction as corr
from omm_axes.core import equations as eq
from omm_axes.core import splitting
from omm_axes.core.checkpoint import DynamicsCheckpoint, HistoryLayout
from omm_axes.core.forms import FORMS, PositionCorrection
from omm_axes.core.kernels import CompiledForm, resolve_kernels
from omm_axes.core.rigidbody import RigidBody, RigidBodySet
from omm_axes.core.schemes import Scheme, make_method, system_arguments
from omm_axes.core.schemes.thermostatted import HalfStepVelocities
from omm_axes.core.settings import DynamicsSettings, validate_settings
from omm_axes.core.vectors import cross, row_dots
from omm_axes.forces import ForceBackend, as_force_backend
from omm_axes.units import BOLTZMANN, FEMTOSECOND, to_md, to_md_array

__all__ = [
    "FORMS",
    "MAX_DEVIATION_BEFORE_CORRECTION",
    "MAX_STEP_DISPLACEMENT",
    "AxisDynamics",
    "DynamicsCheckpoint",
    "IntegrationError",
    "RigidState",
    "scaled_centers",
    "validate_settings",
]

#: A step that moves any site by more than this (nm) has left molecular dynamics: no force field is
#: resolved by steps a tenth of an atomic diameter long, so the start overlaps or the step is too large.
MAX_STEP_DISPLACEMENT = 0.1
#: A scheme's raw result with axes this far from orthonormal (max |u_i.u_j - delta_ij|) has diverged:
#: a stable step of a scheme of order >= 4 leaves deviations many orders of magnitude smaller.
MAX_DEVIATION_BEFORE_CORRECTION = 1e-2


class IntegrationError(FloatingPointError):
    """The integration left the physical regime (non-finite, a site jumping, axes far from orthonormal).

    A ``FloatingPointError``, so that code catching NumPy's floating-point errors catches it too; the
    stored state is the last good one. ``detail`` says what was seen, ``time`` (ps) and ``timestep``
    (ps) where, ``speed`` the largest site speed before the step (nm/ps).
    """

    def __init__(self, step: int, time: float, timestep: float, detail: str, speed: float):
        self.step, self.time, self.timestep, self.detail, self.speed = step, time, timestep, detail, speed
        super().__init__(self.describe(step))

    def describe(self, step: int) -> str:
        """The one-line message, naming ``step`` as the failed step."""
        return (
            f"the integration diverged in step {step} (t = {self.time:.6g} ps, h = {self.timestep * 1e3:.4g} fs): "
            f"{self.detail}; largest site speed before it {self.speed:.3g} nm/ps; the start overlaps (minimize "
            "the energy first) or the step is too large for this scheme (README, table 'Largest stable steps')"
        )


def _checked_array(value: Any, shape: tuple[int, ...], name: str, row: str) -> NDArray[np.float64]:
    """``value`` as a float64 array of ``shape``; raises naming the first non-finite ``row`` (site, body)."""
    array = np.asarray(value, dtype=float)
    if array.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {array.shape}")
    finite = np.isfinite(array).reshape(shape[0], -1).all(axis=1)
    if not finite.all():
        bad = int(np.flatnonzero(~finite)[0])
        raise ValueError(f"{name} must be finite; {row} {bad} is {array[bad].tolist()}")
    return array


def scaled_centers(
    centers: NDArray, masses: NDArray, molecules: NDArray[np.int64] | None, scale: float
) -> NDArray[np.float64]:
    """Body centres after scaling by ``scale`` about the origin, molecule by molecule.

    Without ``molecules`` every centre is scaled; with them (a label per body) each molecule's
    centre of mass is scaled and its bodies are translated with it, so distances inside it are kept.
    """
    if molecules is None:
        return scale * centers
    total = np.bincount(molecules, weights=masses)
    moments = np.stack([np.bincount(molecules, weights=masses * centers[:, d]) for d in range(3)], axis=1)
    molecule_centers = moments / np.where(total > 0, total, 1.0)[:, None]
    return centers + (scale - 1.0) * molecule_centers[molecules]


@dataclass(frozen=True)
class RigidState:
    """Snapshot of the rigid-body state (copies; MD units).

    Attributes
    ----------
    time : float
        ps.
    centers, center_velocities : ndarray, shape=(n_bodies, 3)
        R (nm) and R-dot (nm/ps).
    axes, axes_velocity : ndarray, shape=(n_bodies, 3, 3)
        u_k as rows and u_k-dot (1/ps); non-dynamical axes completed to a right-handed frame.
    axes_momenta : ndarray, shape=(n_bodies, 3, 3) or None
        p_k (dalton nm^2/ps) in the Hamiltonian form, None in the Lagrangian form.
    """

    time: float
    centers: NDArray[np.float64]
    center_velocities: NDArray[np.float64]
    axes: NDArray[np.float64]
    axes_velocity: NDArray[np.float64]
    axes_momenta: NDArray[np.float64] | None = None


class AxisDynamics:
    """Rigid-body molecular dynamics in principal-axis coordinates (Perram & Petersen).

    Parameters
    ----------
    bodies : sequence of RigidBody
        The molecules; each starts at its own reference configuration, at rest, until
        :meth:`set_site_state` or :meth:`set_state` says otherwise.
    forces : ForceBackend, callable or None
        Site positions (n_sites, 3) nm -> (energy kJ/mol, forces (n_sites, 3) kJ/mol/nm).
        None means no forces (free bodies).
    method : {"paper", "rk5", "rk4", "splitting"}
        ``"paper"``: ``start_steps`` RK5 steps of ``start_timestep``, then a seventh-order
        predictor-corrector at ``timestep``: Gear's for the second-order Lagrangian equations
        (one force evaluation per step), Adams' for the first-order Hamiltonian form (see
        :mod:`omm_axes.core.schemes`; ``method_options={"variant": "adams"}`` picks it for either).
        ``"splitting"``: the symplectic, time-reversible second-order splitting with exact
        principal-axis rotor flows (:mod:`omm_axes.core.splitting`), one force evaluation per
        step and stable at much longer steps; Lagrangian form only.
    timestep : float or Quantity
        Step h (ps); default 2.1 fs as in the paper.
    start_timestep : float or Quantity
        Runge-Kutta start step h0 of the paper scheme (ps); default 0.52 fs.
    start_steps : int
        Number of start steps of the paper scheme (7).
    form : {"lagrangian", "hamiltonian"}
        Equations (3.11)-(3.14) or (3.17)-(3.21).
    correction : {"paper", "exact", None}
        Position correction after each step: (4.1)-(4.2), exact symmetric
        orthonormalization, or none (for studies of the drift). In the Lagrangian form the
        velocity correction (4.3)-(4.4) accompanies either.
    method_options : dict, optional
        Passed to the scheme (e.g. ``variant``, ``order``, ``corrector_iterations`` of the
        predictor-corrector).
    kernels : {"auto", "numba", "numpy"}
        Per-step work compiled with numba (:mod:`omm_axes.core.kernels`; the same equations,
        results equal to round-off) or the NumPy reference; ``"auto"`` takes numba when it can be
        imported and the bodies have no massless sites off the plane of a planar body.

    Examples
    --------
    >>> import numpy as np
    >>> from omm_axes import AxisDynamics, RigidBody
    >>> body = RigidBody.from_sites([1.0, 2.0, 3.0], [[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0.05]])
    >>> dynamics = AxisDynamics([body], None, method="rk5", timestep=0.001)
    >>> dynamics.step(10)
    >>> dynamics.site_positions().shape
    (3, 3)
    """

    def __init__(
        self,
        bodies: Sequence[RigidBody] | RigidBodySet,
        forces: ForceBackend | Callable | None = None,
        *,
        method: str = "paper",
        timestep: Any = 2.1 * FEMTOSECOND,
        start_timestep: Any = 0.52 * FEMTOSECOND,
        start_steps: int = 7,
        form: str = "lagrangian",
        correction: str | None = "paper",
        method_options: dict[str, Any] | None = None,
        kernels: str = "auto",
    ):
        body_set = bodies if isinstance(bodies, RigidBodySet) else RigidBodySet(list(bodies))
        #: ``"numba"`` or ``"numpy"``: which implementation of the per-step work runs.
        self.kernels = resolve_kernels(kernels)
        if body_set.off_plane_bodies.size and self.kernels == "numba":
            # Sites off the plane of a planar body (TIP5P's lone pairs) ride on u_1 x u_2, which
            # only the NumPy implementation carries.
            if kernels == "numba":
                raise ValueError(
                    "kernels='numba' cannot carry massless sites off the plane of a planar body "
                    "(TIP5P-like lone pairs): use kernels='numpy' or 'auto'"
                )
            self.kernels = "numpy"
        backend = as_force_backend(forces)
        self.settings: DynamicsSettings = validate_settings(
            method,
            form,
            correction,
            to_md(timestep, "time", "timestep"),
            to_md(start_timestep, "time", "start_timestep"),
            start_steps,
            method_options,
        )
        self.form = FORMS[form](body_set, backend)
        if self.kernels == "numba":
            self.form.compiled = CompiledForm(self.form)
        self._method_settings = self._scheme_arguments()
        self._method: Scheme = make_method(**self._method_settings)
        self.bodies = body_set
        self.forces = backend
        # Largest distance of a site from its body's centre (nm): bounds a site's move by a rotation.
        self._radii = np.zeros(body_set.n_bodies)
        np.maximum.at(self._radii, body_set.site_body, np.linalg.norm(body_set.body_coordinates, axis=1))
        self.correction = correction
        self._position_correction: PositionCorrection | None = corr.CORRECTIONS[correction]
        self.time = 0.0
        self.step_count = 0
        self._reset_diagnostics()
        b = body_set
        self._y = self.form.from_velocities(
            b.reference_centers.copy(),
            np.zeros((b.n_bodies, 3)),
            b.reference_axes.copy(),
            np.zeros((b.n_bodies, 3, 3)),
        )
        self._potential_cache: tuple[int, float] | None = None
        self._corrected_deviation: float | None = None
        self._version = 0
        #: A molecule label per body (bodies of one flexible molecule share one) or None: each body its own.
        #: :meth:`scale_centers` moves each molecule whole, so the constraints between its bodies are kept.
        self.molecules: NDArray[np.int64] | None = None

    def _scheme_arguments(self) -> dict[str, Any]:
        """Arguments of ``make_method`` for the settings, with what the scheme takes from the form."""
        arguments = self.settings.scheme_arguments()
        arguments.update(system_arguments(self.settings.method, self.form, **self.settings.method_options))
        return arguments

    # -- state ---------------------------------------------------------------------------

    @property
    def method(self) -> str:
        """Name of the scheme (``"paper"``, ``"rk5"``, ``"rk4"``)."""
        return self._method.name

    @property
    def timestep(self) -> float:
        """Step of the main scheme (ps)."""
        return self._method.timestep

    @property
    def next_timestep(self) -> float:
        """Size of the next step (ps): the start step during the paper scheme's Runge-Kutta start."""
        return self._method.next_timestep

    def _reset_diagnostics(self) -> None:
        self._deviation_before = 0.0
        self._max_deviation_before = 0.0
        self._max_deviation = 0.0

    def _set_y(self, y: NDArray, deviation: float | None = None) -> None:
        """Store y; ``deviation`` is its constraint deviation if already measured."""
        self._y = y
        self._version += 1
        self._max_deviation = max(self._max_deviation, self._stored_deviation() if deviation is None else deviation)

    def _correct_positions(self, axes: NDArray, pairs: NDArray, gram: NDArray | None) -> NDArray:
        """The position correction; the paper's measures the deviation it leaves, for :meth:`_set_y`."""
        if self.correction == "paper":
            axes, self._corrected_deviation = corr.correct_axes_to_round_off(axes, pairs, gram, return_deviation=True)
            return axes
        if self._position_correction is None:
            raise RuntimeError("no position correction is set: correction=None skips this call")
        return self._position_correction(axes, pairs, gram)

    def _stored_deviation(self) -> float:
        _, _, axes, _ = self.form.unpack(self._y)
        return corr.max_constraint_deviation(axes, self.form.pairs)

    @property
    def state(self) -> RigidState:
        """A copy of the current rigid-body state."""
        centers, second, axes, axes_second = (part.copy() for part in self.form.unpack(self._y))
        center_velocities, axes_velocity = self.form.velocities(self._y)
        momenta = self.form.axes_momenta(self._y)
        return RigidState(self.time, centers, center_velocities.copy(), axes, axes_velocity.copy(), momenta)

    def set_state(self, state: RigidState) -> None:
        """Start from a rigid-body state (the scheme's history restarts; time is taken from ``state``).

        ``state.axes_momenta`` is used by a form whose state holds them (the Hamiltonian form).
        """
        n = self.bodies.n_bodies
        centers, center_velocities = (
            _checked_array(value, (n, 3), name, "body")
            for name, value in (("centers", state.centers), ("center_velocities", state.center_velocities))
        )
        axes, axes_velocity = (
            _checked_array(value, (n, 3, 3), name, "body")
            for name, value in (("axes", state.axes), ("axes_velocity", state.axes_velocity))
        )
        momenta = None
        if state.axes_momenta is not None:
            momenta = _checked_array(state.axes_momenta, (n, 3, 3), "axes_momenta", "body")
        y = self.form.from_rigid_state(centers, center_velocities, axes, axes_velocity, momenta)
        self._restart(self.form.correct(y, corr.orthonormalize_axes), float(state.time))

    def set_site_state(self, positions: Any, velocities: Any = None) -> None:
        """Start from site positions (and velocities), projected onto rigid motion.

        Parameters
        ----------
        positions : array_like or Quantity, shape=(n_sites, 3)
            Site positions (nm), sites in the order the bodies were given.
        velocities : array_like or Quantity, shape=(n_sites, 3), optional
            Site velocities (nm/ps); zero if omitted.

        The projection is the mass-weighted least-squares rigid motion
        (:meth:`RigidBodySet.project_site_state`). The scheme's history restarts (the paper
        scheme begins again with its Runge-Kutta start); time and step count are kept.
        """
        shape = (self.bodies.n_sites, 3)
        positions = _checked_array(to_md_array(positions, "length", "positions"), shape, "positions", "site")
        if velocities is not None:
            velocities = _checked_array(to_md_array(velocities, "velocity", "velocities"), shape, "velocities", "site")
        centers, axes, center_velocities, axes_velocity = self.bodies.project_site_state(positions, velocities)
        y = self.form.from_velocities(centers, center_velocities, axes, axes_velocity)
        self._restart(self.form.correct(y, corr.orthonormalize_axes), self.time)

    def _restart(self, y: NDArray, time: float) -> None:
        self._method = make_method(**self._method_settings)
        self.time = time
        self._reset_diagnostics()
        self._set_y(y)

    @property
    def variant(self) -> str | None:
        """The predictor-corrector's variant ("gear" or "adams"), None for a Runge-Kutta scheme."""
        return self._method.variant

    @property
    def history_layout(self) -> HistoryLayout:
        """The scheme's history: most rows held, and whether they are like y or like (R, U)."""
        return self._method.history_layout

    def checkpoint(self) -> DynamicsCheckpoint:
        """Everything needed to continue bit-identically: state, scheme history, time, counters, settings.

        Arrays hold only the informative components (:meth:`Form.compact`), at most 6 numbers
        per site per vector, so that they fit the per-particle storage of an OpenMM checkpoint.
        """
        vectors = self.history_layout.vectors
        history = self._method.get_history(copy=False)  # compact() copies
        return DynamicsCheckpoint(
            time=self.time,
            step_count=self.step_count,
            state=self.form.compact(self._y),
            history=history.map(lambda rows: self.form.compact(rows, vectors)),
            max_deviation=self._max_deviation,
            max_deviation_before=self._max_deviation_before,
            force_evaluations=self.form.force_evaluations,
            method=self.method,
            variant=self.variant,
            form=self.form.name,
            timestep=self.timestep,
        )

    def restore(self, checkpoint: DynamicsCheckpoint) -> None:
        """Continue from :meth:`checkpoint` output of a dynamics with the same bodies and settings."""
        state = np.asarray(checkpoint.state, dtype=float)
        if state.shape != (self.form.compact_size(),):
            raise ValueError(
                f"the checkpoint holds a state of {state.size} numbers, these bodies need "
                f"{self.form.compact_size()}: restore it into a dynamics of the bodies it was made with"
            )
        mismatch = checkpoint.mismatch(self.method, self.variant, self.form.name, self.timestep)
        if mismatch is not None:
            raise ValueError(mismatch)
        method = make_method(**self._method_settings)
        vectors = method.history_layout.vectors
        method.set_history(checkpoint.history.map(lambda rows: self.form.expand(np.asarray(rows), vectors)))
        self._method = method
        self.time = float(checkpoint.time)
        self.step_count = int(checkpoint.step_count)
        self._y = self.form.complete(self.form.expand(state))
        self._version += 1
        self._deviation_before = 0.0
        self._max_deviation = float(checkpoint.max_deviation)
        self._max_deviation_before = float(checkpoint.max_deviation_before)
        self.form.force_evaluations = int(checkpoint.force_evaluations)

    def site_positions(self) -> NDArray[np.float64]:
        """Site positions r_i = R + sum_k x_ik u_k (2.14), shape (n_sites, 3), nm."""
        if self.form.compiled is not None:
            return self.form.compiled.site_positions(self._y)
        centers, _, axes, _ = self.form.unpack(self._y)
        return self.bodies.site_positions(centers, axes)

    def site_velocities(self) -> NDArray[np.float64]:
        """Site velocities v_i = R-dot + sum_k x_ik u_k-dot, shape (n_sites, 3), nm/ps."""
        velocities = self.form.velocities(self._y)
        if self.form.compiled is not None:
            return self.form.compiled.site_velocities(*velocities)
        return self.bodies.site_velocities(*velocities)

    # -- stepping ------------------------------------------------------------------------

    def step(self, steps: int = 1, progress: Callable[[int, int], None] | None = None) -> None:
        """Advance ``steps`` steps: integrate, measure the raw deviation, correct, store.

        ``progress(done, steps)`` is called after each step if given.
        """
        steps = int(steps)
        if steps < 0:
            raise ValueError(f"steps must be non-negative, got {steps}")
        pairs = self.form.pairs
        # The checks, the correction and the completion in one compiled pass (the exact correction stays in NumPy).
        compiled_finish = self.form.compiled is not None and self.correction != "exact"
        for done in range(1, steps + 1):
            h = self._method.next_timestep
            try:
                # Overflow on the way to a blow-up is reported once, as IntegrationError, not as warnings.
                with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                    try:
                        begin_step = getattr(self._method, "begin_step", None)
                        if begin_step is not None:  # a stochastic scheme keys its draws by the step number
                            begin_step(self.step_count)
                        raw = self._method.advance(self.form.derivative, self._y)
                    except FloatingPointError as error:
                        raise self._diverged(h, f"{error}") from error
                    finished = self._finish_compiled(raw, h) if compiled_finish else None
                    if finished is None:
                        self._check_step(raw, h)
            except BaseException:
                # The scheme updates its history in place: start it afresh from the stored state
                # (also after an interrupt inside a force evaluation).
                self._method = make_method(**self._method_settings)
                raise
            if finished is not None:
                corrected = finished
            else:
                _, _, raw_axes, _ = self.form.unpack(raw)
                gram = row_dots(raw_axes, raw_axes)
                self._deviation_before = corr.max_constraint_deviation(raw_axes, pairs, gram)
                self._max_deviation_before = max(self._max_deviation_before, self._deviation_before)
                self._corrected_deviation = None
                correction = None if self._position_correction is None else self._correct_positions
                with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                    corrected = self.form.correct(raw, correction, gram)
                if not math.isfinite(corrected.sum()):
                    self._method = make_method(**self._method_settings)
                    raise self._diverged(h, "the correction of the step's result is not finite")
            self._method.accept(corrected)
            self.time += h
            self.step_count += 1
            self._set_y(corrected, self._corrected_deviation)
            if progress is not None:
                progress(done, steps)

    def _finish_compiled(self, raw: NDArray, h: float) -> NDArray:
        """The checks of :meth:`_check_step`, the correction and the completion of ``raw`` in one compiled pass."""
        compiled = self.form.compiled
        corrected = compiled.finish(
            np.ascontiguousarray(raw), self._y, self.correction is not None, self.form.second_order
        )
        total, moved, turned, before, after, total_corrected = compiled.figures
        if not math.isfinite(total):
            raise self._diverged(h, "the state became non-finite")
        moved += turned
        if moved > MAX_STEP_DISPLACEMENT:
            raise self._diverged(h, f"a site moved up to {moved:.3g} nm in one step")
        if before > MAX_DEVIATION_BEFORE_CORRECTION:
            raise self._diverged(h, f"the axes came out {before:.2g} from orthonormal (max |u_i.u_j - delta_ij|)")
        if not math.isfinite(total_corrected):
            raise self._diverged(h, "the correction of the step's result is not finite")
        self._deviation_before = float(before)
        self._max_deviation_before = max(self._max_deviation_before, self._deviation_before)
        self._corrected_deviation = float(after)
        return corrected

    def _diverged(self, h: float, detail: str) -> IntegrationError:
        return IntegrationError(self.step_count + 1, self.time, h, detail, self._largest_site_speed())

    def _check_step(self, raw: NDArray, h: float) -> None:
        """Raise IntegrationError if the scheme's raw result has left the physical regime."""
        # One reduction instead of an elementwise test: the sum is NaN or inf if any entry is.
        if not math.isfinite(raw.sum()):
            raise self._diverged(h, "the state became non-finite")
        centers, _, axes, _ = self.form.unpack(raw)
        old_centers, _, old_axes, _ = self.form.unpack(self._y)
        moved = np.abs(centers - old_centers).max(initial=0.0)
        if axes.size:
            # |sum_k x_ik (u_k' - u_k)| <= radius * ||U' - U|| over the dynamical rows (x_ik = 0 on the
            # others, whose completion may turn freely): a bound on each site's move by the rotation.
            change = np.where(self.bodies.dynamical[:, :, None], axes - old_axes, 0.0).reshape(len(axes), -1)
            moved += float((self._radii * np.linalg.norm(change, axis=1)).max())
        if moved > MAX_STEP_DISPLACEMENT:
            raise self._diverged(h, f"a site moved up to {moved:.3g} nm in one step")
        deviation = corr.max_constraint_deviation(axes, self.form.pairs)
        if deviation > MAX_DEVIATION_BEFORE_CORRECTION:
            raise self._diverged(h, f"the axes came out {deviation:.2g} from orthonormal (max |u_i.u_j - delta_ij|)")

    def _largest_site_speed(self) -> float:
        with np.errstate(over="ignore", invalid="ignore"):
            velocities = self.site_velocities()
        return float(np.sqrt((velocities**2).sum(axis=1).max(initial=0.0)))

    def set_timestep(self, timestep: Any, start_timestep: Any | None = None) -> None:
        """Change the step (ps or a time quantity); the scheme restarts from the current state.

        The history of a multistep scheme belongs to the step it was built with, so it starts again
        (the paper scheme with its Runge-Kutta start, at ``start_timestep``, by default scaled with
        the step). Time, step count and state are kept.
        """
        h = to_md(timestep, "time", "timestep")
        s = self.settings
        h0 = (
            s.start_timestep * h / s.timestep
            if start_timestep is None
            else to_md(start_timestep, "time", "start_timestep")
        )
        if h == s.timestep and h0 == s.start_timestep:
            return
        self.settings = validate_settings(s.method, s.form, s.correction, h, h0, s.start_steps, s.method_options)
        self._method_settings = self._scheme_arguments()
        self._method = make_method(**self._method_settings)

    # -- changes between steps (thermostats, barostats, centre-of-mass motion) -------------

    def boost(self, velocity: Any) -> None:
        """Add the uniform ``velocity`` (3,) nm/ps to every centre velocity: a Galilean transformation.

        The rotations and the positions are untouched. Forces depend only on relative positions,
        so the boosted trajectory R_b(t) + (t - t_n) velocity is again a solution, and the scheme's
        history is shifted to represent exactly that trajectory
        (:meth:`~omm_axes.core.schemes.Scheme.shift_history`): the run goes on as if it had
        started in the moving frame, with no restart. Time and step count are kept.
        """
        velocity = _checked_array(to_md_array(velocity, "velocity", "velocity"), (3,), "velocity", "component")
        n = self.bodies.n_bodies
        uniform = np.broadcast_to(velocity, (n, 3))
        zeros, axis_zeros = np.zeros((n, 3)), np.zeros((n, 3, 3))
        # Both forms are linear in the velocities: the state's change is the state of the velocity alone.
        offset = self.form.from_velocities(zeros, uniform, axis_zeros, axis_zeros)
        rate = self.form.pack(uniform, zeros, axis_zeros, axis_zeros)
        self._method.shift_history(offset, rate)
        self._y = self._y + offset
        self._version += 1

    def remove_center_of_mass_motion(self) -> NDArray[np.float64]:
        """Subtract the centre-of-mass velocity sum_b m_b R-dot_b / M from every body (see :meth:`boost`).

        R-dot are the :meth:`reported_velocities` (the half-step ones of a thermostatted splitting,
        whose total momentum differs from the boundary's by (h/2) sum_b F_R,b): afterwards the total
        momentum of what is reported is zero to round-off; the rotations are untouched.
        Returns the velocity removed (3,) nm/ps.
        """
        center_velocities, _ = self.reported_velocities()
        velocity = self.bodies.masses @ center_velocities / self.bodies.masses.sum()
        self.boost(-velocity)
        return velocity

    def scale_centers(self, scale: float) -> None:
        """Scale every centre of mass about the origin by ``scale``; axes and velocities are kept.

        With :attr:`molecules` set, each molecule's centre of mass is scaled and its bodies move with it.

        The move of a Monte Carlo barostat, which scales the molecules' centres with the box. It
        is no solution of the equations, so the scheme's history belongs to a trajectory that
        has ended: the splitting scheme recomputes its forces at the new positions (one force
        evaluation; :meth:`~omm_axes.core.schemes.Scheme.positions_changed`), a Runge-Kutta
        scheme needs nothing, the paper's predictor-corrector starts again with its Runge-Kutta
        start. Time and step count are kept.
        """
        scale = float(scale)
        if not (math.isfinite(scale) and scale > 0.0):
            raise ValueError(f"scale must be a positive finite number, got {scale}")
        y = self._y.copy()
        centers, _, _, _ = self.form.unpack(y)
        centers[...] = scaled_centers(centers, self.bodies.masses, self.molecules, scale)
        if not self._method.positions_changed(y):
            self._method = make_method(**self._method_settings)
        self._set_y(y)

    def set_body_velocities(self, selected: Any, center_velocities: Any, body_angular_momenta: Any) -> None:
        """New centre velocities and spins for the ``selected`` bodies (a thermostat's redraw); positions kept.

        Parameters
        ----------
        selected : array_like of bool, shape=(n_bodies,)
            The bodies that change; the others keep their state bit for bit.
        center_velocities : array_like, shape=(n_selected, 3)
            Their new R-dot (nm/ps).
        body_angular_momenta : array_like, shape=(n_selected, 3)
            Their new spin in the body frame, L_j = u_j.L (dalton nm^2/ps), i.e. I_j omega_j; the
            components with I_j = 0 (along a linear body's axis, all of a point mass's) are ignored.

        The axes' velocities become u_k-dot = omega x u_k with omega_j = L_j / I_j. Forces depend on
        positions only, so the splitting scheme keeps its forces and takes the new spins
        (:meth:`~omm_axes.core.schemes.Scheme.velocities_changed`), a Runge-Kutta scheme needs nothing,
        and the predictor-corrector, whose history is a trajectory the change ends, starts again.
        """
        n = self.bodies.n_bodies
        selected = np.asarray(selected, dtype=bool)
        if selected.shape != (n,):
            raise ValueError(f"selected must have shape ({n},), got {selected.shape}")
        k = int(selected.sum())
        velocities = _checked_array(center_velocities, (k, 3), "center_velocities", "selected body")
        spins = _checked_array(body_angular_momenta, (k, 3), "body_angular_momenta", "selected body")
        if k == 0:
            return
        centers, _, axes, _ = self.form.unpack(self._y)
        center_velocities_all, axes_velocity_all = (part.copy() for part in self.form.velocities(self._y))
        center_velocities_all[selected] = velocities
        axes_velocity_all[selected] = splitting.velocities_from_angular_momenta(
            axes[selected], spins, self.bodies.moments_of_inertia[selected]
        )
        changed = self.form.from_velocities(centers, center_velocities_all, axes, axes_velocity_all)
        self.form.complete(changed, in_place=True)
        y = self._y.copy()
        _, rate, _, axes_rate = self.form.unpack(y)
        _, new_rate, _, new_axes_rate = self.form.unpack(changed)
        rate[selected] = new_rate[selected]
        axes_rate[selected] = new_axes_rate[selected]
        if not self._method.velocities_changed(y, selected):
            self._method = make_method(**self._method_settings)
        self._y = y
        self._version += 1

    # -- observables ---------------------------------------------------------------------

    def potential_energy(self) -> float:
        """Potential energy at the stored state (kJ/mol); one backend call, cached per state."""
        if self._potential_cache is None or self._potential_cache[0] != self._version:
            energy, _ = self.forces.compute(self.site_positions())
            self._potential_cache = (self._version, float(energy))
        return self._potential_cache[1]

    def kinetic_energies(self) -> dict[str, float]:
        """Kinetic energy (3.6), translational, rotational and their sum, kJ/mol; no force evaluation."""
        return self._kinetic_energies(*self.form.velocities(self._y))

    @property
    def reports_half_step(self) -> bool:
        """Whether the scheme reports half-step velocities (:mod:`omm_axes.core.schemes.thermostatted`, eq. (1))."""
        return self._half_step_scheme() is not None

    def _half_step_scheme(self) -> HalfStepVelocities | None:
        """The scheme, where it reports half-step velocities (a thermostatted splitting, hybrid or not)."""
        method = self._method
        return method if isinstance(method, HalfStepVelocities) and method.reports_half_step else None

    def reported_velocities(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(R-dot (n_bodies, 3) nm/ps, u_k-dot (n_bodies, 3, 3) 1/ps) that the dynamics reports.

        The half-step velocities (1) of :mod:`omm_axes.core.schemes.thermostatted` for a thermostatted
        splitting (from the forces at the stored positions, which the scheme keeps: evaluated once if it
        has none yet), the stored state's velocities for every other scheme. The stored state is not changed.
        """
        scheme = self._half_step_scheme()
        if scheme is None:
            return self.form.velocities(self._y)
        return scheme.half_step_velocities(self._y)

    def reported_site_velocities(self) -> NDArray[np.float64]:
        """Site velocities v_i = R-dot + sum_k x_ik u_k-dot of :meth:`reported_velocities`, (n_sites, 3), nm/ps."""
        if not self.reports_half_step:
            return self.site_velocities()
        center_velocities, axes_velocity = self.reported_velocities()
        if self.form.compiled is not None:
            return self.form.compiled.site_velocities(center_velocities, axes_velocity)
        return self.bodies.site_velocities(center_velocities, axes_velocity)

    def reported_kinetic_energies(self) -> dict[str, float]:
        """:meth:`kinetic_energies` of :meth:`reported_velocities` (kJ/mol)."""
        if not self.reports_half_step:
            return self.kinetic_energies()
        center_velocities, axes_velocity = self.reported_velocities()
        return self._kinetic_energies(center_velocities, axes_velocity)

    def take_half_step_velocities(self) -> None:
        """Read the stored velocities as half-step ones (1) and make the stored state the step boundary's.

        For a thermostatted splitting only (:attr:`reports_half_step`), between steps: the boundary
        momenta become P = P' + (h/2) F_R and L_k = L'_k + (h/2) u_k.tau at the stored positions
        (one force evaluation if the scheme has no forces yet, which its next step then uses).
        Positions, time and step count are kept.
        """
        scheme = self._half_step_scheme()
        if scheme is None:
            raise ValueError(f"the {self.method} scheme reports the velocities of its state, not half-step ones")
        y = self._y.copy()
        scheme.take_half_step_velocities(y)
        self._y = y
        self._version += 1

    def _kinetic_energies(self, center_velocities: NDArray, axes_velocity: NDArray) -> dict[str, float]:
        translational = float(eq.translational_kinetic_energy(self.bodies.masses, center_velocities).sum())
        rotational = float(eq.rotational_kinetic_energy(axes_velocity, self.bodies.lambdas).sum())
        return {
            "kinetic_translational": translational,
            "kinetic_rotational": rotational,
            "kinetic": translational + rotational,
        }

    def energies(self) -> dict[str, float]:
        """Kinetic (3.6), split into translational and rotational, potential and total energy, kJ/mol.

        Also the form's own (:meth:`Form.form_energies`): ``"hamiltonian"`` in the Hamiltonian form.
        """
        result = self.kinetic_energies()
        potential = self.potential_energy()
        result["potential"] = potential
        result["total"] = result["kinetic"] + potential
        result.update(self.form.form_energies(self._y, potential))
        return result

    def temperature(self, removed_degrees_of_freedom: int = 3) -> float:
        """Instantaneous temperature 2 T / (n_dof k_B), K; by default 3 dof of total momentum removed."""
        dof = self.bodies.degrees_of_freedom - removed_degrees_of_freedom
        return 2.0 * self.kinetic_energies()["kinetic"] / (dof * BOLTZMANN)

    def linear_momentum(self) -> NDArray[np.float64]:
        """Total linear momentum sum_b m_b R-dot_b (dalton nm/ps)."""
        center_velocities, _ = self.form.velocities(self._y)
        return self.bodies.masses @ center_velocities

    def angular_momentum(self) -> NDArray[np.float64]:
        """Total angular momentum about the origin, sum_b (m_b R_b x R-dot_b + L_b) (dalton nm^2/ps)."""
        centers, _, axes, _ = self.form.unpack(self._y)
        center_velocities, axes_velocity = self.form.velocities(self._y)
        orbital = cross(centers, center_velocities) * self.bodies.masses[:, None]
        spin = eq.angular_momentum(axes, axes_velocity, self.bodies.lambdas)
        return (orbital + spin).sum(axis=0)

    def diagnostics(self) -> dict[str, float | int | str | None]:
        """Constraint deviations (stored, and before the correction; last step and maximum so far) and counters.

        ``constraint_deviation`` is max |u_i.u_j - delta_ij| over bodies and pairs of dynamical
        axes for the stored state; ``..._before_correction`` is the same for the scheme's raw
        result of the last step (the integrator's own error).
        """
        return {
            "constraint_deviation": self._stored_deviation(),
            "constraint_deviation_before_correction": self._deviation_before,
            "max_constraint_deviation": self._max_deviation,
            "max_constraint_deviation_before_correction": self._max_deviation_before,
            "force_evaluations": self.form.force_evaluations,
            "steps": self.step_count,
            "time_ps": self.time,
            "method": self.method,
            "variant": self.variant,
            "form": self.form.name,
        }
