"""Per-particle updates of a time step (Numba): the moves, the tank placement, the dummies'
pressure and the checks after a step, each one pass over the rows.

These were NumPy lines between the pair kernels of `Solver.step`. On case 1 (5804 rows) such a
line cost 10-140 us in temporaries and reductions over a length-2 axis, 0.35 ms per step in all
against 0.09 ms for these kernels. Each kernel does the same floating-point operations in the same
order as the NumPy it replaced, so positions, velocities and pressures come out bit for bit the
same.
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from mps_cli.jit import compiled


@compiled()
def advance_explicit(position, velocity, acceleration, active, dt):
    """u* = u^n + dt a, r* = r^n + dt u* (eq. 9-10) for the active rows of `acceleration`; a
    particle that left the computation keeps its position and has no velocity."""
    for i in range(acceleration.shape[0]):
        if not active[i]:
            velocity[i, 0] = 0.0
            velocity[i, 1] = 0.0
            continue
        for axis in range(2):
            velocity[i, axis] = velocity[i, axis] + dt * acceleration[i, axis]
            position[i, axis] = position[i, axis] + dt * velocity[i, axis]


@compiled()
def add_velocity_change(position, velocity, change, scale, active, dt):
    """u += s du, r += dt s du for the active rows of `change` (eq. 12-13: the correction moves a
    particle by dt times the velocity it adds); s = -dt / rho turns a pressure gradient into the
    velocity it adds, s = 1 takes a velocity change as it is."""
    for i in range(change.shape[0]):
        if not active[i]:
            continue
        for axis in range(2):
            du = scale * change[i, axis]
            velocity[i, axis] = velocity[i, axis] + du
            position[i, axis] = position[i, axis] + dt * du


@compiled()
def predict_walls(velocity, first, dt, gx, gy, predicted):
    """u_w^n + dt g of the rows from `first` on (walls and dummies), into `predicted`: the velocity
    the projection gives them, as it gives the fluid its u* (see `Solver.step`)."""
    for i in range(predicted.shape[0]):
        predicted[i, 0] = velocity[first + i, 0] + dt * gx
        predicted[i, 1] = velocity[first + i, 1] + dt * gy


@compiled()
def wall_gradient(velocity, predicted, first, scale, ghost_gradient, div_velocity):
    """After the tank has moved to t + dt, for the rows from `first` on (walls and dummies): the
    pressure gradient the wall imposes, G = (rho / dt) (u_pred - u_w^{n+1}) (scale = rho / dt),
    into `ghost_gradient`; and into `div_velocity` the velocity the divergence sees, the fluid's
    u* and the walls' u_pred."""
    for i in range(first):
        div_velocity[i, 0] = velocity[i, 0]
        div_velocity[i, 1] = velocity[i, 1]
    for i in range(predicted.shape[0]):
        for axis in range(2):
            ghost_gradient[first + i, axis] = scale * (predicted[i, axis] - velocity[first + i, axis])
            div_velocity[first + i, axis] = predicted[i, axis]


@compiled()
def dry_boundary(surface, nf, m, dummy_wall, count):
    """(count,) flags of the dry boundary: a wall row (nf..m-1) on the free-surface side of the
    test, and each dummy (rows m..) behind such a wall row (`dummy_wall`: its nearest wall row)."""
    dry = np.zeros(count, np.bool_)
    for i in range(nf, m):
        dry[i] = surface[i]
    for k in range(dummy_wall.shape[0]):
        dry[m + k] = surface[dummy_wall[k]]
    return dry


@compiled()
def place_rigid(body, position, velocity, x, y, cos_a, sin_a, vx, vy, omega):
    """Tank-fixed points at the tank pose: r = o + R(angle) b, and their velocity
    v = v_o + omega z x (r - o) (the rows of `motion.to_inertial` and `motion.rigid_velocity`)."""
    for i in range(body.shape[0]):
        px = x + cos_a * body[i, 0] - sin_a * body[i, 1]
        py = y + sin_a * body[i, 0] + cos_a * body[i, 1]
        position[i, 0] = px
        position[i, 1] = py
        velocity[i, 0] = vx - omega * (py - y)
        velocity[i, 1] = vy + omega * (px - x)


@compiled()
def dummy_pressures(pressure, position, ghost_gradient, surface, first_dummy, wall_of, mode, rho_g):
    """The pressure of each dummy row d >= first_dummy from that of its wall particle w = wall_of[d -
    first_dummy] (method.dummy_pressure):
        mode 0 ("wall"):        p_d = p_w
        mode 1 ("hydrostatic"): p_d = max(p_w + rho g (y_w - y_d), 0) where p_w > 0, else 0
        mode 2 ("neumann"):     p_d = p_w + G_d . (r_d - r_w), 0 behind a dry (surface) wall
    """
    for k in range(wall_of.shape[0]):
        d = first_dummy + k
        w = wall_of[k]
        wall_p = pressure[w]
        if mode == 1:
            extra = rho_g * (position[w, 1] - position[d, 1])
            pressure[d] = max(wall_p + extra, 0.0) if wall_p > 0.0 else 0.0
        elif mode == 2:
            extra = ghost_gradient[d, 0] * (position[d, 0] - position[w, 0]) + ghost_gradient[d, 1] * (
                position[d, 1] - position[w, 1]
            )
            pressure[d] = 0.0 if surface[w] else wall_p + extra
        else:
            pressure[d] = wall_p


