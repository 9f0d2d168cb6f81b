"""The sparse kernels of the smoothed-aggregation setup (Numba): aggregates, the tentative and the
smoothed prolongator, sparse products and transposes.

They do what pyamg's strength, aggregation and fit kernels and scipy's sparse products do in
`ppe.smoothed_aggregation`, with the same arithmetic in the same order, so the hierarchy is the
same to the last bit; but without the Python and the format conversions between them, and with the
rows of a product shared among the threads (each row is summed by one thread, in one order, so
the result does not depend on the thread count). In scipy and pyamg those steps took 70 % of a
setup's time (case 1's developed flow, l0 = 3 mm, one thread: strength and aggregation 1.4 ms,
the fit 0.6, smoothing P 2.1, the two products 2.7, the transpose 0.3, of 10.0 ms); here 2.4 ms
of 6.4 (aggregation 0.36, P 0.6, A P 1.25, P^T (A P) 0.42, the transposes 0.26). The sparse
products run at about 4 ns per multiply-add: the test of whether a column was reached already
and the accumulation into it, not the arithmetic, set their pace.

Matrices are CSR triples (indptr, columns, values). The aggregation follows Vanek, Mandel &
Brezina (1996), as pyamg's `standard_aggregation` does: strong connections |a_ij|^2 >= theta^2
|a_ii| |a_jj|; pass 1 makes an aggregate of each node whose strong neighbours are all free, with
them; pass 2 puts each node left into the aggregate of its first strong neighbour that has one;
pass 3 makes aggregates of what is left, each node with its free strong neighbours. A node without
strong neighbours (a Dirichlet row) stays out of every aggregate (label -1).
"""

from __future__ import annotations

import numpy as np
from numba import prange

from mps_cli.jit import compiled
from mps_cli.neighbors import INDEX, OFFSET  # unsigned: Numba drops its negative-index test

ZERO = OFFSET(0)  # unsigned counters: uint64 + int64 is a float in Numba
ONE = OFFSET(1)
ROWS_PER_TASK = 512  # rows of a product per parallel task: each task keeps its own marker arrays


@compiled()
def aggregate(indptr, columns, values, theta):
    """Labels of the aggregates (0, 1, ...; -1: none) of the strong-connection graph of A, and
    their number. See the module's docstring for the three passes."""
    n = indptr.shape[0] - 1
    size = np.empty(n)
    for i in range(n):
        d = 0.0
        for k in range(indptr[i], indptr[i + 1]):
            if columns[k] == i:
                d += values[k]
        size[i] = abs(d)
    theta2 = theta * theta
    # Mark the strong off-diagonal entries once (the test as pyamg writes it: a_ij^2 >= (theta^2
    # |a_ii|) |a_jj|, so a connection on the boundary falls the same way).
    strong = np.zeros(indptr[n], np.bool_)
    for i in range(n):
        scaled = theta2 * size[i]
        for k in range(indptr[i], indptr[i + 1]):
            j = columns[k]
            strong[k] = j != i and values[k] * values[k] >= scaled * size[j]
    # Working labels: 0 free, > 0 an aggregate of pass 1 (numbered from 1), < 0 joined in pass 2
    # (minus the aggregate's number), -n isolated.
    label = np.zeros(n, np.int64)
    count = 1
    for i in range(n):
        if label[i] != 0:
            continue
        connected = False
        taken = False
        for k in range(indptr[i], indptr[i + 1]):
            if strong[k]:
                connected = True
                if label[columns[k]] != 0:
                    taken = True
                    break
        if not connected:
            label[i] = -n
        elif not taken:
            label[i] = count
            for k in range(indptr[i], indptr[i + 1]):
                if strong[k]:
                    label[columns[k]] = count
            count += 1
    for i in range(n):
        if label[i] != 0:
            continue
        for k in range(indptr[i], indptr[i + 1]):
            if strong[k] and label[columns[k]] > 0:
                label[i] = -label[columns[k]]
                break
    count -= 1  # aggregates of pass 1, now numbered from 0
    for i in range(n):
        li = label[i]
        if li != 0:
            label[i] = -1 if li == -n else (li - 1 if li > 0 else -li - 1)
            continue
        label[i] = count
        for k in range(indptr[i], indptr[i + 1]):
            if strong[k] and label[columns[k]] == 0:
                label[columns[k]] = count
        count += 1
    return label, count


