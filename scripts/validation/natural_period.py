"""Natural sloshing period and decay of free sloshing from a tilted surface
(cases/natural_sloshing.toml), at h/L = 0.5 and 0.1, for each l0 and method preset.

Period: linear theory omega^2 = g k tanh(k h), k = pi / L (Faltinsen & Timokha (2009), Sloshing,
eq. 4.9), with L the tank length and, beside it, the effective length L - l0 (the wall particles
sit on the tank boundary, so the fluid fills [l0/2, L - l0/2]).

Decay: a laminar boundary-layer estimate of the amplitude decay rate of the first standing mode,
from the mean Stokes-layer dissipation (rho/2) U^2 sqrt(nu omega / 2) per unit area under the
potential-flow slip velocity U on the no-slip floor and end walls, over the mode's energy
rho g a^2 L / 4 (the method of Keulegan (1959), J. Res. NBS 63B:157, and Lamb, Hydrodynamics,
§348-351, in two dimensions, clean free surface), plus the interior 2 nu k^2:

    gamma = sqrt(nu omega / 2) k [(1 - 2h/L) / sinh(2kh) + 1/pi] + 2 nu k^2,   zeta = gamma / omega.

An estimate of the physical damping, not a reference the scheme should meet to the per cent.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .runner import PRESETS, Context, G, Plan, Run, RunData, Study, figure, frames, make_run, pct, save, table

NU = 1.01e-6  # m^2/s, the case files' water
# h/L -> (label, overrides of cases/natural_sloshing.toml, tank length, still depth)
SHAPES: dict[float, tuple[str, tuple[str, ...], float, float]] = {
    0.5: ("natural50", (), 0.3, 0.15),
    # The shallow tank from a small tilt, a/h = 0.05 (3 mm at the walls): linear. Its surface moves
    # less than a particle spacing, below what an elevation probe (the highest particle) resolves,
    # so the period is read from floor pressure probes near the walls, p ~ rho g eta / cosh(k h).
    0.1: (
        "natural10s",
        (
            "tank.length=0.6",
            "tank.height=0.3",
            "fluid.depth=0.06",
            "fluid.surface_slope=0.01",
            "probes.left.kind='pressure'",
            "probes.left.position=[0.03, 0.0]",
            "probes.right.kind='pressure'",
            "probes.right.position=[0.57, 0.0]",
        ),
        0.6,
        0.06,
    ),
}


def linear_period(length: float, depth: float) -> float:
    """T1 from omega^2 = g k tanh(k h), k = pi / L."""
    k = math.pi / length
    return 2 * math.pi / math.sqrt(G * k * math.tanh(k * depth))


def boundary_layer_decay(length: float, depth: float, nu: float = NU) -> float:
    """The laminar estimate of the amplitude decay rate gamma [1/s] (module docstring)."""
    k = math.pi / length
    omega = math.sqrt(G * k * math.tanh(k * depth))
    layers = math.sqrt(nu * omega / 2) * k * ((1 - 2 * depth / length) / math.sinh(2 * k * depth) + 1 / math.pi)
    return layers + 2 * nu * k**2


def natural_run(
    preset: str, l0: float, ratio: float, periods: float, more: tuple[str, ...] = (), suffix: str = ""
) -> Run:
    scene, extra, length, depth = SHAPES[ratio]
    end = round(periods * linear_period(length, depth), 2)
    return make_run(scene, "natural_sloshing.toml", preset, l0, end, extra=extra + more, suffix=suffix)


# The shallow tank's period at 3 mm, what it depends on (default preset): the start (the exactly
# regular lattice, jitter 0, and lattices jittered by 0.1 and 0.2 l0 against the preset's 0.01), the
# shifting coefficient and the density-error weight from the exact lattice, and a tilt twice as large
# (slope 0.02, a/h = 0.1) at 3 and 6 mm: (suffix, l0, extra overrides).
EXACT = "particles.jitter=0.0"
SHALLOW_SENSITIVITY: tuple[tuple[str, float, tuple[str, ...]], ...] = (
    ("_jitter0", 0.003, (EXACT,)),
    ("_jitter0_shift0", 0.003, (EXACT, "method.shifting=0.0")),
    ("_jitter0_shift1", 0.003, (EXACT, "method.shifting=1.0")),
    ("_jitter0_shift10", 0.003, (EXACT, "method.shifting=10.0")),
    ("_jitter0_shift40", 0.003, (EXACT, "method.shifting=40.0")),
    ("_jitter0_gamma0.001", 0.003, (EXACT, "method.gamma=0.001")),
    ("_jitter0_gamma0.05", 0.003, (EXACT, "method.gamma=0.05")),
    ("_jitter0.1", 0.003, ("particles.jitter=0.1",)),
    ("_jitter0.2", 0.003, ("particles.jitter=0.2",)),
    ("_jitter0.1_shift0", 0.003, ("particles.jitter=0.1", "method.shifting=0.0")),
    ("_slope0.02", 0.003, ("fluid.surface_slope=0.02",)),
    ("_jitter0_slope0.02", 0.003, (EXACT, "fluid.surface_slope=0.02")),
    ("_jitter0_slope0.02", 0.006, (EXACT, "fluid.surface_slope=0.02")),
)


def second_order_period(length: float, depth: float, amplitude: float) -> float:
    """T1 of a standing wave of first-mode amplitude a, to second order in a k (Tadjbakhsh & Keller
    1960, J. Fluid Mech. 8): omega = omega_0 [1 + (a k)^2 (9 T^-4 - 12 T^-2 - 3 - 2 T^2) / 64],
    T = tanh(k h). Positive below h/L = 0.3368: a shallow tank's wave of finite height is faster."""
    k = math.pi / length
    t = math.tanh(k * depth)
    correction = (amplitude * k) ** 2 * (9 / t**4 - 12 / t**2 - 3 - 2 * t**2) / 64
    return linear_period(length, depth) / (1 + correction)


