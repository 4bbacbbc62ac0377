"""SIGINT and SIGTERM (Ctrl-C, and a polite kill) handled for a block of code, then restored.

One rule for every part of pkmctl that must not be cut short: the simulated robot's loop (it ends
cleanly), a real-time session (a controlled stop), the saving of a robot's log (held, then the
exit code says it) and an animation's frames (Ctrl-C taken between frames: raised inside
matplotlib's renderer, it came out as another error).
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager

__all__ = ["STOP_SIGNALS", "handled"]

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
"""The signals that ask a process to stop."""


@contextmanager
def handled(handler: Callable, signals=STOP_SIGNALS) -> Iterator[None]:
    """``signals`` go to ``handler(signum, frame)`` for the block; the previous handlers after.

    Python runs signal handlers in the main thread only: elsewhere nothing is installed and the
    block runs as it is.

    Parameters
    ----------
    handler : callable
        ``handler(signum, frame)``, as for :func:`signal.signal`.
    signals : tuple of int
        The signals (default :data:`STOP_SIGNALS`).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.signal(s, handler) for s in signals}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
