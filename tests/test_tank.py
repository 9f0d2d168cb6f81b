"""Polygonal tanks and baffles: the particles they make, what is refused, hydrostatics, no leaks."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from mps_cli import tank as shapes
from mps_cli.case import CaseError, parse_case
from mps_cli.geometry import initial_particles, polygon_particles
from mps_cli.motion import tank_state, to_tank
from mps_cli.particles import DUMMY, FLUID, WALL
from mps_cli.run import make_solver

CHAMFERED = """
title = "a small chamfered tank"
[tank]
vertices = [[0.05, 0.0], [0.35, 0.0], [0.4, 0.05], [0.4, 0.2], [0.3, 0.3], [0.1, 0.3], [0.0, 0.2], [0.0, 0.05]]
[fluid]
depth = 0.12
[particles]
spacing = 0.01
[motion]
kind = "none"
[time]
end = 0.3
[[probes]]
name = "floor"
position = [0.2, 0.0]
time_window = 0.1
[[probes]]
name = "slope"            # the middle of the lower left chamfer, 0.095 m below the surface
position = [0.025, 0.025]
time_window = 0.1
[[probes]]
name = "tank"
kind = "force"
time_window = 0.1
"""


def _min_distance(points: np.ndarray) -> float:
    return float(cKDTree(points).query(points, 2)[0][:, 1].min())


def test_polygon_walls_have_no_gap_and_no_crowding():
    case = parse_case(CHAMFERED)
    particles = initial_particles(case)
    l0 = case.particles.spacing
    boundary = particles.position[particles.kind != FLUID]
    assert _min_distance(boundary) >= 0.5 * l0 - 1e-12
    # Along every layer the neighbours are about one spacing apart: no gap lets fluid through.
    walls = particles.position[particles.kind == WALL]
    assert cKDTree(walls).query(walls, 2)[0][:, 1].max() <= 1.05 * l0
    # The fluid sits inside, at least l0 / 2 from every wall line.
    fluid = particles.position[particles.kind == FLUID]
    starts, ends = case.wall_segments
    assert shapes.distance_to_segments(fluid, starts, ends).min() >= 0.5 * l0 - 1e-12
    assert shapes.inside_polygon(fluid, case.polygon.vertices).all()
    assert np.all(particles.kind[: len(fluid)] == FLUID) and np.all(particles.kind[-5:] == DUMMY)


def test_the_polygon_path_reproduces_the_lattice_rectangle():
    case = parse_case("[tank]\nlength = 0.2\nheight = 0.1\n[particles]\nspacing = 0.01\n[fluid]\ndepth = 0.05\n")
    assert case.on_lattice
    lattice = initial_particles(case)
    position, kind = polygon_particles(case)
    for k in (FLUID, WALL, DUMMY):
        a = np.round(lattice.position[lattice.kind == k] / 0.01).astype(int)
        b = np.round(position[kind == k] / 0.01).astype(int)
        assert sorted(map(tuple, a)) == sorted(map(tuple, b))


def test_a_rectangle_need_not_be_a_whole_number_of_spacings():
    case = parse_case(
        "[tank]\nlength = 0.205\nheight = 0.1\n[particles]\nspacing = 0.01\njitter = 0.0\n[fluid]\ndepth = 0.05\n"
    )
    assert not case.on_lattice
    particles = initial_particles(case)
    fluid = particles.position[particles.kind == FLUID]
    gaps = fluid[:, 0].min(), 0.205 - fluid[:, 0].max()
    assert gaps[0] == pytest.approx(gaps[1]) and 0.5 * 0.01 <= gaps[0] <= 0.01  # columns centred
    floor = particles.position[(particles.kind == WALL) & (np.abs(particles.position[:, 1]) < 1e-12)]
    assert len(floor) == 21  # round(20.5) = 20 steps of 0.01025 m, both ends included
    assert np.diff(np.sort(floor[:, 0])) == pytest.approx(np.full(20, 0.205 / 20))


def test_clockwise_vertices_are_reordered_and_fill_ratio_is_of_the_area():
    counter = "[[0.05, 0.0], [0.35, 0.0], [0.4, 0.05], [0.4, 0.2], [0.3, 0.3], [0.1, 0.3], [0.0, 0.2], [0.0, 0.05]]"
    reverse = "[[0.0, 0.05], [0.0, 0.2], [0.1, 0.3], [0.3, 0.3], [0.4, 0.2], [0.4, 0.05], [0.35, 0.0], [0.05, 0.0]]"
    clockwise = CHAMFERED.replace(counter, reverse).replace("depth = 0.12", "fill_ratio = 0.5")
    assert reverse in clockwise
    case = parse_case(clockwise)
    assert shapes.signed_area(case.polygon.vertices) > 0
    assert shapes.area_below(case.polygon.vertices, case.still_depth) == pytest.approx(0.5 * case.polygon.area)


@pytest.mark.parametrize(
    ("vertices", "message"),
    [
        ("[[0, 0], [0.3, 0.3], [0.3, 0], [0, 0.3]]", "not a simple polygon"),
        ("[[0, 0], [0.3, 0], [0.3, 0.3], [0.005, 0.3], [0, 0.295]]", "shorter than 2 particles.spacing"),
        ("[[0.1, 0.1], [0.4, 0.1], [0.4, 0.4], [0.1, 0.4]]", "shift them so that both start at 0"),
        ("[[0, 0], [0.03, 0], [0.03, 0.3], [0, 0.3]]", "too small for 4 particles"),
    ],
)
def test_bad_polygons_are_refused_with_the_reason(vertices, message):
    with pytest.raises(CaseError, match=message):
        parse_case(f"[tank]\nvertices = {vertices}\n[particles]\nspacing = 0.01\n[fluid]\ndepth = 0.05\n")


def test_baffle_keys_are_checked():
    base = "[tank]\nlength = 0.4\nheight = 0.3\n[particles]\nspacing = 0.01\n[fluid]\ndepth = 0.1\n"
    with pytest.raises(CaseError, match=r"baffles\[0\] has its end \[0.2, 0.5\] outside the tank"):
        parse_case(base + "[[baffles]]\nstart = [0.2, 0.0]\nend = [0.2, 0.5]\n")
    with pytest.raises(CaseError, match="shorter than 2 particles.spacing"):
        parse_case(base + "[[baffles]]\nstart = [0.2, 0.0]\nend = [0.2, 0.015]\n")
    with pytest.raises(CaseError, match="'plate' is not allowed"):
        parse_case(base + "[[probes]]\nname = 'F'\nkind = 'force'\nwall = 'plate'\n")


def test_chamfered_tank_is_hydrostatic_on_the_floor_and_the_inclined_wall(tmp_path):
    import h5py

    from mps_cli.run import run_case

    case = parse_case(CHAMFERED)
    path = tmp_path / "still.h5"
    assert run_case(case, path).status == "completed"
    with h5py.File(path, "r") as f:
        last = {name: f["probes"][name][-1] for name in f["probes"] if name != "time"}
    rho_g, depth = 1000.0 * 9.81, 0.12
    assert last["floor"] == pytest.approx(rho_g * depth, rel=0.02)
    assert last["slope"] == pytest.approx(rho_g * (depth - 0.025), rel=0.02)
    # The load on the tank is the weight of its liquid: 0.4 x 0.12 less the two 0.05 chamfer corners.
    weight = rho_g * (0.4 * depth - 0.05**2)
    assert last["tank.fy"] == pytest.approx(-weight, rel=0.02)
    assert abs(last["tank.fx"]) < 1e-4 * weight  # a symmetric tank: no net side load


BAFFLED = """
title = "violent sway of a small tank with a baffle"
[tank]
length = 0.4
height = 0.3
[fluid]
depth = 0.15
[particles]
spacing = 0.01
[motion]
kind = "sway"
amplitude = 0.04
period = 0.7
[[baffles]]
start = [0.2, 0.0]
end = [0.2, 0.11]
[time]
end = 1.0
"""


def test_no_particle_crosses_a_wall_or_a_baffle_in_a_violent_run():
    case = parse_case(BAFFLED)
    solver = make_solver(case)
    plate = case.baffles[0]
    half = case.baffle_half_thickness(plate)
    p = solver.particles
    # The solver renumbers fluid rows as it goes; follow each particle by its t = 0 index.
    side = np.sign(p.position[: solver.n_fluid, 0] - 0.2)[np.argsort(p.identity[: solver.n_fluid])]
    worst_outside, worst_plate = 0.0, np.inf
    while solver.time < case.time.end - 1e-9:
        solver.step(case.time.end)
        state = tank_state(case, solver.time)
        active = p.active[: solver.n_fluid]
        who = p.identity[: solver.n_fluid][active]
        local = to_tank(p.position[: solver.n_fluid][active], state)
        worst_outside = max(worst_outside, -local[:, 0].min(), local[:, 0].max() - 0.4, -local[:, 1].min())
        low = local[:, 1] < plate.end[1]  # beside the plate, not above it
        worst_plate = min(worst_plate, np.abs(local[low, 0] - 0.2).min(initial=np.inf))
        # Nothing well below the plate's top changes side through it.
        now = np.sign(local[:, 0] - 0.2)
        crossed = (now != side[who]) & (local[:, 1] < plate.end[1] - 2 * case.particles.spacing)
        side[who] = now
        assert not crossed.any(), f"a particle went through the baffle at t = {solver.time:.3f} s"
    assert solver.time == pytest.approx(1.0)
    assert worst_outside <= 0.0  # never beyond a wall line
    assert worst_plate >= half  # never inside the plate


PILLAR = """
[tank]
vertices = [[0, 0], [0.1, 0], [0.1, 0.06], [0.12, 0.06], [0.12, 0], [0.24, 0], [0.24, 0.15], [0, 0.15]]
[particles]
spacing = 0.01
[fluid]
depth = 0.1
[motion]
kind = "none"
"""


def test_the_wall_guard_never_pushes_liquid_through_a_thin_solid_part():
    from mps_cli.solver import guard_segments, guard_table

    case = parse_case(PILLAR)  # a solid step 2 spacings wide, thinner than the 3 boundary layers
    table = guard_table(case)
    behind = (case.particles.wall_layers + case.dummy_layers) * case.particles.spacing
    position = np.array([[0.092, 0.03], [0.128, 0.03], [0.098, 0.03], [0.103, 0.03], [0.11, 0.058]])
    velocity = np.array([[0.0, 0.0], [0.5, 0.0], [0.1, 0.0], [0.2, 0.0], [0.0, -0.3]])
    guard_segments(
        position, velocity, np.ones(5, dtype=bool), 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, table,
        np.ascontiguousarray(case.polygon.vertices), 0.005, behind, 0.2,
    )  # fmt: skip
    assert position[0] == pytest.approx([0.092, 0.03])  # beside the step, 0.8 l0 off its face: left alone
    assert position[1] == pytest.approx([0.128, 0.03]) and velocity[1] == pytest.approx([0.5, 0.0])
    assert position[2] == pytest.approx([0.095, 0.03]) and velocity[2] == pytest.approx([-0.02, 0.0])
    assert position[3] == pytest.approx([0.095, 0.03])  # inside the step: back out where it went in
    assert position[4] == pytest.approx([0.11, 0.065]) and velocity[4] == pytest.approx([0.0, 0.06])


def test_boundary_layers_stay_out_of_the_liquid_beside_a_thin_solid_part():
    case = parse_case(PILLAR + "[method]\ndummy_pressure = 'neumann'\nre_laplacian = 4.0\n")  # 4 layers
    particles = initial_particles(case)
    boundary = particles.position[particles.kind != FLUID]
    fluid = particles.position[particles.kind == FLUID]
    assert cKDTree(boundary).query(fluid)[0].min() >= 0.5 * case.particles.spacing


def test_more_polygon_and_baffle_refusals():
    base = "[particles]\nspacing = 0.01\n[fluid]\ndepth = 0.05\n"
    with pytest.raises(CaseError, match="not a simple polygon"):  # a vertex on another edge
        parse_case("[tank]\nvertices = [[0, 0], [0.2, 0], [0.2, 0.15], [0.1, 0.15], [0.1, 0]]\n" + base)
    tank = "[tank]\nlength = 0.4\nheight = 0.3\n"
    plate = "[[baffles]]\nname = '{}'\nstart = [{}, 0.0]\nend = [{}, 0.1]\n"
    with pytest.raises(CaseError, match="name = 'left' is taken"):
        parse_case(tank + base + plate.format("left", 0.2, 0.2))
    with pytest.raises(CaseError, match="name = 'baffle2' is taken"):
        parse_case(
            tank + base + plate.format("baffle2", 0.1, 0.1) + "[[baffles]]\nstart = [0.3, 0.0]\nend = [0.3, 0.1]\n"
        )
    with pytest.raises(CaseError, match="outside the tank's polygon"):
        parse_case(CHAMFERED + "[[probes]]\nname = 'out'\nposition = [0.01, 0.01]\n")
