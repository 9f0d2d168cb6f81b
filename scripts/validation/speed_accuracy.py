"""Speed against accuracy: each scene at several l0 for the consistent and zhang-wan-2012 presets;
error (hydrostatic floor probe against rho g h, dam-break RMS Z against Martin & Moyce 1952, case-1
P1 peak and impulse against the finest run) against wall seconds per simulated second."""

from __future__ import annotations

import math
from typing import Any

from .dam_break import COLUMN, MM_SETS, dam_run, front_history, front_rms
from .hydrostatics import hydro_measures, hydro_run
from .paper_cases import case_run, p1_window
from .runner import Context, Plan, Run, Study, figure, pct, save, table

RESOLUTION_PRESETS = ("consistent", "zhang-wan-2012")


def resolution_runs(plan: Plan, preset: str) -> dict[str, dict[Any, Run]]:
    return {
        "hydro": {
            l0: hydro_run(preset, l0, plan.hydro_end if l0 == plan.spacing else min(2.0, plan.hydro_end))
            for l0 in plan.spacings
        },
        "dam": {n: dam_run(n, preset) for n in plan.column_counts},
        "case1": {l0: case_run(1, preset, l0, plan.short_end, dtp=plan.case1_dtp) for l0 in plan.spacings},
    }


def measure(ctx: Context, runs: dict[str, dict[Any, Run]]) -> dict[str, dict[float, dict[str, Any]]]:
    """The errors and costs of one preset's resolution runs, keyed by scene and l0."""
    plan = ctx.plan
    res: dict[str, dict[float, dict[str, Any]]] = {"hydro": {}, "dam": {}, "case1": {}}
    for l0, run in sorted(runs["hydro"].items()):
        d = ctx.get(run)
        m = hydro_measures(d, 1.0 if d.simulated >= 1.9 else 0.5, 2.0)
        res["hydro"][l0] = {
            "error": abs(m["bottom"]["error"]),
            "signed": m["bottom"]["error"],
            "spread": m["bottom"]["spread"],
            "wall_error": m["wall"]["error"],
            "solver_error": m["bottom"]["solver_error"],
            "cost": d.wall_per_second,
        }
    for n, run in sorted(runs["dam"].items()):
        d = ctx.get(run)
        t, z = front_history(d)
        error = front_rms(t, z, MM_SETS["half-inch table"])
        res["dam"][COLUMN / n] = {"error": error, "cost": d.wall_per_second, "n": n}
    finest = min(runs["case1"])
    ref = p1_window(ctx.get(runs["case1"][finest]), plan.short_end)
    for l0, run in sorted(runs["case1"].items()):
        d = ctx.get(run)
        window = p1_window(d, plan.short_end)
        res["case1"][l0] = {
            "peak": window["peak"],
            "impulse": window["impulse"],
            "peak_error": abs(window["peak"] - ref["peak"]) / ref["peak"],
            "impulse_error": abs(window["impulse"] - ref["impulse"]) / ref["impulse"],
            "cost": d.wall_per_second,
            "status": d.status,
        }
    return res


class SpeedAccuracy(Study):
    name = "resolution"

    def runs(self, plan: Plan) -> list[Run]:
        return [r for p in RESOLUTION_PRESETS for family in resolution_runs(plan, p).values() for r in family.values()]

    def analyse(self, ctx: Context) -> str:
        plan = ctx.plan
        finest = min(plan.spacings)
        md = [
            "## Speed against accuracy\n",
            f"Each scene at l0 = {', '.join(f'{s * 1000:g}' for s in plan.spacings)} mm (the dam break at "
            f"{', '.join(str(n) for n in plan.column_counts)} particles across the column), for the presets "
            f"{', '.join(RESOLUTION_PRESETS)}. Hydrostatic floor probe against rho g h over 1-2 s (0.5-1.5 s in "
            "the quick mode), and in brackets against what the probe reads on the exact field; case 1: the "
            f"largest 2 ms P1 and the P1 impulse over 0-{plan.short_end:g} s at dt = {plan.case1_dtp:g} T, against "
            f"the finest run of the same preset (l0 = {finest * 1000:g} mm). Cost: wall seconds per simulated "
            "second on one thread (start-up included).\n",
        ]
        all_res: dict[str, Any] = {}
        fig, axes = figure(7.5, 3.8 * len(RESOLUTION_PRESETS), nrows=len(RESOLUTION_PRESETS), squeeze=False)
        for ax, preset in zip(axes[:, 0], RESOLUTION_PRESETS, strict=True):
            res = measure(ctx, resolution_runs(plan, preset))
            all_res[preset] = res
            case1 = {k: v for k, v in res["case1"].items() if k != finest}
            series = [
                ("hydrostatic floor error", res["hydro"], "error", "o-"),
                ("dam-break RMS Z (half-inch table)", res["dam"], "error", "s-"),
                ("case 1 P1 2 ms peak vs finest", case1, "peak_error", "^-"),
                ("case 1 P1 impulse vs finest", case1, "impulse_error", "v-"),
            ]
            for label, values, key, style in series:
                items = [(k, v) for k, v in sorted(values.items()) if math.isfinite(v["cost"])]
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
            ax.set_ylabel("relative error (RMS Z: dam)")
            ax.set_title(f"{preset}; labels: l0 in mm", fontsize="small", loc="left")
            ax.legend(fontsize="x-small")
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
            md.append(f"### {preset}\n")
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
            md.append("")
        png = save(fig, ctx.figures, "speed_accuracy.png")
        md.append(f"![speed against accuracy]({png})\n")
        ctx.results[self.name] = {
            p: {scene: {str(l0): v for l0, v in values.items()} for scene, values in res.items()}
            for p, res in all_res.items()
        }
        return "\n".join(md)
