"""Shared fixtures: small cases that run in seconds."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
CASES = ROOT / "cases"

SMALL_TANK = """
title = "small still-water tank for tests"
[tank]
length = 0.2
height = 0.1
closed = true
[fluid]
depth = 0.06
[particles]
spacing = 0.004
[motion]
kind = "none"
[time]
end = 0.02
dt = 4e-4
[[probes]]
name = "bottom"
position = [0.1, 0.0]
[[probes]]
name = "level"
kind = "elevation"
position = [0.1, 0.0]
[output]
frame_interval = 0.004
"""


@dataclass
class StillWater:
    """Samples of a still-water run of SMALL_TANK taken after it settled (see `run_still_water`)."""

    case: object
    solver: object
    bottom: list[float] = field(default_factory=list)  # floor probe, Pa
    level: list[float] = field(default_factory=list)  # elevation probe, m
    volume: list[float] = field(default_factory=list)  # mean n*/n0 of the interior
    deep_surface: list[int] = field(default_factory=list)  # surface flags more than 3 rows deep


def run_still_water(overrides: tuple[str, ...] | list[str], settle: float, end: float) -> StillWater:
    """Run SMALL_TANK to `end` and sample it every step from `settle` on."""
    from mps_cli.case import parse_case
    from mps_cli.probes import ProbeRecorder
    from mps_cli.run import make_solver

    case = parse_case(SMALL_TANK, [f"time.end={end}", *overrides])
    solver = make_solver(case)
    recorder = ProbeRecorder(case, solver.n_fluid, solver.n_active)
    out = StillWater(case, solver)
    l0, depth, particles = case.particles.spacing, case.still_depth, solver.particles
    while solver.time < end - 1e-12:
        stats = solver.step(until=end)
        if solver.time < settle:
            continue
        values = recorder.values(particles, solver.tank)
        out.bottom.append(values["bottom"])
        out.level.append(values["level"])
        out.volume.append(stats.volume_ratio)
        deep = particles.position[: solver.n_fluid, 1] < depth - 3 * l0  # never surface in still water
        out.deep_surface.append(int(np.count_nonzero(particles.surface[: solver.n_fluid][deep])))
    return out


@pytest.fixture
def small_case_file(tmp_path: Path) -> Path:
    path = tmp_path / "small.toml"
    path.write_text(SMALL_TANK)
    return path
