"""Analytic validation: still water keeps p = rho g (h - y) with no pressure holes (DESIGN.md section 1)."""

from __future__ import annotations

import numpy as np
import pytest

from .conftest import run_still_water

SETTLE = 0.6  # s: the lattice start rearranges, then the pressure field settles
END = 1.2


@pytest.fixture(scope="module")
def settled():
    run = run_still_water((), SETTLE, END)
    solver = run.solver
    return (
        run.case,
        solver.particles,
        solver,
        np.array(run.bottom),
        np.array(run.level),
        np.array(run.deep_surface),
        np.array(run.volume),
    )


def test_bottom_pressure_is_rho_g_h(settled):
    case, *_, bottom, _level, _holes, _volume = settled
    rho_g_h = case.fluid.density * case.fluid.gravity * case.still_depth
    assert bottom.mean() == pytest.approx(rho_g_h, rel=0.04)
    assert bottom.std() < 0.1 * rho_g_h


def test_pressure_follows_depth_inside_the_fluid(settled):
    case, particles, solver, *_ = settled
    nf = solver.n_fluid
    y = particles.position[:nf, 1]
    p = particles.pressure[:nf]
    interior = ~particles.surface[:nf]
    slope, intercept = np.polyfit(y[interior], p[interior], 1)
    rho_g = case.fluid.density * case.fluid.gravity
    assert -slope == pytest.approx(rho_g, rel=0.1)
    assert intercept / rho_g == pytest.approx(case.still_depth, rel=0.1)


def test_no_pressure_holes_inside_the_fluid(settled):
    *_, holes, _volume = settled
    assert holes.max() == 0


def test_level_and_volume_hold(settled):
    case, *_, level, _holes, volume = settled
    assert np.median(level) == pytest.approx(case.still_depth, abs=case.particles.spacing)
    assert abs(volume.mean() - 1.0) < 0.01
