"""The HDF5 run file (DESIGN.md section 3): a streaming writer and a reader.

The writer creates every dataset up front, then switches the file to single-writer/multiple-reader
(SWMR) mode and appends as the run goes, flushing at every frame. SWMR keeps the file consistent on
disk at every flush, so a run that is killed (even with SIGKILL) leaves a file holding everything up
to its last frame. Such a file still carries HDF5's "open for writing" mark: plain `h5py.File(path)`
refuses it, `h5py.File(path, "r", swmr=True)` and `open_run(path)` read it. A run that ends in any
other way (completed, interrupted, diverged) is closed properly and its status attribute set.

Frames are stored as float32 (1e-7 m on a 1 m tank is far below any particle spacing); probe
histories, times and diagnostics as float64. Float32 positions are not the state a run goes on
from, so the writer also keeps, in `/restart`, the exact float64 state of the last frame (whatever
`run.py` hands it), overwritten in place at every frame in two alternating slots: a writer killed
while it writes one slot leaves the other whole. `mps run --resume` continues from it.

A file whose writer died keeps status `running`; `recover_run` rewrites it as a clean file with
status `killed` (plain HDF5 readers, ParaView among them, then open it). Whether the writer died is
told by the process id and host the writer records (`writer_alive`).
"""

from __future__ import annotations

import contextlib
import math
import os
import socket
import tempfile
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from mps_cli import __version__

FORMAT = "mps-cli/1"
STATUSES = ("running", "completed", "interrupted", "diverged", "killed")
"""`running` while the writer works (and in the file of a writer that died); `killed`: such a file
after `mps recover`; the others say how a run ended."""

GROWING = ("frames", "probes", "diagnostics")
"""The groups whose datasets grow with the run, each by rows of its own (frames, samples, steps)."""

RESTART_LAYOUT = 2  # version of the /restart group's layout (2: the AMG setup rule's two counters)
RESTART_SLOTS = 2
ENDED_ATTRIBUTES = ("finished", "wall_seconds", "steps", "escaped")
"""Root attributes written when a run ends; a resumed run drops them until it ends again."""

STALE_SECONDS = 600.0
"""A file written on another machine (or by a version that recorded no writer process) counts as
left by a dead writer once it has not changed for this long (a running writer flushes every frame)."""

_COPY_BLOCK_BYTES = 64 * 2**20  # rows copied at a time: bounded memory for files of any size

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


@dataclass(frozen=True)
class RestartArray:
    """One array of the restart state: its dtype and shape; a leading None is a length that changes
    from frame to frame. `names` label the entries of a short vector (kept as an attribute)."""

    dtype: str
    shape: tuple[int | None, ...]
    names: tuple[str, ...] = ()