def centre_of_mass_period(data: RunData, expected: float) -> float:
    """T1 from the liquid's horizontal centre of mass over the frames (a damped-cosine fit): the
    whole liquid's motion, independent of any probe; mode 1 dominates it (mode n weighs as 1/n^2)."""
    samples = [(t, float(position[:, 0].mean())) for t, position, _, _ in frames(data.path, start=0.05)]
    if len(samples) < 20:
        return math.nan
    time, x = (np.array(v) for v in zip(*samples, strict=True))
    try:
        return fit_period(time, x, expected, 0.0)["period"]
    except (RuntimeError, ValueError, TypeError):
        return math.nan


def tilt_coefficient(length: float, m: int) -> float:
    """c_m of x - L/2 = sum_m c_m sin(k_m (x - L/2)) on [0, L], the antisymmetric sloshing modes,
    k_m = (2m - 1) pi / L: c_m = 4 (-1)^(m+1) / (k_m^2 L)."""
    k = (2 * m - 1) * math.pi / length
    return 4.0 * (-1) ** (m + 1) / (k * k * length)


def first_mode_amplitude(length: float, slope: float) -> float:
    """The sin(k1 (x - L/2)) part of a tilted surface eta = slope (x - L/2)."""
    return slope * tilt_coefficient(length, 1)


def damped_cosine(t: np.ndarray, mean: float, amp: float, decay: float, period: float, phase: float) -> np.ndarray:
    return mean + amp * np.exp(-decay * t) * np.cos(2 * np.pi * t / period + phase)


def fit_period(t: np.ndarray, eta: np.ndarray, expected: float, phase: float) -> dict[str, float]:
    """Least-squares fit of eta = mean + A exp(-decay t) cos(2 pi t / T + phase) to a record.

    The fit starts from the median spacing of the upward mean crossings (or `expected` when those
    are too noisy to give one), so it cannot lock onto the third mode or a slow drift; T is bounded
    to within a factor two of `expected`.
    """
    from scipy.optimize import curve_fit

    rising = np.flatnonzero((eta[:-1] < eta.mean()) & (eta[1:] >= eta.mean()))
    first = float(np.median(np.diff(t[rising]))) if len(rising) > 2 else expected
    first = first if 0.5 * expected < first < 2.0 * expected else expected
    guess = (float(eta.mean()), float(np.ptp(eta) / 2), 0.1, first, phase)
    bounds = ([-np.inf, 0.0, -1.0, 0.5 * expected, -2 * np.pi], [np.inf, np.inf, 50.0, 2.0 * expected, 3 * np.pi])
    params, _ = curve_fit(damped_cosine, t, eta, p0=guess, bounds=bounds, maxfev=20000)
    return {"period": float(params[3]), "amplitude": float(params[1]), "decay": float(params[2])}


