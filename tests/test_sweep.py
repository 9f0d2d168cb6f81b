"""`mps sweep`: value parsing, validation before running, summary, resume, failures, pool and Dask."""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from click.testing import CliRunner

from mps_cli.cli import main
from mps_cli.post import PostError
from mps_cli.post.sweep import (
    Axis,
    build_points,
    impulse_per_period,
    parse_vary,
    run_measures,
    run_sweep,
    threads_per_run,
    usable_cores,
)

from .conftest_post import read_rows, synthetic_run, write_tiny_case


def invoke(*args: object) -> object:
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


def _env_limit() -> int | None:
    value = os.environ.get("NUMBA_NUM_THREADS")
    return int(value) if value else None


@pytest.fixture
def case(tmp_path: Path) -> Path:
    return write_tiny_case(tmp_path)


# ---- values and points ----


def test_parse_vary_ranges_and_lists() -> None:
    axis = parse_vary("motion.period=1.0:2.0:0.1")
    assert axis.key == "motion.period"
    assert len(axis.values) == 11
    assert axis.values[3] == 1.3  # rounded, not 1.3000000000000003
    assert axis.values[-1] == 2.0  # the stop is included
    assert parse_vary("particles.wall_layers=1:3:1").values == (1, 2, 3)
    assert parse_vary("method.kernel=zhang-wan,koshizuka").values == ("zhang-wan", "koshizuka")
    assert parse_vary("probes.P1.position=[0.06,0.005],[0.06, 0.01]").values == ([0.06, 0.005], [0.06, 0.01])
    assert parse_vary("method.clamp_negative=true,false").values == (True, False)
    assert parse_vary("motion.period=1.5").values == (1.5,)


@pytest.mark.parametrize(
    ("spec", "words"),
    [
        ("motion.period", "is not KEY=start:stop:step or KEY=v1,v2"),
        ("motion.period=2.0:1.0:0.1", "stop >= start and step > 0"),
        ("motion.period=1.0:2.0:0", "stop >= start and step > 0"),
        ("motion.period=1.0,,2.0", "empty value"),
        ("motion.period=1.0,1.0", "more than once"),
    ],
)
def test_parse_vary_errors(spec: str, words: str) -> None:
    with pytest.raises(PostError, match=words):
        parse_vary(spec)


def test_points_are_the_cartesian_product_named_from_their_values(case: Path) -> None:
    axes = [parse_vary("motion.period=0.1,0.2"), parse_vary("method.kernel=zhang-wan,koshizuka")]
    points = build_points(case, axes)
    assert [p.name for p in points] == [
        "period=0.1_kernel=zhang-wan",
        "period=0.1_kernel=koshizuka",
        "period=0.2_kernel=zhang-wan",
        "period=0.2_kernel=koshizuka",
    ]
    assert points[3].case.motion.period == 0.2
    assert points[3].case.method.kernel == "koshizuka"
    # Keys whose last part clashes keep their full name.
    axes = [Axis("probes.P1.position", ([0.06, 0.005],)), Axis("probes.H1.position", ([0.05, 0.0],))]
    assert build_points(case, axes)[0].name == "probes.P1.position=0.06,0.005_probes.H1.position=0.05,0"


def test_threads_are_divided_among_the_runs() -> None:
    assert threads_per_run(cores=8, jobs=4) == 2
    assert threads_per_run(cores=2, jobs=2) == 1
    assert threads_per_run(cores=2, jobs=5) == 1
    assert threads_per_run(cores=16, jobs=2, limit=4) == 4  # NUMBA_NUM_THREADS is an upper limit
    assert threads_per_run(cores=8, jobs=4, threads=3) == 3


# ---- validation before anything runs ----


@pytest.mark.parametrize(
    ("vary", "words"),
    [
        ("motion.perod=1.0,1.2", "--vary motion.perod: unknown key motion.perod; did you mean 'period'"),
        ("tank.colour=1,2", "--vary tank.colour: unknown key tank.colour"),
        ("probes.P9.position=[0.1,0.0]", "names no probe of this case"),
        ("motion.period=0.1,-0.2", "sweep point period=-0.2: motion.period = -0.2 must be greater than 0.0"),
    ],
)
def test_bad_vary_runs_nothing(case: Path, tmp_path: Path, vary: str, words: str) -> None:
    folder = tmp_path / "sweep"
    result = invoke("sweep", case, "--vary", vary, "-d", folder)
    assert result.exit_code == 2, result.output
    assert words in result.output
    assert len(result.output.strip().splitlines()) == 1
    assert not folder.exists()


