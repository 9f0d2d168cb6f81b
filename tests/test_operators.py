"""Operator identities on a lattice, and every Numba kernel against a plain NumPy O(N^2) reference."""

from __future__ import annotations

import numpy as np
import pytest

from mps_cli.geometry import lattice_constants
from mps_cli.neighbors import brute_force_neighbors, find_neighbors
from mps_cli.operators import (
    KERNELS,
    classify_surface,
    collision_guard,
    corrected_gradient,
    density_surface_divergence,
    gradient,
    laplacian_scalar,
    minimum_distance,
    pair_weights,
    viscous_acceleration,
)
from mps_cli.ppe import assemble_csr, build_matrix, source_vector

L0 = 0.01
KERNEL_NAMES = list(KERNELS)


def lattice(half: int = 8) -> tuple[np.ndarray, int]:
    """A (2 half + 1)^2 square lattice; returns positions and the index of the centre particle."""
    i, j = np.meshgrid(np.arange(-half, half + 1), np.arange(-half, half + 1))
    pos = np.stack([i.ravel(), j.ravel()], axis=1).astype(float) * L0
    centre = int(np.flatnonzero((i.ravel() == 0) & (j.ravel() == 0))[0])
    return pos, centre


def scattered(count: int = 250, seed: int = 3) -> np.ndarray:
    """A jittered lattice with some close pairs: a hard case for every kernel."""
    rng = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(count)))
    i, j = np.meshgrid(np.arange(side), np.arange(side))
    pos = np.stack([i.ravel(), j.ravel()], axis=1)[:count].astype(float) * L0
    return pos + rng.uniform(-0.35, 0.35, pos.shape) * L0


def ref_weight(kernel: str, r: np.ndarray, re: float) -> np.ndarray:
    r = np.asarray(r, dtype=float)
    with np.errstate(divide="ignore"):
        w = re / (0.85 * r + 0.15 * re) - 1 if kernel == "zhang-wan" else re / np.maximum(r, 1e-6 * re) - 1
    return np.where(r < re, w, 0.0)


def pair_arrays(pos: np.ndarray):
    d = pos[None, :, :] - pos[:, None, :]  # d[i, j] = r_j - r_i
    r = np.sqrt((d**2).sum(axis=2))
    return d, r


# ---- identities on a regular lattice: exact for these fields ----


@pytest.mark.parametrize("kernel", KERNEL_NAMES)
def test_laplacian_of_a_quadratic_is_exact(kernel):
    pos, c = lattice()
    consts = lattice_constants(kernel, 2.1, 4.0, L0)
    nl = find_neighbors(pos, len(pos), 4.0 * L0)
    phi = 3.0 * pos[:, 0] ** 2 + pos[:, 1] ** 2 + 5.0 * pos[:, 0] - 2.0
    lap = laplacian_scalar(
        pos, phi, nl.offsets, nl.indices, len(pos), KERNELS[kernel], 4.0 * L0, consts.n0_laplacian, consts.lam
    )
    assert lap[c] == pytest.approx(8.0, rel=1e-10)


@pytest.mark.parametrize("kernel", KERNEL_NAMES)
@pytest.mark.parametrize("form", [0, 1])
def test_gradient_of_a_linear_field_is_exact(kernel, form):
    pos, c = lattice()
    consts = lattice_constants(kernel, 2.1, 4.0, L0)
    nl = find_neighbors(pos, len(pos), 4.0 * L0)
    p = 1000.0 + 300.0 * pos[:, 0] - 700.0 * pos[:, 1]
    grad = gradient(pos, p, nl.offsets, nl.indices, len(pos), KERNELS[kernel], 2.1 * L0, consts.n0, form)
    assert grad[c] == pytest.approx([300.0, -700.0], rel=1e-10)


@pytest.mark.parametrize("kernel", KERNEL_NAMES)
def test_divergence_of_a_linear_field_and_density_of_the_lattice(kernel):
    pos, c = lattice()
    consts = lattice_constants(kernel, 2.1, 4.0, L0)
    nl = find_neighbors(pos, len(pos), 4.0 * L0)
    u = np.stack([2.0 * pos[:, 0] + pos[:, 1], 0.5 * pos[:, 0] - 3.0 * pos[:, 1]], axis=1)
    n, f, div, count, grad_c, _ = density_surface_divergence(
        pos, u, nl.offsets, nl.indices, len(pos), KERNELS[kernel], 2.1 * L0, consts.n0
    )
    assert count[c] == 12
    assert div[c] == pytest.approx(-1.0, rel=1e-10)
    assert n[c] == pytest.approx(consts.n0, rel=1e-12)
    assert np.hypot(*f[c]) < 1e-12
    assert np.hypot(*grad_c[c]) < 1e-12  # a regular neighbourhood: nothing to shift


