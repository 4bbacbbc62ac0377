"""The ``pkmctl`` command's entry point: light enough that a Ctrl-C during the imports is caught.

The command line (:mod:`pkmctl.cli`) imports Typer, NumPy and Numba, a few tenths of a second
during which a Ctrl-C would otherwise end in a traceback. This module imports nothing but the
standard library and :mod:`pkmctl.errors` (itself standard library only) before :func:`main`
starts, so an interrupt at any moment after Python itself has started exits with code 130 and one
line, as it does once a command runs.
"""

from __future__ import annotations

import sys

from pkmctl.errors import INTERRUPTED

__all__ = ["main"]


def main() -> None:
    """Import the command line and run it; a Ctrl-C while importing is exit code 130 and one line."""
    try:
        from pkmctl.cli import main as run
    except KeyboardInterrupt:
        print(INTERRUPTED, file=sys.stderr)
        sys.exit(130)
    run()
