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
import time
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.sparse as sp
from numba import prange
from threadpoolctl import threadpool_limits

from mps_cli import amg
from mps_cli.jit import compiled
from mps_cli.operators import pair_weights

DIM = 2
SETUP_SEED = 2012  # pyamg's own spectral-radius estimate starts from a random vector: see `_fresh_hierarchy`
# Strength of connection of the aggregation: j is a strong neighbour of i when |a_ij| >= theta
# sqrt(a_ii a_jj). With pyamg's default theta = 0 every neighbour is strong, so an aggregate takes
# in the kernel's outer rings, whose weights are a few hundredths of the diagonal, and the coarse
# levels come out too coarse (case 1: 4580 -> 248 unknowns; with the paper's 4 l0 Laplacian
# 4580 -> 74). On a square lattice theta = 0.04 keeps the two inner rings (l0 and sqrt(2) l0) and
# drops the rest for both kernel radii (eq. 4 kernel; re = 2.1 l0: a neighbour at 2 l0 weighs
# 0.9 % of the diagonal, one at sqrt(2) l0 7.8 %; re = 4 l0: 3.0 % and 5.0 %). On eleven saved
# systems of eight scenes (case 1 with either method, early and at t = 4 s, a baffled and a
# chamfered tank, free sloshing, still water, dam breaks of 3.7 k and 47 k unknowns, an open-tank
# splash) it took 17-50 % fewer CG iterations, the more the larger the system or the wider the
# kernel (case 1 11 -> 9, with the paper's method 11 -> 6, the 47 k dam break 17 -> 9); theta =
# 0.15 cuts into the nearest ring on a strained lattice and fails (76 iterations at 47 k).
STRENGTH = ("symmetric", {"theta": 0.04})
PROLONGATION_OMEGA = 4.0 / 3.0  # the Jacobi weight of the prolongation smoother over rho(D^-1 A), as pyamg's
LANCZOS_STEPS = 25  # steps of the rho(D^-1 A) estimate
CANDIDATE_SWEEPS = 4  # symmetric Gauss-Seidel sweeps on the near-null-space candidate, as pyamg's


@compiled(parallel=True)
def _row_counts(offsets, indices, m, dirichlet, pair_w_r2, dry, ghosts, lower_count, counts):
    """Entries of each row of `assemble_csr`: the neighbours within r_e (a weight that is not 0)
    that take a column (not a ghost, not beyond the rows, not Dirichlet) and the diagonal;
    `lower_count` those left of it."""
    for i in prange(m):
        if dirichlet[i]:
            lower_count[i] = 0
            counts[i + 1] = 1
            continue
        lower = 0
        upper = 0
        for k in range(offsets[i], offsets[i + 1]):
            j = indices[k]
            # The write pass's own test, so that a NaN weight counts as it writes.
            column = (pair_w_r2[k] != 0.0) & (j < m)
            if column:  # only then is j a row, whose flags dirichlet[j] can be read
                column = not (ghosts and dry[j]) and not dirichlet[j]
            lower += column & (j < i)
            upper += column & (j > i)
        lower_count[i] = lower
        counts[i + 1] = lower + 1 + upper


@compiled(parallel=True)
def assemble_csr(position, offsets, indices, m, dirichlet, pair_w_r2, kappa, dirichlet_scale, dry, ghosts, closure):
    """CSR arrays (indptr, columns, values) of the matrix sum_j w_ij (p_i - p_j) described above.

    `pair_w_r2` holds w_ij / r_ij^2 for each pair of the list (0 beyond r_e: `pair_weights`, or
    the number-density pass's when the Laplacian has its radius); w_ij = (w_ij / r_ij^2) r_ij^2
    then takes no square root and no division.

    `kappa` is the quasi-compressible term added to the diagonal of every non-Dirichlet row (see
    `compressibility_kappa`); `dirichlet_scale` is the diagonal of a Dirichlet row (the equation
    is p_i = 0 whatever it is). With `ghosts`, a dry wall particle (`dry`: a Dirichlet wall, or a
    dummy behind one) is a Neumann ghost like the dummies (see `neumann_ghost_term`) instead of a
    neighbour at p = 0. With `closure`, the neighbours missing beyond a free surface are closed
    as a linear field (below).

    Two passes over the pairs: one counts each row's entries (`_row_counts`, distance tests
    only), the other writes them in place, the columns below the diagonal from the row's start
    in neighbour order and those above it from the row's end backwards, the slot chosen without
    a branch (whether a neighbour's index is below i cannot be predicted); the diagonal follows
    the lower part. Rows are not sorted further (a sort per row cost more than the rest of the
    assembly with r_e = 4 l0); the AMG setup sorts a copy. Writing into rooms of the neighbour
    count and closing the gaps afterwards, as before, cost a copy of the matrix: on case 1 with
    the paper's 4 l0 rows that copy cost more than the counting pass.
    """
    lower_count = np.empty(m, np.int64)
    counts = np.zeros(m + 1, np.int64)
    _row_counts(offsets, indices, m, dirichlet, pair_w_r2, dry, ghosts, lower_count, counts)
    indptr = np.cumsum(counts)
    columns = np.empty(indptr[m], np.int32)
    values = np.empty(indptr[m])
    for i in prange(m):
        start = indptr[i]
        if dirichlet[i]:
            # p_i = 0, scaled like the row it would be, so that an AMG hierarchy built before the
            # particle reached the surface (or after it left) still fits this row's scale.
            columns[start] = i
            values[start] = dirichlet_scale
            continue
        diagonal = 0.0
        fill = start  # lower columns from the row's start, upper ones from its end, branch-free
        back = indptr[i + 1] - 1
        mx = 0.0  # first moment of every neighbour present, ghosts included
        my = 0.0
        wet_x = 0.0  # ... and of the wet ones only
        wet_y = 0.0
        nearest_surface = np.inf
        for k in range(offsets[i], offsets[i + 1]):
            w = pair_w_r2[k]
            if w == 0.0:
                continue  # beyond r_e
            j = indices[k]
            dx = position[j, 0] - position[i, 0]
            dy = position[j, 1] - position[i, 1]
            r2 = dx * dx + dy * dy
            w *= r2
            if closure:  # the moments serve the closure only, and cost a quarter of the pass
                mx += w * dx
                my += w * dy
                if not dry[j]:
                    wet_x += w * dx
                    wet_y += w * dy
            if j >= m or (ghosts and dry[j]):
                continue  # a ghost: its term is on the right-hand side, or (no ghosts) left out
            diagonal += w
            if not dirichlet[j]:
                lower = j < i
                at = fill if lower else back
                columns[at] = j
                values[at] = -w
                fill += lower
                back -= not lower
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
        columns[fill] = i
        values[fill] = diagonal + kappa
    return indptr.astype(np.int32), columns, values