def test_dry_run_lists_the_points(case: Path, tmp_path: Path) -> None:
    result = invoke("sweep", case, "--vary", "motion.period=0.1:0.3:0.1", "-d", tmp_path / "s", "--dry-run")
    assert result.exit_code == 0
    assert [line.split()[0] for line in result.output.splitlines()] == ["run", "run", "run"]
    assert not (tmp_path / "s").exists()


# ---- measures ----


def test_impulse_of_a_sine_is_peak_times_period_over_pi() -> None:
    period = 0.4
    t = np.linspace(0.001, 3 * period, 6000)  # three complete periods, no sample at t = 0
    p = 1000.0 * np.sin(2 * np.pi * t / period)
    # Only the positive half-wave counts: integral of P sin over half a period = P T / pi.
    assert impulse_per_period(t, p, period) == pytest.approx(1000.0 * period / np.pi, rel=1e-4)
    # Two and a half periods: the incomplete one is left out of the mean.
    half = t <= 2.5 * period
    assert impulse_per_period(t[half], p[half], period) == pytest.approx(1000.0 * period / np.pi, rel=1e-4)
    assert math.isnan(impulse_per_period(t[t < 0.3], p[t < 0.3], period))  # no complete period
    # No tank motion: the whole record counts as one period.
    # Exactly the positive part of the linear interpolant: 1 up to t = 1, then 1/3 until p crosses 0 at 4/3.
    assert impulse_per_period(np.array([0.0, 1.0, 2.0]), np.array([0.0, 2.0, -4.0]), None) == pytest.approx(4 / 3)


def test_run_measures_of_a_synthetic_run(tmp_path: Path) -> None:
    t = np.linspace(0.0, 0.2, 201)
    synthetic_run(tmp_path / "run.h5", probe_time=t, pressure=50.0 * np.sin(2 * np.pi * t / 0.1), period=0.1)
    measures = run_measures(tmp_path / "run.h5")
    assert measures["status"] == "completed"
    assert measures["probes"]["P1"]["peak"] == pytest.approx(50.0, rel=1e-3)
    assert measures["probes"]["P1"]["impulse"] == pytest.approx(50.0 * 0.1 / np.pi, rel=1e-3)
    assert measures["probes"]["H1"]["impulse"] is None  # an elevation has no impulse


# ---- running, resuming, failing ----


def test_sweep_writes_summary_and_resumes(case: Path, tmp_path: Path) -> None:
    folder = tmp_path / "sweep"
    args = ("sweep", case, "--vary", "motion.amplitude=0.001,0.002", "-j", "1", "-d", folder)
    result = invoke(*args)
    assert result.exit_code == 0, result.output
    files = {p.name: p for p in folder.glob("*.h5")}
    assert set(files) == {"amplitude=0.001.h5", "amplitude=0.002.h5"}
    rows = read_rows(folder / "summary.csv")
    assert list(rows[0])[:3] == ["motion.amplitude", "status", "P1.peak"]
    assert [r["motion.amplitude"] for r in rows] == ["0.001", "0.002"]
    assert {r["status"] for r in rows} == {"completed"}
    for row in rows:
        measures = run_measures(folder / row["file"])
        assert float(row["P1.peak"]) == pytest.approx(measures["probes"]["P1"]["peak"])
        assert float(row["P1.impulse"]) == pytest.approx(measures["probes"]["P1"]["impulse"])  # end = one period
        assert row["H1.impulse"] == ""
        assert float(row["wall_seconds"]) > 0
        assert int(row["steps"]) == 100
    stamps = {name: p.stat().st_mtime_ns for name, p in files.items()}

    # The same command again: everything is completed, nothing runs.
    result = invoke(*args)
    assert result.exit_code == 0, result.output
    assert "2 already completed, nothing to run" in result.output
    assert {name: p.stat().st_mtime_ns for name, p in files.items()} == stamps

    # A point whose file is there but not completed (a killed or interrupted run) runs again, alone.
    synthetic_run(files["amplitude=0.002.h5"], status="interrupted")
    result = invoke(*args)
    assert result.exit_code == 0, result.output
    assert "1 already completed, 1 to run" in result.output
    assert files["amplitude=0.001.h5"].stat().st_mtime_ns == stamps["amplitude=0.001.h5"]
    assert run_measures(files["amplitude=0.002.h5"])["status"] == "completed"
    assert [r["status"] for r in read_rows(folder / "summary.csv")] == ["completed", "completed"]

    # Another case in the same folder is refused before anything runs.
    result = invoke(*args, "--end-time", "0.05")
    assert result.exit_code == 2
    assert "holds a completed run of a different case" in result.output

    # And the response curve comes from the summary.
    assert invoke("plot", folder / "summary.csv", "--x", "motion.amplitude", "--y", "P1.peak").exit_code == 0
    assert (folder / "summary.png").exists()


