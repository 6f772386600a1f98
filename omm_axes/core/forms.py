"""The principal-axis integrator: rigid bodies, a force backend, a form and a scheme.

:class:`AxisDynamics` holds the state of all bodies as one flat float64 vector, so that the
schemes of :mod:`omm_axes.core.schemes` can advance it; a *form* (Lagrangian or Hamiltonian)
knows the layout of that vector, its time derivative, and the section-4 correction. Each
step is: the scheme's force evaluations, the constraint deviation of the raw result, the
correction, the deviation of what is stored.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np
from numpy.typing import NDArray

from omm_axes.core import correction as corr
from omm_axes.core import equations as eq
from omm_axes.core.checkpoint import HistoryVectors
from omm_axes.core.correction import PositionCorrection
from omm_axes.core.rigidbody import RigidBodySet
from omm_axes.core.schemes import SecondOrderLayout
from omm_axes.forces import ForceBackend, forces_only

__all__ = ["FORMS", "Form", "HamiltonianForm", "LagrangianForm", "PositionCorrection", "scheme_options"]


class Form(ABC):
    """The equations of motion in one form, and the layout of their state vector.

    The state y is (R, second, U, axis second) flattened: centres (n, 3), their rate (R-dot or
    P), axes (n, 3, 3) with rows u_k, and their rate (u-dot or p). The subclasses define what
    the engine calls: :meth:`from_velocities`, :meth:`velocities`, :meth:`derivative` and
    :meth:`correct`; the form-specific observables (:meth:`axes_momenta`,
    :meth:`form_energies`) have defaults here.

    Parameters
    ----------
    bodies : RigidBodySet
    forces : ForceBackend
        Site positions (n_sites, 3) nm -> (energy kJ/mol, forces (n_sites, 3) kJ/mol/nm).
    """

    name = ""

    def __init__(self, bodies: RigidBodySet, forces: ForceBackend):
        self.bodies = bodies
        self.forces = forces
        n = bodies.n_bodies
        self._sizes = (3 * n, 3 * n, 9 * n, 9 * n)
        self._shapes = ((n, 3), (n, 3), (n, 3, 3), (n, 3, 3))
        self.size = sum(self._sizes)
        self._bounds = tuple(int(v) for v in np.cumsum(self._sizes)[:-1])
        self.pairs = corr.pair_mask(bodies.dynamical)  # computed once: every correction call needs it
        self.force_evaluations = 0
        rows = np.repeat(bodies.dynamical[:, :, None], 3, axis=2).ravel()
        self._compact_masks = {
            "state": np.concatenate([np.ones(6 * n, dtype=bool), rows, rows]),
            "positions": np.concatenate([np.ones(3 * n, dtype=bool), rows]),  # (R, U) of a second-order layout
        }
        # take() is faster than a boolean mask
        self._compact_indices = {name: np.flatnonzero(mask) for name, mask in self._compact_masks.items()}

    #: Whether y is a (q, v) pair of second-order equations, and where (R, U) and their rates sit in it.
    second_order = False
    second_order_layout: SecondOrderLayout | None = None

    def compact(self, vectors: NDArray, layout: HistoryVectors = "state") -> NDArray:
        """Only the components that carry information: R, its rate, and the dynamical axes' rows.

        At most 6 numbers per site (a body of M sites has at most M - 1 dynamical axes), 3 for
        ``layout="positions"`` (vectors like (R, U)). ``vectors`` has that layout in its last dimension.
        """
        return np.take(vectors, self._compact_indices[layout], axis=-1)

    def compact_size(self, layout: HistoryVectors = "state") -> int:
        """Length of a compact vector of ``layout``."""
        return int(self._compact_indices[layout].size)

    def expand(self, compact: NDArray, layout: HistoryVectors = "state") -> NDArray:
        """Inverse of :meth:`compact`, with zeros for the non-dynamical rows."""
        mask = self._compact_masks[layout]
        full = np.zeros(compact.shape[:-1] + (mask.size,))
        full[..., mask] = compact
        return full

    def unpack(self, y: NDArray) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """Views of (R, rate of R, axes, rate of axes) into the state vector ``y``."""
        a, b, c = self._bounds
        return (
            y[:a].reshape(self._shapes[0]),
            y[a:b].reshape(self._shapes[1]),
            y[b:c].reshape(self._shapes[2]),
            y[c:].reshape(self._shapes[3]),
        )

    @staticmethod
    def pack(*parts: NDArray) -> NDArray:
        """The state vector of (R, rate of R, axes, rate of axes); inverse of :meth:`unpack`."""
        return np.concatenate([part.ravel() for part in parts])

    def generalized_forces(self, centers: NDArray, axes: NDArray) -> tuple[NDArray, NDArray]:
        """One call of the backend: the generalized forces (3.8) at (R, U) (no energy needed)."""
        self.force_evaluations += 1
        return self.bodies.generalized_forces(
            forces_only(self.forces, self.bodies.site_positions(centers, axes)), axes
        )

    def complete(self, y: NDArray, in_place: bool = False) -> NDArray:
        """Rebuild the non-dynamical axes (and their velocities) from the dynamical ones.

        A new state, or ``y`` itself completed if ``in_place``.
        """
        if not in_place:
            y = y.copy()
        _, _, axes, axes_second = self.unpack(y)
        corr.complete_axes(axes, self.bodies.n_axes, self._completion_velocity(axes_second), in_place=True)
        return y

    def _completion_velocity(self, axes_second: NDArray) -> NDArray | None:
        return axes_second

    @abstractmethod
    def from_velocities(
        self, centers: NDArray, center_velocities: NDArray, axes: NDArray, axes_velocity: NDArray
    ) -> NDArray:
        """The state vector of R (n, 3) nm, R-dot (n, 3) nm/ps, axes (n, 3, 3) and u-dot (n, 3, 3) 1/ps."""

    def from_rigid_state(
        self,
        centers: NDArray,
        center_velocities: NDArray,
        axes: NDArray,
        axes_velocity: NDArray,
        axes_momenta: NDArray | None = None,
    ) -> NDArray:
        """As :meth:`from_velocities`; a form whose state holds the axes' momenta takes ``axes_momenta`` if given."""
        return self.from_velocities(centers, center_velocities, axes, axes_velocity)

    @abstractmethod
    def velocities(self, y: NDArray) -> tuple[NDArray, NDArray]:
        """R-dot (n, 3) nm/ps and u-dot (n, 3, 3) 1/ps of the state ``y``."""

    @abstractmethod
    def derivative(self, y: NDArray) -> NDArray:
        """y' = f(y), a new array like ``y``; one force evaluation."""

    @abstractmethod
    def correct(
        self, y: NDArray, position_correction: PositionCorrection | None, gram: NDArray | None = None
    ) -> NDArray:
        """The section-4 correction of ``y`` (None: completion only); ``gram`` is u_i.u_j of ``y``'s axes if known."""

    def axes_momenta(self, y: NDArray) -> NDArray | None:
        """The axes' momenta p_k (n, 3, 3) dalton nm^2/ps if the state holds them (a copy), else None."""
        return None

    def form_energies(self, y: NDArray, potential: float) -> dict[str, float]:
        """Energies (kJ/mol) that only this form defines, given the potential energy; none by default."""
        return {}