def test_flat_surface_vector_separates_the_surface_row():
    """DESIGN.md: with r_e = 2.1 l0 a flat lattice surface has |F| = 0.57 and n/n0 = 0.67."""
    pos, _ = lattice()
    pos = pos[pos[:, 1] <= 1e-12]  # fluid below y = 0: the top row is the surface
    consts = lattice_constants("zhang-wan", 2.1, 4.0, L0)
    nl = find_neighbors(pos, len(pos), 4.0 * L0)
    n, f, _, count, _, _ = density_surface_divergence(
        pos, np.zeros_like(pos), nl.offsets, nl.indices, len(pos), 0, 2.1 * L0, consts.n0
    )
    top = np.flatnonzero(np.isclose(pos[:, 1], 0) & np.isclose(pos[:, 0], 0))[0]
    below = np.flatnonzero(np.isclose(pos[:, 1], -L0) & np.isclose(pos[:, 0], 0))[0]
    assert np.hypot(*f[top]) == pytest.approx(0.57, abs=0.01)
    assert n[top] / consts.n0 == pytest.approx(0.67, abs=0.01)
    assert np.hypot(*f[below]) == pytest.approx(0.02, abs=0.01)
    assert f[top][1] > 0  # F points out of the fluid
    flags = classify_surface(n, f, count, len(pos), 0, consts.n0, 0.5, 0.97, 0.8, 6)
    assert count[top] == 8 and count[below] == 11
    assert flags[top] and not flags[below]


# ---- kernels against plain NumPy references on a scattered set ----


def test_neighbor_lists_match_brute_force():
    pos = scattered()
    rows = 180
    nl = find_neighbors(pos, rows, 3.05 * L0)
    reference = brute_force_neighbors(pos, rows, 3.05 * L0)
    for i in range(rows):
        row = nl.indices[nl.offsets[i] : nl.offsets[i + 1]].tolist()
        assert sorted(row) == sorted(reference[i])  # each neighbour once


def test_neighbor_lists_of_a_crowd_beyond_the_first_row_capacity():
    from mps_cli.neighbors import ROW_CAPACITY

    # A splash squeezed together: 3 ROW_CAPACITY particles within 0.4 l0 of each other, beside a
    # lattice, and one inactive particle in the middle that no list may contain.
    rng = np.random.default_rng(5)
    crowd = rng.uniform(-0.2, 0.2, (3 * ROW_CAPACITY, 2)) * L0
    pos = np.concatenate([crowd, scattered(100)])
    active = np.ones(len(pos), np.bool_)
    active[7] = False
    rows = len(pos) - 10
    nl = find_neighbors(pos, rows, 2.1 * L0, active)
    reference = brute_force_neighbors(pos, rows, 2.1 * L0)
    assert np.diff(nl.offsets).max() > ROW_CAPACITY
    for i in range(rows):
        row = nl.indices[nl.offsets[i] : nl.offsets[i + 1]].tolist()
        assert sorted(row) == ([] if i == 7 else sorted(reference[i] - {7}))


def test_lists_know_their_longest_row_and_the_filtered_list_keeps_the_pairs_in_order():
    """The longest row, counted as the list is compacted, is the one the offsets give (the next
    search's room is sized by it); the pairs within a shorter radius keep the longer list's order."""
    from mps_cli.neighbors import neighbors_within

    pos = scattered()
    nl = find_neighbors(pos, 180, 3.05 * L0)
    near = neighbors_within(nl, pos, 2.1 * L0)
    assert nl.longest == np.diff(nl.offsets).max() and near.longest == np.diff(near.offsets).max()
    for i in range(180):
        row = nl.indices[nl.offsets[i] : nl.offsets[i + 1]]
        close = np.hypot(*(pos[row] - pos[i]).T) < 2.1 * L0
        assert near.indices[near.offsets[i] : near.offsets[i + 1]].tolist() == row[close].tolist()


@pytest.mark.parametrize("kernel", KERNEL_NAMES)
def test_density_surface_divergence_match_reference(kernel):
    pos = scattered()
    rng = np.random.default_rng(5)
    u = rng.normal(size=pos.shape)
    re, n0 = 2.1 * L0, 4.9
    nl = find_neighbors(pos, len(pos), 4.0 * L0)
    n, f, div, count, grad_c, pair_w_r2 = density_surface_divergence(
        pos, u, nl.offsets, nl.indices, len(pos), KERNELS[kernel], re, n0
    )
    d, r = pair_arrays(pos)
    np.fill_diagonal(r, np.inf)
    w = ref_weight(kernel, r, re)
    assert n == pytest.approx(w.sum(axis=1), rel=1e-12)
    assert np.array_equal(count, (r < re).sum(axis=1))
    f_ref = 2 / n0 * (-(d / r[:, :, None]) * w[:, :, None]).sum(axis=1)
    assert f == pytest.approx(f_ref, rel=1e-10, abs=1e-12)
    du = u[None, :, :] - u[:, None, :]
    div_ref = 2 / n0 * ((du * d).sum(axis=2) / r**2 * w).sum(axis=1)
    assert div == pytest.approx(div_ref, rel=1e-10)
    grad_c_ref = 2 / n0 * (d / r[:, :, None] ** 2 * w[:, :, None]).sum(axis=1)
    assert grad_c == pytest.approx(grad_c_ref, rel=1e-10, abs=1e-12)
    rows = np.repeat(np.arange(len(pos)), np.diff(nl.offsets.astype(np.int64)))
    assert pair_w_r2 == pytest.approx((w / r**2)[rows, nl.indices], rel=1e-12)  # 0 beyond r_e
    # The Laplacian's own pass, where the density pass's list or radius is not its: the same values.
    assert np.array_equal(pair_weights(pos, nl.offsets, nl.indices, len(pos), KERNELS[kernel], re), pair_w_r2)


