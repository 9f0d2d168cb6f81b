"""Stability of the method presets on case 1: P1 noise and particle clustering at the paper's
dt = 2e-4 T, the largest dt / T that runs case 1 to the end, and the gamma trade of the mixed
source term (Zhang & Wan 2012, eq. 14) for the paper's method."""

from __future__ import annotations

from typing import Any

import numpy as np

from .paper_cases import case_run, clustering, roughness, volume_drift
from .runner import COLOURS, PAPER, PRESETS, Context, Plan, Run, Study, figure, fmt, save, table


def dt_runs(plan: Plan) -> dict[str, dict[float, Run]]:
    """Case 1 to the full end at each dt / T of the plan, per preset."""
    return {
        preset: {d: case_run(1, preset, plan.spacing, plan.case_end, dtp=d) for d in dtps}
        for preset, dtps in plan.dt_study.items()
    }


class Stability(Study):
    name = "stability"

    def runs(self, plan: Plan) -> list[Run]:
        return [r for family in dt_runs(plan).values() for r in family.values()]

    def analyse(self, ctx: Context) -> str:
        plan = ctx.plan
        family = dt_runs(plan)
        compare = {p: ctx.get(family[p][plan.compare_dtp]) for p in PRESETS if plan.compare_dtp in family[p]}
        end = min(d.simulated for d in compare.values())
        rough = {p: roughness(d, end) for p, d in compare.items()}
        cluster = {p: clustering(d, end) for p, d in compare.items()}
        result: dict[str, Any] = {
            "p1_window": end,
            "p1": rough,
            "min_distance": {p: float(np.nanmin(v)) if len(v) else float("nan") for p, (_, v) in cluster.items()},
        }
        fig, axes = figure(7.5, 2.2 * len(compare), nrows=len(compare), sharex=True, squeeze=False)
        for ax, (preset, d) in zip(axes[:, 0], compare.items(), strict=True):
            h = d.probes["P1"]
            keep = h.time <= end
            ax.plot(h.time[keep], h.values[keep] / 1000, color=COLOURS[preset], lw=0.4)
            ax.set_ylabel("P1 [kPa]")
            ax.set_title(f"{preset}, dt = {plan.compare_dtp:g} T: {d.outcome()}", fontsize="small", loc="left")
        axes[-1, 0].set_xlabel("t [s]")
        p1_png = save(fig, ctx.figures, "stability_P1.png")
        fig, ax = figure(7.0, 3.0)
        for preset, (t, v) in cluster.items():
            ax.plot(t, v, color=COLOURS[preset], label=preset)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("min fluid distance [l0]")
        ax.legend(fontsize="small")
        cluster_png = save(fig, ctx.figures, "stability_clustering.png")

        dt_rows, dt_result = [], {}
        period = 1.3
        for preset, runs in family.items():
            for dtp, run in sorted(runs.items()):
                d = ctx.get(run)
                dt_result.setdefault(preset, {})[str(dtp)] = {
                    "status": d.status,
                    "reached": d.simulated,
                    "message": d.message,
                }
                dt_rows.append(
                    [
                        preset,
                        f"{dtp:g} T = {dtp * period * 1000:.3g} ms",
                        d.status,
                        f"{d.simulated:.2f}",
                        d.message[:90],
                    ]
                )
        stable = {
            p: max((float(k) for k, v in dt_result[p].items() if v["status"] == "completed"), default=None)
            for p in dt_result
        }
        result["dt"] = dt_result
        result["largest_stable_dt_per_period"] = stable
        ctx.results[self.name] = result
        fig, ax = figure(6.5, 3.0)
        width = 0.8 / len(family)
        for offset, (preset, values) in enumerate(dt_result.items()):
            items = sorted(values.items(), key=lambda kv: float(kv[0]))
            x = np.arange(len(items)) + width * (offset - (len(family) - 1) / 2)
            ax.bar(x, [v["reached"] for _, v in items], width=width, color=COLOURS[preset], label=preset)
            for xi, (k, v) in zip(x, items, strict=True):
                ax.text(xi, v["reached"] + 0.1, f"{float(k):g}", ha="center", fontsize="x-small")
        ax.axhline(plan.case_end, color="k", ls="--", lw=0.8)
        ax.set_xticks([])
        ax.set_xlabel("dt / T (labels), each bar one run")
        ax.set_ylabel("simulated time reached [s]")
        ax.legend(fontsize="small")
        dt_png = save(fig, ctx.figures, "stability_dt.png")

        hydro = ctx.results.get("hydrostatic", {})
        measures = []
        if hydro:
            measures += [
                ["hydrostatic floor probe std [Pa]", *(f"{hydro[p]['bottom']['spread']:.1f}" for p in compare)],
                [
                    "hydrostatic false surface inside the fluid",
                    *(f"{100 * hydro[p]['false_surface']:.3f} %" for p in compare),
                ],
                ["hydrostatic min distance [l0]", *(f"{hydro[p]['min_distance']:.2f}" for p in compare)],
            ]
        measures += [
            [f"case 1 P1 roughness, t <= {end:.2f} s", *(f"{rough[p]['roughness']:.2f}" for p in compare)],
            [
                f"case 1 P1 spikes (> rho g h off the 2 ms mean), t <= {end:.2f} s",
                *(f"{100 * rough[p]['spikes']:.2f} %" for p in compare),
            ],
            [
                f"case 1 largest P1 step-to-step jump [kPa], t <= {end:.2f} s",
                *(f"{rough[p]['max_jump_kpa']:.1f}" for p in compare),
            ],
            [f"case 1 min distance [l0], t <= {end:.2f} s", *(f"{result['min_distance'][p]:.2f}" for p in compare)],
            [
                "largest dt / T tried that runs case 1 to the end",
                *(fmt(stable.get(p)) if stable.get(p) else "none completed" for p in compare),
            ],
        ]
        return "\n".join(
            [
                "## Stability of the method presets\n",
                "Same scenes, same code, the method presets switched (`method.preset`): `consistent` (the "
                "default), `zhang-wan-2012` (the paper's improved MPS), `koshizuka-oka-1996` (the standard MPS).\n",
                table(["measure", *compare], measures),
                "\nRoughness: RMS of (raw P1 - its 2 ms average) over the RMS of the average. The P1 comparison "
                f"uses every preset at dt = {plan.compare_dtp:g} T (the paper's) over the window all reached.\n",
                f"![P1 of the presets]({p1_png})\n\n![clustering]({cluster_png})\n",
                "### Time step\n",
                f"Case 1 at l0 = {plan.spacing * 1000:g} mm to {plan.case_end:g} s at fixed dt / T.\n",
                table(["preset", "dt", "status", "reached [s]", "message"], dt_rows),
                f"\n![stable time step]({dt_png})\n",
            ]
        )


