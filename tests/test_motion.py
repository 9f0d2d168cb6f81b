"""Combined and tabulated tank motion: poses, rigid velocities, motion files and their refusals."""

from __future__ import annotations

import math
from pathlib import Path

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from mps_cli import motion
from mps_cli.case import CaseError, load_case, parse_case
from mps_cli.cli import main

COMBINED = """
[motion]
center = [0.3, 0.05]
[[motion.components]]
kind = "sway"
amplitude = 0.02
period = 1.1
phase = 30.0
ramp = 0.3
[[motion.components]]
kind = "heave"
amplitude = 0.01
period = 0.7
[[motion.components]]
kind = "roll"
amplitude = 5.0
period = 1.3
phase = -45.0
ramp = 0.2
"""

BODY = np.array([[0.0, 0.0], [0.6, 0.0], [0.6, 0.3], [0.1, 0.25]])  # tank corners and a wall point


def _finite_difference(case, t: float, h: float = 1e-5) -> tuple[np.ndarray, np.ndarray]:
    """Velocity and acceleration of the BODY points from their positions at t - h, t, t + h."""
    before, now, after = (motion.to_inertial(BODY, motion.tank_state(case, s)) for s in (t - h, t, t + h))
    return (after - before) / (2 * h), (after - 2 * now + before) / (h * h)


def _assert_rigid_and_consistent(case, times) -> None:
    for t in times:
        state = motion.tank_state(case, t)
        position = motion.to_inertial(BODY, state)
        velocity, acceleration = _finite_difference(case, t)
        assert motion.rigid_velocity(position, state) == pytest.approx(velocity, rel=1e-6, abs=1e-8)
        assert motion.rigid_acceleration(position, state) == pytest.approx(acceleration, rel=1e-4, abs=1e-5)


def test_combined_motion_adds_sines_about_the_centre():
    case = parse_case(COMBINED)
    assert case.motion.kind == "combined"  # inferred from the components
    t = 0.83
    state = motion.tank_state(case, t)
    angle = math.radians(5.0) * math.sin(2 * math.pi * t / 1.3 - math.pi / 4)
    assert state.angle == pytest.approx(angle)
    # The centre moves by the sway and heave sines only, whatever the roll.
    centre = motion.to_inertial(np.array([[0.3, 0.05]]), state)[0]
    sway = 0.02 * math.sin(2 * math.pi * t / 1.1 + math.pi / 6)
    heave = 0.01 * math.sin(2 * math.pi * t / 0.7)
    assert centre == pytest.approx([0.3 + sway, 0.05 + heave])
    assert case.excitation_period == 1.1


def test_combined_wall_velocity_and_acceleration_are_derivatives_of_the_pose():
    _assert_rigid_and_consistent(parse_case(COMBINED), (0.05, 0.25, 0.6, 1.7))


def test_phase_of_a_single_sine():
    case = parse_case("[motion]\nkind = 'heave'\namplitude = 0.01\nperiod = 2.0\nphase = 90.0\n")
    assert motion.tank_state(case, 0.0).y == pytest.approx(0.01)
    assert motion.tank_state(case, 0.5).y == pytest.approx(0.0, abs=1e-15)


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def _sine_table(path: Path, period: float = 1.2, amplitude_deg: float = 4.0, dt: float = 0.01) -> Path:
    t = np.arange(0.0, 3.0 + dt / 2, dt)
    rows = [f"{s:.5f}, {0.01 * math.sin(2 * math.pi * s / period):.9f}, 0, "
            f"{amplitude_deg * math.sin(2 * math.pi * s / period):.9f}" for s in t]  # fmt: skip
    return _write(path, "# a test table\ntime, x, y, angle\n" + "\n".join(rows) + "\n")


