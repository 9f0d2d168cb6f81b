"""Cell-list neighbour search (Numba): neighbour lists in compressed-row form.

Particles are binned into square cells of side >= radius, so every neighbour of particle i lies in
the 3 x 3 cells around i's cell. The list of i is `indices[offsets[i]:offsets[i+1]]`: all j != i with
|r_j - r_i| < radius. Only the first `rows` particles (fluid and wall) get a list of their own; every
particle, dummies included, can appear as a neighbour.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from numba import njit, prange


@dataclass
class NeighborList:
    offsets: np.ndarray  # (rows + 1,) int64
    indices: np.ndarray  # (offsets[-1],) int32
    radius: float

    @property
    def rows(self) -> int:
        return int(self.offsets.shape[0] - 1)


@njit(cache=True)
def _bin_particles(position, cell_size, active):
    """Counting sort of the active particles into cells; returns the grid and the particles by cell."""
    n = position.shape[0]
    first = 0
    while not active[first]:
        first += 1
    x_min = position[first, 0]
    y_min = position[first, 1]
    x_max = x_min
    y_max = y_min
    for i in range(n):
        if not active[i]:
            continue
        x_min = min(x_min, position[i, 0])
        x_max = max(x_max, position[i, 0])
        y_min = min(y_min, position[i, 1])
        y_max = max(y_max, position[i, 1])
    ncx = int((x_max - x_min) / cell_size) + 1
    ncy = int((y_max - y_min) / cell_size) + 1
    cell_of = np.full(n, -1, np.int64)
    counts = np.zeros(ncx * ncy + 1, np.int64)
    for i in range(n):
        if not active[i]:
            continue
        cx = int((position[i, 0] - x_min) / cell_size)
        cy = int((position[i, 1] - y_min) / cell_size)
        c = cy * ncx + cx
        cell_of[i] = c
        counts[c + 1] += 1
    cell_start = np.cumsum(counts)
    fill = cell_start[:-1].copy()
    ordered = np.empty(cell_start[-1], np.int64)
    for i in range(n):
        c = cell_of[i]
        if c < 0:
            continue
        ordered[fill[c]] = i
        fill[c] += 1
    return x_min, y_min, ncx, ncy, cell_start, ordered


@njit(cache=True)
def _scan_row(i, position, r2, x_min, y_min, cell_size, ncx, ncy, cell_start, ordered, out, start, write):
    """Count (and, if `write`, store from `start`) the neighbours of particle i."""
    xi = position[i, 0]
    yi = position[i, 1]
    cx = int((xi - x_min) / cell_size)
    cy = int((yi - y_min) / cell_size)
    found = 0
    for gy in range(max(cy - 1, 0), min(cy + 2, ncy)):
        for gx in range(max(cx - 1, 0), min(cx + 2, ncx)):
            c = gy * ncx + gx
            for k in range(cell_start[c], cell_start[c + 1]):
                j = ordered[k]
                if j == i:
                    continue
                dx = position[j, 0] - xi
                dy = position[j, 1] - yi
                if dx * dx + dy * dy < r2:
                    if write:
                        out[start + found] = j
                    found += 1
    return found


@njit(cache=True, parallel=True)
def neighbor_csr(position, rows, radius, active):
    """Neighbour lists of particles 0..rows-1 within `radius` among all active particles (count,
    then fill). An inactive particle (one that left the computation) has no list and is no one's
    neighbour."""
    x_min, y_min, ncx, ncy, cell_start, ordered = _bin_particles(position, radius, active)
    r2 = radius * radius
    counts = np.zeros(rows, np.int64)
    nothing = np.empty(0, np.int32)
    for i in prange(rows):
        if active[i]:
            counts[i] = _scan_row(
                i, position, r2, x_min, y_min, radius, ncx, ncy, cell_start, ordered, nothing, 0, False
            )
    offsets = np.zeros(rows + 1, np.int64)
    offsets[1:] = np.cumsum(counts)
    indices = np.empty(offsets[rows], np.int32)
    for i in prange(rows):
        if active[i]:
            _scan_row(i, position, r2, x_min, y_min, radius, ncx, ncy, cell_start, ordered, indices, offsets[i], True)
    return offsets, indices


def find_neighbors(position: np.ndarray, rows: int, radius: float, active: np.ndarray | None = None) -> NeighborList:
    """Neighbour lists within `radius` (m) for particles 0..rows-1 (`active`: default all)."""
    if active is None:
        active = np.ones(position.shape[0], np.bool_)
    offsets, indices = neighbor_csr(position, rows, radius, active)
    return NeighborList(offsets, indices, radius)


def brute_force_neighbors(position: np.ndarray, rows: int, radius: float) -> list[set[int]]:
    """Plain NumPy O(N^2) reference of `find_neighbors`, for tests."""
    result = []
    for i in range(rows):
        r = np.hypot(*(position - position[i]).T)
        close = np.flatnonzero(r < radius)
        result.append(set(int(j) for j in close if j != i))
    return result


def set_threads(count: int) -> None:
    """Numba threads for the parallel kernels (a sweep divides the cores among its runs)."""
    numba.set_num_threads(max(1, min(count, numba.config.NUMBA_NUM_THREADS)))
