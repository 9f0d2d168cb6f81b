"""The time loop: steps, probes, frames, progress, and a clean stop on failure or interruption.

`run_case` is the one function `mps run` calls; `plan_resume` and `resume_run` are what
`mps run --resume` calls. The file is written as the run goes; whatever happens, every frame already
written stays, and the file's status says how the run ended.

Every frame also leaves the exact state the loop needs to go on in the file's /restart group
(`restart_arrays`): the solver's (`Solver.checkpoint`), the probes' time windows, and when the next frame
and probe sample are due. A resumed run starts a new solver of the stored case, restores that state
and repeats, step for step and bit for bit, what the uninterrupted run would have done.
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp

from mps_cli import __version__
from mps_cli.case import Case, CaseError, case_to_toml, parse_stored_case
from mps_cli.geometry import case_constants, initial_particles, particle_counts
from mps_cli.probes import ProbeRecorder
from mps_cli.solver import PHASES, SimulationError, Solver, SolverState, StepStats
from mps_cli.store import (
    ProbeInfo,
    RestartArray,
    RestartRecord,
    RunWriter,
    StoreError,
    check_writable,
    clean_copy,
    open_run,
    read_restart,
    replace_file,
    temporary_beside,
    writer_alive,
)

if TYPE_CHECKING:
    import h5py

CLOCK = ("time", "dt", "max_acceleration", "next_frame", "next_probe", "wall_seconds")
"""The float64 scalars of the restart state (`clock`): solver time and last step, the force limit of
the next adaptive step, when the next frame and probe sample are due, wall time so far."""
COUNTERS = ("steps", "reordered_at", "ppe_age", "ppe_first_iterations", "ppe_aged_iterations")
"""Its integers (`counters`): steps, the step of the last renumbering, solves since the AMG setup, and
the setup rule's counts (`PressureSolver.aging`; since restart layout 2, store.RESTART_LAYOUT)."""
RESUMABLE = ("completed", "interrupted", "killed", "running")  # running: when its writer died


class ResumeError(ValueError):
    """A run file cannot be resumed; the message is one sentence for the user."""


@dataclass(frozen=True)
class Progress:
    time: float  # simulated s
    end: float
    steps: int
    steps_per_second: float
    eta_seconds: float
    dt: float = 0.0  # s, the last step
    ms_per_step: float = 0.0
    escaped: int = 0  # fluid particles that left the computation


@dataclass(frozen=True)
class RunResult:
    status: str  # completed | interrupted | diverged
    message: str
    steps: int  # in all, a resumed run's earlier steps included
    frames: int  # in the file
    simulated_time: float
    wall_seconds: float  # this run (this part of a resumed run)
    output: Path
    phase_seconds: dict[str, float]  # summed wall time per phase, output included
    mean_cg_iterations: float
    start_time: float = 0.0  # s, where this run started: 0, or the frame a resumed run went on from
    start_steps: int = 0  # steps done before this run

    @property
    def session_steps(self) -> int:
        return self.steps - self.start_steps


@contextmanager
def _stop_requests() -> Iterator[list[str]]:
    """Turn Ctrl-C and SIGTERM into a request that the time loop honours between two steps.

    An exception raised from a signal handler can land anywhere, inside Numba or h5py too; a flag
    lets the step and the frame in progress finish, so the file closes cleanly. A second Ctrl-C
    raises KeyboardInterrupt at once, for a user who does not want to wait for the step.
    """
    requests: list[str] = []

    def handler(signum: int, frame: object) -> None:
        if requests and signum == signal.SIGINT:
            raise KeyboardInterrupt
        requests.append("Ctrl-C" if signum == signal.SIGINT else signal.Signals(signum).name)

    try:
        previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    except ValueError:  # not the main thread: leave signals alone (KeyboardInterrupt still ends the run)
        yield requests
        return
    try:
        yield requests
    finally:
        for s, old in previous.items():
            signal.signal(s, old)


