"""Hydrostatics: still water 0.06 m deep in the paper's tank (cases/hydrostatic.toml) against
p = rho g (h - y), for each method preset."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .runner import (
    COLOURS,
    PRESETS,
    RHO,
    Context,
    G,
    Plan,
    Run,
    RunData,
    Study,
    figure,
    fmt,
    frames,
    make_run,
    min_distance,
    pct,
    save,
    table,
    window_stats,
)


def hydro_run(preset: str, l0: float, end: float, extra: tuple[str, ...] = (), scene: str = "hydro") -> Run:
    return make_run(scene, "hydrostatic.toml", preset, l0, end, extra=extra)


def probes_of_exact_field(case_text: str) -> dict[str, float]:
    """What each pressure probe reads when fluid and wall particles of the initial lattice carry the
    exact p = rho g (h - y): the probe's own averaging error, apart from the solver's."""
    from mps_cli.case import parse_stored_case
    from mps_cli.probes import ProbeRecorder
    from mps_cli.run import make_solver

    case = parse_stored_case(case_text)
    solver = make_solver(case)
    particles = solver.particles
    exact = case.fluid.density * case.fluid.gravity * (case.still_depth - particles.body_position[:, 1])
    particles.pressure[: solver.n_active] = np.maximum(exact[: solver.n_active], 0.0)
    return ProbeRecorder(case, solver.n_fluid, solver.n_active).values(particles, solver.tank)


def probe_errors(data: RunData, start: float, end: float = math.inf) -> dict[str, Any]:
    """Mean, spread and error of the `bottom` and `wall` probes against rho g (h - y)."""
    depth = float(data.case["fluid"].get("depth", 0.06))
    on_lattice = probes_of_exact_field(data.case_text)
    out: dict[str, Any] = {}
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
    return out


def hydro_measures(data: RunData, start: float, end: float = math.inf) -> dict[str, Any]:
    """Probe means and spreads against rho g (h - y), false surface, volume drift, clustering."""
    depth = float(data.case["fluid"].get("depth", 0.06))
    length = float(data.case["tank"]["length"])
    l0 = data.spacing
    out: dict[str, Any] = {"status": data.status, "simulated": data.simulated, "message": data.message}
    out.update(probe_errors(data, start, end))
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


class Hydrostatics(Study):
    name = "hydrostatic"
    partial = True

    def _runs(self, plan: Plan) -> dict[str, Run]:
        return {p: hydro_run(p, plan.spacing, plan.hydro_end) for p in PRESETS}

    def runs(self, plan: Plan) -> list[Run]:
        return list(self._runs(plan).values())

    def analyse(self, ctx: Context) -> str:
        plan = ctx.plan
        every = self._runs(plan)
        runs = {p: r for p, r in every.items() if ctx.finished(r)}
        waiting = [r.name for r in every.values() if not ctx.finished(r)]
        start = 1.0 if plan.hydro_end > 2 else 0.5
        measures = {p: hydro_measures(ctx.get(r), start) for p, r in runs.items()}
        ctx.results[self.name] = measures
        first = next(iter(measures.values()))
        fig, axes = figure(7.0, 4.0, nrows=2, sharex=True)
        for ax, probe in zip(axes, ("bottom", "wall"), strict=True):
            for preset in reversed([p for p in PRESETS if p in runs]):
                h = ctx.get(runs[preset]).probes[probe]
                ax.plot(h.time, h.values, lw=0.5, color=COLOURS[preset], label=preset)
            ax.axhline(first[probe]["exact"], color="k", lw=1.0, ls="--", label="rho g (h - y)")
            ax.set_ylabel(f"{probe} probe [Pa]")
            ax.set_ylim(-0.2 * first[probe]["exact"], 2.5 * first[probe]["exact"])
        axes[0].legend(loc="upper right", fontsize="small", ncols=2)
        axes[1].set_xlabel("t [s]")
        png = save(fig, ctx.figures, "hydrostatic.png")

        def row(label: str, m: dict[str, Any]) -> list[str]:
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

        header = [
            "preset",
            "status",
            "floor mean [Pa]",
            "floor std",
            "wall mean [Pa]",
            "wall std",
            "level [mm]",
            "false surface",
            "volume n/n0",
            "min distance [l0]",
        ]
        return "\n".join(
            [
                "## Hydrostatics\n",
                f"Still water 0.06 m deep in the paper's tank (`cases/hydrostatic.toml`, l0 = {plan.spacing * 1000:g} "
                f"mm, {plan.hydro_end:g} s, adaptive step), each method preset. Probe means and standard deviations "
                f"over t >= {start:g} s against rho g (h - y) = {first['bottom']['exact']:.1f} Pa (floor, mid-tank) "
                f"and {first['wall']['exact']:.1f} Pa (right wall, half depth). False surface: the share of fluid "
                "particles more than 3.5 l0 below the still surface and 3.5 l0 from the side walls that are flagged "
                "as free surface, over every frame in that window. Volume: mean n*/n0 of non-surface fluid "
                "particles over the window's first and last half second. Clustering: the smallest fluid-fluid "
                "distance in any frame of the window, in l0. In brackets beside the probe means: the error "
                "against what the probe reads on the exact field (fluid and wall particles of the initial lattice "
                "at rho g (h - y)), which removes the probe's own averaging.\n",
                f"Runs not finished yet, left out: {', '.join(waiting)}.\n" if waiting else "",
                table(header, [row(p, measures[p]) for p in PRESETS if p in measures]),
                f"\n![hydrostatic probes]({png})\n",
            ]
        )