def test_file_motion_follows_the_table_and_is_rigid(tmp_path):
    table = _sine_table(tmp_path / "motion.csv")
    case_file = _write(
        tmp_path / "case.toml", "[motion]\nfile = 'motion.csv'\ncenter = [0.3, 0.0]\n[time]\nend = 2.0\n"
    )
    case = load_case(case_file)
    assert case.motion.kind == "file"
    assert Path(case.motion.file) == table.resolve()  # stored absolute, so a run file finds it again
    assert case.excitation_period is None
    for t in (0.2, 0.77, 1.5):
        state = motion.tank_state(case, t)
        # A cubic spline through 100 samples a period reproduces the sine to about 1e-6 of its amplitude.
        assert state.angle == pytest.approx(math.radians(4.0) * math.sin(2 * math.pi * t / 1.2), abs=1e-7)
        centre = motion.to_inertial(np.array([[0.3, 0.0]]), state)[0]
        assert centre[0] - 0.3 == pytest.approx(0.01 * math.sin(2 * math.pi * t / 1.2), abs=1e-8)
        omega = math.radians(4.0) * 2 * math.pi / 1.2 * math.cos(2 * math.pi * t / 1.2)
        assert state.omega == pytest.approx(omega, rel=1e-3)
    _assert_rigid_and_consistent(case, (0.31, 1.05))


def test_file_columns_and_units(tmp_path):
    # Two columns, time in ms and the angle in radians: x and y are zero.
    rows = "\n".join(f"{1000 * s:.3f} {0.05 * math.sin(s):.9f}" for s in np.linspace(0.0, 2.0, 201))
    _write(tmp_path / "roll.txt", rows + "\n")
    case = load_case(
        _write(
            tmp_path / "case.toml",
            "[motion]\nfile = 'roll.txt'\ncolumns = ['time', 'angle']\ntime_unit = 'ms'\nangle_unit = 'rad'\n"
            "[time]\nend = 1.5\n",
        )
    )
    state = motion.tank_state(case, 1.0)
    assert state.angle == pytest.approx(0.05 * math.sin(1.0), abs=1e-7)
    centre = motion.to_inertial(np.array([case.roll_center]), state)[0]
    assert centre == pytest.approx(case.roll_center, abs=1e-12)


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ("t x y a\n0.1 0 0 0\n0.2 0 0 1\n", "line 2: the first sample is at t = 0.1 s"),
        ("# comment\n0 0 0 0\n0.1 0 0 1\n0.1 0 0 2\n", "line 4: time 0.1 s does not increase"),
        ("0 0 0 0\n0.1 0 0 abc\n", "line 2"),
        ("0 0 0 0\n0.1 0 0\n", "line 2 has 3 columns"),
        ("0 0 0 0\n", "at least two are needed"),
        ("0 0 0 0\n0.5 0 0 1\n", "ends at t = 0.5 s, before time.end = 1.0 s"),
    ],
)
def test_bad_motion_files_are_refused_with_the_line(tmp_path, table, message):
    _write(tmp_path / "m.csv", table)
    with pytest.raises(CaseError, match=message.replace(".", r"\.")):
        load_case(_write(tmp_path / "case.toml", "[motion]\nfile = 'm.csv'\n[time]\nend = 1.0\n"))


def test_motion_keys_must_agree_with_the_kind(tmp_path):
    with pytest.raises(CaseError, match="motion.kind = 'sway'; set kind = 'combined'"):
        parse_case("[motion]\nkind = 'sway'\n[[motion.components]]\nkind = 'roll'\namplitude = 1.0\n")
    with pytest.raises(CaseError, match="needs \\[\\[motion.components\\]\\]"):
        parse_case("[motion]\nkind = 'combined'\n")
    with pytest.raises(CaseError, match="motion.components\\[0\\].amplitude = 70.0 degrees of roll"):
        parse_case("[[motion.components]]\nkind = 'roll'\namplitude = 70.0\n")
    with pytest.raises(CaseError, match="time.dt_per_period = 0.001 needs a periodic motion"):
        _sine_table(tmp_path / "m.csv")
        load_case(_write(tmp_path / "c.toml", "[motion]\nfile = 'm.csv'\n[time]\nend = 1.0\ndt_per_period = 0.001\n"))
    with pytest.raises(CaseError, match="motion.file '.*missing.csv' does not exist"):
        load_case(_write(tmp_path / "d.toml", "[motion]\nfile = 'missing.csv'\n"))


