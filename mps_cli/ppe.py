"""The pressure Poisson equation: SPD assembly (Numba, straight to CSR) and AMG-preconditioned CG.

Unknowns are all fluid and wall particles, indices 0..m-1 (they come first in the particle arrays),
so the system keeps its size from step to step and an AMG hierarchy can be reused. With the
Laplacian of eq. 7 the equation lap p_i = s_i becomes, after multiplying by -n0 lambda / (2D),

    sum_j w_ij (p_i - p_j) = -(n0 lambda / 2D) s_i      (+ kappa (p_i - p_i^n), quasi-compressibility),

    s_i = (1 - gamma) rho/dt <div u*>_i - gamma rho/dt^2 (n*_i - n0)/n0      (eq. 14).

A free-surface particle is Dirichlet (p = 0): its row becomes p_i = 0 and its column drops out of
the other rows while its weight stays on their diagonal, so the matrix is symmetric positive
definite wherever every connected group of unknowns touches the surface.

Walls, two ways. The paper's: dummy particles are not unknowns and their terms are left out, a
zero normal gradient behind the wall, while the wall enters through the jump of u* at the wall in
the divergence. Neumann (`method.dummy_pressure = "neumann"`): dummies and dry wall particles are
ghosts that carry the pressure extended past the wall with the gradient the wall imposes
(`neumann_ghost_term`), and the divergence sees the walls with the same predicted velocity as the
fluid; then hydrostatics satisfies every row exactly. The free surface, two ways: the rows below it
left truncated (the paper), or closed with the missing neighbours as a linear field that vanishes at
the surface (`assemble_csr`, `closure`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pyamg
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numba import njit, prange

from mps_cli.operators import weight

DIM = 2


@njit(cache=True, parallel=True)
def _row_counts(position, offsets, indices, m, dirichlet, re):
    counts = np.ones(m, np.int64)  # the diagonal
    for i in prange(m):
        if dirichlet[i]:
            continue
        for k in range(offsets[i], offsets[i + 1]):
            j = indices[k]
            if j >= m or dirichlet[j]:
                continue
            dx = position[j, 0] - position[i, 0]
            dy = position[j, 1] - position[i, 1]
            if dx * dx + dy * dy < re * re:
                counts[i] += 1
    return counts


@njit(cache=True, parallel=True)
def assemble_csr(position, offsets, indices, m, dirichlet, kernel, re, kappa, dirichlet_scale, dry, ghosts, closure):
    """CSR arrays (indptr, columns, values) of the matrix sum_j w_ij (p_i - p_j) described above.

    `kappa` is the quasi-compressible term added to the diagonal of every non-Dirichlet row (see
    `compressibility_kappa`); `dirichlet_scale` is the diagonal of a Dirichlet row (the equation
    is p_i = 0 whatever it is). With `ghosts`, a dry wall particle (`dry`: a Dirichlet wall, or a
    dummy behind one) is a Neumann ghost like the dummies (see `neumann_ghost_term`) instead of a
    neighbour at p = 0. With `closure`, the neighbours missing beyond a free surface are closed
    as a linear field (below).
    """
    counts = _row_counts(position, offsets, indices, m, dirichlet, re)
    indptr = np.zeros(m + 1, np.int64)
    indptr[1:] = np.cumsum(counts)
    columns = np.empty(indptr[m], np.int32)
    values = np.empty(indptr[m])
    for i in prange(m):
        start = indptr[i]
        columns[start] = i
        if dirichlet[i]:
            # p_i = 0, scaled like the row it would be, so that an AMG hierarchy built before the
            # particle reached the surface (or after it left) still fits this row's scale.
            values[start] = dirichlet_scale
            continue
        diagonal = 0.0
        fill = start + 1
        mx = 0.0  # first moment of every neighbour present, ghosts included
        my = 0.0
        wet_x = 0.0  # ... and of the wet ones only
        wet_y = 0.0
        nearest_surface = np.inf
        for k in range(offsets[i], offsets[i + 1]):
            j = indices[k]
            dx = position[j, 0] - position[i, 0]
            dy = position[j, 1] - position[i, 1]
            r2 = dx * dx + dy * dy
            if r2 >= re * re:  # the same test as _row_counts, so the counts match
                continue
            w = weight(kernel, math.sqrt(r2), re)
            mx += w * dx
            my += w * dy
            if not dry[j]:
                wet_x += w * dx
                wet_y += w * dy
            if j >= m or (ghosts and dry[j]):
                continue  # a ghost: its term is on the right-hand side, or (no ghosts) left out
            diagonal += w
            if not dirichlet[j]:
                columns[fill] = j
                values[fill] = -w
                fill += 1
            elif not dry[j] and r2 < nearest_surface:
                nearest_surface = r2
        wet = math.sqrt(wet_x * wet_x + wet_y * wet_y)
        if closure and nearest_surface < np.inf and wet > 0.0:
            # The neighbours missing beyond a free surface, as the linear field that vanishes there,
            # p_j = p_i (1 - n . r_ij / d_i): n the outward normal, d_i the distance to the nearest
            # free-surface particle. A full lattice's first moment is zero, so the missing ones have
            # -M_i (M_i = sum of w r_ij over the neighbours present, ghosts included), and their
            # terms w (p_i - p_j) add up to -p_i (n . M_i) / d_i: a diagonal term, the matrix stays
            # symmetric. n = -W/|W| with W the moment of the wet neighbours alone: dry walls above
            # a waterline fill the kernel but say nothing about where the free surface is.
            along = -(wet_x * mx + wet_y * my) / wet
            if along < 0.0:
                diagonal -= along / math.sqrt(nearest_surface)
        values[start] = diagonal + kappa
        # Sorted columns let scipy and pyamg use the row as it is, without a copy.
        order = np.argsort(columns[start:fill])
        columns[start:fill] = columns[start:fill][order]
        values[start:fill] = values[start:fill][order]
    return indptr, columns, values


@njit(cache=True, parallel=True)
def source_vector(n_star, div_star, p_previous, dirichlet, m, n0, n0_laplacian, lam, density, dt, gamma, kappa):
    """Right-hand side -(n0 lambda / 2D) s_i + kappa p_i^n of the assembled system; 0 on Dirichlet rows."""
    b = np.zeros(m)
    scale = -n0_laplacian * lam / (2.0 * DIM)
    for i in prange(m):
        if dirichlet[i]:
            continue
        s = (1.0 - gamma) * density / dt * div_star[i] - gamma * density / (dt * dt) * (n_star[i] - n0) / n0
        b[i] = scale * s + kappa * p_previous[i]
    return b


@njit(cache=True, parallel=True)
def neumann_ghost_term(position, offsets, indices, m, dirichlet, kernel, re, ghost_gradient, dry):
    """Right-hand-side term of the Neumann ghosts of each row: dummies and dry wall particles.

    Row i sees a ghost j at p_j = p_i + G_j . (r_j - r_i), the pressure extended past the wall with
    the gradient the wall imposes, G_j = rho (g - a_wall) (the normal momentum balance at a wall
    that moves with acceleration a_wall). Its term w_ij (p_i - p_j) in sum_j w_ij (p_i - p_j) is then
    known, -w_ij G_j . (r_j - r_i), and moves to the right-hand side: the matrix keeps its symmetry,
    and a hydrostatic field satisfies every row next to a wall exactly (with dummies left out, the
    rows see a zero normal gradient behind the wall instead). Along a straight wall the tangential
    part of G_j, which the true field need not share, cancels between ghosts on either side.
    """
    ghost = np.zeros(m)
    re2 = re * re
    for i in prange(m):
        if dirichlet[i]:
            continue
        total = 0.0
        for k in range(offsets[i], offsets[i + 1]):
            j = indices[k]
            if j < m and not dry[j]:
                continue
            dx = position[j, 0] - position[i, 0]
            dy = position[j, 1] - position[i, 1]
            r2 = dx * dx + dy * dy
            if r2 >= re2:
                continue
            w = weight(kernel, math.sqrt(r2), re)
            total += w * (ghost_gradient[j, 0] * dx + ghost_gradient[j, 1] * dy)
        ghost[i] = total
    return ghost


def compressibility_kappa(sound_speed: float, n0_laplacian: float, lam: float, dt: float) -> float:
    """The quasi-compressible term of the assembled system for a sound speed c (0 = incompressible).

    A weakly compressible fluid, rho = rho0 (1 + p / (rho0 c^2)), turns the pressure equation into
    lap p^{n+1} - (p^{n+1} - p^n) / (c^2 dt^2) = s (Tanaka & Masunaga 2010, J. Comput. Phys.
    229:4279, the reference of eq. 14). Scaled like the assembled rows, the new terms are
    kappa p_i^{n+1} on the diagonal and kappa p_i^n on the right, kappa = n0 lambda / (2D c^2 dt^2).
    A still fluid (p^{n+1} = p^n) keeps its hydrostatic pressure; a pressure jump is spread over a
    few steps instead of bouncing between two steps.
    """
    if sound_speed <= 0.0:
        return 0.0
    return n0_laplacian * lam / (2.0 * DIM * sound_speed**2 * dt**2)


def build_matrix(
    position: np.ndarray,
    offsets: np.ndarray,
    indices: np.ndarray,
    m: int,
    dirichlet: np.ndarray,
    kernel: int,
    re: float,
    kappa: float = 0.0,
    dirichlet_scale: float = 1.0,
    dry: np.ndarray | None = None,
    ghosts: bool = False,
    closure: bool = False,
) -> sp.csr_matrix:
    """The SPD pressure matrix as a scipy CSR matrix with sorted column indices (`assemble_csr`)."""
    if dry is None:
        dry = np.zeros(position.shape[0], np.bool_)
    indptr, columns, values = assemble_csr(
        position, offsets, indices, m, dirichlet, kernel, re, kappa, dirichlet_scale, dry, ghosts, closure
    )
    matrix = sp.csr_matrix((values, columns, indptr), shape=(m, m), copy=False)
    matrix.has_sorted_indices = True
    return matrix


@dataclass(frozen=True)
class SolveStats:
    iterations: int
    residual: float  # final ||b - A p|| / ||b||
    converged: bool
    rebuilt: bool  # a new AMG hierarchy was set up for this solve


class PressureSolver:
    """CG preconditioned by a pyamg smoothed-aggregation hierarchy, warm-started by the caller.

    The hierarchy is rebuilt every `reuse` solves; an older one is only a preconditioner, so the
    answer still meets the tolerance, just in more iterations. A solve that fails with an old
    hierarchy is retried once with a fresh one before it is reported as failed. Subclasses choose
    where the iterations run.
    """

    def __init__(self, tolerance: float, max_iterations: int, reuse: int = 1):
        self.tolerance = tolerance
        self.max_iterations = max_iterations
        self.reuse = reuse
        self._age = reuse  # no hierarchy yet
        self._shape: tuple[int, int] | None = None

    def _setup(self, matrix: sp.csr_matrix) -> None:
        raise NotImplementedError

    def _cg(self, matrix: sp.csr_matrix, b: np.ndarray, x0: np.ndarray, b_norm: float) -> tuple[np.ndarray, int, float]:
        raise NotImplementedError

    def solve(self, matrix: sp.csr_matrix, b: np.ndarray, x0: np.ndarray) -> tuple[np.ndarray, SolveStats]:
        b_norm = float(np.linalg.norm(b))
        if b_norm == 0.0:
            return np.zeros_like(b), SolveStats(0, 0.0, True, False)
        rebuilt = False
        if self._age >= self.reuse or self._shape != matrix.shape:
            self._setup(matrix)
            self._age, self._shape, rebuilt = 0, matrix.shape, True
        x, iterations, residual = self._cg(matrix, b, x0, b_norm)
        if residual > self.tolerance and not rebuilt:
            self._setup(matrix)
            self._age, rebuilt = 0, True
            x, more, residual = self._cg(matrix, b, x, b_norm)
            iterations += more
        self._age += 1
        converged = bool(residual <= self.tolerance and np.all(np.isfinite(x)))
        return x, SolveStats(iterations, residual, converged, rebuilt)


class PyamgCG(PressureSolver):
    """scipy's CG with pyamg's own V-cycle as preconditioner (the reference implementation)."""

    def _setup(self, matrix: sp.csr_matrix) -> None:
        hierarchy = pyamg.smoothed_aggregation_solver(matrix, symmetry="symmetric", max_coarse=200)
        self._preconditioner = hierarchy.aspreconditioner(cycle="V")

    def _cg(self, matrix: sp.csr_matrix, b: np.ndarray, x0: np.ndarray, b_norm: float) -> tuple[np.ndarray, int, float]:
        count = [0]

        def tick(_: np.ndarray) -> None:
            count[0] += 1

        x, _info = spla.cg(
            matrix,
            b,
            x0=x0,
            rtol=self.tolerance,
            atol=0.0,
            maxiter=self.max_iterations,
            M=self._preconditioner,
            callback=tick,
        )
        residual = float(np.linalg.norm(b - matrix @ x)) / b_norm
        return x, count[0], residual


class TwoLevelCG(PressureSolver):
    """CG and a two-level V-cycle in Numba, with the prolongator of a pyamg smoothed-aggregation setup.

    Preconditioner z = M r: a forward Gauss-Seidel sweep on A z = r from z = 0, the coarse
    correction z += P Ac^-1 P^T (r - A z), a backward Gauss-Seidel sweep; symmetric, so CG applies.
    P and the dense inverse of the coarse matrix Ac = P^T A P (a few hundred unknowns) come from
    the setup and are reused for `reuse` solves, while the smoother always works on the current
    matrix. Running the iterations in Numba removes the Python work per iteration that dominates
    scipy's CG at this size.
    """

    def _setup(self, matrix: sp.csr_matrix) -> None:
        hierarchy = pyamg.smoothed_aggregation_solver(matrix, symmetry="symmetric", max_levels=2, max_coarse=10)
        prolongator = hierarchy.levels[0].P.tocsr()
        prolongator.sort_indices()
        self._prolongator = prolongator
        restriction = prolongator.T.tocsr()
        restriction.sort_indices()
        self._restriction = restriction
        self._coarse_inverse = np.linalg.pinv(hierarchy.levels[1].A.toarray(), hermitian=True)

    def _cg(self, matrix: sp.csr_matrix, b: np.ndarray, x0: np.ndarray, b_norm: float) -> tuple[np.ndarray, int, float]:
        P, R = self._prolongator, self._restriction
        coarse_inverse = self._coarse_inverse
        x, iterations, residual = two_level_pcg(
            matrix.indptr,
            matrix.indices,
            matrix.data,
            P.indptr,
            P.indices,
            P.data,
            R.indptr,
            R.indices,
            R.data,
            coarse_inverse,
            b,
            x0.astype(np.float64),
            self.tolerance,
            self.max_iterations,
        )
        return x, int(iterations), float(residual) / b_norm


SOLVERS = {"numba": TwoLevelCG, "scipy": PyamgCG}
"""`solver.engine`: where the CG iterations run."""


@njit(cache=True, parallel=True)
def _spmv(indptr, columns, values, x, out):
    for i in prange(indptr.shape[0] - 1):
        total = 0.0
        for k in range(indptr[i], indptr[i + 1]):
            total += values[k] * x[columns[k]]
        out[i] = total


@njit(cache=True)
def _gauss_seidel(indptr, columns, values, b, x, forward):
    """One Gauss-Seidel sweep on A x = b in place, rows in increasing (forward) or decreasing order."""
    n = indptr.shape[0] - 1
    for step in range(n):
        i = step if forward else n - 1 - step
        total = b[i]
        diagonal = 0.0
        for k in range(indptr[i], indptr[i + 1]):
            j = columns[k]
            if j == i:
                diagonal = values[k]
            else:
                total -= values[k] * x[j]
        x[i] = total / diagonal


@njit(cache=True)
def _precondition(indptr, columns, values, p_ptr, p_col, p_val, r_ptr, r_col, r_val, coarse_inverse, r, z, work):
    """z = M r for the two-level V-cycle of `TwoLevelCG`."""
    z[:] = 0.0
    _gauss_seidel(indptr, columns, values, r, z, True)
    _spmv(indptr, columns, values, z, work)
    work[:] = r - work
    nc = coarse_inverse.shape[0]
    coarse_r = np.zeros(nc)
    for c in range(nc):
        total = 0.0
        for k in range(r_ptr[c], r_ptr[c + 1]):
            total += r_val[k] * work[r_col[k]]
        coarse_r[c] = total
    coarse_e = coarse_inverse @ coarse_r
    for i in range(z.shape[0]):
        total = 0.0
        for k in range(p_ptr[i], p_ptr[i + 1]):
            total += p_val[k] * coarse_e[p_col[k]]
        z[i] += total
    _gauss_seidel(indptr, columns, values, r, z, False)


@njit(cache=True)
def two_level_pcg(
    indptr, columns, values, p_ptr, p_col, p_val, r_ptr, r_col, r_val, coarse_inverse, b, x0, tol, maxiter
):
    """Preconditioned CG from x0 until ||b - A x|| <= tol ||b||; returns x, iterations, ||b - A x||."""
    n = b.shape[0]
    x = x0.copy()
    r = np.empty(n)
    z = np.empty(n)
    q = np.empty(n)
    work = np.empty(n)
    _spmv(indptr, columns, values, x, q)
    r[:] = b - q
    target = tol * math.sqrt(np.dot(b, b))
    residual = math.sqrt(np.dot(r, r))
    if residual <= target:
        return x, 0, residual
    _precondition(indptr, columns, values, p_ptr, p_col, p_val, r_ptr, r_col, r_val, coarse_inverse, r, z, work)
    direction = z.copy()
    rz = np.dot(r, z)
    iterations = 0
    while iterations < maxiter:
        _spmv(indptr, columns, values, direction, q)
        alpha = rz / np.dot(direction, q)
        x += alpha * direction
        r -= alpha * q
        iterations += 1
        residual = math.sqrt(np.dot(r, r))
        if residual <= target or not math.isfinite(residual):
            break
        _precondition(indptr, columns, values, p_ptr, p_col, p_val, r_ptr, r_col, r_val, coarse_inverse, r, z, work)
        rz_next = np.dot(r, z)
        direction[:] = z + rz_next / rz * direction
        rz = rz_next
    # The recursive residual drifts from the true one in long runs: report the true one.
    _spmv(indptr, columns, values, x, q)
    return x, iterations, math.sqrt(np.dot(b - q, b - q))
