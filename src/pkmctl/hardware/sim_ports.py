"""The simulated robot's ports: its side of the shared-memory block (:class:`ShmPort`) and of the
UDP session (:class:`UdpPort`), and what every port offers the robot's loop (:class:`RobotPort`).

See :mod:`pkmctl.hardware.robot_sim` for what each transport does.
"""

from __future__ import annotations

import ipaddress
import os
import re
import socket
from dataclasses import dataclass

import numpy as np

from pkmctl.clock import Pacer, now_ns
from pkmctl.hardware.interface import HardwareError
from pkmctl.hardware.packet_faults import FaultConfig, FaultInjector
from pkmctl.hardware.protocol import (
    VERSION,
    Command,
    Packet,
    PacketType,
    ProtocolError,
    ShmLayout,
    identity_bytes,
    pack,
    seqlock_read,
    seqlock_write,
    shm_lock_path,
    unpack,
)
from pkmctl.hardware.sim_robot import MAX_EVENTS, SimulatedRobot
from pkmctl.hardware.udp import SequenceTracker

__all__ = ["NAME_PATTERN", "RobotPort", "ShmPort", "UdpPort", "check_shm_name"]

NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,99}")
"""A shared-memory name: one file name in ``/dev/shm``."""


class RobotPort:
    """What the robot's loop asks of a port, beyond ``poll``, ``publish``, ``close`` and ``statistics``:
    waiting for a sync and losing the link. A port that serves its link between syncs (EtherCAT's
    frames) waits for the syncs itself."""

    address = ""
    """The robot's address, e.g. ``shm://NAME``."""

    def wait(self, pacer: Pacer, k: int) -> int:
        """Wait for sync ``k``; its lateness, ns.

        Parameters
        ----------
        pacer : Pacer
            The robot's clock.
        k : int
            The sync.
        """
        return pacer.wait(k)

    def link_down(self) -> None:
        """The link went down (nothing is published nor taken from now on): nothing more to do."""




class ShmPort(RobotPort):
    """The robot's side of the shared-memory block ``/dev/shm/NAME``.

    Parameters
    ----------
    name : str
        The block's name.
    robot : SimulatedRobot
        The robot it serves (joints, period, encoder for the header).
    """

    def __init__(self, name: str, robot: SimulatedRobot):
        from multiprocessing import shared_memory

        check_shm_name(name)
        self.name = name
        self.address = f"shm://{name}"
        self.layout = ShmLayout(robot.n)
        try:
            self._shm = shared_memory.SharedMemory(name, create=True, size=self.layout.size)
        except FileExistsError:
            raise HardwareError(f"shared memory {name} already exists: another robot-sim runs under that "
                                f"name, or a stale block is left (remove /dev/shm/{name})") from None
        except OSError as err:
            raise HardwareError(f"cannot create shared memory {name}: {err.strerror or err}") from None
        buf = self._shm.buf
        self.layout.write_header(buf, round(robot.period * 1e9), robot.counts_per_rev, robot.gear_ratio,
                                 robot.identity["kind"], robot.identity["robot_hash"])
        self._fb = self.layout.feedback_arrays(buf)
        self._cmd = self.layout.command_arrays(buf)
        self._lock_file = shm_lock_path(name)
        os.close(os.open(self._lock_file, os.O_RDWR | os.O_CREAT, 0o600))
        self._last_seq = 0
        self._latest: Command | None = None
        self._pid = 0
        self._robot = robot
        self.stats = {"command_retries": 0, "torn_commands": 0, "controllers": []}

    def poll(self, k: int, t_k: int) -> tuple[Command | None, bool]:
        """The latest command in the block and whether it was written since the previous poll.

        Parameters
        ----------
        k : int
            The sync being served.
        t_k : int
            Its deadline on the robot's clock, ns (unused: the block has no handshake to stamp).
        """
        head = self._cmd["head"]
        seq = int(head[0])
        if seq == self._last_seq or seq == 0:
            return self._latest, False
        for _ in range(3):
            value = seqlock_read(head, self._copy_command, retries=1)
            if value is not None:
                break
            self.stats["command_retries"] += 1
        else:
            self.stats["torn_commands"] += 1
            return self._latest, False
        self._last_seq, self._latest, pid = value
        if pid != self._pid:
            self._pid = pid
            self._robot.event(k, "controller", pid=pid)
            if len(self.stats["controllers"]) < MAX_EVENTS:
                self.stats["controllers"].append(pid)
        return self._latest, True

    def _copy_command(self):
        c = self._cmd
        return (int(c["head"][0]), Command(int(c["head"][1]), c["control"].copy(), c["torque"].copy()),
                int(c["head"][3]))

    def publish(self, k: int, t_k: int, robot: SimulatedRobot) -> None:
        """Write feedback ``k`` under the block's sequence lock.

        Parameters
        ----------
        k : int
            The sync whose feedback it is.
        t_k : int
            Its deadline on the robot's clock, ns: the feedback's timestamp.
        robot : SimulatedRobot
            The robot: its counts, statuswords, applied torques and fault code.
        """
        fb = self._fb

        def write():
            fb["head"][1] = k
            fb["head"][2] = t_k
            fb["counts"][:] = robot.counts
            fb["status"][:] = robot.statusword
            fb["torque"][:] = robot.applied
            fb["fault"][0] = robot.fault_code

        seqlock_write(fb["head"], write)

    def close(self) -> None:
        """Remove the block and the lock file (safe twice)."""
        if self._shm is None:
            return
        self._fb = self._cmd = None
        self._shm.close()
        try:
            self._shm.unlink()
        except FileNotFoundError:
            pass
        self._shm = None
        try:
            os.unlink(self._lock_file)
        except FileNotFoundError:
            pass

    def statistics(self) -> dict:
        """Counters of the command block's reads."""
        return {"transport": "shm", "address": self.address, **self.stats}


