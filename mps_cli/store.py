"""The HDF5 run file (DESIGN.md section 3): a streaming writer and a reader.

The writer creates every dataset up front, then switches the file to single-writer/multiple-reader
(SWMR) mode and appends as the run goes, flushing at every frame. SWMR keeps the file consistent on
disk at every flush, so a run that is killed (even with SIGKILL) leaves a file holding everything up
to its last frame. Such a file still carries HDF5's "open for writing" mark: plain `h5py.File(path)`
refuses it, `h5py.File(path, "r", swmr=True)` and `open_run(path)` read it. A run that ends in any
other way (completed, interrupted, diverged) is closed properly and its status attribute set.

Frames are stored as float32 (1e-7 m on a 1 m tank is far below any particle spacing); probe
histories, times and diagnostics as float64.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from mps_cli import __version__

FORMAT = "mps-cli/1"
STATUSES = ("running", "completed", "interrupted", "diverged")

DIAGNOSTICS = {
    "time": ("f8", "s"),
    "dt": ("f8", "s"),
    "cg_iterations": ("i4", ""),
    "residual": ("f8", ""),
    "max_courant": ("f8", ""),
    "n_surface": ("i4", ""),
    "volume_ratio": ("f8", ""),
    "n_escaped": ("i4", ""),
    "wall_seconds": ("f8", "s"),
}
"""Per-step diagnostics: name -> (dtype, unit). volume_ratio is the mean n*/n0 of interior fluid;
n_escaped counts the fluid particles that have left the computation so far."""

FRAME_FIELDS = {
    "position": ("f4", (2,), "m"),
    "velocity": ("f4", (2,), "m/s"),
    "pressure": ("f4", (), "Pa"),
    "surface": ("bool", (), ""),
}


class StoreError(Exception):
    """An output file cannot be written or read; the message is one sentence for the user."""


@dataclass(frozen=True)
class ProbeInfo:
    name: str
    kind: str
    position: tuple[float, float]
    units: str


def check_writable(path: str | Path, overwrite: bool) -> Path:
    """Refuse to replace an existing file unless `overwrite`; refuse a missing folder."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise StoreError(f"output file {path} already exists; pass --overwrite to replace it or -o to choose another.")
    if path.exists() and path.is_dir():
        raise StoreError(f"output path {path} is a folder, not a file.")
    if not path.parent.exists():
        raise StoreError(f"the folder of output file {path} does not exist.")
    return path


class RunWriter:
    """Streams one run into an HDF5 file; use as a context manager or call `finish`."""

    def __init__(
        self,
        path: str | Path,
        *,
        case_toml: str,
        title: str,
        kind: np.ndarray,
        probes: Iterable[ProbeInfo],
        fields: Iterable[str],
        overwrite: bool = False,
        attributes: dict[str, Any] | None = None,
    ):
        self.path = check_writable(path, overwrite)
        self.fields = tuple(fields)
        self.probes = tuple(probes)
        count = int(kind.shape[0])
        # v110 objects: SWMR needs them, and HDF5 1.10-1.14 readers (ParaView, VTK) still read them.
        self._file = h5py.File(self.path, "w", libver=("v110", "latest"))
        f = self._file
        f.attrs.update(
            {
                "format": FORMAT,
                "version": __version__,
                "status": "running",
                "message": "",
                "title": title,
                "case": case_toml,
                "created": datetime.now(UTC).isoformat(timespec="seconds"),
            }
        )
        for key, value in (attributes or {}).items():
            f.attrs[key] = value
        f.create_dataset("particles/kind", data=kind.astype(np.int8))
        # When each fluid particle left the computation (NaN: never); its frames keep its last position.
        self._escape_time = f.create_dataset("particles/escape_time", data=np.full(count, np.nan))
        self._escape_time.attrs["units"] = "s"
        frames = f.create_group("frames")
        self._frame_sets = {"time": frames.create_dataset("time", (0,), "f8", maxshape=(None,), chunks=(256,))}
        self._frame_sets["tank"] = frames.create_dataset("tank", (0, 3), "f8", maxshape=(None, 3), chunks=(256, 3))
        for name in self.fields:
            dtype, tail, units = FRAME_FIELDS[name]
            dataset = frames.create_dataset(
                name, (0, count, *tail), dtype, maxshape=(None, count, *tail), chunks=(1, count, *tail)
            )
            dataset.attrs["units"] = units
            self._frame_sets[name] = dataset
        probe_group = f.create_group("probes", track_order=True)  # probes read back in the case's order
        self._probe_sets = {"time": probe_group.create_dataset("time", (0,), "f8", maxshape=(None,), chunks=(4096,))}
        for probe in self.probes:
            dataset = probe_group.create_dataset(probe.name, (0,), "f8", maxshape=(None,), chunks=(4096,))
            dataset.attrs.update({"kind": probe.kind, "position": probe.position, "units": probe.units})
            self._probe_sets[probe.name] = dataset
        diagnostics = f.create_group("diagnostics")
        self._diag_sets = {}
        for name, (dtype, units) in DIAGNOSTICS.items():
            dataset = diagnostics.create_dataset(name, (0,), dtype, maxshape=(None,), chunks=(4096,))
            dataset.attrs["units"] = units
            self._diag_sets[name] = dataset
        self._probe_rows: list[tuple[float, dict[str, float]]] = []
        self._diag_rows: list[dict[str, float]] = []
        self.frames_written = 0
        f.swmr_mode = True
        self._closed = False

    # ---- appending ----

    def add_probe_sample(self, time: float, values: dict[str, float]) -> None:
        self._probe_rows.append((time, values))

    def add_diagnostics(self, row: dict[str, float]) -> None:
        self._diag_rows.append(row)

    def set_escape_times(self, escape_time: np.ndarray) -> None:
        """Record when particles left the computation (written in place, flushed with the next frame)."""
        self._escape_time[:] = escape_time

    def write_frame(self, time: float, tank_pose: tuple[float, float, float], state: dict[str, np.ndarray]) -> None:
        """Append one particle frame, then flush everything buffered so far to disk."""
        index = self.frames_written
        _append(self._frame_sets["time"], np.array([time]))
        _append(self._frame_sets["tank"], np.array([tank_pose]))
        for name in self.fields:
            dataset = self._frame_sets[name]
            dataset.resize(index + 1, axis=0)
            dataset[index] = state[name]
        self.frames_written += 1
        self.flush()

    def flush(self) -> None:
        if self._probe_rows:
            _append(self._probe_sets["time"], np.array([t for t, _ in self._probe_rows]))
            for probe in self.probes:
                _append(self._probe_sets[probe.name], np.array([v[probe.name] for _, v in self._probe_rows]))
            self._probe_rows.clear()
        if self._diag_rows:
            for name, dataset in self._diag_sets.items():
                _append(dataset, np.array([row[name] for row in self._diag_rows]))
            self._diag_rows.clear()
        for dataset in (*self._frame_sets.values(), *self._probe_sets.values(), *self._diag_sets.values()):
            dataset.flush()
        self._escape_time.flush()

    def finish(self, status: str, message: str = "", attributes: dict[str, Any] | None = None) -> None:
        """Flush, close, and record how the run ended (the file leaves SWMR mode for good)."""
        if self._closed:
            return
        assert status in STATUSES
        self.flush()
        self._file.close()
        self._closed = True
        with h5py.File(self.path, "r+") as f:
            f.attrs["status"] = status
            f.attrs["message"] = message
            f.attrs["finished"] = datetime.now(UTC).isoformat(timespec="seconds")
            for key, value in (attributes or {}).items():
                f.attrs[key] = value

    def __enter__(self) -> RunWriter:
        return self

    def __exit__(self, kind: Any, error: Any, traceback: Any) -> None:
        if not self._closed:
            self.finish("interrupted", f"the run stopped: {error!r}" if error else "")