@pytest.mark.parametrize("kernel", KERNEL_NAMES)
@pytest.mark.parametrize("form", [0, 1])
def test_gradient_matches_reference(kernel, form):
    pos = scattered()
    p = np.random.default_rng(7).uniform(0, 500, len(pos))
    re, n0, rows = 2.1 * L0, 4.9, 200
    nl = find_neighbors(pos, rows, 4.0 * L0)
    grad = gradient(pos, p, nl.offsets, nl.indices, rows, KERNELS[kernel], re, n0, form)
    d, r = pair_arrays(pos)
    np.fill_diagonal(r, np.inf)
    w = ref_weight(kernel, r, re)
    if form == 0:
        coeff = p[None, :] + p[:, None]
    else:
        p_min = np.array([min(p[i], p[w[i] > 0].min() if (w[i] > 0).any() else p[i]) for i in range(len(p))])
        coeff = p[None, :] - p_min[:, None]
    ref = 2 / n0 * ((coeff * w / r**2)[:, :, None] * d).sum(axis=1)
    assert grad == pytest.approx(ref[:rows], rel=1e-10, abs=1e-9)


@pytest.mark.parametrize("kernel", KERNEL_NAMES)
def test_the_number_density_sums_on_the_pairs_within_re_are_those_on_the_longer_list_bit_for_bit(kernel):
    """The solver gives the sums at re_pnd the pairs within re_pnd when its list reaches the
    Laplacian's 4 l0: the same pairs in the same order, so the same floating-point results."""
    from mps_cli.neighbors import neighbors_within

    pos = scattered()
    rng = np.random.default_rng(11)
    u, p = rng.normal(size=pos.shape), rng.uniform(0, 500, len(pos))
    re, n0, rows = 2.1 * L0, 4.9, len(pos)
    longer = find_neighbors(pos, rows, 4.0 * L0)
    within = neighbors_within(longer, pos, re)
    assert within.indices.size < 0.5 * longer.indices.size
    *on_longer, longer_w_r2 = density_surface_divergence(
        pos, u, longer.offsets, longer.indices, rows, KERNELS[kernel], re, n0
    )
    *on_within, within_w_r2 = density_surface_divergence(
        pos, u, within.offsets, within.indices, rows, KERNELS[kernel], re, n0
    )
    for a, b in zip(on_longer, on_within, strict=True):
        assert np.array_equal(a, b)
    # The per-pair weights: those of the pairs within r_e, the same; every other pair's, 0.
    assert np.array_equal(longer_w_r2[longer_w_r2 != 0.0], within_w_r2)
    for form in (0, 1):
        assert np.array_equal(
            gradient(pos, p, longer.offsets, longer.indices, rows, KERNELS[kernel], re, n0, form),
            gradient(pos, p, within.offsets, within.indices, rows, KERNELS[kernel], re, n0, form),
        )
    ghost, ghost_gradient = rng.uniform(size=rows) < 0.1, rng.normal(size=pos.shape)
    n = on_longer[0]
    for sum_form in (False, True):
        assert np.array_equal(
            corrected_gradient(pos, p, longer.offsets, longer.indices, rows, longer_w_r2, n, 0.2, ghost,
                               ghost_gradient, sum_form),
            corrected_gradient(pos, p, within.offsets, within.indices, rows, within_w_r2, n, 0.2, ghost,
                               ghost_gradient, sum_form),
        )  # fmt: skip


@pytest.mark.parametrize("kernel", KERNEL_NAMES)
def test_laplacians_match_reference(kernel):
    pos = scattered()
    rng = np.random.default_rng(11)
    u = rng.normal(size=pos.shape)
    re, n0, lam = 4.0 * L0, 24.5, 4.06 * L0**2
    nl = find_neighbors(pos, len(pos), re)
    d, r = pair_arrays(pos)
    np.fill_diagonal(r, np.inf)
    w = ref_weight(kernel, r, re)
    ref = 4 / (n0 * lam) * ((u[None, :, :] - u[:, None, :]) * w[:, :, None]).sum(axis=1)
    # nu = 1, no numerical viscosity, no gravity: the acceleration is <lap u> of eq. 7
    lap_u = viscous_acceleration(
        pos, u, nl.offsets, nl.indices, len(pos), KERNELS[kernel], re, n0, lam, 1.0, 0.0, 0.0, 0.0
    )
    lap_x = laplacian_scalar(pos, u[:, 0].copy(), nl.offsets, nl.indices, len(pos), KERNELS[kernel], re, n0, lam)
    assert lap_u == pytest.approx(ref, rel=1e-10)
    assert lap_x == pytest.approx(ref[:, 0], rel=1e-10)


