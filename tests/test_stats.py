"""`mps stats`: event separation, fits of the peaks, the MPM, the command, pooling; particles.jitter."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from scipy import stats

from mps_cli.case import CaseError, case_to_toml, parse_case
from mps_cli.cli import main
from mps_cli.geometry import fluid_lattice, initial_particles
from mps_cli.particles import FLUID
from mps_cli.post.stats import (
    RunRecord,
    _degenerate,
    default_threshold,
    excitation_period,
    find_events,
    fit_peaks,
    impact_statistics,
    most_probable_maximum,
    spacing_objective,
)

from .conftest import SMALL_TANK
from .conftest_post import synthetic_run

PNG = b"\x89PNG\r\n\x1a\n"
WIDTH = 0.02  # s, half base of the synthetic triangular pulses
HEIGHTS = [1200.0, 2500.0, 1800.0, 3100.0, 1500.0, 2200.0, 2700.0, 1300.0, 2000.0, 3600.0, 1700.0, 2400.0]


def pulses(centres: list[float], heights: list[float], end: float, dt: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Triangular pulses h (1 - |t - c| / WIDTH) on zero, sampled every dt from dt to `end`.

    Centres and WIDTH are whole multiples of dt, so every kink is a sample and the
    piecewise-linear record is the signal exactly: crossings, durations and impulses have closed forms.
    """
    time = np.round(np.arange(1, round(end / dt) + 1) * dt, 9)
    values = np.zeros_like(time)
    for c, h in zip(centres, heights, strict=True):
        values = np.maximum(values, h * np.clip(1.0 - np.abs(time - c) / WIDTH, 0.0, None))
    return time, values


def expected_pulse(h: float, u: float) -> dict[str, float]:
    """Rise, duration and impulse of one pulse of height h above the threshold u."""
    a = WIDTH * (1.0 - u / h)  # half of the time above u
    return {"rise_time": a, "duration": 2 * a, "impulse": 2 * h * a - h * a**2 / WIDTH}


def invoke(*args: object) -> object:
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


def pulse_run(path: Path, count: int = 12, status: str = "completed", period: float = 1.0) -> None:
    """A run file whose P1 holds `count` pulses at t = 1, 2, ... s (excitation period `period`)."""
    centres = [float(k + 1) for k in range(count)]
    time, values = pulses(centres, HEIGHTS[:count], end=count + 0.5)
    synthetic_run(path, probe_time=time, pressure=values, status=status, period=period)


# ---- event separation ----


def test_events_of_known_pulses_have_their_peaks_rises_durations_and_impulses() -> None:
    centres = [0.5, 1.5, 1.56, 3.0]  # 1.5 and 1.56: two excursions 0.02 s apart, one impact
    heights = [1000.0, 2000.0, 1600.0, 800.0]
    time, values = pulses(centres, heights, end=4.0)
    u = 400.0
    events = find_events(time, values, u, separation=0.2, run="r")
    assert [e.peak_time for e in events] == pytest.approx([0.5, 1.5, 3.0])
    assert [e.peak for e in events] == pytest.approx([1000.0, 2000.0, 800.0])
    assert not any(e.cut for e in events)
    for event, h in ((events[0], 1000.0), (events[2], 800.0)):
        want = expected_pulse(h, u)
        assert event.rise_time == pytest.approx(want["rise_time"], rel=1e-9)
        assert event.duration == pytest.approx(want["duration"], rel=1e-9)
        assert event.impulse == pytest.approx(want["impulse"], rel=1e-9)
        assert event.start == pytest.approx(event.peak_time - want["rise_time"])
    # The merged event: peak of the larger pulse, time above u and impulse of both, the gap left out.
    first, second = expected_pulse(2000.0, u), expected_pulse(1600.0, u)
    merged = events[1]
    assert merged.rise_time == pytest.approx(first["rise_time"])
    assert merged.duration == pytest.approx(first["duration"] + second["duration"])
    assert merged.impulse == pytest.approx(first["impulse"] + second["impulse"])
    assert merged.end == pytest.approx(1.56 + second["rise_time"])
    # Without a separation the two excursions are two events.
    assert len(find_events(time, values, u, separation=0.0)) == 4
    # A separation longer than every gap makes one event of everything.
    assert len(find_events(time, values, u, separation=10.0)) == 1


