"""Probe values from the particle state: wall and fluid pressure, free-surface elevation.

Pressure probe (Pa): a kernel-weighted average of the pressures of the fluid and wall particles
within `radius` of the probe point (fixed in the tank frame),

    P = sum_j w(r_pj) p_j / sum_j w(r_pj),   w the non-singular weight of eq. 4 with r_e = radius,

over the fluid and wall particles (`average = "all"`), or over the wall particles only
(`"wall"`: the face of a transducer on the wall, which the fluid above it does not load). The
default `"auto"` is "wall" for a probe on a wall line and "all" elsewhere: averaged with the fluid
within 2.1 l0, a floor probe reads rho g (h - y_mean) with y_mean the weighted height of that fluid,
1 % low in 6 cm of water at l0 = 3 mm. Free-surface particles enter with their p = 0. With no fluid
particle within the radius the probe is dry and reads 0.

Elevation probe (m): the height, in tank coordinates, of the highest fluid particle within one
spacing of the probe's x that has at least two fluid neighbours within 1.5 spacings, so that
detached spray does not count as the free surface. 0 when no fluid is there.

Force probe (N/m and N m/m, per metre of tank width): the wall pressure integrated over the
tank walls (`wall = "all"`) or over one wall, with the pressures of the wall particles on the wall
line, each standing for l0 of wall (l0 / 2 at a wall's ends, the trapezoidal rule):

    F = sum_k p_k n_k ds_k,   M = sum_k ((b_k - c) x p_k n_k ds_k) . z,

n_k the wall's normal pointing out of the fluid, b_k the particle's tank position and c the
rotation centre `motion.center`. F and M are the load of the liquid on the tank, in tank axes
(x along the floor); they are stored as three series NAME.fx, NAME.fy and NAME.moment.

All can be averaged in time over the last `time_window` seconds of per-step values.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from mps_cli.case import Case
from mps_cli.jit import compiled
from mps_cli.motion import TankState, point_to_inertial
from mps_cli.operators import KERNELS, weight
from mps_cli.particles import FLUID, WALL, Particles

_NONSINGULAR = KERNELS["zhang-wan"]


@dataclass(frozen=True)
class ProbeSpec:
    name: str
    kind: str  # "pressure" | "elevation"
    position: tuple[float, float]  # m, tank coordinates
    radius: float  # m
    time_window: float  # s
    wall_only: bool = False  # average the wall particles only (a probe on the tank boundary)
    wall: str = "all"  # force probe: the walls it integrates over

    @property
    def units(self) -> str:
        return {"pressure": "Pa", "elevation": "m", "force": "N/m"}[self.kind]

    @property
    def channels(self) -> tuple[tuple[str, str, str], ...]:
        """(series name, kind, units) of what the probe records: one series, three for a force."""
        if self.kind == "force":
            return (
                (f"{self.name}.fx", "force", "N/m"),
                (f"{self.name}.fy", "force", "N/m"),
                (f"{self.name}.moment", "moment", "N m/m"),
            )
        return ((self.name, self.kind, self.units),)


WALL_NORMALS = {"left": (-1.0, 0.0), "right": (1.0, 0.0), "floor": (0.0, -1.0), "ceiling": (0.0, 1.0)}
"""Normal of each wall line pointing out of the fluid, tank axes."""


@dataclass(frozen=True)
class WallLoad:
    """The wall particles a force probe integrates: row indices, each with n_k ds_k and the lever
    b_k - c about the rotation centre. A corner particle belongs to both of its walls."""

    rows: np.ndarray  # (K,) particle rows
    normal_length: np.ndarray  # (K, 2) n_k ds_k in tank axes, m
    lever: np.ndarray  # (K, 2) b_k - c, m

    def load(self, pressure: np.ndarray) -> tuple[float, float, float]:
        """(Fx, Fy, M) of the wall pressures `pressure` (indexed by particle row)."""
        f = pressure[self.rows, None] * self.normal_length
        moment = self.lever[:, 0] * f[:, 1] - self.lever[:, 1] * f[:, 0]
        return float(f[:, 0].sum()), float(f[:, 1].sum()), float(moment.sum())


def loaded_lines(case: Case, wall: str) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The wall lines a force probe integrates, as (a, b, m): a segment a -> b of wall particles and
    the unit vector m from the liquid into the wall. `wall` is "all" (every tank edge and baffle
    face), "left", "right", "floor" or "ceiling" (the tank edges with that outward normal), or a
    baffle's name (both its faces)."""
    lines = []
    if wall not in {b.name for b in case.baffles}:
        polygon = case.polygon
        starts, ends = polygon.edges
        walled = [i for i in range(len(polygon.vertices)) if i not in polygon.open_edges]
        for a, b, i in zip(starts, ends, walled, strict=True):
            normal = polygon.normals[i]
            if wall == "all" or np.allclose(normal, WALL_NORMALS[wall], atol=1e-9):
                lines.append((a, b, normal))
    for baffle in case.baffles:
        if wall not in ("all", baffle.name):
            continue
        a, b = np.array(baffle.start), np.array(baffle.end)
        direction = (b - a) / np.hypot(*(b - a))
        normal = np.array([-direction[1], direction[0]])
        half = case.baffle_half_thickness(baffle)
        for side in (1.0, -1.0):  # the face at +half has the liquid on its +n side: m = -n
            lines.append((a + side * half * normal, b + side * half * normal, -side * normal))
    return lines


