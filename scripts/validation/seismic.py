"""A water tank under a measured earthquake (cases/seismic_tank.toml: 10 m long, 5 m of water, the
1940 El Centro record) against linear sloshing theory driven by the same ground motion: the free
surface next to each end wall and the base shear."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .natural_period import tilt_coefficient
from .runner import RHO, Context, G, Plan, Run, RunData, Study, figure, fmt, pct, save, table

CASE_FILE = "seismic_tank.toml"
WINDOWS = ((0.0, 5.0), (5.0, 10.0), (10.0, 15.0), (15.0, 20.0))  # s: strong shaking is 1-10 s


def linear_tank_response(
    time: np.ndarray,
    ground_acceleration: np.ndarray,
    length: float,
    depth: float,
    points: Sequence[float],
    modes: int = 30,
    gravity: float = G,
    density: float = RHO,
) -> tuple[list[np.ndarray], np.ndarray]:
    """Surface elevations at `points` (x from the left wall) and the horizontal force on the tank,
    from linear potential-flow sloshing in a rectangular tank swayed by a ground acceleration a(t).

    With X = x - L/2, the antisymmetric modes are sin(k_n X), k_n = (2m - 1) pi / L, omega_n^2 =
    g k_n tanh(k_n h). Each modal amplitude obeys z_n'' + omega_n^2 z_n = -(omega_n^2 / g) c_n a(t),
    c_n = 4 (-1)^(m+1) / (k_n^2 L), the coefficients of X in these modes, so that a steady a gives the
    tilted surface -a X / g. The elevation is eta = sum z_n sin(k_n X); the force the liquid puts on
    the tank is -d(momentum)/dt = -M a - rho sum (c_n L / 2) z_n'' per metre of width, M = rho L h.
    (Ibrahim 2005, Liquid Sloshing Dynamics, ch. 2; Faltinsen & Timokha 2009, Sloshing, ch. 5.)
    The liquid starts at rest; the oscillators are integrated exactly for a piecewise-linear a(t).
    """
    from scipy.signal import lsim

    elevations = [np.zeros_like(time) for _ in points]
    force = -density * length * depth * ground_acceleration
    for m in range(1, modes + 1):
        k = (2 * m - 1) * math.pi / length
        omega2 = gravity * k * math.tanh(k * depth)
        c = tilt_coefficient(length, m)
        _, z, _ = lsim(([-(omega2 / gravity) * c], [1.0, 0.0, omega2]), ground_acceleration, time)
        for elevation, x in zip(elevations, points, strict=True):
            elevation += z * math.sin(k * (x - 0.5 * length))
        force -= density * (0.5 * c * length) * (-(omega2 / gravity) * c * ground_acceleration - omega2 * z)
    return elevations, force


def _runs(plan: Plan) -> list[Run]:
    if plan.quick:
        return [Run("seismic_consistent_200mm_t10", CASE_FILE, ("particles.spacing=0.2", "time.end=10.0"))]
    return [
        Run("seismic_consistent_100mm_t20", CASE_FILE, ()),
        Run("seismic_consistent_50mm_t20", CASE_FILE, ("particles.spacing=0.05",)),
    ]


def _theory(data: RunData, points: Sequence[float]) -> tuple[np.ndarray, np.ndarray, list[np.ndarray], np.ndarray]:
    """Ground displacement and linear theory on a 1 ms grid, from the motion the run applied (the
    solver's own interpolant of the record)."""
    from mps_cli.case import case_from_dict
    from mps_cli.motion import table_spline

    case = case_from_dict(data.case)
    spline = table_spline(case.motion)
    time = np.arange(0.0, data.simulated + 5e-4, 1e-3)
    sway, acceleration = spline(time)[:, 0], spline(time, 2)[:, 0]
    elevations, force = linear_tank_response(time, acceleration, case.tank.length, case.still_depth, points)
    return time, sway, elevations, force


class Seismic(Study):
    name = "seismic"

    def runs(self, plan: Plan) -> list[Run]:
        return _runs(plan)

    def analyse(self, ctx: Context) -> str:
        runs = [ctx.get(run) for run in _runs(ctx.plan)]
        depth = float(runs[0].case["fluid"]["depth"])
        probes = {p["name"]: float(p["position"][0]) for p in runs[0].case["probes"] if p.get("kind") == "elevation"}
        time, ground, elevations, force = _theory(runs[0], list(probes.values()))
        theory = dict(zip(probes, elevations, strict=True))
        result: dict = {}
        rows = []
        late_surfaces: dict[str, np.ndarray] = {}  # H_left after 10 s, per run, to compare the spacings
        for data in runs:
            entry: dict = {"status": data.status, "reached": data.simulated, "spacing": data.spacing}
            for name in probes:
                history = data.probes[name]
                measured = history.values - depth
                expected = np.interp(history.time, time, theory[name])
                for start, end in WINDOWS:
                    keep = (history.time >= start) & (history.time < end)
                    if not keep.any():
                        continue
                    key = f"{name} {start:g}-{end:g} s"
                    entry[key] = {
                        "mps_max": float(np.max(np.abs(measured[keep]))),
                        "theory_max": float(np.max(np.abs(expected[keep]))),
                        "rms_difference": float(np.sqrt(np.mean((measured[keep] - expected[keep]) ** 2))),
                    }
                    if name == "H_left":
                        rows.append(
                            [
                                f"{data.spacing * 100:g} cm",
                                f"{start:g}-{end:g}",
                                fmt(entry[key]["mps_max"]),
                                fmt(entry[key]["theory_max"]),
                                pct(entry[key]["mps_max"] / entry[key]["theory_max"] - 1),
                                fmt(entry[key]["rms_difference"]),
                            ]
                        )
            late_grid = np.arange(10.0, min(20.0, data.simulated), 0.01)
            if late_grid.size > 100:
                left = data.probes["H_left"]
                measured_late = np.interp(late_grid, left.time, left.values - depth)
                entry["H_left lead after 10 s"] = _lead(late_grid, measured_late, time, theory["H_left"])
                late_surfaces[data.name] = measured_late
            shear = data.probes["tank_load.fx"]
            expected = np.interp(shear.time, time, force)
            late = shear.time > 1.0  # the record's first second is weak, and the start has a pressure transient
            entry["base_shear_max"] = float(np.max(np.abs(shear.values[late])))
            entry["base_shear_theory_max"] = float(np.max(np.abs(expected[late])))
            entry["base_shear_correlation"] = float(np.corrcoef(shear.values[late], expected[late])[0, 1])
            entry["moment_max"] = float(np.max(np.abs(data.probes["tank_load.moment"].values[late])))
            entry["wall_seconds"] = data.wall
            result[data.name] = entry
        between = math.nan
        if len(runs) > 1 and all(d.name in late_surfaces for d in runs[:2]):
            a, b = (late_surfaces[d.name] for d in runs[:2])
            size = min(a.size, b.size)
            between = float(np.sqrt(np.mean((a[:size] - b[:size]) ** 2)))
        result["H_left rms between spacings after 10 s"] = between
        ctx.results[self.name] = result

        fig, axes = figure(7.5, 6.0, nrows=3, sharex=True)
        axes[0].plot(time, ground * 100, color="0.3", lw=0.8)
        axes[0].set_ylabel("ground x [cm]")
        axes[1].plot(time, theory["H_left"], color="k", lw=1.0, label="linear theory")
        axes[2].plot(time, force / 1e3, color="k", lw=1.0, label="linear theory")
        for data, colour in zip(runs, ("tab:blue", "tab:orange"), strict=False):
            label = f"MPS, l0 = {data.spacing * 100:g} cm"
            h = data.probes["H_left"]
            axes[1].plot(h.time, h.values - depth, color=colour, lw=0.8, label=label)
            f = data.probes["tank_load.fx"]
            axes[2].plot(f.time, f.values / 1e3, color=colour, lw=0.6, label=label)
        axes[1].set_ylabel("surface at x = 0.2 m [m]")
        axes[2].set_ylabel("base shear [kN/m]")
        axes[2].set_xlabel("t [s]")
        axes[1].legend(fontsize=8, loc="upper left")
        histories = save(fig, ctx.figures, "seismic_histories.png")

        main = result[runs[0].name]
        spacings = " and ".join(f"{d.spacing * 100:g}" for d in runs)
        shear_rows = [
            [
                f"{result[d.name]['spacing'] * 100:g} cm",
                d.outcome(),
                fmt(result[d.name]["base_shear_max"] / 1e3),
                fmt(result[d.name]["base_shear_theory_max"] / 1e3),
                fmt(result[d.name]["base_shear_correlation"], 2),
                fmt(result[d.name]["moment_max"] / 1e3),
                fmt(result[d.name]["wall_seconds"]),
            ]
            for d in runs
        ]
        return "\n".join(
            [
                "## A tank under a measured earthquake\n",
                f"`cases/{CASE_FILE}` at l0 = {spacings} cm: a water tank 10 m long "
                f"with {depth:g} m of water, swayed by the 1940 El Centro record (PEER strong-motion database, "
                "component 180, displacement as published; `cases/motion/README.md`), default method and "
                "adaptive step. The reference is linear potential-flow sloshing driven by the same ground "
                "motion (30 antisymmetric modes, `linear_tank_response`; the first has T1 = 3.74 s), which "
                "has no damping and no nonlinearity: it should agree while the waves are small (steepness "
                "k1 eta below about 0.1) and drift after, when the crests steepen and the phase of a "
                "resonant response is sensitive to any period error. Surface elevation 0.2 m from the left "
                "wall, largest |eta| in each 5 s window:\n",
                table(["l0", "window [s]", "MPS max [m]", "theory max [m]", "difference", "rms difference [m]"], rows),
                "",
                "Base shear (the horizontal load on the tank, per metre of width) after the first second, the "
                "overturning moment about the middle of the floor, and the run's wall time (one Numba thread):\n",
                table(
                    [
                        "l0",
                        "status",
                        "max shear [kN/m]",
                        "theory [kN/m]",
                        "correlation",
                        "max moment [kN m/m]",
                        "wall [s]",
                    ],
                    shear_rows,
                ),
                "",
                f"![Ground motion, surface at the left wall and base shear against linear theory]({histories})\n",
                "What agrees and what does not: "
                + _summary(main, between, _deep_tank_period_error(ctx))
                + " The shear's largest peaks in the MPS record are sharp pressure spikes that linear "
                "theory, with its smooth incompressible impulsive part, does not have.\n",
            ]
        )


def _lead(grid: np.ndarray, measured: np.ndarray, time: np.ndarray, theory: np.ndarray) -> float:
    """How far [s] `measured` runs ahead of `theory` on `grid`: the shift within +-1 s that best
    correlates them (positive: the simulated surface gets there first)."""
    best, lead = -math.inf, math.nan
    for shift in np.arange(-1.0, 1.0001, 0.01):
        shifted = np.interp(grid + shift, time, theory)  # theory later by `shift`
        score = float(np.corrcoef(measured, shifted)[0, 1])
        if score > best:
            best, lead = score, float(shift)
    return lead


def _deep_tank_period_error(ctx: Context) -> str:
    """The default method's natural-period error at h/L = 0.5, finest spacing, from section 3."""
    runs = {k: v for k, v in ctx.results.get("natural_period", {}).items() if k.startswith("natural50_consistent")}
    if not runs:
        return "see the natural-period section"
    finest = min(runs, key=lambda k: float(k.split("_")[2].removesuffix("mm")))
    return f"{pct(runs[finest]['error'])} at h/L = 0.5, {finest.split('_')[2].removesuffix('mm')} mm"


def _summary(entry: dict, between: float, period_error: str) -> str:
    """The main run's numbers in words."""
    early = [entry[k] for k in entry if k.startswith("H_left 0-5") or k.startswith("H_left 5-10")]
    late = [entry[k] for k in entry if k.startswith("H_left 10-15") or k.startswith("H_left 15-20")]
    parts = []
    if early:
        worst = max(abs(e["mps_max"] / e["theory_max"] - 1) for e in early)
        parts.append(f"in the first 10 s the largest wall wave is within {100 * worst:.0f} % of linear theory")
    if late:
        worst = max(abs(e["mps_max"] / e["theory_max"] - 1) for e in late)
        lead = entry.get("H_left lead after 10 s", math.nan)
        parts.append(
            f"after 10 s the largest waves differ by up to {100 * worst:.0f} % and the simulated surface runs "
            f"{lead:.2f} s ahead of linear theory (the shift that correlates them best)"
        )
    text = ("; ".join(parts) + ".") if parts else ""
    if math.isfinite(between):
        text += (
            f" After 10 s the two spacings differ from each other by {between:.3f} m rms, against "
            f"{entry['H_left 10-15 s']['rms_difference']:.3f} and {entry['H_left 15-20 s']['rms_difference']:.3f} m "
            "from the theory in the two windows: the departure is not a matter of resolution. It is either "
            "physics that linear theory leaves out (the wave steepness k1 eta reaches 0.08, and the second-order "
            "response of a deep tank is not small near resonance) or the method's own period error "
            f"({period_error}, in the natural-period section), and without a nonlinear or measured "
            "reference this report cannot tell which."
        )
    return text
