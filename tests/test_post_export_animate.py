"""`mps export --xdmf / --csv` and `mps animate`."""

from __future__ import annotations

import csv
import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import numpy as np
import pytest
from click.testing import CliRunner
from PIL import Image

from mps_cli.cli import main
from mps_cli.post.animate import frame_plan
from mps_cli.post.export import export_xdmf

from .conftest_post import solver_run, synthetic_run

XDMF_TYPES = {("Float", "4"): "f4", ("Float", "8"): "f8", ("Char", "1"): "i1", ("Int", "4"): "i4"}


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return solver_run(tmp_path_factory)


def invoke(*args: object) -> object:
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


# ---- XDMF ----


def read_item(item: ET.Element, base: Path) -> np.ndarray:
    """Evaluate an XDMF DataItem the way a reader does: HDF references and HyperSlabs of them."""
    if item.get("ItemType") == "HyperSlab":
        selection, source = list(item)
        start, stride, count = np.array(selection.text.split(), dtype=int).reshape(3, -1)
        data = read_item(source, base)
        slices = tuple(slice(a, a + s * n, s) for a, s, n in zip(start, stride, count, strict=True))
        result = data[slices]
        return result.reshape([int(d) for d in item.get("Dimensions").split()])
    assert item.get("Format") == "HDF"
    file_name, _, dataset = item.text.strip().partition(":")
    with h5py.File(base / file_name, "r") as f:
        assert dataset in f, f"{dataset} is not in {file_name}"
        data = f[dataset]
        assert [int(d) for d in item.get("Dimensions").split()] == list(data.shape)
        expected = XDMF_TYPES[(item.get("NumberType"), item.get("Precision"))]
        assert data.dtype == np.dtype(expected) or (data.dtype == bool and expected == "i1")
        return data[...]


def check_xdmf(xdmf: Path, run: Path) -> ET.Element:
    """Well-formed, one Polyvertex grid per frame, every DataItem pointing at a dataset of the right shape."""
    root = ET.parse(xdmf).getroot()  # raises on malformed XML
    assert root.tag == "Xdmf"
    (series,) = root.find("Domain").findall("Grid")
    assert series.get("CollectionType") == "Temporal"
    grids = series.findall("Grid")
    with h5py.File(run, "r") as f:
        times = f["frames/time"][:]
        position = f["frames/position"][:]
        pressure = f["frames/pressure"][:]
        velocity = f["frames/velocity"][:]
        surface = f["frames/surface"][:]
        kind = f["particles/kind"][:]
    assert len(grids) == len(times)
    count = len(kind)
    for index, grid in enumerate(grids):
        assert float(grid.find("Time").get("Value")) == times[index]
        topology = grid.find("Topology")
        assert topology.get("TopologyType") == "Polyvertex"
        assert int(topology.get("NumberOfElements")) == count
        geometry = grid.find("Geometry")
        assert geometry.get("GeometryType") == "XY"
        np.testing.assert_array_equal(read_item(geometry.find("DataItem"), xdmf.parent), position[index])
        fields = {a.get("Name"): read_item(a.find("DataItem"), xdmf.parent) for a in grid.findall("Attribute")}
        assert set(fields) == {"pressure", "velocity", "surface", "kind"}
        np.testing.assert_array_equal(fields["pressure"], pressure[index])
        np.testing.assert_array_equal(fields["velocity"], velocity[index])
        np.testing.assert_array_equal(fields["surface"], surface[index])
        np.testing.assert_array_equal(fields["kind"], kind)
        assert all(a.get("Center") == "Node" for a in grid.findall("Attribute"))
    # No copy of the data: the only inline (XML) items are the 3 x rank hyperslab selections.
    inline = [item for item in root.iter("DataItem") if item.get("Format") == "XML"]
    assert inline and all(item.get("Dimensions").split()[0] == "3" for item in inline)
    return root


def test_xdmf_beside_a_solver_run(tiny_run: Path, tmp_path: Path) -> None:
    run = tmp_path / "tiny.h5"
    run.write_bytes(tiny_run.read_bytes())  # the sidecar goes beside the run: keep the shared run's folder clean
    result = invoke("export", run, "--xdmf")
    assert result.exit_code == 0, result.output
    xdmf = tmp_path / "tiny.xdmf"
    root = check_xdmf(xdmf, run)
    assert xdmf.read_text().startswith('<?xml version="1.0" encoding="utf-8"?>')
    assert {item.text.split(":")[0] for item in root.iter("DataItem") if item.get("Format") == "HDF"} == {"tiny.h5"}


def test_xdmf_elsewhere_points_back_relative(tmp_path: Path) -> None:
    synthetic_run(tmp_path / "run.h5", pose=(0.01, 0.0, 0.1))
    (tmp_path / "paraview").mkdir()
    out = export_xdmf(tmp_path / "run.h5", tmp_path / "paraview" / "view.xdmf")
    root = check_xdmf(out, tmp_path / "run.h5")
    assert {item.text.split(":")[0] for item in root.iter("DataItem") if item.get("Format") == "HDF"} == {"../run.h5"}


