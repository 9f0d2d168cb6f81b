"""Tabulated tank motion: reading a motion file (time, x, y, angle) into arrays, with line numbers.

A motion file is a text table of samples, one per line, separated by whitespace or commas. Lines
that are empty or start with `#` are skipped, and so is a first non-comment line that is not
numbers (a header). The columns are, in order, `motion.columns` (default time, x, y, angle): x and
y are the displacement of the rotation centre `motion.center` in metres (or `motion.length_unit`),
angle the roll angle in degrees (or `motion.angle_unit`), counter-clockwise; time is in seconds. A
column the file does not have is zero.

A strong-motion record in the PEER format (.DT2: a few header lines, one of them `NPTS= n, DT= d
SEC`, then n displacements in cm, several per line) is read too: it drives the one degree of
freedom `motion.columns` names (x unless `columns = ["y"]`), sample k at t = k d. Acceleration and
velocity records (.AT2, .VT2) are refused: integrating them twice needs a baseline correction that
PEER has already made for the .DT2 it publishes beside them. `motion.scale` multiplies every
displacement and angle (record scaling).

This module knows nothing of cases or solvers, so that the case validator can read a file (and
name the faulty line) without importing the motion model.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

ROLES = ("time", "x", "y", "angle")
SKIP = "-"
LENGTH_UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}
ANGLE_UNITS = {"deg": math.pi / 180.0, "rad": 1.0}
TIME_UNITS = {"s": 1.0, "ms": 0.001}

_SEPARATOR = re.compile(r"[,\s;]+")


class MotionFileError(ValueError):
    """A motion file cannot be used; the message is one sentence naming the file and the line."""


@dataclass(frozen=True, eq=False)  # hashed by identity: one table per file version (see the cache)
class MotionTable:
    """Samples of a rigid motion: time [s], x and y [m] of the rotation centre, angle [rad]."""

    time: np.ndarray
    x: np.ndarray
    y: np.ndarray
    angle: np.ndarray

    @property
    def end(self) -> float:
        return float(self.time[-1])


def _parse_line(text: str) -> list[float] | None:
    """The numbers of one line, or None when it is not all numbers."""
    fields = [f for f in _SEPARATOR.split(text.strip()) if f]
    try:
        return [float(f) for f in fields]
    except ValueError:
        return None


def read_motion_table(
    path: str | Path,
    columns: tuple[str, ...] = ROLES,
    time_unit: str = "s",
    length_unit: str = "m",
    angle_unit: str = "deg",
    scale: float = 1.0,
) -> MotionTable:
    """Read and check a motion file; see the module docstring for the format.

    Refused, with the line number: a line of numbers with fewer columns than `columns` names or a
    non-number in it after the header, a time that does not increase, a first sample after t = 0,
    fewer than two samples; a PEER record whose sample count is not its NPTS. The result is cached
    by path, modification time and options.
    """
    path = Path(path)
    try:
        stamp = os.stat(path).st_mtime_ns
    except FileNotFoundError:
        raise MotionFileError(f"motion.file {str(path)!r} does not exist.") from None
    except OSError as error:
        raise MotionFileError(f"motion.file {str(path)!r} cannot be read: {error.strerror}.") from None
    return _read_cached(str(path), stamp, tuple(columns), time_unit, length_unit, angle_unit, float(scale))


@lru_cache(maxsize=16)
def _read_cached(
    path: str,
    stamp: int,
    columns: tuple[str, ...],
    time_unit: str,
    length_unit: str,
    angle_unit: str,
    scale: float,
) -> MotionTable:
    del stamp  # part of the cache key only: an edited file is read again
    try:
        lines = Path(path).read_text(encoding="utf-8-sig").splitlines()  # -sig: a spreadsheet's BOM
    except (OSError, UnicodeDecodeError) as error:
        raise MotionFileError(f"motion.file {path!r} cannot be read as text: {error}.") from None
    peer = _peer_layout(lines)
    if peer is not None:
        table = _read_peer(path, lines, columns, *peer)
    else:
        table = _read_table(path, lines, columns, time_unit, length_unit, angle_unit)
    if scale != 1.0:
        table = MotionTable(table.time, table.x * scale, table.y * scale, table.angle * scale)
    return table


def _read_table(
    path: str, lines: list[str], columns: tuple[str, ...], time_unit: str, length_unit: str, angle_unit: str
) -> MotionTable:
    """A table with a time column (the module docstring's first format)."""
    if "time" not in columns:
        raise MotionFileError(f"motion.columns = {list(columns)!r} has no 'time' column.")
    named = [role for role in columns if role != SKIP]
    if len(named) != len(set(named)):
        raise MotionFileError(f"motion.columns = {list(columns)!r} names a column twice.")
    rows: list[list[float]] = []
    numbers_at: list[int] = []
    seen_data = False
    for number, line in enumerate(lines, start=1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        values = _parse_line(text)
        if values is None:
            fields = [f for f in _SEPARATOR.split(text) if f]
            if not seen_data and all(_parse_line(f) is None for f in fields):
                seen_data = True  # the header line: names only, no number in it
                continue
            raise MotionFileError(f"motion.file {path!r} line {number}: {text[:60]!r} is not a row of numbers.")
        seen_data = True
        if len(values) < len(columns):
            raise MotionFileError(
                f"motion.file {path!r} line {number} has {len(values)} columns; motion.columns names {len(columns)}."
            )
        if not all(math.isfinite(v) for v in values):
            raise MotionFileError(f"motion.file {path!r} line {number} holds a value that is not finite.")
        rows.append(values[: len(columns)])
        numbers_at.append(number)
    if len(rows) < 2:
        raise MotionFileError(f"motion.file {path!r} has {len(rows)} row(s) of numbers; at least two are needed.")
    table = np.array(rows, dtype=np.float64)
    scale = {"time": TIME_UNITS[time_unit], "x": LENGTH_UNITS[length_unit], "y": LENGTH_UNITS[length_unit]}
    scale["angle"] = ANGLE_UNITS[angle_unit]
    data = {role: np.zeros(len(rows)) for role in ROLES}
    for index, role in enumerate(columns):
        if role != SKIP:
            data[role] = table[:, index] * scale[role]
    time = data["time"]
    if time[0] > 0.0:
        raise MotionFileError(
            f"motion.file {path!r} line {numbers_at[0]}: the first sample is at t = {time[0]:g} s; "
            "the motion must start at or before t = 0."
        )
    steps = np.diff(time)
    bad = np.flatnonzero(steps <= 0.0)
    if bad.size:
        k = int(bad[0]) + 1
        raise MotionFileError(
            f"motion.file {path!r} line {numbers_at[k]}: time {time[k]:g} s does not increase "
            f"(the line before has {time[k - 1]:g} s)."
        )
    return MotionTable(time=time, x=data["x"], y=data["y"], angle=data["angle"])


# "NPTS=  4000, DT= .01000 SEC" (PEER strong-motion database) or "4000  0.0100  NPTS, DT" (NGA-West2).
_PEER_NPTS_DT = re.compile(r"NPTS\s*=\s*(\d+)\s*,\s*DT\s*=\s*([0-9.Ee+-]+)", re.IGNORECASE)
_PEER_NPTS_DT_NGA = re.compile(r"^\s*(\d+)\s+([0-9.Ee+-]+)\s+NPTS\s*,\s*DT", re.IGNORECASE)
_PEER_HEADER_LINES = 6  # the NPTS/DT line is the 4th in both layouts; allow a little more
_PEER_LENGTH = {"CM": 0.01, "MM": 0.001, "M": 1.0}


def _peer_layout(lines: list[str]) -> tuple[int, int, float, str] | None:
    """(header line count, NPTS, DT, header text) when the file is a PEER record, else None."""
    for index, line in enumerate(lines[:_PEER_HEADER_LINES]):
        found = _PEER_NPTS_DT.search(line) or _PEER_NPTS_DT_NGA.search(line)
        if found:
            try:
                dt = float(found.group(2))
            except ValueError:
                return None
            return index + 1, int(found.group(1)), dt, " ".join(lines[: index + 1])
    return None


def _read_peer(
    path: str, lines: list[str], columns: tuple[str, ...], header_lines: int, npts: int, dt: float, header: str
) -> MotionTable:
    """A PEER displacement record: NPTS samples DT apart, in the unit its header names."""
    upper = header.upper()
    for quantity, extension in (("ACCELERATION", "AT2"), ("VELOCITY", "VT2")):
        if quantity in upper and "DISPLACEMENT" not in upper:
            raise MotionFileError(
                f"motion.file {path!r} is a PEER {quantity.lower()} record (.{extension}); give the record's "
                "displacement file (.DT2), which PEER publishes beside it already baseline-corrected."
            )
    unit = re.search(r"UNITS OF\s+(CM|MM|M)\b", upper)
    if "DISPLACEMENT" not in upper or unit is None:
        raise MotionFileError(
            f"motion.file {path!r} has a PEER NPTS/DT line but its header does not say "
            "'DISPLACEMENT ... IN UNITS OF CM' (or M, MM)."
        )
    if not math.isfinite(dt) or dt <= 0.0:
        raise MotionFileError(f"motion.file {path!r} line {header_lines}: DT = {dt!r} must be a positive time step.")
    if columns == ROLES:
        role = "x"  # the default columns: a horizontal record sways the tank
    elif len(columns) == 1 and columns[0] in ("x", "y"):
        role = columns[0]
    else:
        raise MotionFileError(
            f"motion.columns = {list(columns)!r} does not fit a PEER record, which drives one degree of "
            "freedom: give ['x'] (the default) or ['y']."
        )
    values: list[float] = []
    for number, line in enumerate(lines[header_lines:], start=header_lines + 1):
        text = line.strip()
        if not text:
            continue
        row = _parse_line(text)
        if row is None or not all(math.isfinite(v) for v in row):
            raise MotionFileError(f"motion.file {path!r} line {number}: {text[:60]!r} is not a row of numbers.")
        values.extend(row)
        if len(values) > npts:
            raise MotionFileError(f"motion.file {path!r} line {number}: more samples than its NPTS = {npts}.")
    if len(values) < max(npts, 2):
        raise MotionFileError(
            f"motion.file {path!r} has {len(values)} samples; its header says NPTS = {npts} (at least 2)."
        )
    samples = np.array(values) * _PEER_LENGTH[unit.group(1)]
    zero = np.zeros(npts)
    return MotionTable(
        time=np.arange(npts) * dt,
        x=samples if role == "x" else zero,
        y=samples if role == "y" else zero,
        angle=zero.copy(),
    )
