"""Struct-of-arrays particle state and the kind codes (DESIGN.md section 1)."""

from __future__ import annotations

from dataclasses import dataclass, field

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

    Fluid particles come first, then wall, then dummy particles. The solver may reorder the fluid
    rows among themselves so that particles close in space are close in memory (`permute_fluid`);
    `identity` keeps each row's index at t = 0, which is its index in output files
    (`in_identity_order`). Wall and dummy rows never move.
    """

    position: np.ndarray  # (N, 2) float64, m
    velocity: np.ndarray  # (N, 2) float64, m/s
    pressure: np.ndarray  # (N,) float64, Pa
    kind: np.ndarray  # (N,) int8, FLUID / WALL / DUMMY
    surface: np.ndarray  # (N,) bool, free-surface flag of the last step
    body_position: np.ndarray  # (N, 2) float64, m, tank coordinates of wall and dummy particles
    escape_time: np.ndarray  # (N,) float64, s, when a fluid particle left the computation; NaN: never
    identity: np.ndarray = field(default=None)  # type: ignore[assignment]  # (N,) int64, index at t = 0

    PER_PARTICLE = ("position", "velocity", "pressure", "kind", "surface", "body_position", "escape_time", "identity")

    def __post_init__(self) -> None:
        if self.identity is None:
            self.identity = np.arange(self.kind.shape[0], dtype=np.int64)

    @property
    def active(self) -> np.ndarray:
        """(N,) bool: the particles still in the computation (all but escaped fluid)."""
        return np.isnan(self.escape_time)

    @property
    def count(self) -> int:
        return int(self.kind.shape[0])

    def count_of(self, kind: int) -> int:
        return int(np.count_nonzero(self.kind == kind))

    def permute_fluid(self, order: np.ndarray) -> None:
        """Reorder the first len(order) rows (the fluid): row k takes what row order[k] held."""
        n = len(order)
        for name in self.PER_PARTICLE:
            values = getattr(self, name)
            values[:n] = values[:n][order]

    def in_identity_order(self, values: np.ndarray) -> np.ndarray:
        """A per-particle array (rows as now) rearranged by identity: row i is particle i of t = 0."""
        out = np.empty_like(values)
        out[self.identity] = values
        return out
