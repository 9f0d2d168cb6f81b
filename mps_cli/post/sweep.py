"""`mps sweep`: one run per point of a cartesian product of case values, and a summary table.

    mps sweep case1.toml --vary motion.period=1.0:2.0:0.1 --vary method.kernel=zhang-wan,koshizuka -j 4

Every point is one HDF5 file in the sweep folder, named from its varied values, and one row of
`summary.csv` (the varied values, status, per-probe peak and impulse per excitation period, wall
time). Running the same command again skips the points whose file says `status = completed`, so a
sweep that was stopped resumes where it was; a point whose file is there but not completed is run
again, replacing that file only. A point that diverges or fails is recorded as such and the others go on.

Parallelism: a local pool of processes (started with "spawn", so each worker sets NUMBA_NUM_THREADS
before Numba is imported and the cores are divided among the runs, never oversubscribed), or an
existing Dask distributed cluster (`--scheduler ADDRESS`, the optional `dask` extra).
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import multiprocessing
import os
import re
import signal
import sys
import time
import tomllib
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import click
import numpy as np

from mps_cli.case import Case, CaseError, case_to_toml, load_case
from mps_cli.post import PostError, case_dict, format_value, read_probes, user_errors
from mps_cli.store import StoreError, open_run, summarize

SUMMARY = "summary.csv"
NOT_RUN = "pending"  # status of a point the sweep did not get to (it was interrupted first)
MAX_POINTS = 10_000


# --------------------------------------------------------------------------------------------------
# The points of a sweep
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Axis:
    """One `--vary KEY=...`: a case key and the values it takes."""

    key: str
    values: tuple[Any, ...]


def toml_literal(value: Any) -> str:
    """A value as TOML text, the form `--set` overrides take (one line, unlike tomli_w's arrays)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # a JSON string of printable text is a TOML basic string
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_literal(v) for v in value) + "]"
    raise PostError(f"value {value!r} cannot be written as TOML.")


