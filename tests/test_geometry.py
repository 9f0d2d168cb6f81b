"""Geometry: the paper's particle counts, layers, n0 and lambda, and tank motion."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mps_cli import motion
from mps_cli.case import load_case, parse_case
from mps_cli.geometry import initial_particles, lattice_constants, particle_counts
from mps_cli.particles import DUMMY, FLUID, WALL

from .conftest import CASES


def test_case1_has_the_papers_particle_counts():
    particles = initial_particles(load_case(CASES / "case1.toml"))
    counts = particle_counts(particles)
    assert counts["fluid"] == 3980
    assert counts["total"] == 5804
    assert counts["wall"] == 600 and counts["dummy"] == 608 + 616


def test_layers_sit_on_and_outside_the_boundary():
    case = parse_case("[particles]\njitter = 0.0\n")  # the exact lattice, not the default preset's start
    p = initial_particles(case)
    wall = p.body_position[p.kind == WALL]
    on_boundary = (
        np.isclose(wall[:, 0], 0)
        | np.isclose(wall[:, 0], 0.6)
        | np.isclose(wall[:, 1], 0)
        | np.isclose(wall[:, 1], 0.3)
    )
    assert on_boundary.all()
    fluid = p.body_position[p.kind == FLUID]
    assert fluid[:, 0].min() == pytest.approx(0.003) and fluid[:, 0].max() == pytest.approx(0.597)
    assert fluid[:, 1].min() == pytest.approx(0.003) and fluid[:, 1].max() == pytest.approx(0.06)
    dummy = p.body_position[p.kind == DUMMY]
    assert dummy[:, 0].min() == pytest.approx(-0.006) and dummy[:, 1].max() == pytest.approx(0.306)
    # Kinds are ordered fluid, wall, dummy: the solver relies on it.
    assert np.all(np.diff(p.kind) >= 0)


def test_open_tank_has_no_ceiling():
    p = initial_particles(parse_case("[tank]\nclosed = false\n"))
    wall = p.body_position[p.kind == WALL]
    assert not np.any(np.isclose(wall[:, 1], 0.3) & (wall[:, 0] > 0.01) & (wall[:, 0] < 0.59))
    # floor 201 + two sides of 100 points each above the floor
    assert len(wall) == 201 + 2 * 100


def test_dam_break_column_has_twenty_particles_across():
    case = load_case(CASES / "dam_break.toml")
    fluid = initial_particles(case).body_position
    fluid = fluid[: particle_counts(initial_particles(case))["fluid"]]
    assert len(np.unique(np.round(fluid[:, 0] / case.particles.spacing))) == 20
    assert len(np.unique(np.round(fluid[:, 1] / case.particles.spacing))) == 40


@pytest.mark.parametrize("kernel", ["zhang-wan", "koshizuka"])
def test_n0_is_the_number_density_of_an_interior_particle(kernel):
    l0 = 0.003
    constants = lattice_constants(kernel, 2.1, 4.0, l0)
    offsets = [(i, j) for i in range(-5, 6) for j in range(-5, 6) if (i, j) != (0, 0)]
    r = np.array([math.hypot(i, j) * l0 for i, j in offsets])
    re = 2.1 * l0
    if kernel == "zhang-wan":
        w = np.where(r < re, re / (0.85 * r + 0.15 * re) - 1, 0.0)
    else:
        w = np.where(r < re, re / r - 1, 0.0)
    assert constants.n0 == pytest.approx(w.sum(), rel=1e-12)
    # Within 2.1 l0 a square lattice has 4 neighbours at l0, 4 at sqrt(2) l0 and 4 at 2 l0.
    assert np.count_nonzero(w) == 12
    # lambda is a weighted mean of r^2 over the Laplacian support: between l0^2 and (4 l0)^2.
    assert l0**2 < constants.lam < 16 * l0**2


def test_sway_pose_and_velocity_agree():
    case = parse_case("[motion]\nramp = 0.5\n")
    for t in (0.1, 0.4, 0.9):
        h = 1e-6
        a, b = motion.tank_state(case, t - h), motion.tank_state(case, t + h)
        assert motion.tank_state(case, t).vx == pytest.approx((b.x - a.x) / (2 * h), rel=1e-5, abs=1e-9)
    assert motion.tank_state(case, 2.0).x == pytest.approx(0.06 * math.sin(2 * math.pi * 2.0 / 1.3))
    assert motion.tank_state(case, 0.0).x == 0.0


def test_combined_sines_add_per_degree_of_freedom_as_the_formula_says():
    """tank_state of two sways and a roll, ramped, against X = sum A s(t) sin(omega t + phase) and
    its derivatives written out with NumPy: equal to the last bit."""
    case = parse_case(
        "[motion]\nkind = 'combined'\ncenter = [0.3, 0.0]\n"
        "[[motion.components]]\nkind = 'sway'\namplitude = 0.02\nperiod = 1.1\nphase = 30.0\nramp = 0.8\n"
        "[[motion.components]]\nkind = 'sway'\namplitude = 0.01\nperiod = 0.7\n"
        "[[motion.components]]\nkind = 'roll'\namplitude = 4.0\nperiod = 1.5\nramp = 0.3\n"
    )

    def sine(a, period, phase, ramp, t):
        w = 2 * math.pi / period
        s, ds, d2s = (
            (1.0, 0.0, 0.0)
            if ramp == 0 or t >= ramp
            else (
                0.5 * (1 - math.cos(math.pi * t / ramp)),
                0.5 * (math.pi / ramp) * math.sin(math.pi * t / ramp),
                0.5 * (math.pi / ramp) ** 2 * math.cos(math.pi * t / ramp),
            )
        )
        sn, cs = math.sin(w * t + phase), math.cos(w * t + phase)
        return a * np.array([s * sn, ds * sn + s * w * cs, d2s * sn + 2 * ds * w * cs - s * w * w * sn])

    for t in (0.2, 0.5, 1.7):
        sway = np.zeros(3) + sine(0.02, 1.1, math.radians(30.0), 0.8, t) + sine(0.01, 0.7, 0.0, 0.0, t)
        roll = np.zeros(3) + sine(math.radians(4.0), 1.5, 0.0, 0.3, t)
        assert np.array_equal(motion.excitation(case, t), np.array([sway, np.zeros(3), roll]))
        state = motion.tank_state(case, t)
        dx, dy = -(math.cos(roll[0]) * 0.3), -(math.sin(roll[0]) * 0.3)
        assert state.x == sway[0] + (0.3 + dx) and state.angle == roll[0]
        assert state.vx == sway[1] - roll[1] * dy and state.vy == 0.0 + roll[1] * dx


def test_roll_keeps_its_axis_fixed_and_velocity_is_rigid():
    case = parse_case("[motion]\nkind = 'roll'\namplitude = 10.0\ncenter = [0.3, 0.1]\n")
    axis = np.array([[0.3, 0.1]])
    body = np.array([[0.0, 0.0], [0.6, 0.3]])
    t, h = 0.37, 1e-6
    state = motion.tank_state(case, t)
    assert motion.to_inertial(axis, state) == pytest.approx(axis)
    moved = (
        motion.to_inertial(body, motion.tank_state(case, t + h))
        - motion.to_inertial(body, motion.tank_state(case, t - h))
    ) / (2 * h)
    assert motion.rigid_velocity(motion.to_inertial(body, state), state) == pytest.approx(moved, rel=1e-5)
    assert motion.to_tank(motion.to_inertial(body, state), state) == pytest.approx(body)


def test_tilted_surface_follows_its_slope_and_keeps_the_mean_depth():
    case = load_case(CASES / "natural_sloshing.toml", ["particles.jitter=0.0"])  # the exact lattice
    particles = initial_particles(case)
    fluid = particles.kind == FLUID
    x, y = particles.position[fluid, 0], particles.position[fluid, 1]
    l0, slope = case.particles.spacing, case.fluid.surface_slope
    columns = np.round(x / l0).astype(int)
    tops = np.array([y[columns == c].max() for c in np.unique(columns)])
    surface = case.surface_height(np.unique(columns) * l0)
    # Each column is filled to the last lattice point at or below the tilted surface.
    assert np.all(tops <= surface + 1e-9) and np.all(tops > surface - l0)
    assert tops[-1] - tops[0] == pytest.approx(slope * (x.max() - x.min()), abs=l0)
    # Whole particles under a tilted line: on average half a spacing less than the depth.
    assert tops.mean() == pytest.approx(case.still_depth - 0.5 * l0, abs=0.2 * l0)
    # The initial pressure is hydrostatic below the local surface.
    p = particles.pressure[fluid]
    expected = case.fluid.density * case.fluid.gravity * (case.surface_height(x) - y)
    assert np.allclose(p, expected)


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["fluid.surface_slope=0.5"], "fluid.surface_slope = 0.5 tilts the surface"),
    ],
)
def test_impossible_tilts_are_refused(overrides, message):
    from mps_cli.case import CaseError

    with pytest.raises(CaseError, match=message):
        load_case(CASES / "hydrostatic.toml", overrides)
    with pytest.raises(CaseError, match="needs fluid.depth or fluid.fill_ratio"):
        load_case(CASES / "dam_break.toml", ["fluid.surface_slope=0.01"])
