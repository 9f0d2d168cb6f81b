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


def test_the_default_cg_tolerance_leaves_an_algebraic_error_far_below_the_methods_own():
    """Still water's pressure equation at case 1's spacing, solved from zero to the default
    `solver.tolerance`, is within 1e-5 rho g h of the exact solution of that system: a hundredth of
    the method's own error in still water (0.1-0.2 % of rho g h), so the tolerance is not what limits
    a pressure. (At a tolerance of 1e-5 this system keeps 1.3e-5 rho g h, at 1e-6 1.6e-6.)"""
    import scipy.sparse.linalg as spla

    from mps_cli.case import load_case
    from mps_cli.ppe import MultilevelCG
    from mps_cli.run import make_solver

    from .conftest import CASES

    case = load_case(CASES / "hydrostatic.toml")  # l0 = 3 mm, as case 1
    solver = make_solver(case)
    last = {}
    solve = solver.ppe.solve

    def keep(matrix, b, x0):
        last["system"] = (matrix, b)  # assembled anew each step, so no copy is needed
        return solve(matrix, b, x0)

    solver.ppe.solve = keep
    for _ in range(30):  # past the start's first adjustments
        solver.step()
    matrix, b = last["system"]
    exact = spla.spsolve(matrix.tocsr().tocsc(), b)
    x, stats = MultilevelCG(case.solver.tolerance, 500).solve(matrix, b, np.zeros_like(b))
    assert stats.converged
    rho_g_h = case.fluid.density * case.fluid.gravity * case.fluid.depth
    assert np.abs(x - exact).max() < 1e-5 * rho_g_h
