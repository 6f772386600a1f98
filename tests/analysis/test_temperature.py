"""Configurational temperature of rigid molecules, eqs. (2)-(5) of :mod:`omm_axes.analysis.temperature`.

The test potential anchors every site to a fixed point with a spring proportional to its mass,
U = (kappa / 2) sum_i m_i |r_i - a_i|^2 with a_i = A_b + d_i^0. With centre R_b and arms
d_i = Q_b d_i^0 (sum_i m_i d_i = 0) it separates into
U = (kappa / 2) sum_b M_b |R_b - A_b|^2 + kappa sum_b sum_i m_i (|d_i^0|^2 - d_i^0 . Q_b d_i^0), so

* nabla_R^2 U = 3 kappa sum_b M_b, exactly, at every configuration;
* sum_a J_a^2 (v . Q w) = v . (sum_a E_a^2) Q w = -2 v . Q w (E_a the generators, sum_a E_a^2 = -2 I),
  so sum_ba J_ba^2 U = 2 kappa sum_i m_i d_i^0 . d_i;
* the canonical density factorizes: R_b Gaussian of variance kT / (kappa M_b) per component, and
  Q_b with density exp(beta kappa tr(Q_b S_b)) on SO(3) (S_b = sum_i m_i d_i^0 d_i^0^T), which the
  test samples by Metropolis, independently of any integrator.
"""

from __future__ import annotations

import math

import mdtraj as md
import numpy as np
import pytest

from omm_axes.analysis import compute_configurational_temperature, configurational_temperatures
from omm_axes.units import BOLTZMANN

MASSES = np.array([15.9994, 1.008, 1.008])
GEOMETRY = np.array([[0.0, 0.0, 0.0], [0.09572, 0.0, 0.0], [-0.024, 0.0927, 0.0]])
ARMS0 = GEOMETRY - MASSES @ GEOMETRY / MASSES.sum()
N_MOL = 12
TEMPERATURE = 300.0
KT = BOLTZMANN * TEMPERATURE


def _topology(n: int) -> md.Topology:
    topology = md.Topology()
    chain = topology.add_chain()
    for _ in range(n):
        residue = topology.add_residue("HOH", chain)
        topology.add_atom("O", md.element.oxygen, residue)
        topology.add_atom("H1", md.element.hydrogen, residue)
        topology.add_atom("H2", md.element.hydrogen, residue)
    return topology


def _rotation(vector):
    angle = np.linalg.norm(vector)
    if angle == 0:
        return np.eye(3)
    k = np.cross(np.eye(3), vector / angle)
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


ANCHOR_CENTERS = np.random.default_rng(0).uniform(0, 3, (N_MOL, 3))
ANCHORS = (ANCHOR_CENTERS[:, None, :] + ARMS0[None]).reshape(-1, 3)


def _anchored_forces(kappa):
    weights = kappa * np.tile(MASSES, N_MOL)[:, None]
    return lambda positions: -weights * (positions - ANCHORS)


def _frames(centers, rotations):
    """(F, n_atoms, 3) positions of molecules at ``centers`` (F, n, 3) with ``rotations`` (F, n, 3, 3)."""
    arms = np.einsum("fnij,sj->fnsi", rotations, ARMS0)
    return (centers[:, :, None, :] + arms).reshape(len(centers), -1, 3)


