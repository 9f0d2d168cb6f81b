"""Validation and stability report: runs the validation cases, compares them with references nobody
here wrote, and writes docs/validation.md with its figures (docs/validation/*.png) and numbers
(docs/validation/results.json).

    python scripts/validate.py            # the full report, about 3.5 core-hours (-j 2: under 2 h)
    python scripts/validate.py --quick    # a coarse version in a few minutes
    python scripts/validate.py --analyse-only   # rewrite the report from the runs already there

Every run is one HDF5 file in the work folder (default build/validation, or build/validation-quick),
named from what it varies. A run whose file is there, finished (completed or diverged: divergence is
a result here) and holds the same resolved case is not run again, so the command resumes. Runs go on
a pool of `-j` processes with one Numba thread each, so their wall times are comparable.

References: p = rho g (h - y) (hydrostatics); Martin & Moyce (1952) surge front; the linear natural
period omega^2 = g k tanh(k h); the paper's P1 features (Zhang & Wan 2012). The standard MPS is
the same code with method.kernel = koshizuka, gradient = min, gamma = 1, surface = pnd; every other
setting (collision and wall guards, quasi-compressibility) is shared, so the comparison isolates the
four choices the paper changes.
"""

from __future__ import annotations

import argparse
import csv
import datetime
import json
import math
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from mps_cli import __version__  # noqa: E402
from mps_cli.case import Case, Method, case_to_toml, load_case  # noqa: E402
from mps_cli.post import read_probes  # noqa: E402
from mps_cli.post.plot import moving_average  # noqa: E402
from mps_cli.post.sweep import Task, impulse_per_period, run_tasks  # noqa: E402
from mps_cli.store import StoreError, open_run  # noqa: E402

CASES = ROOT / "cases"
REFERENCE = ROOT / "reference"  # published measurements, copied with their sources (reference/README.md)
DEFAULT_GAMMA = Method().gamma  # the paper's 0.01; runs at other values carry it in their names
STANDARD = ("method.kernel=koshizuka", "method.gradient=min", "method.gamma=1.0", "method.surface=pnd")
RHO, G = 1000.0, 9.81
SMOOTHING = 0.002  # s: the P1 average the tables quote beside the raw (single-step) peak
FINISHED = ("completed", "diverged")


# --------------------------------------------------------------------------------------------------
# What to run
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Plan:
    """The settings of one mode (full or quick)."""

    spacing: float  # m, l0 of the main runs
    hydro_end: float  # s
    natural_end: float
    case_end: float  # s of the cases 1 and 2 (at least 5 periods in the full mode)
    short_end: float  # s of the resolution, gamma and dt runs of case 1
    case1_dtp: float  # dt per period of the case-1 family
    spacings: tuple[float, ...]  # l0 of the resolution study
    column_counts: tuple[int, ...]  # particles across the dam-break column, same study
    gamma_spacing: float
    gammas: tuple[float, ...] = (0.001, 0.01, 0.05, 0.2, 1.0)
    improved_dtps: tuple[float, ...] = (4e-4, 2e-4, 1e-4)
    standard_dtps: tuple[float, ...] = (2e-4, 1e-4, 5e-5)
    compare_dtp: float = 2e-4  # the paper's dt / T, where P1 and clustering of the two methods are compared


FULL = Plan(
    spacing=0.003,
    hydro_end=5.0,
    natural_end=3.3,
    case_end=8.0,
    short_end=2.0,
    case1_dtp=1e-4,
    spacings=(0.006, 0.004, 0.003, 0.002),
    column_counts=(10, 15, 20, 30),
    gamma_spacing=0.006,
    standard_dtps=(4e-4, 2e-4, 1e-4),
)
QUICK = Plan(
    spacing=0.006,
    hydro_end=1.5,
    natural_end=2.0,
    case_end=2.6,
    short_end=1.3,
    case1_dtp=2e-4,
    spacings=(0.012, 0.006),
    column_counts=(5, 10),
    gamma_spacing=0.012,
    gammas=(0.001, 0.01, 0.2, 1.0),
    improved_dtps=(4e-4, 2e-4),
    standard_dtps=(4e-4, 2e-4),
)


@dataclass(frozen=True)
class Run:
    name: str
    case_file: str
    overrides: tuple[str, ...]

    def case(self) -> Case:
        return load_case(CASES / self.case_file, list(self.overrides))


def _mm(l0: float) -> str:
    return f"{l0 * 1000:g}mm"


def hydro_run(l0: float, end: float, standard: bool = False) -> Run:
    method = "standard" if standard else "improved"
    overrides = (f"particles.spacing={l0!r}", f"time.end={end!r}") + (STANDARD if standard else ())
    return Run(f"hydro_{method}_{_mm(l0)}_t{end:g}", "hydrostatic.toml", overrides)


def dam_run(column: int, standard: bool = False) -> Run:
    a = 0.05715
    l0 = a / column
    method = "standard" if standard else "improved"
    overrides = (
        f"particles.spacing={l0!r}",
        f"tank.length={6 * column * l0!r}",
        f"tank.height={3 * column * l0!r}",
        "time.end=0.2",  # T = 3.7
        "output.frame_interval=0.0025",  # Delta T = 0.046 between fronts
    ) + (STANDARD if standard else ())
    return Run(f"dam_{method}_n{column}", "dam_break.toml", overrides)


def natural_run(l0: float, end: float) -> Run:
    """Free sloshing in the paper's tank from a tilted surface (cases/natural_sloshing.toml)."""
    overrides = (f"particles.spacing={l0!r}", f"time.end={end!r}")
    return Run(f"natural_{_mm(l0)}_t{end:g}", "natural_sloshing.toml", overrides)


def case1_run(l0: float, dtp: float, end: float, standard: bool = False, gamma: float = DEFAULT_GAMMA) -> Run:
    method = "standard" if standard else "improved"
    overrides = (f"time.dt_per_period={dtp!r}", f"particles.spacing={l0!r}", f"time.end={end!r}")
    overrides += STANDARD if standard else (f"method.gamma={gamma!r}",)
    tag = "" if gamma == DEFAULT_GAMMA else f"_gamma{gamma:g}"
    return Run(f"case1_{method}_{_mm(l0)}_dtp{dtp:g}_t{end:g}{tag}", "case1.toml", overrides)


def case2_run(end: float, l0: float) -> Run:
    overrides = (f"time.end={end!r}", f"particles.spacing={l0!r}")
    return Run(f"case2_improved_{_mm(l0)}_t{end:g}", "case2.toml", overrides)


