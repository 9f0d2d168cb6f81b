"""The time loop: steps, probes, frames, progress, and a clean stop on failure or interruption.

`run_case` is the one function `mps run` calls. The file is written as the run goes; whatever
happens, every frame already written stays, and the file's status says how the run ended.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mps_cli.case import Case, case_to_toml
from mps_cli.geometry import case_constants, initial_particles, particle_counts
from mps_cli.probes import ProbeRecorder
from mps_cli.solver import PHASES, SimulationError, Solver, StepStats
from mps_cli.store import ProbeInfo, RunWriter, check_writable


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
    steps: int
    frames: int
    simulated_time: float
    wall_seconds: float
    output: Path
    phase_seconds: dict[str, float]  # summed wall time per phase, output included
    mean_cg_iterations: float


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
        probes=[ProbeInfo(s.name, s.kind, s.position, s.units) for s in recorder.specs],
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
    )
    end = case.time.end
    frame_interval = case.output.frame_interval
    adaptive = case.dt is None
    # Times within half the smallest sensible step of an event count as that event.
    slack = 0.5 * (case.dt if case.dt is not None else case.time.dt_min)
    phase_seconds = dict.fromkeys((*PHASES, "probes", "output"), 0.0)
    cg_total = 0
    status, message = "completed", ""
    started = time.perf_counter()
    last_report = started
    next_frame = frame_interval
    writer.write_frame(0.0, solver.tank.pose, frame_state(solver, case.output.fields))
    keep_final_state = False
    escaped = 0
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
                    writer.write_frame(solver.time, solver.tank.pose, frame_state(solver, case.output.fields))
                    next_frame += frame_interval
                phase_seconds["output"] += time.perf_counter() - clock
                if progress is not None and clock - last_report >= progress_interval:
                    last_report = clock
                    progress(_progress(solver, end, stats, started, clock))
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
            if status == "completed" and progress is not None and solver.steps:
                progress(_progress(solver, end, None, started, time.perf_counter()))
            if keep_final_state:
                writer.write_frame(solver.time, solver.tank.pose, frame_state(solver, case.output.fields))
            writer.finish(
                status,
                message,
                {"wall_seconds": wall, "steps": solver.steps, "escaped": int(np.count_nonzero(~particles.active))},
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
        mean_cg_iterations=cg_total / max(solver.steps, 1),
    )


def _progress(solver: Solver, end: float, stats: StepStats | None, started: float, now: float) -> Progress:
    elapsed = max(now - started, 1e-9)
    rate = solver.steps / elapsed
    simulated_rate = solver.time / elapsed  # simulated s per wall s: an adaptive step varies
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
