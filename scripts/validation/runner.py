"""The shared machinery of the validation studies: plans, runs, running and resuming, reading,
figures and tables, and the `Study` base every study module implements.

Every run is one HDF5 file in the work folder, named from what it varies
(`{scene}_{preset}_{mm}_{step}_t{end:g}`). A run whose file is there, finished (completed or
diverged: divergence is a result here) and holds the same resolved case is not run again.
"""

from __future__ import annotations

import math
import subprocess
import sys
import time
import tomllib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from mps_cli import __version__  # noqa: E402
from mps_cli.case import PRESETS as METHOD_PRESETS  # noqa: E402
from mps_cli.case import Case, apply_override, case_from_dict, case_to_toml  # noqa: E402
from mps_cli.post import read_probes  # noqa: E402
from mps_cli.store import StoreError, open_run  # noqa: E402

CASES = ROOT / "cases"
REFERENCE = ROOT / "reference"  # published measurements, copied with their sources (reference/README.md)
PRESETS = ("consistent", "zhang-wan-2012", "koshizuka-oka-1996")
PAPER = "zhang-wan-2012"  # the paper's method (cases/case1.toml and case2.toml use the default)
PAPER_GAMMA = float(METHOD_PRESETS[PAPER]["gamma"])  # runs at other values carry it in their names
COLOURS = {"consistent": "tab:green", "zhang-wan-2012": "tab:blue", "koshizuka-oka-1996": "tab:red"}
RHO, G = 1000.0, 9.81
SMOOTHING = 0.002  # s: the P1 average the tables quote beside the raw (single-step) peak
FINISHED = ("completed", "diverged")


# --------------------------------------------------------------------------------------------------
# What to run
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Plan:
    """The settings of one mode (full or quick)."""

    quick: bool
    spacing: float  # m, l0 of the main runs
    hydro_end: float  # s
    case_end: float  # s of the cases 1 and 2 (at least 5 periods in the full mode)
    short_end: float  # s of the resolution, gamma and dt runs of case 1
    case1_dtp: float  # dt per period of the gamma and resolution runs of case 1
    spacings: tuple[float, ...]  # l0 of the resolution study
    column_counts: tuple[int, ...]  # particles across the dam-break column, same study
    main_column: int
    gamma_spacing: float
    gammas: tuple[float, ...] = (0.001, 0.01, 0.05, 0.2, 1.0)
    dt_study: dict[str, tuple[float, ...]] = field(default_factory=dict)  # preset -> dt / T of case 1
    compare_dtp: float = 2e-4  # the paper's dt / T, where P1 and clustering of the presets are compared
    # natural period: l0 and the number of theory periods simulated
    natural_spacings: tuple[float, ...] = (0.003, 0.006)
    natural_periods: float = 5.0
    # still water 0.3 m deep
    still_spacing: float = 0.005
    still_end: float = 10.0
    still_dts: tuple[float, ...] = (0.001, 0.002)
    # stability map
    map_dts: tuple[float, ...] = (2e-4, 5e-4, 1e-3, 2e-3)  # 1e-4 s: every preset runs at 2e-4 s
    map_spacings: tuple[float, ...] = (0.003, 0.005)
    map_still_end: float = 0.5  # the still-water failure came after 65 steps
    map_case1_end: float = 2.0  # past the first splash at the ceiling (1.7 s), where case 1 failed


FULL = Plan(
    quick=False,
    spacing=0.003,
    hydro_end=5.0,
    case_end=8.0,
    short_end=2.0,
    case1_dtp=1e-4,
    spacings=(0.006, 0.004, 0.003, 0.002),
    column_counts=(10, 15, 20, 30),
    main_column=20,
    gamma_spacing=0.006,
    dt_study={
        "consistent": (4e-4, 2e-4),
        "zhang-wan-2012": (4e-4, 2e-4, 1e-4),
        "koshizuka-oka-1996": (4e-4, 2e-4, 1e-4),
    },
)
QUICK = Plan(
    quick=True,
    spacing=0.006,
    hydro_end=1.5,
    case_end=2.6,
    short_end=1.3,
    case1_dtp=2e-4,
    spacings=(0.012, 0.006),
    column_counts=(5, 10),
    main_column=10,
    gamma_spacing=0.012,
    gammas=(0.001, 0.01, 0.2, 1.0),
    dt_study={p: (4e-4, 2e-4) for p in PRESETS},
    natural_spacings=(0.006,),
    natural_periods=3.0,
    still_spacing=0.01,
    still_end=1.5,
    map_dts=(5e-4, 2e-3),
    map_spacings=(0.01,),
    map_still_end=0.3,
    map_case1_end=0.3,
)