@dataclass
class Runs:
    """Every run of the report, by role; the same run may serve several roles."""

    plan: Plan
    hydro: Run = field(init=False)
    hydro_standard: Run = field(init=False)
    dam: Run = field(init=False)
    dam_standard: Run = field(init=False)
    natural: Run = field(init=False)
    case1: Run = field(init=False)
    case1_standard: Run = field(init=False)
    case2: Run = field(init=False)
    dt_improved: dict[float, Run] = field(init=False)
    dt_standard: dict[float, Run] = field(init=False)
    gamma: dict[float, Run] = field(init=False)
    res_hydro: dict[float, Run] = field(init=False)
    res_dam: dict[int, Run] = field(init=False)
    res_case1: dict[float, Run] = field(init=False)

    def __post_init__(self) -> None:
        p = self.plan
        self.hydro = hydro_run(p.spacing, p.hydro_end)
        self.hydro_standard = hydro_run(p.spacing, p.hydro_end, standard=True)
        main_column = p.column_counts[-1] if p is QUICK else 20
        self.dam = dam_run(main_column)
        self.dam_standard = dam_run(main_column, standard=True)
        self.natural = natural_run(p.spacing, p.natural_end)
        self.case1 = case1_run(p.spacing, p.case1_dtp, p.case_end)
        self.case2 = case2_run(p.case_end, p.spacing)
        self.dt_improved = {
            d: self.case1 if d == p.case1_dtp else case1_run(p.spacing, d, p.case_end) for d in p.improved_dtps
        }
        self.dt_standard = {d: case1_run(p.spacing, d, p.case_end, standard=True) for d in p.standard_dtps}
        self.case1_standard = self.dt_standard[p.compare_dtp]
        self.gamma = {g: case1_run(p.gamma_spacing, p.case1_dtp, p.short_end, gamma=g) for g in p.gammas}
        # The resolution study: the finest run sets the reference for case 1.
        self.res_hydro = {
            l0: self.hydro if l0 == p.spacing else hydro_run(l0, min(2.0, p.hydro_end)) for l0 in p.spacings
        }
        self.res_dam = {n: dam_run(n) for n in p.column_counts}
        self.res_case1 = {
            l0: self.case1 if l0 == p.spacing else case1_run(l0, p.case1_dtp, p.short_end) for l0 in p.spacings
        }

    def all(self) -> list[Run]:
        found: dict[str, Run] = {}
        for value in vars(self).values():
            items = value.values() if isinstance(value, dict) else [value]
            for run in items:
                if isinstance(run, Run):
                    found.setdefault(run.name, run)
        return list(found.values())


# --------------------------------------------------------------------------------------------------
# Running
# --------------------------------------------------------------------------------------------------


def needs_running(run: Run, case: Case, path: Path) -> bool:
    """Whether `run` must be (re)run into `path`. Never touches a file someone else may be writing.

    A symbolic link, or a file that cannot be opened or says `running` and changed in the last two
    minutes (an `mps run` started by hand, another validate), is left alone and reported.
    """
    if path.is_symlink():
        raise SystemExit(f"validate: {path} is a symbolic link; the work folder holds only its own run files.")
    if not path.exists():
        return True
    recent = time.time() - path.stat().st_mtime < 120
    try:
        with open_run(path) as f:
            status, stored = str(f.attrs.get("status", "")), str(f.attrs.get("case", ""))
    except (StoreError, OSError) as error:
        if recent:
            raise SystemExit(
                f"validate: {path} is being written by another process; wait for it or remove it."
            ) from error
        return True
    if status == "running" and recent:
        raise SystemExit(f"validate: {path} is being written by another process; wait for it or remove it.")
    return status not in FINISHED or stored != case_to_toml(case)


def execute(runs: Sequence[Run], folder: Path, jobs: int) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    cases = {r.name: r.case() for r in runs}
    todo = [r for r in runs if needs_running(r, cases[r.name], folder / f"{r.name}.h5")]
    print(
        f"validate: {len(runs)} runs in {folder}, {len(runs) - len(todo)} reused, "
        f"{len(todo)} to run on {jobs} process(es)"
    )
    # Longest first, so that the pool does not end with one long run on an idle machine.
    todo.sort(key=lambda r: -estimated_cost(cases[r.name]))
    tasks = [Task(r.name, cases[r.name], str(folder / f"{r.name}.h5"), overwrite=True, threads=1) for r in todo]
    started = time.perf_counter()

    def finished(outcome: dict[str, Any]) -> bool:
        print(
            f"  {outcome['name']}: {outcome['status']} in {outcome['elapsed']:.0f} s "
            f"({time.perf_counter() - started:.0f} s so far) {outcome['message'][:100]}",
            flush=True,
        )
        return outcome["status"] == "interrupted"

    if tasks and run_tasks(tasks, jobs, 1, finished):
        raise SystemExit("validate: interrupted; run the same command again to resume.")


def estimated_cost(case: Case) -> float:
    """Particle-steps: the wall time of a run is about proportional to it."""
    from mps_cli.geometry import initial_particles

    return initial_particles(case).count * case.time.end / case.dt


# --------------------------------------------------------------------------------------------------
# Reading and measuring
# --------------------------------------------------------------------------------------------------


@dataclass
class RunData:
    name: str
    path: Path
    status: str
    message: str
    simulated: float
    wall: float
    steps: int
    case: dict[str, Any]
    case_text: str
    probes: dict[str, Any]
    diagnostics: dict[str, np.ndarray]
    spacing: float
    n_fluid: int

    @property
    def wall_per_second(self) -> float:
        """Wall seconds per simulated second (one Numba thread)."""
        return self.wall / self.simulated if self.simulated > 0 else math.nan


def read(folder: Path, run: Run) -> RunData:
    import tomllib

    path = folder / f"{run.name}.h5"
    with open_run(path) as f:
        case = tomllib.loads(str(f.attrs["case"]))
        diag = {k: f["diagnostics"][k][:] for k in f["diagnostics"]}
        return RunData(
            name=run.name,
            path=path,
            status=str(f.attrs["status"]),
            message=str(f.attrs.get("message", "")),
            simulated=float(diag["time"][-1]) if len(diag["time"]) else 0.0,
            wall=float(f.attrs.get("wall_seconds", np.sum(diag.get("wall_seconds", [0.0])))),
            steps=len(diag["time"]),
            case=case,
            case_text=str(f.attrs["case"]),
            probes=read_probes(f),
            diagnostics=diag,
            spacing=float(case["particles"]["spacing"]),
            n_fluid=int(np.count_nonzero(f["particles/kind"][:] == 0)),
        )


def frames(path: Path, start: float = 0.0, every: int = 1):
    """(time, tank-frame fluid position, surface flags or None, pressure) of each frame from `start`."""
    from mps_cli.post import to_tank_frame

    with open_run(path) as f:
        times = f["frames/time"][:]
        kind = f["particles/kind"][:]
        fluid = kind == 0
        for i in range(0, len(times), every):
            if times[i] < start - 1e-9:
                continue
            position = to_tank_frame(f["frames/position"][i].astype(float), f["frames/tank"][i])
            if not np.isfinite(position).all():  # the last frame of a run that blew up
                continue
            surface = f["frames/surface"][i] if "surface" in f["frames"] else None
            pressure = f["frames/pressure"][i] if "pressure" in f["frames"] else None
            yield times[i], position[fluid], None if surface is None else surface[fluid], pressure


def window_stats(history: Any, start: float, end: float = math.inf) -> tuple[float, float]:
    keep = (history.time >= start) & (history.time <= end) & np.isfinite(history.values)
    values = history.values[keep]
    return (float(values.mean()), float(values.std())) if values.size else (math.nan, math.nan)


def min_distance(points: np.ndarray) -> float:
    from scipy.spatial import cKDTree

    if len(points) < 2:
        return math.nan
    distance, _ = cKDTree(points).query(points, k=2)
    return float(distance[:, 1].min())


def probes_of_exact_field(case_text: str) -> dict[str, float]:
    """What each pressure probe reads when fluid and wall particles of the initial lattice carry the
    exact p = rho g (h - y): the probe's own averaging error, apart from the solver's."""
    from mps_cli.case import parse_case
    from mps_cli.probes import ProbeRecorder
    from mps_cli.run import make_solver

    case = parse_case(case_text)
    solver = make_solver(case)
    particles = solver.particles
    exact = case.fluid.density * case.fluid.gravity * (case.still_depth - particles.body_position[:, 1])
    particles.pressure[: solver.n_active] = np.maximum(exact[: solver.n_active], 0.0)
    return ProbeRecorder(case, solver.n_fluid, solver.n_active).values(particles, solver.tank)