def display(value: Any) -> str:
    """A value as it appears in file names and in summary.csv."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return format(value, ".12g")
    if isinstance(value, list | tuple):
        return "[" + ",".join(display(v) for v in value) + "]"
    return str(value)


def _split_list(text: str) -> list[str]:
    """Split on commas outside brackets and quotes, so that `[0.6,0.05],[0.6,0.1]` is two items."""
    items, depth, quote, current = [], 0, "", []
    for char in text:
        if quote:
            quote = "" if char == quote else quote
        elif char in "\"'":
            quote = char
        elif char == "[":
            depth += 1
        elif char == "]":
            depth -= 1
        elif char == "," and depth == 0:
            items.append("".join(current))
            current = []
            continue
        current.append(char)
    items.append("".join(current))
    return [item.strip() for item in items]


def _parse_value(text: str) -> Any:
    """A TOML value; a bare word that is not TOML is a string (as for `--set`)."""
    try:
        return tomllib.loads(f"value = {text}")["value"]
    except tomllib.TOMLDecodeError:
        return text


def _parse_range(text: str) -> list[Any] | None:
    """`start:stop:step`, stop included; None when `text` is not three numbers."""
    parts = text.split(":")
    if len(parts) != 3:
        return None
    try:
        start, stop, step = (float(p) for p in parts)
    except ValueError:
        return None
    if not all(math.isfinite(v) for v in (start, stop, step)):
        return None
    if step <= 0 or stop < start:
        raise PostError(f"range {text!r} must be start:stop:step with stop >= start and step > 0.")
    count = int(math.floor((stop - start) / step + 1e-9)) + 1
    if count > MAX_POINTS:
        raise PostError(f"range {text!r} has {count} values, more than {MAX_POINTS}.")
    integral = all(re.fullmatch(r"[+-]?\d+", p.strip()) for p in parts)
    if integral:
        return [int(start) + i * int(step) for i in range(count)]
    # Rounded to 12 digits so that 1.0:2.0:0.1 gives 1.3, not 1.3000000000000003.
    return [float(format(start + i * step, ".12g")) for i in range(count)]


def parse_vary(spec: str) -> Axis:
    """`KEY=start:stop:step` (stop included) or `KEY=v1,v2,...` (TOML values or bare words)."""
    key, sep, text = spec.partition("=")
    key, text = key.strip(), text.strip()
    if not sep or not key or not text:
        raise PostError(f"--vary {spec!r} is not KEY=start:stop:step or KEY=v1,v2,..., e.g. motion.period=1.0:2.0:0.1.")
    values = _parse_range(text)
    if values is None:
        items = _split_list(text)
        if any(not item for item in items):
            raise PostError(f"--vary {spec!r} has an empty value in its list.")
        values = [_parse_value(item) for item in items]
    if len({toml_literal(v) for v in values}) != len(values):
        raise PostError(f"--vary {spec!r} lists a value more than once.")
    return Axis(key, tuple(values))


@dataclass(frozen=True)
class Point:
    """One run of a sweep."""

    index: int
    values: dict[str, Any]  # varied key -> value
    name: str  # file stem
    case: Case

    @property
    def overrides(self) -> tuple[str, ...]:
        return tuple(f"{k}={toml_literal(v)}" for k, v in self.values.items())


def _short_keys(keys: Sequence[str]) -> dict[str, str]:
    """The last part of each key (`motion.period` -> `period`) unless two keys share it."""
    last = [k.rsplit(".", 1)[-1] for k in keys]
    return {k: (s if last.count(s) == 1 else k) for k, s in zip(keys, last, strict=True)}


def point_name(values: dict[str, Any], short: dict[str, str]) -> str:
    """A file stem from the varied values, e.g. `period=1.3_kernel=koshizuka`."""
    # Brackets and other shell-special characters are left out, so that names need no quoting.
    text = "_".join(f"{short[k]}={display(v).strip('[]')}" for k, v in values.items())
    return re.sub(r"[^A-Za-z0-9.=+\-,]+", "_", text)


def build_points(case_path: str | Path, axes: Sequence[Axis], overrides: Sequence[str] = ()) -> list[Point]:
    """Every point of the sweep with its validated case; any bad key or value raises PostError first."""
    keys = [a.key for a in axes]
    if len(set(keys)) != len(keys):
        raise PostError(f"--vary names the same key twice: {', '.join(k for k in keys if keys.count(k) > 1)}.")
    try:
        load_case(case_path, tuple(overrides))
    except CaseError as error:
        raise PostError(str(error)) from None
    # One value per key first, so that an unknown key is reported as such, not as a bad point.
    for axis in axes:
        try:
            load_case(case_path, (*overrides, f"{axis.key}={toml_literal(axis.values[0])}"))
        except CaseError as error:
            raise PostError(f"--vary {axis.key}: {error}") from None
    total = math.prod(len(a.values) for a in axes)
    if total > MAX_POINTS:
        raise PostError(f"the sweep has {total} points, more than {MAX_POINTS}; vary fewer values.")
    short = _short_keys(keys)
    points, names = [], set()
    for index, combination in enumerate(itertools.product(*(a.values for a in axes))):
        values = dict(zip(keys, combination, strict=True))
        name = point_name(values, short)
        if name in names:  # values that differ only beyond 12 digits, or in punctuation
            name = f"{name}_{index}"
        names.add(name)
        point_overrides = (*overrides, *(f"{k}={toml_literal(v)}" for k, v in values.items()))
        try:
            case = load_case(case_path, point_overrides)
        except CaseError as error:
            raise PostError(f"sweep point {name}: {error}") from None
        points.append(Point(index, values, name, case))
    return points


# --------------------------------------------------------------------------------------------------
# Measures of one run: peak and impulse per excitation period
# --------------------------------------------------------------------------------------------------


def impulse_per_period(time: np.ndarray, pressure: np.ndarray, period: float | None) -> float:
    """Mean over the complete excitation periods of the time integral of the positive pressure.

    The positive part max(p, 0) of the linearly interpolated record is integrated exactly over
    [k T, (k + 1) T] for every period that ends within the record. With no
    period (no tank motion) the whole record counts as one period. NaN when no period is complete.
    """
    good = np.isfinite(pressure)
    time, pressure = time[good], pressure[good]
    if len(time) < 2:
        return math.nan
    if period is None:
        edges = np.array([time[0], time[-1]])
    else:
        complete = int(math.floor(time[-1] / period + 1e-9))
        if complete < 1:
            return math.nan
        edges = np.arange(complete + 1) * period
    # Zero crossings join the grid too, so the trapezoids integrate max(p, 0) of the piecewise-linear
    # record exactly instead of cutting a corner at every sign change.
    change = np.flatnonzero(pressure[:-1] * pressure[1:] < 0.0)
    crossings = time[change] - pressure[change] * (time[change + 1] - time[change]) / (
        pressure[change + 1] - pressure[change]
    )
    grid = np.union1d(np.union1d(time, crossings), edges[(edges > time[0]) & (edges < time[-1])])
    positive = np.clip(np.interp(grid, time, pressure), 0.0, None)
    cumulative = np.concatenate([[0.0], np.cumsum(0.5 * (positive[1:] + positive[:-1]) * np.diff(grid))])
    at_edges = np.interp(edges, grid, cumulative)  # exact: the edges are grid points (or clamp to the ends)
    return float(np.mean(np.diff(at_edges)))


def run_measures(path: str | Path) -> dict[str, Any]:
    """Status, message, wall time and per-probe peak, peak time and impulse of a run file."""
    summary = summarize(path)
    with open_run(path) as f:
        raw = case_dict(f)
        motion = raw.get("motion", {})
        period = float(motion["period"]) if motion.get("kind", "sway") != "none" and "period" in motion else None
        histories = read_probes(f)
        wall = float(f.attrs["wall_seconds"]) if "wall_seconds" in f.attrs else summary.wall_seconds
    probes = {}
    for name, history in histories.items():
        peak = summary.probes[name]["peak"]
        probes[name] = {
            "kind": history.kind,
            "units": history.units,
            "peak": peak,
            "peak_time": summary.probes[name]["peak_time"],
            "impulse": impulse_per_period(history.time, history.values, period) if history.kind == "pressure" else None,
        }
    return {
        "status": summary.status,
        "message": summary.message,
        "steps": summary.steps,
        "simulated_time": summary.simulated_time,
        "wall_seconds": wall,
        "probes": probes,
    }


# --------------------------------------------------------------------------------------------------
# Running one point (in a worker process, a Dask worker, or in this process)
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Task:
    """What a worker needs to run one point: everything is picklable, nothing is read from the case file."""

    name: str
    case: Case
    output: str
    overwrite: bool
    threads: int | None  # Numba threads; None = work it out on the Dask worker
    thread_plan: dict[str, int] = field(default_factory=dict)  # Dask worker address -> threads


_IN_POOL = False  # True in a worker process of the local pool


def _thread_environment(threads: int) -> dict[str, str]:
    """Environment that limits a worker to `threads` threads: Numba's, and BLAS's (left alone, NumPy's
    BLAS starts one thread per core too)."""
    env = {"NUMBA_NUM_THREADS": str(threads)}
    for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        if name not in os.environ:  # a limit the user set stays
            env[name] = str(threads)
    return env


@contextmanager
def _environment(values: dict[str, str]) -> Iterator[None]:
    """Set environment variables in this process for a while (spawned children inherit them)."""
    saved = {name: os.environ.get(name) for name in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def _init_worker(threads: int) -> None:
    """Pool initializer, in a fresh (spawned) worker process."""
    global _IN_POOL
    _IN_POOL = True
    # The worker was started with _thread_environment already (so NumPy and Numba saw it at import);
    # set it again in case this module is used with a pool started some other way.
    os.environ.update(_thread_environment(threads))
    # Ctrl-C reaches every process of the terminal's group. An idle worker ignores it (and so stays
    # alive for a clean pool shutdown); run_point lets it through while a run is going.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _dask_threads(plan: dict[str, int]) -> int:
    try:
        from distributed import get_worker

        worker = get_worker()
    except (ImportError, ValueError):
        return 1
    if worker.address in plan:
        return plan[worker.address]
    return max(1, (os.cpu_count() or 1) // max(1, int(getattr(worker.state, "nthreads", 1))))


def _numba_threads() -> int:
    """The Numba threads this thread's parallel kernels will use (what a run actually got)."""
    import numba

    return int(numba.get_num_threads())


