"""Solver pieces that are not operators: wall guard, dummy pressure, tank placement."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mps_cli import motion
from mps_cli.case import parse_case
from mps_cli.particles import DUMMY, WALL
from mps_cli.run import make_solver

L0 = 0.003


@pytest.mark.parametrize("kind", ["sway", "roll"])
def test_wall_guard_puts_a_particle_back_and_reflects_it(kind):
    amplitude = 5.0 if kind == "roll" else 0.05  # degrees or m
    case = parse_case(f"[motion]\nkind = '{kind}'\namplitude = {amplitude}\nperiod = 1.0\n")
    solver = make_solver(case)
    state = solver._place_tank(0.3)
    p = solver.particles
    p.position[: solver.n_fluid] = motion.to_inertial(p.body_position[: solver.n_fluid], state)
    # Particle 0 sits in the floor, between two wall particles, falling at 1 m/s relative to the tank.
    p.position[0] = motion.to_inertial(np.array([[0.3015, -0.1 * L0]]), state)[0]
    wall_velocity = motion.rigid_velocity(p.position[:1], state)[0]
    cos_a, sin_a = math.cos(state.angle), math.sin(state.angle)
    down = np.array([sin_a, -cos_a])  # tank -y in the inertial frame
    p.velocity[0] = wall_velocity + 1.0 * down + 0.2 * np.array([cos_a, sin_a])
    before = p.position[1:].copy()
    solver._guard_walls()
    local = motion.to_tank(p.position[:1], state)[0]
    assert local[1] == pytest.approx(0.5 * L0)
    assert local[0] == pytest.approx(0.3015)
    relative = p.velocity[0] - wall_velocity
    e = case.method.collision_restitution
    assert relative @ -down == pytest.approx(e * 1.0)  # now moving up, slowed by the restitution
    assert relative @ np.array([cos_a, sin_a]) == pytest.approx(0.2)  # tangential part kept
    assert np.array_equal(p.position[1:], before)  # nobody else moved


def test_dummy_pressure_choices():
    for choice, expect in (("zero", 0.0), ("wall", 500.0)):
        case = parse_case(f"[method]\ndummy_pressure = '{choice}'\n[motion]\nkind = 'none'\n")
        solver = make_solver(case)
        p = solver.particles
        p.pressure[p.kind == WALL] = 500.0
        solver._dummy_pressure()
        assert np.all(p.pressure[p.kind == DUMMY] == expect)
    case = parse_case("[method]\ndummy_pressure = 'hydrostatic'\n[motion]\nkind = 'none'\n")
    solver = make_solver(case)
    p = solver.particles
    p.pressure[p.kind == WALL] = 500.0
    solver._dummy_pressure()
    dummies = np.flatnonzero(p.kind == DUMMY)
    below_floor = dummies[
        np.isclose(p.body_position[dummies, 1], -2 * L0) & (np.abs(p.body_position[dummies, 0] - 0.3) < 0.1)
    ]
    assert p.pressure[below_floor] == pytest.approx(500.0 + 1000 * 9.81 * 2 * L0)


def test_walls_and_dummies_ride_with_the_tank():
    case = parse_case("[motion]\nkind = 'heave'\namplitude = 0.01\nperiod = 0.5\n")
    solver = make_solver(case)
    state = solver._place_tank(0.2)
    p = solver.particles
    rigid = p.kind != 0
    assert p.position[rigid] == pytest.approx(p.body_position[rigid] + [0.0, state.y])
    assert p.velocity[rigid] == pytest.approx(np.tile([0.0, state.vy], (int(rigid.sum()), 1)))


def test_one_step_keeps_still_water_still():
    solver = make_solver(parse_case("[motion]\nkind = 'none'\n"))
    stats = solver.step()
    assert stats.max_courant < 0.01
    assert solver.ppe.tolerance == solver.case.solver.tolerance
    assert stats.residual <= solver.ppe.tolerance  # the solve met the case's tolerance
    assert stats.n_surface == 199  # the top row, one particle per column


def test_spatial_order_keeps_lattice_neighbours_close_in_memory():
    from mps_cli.solver import spatial_order

    i, j = np.meshgrid(np.arange(64), np.arange(16))
    lattice = np.stack([i.ravel(), j.ravel()], axis=1) * L0
    order = spatial_order(lattice, 2 * L0)
    assert sorted(order.tolist()) == list(range(len(lattice)))
    rank = np.empty(len(order), int)
    rank[order] = np.arange(len(order))
    # Row-major numbering puts the neighbour above 64 rows away; the Z-order curve, a few.
    above = np.abs(rank[64:] - rank[:-64])
    assert np.median(above) < 16


def test_reordered_rows_keep_each_particle_identity_in_the_output():
    from mps_cli.run import frame_state

    case = parse_case("[motion]\nkind = 'none'\n[time]\nend = 1.0\ndt = 5e-4\n")
    solver = make_solver(case)
    nf = solver.n_fluid
    start = solver.particles.position[:nf].copy()
    rng = np.random.default_rng(2)
    solver.particles.permute_fluid(rng.permutation(nf))  # as if the flow had mixed them
    for _ in range(60):  # reorders at the first step and at the next AMG setup
        solver.step()
    p = solver.particles
    assert not np.array_equal(p.identity[:nf], np.arange(nf))
    written = frame_state(solver, ("position",))["position"][:nf]
    # Still water: every particle is still where it started, so the output rows are in place.
    assert np.abs(written - start).max() < 0.1 * L0
    assert np.array_equal(p.in_identity_order(p.kind), np.sort(p.kind))


@pytest.mark.parametrize(("preset", "dt"), [("consistent", 1e-3), ("zhang-wan-2012", 2e-4)])
def test_a_kept_neighbour_list_holds_every_pair_within_the_kernel_radius(preset, dt):
    """Wherever a step asks for the neighbour list (at r^n and at r*), the list,
    built where the particles were some steps before, holds every pair now closer than the largest
    kernel radius. The default method keeps its list over several steps of this sloshing tank and
    builds it again as the liquid moves; the paper's method, whose list has no skin beyond its 4 l0
    Laplacian, builds it at every step."""
    from mps_cli.neighbors import find_neighbors

    case = parse_case(
        f"[tank]\nlength = 0.2\nheight = 0.12\n[fluid]\ndepth = 0.06\n[particles]\nspacing = 0.005\n"
        f"[motion]\nkind = 'sway'\namplitude = 0.02\nperiod = 0.45\n[time]\nend = 1.0\ndt = {dt}\n"
        f"[method]\npreset = '{preset}'\n"
    )
    solver = make_solver(case)
    m, count = solver.n_active, solver.particles.count
    kept = solver._neighbors_now
    checks = []

    def checked(escaped, start_of_step):
        nl = kept(escaped, start_of_step)
        pos, active = solver.particles.position, solver.particles.active
        if solver._skin > 0.0:  # (without a skin the paper's list is exact at r^n only)
            fresh = find_neighbors(pos, m, solver.scalars.kernel_radius, active)
            rows = np.repeat(np.arange(m), np.diff(fresh.offsets.astype(np.int64)))
            listed = np.repeat(np.arange(m), np.diff(nl.offsets.astype(np.int64))) * count + nl.indices
            assert np.isin(rows * count + fresh.indices, listed).all()
        checks.append(start_of_step)
        return nl

    solver._neighbors_now = checked
    builds = sum(solver.step().neighbor_builds for _ in range(300))
    assert checks.count(True) == 300 and len(checks) == 600
    if preset == "consistent":
        assert 300 / 40 < builds < 300 / 2  # kept for a few steps at a time, then built again
    else:
        assert builds == 300