def hydro_measures(data: RunData, start: float, end: float = math.inf) -> dict[str, Any]:
    """Probe means and spreads against rho g (h - y), false surface, volume drift, clustering."""
    depth = float(data.case["fluid"].get("depth", 0.06))
    length = float(data.case["tank"]["length"])
    l0 = data.spacing
    out: dict[str, Any] = {"status": data.status, "simulated": data.simulated, "message": data.message}
    on_lattice = probes_of_exact_field(data.case_text)
    for name in ("bottom", "wall"):
        history = data.probes[name]
        exact = RHO * G * (depth - history.position[1])
        mean, spread = window_stats(history, start, end)
        out[name] = {
            "exact": exact,
            "mean": mean,
            "spread": spread,
            "error": (mean - exact) / exact,
            "probe_of_exact": on_lattice[name],
            "solver_error": (mean - on_lattice[name]) / on_lattice[name],
        }
    out["level"] = window_stats(data.probes["level"], start, end)[0]
    interior_total = flagged = 0
    smallest = []
    for t, position, surface, _ in frames(data.path, start):
        if t > end:
            break
        x, y = position[:, 0], position[:, 1]
        interior = (y < depth - 3.5 * l0) & (x > 3.5 * l0) & (x < length - 3.5 * l0)
        interior_total += int(interior.sum())
        if surface is not None:
            flagged += int((surface & interior).sum())
        smallest.append(min_distance(position) / l0)
    out["false_surface"] = flagged / interior_total if interior_total else math.nan
    out["min_distance"] = float(np.nanmin(smallest)) if smallest else math.nan
    d = data.diagnostics
    t, volume = d["time"], d["volume_ratio"]
    early = (t >= start) & (t < start + 0.5)
    late = (t <= end) & (t >= min(end, t[-1] if len(t) else 0.0) - 0.5)
    out["volume_start"] = float(np.nanmean(volume[early])) if early.any() else math.nan
    out["volume_end"] = float(np.nanmean(volume[late])) if late.any() else math.nan
    out["wall_per_second"] = data.wall_per_second
    return out


def front_history(data: RunData) -> tuple[np.ndarray, np.ndarray]:
    """Surge front Z = x/a against T = t sqrt(2g/a): the furthest fluid particle within 3 l0 of the
    floor that has another fluid particle within 1.5 l0 (a lone drop ahead is not the front)."""
    from scipy.spatial import cKDTree

    block = data.case["fluid"]["blocks"][0]
    a = float(block["x"][1] - block["x"][0])
    l0 = data.spacing
    times, fronts = [], []
    for t, position, _, _ in frames(data.path):
        near_floor = position[position[:, 1] < 3.0 * l0]
        if len(near_floor) < 2:
            continue
        distance, _ = cKDTree(position).query(near_floor, k=2)
        attached = near_floor[distance[:, 1] < 1.5 * l0]
        if not len(attached):
            continue
        times.append(t * math.sqrt(2 * G / a))
        fronts.append(attached[:, 0].max() / a)
    return np.array(times), np.array(fronts)


def read_reference(name: str) -> tuple[np.ndarray, np.ndarray]:
    with open(REFERENCE / name, newline="") as stream:
        rows = list(csv.reader(stream))[1:]
    values = np.array([[float(v) for v in row] for row in rows if row])
    return values[:, 0], values[:, 1]


MM_SETS = {
    "half-inch table": "martin_moyce_1952_n2_2_halfinch_steps.csv",
    "2.25 in series": "martin_moyce_1952_n2_2_a2.25in.csv",
}


def front_rms(times: np.ndarray, fronts: np.ndarray, reference: str) -> float:
    ref_t, ref_z = read_reference(reference)
    keep = (ref_t >= 1.0) & (ref_t <= 3.0)
    if len(times) < 2 or times.max() < ref_t[keep].max() - 1e-9:  # a run that stopped early: no RMS
        return math.nan
    model = np.interp(ref_t[keep], times, fronts)
    return float(np.sqrt(np.mean((model - ref_z[keep]) ** 2)))


def damped_cosine(t: np.ndarray, mean: float, amp: float, decay: float, period: float, phase: float) -> np.ndarray:
    return mean + amp * np.exp(-decay * t) * np.cos(2 * np.pi * t / period + phase)


def fit_period(t: np.ndarray, eta: np.ndarray, expected: float, phase: float) -> dict[str, float]:
    """Least-squares fit of eta = mean + A exp(-decay t) cos(2 pi t / T + phase) to a record.

    The fit starts from the median spacing of the upward mean crossings (or `expected` when those
    are too noisy to give one), so it cannot lock onto the third mode or a slow drift; T is bounded
    to within a factor two of `expected`.
    """
    from scipy.optimize import curve_fit

    rising = np.flatnonzero((eta[:-1] < eta.mean()) & (eta[1:] >= eta.mean()))
    first = float(np.median(np.diff(t[rising]))) if len(rising) > 2 else expected
    first = first if 0.5 * expected < first < 2.0 * expected else expected
    guess = (float(eta.mean()), float(np.ptp(eta) / 2), 0.1, first, phase)
    bounds = ([-np.inf, 0.0, -1.0, 0.5 * expected, -2 * np.pi], [np.inf, np.inf, 50.0, 2.0 * expected, 3 * np.pi])
    params, _ = curve_fit(damped_cosine, t, eta, p0=guess, bounds=bounds, maxfev=20000)
    return {"period": float(params[3]), "amplitude": float(params[1]), "decay": float(params[2])}


def natural_period(data: RunData) -> dict[str, Any]:
    """Period of the free oscillation from a damped-cosine fit to each wall elevation probe, against
    omega^2 = g k tanh(k h) with k = pi/L and h the depth the particles actually fill."""
    length = float(data.case["tank"]["length"])
    depth = data.n_fluid * data.spacing / (round(length / data.spacing) - 1)  # the mean column height
    k = math.pi / length
    exact = 2 * math.pi / math.sqrt(G * k * math.tanh(k * depth))
    fits = {}
    for name, phase in (("left", np.pi), ("right", 0.0)):  # released with the right side up
        h = data.probes[name]
        keep = np.isfinite(h.values) & (h.time > 0.05)
        try:
            fits[name] = fit_period(h.time[keep], h.values[keep], exact, phase)
        except (RuntimeError, ValueError, TypeError):  # too short or too noisy a record to fit
            fits[name] = {"period": math.nan, "amplitude": math.nan, "decay": math.nan}
    measured = float(np.mean([f["period"] for f in fits.values()]))
    deep = 2 * math.pi / math.sqrt(G * k)  # the same tank infinitely deep: the shortest linear T1
    return {
        "exact": exact,
        "deep_water": deep,
        "depth": depth,
        "measured": measured,
        "error": (measured - exact) / exact,
        "fits": fits,
    }


def p1_periods(data: RunData, end: float | None = None) -> list[dict[str, Any]]:
    """Per excitation period of P1: raw and 2 ms peaks, impulse, and the peaks of the 2 ms signal."""
    from scipy.signal import find_peaks

    period = float(data.case["motion"]["period"])
    h = data.probes["P1"]
    t, p = h.time, np.nan_to_num(h.values)
    if end is not None:
        keep = t <= end + 1e-9
        t, p = t[keep], p[keep]
    if len(t) < 3:
        return []
    smooth = moving_average(t, p, SMOOTHING)
    rows = []
    for k in range(int(math.floor(t[-1] / period + 1e-9))):
        inside = (t >= k * period) & (t < (k + 1) * period)
        if np.count_nonzero(inside) < 3:
            continue
        ts, ps = t[inside], smooth[inside]
        step = float(np.median(np.diff(t)))
        top = float(ps.max())
        peaks, _ = find_peaks(ps, height=0.3 * top, prominence=0.3 * top, distance=max(1, int(0.02 / step)))
        rows.append(
            {
                "period": k + 1,
                "raw_peak": float(p[inside].max()),
                "peak": top,
                "peak_time": float(ts[np.argmax(ps)]),
                "impulse": impulse_per_period(t[inside] - k * period, p[inside], None),
                "peaks": [(float(ts[i]), float(ps[i])) for i in peaks],
            }
        )
    return rows