def test_translational_laplacian_is_exact_and_rotational_one_is_unbiased_for_a_harmonic_well():
    kappa = 2.0e4
    rng = np.random.default_rng(1)
    centers = ANCHOR_CENTERS + rng.normal(scale=0.02, size=(N_MOL, 3))
    rotations = np.array([_rotation(rng.normal(scale=0.7, size=3)) for _ in range(N_MOL)])
    traj = md.Trajectory(_frames(centers[None], rotations[None]), _topology(N_MOL))
    forces = _anchored_forces(kappa)
    arms = np.einsum("nij,sj->nsi", rotations, ARMS0)
    exact_rotational = 2.0 * kappa * float(np.einsum("s,si,nsi->", MASSES, ARMS0, arms))
    exact_force = (kappa * MASSES.sum()) ** 2 * float(((centers - ANCHOR_CENTERS) ** 2).sum())
    estimates = []
    for seed in range(200):
        terms = compute_configurational_temperature(traj, forces, masses=MASSES, seed=seed)
        # (4) is exact for a quadratic U whatever the signs: z^T (kappa M I) z = 3 kappa M.
        assert terms["laplacian_translational"][0] == pytest.approx(3 * kappa * MASSES.sum() * N_MOL, rel=1e-7)
        estimates.append(terms["laplacian_rotational"][0])
    assert terms["force_squared"][0] == pytest.approx(exact_force, rel=1e-6)
    # (5) is random through the off-diagonal second derivatives; its mean over 200 probes is within
    # 5 standard errors (from their own spread) of the exact trace, and the spread is not zero.
    estimates = np.array(estimates)
    error = estimates.std(ddof=1) / math.sqrt(estimates.size)
    assert error > 0
    assert abs(estimates.mean() - exact_rotational) < 5 * error + 1e-6 * abs(exact_rotational)


def _metropolis_rotations(beta_kappa, n_frames, rng):
    """Orientations with density exp(beta kappa tr(Q S)) per molecule, by Metropolis on SO(3), thinned."""
    scatter = np.einsum("s,si,sj->ij", MASSES, ARMS0, ARMS0)
    current = np.tile(np.eye(3), (N_MOL, 1, 1))
    energy = np.einsum("nij,ji->n", current, scatter)
    frames = []
    for sweep in range(n_frames * 10 + 200):
        proposal = np.array([_rotation(v) for v in rng.normal(scale=0.4, size=(N_MOL, 3))]) @ current
        new = np.einsum("nij,ji->n", proposal, scatter)
        # The proposal (left multiplication by a rotation of isotropic Gaussian vector) is symmetric.
        accept = np.log(rng.random(N_MOL)) < beta_kappa * (new - energy)
        current[accept], energy[accept] = proposal[accept], new[accept]
        if sweep >= 200 and sweep % 10 == 0:
            frames.append(current.copy())
    return np.array(frames)


def test_configurational_temperature_of_canonical_samples_is_the_temperature():
    # kT / (kappa I) ~ 0.1 rad^2: a well with visibly anharmonic orientations. 600 frames of 12
    # molecules; the error of each ratio from 10 blocks of frames (ratio of block sums, delta method
    # neglected: block means of both parts move together); bound 4 block errors.
    kappa = 2.0e4
    rng = np.random.default_rng(7)
    n_frames = 600
    rotations = _metropolis_rotations(kappa / KT, n_frames, rng)
    spread = np.sqrt(KT / (kappa * MASSES.sum()))
    centers = ANCHOR_CENTERS + rng.normal(scale=spread, size=(n_frames, N_MOL, 3))
    traj = md.Trajectory(_frames(centers, rotations), _topology(N_MOL))
    terms = compute_configurational_temperature(traj, _anchored_forces(kappa), masses=MASSES, seed=3)
    temperatures = configurational_temperatures(terms)
    blocks = [
        configurational_temperatures({name: values[chunk] for name, values in terms.items()})
        for chunk in np.array_split(np.arange(n_frames), 10)
    ]
    for part in ("translational", "rotational"):
        values = np.array([block[part] for block in blocks])
        error = values.std(ddof=1) / math.sqrt(len(values))
        assert abs(temperatures[part] - TEMPERATURE) < 4 * error, (part, temperatures[part], error)
        assert error < 0.03 * TEMPERATURE
    # At twice the stiffness the same frames read twice the temperature: the estimator sees the potential.
    stiff_terms = compute_configurational_temperature(traj, _anchored_forces(2 * kappa), masses=MASSES, seed=3)
    stiff = configurational_temperatures(stiff_terms)
    assert stiff["rotational"] == pytest.approx(2 * temperatures["rotational"], rel=1e-6)
    assert stiff["translational"] == pytest.approx(2 * temperatures["translational"], rel=1e-9)
