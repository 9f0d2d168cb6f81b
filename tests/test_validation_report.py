"""The quick validation report, end to end (about 10 core-minutes: `pytest -m validation`).

Runs `scripts/validate.py --quick` into a temporary folder and checks that the paper's improved MPS
(preset zhang-wan-2012) keeps the advantages over the standard MPS (koshizuka-oka-1996) the full
report (docs/validation.md) measures, at the quick mode's coarse spacing.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "validate.py"
IMPROVED, STANDARD = "zhang-wan-2012", "koshizuka-oka-1996"


@pytest.mark.validation
def test_quick_report_keeps_the_improved_methods_advantages(tmp_path):
    docs = tmp_path / "docs"
    subprocess.run(
        [sys.executable, str(SCRIPT), "--quick", "--work", str(tmp_path / "runs"), "--docs", str(docs)], check=True
    )
    assert (docs / "validation.md").read_text().startswith("# Validation and stability report")
    results = json.loads((docs / "validation" / "results.json").read_text())
    improved, standard = results["hydrostatic"][IMPROVED], results["hydrostatic"][STANDARD]
    assert improved["status"] == "completed" and improved["false_surface"] == 0.0
    # The standard MPS blows up here in slow motion at a time that round-off decides (the same code:
    # t = 0.526 s at the CG tolerance 1e-8, 0.141 s at 0.9e-8). Gone before the 0.5 s window, it has
    # no still state to compare, and that it diverged is the improved method's lead.
    standard_gone = standard["status"] == "diverged" and math.isnan(standard["bottom"]["spread"])
    if not standard_gone:
        assert improved["bottom"]["spread"] * 10 < standard["bottom"]["spread"]
        assert standard["false_surface"] > 0.0
    assert abs(improved["bottom"]["error"]) < 0.1  # first order in l0: +7 % at the quick 6 mm
    dam = results["dam_break"]
    assert dam[IMPROVED]["rms"]["half-inch table"] < 0.25
    p1 = results["stability"]["p1"]
    assert p1[IMPROVED]["roughness"] < p1[STANDARD]["roughness"]
    gamma = results["gamma"]
    assert gamma["0.001"]["roughness"] < gamma["1.0"]["roughness"]
