"""The per-step reductions of `mps_cli.updates` against the NumPy lines they replace."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mps_cli.operators import KERNELS, weight, weight_and_reciprocal
from mps_cli.updates import fastest_speeds, largest_active


def same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


@pytest.mark.parametrize("seed", range(40))
def test_fastest_speeds_and_largest_pressure_match_numpy_nan_included(seed):
    rng = np.random.default_rng(seed)
    count = int(rng.integers(1, 60))
    nf = int(rng.integers(0, count + 1))
    velocity = rng.normal(size=(count, 2))
    pressure = rng.normal(size=count)
    active = rng.random(count) < 0.7
    if seed % 3 == 0:
        velocity[rng.integers(0, count), rng.integers(0, 2)] = np.nan
    if seed % 4 == 0:
        pressure[rng.integers(0, count)] = np.nan
    speeds = np.sqrt((velocity[:nf][active[:nf]] ** 2).sum(axis=1))
    fluid = float(speeds.max()) if speeds.size else 0.0
    wall = float(np.abs(velocity[nf:]).max(initial=0.0))
    got_fluid, got_wall = fastest_speeds(velocity, active, nf)
    assert same(got_fluid, fluid) and same(got_wall, wall)
    assert same(largest_active(pressure[:nf], active), float(pressure[:nf][active[:nf]].max(initial=0.0)))


@pytest.mark.parametrize("kernel", KERNELS)
def test_weight_and_reciprocal_are_the_weight_and_one_over_r(kernel):
    re = 2.1
    for r in np.linspace(1e-3, re * (1 - 1e-12), 997):
        w, inverse = weight_and_reciprocal(KERNELS[kernel], r, re)
        assert w == pytest.approx(weight(KERNELS[kernel], r, re), rel=1e-14, abs=1e-15)
        assert inverse == pytest.approx(1.0 / r, rel=1e-15)