def frame_state(solver: Solver, fields: tuple[str, ...]) -> dict[str, np.ndarray]:
    """The fields a frame stores, each row the particle of that index at t = 0 (the solver may have
    reordered its rows for memory locality)."""
    p = solver.particles
    available = {"position": p.position, "velocity": p.velocity, "pressure": p.pressure, "surface": p.surface}
    return {name: p.in_identity_order(available[name]) for name in fields}


def diagnostics_row(stats: StepStats, wall_seconds: float) -> dict[str, float]:
    """One row of /diagnostics from a step's statistics."""
    return {
        "time": stats.time,
        "dt": stats.dt,
        "cg_iterations": stats.cg_iterations,
        "residual": stats.residual,
        "max_courant": stats.max_courant,
        "n_surface": stats.n_surface,
        "volume_ratio": stats.volume_ratio,
        "n_escaped": stats.n_escaped,
        "wall_seconds": wall_seconds,
    }


def time_step_attributes(case: Case) -> dict[str, float | str]:
    """How the run's time step is chosen, for the file's root attributes."""
    if case.dt is not None:
        return {"time_step": "fixed", "dt": case.dt}
    return {
        "time_step": "adaptive",
        "courant": case.time.courant,
        "force_factor": case.time.force_factor,
        "dt_max": case.time.dt_max,
    }


def make_solver(case: Case) -> Solver:
    """The solver at t = 0: initial particles and lattice constants of the case."""
    return Solver(case, initial_particles(case), case_constants(case))


# ---- the restart state ----


def _series(recorder: ProbeRecorder) -> tuple[str, ...]:
    return tuple(name for name, *_ in recorder.channels)


def restart_layout(solver: Solver, recorder: ProbeRecorder) -> dict[str, RestartArray]:
    """The arrays of the /restart state of this solver and these probes (DESIGN.md section 3)."""
    n = solver.particles.count
    series = _series(recorder)
    return {
        "position": RestartArray("f8", (n, 2)),
        "velocity": RestartArray("f8", (n, 2)),
        "pressure": RestartArray("f8", (n,)),
        "surface": RestartArray("bool", (n,)),
        "escape_time": RestartArray("f8", (n,)),
        "identity": RestartArray("i8", (n,)),
        "clock": RestartArray("f8", (len(CLOCK),), CLOCK),
        "counters": RestartArray("i8", (len(COUNTERS),), COUNTERS),
        "amg_indptr": RestartArray("i8", (None,)),  # the PPE matrix of the last AMG setup, CSR
        "amg_indices": RestartArray("i8", (None,)),
        "amg_data": RestartArray("f8", (None,)),
        "probe_window": RestartArray("f8", (None, 2)),  # (time, value) of each series' window, in turn
        "probe_window_rows": RestartArray("i8", (len(series),), series),
    }


def restart_arrays(
    solver: Solver, recorder: ProbeRecorder, next_frame: float, wall_seconds: float
) -> dict[str, np.ndarray]:
    """The exact state the loop goes on from, as the arrays of `restart_layout`."""
    s = solver.checkpoint()
    matrix = s.setup_matrix
    windows = recorder.windows()
    rows = [np.asarray(w, dtype=np.float64).reshape(-1, 2) for w in windows.values()]
    return {
        "position": s.position,
        "velocity": s.velocity,
        "pressure": s.pressure,
        "surface": s.surface,
        "escape_time": s.escape_time,
        "identity": s.identity,
        "clock": np.array(
            [s.time, s.dt, s.max_acceleration, next_frame, recorder.next_sample_time, wall_seconds], np.float64
        ),
        "counters": np.array([s.steps, s.reordered_at, s.ppe_age, *s.ppe_aging], np.int64),
        "amg_indptr": np.zeros(0, np.int64) if matrix is None else matrix.indptr.astype(np.int64),
        "amg_indices": np.zeros(0, np.int64) if matrix is None else matrix.indices.astype(np.int64),
        "amg_data": np.zeros(0) if matrix is None else matrix.data,
        "probe_window": np.concatenate(rows) if rows else np.zeros((0, 2)),
        "probe_window_rows": np.array([len(r) for r in rows], np.int64),
    }