def run_point(task: Task) -> dict[str, Any]:
    """Run one point to its HDF5 file; returns its status, never raises for a failed run."""
    started = time.perf_counter()
    threads = task.threads if task.threads is not None else _dask_threads(task.thread_plan)
    raised = False
    # In a pool worker Ctrl-C is ignored while idle (see _init_worker) and let through during a run,
    # where run_case turns it into a clean stop with status "interrupted".
    previous = signal.signal(signal.SIGINT, signal.default_int_handler) if _IN_POOL else None
    try:
        from mps_cli.neighbors import set_threads
        from mps_cli.run import run_case

        # Also when Numba was imported before NUMBA_NUM_THREADS could be set (in-process, Dask).
        set_threads(threads)
        threads = _numba_threads()
        result = run_case(task.case, task.output, overwrite=task.overwrite)
        status, message = result.status, result.message
    except Exception as error:  # noqa: BLE001 - one failed point must not stop the sweep
        status, message, raised = "failed", f"{type(error).__name__}: {error}", True
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
    return {
        "name": task.name,
        "status": status,
        "message": message,
        "raised": raised,
        "threads": threads,
        "elapsed": time.perf_counter() - started,
    }


# --------------------------------------------------------------------------------------------------
# The sweep
# --------------------------------------------------------------------------------------------------


