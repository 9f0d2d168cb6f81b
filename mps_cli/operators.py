"""MPS particle operators (Numba): weights, number density, gradient, Laplacian, divergence, surface.

Zhang & Wan (2012), section 2; D = 2 and sums run over neighbours j != i with r_ij < r_e. Every
kernel takes arrays and scalars only: positions (N, 2), a neighbour list in compressed-row form
(`offsets`, `indices`, see `neighbors.py`), the number of rows to compute, and the method's
scalars. Integer codes select the variant, so the standard and the improved MPS share one kernel.
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from mps_cli.jit import compiled

DIM = 2

KERNELS = {"zhang-wan": 0, "koshizuka": 1}
"""Weight functions: eq. 4, non-singular (0), and eq. 3, Koshizuka (1)."""
GRADIENTS = {"sum": 0, "min": 1, "corrected": 2, "corrected-sum": 3}
"""Pressure gradients: (p_j + p_i) of eq. 5 (0), the standard (p_j - min p) (1), and with the
corrective matrix C_i^-1: of (p_j - p_i) (2) or of eq. 5's (p_j + p_i) (3)."""
SURFACE_TESTS = {"vector": 0, "pnd": 1}
"""Free-surface tests: |F| > alpha in the n* window of eq. 15-17 (0), and n* < beta n0 (1)."""

_KOSHIZUKA_FLOOR = 1e-6  # r / r_e below which eq. 3 is evaluated at the floor, not at infinity


@compiled()
def weight(kernel, r, re):
    """w(r): eq. 4, r_e / (0.85 r + 0.15 r_e) - 1, or eq. 3, r_e / r - 1; zero for r >= r_e."""
    if r >= re:
        return 0.0
    if kernel == 0:
        return re / (0.85 * r + 0.15 * re) - 1.0
    return re / max(r, _KOSHIZUKA_FLOOR * re) - 1.0


def weight_scalar(kernel: int, r: float, re: float) -> float:
    """The weight for plain Python callers (lattice constants, probes)."""
    return float(weight(kernel, r, re))


@compiled()
def weight_and_reciprocal(kernel, r, re):
    """w(r) and 1/r for 0 < r < r_e, with one division: the pair sums need both, and a division
    costs as much as the rest of a pair's arithmetic. For eq. 4, with d = 0.85 r + 0.15 r_e and
    q = 1/(r d): w = r_e r q - 1 and 1/r = d q (the same values as r_e/d - 1 and 1/r, to round-off)."""
    if kernel == 0:
        d = 0.85 * r + 0.15 * re
        q = 1.0 / (r * d)
        return re * r * q - 1.0, d * q
    inverse = 1.0 / r
    return re * min(inverse, 1.0 / (_KOSHIZUKA_FLOOR * re)) - 1.0, inverse


@compiled(parallel=True, fused=True)
def density_surface_divergence(position, velocity, offsets, indices, rows, kernel, re, n0):
    """Four sums over the neighbours within r_e, in one pass over the neighbour list:

    n_i = sum_j w(r_ij)                                        number density, eq. 6
    F_i = D/n0 sum_j (r_i - r_j)/r_ij w(r_ij)                  surface vector, eq. 16
    <div u>_i = D/n0 sum_j (u_j - u_i).(r_j - r_i)/r_ij^2 w(r_ij)   velocity divergence
    grad C_i = D/n0 sum_j (r_j - r_i)/r_ij^2 w(r_ij)           concentration gradient (shifting)

    F points out of the fluid at a free surface and vanishes inside a full, regular neighbourhood;
    so does grad C, the MPS gradient of n/n0 (see `shifting_displacement`). Also returns the number
    of neighbours within r_e (12 inside a square lattice with r_e = 2.1 l0), and each pair's
    w(r_ij) / r_ij^2 in list order (0 for a pair beyond r_e; the pairs of the first `rows` rows):
    the corrected gradient at the same positions reads them instead of taking a square root and a
    division per pair again.
    """
    n = np.zeros(rows)
    f = np.zeros((rows, 2))
    div = np.zeros(rows)
    count = np.zeros(rows, np.int32)
    grad_c = np.zeros((rows, 2))
    pair_w_r2 = np.empty(indices.shape[0])
    re2 = re * re
    for i in prange(rows):
        total = 0.0
        fx = 0.0
        fy = 0.0
        d = 0.0
        cx = 0.0
        cy = 0.0
        inside = 0
        xi = position[i, 0]
        yi = position[i, 1]
        ui = velocity[i, 0]
        vi = velocity[i, 1]
        for k in range(offsets[i], offsets[i + 1]):
            j = indices[k]
            dx = position[j, 0] - xi
            dy = position[j, 1] - yi
            r2 = dx * dx + dy * dy
            if r2 >= re2 or r2 == 0.0:
                pair_w_r2[k] = 0.0
                continue
            w, inverse = weight_and_reciprocal(kernel, math.sqrt(r2), re)
            inside += 1
            total += w
            along = w * inverse  # w / r
            fx -= dx * along
            fy -= dy * along
            along *= inverse  # w / r^2
            pair_w_r2[k] = along
            d += ((velocity[j, 0] - ui) * dx + (velocity[j, 1] - vi) * dy) * along
            cx += dx * along
            cy += dy * along
        n[i] = total
        count[i] = inside
        f[i, 0] = DIM / n0 * fx
        f[i, 1] = DIM / n0 * fy
        div[i] = DIM / n0 * d
        grad_c[i, 0] = DIM / n0 * cx
        grad_c[i, 1] = DIM / n0 * cy
    return n, f, div, count, grad_c, pair_w_r2


