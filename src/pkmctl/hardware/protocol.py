"""The wire formats between the runtime and the simulated robot: a shared-memory block and UDP packets.

Both carry, each robot period, the **feedback** (robot → controller: cycle counter, timestamp,
encoder counts, CiA 402 statuswords, the torque being applied) and the **command** (controller →
robot: the feedback counter it answers, CiA 402 controlwords, one joint-side torque per motor).
Timestamps are ``CLOCK_MONOTONIC`` nanoseconds of the sender (the same clock for both on one host).

**Shared memory** (:class:`ShmLayout`): a header written once by the robot, then two blocks each
guarded by a **sequence lock**: the writer makes its sequence odd, writes, makes it even; a reader
copies the block between two reads of an even, unchanged sequence, and retries otherwise. The robot
writes the feedback block and reads the command block; the controller the reverse. A controller
claims the robot by an exclusive ``flock`` on the lock file :func:`shm_lock_path` for its whole
life (the kernel releases it when the process dies, even killed), so a second controller is refused.

**UDP** (:func:`pack`, :func:`unpack`): every packet carries a magic, the protocol version, a type,
the joint count, the sender's sequence number, the robot counter, the sender's timestamp and the
peer's last timestamp echoed back (as ABB's EGM does), a payload, and a CRC-32 of all of it. A packet
that is too short, has another magic, version or joint count, or a wrong CRC, is refused and counted.
A controller opens a session with ``HELLO``; the robot answers ``WELCOME`` (its period and encoder
settings) or ``REJECT`` with a reason (another controller holds the session, a version mismatch).
"""

from __future__ import annotations

import hashlib
import json
import struct
import zlib
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from pkmctl.errors import ProtocolError

__all__ = [
    "Command", "IDENTITY_TEXT", "MAGIC_SHM", "MAGIC_UDP", "Packet", "PacketType", "ShmLayout", "VERSION",
    "identity_bytes", "identity_text", "pack", "robot_identity", "seqlock_read", "seqlock_write",
    "shm_lock_path", "unpack"
]

VERSION = 2
"""Protocol version of both formats; a peer of another version is refused (2: the robot's identity in
the shared-memory header and in WELCOME)."""

MAGIC_SHM = 0x504B4D53  # "PKMS"
MAGIC_UDP = 0x504B4D55  # "PKMU"


class PacketType(IntEnum):
    """UDP packet types."""

    FEEDBACK = 1
    COMMAND = 2
    HELLO = 3
    WELCOME = 4
    REJECT = 5
    BYE = 6


# -- shared memory ---------------------------------------------------------------------------------

_HEADER = struct.Struct("<IHHQQd16s16s")  # magic, version, n, period_ns, counts_per_rev, gear, kind, hash
IDENTITY_TEXT = 16
"""Bytes of the robot kind and of the robot hash in the identity (ASCII, zero-padded)."""


