"""`mps animate RUN.h5 -o RUN.gif|RUN.mp4`: the particle frames as a movie, coloured by pressure.

GIF goes through matplotlib's PillowWriter (Pillow ships with matplotlib), so it needs no external
program; MP4 goes through ffmpeg, which must be on PATH.
"""

from __future__ import annotations

import shutil
import sys
from collections.abc import Callable
from pathlib import Path

import click
import numpy as np

from mps_cli.post import PostError, tank_geometry, user_errors
from mps_cli.post.plot import UNITS, ParticleView, new_figure, panel_height
from mps_cli.store import open_run

FORMATS = (".gif", ".mp4")


class MissingFFmpegError(PostError):
    """MP4 output was asked for but ffmpeg is not installed."""


def frame_plan(times: np.ndarray, fps: int, every: int | None, start: float | None, end: float | None) -> list[int]:
    """Frame indices to draw: those in [start, end], every `every`-th (default: about real time)."""
    low = -np.inf if start is None else start - 1e-9
    high = np.inf if end is None else end + 1e-9
    chosen = np.flatnonzero((times >= low) & (times <= high))
    if chosen.size == 0:
        raise PostError("no particle frame lies in the chosen time range.")
    if every is None:
        # Frames are typically 0.02 s apart (50 per simulated second); at 25 fps every second frame
        # gives a movie that runs at about real time.
        interval = float(np.median(np.diff(times[chosen]))) if chosen.size > 1 else 1.0 / fps
        every = max(1, round(1.0 / (fps * interval))) if interval > 0 else 1
    return [int(i) for i in chosen[::every]]


def animate(
    run_path: str | Path,
    output: str | Path,
    *,
    fps: int = 25,
    every: int | None = None,
    start: float | None = None,
    end: float | None = None,
    tank_frame: bool = False,
    units: str = "auto",
    vmax: float | None = None,
    dpi: int = 100,
    progress: Callable[[int, int], None] | None = None,
) -> Path:
    """Write the particle frames of a run as a GIF or MP4; returns the output path."""
    from matplotlib.animation import FFMpegWriter, FuncAnimation, PillowWriter

    output = Path(output)
    suffix = output.suffix.lower()
    if suffix not in FORMATS:
        raise PostError(f"cannot write an animation as {output.name}; use a .gif or .mp4 file name.")
    if suffix == ".mp4" and shutil.which("ffmpeg") is None:
        raise MissingFFmpegError("MP4 output needs ffmpeg, which is not installed; install it or write a .gif instead.")
    if not output.parent.exists():
        raise PostError(f"the folder of output file {output} does not exist.")
    with open_run(run_path) as f:
        frames = frame_plan(f["frames/time"][:], fps, every, start, end)
        fig = new_figure(7.0, panel_height(tank_geometry(f), 7.0), pad=0.12)
        ax = fig.add_subplot()
        view = ParticleView(ax, f, tank_frame=tank_frame, units=units, vmax=vmax, frames=frames)
        view.colorbar(fig)
        fig.suptitle(str(f.attrs.get("title", "")), fontsize="medium")

        def update(index: int) -> tuple:
            view.draw(index)
            return (view.discs, view.outline, view.label)

        view.draw(frames[0])
        fig.canvas.draw()
        # Lay the figure out once: the limits never change, and a fixed layout keeps frames from jittering.
        fig.set_layout_engine("none")
        movie = FuncAnimation(fig, update, frames=frames, init_func=lambda: (), blit=False, repeat=False)
        # ffmpeg's default codec (h264, yuv420p) needs even frame sizes; bitrate -1 lets it choose.
        writer = (
            PillowWriter(fps=fps) if suffix == ".gif" else FFMpegWriter(fps=fps, extra_args=["-pix_fmt", "yuv420p"])
        )
        movie.save(output, writer=writer, dpi=dpi, progress_callback=progress)
    return output


@click.command("animate")
@click.argument("run_path", metavar="RUN.h5", type=click.Path(dir_okay=False))
@click.option("-o", "--output", type=click.Path(dir_okay=False), help="Movie file, .gif or .mp4 [RUN.gif].")
@click.option("--fps", type=click.IntRange(1, 60), default=25, show_default=True, help="Movie frames per second.")
@click.option("--every", type=click.IntRange(1), help="Draw every N-th stored frame [about real time].")
@click.option("--start", type=float, metavar="T", help="First simulated time to show (s).")
@click.option("--end", type=float, metavar="T", help="Last simulated time to show (s).")
@click.option("--tank-frame", is_flag=True, help="Draw in tank coordinates (the tank stands still).")
@click.option("--units", type=click.Choice(UNITS), default="auto", show_default=True, help="Pressure unit.")
@click.option("--vmax", type=float, help="Upper end of the pressure colour scale, in Pa.")
@click.option("--dpi", type=click.IntRange(30, 600), default=100, show_default=True)
def animate_command(
    run_path: str,
    output: str | None,
    fps: int,
    every: int | None,
    start: float | None,
    end: float | None,
    tank_frame: bool,
    units: str,
    vmax: float | None,
    dpi: int,
) -> None:
    """Animate RUN.h5: particles coloured by pressure, the tank outline and the time."""
    target = Path(output) if output else Path(run_path).with_suffix(".gif")
    bar = None

    def progress(done: int, total: int) -> None:
        nonlocal bar
        if bar is None:  # opened at the first frame, so that an input error prints no empty bar
            bar = click.progressbar(length=total, label=f"writing {target.name}", file=sys.stderr)
            bar.__enter__()
        bar.update(1)

    try:
        with user_errors():
            animate(
                run_path,
                target,
                fps=fps,
                every=every,
                start=start,
                end=end,
                tank_frame=tank_frame,
                units=units,
                vmax=vmax,
                dpi=dpi,
                progress=progress,
            )
    finally:
        if bar is not None:
            bar.__exit__(None, None, None)
    click.echo(f"wrote {target}", err=True)