@compiled(parallel=True, fused=True)
def pair_weights(position, offsets, indices, rows, kernel, re):
    """w(r_ij) / r_ij^2 of each pair of the first `rows` rows, in list order, 0 beyond r_e (and
    for coincident particles): the per-pair weights `density_surface_divergence` returns, for a
    list or a radius it does not sum over (the paper's 4 l0 Laplacian)."""
    pair_w_r2 = np.empty(indices.shape[0])
    re2 = re * re
    for i in prange(rows):
        xi = position[i, 0]
        yi = position[i, 1]
        for k in range(offsets[i], offsets[i + 1]):
            j = indices[k]
            dx = position[j, 0] - xi
            dy = position[j, 1] - yi
            r2 = dx * dx + dy * dy
            if r2 >= re2 or r2 == 0.0:
                pair_w_r2[k] = 0.0
                continue
            w, inverse = weight_and_reciprocal(kernel, math.sqrt(r2), re)
            along = w * inverse
            pair_w_r2[k] = along * inverse
    return pair_w_r2


@compiled(parallel=True)
def classify_surface(n, f, count, rows, test, n0, alpha, beta, beta_low, min_neighbors):
    """Free-surface flags. Vector test (eq. 15-17): n < beta_low n0 -> surface, n >= beta n0 ->
    interior, in between surface when |F| > alpha. PND test (eq. 15): surface when n < beta n0.

    With either test a particle with fewer than `min_neighbors` neighbours is surface: the
    neighbour-number criterion of Tanaka & Masunaga (2010). A few particles squeezed together in a
    splash can reach n0 by number density alone; solving them as interior gives a pressure island
    whose spike throws the splash apart.
    """
    surface = np.zeros(rows, np.bool_)
    for i in prange(rows):
        if count[i] < min_neighbors:
            surface[i] = True
        elif test == 1:
            surface[i] = n[i] < beta * n0
        elif n[i] < beta_low * n0:
            surface[i] = True
        elif n[i] >= beta * n0:
            surface[i] = False
        else:
            surface[i] = math.hypot(f[i, 0], f[i, 1]) > alpha
    return surface


@compiled(parallel=True)
def laplacian_scalar(position, phi, offsets, indices, rows, kernel, re, n0_laplacian, lam):
    """<lap phi>_i = 2D/(n0 lambda) sum_j (phi_j - phi_i) w(r_ij), eq. 7."""
    lap = np.zeros(rows)
    scale = 2.0 * DIM / (n0_laplacian * lam)
    for i in prange(rows):
        total = 0.0
        for k in range(offsets[i], offsets[i + 1]):
            j = indices[k]
            r = math.hypot(position[j, 0] - position[i, 0], position[j, 1] - position[i, 1])
            total += (phi[j] - phi[i]) * weight(kernel, r, re)
        lap[i] = scale * total
    return lap


