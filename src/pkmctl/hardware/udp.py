"""The ``udp`` backend: a simulated robot reached over UDP, on this host or another.

The robot (``python -m pkmctl.hardware.robot_sim SCENARIO --udp [HOST:]PORT``) serves one
controller at a time with the packets of :mod:`pkmctl.hardware.protocol` (magic, version, joint
count, sequence number, robot counter, timestamps, CRC-32):

* :meth:`UdpRobot.configure` sends ``HELLO`` (again every 0.1 s) until ``WELCOME`` (the robot's
  period and encoder, checked against the drives) or ``REJECT`` (another controller holds the robot,
  a version or joint-count mismatch: the reason is the error's message), within ``timeout``;
* the robot sends ``FEEDBACK`` ``k`` at each sync: counter ``k``, timestamp ``t_k`` (its sync time),
  counts, statuswords, the torque it applies. :meth:`~pkmctl.hardware.shm.CyclicClient.read` drains
  the socket and keeps the **newest** valid sample by counter; a packet whose counter was already
  seen is a duplicate, one older than the newest but not seen is reordered (it fills a gap), both
  dropped; gaps in the counter are the lost packets; unreadable packets (size, magic, version, joint
  count, CRC) are counted invalid;
* :meth:`~pkmctl.hardware.shm.CyclicClient.write` sends ``COMMAND``: the sequence number, the counter
  answered, the time, the robot's last timestamp echoed, the controlwords and the joint torques; the
  robot applies it from its next sync (one period of delay);
* activation and deactivation step the drives through CiA 402, one controlword per robot period, as
  for the ``shm`` backend; :meth:`UdpRobot.close` deactivates and sends ``BYE``.

A ``REJECT`` during the session (the robot no longer counts this controller as its own, e.g. another
one took over after the watchdog tripped) makes the next read raise.
"""

from __future__ import annotations

import select
import socket
import time

import numpy as np

from pkmctl.clock import now_ns
from pkmctl.hardware.interface import HardwareError
from pkmctl.hardware.protocol import Packet, PacketType, ProtocolError, identity_text, pack, unpack
from pkmctl.hardware.shm import CyclicClient

__all__ = ["HELLO_INTERVAL", "SequenceTracker", "UdpRobot", "parse_address"]

HELLO_INTERVAL = 0.1
"""Time between two HELLOs while waiting for the robot's answer, s."""


class SequenceTracker:
    """Losses, duplicates and reordering of a numbered stream, over a window of recent numbers.

    Parameters
    ----------
    modulus : int, optional
        Numbers wrap at this value (2³² for a packet sequence); None for numbers that do not wrap.
    window : int
        Numbers older than the newest by this much or more are ``"old"`` (not told apart).

    Attributes
    ----------
    received, lost, duplicates, reordered, too_old : int
        Numbers classified; gaps not (yet) filled; numbers seen twice; numbers that came after a
        newer one and filled a gap; numbers too old to tell.
    """

    def __init__(self, modulus: int | None = None, window: int = 1024):
        self.modulus = modulus
        self.window = int(window)
        self.newest: int | None = None
        self._seen = 0  # bit i: newest − i was received
        self.received = self.lost = self.duplicates = self.reordered = self.too_old = 0

    def classify(self, number: int) -> str:
        """``"new"`` (newer than every number so far), ``"duplicate"``, ``"reordered"`` or ``"old"``.

        Parameters
        ----------
        number : int
            The packet's sequence number (compared modulo :attr:`modulus` when it wraps).
        """
        self.received += 1
        if self.newest is None:
            self.newest, self._seen = number, 1
            return "new"
        ahead = number - self.newest
        if self.modulus is not None:
            half = self.modulus // 2
            ahead = (ahead + half) % self.modulus - half
        if ahead > 0:
            self.lost += ahead - 1
            self._seen = ((self._seen << ahead) | 1) & ((1 << self.window) - 1) if ahead < self.window else 1
            self.newest = number
            return "new"
        age = -ahead
        if age >= self.window:
            self.too_old += 1
            return "old"
        if self._seen >> age & 1:
            self.duplicates += 1
            return "duplicate"
        self._seen |= 1 << age
        self.reordered += 1
        self.lost -= 1
        return "reordered"

    def counters(self) -> dict:
        """The counters as a dict."""
        return {"received": self.received, "lost": self.lost, "duplicates": self.duplicates,
                "reordered": self.reordered, "too_old": self.too_old}


