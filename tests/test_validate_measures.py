"""The measures of scripts/validate.py on signals whose answer is known."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "validate.py"


@pytest.fixture(scope="module")
def validate():
    spec = importlib.util.spec_from_file_location("validate", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules["validate"] = module
    spec.loader.exec_module(module)
    return module


def test_period_fit_finds_the_first_mode_under_the_third_and_noise(validate):
    t = np.arange(0.0, 3.3, 2.6e-4)
    period, decay = 0.66, 0.4
    rng = np.random.default_rng(1)
    eta = (
        0.15
        + 0.008 * np.exp(-decay * t) * np.cos(2 * np.pi * t / period)
        + 0.001 * np.cos(2 * np.pi * t / 0.33)  # third mode, about a ninth of the first
        + 0.0005 * rng.standard_normal(len(t))
    )
    fit = validate.fit_period(t, eta, expected=0.6473, phase=0.0)
    # The undamped third mode outlasts the first and biases the fit by about 0.2 %.
    assert fit["period"] == pytest.approx(period, rel=5e-3)
    assert fit["decay"] == pytest.approx(decay, rel=0.1)


def test_front_rms_is_zero_on_the_reference_and_the_offset_beside_it(validate):
    ref_t, ref_z = validate.read_reference(validate.MM_SETS["half-inch table"])
    assert validate.front_rms(ref_t, ref_z, validate.MM_SETS["half-inch table"]) == pytest.approx(0.0, abs=1e-12)
    assert validate.front_rms(ref_t, ref_z + 0.1, validate.MM_SETS["half-inch table"]) == pytest.approx(0.1)


def test_observed_order_of_a_first_order_error(validate):
    spacing = [0.006, 0.004, 0.003, 0.002]
    assert validate.slope(spacing, [0.5 * h for h in spacing]) == pytest.approx(1.0)
    assert validate.slope(spacing, [3.0 * h**2 for h in spacing]) == pytest.approx(2.0)
    assert math.isnan(validate.slope([0.003], [0.1]))