@dataclass
class PointState:
    point: Point
    path: Path
    action: str  # skip | run | rerun
    status: str = NOT_RUN
    message: str = ""
    measures: dict[str, Any] | None = None
    threads: int | None = None  # Numba threads the run had (None: not run by this sweep)


@dataclass
class SweepResult:
    directory: Path
    summary: Path
    states: list[PointState]
    interrupted: bool
    wall_seconds: float

    def count(self, *statuses: str) -> int:
        return sum(1 for s in self.states if s.status in statuses)


def usable_cores() -> int:
    """Cores this process may run on (a container or taskset may allow fewer than the machine has)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def plan_points(points: Sequence[Point], directory: Path, overwrite: bool) -> list[PointState]:
    """Decide for every point whether its file is reused, run, or run again over itself."""
    states = []
    for point in points:
        path = directory / f"{point.name}.h5"
        if not path.exists():
            states.append(PointState(point, path, "run"))
            continue
        try:
            with open_run(path) as f:
                status = str(f.attrs.get("status", ""))
                stored_case = str(f.attrs.get("case", ""))
        except (StoreError, OSError):  # a truncated or foreign file at the point's own name
            states.append(PointState(point, path, "rerun"))
            continue
        if status != "completed" or overwrite:
            states.append(PointState(point, path, "rerun"))
        elif stored_case != case_to_toml(point.case):
            raise PostError(
                f"{path} holds a completed run of a different case (the case file, --set or --end-time changed); "
                "use another -d or pass --overwrite to run every point again."
            )
        else:
            states.append(PointState(point, path, "skip", status="completed"))
    return states


def write_summary(result_states: Sequence[PointState], axes: Sequence[Axis], path: Path) -> None:
    """summary.csv: varied values, status, per-probe peak / peak time / impulse, steps, wall time, file."""
    probes: dict[str, str] = {}
    for state in result_states:
        for name, probe in (state.measures or {}).get("probes", {}).items():
            probes.setdefault(name, probe["kind"])
    columns = [a.key for a in axes] + ["status"]
    for name in probes:
        columns += [f"{name}.peak", f"{name}.peak_time", f"{name}.impulse"]
    columns += ["steps", "simulated_time", "wall_seconds", "threads", "file", "message"]
    temporary = path.with_name(path.name + ".tmp")
    with temporary.open("w", newline="", encoding="utf-8") as stream:
        writer = csv.writer(stream)
        writer.writerow(columns)
        for state in result_states:
            measures = state.measures or {}
            row = [display(state.point.values[a.key]) for a in axes] + [state.status]
            for name in probes:
                probe = measures.get("probes", {}).get(name, {})
                row += [_cell(probe.get("peak")), _cell(probe.get("peak_time")), _cell(probe.get("impulse"))]
            row += [
                _cell(measures.get("steps")),
                _cell(measures.get("simulated_time")),
                _cell(measures.get("wall_seconds")),
                _cell(state.threads),
                state.path.name if state.path.exists() else "",
                state.message,
            ]
            writer.writerow(row)
    os.replace(temporary, path)  # never a half-written summary, even if the sweep is killed here


def _cell(value: Any) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return ""
    return format(value, ".10g") if isinstance(value, float) else str(value)


def _collect(state: PointState, outcome: dict[str, Any] | None) -> None:
    """Fill a point's status and measures from its file (and the worker's word when there is none)."""
    if outcome and outcome.get("threads") is not None:
        state.threads = int(outcome["threads"])
    try:
        state.measures = run_measures(state.path)
        state.status = state.measures["status"]
        state.message = state.measures["message"]
    except (StoreError, OSError, KeyError) as error:
        state.measures = None
        state.status = outcome["status"] if outcome else "failed"
        state.message = outcome["message"] if outcome and outcome["message"] else f"no readable run file: {error}"
    if outcome and outcome.get("raised"):  # the run raised: its file may not say so (run_case marks it done)
        state.status, state.message = "failed", outcome["message"]


class _TerminatedError(Exception):
    """SIGTERM reached the sweep's own process."""