def _without_time_step(text: str) -> dict[str, Any]:
    """The case file's raw dictionary without `time.dt` and `time.dt_per_period`."""
    raw = tomllib.loads(text)
    for key in ("dt", "dt_per_period"):
        raw.get("time", {}).pop(key, None)
    return raw


@dataclass(frozen=True)
class Run:
    """One run: a case file, `--set` overrides and, with `adaptive`, the file's own time step
    (`time.dt`, `time.dt_per_period`) removed first, so that the adaptive step or an override's
    `time.dt` applies."""

    name: str
    case_file: str
    overrides: tuple[str, ...]
    adaptive: bool = False

    def case(self) -> Case:
        text = (CASES / self.case_file).read_text(encoding="utf-8")
        raw = _without_time_step(text) if self.adaptive else tomllib.loads(text)
        for override in self.overrides:
            apply_override(raw, override)
        return case_from_dict(raw, base=CASES)  # a motion file is relative to the case file

    def describe(self) -> str:
        """`cases/x.toml` with the overrides, for the report."""
        parts = [f"`cases/{self.case_file}`"]
        if self.adaptive:
            parts.append("without its time step")
        parts += [f"`{o}`" for o in self.overrides]
        return ", ".join(parts)


def mm(l0: float) -> str:
    return f"{l0 * 1000:g}mm"


_mm = mm


def preset_override(preset: str) -> str:
    return f"method.preset='{preset}'"


def step_tag(dtp: float | None = None, dt: float | None = None) -> str:
    """`dtp{dtp:g}`, `dt{dt:g}` or `adaptive`."""
    if dtp is not None:
        return f"dtp{dtp:g}"
    if dt is not None:
        return f"dt{dt:g}"
    return "adaptive"


def make_run(
    scene: str,
    case_file: str,
    preset: str,
    l0: float,
    end: float,
    *,
    dtp: float | None = None,
    dt: float | None = None,
    extra: tuple[str, ...] = (),
    suffix: str = "",
    spacing_override: bool = True,
    preset_in_overrides: bool = True,
) -> Run:
    """A run named `{scene}_{preset}_{mm}_{step}_t{end:g}{suffix}`; without `dtp` or `dt` the case
    file's step is removed (adaptive), with `dt` too (so that `time.dt` does not meet a file's
    `dt_per_period`)."""
    overrides: tuple[str, ...] = (preset_override(preset),) if preset_in_overrides else ()
    if dtp is not None:
        overrides += (f"time.dt_per_period={dtp!r}",)
    if dt is not None:
        overrides += (f"time.dt={dt!r}",)
    if spacing_override:
        overrides += (f"particles.spacing={l0!r}",)
    overrides += (f"time.end={end!r}",) + extra
    name = f"{scene}_{preset}_{mm(l0)}_{step_tag(dtp, dt)}_t{end:g}{suffix}"
    return Run(name, case_file, overrides, adaptive=dtp is None)


# --------------------------------------------------------------------------------------------------
# Running
# --------------------------------------------------------------------------------------------------


def unique(runs: Sequence[Run]) -> list[Run]:
    """The runs deduplicated by name; two different runs under one name are an error."""
    found: dict[str, Run] = {}
    for run in runs:
        if found.setdefault(run.name, run) != run:
            raise SystemExit(f"validate: two different runs are named {run.name}: {found[run.name]} and {run}")
    return list(found.values())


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
    from mps_cli.post.sweep import Task, run_tasks

    folder.mkdir(parents=True, exist_ok=True)
    cases = {r.name: r.case() for r in runs}
    todo = [r for r in runs if needs_running(r, cases[r.name], folder / f"{r.name}.h5")]
    print(
        f"validate: {len(runs)} runs in {folder}, {len(runs) - len(todo)} reused, "
        f"{len(todo)} to run on {jobs} process(es)"
    )
    # On a pool, longest first, so that it does not end with one long run on an idle machine; one
    # at a time, shortest first, so that an interrupted report has as many finished runs as it can.
    todo.sort(key=lambda r: -estimated_cost(cases[r.name]) if jobs > 1 else estimated_cost(cases[r.name]))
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