def test_xdmf_fields_option(tmp_path: Path) -> None:
    synthetic_run(tmp_path / "run.h5")
    result = invoke("export", tmp_path / "run.h5", "--xdmf", "--fields", "pressure,kind")
    assert result.exit_code == 0, result.output
    grid = ET.parse(tmp_path / "run.xdmf").getroot().find("Domain/Grid/Grid")
    assert [a.get("Name") for a in grid.findall("Attribute")] == ["pressure", "kind"]
    result = invoke("export", tmp_path / "run.h5", "--xdmf", "--fields", "pressure,density")
    assert result.exit_code == 2
    assert "'density' is not a point field" in result.output


def test_export_probes_csv(tmp_path: Path) -> None:
    data = synthetic_run(tmp_path / "run.h5")
    result = invoke("export", tmp_path / "run.h5", "--csv")
    assert result.exit_code == 0, result.output
    with (tmp_path / "run_probes.csv").open() as stream:
        rows = list(csv.reader(stream))
    assert rows[0] == ["time [s]", "P1 [Pa]", "H1 [m]"]
    table = np.array(rows[1:], dtype=float)
    np.testing.assert_allclose(table[:, 0], data["probe_time"])
    np.testing.assert_allclose(table[:, 1], data["pressure"])


@pytest.mark.parametrize(
    ("args", "words"),
    [
        ([], "choose what to export: --xdmf (ParaView) or --csv"),
        (["--xdmf", "-o", "run.h5"], "would replace the run file itself"),
        (["--xdmf", "-o", "nowhere/run.xdmf"], "does not exist"),
    ],
)
def test_export_bad_input(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, args: list[str], words: str) -> None:
    monkeypatch.chdir(tmp_path)
    synthetic_run(tmp_path / "run.h5")
    result = invoke("export", "run.h5", *args)
    assert result.exit_code == 2, result.output
    assert words in result.output


def test_export_missing_run(tmp_path: Path) -> None:
    result = invoke("export", tmp_path / "none.h5", "--xdmf")
    assert result.exit_code == 2
    assert "does not exist" in result.output


# ---- animation ----


def test_frame_plan_about_real_time() -> None:
    times = np.arange(0, 1.0001, 0.02)  # 51 frames, 50 per second
    assert frame_plan(times, fps=25, every=None, start=None, end=None) == list(range(0, 51, 2))
    assert frame_plan(times, fps=25, every=1, start=0.5, end=0.6) == [25, 26, 27, 28, 29, 30]


def test_animate_gif_with_progress(tiny_run: Path, tmp_path: Path) -> None:
    out = tmp_path / "movie.gif"
    result = invoke("animate", tiny_run, "-o", out, "--every", "4", "--fps", "10", "--dpi", "40", "--tank-frame")
    assert result.exit_code == 0, result.output
    assert "writing movie.gif" in result.output
    with h5py.File(tiny_run, "r") as f:
        frames = len(f["frames/time"][::4])
    with Image.open(out) as image:
        assert image.format == "GIF"
        assert image.n_frames == frames  # every frame differs (its time label), so none is merged
        assert image.info["duration"] == 100


def test_mp4_without_ffmpeg_says_so(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    synthetic_run(tmp_path / "run.h5")
    monkeypatch.setattr("mps_cli.post.animate.shutil.which", lambda name: None)
    result = invoke("animate", tmp_path / "run.h5", "-o", tmp_path / "run.mp4")
    assert result.exit_code == 2
    assert result.output.strip() == (
        "Error: MP4 output needs ffmpeg, which is not installed; install it or write a .gif instead."
    )
    assert not (tmp_path / "run.mp4").exists()


def test_animate_bad_input(tmp_path: Path) -> None:
    synthetic_run(tmp_path / "run.h5")
    result = invoke("animate", tmp_path / "run.h5", "-o", tmp_path / "run.avi")
    assert result.exit_code == 2
    assert "use a .gif or .mp4 file name" in result.output
    result = invoke("animate", tmp_path / "run.h5", "--start", "5", "--end", "6")
    assert result.exit_code == 2
    assert "no particle frame lies in the chosen time range" in result.output
    result = invoke("animate", tmp_path / "gone.h5")
    assert result.exit_code == 2
    assert "does not exist" in result.output


def test_xdmf_of_a_run_still_open_warns(tmp_path: Path) -> None:
    synthetic_run(tmp_path / "run.h5", status="running")  # as a killed run's file says
    result = invoke("export", tmp_path / "run.h5", "--xdmf")
    assert result.exit_code == 0, result.output
    assert "still marked open for writing" in result.output
    check_xdmf(tmp_path / "run.xdmf", tmp_path / "run.h5")