def test_an_event_cut_by_the_end_of_the_record_is_flagged() -> None:
    time, values = pulses([1.0, 2.0], [1000.0, 1500.0], end=2.005)  # the record ends on the second rise
    events = find_events(time, values, 300.0, separation=0.2)
    assert [e.cut for e in events] == [False, True]
    assert events[1].end == pytest.approx(2.005)
    assert find_events(time, np.zeros_like(time), 300.0, 0.2) == []


def test_default_threshold_weighs_samples_by_time() -> None:
    # 9 s at 0 sampled once a second, then 1 s at 10 sampled every ms: by time, 10 % of the record
    # is at 10 (mean 1, std 3, so mean + 2 std = 7); per sample 99 % would be (mean 9.9).
    time = np.concatenate([np.arange(0.0, 10.0), 9.0 + np.arange(1, 1001) * 1e-3])
    values = np.where(time > 9.0 + 1e-9, 10.0, 0.0)
    record = RunRecord("r", "completed", "", time, values, "Pa", "pressure", None)
    assert default_threshold([record], k=0.0) == pytest.approx(1.0, abs=0.01)
    assert default_threshold([record], k=2.0) == pytest.approx(7.0, abs=0.02)


def test_excitation_period_of_stored_cases() -> None:
    assert excitation_period({"motion": {"kind": "sway", "period": 1.3}}) == 1.3
    assert excitation_period({"motion": {"kind": "none", "period": 1.3}}) is None
    combined = {
        "kind": "combined",
        "components": [{"amplitude": 0.02, "period": 1.5}, {"amplitude": 2.0, "period": 1.2}],
    }
    assert excitation_period({"motion": combined}) == 1.2
    assert excitation_period({"motion": {"kind": "file", "file": "m.csv", "period": 1.3}}) is None


# ---- fits and the most probable maximum ----


def test_fits_recover_a_weibull_and_a_pareto_sample() -> None:
    rng = np.random.default_rng(7)
    peaks = stats.weibull_min.rvs(1.8, loc=500.0, scale=1000.0, size=400, random_state=rng)
    fits = fit_peaks(peaks, threshold=400.0, expected_events=1000.0)
    weibull = fits["weibull"]
    assert weibull.error is None and weibull.warning is None
    assert weibull.parameters["c"] == pytest.approx(1.8, rel=0.15)
    assert weibull.parameters["scale"] == pytest.approx(1000.0, rel=0.15)
    assert weibull.parameters["loc"] == pytest.approx(500.0, abs=150.0)
    assert weibull.ks_pvalue > 0.05
    assert fits["gev"].error is None and fits["gpd"].error is None
    assert fits["gpd"].parameters["loc"] == 400.0  # fixed at the threshold
    # The MPM of the 1000 largest is in the Weibull's far tail, not past where it can be.
    true = stats.weibull_min(1.8, loc=500.0, scale=1000.0).isf(1e-3)
    assert weibull.mpm == pytest.approx(true, rel=0.1)

    excess = stats.genpareto.rvs(0.2, loc=1000.0, scale=300.0, size=600, random_state=rng)
    gpd = fit_peaks(excess, threshold=1000.0, expected_events=100.0)["gpd"]
    assert gpd.parameters["c"] == pytest.approx(0.2, abs=0.12)
    assert gpd.parameters["scale"] == pytest.approx(300.0, rel=0.15)