def restore(solver: Solver, recorder: ProbeRecorder, record: RestartRecord) -> tuple[float, float]:
    """Put a new solver and recorder of the run's case in the state of `record`; returns when the
    next frame is due and the wall time of the run so far."""
    layout = restart_layout(solver, recorder)
    a = record.arrays
    for name, spec in layout.items():
        shape = a[name].shape if name in a else None
        if (
            shape is None
            or (spec.shape[:1] != (None,) and shape != spec.shape)
            or spec.names != record.names.get(name, ())
        ):
            wanted = f"{spec.shape} {list(spec.names)}" if spec.names else str(spec.shape)
            raise ResumeError(
                f"the restart state in the file does not fit its case ({name} is {shape}, the case needs "
                f"{wanted}); continue it with the mps-cli version that wrote it."
            )
    clock = dict(zip(CLOCK, a["clock"].tolist(), strict=True))
    counters = dict(zip(COUNTERS, a["counters"].tolist(), strict=True))
    m = solver.n_active
    matrix = None
    if a["amg_indptr"].size:
        # As build_matrix makes it, so scipy picks the same index type and pyamg sees the same matrix.
        matrix = sp.csr_matrix((a["amg_data"], a["amg_indices"], a["amg_indptr"]), shape=(m, m), copy=False)
    solver.restore(
        SolverState(
            position=a["position"],
            velocity=a["velocity"],
            pressure=a["pressure"],
            surface=a["surface"],
            escape_time=a["escape_time"],
            identity=a["identity"],
            time=clock["time"],
            dt=clock["dt"],
            steps=counters["steps"],
            max_acceleration=clock["max_acceleration"],
            reordered_at=counters["reordered_at"],
            ppe_age=counters["ppe_age"],
            ppe_aging=(counters["ppe_first_iterations"], counters["ppe_aged_iterations"]),
            setup_matrix=matrix,
        )
    )
    windows, start = {}, 0
    for name, count in zip(_series(recorder), a["probe_window_rows"].tolist(), strict=True):
        windows[name] = a["probe_window"][start : start + count]
        start += count
    recorder.restore(windows, clock["next_probe"])
    return clock["next_frame"], clock["wall_seconds"]


# ---- running ----


def run_case(
    case: Case,
    output: str | Path,
    *,
    overwrite: bool = False,
    progress: Callable[[Progress], None] | None = None,
    progress_interval: float = 0.25,
) -> RunResult:
    """Run a case to `case.time.end`, streaming frames, probes and diagnostics to `output`."""
    output = check_writable(output, overwrite)
    solver = make_solver(case)
    particles, constants = solver.particles, solver.constants
    recorder = ProbeRecorder(case, solver.n_fluid, solver.n_active)
    counts = particle_counts(particles)
    writer = RunWriter(
        output,
        case_toml=case_to_toml(case),
        title=case.title,
        kind=particles.kind,
        probes=[ProbeInfo(*channel) for channel in recorder.channels],
        fields=case.output.fields,
        overwrite=overwrite,
        attributes={
            "n0": constants.n0,
            "n0_laplacian": constants.n0_laplacian,
            "lambda": constants.lam,
            "spacing": case.particles.spacing,
            **time_step_attributes(case),
            **{f"count_{k}": v for k, v in counts.items()},
        },
        restart=restart_layout(solver, recorder),
    )
    next_frame = case.output.frame_interval
    state = frame_state(solver, case.output.fields)
    writer.write_frame(0.0, solver.tank.pose, state, restart_arrays(solver, recorder, next_frame, 0.0))
    return _advance(case, solver, recorder, writer, output, next_frame, 0.0, progress, progress_interval)