@compiled(parallel=True)
def gradient(position, p, offsets, indices, rows, kernel, re, n0, form):
    """Pressure gradient. Sum form, eq. 5: D/n0 sum_j (p_j + p_i)/r_ij^2 (r_j - r_i) w(r_ij).
    Min form (Koshizuka & Oka 1996): D/n0 sum_j (p_j - p_min)/r_ij^2 (r_j - r_i) w(r_ij), with p_min
    the smallest pressure among i and its neighbours within r_e."""
    grad = np.zeros((rows, 2))
    for i in prange(rows):
        base = p[i]
        if form == 1:
            for k in range(offsets[i], offsets[i + 1]):
                j = indices[k]
                dx = position[j, 0] - position[i, 0]
                dy = position[j, 1] - position[i, 1]
                if dx * dx + dy * dy < re * re and p[j] < base:
                    base = p[j]
        gx = 0.0
        gy = 0.0
        for k in range(offsets[i], offsets[i + 1]):
            j = indices[k]
            dx = position[j, 0] - position[i, 0]
            dy = position[j, 1] - position[i, 1]
            r2 = dx * dx + dy * dy
            if r2 > 0.0 and r2 < re * re:
                w = weight(kernel, math.sqrt(r2), re)
                c = (p[j] + p[i]) / r2 * w if form == 0 else (p[j] - base) / r2 * w
                gx += c * dx
                gy += c * dy
        grad[i, 0] = DIM / n0 * gx
        grad[i, 1] = DIM / n0 * gy
    return grad


@compiled(parallel=True)
def collision_guard(position, velocity, kind, offsets, indices, rows, distance, restitution, fluid_kind):
    """Velocity changes that push apart fluid particles closer than `distance` and approaching.

    Koshizuka et al. (1998): the approach speed along the line of centres is reversed with
    restitution e; between two fluid particles (equal mass) each takes half of (1 + e) v_n, against a
    wall or dummy (moving with the tank, infinite mass) the fluid particle takes all of it. Changes
    are computed from the old velocities of all pairs and applied together.
    """
    dv = np.zeros((rows, 2))
    d2 = distance * distance
    for i in prange(rows):
        if kind[i] != fluid_kind:
            continue
        for k in range(offsets[i], offsets[i + 1]):
            j = indices[k]
            dx = position[j, 0] - position[i, 0]
            dy = position[j, 1] - position[i, 1]
            r2 = dx * dx + dy * dy
            if r2 >= d2 or r2 == 0.0:
                continue
            r = math.sqrt(r2)
            ex = dx / r
            ey = dy / r
            approach = (velocity[i, 0] - velocity[j, 0]) * ex + (velocity[i, 1] - velocity[j, 1]) * ey
            if approach <= 0.0:
                continue
            share = 0.5 if kind[j] == fluid_kind else 1.0
            impulse = share * (1.0 + restitution) * approach
            dv[i, 0] -= impulse * ex
            dv[i, 1] -= impulse * ey
    return dv


@compiled()
def minimum_distance(position, offsets, indices, rows):
    """Smallest distance between a particle of the first `rows` and any neighbour."""
    best = np.inf
    for i in range(rows):
        for k in range(offsets[i], offsets[i + 1]):
            j = indices[k]
            d = math.hypot(position[j, 0] - position[i, 0], position[j, 1] - position[i, 1])
            if d < best:
                best = d
    return best


@compiled()
def _solve_corrected(c11, c12, c22, gx, gy, floor):
    """C^-1 g for the symmetric 2x2 matrix C (normalised so that a full lattice gives the identity),
    its smallest eigenvalue first raised to `floor`.

    Where the neighbourhood spans both directions (C = I inside, eigenvalues 0.74 and 1.26 on a flat
    free surface) this is the exact inverse. Where it does not (spray with one or two neighbours,
    C near singular) C + (floor - lambda_min) I is inverted instead: the raw gradient along the
    neighbours' line is kept and nothing is amplified by more than 1/floor across it.
    """
    half_trace = 0.5 * (c11 + c22)
    radius = math.sqrt(0.25 * (c11 - c22) ** 2 + c12 * c12)
    lowest = half_trace - radius
    if lowest < floor:
        c11 += floor - lowest
        c22 += floor - lowest
    det = c11 * c22 - c12 * c12
    return (c22 * gx - c12 * gy) / det, (c11 * gy - c12 * gx) / det