@dataclass(frozen=True)
class ShmLayout:
    """Offsets (bytes) of the shared-memory block for ``n`` joints; every field is 8-byte aligned.

    Header: magic, version, n, period_ns, counts_per_rev, gear_ratio, the robot's kind and the hash of
    its ``[robot]`` section (16 ASCII bytes each). Feedback block: sequence,
    counter, timestamp_ns, counts (n, int64), statusword (n, int64), torque applied (n, float64),
    robot fault code. Command block: sequence, counter answered, timestamp_ns, controller pid,
    controlword (n, int64), torque (n, float64).
    """

    n: int

    @property
    def header(self) -> int:
        """Offset of the header, bytes (0; 64 bytes long)."""
        return 0

    @property
    def feedback(self) -> int:
        """Offset of the feedback block, bytes (right after the 64-byte header)."""
        return 64

    @property
    def feedback_size(self) -> int:
        """Bytes of the feedback block: sequence, counter, timestamp, 3n words, fault code."""
        return 8 * (4 + 3 * self.n)

    @property
    def command(self) -> int:
        """Offset of the command block, bytes (after the feedback block)."""
        return self.feedback + self.feedback_size

    @property
    def command_size(self) -> int:
        """Bytes of the command block: sequence, counter, timestamp, pid, 2n words."""
        return 8 * (4 + 2 * self.n)

    @property
    def size(self) -> int:
        """Bytes of the whole block."""
        return self.command + self.command_size

    def feedback_arrays(self, buf) -> dict[str, np.ndarray]:
        """Views of the feedback block in ``buf``: ``head`` (seq, counter, t_ns) int64, ``counts``,
        ``status`` int64 (n), ``torque`` float64 (n), ``fault`` int64 (1).

        Parameters
        ----------
        buf : buffer
            The shared-memory block (``SharedMemory.buf``), at least :attr:`size` bytes; the views
            share its memory.
        """
        n, o = self.n, self.feedback
        return {"head": np.ndarray(3, np.int64, buf, o), "counts": np.ndarray(n, np.int64, buf, o + 24),
                "status": np.ndarray(n, np.int64, buf, o + 24 + 8 * n),
                "torque": np.ndarray(n, np.float64, buf, o + 24 + 16 * n),
                "fault": np.ndarray(1, np.int64, buf, o + 24 + 24 * n)}

    def command_arrays(self, buf) -> dict[str, np.ndarray]:
        """Views of the command block: ``head`` (seq, counter, t_ns, pid) int64, ``control`` int64
        (n), ``torque`` float64 (n).

        Parameters
        ----------
        buf : buffer
            The shared-memory block (``SharedMemory.buf``), at least :attr:`size` bytes; the views
            share its memory.
        """
        n, o = self.n, self.command
        return {"head": np.ndarray(4, np.int64, buf, o), "control": np.ndarray(n, np.int64, buf, o + 32),
                "torque": np.ndarray(n, np.float64, buf, o + 32 + 8 * n)}

    def write_header(self, buf, period_ns: int, counts_per_rev: int, gear_ratio: float, kind: str = "",
                     robot_hash: str = "") -> None:
        """Write the header (the robot does, once).

        Parameters
        ----------
        buf : buffer
            The shared-memory block (``SharedMemory.buf``), at least :attr:`size` bytes.
        period_ns : int
            The robot's period, ns.
        counts_per_rev : int
            Encoder counts per motor revolution.
        gear_ratio : float
            Motor revolutions per joint revolution.
        kind, robot_hash : str, optional
            The robot's identity (:func:`robot_identity`): its kind and the hash of its ``[robot]``
            section, 16 ASCII bytes each at most.
        """
        _HEADER.pack_into(buf, 0, MAGIC_SHM, VERSION, self.n, period_ns, counts_per_rev, gear_ratio,
                          identity_bytes(kind), identity_bytes(robot_hash))

    @staticmethod
    def read_header(buf) -> dict:
        """The header of a block; raises ProtocolError if it is not a pkmctl robot of this version.

        Parameters
        ----------
        buf : buffer
            The shared-memory block (``SharedMemory.buf``).
        """
        if len(buf) < _HEADER.size:
            raise ProtocolError("the shared-memory block is too small to be a pkmctl robot")
        magic, version = struct.unpack_from("<IH", buf, 0)
        if magic != MAGIC_SHM:
            raise ProtocolError("the shared-memory block is not a pkmctl robot (wrong magic)")
        if version != VERSION:
            raise ProtocolError(f"the robot speaks protocol version {version}, this controller {VERSION}")
        if len(buf) < _HEADER.size:
            raise ProtocolError("the shared-memory block is too small to be a pkmctl robot")
        _, _, n, period_ns, cpr, gear, kind, digest = _HEADER.unpack_from(buf, 0)
        return {"n": n, "period_ns": period_ns, "counts_per_rev": cpr, "gear_ratio": gear,
                "kind": identity_text(kind), "robot_hash": identity_text(digest)}


def identity_bytes(text: str) -> bytes:
    """``text`` as the identity's fixed 16 ASCII bytes (zero-padded, cut at 16).

    Parameters
    ----------
    text : str
        The identity field (non-ASCII characters become ``?``).
    """
    return str(text).encode("ascii", "replace")[:IDENTITY_TEXT].ljust(IDENTITY_TEXT, b"\0")


def identity_text(data: bytes) -> str:
    """The text of an identity field (:func:`identity_bytes` read back).

    Parameters
    ----------
    data : bytes
        The field's 16 bytes.
    """
    return bytes(data).rstrip(b"\0").decode("ascii", "replace")


def robot_identity(scenario) -> dict:
    """What the simulated robot is, for a controller to check before it enables the drives: the robot's
    kind and joints, the gear ratio, the encoder, and a hash of the ``[robot]`` section.

    Parameters
    ----------
    scenario : Scenario
        The robot's scenario.
    """
    section = scenario.to_dict().get("robot", {})
    digest = hashlib.sha256(json.dumps(section, sort_keys=True, default=str).encode()).hexdigest()[:16]
    return {"kind": scenario.robot.kind, "joints": scenario.robot.robot().n_joints,
            "gear_ratio": float(scenario.robot.gear_ratio),
            "counts_per_rev": int(scenario.sensor.counts_per_rev),
            "robot_hash": digest}


def shm_lock_path(name: str) -> str:
    """The lock file a controller holds while it drives the robot ``name``.

    Parameters
    ----------
    name : str
        The robot's shared-memory block name.
    """
    return f"/dev/shm/{name}.pkmctl-lock"


def seqlock_write(head: np.ndarray, write) -> None:
    """Write a block under its sequence lock: ``head[0]`` odd, ``write()``, ``head[0]`` even.

    Parameters
    ----------
    head : ndarray of int64
        The block's head; ``head[0]`` is its sequence.
    write : callable
        Writes the block, no arguments.
    """
    head[0] += 1
    write()
    head[0] += 1


def seqlock_read(head: np.ndarray, read, retries: int = 100):
    """Read a block consistently: ``read()`` between two equal, even sequences; None if it never settles.

    Parameters
    ----------
    head : ndarray of int64
        The block's head; ``head[0]`` is its sequence.
    read : callable
        Copies the block, no arguments; its value is returned.
    retries : int, optional
        Attempts before giving up.
    """
    for _ in range(retries):
        s1 = int(head[0])
        if s1 & 1:
            continue
        value = read()
        if int(head[0]) == s1:
            return value
    return None