def estimated_steps(case: Case) -> float:
    """Fixed step: end / dt. Adaptive: end / (force_factor sqrt(l0 / g)), the step the force limit
    allows at rest (the Courant limit only makes it smaller)."""
    if case.dt is not None:
        return case.time.end / case.dt
    return case.time.end / (case.time.force_factor * math.sqrt(case.particles.spacing / G))


def estimated_cost(case: Case) -> float:
    """Particle-steps: the wall time of a run is about proportional to it."""
    from mps_cli.geometry import initial_particles

    return initial_particles(case).count * estimated_steps(case)


# --------------------------------------------------------------------------------------------------
# Reading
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

    def outcome(self) -> str:
        """`completed` or `diverged at t = ... s`."""
        return "completed" if self.status == "completed" else f"{self.status} at t = {self.simulated:.3g} s"


def read(folder: Path, run: Run) -> RunData:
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


def frames(path: Path, start: float = 0.0, every: int = 1) -> Iterator[tuple[float, np.ndarray, Any, Any]]:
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
            yield (
                times[i],
                position[fluid],
                None if surface is None else surface[fluid],
                None if pressure is None else pressure[fluid],
            )


def last_frame_speed(path: Path) -> float:
    """The largest fluid speed in the last finite frame (m/s), from the stored velocities."""
    with open_run(path) as f:
        if "velocity" not in f["frames"]:
            return math.nan
        fluid = f["particles/kind"][:] == 0
        velocity = f["frames/velocity"]
        for i in range(velocity.shape[0] - 1, -1, -1):
            v = velocity[i].astype(float)[fluid]
            if np.isfinite(v).all():
                return float(np.sqrt((v**2).sum(axis=1)).max()) if len(v) else math.nan
    return math.nan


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


def slope(x: Sequence[float], y: Sequence[float]) -> float:
    """Least-squares slope of log y against log x (the observed order of convergence)."""
    x, y = np.asarray(x, float), np.abs(np.asarray(y, float))
    good = (x > 0) & (y > 0) & np.isfinite(y)
    if good.sum() < 2:
        return math.nan
    return float(np.polyfit(np.log(x[good]), np.log(y[good]), 1)[0])


# --------------------------------------------------------------------------------------------------
# Figures and tables
# --------------------------------------------------------------------------------------------------


def figure(width: float = 7.0, height: float = 3.2, **kw: Any) -> tuple[Any, Any]:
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


def fmt(value: Any, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    return str(value)


def pct(value: float) -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{100 * value:+.1f} %"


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


# --------------------------------------------------------------------------------------------------
# Studies
# --------------------------------------------------------------------------------------------------


@dataclass
class Context:
    """What a study's analysis sees: the plan, the runs (read once), the figures folder, the results."""

    plan: Plan
    folder: Path  # the run files
    figures: Path  # docs/validation
    results: dict[str, Any] = field(default_factory=dict)
    _read: dict[str, RunData] = field(default_factory=dict)

    def finished(self, run: Run) -> bool:
        """The run's file is there and finished: completed, diverged, or interrupted (a run stopped
        by hand for time is reported as far as it got, and rerun by the next full command)."""
        try:
            with open_run(self.folder / f"{run.name}.h5") as f:
                return str(f.attrs.get("status", "")) in ("completed", "diverged", "interrupted")
        except (StoreError, OSError):
            return False

    def get(self, run: Run) -> RunData:
        if run.name not in self._read:
            self._read[run.name] = read(self.folder, run)
        return self._read[run.name]


class Study:
    """One section of the report: `runs(plan)` names what it needs, `analyse(ctx)` returns its
    markdown and fills `ctx.results[self.name]`."""

    name: str = ""
    partial: bool = False  # analyse the finished runs while others wait (the section lists those)

    def runs(self, plan: Plan) -> list[Run]:
        raise NotImplementedError

    def analyse(self, ctx: Context) -> str:
        raise NotImplementedError