def test_collision_guard_matches_reference():
    pos = scattered(seed=9)
    rng = np.random.default_rng(13)
    u = rng.normal(size=pos.shape)
    kind = np.zeros(len(pos), dtype=np.int8)
    kind[200:] = 1  # the last ones act as walls
    rows, distance, e = len(pos), 0.6 * L0, 0.2
    nl = find_neighbors(pos, rows, 2.0 * L0)
    dv = collision_guard(pos, u, kind, nl.offsets, nl.indices, rows, distance, e, 0)
    ref = np.zeros_like(u)
    for i in range(rows):
        if kind[i] != 0:
            continue
        for j in range(len(pos)):
            r = np.linalg.norm(pos[j] - pos[i])
            if j == i or r >= distance:
                continue
            unit = (pos[j] - pos[i]) / r
            approach = (u[i] - u[j]) @ unit
            if approach > 0:
                ref[i] -= (0.5 if kind[j] == 0 else 1.0) * (1 + e) * approach * unit
    assert dv == pytest.approx(ref, rel=1e-12, abs=1e-15)
    assert np.abs(ref).sum() > 0  # the set does have close, approaching pairs
    assert minimum_distance(pos, nl.offsets, nl.indices, rows) == pytest.approx(
        min(np.linalg.norm(pos[i] - pos[j]) for i in range(rows) for j in range(len(pos)) if i != j)
    )


@pytest.mark.parametrize("kernel", KERNEL_NAMES)
def test_ppe_matrix_matches_dense_reference_and_is_spd(kernel):
    pos = scattered(180)
    m = 150  # the last 30 particles play dummies: not unknowns
    rng = np.random.default_rng(17)
    dirichlet = rng.random(m) < 0.2
    re = 4.0 * L0
    nl = find_neighbors(pos, m, re)
    matrix = build_matrix(pos, nl.offsets, nl.indices, m, dirichlet, KERNELS[kernel], re, 2.5, 7.0).tocsr().toarray()
    _, r = pair_arrays(pos[:m])
    np.fill_diagonal(r, np.inf)
    w = ref_weight(kernel, r, re)
    ref = np.diag(w.sum(axis=1) + 2.5) - w * (~dirichlet)[None, :]
    ref[dirichlet] = 0.0
    ref[dirichlet, dirichlet] = 7.0
    assert matrix == pytest.approx(ref, rel=1e-12)
    assert np.allclose(matrix, matrix.T)
    assert np.linalg.eigvalsh(matrix).min() > 0
    no_dry = np.zeros(len(pos), np.bool_)
    pair_w_r2 = pair_weights(pos, nl.offsets, nl.indices, m, KERNELS[kernel], re)
    indptr, columns, _ = assemble_csr(
        pos, nl.offsets, nl.indices, m, dirichlet, pair_w_r2, 0.0, 1.0, no_dry, False, False
    )
    for i in range(m):
        row = columns[indptr[i] : indptr[i + 1]]
        assert len(set(row.tolist())) == len(row)
        split = int(np.flatnonzero(row == i)[0])  # the smoother relies on the split at the diagonal
        assert np.all(row[:split] < i) and np.all(row[split + 1 :] > i)


def test_source_vector_is_the_mixed_source_of_eq_14():
    rng = np.random.default_rng(19)
    m, n0, n0_lap, lam, rho, dt, gamma = 40, 4.9, 24.5, 4.06e-4, 1000.0, 1e-3, 0.01
    n_star = n0 * (1 + 0.01 * rng.normal(size=m))
    div = rng.normal(size=m)
    dirichlet = rng.random(m) < 0.3
    p_old = rng.uniform(0, 100, m)
    kappa = 3.0
    b = source_vector(n_star, div, p_old, dirichlet, m, n0, n0_lap, lam, rho, dt, gamma, kappa)
    s = (1 - gamma) * rho / dt * div - gamma * rho / dt**2 * (n_star - n0) / n0
    ref = np.where(dirichlet, 0.0, -n0_lap * lam / 4 * s + kappa * p_old)
    assert b == pytest.approx(ref, rel=1e-12)


@pytest.mark.parametrize("engine", ["numba", "scipy"])
def test_pressure_solvers_meet_their_tolerance(engine):
    import scipy.sparse.linalg as spla

    from mps_cli.ppe import SOLVERS

    pos = scattered(400)
    m = 360
    dirichlet = pos[:m, 1] > pos[:, 1].max() - 1.5 * L0  # the top rows are the free surface
    nl = find_neighbors(pos, m, 4.0 * L0)
    matrix = build_matrix(pos, nl.offsets, nl.indices, m, dirichlet, 0, 4.0 * L0, 0.1, 24.5)
    b = np.where(dirichlet, 0.0, np.random.default_rng(23).uniform(0.5, 1.5, m))
    exact = spla.spsolve(matrix.tocsr().tocsc(), b)
    solver = SOLVERS[engine](1e-10, 200, reuse=3)
    x = np.zeros(m)
    for step in range(5):  # the third and fifth solves reuse an older setup
        x, stats = solver.solve(matrix, b * (1 + 0.01 * step), x)
        assert stats.converged and stats.residual <= 1e-10
        assert stats.rebuilt == (step % 3 == 0)
        assert x == pytest.approx(exact * (1 + 0.01 * step), rel=1e-7, abs=1e-9 * np.abs(exact).max())
    assert stats.iterations < 30