def gamma_runs(plan: Plan) -> dict[float, Run]:
    return {g: case_run(1, PAPER, plan.gamma_spacing, plan.short_end, dtp=plan.case1_dtp, gamma=g) for g in plan.gammas}


class Gamma(Study):
    name = "gamma"

    def runs(self, plan: Plan) -> list[Run]:
        return list(gamma_runs(plan).values())

    def analyse(self, ctx: Context) -> str:
        plan = ctx.plan
        runs = gamma_runs(plan)
        end = min(ctx.get(run).simulated for run in runs.values())  # one window for all
        rows, result = [], {}
        for gamma, run in sorted(runs.items()):
            d = ctx.get(run)
            r = roughness(d, end)
            drift = volume_drift(d, end)
            result[str(gamma)] = {**r, "volume_drift": drift, "status": d.status, "reached": end}
            rows.append(
                [
                    f"{gamma:g}",
                    d.status,
                    f"{d.simulated:.2f}",
                    f"{r['roughness']:.2f}",
                    f"{100 * r['spikes']:.2f} %",
                    f"{100 * drift:+.2f} %",
                ]
            )
        ctx.results[self.name] = result
        fig, axes = figure(7.5, 3.0, ncols=2)
        gs = sorted(runs)
        axes[0].semilogx(gs, [result[str(g)]["roughness"] for g in gs], "o-")
        axes[0].set_xlabel("gamma")
        axes[0].set_ylabel("P1 roughness")
        axes[1].semilogx(gs, [100 * result[str(g)]["volume_drift"] for g in gs], "o-", color="tab:green")
        axes[1].set_xlabel("gamma")
        axes[1].set_ylabel("interior n/n0 - 1 at the end [%]")
        png = save(fig, ctx.figures, "gamma.png")
        return "\n".join(
            [
                "## The gamma trade (zhang-wan-2012)\n",
                f"Case 1 with the paper's method at l0 = {plan.gamma_spacing * 1000:g} mm, dt = {plan.case1_dtp:g} T, "
                f"to {plan.short_end:g} s, for each gamma of the mixed source (eq. 14), all measured up to the "
                f"time every run reached ({end:.2f} s). Volume: mean n*/n0 of non-surface fluid over the last "
                "0.5 s of that window, minus 1 (negative: the particles have spread; positive: compressed).\n",
                table(["gamma", "status", "run reached [s]", "P1 roughness", "P1 spikes", "volume drift"], rows),
                f"\n![gamma]({png})\n",
            ]
        )