def test_most_probable_maximum_is_where_the_cdf_is_one_minus_one_over_n() -> None:
    n = 6750.0
    # Exponential excess (genpareto c = 0): F = 1 - exp(-(x - u)/s), so x = u + s ln N.
    assert most_probable_maximum(stats.genpareto(0.0, loc=1500.0, scale=400.0), n) == pytest.approx(
        1500.0 + 400.0 * math.log(n)
    )
    # Weibull: F = 1 - exp(-((x - loc)/scale)^c), so x = loc + scale (ln N)^(1/c).
    assert most_probable_maximum(stats.weibull_min(1.5, loc=2000.0, scale=9000.0), n) == pytest.approx(
        2000.0 + 9000.0 * math.log(n) ** (1 / 1.5)
    )
    gev = stats.genextreme(-0.1, loc=8000.0, scale=4000.0)
    assert gev.cdf(most_probable_maximum(gev, n)) == pytest.approx(1.0 - 1.0 / n)
    assert most_probable_maximum(gev, 1.0) is None


def test_where_the_likelihood_has_no_maximum_the_maximum_spacing_fit_stands_in() -> None:
    # A Weibull of shape 0.8 < 1: its density is unbounded at loc, so the likelihood is too.
    peaks = stats.weibull_min.rvs(0.8, loc=1000.0, scale=500.0, size=300, random_state=np.random.default_rng(2))
    weibull = fit_peaks(peaks, threshold=900.0, expected_events=1000.0)["weibull"]
    assert weibull.method == "maximum spacing" and weibull.warning is None
    assert weibull.parameters["c"] == pytest.approx(0.8, abs=0.1)
    assert weibull.parameters["loc"] == pytest.approx(1000.0, abs=10.0)
    assert weibull.parameters["loc"] < peaks.min()
    assert weibull.parameters["scale"] == pytest.approx(500.0, rel=0.15)
    # Five case-1 peaks (P1, one run): the Weibull and Pareto likelihoods run onto a peak; the GEV
    # from scipy's own start would too (c = -6.6, scale = 7 Pa), the moment start does not.
    case1 = np.array([7698.0, 29486.0, 13934.0, 5421.0, 21477.0])
    fits = fit_peaks(case1, threshold=1578.0, expected_events=6750.0)
    assert fits["weibull"].method == "maximum spacing" and fits["weibull"].parameters["loc"] < 5421.0
    assert fits["gpd"].method == "maximum spacing" and fits["gpd"].parameters["loc"] == 1578.0
    assert fits["gev"].method == "maximum likelihood" and fits["gev"].parameters["scale"] > 1000.0
    assert all(f.mpm is not None and f.mpm > case1.max() for f in fits.values())


def test_degenerate_fits_and_the_spacing_objective() -> None:
    peaks = np.array([2.0, 3.0, 5.0])
    assert "degenerate" in _degenerate("weibull", 0.5, 2.0, 1.0, peaks)
    assert _degenerate("weibull", 0.5, 1.0, 1.0, peaks) is None  # its end is away from the peaks
    assert _degenerate("weibull", 1.5, 2.0, 1.0, peaks) is None  # bounded density: a proper maximum
    assert "degenerate" in _degenerate("gpd", -2.0, 1.0, 8.0, peaks)  # upper end 1 + 8/2 = 5
    assert "degenerate" in _degenerate("gev", -3.0, 3.0, 3.0, peaks)  # lower end 3 - 3/3 = 2
    # Uniform on [0, 1]: the spacings of 0.2, 0.5, 0.9 are 0.2, 0.3, 0.4, 0.1; a tie takes the density 1.
    uniform = stats.uniform
    want = -math.log(0.2 * 0.3 * 0.4 * 0.1)
    assert spacing_objective(uniform, (0.0, 1.0), np.array([0.9, 0.2, 0.5])) == pytest.approx(want)
    assert spacing_objective(uniform, (0.0, 1.0), np.array([0.5, 0.5])) == pytest.approx(-2 * math.log(0.5))
    assert spacing_objective(uniform, (0.0, 1.0), np.array([0.5, 1.5])) == math.inf  # a peak outside
    # Equal peaks (a clipped signal) have nothing to fit.
    assert all("all equal" in f.error for f in fit_peaks(np.full(6, 1000.0), 900.0, 100.0).values())


# ---- the analysis of run files and the command ----