def test_a_diverged_point_is_recorded_and_the_others_go_on(case: Path, tmp_path: Path) -> None:
    folder = tmp_path / "sweep"
    # A 10 mm sway at 50 Hz starts impulsively and throws the liquid out at the first step.
    result = invoke(
        "sweep", case, "--vary", "motion.amplitude=0.01,0.0001", "--set", "motion.period=0.02",
        "--end-time", "0.02", "-j", "1", "-d", folder,
    )  # fmt: skip
    assert result.exit_code == 1
    assert "1 of 2 points diverged or failed" in result.output
    rows = read_rows(folder / "summary.csv")
    assert [r["status"] for r in rows] == ["diverged", "completed"]
    assert "a blow-up" in rows[0]["message"]


def test_a_failed_point_is_recorded_and_an_interruption_stops_the_sweep(
    case: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import mps_cli.run

    def fake_run_case(case_: object, output: Path, overwrite: bool = False) -> object:
        if case_.motion.period == 0.2:
            raise RuntimeError("PPE matrix is singular")
        if case_.motion.period == 0.3:
            return SimpleNamespace(status="interrupted", message="interrupted by Ctrl-C")
        return real_run_case(case_, output, overwrite=overwrite)

    real_run_case = mps_cli.run.run_case
    monkeypatch.setattr(mps_cli.run, "run_case", fake_run_case)
    axes = [parse_vary("motion.period=0.1:0.4:0.1")]
    result = run_sweep(case, axes, tmp_path / "sweep", jobs=1, overrides=("time.end=0.02",))
    assert [s.status for s in result.states] == ["completed", "failed", "interrupted", "pending"]
    assert result.states[1].message == "RuntimeError: PPE matrix is singular"
    assert result.interrupted
    rows = read_rows(tmp_path / "sweep" / "summary.csv")
    assert [r["status"] for r in rows] == ["completed", "failed", "interrupted", "pending"]


def test_process_pool_divides_the_threads(case: Path, tmp_path: Path) -> None:
    folder = tmp_path / "sweep"
    axes = [parse_vary("motion.amplitude=0.001,0.002")]
    result = run_sweep(case, axes, folder, jobs=2, overrides=("time.end=0.02",))
    assert [s.status for s in result.states] == ["completed", "completed"]
    # Two runs share the cores (one thread each on two cores), as measured inside the worker after
    # Numba was imported there; a NUMBA_NUM_THREADS in the environment is an upper limit.
    expected = threads_per_run(usable_cores(), 2, None, _env_limit())
    assert [s.threads for s in result.states] == [expected, expected]
    assert [r["threads"] for r in read_rows(folder / "summary.csv")] == [str(expected)] * 2


def test_scheduler_without_distributed_says_so(case: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    result = invoke("sweep", case, "--vary", "motion.period=0.1", "-d", tmp_path / "s", "--scheduler", "tcp://x:1")
    assert result.exit_code == 2
    assert "--scheduler needs Dask distributed" in result.output


def test_sweep_on_a_dask_cluster(case: Path, tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    folder = tmp_path / "sweep"
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        result = run_sweep(
            case,
            [parse_vary("motion.amplitude=0.001,0.002")],
            folder,
            scheduler=cluster.scheduler_address,
            overrides=("time.end=0.02",),
        )
    assert [s.status for s in result.states] == ["completed", "completed"]
    # Two task slots on this host share its cores.
    expected = threads_per_run(usable_cores(), 2, None, _env_limit())
    assert [s.threads for s in result.states] == [expected, expected]
    assert {r["status"] for r in read_rows(folder / "summary.csv")} == {"completed"}