def test_hybrid_smoother_solves_in_blocks_and_repeats_on_any_thread_count(monkeypatch):
    """The finest level smoothed in 8 blocks of rows: the solve still meets its tolerance against a
    direct solve, and one thread and two give the same iterates bit for bit (the blocks, and the
    order of every dot product's sum, depend on the system's size only)."""
    import numba
    import scipy.sparse.linalg as spla

    from mps_cli import ppe

    monkeypatch.setattr(ppe, "SMOOTHER_BLOCK_ROWS", 100)
    pos = scattered(1200)
    m = 1160
    dirichlet = pos[:m, 1] > pos[:, 1].max() - 1.5 * L0
    nl = find_neighbors(pos, m, 2.1 * L0)
    matrix = build_matrix(pos, nl.offsets, nl.indices, m, dirichlet, 0, 2.1 * L0, 0.0, 24.5)
    b = np.where(dirichlet, 0.0, np.random.default_rng(5).uniform(0.5, 1.5, m))
    exact = spla.spsolve(matrix.tocsr().tocsc(), b)
    assert len(ppe.smoother_blocks(m)) - 1 == 8  # 11 blocks' worth of rows: the power of two below
    answers = []
    threads = numba.get_num_threads()
    try:
        for count in sorted({1, min(2, numba.config.NUMBA_NUM_THREADS)}):
            numba.set_num_threads(count)
            x, stats = ppe.SOLVERS["numba"](1e-10, 200).solve(matrix, b, np.zeros(m))
            assert stats.converged and stats.residual <= 1e-10
            assert x == pytest.approx(exact, rel=1e-7, abs=1e-9 * np.abs(exact).max())
            answers.append((x, stats.iterations))
    finally:
        numba.set_num_threads(threads)
    assert all(np.array_equal(x, answers[0][0]) and its == answers[0][1] for x, its in answers)


def test_the_hybrid_residual_reads_back_only_where_a_row_reaches_an_earlier_block(monkeypatch):
    """`_row_layout` finds each row's diagonal and flags the rows with a column in an earlier block,
    as a plain scan of the rows does; with those flags the residual after the forward sweep is
    r - A z, the lower entries of other blocks included (a shuffled numbering, so that many rows
    reach back, and the lattice's order, where only the rows along a block's edge do)."""
    from mps_cli import ppe

    monkeypatch.setattr(ppe, "SMOOTHER_BLOCK_ROWS", 100)
    pos = scattered(900)
    m = 860
    rng = np.random.default_rng(8)
    for order in (np.arange(len(pos)), rng.permutation(len(pos))):
        p = pos[order]
        dirichlet = p[:m, 1] > p[:, 1].max() - 1.5 * L0
        nl = find_neighbors(p, m, 2.1 * L0)
        matrix = build_matrix(p, nl.offsets, nl.indices, m, dirichlet, 0, 2.1 * L0, 0.0, 24.5)
        indptr, columns, values = ppe._unsigned_csr(matrix)
        blocks = ppe.smoother_blocks(m)
        diagonal_at, reaches_back = ppe._row_layout(indptr, columns, blocks)
        assert np.array_equal(diagonal_at, ppe._diagonal_positions(indptr, columns))
        first_of_block = blocks[np.searchsorted(blocks, np.arange(m), side="right") - 1].astype(np.int64)
        expected = [
            bool((matrix.indices[matrix.indptr[i] : matrix.indptr[i + 1]] < first_of_block[i]).any()) for i in range(m)
        ]
        assert np.array_equal(reaches_back, expected) and 0 < sum(expected) < m
        r = rng.normal(size=m)
        z, out = np.empty(m), np.empty(m)
        ppe._forward_sweep_from_zero(indptr, columns, values, diagonal_at, blocks, r, z)
        ppe._hybrid_residual(indptr, columns, values, diagonal_at, blocks, reaches_back, z, out)
        assert out == pytest.approx(r - matrix.tocsr() @ z, rel=1e-9, abs=1e-12 * np.abs(r).max())


def test_a_pressure_solver_leaves_every_blas_library_one_thread():
    """The coarsest level's factorisation runs in BLAS at every hierarchy setup: with a thread per
    core it took 290-550 ms instead of 5-10 ms on a busy 2-core machine (ppe.single_blas_thread)."""
    from threadpoolctl import threadpool_info, threadpool_limits

    from mps_cli.ppe import SOLVERS

    with threadpool_limits(limits=2, user_api="blas"):  # as a fresh process on two cores has it
        SOLVERS["numba"](1e-8, 100)
        blas = [info for info in threadpool_info() if info["user_api"] == "blas"]
        assert blas and all(info["num_threads"] == 1 for info in blas)


