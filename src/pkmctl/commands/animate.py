"""``pkmctl animate``: the robot's sketch moving through saved runs (:mod:`pkmctl.animate`), the
tracking error magnified, into a GIF (Pillow) or an MP4 (ffmpeg)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pkmctl.commands.common import number, progress_bar, say

__all__ = [
    "DURATION_HELP", "EVERY_HELP", "FIT_HELP", "MAGNIFY_HELP", "ORDER", "OUT_HELP", "RUNS_HELP",
    "SLOWDOWN_HELP", "VIEW_HELP", "animate", "load_runs", "register"
]

ORDER = 60

RUNS_HELP = ("Saved runs (.npz or .mcap of pkmctl run, sweep --keep-signals or rt: simulations or robot "
             "logs); "
             "several are drawn side by side on the first one's time stamps.")
OUT_HELP = "The animation: FILE.gif, or FILE.mp4 when ffmpeg is installed (written atomically)."
MAGNIFY_HELP = "Tracking-error magnification k: the platform is drawn at X_d + k·(X − X_d)."
EVERY_HELP = "One frame every N samples (instead of --slowdown)."
SLOWDOWN_HELP = "Slow the run's time down this many times (default 10 unless --every or --duration)."
DURATION_HELP = "Length of the animation, s: frames spread evenly over the window (instead of --slowdown)."
VIEW_HELP = "Three-axis robots: 'side' (the vertical plane of the path) or 'top'."
FIT_HELP = "'robot' frames the whole robot; 'path' zooms on the path and the magnified platform."


def register(app: typer.Typer) -> None:
    """Add ``animate`` to ``app``.

    Parameters
    ----------
    app : typer.Typer
        The ``pkmctl`` application (:mod:`pkmctl.cli`).
    """
    app.command()(animate)


def load_runs(paths: list[Path]) -> dict:
    """The saved runs by column title (the file's stem; the path when two stems are alike).

    Parameters
    ----------
    paths : list of Path
        ``.npz`` or ``.mcap`` run files (:meth:`pkmctl.run.Run.load`).

    Raises
    ------
    RunFileError
        If a file is missing or is not a saved experiment.
    """
    from pkmctl.run import Run

    runs = {}
    for path in paths:
        label = path.stem if path.stem not in runs else str(path)
        runs[label] = Run.load(path, experiment=True, scenario=True)
    return runs


def animate(
    runs: Annotated[list[Path], typer.Argument(help=RUNS_HELP)],
    out: Annotated[Path, typer.Option(help=OUT_HELP)],
    magnify: Annotated[float, typer.Option(callback=number(min=0.0, max=1e6), help=MAGNIFY_HELP)] = 10.0,
    fps: Annotated[int, typer.Option(min=1, max=50, help="Frames per second.")] = 20,
    every: Annotated[int | None, typer.Option(min=1, help=EVERY_HELP)] = None,
    slowdown: Annotated[float | None, typer.Option(callback=number(gt=0.0, max=1e4),
                                                   help=SLOWDOWN_HELP)] = None,
    duration: Annotated[float | None, typer.Option(callback=number(gt=0.0, max=3600.0, unit="s"),
                                                   help=DURATION_HELP)] = None,
    start: Annotated[float | None, typer.Option(callback=number(min=0.0, unit="s"),
                                                help="Start of the animated window, s of run time.")] = None,
    end: Annotated[float | None, typer.Option(callback=number(gt=0.0, unit="s"),
                                              help="End of the animated window, s of run time.")] = None,
    dpi: Annotated[int, typer.Option(min=20, max=300, help="Dots per inch (a column is 4.4 × 5.6 in).")] = 80,
    view: Annotated[str, typer.Option(help=VIEW_HELP)] = "side",
    fit: Annotated[str, typer.Option(help=FIT_HELP)] = "robot",
    trail: Annotated[float, typer.Option(callback=number(min=0.0, max=3600.0, unit="s"),
                                         help="Trail of the magnified platform, s of run time.")] = 0.1,
) -> None:
    """Draw the robot moving through saved runs: reference path, magnified error, torques, supervisor."""
    from pkmctl import animate as animation

    loaded = load_runs(runs)
    with progress_bar() as bar:
        task = bar.add_task("drawing", total=None)
        path = animation.animate(loaded, out, magnify=magnify, fps=fps, every=every, duration=duration,
                                 slowdown=slowdown, start=start, end=end, dpi=dpi, view=view, fit=fit,
                                 trail=trail,
                                 progress=lambda done, total: bar.update(task, completed=done, total=total))
    say(f"wrote {path} ({path.stat().st_size / 1e3:.0f} kB)")