def _advance(
    case: Case,
    solver: Solver,
    recorder: ProbeRecorder,
    writer: RunWriter,
    output: Path,
    next_frame: float,
    wall_before: float,
    progress: Callable[[Progress], None] | None,
    progress_interval: float,
) -> RunResult:
    """The time loop from the solver's state to `case.time.end`; closes the writer however it ends."""
    particles = solver.particles
    end = case.time.end
    frame_interval = case.output.frame_interval
    adaptive = case.dt is None
    # Times within half the smallest sensible step of an event count as that event.
    slack = 0.5 * (case.dt if case.dt is not None else case.time.dt_min)
    phase_seconds = dict.fromkeys((*PHASES, "probes", "output"), 0.0)
    cg_total = 0
    status, message = "completed", ""
    start_time, start_steps = solver.time, solver.steps
    started = time.perf_counter()
    last_report = started
    keep_final_state = False
    escaped = int(np.count_nonzero(~particles.active))
    with _stop_requests() as stop_requests:
        try:
            while solver.time < end - slack:
                if stop_requests:
                    status = "interrupted"
                    message = f"interrupted by {stop_requests[0]} at t = {solver.time:.5f} s"
                    break
                step_started = time.perf_counter()
                # An adaptive step ends exactly on the next frame or probe time.
                until = min(next_frame, recorder.next_sample_time, end) if adaptive else None
                stats = solver.step(until)
                for phase, seconds in stats.seconds.items():
                    phase_seconds[phase] += seconds
                cg_total += stats.cg_iterations
                clock = time.perf_counter()
                sample = recorder.record(solver.time, stats.dt, particles, solver.tank)
                if sample is not None:
                    writer.add_probe_sample(solver.time, sample)
                phase_seconds["probes"] += time.perf_counter() - clock
                clock = time.perf_counter()
                writer.add_diagnostics(diagnostics_row(stats, clock - step_started))
                if stats.n_escaped != escaped:
                    escaped = stats.n_escaped
                    writer.set_escape_times(particles.in_identity_order(particles.escape_time))
                if solver.time >= next_frame - slack:
                    next_frame += frame_interval
                    wall = wall_before + time.perf_counter() - started
                    state = frame_state(solver, case.output.fields)
                    writer.write_frame(
                        solver.time, solver.tank.pose, state, restart_arrays(solver, recorder, next_frame, wall)
                    )
                phase_seconds["output"] += time.perf_counter() - clock
                if progress is not None and clock - last_report >= progress_interval:
                    last_report = clock
                    progress(_progress(solver, end, stats, started, clock, start_time, start_steps))
        except SimulationError as error:
            status, message = "diverged", str(error)
            keep_final_state = True  # the last frame shows where it went wrong
        except KeyboardInterrupt:
            status = "interrupted"
            message = f"interrupted by Ctrl-C at t = {solver.time:.5f} s"
        except Exception as error:
            # A bug, not the physics: record it in the file, keep the frames, and let it propagate.
            status, message = "diverged", f"the run stopped on an internal error: {error!r}"
            raise
        finally:
            wall = time.perf_counter() - started
            if status == "completed" and progress is not None and solver.steps > start_steps:
                progress(_progress(solver, end, None, started, time.perf_counter(), start_time, start_steps))
            if keep_final_state:  # no restart state: a resumed run must not start from a broken one
                writer.write_frame(solver.time, solver.tank.pose, frame_state(solver, case.output.fields))
            writer.finish(
                status,
                message,
                {
                    "wall_seconds": wall_before + wall,
                    "steps": solver.steps,
                    "escaped": int(np.count_nonzero(~particles.active)),
                },
            )
    return RunResult(
        status=status,
        message=message,
        steps=solver.steps,
        frames=writer.frames_written,
        simulated_time=solver.time,
        wall_seconds=wall,
        output=output,
        phase_seconds=phase_seconds,
        mean_cg_iterations=cg_total / max(solver.steps - start_steps, 1),
        start_time=start_time,
        start_steps=start_steps,
    )


def _progress(
    solver: Solver,
    end: float,
    stats: StepStats | None,
    started: float,
    now: float,
    start_time: float = 0.0,
    start_steps: int = 0,
) -> Progress:
    elapsed = max(now - started, 1e-9)
    rate = (solver.steps - start_steps) / elapsed
    simulated_rate = (solver.time - start_time) / elapsed  # simulated s per wall s: an adaptive step varies
    eta = max(end - solver.time, 0.0) / simulated_rate if simulated_rate > 0 else float("inf")
    return Progress(
        time=solver.time,
        end=end,
        steps=solver.steps,
        steps_per_second=rate,
        eta_seconds=eta,
        dt=solver.dt,
        ms_per_step=1e3 / rate if rate > 0 else float("inf"),
        escaped=stats.n_escaped if stats is not None else int(np.count_nonzero(~solver.particles.active)),
    )