@pytest.mark.parametrize(
    ("count", "radius", "max_coarse", "block_rows"),
    [(300, 4.0, 300, 2048), (1200, 2.1, 20, 2048), (1200, 2.1, 300, 250)],
)
def test_multilevel_preconditioner_is_symmetric(count, radius, max_coarse, block_rows, monkeypatch):
    """M = M^T > 0, as CG needs: with plain Gauss-Seidel (one block), and with the hybrid smoother
    in four blocks of about 290 rows, whose backward sweep is the transpose of its forward one."""
    from mps_cli import ppe
    from mps_cli.ppe import SOLVERS

    monkeypatch.setattr(ppe, "SMOOTHER_BLOCK_ROWS", block_rows)
    pos = scattered(count)
    m = count - 40
    dirichlet = pos[:m, 1] > pos[:, 1].max() - 1.5 * L0
    nl = find_neighbors(pos, m, radius * L0)
    matrix = build_matrix(pos, nl.offsets, nl.indices, m, dirichlet, 0, radius * L0, 0.0, 24.5)
    solver = SOLVERS["numba"](1e-8, 100)
    solver.max_coarse = max_coarse
    solver._setup(matrix)
    assert len(solver.levels) == (2 if max_coarse == 300 else 3)  # two levels; and with a middle one
    assert len(ppe.smoother_blocks(m)) - 1 == (4 if block_rows == 250 else 1)
    columns = []
    for k in range(m):
        e = np.zeros(m)
        e[k] = 1.0
        z = solver.precondition(matrix, e)
        columns.append(z)
    M = np.array(columns).T
    assert np.allclose(M, M.T, atol=1e-10 * np.abs(M).max())
    assert np.linalg.eigvalsh(0.5 * (M + M.T)).min() > 0


def test_shifting_band_keeps_the_row_under_the_surface_from_rising_into_it():
    """A still block of lattice (a free surface on top): the surface row keeps only its along-surface
    shift; with `band`, so does the row under it, whose truncated neighbourhood otherwise gives a
    grad C pointing down, and so a shift up into the surface."""
    from mps_cli.neighbors import find_neighbors
    from mps_cli.operators import KERNELS, next_to_free_surface, shifting_displacement

    l0 = 1.0
    ix, iy = np.meshgrid(np.arange(12), np.arange(8))
    position = np.stack([ix.ravel(), iy.ravel()], axis=1).astype(float) * l0
    rows = len(position)
    surface = position[:, 1] == 7 * l0
    velocity = np.ones((rows, 2))  # |u| > 0, so the shift is not zero
    nl = find_neighbors(position, rows, 2.1 * l0)
    n0 = float(sum(2.1 / r - 1 for r in (1, 1, 1, 1, 2**0.5, 2**0.5, 2**0.5, 2**0.5, 2, 2, 2, 2)))  # eq. 3
    kernel = KERNELS["koshizuka"]
    n, f, _, _, grad_c, _ = density_surface_divergence(
        position, velocity, nl.offsets, nl.indices, rows, kernel, 2.1 * l0, n0
    )
    near = next_to_free_surface(position, nl.offsets, nl.indices, rows, surface, 2.1 * l0)
    assert near[position[:, 1] >= 5 * l0].all() and not near[position[:, 1] < 5 * l0].any()
    args = (n, f, grad_c, rows, n0, 20.0, 0.01, l0, 0.1, 0.2, 0.5)
    plain = shifting_displacement(velocity, surface, np.zeros(rows, np.bool_), *args)
    banded = shifting_displacement(velocity, surface, near, *args)
    below = (position[:, 1] == 6 * l0) & (position[:, 0] > 2) & (position[:, 0] < 9)
    assert (plain[below, 1] > 1e-6).all()  # pushed up, into the surface
    assert np.abs(banded[below, 1]).max() < 1e-12  # the band keeps only the along-surface part
    deep = position[:, 1] < 4 * l0
    assert banded[deep] == pytest.approx(plain[deep])  # the interior is untouched


@pytest.mark.parametrize("re", [2.1, 4.0])
def test_aggregation_drops_the_kernels_outer_rings(monkeypatch, re):
    """With every neighbour a strong connection (pyamg's theta = 0) the aggregates take in the
    kernel's outermost rings and the coarse levels come out too coarse: on a jittered 80 x 40
    lattice under a free surface, ppe.STRENGTH needs fewer CG iterations to 1e-8 (10 against 13
    at re = 2.1 l0, 7 against 13 at re = 4 l0)."""
    from mps_cli import ppe

    rng = np.random.default_rng(3)
    xs, ys = np.meshgrid(np.arange(80) * L0, np.arange(40) * L0)
    pos = np.stack([xs.ravel(), ys.ravel()], axis=1) + rng.normal(scale=0.05 * L0, size=(3200, 2))
    dirichlet = pos[:, 1] > 38.5 * L0
    nl = find_neighbors(pos, 3200, re * L0)
    matrix = build_matrix(pos, nl.offsets, nl.indices, 3200, dirichlet, 0, re * L0, 0.0, 24.5)
    b = np.where(dirichlet, 0.0, rng.uniform(0.5, 1.5, 3200))
    iterations = {}
    for name, strength in (("all strong", ("symmetric", {"theta": 0.0})), ("kept", ppe.STRENGTH)):
        monkeypatch.setattr(ppe, "STRENGTH", strength)
        _, stats = ppe.SOLVERS["numba"](1e-8, 200).solve(matrix, b, np.zeros(3200))
        assert stats.converged
        iterations[name] = stats.iterations
    assert iterations["kept"] < iterations["all strong"]


