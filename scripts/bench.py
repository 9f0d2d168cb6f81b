"""Benchmark: ms per step of a case (default: the paper's case 1 at l0 = 0.003 m), by phase.

    python scripts/bench.py [CASE] [--steps 300] [--warmup 50] [--set key=value ...]
    python scripts/bench.py [CASE] --sizes 0.003,0.002,0.0015,0.001 [--repeat 3] [--chart docs/scaling.png]
    python scripts/bench.py [CASE] --from RUN.h5 --at 4.0 [--set ...]

Runs the solver with probes and streaming output to a temporary file exactly as `mps run` does,
after `--warmup` steps that are not timed (Numba compilation, first AMG setups). Prints the median
and mean ms per step of each phase and in all, the mean CG iterations, and the throughput: fluid
particle-steps per second and wall seconds per simulated second. Medians are robust to the noise
of a shared machine; compare settings by running them in one session, one at a time.

`--sizes` runs the case once per particle spacing (m), each in a process of its own so that its
peak memory (resident set) is its own, and prints ms per step, ns per particle-step (all
particles) and peak memory per size; `--repeat N` runs the sizes N times in turn and keeps, per
size, the run of median speed (the spread is printed beside it: a shared machine slows single
runs by tens of percent); `--chart` draws ns per particle-step against particles, with the band
of +30 % above the cheapest size from 4000 particles up (the speed issue's aim: flat within 30 %).
`--from RUN.h5 --at T` starts from the frame of a run of the same case nearest to T (positions,
velocities and pressures): the first steps of a case are calm, and a developed flow costs more per
step (case 1 at t = 4 s: about 1.4 times its first 200 steps).

The Numba thread count is NUMBA_NUM_THREADS (all cores when unset); the output says which.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numba
import numpy as np

from mps_cli.case import CaseError, case_to_toml, load_case
from mps_cli.geometry import particle_counts
from mps_cli.probes import ProbeRecorder
from mps_cli.run import diagnostics_row, frame_state, make_solver
from mps_cli.solver import PHASES, Solver
from mps_cli.store import ProbeInfo, RunWriter, open_run

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("case", nargs="?", default=str(ROOT / "cases" / "case1.toml"))
    parser.add_argument("--steps", type=int, default=300, help="timed steps")
    parser.add_argument("--warmup", type=int, default=50, help="untimed steps first")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--sizes", default=None, help="comma-separated particle spacings (m): a scaling table")
    parser.add_argument("--repeat", type=int, default=1, help="with --sizes: runs per size, the median kept")
    parser.add_argument("--chart", type=Path, default=None, help="with --sizes: PNG of ns per particle-step")
    parser.add_argument("--json", action="store_true", help="print one JSON line of the totals instead")
    parser.add_argument("--from", dest="start_run", type=Path, default=None, help="start from a frame of this run")
    parser.add_argument("--at", type=float, default=0.0, help="with --from: the frame nearest this time (s)")
    args = parser.parse_args()
    if args.sizes:
        scaling(args)
        return

    try:
        case = load_case(args.case, args.overrides)
    except CaseError as error:  # a wrong key or value: its one sentence, exit status 2 as `mps run`
        parser.exit(2, f"bench.py: {error}\n")
    solver = make_solver(case)
    if args.start_run is not None:
        try:
            start_from_frame(solver, args.start_run, args.at)
        except ValueError as error:
            parser.exit(2, f"bench.py: {error}\n")
    particles = solver.particles
    recorder = ProbeRecorder(case, solver.n_fluid, solver.n_active)
    counts = particle_counts(particles)
    phases = (*PHASES, "probes", "output")
    samples: dict[str, list[float]] = {name: [] for name in (*phases, "total")}
    iterations: list[int] = []
    steps_dt: list[float] = []
    rebuilds = 0
    lists = 0
    with tempfile.TemporaryDirectory() as folder:
        writer = RunWriter(
            Path(folder) / "bench.h5",
            case_toml=case_to_toml(case),
            title=case.title,
            kind=particles.kind,
            probes=[ProbeInfo(*channel) for channel in recorder.channels],
            fields=case.output.fields,
        )
        next_frame = (np.floor(solver.time / case.output.frame_interval) + 1) * case.output.frame_interval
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
            lists += stats.neighbor_builds
        writer.finish("completed")

    median_s = float(np.median(samples["total"]))
    dt_median = float(np.median(steps_dt))
    totals = {
        "particles": counts["total"],
        "fluid": counts["fluid"],
        "ms_per_step": 1e3 * median_s,
        "ns_per_particle_step": 1e9 * median_s / counts["total"],
        "fluid_particle_steps_per_s": counts["fluid"] / median_s,
        "wall_s_per_simulated_s": median_s / dt_median,
        "cg_iterations": float(np.mean(iterations)),
        "peak_memory_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "threads": numba.get_num_threads(),
    }
    if args.json:
        print(json.dumps(totals))
        return
    print(f"case: {case.title}")
    print(f"Numba threads: {totals['threads']}")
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
    print(f"neighbour lists built: {lists} in {args.steps} steps")
    print(f"simulated seconds per wall hour at the median: {3600 / totals['wall_s_per_simulated_s']:.1f}")
    print(
        f"throughput: {totals['fluid_particle_steps_per_s'] / 1e6:.3f} M fluid particle-steps/s, "
        f"{totals['wall_s_per_simulated_s']:.1f} wall s per simulated s, "
        f"{totals['ns_per_particle_step']:.0f} ns per particle-step (all particles)"
    )


def start_from_frame(solver: Solver, path: Path, at: float) -> None:
    """Put the fluid of the run's frame nearest `at` into a fresh solver of the same case."""
    with open_run(path) as f:
        times = f["frames/time"][:]
        k = int(np.argmin(np.abs(times - at)))
        missing = [name for name in ("position", "velocity", "pressure") if f"frames/{name}" not in f]
        if missing or f["frames/position"].shape[1] != solver.particles.count:
            raise ValueError(f"--from {path} is not a run of this case with positions, velocities and pressures.")
        state = {name: f[f"frames/{name}"][k] for name in ("position", "velocity", "pressure")}
    p, nf = solver.particles, solver.n_fluid
    for name in ("position", "velocity", "pressure"):
        getattr(p, name)[:nf] = state[name][:nf]
    solver.time = float(times[k])
    solver._place_tank(solver.time)
    print(f"starting from {path} at t = {solver.time:.4f} s")