def wall_load(case: Case, particles: Particles, wall: str) -> WallLoad:
    """The wall particles on the lines of `wall` (see `loaded_lines`) and their segments, found
    from their tank positions: each stands for the spacing of its line, half of it at either end
    (a corner particle belongs to both of its lines)."""
    l0 = case.particles.spacing
    walls = np.flatnonzero(particles.kind == WALL)
    body = particles.body_position[walls]
    tol = 1e-6 * l0
    rows, normal_length, lever = [], [], []
    centre = np.array(case.roll_center)
    for a, b, into_wall in loaded_lines(case, wall):
        edge = b - a
        length = float(np.hypot(*edge))
        along = (body - a) @ edge / length
        across = np.abs((body - a) @ np.array([-edge[1], edge[0]]) / length)
        index = np.flatnonzero((across < tol) & (along > -tol) & (along < length + tol))
        if index.size == 0:
            continue
        # Each particle stands for the line from halfway to its neighbour before to halfway to the
        # one after; the first and last reach to the line's ends (a particle left out where a
        # baffle meets the floor leaves no hole in the integral).
        order = np.argsort(along[index])
        index = index[order]
        s_k = np.clip(along[index], 0.0, length)
        middles = 0.5 * (s_k[1:] + s_k[:-1])
        ds = np.diff(np.concatenate([[0.0], middles, [length]]))
        rows.append(walls[index])
        normal_length.append(np.outer(ds, into_wall))
        lever.append(body[index] - centre)
    if not rows:
        return WallLoad(np.zeros(0, dtype=np.int64), np.zeros((0, 2)), np.zeros((0, 2)))
    return WallLoad(np.concatenate(rows), np.concatenate(normal_length), np.concatenate(lever))


def on_boundary(case: Case, position: tuple[float, float]) -> bool:
    """Whether a point (tank coordinates) lies on a wall line of the tank or a baffle face,
    within l0 / 2."""
    from mps_cli.tank import distance_to_segments

    point = np.array([position], dtype=np.float64)
    half = 0.5 * case.particles.spacing
    starts, ends = case.wall_segments
    if distance_to_segments(point, starts, ends)[0] <= half:
        return True
    for baffle in case.baffles:
        thickness = case.baffle_half_thickness(baffle)
        d = distance_to_segments(point, np.array([baffle.start]), np.array([baffle.end]))[0]
        if abs(d - thickness) <= half:
            return True
    return False


def probe_specs(case: Case) -> list[ProbeSpec]:
    l0 = case.particles.spacing
    return [
        ProbeSpec(
            p.name,
            p.kind,
            p.position,
            p.radius * l0,
            p.time_window,
            p.average == "wall" or (p.average == "auto" and on_boundary(case, p.position)),
            p.wall,
        )  # fmt: skip
        for p in case.probes
    ]


@compiled()
def weighted_pressure(position, pressure, kind, rows, px, py, radius, wall_only, fluid_kind, wall_kind):
    """sum_j w(r_pj) p_j / sum_j w(r_pj) over particles 0..rows-1 within `radius` of (px, py) (wall
    particles only with `wall_only`); 0 when no fluid particle is within the radius (dry)."""
    wet = False
    total = 0.0
    weighted = 0.0
    r2 = radius * radius
    for j in range(rows):
        dx = position[j, 0] - px
        dy = position[j, 1] - py
        d2 = dx * dx + dy * dy
        if d2 >= r2:
            continue
        wet = wet or kind[j] == fluid_kind
        if wall_only and kind[j] != wall_kind:
            continue
        w = weight(_NONSINGULAR, math.sqrt(d2), radius)
        total += w
        weighted += w * pressure[j]
    if not wet or total <= 0.0:
        return 0.0
    return weighted / total


def pressure_at(spec: ProbeSpec, particles: Particles, tank: TankState, n_active: int) -> float:
    """Kernel-weighted pressure of fluid and wall particles around the probe point; 0 when dry."""
    px, py = point_to_inertial(spec.position[0], spec.position[1], tank)
    return float(
        weighted_pressure(
            particles.position,
            particles.pressure,
            particles.kind,
            n_active,
            px,
            py,
            spec.radius,
            spec.wall_only,
            FLUID,
            WALL,
        )  # fmt: skip
    )


