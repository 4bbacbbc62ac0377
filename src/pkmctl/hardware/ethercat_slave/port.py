"""The simulated robot's EtherCAT port: one virtual CiA 402 drive per joint behind one network interface.

``pkmctl robot-sim SCENARIO --ethercat IFACE`` serves the robot of :mod:`pkmctl.hardware.robot_sim`
— the same plant, encoders, watchdog, brakes, log and link-down as its ``shm`` and ``udp`` ports —
through a raw socket (``AF_PACKET``, EtherType 0x88A4) bound to ``IFACE``, to an EtherCAT master on
the other end of the link (``ethercat://`` of :mod:`pkmctl.hardware.ethercat`, i.e. SOEM through
pysoem). Each joint is one ESC of a line (:mod:`.esc`) with its SII (:mod:`.sii`), mailbox and SDO
server (:mod:`.mailbox`) and object dictionary (:mod:`.objects`).

**Between the robot's syncs** :meth:`EthercatPort.wait` serves frames: each frame received is
passed through the line by the compiled per-frame path (:func:`.frames.process_frame`), the ESCs'
events handled, and the frame sent back; it sleeps in ``select`` until ``spin`` before the sync,
then polls the socket until the sync. **At each sync** (:meth:`~EthercatPort.poll`): the drives whose
ESC is in OP take the outputs of the last buffer the master wrote (controlword, target torque, mode;
a command is fresh for the robot when every drive got a new buffer since the previous sync), and
(:meth:`~EthercatPort.publish`) every drive latches its inputs into its SM3 buffer (statusword,
position, torque, mode display, error code), which the next frames carry. So the inputs a frame
brings are those of the last sync before it; the outputs it brings act from the next sync. A frame
that comes in once the sync is due (this process woke late from ``select``, or was preempted while
serving) is held, and answered right after that sync's latch: an ESC latches its inputs at SYNC0 in
hardware, before any frame that passes it later, so a frame never carries the time of a sync with
the sample of the one before (which the master would read as a sample one period old, and a speed
twice the true one).

**SYNC0.** When the master activates SYNC0 (0x0981) with the robot's period, the robot's syncs are
moved onto the SYNC0 pulses (start time 0x0990 + m · cycle, mapped from the DC system time to
``CLOCK_MONOTONIC``): the drives run on the master's distributed clock, as far as a process on the
host's clock can. A cycle other than the robot's period is refused at SAFE-OP (AL status code
0x0035).

**Faults** (:mod:`.faults`): replies dropped, with a wrong working counter, or late; a drive fault
(with its error code in 0x603F and an emergency); an AL error; the link down (no frame answered).
A drive that faults, or whose fault is reset, sends a CoE emergency (error code and register).
"""

from __future__ import annotations

import math
import select
import socket
import struct
from collections import deque

import numpy as np

from pkmctl.clock import Lateness, now_ns
from pkmctl.hardware.cia402 import CST, Index, permille_to_torque
from pkmctl.hardware.ethercat_slave.esc import OP, SAFEOP, EscLine, state_label
from pkmctl.hardware.ethercat_slave.faults import BAD_WKC, DROP, LATE, FrameFaults, FrameInjector
from pkmctl.hardware.ethercat_slave.frames import ETHERTYPE, LRD, LRW, LWR
from pkmctl.hardware.ethercat_slave.mailbox import Mailbox
from pkmctl.hardware.ethercat_slave.objects import DriveObjects
from pkmctl.hardware.interface import DriveConfig, HardwareError
from pkmctl.hardware.protocol import Command
from pkmctl.hardware.sii import SiiConfig, build
from pkmctl.hardware.sim_ports import RobotPort

__all__ = ["VENDOR_ID", "PRODUCT_CODE", "REVISION", "EthercatPort", "check_interface", "drive_name",
           "open_socket"]

VENDOR_ID = 0x504B4D43
"""The virtual drives' vendor ID ("PKMC"; not one the EtherCAT Technology Group assigned)."""
PRODUCT_CODE = 0x00000402
"""Their product code (CiA 402)."""
REVISION = 0x00010000
"""Their revision."""

MAX_FRAME = 1536
_CYCLIC = (LRD, LWR, LRW)


