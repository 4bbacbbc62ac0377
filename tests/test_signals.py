"""Stop signals handled for a block: real signals to this process, the handlers restored after."""

import os
import signal
import threading
import time

from pkmctl.signals import STOP_SIGNALS, handled


def _deliver(signum: int) -> None:
    os.kill(os.getpid(), signum)
    time.sleep(0.01)  # Python runs the handler between bytecodes of the main thread


def test_both_stop_signals_reach_the_handler_and_the_previous_handlers_come_back():
    before = [signal.getsignal(s) for s in STOP_SIGNALS]
    seen = []
    with handled(lambda signum, frame: seen.append(signum)):
        for s in STOP_SIGNALS:
            _deliver(s)
    assert seen == list(STOP_SIGNALS)
    assert [signal.getsignal(s) for s in STOP_SIGNALS] == before


def test_an_exception_in_the_block_still_restores_the_handlers():
    before = signal.getsignal(signal.SIGINT)
    try:
        with handled(lambda signum, frame: None):
            raise RuntimeError("boom")
    except RuntimeError:
        pass
    assert signal.getsignal(signal.SIGINT) is before


def test_outside_the_main_thread_nothing_is_installed():
    before, inside, errors = signal.getsignal(signal.SIGINT), [], []

    def work():
        try:
            with handled(lambda signum, frame: None):
                inside.append(signal.getsignal(signal.SIGINT))
        except Exception as err:  # signal.signal would raise ValueError here
            errors.append(err)

    t = threading.Thread(target=work)
    t.start()
    t.join()
    assert not errors and inside == [before]