@compiled(parallel=True)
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


@compiled(parallel=True)
def neumann_ghost_term(position, offsets, indices, m, dirichlet, pair_w_r2, ghost_gradient, dry):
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
    for i in prange(m):
        if dirichlet[i]:
            continue
        total = 0.0
        for k in range(offsets[i], offsets[i + 1]):
            j = indices[k]
            if j < m and not dry[j]:
                continue
            w = pair_w_r2[k]  # w / r^2, as in `assemble_csr`
            if w == 0.0:
                continue
            dx = position[j, 0] - position[i, 0]
            dy = position[j, 1] - position[i, 1]
            w *= dx * dx + dy * dy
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


class CsrMatrix:
    """A sparse matrix as its CSR arrays (indptr, indices, data) and shape, as `assemble_csr` writes
    them: what the CG kernels and the AMG setup read, without a scipy matrix around them.

    The time loop assembles a matrix every step but needs scipy's only at an AMG setup: a
    `scipy.sparse.csr_matrix` checks its format when made (20 us in a loop, 120 us in the step,
    where its Python runs cold after the step's kernels: 2 % of a step of case 1). `tocsr` makes
    one when wanted (scipy's matrices have `tocsr` too, so either kind serves the solvers).
    """

    __slots__ = ("indptr", "indices", "data", "shape")

    def __init__(self, indptr: np.ndarray, indices: np.ndarray, data: np.ndarray, shape: tuple[int, int]):
        self.indptr = indptr
        self.indices = indices
        self.data = data
        self.shape = shape

    def tocsr(self) -> sp.csr_matrix:
        """The same arrays as a scipy CSR matrix (not copied)."""
        return sp.csr_matrix((self.data, self.indices, self.indptr), shape=self.shape, copy=False)


Matrix = CsrMatrix | sp.csr_matrix  # what the solvers take: either serves (`CsrMatrix`)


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
    pair_w_r2: np.ndarray | None = None,
) -> CsrMatrix:
    """The SPD pressure matrix, each row split at its diagonal (`assemble_csr`); `.tocsr()` gives
    it as a scipy matrix. `pair_w_r2`: the list's weights w / r^2 at `re` if already summed (see
    `pair_weights`)."""
    if dry is None:
        dry = np.zeros(position.shape[0], np.bool_)
    if pair_w_r2 is None:
        pair_w_r2 = pair_weights(position, offsets, indices, m, kernel, re)
    indptr, columns, values = assemble_csr(
        position, offsets, indices, m, dirichlet, pair_w_r2, kappa, dirichlet_scale, dry, ghosts, closure
    )
    return CsrMatrix(indptr, columns, values, (m, m))


def single_blas_thread() -> None:
    """One BLAS thread for the process, in every BLAS library loaded (numpy and scipy each bring an
    OpenBLAS of their own). The solver's only BLAS work is small: the coarsest level's factorisation
    (300 x 300, at every hierarchy setup) and its product in the V-cycle. A threaded BLAS loses there:
    its threads wait for the cores that the Numba threads and other processes hold, and on the busy
    2-core development machine the factorisation took 290-550 ms with two BLAS threads against
    5-10 ms with one, at every setup (every 50 steps: up to 11 ms per step)."""
    threadpool_limits(limits=1, user_api="blas")


@dataclass(frozen=True)
class SolveStats:
    iterations: int
    residual: float  # final ||b - A p|| / ||b||
    converged: bool
    rebuilt: bool  # a new AMG hierarchy was set up for this solve
    setup_seconds: float = 0.0  # wall time of that setup (part of the solve's)


