"""The paper's cases 1 and 2 (Zhang & Wan 2012, table 1): P1 on the right wall per excitation
period, for the paper's method (zhang-wan-2012) and the default (consistent), at the paper's
dt = 2e-4 T and with the adaptive step; the P1 features the paper reports (double peaks)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from .runner import (
    COLOURS,
    PAPER,
    PAPER_GAMMA,
    RHO,
    SMOOTHING,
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
    save,
    table,
)

FILE_SPACING = 0.003  # l0 of cases/case1.toml and case2.toml
FILE_PRESET = "consistent"  # their method.preset
CASE_PRESETS = ("zhang-wan-2012", "consistent")
LABELS = {1: "case 1 (T = 1.3 s)", 2: "case 2 (T = 1.7 s)"}


def case_run(
    number: int,
    preset: str,
    l0: float,
    end: float,
    *,
    dtp: float | None = None,
    dt: float | None = None,
    gamma: float = PAPER_GAMMA,
) -> Run:
    """Case `number` (cases/case{number}.toml); only what differs from the file is overridden, so a
    run of the file's own l0 and preset has the minimal overrides (and the same name wherever used).
    Without `dtp` the file's step is removed: adaptive, or `dt`."""
    extra = () if gamma == PAPER_GAMMA else (f"method.gamma={gamma!r}",)
    return make_run(
        f"case{number}",
        f"case{number}.toml",
        preset,
        l0,
        end,
        dtp=dtp,
        dt=dt,
        extra=extra,
        suffix="" if gamma == PAPER_GAMMA else f"_gamma{gamma:g}",
        spacing_override=l0 != FILE_SPACING,
        preset_in_overrides=preset != FILE_PRESET,
    )


def moving_average(t: np.ndarray, p: np.ndarray, width: float) -> np.ndarray:
    from mps_cli.post.plot import moving_average as average

    return average(t, p, width)


def p1_periods(data: RunData, end: float | None = None) -> list[dict[str, Any]]:
    """Per excitation period of P1: raw and 2 ms peaks, impulse, and the peaks of the 2 ms signal."""
    from scipy.signal import find_peaks

    from mps_cli.post.sweep import impulse_per_period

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
    from mps_cli.post.sweep import impulse_per_period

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
    """The smallest fluid-fluid distance (in l0) of every `every`-th frame up to `end`."""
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


def snapshot_pair(data: RunData, instants: Sequence[float], folder: Any, name: str, title: str) -> str:
    from mps_cli.post import nearest_frame
    from mps_cli.post.plot import ParticleView
    from mps_cli.store import open_run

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


def features(rows: list[dict[str, Any]]) -> dict[str, float]:
    """Double peaks per impact after the first period, and the mean peaks."""
    later = [r for r in rows if r["period"] > 1]  # the first period is the start from rest
    double = [r for r in later if len(r["peaks"]) >= 2]
    firsts = [r["peaks"][0][1] for r in double]
    seconds = [r["peaks"][1][1] for r in double]
    return {
        "periods": len(later),
        "double": len(double),
        "mean_peak": float(np.mean([r["peak"] for r in later])) if later else math.nan,
        "mean_impulse": float(np.mean([r["impulse"] for r in later])) if later else math.nan,
        "first": float(np.mean(firsts)) if firsts else math.nan,
        "second": float(np.mean(seconds)) if seconds else math.nan,
    }


