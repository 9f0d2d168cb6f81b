"""`mps info` and `mps plot`: summaries, probe histories, snapshots, sweep curves, bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from mps_cli.cli import main
from mps_cli.post import to_tank_frame
from mps_cli.post.info import run_info
from mps_cli.post.plot import histories_figure, read_xy_csv, snapshot_figure, sweep_figure

from .conftest_post import solver_run, synthetic_run

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return solver_run(tmp_path_factory)


def invoke(*args: str) -> object:
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


# ---- mps info ----


def test_info_reports_a_solver_run(tiny_run: Path) -> None:
    result = invoke("info", tiny_run)
    assert result.exit_code == 0, result.output
    assert "tiny sway tank" in result.output
    assert "completed" in result.output
    assert "100 steps" in result.output or "steps      100" in result.output
    # Probes are listed in the case's order, not HDF5's alphabetical one.
    assert result.output.index("probe P1") < result.output.index("probe H1")

    data = json.loads(invoke("info", tiny_run, "--json").output)
    with h5py.File(tiny_run, "r") as f:
        p1 = f["probes/P1"][:]
        t = f["probes/time"][:]
        kind = f["particles/kind"][:]
    assert data["status"] == "completed"
    assert data["steps"] == 100
    assert data["counts"]["fluid"] == int(np.count_nonzero(kind == 0)) == 44
    assert data["counts"]["total"] == len(kind)
    assert data["simulated_time"] == pytest.approx(0.1)
    assert data["wall_seconds"] > 0
    assert list(data["probes"]) == ["P1", "H1"]
    assert data["probes"]["P1"]["peak"] == pytest.approx(p1.max())
    assert data["probes"]["P1"]["peak_time"] == pytest.approx(t[np.argmax(p1)])
    assert data["probes"]["H1"]["units"] == "m"


def test_info_of_a_run_that_diverged(tmp_path: Path) -> None:
    synthetic_run(tmp_path / "bad.h5", status="diverged")
    info = run_info(tmp_path / "bad.h5")
    assert info["status"] == "diverged"
    assert info["message"] == "synthetic diverged"
    assert "diverged (synthetic diverged)" in invoke("info", tmp_path / "bad.h5").output


@pytest.mark.parametrize("command", ["info", "plot"])
def test_bad_run_files_give_one_sentence_and_status_2(tmp_path: Path, command: str) -> None:
    (tmp_path / "text.h5").write_text("not hdf5")
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f["x"] = [1, 2, 3]
    cases = {
        tmp_path / "missing.h5": "does not exist",
        tmp_path / "text.h5": "is not an HDF5 file",
        tmp_path / "other.h5": "not an mps-cli run file",
    }
    for path, words in cases.items():
        result = invoke(command, path)
        assert result.exit_code == 2, result.output
        assert words in result.output
        assert len(result.output.strip().splitlines()) == 1
        assert "Traceback" not in result.output


# ---- probe histories ----


def test_histories_of_two_runs_overlaid_with_shifted_reference(tiny_run: Path, tmp_path: Path) -> None:
    synthetic_run(tmp_path / "other.h5")
    reference = tmp_path / "experiment.csv"
    reference.write_text("# measured at P1\ntime_s,p_Pa\n0.00,10\n0.01,50\n0.02,20\n")
    fig = histories_figure([tiny_run, tmp_path / "other.h5"], probes=["P1"], references=[f"P1={reference}"], shift=0.5)
    (ax,) = fig.axes
    lines = {line.get_label(): line for line in ax.get_lines()}
    assert set(lines) == {"tiny", "other", "experiment (shifted +0.500 s)"}
    with h5py.File(tiny_run, "r") as f:
        np.testing.assert_allclose(lines["tiny"].get_ydata(), f["probes/P1"][:])  # below 1 kPa: in Pa
    points = lines["experiment (shifted +0.500 s)"]
    np.testing.assert_allclose(points.get_xdata(), [0.5, 0.51, 0.52])
    np.testing.assert_allclose(points.get_ydata(), [10, 50, 20])
    assert points.get_linestyle() == "None"  # reference data are points
    assert ax.get_ylabel() == "pressure [Pa]"


def test_kpa_and_auto_shift(tmp_path: Path) -> None:
    t = np.linspace(0.01, 0.25, 25)
    pressure = 4000.0 * np.exp(-(((t - 0.2) / 0.02) ** 2))
    synthetic_run(tmp_path / "run.h5", probe_time=t, pressure=pressure)
    reference = tmp_path / "ref.csv"
    reference.write_text("1.00 0.5\n1.05 3.9\n1.10 0.4\n")  # whitespace-separated, in kPa, peak at 1.05 s
    fig = histories_figure([tmp_path / "run.h5"], probes=["P1"], references=[str(reference)], shift="auto", units="kPa")
    (ax,) = fig.axes
    run_line, ref_line = ax.get_lines()
    assert ax.get_ylabel() == "pressure [kPa]"
    assert max(run_line.get_ydata()) == pytest.approx(4.0, rel=1e-2)
    # The highest reference point lands on the run's peak (t = 0.2 s).
    assert ref_line.get_xdata()[1] == pytest.approx(t[np.argmax(pressure)])


def test_plot_command_writes_png(tiny_run: Path, tmp_path: Path) -> None:
    out = tmp_path / "probes.png"
    result = invoke("plot", tiny_run, "--probe", "P1", "--probe", "H1", "-o", out)
    assert result.exit_code == 0, result.output
    assert out.read_bytes().startswith(PNG)


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--probe", "P7"], "probe 'P7' is in none of the run files; their probes are: P1, H1."),
        (["--compare", "nothing.csv"], "reference file nothing.csv does not exist."),
        (["--shift", "soon"], "--shift 'soon' must be a number of seconds or 'auto'."),
        (["-o", "figure.xyz"], "cannot write a figure as figure.xyz"),
        (["-o", "no/such/folder/f.png"], "does not exist"),
    ],
)
def test_plot_bad_options(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, args: list[str], words: str) -> None:
    monkeypatch.chdir(tmp_path)
    synthetic_run(tmp_path / "run.h5")
    result = invoke("plot", "run.h5", *args)
    assert result.exit_code == 2, result.output
    assert words in result.output


def test_reference_csv_rejects_text_inside_the_data(tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("t,p\n0,1\n0.1,oops\n")
    from mps_cli.post import PostError

    with pytest.raises(PostError, match="line 3"):
        read_xy_csv(bad)


# ---- snapshots ----


def test_snapshot_in_tank_frame_undoes_the_tank_pose(tmp_path: Path) -> None:
    pose = (0.03, -0.01, 0.4)  # rolled by 0.4 rad and moved
    data = synthetic_run(tmp_path / "rolled.h5", pose=pose)
    for tank_frame in (False, True):
        fig = snapshot_figure([tmp_path / "rolled.h5"], 0.12, tank_frame=tank_frame)
        ax = fig.axes[0]
        discs = ax.collections[0]
        offsets = np.asarray(discs.get_offsets())
        outline = np.column_stack(ax.get_lines()[0].get_data())
        if tank_frame:
            np.testing.assert_allclose(offsets, data["body"], atol=1e-6)
            np.testing.assert_allclose(outline[:3], [[0, 0], [0.1, 0], [0.1, 0.05]], atol=1e-12)
        else:
            # Inertial frame: the outline's first corner is the tank-frame origin, at (x, y).
            np.testing.assert_allclose(outline[0], pose[:2], atol=1e-12)
            np.testing.assert_allclose(to_tank_frame(offsets, np.array(pose)), data["body"], atol=1e-6)
        # Frame nearest 0.12 s is frame 2 (t = 0.10); pressure = 1000 * 3 * (index + 1), in kPa.
        pressure = np.ma.getdata(discs.get_array())
        np.testing.assert_allclose(pressure[:3], [3.0, 6.0, 9.0])
        assert np.ma.getmaskarray(discs.get_array())[data["kind"] == 2].all()  # dummies are grey
        assert "t = 0.100 s (frame 2)" in [text.get_text() for text in ax.texts]


def test_snapshot_command(tiny_run: Path, tmp_path: Path) -> None:
    out = tmp_path / "snap.png"
    result = invoke("plot", tiny_run, "--snapshot", "0.05", "--tank-frame", "-o", out)
    assert result.exit_code == 0, result.output
    assert out.read_bytes().startswith(PNG)


# ---- sweep response curves ----


def _summary(folder: Path) -> Path:
    folder.mkdir()
    rows = [
        "motion.period,method.kernel,status,P1.peak,P1.peak_time,P1.impulse,steps,wall_seconds,file,message",
        "1.2,zhang-wan,completed,2000,1.0,30,10,1.0,,",
        "1.0,zhang-wan,completed,1000,1.0,20,10,1.0,,",
        "1.0,koshizuka,completed,1500,1.0,25,10,1.0,,",
        "1.2,koshizuka,diverged,,,,4,0.3,,PPE did not converge",
    ]
    (folder / "summary.csv").write_text("\n".join(rows) + "\n")
    return folder / "summary.csv"


def test_sweep_curves_group_by_the_other_keys(tmp_path: Path) -> None:
    summary = _summary(tmp_path / "sweep")
    fig = sweep_figure(summary, x="motion.period", y=["P1.peak"], units="Pa")
    (ax,) = fig.axes
    lines = {line.get_label(): line for line in ax.get_lines()}
    assert set(lines) == {"method.kernel = zhang-wan", "method.kernel = koshizuka"}
    np.testing.assert_allclose(lines["method.kernel = zhang-wan"].get_xdata(), [1.0, 1.2])  # sorted by x
    np.testing.assert_allclose(lines["method.kernel = zhang-wan"].get_ydata(), [1000, 2000])
    np.testing.assert_allclose(lines["method.kernel = koshizuka"].get_xdata(), [1.0])  # the diverged point is left out
    assert ax.get_xlabel() == "motion.period [s]"
    assert "1 not completed" in fig.texts[0].get_text()


def test_plot_sweep_commands(tmp_path: Path) -> None:
    summary = _summary(tmp_path / "sweep")
    assert invoke("plot", summary, "--x", "motion.period", "--y", "P1.peak").exit_code == 0
    assert (tmp_path / "sweep" / "summary.png").read_bytes().startswith(PNG)
    out = tmp_path / "curve.png"
    assert invoke("plot-sweep", tmp_path / "sweep", "-o", out).exit_code == 0
    assert out.read_bytes().startswith(PNG)
    result = invoke("plot", summary, "--y", "P9.peak")
    assert result.exit_code == 2
    assert "--y 'P9.peak' is not a column" in result.output
    result = invoke("plot-sweep", tmp_path)
    assert result.exit_code == 2
    assert "does not exist; run mps sweep first" in result.output


def test_pressure_scale_switches_to_kpa() -> None:
    from mps_cli.post.plot import pressure_scale

    assert pressure_scale("auto", 999.0) == (1.0, "Pa")
    assert pressure_scale("auto", 1500.0) == (1e-3, "kPa")
    assert pressure_scale("Pa", 1e6) == (1.0, "Pa")
    assert math.isclose(pressure_scale("kPa", 1.0)[0], 1e-3)