def test_statistics_of_a_run_file(tmp_path: Path) -> None:
    pulse_run(tmp_path / "a.h5")
    result = impact_statistics([tmp_path / "a.h5"], "P1", threshold=500.0, duration=3600.0)
    assert len(result.events) == 12
    assert [e.peak for e in result.events] == pytest.approx(HEIGHTS)
    assert result.runs[0]["separation"] == 0.5  # half the stored motion.period = 1.0 s
    span = 12.5 - 0.001
    assert result.simulated_time == pytest.approx(span)
    assert result.event_rate == pytest.approx(12 / span)
    assert result.expected_events == pytest.approx(12 / span * 3600.0)
    assert set(result.fits) == {"weibull", "gpd", "gev"}
    event = result.events[3]
    assert event.impulse == pytest.approx(expected_pulse(HEIGHTS[3], 500.0)["impulse"])
    # --start leaves the transient out: the pulses at 1 and 2 s, and their time.
    later = impact_statistics([tmp_path / "a.h5"], "P1", threshold=500.0, start=2.5)
    assert [e.peak_time for e in later.events] == pytest.approx([float(k) for k in range(3, 13)])
    assert later.simulated_time == pytest.approx(12.5 - 2.5)
    # Without --threshold: mean + 2 std, below the smallest pulse here, so the same 12 events.
    default = impact_statistics([tmp_path / "a.h5"], "P1")
    assert 0.0 < default.threshold < min(HEIGHTS) and len(default.events) == 12


def test_stats_command_text_json_and_plot(tmp_path: Path) -> None:
    pulse_run(tmp_path / "a.h5")
    result = invoke("stats", tmp_path / "a.h5", "--probe", "P1", "--threshold", "500")
    assert result.exit_code == 0, result.output
    assert "12 complete" in result.output
    assert "weibull (weibull_min)" in result.output and "optimistic" in result.output
    data = json.loads(invoke("stats", tmp_path / "a.h5", "-p", "P1", "--threshold", "500", "--json").output)
    assert len(data["events"]) == 12 and data["threshold"] == 500.0
    assert set(data["fits"]) == {"weibull", "gpd", "gev"}
    assert data["fits"]["gpd"]["parameters"]["loc"] == 500.0
    assert data["duration"] == 10800.0
    figure = tmp_path / "peaks.png"
    assert invoke("stats", tmp_path / "a.h5", "-p", "P1", "--plot", figure).exit_code == 0
    assert figure.read_bytes()[:8] == PNG
    # An existing figure is not replaced without --overwrite.
    figure.write_bytes(b"mine")
    refused = invoke("stats", tmp_path / "a.h5", "-p", "P1", "--plot", figure)
    assert refused.exit_code == 2 and "--overwrite" in refused.output and figure.read_bytes() == b"mine"
    assert invoke("stats", tmp_path / "a.h5", "-p", "P1", "--plot", figure, "--overwrite").exit_code == 0
    assert figure.read_bytes()[:8] == PNG


def test_stats_command_bad_input(tmp_path: Path) -> None:
    pulse_run(tmp_path / "a.h5")
    unknown = invoke("stats", tmp_path / "a.h5", "--probe", "P9")
    assert unknown.exit_code == 2
    assert "'P9'" in unknown.output and "its probes are: P1, H1" in unknown.output
    assert invoke("stats", tmp_path / "missing.h5", "-p", "P1").exit_code == 2
    (tmp_path / "empty").mkdir()
    empty = invoke("stats", tmp_path / "empty", "-p", "P1")
    assert empty.exit_code == 2 and "holds no run file" in empty.output
    twice = invoke("stats", tmp_path / "a.h5", tmp_path, "-p", "P1")
    assert twice.exit_code == 2 and "more than once" in twice.output
    assert invoke("stats", tmp_path / "a.h5", "-p", "P1", "--duration", "0").exit_code == 2
    assert invoke("stats", tmp_path / "a.h5", "-p", "P1", "--separation", "-1").exit_code == 2


