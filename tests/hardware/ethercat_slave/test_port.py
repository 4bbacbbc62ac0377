"""The virtual drives' port between syncs, over a real veth link: a frame is answered with the sample of
the last sync before the time it carries, even when this process wakes late for a sync."""

from __future__ import annotations

import select
import socket
import struct
import types

import numpy as np
import pytest

from pkmctl.clock import Pacer, now_ns
from pkmctl.hardware.ethercat_slave import port as port_module
from pkmctl.hardware.ethercat_slave.frames import APRD, datagrams, ecat_payload, frame_bytes
from pkmctl.hardware.ethercat_slave.port import EthercatPort, open_socket
from tests.hardware.ethercat_slave.conftest import link  # noqa: F401
from tests.hardware.ethercat_slave.helpers import PERIOD_NS, StandInRobot, dg

LEAD_NS = 2_000_000
"""How far ahead of now the first sync is due, ns."""
OVERSLEEP_NS = 300_000
"""How long past the sync's deadline the stalled ``select`` returns, ns (a busy machine's wake-up)."""


class PortRobot(StandInRobot):
    """The stand-in robot with what the port reads of it besides the drives."""

    def __init__(self, n: int = 2):
        super().__init__(n)
        self.period = PERIOD_NS * 1e-9
        self.counts_per_rev, self.gear_ratio = 8192, 21.0
        self.tau_max = np.full(n, 300.0)
        self.enabled_at = None

    def event(self, k, what, **details):
        pass


def _system_time_read(master: socket.socket) -> None:
    """Ask the first ESC for its DC system time (an APRD of 0x0910)."""
    master.send(frame_bytes([dg(APRD, 0, 0x0910, 8)]))


def _reply(master: socket.socket, timeout: float) -> int | None:
    """The DC system time of the first reply within ``timeout`` s (the master's own copy skipped)."""
    end = now_ns() + round(timeout * 1e9)
    while (left := end - now_ns()) > 0:
        if not select.select((master,), (), (), left * 1e-9)[0]:
            return None
        data, address = master.recvfrom(1536)
        if address[2] == socket.PACKET_OUTGOING:
            continue
        (back,) = datagrams(ecat_payload(data))
        return struct.unpack("<Q", back.data)[0]
    return None


@pytest.fixture()
def ends(link):  # noqa: F811
    """``(port, master socket)`` on the two ends of the link, in its namespace."""
    with link.entered():
        port = EthercatPort(link.slave, PortRobot())
        master = open_socket(link.master)
        try:
            yield port, master
        finally:
            master.close()
            port.close()


def _answered_at(port: EthercatPort, reading: int) -> int:
    """The line's clock (ns) at which the first ESC answered the system time ``reading``."""
    return reading - int(port.line.clock[0])


def test_a_frame_served_before_the_sync_carries_a_time_before_it(ends):
    port, master = ends
    pacer = Pacer(PERIOD_NS, start_ns=now_ns() + LEAD_NS)
    _system_time_read(master)
    assert port.wait(pacer, 0) >= 0
    reading = _reply(master, 0.05)
    assert reading is not None and port.stats["held_past_sync"] == 0
    assert _answered_at(port, reading) < pacer.deadline(0)


def test_a_frame_received_after_the_sync_was_due_is_answered_after_its_latch(ends, monkeypatch):
    """``select`` returns late, past the sync: the frame waiting then is not answered before the sync
    (with the previous sync's sample and a time after this one) but after it."""
    port, master = ends
    pacer = Pacer(PERIOD_NS, start_ns=now_ns() + LEAD_NS)

    def stalled(r, w, x, timeout):
        ready = select.select(r, w, x, timeout)
        while now_ns() < pacer.deadline(0) + OVERSLEEP_NS:
            pass
        return ready

    monkeypatch.setattr(port_module, "select", types.SimpleNamespace(select=stalled))
    _system_time_read(master)
    late = port.wait(pacer, 0)
    assert late >= OVERSLEEP_NS
    assert _reply(master, 0.002) is None, "answered before the sync it came in after"
    assert port.stats["held_past_sync"] == 1 and port.stats["frames"] == 0

    monkeypatch.setattr(port_module, "select", select)
    due = pacer.deadline(0)
    port.wait(pacer, 1 + (now_ns() - pacer.start_ns) // PERIOD_NS)  # the sync after the robot's latch
    reading = _reply(master, 0.05)
    assert reading is not None and port.stats["frames"] == 1 and port.stats["answered"] == 1
    assert _answered_at(port, reading) >= due
