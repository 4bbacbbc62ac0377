"""Fixtures of the end-to-end tests: a network namespace with a veth pair, the virtual drives on one end
(``python -m pkmctl.hardware.robot_sim SCENARIO --ethercat vB``, the command a user runs) and the
test's pysoem master on the other (this process, inside the namespace, or ``pkmctl rt`` through
``ip netns exec``). Without root, or where the kernel refuses namespaces, the tests skip saying why."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from functools import cache

import pytest

from pkmctl.hardware.ethercat_slave.netns import VirtualLink, unavailable
from tests.hardware.test_robot_sim import READY_TIMEOUT, SCENARIO, compiled, wait_line  # noqa: F401

CPUS = sorted(os.sched_getaffinity(0))
MASTER_CPU, SLAVE_CPU = (str(CPUS[0]), str(CPUS[-1])) if len(CPUS) > 1 else (None, None)
PRIORITY = "50"


def pinned(cpu: str | None) -> list[str]:
    """The real-time options both processes run with (``SCHED_FIFO``, a CPU each), as docs/runtime.md
    advises; where the system refuses them the processes run on without."""
    return ["--rt-priority", PRIORITY] + (["--cpu", cpu] if cpu is not None else [])


@cache
def _why_not() -> str | None:
    return unavailable()


def own_link() -> VirtualLink:
    """A new namespace with ``vA`` (the master's) ↔ ``vB`` (the drives'), to use in ``with``; the test
    skips, saying why, where none can be made."""
    reason = _why_not()
    if reason is not None:
        pytest.skip(f"no virtual EtherCAT link: {reason}")
    return VirtualLink()


@pytest.fixture(scope="module")
def link():
    """A namespace shared by a module's tests (:func:`own_link`), removed afterwards."""
    with own_link() as made:
        yield made


class SlaveProcess:
    """The virtual drives of the simulated robot on ``link``'s ``vB``, stopped on exit.

    Parameters
    ----------
    link : VirtualLink
        The namespace.
    args : str
        More robot-sim options (faults, ``--watchdog``, ``--log``).
    """

    def __init__(self, link: VirtualLink, *args: str, scenario: str = SCENARIO):
        self.args = link.command(sys.executable, "-m", "pkmctl.hardware.robot_sim", scenario, "--ethercat",
                                 link.slave, *pinned(SLAVE_CPU), *args)
        self.proc: subprocess.Popen | None = None
        self.stats: dict | None = None

    def __enter__(self) -> SlaveProcess:
        self.proc = subprocess.Popen(self.args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            line = wait_line(self.proc, READY_TIMEOUT)
            assert line == "ready", line
        except BaseException:
            self.__exit__()
            raise
        return self

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 20.0) -> dict:
        """Stop it (exit code 128 + the signal); its exit statistics (the JSON line on its stderr)."""
        expected = 0
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            expected = 128 + sig
        try:
            _, err = self.proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.communicate()
            raise AssertionError("the virtual drives did not exit on their signal") from None
        assert self.proc.returncode == expected, err
        self.stats = json.loads(err.strip().splitlines()[-1])
        return self.stats

    def __exit__(self, *exc) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            _, err = self.proc.communicate()
            print(f"the virtual drives, killed: {err[-3000:]}")  # shown with a failing test's output