def test_too_few_events_are_listed_with_a_note_and_no_fit(tmp_path: Path) -> None:
    pulse_run(tmp_path / "a.h5")
    result = invoke("stats", tmp_path / "a.h5", "-p", "P1", "--threshold", "3000")  # only 3100 and 3600
    assert result.exit_code == 0, result.output
    assert "2 complete events" in result.output and "at least 5" in result.output
    data = json.loads(invoke("stats", tmp_path / "a.h5", "-p", "P1", "--threshold", "3000", "--json").output)
    assert len(data["events"]) == 2 and data["fits"] == {}
    assert any("at least 5" in note for note in data["notes"])
    # Above every peak: no event at all, still a clear note.
    none = invoke("stats", tmp_path / "a.h5", "-p", "P1", "--threshold", "5000")
    assert none.exit_code == 0 and "0 complete events" in none.output
    figure = invoke("stats", tmp_path / "a.h5", "-p", "P1", "--threshold", "5000", "--plot", tmp_path / "f.png")
    assert figure.exit_code == 2 and "no complete event" in figure.output


def test_runs_of_a_folder_pool_their_events(tmp_path: Path) -> None:
    folder = tmp_path / "sweep"
    folder.mkdir()
    pulse_run(folder / "seed=1.h5", count=12)
    pulse_run(folder / "seed=2.h5", count=7, status="interrupted")  # used up to where it ends
    (folder / "summary.csv").write_text("not a run\n")
    data = json.loads(invoke("stats", folder, "-p", "P1", "--threshold", "500", "--json").output)
    assert len(data["runs"]) == 2 and len(data["events"]) == 19
    assert data["simulated_time"] == pytest.approx(12.499 + 7.499)
    assert data["event_rate"] == pytest.approx(19 / (12.499 + 7.499))
    interrupted = data["runs"][1]
    assert interrupted["status"] == "interrupted" and "used up to t = 7.5000 s" in interrupted["note"]
    text = invoke("stats", folder / "seed=1.h5", folder / "seed=2.h5", "-p", "P1", "--threshold", "500").output
    assert "19 complete" in text and "interrupted: used up to" in text


def test_a_diverged_run_is_used_up_to_its_first_non_finite_sample(tmp_path: Path) -> None:
    time, values = pulses([1.0, 2.0, 3.0], [1000.0, 2000.0, 1500.0], end=3.5)
    values[time > 2.5] = np.nan  # the solver blew up before the third impact
    synthetic_run(tmp_path / "d.h5", probe_time=time, pressure=values, status="diverged")
    result = impact_statistics([tmp_path / "d.h5"], "P1", threshold=300.0)
    assert [e.peak for e in result.events] == pytest.approx([1000.0, 2000.0])
    assert "diverged: used up to t = 2.5000 s" in result.runs[0]["note"]
    assert "non-finite from t = 2.5010 s" in result.runs[0]["note"]


# ---- particles.jitter and particles.seed ----


def jittered_case(jitter: float, seed: int) -> object:
    return parse_case(SMALL_TANK, [f"particles.jitter={jitter}", f"particles.seed={seed}"])


def test_jitter_zero_leaves_the_lattice_bit_for_bit() -> None:
    paper = initial_particles(parse_case(SMALL_TANK, ["method.preset='zhang-wan-2012'"]))  # its start: jitter 0
    explicit = initial_particles(parse_case(SMALL_TANK, ["particles.jitter=0.0", "particles.seed=0"]))
    assert np.array_equal(paper.position, explicit.position)
    case = parse_case(SMALL_TANK, ["particles.jitter=0.0"])
    fluid = explicit.kind == FLUID
    assert np.array_equal(explicit.position[fluid], fluid_lattice(case).astype(np.float64) * case.particles.spacing)
    # The default preset starts from the lattice moved by up to 0.01 l0 (case.START_JITTER).
    default = initial_particles(parse_case(SMALL_TANK))
    offset = np.abs(default.position[fluid] - explicit.position[fluid]) / case.particles.spacing
    assert 0.005 < offset.max() <= 0.01 + 1e-12


