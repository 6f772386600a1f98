"""Thermostats for rigid bodies on the symplectic splitting of :mod:`omm_axes.core.splitting`.

Both thermostats are one stochastic factor O(h) placed in the middle of the splitting
("BAOAB", Leimkuhler & Matthews 2013): with B the kick by the forces, A the free flow
(translation and the free-rotor composition) and O the thermostat, one step is

    B(h/2) A(h/2) O(h) A(h/2) B(h/2),                                          (1)

one force evaluation per step (the second B uses the forces at the new positions, which the
next step reuses). With O the identity, (1) is the NVE splitting with the free-rotor
composition taken twice at h/2. The momenta worth reporting are not those of the step boundary
but the half-step ones between A O A and the next kick (:mod:`omm_axes.core.schemes.thermostatted`).

Canonical measure
-----------------
In the variables of the splitting (R, P, U, L), with L_k = u_k.L the body-frame spin angular
momentum, the phase-space volume is dR dP dU dL with dU the Haar measure on the rotations:
the map from (U, L) to the canonical variables of any parametrisation of the rotations
(quaternions and their conjugate momenta in Davidchack, Ouldridge & Tretyakov 2015, sec. II;
Euler angles) has a Jacobian that depends on U alone and cancels against the Haar density
(Miller et al. 2002, sec. II). The canonical density is therefore

    rho(R, P, U, L) ~ exp(-beta V(R, U)) prod_b exp(-beta |P_b|^2 / (2 m_b))
                      prod_b prod_{I_bk > 0} exp(-beta L_bk^2 / (2 I_bk)),      (2)

with beta = 1 / kT: at fixed (R, U) the P_bj and the L_bk are independent Gaussians of
variances m_b kT and I_bk kT. A linear body has I_1 = 0 and no L_1; a free particle has no L.

Langevin (O as an Ornstein-Uhlenbeck flow)
------------------------------------------
Langevin dynamics for rigid bodies (Davidchack, Ouldridge & Tretyakov 2015, sec. II,
and 2017) add to Hamilton's equations a friction and a noise on the translational momenta and on
the angular momenta in the body frame. In the variables of (2) the added terms, at fixed
(R, U), are

    dP_bj = -gamma P_bj dt + sqrt(2 gamma m_b kT) dW,                           (3)
    dL_bk = -gamma_r L_bk dt + sqrt(2 gamma_r I_bk kT) dW     (I_bk > 0),        (4)

with gamma the translational and gamma_r the rotational friction rate (1/ps). Written as a
friction on the angular velocity, -gamma_r L_bk = -(gamma_r I_bk) omega_bk: a friction tensor
diagonal in the principal frame with coefficients gamma_r I_bk, as in the body-frame form of
those equations. Each component is an Ornstein-Uhlenbeck process; its exact flow for a time h is

    P <- c P + sqrt((1 - c^2) m kT) xi,      c = exp(-gamma h),                 (5)
    L_k <- c_r L_k + sqrt((1 - c_r^2) I_k kT) xi_k,   c_r = exp(-gamma_r h),     (6)

xi independent standard normal draws. (5)-(6) map the Gaussians of (2) onto themselves at
every (R, U) and for every h, so O preserves (2) exactly; B and A are exact Hamiltonian flows
(or, for the free-rotor composition, a symplectic approximation of one) and preserve the
phase-space volume, so (1) samples (2) up to the O(h^2) error of the splitting, with the
configurational averages of BAOAB's superconvergent type (Leimkuhler & Matthews 2013;
2015, ch. 7). Free bodies (V = 0) with exact A flows sample the kinetic part of
(2) exactly: translations are exact, and the free-rotor composition keeps T within O(h^2).

Stochastic velocity rescaling (O as a global Langevin flow on the kinetic energy)
---------------------------------------------------------------------------------
Bussi, Donadio & Parrinello (2007) replace O by a move of the total kinetic energy
K = sum_b |P_b|^2 / (2 m_b) + sum_bk L_bk^2 / (2 I_bk), which under (2) has the gamma
density of N_f / 2 and scale kT (N_f the degrees of freedom), along the stochastic
differential equation (their eq. (7))

    dK = (K_bar - K) dt / tau + 2 sqrt(K K_bar / (N_f tau)) dW,   K_bar = N_f kT / 2.   (7)

Its exact solution over h (their appendix) is

    K' = c K + (1 - c) K_bar (R_1^2 + S) / N_f + 2 R_1 sqrt(c (1 - c) K K_bar / N_f),   (8)

c = exp(-h / tau), R_1 a standard normal draw and S a chi-square draw of N_f - 1 degrees of
freedom. All P_b and L_b are multiplied by alpha = sqrt(K' / K), which leaves the direction of
the momenta, the zero total momentum of a system without drift and the zero L_1 of linear
bodies unchanged. Because (8) is the exact propagator of (7), O leaves the gamma density of K
invariant, and with it (2), whose conditional density on the sphere of fixed K is uniform in
the mass metric.

Randomness
----------
The draws of a step come from a counter-based generator, NumPy's Philox keyed by the seed with
the step number in its counter (:func:`step_generator`): the same seed gives the same run, and
a run that is stopped and restored at step n draws the same numbers as one that went on,
without any generator state to store.

References
----------
R. L. Davidchack, T. E. Ouldridge and M. V. Tretyakov, J. Chem. Phys. 142, 144114 (2015);
J. Chem. Phys. 147, 224103 (2017).
B. Leimkuhler and C. Matthews, Appl. Math. Res. Express 2013, 34 (2013); Molecular Dynamics
(Springer, 2015).
G. Bussi, D. Donadio and M. Parrinello, J. Chem. Phys. 126, 014101 (2007).
T. F. Miller III et al., J. Chem. Phys. 116, 8649 (2002).
J. K. Salmon, M. A. Moraes, R. O. Dror and D. E. Shaw, SC11 (2011) (counter-based generators).
"""

