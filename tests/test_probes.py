"""Probes: kernel-weighted pressure (zero when dry) and free-surface elevation, in the tank frame."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mps_cli import motion
from mps_cli.case import parse_case
from mps_cli.probes import ProbeRecorder, ProbeSpec, elevation_at, pressure_at
from mps_cli.run import make_solver

L0 = 0.003


@pytest.fixture
def still():
    case = parse_case("[motion]\nkind = 'none'\n[particles]\njitter = 0.0\n")  # the exact lattice
    solver = make_solver(case)
    particles = solver.particles  # fluid starts with p = rho g (h - y)
    return case, particles, solver


def test_pressure_probe_is_a_weighted_average_of_nearby_particles(still):
    case, particles, solver = still
    spec = ProbeSpec("mid", "pressure", (0.3, 0.03), 2.1 * L0, 0.0)
    value = pressure_at(spec, particles, solver.tank, solver.n_active)
    # Around (0.3, 0.03) the initial field is linear in y and the lattice is symmetric: exact.
    assert value == pytest.approx(1000 * 9.81 * 0.03, rel=1e-9)
    near = np.hypot(*(particles.position[: solver.n_active] - [0.3, 0.03]).T) < 2.1 * L0
    assert particles.pressure[: solver.n_active][near].min() < value < particles.pressure[: solver.n_active][near].max()


def test_pressure_probe_reads_zero_when_dry(still):
    case, particles, solver = still
    dry = ProbeSpec("ceiling", "pressure", (0.6, 0.25), 2.1 * L0, 0.0)
    assert pressure_at(dry, particles, solver.tank, solver.n_active) == 0.0


def test_probes_follow_the_tank():
    case = parse_case("[motion]\nkind = 'sway'\namplitude = 0.05\n")
    solver = make_solver(case)
    particles = solver.particles
    spec = ProbeSpec("mid", "pressure", (0.3, 0.03), 2.1 * L0, 0.0)
    still = pressure_at(spec, particles, solver.tank, solver.n_active)
    # Shift every particle with a tank pose: the probe, fixed in the tank, must read the same.
    state = motion.TankState(0.05, 0.0, 0.0, 0.0, 0.0, 0.0)
    particles.position[:] = motion.to_inertial(particles.body_position, state)
    assert pressure_at(spec, particles, state, solver.n_active) == pytest.approx(still)


def test_elevation_is_the_top_of_the_connected_fluid(still):
    case, particles, solver = still
    spec = ProbeSpec("level", "elevation", (0.3, 0.0), 2.1 * L0, 0.0)
    assert elevation_at(spec, particles, solver.tank, solver.n_fluid, L0) == pytest.approx(0.06)
    # A lone drop above the surface is spray, not the surface.
    column = np.flatnonzero(np.isclose(particles.position[: solver.n_fluid, 0], 0.3))
    particles.position[column[-1]] = [0.3, 0.2]
    assert elevation_at(spec, particles, solver.tank, solver.n_fluid, L0) == pytest.approx(0.06 - L0)


def test_elevation_is_measured_in_the_tank_frame(still):
    """Rolled and moved with the tank, the liquid's top stays at the same tank height."""
    case, particles, solver = still
    spec = ProbeSpec("level", "elevation", (0.3, 0.0), 2.1 * L0, 0.0)
    state = motion.TankState(0.02, -0.01, 0.2, 0.0, 0.0, 0.0)
    particles.position[:] = motion.to_inertial(particles.body_position, state)
    assert elevation_at(spec, particles, state, solver.n_fluid, L0) == pytest.approx(0.06)
    assert elevation_at(spec, particles, solver.tank, solver.n_fluid, L0) != pytest.approx(0.06)


def test_time_window_averages_and_interval_thins():
    case = parse_case(
        "[motion]\nkind = 'none'\n[output]\nprobe_interval = 0.01\n"
        "[[probes]]\nname = 'b'\nposition = [0.3, 0.03]\ntime_window = 0.02\n"
    )
    solver = make_solver(case)
    particles = solver.particles
    recorder = ProbeRecorder(case, solver.n_fluid, solver.n_active)
    dt = 0.001
    samples = []
    for step in range(1, 41):
        particles.pressure[:] = step  # a ramp in time: the windowed mean lags by half the window
        sample = recorder.record(step * dt, dt, particles, solver.tank)
        if sample is not None:
            samples.append((step, sample["b"]))
    assert [s for s, _ in samples] == [10, 20, 30, 40]
    for step, value in samples[2:]:
        assert value == pytest.approx(step - 10, abs=0.51)
    assert not math.isnan(samples[0][1])


def test_a_probe_on_a_wall_averages_the_wall_particles_only(still):
    """`average = "auto"`: a probe on a wall line reads the wall particles (the transducer face),
    elsewhere every particle in its radius; `"all"` keeps the fluid in on a wall too."""
    from mps_cli.probes import probe_specs

    text = (
        "[motion]\nkind = 'none'\n"
        "[[probes]]\nname = 'floor'\nposition = [0.3, 0.0]\n"
        "[[probes]]\nname = 'side'\nposition = [0.6, 0.03]\n"
        "[[probes]]\nname = 'inside'\nposition = [0.3, 0.03]\n"
        "[[probes]]\nname = 'both'\nposition = [0.3, 0.0]\naverage = 'all'\n"
    )
    case = parse_case(text)
    specs = {s.name: s for s in probe_specs(case)}
    assert [specs[n].wall_only for n in ("floor", "side", "inside", "both")] == [True, True, False, False]
    _, particles, solver = still
    kind = particles.kind
    # Put a known pressure on the wall particles and a different one on the fluid.
    particles.pressure[kind == 1] = 600.0
    particles.pressure[kind == 0] = 100.0
    wall_only = pressure_at(specs["floor"], particles, solver.tank, solver.n_active)
    mixed = pressure_at(specs["both"], particles, solver.tank, solver.n_active)
    assert wall_only == pytest.approx(600.0)
    assert 100.0 < mixed < 600.0
