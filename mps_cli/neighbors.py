"""Cell-list neighbour search (Numba): neighbour lists in compressed-row form.

Particles are binned into square cells of side radius / 2, so every neighbour of particle i lies
in the 5 x 5 cells around i's cell (a quarter fewer candidates than 3 x 3 cells of the full radius).
The list of i is `indices[offsets[i]:offsets[i+1]]`: all j != i with |r_j - r_i| < radius, in no
particular order. Only the first `rows` particles (fluid and wall) get a list of their own; every
particle, dummies included, can appear as a neighbour.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from numba import prange

from mps_cli.jit import compiled


@dataclass
class NeighborList:
    offsets: np.ndarray  # (rows + 1,) uint64
    indices: np.ndarray  # (offsets[-1],) uint32
    radius: float
    longest: int  # entries of the longest row

    @property
    def rows(self) -> int:
        return int(self.offsets.shape[0] - 1)

    def next_capacity(self) -> int:
        """Row slots for the next search: the longest row now, with room for a quarter more."""
        return max(ROW_CAPACITY, self.longest + self.longest // 4 + 4)


# Why unsigned: Numba lets a signed index count from the end of an array, so every a[k] with a
# signed k carries a test for k < 0. With unsigned offsets and indices the test disappears and a
# pair loop runs 2-3 times faster (measured on a CSR product: 1.05 -> 0.33 ms for 0.34 M entries).
OFFSET = np.uint64
INDEX = np.uint32
CELL_REACH = 2  # cells of side radius / CELL_REACH: (2 CELL_REACH + 1)^2 cells hold every neighbour
ROW_CAPACITY = 48  # neighbour slots per row on a first try (a square lattice at 2.6 l0 fills 20)


@compiled()
def _bin_particles(position, cell_size, active):
    """Counting sort of the active particles into square cells of side `cell_size`.

    Returns the grid's width and height in cells, `cell_start` (cell c = cy * ncx + cx holds
    `ordered[cell_start[c]:cell_start[c + 1]]`), each particle's cell (-1 when inactive), and the
    positions in that order (`ordered_x`, `ordered_y`), so that the search reads each candidate strip
    as one contiguous run."""
    n = position.shape[0]
    x_min = np.inf
    y_min = np.inf
    x_max = -np.inf
    y_max = -np.inf
    for i in range(n):
        if active[i]:
            x_min = min(x_min, position[i, 0])
            x_max = max(x_max, position[i, 0])
            y_min = min(y_min, position[i, 1])
            y_max = max(y_max, position[i, 1])
    ncx = int((x_max - x_min) / cell_size) + 1
    ncy = int((y_max - y_min) / cell_size) + 1
    cell_of = np.full(n, -1, np.int64)
    cell_start = np.zeros(ncx * ncy + 1, np.int64)
    for i in range(n):
        if active[i]:
            c = int((position[i, 1] - y_min) / cell_size) * ncx + int((position[i, 0] - x_min) / cell_size)
            cell_of[i] = c
            cell_start[c + 1] += 1
    for c in range(ncx * ncy):
        cell_start[c + 1] += cell_start[c]
    fill = cell_start[:-1].copy()
    ordered = np.empty(cell_start[-1], INDEX)
    ordered_x = np.empty(cell_start[-1])
    ordered_y = np.empty(cell_start[-1])
    for i in range(n):
        c = cell_of[i]
        if c >= 0:
            k = fill[c]
            ordered[k] = i
            ordered_x[k] = position[i, 0]
            ordered_y[k] = position[i, 1]
            fill[c] = k + 1
    return ncx, ncy, cell_start, ordered, cell_of, ordered_x, ordered_y


@compiled(parallel=True)
def _fill_rows(position, rows, radius, reach, cell_start, ordered, ordered_x, ordered_y, cell_of, ncx, ncy, capacity,
               slots, counts):  # fmt: skip
    """Neighbours of each row into `capacity` slots per row (one distance test per candidate pair),
    in cell order. A row with more neighbours than slots gets its true count in
    `counts` and only its first `capacity` slots filled: the caller then retries with more."""
    r2 = radius * radius
    for i in prange(rows):
        c = cell_of[i]
        if c < 0:
            continue
        cx = c % ncx
        cy = c // ncx
        xi = position[i, 0]
        yi = position[i, 1]
        me = INDEX(i)
        # Unsigned slot arithmetic, as for the lists' indices (above): with a signed slot every
        # candidate's write carried a test for an index counting from the end. With the positions
        # read in cell order too, a search takes 0.81-0.83 of its time for the paper's 4 l0 list
        # and 0.90-0.94 for the default's 2.6 l0 (case 1, one and two threads).
        found = OFFSET(0)
        base = OFFSET(i) * OFFSET(capacity)
        last = base + OFFSET(capacity - 1)
        lo = max(cx - reach, 0)
        hi = min(cx + reach, ncx - 1)
        for gy in range(max(cy - reach, 0), min(cy + reach + 1, ncy)):
            # Cells gx = cx-reach..cx+reach of one grid row are one contiguous strip of `ordered`.
            for k in range(OFFSET(cell_start[gy * ncx + lo]), OFFSET(cell_start[gy * ncx + hi + 1])):
                j = ordered[k]
                dx = ordered_x[k] - xi
                dy = ordered_y[k] - yi
                # Branch-free append: write every candidate, advance only past a neighbour (whether a
                # candidate is one cannot be predicted). An overflowing row keeps writing its last
                # slot and is redone with more room.
                slots[min(base + found, last)] = j
                found += OFFSET((dx * dx + dy * dy < r2) & (j != me))
        counts[i] = found


@compiled(parallel=True)
def _compacted(source, row_start, counts):
    """Compressed rows (offsets, indices, longest row) from rows stored with gaps: row i's counts[i]
    entries are read from source[row_start[i]:] and written to indices[offsets[i]:]. One call for
    the prefix sum, the allocation and the copy (as NumPy lines they cost 50 us a list in the time
    loop, where their Python runs cold)."""
    rows = counts.shape[0]
    offsets = np.zeros(rows + 1, OFFSET)
    longest = 0
    for i in range(rows):
        offsets[i + 1] = offsets[i] + OFFSET(counts[i])
        longest = max(longest, np.int64(counts[i]))
    indices = np.empty(offsets[rows], INDEX)
    for i in prange(rows):
        read = OFFSET(row_start[i])
        for k in range(offsets[i], offsets[i + 1]):
            indices[k] = source[read]
            read += OFFSET(1)
    return offsets, indices, longest


@compiled(parallel=True)
def _keep_within(position, offsets, indices, radius):
    """The compressed rows (offsets, indices, longest row) of the neighbours of each row of
    (offsets, indices) still within `radius`, in their order."""
    r2 = radius * radius
    rows = offsets.shape[0] - 1
    kept = np.empty_like(indices)
    counts = np.zeros(rows, OFFSET)
    for i in prange(rows):
        xi = position[i, 0]
        yi = position[i, 1]
        fill = offsets[i]
        for k in range(offsets[i], offsets[i + 1]):
            j = indices[k]
            dx = position[j, 0] - xi
            dy = position[j, 1] - yi
            kept[fill] = j
            fill += OFFSET(dx * dx + dy * dy < r2)
        counts[i] = fill - offsets[i]
    return _compacted(kept, offsets, counts)


def neighbors_within(nl: NeighborList, position: np.ndarray, radius: float) -> NeighborList:
    """The pairs of `nl` closer than `radius` at `position`: a shorter list for the sums whose kernel
    radius is below the list's (the list's skin covers the move within a step; at the moved
    positions a pair beyond r_e adds nothing to any sum). Rows keep their order."""
    offsets, indices, longest = _keep_within(position, nl.offsets, nl.indices, radius)
    return NeighborList(offsets, indices, radius, int(longest))


@compiled()
def separation_change(position, origin):
    """A bound on how far any pair's separation vector has moved since the particles were at
    `origin`: with d = position - origin, |d_i - d_j| <= sqrt(range(d_x)^2 + range(d_y)^2), the
    ranges of the displacements' components over all particles. A motion that moves every particle
    alike, as a swaying tank moves its walls, changes no separation and costs nothing here."""
    low_x = np.inf
    high_x = -np.inf
    low_y = np.inf
    high_y = -np.inf
    for i in range(position.shape[0]):
        dx = position[i, 0] - origin[i, 0]
        dy = position[i, 1] - origin[i, 1]
        low_x = min(low_x, dx)
        high_x = max(high_x, dx)
        low_y = min(low_y, dy)
        high_y = max(high_y, dy)
    if position.shape[0] == 0:
        return 0.0
    return math.sqrt((high_x - low_x) ** 2 + (high_y - low_y) ** 2)


def find_neighbors(
    position: np.ndarray,
    rows: int,
    radius: float,
    active: np.ndarray | None = None,
    capacity: int = ROW_CAPACITY,
) -> NeighborList:
    """Neighbour lists within `radius` (m) of particles 0..rows-1 among all active particles
    (`active`: default all). An inactive particle (one that left the computation) has no list and is
    no one's neighbour. `capacity` is the number of slots per row tried first; a time loop passes
    a little more than the last step's longest row."""
    if active is None:
        active = np.ones(position.shape[0], np.bool_)
    if not active.any():
        return NeighborList(np.zeros(rows + 1, OFFSET), np.zeros(0, INDEX), radius, 0)
    ncx, ncy, cell_start, ordered, cell_of, ordered_x, ordered_y = _bin_particles(position, radius / CELL_REACH, active)
    counts = np.zeros(rows, np.int64)
    while True:
        slots = np.empty(rows * capacity, INDEX)
        counts[:] = 0
        _fill_rows(
            position, rows, radius, CELL_REACH, cell_start, ordered, ordered_x, ordered_y, cell_of, ncx, ncy, capacity,
            slots, counts,
        )  # fmt: skip
        most = int(counts.max(initial=0))
        if most < capacity:
            break
        capacity = 2 * most  # crowded rows (a splash squeezed against a wall): once more, with room
    offsets, indices, longest = _compacted(slots, np.arange(rows, dtype=OFFSET) * OFFSET(capacity), counts)
    return NeighborList(offsets, indices, radius, int(longest))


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
