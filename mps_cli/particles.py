"""Struct-of-arrays particle state and the kind codes (DESIGN.md section 1)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FLUID = 0
"""Fluid particle: moves with the flow, solves the pressure equation unless it is on the surface."""
WALL = 1
"""Wall particle on the tank boundary: moves with the tank, solves the pressure equation."""
DUMMY = 2
"""Dummy particle outside the wall: moves with the tank, only fills the kernel support."""


@dataclass
class Particles:
    """The state of all particles, one row per particle, in the inertial frame.

    Fluid particles come first, then wall, then dummy particles; the order never changes, so a
    particle's index is its identity for the whole run.
    """

    position: np.ndarray  # (N, 2) float64, m
    velocity: np.ndarray  # (N, 2) float64, m/s
    pressure: np.ndarray  # (N,) float64, Pa
    kind: np.ndarray  # (N,) int8, FLUID / WALL / DUMMY
    surface: np.ndarray  # (N,) bool, free-surface flag of the last step
    body_position: np.ndarray  # (N, 2) float64, m, tank coordinates of wall and dummy particles
    escape_time: np.ndarray  # (N,) float64, s, when a fluid particle left the computation; NaN: never

    @property
    def active(self) -> np.ndarray:
        """(N,) bool: the particles still in the computation (all but escaped fluid)."""
        return np.isnan(self.escape_time)

    @property
    def count(self) -> int:
        return int(self.kind.shape[0])

    def count_of(self, kind: int) -> int:
        return int(np.count_nonzero(self.kind == kind))