@compiled()
def fit_tentative(label, count, candidate):
    """The tentative prolongator T (row i: t_i in column label[i]) that carries the candidate B on
    each aggregate, with orthonormal columns: t_i = B_i / ||B_J||, the coarse candidate ||B_J||
    (an aggregate where B vanishes: zeros)."""
    norm2 = np.zeros(count)
    for i in range(label.shape[0]):
        if label[i] >= 0:
            norm2[label[i]] += candidate[i] * candidate[i]
    coarse = np.sqrt(norm2)
    t = np.zeros(label.shape[0])
    for i in range(label.shape[0]):
        group = label[i]
        if group >= 0 and coarse[group] > 0.0:
            t[i] = candidate[i] * (1.0 / coarse[group])
    for group in range(count):  # as pyamg: a norm that is not positive (NaN too) gives 0
        if not coarse[group] > 0.0:
            coarse[group] = 0.0
    return t, coarse


@compiled(parallel=True)
def _smooth_rows(indptr, columns, values, label, t, count, weight, fill, out_columns, out_values, tasks):
    """Row i of P = T - weight D^-1 A T, written from indptr[i] (a row of P has at most as many
    entries as the row of A): the sum over the row's entries in decreasing column order, as the
    scaled matrix that scipy forms first stores them. Exact zeros are dropped."""
    for task in prange(tasks.shape[0] - 1):
        acc = np.zeros(count)
        seen = np.full(count, -1, np.int64)
        for i in range(tasks[task], tasks[task + 1]):
            start = OFFSET(indptr[i])
            end = OFFSET(indptr[i + 1])
            n_cols = ZERO
            diagonal = 0.0
            for k in range(start, end):
                if columns[k] == i:
                    diagonal = values[k]
            scale = weight * (1.0 / diagonal)
            for back in range(end - start):
                k = end - ONE - back
                group = label[columns[k]]
                if group < 0:
                    continue
                product = (scale * values[k]) * t[columns[k]]
                if seen[group] != i:
                    seen[group] = i
                    acc[group] = product
                    out_columns[start + n_cols] = group
                    n_cols += ONE
                else:
                    acc[group] += product
            kept = ZERO
            own = label[i]
            for q in range(n_cols):
                group = out_columns[start + q]
                v = t[i] - acc[group] if group == own else -acc[group]
                if v != 0.0:
                    out_columns[start + kept] = group
                    out_values[start + kept] = v
                    kept += ONE
            fill[i] = kept


@compiled(parallel=True)
def _compact(indptr, fill, columns, values, out_indptr, out_columns, out_values):
    """Rows stored with gaps (row i: fill[i] entries from indptr[i]) into compressed rows."""
    for i in prange(fill.shape[0]):
        src = indptr[i]
        for q in range(fill[i]):
            out_columns[out_indptr[i] + q] = columns[src + q]
            out_values[out_indptr[i] + q] = values[src + q]


def _tasks(rows: int) -> np.ndarray:
    """Row ranges of the parallel tasks: fixed by the row count, not by the threads."""
    return np.append(np.arange(0, rows, ROWS_PER_TASK), rows).astype(np.int64)


def smoothed_prolongator(indptr, columns, values, label, t, count, weight):
    """P = (I - weight D^-1 A) T for the tentative T of `fit_tentative`, as CSR with the columns
    of each row in no particular order (`transpose` twice sorts them)."""
    rows = indptr.shape[0] - 1
    fill = np.zeros(rows, OFFSET)
    scratch_columns = np.empty(int(indptr[-1]), INDEX)
    scratch_values = np.empty(int(indptr[-1]))
    _smooth_rows(indptr, columns, values, label, t, count, weight, fill, scratch_columns, scratch_values, _tasks(rows))
    return _compacted(indptr, fill, scratch_columns, scratch_values)


