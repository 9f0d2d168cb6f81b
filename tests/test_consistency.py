"""The consistent core (issue 8): what the default method fixes, each as a test that fails if it breaks.

- The corrected gradient is exact for a linear pressure on an affinely strained lattice; the
  paper's (p_i + p_j) gradient and the standard min gradient are not, by about twice the strain.
  Acting on rho g, that error is the extra gravity that made the paper's sloshing 13 % too fast.
- Free sloshing at a coarse spacing has the natural period of linear theory within 3 %.
- Still water at a time step the paper's method cannot take stays still, with the floor at rho g h.
- An open-tank splash loses particles and still completes, with each escape recorded.
"""

from __future__ import annotations

import math

import h5py
import numpy as np
import pytest
from click.testing import CliRunner
from scipy.optimize import curve_fit

from mps_cli import motion
from mps_cli.case import load_case, parse_case
from mps_cli.cli import main
from mps_cli.neighbors import find_neighbors
from mps_cli.operators import GRADIENTS, KERNELS, corrected_gradient, density_surface_divergence, gradient, weight
from mps_cli.run import make_solver

from .conftest import CASES

L0 = 0.01
RE = 2.1 * L0
KERNEL = KERNELS["zhang-wan"]
STRAINS = {
    "compressed 5 % vertically": ((1.0, 0.0), (0.0, 0.95)),
    "stretched and compressed 5 %": ((1.05, 0.0), (0.0, 0.95)),
    "sheared 0.1": ((1.0, 0.1), (0.0, 1.0)),
    "general": ((1.1, 0.05), (0.0, 0.9)),
}
EXACT = np.array([300.0, -9810.0])  # grad p of p = rho g (0.5 - y) + 300 x, Pa/m


def strained_lattice(strain) -> tuple[np.ndarray, int, float]:
    """A 17 x 17 square lattice mapped by the matrix `strain`; positions, centre index, and the
    n0 of the unstrained lattice (what the solver divides by)."""
    i, j = np.meshgrid(np.arange(-8, 9), np.arange(-8, 9))
    square = np.stack([i.ravel(), j.ravel()], axis=1).astype(float) * L0
    centre = int(np.flatnonzero((i.ravel() == 0) & (j.ravel() == 0))[0])
    r = np.hypot(*(square - square[centre]).T)
    n0 = sum(weight(KERNEL, float(x), RE) for x in r if 0.0 < x < RE)
    return square @ np.array(strain).T, centre, n0


def centre_gradients(strain) -> dict[str, np.ndarray]:
    pos, centre, n0 = strained_lattice(strain)
    p = 1000.0 * 9.81 * (0.5 - pos[:, 1]) + 300.0 * pos[:, 0]
    nl = find_neighbors(pos, len(pos), RE)
    count = len(pos)
    out = {
        form: gradient(pos, p, nl.offsets, nl.indices, count, KERNEL, RE, n0, GRADIENTS[form])[centre]
        for form in ("sum", "min")
    }
    no_ghost, no_gradient = np.zeros(count, np.bool_), np.zeros((count, 2))
    n, *_, pair_w_r2 = density_surface_divergence(
        pos, np.zeros_like(pos), nl.offsets, nl.indices, count, KERNEL, RE, n0
    )
    out["corrected"] = corrected_gradient(
        pos, p, nl.offsets, nl.indices, count, pair_w_r2, n, 0.2, no_ghost, no_gradient, False
    )[centre]
    return out


@pytest.mark.parametrize("strain", list(STRAINS.values()), ids=list(STRAINS))
def test_default_gradient_is_exact_on_a_strained_lattice(strain):
    assert parse_case("").method.gradient == "corrected"
    assert centre_gradients(strain)["corrected"] == pytest.approx(EXACT, rel=0.01)


def test_papers_gradient_errs_in_proportion_to_the_strain():
    """Measured: 5 % vertical compression makes the sum and min gradients of rho g 9.8 % too
    large; a shear of 0.1 leaks 2.3 % of rho g into the horizontal component."""
    compressed = centre_gradients(STRAINS["compressed 5 % vertically"])
    sheared = centre_gradients(STRAINS["sheared 0.1"])
    for form in ("sum", "min"):
        assert compressed[form][1] / EXACT[1] == pytest.approx(1.098, abs=0.005)
        assert (sheared[form][0] - EXACT[0]) / -EXACT[1] == pytest.approx(-0.023, abs=0.002)
    assert parse_case('[method]\npreset = "zhang-wan-2012"\n').method.gradient == "sum"