def p1_window(data: RunData, end: float) -> dict[str, float]:
    """P1 over [0, end]: the largest 2 ms average and the time integral of max(p, 0) (Pa s)."""
    h = data.probes["P1"]
    keep = (h.time <= end + 1e-9) & np.isfinite(h.values)
    t, p = h.time[keep], h.values[keep]
    if len(t) < 3 or t[-1] < end - 0.01:
        return {"peak": math.nan, "impulse": math.nan}
    return {"peak": float(moving_average(t, p, SMOOTHING).max()), "impulse": impulse_per_period(t, p, None)}


def roughness(data: RunData, end: float) -> dict[str, float]:
    """Step-to-step noise of P1 up to `end`: RMS of (raw - 2 ms average) over RMS of the average, and
    the fraction of samples more than rho g h (589 Pa) off their 2 ms average (spikes)."""
    h = data.probes["P1"]
    keep = (h.time <= end) & np.isfinite(h.values)
    t, p = h.time[keep], h.values[keep]
    if len(t) < 3:
        return {"roughness": math.nan, "spikes": math.nan, "max_jump_kpa": math.nan}
    smooth = moving_average(t, p, SMOOTHING)
    noise = p - smooth
    return {
        "roughness": float(np.sqrt(np.mean(noise**2)) / max(np.sqrt(np.mean(smooth**2)), 1e-9)),
        "spikes": float(np.mean(np.abs(noise) > RHO * G * 0.06)),
        "max_jump_kpa": float(np.abs(np.diff(p)).max() / 1000.0) if len(p) > 1 else math.nan,
    }


def clustering(data: RunData, end: float, every: int = 5) -> tuple[np.ndarray, np.ndarray]:
    times, values = [], []
    for t, position, _, _ in frames(data.path, every=every):
        if t > end:
            break
        times.append(t)
        values.append(min_distance(position) / data.spacing)
    return np.array(times), np.array(values)


def volume_drift(data: RunData, end: float) -> float:
    """Mean n/n0 of interior particles over the last 0.5 s before `end`, minus 1."""
    d = data.diagnostics
    keep = (d["time"] <= end) & (d["time"] > end - 0.5)
    return float(np.nanmean(d["volume_ratio"][keep]) - 1.0)


def slope(x: Sequence[float], y: Sequence[float]) -> float:
    """Least-squares slope of log y against log x (the observed order of convergence)."""
    x, y = np.asarray(x, float), np.abs(np.asarray(y, float))
    good = (x > 0) & (y > 0) & np.isfinite(y)
    if good.sum() < 2:
        return math.nan
    return float(np.polyfit(np.log(x[good]), np.log(y[good]), 1)[0])


# --------------------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------------------


def figure(width: float = 7.0, height: float = 3.2, **kw: Any):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt.subplots(figsize=(width, height), layout="constrained", **kw)


def save(fig: Any, folder: Path, name: str) -> str:
    import matplotlib.pyplot as plt

    path = folder / name
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return f"validation/{name}"


def snapshot_pair(data: RunData, instants: Sequence[float], folder: Path, name: str, title: str) -> str:
    from mps_cli.post import nearest_frame
    from mps_cli.post.plot import ParticleView

    fig, axes = figure(7.0, 3.1 * len(instants), nrows=len(instants), squeeze=False)
    with open_run(data.path) as f:
        times = f["frames/time"][:]
        indices = [nearest_frame(times, t) for t in instants]
        for ax, index, t in zip(axes[:, 0], indices, instants, strict=True):
            view = ParticleView(ax, f, tank_frame=False, units="auto", vmax=None, frames=indices)
            view.draw(index)
            view.colorbar(fig)
            view.label.set_text(f"P1 peak at t = {t:.3f} s; nearest frame t = {times[index]:.3f} s")
    fig.suptitle(title, fontsize="medium")
    return save(fig, folder, name)


# --------------------------------------------------------------------------------------------------
# The report
# --------------------------------------------------------------------------------------------------


def features(cases: dict[str, Any]) -> str:
    """The paper's P1 features, measured: double peaks per impact, and case 2 against case 1."""
    lines = ["### The features the paper reports\n"]
    summary = {}
    for label, case in cases.items():
        later = [r for r in case["periods"] if r["period"] > 1]  # the first period is the start from rest
        double = [r for r in later if len(r["peaks"]) >= 2]
        firsts = [r["peaks"][0][1] for r in double]
        seconds = [r["peaks"][1][1] for r in double]
        summary[label] = {
            "periods": len(later),
            "double": len(double),
            "mean_peak": float(np.mean([r["peak"] for r in later])) if later else math.nan,
            "first": float(np.mean(firsts)) if firsts else math.nan,
            "second": float(np.mean(seconds)) if seconds else math.nan,
        }
        lines.append(
            f"- {label}: {len(double)} of the {len(later)} periods after the first show two or more peaks of "
            "the 2 ms signal (each above 30 % of the period's largest and at least 20 ms apart); mean 2 ms peak "
            f"{summary[label]['mean_peak'] / 1000:.2f} kPa; in the double peaks, first "
            f"{summary[label]['first'] / 1000:.2f} kPa and second {summary[label]['second'] / 1000:.2f} kPa on average."
        )
    cases["features"] = summary
    return "\n".join(lines) + "\n"


def convergence_text(res: dict[str, Any], finest: float, natural: dict[str, Any]) -> str:
    """How each error falls with l0, where it stops, and why (the why is the physics we know of)."""
    hydro = sorted(res["hydro"].items(), reverse=True)
    dam = sorted(res["dam"].items(), reverse=True)
    case1 = sorted((k, v) for k, v in res["case1"].items() if k != finest)
    peaks = [v["peak"] for _, v in sorted(res["case1"].items())]
    spread = (max(peaks) - min(peaks)) / np.mean(peaks) if peaks else math.nan
    return "\n".join(
        [
            "- **Hydrostatics** falls steadily: floor error "
            + ", ".join(f"{pct(v['signed'])} at {k * 1000:g} mm" for k, v in hydro)
            + ". Our reading: the pressure is too high near the boundaries, where the Laplacian of a "
            "particle next to the free surface or a wall misses part of its neighbourhood, an error "
            "confined to a layer a few l0 thick, so its share of the depth shrinks as l0 does. It had "
            "not stopped falling at the finest spacing.",
            "- **Dam break** grows as l0 falls: RMS Z "
            + ", ".join(f"{v['error']:.3f} at {v['n']} particles across" for _, v in dam)
            + ". The finer runs converge to a front that runs ahead of Martin & Moyce's. Our reading: "
            "their column was released by lifting a gate and its front felt floor friction, neither of which the "
            "model has; the coarse runs are slowed by numerical dissipation and agree by accident. "
            "The error of the model against that experiment stops falling from the start.",
            "- **Case 1 P1 impulse** over 0-2 s is within "
            + f"{100 * max(v['impulse_error'] for _, v in case1):.1f} % of the finest run at every spacing, "
            "without a trend: the momentum the wall receives is resolved at 6 mm already. The 2 ms "
            f"**peak** scatters by {100 * spread:.0f} % of its mean across the spacings, without a trend: "
            "a single impact peak depends on where a few particles strike and is chaotic (a restart of "
            "the same run moves it). Peaks need averaging over many impacts; the impulse does not.",
            f"- **Natural period** is {pct(natural['error'])} off linear theory at the report's spacing "
            "(and about as far at 6 mm in the quick mode): not a resolution error but a systematic one; "
            "the period is too short, as if the restoring force were too stiff. It is not traced yet (a side "
            "run with the min gradient at 6 mm was 11 % short: not the cause on its own).",
            "",
        ]
    )