def jittered_lattice_matrix(re: float):
    """The pressure matrix of a jittered 80 x 40 lattice under a free surface (its top row)."""
    rng = np.random.default_rng(3)
    xs, ys = np.meshgrid(np.arange(80) * L0, np.arange(40) * L0)
    pos = np.stack([xs.ravel(), ys.ravel()], axis=1) + rng.normal(scale=0.05 * L0, size=(3200, 2))
    dirichlet = pos[:, 1] > 38.5 * L0
    nl = find_neighbors(pos, 3200, re * L0)
    return build_matrix(pos, nl.offsets, nl.indices, 3200, dirichlet, 0, re * L0, 0.0, 24.5).tocsr().sorted_indices()


@pytest.mark.parametrize("re", [2.1, 4.0])
def test_spectral_radius_estimate_approaches_the_largest_eigenvalue_from_below(re):
    """rho(D^-1 A) of the prolongation smoother, on the finest and the next level, against a dense
    eigenvalue solve: within 0.5 %, and never above it (a Ritz value)."""
    import scipy.sparse as sp

    from mps_cli import ppe

    matrix = jittered_lattice_matrix(re)
    matrices, _, _ = ppe.smoothed_aggregation(matrix, max_levels=2, max_coarse=100)
    for a in matrices:
        diagonal_inverse = 1.0 / a.diagonal()
        exact = np.linalg.eigvals((sp.diags(diagonal_inverse) @ a).toarray()).real.max()
        estimate = ppe.spectral_radius_estimate(a, diagonal_inverse)
        assert 0.995 * exact <= estimate <= exact * (1 + 1e-10)


@pytest.mark.parametrize("re", [2.1, 4.0])
def test_own_smoothed_aggregation_builds_pyamgs_hierarchy(re):
    """The solver's setup follows pyamg's smoothed aggregation (the same strength, aggregation and
    candidate relaxation; its own estimate of rho): the same level sizes, the finest prolongator
    and the first coarse matrix equal to 0.2 % of their largest entries, and each coarse matrix
    symmetric, P^T A P."""
    import pyamg

    from mps_cli import ppe

    matrix = jittered_lattice_matrix(re)
    matrices, prolongators, restrictions = ppe.smoothed_aggregation(matrix, max_levels=12, max_coarse=100)
    np.random.seed(ppe.SETUP_SEED)
    reference = pyamg.smoothed_aggregation_solver(
        matrix, symmetry="symmetric", strength=ppe.STRENGTH, max_levels=12, max_coarse=100
    ).levels
    assert [a.shape[0] for a in matrices] == [level.A.shape[0] for level in reference]
    p, p_ref = prolongators[0], reference[0].P.tocsr()
    assert abs(p - p_ref).max() <= 2e-3 * abs(p_ref).max()
    a1, a1_ref = matrices[1], reference[1].A.tocsr()
    assert abs(a1 - a1_ref).max() <= 2e-3 * abs(a1_ref).max()
    for fine, coarse, prolongator in zip(matrices[:-1], matrices[1:], prolongators, strict=True):
        assert abs(coarse - coarse.T).max() <= 1e-12 * abs(coarse).max()
        assert abs(coarse - prolongator.T @ fine @ prolongator).max() <= 1e-12 * abs(coarse).max()


@pytest.mark.parametrize("re", [2.1, 4.0])
def test_setup_kernels_give_the_hierarchy_of_pyamgs_kernels_and_scipys_products_bit_for_bit(re):
    """Each level as the setup built it with pyamg's strength, aggregation and fit and scipy's
    sparse products (the formulas of `smoothed_aggregation`'s docstring, written out here): the
    same aggregates, and P, P^T and the coarse matrix equal to the last bit, pattern and values."""
    import pyamg
    import scipy.sparse as sp

    from mps_cli import ppe

    matrix = jittered_lattice_matrix(re)
    matrices, prolongators, restrictions = ppe.smoothed_aggregation(matrix, max_levels=12, max_coarse=100)
    candidate = np.ones((matrix.shape[0], 1))
    for a, coarse, p, r in zip(matrices[:-1], matrices[1:], prolongators, restrictions, strict=True):
        strong = pyamg.strength.symmetric_strength_of_connection(a, **ppe.STRENGTH[1])
        aggregates, _ = pyamg.aggregation.standard_aggregation(strong)
        assert aggregates.shape[1] == coarse.shape[0]
        candidate = ppe.relaxed_candidates(a, candidate[:, 0])
        tentative, candidate = pyamg.aggregation.fit_candidates(aggregates, candidate)
        diagonal_inverse = 1.0 / a.diagonal()
        rho = ppe.spectral_radius_estimate(a, diagonal_inverse)
        smoothing = sp.diags(ppe.PROLONGATION_OMEGA / rho * diagonal_inverse) @ a
        p_ref = (sp.csr_matrix(tentative) - smoothing @ sp.csr_matrix(tentative)).tocsr()
        p_ref.sort_indices()
        coarse_ref = (p_ref.T @ (a @ p_ref)).tocsr()
        coarse_ref.sort_indices()
        for ours, theirs in ((p, p_ref), (r, p_ref.T.tocsr().sorted_indices()), (coarse, coarse_ref)):
            assert ours.shape == theirs.shape
            assert np.array_equal(ours.indptr, theirs.indptr)
            assert np.array_equal(ours.indices, theirs.indices)
            assert np.array_equal(ours.data, theirs.data)


