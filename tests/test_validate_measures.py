"""The measures of the validation studies (scripts/validation/) on signals whose answer is known,
and the names of the runs the full report reuses."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPTS = Path(__file__).resolve().parent.parent / "scripts"


@pytest.fixture(scope="module")
def validation():
    sys.path.insert(0, str(SCRIPTS))
    import validate
    from validation import dam_break, natural_period, runner

    return {"validate": validate, "dam_break": dam_break, "natural_period": natural_period, "runner": runner}


def test_period_fit_finds_the_first_mode_under_the_third_and_noise(validation):
    t = np.arange(0.0, 3.3, 2.6e-4)
    period, decay = 0.66, 0.4
    rng = np.random.default_rng(1)
    eta = (
        0.15
        + 0.008 * np.exp(-decay * t) * np.cos(2 * np.pi * t / period)
        + 0.001 * np.cos(2 * np.pi * t / 0.33)  # third mode, about a ninth of the first
        + 0.0005 * rng.standard_normal(len(t))
    )
    fit = validation["natural_period"].fit_period(t, eta, expected=0.6473, phase=0.0)
    # The undamped third mode outlasts the first and biases the fit by about 0.2 %.
    assert fit["period"] == pytest.approx(period, rel=5e-3)
    assert fit["decay"] == pytest.approx(decay, rel=0.1)


def test_linear_period_and_boundary_layer_estimate(validation):
    natural = validation["natural_period"]
    assert natural.linear_period(0.3, 0.15) == pytest.approx(0.6473, rel=1e-3)  # cases/natural_sloshing.toml
    gamma = natural.boundary_layer_decay(0.3, 0.15)
    assert 0.0 < gamma < 0.05  # laminar water: far below a percent of omega per second


def test_front_rms_is_zero_on_the_reference_and_the_offset_beside_it(validation):
    dam = validation["dam_break"]
    ref_t, ref_z = dam.read_reference(dam.MM_SETS["half-inch table"])
    assert dam.front_rms(ref_t, ref_z, dam.MM_SETS["half-inch table"]) == pytest.approx(0.0, abs=1e-12)
    assert dam.front_rms(ref_t, ref_z + 0.1, dam.MM_SETS["half-inch table"]) == pytest.approx(0.1)


def test_observed_order_of_a_first_order_error(validation):
    slope = validation["runner"].slope
    spacing = [0.006, 0.004, 0.003, 0.002]
    assert slope(spacing, [0.5 * h for h in spacing]) == pytest.approx(1.0)
    assert slope(spacing, [3.0 * h**2 for h in spacing]) == pytest.approx(2.0)
    assert math.isnan(slope([0.003], [0.1]))


def test_the_full_plan_names_the_runs_already_made(validation):
    validate, runner = validation["validate"], validation["runner"]
    runs = {r.name: r for r in validate.all_runs(runner.FULL, validate.studies())}
    for case in (1, 2):
        for preset in ("zhang-wan-2012", "consistent"):
            fixed = runs[f"case{case}_{preset}_3mm_dtp0.0002_t8"]
            adaptive = runs[f"case{case}_{preset}_3mm_adaptive_t8"]
            assert not fixed.adaptive and adaptive.adaptive
            assert fixed.case().dt == pytest.approx(2e-4 * fixed.case().motion.period)
            assert adaptive.case().dt is None
            assert fixed.case().method.preset == adaptive.case().method.preset == preset
            assert fixed.case().time.end == adaptive.case().time.end == 8.0
    # The case files' own preset and step need no override; the paper's method is one preset away.
    assert runs["case1_consistent_3mm_dtp0.0002_t8"].overrides == ("time.dt_per_period=0.0002", "time.end=8.0")
    assert runs["case1_zhang-wan-2012_3mm_dtp0.0002_t8"].overrides == (
        "method.preset='zhang-wan-2012'",
        "time.dt_per_period=0.0002",
        "time.end=8.0",
    )


def test_every_run_resolves_and_has_a_cost(validation):
    validate, runner = validation["validate"], validation["runner"]
    for plan in (runner.FULL, runner.QUICK):
        runs = validate.all_runs(plan, validate.studies())
        assert len({r.name for r in runs}) == len(runs)
        for run in runs[:: max(1, len(runs) // 20)]:
            case = run.case()
            assert case.time.end > 0
            assert runner.estimated_steps(case) > 0


def test_linear_tank_response_tilts_under_a_steady_push_and_rings_at_the_first_period(validation):
    """Linear sloshing under a ground acceleration: a slow ramp to a steady a gives the tilted
    surface -a (x - L/2) / g and the force -M a; a short pulse leaves the wall elevation ringing at
    the first natural period 2 pi / sqrt(g k1 tanh(k1 h))."""
    sys.path.insert(0, str(SCRIPTS))
    from validation.seismic import linear_tank_response

    length, depth, a = 2.0, 0.6, 0.3
    t = np.arange(0.0, 40.0, 0.02)
    ramp = a * np.where(t < 30.0, 0.5 * (1 - np.cos(np.pi * np.minimum(t, 30.0) / 30.0)), 1.0)
    # 200 modes: at a wall the series of x - L/2 converges like 1/modes (30 modes: 0.7 % short).
    (left, right), force = linear_tank_response(t, ramp, length, depth, [0.0, 1.5], modes=200)
    assert left[-1] == pytest.approx(a / 9.81 * 1.0, rel=2e-3)  # x - L/2 = -1 m
    assert right[-1] == pytest.approx(-a / 9.81 * 0.5, rel=2e-3)
    assert force[-1] == pytest.approx(-1000.0 * length * depth * a, rel=1e-3)

    t = t[:1000]
    pulse = np.where(t < 0.05, 1.0, 0.0)
    (wall,), _ = linear_tank_response(t, pulse, length, depth, [0.0], modes=1)
    i = np.flatnonzero(np.diff(np.sign(wall[1:])) != 0) + 1  # wall[i] and wall[i + 1] differ in sign
    crossings = t[i] - wall[i] * (t[i + 1] - t[i]) / (wall[i + 1] - wall[i])
    k1 = math.pi / length
    assert np.median(np.diff(crossings)) * 2 == pytest.approx(
        2 * math.pi / math.sqrt(9.81 * k1 * math.tanh(k1 * depth)), rel=1e-3
    )


def test_second_order_standing_wave_period_changes_sign_at_the_critical_depth(validation):
    """Tadjbakhsh & Keller's amplitude correction vanishes at h/L = 0.3368 (tanh(k h) = 0.7849),
    shortens the period of a shallower tank's wave and lengthens a deeper one's, as a^2."""
    natural = validation["natural_period"]
    length, a = 0.6, 0.005
    linear = natural.linear_period
    assert natural.second_order_period(length, 0.3368 * length, a) == pytest.approx(
        linear(length, 0.3368 * length), rel=2e-5
    )
    # omega / omega_0 - 1 = T_0 / T - 1 is the correction itself, proportional to a^2.
    shallow = linear(length, 0.06) / natural.second_order_period(length, 0.06, a) - 1
    assert shallow > 0.0
    assert linear(length, 0.06) / natural.second_order_period(length, 0.06, 2 * a) - 1 == pytest.approx(4 * shallow)
    assert natural.second_order_period(length, 0.3, a) > linear(length, 0.3)
    assert natural.first_mode_amplitude(0.6, 0.02) == pytest.approx(4 * 0.02 * 0.6 / math.pi**2)