def _append(dataset: h5py.Dataset, values: np.ndarray) -> None:
    start = dataset.shape[0]
    dataset.resize(start + len(values), axis=0)
    dataset[start:] = values


# --------------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------------


def open_run(path: str | Path) -> h5py.File:
    """Open a run file read-only, also one whose writer was killed (it is then read in SWMR mode)."""
    path = Path(path)
    if not path.exists():
        raise StoreError(f"run file {path} does not exist.")
    if not h5py.is_hdf5(path):
        raise StoreError(f"{path} is not an HDF5 file.")
    try:
        f = h5py.File(path, "r")
    except OSError:
        try:
            f = h5py.File(path, "r", swmr=True)
        except OSError as error:
            raise StoreError(f"{path} cannot be opened as a run file: {error}.") from None
    if f.attrs.get("format") != FORMAT:
        f.close()
        raise StoreError(f"{path} is an HDF5 file but not an mps-cli run file (no format = {FORMAT!r}).")
    return f


@dataclass
class RunSummary:
    """What a run file says about itself, for `mps info` and tests."""

    path: str
    title: str
    status: str
    message: str
    version: str
    counts: dict[str, int]
    frames: int
    steps: int
    simulated_time: float
    wall_seconds: float
    probes: dict[str, dict[str, Any]]
    escaped: int = 0  # fluid particles that left the computation
    first_escape: float | None = None  # s


def summarize(path: str | Path) -> RunSummary:
    """Status, counts and per-probe peaks of a run file."""
    with open_run(path) as f:
        kind = f["particles/kind"][:]
        diag_time = f["diagnostics/time"][:]
        probes = {}
        probe_time = f["probes/time"][:]
        for name, dataset in f["probes"].items():
            if name == "time":
                continue
            values = dataset[:]
            peak = int(np.nanargmax(values)) if np.any(np.isfinite(values)) else None
            probes[name] = {
                "kind": str(dataset.attrs["kind"]),
                "units": str(dataset.attrs["units"]),
                "position": [float(v) for v in dataset.attrs["position"]],
                "samples": int(len(values)),
                "peak": float(values[peak]) if peak is not None else None,
                "peak_time": float(probe_time[peak]) if peak is not None else None,
            }
        return RunSummary(
            path=os.fspath(path),
            title=str(f.attrs.get("title", "")),
            status=str(f.attrs["status"]),
            message=str(f.attrs.get("message", "")),
            version=str(f.attrs.get("version", "")),
            counts={
                "fluid": int(np.count_nonzero(kind == 0)),
                "wall": int(np.count_nonzero(kind == 1)),
                "dummy": int(np.count_nonzero(kind == 2)),
                "total": int(len(kind)),
            },
            frames=int(f["frames/time"].shape[0]),
            steps=int(len(diag_time)),
            simulated_time=float(diag_time[-1]) if len(diag_time) else 0.0,
            # The whole run's wall time once it has ended; the sum of the steps' while it runs.
            wall_seconds=float(f.attrs.get("wall_seconds", f["diagnostics/wall_seconds"][:].sum())),
            probes=probes,
            **_escapes(f),
        )


def _escapes(f: h5py.File) -> dict[str, Any]:
    """How many fluid particles left the computation, and when the first did (files before 0.2: none)."""
    if "particles/escape_time" not in f:
        return {}
    times = f["particles/escape_time"][:]
    left = times[np.isfinite(times)]
    return {"escaped": int(left.size), "first_escape": float(left.min()) if left.size else None}