def _run_size(args: argparse.Namespace, spacing: float) -> dict | None:
    """One benchmark of the case at `spacing`, in a process of its own; its totals, or None."""
    command = [sys.executable, __file__, args.case, "--json", "--steps", str(args.steps)]
    command += ["--warmup", str(args.warmup), "--set", f"particles.spacing={spacing}"]
    for override in args.overrides:
        command += ["--set", override]
    done = subprocess.run(command, capture_output=True, text=True, env=os.environ.copy())
    if done.returncode != 0:
        print(f"spacing {spacing}: failed\n{done.stderr.strip()}", file=sys.stderr)
        return None
    return json.loads(done.stdout.strip().splitlines()[-1]) | {"spacing": spacing}


SCALING_RANGE_FROM = 4000  # particles: the aim "flat within 30 %" runs from about 5 k to 100 k


def scaling(args: argparse.Namespace) -> None:
    """Benchmarks per spacing, each in its own process (its own peak memory), one at a time; with
    `--repeat`, the sizes in turn that many times and the run of median speed kept per size."""
    spacings = [float(v) for v in args.sizes.split(",")]
    runs: dict[float, list[dict]] = {spacing: [] for spacing in spacings}
    for _ in range(max(1, args.repeat)):
        for spacing in spacings:
            row = _run_size(args, spacing)
            if row is not None:
                runs[spacing].append(row)
    rows = []
    for spacing in spacings:
        if not runs[spacing]:
            continue
        ordered = sorted(runs[spacing], key=lambda r: r["ms_per_step"])
        row = ordered[(len(ordered) - 1) // 2] | {"peak_memory_mb": max(r["peak_memory_mb"] for r in ordered)}
        spread = f"  runs {ordered[0]['ms_per_step']:.2f}-{ordered[-1]['ms_per_step']:.2f}" if len(ordered) > 1 else ""
        rows.append(row)
        print(
            f"l0 {spacing * 1e3:7.4f} mm  {row['particles']:7d} particles ({row['fluid']:7d} fluid)  "
            f"{row['ms_per_step']:8.2f} ms/step  {row['ns_per_particle_step']:6.0f} ns/particle-step  "
            f"{row['fluid_particle_steps_per_s'] / 1e6:6.3f} M fluid particle-steps/s  "
            f"CG {row['cg_iterations']:5.1f}  peak {row['peak_memory_mb']:7.0f} MB  ({row['threads']} threads){spread}",
            flush=True,
        )
    if args.chart and rows:
        _chart(args, rows)


def _chart(args: argparse.Namespace, rows: list[dict]) -> None:
    """ns per particle-step against particles, each point marked with its CG iterations per step."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    particles = [r["particles"] for r in rows]
    cost = [r["ns_per_particle_step"] for r in rows]
    fig, ax = plt.subplots(figsize=(6, 3.6))
    in_range = [c for n, c in zip(particles, cost, strict=True) if n >= SCALING_RANGE_FROM]
    if in_range:
        cheapest = min(in_range)
        ax.axhspan(cheapest, 1.3 * cheapest, color="tab:green", alpha=0.12, label="within 30 % of the cheapest")
        ax.legend(loc="lower left", fontsize=8)
    ax.plot(particles, cost, "o-")
    for r in rows:
        ax.annotate(f"{r['cg_iterations']:.1f}", (r["particles"], r["ns_per_particle_step"]), fontsize=7,
                    textcoords="offset points", xytext=(0, 6), ha="center")  # fmt: skip
    ax.set_xscale("log")
    ax.set_ylim(0, 1.15 * max(cost))  # room for the iteration labels
    ax.set_xlabel("particles (all kinds); CG iterations per step marked")
    ax.set_ylabel("ns per particle-step")
    repeats = f", median of {args.repeat} runs" if args.repeat > 1 else ""
    ax.set_title(
        f"{Path(args.case).name}, {rows[0]['threads']} Numba thread(s), {args.steps} steps{repeats}", fontsize=10
    )
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(args.chart, dpi=120)
    print(f"chart: {args.chart}")


if __name__ == "__main__":
    main()
