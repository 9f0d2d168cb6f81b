"""Where the standard MPS fails and the improved one holds (Zhang & Wan 2012, section 2).

The same still-water tank is run with the paper's improved method (preset zhang-wan-2012) and
with the standard one (preset koshizuka-oka-1996: Koshizuka kernel, min gradient, gamma = 1,
number-density surface test); every other setting is shared. The tests fail if the improved method
loses its two sharpest advantages, measured in docs/validation.md: a floor pressure without
step-to-step noise, and no free-surface particles inside the fluid. (Measured on this tank over
0.6-1.2 s: floor std 4 Pa against 946 Pa, and 0 against 44 false-surface particles on average; the
tests use 0.3-0.7 s to stay short.)
"""

from __future__ import annotations

import numpy as np
import pytest

from .conftest import run_still_water

IMPROVED = ("method.preset='zhang-wan-2012'",)
STANDARD = ("method.preset='koshizuka-oka-1996'",)
SETTLE, END = 0.3, 0.7  # s


def still_water(overrides: tuple[str, ...]) -> dict[str, np.ndarray | float]:
    run = run_still_water(overrides, SETTLE, END)
    rho_g_h = run.case.fluid.density * run.case.fluid.gravity * run.case.still_depth
    return {"bottom": np.array(run.bottom), "false_surface": np.array(run.deep_surface), "rho_g_h": rho_g_h}


@pytest.fixture(scope="module")
def methods():
    return {"improved": still_water(IMPROVED), "standard": still_water(STANDARD)}


def test_improved_floor_pressure_is_quiet_where_the_standard_one_is_noisy(methods):
    improved, standard = methods["improved"], methods["standard"]
    rho_g_h = improved["rho_g_h"]
    assert improved["bottom"].mean() == pytest.approx(rho_g_h, rel=0.05)
    assert improved["bottom"].std() < 0.05 * rho_g_h
    assert standard["bottom"].std() > 10 * improved["bottom"].std()


def test_improved_surface_test_flags_nothing_inside_the_fluid(methods):
    assert methods["improved"]["false_surface"].max() == 0
    assert methods["standard"]["false_surface"].mean() > 5