def _pressure_mode_fit(data: RunData, length: float, depth: float, expected: float) -> dict[str, float]:
    """The first mode from the two floor pressure probes near the walls: their half difference
    keeps the antisymmetric modes (1, 3, ...; the symmetric mode 2 cancels), and a low-pass filter
    between f1 and f3 (4th-order Butterworth, forward and backward, so no phase shift) leaves the
    first. A tilt of a spacing or less starts the surface as a staircase, rich in higher modes."""
    from scipy.signal import butter, filtfilt

    left, right = data.probes["left"], data.probes["right"]
    grid = np.arange(0.05, min(left.time[-1], right.time[-1]), 0.002)
    signal = 0.5 * (np.interp(grid, right.time, right.values) - np.interp(grid, left.time, left.values))
    k1, k3 = math.pi / length, 3 * math.pi / length
    f1 = math.sqrt(G * k1 * math.tanh(k1 * depth)) / (2 * math.pi)
    f3 = math.sqrt(G * k3 * math.tanh(k3 * depth)) / (2 * math.pi)
    b, a = butter(4, math.sqrt(f1 * f3), fs=1.0 / 0.002)
    try:
        return fit_period(grid, filtfilt(b, a, signal), expected, 0.0)
    except (RuntimeError, ValueError, TypeError):
        return {"period": math.nan, "amplitude": math.nan, "decay": math.nan}


def natural_period(data: RunData) -> dict[str, Any]:
    """Period and decay of the free oscillation from a damped-cosine fit to each elevation probe
    within L/10 of a wall, against linear theory with h the depth the particles actually fill, for L and L - l0."""
    length = float(data.case["tank"]["length"])
    depth = data.n_fluid * data.spacing / (round(length / data.spacing) - 1)  # the mean column height
    exact = linear_period(length, depth)
    effective = linear_period(length - data.spacing, depth)
    fits = {}
    probes = {p["name"]: p for p in data.case.get("probes", [])}
    if all(probes.get(n, {}).get("kind") == "pressure" for n in ("left", "right")):
        fits["antisymmetric"] = _pressure_mode_fit(data, length, depth, exact)
        probes = {}  # the pair is fitted as one signal
    for name, phase in (("left", np.pi), ("right", 0.0)):  # released with the right side up
        if name not in probes:
            continue
        x = float(probes[name]["position"][0]) if name in probes else 0.0
        if min(x, length - x) > 0.1 * length:
            continue  # not near a wall (the 0.6 m tank keeps the file's probe at x = 0.285 m, mid-tank)
        h = data.probes[name]
        keep = np.isfinite(h.values) & (h.time > 0.05)
        try:
            fits[name] = fit_period(h.time[keep], h.values[keep], exact, phase)
        except (RuntimeError, ValueError, TypeError):  # too short or too noisy a record to fit
            fits[name] = {"period": math.nan, "amplitude": math.nan, "decay": math.nan}
    measured = float(np.mean([f["period"] for f in fits.values()]))
    decay = float(np.mean([f["decay"] for f in fits.values()]))
    k = math.pi / length
    return {
        "status": data.status,
        "exact": exact,
        "effective_length": effective,
        "deep_water": 2 * math.pi / math.sqrt(G * k),  # the same tank infinitely deep: the shortest T1
        "depth": depth,
        "measured": measured,
        "error": (measured - exact) / exact,
        "error_effective": (measured - effective) / effective,
        "decay": decay,
        "decay_estimate": boundary_layer_decay(length, depth),
        "fits": fits,
    }