class PressureSolver:
    """CG preconditioned by a pyamg smoothed-aggregation hierarchy, warm-started by the caller.

    A hierarchy is kept for later solves, and set up again when it has aged too much. An older one
    is only a preconditioner, so the answer still meets the tolerance, just in more iterations: as
    the particles move, its prolongators keep the couplings of the particles' old places (walls
    sliding past the liquid, the free surface moving), and the iterations grow step by step (case 1
    from t = 4 s: 8 after a setup, 14 after 60 solves, against 7-8 with a fresh setup each time).
    Rent or buy (the ski-rental rule, 2-competitive): the iterations each solve takes beyond the
    first solve after the setup are summed, and once they reach `worth`, about what a setup costs
    in iterations, the next solve sets up again; every `reuse` solves in any case, and `worth` = 0
    keeps only that fixed period. The rule counts iterations, not seconds, so a run repeats bit for
    bit on any machine and thread count. A solve that fails with an old hierarchy is retried once
    with a fresh one before it is reported as failed. Subclasses choose where the iterations run.
    """

    def __init__(self, tolerance: float, max_iterations: int, reuse: int = 1, worth: int = 0):
        single_blas_thread()  # process-wide, after scipy.linalg has loaded its BLAS
        self.tolerance = tolerance
        self.max_iterations = max_iterations
        self.reuse = reuse
        self.worth = worth
        self._age = reuse  # no hierarchy yet
        self._shape: tuple[int, int] | None = None
        self._first_iterations = 0  # of the first solve after the last setup
        self._aged_iterations = 0  # summed beyond that count since

    @property
    def setup_due(self) -> bool:
        """The next solve sets up a new hierarchy (so the unknowns may be renumbered before it)."""
        return self._age >= self.reuse or (self.worth > 0 and self._aged_iterations >= self.worth)

    def _setup(self, matrix: Matrix) -> None:
        raise NotImplementedError

    def _fresh_hierarchy(self, matrix: Matrix) -> None:
        """`_setup` with numpy's global generator seeded, then put back as it was.

        pyamg estimates the spectral radius of D^-1 A for its prolongation smoother from a random
        start vector; unseeded, two runs of one case differed by 5e-12 m after 375 steps. Seeded,
        a run repeats bit for bit, and a resumed run (`restore`) follows an uninterrupted one.
        (`MultilevelCG`'s own setup draws nothing random; the seed serves `PyamgCG`.)
        """
        saved = np.random.get_state()
        np.random.seed(SETUP_SEED)
        try:
            self._setup(matrix)
        finally:
            np.random.set_state(saved)

    @property
    def age(self) -> int:
        """Solves since the last hierarchy setup (`reuse` or more: the next solve sets one up)."""
        return self._age

    @property
    def aging(self) -> tuple[int, int]:
        """The setup rule's counts: the iterations of the first solve after the last setup, and
        those the later solves took beyond it, summed."""
        return self._first_iterations, self._aged_iterations

    def restore(self, matrix: Matrix | None, age: int, aging: tuple[int, int] = (0, 0)) -> None:
        """Continue a saved run: the hierarchy set up again from `matrix`, the one of the last
        setup, `age` solves ago (None: the run had no setup yet), with the setup rule's counts
        (`aging`)."""
        self._first_iterations, self._aged_iterations = aging
        if matrix is None:
            self._age, self._shape = self.reuse, None
            return
        self._fresh_hierarchy(matrix)
        self._age, self._shape = age, matrix.shape

    def _cg(self, matrix: Matrix, b: np.ndarray, x0: np.ndarray, b_norm: float) -> tuple[np.ndarray, int, float]:
        raise NotImplementedError

    def solve(self, matrix: Matrix, b: np.ndarray, x0: np.ndarray) -> tuple[np.ndarray, SolveStats]:
        b_norm = float(np.linalg.norm(b))
        if b_norm == 0.0:
            return np.zeros_like(b), SolveStats(0, 0.0, True, False)
        rebuilt, setup_seconds = False, 0.0
        if self.setup_due or self._shape != matrix.shape:
            setup_seconds += self._timed_setup(matrix)
            self._age, self._shape, rebuilt = 0, matrix.shape, True
        x, iterations, residual = self._cg(matrix, b, x0, b_norm)
        latest = iterations  # with the hierarchy the next solves keep (after a retry, the retry's)
        if residual > self.tolerance and not rebuilt:
            setup_seconds += self._timed_setup(matrix)
            self._age, rebuilt = 0, True
            x, latest, residual = self._cg(matrix, b, x, b_norm)
            iterations += latest
        self._age += 1
        if rebuilt:
            self._first_iterations, self._aged_iterations = latest, 0
        else:
            self._aged_iterations += max(0, latest - self._first_iterations)
        converged = bool(residual <= self.tolerance and np.all(np.isfinite(x)))
        return x, SolveStats(iterations, residual, converged, rebuilt, setup_seconds)

    def _timed_setup(self, matrix: Matrix) -> float:
        """`_fresh_hierarchy`; returns its wall time (s)."""
        start = time.perf_counter()
        self._fresh_hierarchy(matrix)
        return time.perf_counter() - start


class PyamgCG(PressureSolver):
    """scipy's CG with pyamg's own V-cycle as preconditioner (the reference implementation)."""

    def _setup(self, matrix: Matrix) -> None:
        import pyamg  # here, not at the top: the default engine does without it, 0.2 s of each start

        hierarchy = pyamg.smoothed_aggregation_solver(
            matrix.tocsr().sorted_indices(), symmetry="symmetric", strength=STRENGTH, max_coarse=200
        )
        self._preconditioner = hierarchy.aspreconditioner(cycle="V")

    def _cg(self, matrix: Matrix, b: np.ndarray, x0: np.ndarray, b_norm: float) -> tuple[np.ndarray, int, float]:
        import scipy.sparse.linalg as spla

        count = [0]

        def tick(_: np.ndarray) -> None:
            count[0] += 1

        matrix = matrix.tocsr()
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


