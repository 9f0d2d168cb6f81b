"""Initial particles from a case: the fluid lattice, wall and dummy layers, and n0 and lambda.

All particles sit on one square lattice of spacing l0 whose origin is the inner bottom-left corner
of the tank. Wall layer 0 lies on the tank boundary; further wall layers and then the dummy layers
lie outside it, one lattice row each. Fluid particles take the lattice points strictly inside the
walls that fall in a fluid rectangle (x0, x1] x (y0, y1], so that a rectangle holds
(x1 - x0)(y1 - y0) / l0^2 particles: each particle stands for one l0 x l0 cell of fluid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mps_cli.case import Case
from mps_cli.operators import KERNELS, weight_scalar
from mps_cli.particles import DUMMY, FLUID, WALL, Particles

_EPS = 1e-9  # in units of l0: lattice comparisons are made on integers scaled by this


@dataclass(frozen=True)
class LatticeConstants:
    """Number density and Laplacian constants of a full interior lattice (eq. 6 and eq. 8)."""

    n0: float  # number density with r_e = re_pnd
    n0_laplacian: float  # number density with r_e = re_laplacian
    lam: float  # lambda of eq. 8 with r_e = re_laplacian, in m^2


def lattice_constants(kernel: str, re_pnd: float, re_laplacian: float, l0: float) -> LatticeConstants:
    """n0 and lambda summed over a full square lattice around one particle, never typed in.

    n0 = sum_{j != i} w(r_ij),  lambda = sum w r^2 / sum w  (Zhang & Wan 2012, eq. 6 and 8).
    """
    kernel_id = KERNELS[kernel]
    reach = int(np.ceil(max(re_pnd, re_laplacian))) + 1
    offsets = np.arange(-reach, reach + 1)
    dx, dy = np.meshgrid(offsets, offsets)
    r = np.hypot(dx, dy).ravel() * l0
    r = r[r > 0]
    w_pnd = np.array([weight_scalar(kernel_id, x, re_pnd * l0) for x in r])
    w_lap = np.array([weight_scalar(kernel_id, x, re_laplacian * l0) for x in r])
    return LatticeConstants(
        n0=float(w_pnd.sum()),
        n0_laplacian=float(w_lap.sum()),
        lam=float((w_lap * r**2).sum() / w_lap.sum()),
    )


def case_constants(case: Case) -> LatticeConstants:
    """n0 and lambda for the case's kernel, radii and spacing."""
    m = case.method
    return lattice_constants(m.kernel, m.re_pnd, m.re_laplacian, case.particles.spacing)


def _rectangle_ring(x0: int, y0: int, x1: int, y1: int, closed: bool, top: int) -> list[tuple[int, int]]:
    """Lattice points on the outline of [x0, x1] x [y0, y1]; an open ring stops its sides at `top`."""
    points = [(x, y0) for x in range(x0, x1 + 1)]
    side_top = y1 - 1 if closed else top
    points += [(x0, y) for y in range(y0 + 1, side_top + 1)]
    points += [(x1, y) for y in range(y0 + 1, side_top + 1)]
    if closed:
        points += [(x, y1) for x in range(x0, x1 + 1)]
    return points


def boundary_layers(case: Case) -> tuple[np.ndarray, np.ndarray]:
    """Lattice indices (M, 2) of the wall and dummy layers and their kinds, wall layers first."""
    l0 = case.particles.spacing
    nx = round(case.tank.length / l0)
    ny = round(case.tank.height / l0)
    points: list[tuple[int, int]] = []
    kinds: list[int] = []
    layers = case.particles.wall_layers + case.dummy_layers
    for k in range(layers):
        ring = _rectangle_ring(-k, -k, nx + k, ny + k, case.tank.closed, top=ny)
        points += ring
        kinds += [WALL if k < case.particles.wall_layers else DUMMY] * len(ring)
    return np.array(points, dtype=np.int64).reshape(-1, 2), np.array(kinds, dtype=np.int8)


def fluid_lattice(case: Case) -> np.ndarray:
    """Lattice indices (F, 2) of the fluid: points strictly inside the walls in some block."""
    l0 = case.particles.spacing
    nx = round(case.tank.length / l0)
    ny = round(case.tank.height / l0)
    ix, iy = np.meshgrid(np.arange(1, nx), np.arange(1, ny), indexing="xy")
    ix, iy = ix.ravel(), iy.ravel()
    inside = np.zeros(ix.shape, dtype=bool)
    if case.fluid.surface_slope != 0.0:  # a tilted surface over the whole floor
        inside = iy <= case.surface_height(ix * l0) / l0 + _EPS
        return np.stack([ix[inside], iy[inside]], axis=1).astype(np.int64)
    for x0, x1, y0, y1 in case.fluid_blocks:
        # (x0, x1] in units of l0, with a tolerance so that x1 = 20 l0 keeps the 20th point.
        inside |= (ix > x0 / l0 + _EPS) & (ix <= x1 / l0 + _EPS) & (iy > y0 / l0 + _EPS) & (iy <= y1 / l0 + _EPS)
    return np.stack([ix[inside], iy[inside]], axis=1).astype(np.int64)


def initial_particles(case: Case) -> Particles:
    """All particles at t = 0 in tank coordinates (the tank starts at rest at its reference pose).

    Fluid starts at rest with hydrostatic pressure rho g (depth - y), which spares the first steps
    an impulsive start; the solver recomputes it at the first step anyway.
    """
    l0 = case.particles.spacing
    fluid = fluid_lattice(case)
    boundary, boundary_kinds = boundary_layers(case)
    lattice = np.concatenate([fluid, boundary]).astype(np.float64)
    kind = np.concatenate([np.full(len(fluid), FLUID, dtype=np.int8), boundary_kinds])
    position = lattice * l0
    count = len(kind)
    pressure = np.zeros(count)
    is_fluid = kind == FLUID
    top = case.surface_height(position[is_fluid, 0])
    pressure[is_fluid] = case.fluid.density * case.fluid.gravity * np.maximum(top - position[is_fluid, 1], 0.0)
    return Particles(
        position=position.copy(),
        velocity=np.zeros((count, 2)),
        pressure=pressure,
        kind=kind,
        surface=np.zeros(count, dtype=bool),
        body_position=position.copy(),
        escape_time=np.full(count, np.nan),
    )


def particle_counts(particles: Particles) -> dict[str, int]:
    return {
        "fluid": particles.count_of(FLUID),
        "wall": particles.count_of(WALL),
        "dummy": particles.count_of(DUMMY),
        "total": particles.count,
    }