from __future__ import annotations

import math
import secrets
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from omm_axes.core import splitting as sp
from omm_axes.core.rigidbody import RigidBodySet
from omm_axes.units import BOLTZMANN

__all__ = [
    "CSVRThermostat",
    "LangevinThermostat",
    "Thermostat",
    "canonical_kinetic_draw",
    "choose_seed",
    "ornstein_uhlenbeck",
    "rescaled_kinetic_energy",
    "step_generator",
    "thermostatted_step",
]

_KEY_MASK = (1 << 64) - 1


def choose_seed() -> int:
    """A random seed in [1, 2^31 - 1] (exact in a double, like OpenMM's int seeds); what seed 0 means."""
    return 1 + secrets.randbelow(2**31 - 1)


def step_generator(seed: int, step: int) -> np.random.Generator:
    """The generator of step ``step``: Philox keyed by ``seed``, the step in the second counter word.

    The first counter word is the one Philox advances while drawing, so the draws of one step
    (up to 2^64 blocks) never reach those of the next.
    """
    if step < 0:
        raise ValueError(f"the step number must be non-negative, got {step}")
    return np.random.Generator(np.random.Philox(key=int(seed) & _KEY_MASK, counter=[0, int(step), 0, 0]))


def ornstein_uhlenbeck(
    center_momenta: NDArray,
    body_angular_momenta: NDArray,
    bodies: RigidBodySet,
    duration: float,
    temperature: float,
    friction: float,
    rotational_friction: float,
    generator: np.random.Generator,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Exact Ornstein-Uhlenbeck flow (5)-(6) of P and of the body-frame L_k for a time ``duration``.

    Parameters
    ----------
    center_momenta, body_angular_momenta : ndarray, shape=(n_bodies, 3)
        P (dalton nm/ps) and L_k (dalton nm^2/ps).
    bodies : RigidBodySet
    duration : float
        h (ps), non-negative.
    temperature : float
        T (K).
    friction, rotational_friction : float
        gamma and gamma_r (1/ps), non-negative.
    generator : numpy.random.Generator
        Two (n_bodies, 3) arrays of standard normal draws are taken, translation first, always
        the same number whatever the body kinds (the components with I_k = 0 stay zero).

    Returns
    -------
    center_momenta, body_angular_momenta
        New arrays.
    """
    kt = BOLTZMANN * temperature
    translational = generator.standard_normal(center_momenta.shape)
    rotational = generator.standard_normal(body_angular_momenta.shape)
    c = math.exp(-friction * duration)
    # 1 - c^2 by expm1, exact to the last bit for small gamma h.
    spread = math.sqrt(-math.expm1(-2.0 * friction * duration) * kt)
    momenta = c * center_momenta + spread * np.sqrt(bodies.masses)[:, None] * translational
    inertia = bodies.moments_of_inertia
    c_r = math.exp(-rotational_friction * duration)
    spread_r = math.sqrt(-math.expm1(-2.0 * rotational_friction * duration) * kt)
    angular = np.where(inertia > 0, c_r * body_angular_momenta + spread_r * np.sqrt(inertia) * rotational, 0.0)
    return momenta, angular


def rescaled_kinetic_energy(
    kinetic: float, target: float, degrees_of_freedom: int, decay: float, generator: np.random.Generator
) -> float:
    """K' of (8): the exact step of Bussi's kinetic-energy process (7).

    Parameters
    ----------
    kinetic : float
        K (kJ/mol), positive.
    target : float
        K_bar = N_f kT / 2 (kJ/mol).
    degrees_of_freedom : int
        N_f >= 1.
    decay : float
        c = exp(-h / tau) in [0, 1].
    generator : numpy.random.Generator
        One standard normal draw R_1, then one chi-square draw of N_f - 1 degrees of freedom
        (twice a gamma draw of shape (N_f - 1) / 2; none for N_f = 1).
    """
    first = generator.standard_normal()
    rest = 2.0 * generator.standard_gamma(0.5 * (degrees_of_freedom - 1)) if degrees_of_freedom > 1 else 0.0
    per_dof = target / degrees_of_freedom
    return float(
        decay * kinetic
        + (1.0 - decay) * per_dof * (first * first + rest)
        + 2.0 * first * math.sqrt(decay * (1.0 - decay) * kinetic * per_dof)
    )


def canonical_kinetic_draw(temperature: float, degrees_of_freedom: int, generator: np.random.Generator) -> float:
    """A draw of the canonical kinetic energy, gamma of shape N_f / 2 and scale kT (kJ/mol)."""
    return float(BOLTZMANN * temperature * generator.standard_gamma(0.5 * degrees_of_freedom))


class Thermostat(Protocol):
    """The middle factor O(h) of (1): momenta in, momenta out, its draws from the step's generator."""

    def apply(
        self,
        center_momenta: NDArray,
        body_angular_momenta: NDArray,
        bodies: RigidBodySet,
        duration: float,
        step: int,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(P, L_k) after O for a time ``duration`` (ps) in step number ``step``."""
        ...


def _checked_seed(seed: int) -> int:
    seed = int(seed)
    return choose_seed() if seed == 0 else seed


def _non_negative(value: float, name: str, unit: str) -> float:
    value = float(value)
    if not (value >= 0 and math.isfinite(value)):
        raise ValueError(f"{name} must be a finite non-negative number ({unit}), got {value}")
    return value


@dataclass
class LangevinThermostat:
    """Langevin O step (5)-(6): friction and noise on P and on the body-frame L_k.

    Attributes
    ----------
    temperature : float
        T (K).
    friction : float
        Translational friction gamma (1/ps).
    rotational_friction : float or None
        gamma_r (1/ps); None takes ``friction``.
    seed : int
        Key of the step generators; 0 picks a random one at construction (kept in ``seed``).
    """

    temperature: float
    friction: float
    rotational_friction: float | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        self.seed = _checked_seed(self.seed)
        self.temperature = _non_negative(self.temperature, "temperature", "K")
        self.friction = _non_negative(self.friction, "friction", "1/ps")
        if self.rotational_friction is not None:
            self.rotational_friction = _non_negative(self.rotational_friction, "rotational_friction", "1/ps")

    @property
    def rotational_rate(self) -> float:
        """gamma_r (1/ps), ``friction`` unless set."""
        return self.friction if self.rotational_friction is None else self.rotational_friction

    def apply(
        self,
        center_momenta: NDArray,
        body_angular_momenta: NDArray,
        bodies: RigidBodySet,
        duration: float,
        step: int,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(5)-(6) with the draws of ``step_generator(seed, step)``."""
        return ornstein_uhlenbeck(
            center_momenta,
            body_angular_momenta,
            bodies,
            duration,
            self.temperature,
            self.friction,
            self.rotational_rate,
            step_generator(self.seed, step),
        )


@dataclass
class CSVRThermostat:
    """Bussi-Donadio-Parrinello stochastic velocity rescaling (8) of all P and L_k together.

    Attributes
    ----------
    temperature : float
        T (K).
    relaxation_time : float
        tau (ps), positive.
    seed : int
        Key of the step generators; 0 picks a random one at construction.
    degrees_of_freedom : int or None
        N_f; None takes the bodies' own count (6 per non-linear body, 5 per linear one, 3 per
        free particle), which the OpenMM adapter lowers by 3 where momentum is removed.
    """

    temperature: float
    relaxation_time: float
    seed: int = 0
    degrees_of_freedom: int | None = None

    def __post_init__(self) -> None:
        self.seed = _checked_seed(self.seed)
        self.temperature = _non_negative(self.temperature, "temperature", "K")
        self.relaxation_time = float(self.relaxation_time)
        if not self.relaxation_time > 0:
            raise ValueError(f"relaxation_time must be positive (ps), got {self.relaxation_time}")

    def apply(
        self,
        center_momenta: NDArray,
        body_angular_momenta: NDArray,
        bodies: RigidBodySet,
        duration: float,
        step: int,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Both momenta scaled by sqrt(K' / K) with K' from (8); a system at rest is left at rest."""
        dof = bodies.degrees_of_freedom if self.degrees_of_freedom is None else int(self.degrees_of_freedom)
        if dof < 1:
            raise ValueError(f"stochastic velocity rescaling needs at least one degree of freedom, got {dof}")
        inertia = bodies.moments_of_inertia
        squares = body_angular_momenta**2
        rotational = np.divide(squares, 2.0 * inertia, out=np.zeros_like(squares), where=inertia > 0).sum()
        kinetic = float(0.5 * (center_momenta**2).sum(axis=1) @ (1.0 / bodies.masses) + rotational)
        if kinetic <= 0:
            return center_momenta.copy(), body_angular_momenta.copy()
        target = 0.5 * dof * BOLTZMANN * self.temperature
        decay = math.exp(-duration / self.relaxation_time)
        new = rescaled_kinetic_energy(kinetic, target, dof, decay, step_generator(self.seed, step))
        alpha = math.sqrt(max(new, 0.0) / kinetic)
        return alpha * center_momenta, alpha * body_angular_momenta


def thermostatted_step(
    state: sp.SplittingState,
    generalized_forces: sp.GeneralizedForces,
    bodies: RigidBodySet,
    timestep: float,
    thermostat: Thermostat,
    step: int,
    sequence: Sequence[tuple[int, float]] = sp.ROTOR_SEQUENCE,
    rotation: Callable[..., tuple[NDArray, NDArray]] | None = None,
) -> sp.SplittingState:
    """One step (1), B(h/2) A(h/2) O(h) A(h/2) B(h/2); one call of ``generalized_forces``.

    Parameters
    ----------
    state : SplittingState
        State at time t with the forces at its positions.
    generalized_forces : callable
        (centers (n, 3) nm, axes (n, 3, 3)) -> (F_R kJ/mol/nm, F_k kJ/mol).
    bodies : RigidBodySet
    timestep : float
        h (ps), positive.
    thermostat : Thermostat
        The O factor.
    step : int
        Step number, the counter of the step's random draws.
    sequence : sequence of (axis, fraction)
        Free-rotor composition of each A(h/2).
    rotation : callable, optional
        ``(axes, angular, bodies, duration) -> (axes, angular)``, the free-rotor flow of each A(h/2) in place
        of the composition (e.g. the exact flow of :mod:`omm_axes.core.rotor`); ``sequence`` is then unused.

    Returns
    -------
    SplittingState
        State at t + h with the forces there.
    """
    half = 0.5 * timestep
    momenta, angular = sp.kick(
        state.center_momenta,
        state.body_angular_momenta,
        state.axes,
        state.center_forces,
        state.axis_forces,
        bodies,
        half,
    )
    centers = sp.translate(state.centers, momenta, bodies.masses, half)
    if rotation is None:

        def rotation(axes, angular, bodies, duration):
            return sp.rotor_flow(axes, angular, bodies, duration, sequence)

    axes, angular = rotation(state.axes, angular, bodies, half)
    momenta, angular = thermostat.apply(momenta, angular, bodies, timestep, step)
    centers = sp.translate(centers, momenta, bodies.masses, half)
    axes, angular = rotation(axes, angular, bodies, half)
    center_forces, axis_forces = generalized_forces(centers, axes)
    momenta, angular = sp.kick(momenta, angular, axes, center_forces, axis_forces, bodies, half)
    return sp.SplittingState(centers, momenta, axes, angular, center_forces, axis_forces)
