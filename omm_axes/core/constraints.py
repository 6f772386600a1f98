"""Distance constraints of flexible molecules held RATTLE-style, vectorised over constraints.

Particles that belong to a constrained cluster which is not a rigid body (a CH3 group held by
three C-H constraints, an HBonds chain) move by velocity Verlet with their constraints
g_k(q) = |q_i - q_j|^2 - d_k^2 = 0 held by RATTLE (Andersen 1983; Leimkuhler & Skeel 1994).

RATTLE
------
With G(q) the Jacobian of g (row k: 2 r_k on particle i, -2 r_k on j, r_k = q_i - q_j), M the
masses and F the forces, one step of length h is

    p_{n+1/2} = p_n + (h/2) (F(q_n) - G(q_n)^T lambda),                          (1)
    q_{n+1}   = q_n + h M^-1 p_{n+1/2},       g(q_{n+1}) = 0,                     (2)
    p_{n+1}   = p_{n+1/2} + (h/2) (F(q_{n+1}) - G(q_{n+1})^T mu),                 (3)
    G(q_{n+1}) M^-1 p_{n+1} = 0,                                                  (4)

lambda fixed by (2), mu by (4). RATTLE is symplectic on the constraint manifold's cotangent
bundle and time-reversible (Leimkuhler & Skeel 1994; Leimkuhler & Reich 2004, ch. 7), of
second order, and its positions are those of SHAKE.

The two halves are done as a kick, a drift and two projections:

* position projection (SHAKE along the pre-drift bonds, :meth:`BondConstraints.shake`): the
  unconstrained kick and drift give q* = q_n + h M^-1 (p_n + (h/2) F(q_n)); (1)-(2) say
  q_{n+1} = q* + M^-1 C^T (s . nu) with s_k = r_k(q_n) the pre-drift bond vectors, C the
  constraint-particle incidence matrix (C_ki = 1, C_kj = -1) and nu = -(h^2/2) 2 lambda. The
  constraint residuals are a function of nu alone, g(nu) = 0, solved by Newton's method: with
  r_k = r_k(q) at the current iterate, a change dnu moves r by C M^-1 C^T (s . dnu), so

      dg_k = 2 r_k . sum_l K_kl s_l dnu_l,   K = C M^-1 C^T,                      (5)

  and each iteration solves J dnu = -g with the sparse J_kl = 2 K_kl (r_k . s_l) (nonzero only
  for constraints that share a particle: a block per molecule). Newton converges quadratically,
  so a handful of sparse solves (one ``scipy.sparse`` LU per iteration, over all constraints at
  once) reach any tolerance down to round-off. The momentum absorbs the same displacement:
  p_{n+1/2} = p* + M (q_{n+1} - q*) / h, which is (1) with this lambda.
* velocity projection (RATTLE's second half, :meth:`BondConstraints.project_momenta`): the
  unconstrained kick p** = p_{n+1/2} + (h/2) F(q_{n+1}) is projected along G(q_{n+1})^T: with
  p_{n+1} = p** + C^T (r . mu') and (4), r_k . (C M^-1 p_{n+1})_k = 0 gives the linear system

      sum_l K_kl (r_k . r_l) mu'_l = -r_k . (C M^-1 p**)_k,                       (6)

  symmetric positive definite for independent constraints (it is G M^-1 G^T / 4): one sparse
  solve, exact to round-off. It is the mass-metric orthogonal projection onto the tangent space
  of the constraints, so it never adds kinetic energy.

The tolerance is OpenMM's: every constraint relatively exact, |d_k' - d_k| / d_k <= tol,
measured as |g_k| / (2 d_k^2).

Compared with projecting along the bonds at the new positions (``Context.applyConstraints``,
as OpenMM's solver does when asked outside a step), (2) keeps the step symplectic and
reversible: the displacement of the position projection lies along G(q_n)^T, which is what
makes RATTLE the discrete Lagrangian of the constrained system. The difference is measured in
validation (``validate-peptide``).

References
----------
H. C. Andersen, J. Comput. Phys. 52, 24 (1983).
B. Leimkuhler and R. D. Skeel, J. Comput. Phys. 112, 117 (1994).
B. Leimkuhler and S. Reich, Simulating Hamiltonian Dynamics (Cambridge, 2004), ch. 7.
J.-P. Ryckaert, G. Ciccotti and H. J. C. Berendsen, J. Comput. Phys. 23, 327 (1977).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import csc_matrix, csr_matrix
from scipy.sparse.csgraph import connected_components
from scipy.sparse.linalg import splu

__all__ = ["BondConstraints", "ConstraintError"]

#: Newton iterations of the position projection before it gives up (it converges quadratically).
MAX_SHAKE_ITERATIONS = 50
#: Largest block (constraints of one molecule) solved as a batch of dense systems; larger: a sparse LU.
DENSE_BLOCK_SIZE = 24


class ConstraintError(FloatingPointError):
    """The position projection did not converge: the step went too far, or the constraints are dependent."""


@dataclass
class BondConstraints:
    """Distance constraints between particles (the point bodies of flexible molecules).

    Parameters
    ----------
    pairs : ndarray of int, shape=(n_constraints, 2)
        Constrained particles, indices into the arrays the methods are given.
    distances : ndarray, shape=(n_constraints,)
        d_k (nm), positive.
    masses : ndarray, shape=(n_particles,)
        Masses (dalton) of the particles the indices refer to (all particles given to the methods).
    tolerance : float
        Relative tolerance of the distances, OpenMM's constraint tolerance.
    reference : {"rattle", "current"}
        Which bonds the position projection moves along: those before the drift (RATTLE, (2)), or
        those of the drifted positions themselves, as ``Context.applyConstraints`` projects a state
        (kept to measure what that costs; not symplectic).
    """

    pairs: NDArray[np.int64]
    distances: NDArray[np.float64]
    masses: NDArray[np.float64]
    tolerance: float = 1e-10
    reference: str = "rattle"

    def __post_init__(self) -> None:
        self.pairs = np.asarray(self.pairs, dtype=np.int64).reshape(-1, 2)
        self.distances = np.asarray(self.distances, dtype=float).reshape(-1)
        self.masses = np.asarray(self.masses, dtype=float).reshape(-1)
        if len(self.pairs) != len(self.distances):
            raise ValueError(f"{len(self.pairs)} constrained pairs but {len(self.distances)} distances")
        if self.reference not in ("rattle", "current"):
            raise ValueError(f"reference must be 'rattle' or 'current', got {self.reference!r}")
        if not (self.tolerance > 0):
            raise ValueError(f"the constraint tolerance must be positive, got {self.tolerance}")
        n_c, n_p = len(self.pairs), len(self.masses)
        rows = np.repeat(np.arange(n_c), 2)
        incidence = csr_matrix((np.tile([1.0, -1.0], n_c), (rows, self.pairs.ravel())), shape=(n_c, n_p))
        # K = C M^-1 C^T: sparse, a block per molecule; only its pattern and values are needed.
        coupling = (
            incidence @ csr_matrix((1.0 / self.masses, (np.arange(n_p), np.arange(n_p)))) @ incidence.T
        ).tocoo()
        self._rows, self._cols, self._weights = coupling.row, coupling.col, coupling.data
        self._shape = (n_c, n_c)
        # The matrices of (5) and (6) are block-diagonal, a block per molecule: small blocks are solved
        # as one batch of dense systems, larger ones (a protein under AllBonds) by a sparse LU.
        n_blocks, block = connected_components(coupling, directed=False)
        order = np.argsort(block, kind="stable")
        sizes = np.bincount(block, minlength=n_blocks)
        local = np.empty(n_c, dtype=np.int64)
        local[order] = np.arange(n_c) - np.repeat(np.cumsum(sizes) - sizes, sizes)
        self._block, self._local = block, local
        self._block_size = int(sizes.max(initial=0))
        self._padding = np.arange(self._block_size)[None, :] >= sizes[:, None]  # unused slots of each block
        self._dense = self._block_size <= DENSE_BLOCK_SIZE

    @property
    def n_constraints(self) -> int:
        return len(self.pairs)

    def bonds(self, positions: NDArray) -> NDArray[np.float64]:
        """r_k = q_i - q_j, shape (n_constraints, 3) (nm)."""
        return positions[self.pairs[:, 0]] - positions[self.pairs[:, 1]]

    def relative_deviation(self, positions: NDArray) -> float:
        """max_k | |r_k| - d_k | / d_k (0 without constraints)."""
        if not self.n_constraints:
            return 0.0
        return float(np.max(np.abs(np.linalg.norm(self.bonds(positions), axis=1) - self.distances) / self.distances))

    def velocity_deviation(self, positions: NDArray, velocities: NDArray) -> float:
        """max_k |r_k . (v_i - v_j)| / d_k^2 (1/ps): the rate of change of the bonds, relative."""
        if not self.n_constraints:
            return 0.0
        rates = np.einsum("kd,kd->k", self.bonds(positions), self.bonds(velocities))
        return float(np.max(np.abs(rates) / self.distances**2))

    def _solve(self, left: NDArray, right: NDArray, scale: float, rhs: NDArray) -> NDArray[np.float64]:
        """x with sum_l scale K_kl (left_k . right_l) x_l = rhs_k, block by block.

        Raises ConstraintError for a singular matrix (dependent constraints).
        """
        data = scale * self._weights * np.einsum("kd,kd->k", left[self._rows], right[self._cols])
        if self._dense:
            n_blocks, size = self._padding.shape
            matrices = np.zeros((n_blocks, size, size))
            matrices[self._block[self._rows], self._local[self._rows], self._local[self._cols]] = data
            matrices[self._padding, ...] = 0.0
            blocks, slots = np.nonzero(self._padding)
            matrices[blocks, slots, slots] = 1.0
            vectors = np.zeros((n_blocks, size))
            vectors[self._block, self._local] = rhs
            try:
                solution = np.linalg.solve(matrices, vectors[..., None])[..., 0]
            except np.linalg.LinAlgError:
                raise ConstraintError("the constraint matrix is singular: the constraints are dependent") from None
            return solution[self._block, self._local]
        try:
            return splu(csc_matrix((data, (self._rows, self._cols)), shape=self._shape)).solve(rhs)
        except RuntimeError as error:
            raise ConstraintError(
                f"the constraint matrix is singular ({error}): the constraints are dependent"
            ) from None

    def _apply(self, vectors: NDArray, multipliers: NDArray, n_particles: int) -> NDArray[np.float64]:
        """C^T (vectors . multipliers) per particle, shape (n_particles, 3): +row on i, -row on j."""
        weighted = vectors * multipliers[:, None]
        out = np.zeros((n_particles, 3))
        np.add.at(out, self.pairs[:, 0], weighted)
        np.subtract.at(out, self.pairs[:, 1], weighted)
        return out

    def shake(self, old_positions: NDArray, positions: NDArray) -> NDArray[np.float64]:
        """Positions nearest ``positions`` along the bonds of ``old_positions`` with every distance held, eq. (5).

        Parameters
        ----------
        old_positions, positions : ndarray, shape=(n_particles, 3)
            q_n (constrained) and the unconstrained q* (nm).

        Returns
        -------
        ndarray, shape=(n_particles, 3)
            q_{n+1} = q* + M^-1 C^T (s . nu) with every constraint within the tolerance.

        Raises
        ------
        ConstraintError
            When Newton's iteration does not reach the tolerance.
        """
        if not self.n_constraints:
            return positions.copy()
        old_bonds = self.bonds(old_positions if self.reference == "rattle" else positions)
        inverse_masses = (1.0 / self.masses)[:, None]
        squares = self.distances**2
        limit = 2.0 * self.tolerance * squares
        q = positions.copy()
        for _ in range(MAX_SHAKE_ITERATIONS):
            bonds = self.bonds(q)
            residual = np.einsum("kd,kd->k", bonds, bonds) - squares
            if np.all(np.abs(residual) <= limit):
                return q
            # A singular matrix: dependent constraints, or a bond turned by 90 degrees in one step.
            step = self._solve(bonds, old_bonds, 2.0, -residual)
            if not np.all(np.isfinite(step)):
                raise ConstraintError("the constraint projection became non-finite")
            q += inverse_masses * self._apply(old_bonds, step, len(q))
        worst = float(np.max(np.abs(residual) / (2.0 * squares)))
        raise ConstraintError(
            f"the constraint projection did not reach the tolerance {self.tolerance:g} in {MAX_SHAKE_ITERATIONS} "
            f"iterations (relative error {worst:.3g})"
        )

    def project_momenta(self, positions: NDArray, momenta: NDArray) -> NDArray[np.float64]:
        """Momenta projected onto the tangent space of the constraints at ``positions``, eq. (6).

        Parameters
        ----------
        positions : ndarray, shape=(n_particles, 3)
            Constrained positions (nm).
        momenta : ndarray, shape=(n_particles, 3)
            p (dalton nm/ps).

        Returns
        -------
        ndarray, shape=(n_particles, 3)
            p + C^T (r . mu) with r_k . (v_i - v_j) = 0 for every constraint, to round-off.
        """
        if not self.n_constraints:
            return momenta.copy()
        bonds = self.bonds(positions)
        velocities = momenta / self.masses[:, None]
        rates = np.einsum("kd,kd->k", bonds, self.bonds(velocities))
        multipliers = self._solve(bonds, bonds, 1.0, -rates)
        return momenta + self._apply(bonds, multipliers, len(momenta))

    def subset(self, particles: NDArray) -> BondConstraints:
        """The same constraints with indices into ``particles`` (which must hold every constrained particle)."""
        particles = np.asarray(particles, dtype=np.int64)
        local = np.full(int(particles.max(initial=-1)) + 1, -1, dtype=np.int64)
        local[particles] = np.arange(particles.size)
        pairs = local[self.pairs]
        if np.any(pairs < 0):
            raise ValueError("a constrained particle is missing from the subset")
        return BondConstraints(pairs, self.distances, self.masses[particles], self.tolerance, self.reference)
