"""What every ``pkmctl`` command shares: one-line messages on stderr, progress bars, option help."""

from __future__ import annotations

import contextlib
import math

import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

__all__ = [
    "LIVE_HELP", "LIVE_RATE", "LIVE_RATE_HELP", "LOG_FORMAT_HELP", "PROBABILITY", "SATURATION_WARNING",
    "SCENARIO_HELP", "SEED", "SET_HELP", "TLS_CA", "TLS_CERT", "TLS_KEY", "WITH_HELP", "console",
    "live_stream", "number", "print_notes", "progress_bar", "say", "tls_settings"
]

console = Console(stderr=True, highlight=False)

SATURATION_WARNING = 0.05
"""Fraction of the run with a saturated torque above which ``pkmctl run`` warns."""

SCENARIO_HELP = "Scenario: a TOML file, or the name of a shipped scenario (e.g. table4_dm)."
SET_HELP = "Override a key: section.key=value (repeatable; see docs/scenarios.md for the rule)."
WITH_HELP = ("A file of scenario sections laid over the scenario before --set, e.g. the identified.toml of "
             "pkmctl identify (repeatable).")
LOG_FORMAT_HELP = ("Formats of the run's log: npz, mcap (Foxglove, PlotJuggler; pip install "
                   "'pkmctl[telemetry]') or npz,mcap.")
LIVE_HELP = ("Serve a live stream (Foxglove WebSocket) on [HOST:]PORT, e.g. 8765; 127.0.0.1 unless HOST is "
             "given (no authentication: see docs/runs.md); port 0 picks a free one.")
LIVE_RATE_HELP = "Records per second of the live stream, Hz (the loop's record decimated)."
TLS_CA = "CA certificate of a tls:// scheduler."
TLS_CERT = "Client certificate for a tls:// scheduler."
TLS_KEY = "Client private key for a tls:// scheduler."


def say(text: str) -> None:
    """One line on stderr, printed as is (no markup).

    Parameters
    ----------
    text : str
        The message (soft-wrapped: never broken into several lines by the console).
    """
    console.print(text, markup=False, soft_wrap=True)


def print_notes(notes: list[str]) -> None:
    """Each note on its own ``pkmctl: note:`` line on stderr.

    Parameters
    ----------
    notes : list of str
        One-line notes (an adjusted setting, a skipped study).
    """
    for note in notes:
        say(f"pkmctl: note: {note}")


def progress_bar() -> Progress:
    """A progress bar on stderr (spinner, description, count, elapsed time), shown on a terminal only."""
    return Progress(SpinnerColumn(), TextColumn("{task.description}"), BarColumn(),
                    TextColumn("{task.completed}/{task.total}"), TimeElapsedColumn(),
                    console=console, transient=False, disable=not console.is_terminal)


def tls_settings(ca: str | None, cert: str | None, key: str | None):
    """The TLS settings of a ``tls://`` scheduler, or None when no file is given.

    Parameters
    ----------
    ca, cert, key : str or None
        Paths of the CA certificate, the client certificate and the client private key.
    """
    from pkmctl.sweep import TLS

    return TLS(ca, cert, key) if any((ca, cert, key)) else None


def number(kind=float, *, gt=None, min=None, max=None, lt=None, unit: str = ""):
    """The check of a command option's number, as a Typer callback: finite (a float), within its
    bounds — the one rule of every numeric option of every command (scenario keys have theirs in
    :mod:`pkmctl.schema`). A value that breaks it is refused in one line naming the option, exit 2.

    Parameters
    ----------
    kind : type
        ``float`` or ``int`` (the option's type; Typer has parsed it).
    gt, min, max, lt : float, optional
        Bounds: greater than, at least, at most, less than.
    unit : str
        Unit, for the message.
    """
    bounds = " and ".join(f"{sym} {_text(v)}" for sym, v in ((">", gt), ("≥", min), ("≤", max), ("<", lt))
                          if v is not None)
    want = ("an integer" if kind is int else "a finite number") + (f" {bounds}" if bounds else "") + (
        f" {unit}" if unit else "")

    def ok(v) -> bool:
        if isinstance(v, float) and not math.isfinite(v):
            return False
        return not any(b is not None and not test for b, test in (
            (gt, gt is None or v > gt), (min, min is None or v >= min), (max, max is None or v <= max),
            (lt, lt is None or v < lt)))

    def check(ctx: typer.Context, param: typer.CallbackParam, value):
        if value is None or ok(value):
            return value
        raise typer.BadParameter(f"must be {want}, got {value!r}", ctx=ctx, param=param)

    check.__doc__ = f"Refuse an option's value unless it is {want}."
    check.bounds = {"kind": kind, "gt": gt, "min": min, "max": max, "lt": lt}  # for the options' tests
    check.accepts = ok
    return check


def _text(v: float) -> str:
    return str(int(v)) if float(v).is_integer() and abs(v) < 1e16 else f"{v:g}"


SEED = number(int, min=0, max=2**32 - 1)
"""A seed: 0 to 2³² − 1 (NumPy's generators take no other)."""
PROBABILITY = number(min=0.0, max=1.0)
"""A probability."""


@contextlib.contextmanager
def live_stream(address: str | None, rate: float, warn):
    """The live stream of ``--live`` (:class:`~pkmctl.telemetry.live.LiveStream`), or None without it;
    its server listens when this is entered (its URL said on stderr) and is stopped on leaving.

    Parameters
    ----------
    address : str or None
        ``--live``'s ``[HOST:]PORT``.
    rate : float
        ``--live-rate``, Hz.
    warn : callable
        Prints a warning line.
    """
    if address is None:
        yield None
        return
    from pkmctl.telemetry.live import LiveStream

    with LiveStream(address, rate, warn=warn) as stream:
        say(f"pkmctl: live stream on {stream.url} (Foxglove: open connection, Foxglove WebSocket)")
        yield stream


LIVE_RATE = number(gt=0.0, max=100_000.0, unit="Hz")
"""``--live-rate``: a rate in Hz."""