# ---- resuming ----


@dataclass(frozen=True)
class ResumePlan:
    """A checked request to continue a run file (`plan_resume`), for `resume_run`."""

    path: Path
    case: Case  # the stored case, time.end as asked
    status: str  # the file's status before: completed | interrupted | killed | running (writer died)
    record: RestartRecord  # the state it goes on from
    temporary: Path  # where the continued run is written; it replaces `path` once the run has ended
    resumed_from: tuple[float, ...]  # s, every resume of the file so far, this one last
    note: str = ""  # something the user should know (a different mps-cli version), or ""


def resume_path(path: Path) -> Path:
    """The file a resume of `path` writes until its run ends: RUN.resume.h5 beside RUN.h5."""
    return path.with_name(f"{path.stem}.resume{path.suffix}")


def plan_resume(path: str | Path, end_time: float | None = None) -> ResumePlan:
    """Check that a run file can go on, to `end_time` or its case's time.end; raise ResumeError (or
    StoreError for a file that is not a run file) with the reason when it cannot."""
    path = Path(path)
    with open_run(path) as f:
        attrs = f.attrs
        status, message = str(attrs.get("status", "")), str(attrs.get("message", ""))
        if status == "diverged":
            raise ResumeError(
                f"{path} diverged ({message}); resuming it with the same case would repeat that step for step, "
                "so it is refused: run the case again with settings that hold (e.g. a smaller time.courant or time.dt)."
            )
        if status not in RESUMABLE:
            raise ResumeError(
                f"{path} has status {status!r}; --resume continues completed, interrupted and killed runs."
            )
        if status == "running":
            check = writer_alive(path, attrs)
            if check.alive:
                raise ResumeError(f"{path} is still being written ({check.reason}); resume it once its run has ended.")
        record = read_restart(f)
        if record is None:
            raise ResumeError(_no_state_reason(path, f))
        try:
            stored = parse_stored_case(str(attrs["case"]), source=f"the case stored in {path}")
            overrides = [] if end_time is None else [f"time.end={end_time!r}"]
            case = parse_stored_case(str(attrs["case"]), overrides, source=f"the case stored in {path}")
        except CaseError as error:
            raise ResumeError(f"{path} cannot be resumed: {error}") from None
        if status == "completed" and (end_time is None or end_time <= stored.time.end):
            later = "" if end_time is None else f" (--end-time {end_time:g} s is not later)"
            raise ResumeError(
                f"{path} is completed at time.end = {stored.time.end:g} s, so there is nothing to do{later}; "
                "give a later --end-time to run it further."
            )
        if case.time.end <= record.time:
            raise ResumeError(
                f"{path} goes on from its last frame at t = {record.time:.5f} s, and its end time "
                f"{case.time.end:g} s is not later, so there is nothing to do; give a later --end-time."
            )
        created = str(attrs.get("created", ""))
        earlier = tuple(float(t) for t in np.atleast_1d(attrs.get("resumed_from", np.zeros(0))))
        version = str(attrs.get("version", ""))
    temporary = resume_path(path)
    if temporary.exists():
        raise ResumeError(_leftover_reason(path, temporary, created))
    note = ""
    if version != __version__:
        note = f"{path} was written by mps-cli {version}; this is {__version__}, which runs the rest of it."
    return ResumePlan(path, case, status, record, temporary, (*earlier, record.time), note)


def _no_state_reason(path: Path, f: h5py.File) -> str:
    """Why a file without a whole restart state cannot go on."""
    if "restart" in f:
        return (
            f"{path} was stopped before its first frame was complete, so it holds no state to go on from; "
            "run its case again."
        )
    fields = [name for name in ("position", "velocity", "pressure") if name not in f["frames"]]
    lacking = f", and they lack {' and '.join(fields)}" if fields else ""
    return (
        f"{path} holds no restart state (it was written by mps-cli {f.attrs.get('version', '?')}), and its frames "
        f"are not the full state of the run (float32, without the time step, AMG and probe state{lacking}); "
        "run its case again."
    )


