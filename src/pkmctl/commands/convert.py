"""``pkmctl convert``: a saved log from ``.npz`` to ``.mcap`` (Foxglove, PlotJuggler) or back, without
loss (:func:`pkmctl.telemetry.runfile.convert`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pkmctl.commands.common import say

__all__ = ["ORDER", "convert", "register"]

ORDER = 70


def register(app: typer.Typer) -> None:
    """Add ``convert`` to ``app``.

    Parameters
    ----------
    app : typer.Typer
        The ``pkmctl`` application (:mod:`pkmctl.cli`).
    """
    app.command()(convert)


def convert(
    log: Annotated[
        Path,
        typer.Argument(
            help="A saved log (.npz or .mcap): a run, a robot session, a simulated robot's own log."
        ),
    ],
    to: Annotated[str, typer.Option(help="The format to write: mcap or npz.")],
    out: Annotated[
        Path | None, typer.Option(help="The file to write (default: beside LOG, its suffix changed).")
    ] = None,
) -> None:
    """Convert a log between .npz and .mcap; the signals and metadata come back bit for bit."""
    from pkmctl.telemetry.runfile import convert as run_convert

    path = run_convert(log, to.strip().lower(), out)
    say(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")