def test_aggregates_leave_out_rows_without_strong_neighbours_as_pyamg_does():
    """Dirichlet rows (the diagonal alone) and a row whose couplings are all weak join no
    aggregate (label -1); the labels equal pyamg's on a small graph where all three passes act."""
    import pyamg
    import scipy.sparse as sp

    from mps_cli import amg, ppe

    rng = np.random.default_rng(5)
    n = 60
    dense = np.zeros((n, n))
    for i in range(n):  # a ring with chords: passes 2 and 3 both find nodes left over
        for j in (i + 1, i + 7):
            dense[i, j % n] = dense[j % n, i] = -rng.uniform(0.5, 1.5)
    dense[3, :] = dense[:, 3] = 0.0  # a Dirichlet row: the diagonal alone
    dense[10, :] *= 1e-4  # all of row 10's couplings weak against its diagonal
    dense[:, 10] *= 1e-4
    np.fill_diagonal(dense, 0.0)
    np.fill_diagonal(dense, -dense.sum(axis=1) + 1.0)
    a = sp.csr_matrix(dense)
    label, count = amg.aggregate(*ppe._unsigned_csr(a), ppe.STRENGTH[1]["theta"])
    reference, _ = pyamg.aggregation.standard_aggregation(
        pyamg.strength.symmetric_strength_of_connection(a, **ppe.STRENGTH[1])
    )
    expected = np.full(n, -1)
    rows, columns = reference.nonzero()
    expected[rows] = columns
    assert count == reference.shape[1]
    assert np.array_equal(label, expected)
    assert label[3] == -1 and label[10] == -1


def test_a_system_without_strong_couplings_keeps_a_coarse_level_of_one():
    """Every row Dirichlet (a splash with nothing but surface): no aggregate, and the hierarchy
    gets one coarse unknown that no row reaches, as pyamg's aggregation gives, rather than a
    dense inverse of the whole matrix; the solve is exact in one iteration."""
    import scipy.sparse as sp

    from mps_cli import ppe

    n = 3000
    solver = ppe.SOLVERS["numba"](1e-8, 50)
    x, stats = solver.solve(sp.identity(n, format="csr") * 3.0, np.ones(n), np.zeros(n))
    assert solver.levels == [n, 1]
    assert stats.iterations == 1 and np.allclose(x, 1.0 / 3.0, rtol=1e-12)


def scripted_solver(reuse: int, worth: int):
    """A PressureSolver whose setup is only counted and whose CG takes 5 iterations right after a
    setup and one more every 4 solves after it: the setup rule on its own. `run(count)` solves
    `count` times; `setups` lists the solves (numbered from 0) that set up."""
    import scipy.sparse as sp

    from mps_cli.ppe import PressureSolver

    matrix = sp.identity(4, format="csr")
    b = np.ones(4)

    class Scripted(PressureSolver):
        def _setup(self, matrix):
            self.setups.append(self.solves)

        def _cg(self, matrix, b, x0, b_norm):
            since = self.solves - self.setups[-1]
            self.solves += 1
            return x0, 5 + since // 4, 0.0

        def run(self, count):
            for _ in range(count):
                self.solve(matrix, b, b)

    solver = Scripted(1e-6, 100, reuse, worth)
    solver.setups, solver.solves, solver.matrix = [], 0, matrix
    return solver


def test_an_aged_hierarchy_is_set_up_again_once_its_extra_iterations_sum_to_its_worth():
    """Rent or buy: beyond the first solve's 5 iterations, the solves after a setup take 0, 0, 0,
    1, 1, 1, 1, 2, 2, 2 more: they sum to 10 at the 10th, so with worth 10 the 11th solve after a
    setup sets up again; worth 0 keeps the fixed period, and `reuse` bounds the rule."""
    for reuse, worth, setups in ((100, 10, [0, 11, 22, 33]), (9, 0, [0, 9, 18, 27, 36]), (9, 10, [0, 9, 18, 27, 36])):
        solver = scripted_solver(reuse, worth)
        solver.run(40)
        assert solver.setups == setups, (reuse, worth)


def test_the_setup_rule_goes_on_after_a_restore_as_it_would_have():
    """The counts of `aging`, carried over with the age, give a restored solver the setups of the
    uninterrupted one."""
    whole = scripted_solver(100, 10)
    whole.run(40)
    first = scripted_solver(100, 10)
    first.run(14)
    second = scripted_solver(100, 10)
    second.restore(second.matrix, first.age, first.aging)  # a restore sets up from the saved matrix
    second.setups, second.solves = [11], 14  # ... as of the setup at the 11th solve
    second.run(26)  # (without the counts it would set up at the 16th)
    assert whole.setups == [0, 11, 22, 33]
    assert second.setups == [11, 22, 33]
