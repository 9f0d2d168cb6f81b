"""Rigid tank motion: pose and velocity at time t, and the maps between tank and inertial frames.

The pose is (x, y, angle): a point b fixed in the tank sits at r = (x, y) + R(angle) b in the
inertial frame, so (x, y) is where the tank-frame origin (inner bottom-left corner) is. Excitation,
Zhang & Wan (2012) eq. 18: X(t) = A s(t) sin(2 pi t / T), with s(t) a smooth ramp
s = (1 - cos(pi t / ramp)) / 2 for t < ramp and 1 after.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mps_cli.case import Case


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


def excitation(case: Case, t: float) -> tuple[float, float, float]:
    """The excitation X(t) (m for sway and heave, rad for roll) and its first two time derivatives."""
    motion = case.motion
    if motion.kind == "none":
        return 0.0, 0.0, 0.0
    amplitude = math.radians(motion.amplitude) if motion.kind == "roll" else motion.amplitude
    omega = 2.0 * math.pi / motion.period
    s, ds, d2s = _ramp(t, motion.ramp)
    sine, cosine = math.sin(omega * t), math.cos(omega * t)
    value = amplitude * s * sine
    rate = amplitude * (ds * sine + s * omega * cosine)
    acceleration = amplitude * (d2s * sine + 2.0 * ds * omega * cosine - s * omega * omega * sine)
    return value, rate, acceleration


def tank_state(case: Case, t: float) -> TankState:
    """Pose, velocity and acceleration of the tank at time t."""
    value, rate, acceleration = excitation(case, t)
    kind = case.motion.kind
    if kind == "sway":
        return TankState(value, 0.0, 0.0, rate, 0.0, 0.0, acceleration, 0.0, 0.0)
    if kind == "heave":
        return TankState(0.0, value, 0.0, 0.0, rate, 0.0, 0.0, acceleration, 0.0)
    if kind == "roll":
        cx, cy = case.roll_center
        cos_a, sin_a = math.cos(value), math.sin(value)
        # The roll axis c stays put: origin o = c - R(angle) c moves on a circle about c, so its
        # velocity is omega z x (o - c) and its acceleration alpha z x (o - c) - omega^2 (o - c).
        ox = cx - (cos_a * cx - sin_a * cy)
        oy = cy - (sin_a * cx + cos_a * cy)
        rx, ry = ox - cx, oy - cy
        return TankState(
            ox,
            oy,
            value,
            -rate * ry,
            rate * rx,
            rate,
            -acceleration * ry - rate * rate * rx,
            acceleration * rx - rate * rate * ry,
            acceleration,
        )
    return TankState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def to_inertial(body: np.ndarray, state: TankState) -> np.ndarray:
    """Inertial positions (M, 2) of points given in tank coordinates."""
    cos_a, sin_a = math.cos(state.angle), math.sin(state.angle)
    x = state.x + cos_a * body[:, 0] - sin_a * body[:, 1]
    y = state.y + sin_a * body[:, 0] + cos_a * body[:, 1]
    return np.stack([x, y], axis=1)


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