def _leftover_reason(path: Path, temporary: Path, created: str) -> str:
    """Why an existing RUN.resume.h5 stops a resume of RUN.h5."""
    try:
        with open_run(temporary) as g:
            ours = str(g.attrs.get("created", "")) == created
            status = str(g.attrs.get("status", ""))
            check = writer_alive(temporary, g.attrs) if status == "running" else None
            frames = g["frames/time"]
            last = float(frames[frames.shape[0] - 1]) if frames.shape[0] else 0.0
    except (StoreError, OSError, KeyError):
        ours = False
    if not ours:
        return f"{temporary}, where a resume of {path} is written until it ends, already exists; move it away first."
    if check is not None and check.alive:
        return f"{path} is being resumed already: {temporary} is being written ({check.reason})."
    return (
        f"{temporary} holds a resume of {path} that did not end (it reached t = {last:.5f} s); continue it with "
        f"`mps run --resume {temporary}` and rename it to {path.name}, or delete it to resume {path} itself."
    )


def resume_run(
    plan: ResumePlan,
    *,
    progress: Callable[[Progress], None] | None = None,
    progress_interval: float = 0.25,
) -> RunResult:
    """Continue the run of `plan` in its file.

    The file is copied, cut to the frame of the restart state (later probe samples and diagnostics
    rows are dropped: the resumed run writes them again), into RUN.resume.h5, and the run goes on
    there. Once it has ended (completed, interrupted or diverged, the file closed) that copy
    replaces the original at once (os.replace); until then the original is left as it was, and a
    resume that is killed leaves both files.
    """
    case, record = plan.case, plan.record
    solver = make_solver(case)
    recorder = ProbeRecorder(case, solver.n_fluid, solver.n_active)
    next_frame, wall_before = restore(solver, recorder, record)
    rows = {"frames": record.frame + 1, "probes": record.probe_rows, "diagnostics": record.diagnostics_rows}
    attributes = {"case": case_to_toml(case), "resumed_from": np.array(plan.resumed_from)}
    copy = temporary_beside(plan.path, ".copy")
    try:
        with open_run(plan.path) as f:
            clean_copy(f, copy, rows, attributes)
        os.replace(copy, plan.temporary)  # so that RUN.resume.h5, if it exists, is a whole copy
    except OSError as error:
        copy.unlink(missing_ok=True)
        raise StoreError(f"{plan.path} cannot be resumed, it is left as it was: copying it failed ({error}).") from None
    except BaseException:
        copy.unlink(missing_ok=True)
        raise
    writer = None
    try:
        writer = RunWriter.reopen(plan.temporary)
        writer.set_escape_times(solver.particles.in_identity_order(solver.particles.escape_time))
        result = _advance(
            case, solver, recorder, writer, plan.path, next_frame, wall_before, progress, progress_interval
        )
    except BaseException:
        if writer is not None and writer.closed:  # the run ended on an internal error, recorded in the file
            _put_back(plan)
        else:  # it never started: the copy holds nothing new
            if writer is not None:
                writer.finish("interrupted")
            plan.temporary.unlink(missing_ok=True)
        raise
    _put_back(plan)
    return result


def _put_back(plan: ResumePlan) -> None:
    """The continued run, ended and closed, takes the place of the original file (it holds all the
    original did, and more)."""
    try:
        replace_file(plan.temporary, plan.path)
    except OSError as error:
        raise StoreError(
            f"the resumed run is complete in {plan.temporary}, but it could not replace {plan.path} "
            f"({error.strerror}); move it there yourself."
        ) from None


def kernels_cached() -> bool:
    """Whether every Numba kernel has a compiled copy in its cache, so a run starts at once."""
    from numba.core.registry import CPUDispatcher

    from mps_cli import neighbors, operators, ppe

    for module in (neighbors, operators, ppe):
        for value in vars(module).values():
            if isinstance(value, CPUDispatcher) and value._cache is not None:
                try:
                    if not Path(value._cache._cache_file._index_path).exists():
                        return False
                except AttributeError:  # a Numba without this cache layout: assume compiling
                    return False
    return True