def test_free_sloshing_has_the_natural_period_of_linear_theory():
    """cases/natural_sloshing.toml at l0 = 6 mm (50 x 25 particles) for 1.5 s, adaptive dt: the
    fluid's centre of mass x follows a damped cosine whose period is within 3 % of
    omega^2 = g k tanh(k h), k = pi / L. Measured: -1.7 % (-1.7 % from the exact lattice too), most
    of it the wall particles on the tank boundary, which leave the liquid L - l0 long."""
    case = load_case(CASES / "natural_sloshing.toml", ["particles.spacing=0.006", "time.end=1.5"])
    assert case.dt is None
    solver = make_solver(case)
    nf = solver.n_fluid
    times, centre = [], []
    while solver.time < case.time.end - 1e-12:
        solver.step(until=case.time.end)
        times.append(solver.time)
        centre.append(motion.to_tank(solver.particles.position[:nf], solver.tank)[:, 0].mean())
    t, x = np.array(times), np.array(centre)
    k = math.pi / case.tank.length
    theory = 2.0 * math.pi / math.sqrt(case.fluid.gravity * k * math.tanh(k * case.still_depth))

    def damped(t, mean, amplitude, decay, period, phase):
        return mean + amplitude * np.exp(-decay * t) * np.cos(2.0 * math.pi * t / period + phase)

    fits = []
    for phase in (0.0, 0.5 * math.pi, math.pi, -0.5 * math.pi):  # the best of four starts
        start = [x.mean(), 0.5 * (x.max() - x.min()), 0.1, theory, phase]
        fitted, _ = curve_fit(damped, t, x, p0=start, maxfev=20000)
        fits.append((float(np.sum((damped(t, *fitted) - x) ** 2)), fitted))
    fitted = min(fits, key=lambda fit: fit[0])[1]
    assert fitted[3] == pytest.approx(theory, rel=0.03)
    assert 0.0 < fitted[2] < 0.5  # decays, slowly (0.02-0.03/s measured)


def still_tank(tmp_path, preset: str, dt: float):
    """Still water 0.3 m deep at l0 = 10 mm, fixed dt, 1 s; returns (exit code, file)."""
    path = tmp_path / "deep.toml"
    path.write_text(
        "[tank]\nlength = 0.3\nheight = 0.4\n[fluid]\ndepth = 0.3\n[particles]\nspacing = 0.01\n"
        '[motion]\nkind = "none"\n[time]\nend = 1.0\n'
        '[[probes]]\nname = "floor"\nposition = [0.15, 0.0]\n[output]\nframe_interval = 0.5\n'
    )
    out = tmp_path / f"{preset}.h5"
    args = ["run", str(path), "-o", str(out), "-q", "--set", f"time.dt={dt}", "--set", f"method.preset='{preset}'"]
    return CliRunner().invoke(main, args).exit_code, out


def test_still_water_at_a_large_time_step(tmp_path):
    """dt = 2 ms at l0 = 10 mm is the issue's 1 ms at 5 mm scaled (dt_crit ~ l0): the paper's
    method diverges within 0.2 s (measured), the default keeps the water still."""
    code, out = still_tank(tmp_path, "consistent", 2e-3)
    assert code == 0
    with h5py.File(out, "r") as f:
        t, floor = f["probes/time"][:], f["probes/floor"][:]
        assert floor[t > 0.5].mean() == pytest.approx(1000.0 * 9.81 * 0.3, rel=0.02)
        assert np.abs(f["frames/velocity"][-1]).max() < 0.02  # m/s; 0.003 measured
    code, out = still_tank(tmp_path, "zhang-wan-2012", 2e-3)
    assert code == 1
    with h5py.File(out, "r") as f:
        assert f.attrs["status"] == "diverged"


def test_an_open_tank_splash_loses_particles_and_completes(tmp_path):
    """A low open tank swayed at resonance throws liquid over its rim (78 particles measured): each
    one leaves the computation with its time and last position kept, and the run completes."""
    path = tmp_path / "splash.toml"
    path.write_text(
        "[tank]\nlength = 0.2\nheight = 0.05\nclosed = false\n[fluid]\ndepth = 0.03\n[particles]\nspacing = 0.005\n"
        '[motion]\nkind = "sway"\namplitude = 0.03\nperiod = 0.7\n[time]\nend = 1.2\n'
        '[[probes]]\nname = "right"\nposition = [0.2, 0.01]\n[output]\nframe_interval = 0.05\n'
    )
    out = tmp_path / "splash.h5"
    result = CliRunner().invoke(main, ["run", str(path), "-o", str(out), "-q"])
    assert result.exit_code == 0, result.output
    with h5py.File(out, "r") as f:
        assert f.attrs["status"] == "completed"
        escape = f["particles/escape_time"][:]
        gone = np.flatnonzero(~np.isnan(escape))
        assert gone.size >= 1
        assert f["diagnostics/n_escaped"][-1] == gone.size
        frames_t, positions = f["frames/time"][:], f["frames/position"][:]
        first = gone[np.argmin(escape[gone])]
        after = np.flatnonzero(frames_t > escape[first] + 1e-9)
        assert after.size >= 2  # frozen at its last position from then on
        assert np.all(positions[after, first] == positions[after[0], first])
    info = CliRunner().invoke(main, ["info", str(out)])
    assert f"escaped    {gone.size} fluid particles left the computation" in info.output