class LagrangianForm(Form):
    """y = (R, R-dot, u, u-dot); eqs. (3.11)-(3.14) and m R-ddot = F_R."""

    name = "lagrangian"
    second_order = True

    def __init__(self, bodies: RigidBodySet, forces: ForceBackend):
        super().__init__(bodies, forces)
        self._coefficients = eq.multiplier_coefficients(bodies.lambdas, bodies.dynamical)
        n = bodies.n_bodies
        self.second_order_layout = SecondOrderLayout(((0, 3 * n), (6 * n, 15 * n)), ((3 * n, 6 * n), (15 * n, 24 * n)))

    def from_velocities(
        self, centers: NDArray, center_velocities: NDArray, axes: NDArray, axes_velocity: NDArray
    ) -> NDArray:
        return self.pack(centers, center_velocities, axes, axes_velocity)

    def velocities(self, y: NDArray) -> tuple[NDArray, NDArray]:
        _, center_velocities, _, axes_velocity = self.unpack(y)
        return center_velocities, axes_velocity

    def derivative(self, y: NDArray) -> NDArray:
        centers, center_velocities, axes, axes_velocity = self.unpack(y)
        center_forces, axis_forces = self.generalized_forces(centers, axes)
        b = self.bodies
        acceleration = eq.lagrangian_axes_acceleration(
            axes, axes_velocity, b.lambdas, axis_forces, b.dynamical, self._coefficients
        )
        return self.pack(center_velocities, center_forces / b.masses[:, None], axes_velocity, acceleration)

    def correct(
        self, y: NDArray, position_correction: PositionCorrection | None, gram: NDArray | None = None
    ) -> NDArray:
        if position_correction is None:
            return self.complete(y)
        centers, center_velocities, axes, axes_velocity = self.unpack(y)
        axes = position_correction(axes, self.pairs, gram)
        axes_velocity = corr.correct_axes_velocity(axes, axes_velocity, self.pairs)
        return self.complete(self.pack(centers, center_velocities, axes, axes_velocity), in_place=True)


