"""The run file: streamed frames survive SIGKILL, SIGTERM interrupts cleanly, divergence keeps frames."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from mps_cli.case import load_case, parse_case
from mps_cli.cli import main
from mps_cli.run import run_case
from mps_cli.store import StoreError, open_run, summarize

from .conftest import SMALL_TANK


def start_run(case_file: Path, out: Path, end_time: float) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "mps_cli.cli", "run", str(case_file), "-o", str(out), "--end-time", str(end_time), "-q"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def wait_for_frames(out: Path, count: int, process: subprocess.Popen, timeout: float = 240.0) -> int:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert process.poll() is None, process.stderr.read()
        if out.exists():
            try:
                with open_run(out) as f:
                    frames = f["frames/time"].shape[0]
                if frames >= count:
                    return frames
            except (OSError, StoreError, KeyError):
                pass  # the writer is still creating the file
        time.sleep(0.2)
    raise AssertionError("the run wrote too few frames in time")


def test_completed_run_has_the_layout(small_case_file, tmp_path):
    out = tmp_path / "run.h5"
    result = run_case(load_case(small_case_file), out)
    assert result.status == "completed"
    with h5py.File(out, "r") as f:  # a finished file opens with plain h5py
        assert f.attrs["format"] == "mps-cli/1" and f.attrs["status"] == "completed"
        assert parse_case(f.attrs["case"]) == load_case(small_case_file)
        n = f["particles/kind"].shape[0]
        frames = f["frames/time"].shape[0]
        assert frames == 6  # t = 0, 0.004, ..., 0.02
        assert f["frames/position"].shape == (frames, n, 2)
        assert f["frames/velocity"].shape == (frames, n, 2)
        assert f["frames/pressure"].shape == (frames, n)
        assert f["frames/surface"].dtype == bool
        assert f["frames/tank"].shape == (frames, 3)
        steps = f["diagnostics/time"].shape[0]
        assert steps == 50
        assert f["probes/time"].shape == (steps,) and f["probes/bottom"].shape == (steps,)
        assert f["probes/bottom"].attrs["units"] == "Pa" and f["probes/level"].attrs["kind"] == "elevation"
        for name in ("dt", "cg_iterations", "residual", "max_courant", "n_surface", "volume_ratio", "n_escaped"):
            assert f[f"diagnostics/{name}"].shape == (steps,)
        assert np.all(f["diagnostics/residual"][:] <= 1e-6)


def test_probe_interval_thins_the_samples(small_case_file, tmp_path):
    case = load_case(small_case_file, ["output.probe_interval=0.002"])
    out = tmp_path / "thin.h5"
    run_case(case, out)
    with h5py.File(out) as f:
        times = f["probes/time"][:]
    assert len(times) == 10
    assert np.diff(times) == pytest.approx(0.002, rel=1e-6)


def test_sigkill_leaves_a_readable_file_with_its_frames(small_case_file, tmp_path):
    out = tmp_path / "killed.h5"
    process = start_run(small_case_file, out, end_time=60.0)
    try:
        wait_for_frames(out, 3, process)
    finally:
        process.kill()
        process.wait()
    with open_run(out) as f:
        assert f.attrs["status"] == "running"
        frames = f["frames/time"].shape[0]
        assert frames >= 3
        position = f["frames/position"][frames - 1]
        assert np.all(np.isfinite(position))
        assert f["probes/time"].shape[0] >= 1
    assert summarize(out).frames == frames


def test_sigterm_marks_the_run_interrupted(small_case_file, tmp_path):
    out = tmp_path / "stopped.h5"
    process = start_run(small_case_file, out, end_time=60.0)
    wait_for_frames(out, 2, process)
    process.send_signal(signal.SIGTERM)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 130, stderr
    assert "Interrupted" in stderr
    with h5py.File(out, "r") as f:
        assert f.attrs["status"] == "interrupted"
        assert f["frames/time"].shape[0] >= 2


def test_a_failed_solve_stops_with_status_1_and_keeps_frames(small_case_file, tmp_path):
    out = tmp_path / "diverged.h5"
    # One CG iteration cannot reach 1e-12: the run must report it, not carry on.
    args = ["run", str(small_case_file), "-o", str(out), "-q", "--set", "solver.max_iterations=1"]
    args += ["--set", "solver.tolerance=1e-12"]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 1
    assert "did not converge" in result.output
    with h5py.File(out, "r") as f:
        assert f.attrs["status"] == "diverged"
        assert "did not converge" in f.attrs["message"]
        assert f["frames/time"].shape[0] >= 1


def test_a_blow_up_stops_the_run(small_case_file, tmp_path):
    out = tmp_path / "fast.h5"
    # Any motion at all is "too fast" for this limit: the first step must stop the run.
    args = ["run", str(small_case_file), "-o", str(out), "-q", "--set", "solver.courant_limit=1e-9"]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 1
    assert "spacings in the step" in result.output and "a blow-up" in result.output
    assert summarize(out).status == "diverged"


def test_an_existing_file_is_not_overwritten(small_case_file, tmp_path):
    out = tmp_path / "mine.h5"
    out.write_bytes(b"precious")
    result = CliRunner().invoke(main, ["run", str(small_case_file), "-o", str(out), "-q"])
    assert result.exit_code == 2
    assert "already exists" in result.output and "--overwrite" in result.output
    assert out.read_bytes() == b"precious"
    result = CliRunner().invoke(main, ["run", str(small_case_file), "-o", str(out), "-q", "--overwrite"])
    assert result.exit_code == 0, result.output
    assert summarize(out).status == "completed"


def test_default_output_is_the_case_stem_in_the_working_directory(small_case_file, tmp_path, monkeypatch):
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    result = CliRunner().invoke(main, ["run", str(small_case_file), "-q", "--end-time", "0.002"])
    assert result.exit_code == 0, result.output
    assert (work / "small.h5").exists()


def test_reader_refuses_files_that_are_not_runs(tmp_path):
    text = tmp_path / "notes.h5"
    text.write_text("hello")
    with pytest.raises(StoreError, match="not an HDF5 file"):
        open_run(text)
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = 1
    with pytest.raises(StoreError, match="not an mps-cli run file"):
        open_run(other)


def test_small_tank_text_is_a_valid_case():
    assert parse_case(SMALL_TANK).particles.spacing == 0.004
    assert os.environ.get("MPS_NO_SUCH_VARIABLE") is None


def test_the_writer_stores_what_item_assignment_would(tmp_path):
    """`store._write` and `_append` (HDF5's own write on a hyperslab) against h5py's item assignment:
    rows appended where they belong, float64 cast to float32 as NumPy casts it, bools, a scalar."""
    from mps_cli.store import _append, _write

    rng = np.random.default_rng(7)
    rows = [rng.normal(size=(1, 50, 2)) * 10.0 ** rng.integers(-8, 8) for _ in range(3)]
    flags = rng.random(50) < 0.5
    with h5py.File(tmp_path / "w.h5", "w") as f:
        ours = f.create_dataset("ours", (0, 50, 2), "f4", maxshape=(None, 50, 2), chunks=(1, 50, 2))
        for row in rows:
            _append(ours, row)
        grown = f.create_dataset("grown", (0,), "f8", maxshape=(None,), chunks=(4,))
        _append(grown, np.arange(3.0))
        _append(grown, np.zeros(0))
        _append(grown, np.arange(3.0, 10.0))
        flag_set = f.create_dataset("flags", data=np.zeros(50, np.bool_))
        _write(flag_set, flags)
        stamp = f.create_dataset("stamp", data=np.int64(-1))
        _write(stamp, 41)
        assert ours.shape == (3, 50, 2)
        assert np.array_equal(ours[()], np.concatenate(rows).astype(np.float32))
        assert np.array_equal(grown[()], np.arange(10.0))
        assert np.array_equal(flag_set[()], flags)
        assert stamp[()] == 41
        with pytest.raises(ValueError, match="shape"):
            _write(flag_set, flags[:-1])  # HDF5 itself would read past the end of the values
        with pytest.raises(ValueError, match="shape"):
            _append(ours, np.zeros((1, 49, 2)))
        assert ours.shape == (3, 50, 2)  # refused before it grew