@compiled(parallel=True)
def _product_fill(a_ptr, a_col, a_val, b_ptr, b_col, b_val, n_cols, tasks, room, fill, c_col, c_val):
    """Row i of C = A B, written from room[i]: sum_k a_ik b_kj over the row of A in its order, as
    scipy sums it; the columns in the order first reached, their number in fill[i]."""
    for task in prange(tasks.shape[0] - 1):
        acc = np.zeros(n_cols)
        seen = np.full(n_cols, -1, np.int64)
        for i in range(tasks[task], tasks[task + 1]):
            start = room[i]
            found = ZERO
            for k in range(a_ptr[i], a_ptr[i + 1]):
                j = a_col[k]
                a = a_val[k]
                for q in range(b_ptr[j], b_ptr[j + 1]):
                    c = b_col[q]
                    if seen[c] != i:
                        seen[c] = i
                        acc[c] = a * b_val[q]
                        c_col[start + found] = c
                        found += ONE
                    else:
                        acc[c] += a * b_val[q]
            for q in range(found):
                c_val[start + q] = acc[c_col[start + q]]
            fill[i] = found


@compiled(parallel=True)
def _room(a_ptr, a_col, b_ptr, room):
    """An upper bound of each row's entries in A B: the entries of the rows of B it reaches."""
    for i in prange(a_ptr.shape[0] - 1):
        total = ZERO
        for k in range(a_ptr[i], a_ptr[i + 1]):
            j = a_col[k]
            total += OFFSET(b_ptr[j + ONE] - b_ptr[j])
        room[i + 1] = total


def product(a, b, n_cols: int):
    """C = A B of two CSR triples, B with `n_cols` columns (Gustavson's row-by-row product, each
    row into the room its upper bound leaves, then compacted). The columns of each row are left
    in the order first reached. Entries that cancel to zero are kept: the pattern is A B's."""
    a_ptr, a_col, a_val = a
    b_ptr, b_col, b_val = b
    rows = a_ptr.shape[0] - 1
    room = np.zeros(rows + 1, OFFSET)
    _room(a_ptr, a_col, b_ptr, room)
    np.cumsum(room, out=room)
    fill = np.zeros(rows, OFFSET)
    scratch_col = np.empty(int(room[-1]), INDEX)
    scratch_val = np.empty(int(room[-1]))
    _product_fill(a_ptr, a_col, a_val, b_ptr, b_col, b_val, n_cols, _tasks(rows), room, fill, scratch_col, scratch_val)
    return _compacted(room, fill, scratch_col, scratch_val)


def _compacted(room, fill, columns, values):
    """Compressed rows of rows stored with gaps (row i: fill[i] entries from room[i])."""
    indptr = np.zeros(fill.shape[0] + 1, OFFSET)
    np.cumsum(fill, out=indptr[1:])
    out_columns = np.empty(int(indptr[-1]), INDEX)
    out_values = np.empty(int(indptr[-1]))
    _compact(room, fill, columns, values, indptr, out_columns, out_values)
    return indptr, out_columns, out_values


@compiled()
def transpose(indptr, columns, values, n_cols):
    """A^T as CSR, each row's columns in increasing order (a counting sort by column)."""
    rows = indptr.shape[0] - 1
    t_ptr = np.zeros(n_cols + 1, OFFSET)
    for k in range(indptr[rows]):
        t_ptr[columns[k] + ONE] += ONE
    for c in range(n_cols):
        t_ptr[c + 1] += t_ptr[c]
    fill = t_ptr[:-1].copy()
    t_col = np.empty(indptr[rows], INDEX)
    t_val = np.empty(indptr[rows])
    for i in range(rows):
        for k in range(indptr[i], indptr[i + 1]):
            c = columns[k]
            t_col[fill[c]] = i
            t_val[fill[c]] = values[k]
            fill[c] += ONE
    return t_ptr, t_col, t_val


@compiled()
def drop_zeros(indptr, columns, values):
    """The entries that are not exactly zero, as scipy's products keep them."""
    rows = indptr.shape[0] - 1
    out_ptr = np.zeros(rows + 1, OFFSET)
    out_col = np.empty(indptr[rows], INDEX)
    out_val = np.empty(indptr[rows])
    n = ZERO
    for i in range(rows):
        for k in range(indptr[i], indptr[i + 1]):
            if values[k] != 0.0:
                out_col[n] = columns[k]
                out_val[n] = values[k]
                n += ONE
        out_ptr[i + 1] = n
    return out_ptr, out_col[:n], out_val[:n]