def test_the_start_jitter_is_written_in_the_resolved_case_and_a_file_without_it_ran_from_the_lattice() -> None:
    from mps_cli.case import case_to_toml, parse_stored_case

    for preset, start in (("consistent", 0.01), ("zhang-wan-2012", 0.0), ("koshizuka-oka-1996", 0.0)):
        case = parse_case(SMALL_TANK, [f"method.preset='{preset}'"])
        assert case.particles.jitter == start
        text = case_to_toml(case)
        assert f"jitter = {start!r}" in text
        assert parse_stored_case(text).particles.jitter == start  # a new file reads back the same
    # A run file written before the preset's jitter was the default names none: it ran from the lattice.
    old = "\n".join(line for line in case_to_toml(parse_case(SMALL_TANK)).splitlines() if not line.startswith("jitter"))
    assert parse_stored_case(old).particles.jitter == 0.0
    assert parse_stored_case(old, ["time.end=0.5"]).time.end == 0.5


def test_jitter_is_seeded_bounded_and_moves_only_the_fluid() -> None:
    base = initial_particles(parse_case(SMALL_TANK, ["particles.jitter=0.0"]))
    case = jittered_case(0.2, 3)
    one, again = initial_particles(case), initial_particles(jittered_case(0.2, 3))
    other = initial_particles(jittered_case(0.2, 4))
    fluid = one.kind == FLUID
    assert np.array_equal(one.position, again.position)
    assert not np.allclose(one.position[fluid], other.position[fluid])
    assert np.array_equal(one.position[~fluid], base.position[~fluid])  # walls and dummies never move
    assert np.array_equal(one.body_position, one.position)
    l0 = case.particles.spacing
    offset = (one.position[fluid] - base.position[fluid]) / l0
    assert np.abs(offset).max() <= 0.2 + 1e-12
    assert np.abs(offset).max() > 0.15 and abs(offset.mean()) < 0.05  # uniform over the whole range
    x, y = one.position[fluid, 0], one.position[fluid, 1]
    assert x.min() >= 0.5 * l0 and x.max() <= case.tank.length - 0.5 * l0
    assert y.min() >= 0.5 * l0 and y.max() <= case.tank.height - 0.5 * l0
    # The run file's resolved case keeps both keys, so the ensemble member can be made again.
    again_case = parse_case(case_to_toml(case))
    assert again_case.particles.jitter == 0.2 and again_case.particles.seed == 3
    # The start is hydrostatic for the moved particles.
    expected = 1000.0 * 9.81 * np.maximum(case.still_depth - y, 0.0)
    assert one.pressure[fluid] == pytest.approx(expected)


@pytest.mark.parametrize(
    ("override", "words"),
    [
        ("particles.jitter=0.3", "particles.jitter = 0.3 must be at most 0.2"),
        ("particles.jitter=-0.1", "particles.jitter = -0.1 must be at least 0.0"),
        ("particles.seed=-1", "particles.seed = -1 must be at least 0"),
        ("particles.seed=1.5", "particles.seed = 1.5 must be an integer"),
        ("particles.jitter=0.0 particles.seed=4", "particles.seed = 4 has no effect with particles.jitter = 0"),
    ],
)
def test_bad_jitter_and_seed_are_refused(override: str, words: str) -> None:
    with pytest.raises(CaseError, match=words.replace(".", r"\.")):
        parse_case(SMALL_TANK, override.split())


def test_a_seed_sweep_is_an_ensemble_of_different_lattices(tmp_path: Path) -> None:
    from mps_cli.post.sweep import build_points, parse_vary

    path = tmp_path / "small.toml"
    path.write_text(SMALL_TANK + "\n")
    axis = parse_vary("particles.seed=1:3:1")
    assert list(axis.values) == [1, 2, 3]
    points = build_points(path, [axis], overrides=["particles.jitter=0.05"])
    starts = [initial_particles(p.case).position for p in points]
    assert [p.case.particles.seed for p in points] == [1, 2, 3]
    assert not np.array_equal(starts[0], starts[1]) and not np.array_equal(starts[1], starts[2])