@compiled()
def largest_force(acceleration, gradient, rho, active):
    """max |a - grad p / rho| over the active rows (m/s^2): the forces of the step, for the force
    condition of the next adaptive step; NaN if any of them is not a number."""
    largest = 0.0
    for i in range(acceleration.shape[0]):
        if not active[i]:
            continue
        fx = acceleration[i, 0] - gradient[i, 0] / rho
        fy = acceleration[i, 1] - gradient[i, 1] / rho
        magnitude = math.sqrt(fx**2 + fy**2)
        if math.isnan(magnitude):
            return math.nan
        largest = max(largest, magnitude)
    return largest


@compiled()
def fastest_speeds(velocity, active, nf):
    """For the adaptive step: max |u| over the active fluid rows (0 if none) and max |u_x|, |u_y|
    over the rows after them (walls and dummies, 0 if none), each NaN if any of its values is NaN
    (as NumPy's max). One pass, no temporaries: the NumPy lines this replaces took 0.29 ms on
    9500 rows, where masked copies and a sum over a length-2 axis cost more than the maximum."""
    fluid = 0.0
    for i in range(nf):
        if active[i]:
            speed = math.sqrt(velocity[i, 0] ** 2 + velocity[i, 1] ** 2)
            if math.isnan(speed):
                fluid = math.nan
                break
            fluid = max(fluid, speed)
    wall = 0.0
    for i in range(nf, velocity.shape[0]):
        for axis in range(2):
            value = abs(velocity[i, axis])
            if math.isnan(value):
                return fluid, math.nan
            wall = max(wall, value)
    return fluid, wall


@compiled()
def largest_active(values, active):
    """max of values[i] over the active rows of `values`, at least 0; NaN if any of them is NaN."""
    largest = 0.0
    for i in range(values.shape[0]):
        if active[i]:
            if math.isnan(values[i]):
                return math.nan
            largest = max(largest, values[i])
    return largest


@compiled()
def interior_volume(number_density, surface, active, n0):
    """The mean n*/n0 of the active interior (non-surface) rows of `number_density` (NaN when there
    are none), and the count of the active surface rows. A diagnostic: summed in row order, where
    NumPy's mean sums in pairs, so it differs from the former NumPy line in the last bits."""
    total = 0.0
    count = 0
    on_surface = 0
    for i in range(number_density.shape[0]):
        if active[i]:
            if surface[i]:
                on_surface += 1
            else:
                total += number_density[i]
                count += 1
    return (total / count / n0 if count else math.nan), on_surface


@compiled()
def outside_tank_box(x, y, ox, oy, cos_a, sin_a, x_low, x_high, y_low, y_high, sides_below):
    """Whether the point (x, y), in tank coordinates b = R(-angle) (r - origin), lies outside
    [x_low, x_high] x [y_low, y_high]; with `sides_below` finite, the x bounds only apply at
    b_y <= sides_below (an open tank has no side wall above its rim)."""
    dx = x - ox
    dy = y - oy
    bx = cos_a * dx + sin_a * dy
    by = -sin_a * dx + cos_a * dy
    beside = (bx < x_low or bx > x_high) and by <= sides_below
    return beside or by < y_low or by > y_high


@compiled(parallel=True)
def outside_box(position, active, ox, oy, cos_a, sin_a, x_low, x_high, y_low, y_high, sides_below):
    """Flags of the active particles outside the box of `outside_tank_box`, and their count."""
    n = position.shape[0]
    outside = np.zeros(n, np.bool_)
    count = 0
    for i in prange(n):
        if active[i]:
            out = outside_tank_box(
                position[i, 0], position[i, 1], ox, oy, cos_a, sin_a, x_low, x_high, y_low, y_high, sides_below
            )
            outside[i] = out
            count += out
    return outside, count


@compiled()
def survey_fluid(position, velocity, active, ox, oy, cos_a, sin_a, x_low, x_high, y_low, y_high, dt, l0, limit):
    """The checks after a step, in one pass over the fluid rows.

    Returns (bad, leaving, count, largest_courant, fast, fastest): the first active row with a
    non-finite position or velocity (-1: none); flags of the active rows outside [x_low, x_high] x
    [y_low, y_high] in tank coordinates (`outside_tank_box`) and their count; among the others, the
    largest |u| dt / l0, how many exceed `limit` and the row of the largest |u| (-1: none)."""
    n = position.shape[0]
    leaving = np.zeros(n, np.bool_)
    count = 0
    bad = -1
    largest = 0.0
    fastest = -1
    top_speed = -1.0
    fast = 0
    for i in range(n):
        if not active[i]:
            continue
        total = position[i, 0] + position[i, 1] + velocity[i, 0] + velocity[i, 1]
        if not math.isfinite(total) and bad < 0:
            bad = i
        if outside_tank_box(
            position[i, 0], position[i, 1], ox, oy, cos_a, sin_a, x_low, x_high, y_low, y_high, math.inf
        ):
            leaving[i] = True
            count += 1
            continue
        speed = math.sqrt(velocity[i, 0] ** 2 + velocity[i, 1] ** 2)
        courant = speed * dt / l0
        largest = max(largest, courant)
        fast += courant > limit
        if speed > top_speed:
            top_speed = speed
            fastest = i
    return bad, leaving, count, largest, fast, fastest