def check_shm_name(name: str) -> str:
    """``name`` if it can name a shared-memory block; HardwareError otherwise.

    Parameters
    ----------
    name : str
        The block's name (:data:`NAME_PATTERN`).
    """
    if not isinstance(name, str) or not NAME_PATTERN.fullmatch(name):
        raise HardwareError(f"shared-memory name {name!r} must be letters, digits, '.', '_' or '-' (at most "
                            f"100, starting with a letter or digit)")
    return name


@dataclass
class _Session:
    address: tuple
    last_activity: int
    commands: SequenceTracker
    latest: Command | None = None
    echo_ns: int = 0


class UdpPort(RobotPort):
    """The robot's UDP socket: one controller's session, refusals, fault injection.

    Parameters
    ----------
    host : str
        Address to bind (a loopback address unless ``allow_remote``).
    port : int
        UDP port (0: any free one; :attr:`address` tells which).
    robot : SimulatedRobot
        The robot it serves.
    faults : FaultConfig, optional
        Faults to inject on the cyclic packets.
    seed : int
        Seed of the fault injector.
    allow_remote : bool
        Allow a non-loopback ``host`` (the robot is then reachable from the network: warned).
    warn : callable, optional
        Prints one warning line.
    """

    MAX_REJECTS_PER_PERIOD = 10

    def __init__(self, host: str, port: int, robot: SimulatedRobot, faults: FaultConfig | None = None,
                 seed: int = 0, allow_remote: bool = False, warn=None):
        self._robot = robot
        self.n = robot.n
        self._period_ns = round(robot.period * 1e9)
        family, sockaddr = _bind_address(host, port)
        loopback = ipaddress.ip_address(sockaddr[0]).is_loopback
        if not loopback and not allow_remote:
            raise HardwareError(f"udp://{host}:{port} is reachable from the network: give the host "
                                f"explicitly (allow_remote) to bind it")
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            self._sock.bind(sockaddr)
        except OSError as err:
            self._sock.close()
            raise HardwareError(f"cannot bind udp://{host}:{port}: {err.strerror or err}") from None
        self._sock.setblocking(False)
        bound = self._sock.getsockname()
        self.address = f"udp://{_host_text(bound[0])}:{bound[1]}"
        if not loopback and warn is not None:
            warn(f"{self.address} is reachable from the network: any host that can send to it can drive "
                 f"this robot")
        config = faults if faults is not None else FaultConfig()
        out_rng, in_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))
        self._inject = config.active
        self.out = FaultInjector(config, out_rng)
        self.inn = FaultInjector(config, in_rng)
        self.session: _Session | None = None
        self._seq = 0
        self._rejects = 0
        self._k = 0
        self._t_k = 0
        self.stats = dict.fromkeys(("received", "sent", "sessions", "rejected", "invalid", "unexpected",
                                    "send_errors", "unreachable", "command_lost",
                                    "command_duplicates", "command_reordered", "command_too_old"), 0)
        self.refused: dict[str, int] = {}

    # ---- receiving
    def poll(self, k: int, t_k: int) -> tuple[Command | None, bool]:
        """Drain the socket, handle every packet due; the session's latest command and whether it is new.

        Parameters
        ----------
        k : int
            The sync being served.
        t_k : int
            Its deadline on the robot's clock, ns (stamps the handshake's WELCOME).
        """
        self._k, self._t_k, self._rejects = k, t_k, 0
        s = self.session
        before = s.latest if s is not None else None
        now = now_ns()
        for data, address in self._drain():
            if self._inject and len(data) > 6 and data[6] == PacketType.COMMAND:
                self.inn.push(data, address, now)
            else:
                self._handle(data, address)
        if self._inject:
            for data, address in self.inn.due(now):
                self._handle(data, address)
        s = self.session
        if s is None:
            return None, False
        return s.latest, s.latest is not None and s.latest is not before

    def _drain(self):
        for _ in range(10_000):
            try:
                data, address = self._sock.recvfrom(4096)
            except BlockingIOError:
                return
            except ConnectionRefusedError:
                self.stats["unreachable"] += 1
                continue
            except OSError:
                self.stats["unreachable"] += 1
                return
            self.stats["received"] += 1
            yield data, address

    def _handle(self, data: bytes, address) -> None:
        try:
            p = unpack(data)
        except ProtocolError as err:
            self._refuse_invalid(data, address, err)
            return
        if p.n != self.n:
            kind = self._robot.identity["kind"]
            self._refuse(address, "joints",
                         f"the robot (a {kind}) has {self.n} joints, the packet is for {p.n}", p)
            return
        if p.kind == PacketType.HELLO:
            self._hello(p, address)
        elif p.kind == PacketType.COMMAND:
            self._command(p, address)
        elif p.kind == PacketType.BYE:
            self._bye(address)
        else:
            self.stats["unexpected"] += 1

    def _refuse_invalid(self, data: bytes, address, err: ProtocolError) -> None:
        text = str(err)
        reason = next((key.lower() for key in ("short", "CRC", "magic", "version", "type", "payload")
                       if key in text), "invalid")
        if reason == "version":
            version = int.from_bytes(data[4:6], "little")
            text = f"protocol version {version} is not the robot's (version {VERSION})"
        answer = self.session is None or address != self.session.address  # else damaged on the way
        self._refuse(address, reason, text, None, answer=answer)

    def _refuse(self, address, reason: str, text: str, p: Packet | None, answer: bool = True) -> None:
        """Count a refused packet by ``reason`` and answer it with a REJECT (a few per period at most)."""
        if reason not in ("busy", "foreign"):
            self.stats["invalid"] += 1
        self.refused[reason] = self.refused.get(reason, 0) + 1
        if answer and self._rejects < self.MAX_REJECTS_PER_PERIOD:
            self._rejects += 1
            self.stats["rejected"] += 1
            echo = p.t_send_ns if p is not None else 0
            self._send(Packet(PacketType.REJECT, self.n, self._next_seq(), self._k, now_ns(), echo, (text,)),
                       address)

    def _active(self, s: _Session) -> bool:
        return self._k - s.last_activity <= self._robot.watchdog_periods

    def _hello(self, p: Packet, address) -> None:
        s = self.session
        if s is not None and s.address != address and self._active(s):
            self._refuse(address, "busy", f"another controller is connected ({_host_text(s.address[0])}:"
                                          f"{s.address[1]})", p)
            return
        if s is not None:
            self._close_session()
        self.session = _Session(address, self._k, SequenceTracker(modulus=2**32))
        self.stats["sessions"] += 1
        self._robot.event(self._k, "session", address=f"{_host_text(address[0])}:{address[1]}")
        r = self._robot
        self._send(Packet(PacketType.WELCOME, self.n, self._next_seq(), self._k, self._t_k, p.t_send_ns,
                          (self._period_ns, r.counts_per_rev, r.gear_ratio,
                           identity_bytes(r.identity["kind"]), identity_bytes(r.identity["robot_hash"]))),
                   address)

    def _command(self, p: Packet, address) -> None:
        s = self.session
        if s is None or s.address != address:
            self._refuse(address, "foreign", "no session with this controller: send HELLO first", p)
            return
        verdict = s.commands.classify(p.seq)
        if verdict != "new":
            return
        s.last_activity = self._k
        s.echo_ns = p.t_send_ns
        s.latest = Command(p.counter, np.array(p.values[0], dtype=np.int64),
                           np.array(p.values[1], dtype=float))

    def _bye(self, address) -> None:
        s = self.session
        if s is not None and s.address == address:
            self._robot.event(self._k, "bye")
            self._close_session()

    def _close_session(self) -> None:
        s = self.session
        c = s.commands
        self.stats["command_lost"] += c.lost
        self.stats["command_duplicates"] += c.duplicates
        self.stats["command_reordered"] += c.reordered
        self.stats["command_too_old"] += c.too_old
        self.session = None

    # ---- sending
    def publish(self, k: int, t_k: int, robot: SimulatedRobot) -> None:
        """Send feedback ``k`` to the session's controller (through the fault injector).

        Parameters
        ----------
        k : int
            The sync whose feedback it is.
        t_k : int
            Its deadline on the robot's clock, ns: the feedback's timestamp.
        robot : SimulatedRobot
            The robot: its counts, statuswords, applied torques.
        """
        s = self.session
        if s is not None:
            data = pack(Packet(PacketType.FEEDBACK, self.n, self._next_seq(), k, t_k, s.echo_ns,
                               (robot.counts.tolist(), robot.statusword.tolist(), robot.applied.tolist())))
            if self._inject:
                self.out.push(data, s.address, now_ns())
            else:
                self._send_bytes(data, s.address)
        self.flush(now_ns())

    def flush(self, now: int) -> None:
        """Send the injector's packets that are due.

        Parameters
        ----------
        now : int
            The time, ns (monotonic clock, as the injector's).
        """
        if self._inject:
            for data, address in self.out.due(now):
                self._send_bytes(data, address)

    def _next_seq(self) -> int:
        self._seq = (self._seq + 1) & 0xFFFFFFFF
        return self._seq

    def _send(self, packet: Packet, address) -> None:
        self._send_bytes(pack(packet), address)

    def _send_bytes(self, data: bytes, address) -> None:
        try:
            self._sock.sendto(data, address)
            self.stats["sent"] += 1
        except OSError:
            self.stats["send_errors"] += 1

    def close(self) -> None:
        """Close the socket (safe twice)."""
        if self.session is not None:
            self._close_session()
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def statistics(self) -> dict:
        """Session, refusal and injection counters."""
        live = {}
        if self.session is not None:
            c = self.session.commands
            live = {"command_lost": c.lost, "command_duplicates": c.duplicates,
                    "command_reordered": c.reordered, "command_too_old": c.too_old}
        stats = {key: value + live.get(key, 0) for key, value in self.stats.items()}
        return {"transport": "udp", "address": self.address, **stats, "refused": dict(self.refused),
                "faults_injected": {"feedback": dict(self.out.counts), "commands": dict(self.inn.counts)}}


def _bind_address(host: str, port: int) -> tuple[int, tuple]:
    if not (isinstance(port, int) and 0 <= port <= 65535):
        raise HardwareError(f"UDP port must be in [0, 65535], got {port!r}")
    try:
        info = socket.getaddrinfo(host, port, 0, socket.SOCK_DGRAM)
    except socket.gaierror as err:
        raise HardwareError(f"cannot resolve host {host!r}: {err.strerror}") from None
    family, _, _, _, sockaddr = info[0]
    return family, sockaddr


def _host_text(host: str) -> str:
    return f"[{host}]" if ":" in host else host