class NaturalPeriod(Study):
    name = "natural_period"

    def _runs(self, plan: Plan) -> dict[tuple[float, float, str], Run]:
        # Every preset at the coarsest spacing, the default at the finer ones too: the paper's
        # methods were 13-14 % short at both 3 and 6 mm in the first release's report, and their
        # pressure-limited steps make a 3 mm run of the shallow tank cost an hour.
        coarsest = max(plan.natural_spacings)
        return {
            (ratio, l0, p): natural_run(p, l0, ratio, plan.natural_periods)
            for ratio in SHAPES
            for l0 in plan.natural_spacings
            for p in PRESETS
            if l0 == coarsest or p == PRESETS[0]
        }

    def _sensitivity(self, plan: Plan) -> dict[tuple[str, float], Run]:
        """The SHALLOW_SENSITIVITY runs by (suffix, l0)."""
        if plan.quick:  # the 3 mm runs are the point; the quick report has none
            return {}
        periods = plan.natural_periods
        return {
            (suffix, l0): natural_run(PRESETS[0], l0, 0.1, periods, extra, suffix)
            for suffix, l0, extra in SHALLOW_SENSITIVITY
        }

    def runs(self, plan: Plan) -> list[Run]:
        return list(self._runs(plan).values()) + list(self._sensitivity(plan).values())

    def _lattice_figure(self, ctx: Context, time: float = 4.0) -> str:
        """The particles under the surface at mid-tank, 3 mm, slope 0.01, at `time`: from the exact
        lattice with and without shifting, and the default (a start jittered by 0.01 l0)."""
        sensitivity = self._sensitivity(ctx.plan)
        picked = {
            "particles.jitter = 0 (exact lattice)": sensitivity.get(("_jitter0", 0.003)),
            "particles.jitter = 0, method.shifting = 0": sensitivity.get(("_jitter0_shift0", 0.003)),
            "default (particles.jitter = 0.01)": self._runs(ctx.plan).get((0.1, 0.003, PRESETS[0])),
        }
        fig, axes = figure(7.5, 4.2, nrows=3, sharex=True)
        for ax, (label, run) in zip(axes, picked.items(), strict=True):
            if run is None:
                continue
            t, position, _, pressure = min(frames(ctx.get(run).path), key=lambda frame: abs(frame[0] - time))
            keep = (position[:, 0] > 0.24) & (position[:, 0] < 0.36) & (position[:, 1] > 0.035)
            ax.scatter(position[keep, 0], position[keep, 1], c=pressure[keep], s=4, cmap="viridis", vmin=0, vmax=300)
            ax.set_aspect("equal")
            ax.set_title(f"{label}, t = {t:.2f} s (colour: pressure, 0-300 Pa)", fontsize="small", loc="left")
        axes[-1].set_xlabel("x [m]")
        return save(fig, ctx.figures, "natural_period_lattice.png")

    def analyse(self, ctx: Context) -> str:
        runs = self._runs(ctx.plan)
        rows, result = [], {}
        fitted: dict[str, dict[str, Any]] = {}  # natural_period() of each run, for the sensitivity table
        fig, axes = figure(7.5, 3.0 * len(SHAPES), nrows=len(SHAPES), squeeze=False)
        plotted = max(ctx.plan.natural_spacings)  # where every preset ran
        for (ratio, l0, preset), run in runs.items():
            data = ctx.get(run)
            nat = natural_period(data)
            fitted[run.name] = dict(nat)
            if data.status != "completed":  # a fit to a run stopped within a period or two means nothing
                nat.update(measured=math.nan, error=math.nan, error_effective=math.nan, decay=math.nan)
            result[run.name] = {"h_over_L": ratio, "spacing": l0, "preset": preset, **nat}
            rows.append(
                [
                    f"{ratio:g}",
                    f"{l0 * 1000:g}",
                    preset,
                    data.outcome(),
                    f"{nat['measured']:.4f}",
                    f"{nat['exact']:.4f} ({pct(nat['error'])})",
                    f"{nat['effective_length']:.4f} ({pct(nat['error_effective'])})",
                    f"{nat['decay']:.3f}",
                    f"{nat['decay_estimate']:.4f}",
                ]
            )
            if l0 == plotted:
                ax = axes[list(SHAPES).index(ratio), 0]
                h = data.probes["right"]
                scale = 1e-3 if h.units == "Pa" else 1e3
                ax.plot(h.time, scale * h.values, lw=0.8, label=f"{preset}: T1 = {nat['measured']:.4f} s")
                ax.set_title(
                    f"h/L = {ratio:g}, l0 = {l0 * 1000:g} mm, probe near the right wall; "
                    f"theory T1 = {nat['exact']:.4f} s",
                    fontsize="small",
                    loc="left",
                )
                pressure = h.units == "Pa"
                ax.set_ylabel("floor pressure [kPa]" if pressure else "surface height [mm]")
                ax.legend(fontsize="x-small")
        axes[-1, 0].set_xlabel("t [s]")
        png = save(fig, ctx.figures, "natural_period.png")
        sensitivity_rows, spread = [], 0.0  # spread: the largest |centre-of-mass T1 - probe T1| / T1
        reference = runs.get((0.1, 0.003, PRESETS[0]))
        cases = ([reference] if reference else []) + list(self._sensitivity(ctx.plan).values())
        for run in cases:
            data = ctx.get(run)
            nat = fitted.get(run.name) or natural_period(data)
            slope = float(data.case["fluid"].get("surface_slope", 0.0))
            length = float(data.case["tank"]["length"])
            second = second_order_period(length, nat["depth"], first_mode_amplitude(length, slope))
            result[run.name] = {"h_over_L": 0.1, "spacing": data.spacing, "preset": PRESETS[0], **nat}
            result[run.name]["second_order"] = second
            centre = centre_of_mass_period(data, nat["exact"])
            result[run.name]["centre_of_mass_period"] = centre
            spread = max(spread, abs(centre - nat["measured"]) / nat["exact"])
            changed = [
                o for o in run.overrides if o.split("=")[0] in ("method.shifting", "particles.jitter", "method.gamma")
            ]
            sensitivity_rows.append(
                [
                    f"{data.spacing * 1000:g}",
                    f"{slope:g}",
                    ", ".join(f"`{o}`" for o in changed) or "default",
                    data.outcome(),
                    f"{nat['measured']:.4f}",
                    f"{nat['exact']:.4f} ({pct(nat['error'])})",
                    f"{second:.4f} ({pct((nat['measured'] - second) / second)})",
                    f"{centre:.4f} ({pct((centre - nat['exact']) / nat['exact'])})",
                    f"{nat['decay']:.3f}",
                ]
            )
        lattice_png = self._lattice_figure(ctx) if len(sensitivity_rows) > 1 else ""
        ctx.results[self.name] = result
        return "\n".join(
            [
                "## Natural sloshing period and decay\n",
                "`cases/natural_sloshing.toml`: free sloshing from a tilted surface, no excitation, adaptive step. "
                "h/L = 0.5 is the file as is (0.3 m tank, 0.15 m deep, dy/dx = 1/15, a/h = 0.067); h/L = 0.1 is a "
                "0.6 m tank 0.06 m deep tilted by 1/100 (a/h = 0.05; `tank.length=0.6`, `tank.height=0.3`, "
                "`fluid.depth=0.06`, `fluid.surface_slope=0.01`), whose surface moves less than a spacing, so its "
                "probes are moved to the floor 3 cm from each wall and read pressure (p ~ rho g eta / cosh(k h)). "
                f"Each run lasts {ctx.plan.natural_periods:g} linear periods. The period and the decay rate are a "
                "damped-cosine fit to each probe within L/10 of a wall (mean of those); for the floor pressures, to "
                "their half difference (the antisymmetric modes) low-passed between the first and third mode's "
                "frequencies, as the small tilt starts the surface as a staircase of whole particles, rich in "
                "higher modes. "
                "Theory: omega^2 = g k tanh(k h), k = pi/L, "
                "with the depth the particles fill (the tilted lattice keeps whole particles), and with the "
                "effective length L - l0 (the fluid fills [l0/2, L - l0/2]). The boundary-layer decay is an "
                "estimate of the physical (laminar, no-slip) damping: gamma = sqrt(nu omega/2) k "
                "[(1 - 2h/L)/sinh(2kh) + 1/pi] + 2 nu k^2 (Stokes layers on the floor and end walls, after "
                "Keulegan 1959; see `scripts/validation/natural_period.py`). "
                "An earlier version of this scene tilted the shallow tank by 1/30 (a/h = 0.17, an Ursell "
                "number near 17): the wave steepened into a bore running to and fro, not a linear standing wave, "
                "and gave -2.8 % at 3 mm and no fit at 6 mm; the small tilt tests linear theory. "
                "The koshizuka-oka-1996 runs with the adaptive step blow up: their pressures grow to "
                "MPa and the step shrinks until it falls below 1/1000 of the gravity-limited one, which stops them "
                "as diverged.\n",
                table(
                    [
                        "h/L",
                        "l0 [mm]",
                        "preset",
                        "status",
                        "fitted T1 [s]",
                        "theory, L [s]",
                        "theory, L - l0 [s]",
                        "fitted decay [1/s]",
                        "boundary-layer estimate [1/s]",
                    ],
                    rows,
                ),
                f"\n![natural sloshing]({png})\n",
                *(_sensitivity_text(sensitivity_rows, spread, lattice_png) if len(sensitivity_rows) > 1 else []),
            ]
        )