@contextmanager
def _sigterm_raises() -> Iterator[None]:
    def handler(signum: int, frame: object) -> None:
        raise _TerminatedError(f"signal {signum}")

    try:
        previous = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


Report = Callable[[str], None]


def run_sweep(
    case_path: str | Path,
    axes: Sequence[Axis],
    directory: str | Path,
    *,
    overrides: Sequence[str] = (),
    jobs: int | None = None,
    threads: int | None = None,
    scheduler: str | None = None,
    overwrite: bool = False,
    report: Report | None = None,
) -> SweepResult:
    """Run every point of the sweep that is not already completed and write DIR/summary.csv."""
    say = report or (lambda text: None)
    started = time.perf_counter()
    points = build_points(case_path, axes, overrides)
    directory = Path(directory)
    if directory.exists() and not directory.is_dir():
        raise PostError(f"sweep folder {directory} is a file.")
    states = (
        plan_points(points, directory, overwrite)
        if directory.is_dir()
        else [PointState(p, directory / f"{p.name}.h5", "run") for p in points]
    )
    directory.mkdir(parents=True, exist_ok=True)
    summary = directory / SUMMARY
    for state in states:
        if state.action == "skip":
            _collect(state, None)
    todo = [s for s in states if s.action != "skip"]
    skipped = len(states) - len(todo)
    cores = usable_cores()
    jobs = max(1, min(jobs or cores, len(todo) or 1))
    per_run = threads_per_run(cores, jobs, threads, _env_int("NUMBA_NUM_THREADS"))
    where = f"Dask scheduler {scheduler}" if scheduler else f"{jobs} process{'es' if jobs > 1 else ''}"
    plan = f"{len(todo)} to run on {where}" if todo else "nothing to run"
    if todo and not scheduler:
        plan += f", {per_run} Numba thread{'s' if per_run > 1 else ''} each"
    say(f"sweep: {len(states)} points in {directory}, {skipped} already completed, {plan}")
    write_summary(states, axes, summary)
    interrupted = False
    if todo:
        by_name = {s.point.name: s for s in todo}
        done_count = 0
        last_write = time.perf_counter()

        def finished(outcome: dict[str, Any]) -> bool:
            """Record one finished point; True when it was interrupted (the sweep then stops)."""
            nonlocal done_count, last_write
            state = by_name[outcome["name"]]
            _collect(state, outcome)
            done_count += 1
            # At most once a second: a sweep of many short points would spend its time rewriting the table.
            if time.perf_counter() - last_write > 1.0 or state.status != "completed":
                write_summary(states, axes, summary)
                last_write = time.perf_counter()
            say(f"[{done_count}/{len(todo)}] {state.point.name}: {_describe(state, outcome)}")
            return state.status == "interrupted"

        tasks = [
            Task(
                s.point.name,
                s.point.case,
                str(s.path),
                overwrite=s.path.exists(),
                threads=None if scheduler else per_run,
            )
            for s in todo
        ]
        if scheduler:
            with _sigterm_raises():
                interrupted = _run_dask(scheduler, tasks, threads, finished)
        else:
            interrupted = run_tasks(tasks, jobs, per_run, finished)
        for state in todo:
            if state.status == NOT_RUN and state.path.exists():  # started, then stopped with the sweep
                _collect(state, None)
        write_summary(states, axes, summary)
    return SweepResult(directory, summary, states, interrupted, time.perf_counter() - started)


