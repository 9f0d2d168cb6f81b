"""Shared helpers for the post-processing tests (imported explicitly; not a conftest.py).

Two kinds of run files: one made by the real solver on a tiny sloshing case (made once per test
session and shared), and small synthetic files written with `store.RunWriter`, whose contents the
tests choose (a rolled tank, a known pressure signal).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from mps_cli.store import ProbeInfo, RunWriter

TINY_CASE = """\
title = "tiny sway tank for the post-processing tests"

[tank]
length = 0.06
height = 0.06
closed = false

[fluid]
depth = 0.02

[particles]
spacing = 0.005

[motion]
kind = "sway"
amplitude = 0.002
period = 0.1

[time]
end = 0.1
dt = 0.001

[[probes]]
name = "P1"
kind = "pressure"
position = [0.06, 0.005]

[[probes]]
name = "H1"
kind = "elevation"
position = [0.055, 0.0]

[output]
frame_interval = 0.005
"""
"""12 x 12 cells of 5 mm, 4 particles deep, 100 steps of 1 ms: about half a second per run."""

_RUNS: dict[str, Path] = {}


def read_rows(path: Path) -> list[dict[str, str]]:
    """The rows of a CSV file (a sweep's summary) as dictionaries."""
    with path.open(newline="") as stream:
        return list(csv.DictReader(stream))


def write_tiny_case(folder: Path, text: str = TINY_CASE) -> Path:
    path = folder / "tiny.toml"
    path.write_text(text, encoding="utf-8")
    return path


def solver_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tiny case run by the real solver, once per session (the first call compiles Numba)."""
    if "tiny" not in _RUNS:
        from mps_cli.case import load_case
        from mps_cli.run import run_case

        folder = tmp_path_factory.mktemp("tiny_run")
        case = load_case(write_tiny_case(folder))
        result = run_case(case, folder / "tiny.h5")
        assert result.status == "completed", result.message
        _RUNS["tiny"] = folder / "tiny.h5"
    return _RUNS["tiny"]


CASE_TEMPLATE = """\
title = "synthetic"

[tank]
length = {length}
height = {height}
closed = {closed}

[particles]
spacing = {spacing}

[motion]
kind = "{motion}"
period = {period}

[[probes]]
name = "P1"
kind = "pressure"
position = [{length}, 0.01]

[[probes]]
name = "H1"
kind = "elevation"
position = [0.05, 0.0]
"""


def synthetic_run(
    path: Path,
    *,
    frames: int = 6,
    pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
    probe_time: np.ndarray | None = None,
    pressure: np.ndarray | None = None,
    status: str = "completed",
    motion: str = "sway",
    period: float = 1.0,
    title: str = "synthetic",
) -> dict[str, np.ndarray]:
    """A small run file written through the store: a 0.1 x 0.05 m tank, a 5 x 3 block of fluid.

    Every frame has the tank at `pose` (x, y, angle), the particles fixed in the tank frame, and
    pressure = 1000 * (frame + 1) * (particle index + 1) so that a test can tell frames apart.
    Returns the tank-frame positions ("body"), the kinds, and the probe data written.
    """
    length, height, spacing = 0.1, 0.05, 0.01
    fluid = np.array([[0.01 * (i + 1), 0.01 * (j + 1)] for j in range(3) for i in range(5)])
    wall = np.array([[0.0, 0.01 * j] for j in range(6)] + [[0.1, 0.01 * j] for j in range(6)])
    dummy = np.array([[-0.01, 0.01 * j] for j in range(6)])
    body = np.concatenate([fluid, wall, dummy])
    kind = np.array([0] * len(fluid) + [1] * len(wall) + [2] * len(dummy), dtype=np.int8)
    x, y, angle = pose
    c, s = math.cos(angle), math.sin(angle)
    inertial = np.stack([x + c * body[:, 0] - s * body[:, 1], y + s * body[:, 0] + c * body[:, 1]], axis=1)
    if probe_time is None:
        probe_time = np.linspace(0.01, 0.05 * (frames - 1), 20)
    if pressure is None:
        pressure = 100.0 * np.sin(2 * np.pi * probe_time / period) ** 2
    case = CASE_TEMPLATE.format(
        length=length, height=height, closed="true", spacing=spacing, motion=motion, period=period
    )
    writer = RunWriter(
        path,
        case_toml=case,
        title=title,
        kind=kind,
        probes=[ProbeInfo("P1", "pressure", (length, 0.01), "Pa"), ProbeInfo("H1", "elevation", (0.05, 0.0), "m")],
        fields=("position", "velocity", "pressure", "surface"),
        overwrite=True,
        attributes={"spacing": spacing, "dt": 0.01},
    )
    count = len(kind)
    # Probe samples and diagnostics are buffered and written with the first frame.
    for t, p in zip(probe_time, pressure, strict=True):
        writer.add_probe_sample(float(t), {"P1": float(p), "H1": 0.02 + 1e-4 * float(p)})
    for step in range(5 * (frames - 1)):
        writer.add_diagnostics(
            {
                "time": 0.01 * (step + 1),
                "dt": 0.01,
                "cg_iterations": 3,
                "residual": 1e-9,
                "max_courant": 0.1,
                "n_surface": 4,
                "volume_ratio": 1.0,
                "n_escaped": 0,
                "wall_seconds": 0.002,
            }
        )
    for frame in range(frames):
        state = {
            "position": inertial,
            "velocity": np.full((count, 2), 0.1 * frame),
            "pressure": 1000.0 * (frame + 1) * np.arange(1, count + 1),
            "surface": (np.arange(count) + frame) % 3 == 0,
        }
        writer.write_frame(0.05 * frame, pose, state)
    writer.finish(status, "" if status == "completed" else f"synthetic {status}")
    return {"body": body, "kind": kind, "probe_time": probe_time, "pressure": pressure}