def drive_name(kind: str, joint: int) -> str:
    """The device name of the virtual drive of ``joint`` (0-based) of a robot of ``kind``.

    Parameters
    ----------
    kind : str
        The robot's kind (``five_bar``).
    joint : int
        The joint, 0-based (named 1-based); the name is cut at 40 characters.
    """
    return f"pkmctl CiA 402 drive, {kind} joint {joint + 1}"[:40]


def check_interface(iface: str) -> str:
    """``iface`` if it names a network interface of this host (its namespace); HardwareError otherwise.

    Parameters
    ----------
    iface : str
        The interface's name.
    """
    if not isinstance(iface, str) or not iface or len(iface) > 15 or "/" in iface:
        raise HardwareError(f"{iface!r} is not a network interface name")
    try:
        socket.if_nametoindex(iface)
    except OSError:
        raise HardwareError(f"no network interface {iface!r} here (ip link shows them)") from None
    return iface


def open_socket(iface: str) -> socket.socket:
    """A raw EtherCAT socket bound to ``iface``, non-blocking.

    Parameters
    ----------
    iface : str
        The network interface.

    Raises
    ------
    HardwareError
        No such interface, or no privilege for raw sockets (root or ``CAP_NET_RAW``).
    """
    check_interface(iface)
    try:
        sock = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(ETHERTYPE))
    except PermissionError:
        raise HardwareError("a raw EtherCAT socket needs root or CAP_NET_RAW") from None
    except (OSError, AttributeError) as err:
        raise HardwareError(f"cannot open a raw EtherCAT socket: {err}") from None
    try:
        sock.bind((iface, ETHERTYPE))
    except OSError as err:
        sock.close()
        raise HardwareError(f"cannot bind the network interface {iface!r}: {err.strerror or err}") from None
    sock.setblocking(False)
    return sock


