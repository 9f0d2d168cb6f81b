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

Both can be averaged in time over the last `time_window` seconds of per-step values.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from mps_cli.case import Case
from mps_cli.jit import compiled
from mps_cli.motion import TankState, to_inertial, to_tank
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

    @property
    def units(self) -> str:
        return "Pa" if self.kind == "pressure" else "m"


def on_boundary(case: Case, position: tuple[float, float]) -> bool:
    """Whether a point (tank coordinates) lies on a wall line of the tank, within l0 / 2."""
    x, y = position
    half, length, height = 0.5 * case.particles.spacing, case.tank.length, case.tank.height
    side = (abs(x) <= half or abs(x - length) <= half) and y <= height + half
    floor_or_ceiling = abs(y) <= half or (case.tank.closed and abs(y - height) <= half)
    return side or floor_or_ceiling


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
    point = to_inertial(np.array([spec.position]), tank)[0]
    return float(
        weighted_pressure(
            particles.position,
            particles.pressure,
            particles.kind,
            n_active,
            point[0],
            point[1],
            spec.radius,
            spec.wall_only,
            FLUID,
            WALL,
        )  # fmt: skip
    )


def elevation_at(spec: ProbeSpec, particles: Particles, tank: TankState, n_fluid: int, l0: float) -> float:
    """Free-surface height at the probe's x: the highest connected fluid particle in a 2 l0 strip."""
    local = to_tank(particles.position[:n_fluid], tank)
    x = spec.position[0]
    around = np.flatnonzero(np.abs(local[:, 0] - x) < 2.5 * l0)
    if around.size == 0:
        return 0.0
    pts = local[around]
    in_strip = np.abs(pts[:, 0] - x) < l0
    best = 0.0
    for k in np.flatnonzero(in_strip)[np.argsort(-pts[in_strip, 1])]:
        d = np.hypot(pts[:, 0] - pts[k, 0], pts[:, 1] - pts[k, 1])
        if np.count_nonzero(d < 1.5 * l0) - 1 >= 2:
            best = float(pts[k, 1])
            break
    return best


class ProbeRecorder:
    """Evaluates every probe each step and yields samples at the case's probe interval.

    A sample is the mean of the per-step values over the probe's time window ending now (the
    instantaneous value when the window is 0).
    """

    def __init__(self, case: Case, n_fluid: int, n_active: int):
        self.specs = probe_specs(case)
        self.n_fluid = n_fluid
        self.n_active = n_active
        self.l0 = case.particles.spacing
        self.interval = case.output.probe_interval
        self._next = self.interval  # samples at t = k * interval, k >= 1 (every step if 0)
        self._history = {s.name: deque() for s in self.specs}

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
            else:
                out[spec.name] = elevation_at(spec, particles, tank, self.n_fluid, self.l0)
        return out

    def record(self, time: float, dt: float, particles: Particles, tank: TankState) -> dict[str, float] | None:
        """Evaluate the probes for this step; return a sample when one is due, else None."""
        if not self.specs:
            return None
        now = self.values(particles, tank)
        for spec in self.specs:
            history = self._history[spec.name]
            history.append((time, now[spec.name]))
            while history and history[0][0] < time - spec.time_window - 0.5 * dt:
                history.popleft()
        if time + 0.5 * dt < self._next:
            return None
        while self.interval > 0 and self._next <= time + 0.5 * dt:
            self._next += self.interval
        sample = {}
        for spec in self.specs:
            history = self._history[spec.name]
            sample[spec.name] = now[spec.name] if spec.time_window <= 0 else float(np.mean([v for _, v in history]))
        return sample