@dataclass(frozen=True)
class RestartRecord:
    """The restart state of one frame, as `read_restart` finds it."""

    frame: int  # row in /frames
    time: float  # s, /frames/time of that row
    probe_rows: int  # /probes rows written up to that frame
    diagnostics_rows: int  # /diagnostics rows written up to that frame
    arrays: dict[str, np.ndarray] = field(repr=False)
    names: dict[str, tuple[str, ...]] = field(default_factory=dict)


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
    """Streams one run into an HDF5 file; use as a context manager or call `finish`.

    With `restart`, the file gets a /restart group of that layout, and `write_frame` takes the
    frame's exact state to keep there. `RunWriter.reopen` appends to a file a run left (resume).
    """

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
        restart: dict[str, RestartArray] | None = None,
    ):
        self.path = check_writable(path, overwrite)
        fields, probes = tuple(fields), tuple(probes)
        count = int(kind.shape[0])
        # v110 objects: SWMR needs them, and HDF5 1.10-1.14 readers (ParaView, VTK) still read them.
        f = h5py.File(self.path, "w", libver=("v110", "latest"))
        f.attrs.update(
            {
                "format": FORMAT,
                "version": __version__,
                "status": "running",
                "message": "",
                "title": title,
                "case": case_toml,
                "created": datetime.now(UTC).isoformat(timespec="seconds"),
                **_writer_attributes(),
            }
        )
        for key, value in (attributes or {}).items():
            f.attrs[key] = value
        f.create_dataset("particles/kind", data=kind.astype(np.int8))
        # When each fluid particle left the computation (NaN: never); its frames keep its last position.
        escape_time = f.create_dataset("particles/escape_time", data=np.full(count, np.nan))
        escape_time.attrs["units"] = "s"
        frames = f.create_group("frames")
        frames.create_dataset("time", (0,), "f8", maxshape=(None,), chunks=(256,))
        frames.create_dataset("tank", (0, 3), "f8", maxshape=(None, 3), chunks=(256, 3))
        for name in fields:
            dtype, tail, units = FRAME_FIELDS[name]
            dataset = frames.create_dataset(
                name, (0, count, *tail), dtype, maxshape=(None, count, *tail), chunks=(1, count, *tail)
            )
            dataset.attrs["units"] = units
        probe_group = f.create_group("probes", track_order=True)  # probes read back in the case's order
        probe_group.create_dataset("time", (0,), "f8", maxshape=(None,), chunks=(4096,))
        for probe in probes:
            dataset = probe_group.create_dataset(probe.name, (0,), "f8", maxshape=(None,), chunks=(4096,))
            dataset.attrs.update({"kind": probe.kind, "position": probe.position, "units": probe.units})
        diagnostics = f.create_group("diagnostics")
        for name, (dtype, units) in DIAGNOSTICS.items():
            dataset = diagnostics.create_dataset(name, (0,), dtype, maxshape=(None,), chunks=(4096,))
            dataset.attrs["units"] = units
        if restart is not None:
            _create_restart(f, restart)
        self._bind(f, fields, probes)

    @classmethod
    def reopen(cls, path: str | Path, attributes: dict[str, Any] | None = None) -> RunWriter:
        """Append to a cleanly closed run file, e.g. a copy that `clean_copy` cut to a restart frame:
        status `running` again, the end attributes dropped, `attributes` set; then SWMR as for a new run."""
        self = cls.__new__(cls)
        self.path = Path(path)
        try:
            f = h5py.File(self.path, "r+", libver=("v110", "latest"))
        except OSError as error:
            raise StoreError(f"{self.path} cannot be opened for writing: {error}.") from None
        for key in ENDED_ATTRIBUTES:
            if key in f.attrs:
                del f.attrs[key]
        f.attrs.update({"status": "running", "message": "", **_writer_attributes(), **(attributes or {})})
        fields = tuple(name for name in FRAME_FIELDS if name in f["frames"])
        probes = tuple(
            ProbeInfo(name, str(d.attrs["kind"]), tuple(float(v) for v in d.attrs["position"]), str(d.attrs["units"]))
            for name, d in f["probes"].items()
            if name != "time"
        )
        self._bind(f, fields, probes)
        return self

    def _bind(self, f: h5py.File, fields: tuple[str, ...], probes: tuple[ProbeInfo, ...]) -> None:
        """Take hold of the file's datasets, then enter SWMR mode (no new objects after this)."""
        self._file = f
        self.fields = fields
        self.probes = probes
        self._escape_time = f["particles/escape_time"]
        self._frame_sets = {name: f["frames"][name] for name in ("time", "tank", *fields)}
        self._probe_sets = {name: f["probes"][name] for name in ("time", *(p.name for p in probes))}
        self._diag_sets = {name: f["diagnostics"][name] for name in DIAGNOSTICS}
        slots = [f["restart"][f"slot{k}"] for k in range(RESTART_SLOTS)] if "restart" in f else []
        # Each slot's datasets, opened once: opening one by name costs 0.1 ms, 16 of them a frame.
        self._slots = [{name: slot[name] for name in slot} for slot in slots]
        self._growing = {name for slot in self._slots for name, d in slot.items() if d.maxshape[:1] == (None,)}
        # Write next into the slot holding the older state, never over the newest one.
        self._slot = int(np.argmin([s["frame"][()] for s in self._slots])) if self._slots else 0
        self._probe_rows: list[tuple[float, dict[str, float]]] = []
        self._diag_rows: list[dict[str, float]] = []
        self.frames_written = _complete_rows(f["frames"])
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

    def write_frame(
        self,
        time: float,
        tank_pose: tuple[float, float, float],
        state: dict[str, np.ndarray],
        restart: dict[str, np.ndarray] | None = None,
    ) -> None:
        """Append one particle frame, then flush everything buffered so far to disk; with `restart`,
        then keep that exact state as this frame's restart state."""
        index = self.frames_written
        _append(self._frame_sets["time"], np.array([time]))
        _append(self._frame_sets["tank"], np.array([tank_pose]))
        for name in self.fields:
            _append(self._frame_sets[name], state[name][np.newaxis])
        self.frames_written += 1
        self.flush()
        if restart is not None and self._slots:
            self._write_restart(index, restart)

    def _write_restart(self, frame: int, arrays: dict[str, np.ndarray]) -> None:
        """Overwrite the older slot: marked invalid first, its frame number written last, each
        step flushed, so a writer killed half-way leaves the newer slot as it was."""
        slot = self._slots[self._slot]
        layout = set(slot) - {"frame", "rows"}
        if set(arrays) != layout:
            raise ValueError(f"the restart state has {sorted(arrays)}, the file's layout {sorted(layout)}")
        stamp = slot["frame"]
        _write(stamp, -1)
        stamp.flush()
        _write(slot["rows"], [self._probe_sets["time"].shape[0], self._diag_sets["time"].shape[0]])
        slot["rows"].flush()
        for name, values in arrays.items():
            dataset = slot[name]
            values = np.asarray(values)
            if name in self._growing:
                dataset.id.set_extent(values.shape)
            if values.size:
                _write(dataset, values)
            dataset.flush()
        _write(stamp, frame)
        stamp.flush()
        self._slot = (self._slot + 1) % RESTART_SLOTS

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

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> RunWriter:
        return self

    def __exit__(self, kind: Any, error: Any, traceback: Any) -> None:
        if not self._closed:
            self.finish("interrupted", f"the run stopped: {error!r}" if error else "")