def threads_per_run(cores: int, jobs: int, threads: int | None = None, limit: int | None = None) -> int:
    """Numba threads for each of `jobs` simultaneous runs: the cores shared out, never more than `limit`.

    More Numba threads than cores makes a run about ten times slower, so the default divides the
    cores among the runs; a NUMBA_NUM_THREADS the user set is an upper limit.
    """
    count = threads or max(1, cores // max(jobs, 1))
    return max(1, min(count, limit) if limit is not None else count)


def _env_int(name: str) -> int | None:
    try:
        return max(1, int(os.environ[name]))
    except (KeyError, ValueError):
        return None


def _describe(state: PointState, outcome: dict[str, Any]) -> str:
    text = f"{state.status} in {outcome['elapsed']:.1f} s"
    if state.status != "completed" and state.message:
        return f"{text}: {state.message}"
    for name, probe in (state.measures or {}).get("probes", {}).items():
        if probe["peak"] is not None:
            text += f", {name} peak {format_value(probe['peak'], probe['units'])}"
    return text


def run_tasks(tasks: Sequence[Task], jobs: int, threads: int, finished: Callable[[dict[str, Any]], bool]) -> bool:
    """Run tasks here (jobs = 1) or on a local pool of `jobs` processes with `threads` Numba threads
    each; `finished` gets each outcome and returns True to stop. True when the runs were stopped."""
    with _sigterm_raises():
        if jobs == 1:
            return _run_here(tasks, finished)
        return _run_pool(tasks, jobs, threads, finished)


def _run_here(tasks: Sequence[Task], finished: Callable[[dict[str, Any]], bool]) -> bool:
    """One point after another in this process (-j 1): no start-up cost, one Numba."""
    try:
        for task in tasks:
            if finished(run_point(task)):
                return True
    except (KeyboardInterrupt, _TerminatedError):
        return True
    return False


def _run_pool(tasks: Sequence[Task], jobs: int, threads: int, finished: Callable[[dict[str, Any]], bool]) -> bool:
    """The points on a pool of spawned processes, each with its share of the cores."""
    # The thread limits are set in this process while the pool lives, so that every spawned worker
    # starts with them: NumPy's BLAS and Numba read them once, at import.
    with _environment(_thread_environment(threads)):
        return _run_pool_in(tasks, jobs, threads, finished)


def _run_pool_in(tasks: Sequence[Task], jobs: int, threads: int, finished: Callable[[dict[str, Any]], bool]) -> bool:
    """`_run_pool` once the environment is set."""
    # "spawn", not "fork": a forked child inherits Numba's threading layer in whatever state the
    # parent left it (GNU OpenMP is not fork-safe), and NUMBA_NUM_THREADS is read only at import.
    context = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=jobs, mp_context=context, initializer=_init_worker, initargs=(threads,))
    queue = list(reversed(tasks))
    names: dict[Future, str] = {}
    running: set[Future] = set()
    stop = False

    def submit() -> None:
        # No more than `jobs` points are handed to the pool at once: a point queued ahead would
        # start after a Ctrl-C (which it never saw) and run to its end.
        while queue and len(running) < jobs and not stop:
            task = queue.pop()
            future = pool.submit(run_point, task)
            names[future] = task.name
            running.add(future)

    try:
        submit()
        while running and not stop:
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in done:
                running.discard(future)
                stop = finished(_outcome(future, names[future])) or stop
            submit()
    except (KeyboardInterrupt, _TerminatedError) as error:
        stop = True
        if isinstance(error, _TerminatedError):  # Ctrl-C reaches the workers by itself, SIGTERM does not
            for child in multiprocessing.active_children():
                os.kill(child.pid, signal.SIGTERM)
    finally:
        # The points still running stop by themselves (interrupted) or complete: wait for their files.
        try:
            wait(running)
        except KeyboardInterrupt:  # a second Ctrl-C: leave them
            running = {f for f in running if f.done()}
        pool.shutdown(wait=True, cancel_futures=True)
    for future in running:
        finished(_outcome(future, names[future]))
    return stop


