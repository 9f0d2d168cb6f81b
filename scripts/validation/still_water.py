"""Still water 0.3 m deep (cases/hydrostatic.toml with a 0.45 m high tank), long runs at fixed
and adaptive steps, each preset: does the column stay at rest, and does the pressure stay at
p = rho g (h - y), h = 0.3 m (floor probe at mid-tank, wall probe moved to half depth)?"""

from __future__ import annotations

import math
from typing import Any

from .hydrostatics import probe_errors
from .runner import PRESETS, Context, Plan, Run, Study, last_frame_speed, make_run, pct, table

DEPTH = 0.3
SHAPE = ("tank.height=0.45", f"fluid.depth={DEPTH!r}", f"probes.wall.position=[0.6, {DEPTH / 2!r}]")


def still_run(preset: str, l0: float, end: float, dt: float | None = None) -> Run:
    """`still30_{preset}_{mm}_{dt... or adaptive}_t{end}`."""
    return make_run("still30", "hydrostatic.toml", preset, l0, end, dt=dt, extra=SHAPE)


def steps(plan: Plan) -> tuple[float | None, ...]:
    return (*plan.still_dts, None)


class StillWater(Study):
    name = "still_water"

    def _runs(self, plan: Plan) -> dict[tuple[str, float | None], Run]:
        return {(p, dt): still_run(p, plan.still_spacing, plan.still_end, dt) for p in PRESETS for dt in steps(plan)}

    def runs(self, plan: Plan) -> list[Run]:
        return list(self._runs(plan).values())

    def analyse(self, ctx: Context) -> str:
        plan = ctx.plan
        rows, result = [], {}
        for (preset, dt), run in self._runs(plan).items():
            d = ctx.get(run)
            start = 0.5 * d.simulated  # the last half of what the run reached
            errors: dict[str, Any] = probe_errors(d, start) if d.simulated > 0 else {}
            speed = last_frame_speed(d.path)
            result[run.name] = {
                "preset": preset,
                "dt": dt,
                "status": d.status,
                "reached": d.simulated,
                "probes": errors,
                "max_speed": speed,
            }
            floor, wall = errors.get("bottom", {}), errors.get("wall", {})
            rows.append(
                [
                    preset,
                    "adaptive" if dt is None else f"{dt:g} s",
                    d.outcome(),
                    f"{floor.get('mean', math.nan):.0f} ({pct(floor.get('error', math.nan))})",
                    f"{wall.get('mean', math.nan):.0f} ({pct(wall.get('error', math.nan))})",
                    f"{speed:.3g}",
                    f"{d.wall_per_second:.0f}",
                ]
            )
        ctx.results[self.name] = result
        exact = 1000.0 * 9.81 * DEPTH
        return "\n".join(
            [
                "## Still water 0.3 m deep\n",
                f"`cases/hydrostatic.toml` with {', '.join(f'`{o}`' for o in SHAPE)}, l0 = "
                f"{plan.still_spacing * 1000:g} mm, {plan.still_end:g} s, at fixed dt and with the adaptive step. "
                f"Probe means over the last half of the simulated time against rho g (h - y): {exact:.0f} Pa on "
                f"the floor (mid-tank), {exact / 2:.0f} Pa on the right wall at half depth. Max speed: the "
                "largest fluid speed in the last frame (at rest it is 0).\n",
                table(
                    [
                        "preset",
                        "dt",
                        "status",
                        "floor mean [Pa] (error)",
                        "wall mean [Pa] (error)",
                        "max speed [m/s]",
                        "wall s per s",
                    ],
                    rows,
                ),
                "",
            ]
        )