def parse_address(value, default_host: str = "127.0.0.1", least_port: int = 0,
                  whose: str = "UDP port") -> tuple[str, int]:
    """``(host, port)`` of ``"[HOST:]PORT"`` (``"[::1]:PORT"`` for IPv6), a port number or a pair.

    Parameters
    ----------
    value : str or int or tuple
        The address.
    default_host : str
        The host when only a port is given.
    least_port : int
        The lowest port allowed: 0 (a free port) where this process binds, 1 for a robot's.
    whose : str
        What the port is, for the message (``"the robot's port"``).

    Raises
    ------
    HardwareError
        Not an address with a port in [``least_port``, 65535]; an IPv6 host not in brackets
        followed by ``:PORT``.
    """
    if isinstance(value, tuple) and len(value) == 2:
        host, port = value
    elif isinstance(value, int):
        host, port = default_host, value
    elif isinstance(value, str) and value.startswith("["):
        host, bracket, port = value[1:].partition("]")
        if not (bracket and host and port.startswith(":")) or "]" in port:
            raise HardwareError(f"a UDP address with an IPv6 host is [HOST]:PORT, as [::1]:9000, got "
                                f"{value!r}")
        port = port[1:]
    elif isinstance(value, str):
        host, _, port = value.rpartition(":")
        host = host or default_host
    else:
        raise HardwareError(f"a UDP address is [HOST:]PORT, got {value!r}")
    try:
        port = int(port)
    except (TypeError, ValueError):
        raise HardwareError(f"a UDP address is [HOST:]PORT with a numeric port, got {value!r}") from None
    if not least_port <= port <= 65535:
        raise HardwareError(f"{whose} must be in [{least_port}, 65535], got {port}")
    return str(host), port