class PaperCases(Study):
    name = "cases"
    partial = True

    def _runs(self, plan: Plan) -> dict[tuple[int, str, str], Run]:
        out = {}
        for number in LABELS:
            for preset in CASE_PRESETS:
                out[number, preset, "dtp"] = case_run(number, preset, plan.spacing, plan.case_end, dtp=plan.compare_dtp)
                out[number, preset, "adaptive"] = case_run(number, preset, plan.spacing, plan.case_end)
        return out

    def runs(self, plan: Plan) -> list[Run]:
        return list(self._runs(plan).values())

    def analyse(self, ctx: Context) -> str:
        runs = self._runs(ctx.plan)
        md = ["## The paper's cases: P1 on the right wall\n"]
        md.append(
            f"Each case with the paper's method (`zhang-wan-2012`) and the default (`consistent`, the "
            f"files' preset), at the paper's dt = {ctx.plan.compare_dtp:g} T and with the adaptive step. "
            "Per period after the first (the start from rest): the largest 2 ms average of P1 and its impulse "
            "(integral of max(p, 0)); double peaks: periods whose 2 ms signal has two or more peaks, each "
            "above 30 % of the period's largest and at least 20 ms apart.\n"
        )
        result: dict[str, Any] = {}
        for number, label in LABELS.items():
            mine = {k: r for k, r in runs.items() if k[0] == number and ctx.finished(r)}
            waiting = [r.name for k, r in runs.items() if k[0] == number and not ctx.finished(r)]
            md.append(f"### {label}\n")
            if waiting:
                md.append(f"Runs not finished yet, left out below: {', '.join(f'`{w}`' for w in waiting)}.\n")
            if not mine:
                continue
            summary = []
            fig, axes = figure(7.5, 1.9 * len(mine), nrows=len(mine), sharex=True, squeeze=False)
            for ax, ((_, preset, step), run) in zip(axes[:, 0], mine.items(), strict=True):
                data = ctx.get(run)
                rows = p1_periods(data)
                feats = features(rows)
                result[run.name] = {
                    "case": number,
                    "preset": preset,
                    "step": step,
                    "status": data.status,
                    "message": data.message,
                    "simulated": data.simulated,
                    "periods": rows,
                    "features": feats,
                    "wall_per_second": data.wall_per_second,
                }
                summary.append(
                    [
                        preset,
                        "adaptive" if step == "adaptive" else f"{ctx.plan.compare_dtp:g} T",
                        data.outcome(),
                        f"{data.wall_per_second:.0f}",
                        fmt(feats["mean_peak"] / 1000),
                        fmt(feats["mean_impulse"], 4),
                        f"{feats['double']} of {feats['periods']}",
                        f"{fmt(feats['first'] / 1000)} / {fmt(feats['second'] / 1000)}",
                    ]
                )
                h = data.probes["P1"]
                ax.plot(h.time, h.values / 1000, color="0.75", lw=0.4)
                ax.plot(
                    h.time,
                    moving_average(h.time, np.nan_to_num(h.values), SMOOTHING) / 1000,
                    color=COLOURS[preset],
                    lw=0.8,
                )
                ax.set_ylabel("P1 [kPa]")
                ax.set_title(f"{preset}, {summary[-1][1]}: {data.outcome()}", fontsize="small", loc="left")
            axes[-1, 0].set_xlabel("t [s]")
            fig.suptitle(f"{label}: raw P1 (grey) and its {SMOOTHING * 1000:g} ms average", fontsize="small")
            png = save(fig, ctx.figures, f"case{number}_P1.png")
            md.append(
                table(
                    [
                        "preset",
                        "dt",
                        "status",
                        "wall s per s",
                        "mean 2 ms peak [kPa]",
                        "mean impulse [Pa s]",
                        "double peaks",
                        "first / second peak [kPa]",
                    ],
                    summary,
                )
            )
            md.append(f"\n![{label} P1]({png})\n")
            if (number, PAPER, "dtp") in mine:
                md.append(self._paper_run(ctx, number, label, runs[number, PAPER, "dtp"]))
        ctx.results[self.name] = result
        return "\n".join(md)

    def _paper_run(self, ctx: Context, number: int, label: str, run: Run) -> str:
        """Per-period table, impacts and snapshots of the paper's run."""
        data = ctx.get(run)
        rows = p1_periods(data)
        md = [f"The paper's run ({run.describe()}), per period:\n"]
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
        md.append("")
        h = data.probes["P1"]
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
            md.append(f"![{label} impacts]({save(fig, ctx.figures, f'case{number}_impacts.png')})\n")
        candidates = [r for r in rows if r["period"] > 1] or rows
        if candidates:  # snapshots at the two largest peaks of the strongest period after the first
            best = max(candidates, key=lambda r: r["peak"])
            instants = sorted(t for t, _ in sorted(best["peaks"], key=lambda tv: -tv[1])[:2]) or [best["peak_time"]]
            snap = snapshot_pair(
                data,
                instants,
                ctx.figures,
                f"case{number}_snapshots.png",
                f"{label}, period {best['period']}: particles coloured by pressure",
            )
            md.append(f"![{label} snapshots]({snap})\n")
        return "\n".join(md)
