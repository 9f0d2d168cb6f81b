"""Stability map: which fixed time steps run still water 0.3 m deep and case 1 to the end, against
l0, for each method preset (completed or diverged, and when)."""

from __future__ import annotations

from .paper_cases import case_run
from .runner import PRESETS, Context, Plan, Run, Study, figure, save, table
from .still_water import still_run

SCENES = ("still water 0.3 m", "case 1")


def map_runs(plan: Plan) -> dict[tuple[str, str, float, float], Run]:
    out: dict[tuple[str, str, float, float], Run] = {}
    for preset in PRESETS:
        for l0 in plan.map_spacings:
            for dt in plan.map_dts:
                out[SCENES[0], preset, l0, dt] = still_run(preset, l0, plan.map_still_end, dt)
                out[SCENES[1], preset, l0, dt] = case_run(1, preset, l0, plan.map_case1_end, dt=dt)
    return out


class StabilityMap(Study):
    name = "stability_map"

    def runs(self, plan: Plan) -> list[Run]:
        return list(map_runs(plan).values())

    def analyse(self, ctx: Context) -> str:
        plan = ctx.plan
        runs = map_runs(plan)
        fig, axes = figure(
            3.0 * len(PRESETS),
            2.6 * len(SCENES),
            nrows=len(SCENES),
            ncols=len(PRESETS),
            squeeze=False,
            sharex=True,
            sharey=True,
        )
        result: dict[str, dict[str, dict[str, dict[str, float | str]]]] = {}
        rows = []
        for (scene, preset, l0, dt), run in runs.items():
            d = ctx.get(run)
            result.setdefault(scene, {}).setdefault(preset, {})[f"{l0:g} {dt:g}"] = {
                "spacing": l0,
                "dt": dt,
                "status": d.status,
                "reached": d.simulated,
            }
            ax = axes[SCENES.index(scene), PRESETS.index(preset)]
            ok = d.status == "completed"
            ax.plot(dt, l0 * 1000, "o", color="tab:green" if ok else "tab:red", ms=9)
            if not ok:
                ax.annotate(
                    f"{d.simulated:.2g} s",
                    (dt, l0 * 1000),
                    fontsize="x-small",
                    textcoords="offset points",
                    xytext=(0, 7),
                    ha="center",
                )
            rows.append([scene, preset, f"{l0 * 1000:g}", f"{dt:g}", d.outcome()])
        for i, scene in enumerate(SCENES):
            for j, preset in enumerate(PRESETS):
                ax = axes[i, j]
                ax.set_xscale("log")
                ax.set_title(f"{scene}, {preset}", fontsize="small", loc="left")
                ax.margins(0.2)
                ax.set_yticks([s * 1000 for s in plan.map_spacings])
                if i == len(SCENES) - 1:
                    ax.set_xlabel("dt [s]")
                if j == 0:
                    ax.set_ylabel("l0 [mm]")
        png = save(fig, ctx.figures, "stability_map.png")
        ctx.results[self.name] = result
        return "\n".join(
            [
                "## Stability map\n",
                f"Fixed dt in {', '.join(f'{dt:g}' for dt in plan.map_dts)} s against l0 in "
                f"{', '.join(f'{s * 1000:g}' for s in plan.map_spacings)} mm: still water 0.3 m deep (the scene "
                f"of the previous section) for {plan.map_still_end:g} s, and case 1 (`cases/case1.toml`, its "
                f"dt_per_period replaced by `time.dt`) for {plan.map_case1_end:g} s. Green: completed; red: "
                "diverged, labelled with the time it stopped.\n",
                f"![stability map]({png})\n",
                "<details><summary>every run</summary>\n",
                table(["scene", "preset", "l0 [mm]", "dt [s]", "status"], rows),
                "\n</details>\n",
            ]
        )