def _sensitivity_text(rows: list[list[str]], spread: float, lattice_png: str) -> list[str]:
    return [
        "### The shallow tank at 3 mm: what its period depends on\n",
        "From the exactly regular lattice the shallow tank at 3 mm from the 1/100 tilt gave a period 4.6 % "
        "short of linear theory, "
        "which is why the default preset starts from a lattice jittered by 0.01 l0 (`particles.jitter`: each "
        "particle moved by up to that many l0 in x and y, seeded). The same scene with one thing changed at a "
        "time (default preset otherwise): the start (`particles.jitter` 0, the exact lattice, and 0.1, 0.2), "
        "from the exact lattice the shifting coefficient `method.shifting` (20 in the preset) and the "
        "density-error weight `method.gamma`, and a tilt twice as large (slope 0.02, a first-mode amplitude "
        "of 4.9 mm, a/h = 0.08). The second-order "
        "reference is Tadjbakhsh & Keller's (1960) amplitude correction of the standing wave's frequency, "
        "(a k)^2 (9 T^-4 - 12 T^-2 - 3 - 2 T^2) / 64 with T = tanh(k h): -0.2 % on the period at slope 0.01, "
        "-0.9 % at 0.02 (the expansion is rough here, as the Ursell number a / (h (k h)^2) is near 1).\n",
        table(
            [
                "l0 [mm]",
                "slope",
                "changed",
                "status",
                "fitted T1 [s]",
                "linear theory [s]",
                "second order [s]",
                "centre of mass T1 [s] (vs linear)",
                "fitted decay [1/s]",
            ],
            rows,
        ),
        "",
        "The centre-of-mass column fits the liquid's mean horizontal position instead of the floor pressures:"
        f" the same answer within {100 * spread:.1f} %, so the period is the liquid's, not a probe's. From a "
        "perfect lattice, any shifting at all moves the period by several per cent, and not in proportion to "
        "its coefficient. From a lattice perturbed at all, the same scene is within 1.5 % with or without "
        "shifting (either measure): a jitter of 0.01 l0 (30 micrometres) is enough. The defect belongs to the"
        " exactly regular start, which shifting then keeps in order, and the default start avoids it (the "
        "paper's presets keep the paper's exact lattice, so their runs in this report are the same). The "
        "price of the jittered start is damping: the fitted decay is 0.062 /s against 0.008 /s from the exact "
        "lattice, 0.056 /s from a jitter of 0.1 without shifting, so not the shifting's (in the deep tank at "
        "3 mm: 0.026 /s against 0.015 /s before, table above); where it comes from is not measured here. "
        "The 1/100 tilt raises "
        "the surface by one spacing at the walls, so the start is a staircase of three particle levels, and "
        "from a perfect lattice the floor pressures move in steps as whole rows of particles do. Neither the "
        "shifting of the surface rows nor that of the particles next to the walls is the cause on its own "
        "(removing either, in a trial of the code not kept, left -4.0 % and -3.9 %), and neither is the "
        "weight of the density-error source (`method.gamma`, in the table). With shifting the lattice domains"
        " are stretched on average (the second moment of the weights, sum w dx^2 / sum w dy^2, is 1.03-1.04 "
        "in the interior from t = 2 s on, against 1.00 without shifting), which makes the MPS Laplacian and "
        "divergence anisotropic; but neither a PPE Laplacian whose pair weights make every complete "
        "neighbourhood's second moment isotropic (-4.7 % at 3 mm, -0.7 % at 6 mm) nor a divergence corrected "
        "with the gradient's matrix (-4.5 %; -2.9 % at 6 mm) brings the period back (trials of the code, not "
        "kept). With shifting, the particles keep (from a jittered start: regain) lattice domains, square or "
        "sheared; without it they become amorphous (figure). At twice the tilt the probes' period is within 2"
        " % of linear theory at both spacings and within 1 % of the second-order one.\n",
        f"![particles under the surface at mid-tank, 3 mm]({lattice_png})\n",
    ]