class MultilevelCG(PressureSolver):
    """CG and an AMG V-cycle in Numba, on a smoothed-aggregation hierarchy (`smoothed_aggregation`,
    pyamg's method, set up by the Numba kernels of `mps_cli.amg`).

    Preconditioner z = M r, V(1,1): on each level down, a forward Gauss-Seidel sweep from zero and
    the restriction of its residual; on the coarsest level (at most `max_coarse` unknowns) a dense
    solve; on each level up, the prolongated correction and a backward sweep. Symmetric, so CG
    applies. The prolongators, the coarse matrices and the coarsest inverse come from the setup
    and are reused for `reuse` solves, while the finest level always smooths with the current
    matrix. A case of a few thousand particles has two levels; more levels keep the coarsest
    solve small at 100 k particles, where a two-level dense coarse inverse grows with the square of
    the particle count. The whole iteration is one Numba call that allocates nothing per
    iteration. On the finest level the sweeps are hybrid Gauss-Seidel in row blocks that threads
    sweep at once (`smoother_blocks`); the coarser levels, a tenth of its rows and less (case 1 at
    1 mm: 37 740, 3999, 468 and 67 unknowns), are swept in plain Gauss-Seidel on one thread.
    """

    max_coarse = 300  # unknowns of the coarsest level, solved densely (BLAS, 0.01 ms at 300)

    def _setup(self, matrix: Matrix) -> None:
        # A matrix already below max_coarse still gets one coarse level, so the V-cycle has one.
        coarsest = max(1, min(self.max_coarse, matrix.shape[0] // 2))
        matrices, prolongators, restrictions = smoothed_aggregation(
            matrix.tocsr().sorted_indices(), max_levels=12, max_coarse=coarsest
        )
        sizes = [a.shape[0] for a in matrices]
        middle = matrices[1:-1]
        vec = np.cumsum([0, *sizes[1:]]).astype(np.int64)  # coarse level c: [vec[c-1], vec[c])
        a_rows, a_ptr, a_col, a_val = _stack(middle)
        a_diag = np.zeros(vec[-1], np.uint64)  # each middle row's diagonal entry, in the shared arrays
        for c, m in enumerate(middle, start=1):
            local = _diagonal_positions(m.indptr.astype(np.uint64), m.indices.astype(np.uint32))
            a_diag[vec[c - 1] : vec[c]] = local + a_ptr[a_rows[c - 1]]
        self._coarse = (a_rows, a_ptr, a_col, a_val, a_diag)
        self._transfer = (*_stack(prolongators), *_stack(restrictions), vec)
        self._coarse_inverse = coarse_inverse(matrices[-1].toarray())
        self.levels = sizes
        self._blocks = smoother_blocks(sizes[0])  # the finest level's, for every solve until the next setup

    def _scratch(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        total = int(self._transfer[-1][-1])
        return np.empty(total), np.empty(total), np.empty(total)

    def _cg(self, matrix: Matrix, b: np.ndarray, x0: np.ndarray, b_norm: float) -> tuple[np.ndarray, int, float]:
        x, iterations, residual = multilevel_pcg(
            *_unsigned_csr(matrix), self._blocks, self._coarse, self._transfer,
            self._coarse_inverse, *self._scratch(), b, np.asarray(x0, np.float64), self.tolerance, self.max_iterations,
        )  # fmt: skip
        return x, int(iterations), float(residual) / b_norm

    def precondition(self, matrix: Matrix, r: np.ndarray) -> np.ndarray:
        """z = M r with the current hierarchy (for tests and studies; the solve calls the kernel)."""
        z = np.empty(r.shape[0])
        indptr, columns, values = _unsigned_csr(matrix)
        diagonal_at, reaches_back = _row_layout(indptr, columns, self._blocks)
        _precondition(
            indptr, columns, values, diagonal_at, self._blocks, reaches_back, self._coarse, self._transfer,
            self._coarse_inverse, r, z, np.empty(r.shape[0]), np.empty(r.shape[0]), *self._scratch(),
        )  # fmt: skip
        return z


@compiled(reorder_sums=True)
def _lanczos(indptr, columns, values, scale, v, alphas, betas):
    """Lanczos on S = diag(scale) A diag(scale) from the unit vector v: the tridiagonal matrix's
    diagonal in `alphas` and off-diagonal in `betas`; returns the number of steps taken (fewer
    than len(alphas) if the Krylov space closed)."""
    n = v.shape[0]
    previous = np.zeros(n)
    scaled = np.empty(n)
    w = np.empty(n)
    beta = 0.0
    for step in range(alphas.shape[0]):
        for i in range(n):
            scaled[i] = scale[i] * v[i]
        _spmv(indptr, columns, values, scaled, w)
        alpha = 0.0
        for i in range(n):
            w[i] = scale[i] * w[i] - beta * previous[i]
            alpha += v[i] * w[i]
        alphas[step] = alpha
        norm2 = 0.0
        for i in range(n):
            w[i] -= alpha * v[i]
            norm2 += w[i] * w[i]
        beta = math.sqrt(norm2)
        if step == alphas.shape[0] - 1 or beta <= 1e-12 * abs(alpha):
            return step + 1
        betas[step] = beta
        for i in range(n):
            previous[i] = v[i]
            v[i] = w[i] / beta
    return alphas.shape[0]


def spectral_radius_estimate(matrix: sp.csr_matrix, diagonal_inverse: np.ndarray, steps: int = LANCZOS_STEPS) -> float:
    """rho(D^-1 A) of an SPD matrix: the largest Ritz value of `steps` Lanczos steps on
    D^-1/2 A D^-1/2 (the same eigenvalues, and symmetric, so the three-term recurrence serves
    and the start vector can be fixed: nothing random). It approaches rho from below: on the
    eleven saved systems of the README's study, 15 steps fell 0.1-2.2 % short of pyamg's
    estimate and 25 steps are within 0.5 % of it.
    """
    n = matrix.shape[0]
    steps = max(1, min(steps, n))
    v = np.cos(np.arange(n) * 2.399963)  # fixed, and far from any eigenvector of a lattice Laplacian
    v /= np.linalg.norm(v)
    alphas, betas = np.zeros(steps), np.zeros(steps)
    indptr, columns, values = _unsigned_csr(matrix)
    taken = _lanczos(indptr, columns, values, np.sqrt(diagonal_inverse), v, alphas, betas)
    ritz = scipy.linalg.eigvalsh_tridiagonal(alphas[:taken], betas[: taken - 1])
    return float(ritz[-1])


def relaxed_candidates(matrix: sp.csr_matrix, candidate: np.ndarray, sweeps: int = CANDIDATE_SWEEPS) -> np.ndarray:
    """The near-null-space candidate after `sweeps` symmetric Gauss-Seidel sweeps on A x = 0 (a
    forward and a backward sweep each), as pyamg improves it before each fit: the constant is no
    null vector near Dirichlet rows, and the sweeps bend it down there."""
    indptr, columns, values = _unsigned_csr(matrix)
    diagonal_at = _diagonal_positions(indptr, columns)
    x = np.array(candidate, dtype=np.float64)
    zero = np.zeros_like(x)
    for _ in range(sweeps):
        _gauss_seidel(indptr, columns, values, diagonal_at, zero, x, True)
        _gauss_seidel(indptr, columns, values, diagonal_at, zero, x, False)
    return x.reshape(-1, 1)


def smoothed_aggregation(
    matrix: sp.csr_matrix, max_levels: int, max_coarse: int
) -> tuple[list[sp.csr_matrix], list[sp.csr_matrix], list[sp.csr_matrix]]:
    """The levels of a smoothed-aggregation hierarchy (Vanek, Mandel & Brezina 1996), as pyamg's
    `smoothed_aggregation_solver` builds them with the near-null space B = 1 and `STRENGTH`:

    C = strong connections of A_l (|a_ij| >= theta sqrt(a_ii a_jj)), aggregates of C (pyamg's
    standard aggregation), T = the tentative prolongator that fits B on each aggregate,
    P = (I - omega / rho(D^-1 A_l) D^-1 A_l) T with omega = 4/3, A_(l+1) = P^T A_l P,

    until a level has at most `max_coarse` rows or `max_levels` levels exist. Returns the level
    matrices (the finest first), the prolongators and the restrictions P^T. Before each fit B is
    relaxed as pyamg relaxes it (`relaxed_candidates`). pyamg's own setup spent 40 % of its time
    estimating rho with a restarted Arnoldi process of full orthogonalisation from a random
    vector; `spectral_radius_estimate` uses the matrix's symmetry instead. The aggregation, the
    fit, P and the Galerkin product are the Numba kernels of `mps_cli.amg`, which give the
    hierarchy that pyamg's kernels and scipy's products gave before, bit for bit (a test holds
    them to it), in less time: a setup of case 1's developed flow 10.8 -> 6.4 ms on one thread.
    """
    matrices, prolongators, restrictions = [matrix], [], []
    candidate = np.ones(matrix.shape[0])
    while len(matrices) < max_levels and matrices[-1].shape[0] > max_coarse:
        a = matrices[-1]
        fine = _unsigned_csr(a)
        label, count = amg.aggregate(*fine, STRENGTH[1]["theta"])
        # No strong coupling anywhere (every row Dirichlet): one coarse unknown that no row reaches,
        # as pyamg's aggregation answers, so the V-cycle keeps a coarse level of one, not a dense
        # inverse of the whole matrix.
        count = max(count, 1)
        if count >= a.shape[0]:
            break  # nothing left to coarsen
        candidate = relaxed_candidates(a, candidate)[:, 0]
        t, candidate = amg.fit_tentative(label, count, candidate)
        rho = spectral_radius_estimate(a, 1.0 / a.diagonal())
        unsorted = amg.smoothed_prolongator(*fine, label, t, count, PROLONGATION_OMEGA / rho)
        restriction = amg.transpose(*unsorted, count)  # P^T, each row's columns in order
        prolongator = amg.transpose(*restriction, a.shape[0])  # and so P's too
        coarse = amg.product(restriction, amg.product(fine, prolongator, count), count)
        coarse = amg.drop_zeros(*amg.transpose(*amg.transpose(*coarse, count), count))
        matrices.append(_csr(coarse, (count, count)))
        prolongators.append(_csr(prolongator, (a.shape[0], count)))
        restrictions.append(_csr(restriction, (count, a.shape[0])))
    return matrices, prolongators, restrictions


def _csr(triple: tuple[np.ndarray, np.ndarray, np.ndarray], shape: tuple[int, int]) -> sp.csr_matrix:
    """A scipy CSR matrix of a kernel's unsigned (indptr, columns, values), columns in order."""
    indptr, columns, values = triple
    return sp.csr_matrix((values, columns.view(np.int32), indptr.view(np.int64)), shape=shape, copy=False)


def _stack(matrices: list[sp.csr_matrix]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """CSR matrices in one set of arrays: matrix l's row pointers are ptr[rows[l] : rows[l + 1]],
    offsets into the shared column and value arrays (its columns stay its own)."""
    rows = np.zeros(len(matrices) + 1, np.int64)
    ptrs, cols, vals = [np.zeros(0, np.uint64)], [np.zeros(0, np.uint32)], [np.zeros(0)]
    entries = 0
    for level, m in enumerate(matrices):
        rows[level + 1] = rows[level] + m.shape[0] + 1
        ptrs.append(m.indptr.astype(np.uint64) + np.uint64(entries))
        cols.append(m.indices.astype(np.uint32))
        vals.append(m.data.astype(np.float64))
        entries += m.nnz
    return rows, np.concatenate(ptrs), np.concatenate(cols), np.concatenate(vals)


def coarse_inverse(coarse: np.ndarray) -> np.ndarray:
    """Dense inverse of the coarsest matrix, through its Cholesky factor (a third of the time of
    the eigen-decomposition a pseudo-inverse needs). Without quasi-compressibility a group of
    unknowns cut off from the free surface leaves the matrix singular: then the pseudo-inverse."""
    try:
        factor = scipy.linalg.cho_factor(coarse, lower=True, check_finite=False)
    except np.linalg.LinAlgError:
        return np.linalg.pinv(coarse, hermitian=True)
    pivots = np.abs(np.diag(factor[0]))
    if pivots.min() < 1e-6 * pivots.max():  # singular up to round-off: the factor's inverse is noise
        return np.linalg.pinv(coarse, hermitian=True)
    return scipy.linalg.cho_solve(factor, np.eye(coarse.shape[0]), check_finite=False)


SOLVERS = {"numba": MultilevelCG, "scipy": PyamgCG}
"""`solver.engine`: where the CG iterations run."""

OFFSET_ONE = np.uint64(1)  # steps along unsigned row offsets (uint64 + int64 would be a float)


def _unsigned_csr(matrix: Matrix) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(indptr, columns, values) with unsigned index arrays, viewed where they are 32-bit already:
    Numba drops its negative-index test on unsigned indices, and the loops below run 2-3x faster
    (see neighbors.py)."""
    indptr = matrix.indptr.view(np.uint32) if matrix.indptr.dtype == np.int32 else matrix.indptr.astype(np.uint64)
    columns = matrix.indices.view(np.uint32) if matrix.indices.dtype == np.int32 else matrix.indices.astype(np.uint64)
    return indptr, columns, matrix.data


@compiled(reorder_sums=True)
def _spmv(indptr, columns, values, x, out, add=False):
    """out = A x, or out += A x with `add`."""
    for i in range(indptr.shape[0] - 1):
        total = out[i] if add else 0.0
        for k in range(indptr[i], indptr[i + 1]):
            total += values[k] * x[columns[k]]
        out[i] = total


@compiled()
def _diagonal_positions(indptr, columns):
    """Index of each row's diagonal entry in `columns` (every row has one)."""
    n = indptr.shape[0] - 1
    at = np.empty(n, np.uint64)
    for i in range(n):
        for k in range(indptr[i], indptr[i + 1]):
            if columns[k] == i:
                at[i] = k
    return at


@compiled()
def _gauss_seidel(indptr, columns, values, diagonal_at, b, x, forward):
    """One Gauss-Seidel sweep on A x = b in place, rows in increasing (forward) or decreasing order.
    The row's entries left and right of its diagonal are two loops without a test."""
    n = indptr.shape[0] - 1
    for step in range(n):
        i = step if forward else n - 1 - step
        d = diagonal_at[i]
        total = b[i]
        for k in range(indptr[i], d):
            total -= values[k] * x[columns[k]]
        for k in range(d + OFFSET_ONE, indptr[i + 1]):
            total -= values[k] * x[columns[k]]
        x[i] = total / values[d]


@compiled(reorder_sums=True)
def _upper_residual(indptr, columns, values, diagonal_at, z, out):
    """out = -U z: after a forward sweep from z = 0, (D + L) z = r, so r - A z = -U z, the entries
    right of each row's diagonal (columns above the row, see assemble_csr) only: half a product."""
    for i in range(z.shape[0]):
        total = 0.0
        for k in range(diagonal_at[i] + OFFSET_ONE, indptr[i + 1]):
            total -= values[k] * z[columns[k]]
        out[i] = total


SMOOTHER_BLOCK_ROWS = 2048
"""Rows per block of the finest level's hybrid Gauss-Seidel smoother, at least (see
`smoother_blocks`). Each block is swept by one thread; between blocks the sweep is a Jacobi step."""


def smoother_blocks(rows: int) -> np.ndarray:
    """Boundaries of the smoother's row blocks: the largest power of two not above rows //
    SMOOTHER_BLOCK_ROWS (at least one) of equal size, block k = [blocks[k], blocks[k + 1]).

    The count depends on the size of the system only, never on the thread count, so a run gives the
    same numbers on one thread or many. A power of two shares out evenly on 2, 4 or 8 threads: three
    blocks on two threads keep one thread idle for a third of every sweep (the 7921-unknown dam
    break: 6.5 ms per solve in three blocks, 5.5 ms in two, on two threads). A block is a run of
    consecutive rows, and the fluid rows are numbered along a space-filling curve
    (`Solver._reorder`), so a block is a compact patch of liquid and most of each row's couplings
    stay inside its own block.
    """
    count = 1 << (max(1, rows // SMOOTHER_BLOCK_ROWS).bit_length() - 1)
    return (np.arange(count + 1, dtype=np.int64) * rows // count).astype(np.uint64)


@compiled(parallel=True)
def _forward_sweep_from_zero(indptr, columns, values, diagonal_at, blocks, b, x):
    """x = (D + L_B)^-1 b: one forward Gauss-Seidel sweep from x = 0 within each block of rows, the
    blocks at once (hybrid Gauss-Seidel: a Jacobi step between blocks). L_B is the part of the lower
    triangle inside a row's own block; x starts at 0, so nothing else contributes, and the sweep
    reads no row that another block is writing."""
    for block in prange(blocks.shape[0] - 1):
        lo = blocks[block]
        for i in range(lo, blocks[block + 1]):
            d = diagonal_at[i]
            total = b[i]
            for k in range(indptr[i], d):
                c = columns[k]
                if c >= lo:
                    total -= values[k] * x[c]
            x[i] = total / values[d]


@compiled(parallel=True)
def _row_layout(indptr, columns, blocks):
    """Each row's diagonal entry and whether the row has an entry in an earlier block (a column
    below its block's first row): the rows for which `_hybrid_residual` reads the lower triangle.
    The same for every V-cycle of a solve, so found once per solve, the blocks at once. A row holds
    its lower entries first, then the diagonal, then the upper ones (`assemble_csr`; the sweeps
    rely on it too), so the scan stops at the diagonal."""
    n = indptr.shape[0] - 1
    diagonal_at = np.empty(n, np.uint64)
    back = np.zeros(n, np.bool_)
    for block in prange(blocks.shape[0] - 1):
        lo = blocks[block]
        for i in range(lo, blocks[block + 1]):
            k = indptr[i]
            end = indptr[i + 1]  # (every row has its diagonal; the bound only keeps the scan in the row)
            reaches = False
            while k < end and columns[k] != i:
                reaches |= columns[k] < lo
                k += OFFSET_ONE
            diagonal_at[i] = k
            back[i] = reaches
    return diagonal_at, back


@compiled(parallel=True, reorder_sums=True)
def _hybrid_residual(indptr, columns, values, diagonal_at, blocks, reaches_back, z, out):
    """out = r - A z after `_forward_sweep_from_zero` ((D + L_B) z = r): -(U + L_off) z, the upper
    triangle and the lower entries of other blocks (columns below the row's block). Only the rows
    that have such entries (`reaches_back`, a few along each block's edge) read their lower
    triangle: reading it in every row of every block but the first made this half product cost
    as much as a whole one (case 1, two blocks: 31 against 30 us; 99 k unknowns in 32 blocks:
    1.01 against 0.74 ms). With one block this is -U z."""
    for block in prange(blocks.shape[0] - 1):
        lo = blocks[block]
        for i in range(lo, blocks[block + 1]):
            total = 0.0
            if reaches_back[i]:
                for k in range(indptr[i], diagonal_at[i]):
                    c = columns[k]
                    if c < lo:
                        total -= values[k] * z[c]
            for k in range(diagonal_at[i] + OFFSET_ONE, indptr[i + 1]):
                total -= values[k] * z[columns[k]]
            out[i] = total


@compiled(parallel=True)
def _backward_sweep(indptr, columns, values, diagonal_at, blocks, b, x, old):
    """x <- x + (D + U_B)^-1 (b - A x): one backward Gauss-Seidel sweep within each block, the blocks
    at once; `old` is x before the sweep. A row reads the new values of the rows above it in its own
    block and the old values of everything else (the lower entries are not swept yet in its block,
    and another block's rows may be mid-sweep). (D + U_B) is the transpose of the forward sweep's
    (D + L_B), so the V-cycle stays symmetric."""
    for block in prange(blocks.shape[0] - 1):
        lo = blocks[block]
        hi = blocks[block + 1]
        for step in range(hi - lo):
            i = hi - OFFSET_ONE - step
            d = diagonal_at[i]
            total = b[i]
            for k in range(indptr[i], d):
                total -= values[k] * old[columns[k]]
            for k in range(d + OFFSET_ONE, indptr[i + 1]):
                c = columns[k]
                if c < hi:
                    total -= values[k] * x[c]
                else:
                    total -= values[k] * old[c]
            x[i] = total / values[d]


@compiled(parallel=True, reorder_sums=True)
def _parallel_spmv(indptr, columns, values, x, out):
    """out = A x, rows in parallel (each row's sum is the same whatever the thread count)."""
    for i in prange(indptr.shape[0] - 1):
        total = 0.0
        for k in range(indptr[i], indptr[i + 1]):
            total += values[k] * x[columns[k]]
        out[i] = total


@compiled(parallel=True, reorder_sums=True)
def _prolong_and_keep(indptr, columns, values, coarse, z, old):
    """z += P coarse, rows in parallel, and old = z: the state the backward sweep starts from."""
    for i in prange(indptr.shape[0] - 1):
        total = z[i]
        for k in range(indptr[i], indptr[i + 1]):
            total += values[k] * coarse[columns[k]]
        z[i] = total
        old[i] = total


@compiled(parallel=True, reorder_sums=True)
def _product_and_dot(indptr, columns, values, blocks, d, q, partial):
    """q = A d and, per block, the block's part of d . q (summed in block order by the caller, so the
    sum does not depend on the thread count)."""
    for block in prange(blocks.shape[0] - 1):
        total_dq = 0.0
        for i in range(blocks[block], blocks[block + 1]):
            total = 0.0
            for k in range(indptr[i], indptr[i + 1]):
                total += values[k] * d[columns[k]]
            q[i] = total
            total_dq += d[i] * total
        partial[block] = total_dq


@compiled(parallel=True, reorder_sums=True)
def _advance(blocks, alpha, d, q, x, r, partial):
    """x += alpha d, r -= alpha q, and per block the block's part of r . r."""
    for block in prange(blocks.shape[0] - 1):
        total = 0.0
        for i in range(blocks[block], blocks[block + 1]):
            x[i] += alpha * d[i]
            r[i] -= alpha * q[i]
            total += r[i] * r[i]
        partial[block] = total


@compiled(parallel=True, reorder_sums=True)
def _block_dot(blocks, a, b, partial):
    """Per block, the block's part of a . b."""
    for block in prange(blocks.shape[0] - 1):
        total = 0.0
        for i in range(blocks[block], blocks[block + 1]):
            total += a[i] * b[i]
        partial[block] = total


@compiled(parallel=True)
def _new_direction(blocks, ratio, z, d):
    """d = z + ratio d."""
    for block in prange(blocks.shape[0] - 1):
        for i in range(blocks[block], blocks[block + 1]):
            d[i] = z[i] + ratio * d[i]


@compiled()
def _in_order(partial):
    """The sum of the blocks' parts, in block order."""
    total = 0.0
    for value in partial:
        total += value
    return total


@compiled(reorder_sums=True)
def _precondition(indptr, columns, values, diagonal_at, blocks, reaches_back, coarse, transfer, coarse_inverse, r, z,
                  work, old, xs, bs, ws):  # fmt: skip
    """z = M r, the V-cycle of `MultilevelCG`. Level 0 is the current matrix, smoothed by hybrid
    Gauss-Seidel in `blocks` (see `smoother_blocks`; with one block, plain Gauss-Seidel); coarse
    level c >= 1 keeps its unknowns in xs, right-hand side in bs and residual in ws at
    [vec[c-1], vec[c]); the middle levels' matrices are in the `coarse` stack, the prolongators and
    restrictions in `transfer` (see `_stack`); `work` holds level 0's residual, `old` its state
    before the backward sweep; `diagonal_at` and `reaches_back` are the finest matrix's row layout
    (`_row_layout`)."""
    a_rows, a_ptr, a_col, a_val, a_diag = coarse
    p_rows, p_ptr, p_col, p_val, r_rows, r_ptr, r_col, r_val, vec = transfer
    levels = vec.shape[0]  # level 0 and levels - 1 coarse ones
    _forward_sweep_from_zero(indptr, columns, values, diagonal_at, blocks, r, z)
    _hybrid_residual(indptr, columns, values, diagonal_at, blocks, reaches_back, z, work)
    for c in range(1, levels):  # down
        lo, hi = vec[c - 1], vec[c]
        restriction = r_ptr[r_rows[c - 1] : r_rows[c]]
        if c == 1:
            _parallel_spmv(restriction, r_col, r_val, work, bs[lo:hi])
        else:
            _spmv(restriction, r_col, r_val, ws[vec[c - 2] : lo], bs[lo:hi])
        if c == levels - 1:
            xs[lo:hi] = np.dot(coarse_inverse, bs[lo:hi])  # BLAS: 3-4x a loop's speed here
        else:
            ptr = a_ptr[a_rows[c - 1] : a_rows[c]]
            xs[lo:hi] = 0.0
            _gauss_seidel(ptr, a_col, a_val, a_diag[lo:hi], bs[lo:hi], xs[lo:hi], True)
            _upper_residual(ptr, a_col, a_val, a_diag[lo:hi], xs[lo:hi], ws[lo:hi])
    for c in range(levels - 2, 0, -1):  # up, to level 1
        lo, hi = vec[c - 1], vec[c]
        _spmv(p_ptr[p_rows[c] : p_rows[c + 1]], p_col, p_val, xs[hi : vec[c + 1]], xs[lo:hi], True)
        ptr = a_ptr[a_rows[c - 1] : a_rows[c]]
        _gauss_seidel(ptr, a_col, a_val, a_diag[lo:hi], bs[lo:hi], xs[lo:hi], False)
    _prolong_and_keep(p_ptr[p_rows[0] : p_rows[1]], p_col, p_val, xs[0 : vec[1]], z, old)
    _backward_sweep(indptr, columns, values, diagonal_at, blocks, r, z, old)


@compiled(reorder_sums=True)
def multilevel_pcg(indptr, columns, values, blocks, coarse, transfer, coarse_inverse, xs, bs, ws, b, x0, tol, maxiter):
    """Preconditioned CG from x0 until ||b - A x|| <= tol ||b||; returns x, iterations, ||b - A x||.
    The vector work runs per block of `blocks` in parallel; every dot product is summed per block
    and then in block order, so the iterates do not depend on the thread count."""
    n = b.shape[0]
    x = x0.copy()
    r = np.empty(n)
    z = np.empty(n)
    q = np.empty(n)
    work = np.empty(n)
    old = np.empty(n)
    direction = np.empty(n)
    partial = np.empty(blocks.shape[0] - 1)
    diagonal_at, reaches_back = _row_layout(indptr, columns, blocks)
    _parallel_spmv(indptr, columns, values, x, q)
    b_norm2 = 0.0
    residual2 = 0.0
    for i in range(n):
        r[i] = b[i] - q[i]
        b_norm2 += b[i] * b[i]
        residual2 += r[i] * r[i]
    target2 = tol * tol * b_norm2
    iterations = 0
    if residual2 > target2:
        _precondition(indptr, columns, values, diagonal_at, blocks, reaches_back, coarse, transfer, coarse_inverse, r,
                      z, work, old, xs, bs, ws)  # fmt: skip
        direction[:] = z
        _block_dot(blocks, r, z, partial)
        rz = _in_order(partial)
        while iterations < maxiter:
            _product_and_dot(indptr, columns, values, blocks, direction, q, partial)
            alpha = rz / _in_order(partial)
            _advance(blocks, alpha, direction, q, x, r, partial)
            residual2 = _in_order(partial)
            iterations += 1
            if residual2 <= target2 or not math.isfinite(residual2):
                break
            _precondition(indptr, columns, values, diagonal_at, blocks, reaches_back, coarse, transfer, coarse_inverse,
                          r, z, work, old, xs, bs, ws)  # fmt: skip
            _block_dot(blocks, r, z, partial)
            rz_next = _in_order(partial)
            _new_direction(blocks, rz_next / rz, z, direction)
            rz = rz_next
    # The recursive residual drifts from the true one in long runs: report the true one.
    _parallel_spmv(indptr, columns, values, x, q)
    true2 = 0.0
    for i in range(n):
        true2 += (b[i] - q[i]) ** 2
    return x, iterations, math.sqrt(true2)