@compiled(parallel=True, fused=True)
def corrected_gradient(position, p, offsets, indices, rows, pair_w_r2, n, floor, ghost, ghost_gradient, sum_form):
    """Pressure gradient with the corrective matrix (Khayyer & Gotoh 2011; Randles & Libersky 1996):

    <grad p>_i = C_i^-1 D/N_i sum_j (p_j - p_i)/r_ij^2 (r_j - r_i) w_ij,
    C_i = D/N_i sum_j w_ij (r_j - r_i) (x) (r_j - r_i) / r_ij^2,   N_i = sum_j w_ij.

    Exact for a linear field on any neighbourhood that spans the plane, however strained. N_i
    cancels in C^-1 g; it only scales C so that `floor` (see `_solve_corrected`) reads the same at
    every density. With `sum_form`, (p_j + p_i) of eq. 5 replaces (p_j - p_i): the extra 2 p_i
    sum_j r_ij w_ij / r_ij^2 vanishes on any point-symmetric neighbourhood (an affinely strained
    lattice among them) and pushes particles apart where they cluster.

    A neighbour flagged `ghost` (a dry wall particle, a dummy behind one) carries no pressure of
    its own; it is the field extended past the wall, p_j - p_i = G_j . r_ij with G_j = rho (g - a_wall)
    (see ppe.neumann_ghost_term). At p = 0 it would pull the liquid next to it toward the wall.

    The weights are those of the number-density pass over the same list at the same positions
    (`density_surface_divergence`): `pair_w_r2` per pair, w_ij / r_ij^2 (0 beyond r_e), and `n`,
    N_i. Read rather than computed again, they halve the cost of this pass (case 1, one thread:
    0.39 -> 0.18 ms).
    """
    grad = np.zeros((rows, 2))
    for i in prange(rows):
        xi = position[i, 0]
        yi = position[i, 1]
        base = -p[i] if sum_form else p[i]
        gx = 0.0
        gy = 0.0
        c11 = 0.0
        c12 = 0.0
        c22 = 0.0
        for k in range(offsets[i], offsets[i + 1]):
            w = pair_w_r2[k]  # w / r^2
            if w == 0.0:
                continue  # beyond r_e
            j = indices[k]
            dx = position[j, 0] - xi
            dy = position[j, 1] - yi
            if ghost[j]:
                c = (ghost_gradient[j, 0] * dx + ghost_gradient[j, 1] * dy + p[i] - base) * w
            else:
                c = (p[j] - base) * w
            gx += c * dx
            gy += c * dy
            c11 += w * dx * dx
            c12 += w * dx * dy
            c22 += w * dy * dy
        if n[i] <= 0.0:
            continue
        scale = DIM / n[i]
        grad[i, 0], grad[i, 1] = _solve_corrected(c11 * scale, c12 * scale, c22 * scale, gx * scale, gy * scale, floor)
    return grad


@compiled(parallel=True)
def next_to_free_surface(position, offsets, indices, rows, surface, re):
    """For each of the first `rows` particles: whether a free-surface particle among them lies
    within r_e (the band of `shifting_displacement`)."""
    near = np.zeros(rows, np.bool_)
    re2 = re * re
    for i in prange(rows):
        xi = position[i, 0]
        yi = position[i, 1]
        for k in range(offsets[i], offsets[i + 1]):
            j = indices[k]
            if j >= rows or not surface[j]:
                continue
            dx = position[j, 0] - xi
            dy = position[j, 1] - yi
            if dx * dx + dy * dy < re2:
                near[i] = True
                break
    return near


