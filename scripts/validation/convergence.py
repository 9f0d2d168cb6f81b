"""Convergence: the observed order p (error ~ l0^p, least squares of log error on log l0) of the
speed-against-accuracy errors, per preset. Needs the `resolution` study's results."""

from __future__ import annotations

from .runner import Context, Plan, Run, Study, fmt, slope, table


class Convergence(Study):
    name = "orders"

    def runs(self, plan: Plan) -> list[Run]:
        return []  # the resolution study's runs

    def analyse(self, ctx: Context) -> str:
        resolution = ctx.results["resolution"]  # KeyError while that study waits: this one waits too
        finest = str(min(ctx.plan.spacings))
        orders: dict[str, dict[str, float]] = {}
        for preset, res in resolution.items():
            case1 = {k: v for k, v in res["case1"].items() if k != finest}
            orders[preset] = {
                "hydrostatic floor error": slope(
                    [float(k) for k in res["hydro"]], [v["error"] for v in res["hydro"].values()]
                ),
                "dam-break RMS Z": slope([float(k) for k in res["dam"]], [v["error"] for v in res["dam"].values()]),
                "case 1 P1 impulse vs finest": slope(
                    [float(k) for k in case1], [v["impulse_error"] for v in case1.values()]
                ),
            }
        ctx.results[self.name] = orders
        measures = list(next(iter(orders.values()), {}))
        rows = [[m, *(fmt(orders[p][m], 2) for p in orders)] for m in measures]
        return "\n".join(
            [
                "## Convergence\n",
                "Observed order p (error ~ l0^p, least squares over the spacings of the speed-against-accuracy "
                "study). A positive p is an error that falls with l0; the dam-break error is against an "
                "experiment (gate, floor friction) the model does not represent, so it need not fall.\n",
                table(["error", *orders], rows),
                "",
            ]
        )
