"""Configurational temperature of rigid molecules from forces and torques.

Derivation. For any smooth vector field B on the configuration space of a canonical system,
integration by parts against exp(-beta U) with the invariant volume gives

    < B . grad U > = kT < div B >.                                                   (1)

Rigid molecules live on R^3 x SO(3) per molecule with the volume dR dU (Lebesgue times Haar; the
canonical density of :mod:`omm_axes.core.thermostats`, eq. (2), has exactly this configurational
part). Two choices of B give two exact estimators:

* B = grad_R U (translations of every centre): B . grad U = sum_b |F_b|^2 with F_b the total force
  on molecule b, div B = sum_b nabla_R_b^2 U, so

      kT_trans = < sum_b |F_b|^2 > / < sum_b nabla_R_b^2 U >,                          (2)

  the classic configurational temperature (Rugh 1997; Butler, Ayton, Jepps & Evans 1998) in the
  centres alone.
* B = sum_b sum_a (J_ba U) J_ba, with J_ba the rotation of molecule b about the space axis e_a
  through its centre of mass (an infinitesimal generator of SO(3), divergence-free for the Haar
  volume, which is invariant under rotations): J_ba U = -tau_ba, the torque, and
  div B = sum_ba J_ba J_ba U, the Laplace-Beltrami operator of SO(3) acting on U, so

      kT_rot = < sum_b |tau_b|^2 > / < sum_ba J_ba^2 U >.                               (3)

Both hold for any potential, any molecule shape and with massless sites (the torque is that of all
sites' forces), in every frame distribution that is canonical in the configurations; a trajectory
whose configurations are not (a step too large, a thermostat out of equilibrium) gives other values,
which is what makes (2)-(3) an independent check of a kinetic temperature.

Estimating the Laplacians. The forces of OpenMM (or any force field) give grad U but not its second
derivatives, so the traces are estimated from forces at displaced configurations with random
probes (Hutchinson's trace estimator): with z_b, w_b in {-1, +1}^3 independent random signs, every
molecule is moved at once, its centre by epsilon z_b and its orientation by the rotation of vector
phi w_b about its centre; then for central differences

    -sum_b z_b . (F_b(+) - F_b(-)) / (2 epsilon)  ->  sum_b nabla_R_b^2 U,              (4)
    -sum_b w_b . (tau_b(+) - tau_b(-)) / (2 phi)  ->  sum_ba J_ba^2 U,                  (5)

whose expectations over the signs are exactly the traces (the mixed and cross-molecule terms have
zero mean since E[z_i z_j] = delta_ij; along the curve exp(s W) the derivative of tau is W acting on
it, so (5) needs no commutator correction), with an O(epsilon^2, phi^2) truncation error. Each
probe costs two force evaluations per frame, beside the one at the frame itself.

Limits. (4)-(5) are unbiased for the traces but noisy: their variance comes from the off-diagonal
second derivatives (pairs of nearby molecules), so the frame averages need many frames (or several
``probes``). Ratios of means, not means of ratios, are the estimators (2)-(3)
(:func:`configurational_temperatures`). The finite differences need forces smooth on the scale of
the displacement and precise to well below ``epsilon`` times the curvature: OpenMM's Reference or
a double-precision platform (single-precision forces of a few hundred kJ/mol/nm carry errors of
~1e-4 of them, which at epsilon = 1e-4 nm are far from negligible). Cutoffs with a discontinuous
force (no switching) add delta-function contributions to the Laplacian that finite differences
miss or hit at random. Only configurations are used: the temperature is that of the sampled
configurations, whatever the velocities.

References
----------
H. H. Rugh, Phys. Rev. Lett. 78, 772 (1997).
B. D. Butler, G. Ayton, O. G. Jepps and D. J. Evans, J. Chem. Phys. 109, 6519 (1998).
A. Chialvo, J. Phys. A 34, 4633 (2001) (rigid molecules).
M. F. Hutchinson, Commun. Stat. Simul. Comput. 18, 1059 (1989).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import mdtraj as md
import numpy as np
from numpy.typing import ArrayLike, NDArray

from omm_axes.analysis._layout import _check_frames, _molecule_layout, _molecule_sum, _site_masses, _whole_positions
from omm_axes.units import BOLTZMANN, to_md

__all__ = ["compute_configurational_temperature", "configurational_temperatures"]

SiteForces = Callable[[NDArray[np.float64]], NDArray[np.float64]]


def _rotations(vectors: NDArray) -> NDArray[np.float64]:
    """Rodrigues' rotation matrices of rotation vectors (n, 3) (rad), shape (n, 3, 3)."""
    angle = np.linalg.norm(vectors, axis=1)
    axis = np.divide(vectors, angle[:, None], out=np.zeros_like(vectors), where=angle[:, None] > 0)
    k = np.zeros((len(vectors), 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -axis[:, 2], axis[:, 1], -axis[:, 0]
    k -= k.transpose(0, 2, 1)
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * k + (1.0 - c) * k @ k


def compute_configurational_temperature(
    traj: md.Trajectory,
    forces: SiteForces | Any,
    *,
    molecules: Sequence[ArrayLike] | None = None,
    masses: Any = None,
    displacement: Any = 1e-4,
    angle: float = 1e-3,
    probes: int = 1,
    seed: int = 0,
) -> dict[str, NDArray[np.float64]]:
    """Per-frame terms of the configurational temperatures (2)-(3) of rigid molecules.

    Parameters
    ----------
    traj : mdtraj.Trajectory
        Frames (nm); molecules are made whole across the box before they are moved.
    forces : callable or object with ``compute_forces``
        Site positions (n_atoms, 3) nm in the trajectory's atom order -> forces (n_atoms, 3)
        kJ/mol/nm, e.g. ``OpenMMForces(None, context=context).compute_forces`` of
        :mod:`omm_axes.openmm.forces` (its virtual sites' rows are zero, their forces being on their
        parents). For a periodic system the caller keeps the box of the force field equal to the
        frames' (constant-volume trajectories).
    molecules, masses
        As in :mod:`omm_axes.analysis`: the rigid molecules (default: residues) and site masses
        (default: element masses; zero for massless sites, which move with their molecule).
    displacement : float or Quantity
        epsilon of (4) (nm).
    angle : float
        phi of (5) (rad).
    probes : int
        Random sign probes per frame (each two force evaluations); the terms are their mean.
    seed : int
        Seed of the probes' signs (NumPy's PCG64).

    Returns
    -------
    dict of ndarray, each shape=(n_frames,), dtype=float64
        ``force_squared``: sum_b |F_b|^2 ((kJ/mol/nm)^2); ``laplacian_translational``: (4)
        (kJ/mol/nm^2); ``torque_squared``: sum_b |tau_b|^2 ((kJ/mol)^2);
        ``laplacian_rotational``: (5) (kJ/mol per rad^2).
    """
    _check_frames(traj)
    epsilon = to_md(displacement, "length", "displacement")
    phi = float(angle)
    if not (epsilon > 0 and phi > 0 and int(probes) >= 1):
        raise ValueError(f"displacement and angle must be positive and probes >= 1, got {epsilon}, {phi}, {probes}")
    evaluate: SiteForces = forces.compute_forces if hasattr(forces, "compute_forces") else forces
    layout = _molecule_layout(traj, molecules)
    site_masses = _site_masses(traj, layout, masses)
    molecule_masses = np.add.reduceat(site_masses, layout.site_start)
    rng = np.random.Generator(np.random.PCG64(seed))
    n = layout.n_molecules
    atoms = np.empty((traj.n_atoms, 3))
    base = np.asarray(traj.xyz, dtype=np.float64)

    def generalized(sites: NDArray, centers: NDArray) -> tuple[NDArray, NDArray]:
        atoms[...] = frame_atoms
        atoms[layout.order] = sites
        site_forces = np.asarray(evaluate(atoms), dtype=np.float64)[layout.order]
        arms = sites - centers[layout.site_molecule]
        total = _molecule_sum(site_forces[None], layout)[0]
        torque = _molecule_sum(np.cross(arms, site_forces)[None], layout)[0]
        return total, torque

    names = ("force_squared", "laplacian_translational", "torque_squared", "laplacian_rotational")
    result = {name: np.empty(traj.n_frames) for name in names}
    for frame in range(traj.n_frames):
        frame_atoms = base[frame]
        sites = _whole_positions(traj, layout, slice(frame, frame + 1))[0]
        centers = _molecule_sum((site_masses[:, None] * sites)[None], layout)[0] / molecule_masses[:, None]
        force, torque = generalized(sites, centers)
        result["force_squared"][frame] = float((force**2).sum())
        result["torque_squared"][frame] = float((torque**2).sum())
        translational = rotational = 0.0
        arms = sites - centers[layout.site_molecule]
        for _ in range(int(probes)):
            z = rng.choice([-1.0, 1.0], size=(n, 3))
            w = rng.choice([-1.0, 1.0], size=(n, 3))
            differences = []
            for sign in (1.0, -1.0):
                turned = np.einsum("sij,sj->si", _rotations(sign * phi * w)[layout.site_molecule], arms)
                moved_centers = centers + sign * epsilon * z
                differences.append(generalized(moved_centers[layout.site_molecule] + turned, moved_centers))
            (force_plus, torque_plus), (force_minus, torque_minus) = differences
            translational -= float((z * (force_plus - force_minus)).sum()) / (2.0 * epsilon)
            rotational -= float((w * (torque_plus - torque_minus)).sum()) / (2.0 * phi)
        result["laplacian_translational"][frame] = translational / int(probes)
        result["laplacian_rotational"][frame] = rotational / int(probes)
    return result


def configurational_temperatures(terms: dict[str, NDArray]) -> dict[str, float]:
    """T_trans (2) and T_rot (3) (K) as ratios of the frame means of :func:`compute_configurational_temperature`."""
    translational = np.mean(terms["force_squared"]) / (BOLTZMANN * np.mean(terms["laplacian_translational"]))
    rotational = np.mean(terms["torque_squared"]) / (BOLTZMANN * np.mean(terms["laplacian_rotational"]))
    return {"translational": float(translational), "rotational": float(rotational)}
