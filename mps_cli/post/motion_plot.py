"""`mps plot --motion RUN.h5`: the tank motion a run applied, as displacement of the rotation centre.

Drawn from the run's stored case (the same sines or spline the solver used, on a fine time grid),
with the tank pose of every stored frame on top, so that what the file holds can be checked
against what was asked for. If a motion file named by the case has gone, the frames alone are drawn.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from mps_cli import motion
from mps_cli.case import CaseError, parse_stored_case
from mps_cli.post import PostError
from mps_cli.store import open_run


def centre_displacement(poses: np.ndarray, centre: tuple[float, float]) -> np.ndarray:
    """(N, 3) x and y displacement [m] of the rotation centre and the angle [rad], from tank poses
    (x, y, angle) of the tank-frame origin: C = o + R(angle) c, displacement C - c."""
    cos_a, sin_a = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    cx, cy = centre
    x = poses[:, 0] + cos_a * cx - sin_a * cy - cx
    y = poses[:, 1] + sin_a * cx + cos_a * cy - cy
    return np.stack([x, y, poses[:, 2]], axis=1)


def plot_motion(run_path: str | Path, output: str | Path, *, dpi: int = 150) -> Path:
    """Three panels against time: sway x [mm], heave y [mm] and roll angle [deg] of the centre."""
    from mps_cli.post.plot import new_figure, save_figure

    run_path = Path(run_path)
    with open_run(run_path) as f:
        times = np.asarray(f["frames/time"][:], dtype=float)
        poses = np.asarray(f["frames/tank"][:], dtype=float)
        case_text = str(f.attrs.get("case", ""))
        title = str(f.attrs.get("title", run_path.stem))
    if times.size == 0:
        raise PostError(f"{run_path} holds no frame, so no motion to draw.")
    try:
        case = parse_stored_case(case_text, source=str(run_path))
    except CaseError as error:
        case, note = None, f"motion from the frames only: {error}"
    else:
        note = ""
    centre = case.roll_center if case is not None else (0.0, 0.0)
    frames = centre_displacement(poses, centre)
    fig = new_figure(7.0, 6.0)
    axes = fig.subplots(3, 1, sharex=True)
    scales = ((1000.0, "sway x [mm]"), (1000.0, "heave y [mm]"), (180.0 / math.pi, "roll [deg]"))
    if case is not None:
        fine = np.linspace(0.0, max(float(times[-1]), 1e-9), 2001)
        curve = np.array([motion.excitation(case, t)[:, 0] for t in fine])
        for ax, (scale, _), values in zip(axes, scales, curve.T, strict=True):
            ax.plot(fine, scale * values, color="C0", lw=1.2, label=f"applied ({case.motion.kind})")
    for ax, (scale, label), values in zip(axes, scales, frames.T, strict=True):
        ax.plot(times, scale * values, "o", color="C1", ms=2.5, label="stored frames")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time [s]")
    where = f"centre ({centre[0]:g}, {centre[1]:g}) m" if case is not None else "tank origin"
    axes[0].set_title(f"{title}\nmotion of the rotation {where}" + (f"\n{note}" if note else ""), fontsize=9)
    return save_figure(fig, output, dpi)