# -- UDP -------------------------------------------------------------------------------------------

_UDP_HEAD = struct.Struct("<IHBBIqqq")  # magic, version, type, n, seq, counter, t_send_ns, t_echo_ns
_CRC = struct.Struct("<I")


@dataclass
class Packet:
    """One UDP packet (see the module docstring).

    Attributes
    ----------
    kind : PacketType
    n : int
        Joints.
    seq : int
        The sender's sequence number (wraps at 2³²).
    counter : int
        The robot cycle counter (feedback: this sample's; command: the feedback it answers).
    t_send_ns, t_echo_ns : int
        The sender's timestamp and the peer's last one, ns.
    values : tuple
        The payload: feedback ``(counts (n), statusword (n), torque (n))``; command
        ``(controlword (n), torque (n))``; welcome ``(period_ns, counts_per_rev, gear_ratio, kind,
        robot_hash)`` (the last two as 16 bytes each);
        reject ``(reason,)``; hello and bye nothing.
    """

    kind: PacketType
    n: int
    seq: int
    counter: int
    t_send_ns: int
    t_echo_ns: int
    values: tuple = ()


def _payload_format(kind: PacketType, n: int) -> str:
    if kind == PacketType.FEEDBACK:
        return f"<{n}q{n}q{n}d"
    if kind == PacketType.COMMAND:
        return f"<{n}q{n}d"
    if kind == PacketType.WELCOME:
        return f"<qqd{IDENTITY_TEXT}s{IDENTITY_TEXT}s"
    return "<"


def pack(packet: Packet) -> bytes:
    """The bytes of ``packet`` (header, payload, CRC-32).

    Parameters
    ----------
    packet : Packet
        The packet (a reject's reason is cut at 400 UTF-8 bytes).
    """
    head = _UDP_HEAD.pack(MAGIC_UDP, VERSION, int(packet.kind), packet.n, packet.seq & 0xFFFFFFFF,
                          packet.counter, packet.t_send_ns, packet.t_echo_ns)
    if packet.kind == PacketType.REJECT:
        body = str(packet.values[0]).encode("utf-8")[:400]
    else:
        fmt = _payload_format(packet.kind, packet.n)
        flat = [v for group in packet.values
                for v in (group if hasattr(group, "__len__") and not isinstance(group, bytes) else [group])]
        body = struct.pack(fmt, *flat)
    data = head + body
    return data + _CRC.pack(zlib.crc32(data))


def unpack(data: bytes, n: int | None = None) -> Packet:
    """Read a packet; raises ProtocolError naming what is wrong (size, magic, version, joints, CRC).

    Parameters
    ----------
    data : bytes
        The datagram.
    n : int, optional
        The joints expected (None: any).
    """
    if len(data) < _UDP_HEAD.size + _CRC.size:
        raise ProtocolError(f"packet too short ({len(data)} bytes)")
    if zlib.crc32(data[:-_CRC.size]) != _CRC.unpack_from(data, len(data) - _CRC.size)[0]:
        raise ProtocolError("packet CRC mismatch (garbage or corruption)")
    magic, version, kind, pn, seq, counter, t_send, t_echo = _UDP_HEAD.unpack_from(data, 0)
    if magic != MAGIC_UDP:
        raise ProtocolError("not a pkmctl packet (wrong magic)")
    if version != VERSION:
        raise ProtocolError(f"protocol version {version}, expected {VERSION}")
    try:
        kind = PacketType(kind)
    except ValueError:
        raise ProtocolError(f"unknown packet type {kind}") from None
    if n is not None and pn != n:
        raise ProtocolError(f"packet for {pn} joints, expected {n}")
    body = data[_UDP_HEAD.size:-_CRC.size]
    if kind == PacketType.REJECT:
        return Packet(kind, pn, seq, counter, t_send, t_echo, (body.decode("utf-8", "replace"),))
    fmt = _payload_format(kind, pn)
    if struct.calcsize(fmt) != len(body):
        raise ProtocolError(f"{kind.name.lower()} packet of {len(body)} payload bytes, expected "
                            f"{struct.calcsize(fmt)}")
    flat = struct.unpack(fmt, body)
    if kind == PacketType.FEEDBACK:
        values = (flat[:pn], flat[pn:2 * pn], flat[2 * pn:])
    elif kind == PacketType.COMMAND:
        values = (flat[:pn], flat[pn:])
    else:
        values = flat
    return Packet(kind, pn, seq, counter, t_send, t_echo, values)


@dataclass
class Command:
    """One command as the robot received it.

    Parameters
    ----------
    counter : int
        The feedback counter it answers.
    controlword : ndarray of int64, shape (n,)
        CiA 402 controlwords.
    torque : ndarray of float64, shape (n,)
        Joint-side torques, N·m.
    """

    counter: int
    controlword: np.ndarray
    torque: np.ndarray