@compiled(parallel=True)
def shifting_displacement(
    velocity, surface, near_surface, n, f, grad_c, rows, n0, coefficient, dt, l0, cap, max_shift, sparse
):
    """Particle shifting (Lind et al. 2012; Skillen et al. 2013), in MPS form:

    dr_i = -D_i grad C_i,   grad C_i = D/n0 sum_j (r_j - r_i)/r_ij^2 w_ij,   D_i = min(A l0 |u_i| dt, cap l0^2).

    grad C, the MPS gradient of the concentration n/n0, vanishes on any point-symmetric
    neighbourhood (a regular or affinely strained lattice), so shifting leaves the flow's own
    strain alone and moves a particle from crowded to sparse places by a part of the distance it
    travels. It is an explicit diffusion of the concentration; `cap` keeps its step stable (at 0.1 a
    step undoes 17 % of an isolated particle's offset). A free-surface particle keeps only the part
    along the surface: dr -= (dr . n) n, n = F/|F| its outward normal, so the surface is not diffused
    outward (Lind et al. 2012). With a particle's `near_surface` set (`next_to_free_surface`, the
    method's shift_band), so does a particle with a free-surface neighbour, along its own F: the row
    under the surface has a truncated neighbourhood too, and its grad C points into the liquid, so
    without this it is pushed up into the surface. Spray (n < sparse n0) is not shifted; no shift
    exceeds max_shift.

    n, F and grad C are the sums of `density_surface_divergence` at r*, taken in its pass over the
    pairs, and D_i takes the corrected velocity. The correction moves a particle by
    dt^2 |grad p| / rho, about a percent of l0 or less, so grad C at r* is the one after it to
    within about that fraction, in a shift that is itself an explicit diffusion, first order in
    time: on case 1 the shift differs from one summed after the correction by 0.4-1.0 % of it
    (median over 200 steps from t = 1, 4 and 6.5 s), for one pass over the pairs fewer per step.
    """
    shift = np.zeros((rows, 2))
    for i in prange(rows):
        if n[i] < sparse * n0:
            continue
        # sqrt, not hypot: these are far from overflow, and hypot costs several times more.
        speed = math.sqrt(velocity[i, 0] * velocity[i, 0] + velocity[i, 1] * velocity[i, 1])
        diffusion = min(coefficient * l0 * speed * dt, cap * l0 * l0)
        sx = -diffusion * grad_c[i, 0]
        sy = -diffusion * grad_c[i, 1]
        if surface[i] or near_surface[i]:
            fx = f[i, 0]
            fy = f[i, 1]
            norm2 = fx * fx + fy * fy
            if norm2 > 0.0:
                along = (sx * fx + sy * fy) / norm2
                sx -= along * fx
                sy -= along * fy
        length2 = sx * sx + sy * sy
        if length2 > max_shift * max_shift:
            scale = max_shift / math.sqrt(length2)
            sx *= scale
            sy *= scale
        shift[i, 0] = sx
        shift[i, 1] = sy
    return shift


# Reassociated sums: the viscous sums are vectorised across pairs (1.3-1.5 times faster on one
# thread, round-off only). No other list's sums must equal them bit for bit, unlike the density
# and gradient sums (see jit.py).
@compiled(parallel=True, reorder_sums=True)
def viscous_acceleration(position, velocity, offsets, indices, nf, kernel, re, n0_laplacian, lam, nu, nu_fluid, gx, gy):
    """Explicit acceleration of the fluid particles (eq. 9): gravity plus two viscous terms,

    nu <lap u>_i over all neighbours (walls and dummies move with the tank: no slip), and
    nu_fluid <lap u>_i over fluid neighbours only, the numerical viscosity that damps motion at the
    particle scale without adding wall friction; <lap u> is eq. 7 per component.
    """
    acceleration = np.zeros((nf, 2))
    scale = 2.0 * DIM / (n0_laplacian * lam)
    re2 = re * re
    for i in prange(nf):
        ax = 0.0
        ay = 0.0
        fx = 0.0
        fy = 0.0
        xi = position[i, 0]
        yi = position[i, 1]
        ui = velocity[i, 0]
        vi = velocity[i, 1]
        for k in range(offsets[i], offsets[i + 1]):
            j = indices[k]
            dx = position[j, 0] - xi
            dy = position[j, 1] - yi
            r2 = dx * dx + dy * dy
            # Selects, not branches: this list has its skin, and whether a pair of it lies within
            # r_e (or is a fluid pair) cannot be predicted (1.09-1.13 times faster on case 1).
            w = weight(kernel, math.sqrt(r2), re)
            w = w if r2 < re2 else 0.0
            du = (velocity[j, 0] - ui) * w
            dv = (velocity[j, 1] - vi) * w
            ax += du
            ay += dv
            fluid = 1.0 if j < nf else 0.0
            fx += du * fluid
            fy += dv * fluid
        acceleration[i, 0] = gx + scale * (nu * ax + nu_fluid * fx)
        acceleration[i, 1] = gy + scale * (nu * ay + nu_fluid * fy)
    return acceleration
