"""Restart: `mps run --resume` continues a run bit for bit, `mps recover` rewrites a killed run's file.

The comparisons are exact (np.array_equal), not within a tolerance. The /restart group keeps the
float64 state and every counter a step depends on, and the AMG setup is seeded (ppe.SETUP_SEED), so
a resumed run performs the same floating-point operations in the same order as the uninterrupted
one; both run in processes with the same Numba threads. Any difference, even in the last bit, is a
piece of state the restart lost, and grows chaotically in a sloshing flow: a tolerance would only
hide it.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from mps_cli.case import load_case, parse_case
from mps_cli.cli import main
from mps_cli.run import ResumeError, plan_resume, resume_path, resume_run, run_case
from mps_cli.store import RunWriter, StoreError, open_run, read_restart, summarize

from .conftest import SMALL_TANK

# Sloshing at a coarse spacing; an adaptive step (frames and probe samples cut it), a probe with a
# time window, samples between frames, and an AMG setup (and a renumbering of the fluid rows) at
# most 7 steps apart, sooner when the setup rule's count of aged iterations reaches 2, out of step
# with the frames: every piece of carried-over state matters here.
SLOSHING = """
title = "resume test: small sloshing tank"
[tank]
length = 0.2
height = 0.1
[fluid]
depth = 0.05
[particles]
spacing = 0.005
[motion]
kind = "sway"
amplitude = 0.01
period = 0.4
[time]
end = 0.16
[solver]
hierarchy_reuse = 7
hierarchy_worth = 2
[[probes]]
name = "wall"
position = [0.2, 0.01]
time_window = 0.01
[[probes]]
name = "level"
kind = "elevation"
position = [0.19, 0.0]
[output]
frame_interval = 0.02
probe_interval = 0.005
"""
HALF = 0.09  # the first part ends between two frames: its last frame is at 0.08 s

# A run that writes its frames slowly (it sleeps at each step), so that a test can kill it half-way.
SLOW_RUN = textwrap.dedent(
    """
    import sys, time
    from mps_cli.case import load_case
    from mps_cli.run import run_case
    run_case(load_case(sys.argv[1]), sys.argv[2], progress=lambda p: time.sleep(0.03), progress_interval=0.0)
    """
)


def same_run(reference: Path, other: Path) -> None:
    """Every frame, probe sample, diagnostics row and the final exact state are equal, bit for bit."""
    with h5py.File(reference, "r") as a, h5py.File(other, "r") as b:
        for group in ("frames", "probes", "diagnostics"):
            assert sorted(a[group]) == sorted(b[group])
            for name in a[group]:
                if name == "wall_seconds":
                    continue
                x, y = a[group][name][()], b[group][name][()]
                assert x.shape == y.shape, f"{group}/{name}"
                assert np.array_equal(x, y, equal_nan=True), f"{group}/{name} differs"
        assert np.array_equal(a["particles/escape_time"][()], b["particles/escape_time"][()], equal_nan=True)
        final_a, final_b = read_restart(a), read_restart(b)
        assert final_a.frame == final_b.frame == a["frames/time"].shape[0] - 1
        for name in ("position", "velocity", "pressure", "surface", "identity"):
            assert np.array_equal(final_a.arrays[name], final_b.arrays[name]), name
        assert b.attrs["status"] == "completed" and b.attrs["steps"] == a.attrs["steps"]


@pytest.fixture(scope="module")
def sloshing(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The case file and its uninterrupted run to 0.16 s."""
    folder = tmp_path_factory.mktemp("resume")
    case_file = folder / "sloshing.toml"
    case_file.write_text(SLOSHING)
    reference = folder / "uninterrupted.h5"
    assert run_case(load_case(case_file), reference).status == "completed"
    return {"case": case_file, "reference": reference}


