"""`mps sweep --refine`: the bisection on synthetic resonance curves, and a tiny refined sweep end to end."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path

import pytest
from click.testing import CliRunner

from mps_cli.case import load_case
from mps_cli.cli import main
from mps_cli.modes import first_period
from mps_cli.post.sweep import Step, bisect_peak, next_step

from .conftest_post import read_rows, write_tiny_case

T1 = 1.37  # s, natural period of the synthetic oscillator
ZETA = 0.05  # damping ratio


def resonance(period: float) -> float:
    """Steady amplitude of a damped oscillator driven at `period`: 1 / sqrt((1 - r^2)^2 + (2 zeta r)^2),
    r = T1 / T; its largest value is at T = T1 / sqrt(1 - 2 zeta^2)."""
    r = T1 / period
    return 1.0 / math.sqrt((1.0 - r * r) ** 2 + (2.0 * ZETA * r) ** 2)


T_PEAK = T1 / math.sqrt(1.0 - 2.0 * ZETA**2)


def runs(response: Callable[[float], float | None]) -> tuple[Callable[[Step], dict[float, float | None]], list]:
    """An `evaluate` that 'runs' points on a synthetic response, and the list of rounds it was given."""
    rounds: list[tuple[float, ...]] = []

    def evaluate(step: Step) -> dict[float, float | None]:
        rounds.append(step.values)
        return {v: response(v) for v in step.values}

    return evaluate, rounds


def grid(start: float, stop: float, step: float, response: Callable[[float], float | None]) -> dict:
    count = round((stop - start) / step) + 1
    return {round(start + i * step, 12): response(round(start + i * step, 12)) for i in range(count)}


def test_bisection_finds_the_resonance_within_the_tolerance() -> None:
    evaluate, rounds = runs(resonance)
    outcome = bisect_peak(grid(1.0, 2.0, 0.1, resonance), evaluate, tol=0.01, budget=20)
    last = outcome.last
    assert last.reason == "converged"
    assert last.spacing < 0.01
    assert abs(last.best - T_PEAK) < last.spacing  # the true peak lies within one spacing of the best point
    assert not last.at_edge
    # 0.1 -> 0.05 -> 0.025 -> 0.0125 -> 0.00625: four halvings on each side at most.
    assert len(outcome.added) <= 8
    assert all(len(r) <= 2 for r in rounds)
    assert all(1.0 < v < 2.0 for v in outcome.added)
    assert all(v == float(format(v, ".12g")) for v in outcome.added)  # 12 digits, as the grid's names
    assert len(set(outcome.added)) == len(outcome.added)


def test_default_tolerance_is_one_percent_of_the_best_value() -> None:
    step = next_step({1.0: 1.0, 1.2: 3.0, 1.4: 2.0}, None, remaining=8)
    assert step.best == 1.2
    assert step.tolerance == pytest.approx(0.012)
    assert step.values == (1.3, 1.1)  # the side of the larger neighbour first
    assert next_step({1.0: 1.0, 1.2: 3.0, 1.4: 2.0}, None, remaining=1).values == (1.3,)
    assert next_step({1.19: 1.0, 1.2: 3.0, 1.21: 2.0}, None, remaining=8).reason == "converged"


def test_budget_stops_and_a_rerun_adds_nothing_then_goes_on() -> None:
    start = grid(1.0, 2.0, 0.1, resonance)
    evaluate, _ = runs(resonance)
    first = bisect_peak(start, evaluate, tol=0.001, budget=3)
    assert len(first.added) == 3
    assert first.last.reason == "budget"
    # The same command again: the three points are there and count against the budget.
    evaluate, rounds = runs(resonance)
    again = bisect_peak(first.samples, evaluate, tol=0.001, budget=3, used=3)
    assert again.added == () and rounds == []
    # A larger budget goes on from there, keeping every point.
    more = bisect_peak(first.samples, runs(resonance)[0], tol=0.001, budget=7, used=3)
    assert len(more.added) == 4
    assert set(first.samples) < set(more.samples)


def test_an_interrupted_refinement_resumed_ends_as_an_uninterrupted_one() -> None:
    start = grid(1.0, 2.0, 0.1, resonance)
    whole = bisect_peak(start, runs(resonance)[0], tol=0.005, budget=8)
    calls = []

    def stopped_in_the_second_round(step: Step) -> dict[float, float | None] | None:
        calls.append(step.values)
        return None if len(calls) == 2 else {v: resonance(v) for v in step.values}

    cut = bisect_peak(start, stopped_in_the_second_round, tol=0.005, budget=8)
    assert cut.interrupted
    assert len(cut.added) == 2
    resumed = bisect_peak(cut.samples, runs(resonance)[0], tol=0.005, budget=8, used=len(cut.added))
    assert cut.added + resumed.added == whole.added
    assert resumed.samples == whole.samples


def test_a_peak_beyond_the_range_is_refined_inwards_only_and_said() -> None:
    outcome = bisect_peak(grid(0.5, 1.0, 0.1, resonance), runs(resonance)[0], tol=0.01, budget=8)
    assert outcome.last.best == 1.0
    assert outcome.last.at_edge
    assert all(0.5 < v < 1.0 for v in outcome.added)


def test_failed_points_have_no_value_but_are_bracketed() -> None:
    def response(period: float) -> float | None:
        return None if 1.3 < period < 1.4 else resonance(period)  # runs there "diverge"

    outcome = bisect_peak(grid(1.0, 2.0, 0.1, response), runs(response)[0], tol=0.01, budget=6)
    assert outcome.last.best is not None
    assert all(outcome.samples[v] is None for v in outcome.samples if 1.3 < v < 1.4)
    nothing = bisect_peak({1.0: None, 1.1: None}, runs(response)[0], tol=None, budget=6)
    assert nothing.last.reason == "no-value"
    assert nothing.added == ()


def test_an_interrupted_round_stops_the_refinement() -> None:
    outcome = bisect_peak(grid(1.0, 2.0, 0.1, resonance), lambda step: None, tol=0.01, budget=8)
    assert outcome.interrupted
    assert outcome.added == ()


# ---- the command ----


def invoke(*args: object) -> object:
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


@pytest.fixture
def case(tmp_path: Path) -> Path:
    return write_tiny_case(tmp_path)


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (
            ("--vary", "motion.period=0.1,0.2", "--vary", "method.kernel=zhang-wan,koshizuka", "--refine", "P1.peak"),
            "--refine bisects one swept key, so it takes exactly one --vary; got 2",
        ),
        (("--vary", "method.kernel=zhang-wan,koshizuka", "--refine", "P1.peak"), "must be numbers, not 'zhang-wan'"),
        (("--vary", "motion.period=0.1", "--refine", "P1.peak"), "at least two values of motion.period"),
        (("--vary", "motion.period=0.1,0.2", "--refine", "P9.peak"), "--refine 'P9.peak' is not a numeric column"),
        (("--vary", "motion.period=0.1,0.2", "--refine", "H1.impulse"), "choose from: P1.peak, P1.peak_time"),
        (("--vary", "motion.period=0.1,0.2", "--refine-tol", "0.01"), "--refine-tol needs --refine COLUMN"),
        (("--vary", "motion.period=0.1,0.2", "--refine", "P1.peak", "--refine-tol", "0"), "--refine-tol 0.0 must be"),
        (("--vary", "motion.period=0.1,0.2", "--refine", "P1.peak", "--refine-budget", "-1"), "--refine-budget -1"),
        (("--vary", "particles.wall_layers=1,3", "--refine", "P1.peak"), "--refine bisects particles.wall_layers"),
    ],
)
def test_bad_refine_options_run_nothing(case: Path, tmp_path: Path, args: tuple[str, ...], words: str) -> None:
    folder = tmp_path / "sweep"
    result = invoke("sweep", case, *args, "-d", folder)
    assert result.exit_code == 2, result.output
    assert words in result.output
    assert len(result.output.strip().splitlines()) == 1
    assert not folder.exists()


def test_refined_sweep_resumes_and_goes_on(case: Path, tmp_path: Path) -> None:
    folder = tmp_path / "sweep"
    args = ("sweep", case, "--vary", "motion.period=0.08:0.12:0.02", "--end-time", "0.02", "-j", "1", "--threads", "1")
    args = (*args, "-d", folder)
    result = invoke(*args, "--refine", "P1.peak", "--refine-budget", "2")
    assert result.exit_code == 0, result.output
    rows = read_rows(folder / "summary.csv")
    periods = [float(r["motion.period"]) for r in rows]
    assert len(rows) == 5
    assert periods == sorted(periods)  # the refined points take their place in the curve
    assert {r["status"] for r in rows} == {"completed"}
    added = sorted(set(periods) - {0.08, 0.1, 0.12})
    assert len(added) == 2
    assert all(0.08 < p < 0.12 and p == round(p, 12) for p in added)
    assert {r["file"] for r in rows} == {p.name for p in folder.glob("*.h5")}
    assert all(r["file"] == f"period={r['motion.period']}.h5" for r in rows)  # stable names, from the value
    assert json.loads((folder / "refined.json").read_text()) == {"motion.period": added}
    # The best point is a neighbour of (or is) each added point: they bracket the largest P1.peak.
    best = max(rows, key=lambda r: float(r["P1.peak"]))
    assert "refine: P1.peak is largest at motion.period = " + best["motion.period"] in result.output
    assert "budget of 2 added points is spent" in result.output
    # T1 of each point's case (linear theory), a column of the summary.
    expected = first_period(load_case(case))
    assert all(float(r["T1"]) == pytest.approx(expected, rel=1e-9) for r in rows)
    stamps = {p.name: p.stat().st_mtime_ns for p in folder.glob("*.h5")}

    # The same command again runs nothing.
    result = invoke(*args, "--refine", "P1.peak", "--refine-budget", "2")
    assert result.exit_code == 0, result.output
    assert "5 points in" in result.output and "5 already completed, nothing to run" in result.output
    assert {p.name: p.stat().st_mtime_ns for p in folder.glob("*.h5")} == stamps
    unchanged = [{k: v for k, v in r.items() if k != "threads"} for r in rows]  # threads: of runs made now
    assert [{k: v for k, v in r.items() if k != "threads"} for r in read_rows(folder / "summary.csv")] == unchanged

    # A larger budget adds one more point and reruns none; the dry run says what is left.
    result = invoke(*args, "--refine", "P1.peak", "--refine-budget", "3", "--dry-run")
    assert result.output.splitlines()[-1] == "refine up to 1 more points around the largest P1.peak"
    result = invoke(*args, "--refine", "P1.peak", "--refine-budget", "3")
    assert result.exit_code == 0, result.output
    files = {p.name: p.stat().st_mtime_ns for p in folder.glob("*.h5")}
    assert len(files) == 6
    assert {name: files[name] for name in stamps} == stamps
    assert len(read_rows(folder / "summary.csv")) == 6

    # A damaged record is refused before anything runs, and left as it is.
    (folder / "refined.json").write_text("{not json")
    result = invoke(*args, "--refine", "P1.peak")
    assert result.exit_code == 2
    assert "refined.json is not a readable refinement record" in result.output
    assert (folder / "refined.json").read_text() == "{not json"

    # plot-sweep draws the refined curve; T1 (0.31 s) lies far beyond 0.08-0.12 s and is named, not drawn.
    from mps_cli.post.plot import sweep_figure

    fig = sweep_figure(folder / "summary.csv", x="motion.period", y=["P1.peak"])
    (ax,) = fig.axes
    (line,) = ax.get_lines()
    assert len(line.get_xdata()) == 6
    assert any("off the axis" in text.get_text() for text in ax.texts)


def test_plot_sweep_marks_t1_on_a_period_axis(tmp_path: Path) -> None:
    from mps_cli.post.plot import sweep_figure

    folder = tmp_path / "sweep"
    folder.mkdir()
    rows = [
        "motion.period,status,P1.peak,P1.peak_time,P1.impulse,T1,steps,file,message",
        "1.4,completed,1000,1.0,20,1.55,10,,",
        "1.6,completed,3000,1.0,30,1.55,10,,",
        "1.8,completed,1500,1.0,25,1.55,10,,",
    ]
    (folder / "summary.csv").write_text("\n".join(rows) + "\n")
    (ax,) = sweep_figure(folder / "summary.csv", x="motion.period", y=["P1.peak"]).axes
    marks = [line for line in ax.get_lines() if line.get_label().startswith("T1")]
    assert len(marks) == 1
    assert marks[0].get_label() == "T1 = 1.55 s"
    assert list(marks[0].get_xdata()) == [1.55, 1.55]
    assert ax.get_legend() is not None
    # Not on another axis: T1 belongs to the excitation period.
    (ax,) = sweep_figure(folder / "summary.csv", x="P1.peak_time", y=["P1.peak"]).axes
    assert not [line for line in ax.get_lines() if line.get_label().startswith("T1")]