class HamiltonianForm(Form):
    """y = (R, P, u, p); eqs. (3.17)-(3.21) with P = m R-dot."""

    name = "hamiltonian"

    def __init__(self, bodies: RigidBodySet, forces: ForceBackend):
        super().__init__(bodies, forces)
        self._weights = eq.pair_weights(bodies.lambdas, bodies.dynamical)  # lambdas only: computed once

    def from_velocities(
        self, centers: NDArray, center_velocities: NDArray, axes: NDArray, axes_velocity: NDArray
    ) -> NDArray:
        b = self.bodies
        momenta = eq.momenta_from_velocities(axes_velocity, b.lambdas)
        return self.pack(centers, center_velocities * b.masses[:, None], axes, momenta)

    def from_rigid_state(
        self,
        centers: NDArray,
        center_velocities: NDArray,
        axes: NDArray,
        axes_velocity: NDArray,
        axes_momenta: NDArray | None = None,
    ) -> NDArray:
        """As :meth:`from_velocities`, with the momenta p_k (n, 3, 3) taken as given unless None."""
        if axes_momenta is None:
            return self.from_velocities(centers, center_velocities, axes, axes_velocity)
        return self.pack(centers, center_velocities * self.bodies.masses[:, None], axes, axes_momenta)

    def _axes_velocity(self, axes: NDArray, momenta: NDArray) -> NDArray:
        b = self.bodies
        velocity, _ = eq.hamiltonian_rates(axes, momenta, b.lambdas, np.zeros_like(axes), b.dynamical, self._weights)
        return velocity

    def velocities(self, y: NDArray) -> tuple[NDArray, NDArray]:
        _, momentum, axes, momenta = self.unpack(y)
        _, velocity = corr.complete_axes(axes, self.bodies.n_axes, self._axes_velocity(axes, momenta))
        if velocity is None:  # complete_axes returns the velocity it is given
            raise RuntimeError("axis velocities were lost in the completion")
        return momentum / self.bodies.masses[:, None], velocity

    def derivative(self, y: NDArray) -> NDArray:
        centers, momentum, axes, momenta = self.unpack(y)
        center_forces, axis_forces = self.generalized_forces(centers, axes)
        b = self.bodies
        axes_velocity, momenta_rate = eq.hamiltonian_rates(
            axes, momenta, b.lambdas, axis_forces, b.dynamical, self._weights
        )
        return self.pack(momentum / b.masses[:, None], center_forces, axes_velocity, momenta_rate)

    def _completion_velocity(self, axes_second: NDArray) -> NDArray | None:
        return None  # momenta of non-dynamical axes stay zero

    def correct(
        self, y: NDArray, position_correction: PositionCorrection | None, gram: NDArray | None = None
    ) -> NDArray:
        # Velocities from (3.21b) are tangent to the constraints by construction, so
        # (4.3)-(4.4) has no counterpart here; the momenta are kept as they are.
        if position_correction is not None:
            centers, momentum, axes, momenta = self.unpack(y)
            corrected = self.pack(centers, momentum, position_correction(axes, self.pairs, gram), momenta)
            return self.complete(corrected, in_place=True)
        return self.complete(y)

    def axes_momenta(self, y: NDArray) -> NDArray:
        """The axes' momenta p_k (n, 3, 3) dalton nm^2/ps of the state ``y`` (a copy)."""
        return self.unpack(y)[3].copy()

    def form_energies(self, y: NDArray, potential: float) -> dict[str, float]:
        """``"hamiltonian"``: H* = T(P, p) + V with the rotational part (3.20), conserved by these equations."""
        return {"hamiltonian": self.hamiltonian_kinetic(y) + potential}

    def hamiltonian_kinetic(self, y: NDArray) -> float:
        """Kinetic energy of the Hamiltonian (kJ/mol) from the momenta P and p_k of ``y``."""
        _, momentum, axes, momenta = self.unpack(y)
        b = self.bodies
        translational = 0.5 * np.sum(momentum**2 / b.masses[:, None])
        return float(translational + eq.hamiltonian_kinetic_energy(axes, momenta, b.lambdas, b.dynamical).sum())


#: Forms of the equations of motion by name.
FORMS: dict[str, type[Form]] = {"lagrangian": LagrangianForm, "hamiltonian": HamiltonianForm}


def scheme_options(method: str, form: str, method_options: dict[str, Any] | None) -> dict[str, Any]:
    """The scheme's options with the predictor-corrector variant resolved for ``form``.

    Gear's scheme needs y = (q, v): it is the default of the Lagrangian form; the Hamiltonian
    form's (R, P, u, p) takes the Adams variant.
    """
    options = dict(method_options or {})
    if method == "splitting" and not FORMS[form].second_order:
        raise ValueError(
            f"the splitting scheme integrates the Lagrangian state (R, R-dot, u, u-dot) with its own angular "
            f"momenta, not the {form} form: use form='lagrangian' (or method='paper' for the {form} form)"
        )
    if method == "paper":
        second_order = FORMS[form].second_order
        options.setdefault("variant", "gear" if second_order else "adams")
        if options["variant"] == "gear" and not second_order:
            raise ValueError(
                f"the Gear predictor-corrector integrates second-order equations and the {form} form is "
                "first-order: use form='lagrangian' or method_options={'variant': 'adams'}"
            )
    return options