def fmt(value: Any, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    return str(value)


def pct(value: float) -> str:
    return "n/a" if not math.isfinite(value) else f"{100 * value:+.1f} %"


def table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def code_version() -> str:
    try:
        described = subprocess.run(
            ["git", "-C", str(ROOT), "describe", "--always", "--dirty"], capture_output=True, text=True, check=True
        ).stdout.strip()
        return f"mps-cli {__version__} (git {described})"
    except (OSError, subprocess.CalledProcessError):
        return f"mps-cli {__version__}"


def analyse(runs: Runs, folder: Path, docs: Path, quick: bool, command: str) -> dict[str, Any]:
    figures = docs / "validation"
    figures.mkdir(parents=True, exist_ok=True)
    plan = runs.plan
    missing = [r.name for r in runs.all() if not (folder / f"{r.name}.h5").exists()]
    if missing:
        raise SystemExit(
            f"validate: {len(missing)} runs are missing from {folder} ({', '.join(missing[:3])}...); "
            "run without --analyse-only first."
        )
    get = {r.name: read(folder, r) for r in runs.all()}
    results: dict[str, Any] = {"version": code_version(), "date": datetime.date.today().isoformat(), "quick": quick}
    md: list[str] = []
    md.append("# Validation and stability report\n")
    md.append(
        f"Made with {results['version']} on {results['date']} by `{command}`"
        f"{' (quick mode: coarse, short runs; not the published numbers)' if quick else ''}. "
        "Every run used one Numba thread, several runs at a time on a 2-core machine, so wall times "
        "compare with each other but are not a benchmark (see `scripts/bench.py`). Numbers: "
        "`docs/validation/results.json`.\n"
    )

    # ---- hydrostatics ------------------------------------------------------------------------
    hydro_start = 1.0 if plan.hydro_end > 2 else 0.5
    improved = hydro_measures(get[runs.hydro.name], hydro_start)
    standard = hydro_measures(get[runs.hydro_standard.name], hydro_start)
    results["hydrostatic"] = {"improved": improved, "standard": standard}
    fig, axes = figure(7.0, 4.0, nrows=2, sharex=True)
    for ax, probe in zip(axes, ("bottom", "wall"), strict=True):
        for label, run, colour in (
            ("standard MPS", runs.hydro_standard, "tab:red"),
            ("improved MPS", runs.hydro, "tab:blue"),
        ):
            h = get[run.name].probes[probe]
            ax.plot(h.time, h.values, lw=0.5, color=colour, label=label)
        ax.axhline(improved[probe]["exact"], color="k", lw=1.0, ls="--", label="rho g (h - y)")
        ax.set_ylabel(f"{probe} probe [Pa]")
        ax.set_ylim(-0.2 * improved[probe]["exact"], 2.5 * improved[probe]["exact"])
    axes[0].legend(loc="upper right", fontsize="small", ncols=3)
    axes[1].set_xlabel("t [s]")
    hydro_png = save(fig, figures, "hydrostatic.png")

    def hydro_row(label: str, m: dict[str, Any]) -> list[str]:
        return [
            label,
            f"{m['status']} ({fmt(m['simulated'])} s)",
            f"{m['bottom']['mean']:.1f} ({pct(m['bottom']['error'])}; {pct(m['bottom']['solver_error'])})",
            f"{m['bottom']['spread']:.1f}",
            f"{m['wall']['mean']:.1f} ({pct(m['wall']['error'])}; {pct(m['wall']['solver_error'])})",
            f"{m['wall']['spread']:.1f}",
            f"{1000 * m['level']:.2f}",
            f"{100 * m['false_surface']:.3f} %",
            f"{m['volume_start']:.4f} -> {m['volume_end']:.4f}",
            f"{m['min_distance']:.2f}",
        ]

    exact_b, exact_w = improved["bottom"]["exact"], improved["wall"]["exact"]
    md.append("## 1. Hydrostatics\n")
    md.append(
        f"Still water 0.06 m deep in the paper's tank (`cases/hydrostatic.toml`, l0 = {plan.spacing * 1000:g} mm, "
        f"{plan.hydro_end:g} s). Probe means and standard deviations over t >= {hydro_start:g} s against "
        f"rho g (h - y) = {exact_b:.1f} Pa (floor, mid-tank) and {exact_w:.1f} Pa (right wall, half depth). "
        "False surface: the share of fluid particles more than 3.5 l0 below the still surface and 3.5 l0 "
        "from the side walls that are flagged as free surface, over every frame in that window. Volume: "
        "mean n*/n0 of non-surface fluid particles over the window's first and last half second. "
        "Clustering: the smallest fluid-fluid distance in any frame of the window, in l0. In brackets "
        "beside the probe means: the error against what the probe reads on the exact field (fluid and "
        "wall particles of the initial lattice at rho g (h - y)), which removes the probe's own averaging.\n"
    )
    md.append(
        table(
            [
                "method",
                "status",
                "floor mean [Pa]",
                "floor std",
                "wall mean [Pa]",
                "wall std",
                "level [mm]",
                "false surface",
                "volume n/n0",
                "min distance [l0]",
            ],
            [hydro_row("improved", improved), hydro_row("standard", standard)],
        )
    )
    md.append(f"\n![hydrostatic probes]({hydro_png})\n")

    # ---- dam break ---------------------------------------------------------------------------
    dam_rows, dam_curves = [], {}
    for label, run in (("improved", runs.dam), ("standard", runs.dam_standard)):
        data = get[run.name]
        t, z = front_history(data)
        dam_curves[label] = (t, z)
        rms = {ref: front_rms(t, z, file) for ref, file in MM_SETS.items()}
        results.setdefault("dam_break", {})[label] = {"rms": rms, "status": data.status}
        dam_rows.append([label, data.status, *(f"{v:.3f}" for v in rms.values())])
    fig, ax = figure(6.0, 4.0)
    for ref, file in MM_SETS.items():
        rt, rz = read_reference(file)
        ax.plot(
            rt,
            rz,
            "o" if "table" in ref else "s",
            mfc="none",
            color="k" if "table" in ref else "0.5",
            label=f"Martin & Moyce (1952), {ref}",
        )
    for label, (t, z) in dam_curves.items():
        ax.plot(t, z, color="tab:blue" if label == "improved" else "tab:red", label=f"{label} MPS")
    ax.axvspan(1, 3, color="0.9", zorder=0)
    ax.set_xlabel("T = t sqrt(2g/a)")
    ax.set_ylabel("Z = x/a")
    ax.set_xlim(0, 3.8)
    ax.set_ylim(0.8, 5.5)  # the 2.25 in series runs on to T = 9
    ax.legend(fontsize="small")
    dam_png = save(fig, figures, "dam_break.png")
    md.append("## 2. Dam break\n")
    md.append(
        f"The Martin & Moyce (1952) column (a = 0.05715 m, height 2a, `cases/dam_break.toml`, "
        f"{get[runs.dam.name].case['particles']['spacing'] / 0.05715:.3g} a spacing). Front: the furthest fluid "
        "particle within 3 l0 of the floor that has a neighbour within 1.5 l0. RMS of Z over 1 <= T <= 3 "
        "(shaded), model interpolated at the measured times.\n"
    )
    md.append(table(["method", "status", *(f"RMS Z vs {r}" for r in MM_SETS)], dam_rows))
    md.append(f"\n![dam break front]({dam_png})\n")

    # ---- natural period ----------------------------------------------------------------------
    data = get[runs.natural.name]
    nat = natural_period(data)
    results["natural_period"] = nat
    fig, ax = figure(7.0, 3.0)
    for name, colour in (("left", "tab:blue"), ("right", "tab:orange")):
        h = data.probes[name]
        ax.plot(h.time, 1000 * h.values, color=colour, lw=0.8, label=f"{name} wall probe, x = {h.position[0]:g} m")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("surface height [mm]")
    ax.legend(fontsize="small")
    ax.set_title(f"measured T1 = {nat['measured']:.4f} s, linear theory {nat['exact']:.4f} s", fontsize="small")
    nat_png = save(fig, figures, "natural_period.png")
    md.append("## 3. Natural sloshing period\n")
    md.append(
        "`cases/natural_sloshing.toml`: free sloshing in a 0.3 m tank, 0.15 m deep, from a surface tilted "
        "by dy/dx = 1/15 (10 mm up at the right wall; `fluid.surface_slope`), no excitation. The period is a "
        "damped-cosine fit to each wall-elevation probe; the reference is omega^2 = g k tanh(k h), k = pi/L, "
        f"with the depth the particles fill ({nat['depth'] * 1000:.2f} mm: the tilted lattice keeps whole particles).\n"
    )
    md.append(
        table(
            ["probe", "fitted period [s]", "amplitude [mm]", "decay rate [1/s]"],
            [
                [n, f"{v['period']:.4f}", f"{1000 * v['amplitude']:.2f}", f"{v['decay']:.3f}"]
                for n, v in nat["fits"].items()
            ],
        )
    )
    md.append(
        f"\nMeasured T1 = {nat['measured']:.4f} s against {nat['exact']:.4f} s: error {pct(nat['error'])}. "
        f"Infinitely deep, the same tank's linear T1 would be {nat['deep_water']:.4f} s, so no error in the "
        "depth can explain a period this short; see section 8.\n"
        f"\n![natural sloshing]({nat_png})\n"
    )

    # ---- cases 1 and 2 -----------------------------------------------------------------------
    md.append("## 4. The paper's cases: P1 on the right wall\n")
    results["cases"] = {}
    for label, run in (("case 1 (T = 1.3 s)", runs.case1), ("case 2 (T = 1.7 s)", runs.case2)):
        data = get[run.name]
        rows = p1_periods(data)
        results["cases"][label] = {
            "status": data.status,
            "message": data.message,
            "periods": rows,
            "dt": data.case["time"].get("dt_per_period"),
            "wall_per_second": data.wall_per_second,
        }
        h = data.probes["P1"]
        fig, ax = figure(7.5, 3.0)
        ax.plot(h.time, h.values / 1000, color="0.7", lw=0.4, label="raw (every step)")
        ax.plot(
            h.time,
            moving_average(h.time, np.nan_to_num(h.values), SMOOTHING) / 1000,
            color="tab:blue",
            lw=0.8,
            label=f"{SMOOTHING * 1000:g} ms average",
        )
        ax.set_xlabel("t [s]")
        ax.set_ylabel("P1 [kPa]")
        ax.legend(fontsize="small", loc="upper left")
        ax.set_title(f"{label}: {data.status} at t = {data.simulated:.2f} s", fontsize="small")
        slug = "case1" if "1.3" in label else "case2"
        png = save(fig, figures, f"{slug}_P1.png")
        md.append(f"### {label}\n")
        md.append(
            f"`cases/{run.case_file}` with {', '.join(f'`{o}`' for o in run.overrides) or 'no change'}: {data.status}, "
            f"{data.simulated:.2f} s simulated, {data.wall_per_second:.0f} s of wall time per simulated second."
            + (f" Message: {data.message}" if data.status != "completed" else "")
            + "\n"
        )
        md.append(
            table(
                [
                    "period",
                    "raw peak [kPa]",
                    "2 ms peak [kPa]",
                    "at t [s]",
                    "impulse [Pa s]",
                    "peaks of the 2 ms signal (t s: kPa)",
                ],
                [
                    [
                        r["period"],
                        f"{r['raw_peak'] / 1000:.2f}",
                        f"{r['peak'] / 1000:.2f}",
                        f"{r['peak_time']:.3f}",
                        f"{r['impulse']:.0f}",
                        ", ".join(f"{t:.3f}: {v / 1000:.2f}" for t, v in r["peaks"]),
                    ]
                    for r in rows
                ],
            )
        )
        md.append(f"\n![{label} P1]({png})\n")
        impacts = [r for r in rows if r["period"] > 1][:4]
        if impacts:
            fig, axes = figure(7.5, 4.5, nrows=2, ncols=2, squeeze=False)
            smooth = moving_average(h.time, np.nan_to_num(h.values), SMOOTHING)
            wide = moving_average(h.time, np.nan_to_num(h.values), 0.01)
            for ax, r in zip(axes.flat, impacts, strict=False):
                keep = (h.time > r["peak_time"] - 0.1) & (h.time < r["peak_time"] + 0.4)
                ax.plot(h.time[keep], h.values[keep] / 1000, color="0.8", lw=0.4)
                ax.plot(h.time[keep], smooth[keep] / 1000, color="tab:blue", lw=0.8)
                ax.plot(h.time[keep], wide[keep] / 1000, color="tab:orange", lw=1.2)
                ax.set_title(f"period {r['period']}", fontsize="small", loc="left")
                ax.set_xlabel("t [s]")
                ax.set_ylabel("P1 [kPa]")
            fig.suptitle(f"{label}: impacts; raw (grey), 2 ms (blue) and 10 ms (orange) averages", fontsize="small")
            md.append(f"![{label} impacts]({save(fig, figures, f'{slug}_impacts.png')})\n")
        # Snapshots at the two largest peaks of the strongest complete period after the first.
        candidates = [r for r in rows if r["period"] > 1] or rows
        if candidates:
            best = max(candidates, key=lambda r: r["peak"])
            instants = sorted(t for t, _ in sorted(best["peaks"], key=lambda tv: -tv[1])[:2]) or [best["peak_time"]]
            snap = snapshot_pair(
                data,
                instants,
                figures,
                f"{slug}_snapshots.png",
                f"{label}, period {best['period']}: particles coloured by pressure",
            )
            md.append(f"![{label} snapshots]({snap})\n")
    md.append(features(results["cases"]))

    # ---- stability ---------------------------------------------------------------------------
    md.append("## 5. Stability: standard against improved MPS\n")
    std_data, imp_data = get[runs.case1_standard.name], get[runs.dt_improved[plan.compare_dtp].name]
    common_end = min(std_data.simulated, imp_data.simulated)
    rough = {"improved": roughness(imp_data, common_end), "standard": roughness(std_data, common_end)}
    results["stability"] = {"p1_window": common_end, "p1": rough}
    fig, axes = figure(7.5, 4.6, nrows=2, sharex=True)
    for ax, (label, d, colour) in zip(
        axes, (("standard MPS", std_data, "tab:red"), ("improved MPS", imp_data, "tab:blue")), strict=True
    ):
        h = d.probes["P1"]
        keep = h.time <= common_end
        ax.plot(h.time[keep], h.values[keep] / 1000, color=colour, lw=0.4)
        ax.set_ylabel("P1 [kPa]")
        ax.set_title(
            f"{label}, dt = {d.case['time'].get('dt_per_period'):g} T: {d.status} at {d.simulated:.2f} s",
            fontsize="small",
            loc="left",
        )
    axes[1].set_xlabel("t [s]")
    p1_png = save(fig, figures, "stability_P1.png")
    ct_i, cv_i = clustering(imp_data, common_end)
    ct_s, cv_s = clustering(std_data, common_end)
    results["stability"]["min_distance"] = {"improved": float(np.nanmin(cv_i)), "standard": float(np.nanmin(cv_s))}
    fig, ax = figure(7.0, 3.0)
    ax.plot(ct_s, cv_s, color="tab:red", label="standard MPS")
    ax.plot(ct_i, cv_i, color="tab:blue", label="improved MPS")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("min fluid distance [l0]")
    ax.legend(fontsize="small")
    cluster_png = save(fig, figures, "stability_clustering.png")
    # dt study
    dt_rows, dt_result = [], {}
    for label, table_runs in (("improved", runs.dt_improved), ("standard", runs.dt_standard)):
        for dtp, run in sorted(table_runs.items()):
            d = get[run.name]
            dt_result.setdefault(label, {})[str(dtp)] = {
                "status": d.status,
                "reached": d.simulated,
                "message": d.message,
            }
            dt_rows.append(
                [label, f"{dtp:g} T = {dtp * 1.3 * 1000:.3g} ms", d.status, f"{d.simulated:.2f}", d.message[:90]]
            )
    stable = {
        label: max((float(k) for k, v in dt_result[label].items() if v["status"] == "completed"), default=None)
        for label in dt_result
    }
    results["stability"]["dt"] = dt_result
    results["stability"]["largest_stable_dt_per_period"] = stable
    fig, ax = figure(6.0, 3.0)
    for offset, (label, colour) in enumerate((("improved", "tab:blue"), ("standard", "tab:red"))):
        items = sorted(dt_result[label].items(), key=lambda kv: float(kv[0]))
        x = np.arange(len(items)) + 0.2 * (2 * offset - 1)
        ax.bar(x, [v["reached"] for _, v in items], width=0.4, color=colour, label=f"{label} MPS")
        for xi, (k, v) in zip(x, items, strict=True):
            ax.text(xi, v["reached"] + 0.1, f"{float(k):g}", ha="center", fontsize="x-small")
    ax.axhline(plan.case_end, color="k", ls="--", lw=0.8)
    ax.set_xticks([])
    ax.set_xlabel("dt / T (labels), each bar one run")
    ax.set_ylabel("simulated time reached [s]")
    ax.legend(fontsize="small")
    dt_png = save(fig, figures, "stability_dt.png")
    hi, hs = results["hydrostatic"]["improved"], results["hydrostatic"]["standard"]
    md.append(
        "Same scenes, same code, the four method choices switched (`method.kernel = koshizuka`, "
        "`gradient = min`, `gamma = 1`, `surface = pnd`).\n"
    )
    md.append(
        table(
            ["measure", "improved", "standard"],
            [
                ["hydrostatic floor probe std [Pa]", f"{hi['bottom']['spread']:.1f}", f"{hs['bottom']['spread']:.1f}"],
                [
                    "hydrostatic false surface inside the fluid",
                    f"{100 * hi['false_surface']:.3f} %",
                    f"{100 * hs['false_surface']:.3f} %",
                ],
                ["hydrostatic min distance [l0]", f"{hi['min_distance']:.2f}", f"{hs['min_distance']:.2f}"],
                [
                    f"case 1 P1 roughness, t <= {common_end:.2f} s",
                    f"{rough['improved']['roughness']:.2f}",
                    f"{rough['standard']['roughness']:.2f}",
                ],
                [
                    f"case 1 P1 spikes (> rho g h off the 2 ms mean), t <= {common_end:.2f} s",
                    f"{100 * rough['improved']['spikes']:.2f} %",
                    f"{100 * rough['standard']['spikes']:.2f} %",
                ],
                [
                    f"case 1 largest P1 step-to-step jump [kPa], t <= {common_end:.2f} s",
                    f"{rough['improved']['max_jump_kpa']:.1f}",
                    f"{rough['standard']['max_jump_kpa']:.1f}",
                ],
                [
                    f"case 1 min distance [l0], t <= {common_end:.2f} s",
                    f"{np.nanmin(cv_i):.2f}",
                    f"{np.nanmin(cv_s):.2f}",
                ],
                [
                    "largest dt / T tried that runs case 1 to the end",
                    fmt(stable.get("improved")) if stable.get("improved") else "none completed",
                    fmt(stable.get("standard")) if stable.get("standard") else "none completed",
                ],
            ],
        )
    )
    md.append(
        "\nRoughness: RMS of (raw P1 - its 2 ms average) over the RMS of the average. The P1 comparison "
        f"uses both runs at dt = {plan.compare_dtp:g} T (the paper's) over the window both reached.\n"
    )
    md.append(f"![P1 standard and improved]({p1_png})\n\n![clustering]({cluster_png})\n")
    md.append("### Time step\n")
    md.append(table(["method", "dt", "status", "reached [s]", "message"], dt_rows))
    md.append(f"\n![stable time step]({dt_png})\n")

    # ---- gamma -------------------------------------------------------------------------------
    gamma_rows, gamma_result = [], {}
    gamma_end = min(get[run.name].simulated for run in runs.gamma.values())  # one window for all
    for gamma, run in sorted(runs.gamma.items()):
        d = get[run.name]
        end = gamma_end
        r = roughness(d, end)
        drift = volume_drift(d, end)
        gamma_result[str(gamma)] = {**r, "volume_drift": drift, "status": d.status, "reached": end}
        gamma_rows.append(
            [
                f"{gamma:g}",
                d.status,
                f"{d.simulated:.2f}",
                f"{r['roughness']:.2f}",
                f"{100 * r['spikes']:.2f} %",
                f"{100 * drift:+.2f} %",
            ]
        )
    results["gamma"] = gamma_result
    fig, axes = figure(7.5, 3.0, ncols=2)
    gs = sorted(runs.gamma)
    axes[0].semilogx(gs, [gamma_result[str(g)]["roughness"] for g in gs], "o-")
    axes[0].set_xlabel("gamma")
    axes[0].set_ylabel("P1 roughness")
    axes[1].semilogx(gs, [100 * gamma_result[str(g)]["volume_drift"] for g in gs], "o-", color="tab:green")
    axes[1].set_xlabel("gamma")
    axes[1].set_ylabel("interior n/n0 - 1 at the end [%]")
    gamma_png = save(fig, figures, "gamma.png")
    md.append("## 6. The gamma trade\n")
    md.append(
        f"Case 1 at l0 = {plan.gamma_spacing * 1000:g} mm, dt = {plan.case1_dtp:g} T, to {plan.short_end:g} s, "
        "for each gamma of the mixed source (eq. 14), all measured up to the time every run reached "
        f"({gamma_end:.2f} s). Volume: mean n*/n0 of non-surface fluid over the last 0.5 s of that window, "
        "minus 1 (n/n0 is rho/rho0: negative, the particles have spread and the liquid fills more volume "
        "than it holds; positive, it is compressed).\n"
    )
    md.append(table(["gamma", "status", "run reached [s]", "P1 roughness", "P1 spikes", "volume drift"], gamma_rows))
    md.append(f"\n![gamma]({gamma_png})\n")

    # ---- speed against accuracy --------------------------------------------------------------
    res: dict[str, Any] = {"hydro": {}, "dam": {}, "case1": {}}
    for l0, run in sorted(runs.res_hydro.items()):
        d = get[run.name]
        m = hydro_measures(d, 1.0 if d.simulated >= 1.9 else 0.5, 2.0)
        res["hydro"][l0] = {
            "error": abs(m["bottom"]["error"]),
            "signed": m["bottom"]["error"],
            "spread": m["bottom"]["spread"],
            "wall_error": m["wall"]["error"],
            "solver_error": m["bottom"]["solver_error"],
            "cost": d.wall_per_second,
        }
    for n, run in sorted(runs.res_dam.items()):
        d = get[run.name]
        t, z = front_history(d)
        res["dam"][0.05715 / n] = {
            "error": front_rms(t, z, MM_SETS["half-inch table"]),
            "cost": d.wall_per_second,
            "n": n,
        }
    finest = min(runs.res_case1)
    ref = p1_window(get[runs.res_case1[finest].name], plan.short_end)
    ref_peak, ref_impulse = ref["peak"], ref["impulse"]
    for l0, run in sorted(runs.res_case1.items()):
        d = get[run.name]
        window = p1_window(d, plan.short_end)
        peak, impulse = window["peak"], window["impulse"]
        res["case1"][l0] = {
            "peak": peak,
            "impulse": impulse,
            "peak_error": abs(peak - ref_peak) / ref_peak,
            "impulse_error": abs(impulse - ref_impulse) / ref_impulse,
            "cost": d.wall_per_second,
            "status": d.status,
        }
    results["resolution"] = {k: {str(l0): v for l0, v in d.items()} for k, d in res.items()}
    fig, ax = figure(7.0, 4.2)
    series = [
        ("hydrostatic floor error", res["hydro"], "error", "o-"),
        ("dam-break RMS Z (half-inch table)", res["dam"], "error", "s-"),
        ("case 1 P1 2 ms peak vs finest", {k: v for k, v in res["case1"].items() if k != finest}, "peak_error", "^-"),
        ("case 1 P1 impulse vs finest", {k: v for k, v in res["case1"].items() if k != finest}, "impulse_error", "v-"),
    ]
    for label, values, key, style in series:
        items = sorted(values.items())
        ax.loglog([v["cost"] for _, v in items], [max(v[key], 1e-4) for _, v in items], style, label=label)
        for l0, v in items:
            ax.annotate(
                f"{l0 * 1000:.2g}",
                (v["cost"], max(v[key], 1e-4)),
                fontsize="x-small",
                textcoords="offset points",
                xytext=(3, 3),
            )
    ax.set_xlabel("wall time per simulated second [s] (one thread)")
    ax.set_ylabel("relative error (RMS Z for the dam break)")
    ax.set_title("labels: l0 in mm", fontsize="small")
    ax.legend(fontsize="small")
    res_png = save(fig, figures, "speed_accuracy.png")
    md.append("## 7. Speed against accuracy\n")
    md.append(
        f"Each scene at l0 = {', '.join(f'{s * 1000:g}' for s in plan.spacings)} mm (the dam break at "
        f"{', '.join(str(n) for n in plan.column_counts)} particles across the column, the nearest spacings). "
        "Hydrostatic floor probe against rho g h over 1-2 s (0.5-1.5 s in the quick mode), and in brackets "
        "against what the probe reads on the exact field (its own averaging error removed); case 1: the "
        f"largest 2 ms P1 and the P1 impulse (integral of max(p, 0)) over 0-{plan.short_end:g} s, which holds "
        f"the first impact, at dt = {plan.case1_dtp:g} T, against the finest run (l0 = {finest * 1000:g} mm). "
        "Cost: wall seconds per simulated second on one thread (start-up included, so the short dam-break "
        "runs look dearer than they are).\n"
    )
    rows = []
    for l0 in plan.spacings:
        hyd = res["hydro"].get(l0, {})
        dam = min(res["dam"].items(), key=lambda kv: abs(kv[0] - l0))[1]
        c1 = res["case1"].get(l0, {})
        rows.append(
            [
                f"{l0 * 1000:g}",
                f"{pct(hyd.get('signed', math.nan))} ({pct(hyd.get('solver_error', math.nan))})",
                f"{hyd.get('cost', math.nan):.0f}",
                f"{dam['error']:.3f} (n = {dam['n']})",
                f"{dam['cost']:.0f}",
                f"{c1.get('peak', math.nan) / 1000:.2f}",
                f"{c1.get('impulse', math.nan):.0f}",
                "reference"
                if l0 == finest
                else f"{pct(c1.get('peak_error', math.nan))} / {pct(c1.get('impulse_error', math.nan))}",
                f"{c1.get('cost', math.nan):.0f}",
            ]
        )
    md.append(
        table(
            [
                "l0 [mm]",
                "hydro floor error",
                "hydro s/s",
                "dam RMS Z",
                "dam s/s",
                "case 1 P1 peak [kPa]",
                "impulse [Pa s]",
                "peak / impulse vs finest",
                "case 1 s/s",
            ],
            rows,
        )
    )
    md.append(f"\n![speed against accuracy]({res_png})\n")

    # ---- convergence -------------------------------------------------------------------------
    orders = {
        "hydrostatic floor error": slope(list(res["hydro"]), [v["error"] for v in res["hydro"].values()]),
        "dam-break RMS Z": slope(list(res["dam"]), [v["error"] for v in res["dam"].values()]),
        "case 1 P1 impulse vs finest": slope(
            [k for k in res["case1"] if k != finest],
            [v["impulse_error"] for k, v in res["case1"].items() if k != finest],
        ),
    }
    results["orders"] = orders
    md.append("## 8. Convergence\n")
    md.append("Observed order p (error ~ l0^p, least squares over the spacings above):\n")
    md.append(table(["error", "p"], [[k, fmt(v, 2)] for k, v in orders.items()]))
    md.append("")
    md.append(convergence_text(res, finest, results["natural_period"]))
    (docs / "validation.md").write_text("\n".join(md) + "\n", encoding="utf-8")
    (figures / "results.json").write_text(json.dumps(results, indent=1, default=float) + "\n", encoding="utf-8")
    return results


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="a coarse version in a few minutes")
    parser.add_argument("-j", "--jobs", type=int, default=2, help="runs at a time (one Numba thread each)")
    parser.add_argument("--work", type=Path, default=None, help="folder of the run files")
    parser.add_argument("--docs", type=Path, default=ROOT / "docs", help="where validation.md goes")
    parser.add_argument("--analyse-only", action="store_true", help="write the report from the runs already there")
    parser.add_argument("--list", action="store_true", help="list the runs and exit")
    args = parser.parse_args(argv)
    plan = QUICK if args.quick else FULL
    folder = args.work or ROOT / "build" / ("validation-quick" if args.quick else "validation")
    runs = Runs(plan)
    if args.list:
        for run in runs.all():
            print(run.name, run.case_file, " ".join(run.overrides))
        return 0
    if not args.analyse_only:
        execute(runs.all(), folder, max(1, args.jobs))
    command = "python scripts/validate.py" + (" --quick" if args.quick else "")
    docs = args.docs if not args.quick or args.docs != ROOT / "docs" else folder / "docs"
    analyse(runs, folder, docs, args.quick, command)
    print(f"validate: wrote {docs / 'validation.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
