"""Dam break: the surge front of the Martin & Moyce (1952) column (cases/dam_break.toml),
Z = x/a against T = t sqrt(2 g / a), for each method preset."""

from __future__ import annotations

import csv
import math

import numpy as np

from .runner import COLOURS, PRESETS, REFERENCE, Context, G, Plan, Run, RunData, Study, figure, frames, save, table

COLUMN = 0.05715  # m, a
MM_SETS = {
    "half-inch table": "martin_moyce_1952_n2_2_halfinch_steps.csv",
    "2.25 in series": "martin_moyce_1952_n2_2_a2.25in.csv",
}


def dam_run(column: int, preset: str) -> Run:
    """`column` particles across the column; the tank and the spacing scale with it."""
    l0 = COLUMN / column
    overrides = (
        f"method.preset='{preset}'",
        f"particles.spacing={l0!r}",
        f"tank.length={6 * column * l0!r}",
        f"tank.height={3 * column * l0!r}",
        "time.end=0.2",  # T = 3.7
        "output.frame_interval=0.0025",  # Delta T = 0.046 between fronts
    )
    return Run(f"dam_{preset}_n{column}_adaptive_t0.2", "dam_break.toml", overrides, adaptive=True)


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


def front_rms(times: np.ndarray, fronts: np.ndarray, reference: str) -> float:
    """RMS of Z over 1 <= T <= 3, the model interpolated at the measured times; NaN if it stopped early."""
    ref_t, ref_z = read_reference(reference)
    keep = (ref_t >= 1.0) & (ref_t <= 3.0)
    if len(times) < 2 or times.max() < ref_t[keep].max() - 1e-9:
        return math.nan
    model = np.interp(ref_t[keep], times, fronts)
    return float(np.sqrt(np.mean((model - ref_z[keep]) ** 2)))


class DamBreak(Study):
    name = "dam_break"

    def _runs(self, plan: Plan) -> dict[str, Run]:
        return {p: dam_run(plan.main_column, p) for p in PRESETS}

    def runs(self, plan: Plan) -> list[Run]:
        return list(self._runs(plan).values())

    def analyse(self, ctx: Context) -> str:
        runs = self._runs(ctx.plan)
        rows, curves, result = [], {}, {}
        for preset, run in runs.items():
            data = ctx.get(run)
            t, z = front_history(data)
            curves[preset] = (t, z)
            rms = {ref: front_rms(t, z, file) for ref, file in MM_SETS.items()}
            result[preset] = {"rms": rms, "status": data.status}
            rows.append([preset, data.outcome(), *(f"{v:.3f}" for v in rms.values())])
        ctx.results[self.name] = result
        fig, ax = figure(6.0, 4.0)
        for ref, file in MM_SETS.items():
            rt, rz = read_reference(file)
            table_set = "table" in ref
            ax.plot(
                rt,
                rz,
                "o" if table_set else "s",
                mfc="none",
                color="k" if table_set else "0.5",
                label=f"Martin & Moyce (1952), {ref}",
            )
        for preset, (t, z) in curves.items():
            ax.plot(t, z, color=COLOURS[preset], label=preset)
        ax.axvspan(1, 3, color="0.9", zorder=0)
        ax.set_xlabel("T = t sqrt(2g/a)")
        ax.set_ylabel("Z = x/a")
        ax.set_xlim(0, 3.8)
        ax.set_ylim(0.8, 5.5)  # the 2.25 in series runs on to T = 9
        ax.legend(fontsize="small")
        png = save(fig, ctx.figures, "dam_break.png")
        spacing = ctx.get(runs[PRESETS[0]]).spacing
        return "\n".join(
            [
                "## Dam break\n",
                f"The Martin & Moyce (1952) column (a = {COLUMN} m, height 2a, `cases/dam_break.toml`, "
                f"{spacing / COLUMN:.3g} a spacing, adaptive step). Front: the furthest fluid particle within "
                "3 l0 of the floor that has a neighbour within 1.5 l0. RMS of Z over 1 <= T <= 3 (shaded), "
                "model interpolated at the measured times.\n",
                table(["preset", "status", *(f"RMS Z vs {r}" for r in MM_SETS)], rows),
                f"\n![dam break front]({png})\n",
            ]
        )