class UdpRobot(CyclicClient):
    """The simulated robot at ``udp://HOST:PORT``.

    Parameters
    ----------
    info : HardwareInfo or Scenario
        ``address`` the robot's ``[HOST:]PORT`` (:func:`parse_address`); the drives, one per joint,
        whose encoder and gear must be the robot's (direction 1, offset 0); the controller's period,
        s, which must be the robot's; the identity the robot must have, if any (see
        :class:`~pkmctl.hardware.shm.CyclicClient`).
    timeout : float
        Longest wait for the robot's answer to HELLO, s.
    state_timeout : float
        Longest activation or deactivation, s.

    Notes
    -----
    :meth:`statistics` adds to the common counters ``received`` (valid feedback packets),
    ``lost`` (gaps in the robot counter), ``duplicates``, ``reordered``, ``too_old``, ``invalid``
    (unreadable packets, with ``last_invalid`` their last reason), ``rejects``, ``unreachable``
    (ICMP errors: nothing listens at the address), ``other`` (valid packets of no use here),
    ``sent`` and ``hellos``.
    """

    def __init__(self, info, *, timeout: float = 1.0, state_timeout: float = 2.0):
        info = self.info_of(info)
        super().__init__(info, state_timeout)
        self.host, self.port = parse_address(info.address)
        self.where = f"the robot at udp://{self.host}:{self.port}"
        if not timeout > 0:
            raise HardwareError(f"timeout must be positive, got {timeout!r} s")
        self.timeout = float(timeout)
        self._sock: socket.socket | None = None
        self._seq = 0
        self._echo = 0
        self._tracker = SequenceTracker()
        self._rejected: str | None = None
        self._welcome_t0: int | None = None
        self._stats.update(invalid=0, rejects=0, unreachable=0, other=0, sent=0, send_errors=0, hellos=0)
        self.last_invalid: str | None = None

    # ---- configure
    def on_configure(self) -> None:
        """Open the session: HELLO until WELCOME, then check the robot's period and encoder.

        Raises
        ------
        HardwareError
            No answer within ``timeout``, a REJECT (with its reason), or a robot whose period or
            encoder differs from the drives'.
        """
        self._open()
        welcome = self._handshake()
        self._welcome_t0 = welcome.t_send_ns - welcome.counter * self._period_ns
        self._check_welcome(welcome)

    def on_error(self, call: str, error: BaseException) -> None:
        """A failed configuration frees the session it was given (BYE) and closes the socket.

        Parameters
        ----------
        call : str
            The callback that raised: ``"configure"``, ``"activate"``, ``"read"``, ``"write"``,
            ``"deactivate"`` or ``"close"``.
        error : BaseException
            What it raised.
        """
        if call == "configure":
            if self._welcome_t0 is not None:
                self._send_packet(PacketType.BYE, 0, ())
            self._release()

    def _open(self) -> None:
        try:
            family, _, _, _, address = socket.getaddrinfo(self.host, self.port, 0, socket.SOCK_DGRAM)[0]
        except socket.gaierror as err:
            raise HardwareError(f"cannot resolve {self.host}: {err.strerror}") from None
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self._sock.connect(address)
        self._sock.setblocking(False)

    def _handshake(self) -> Packet:
        deadline = time.monotonic() + self.timeout
        next_hello = 0.0
        while True:
            now = time.monotonic()
            if now >= deadline:
                raise HardwareError(f"no simulated robot answered at udp://{self.host}:{self.port}")
            if now >= next_hello:
                self._send_packet(PacketType.HELLO, 0, ())
                self._stats["hellos"] += 1
                next_hello = now + HELLO_INTERVAL
            select.select([self._sock], [], [], max(0.0, min(next_hello, deadline) - now))
            for data in self._datagrams():
                p = self._parse(data)
                if p is None:
                    continue
                if p.kind == PacketType.REJECT:
                    raise HardwareError(f"{self.where} refused the session: {p.values[0]}")
                if p.kind == PacketType.WELCOME:
                    return p

    def _check_welcome(self, p: Packet) -> None:
        period_ns, cpr, gear, kind, digest = p.values
        if period_ns != self._period_ns:
            raise HardwareError(f"{self.where} runs at a period of {period_ns / 1e6:g} ms, the controller at "
                                f"{self._period_ns / 1e6:g} ms")
        self.check_drives(cpr, gear)
        self.check_identity({"kind": identity_text(kind), "robot_hash": identity_text(digest)})

    # ---- transport
    def _datagrams(self):
        """Every datagram waiting on the socket (ICMP errors counted)."""
        for _ in range(10_000):
            try:
                data = self._sock.recv(4096)
            except BlockingIOError:
                return
            except ConnectionRefusedError:
                self._stats["unreachable"] += 1
                continue
            yield data

    def _parse(self, data: bytes) -> Packet | None:
        """The packet, or None (counted invalid); a REJECT is read whatever its joint count."""
        try:
            p = unpack(data)
            if p.kind != PacketType.REJECT and p.n != self.n_joints:
                raise ProtocolError(f"packet for {p.n} joints, expected {self.n_joints}")
        except ProtocolError as err:
            self._stats["invalid"] += 1
            self.last_invalid = str(err)
            return None
        return p

    def _receive(self) -> None:
        if self._rejected is not None:
            raise HardwareError(f"{self.where} ended the session: {self._rejected}")
        for data in self._datagrams():
            p = self._parse(data)
            if p is None:
                continue
            if p.kind == PacketType.FEEDBACK:
                self._feedback(p)
            elif p.kind == PacketType.REJECT:
                self._stats["rejects"] += 1
                self._rejected = str(p.values[0])
            else:
                self._stats["other"] += 1
        if self._rejected is not None:
            raise HardwareError(f"{self.where} ended the session: {self._rejected}")

    def _feedback(self, p: Packet) -> None:
        if self._tracker.classify(p.counter) != "new" or p.counter <= self._counter:
            return
        counts, status, torque = p.values
        self._counter, self._timestamp, self._echo = p.counter, p.t_send_ns, p.t_send_ns
        self._counts = np.array(counts, dtype=np.int64)
        self._status = np.array(status, dtype=np.int64)
        self.torque_applied = np.array(torque)

    def _send(self, controlwords, torque: np.ndarray, counter: int) -> None:
        self._send_packet(PacketType.COMMAND, counter, ([int(c) for c in controlwords], torque.tolist()))

    def _send_packet(self, kind: PacketType, counter: int, values: tuple) -> None:
        self._seq = (self._seq + 1) & 0xFFFFFFFF
        data = pack(Packet(kind, self.n_joints, self._seq, counter, now_ns(), self._echo, values))
        try:
            self._sock.send(data)
            self._stats["sent"] += 1
        except ConnectionRefusedError:
            self._stats["unreachable"] += 1
        except BlockingIOError:
            self._stats["send_errors"] += 1

    # ---- close
    def on_close(self) -> None:
        """Send BYE and close the socket."""
        if self._sock is not None:
            self._send_packet(PacketType.BYE, max(self._counter, 0), ())
        self._release()

    def robot_time(self) -> int:
        """The robot's period-0 sync time, ns on the robot's ``CLOCK_MONOTONIC`` (this host's clock
        when the robot runs here): from the newest feedback, or from WELCOME before any.

        Raises
        ------
        HardwareError
            Not configured.
        """
        if self._counter < 0 and self._welcome_t0 is not None:
            return self._welcome_t0
        return super().robot_time()

    def _release(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def statistics(self) -> dict:
        """The common counters, the stream's (``received``, ``lost``, ``duplicates``, ``reordered``,
        ``too_old``) and the socket's (see the class notes)."""
        return {**super().statistics(), **self._tracker.counters(), "last_invalid": self.last_invalid}
