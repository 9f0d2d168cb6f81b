"""Benchmark: ms per step of a case (default: the paper's case 1 at l0 = 0.003 m), by phase.

    python scripts/bench.py [CASE] [--steps 300] [--warmup 50] [--set key=value ...]

Runs the solver with probes and streaming output to a temporary file exactly as `mps run` does,
after `--warmup` steps that are not timed (Numba compilation, first AMG setups). Prints the median
and mean ms per step of each phase and in all, and the mean CG iterations. Medians are robust to
the noise of a shared machine; compare settings by running them in one session.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from mps_cli.case import case_to_toml, load_case
from mps_cli.geometry import particle_counts
from mps_cli.probes import ProbeRecorder
from mps_cli.run import diagnostics_row, frame_state, make_solver
from mps_cli.solver import PHASES
from mps_cli.store import ProbeInfo, RunWriter

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("case", nargs="?", default=str(ROOT / "cases" / "case1.toml"))
    parser.add_argument("--steps", type=int, default=300, help="timed steps")
    parser.add_argument("--warmup", type=int, default=50, help="untimed steps first")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args()

    case = load_case(args.case, args.overrides)
    solver = make_solver(case)
    particles = solver.particles
    recorder = ProbeRecorder(case, solver.n_fluid, solver.n_active)
    counts = particle_counts(particles)
    phases = (*PHASES, "probes", "output")
    samples: dict[str, list[float]] = {name: [] for name in (*phases, "total")}
    iterations: list[int] = []
    steps_dt: list[float] = []
    rebuilds = 0
    with tempfile.TemporaryDirectory() as folder:
        writer = RunWriter(
            Path(folder) / "bench.h5",
            case_toml=case_to_toml(case),
            title=case.title,
            kind=particles.kind,
            probes=[ProbeInfo(s.name, s.kind, s.position, s.units) for s in recorder.specs],
            fields=case.output.fields,
        )
        next_frame = case.output.frame_interval
        for index in range(args.warmup + args.steps):
            begin = time.perf_counter()
            stats = solver.step()
            clock = time.perf_counter()
            sample = recorder.record(solver.time, solver.dt, particles, solver.tank)
            if sample is not None:
                writer.add_probe_sample(solver.time, sample)
            probe_seconds = time.perf_counter() - clock
            clock = time.perf_counter()
            writer.add_diagnostics(diagnostics_row(stats, clock - begin))
            if solver.time >= next_frame - 0.5 * solver.dt:
                writer.write_frame(solver.time, solver.tank.pose, frame_state(solver, case.output.fields))
                next_frame += case.output.frame_interval
            end = time.perf_counter()
            if index < args.warmup:
                continue
            for name in PHASES:
                samples[name].append(stats.seconds[name])
            samples["probes"].append(probe_seconds)
            samples["output"].append(end - clock)
            samples["total"].append(end - begin)
            iterations.append(stats.cg_iterations)
            steps_dt.append(stats.dt)
            rebuilds += int(stats.hierarchy_rebuilt)
        writer.finish("completed")

    print(f"case: {case.title}")
    step = f"dt = {case.dt:.4g} s" if case.dt is not None else f"adaptive dt, median {np.median(steps_dt):.4g} s"
    print(f"particles: {counts['fluid']} fluid, {counts['total']} in all; {step}")
    print(f"steps: {args.steps} timed after {args.warmup} warm-up, to t = {solver.time:.4f} s")
    print(f"{'phase':16s} {'median ms':>10s} {'mean ms':>10s} {'share':>7s}")
    total_mean = statistics.fmean(samples["total"])
    for name in (*phases, "total"):
        values = np.array(samples[name]) * 1e3
        share = statistics.fmean(samples[name]) / total_mean
        print(f"{name:16s} {np.median(values):10.3f} {values.mean():10.3f} {100 * share:6.1f}%")
    print(f"CG iterations per step: mean {np.mean(iterations):.2f}, median {np.median(iterations):.0f}")
    print(f"AMG hierarchies built: {rebuilds} in {args.steps} steps")
    simulated = 3600 * float(np.median(steps_dt)) / np.median(samples["total"])
    print(f"simulated seconds per wall hour at the median: {simulated:.1f}")


if __name__ == "__main__":
    main()