def _writer_attributes() -> dict[str, Any]:
    """Who writes the file, so that a reader can tell a live writer from a dead one (`writer_alive`)."""
    return {"writer_host": socket.gethostname(), "writer_pid": os.getpid(), "writer_started": time.time()}


def _create_restart(f: h5py.File, layout: dict[str, RestartArray]) -> None:
    """The /restart group: RESTART_SLOTS slots of the layout, each with `frame` (the /frames row its
    state belongs to, -1: none or being written) and `rows` (probe and diagnostics rows by then)."""
    group = f.create_group("restart")
    group.attrs.update({"layout": RESTART_LAYOUT, "slots": RESTART_SLOTS})
    for k in range(RESTART_SLOTS):
        slot = group.create_group(f"slot{k}")
        slot.create_dataset("frame", data=np.int64(-1))
        rows = slot.create_dataset("rows", data=np.zeros(2, np.int64))
        rows.attrs["names"] = ["probe_rows", "diagnostics_rows"]
        for name, spec in layout.items():
            if spec.shape and spec.shape[0] is None:
                tail = tuple(spec.shape[1:])
                chunk = (max(1, 65536 // max(1, math.prod(tail))), *tail)
                dataset = slot.create_dataset(name, (0, *tail), spec.dtype, maxshape=(None, *tail), chunks=chunk)
            else:
                # Written now, so its storage exists before SWMR mode: space allocated on a first
                # write in SWMR mode lies beyond the end of file a reader of a killed writer's file sees.
                dataset = slot.create_dataset(name, data=np.zeros(spec.shape, spec.dtype))
            if spec.names:
                dataset.attrs["names"] = list(spec.names)


def _append(dataset: h5py.Dataset, values: np.ndarray) -> None:
    """Rows appended to a dataset that grows along its first axis, by HDF5's own write on their
    hyperslab (see `_write`); rows of another shape are refused before the dataset grows."""
    values = np.asarray(values, dtype=dataset.dtype, order="C")
    start, *tail = dataset.shape
    if values.shape[1:] != tuple(tail):
        raise ValueError(f"rows of {dataset.name} have shape {tuple(tail)}, the values {values.shape[1:]}")
    dataset.id.set_extent((start + len(values), *tail))
    if len(values):
        file_space = dataset.id.get_space()
        file_space.select_hyperslab((start,) + (0,) * len(tail), values.shape)
        dataset.id.write(h5py.h5s.create_simple(values.shape), file_space, values)


def _write(dataset: h5py.Dataset, values: Any) -> None:
    """dataset[...] = values, in one call of HDF5's own write. h5py's item assignment builds its
    selections in Python, 0.1-0.25 ms a call: most of the 10 ms a frame of case 1 took to write
    (about 30 writes a frame: the frame, the probe and diagnostics rows since the last one, the
    restart slot). The values are cast to the dataset's type first, as item assignment casts them;
    their shape must be the dataset's: HDF5 would read a whole dataset's worth from a smaller
    buffer."""
    values = np.asarray(values, dtype=dataset.dtype, order="C")
    if values.shape != dataset.shape:
        raise ValueError(f"{dataset.name} has shape {dataset.shape}, the values {values.shape}")
    dataset.id.write(h5py.h5s.ALL, h5py.h5s.ALL, values)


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


def _complete_rows(group: h5py.Group) -> int:
    """Rows every dataset of a growing group holds: a killed writer may leave one a flush ahead."""
    return min((d.shape[0] for d in group.values() if isinstance(d, h5py.Dataset)), default=0)


def complete_rows(f: h5py.File) -> dict[str, int]:
    """Complete rows of each growing group: frames, probe samples, diagnostics (steps)."""
    return {name: _complete_rows(f[name]) for name in GROWING}


def read_restart(f: h5py.File) -> RestartRecord | None:
    """The newest whole restart state of an open run file whose frame is complete; None when the
    file has none (written before the restart group existed, or killed before its first frame)."""
    if "restart" not in f:
        return None
    if int(f["restart"].attrs.get("layout", 0)) != RESTART_LAYOUT:
        raise StoreError(
            f"the /restart group of {f.filename} has layout {f['restart'].attrs.get('layout')}, this mps-cli "
            f"reads layout {RESTART_LAYOUT}; continue it with the mps-cli version that wrote it."
        )
    rows = complete_rows(f)
    candidates = []
    for slot in f["restart"].values():
        frame = int(slot["frame"][()])
        probe_rows, diagnostics_rows = (int(v) for v in slot["rows"][:])
        if 0 <= frame < rows["frames"] and probe_rows <= rows["probes"] and diagnostics_rows <= rows["diagnostics"]:
            candidates.append((frame, slot, probe_rows, diagnostics_rows))
    for frame, slot, probe_rows, diagnostics_rows in sorted(candidates, key=lambda c: -c[0]):
        try:
            arrays = {key: slot[key][()] for key in slot if key not in ("frame", "rows")}
            names = {key: tuple(str(v) for v in slot[key].attrs["names"]) for key in slot if "names" in slot[key].attrs}
        except (KeyError, OSError):  # a dataset a dying writer left unreadable: try the older slot
            continue
        return RestartRecord(frame, float(f["frames/time"][frame]), probe_rows, diagnostics_rows, arrays, names)
    return None


@dataclass(frozen=True)
class WriterCheck:
    """Whether the process that writes a `running` file is still at it, and how that was told."""

    alive: bool
    reason: str  # a clause for a message: "process 4711 on host is gone"


def writer_alive(path: str | Path, attrs: Any) -> WriterCheck:
    """Is the writer of a file whose status is `running` still writing it?

    On the machine that wrote it, the process id it recorded tells: gone (or a zombie, or a newer
    process that reuses the id) means the writer died. A file from another machine, or from a
    version that recorded no process, counts as dead once unchanged for STALE_SECONDS.
    """
    host = str(attrs.get("writer_host", ""))
    pid = int(attrs.get("writer_pid", 0))
    if pid and host == socket.gethostname():
        if _process_writes(pid, float(attrs.get("writer_started", 0.0))):
            return WriterCheck(True, f"process {pid} on this machine is writing it")
        return WriterCheck(False, f"its writer, process {pid} on this machine, is gone")
    age = time.time() - Path(path).stat().st_mtime
    where = f" on {host}" if host else ""
    if age > STALE_SECONDS:
        return WriterCheck(False, f"it has not changed for {age / 60:.0f} min (its writer ran{where or ' elsewhere'})")
    return WriterCheck(
        True,
        f"it changed {age:.0f} s ago and its writer{where} cannot be checked from here; "
        f"it counts as dead after {STALE_SECONDS / 60:.0f} min without a change",
    )


def _process_writes(pid: int, started: float) -> bool:
    """Whether process `pid` lives and is the one that opened the file at `started` (epoch s)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # someone else's process: it exists
    try:  # Linux: a zombie has died; a process younger than the file reuses the id
        stat = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        lines = Path("/proc/stat").read_text().splitlines()
        boot = next(float(line.split()[1]) for line in lines if line.startswith("btime"))
    except (OSError, IndexError, StopIteration, ValueError):
        return True
    if stat[0] == "Z":
        return False
    process_started = boot + int(stat[19]) / os.sysconf("SC_CLK_TCK")
    return not started or process_started <= started + 2.0  # btime has whole seconds


def clean_copy(
    source: h5py.File,
    target: str | Path,
    rows: dict[str, int] | None = None,
    attributes: dict[str, Any] | None = None,
) -> None:
    """Copy an open run file into a new, cleanly closed file `target`: every group, dataset and
    attribute, the growing groups cut to `rows` (default: their complete rows), the root attributes
    updated with `attributes`. A restart slot whose frame is not kept is marked empty."""
    rows = complete_rows(source) if rows is None else rows
    with h5py.File(target, "w", libver=("v110", "latest")) as f:
        _copy_attributes(source, f)
        for key, value in (attributes or {}).items():
            f.attrs[key] = value
        _copy_members(source, f, rows)
        if "restart" in f:
            for slot in f["restart"].values():
                if int(slot["frame"][()]) >= rows["frames"]:
                    slot["frame"][()] = -1


def _copy_members(source: h5py.Group, target: h5py.Group, rows: dict[str, int]) -> None:
    length = rows.get(source.name.strip("/"))  # set for the datasets of a growing group only
    for name, item in source.items():
        if isinstance(item, h5py.Group):
            tracked = bool(item.id.get_create_plist().get_link_creation_order())
            group = target.create_group(name, track_order=True if tracked else None)
            _copy_attributes(item, group)
            _copy_members(item, group, rows)
        else:
            _copy_dataset(item, target, name, length)


def _copy_dataset(source: h5py.Dataset, group: h5py.Group, name: str, length: int | None) -> None:
    """Copy one dataset with its layout (chunks, maxshape, filters), the first `length` rows only."""
    shape = source.shape
    if length is not None and shape:
        shape = (min(length, shape[0]), *shape[1:])
    layout: dict[str, Any] = {}
    if source.chunks:
        layout = {
            "chunks": source.chunks,
            "maxshape": source.maxshape,
            "compression": source.compression,
            "compression_opts": source.compression_opts,
            "shuffle": source.shuffle,
            "fletcher32": source.fletcher32,
        }
    target = group.create_dataset(name, shape=shape, dtype=source.dtype, **layout)
    _copy_attributes(source, target)
    if not shape:
        target[()] = source[()]
        return
    row_bytes = max(1, source.dtype.itemsize * math.prod(shape[1:]))
    block = max(1, _COPY_BLOCK_BYTES // row_bytes)
    for start in range(0, shape[0], block):
        stop = min(start + block, shape[0])
        target[start:stop] = source[start:stop]


def _copy_attributes(source: h5py.HLObject, target: h5py.HLObject) -> None:
    for key in source.attrs:
        target.attrs.create(key, source.attrs[key], dtype=source.attrs.get_id(key).dtype)


def replace_file(temporary: Path, path: Path) -> None:
    """Put `temporary` in the place of `path` at once (os.replace), with `path`'s permissions."""
    with contextlib.suppress(OSError):  # the permissions of a new file are a lesser loss than the run
        os.chmod(temporary, Path(path).stat().st_mode & 0o7777)
    os.replace(temporary, path)


@dataclass(frozen=True)
class Recovery:
    """What `recover_run` did: nothing for a clean file (`recovered` False), else what it kept."""

    path: Path
    recovered: bool
    status: str  # the file's status now
    frames: int = 0
    last_frame_time: float = 0.0  # s
    probe_samples: int = 0
    steps: int = 0
    reason: str = ""  # how the writer was found dead


def recover_run(path: str | Path) -> Recovery:
    """Rewrite the file of a run whose writer died as a clean file with status `killed`.

    Every complete frame, probe sample and diagnostics row is kept (a row a dataset held beyond the
    others is a write the kill cut short). The copy goes to a temporary file in the same folder,
    which replaces the original only once it is complete, so a recovery that fails leaves the file
    as it was. A cleanly closed file needs nothing and is left alone; a live writer's is refused.
    """
    path = Path(path)
    with open_run(path) as f:
        status = str(f.attrs.get("status", ""))
        if status != "running":
            return Recovery(path, recovered=False, status=status)
        check = writer_alive(path, f.attrs)
        if check.alive:
            raise StoreError(
                f"{path} is still being written ({check.reason}); recover it only once its run has ended or was killed."
            )
        rows = complete_rows(f)
        last = float(f["frames/time"][rows["frames"] - 1]) if rows["frames"] else 0.0
        message = (
            f"the run stopped without closing the file after its last frame at t = {last:.5f} s: "
            f"{check.reason}; mps recover kept every frame"
        )
        attributes = {
            "status": "killed",
            "message": message,
            "recovered": datetime.now(UTC).isoformat(timespec="seconds"),
        }
        temporary = temporary_beside(path, ".recover")
        try:
            clean_copy(f, temporary, rows, attributes)
        except OSError as error:
            temporary.unlink(missing_ok=True)
            raise StoreError(
                f"{path} could not be recovered, it is left as it was: writing its copy failed ({error})."
            ) from None
        except BaseException:
            temporary.unlink(missing_ok=True)
            raise
    try:
        replace_file(temporary, path)
    except OSError as error:
        temporary.unlink(missing_ok=True)
        raise StoreError(f"{path} could not be replaced by its recovered copy: {error.strerror}.") from None
    return Recovery(path, True, "killed", rows["frames"], last, rows["probes"], rows["diagnostics"], check.reason)


def temporary_beside(path: Path, tag: str) -> Path:
    """A new, unique file name in the folder of `path` (the same file system, so os.replace is atomic)."""
    handle, name = tempfile.mkstemp(prefix=f".{path.name}{tag}-", suffix=".h5", dir=path.parent)
    os.close(handle)
    return Path(name)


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