@compiled()
def highest_connected(position, rows, x, cos_a, sin_a, origin_x, origin_y, l0):
    """The elevation probe's value, in tank coordinates b = R(-angle) (r - origin): the greatest
    height b_y of a particle of 0..rows-1 with |b_x - x| < l0 that has at least two others within
    1.5 l0, among those with |b_x - x| < 2.5 l0 (every possible neighbour of the strip). 0 when no
    particle qualifies."""
    near_x = np.empty(rows)
    near_y = np.empty(rows)
    count = 0
    for j in range(rows):
        dx = position[j, 0] - origin_x
        dy = position[j, 1] - origin_y
        bx = cos_a * dx + sin_a * dy
        if abs(bx - x) < 2.5 * l0:
            near_x[count] = bx
            near_y[count] = -sin_a * dx + cos_a * dy
            count += 1
    # Candidates in the strip, highest first; the first with two neighbours is the surface.
    in_strip = np.empty(count, np.int64)
    candidates = 0
    for k in range(count):
        if abs(near_x[k] - x) < l0:
            in_strip[candidates] = k
            candidates += 1
    order = np.argsort(-near_y[in_strip[:candidates]])
    reach2 = (1.5 * l0) ** 2
    for c in order:
        k = in_strip[c]
        neighbours = 0
        for j in range(count):
            if j != k and (near_x[j] - near_x[k]) ** 2 + (near_y[j] - near_y[k]) ** 2 < reach2:
                neighbours += 1
        if neighbours >= 2:
            return near_y[k]
    return 0.0


def elevation_at(spec: ProbeSpec, particles: Particles, tank: TankState, n_fluid: int, l0: float) -> float:
    """Free-surface height at the probe's x: the highest connected fluid particle in a 2 l0 strip
    (`highest_connected`)."""
    cos_a, sin_a = math.cos(tank.angle), math.sin(tank.angle)
    x = spec.position[0]
    return float(highest_connected(particles.position, n_fluid, x, cos_a, sin_a, tank.x, tank.y, l0))


class ProbeRecorder:
    """Evaluates every probe each step and yields samples at the case's probe interval.

    A sample is the mean of the per-step values over the probe's time window ending now (the
    instantaneous value when the window is 0).
    """

    def __init__(self, case: Case, n_fluid: int, n_active: int):
        self.specs = probe_specs(case)
        self.case = case
        self.n_fluid = n_fluid
        self.n_active = n_active
        self.l0 = case.particles.spacing
        self.interval = case.output.probe_interval
        self._next = self.interval  # samples at t = k * interval, k >= 1 (every step if 0)
        self._history = {name: deque() for s in self.specs for name, _, _ in s.channels}
        self._window = {name: s.time_window for s in self.specs for name, _, _ in s.channels}
        self._loads: dict[str, WallLoad] = {}

    @property
    def channels(self) -> list[tuple[str, str, tuple[float, float], str]]:
        """(series name, kind, position, units) of every recorded series, in the case's order."""
        return [(name, kind, s.position, units) for s in self.specs for name, kind, units in s.channels]

    def windows(self) -> dict[str, list[tuple[float, float]]]:
        """The (time, value) pairs of each series' time window: with `next_sample_time`, the state a
        resumed run needs to go on sampling as an uninterrupted one would."""
        return {name: list(history) for name, history in self._history.items()}

    def restore(self, windows: dict[str, np.ndarray], next_sample: float) -> None:
        """Put back the windows and the next sample time saved from `windows` and `next_sample_time`."""
        for name, rows in windows.items():
            self._history[name] = deque((float(t), float(v)) for t, v in rows)
        if math.isfinite(next_sample):  # infinite: no probes, or a sample every step (nothing to restore)
            self._next = next_sample

    @property
    def next_sample_time(self) -> float:
        """When the next stored sample is due (infinity with no probes or a sample every step)."""
        if not self.specs or self.interval <= 0:
            return float("inf")
        return self._next

    def values(self, particles: Particles, tank: TankState) -> dict[str, float]:
        out = {}
        for spec in self.specs:
            if spec.kind == "pressure":
                out[spec.name] = pressure_at(spec, particles, tank, self.n_active)
            elif spec.kind == "force":
                if spec.name not in self._loads:  # wall rows never move, so found once
                    self._loads[spec.name] = wall_load(self.case, particles, spec.wall)
                (fx, _, _), (fy, _, _), (moment, _, _) = spec.channels
                out[fx], out[fy], out[moment] = self._loads[spec.name].load(particles.pressure)
            else:
                out[spec.name] = elevation_at(spec, particles, tank, self.n_fluid, self.l0)
        return out

    def record(self, time: float, dt: float, particles: Particles, tank: TankState) -> dict[str, float] | None:
        """Evaluate the probes for this step; return a sample when one is due, else None."""
        if not self.specs:
            return None
        now = self.values(particles, tank)
        for name, history in self._history.items():
            history.append((time, now[name]))
            while history and history[0][0] < time - self._window[name] - 0.5 * dt:
                history.popleft()
        if time + 0.5 * dt < self._next:
            return None
        while self.interval > 0 and self._next <= time + 0.5 * dt:
            self._next += self.interval
        sample = {}
        for name, history in self._history.items():
            sample[name] = now[name] if self._window[name] <= 0 else float(np.mean([v for _, v in history]))
        return sample