@pytest.fixture(scope="module")
def small_original(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("small") / "small.h5"
    assert run_case(parse_case(SMALL_TANK), out).status == "completed"
    return out


@pytest.fixture
def small_run(small_original: Path, tmp_path: Path) -> Path:
    """A copy of a completed run of the still-water tank (50 steps, 6 frames), the test's own."""
    return Path(shutil.copy2(small_original, tmp_path / "small.h5"))


def test_a_completed_run_extended_repeats_the_uninterrupted_one(sloshing, tmp_path):
    out = tmp_path / "split.h5"
    first = run_case(parse_case(SLOSHING, [f"time.end={HALF}"]), out)
    assert first.status == "completed"
    with h5py.File(out, "r") as f:
        assert f["frames/time"][-1] == pytest.approx(0.08)
        assert f["diagnostics/time"][-1] == pytest.approx(HALF)  # steps past the last frame, to be redone
    result = CliRunner().invoke(main, ["run", "--resume", str(out), "--end-time", "0.16", "-q"])
    assert result.exit_code == 0, result.output
    same_run(sloshing["reference"], out)
    with h5py.File(out, "r") as f:
        assert list(f.attrs["resumed_from"]) == pytest.approx([0.08])
        assert parse_case(f.attrs["case"]).time.end == 0.16
        assert f.attrs["wall_seconds"] > 0.0
    assert not resume_path(out).exists()


def start_slow_run(case_file: Path, out: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-c", SLOW_RUN, str(case_file), str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def kill_after_frames(process: subprocess.Popen, out: Path, count: int, timeout: float = 300.0) -> None:
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline:
            assert process.poll() is None, process.stderr.read()
            try:
                with open_run(out) as f:
                    if f["frames/time"].shape[0] >= count:
                        return
            except (OSError, StoreError, KeyError):
                pass  # the writer is still creating the file
            time.sleep(0.1)
        raise AssertionError("the run wrote too few frames in time")
    finally:
        process.kill()
        process.wait()


def test_a_killed_run_is_recovered_and_resumed_bit_for_bit(sloshing, tmp_path):
    killed = tmp_path / "killed.h5"
    kill_after_frames(start_slow_run(sloshing["case"], killed), killed, count=4)
    with pytest.raises(OSError):
        h5py.File(killed, "r")  # the writer's mark: plain HDF5 readers refuse the file
    with open_run(killed) as f:
        assert f.attrs["status"] == "running"
        frames = f["frames/time"].shape[0]
        kept = {name: f["frames"][name][:frames] for name in ("time", "position", "velocity", "pressure")}
        last = read_restart(f)
    assert 4 <= frames < 9  # killed half-way, not after the end
    # The kill comes right after a frame, often while its restart slot is being written: then the
    # other slot, one frame older, is the newest whole state.
    assert last is not None and last.frame in (frames - 1, frames - 2)
    copy = tmp_path / "killed_copy.h5"
    shutil.copy2(killed, copy)

    info = CliRunner().invoke(main, ["info", str(killed)])
    assert info.exit_code == 0, info.output
    assert "the run was killed" in info.output
    assert f"mps recover {killed}" in info.output and f"mps run --resume {killed}" in info.output

    # Resumed as it is, without h5clear: from the newest whole restart state, to the case's end.
    result = CliRunner().invoke(main, ["run", "--resume", str(killed), "-q"])
    assert result.exit_code == 0, result.output
    same_run(sloshing["reference"], killed)
    with h5py.File(killed, "r") as f:
        assert list(f.attrs["resumed_from"]) == [last.time]

    # Recovered: a clean file with status killed and every frame, which then resumes as well.
    result = CliRunner().invoke(main, ["recover", str(copy)])
    assert result.exit_code == 0, result.output
    assert "Recovered" in result.output and f"{frames} frames" in result.output
    with h5py.File(copy, "r") as f:  # any HDF5 reader opens it now
        assert f.attrs["status"] == "killed" and "stopped without closing the file" in f.attrs["message"]
        for name, values in kept.items():
            assert np.array_equal(f["frames"][name][()], values), name
    assert "resume" in CliRunner().invoke(main, ["info", str(copy)]).output
    assert not list(tmp_path.glob(".*recover*"))
    result = CliRunner().invoke(main, ["run", "--resume", str(copy), "-q"])
    assert result.exit_code == 0, result.output
    same_run(sloshing["reference"], copy)


def test_a_torn_restart_slot_falls_back_to_the_other(small_run):
    with h5py.File(small_run, "r") as f:
        newest = read_restart(f)
    assert newest.frame == 5 and newest.time == pytest.approx(0.02)
    with h5py.File(small_run, "r+") as f:  # as if killed while it wrote the newest slot
        for slot in f["restart"].values():
            if slot["frame"][()] == newest.frame:
                slot["frame"][()] = -1
    with h5py.File(small_run, "r") as f:
        older = read_restart(f)
    assert older.frame == 4 and older.time == pytest.approx(0.016)
    assert older.diagnostics_rows == 40 and older.probe_rows == 40


def test_nothing_to_do_and_wrong_options_are_refused(small_run, small_case_file):
    before = small_run.read_bytes()
    runner = CliRunner()
    cases = [
        (["run", "--resume", str(small_run)], "nothing to do"),
        (["run", "--resume", str(small_run), "--end-time", "0.01"], "nothing to do"),
        (["run", str(small_case_file), "--resume", str(small_run)], "either CASE or --resume"),
        (["run", "--resume", str(small_run), "--set", "time.end=1"], "--set cannot be used with --resume"),
        (["run", "--resume", str(small_run), "-o", "x.h5"], "-o cannot be used with --resume"),
        (["run", "--resume", str(small_run), "--overwrite"], "--overwrite cannot be used"),
        (["run", "--resume", str(small_run), "--end-time", "-1"], "time.end"),
        (["run", "--resume", str(small_run.with_name("missing.h5"))], "does not exist"),
        (["run"], "give the CASE file to run, or --resume"),
    ]
    for args, expected in cases:
        result = runner.invoke(main, args)
        assert result.exit_code == 2, (args, result.output)
        assert expected in result.output, (args, result.output)
    assert small_run.read_bytes() == before
    assert not resume_path(small_run).exists()


def test_a_diverged_run_is_refused(small_case_file, tmp_path):
    out = tmp_path / "diverged.h5"
    case = load_case(small_case_file, ["solver.max_iterations=1", "solver.tolerance=1e-12"])
    assert run_case(case, out).status == "diverged"
    before = out.read_bytes()
    result = CliRunner().invoke(main, ["run", "--resume", str(out), "--end-time", "1"])
    assert result.exit_code == 2
    assert "diverged" in result.output and "refused" in result.output
    assert out.read_bytes() == before


def test_a_file_without_the_full_state_is_refused(small_run):
    with h5py.File(small_run, "r+") as f:  # as written before the restart group existed
        del f["restart"]
        del f["frames/velocity"]
    with pytest.raises(ResumeError, match="no restart state.*float32.*lack velocity"):
        plan_resume(small_run, end_time=1.0)


def test_a_live_writer_is_left_alone(tmp_path):
    out = tmp_path / "live.h5"
    kind = np.zeros(4, np.int8)
    writer = RunWriter(out, case_toml=SMALL_TANK, title="live", kind=kind, probes=[], fields=("position",))
    try:
        writer.write_frame(0.0, (0.0, 0.0, 0.0), {"position": np.zeros((4, 2))})
        for args in (["recover", str(out)], ["run", "--resume", str(out), "--end-time", "1"]):
            result = CliRunner().invoke(main, args)
            assert result.exit_code == 2, result.output
            assert "still being written" in result.output and "this machine" in result.output
        info = CliRunner().invoke(main, ["info", str(out)])
        assert "still going" in info.output and "mps recover" not in info.output
    finally:
        writer.finish("interrupted")


def test_a_clean_file_needs_no_recovery(small_run):
    before = small_run.read_bytes()
    result = CliRunner().invoke(main, ["recover", str(small_run)])
    assert result.exit_code == 0
    assert "needs no recovery" in result.output and "completed" in result.output
    assert small_run.read_bytes() == before


def test_a_resume_that_fails_half_way_leaves_the_file_as_it_was(small_run, monkeypatch):
    from mps_cli import run as run_module

    before = small_run.read_bytes()
    real_copy = run_module.clean_copy

    def copy_then_fail(source, target, rows, attributes):
        real_copy(source, target, rows, attributes)
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(run_module, "clean_copy", copy_then_fail)
    result = CliRunner().invoke(main, ["run", "--resume", str(small_run), "--end-time", "0.03", "-q"])
    assert result.exit_code == 2
    assert "left as it was" in result.output and "No space left" in result.output
    assert small_run.read_bytes() == before
    assert not resume_path(small_run).exists() and not list(small_run.parent.glob(".small.h5*"))


def test_a_leftover_resume_file_is_not_overwritten(small_run):
    leftover = resume_path(small_run)
    shutil.copy2(small_run, leftover)  # as a resume of it that was killed leaves it
    with pytest.raises(ResumeError, match="holds a resume of .* delete it"):
        plan_resume(small_run, end_time=1.0)
    leftover.write_bytes(b"someone's notes")
    with pytest.raises(ResumeError, match="already exists; move it away"):
        plan_resume(small_run, end_time=1.0)
    assert leftover.read_bytes() == b"someone's notes"


def test_an_interrupted_resume_replaces_the_file_with_all_frames(small_run, monkeypatch):
    """Ctrl-C during the resumed part: the file ends `interrupted`, with the old frames and the new."""
    plan = plan_resume(small_run, end_time=0.04)
    calls = []

    def interrupt(progress):
        calls.append(progress.time)
        if len(calls) == 25:  # t = 0.03 s: two more frames (every 10 steps), then Ctrl-C
            raise KeyboardInterrupt

    result = resume_run(plan, progress=interrupt, progress_interval=0.0)
    assert result.status == "interrupted" and result.start_time == pytest.approx(0.02)
    summary = summarize(small_run)
    assert summary.status == "interrupted"
    assert summary.frames == 6 + 2 and summary.steps == 50 + 25
    assert not resume_path(small_run).exists()


def test_a_run_file_of_an_older_restart_layout_is_refused_and_left_as_it_was(small_run):
    """Layout 1 had no counts of the AMG setup rule: its state cannot be continued exactly, so the
    resume stops with status 2 and says which version can, and the file is not touched."""
    with h5py.File(small_run, "r+") as f:
        f["restart"].attrs["layout"] = 1
    before = small_run.read_bytes()
    result = CliRunner().invoke(main, ["run", "--resume", str(small_run), "--end-time", "0.2", "-q"])
    assert result.exit_code == 2, result.output
    assert "layout 1" in result.output and "continue it with the mps-cli version that wrote it" in result.output
    assert small_run.read_bytes() == before
