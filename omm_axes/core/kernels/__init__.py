"""Compiled per-body kernels for the per-step path, and the choice between them and NumPy.

The NumPy implementation of :mod:`omm_axes.core` is the reference; this package adds the same
per-step work compiled with numba, one loop over the bodies per stage, so that a step costs a few
passes over contiguous arrays instead of a few dozen NumPy calls on stacks of 3 x 3 matrices
(``_compiled`` holds the kernels). :class:`CompiledForm` drives them for a form:

* the paper scheme, Lagrangian form (Gear): prediction and site positions in one pass, then the
  generalized forces, multipliers, accelerations and the corrector in one pass;
* the paper scheme, Hamiltonian form (Adams, P(EC)^m): prediction and sites, then per corrector
  iteration the derivative (3.21) and the corrected history with the next sites;
* the derivative of either form alone (the Runge-Kutta start, ``rk4``, ``rk5``);
* the splitting scheme: its state, kick, free flow (translation and rotor flows), sites,
  generalized forces and output, each one pass and each a separate call, so that a thermostat's
  momentum update (a cheap NumPy operation on ``SplittingBuffers.momenta`` and ``.angular``) can go
  between them;
* the end of every step: the divergence checks, the section-4 correction to round-off, the
  completion of the non-dynamical axes and the deviations, in one pass (the ``"exact"``
  correction stays in NumPy).

Choice: ``kernels="auto"`` (numba if it can be imported, else NumPy), ``"numba"`` (an error if it
cannot be imported) or ``"numpy"``. Gear's scheme with more than one corrector iteration keeps
NumPy's corrector (its prediction-correction is then not one pass); everything else a form or
scheme does per step runs compiled.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from omm_axes.core import equations as eq
from omm_axes.forces import forces_only

__all__ = [
    "KERNELS",
    "CompiledForm",
    "SplittingBuffers",
    "numba_available",
    "resolve_kernels",
]

#: The choices of the ``kernels`` option.
KERNELS = ("auto", "numba", "numpy")

_module: Any = None


def _load() -> Any:
    """The compiled kernels module, or None if numba cannot be imported."""
    global _module
    if _module is None:
        try:
            _module = importlib.import_module("omm_axes.core.kernels._compiled")
        except ImportError:
            _module = False
    return _module or None


def numba_available() -> bool:
    """Whether numba can be imported (and so the compiled kernels used)."""
    return _load() is not None


def resolve_kernels(kernels: str) -> str:
    """``"numba"`` or ``"numpy"`` for a choice of :data:`KERNELS`; raises ValueError naming the fix."""
    if kernels not in KERNELS:
        raise ValueError(f"unknown kernels {kernels!r}; choose one of: {', '.join(KERNELS)}")
    if kernels == "numpy":
        return "numpy"
    if numba_available():
        return "numba"
    if kernels == "numba":
        raise ValueError("kernels='numba' needs numba, which cannot be imported: pip install numba, or use 'numpy'")
    return "numpy"


@dataclass
class SplittingBuffers:
    """The splitting scheme's state during a compiled step, one row per body (MD units).

    ``centers`` R (n, 3) nm, ``momenta`` P (n, 3) dalton nm/ps, ``axes`` (n, 3, 3), ``angular``
    body-frame L_k (n, 3) dalton nm^2/ps, ``center_forces`` F_R (n, 3) and ``axis_forces`` F_k
    (n, 3, 3) at (R, U). Reused from step to step.
    """

    n_bodies: int
    centers: NDArray[np.float64] = field(init=False)
    momenta: NDArray[np.float64] = field(init=False)
    axes: NDArray[np.float64] = field(init=False)
    angular: NDArray[np.float64] = field(init=False)
    center_forces: NDArray[np.float64] = field(init=False)
    axis_forces: NDArray[np.float64] = field(init=False)

    def __post_init__(self) -> None:
        n = self.n_bodies
        self.centers, self.momenta, self.angular, self.center_forces = (np.zeros((n, 3)) for _ in range(4))
        self.axes, self.axis_forces = np.zeros((n, 3, 3)), np.zeros((n, 3, 3))


class CompiledForm:
    """The compiled per-step work of a form (:class:`~omm_axes.core.forms.Form`): its bodies and forces.

    Parameters
    ----------
    form : Form
        Its bodies give the constant arrays (made contiguous here), its force backend the site
        forces, and its ``force_evaluations`` counts every evaluation made here.
    """

    def __init__(self, form: Any):
        kernels = _load()
        if kernels is None:
            raise ValueError("the compiled kernels need numba, which cannot be imported: pip install numba")
        self._k = kernels
        self.form = form
        bodies = form.bodies
        n = bodies.n_bodies
        self.n_bodies = n
        self.coordinates = np.ascontiguousarray(bodies.body_coordinates, dtype=float)
        self.site_start = np.ascontiguousarray(np.append(bodies.site_start, bodies.n_sites), dtype=np.int64)
        self.masses = np.ascontiguousarray(bodies.masses, dtype=float)
        self.lambdas = np.ascontiguousarray(bodies.lambdas, dtype=float)
        self.inertia = np.ascontiguousarray(bodies.moments_of_inertia, dtype=float)
        self.n_axes = np.ascontiguousarray(bodies.n_axes, dtype=np.int64)
        c = eq.multiplier_coefficients(bodies.lambdas, bodies.dynamical)
        self._coefficients = tuple(
            np.ascontiguousarray(a, dtype=float) for a in (c.velocity, c.force_of_i, c.force_of_k, c.inverse_lambdas)
        )
        self.weights = np.ascontiguousarray(eq.pair_weights(bodies.lambdas, bodies.dynamical), dtype=float)
        radii = np.zeros(n)
        np.maximum.at(radii, bodies.site_body, np.linalg.norm(bodies.body_coordinates, axis=1))
        self.radii = radii
        self.sites = np.zeros((bodies.n_sites, 3))
        self.figures = np.zeros(6)
        self.splitting = SplittingBuffers(n)
        self._predicted: NDArray[np.float64] | None = None  # the Adams prediction, reused from step to step

    # -- forces ----------------------------------------------------------------------------------

    def site_forces(self) -> NDArray[np.float64]:
        """The backend's site forces at :attr:`sites` (one evaluation, counted), C-contiguous float64."""
        self.form.force_evaluations += 1
        forces = forces_only(self.form.forces, self.sites)
        if not (forces.flags.c_contiguous and forces.dtype == np.float64):
            forces = np.ascontiguousarray(forces, dtype=np.float64)
        return forces

    def site_positions(self, y: NDArray) -> NDArray[np.float64]:
        """Site positions (2.14) of the state y (either form), a new (n_sites, 3) array (nm)."""
        y = np.ascontiguousarray(y, dtype=float)
        out = np.empty_like(self.sites)
        self._k.site_positions(y, 0, y, 6 * self.n_bodies, self.coordinates, self.site_start, out)
        return out

    def site_velocities(self, center_velocities: NDArray, axes_velocity: NDArray) -> NDArray[np.float64]:
        """Site velocities R-dot + sum_k x_ik u_k-dot from (n, 3) and (n, 3, 3) arrays, a new (n_sites, 3) array."""
        rates = np.ascontiguousarray(center_velocities, dtype=float).reshape(-1)
        axes_rates = np.ascontiguousarray(axes_velocity, dtype=float).reshape(-1)
        out = np.empty_like(self.sites)
        self._k.site_positions(rates, 0, axes_rates, 0, self.coordinates, self.site_start, out)
        return out

    def _evaluate_sites(self, y: NDArray) -> NDArray[np.float64]:
        n = self.n_bodies
        self._k.site_positions(y, 0, y, 6 * n, self.coordinates, self.site_start, self.sites)
        return self.site_forces()

    # -- derivatives -----------------------------------------------------------------------------

    def lagrangian_derivative(self, y: NDArray) -> NDArray[np.float64]:
        """f(y) of the Lagrangian form, a new array (the same as ``LagrangianForm.derivative``)."""
        y = np.ascontiguousarray(y, dtype=float)
        out = np.empty_like(y)
        self._k.lagrangian_derivative(
            y, self._evaluate_sites(y), self.coordinates, self.site_start, self.masses, *self._coefficients, out
        )
        return out

    def hamiltonian_derivative(self, y: NDArray) -> NDArray[np.float64]:
        """f(y) of the Hamiltonian form, a new array (the same as ``HamiltonianForm.derivative``)."""
        y = np.ascontiguousarray(y, dtype=float)
        out = np.empty_like(y)
        self._k.hamiltonian_derivative(
            y,
            self._evaluate_sites(y),
            self.coordinates,
            self.site_start,
            self.masses,
            self.lambdas,
            self.n_axes,
            self.weights,
            out,
        )
        return out

    def _derivative_into(self, y: NDArray, site_forces: NDArray, out: NDArray) -> None:
        """The form's f(y) into ``out``, from the site forces at y's sites."""
        k = self._k
        if self.form.name == "lagrangian":
            k.lagrangian_derivative(
                y, site_forces, self.coordinates, self.site_start, self.masses, *self._coefficients, out
            )
        else:
            k.hamiltonian_derivative(
                y,
                site_forces,
                self.coordinates,
                self.site_start,
                self.masses,
                self.lambdas,
                self.n_axes,
                self.weights,
                out,
            )

    # -- the paper scheme --------------------------------------------------------------------------

    def gear_step(self, history: NDArray, corrector: NDArray, timestep: float) -> NDArray[np.float64]:
        """One PEC step of Gear's scheme on the Nordsieck ``history`` of q = (R, U) (in place); returns raw y."""
        k = self._k
        k.gear_predict_sites(history, self.coordinates, self.site_start, self.sites)
        y = np.empty(24 * self.n_bodies)
        k.gear_correct(
            history,
            corrector,
            timestep,
            self.site_forces(),
            self.coordinates,
            self.site_start,
            self.masses,
            *self._coefficients,
            y,
        )
        return y

    def adams_step(
        self, history: NDArray, corrector: NDArray, timestep: float, iterations: int
    ) -> NDArray[np.float64]:
        """P(EC)^m of the Adams scheme on the Nordsieck ``history`` of y (either form), corrected in place."""
        k = self._k
        if self._predicted is None or self._predicted.shape != history.shape:
            self._predicted = np.empty_like(history)
        predicted = self._predicted
        k.adams_predict_sites(history, predicted, self.coordinates, self.site_start, self.sites)
        # The corrected history replaces the old one in place: once predicted, the old one is not needed
        # (and a failed step discards the scheme, see AxisDynamics.step).
        corrected = history
        derivative = np.empty(history.shape[1])
        for iteration in range(iterations):
            state = corrected[0] if iteration else predicted[0]
            self._derivative_into(state, self.site_forces(), derivative)
            k.adams_correct(
                predicted, corrector, timestep, derivative, corrected, self.coordinates, self.site_start, self.sites
            )
        return corrected

    # -- the end of a step ---------------------------------------------------------------------------

    def finish(self, raw: NDArray, old: NDArray, correct: bool, lagrangian: bool) -> NDArray[np.float64]:
        """Correct and complete ``raw``; :attr:`figures` then holds the checks (see ``_compiled.finish_step``)."""
        out = np.empty_like(raw)
        self._k.finish_step(raw, old, self.radii, self.n_axes, correct, lagrangian, out, self.figures)
        return out

    # -- the splitting scheme --------------------------------------------------------------------------

    def splitting_begin(self, y: NDArray, row: NDArray) -> SplittingBuffers:
        """Fill :attr:`splitting` from the corrected y and the scheme's history row (F_R, L, F_k, 0); returns it."""
        s = self.splitting
        self._k.splitting_state(
            y, row, self.masses, self.n_axes, s.centers, s.momenta, s.axes, s.angular, s.center_forces, s.axis_forces
        )
        return s

    def splitting_kick(self, duration: float) -> None:
        """The flow of the potential for ``duration`` (ps) at fixed (R, U): P and L_k from the stored forces."""
        s = self.splitting
        self._k.kick(s.momenta, s.angular, s.axes, s.center_forces, s.axis_forces, self.n_axes, duration)

    def splitting_flow(self, duration: float, sequence: NDArray) -> None:
        """The free flow for ``duration`` (ps): translation and the rotor flows of ``sequence`` (axis, fraction)."""
        s = self.splitting
        self._k.rotor_translation_flow(
            s.centers,
            s.momenta,
            s.axes,
            s.angular,
            self.masses,
            self.inertia,
            self.lambdas,
            self.n_axes,
            sequence,
            duration,
        )

    def splitting_forces(self) -> None:
        """The generalized forces at the buffers' (R, U): sites, one force evaluation, (3.8)."""
        s, k = self.splitting, self._k
        k.site_positions(
            s.centers.reshape(-1), 0, s.axes.reshape(-1), 0, self.coordinates, self.site_start, self.sites
        )
        k.generalized_forces(self.site_forces(), self.coordinates, self.site_start, s.center_forces, s.axis_forces)

    def splitting_end(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(raw y, new history row) from the buffers: y = (R, P / m, U, omega x u_k), row = (F_R, L, F_k, 0)."""
        s = self.splitting
        raw = np.empty(24 * self.n_bodies)
        new_row = np.empty(24 * self.n_bodies)
        self._k.splitting_output(
            s.centers,
            s.momenta,
            s.axes,
            s.angular,
            s.center_forces,
            s.axis_forces,
            self.masses,
            self.inertia,
            self.n_axes,
            raw,
            new_row,
        )
        return raw, new_row

    def splitting_step(
        self,
        y: NDArray,
        row: NDArray,
        timestep: float,
        sequence: NDArray,
        middle: Callable[[SplittingBuffers], None] | None = None,
        rotation: Callable[[SplittingBuffers, float], None] | None = None,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """K(h/2) D(h) K(h/2) from the corrected y and the history row; returns (raw y, new row).

        Each stage is one compiled pass on :attr:`splitting` (a :class:`SplittingBuffers`). With
        ``middle`` (a thermostat's update of ``momenta`` and ``angular`` in place), the free flow is
        split around it: K(h/2) D(h/2) middle D(h/2) K(h/2). With ``rotation`` (a free-rotor flow of
        ``axes`` and ``angular`` in place for a duration), it follows each compiled free flow, which
        then should rotate by an empty ``sequence``.
        """
        half = 0.5 * timestep
        buffers = self.splitting_begin(y, row)

        def flow(duration: float) -> None:
            self.splitting_flow(duration, sequence)
            if rotation is not None:
                rotation(buffers, duration)

        self.splitting_kick(half)
        if middle is None:
            flow(timestep)
        else:
            flow(half)
            middle(buffers)
            flow(half)
        self.splitting_forces()
        self.splitting_kick(half)
        return self.splitting_end()
