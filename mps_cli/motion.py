"""Rigid tank motion: pose and velocity at time t, and the maps between tank and inertial frames.

The pose is (x, y, angle): a point b fixed in the tank sits at r = (x, y) + R(angle) b in the
inertial frame, so (x, y) is where the tank-frame origin (inner bottom-left corner) is. Excitation,
Zhang & Wan (2012) eq. 18 with a phase: X(t) = A s(t) sin(2 pi t / T + phase), with s(t) a smooth
ramp s = (1 - cos(pi t / ramp)) / 2 for t < ramp and 1 after. A combined motion adds such sines in
sway (x), heave (y) and roll (angle about `motion.center`); a tabulated one (`motion.file`) is a
cubic spline through its samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from mps_cli.case import Case, Motion
from mps_cli.motion_file import MotionTable, read_motion_table

if TYPE_CHECKING:
    from scipy.interpolate import CubicSpline


@dataclass(frozen=True)
class TankState:
    x: float  # m, inertial position of the tank-frame origin
    y: float
    angle: float  # rad, counter-clockwise
    vx: float  # m/s, velocity of the tank-frame origin
    vy: float
    omega: float  # rad/s
    ax: float = 0.0  # m/s^2, acceleration of the tank-frame origin
    ay: float = 0.0
    alpha: float = 0.0  # rad/s^2

    @property
    def pose(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.angle)

    @classmethod
    def at_pose(cls, pose: tuple[float, float, float] | np.ndarray) -> TankState:
        """A tank at rest at a stored pose (x, y, angle), e.g. a row of /frames/tank."""
        x, y, angle = (float(v) for v in pose)
        return cls(x, y, angle, 0.0, 0.0, 0.0)


def _ramp(t: float, ramp: float) -> tuple[float, float, float]:
    """The ramp factor s(t) and its first and second derivatives."""
    if ramp <= 0.0 or t >= ramp:
        return 1.0, 0.0, 0.0
    if t <= 0.0:
        return 0.0, 0.0, 0.0
    phase = math.pi * t / ramp
    rate = math.pi / ramp
    return 0.5 * (1.0 - math.cos(phase)), 0.5 * rate * math.sin(phase), 0.5 * rate * rate * math.cos(phase)


def ramped_sine(amplitude: float, period: float, phase: float, ramp: float, t: float) -> tuple[float, float, float]:
    """X = A s(t) sin(omega t + phase) and its first two time derivatives (phase in radians)."""
    omega = 2.0 * math.pi / period
    s, ds, d2s = _ramp(t, ramp)
    sine, cosine = math.sin(omega * t + phase), math.cos(omega * t + phase)
    return (
        amplitude * (s * sine),
        amplitude * (ds * sine + s * omega * cosine),
        amplitude * (d2s * sine + 2.0 * ds * omega * cosine - s * omega * omega * sine),
    )


_AXIS = {"sway": 0, "heave": 1, "roll": 2}


@lru_cache(maxsize=16)
def _components(motion: Motion) -> list[tuple[str, float, float, float, float]]:
    """(kind, amplitude in m or rad, period, phase in rad, ramp) of each sine of the motion (the
    same list for every step, so kept: a motion is frozen). Callers must not change it."""
    if motion.kind in _AXIS:
        parts = [(motion.kind, motion.amplitude, motion.period, motion.phase, motion.ramp)]
    elif motion.kind == "combined":
        parts = [(c.kind, c.amplitude, c.period, c.phase, c.ramp) for c in motion.components or ()]
    else:
        parts = []
    return [
        (kind, math.radians(a) if kind == "roll" else a, period, math.radians(phase), ramp)
        for kind, a, period, phase, ramp in parts
    ]


def table_spline(motion: Motion) -> CubicSpline:
    """The cubic spline through a motion file's (x, y, angle) samples: continuous velocity and
    acceleration, so that the walls never jerk between samples. `spline(t, order)` has the columns
    x [m], y [m], angle [rad]; the solver moves the tank with it."""
    table = read_motion_table(
        motion.file, motion.columns, motion.time_unit, motion.length_unit, motion.angle_unit, motion.scale
    )
    return _spline_of(table)


@lru_cache(maxsize=16)
def _spline_of(table: MotionTable) -> CubicSpline:
    # Keyed by the table, which read_motion_table caches by the file's modification time: an
    # edited file gives a new table and so a new spline. (scipy.interpolate is imported here, not
    # at the top: it takes 0.2 s, a tenth of every command's start, and only motion files need it.)
    from scipy.interpolate import CubicSpline

    return CubicSpline(table.time, np.stack([table.x, table.y, table.angle], axis=1), axis=0)


def excitation(case: Case, t: float) -> np.ndarray:
    """The displacement (3, 3) of the rotation centre at time t: rows x [m], y [m], angle [rad];
    columns value, first and second time derivative. Sines of one degree of freedom add up."""
    return np.array(_excitation_rows(case.motion, t), dtype=np.float64)


def _excitation_rows(motion: Motion, t: float) -> list[list[float]] | np.ndarray:
    """`excitation` as rows of floats for the sines (a step's tank pose in a few microseconds; an
    array of 3 x 3 and a NumPy product per sine cost 30-70 us in the time loop), the spline's
    array for a motion file."""
    if motion.kind == "file":
        out = np.zeros((3, 3))
        spline = table_spline(motion)
        for order in range(3):
            out[:, order] = spline(t, order)
        return out
    rows = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    for kind, amplitude, period, phase, ramp in _components(motion):
        row = rows[_AXIS[kind]]
        for order, value in enumerate(ramped_sine(amplitude, period, phase, ramp, t)):
            row[order] += value
    return rows


def tank_state(case: Case, t: float) -> TankState:
    """Pose, velocity and acceleration of the tank at time t.

    The rotation centre c (tank coordinates) moves by (X, Y) and the tank turns by theta about it:
    r = c + (X, Y) + R(theta) (b - c). So the tank-frame origin is o = c + (X, Y) + d with
    d = -R(theta) c, and since d turns with the tank, o' = (X', Y') + theta' z x d and
    o'' = (X'', Y'') + theta'' z x d - theta'^2 d.
    """
    if case.motion.kind == "none":
        return TankState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    (x, vx, ax), (y, vy, ay), (angle, omega, alpha) = _excitation_rows(case.motion, t)
    cx, cy = case.roll_center
    cos_a, sin_a = math.cos(angle), math.sin(angle)
    dx = -(cos_a * cx - sin_a * cy)
    dy = -(sin_a * cx + cos_a * cy)
    return TankState(
        float(x + (cx + dx)),  # (cx + dx) first: exactly 0 without roll, so sway is X itself
        float(y + (cy + dy)),
        float(angle),
        float(vx - omega * dy),
        float(vy + omega * dx),
        float(omega),
        float(ax - alpha * dy - omega * omega * dx),
        float(ay + alpha * dx - omega * omega * dy),
        float(alpha),
    )


def to_inertial(body: np.ndarray, state: TankState) -> np.ndarray:
    """Inertial positions (M, 2) of points given in tank coordinates."""
    cos_a, sin_a = math.cos(state.angle), math.sin(state.angle)
    x = state.x + cos_a * body[:, 0] - sin_a * body[:, 1]
    y = state.y + sin_a * body[:, 0] + cos_a * body[:, 1]
    return np.stack([x, y], axis=1)


def point_to_inertial(bx: float, by: float, state: TankState) -> tuple[float, float]:
    """`to_inertial` of one point, in floats: the same operations in the same order, so the same
    result, without the 10 us a one-row array costs (a pressure probe, every step)."""
    cos_a, sin_a = math.cos(state.angle), math.sin(state.angle)
    return state.x + cos_a * bx - sin_a * by, state.y + sin_a * bx + cos_a * by


def to_tank(position: np.ndarray, state: TankState) -> np.ndarray:
    """Tank coordinates (M, 2) of inertial positions: b = R(-angle) (r - origin)."""
    cos_a, sin_a = math.cos(state.angle), math.sin(state.angle)
    dx = position[:, 0] - state.x
    dy = position[:, 1] - state.y
    return np.stack([cos_a * dx + sin_a * dy, -sin_a * dx + cos_a * dy], axis=1)


def rigid_velocity(position: np.ndarray, state: TankState) -> np.ndarray:
    """Velocity (M, 2) of tank-fixed points at inertial positions: v = v_origin + omega z x (r - origin)."""
    u = state.vx - state.omega * (position[:, 1] - state.y)
    v = state.vy + state.omega * (position[:, 0] - state.x)
    return np.stack([u, v], axis=1)


def rigid_acceleration(position: np.ndarray, state: TankState) -> np.ndarray:
    """Acceleration (M, 2) of tank-fixed points: a = a_origin + alpha z x (r - o) - omega^2 (r - o)."""
    dx = position[:, 0] - state.x
    dy = position[:, 1] - state.y
    w2 = state.omega * state.omega
    ax = state.ax - state.alpha * dy - w2 * dx
    ay = state.ay + state.alpha * dx - w2 * dy
    return np.stack([ax, ay], axis=1)
