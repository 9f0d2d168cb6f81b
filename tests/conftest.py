"""Shared fixtures: small cases that run in seconds."""

from __future__ import annotations

from pathlib import Path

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


@pytest.fixture
def small_case_file(tmp_path: Path) -> Path:
    path = tmp_path / "small.toml"
    path.write_text(SMALL_TANK)
    return path