class EthercatPort(RobotPort):
    """The robot's side of an EtherCAT link (module docstring).

    Parameters
    ----------
    iface : str
        The network interface the drives answer on.
    robot : SimulatedRobot
        The robot they drive.
    faults : FrameFaults, optional
        Faults to inject.
    seed : int
        Seed of the frame fault injector.
    dc : bool
        Whether the drives have distributed clocks.
    rated_torque : float
        The motors' rated torque (0x6076), N·m motor side.
    """

    def __init__(self, iface: str, robot, faults: FrameFaults | None = None, seed: int = 0, dc: bool = True,
                 rated_torque: float = DriveConfig().rated_torque):
        self.faults = faults if faults is not None else FrameFaults()
        if self.faults.joint >= robot.n:
            raise HardwareError(f"the faulty drive must be a joint of the robot (0–{robot.n - 1}), got "
                                f"{self.faults.joint}")
        self._robot = robot
        self.iface = iface
        self.address = f"ethercat slave on {iface}"
        self.period_ns = round(robot.period * 1e9)
        self.drive = DriveConfig(robot.counts_per_rev, robot.gear_ratio, rated_torque)
        kind = robot.identity["kind"]
        self.objects, mailboxes, siis = [], [], []
        for j in range(robot.n):
            name = drive_name(kind, j)
            obj = DriveObjects(robot, j, self.drive, (VENDOR_ID, PRODUCT_CODE, REVISION, j + 1), name,
                               self.period_ns, float(robot.tau_max[j]))
            config = SiiConfig(VENDOR_ID, PRODUCT_CODE, REVISION, j + 1, name, order="PKM-402-SIM",
                               mapping=obj.mapping)
            self.objects.append(obj)
            mailboxes.append(Mailbox(obj, config.mailbox_in[1], config.mailbox_out[1]))
            siis.append(build(config))
        self.line = EscLine(siis, mailboxes, self.objects, dc=dc)
        self._sock = open_socket(iface)
        self._buf = bytearray(MAX_FRAME)
        self._frame = np.frombuffer(self._buf, dtype=np.uint8)
        self._view = memoryview(self._buf)
        self._late: deque[tuple[int, bytes]] = deque()
        self._held: bytes | None = None
        self._inject = FrameInjector(self.faults, seed)
        self._seen = np.zeros(robot.n, dtype=np.int64)
        self._latest = None
        self._codes = [0] * robot.n
        self._down = False
        self._k = 0
        self._timed = {"drive_fault": self.faults.drive_fault_after, "al_error": self.faults.al_error_after}
        self.service = Lateness()
        self.cyclic_service = Lateness()
        self.stats = dict.fromkeys(("frames", "answered", "not_ethercat", "unanswered_link_down",
                                    "send_errors", "sync0_anchored", "watchdog_trips", "held_past_sync"), 0)

    # ---- between syncs
    def wait(self, pacer, k: int) -> int:
        """Serve frames until the deadline of sync ``k``; its lateness, ns (as ``Pacer.wait``).

        Parameters
        ----------
        pacer : Pacer
            The robot's clock (moved onto SYNC0 when the master activates it).
        k : int
            The sync.
        """
        if self.line.sync_changed:
            self._sync_changed(pacer, k)
        target = pacer.deadline(k)
        if self._held is not None:
            self._answer_held()
        spin = pacer.spin_ns
        while True:
            now = now_ns()
            if self._late and self._late[0][0] <= now:
                self._send_late(now)
            if now >= target:
                return now - target
            until = min(target, self._late[0][0]) if self._late else target
            remaining = until - now
            self._serve((remaining - spin) * 1e-9 if remaining > spin else 0.0, target)

    def _serve(self, timeout: float, due: int) -> None:
        """Answer every frame waiting, after up to ``timeout`` s for the first; a frame received at or
        after ``due`` (the sync's deadline, ns) is held for after the sync (module docstring)."""
        sock = self._sock
        if timeout > 0 and not select.select((sock,), (), (), timeout)[0]:
            return
        while True:
            try:
                n, address = sock.recvfrom_into(self._buf)
            except BlockingIOError:
                return
            except OSError:
                return
            if address[2] == socket.PACKET_OUTGOING:
                continue
            t0 = now_ns()
            if t0 >= due:
                self._held = bytes(self._view[:n])
                self.stats["held_past_sync"] += 1
                return
            self._answer(n, t0)

    def _answer_held(self) -> None:
        """Answer the frame held over the sync just latched."""
        held, self._held = self._held, None
        self._buf[:len(held)] = held
        self._answer(len(held), now_ns())

    def _answer(self, n: int, t0: int) -> None:
        """Pass the frame of ``n`` bytes in the buffer through the line at ``t0`` (ns) and send it back,
        or not, as the faults say."""
        self.stats["frames"] += 1
        if self._down:
            self.stats["unanswered_link_down"] += 1
            return
        if self.line.process(self._frame, n, t0) < 0:
            self.stats["not_ethercat"] += 1
            return
        cyclic = n > 16 and self._buf[16] in _CYCLIC
        verdict = self._inject.verdict() if cyclic else None
        if verdict == DROP:
            return
        if verdict == BAD_WKC:
            self._short_wkc(n)
        if verdict == LATE:
            self._late.append((t0 + round(1000 * self.faults.late_us), bytes(self._view[:n])))
            return
        self._send(self._view[:n])
        spent = now_ns() - t0
        self.service.record(spent)
        if cyclic:
            self.cyclic_service.record(spent)

    def _short_wkc(self, n: int) -> None:
        """The first datagram's working counter one short."""
        length = struct.unpack_from("<H", self._buf, 22)[0] & 0x07FF
        at = 26 + length
        if at + 2 <= n:
            wkc = struct.unpack_from("<H", self._buf, at)[0]
            struct.pack_into("<H", self._buf, at, (wkc - 1) & 0xFFFF)

    def _send(self, data) -> None:
        try:
            self._sock.send(data)
            self.stats["answered"] += 1
        except OSError:
            self.stats["send_errors"] += 1

    def _send_late(self, now: int) -> None:
        while self._late and self._late[0][0] <= now:
            self._send(self._late.popleft()[1])

    def _sync_changed(self, pacer, k: int) -> None:
        """The master changed the DC cyclic unit: the drives learn SYNC0, the syncs move onto it."""
        self.line.sync_changed = False
        for esc, obj in zip(self.line.escs, self.objects, strict=True):
            obj.sync0 = esc.sync0
        sync0 = self.line.sync0
        if sync0 is None or sync0[1] != self.period_ns:
            return
        first, cycle = sync0
        now = now_ns()
        edge = first + math.ceil((now - first) / cycle) * cycle
        pacer.start_ns = edge - k * cycle
        self.stats["sync0_anchored"] += 1
        self._robot.event(k, "SYNC0", cycle_ns=cycle)

    def link_down(self) -> None:
        """The link is cut: no frame is answered from now on."""
        self._down = True

    # ---- at each sync
    def poll(self, k: int, t_k: int):
        """The drives' outputs as the robot's command at sync ``k``: ``(command or None, fresh)``.

        Parameters
        ----------
        k : int
            The sync.
        t_k : int
            Its time, ns.
        """
        self._k = k
        self._timed_faults(k)
        self.stats["watchdog_trips"] += self.line.watchdog(now_ns())
        fresh, operational = True, False
        line = self.line
        for j, esc in enumerate(line.escs):
            if esc.status != OP:
                fresh = False
                continue
            operational = True
            count = int(line.pd_count[j])
            if count == self._seen[j]:
                fresh = False
                continue
            self._seen[j] = count
            start, length = esc.sm(2)[:2]
            self.objects[j].take_outputs(bytes(esc.mem[start:start + length]))
        if not operational and self._latest is None:
            return None, False
        controlword = np.array([o.value(Index.CONTROLWORD) for o in self.objects], dtype=np.int64)
        torque = np.array([self._torque(o) for o in self.objects])
        self._latest = Command(k - 1, controlword, torque)
        return self._latest, fresh and operational

    def _torque(self, obj: DriveObjects) -> float:
        if obj.mode_display != CST:
            return 0.0
        limit = obj.value(Index.MAX_TORQUE)
        permille = max(-limit, min(limit, obj.value(Index.TARGET_TORQUE)))
        return permille_to_torque(permille, self.drive)

    def publish(self, k: int, t_k: int, robot) -> None:
        """Latch every drive's inputs into its SM3 buffer; an emergency for a fault that came or went.

        Parameters
        ----------
        k : int
            The sync.
        t_k : int
            Its time, ns.
        robot : SimulatedRobot
            The robot (its sample of sync ``k``).
        """
        for j, (esc, obj) in enumerate(zip(self.line.escs, self.objects, strict=True)):
            start, length = esc.sm(3)[:2]
            if length == obj.tx_size and esc.state >= SAFEOP:
                esc.mem[start:start + length] = np.frombuffer(obj.inputs(), dtype=np.uint8)
            code = robot.drives[j].fault_code
            if code != self._codes[j]:
                self._codes[j] = code
                register = (0x01 | (0x10 if code >> 12 == 0x8 else 0)) if code else 0
                esc.mailbox.emergency(code, register)
                esc.send_pending()

    def _timed_faults(self, k: int) -> None:
        enabled = self._robot.enabled_at
        if enabled is None:
            return
        j = self.faults.joint
        for what, after in self._timed.items():
            if after is None or k < enabled + math.ceil(after / self._robot.period - 1e-9):
                continue
            self._timed[what] = None
            if what == "drive_fault":
                self._robot.drives[j].fault(self.faults.drive_fault_code)
                self._robot.event(k, "drive fault", joint=j, code=f"0x{self.faults.drive_fault_code:04X}")
            else:
                self.line.escs[j].fail(self.faults.al_error_code, now_ns())
                self._robot.event(k, "AL error", joint=j, code=f"0x{self.faults.al_error_code:04X}")

    # ---- the end
    def close(self) -> None:
        """Close the socket (safe twice)."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def statistics(self) -> dict:
        """Frames served, the per-frame service time (µs), each ESC's state and transitions, the
        mailboxes' counters, the faults injected."""
        def percentiles(h) -> dict:
            return {**{f"p{p:g}": min(h.percentile(p), h.max_ns / 1000) for p in (50, 99, 99.9)},
                    "max": h.max_ns / 1000, "frames": h.wakeups}

        escs = [{"state": state_label(e.status), "al_status_code": e.al_code,
                 "watchdog_trips": e.watchdog_trips,
                 "transitions": [[state_label(a), state_label(b), c] for a, b, c in e.transitions[:50]],
                 "mailbox": dict(e.mailbox.stats)} for e in self.line.escs]
        sync0 = self.line.sync0
        return {"transport": "ethercat", "address": self.address, "interface": self.iface,
                "drives": self._robot.n, "dc": self.line.dc, **self.stats,
                "service_us": percentiles(self.service),
                "cyclic_service_us": percentiles(self.cyclic_service),
                "sync0_cycle_ns": None if sync0 is None else sync0[1], "escs": escs,
                "faults": self.faults.as_dict(), "faults_injected": dict(self._inject.counts)}
