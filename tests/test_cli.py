"""The command line: a short smoke run of every case file, `mps check`, and bad input (exit 2)."""

from __future__ import annotations

import re

import h5py
import pytest
from click.testing import CliRunner

from mps_cli.case import load_case
from mps_cli.cli import main

from .conftest import CASES

CASE_FILES = sorted(CASES.glob("*.toml"))


def test_there_are_case_files():
    names = {p.name for p in CASE_FILES}
    assert {"case1.toml", "case2.toml", "hydrostatic.toml", "dam_break.toml"} <= names


@pytest.mark.parametrize("path", CASE_FILES, ids=lambda p: p.name)
def test_every_case_runs_a_few_steps(path, tmp_path):
    case = load_case(path)
    out = tmp_path / "smoke.h5"
    # Adaptive: liquid at rest takes the force-limited step, force_factor sqrt(l0 / g) (5 ms at a
    # 10 cm spacing, 0.9 ms at 3 mm); three of those are a few steps.
    first_step = min(case.time.dt_max, case.time.force_factor * (case.particles.spacing / case.fluid.gravity) ** 0.5)
    end = 3 * case.dt if case.dt is not None else 3 * first_step
    result = CliRunner().invoke(main, ["run", str(path), "-o", str(out), "--end-time", repr(end), "-q"])
    assert result.exit_code == 0, result.output
    with h5py.File(out, "r") as f:
        assert f.attrs["status"] == "completed"
        steps = f["diagnostics/time"].shape[0]
        assert steps == 3 if case.dt is not None else steps >= 2
        assert f["diagnostics/time"][-1] == pytest.approx(end)
        for probe in case.probes:  # a force probe stores three series, NAME.fx, NAME.fy, NAME.moment
            names = [f"{probe.name}.{c}" for c in ("fx", "fy", "moment")] if probe.kind == "force" else [probe.name]
            for name in names:
                assert f[f"probes/{name}"].shape[0] == steps


@pytest.mark.parametrize("path", CASE_FILES, ids=lambda p: p.name)
def test_every_case_file_cites_its_source(path):
    head = path.read_text().splitlines()[0]
    assert head.startswith("#") and re.search(r"\((19|20)\d\d\)", path.read_text())  # "Author (year)"


def test_check_prints_counts_and_the_resolved_case():
    result = CliRunner().invoke(main, ["check", str(CASES / "case1.toml"), "--set", "motion.period=1.7"])
    assert result.exit_code == 0, result.output
    assert "3980 fluid, 600 wall, 1224 dummy, 5804 in all" in result.output
    assert "period = 1.7" in result.output
    assert "collision_distance" in result.output  # defaults are filled in


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["check", "missing.toml"], "does not exist"),
        (["check", str(CASES / "case1.toml"), "--set", "motion.perod=1"], "did you mean 'period'"),
        (["check", str(CASES / "case1.toml"), "--set", "particles.spacing=0.07"], "fewer than 4 particles of spacing"),
        (["run", str(CASES / "case1.toml"), "--set", "method.kernel=gaussian"], "method.kernel = 'gaussian'"),
    ],
)
def test_bad_input_is_one_sentence_and_exit_2(args, message, tmp_path):
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 2
    assert message in result.output
    assert "Traceback" not in result.output
    assert result.output.count("\n") <= 2


def test_syntax_error_exit_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[motion\nperiod = 1\n")
    result = CliRunner().invoke(main, ["run", str(bad)])
    assert result.exit_code == 2
    assert "bad.toml: TOML syntax error" in result.output and "line 1" in result.output


def test_keys_lists_every_section():
    result = CliRunner().invoke(main, ["keys"])
    assert result.exit_code == 0
    for key in ("tank.length", "method.gamma", "solver.tolerance", "probes[].radius", "output.fields"):
        assert key in result.output


def test_the_benchmark_script_answers_bad_input_with_one_sentence_and_exit_2():
    import subprocess
    import sys
    from pathlib import Path

    bench = Path(__file__).resolve().parent.parent / "scripts" / "bench.py"
    result = subprocess.run(
        [sys.executable, str(bench), "--set", "method.preset=default", "--steps", "1"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 2
    assert "method.preset = 'default' is not allowed" in result.stderr
    assert "Traceback" not in result.stderr
    assert result.stderr.count("\n") == 1


def test_the_version_comparison_answers_bad_input_with_one_sentence_and_exit_2(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parent.parent / "scripts" / "compare_versions.py"
    for args, message in (
        ([str(tmp_path)], "is neither a folder with an mps_cli package nor a git revision"),
        ([str(script.parent.parent), "--blocks", "0"], "--block and --blocks must be at least 1"),
    ):
        result = subprocess.run([sys.executable, str(script), *args], capture_output=True, text=True, timeout=120)
        assert result.returncode == 2
        assert message in result.stderr
        assert "Traceback" not in result.stderr and result.stderr.count("\n") == 1


def test_the_version_comparison_renames_the_reference_package_and_keeps_its_folder(monkeypatch, tmp_path):
    """The reference copy imports itself only (never this version's `mps_cli`), and the same
    sources give the same folder, so its Numba cache serves the next comparison."""
    import importlib.util
    import re
    import sys
    from pathlib import Path

    monkeypatch.setattr("tempfile.tempdir", str(tmp_path))
    path = Path(__file__).resolve().parent.parent / "scripts" / "compare_versions.py"
    spec = importlib.util.spec_from_file_location("compare_versions", path)
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "compare_versions", module)
    spec.loader.exec_module(module)

    folder = module.reference_package(str(path.parent.parent))
    assert module.reference_package(str(path.parent.parent)) == folder
    sources = sorted((folder / module.REFERENCE).rglob("*.py"))
    assert {p.name for p in sources} >= {"solver.py", "ppe.py", "neighbors.py", "run.py"}
    for source in sources:
        assert not re.search(r"\bmps_cli\b", source.read_text()), source.name