def test_cli_refuses_a_bad_motion_file_with_status_2(tmp_path):
    _write(tmp_path / "m.csv", "0 0 0 0\n0.2 0 0 1\n0.1 0 0 2\n")
    case_file = _write(tmp_path / "case.toml", "[motion]\nfile = 'm.csv'\n[time]\nend = 0.1\n")
    result = CliRunner().invoke(main, ["check", str(case_file)])
    assert result.exit_code == 2
    assert "line 3" in result.output


def test_resolved_case_round_trips_a_combined_motion():
    from mps_cli.case import case_to_toml

    case = parse_case(COMBINED)
    again = parse_case(case_to_toml(case))
    assert again == case


def test_a_tank_that_starts_displaced_carries_its_liquid():
    from mps_cli.run import make_solver

    case = parse_case(
        "[tank]\nlength = 0.2\nheight = 0.1\n[particles]\nspacing = 0.01\njitter = 0.0\n[fluid]\ndepth = 0.05\n"
        "[motion]\nkind = 'roll'\namplitude = 10.0\nperiod = 1.0\nphase = 90.0\ncenter = [0.1, 0.05]\n"
    )
    solver = make_solver(case)
    assert solver.tank.angle == pytest.approx(math.radians(10.0))
    local = motion.to_tank(solver.particles.position[: solver.n_fluid], solver.tank)
    assert local[:, 0].min() == pytest.approx(0.01) and local[:, 1].min() == pytest.approx(0.01)
    assert local[:, 0].max() == pytest.approx(0.19)


def test_a_motion_file_with_a_bom_keeps_its_first_row_and_roles_are_unique(tmp_path):
    (tmp_path / "m.csv").write_bytes("\ufefftime,x\n0,0.001\n1,0.002\n2,0.003\n".encode())
    case = load_case(
        _write(tmp_path / "c.toml", "[motion]\nfile = 'm.csv'\ncolumns = ['time', 'x']\n[time]\nend = 1.0\n")
    )
    centre = motion.to_inertial(np.array([case.roll_center]), motion.tank_state(case, 0.0))[0]
    assert centre[0] - case.roll_center[0] == pytest.approx(0.001)
    with pytest.raises(CaseError, match="names a column twice"):
        load_case(_write(tmp_path / "d.toml", "[motion]\nfile = 'm.csv'\ncolumns = ['time', 'x', 'x']\n"))


def _peer_record(path: Path, values, kind: str = "DISPLACEMENT", unit: str = "CM", npts=None, nga=False) -> Path:
    """A record in the PEER strong-motion layout: three header lines, the NPTS/DT line, 5 values a line."""
    npts = len(values) if npts is None else npts
    count_line = f"{npts}    0.0100    NPTS, DT" if nga else f"NPTS=  {npts}, DT= .01000 SEC"
    header = [
        "PEER STRONG MOTION DATABASE RECORD. PROCESSING BY A TEST.",
        "A TEST EARTHQUAKE, STATION 1, 180",
        f"{kind} TIME HISTORY IN UNITS OF {unit}. FILTER POINTS: HP=0.2 Hz LP=15.0 Hz",
        count_line,
    ]
    rows = ["".join(f"{v:15.7E}" for v in values[k : k + 5]) for k in range(0, len(values), 5)]
    return _write(path, "\n".join(header + rows) + "\n")


@pytest.mark.parametrize("nga", [False, True])
def test_a_peer_displacement_record_sways_the_tank_in_cm_and_scales(tmp_path, nga):
    t = np.arange(203) * 0.01  # 203 samples: the last line holds three
    _peer_record(tmp_path / "quake.DT2", list(2.0 * np.sin(2 * math.pi * t / 0.8)), nga=nga)
    case = load_case(_write(tmp_path / "c.toml", "[motion]\nfile = 'quake.DT2'\nscale = 1.5\n[time]\nend = 2.0\n"))
    for s in (0.33, 1.27, 2.0):
        centre = motion.to_inertial(np.array([case.roll_center]), motion.tank_state(case, s))[0]
        assert centre[0] - case.roll_center[0] == pytest.approx(1.5 * 0.02 * math.sin(2 * math.pi * s / 0.8), abs=2e-6)
        assert centre[1] == pytest.approx(case.roll_center[1], abs=1e-12)
    vertical = load_case(
        _write(tmp_path / "v.toml", "[motion]\nfile = 'quake.DT2'\ncolumns = ['y']\n[time]\nend = 1.0\n")
    )
    state = motion.tank_state(vertical, 0.2)
    assert (state.x, state.y) == pytest.approx((0.0, 0.02 * math.sin(2 * math.pi * 0.2 / 0.8)), abs=2e-6)