def _outcome(future: Future, name: str) -> dict[str, Any]:
    try:
        return future.result()
    except Exception as error:  # noqa: BLE001 - a worker that died (killed, out of memory) fails its point
        return {"name": name, "status": "failed", "message": f"the worker stopped: {error!r}", "elapsed": 0.0}


def _run_dask(
    address: str, tasks: Sequence[Task], threads: int | None, finished: Callable[[dict[str, Any]], bool]
) -> bool:
    """The points on an existing Dask distributed cluster; the sweep folder must be shared with it."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise PostError(
            "--scheduler needs Dask distributed, which is not installed; pip install 'mps-cli[dask]'."
        ) from None
    try:
        client = Client(address, timeout="20s")
    except (OSError, TimeoutError) as error:
        raise PostError(f"cannot reach the Dask scheduler at {address}: {error}.") from None
    try:
        plan = _dask_thread_plan(client, threads)
        submitted = [
            client.submit(run_point, _with_plan(task, plan), key=f"mps-sweep-{task.name}-{os.getpid()}", pure=False)
            for task in tasks
        ]
        names = {future.key: task.name for future, task in zip(submitted, tasks, strict=True)}
        try:
            for future in as_completed(submitted):
                try:
                    outcome = future.result()
                except Exception as error:  # noqa: BLE001 - a lost worker fails its point only
                    outcome = {"name": names[future.key], "status": "failed", "message": str(error), "elapsed": 0.0}
                if finished(outcome):
                    client.cancel(submitted)
                    return True
        except (KeyboardInterrupt, _TerminatedError):
            # The cluster's runs do not see our Ctrl-C: cancel what has not started. Runs already going
            # finish on their own; their files say so and a later sweep resumes from them.
            client.cancel(submitted)
            return True
        return False
    finally:
        client.close()


def _with_plan(task: Task, plan: dict[str, int]) -> Task:
    return Task(task.name, task.case, task.output, task.overwrite, task.threads, plan)


def _dask_thread_plan(client: Any, threads: int | None) -> dict[str, int]:
    """Numba threads per run on each Dask worker: the host's cores over the task slots on that host."""
    try:
        info = client.scheduler_info(n_workers=-1)["workers"]
    except TypeError:  # distributed before 2025.1 lists every worker anyway
        info = client.scheduler_info()["workers"]
    if threads is not None:
        return dict.fromkeys(info, threads)
    cores = client.run(usable_cores)
    slots: dict[str, int] = {}
    for worker in info.values():
        slots[worker["host"]] = slots.get(worker["host"], 0) + int(worker.get("nthreads", 1))
    return {
        address: max(1, int(cores.get(address, 1)) // max(1, slots[worker["host"]])) for address, worker in info.items()
    }


# --------------------------------------------------------------------------------------------------
# The command
# --------------------------------------------------------------------------------------------------


@click.command("sweep")
@click.argument("case_path", metavar="CASE", type=click.Path(dir_okay=False))
@click.option(
    "--vary",
    "varies",
    multiple=True,
    required=True,
    metavar="KEY=SPEC",
    help="A key and its values: start:stop:step (stop included) or v1,v2,... (repeatable; all combinations run).",
)
@click.option("-d", "--dir", "directory", type=click.Path(file_okay=False), help="Sweep folder [<case stem>_sweep].")
@click.option("-j", "--jobs", type=click.IntRange(1), help="Runs at the same time [the number of cores].")
@click.option("--threads", type=click.IntRange(1), help="Numba threads per run [cores / jobs].")
@click.option("--end-time", type=float, help="Simulated time in s; overrides time.end.")
@click.option(
    "--set",
    "overrides",
    multiple=True,
    metavar="KEY=VALUE",
    help="Override a case key for every point with a TOML value (repeatable).",
)
@click.option("--scheduler", metavar="ADDRESS", help="Run on a Dask distributed cluster, e.g. tcp://head:8786.")
@click.option("--overwrite", is_flag=True, help="Run every point again, also completed ones.")
@click.option("--dry-run", is_flag=True, help="List the points and what would be run; run nothing.")
@click.option("-q", "--quiet", is_flag=True, help="No progress lines.")
def sweep_command(
    case_path: str,
    varies: tuple[str, ...],
    directory: str | None,
    jobs: int | None,
    threads: int | None,
    end_time: float | None,
    overrides: tuple[str, ...],
    scheduler: str | None,
    overwrite: bool,
    dry_run: bool,
    quiet: bool,
) -> None:
    """Run CASE at every combination of the --vary values; one HDF5 file each and DIR/summary.csv.

    \b
    mps sweep case1.toml --vary motion.period=1.0:2.0:0.1 -j 4 -d period_sweep
    mps sweep case1.toml --vary motion.period=1.2,1.3 --vary method.kernel=zhang-wan,koshizuka
    mps plot period_sweep/summary.csv --x motion.period --y P1.peak

    Running the same command again skips the completed points.
    """
    if end_time is not None:
        overrides = (*overrides, f"time.end={end_time!r}")
    folder = Path(directory) if directory else Path.cwd() / f"{Path(case_path).stem}_sweep"
    say = (lambda text: None) if quiet else (lambda text: click.echo(text, err=True))
    with user_errors():
        axes = [parse_vary(spec) for spec in varies]
        if dry_run:
            points = build_points(case_path, axes, overrides)
            states = (
                plan_points(points, folder, overwrite)
                if folder.is_dir()
                else [PointState(p, folder / f"{p.name}.h5", "run") for p in points]
            )
            for state in states:
                click.echo(f"{state.action:6s} {state.path}")
            return
        result = run_sweep(
            case_path,
            axes,
            folder,
            overrides=overrides,
            jobs=jobs,
            threads=threads,
            scheduler=scheduler,
            overwrite=overwrite,
            report=say,
        )
    bad = result.count("diverged", "failed", "running")
    say(
        f"{result.count('completed')} of {len(result.states)} points completed in {result.wall_seconds:.1f} s; "
        f"summary in {result.summary}"
    )
    if result.interrupted:
        click.echo(
            f"Interrupted: rerun the same command to resume ({result.count(NOT_RUN, 'interrupted')} points left).",
            err=True,
        )
        sys.exit(130)
    if bad:
        click.echo(f"Error: {bad} of {len(result.states)} points diverged or failed; see {result.summary}.", err=True)
        sys.exit(1)