@pytest.mark.parametrize(
    ("kind", "npts", "columns", "message"),
    [
        ("ACCELERATION", None, None, "is a PEER acceleration record \\(.AT2\\); give the record's displacement file"),
        ("VELOCITY", None, None, "is a PEER velocity record"),
        ("DISPLACEMENT", 300, None, "has 203 samples; its header says NPTS = 300"),
        ("DISPLACEMENT", 150, None, "line 35: more samples than its NPTS = 150"),
        ("DISPLACEMENT", None, "['time', 'x']", "does not fit a PEER record"),
    ],
)
def test_peer_records_that_cannot_drive_the_tank_are_refused(tmp_path, kind, npts, columns, message):
    _peer_record(tmp_path / "q.txt", [0.1] * 203, kind=kind, npts=npts)
    extra = f"columns = {columns}\n" if columns else ""
    with pytest.raises(CaseError, match=message):
        load_case(_write(tmp_path / "c.toml", f"[motion]\nfile = 'q.txt'\n{extra}[time]\nend = 1.0\n"))


def test_a_heaved_tank_loads_its_floor_with_rho_h_times_g_plus_the_heave_acceleration(tmp_path):
    """A PEER record used vertically (columns = ["y"]): the liquid moves with the tank, so the floor
    pressure is rho h (g + y''(t)), the heave acceleration of the record's own spline."""
    from scipy.interpolate import CubicSpline

    from mps_cli.motion_file import read_motion_table
    from mps_cli.post import read_probes
    from mps_cli.run import run_case

    t = np.arange(0.0, 0.8, 0.01)
    _peer_record(tmp_path / "v.DT2", list(0.6 * np.sin(2 * math.pi * t / 0.4)))  # 6 mm, 0.15 g
    case = load_case(
        _write(
            tmp_path / "heave.toml",
            "[tank]\nlength = 0.2\nheight = 0.1\n[fluid]\ndepth = 0.06\n[particles]\nspacing = 0.004\n"
            "[motion]\nfile = 'v.DT2'\ncolumns = ['y']\n[time]\nend = 0.7\n"
            "[[probes]]\nname = 'floor'\nposition = [0.1, 0.0]\ntime_window = 0.01\n",
        )
    )
    out = tmp_path / "heave.h5"
    run_case(case, out)
    with h5py.File(out, "r") as f:
        floor = read_probes(f)["floor"]
    record = read_motion_table(tmp_path / "v.DT2", columns=("y",))
    expected = 1000.0 * 0.06 * (9.81 + CubicSpline(record.time, record.y)(floor.time, 2))
    late = floor.time > 0.2  # past the start, where the liquid meets the tank's sudden motion
    scale = 1000.0 * 9.81 * 0.06
    assert np.max(np.abs(floor.values[late] - expected[late])) < 0.04 * scale
    assert np.ptp(expected[late]) > 0.25 * scale  # the heave is felt: +-15 % of rho g h


def test_one_point_to_inertial_is_the_arrays_to_the_last_bit():
    """`point_to_inertial` (a probe's point, in floats) repeats `to_inertial` exactly."""
    from mps_cli.motion import TankState, point_to_inertial, to_inertial

    rng = np.random.default_rng(3)
    for _ in range(200):
        state = TankState(*rng.normal(size=6))
        b = rng.normal(size=2) * 10.0 ** rng.integers(-3, 2)
        expected = to_inertial(np.array([b]), state)[0]
        assert point_to_inertial(float(b[0]), float(b[1]), state) == (expected[0], expected[1])
