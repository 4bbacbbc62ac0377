"""EtherCAT captures: record the frames on an interface as pcap, and check a capture against what
pkmctl's EtherCAT backend sends.

``python -m pkmctl.hardware.ethercat_slave.capture record IFACE OUT.pcap [--duration S]`` records
every EtherCAT frame (EtherType 0x88A4) on ``IFACE`` in both directions (a raw ``AF_PACKET`` socket
of ``ETH_P_ALL``, root or ``CAP_NET_RAW``) into a pcap file (nanosecond timestamps, link type
Ethernet) until SIGINT, SIGTERM or the duration. ``tcpdump -i IFACE -w OUT.pcap ether proto 0x88a4``
or Wireshark make the same capture (pcap or pcapng; both are read).

``… capture check CAPTURE [--json]`` reads a capture made on the master's interface (its requests
and the replies that came back: a reply is recognised by the source address an ESC marks on the way
back, bit 1 of its first byte) and checks the datagram sequence against the backend
(:mod:`pkmctl.hardware.ethercat`), whatever the slaves are — these virtual drives or real ones:

* **scan**: a BRD of 0x0000 counts the slaves; each gets station address 0x1001 + position;
* **EtherCAT states**: AL control written INIT (+ acknowledge) → PRE-OP → SAFE-OP → OP, every slave's
  AL status reaching OP, INIT at the end;
* **configuration SDOs**, per drive, in this order: uploads of the rated torque 0x6076, the encoder
  resolution 0x608F:01/02 and the max torque 0x6072; downloads of the mode 0x6060 = 10 (CST), the stop
  options 0x605A = 2 and 0x605C = 1, the PDO mapping in ETG.1020's order (assignment cleared, mapping
  cleared, entries, count, assignment) and, with distributed clocks, the sync mode 0x1C32:01 and
  0x1C33:01 = 2; each answered (an abort is listed with its code);
* **distributed clocks**: SYNC0 activated (0x0981 = 3) at the cycle 0x09A0 the cyclic frames keep;
* **process data**: SM2/SM3 sized for the mapping, one LRW at logical 0 of every slave's bytes per
  cycle (plus the FRMW of 0x0910 with DC), replies with the working counter 3 × slaves, the cycle's
  period (median, p99 and the largest gap), the frames lost or short of the working counter;
* **CiA 402**: the controlwords of the enable sequence (0x00/0x06 → 0x07 → 0x0F), the modes of
  operation 10 in every output, the statuswords reaching *operation enabled*.

Each check is printed with its figures; the exit code is 1 when one fails. ``… capture compare A B``
lays two captures' summaries side by side (a real line's and the virtual one's, say): the datagram
counts by command and register, the SDOs per drive, the cycle's timing, and the first place where
their start-up sequences differ.
"""

from __future__ import annotations

import argparse
import json
import signal
import socket
import struct
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pkmctl.errors import PkmctlError
from pkmctl.hardware.ethercat_slave.frames import (
    APWR,
    BRD,
    BWR,
    FPRD,
    FPWR,
    FRMW,
    LRW,
    Datagram,
    datagrams,
    ecat_payload,
)

__all__ = ["PcapWriter", "read_capture", "record", "Exchange", "exchanges", "check", "summary", "compare",
           "main"]

ETH_P_ALL = 0x0003
SO_RCVBUFFORCE, SO_TIMESTAMPNS = 33, 35
SOL_PACKET, PACKET_STATISTICS = 263, 6
RECORD_BUFFER = 64 << 20
"""Bytes of the recording socket's queue: a start-up burst waits there while the recorder is not
scheduled (the master and the drives may each hold a CPU at a real-time priority)."""
PCAP_NS_MAGIC = 0xA1B23C4D
PCAP_US_MAGIC = 0xA1B2C3D4
PCAPNG_SHB = 0x0A0D0D0A
LINKTYPE_ETHERNET = 1


# -- pcap files -------------------------------------------------------------------------------------


class PcapWriter:
    """A pcap file (nanosecond timestamps, Ethernet) written frame by frame.

    Parameters
    ----------
    path : str or Path
        The file (created or replaced).
    """

    def __init__(self, path):
        self._file = open(path, "wb")  # noqa: SIM115 - closed by close()
        self._file.write(struct.pack("<IHHiIII", PCAP_NS_MAGIC, 2, 4, 0, 0, 65535, LINKTYPE_ETHERNET))
        self.frames = 0

    def write(self, frame: bytes, t_ns: int) -> None:
        """Add one frame captured at ``t_ns`` (ns since the epoch).

        Parameters
        ----------
        frame : bytes
            The Ethernet frame, whole.
        t_ns : int
            When it was captured, ns since the epoch (written as seconds and nanoseconds).
        """
        self._file.write(struct.pack("<IIII", t_ns // 1_000_000_000, t_ns % 1_000_000_000, len(frame),
                                     len(frame)) + frame)
        self.frames += 1

    def close(self) -> None:
        """Flush and close the file."""
        self._file.close()


def read_capture(path) -> list[tuple[int, bytes]]:
    """The frames of a pcap or pcapng file: ``(timestamp ns, bytes)`` in file order.

    Parameters
    ----------
    path : str or Path
        The capture.

    Raises
    ------
    PkmctlError
        A file that is neither pcap nor pcapng, or cut short.
    """
    data = Path(path).read_bytes()
    if len(data) < 24:
        raise PkmctlError(f"{path} is not a pcap or pcapng capture (too short)")
    magic = struct.unpack_from("<I", data, 0)[0]
    if magic == PCAPNG_SHB:
        return _read_pcapng(data, path)
    for order in "<>":
        magic = struct.unpack_from(order + "I", data, 0)[0]
        if magic in (PCAP_NS_MAGIC, PCAP_US_MAGIC):
            return _read_pcap(data, order, 1 if magic == PCAP_NS_MAGIC else 1000, path)
    raise PkmctlError(f"{path} is not a pcap or pcapng capture (magic 0x{magic:08X})")


def _read_pcap(data: bytes, order: str, scale: int, path) -> list[tuple[int, bytes]]:
    out, at = [], 24
    while at + 16 <= len(data):
        sec, frac, incl, _orig = struct.unpack_from(order + "IIII", data, at)
        if at + 16 + incl > len(data):
            raise PkmctlError(f"{path} is cut short in a frame")
        out.append((sec * 1_000_000_000 + frac * scale, data[at + 16:at + 16 + incl]))
        at += 16 + incl
    return out


def _read_pcapng(data: bytes, path) -> list[tuple[int, bytes]]:
    out, at, order, resolution = [], 0, "<", []
    while at + 12 <= len(data):
        kind = struct.unpack_from(order + "I", data, at)[0]
        if kind == PCAPNG_SHB:
            order = "<" if struct.unpack_from("<I", data, at + 8)[0] == 0x1A2B3C4D else ">"
            resolution = []
        length = struct.unpack_from(order + "I", data, at + 4)[0]
        if length < 12 or at + length > len(data):
            raise PkmctlError(f"{path} is cut short in a pcapng block")
        body = data[at + 8:at + length - 4]
        if kind == 1:  # interface description: its timestamp resolution option (9)
            resolution.append(_ts_resolution(body, order))
        elif kind == 6:  # enhanced packet
            iface, high, low, captured = struct.unpack_from(order + "IIII", body, 4 - 4)[0:4]
            scale = resolution[iface] if iface < len(resolution) else 1000
            out.append((((high << 32) | low) * scale, body[20:20 + captured]))
        elif kind == 3:  # simple packet: no timestamp
            size = struct.unpack_from(order + "I", body, 0)[0]
            out.append((0, body[4:4 + size]))
        at += length
    return out


def _ts_resolution(body: bytes, order: str) -> int:
    """ns per timestamp unit of a pcapng interface (option if_tsresol, default µs)."""
    at = 8
    while at + 4 <= len(body):
        code, size = struct.unpack_from(order + "HH", body, at)
        if code == 0:
            break
        if code == 9 and size >= 1:
            v = body[at + 4]
            units = 2 ** (v & 0x7F) if v & 0x80 else 10 ** v
            return max(1, round(1e9 / units))
        at += 4 + (size + 3) // 4 * 4
    return 1000


# -- recording --------------------------------------------------------------------------------------


def _keep(frames: list, frame: bytes, ancillary) -> None:
    """Append ``(kernel time stamp ns, frame)`` if ``frame`` is EtherCAT.

    Parameters
    ----------
    frames : list
        The capture so far.
    frame : bytes
        One received Ethernet frame.
    ancillary : list
        Its ancillary data (``SO_TIMESTAMPNS``).
    """
    if ecat_payload(frame) is None:
        return
    t = next((struct.unpack("<qq", data[:16]) for level, kind, data in ancillary
              if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS), None)
    frames.append((t[0] * 1_000_000_000 + t[1] if t else time.time_ns(), frame))


def record(iface: str, path, duration: float | None = None, ready=None) -> tuple[int, int]:
    """Record the EtherCAT frames on ``iface`` into a pcap file until SIGINT, SIGTERM or ``duration``.

    The frames are timestamped by the kernel as they arrive (``SO_TIMESTAMPNS``), queued in a large
    socket buffer and kept in memory; at the stop, the frames still queued are read too (a recorder
    that lags behind the wire keeps the capture's tail), and the file is written.

    Parameters
    ----------
    iface : str
        The network interface (both directions are recorded).
    path : str or Path
        The pcap file.
    duration : float, optional
        Stop after this long, s.
    ready : callable, optional
        Called once the socket listens.

    Returns
    -------
    tuple of int
        Frames recorded, and frames the kernel dropped (its queue was full).
    """
    try:
        sock = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(ETH_P_ALL))
        sock.bind((iface, ETH_P_ALL))
    except PermissionError:
        raise PkmctlError("recording raw frames needs root or CAP_NET_RAW") from None
    except OSError as err:
        raise PkmctlError(f"cannot record on {iface!r}: {err.strerror or err}") from None
    for option in (SO_RCVBUFFORCE, socket.SO_RCVBUF):
        try:
            sock.setsockopt(socket.SOL_SOCKET, option, RECORD_BUFFER)
            break
        except OSError:
            continue
    sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    sock.settimeout(0.05)
    stopped = []
    previous = [signal.signal(s, lambda *a: stopped.append(1)) for s in (signal.SIGINT, signal.SIGTERM)]
    frames: list[tuple[int, bytes]] = []
    end = None if duration is None else time.monotonic() + duration
    space = socket.CMSG_SPACE(16)
    try:
        if ready is not None:
            ready()
        while not stopped and (end is None or time.monotonic() < end):
            try:
                _keep(frames, *sock.recvmsg(65536, space)[:2])
            except (TimeoutError, InterruptedError):
                continue
        sock.setblocking(False)  # what arrived before the stop is still queued: a late recorder keeps it
        while True:
            try:
                _keep(frames, *sock.recvmsg(65536, space)[:2])
            except InterruptedError:
                continue
            except (BlockingIOError, TimeoutError):
                break
        drops = struct.unpack("<II", sock.getsockopt(SOL_PACKET, PACKET_STATISTICS, 8))[1]
    finally:
        for s, handler in zip((signal.SIGINT, signal.SIGTERM), previous, strict=True):
            signal.signal(s, handler)
        sock.close()
        writer = PcapWriter(path)
        for t, frame in frames:
            writer.write(frame, t)
        writer.close()
    return len(frames), drops


# -- the exchanges ----------------------------------------------------------------------------------


@dataclass
class Exchange:
    """One frame the master sent and the reply that came back (None: lost).

    Attributes
    ----------
    t_ns : int
        When the request was captured, ns.
    request : list of Datagram
    reply : list of Datagram or None
    t_reply_ns : int or None
    """

    t_ns: int
    request: list[Datagram]
    reply: list[Datagram] | None = None
    t_reply_ns: int | None = None

    @property
    def cyclic(self) -> bool:
        """Whether it is a process data frame (its first datagram logical)."""
        return bool(self.request) and self.request[0].cmd in (10, 11, 12)


def exchanges(frames: list[tuple[int, bytes]], window_ns: int = 20_000_000) -> list[Exchange]:
    """The master's frames paired with their replies (same first index, within ``window_ns``).

    Parameters
    ----------
    frames : list of (int, bytes)
        :func:`read_capture`'s frames.
    window_ns : int
        Longest time between a request and its reply.
    """
    out: list[Exchange] = []
    pending: dict[int, Exchange] = {}
    for t, frame in frames:
        payload = ecat_payload(frame)
        if payload is None:
            continue
        items = datagrams(payload)
        if not items:
            continue
        returned = bool(frame[6] & 0x02)
        key = items[0].idx
        if not returned:
            ex = Exchange(t, items)
            out.append(ex)
            pending[key] = ex
        else:
            ex = pending.pop(key, None)
            if ex is not None and t - ex.t_ns <= window_ns and len(ex.request) == len(items):
                ex.reply, ex.t_reply_ns = items, t
    return out


# -- decoding ---------------------------------------------------------------------------------------


@dataclass
class _Slave:
    station: int
    sm: dict = field(default_factory=dict)  # SM number -> (start, length, control)
    sdo: list = field(default_factory=list)  # [request dict, reply dict or None]
    al: list = field(default_factory=list)  # AL control values written (to it alone or by broadcast)
    dc: dict = field(default_factory=dict)
    last_in: bytes = b""  # the last mailbox request and reply: a resent or repeated one is the same
    last_out: bytes = b""


def _u16(b: bytes, at: int = 0) -> int:
    return struct.unpack_from("<H", b, at)[0]


def _sdo_request(msg: bytes) -> dict | None:
    if len(msg) < 16 or msg[5] & 0x0F != 3 or _u16(msg, 6) >> 12 != 2:
        return None
    cmd = msg[8]
    index, sub = struct.unpack_from("<HB", msg, 9)
    spec = cmd >> 5
    if spec == 1:
        if cmd & 0x02:
            size = 4 - ((cmd >> 2) & 3) if cmd & 1 else 4
            data = msg[12:12 + size]
        else:
            size = struct.unpack_from("<I", msg, 12)[0]
            data = msg[16:16 + min(size, _u16(msg) - 10)]
        return {"op": "download", "index": index, "sub": sub, "data": data.hex(), "ca": bool(cmd & 0x10)}
    if spec == 2:
        return {"op": "upload", "index": index, "sub": sub, "ca": bool(cmd & 0x10)}
    if spec in (0, 3):
        return {"op": "segment"}
    return {"op": f"command 0x{cmd:02X}", "index": index, "sub": sub}


def _sdo_reply(msg: bytes) -> dict | None:
    if len(msg) < 8:
        return None
    kind = msg[5] & 0x0F
    if kind == 0:
        return {"op": "mailbox error", "code": _u16(msg, 8) if len(msg) >= 10 else None}
    if kind != 3:
        return None
    service = _u16(msg, 6) >> 12
    if service == 1:
        return {"op": "emergency", "code": _u16(msg, 8)}
    cmd = msg[8] if len(msg) > 8 else 0
    if cmd == 0x80 and len(msg) >= 16:
        return {"op": "abort", "index": _u16(msg, 9), "sub": msg[11],
                "code": struct.unpack_from("<I", msg, 12)[0]}
    if service == 3:
        if cmd & 0xE0 == 0x40 and cmd & 0x02:
            size = 4 - ((cmd >> 2) & 3) if cmd & 1 else 4
            return {"op": "uploaded", "index": _u16(msg, 9), "sub": msg[11], "data": msg[12:12 + size].hex()}
        if cmd & 0xE0 == 0x40:
            return {"op": "uploaded", "index": _u16(msg, 9), "sub": msg[11],
                    "size": struct.unpack_from("<I", msg, 12)[0]}
        if cmd == 0x60:
            return {"op": "downloaded", "index": _u16(msg, 9), "sub": msg[11]}
        return {"op": "segment"}
    return None


def _decode(items: list[Exchange]) -> dict:
    """Slaves, their SDOs, SMs, AL control writes, DC settings, and the cyclic frames."""
    slaves: dict[int, _Slave] = {}
    count = None
    broadcast_al: list[int] = []
    status_seen: list[int] = []
    for ex in items:
        for n, d in enumerate(ex.request):
            r = ex.reply[n] if ex.reply is not None else None
            if d.cmd == BRD and d.ado == 0x0000 and count is None and r is not None:
                count = r.wkc
            elif d.cmd == APWR and d.ado == 0x0010 and len(d.data) >= 2:
                slaves.setdefault(_u16(d.data), _Slave(_u16(d.data)))
            elif d.cmd == BWR and d.ado == 0x0120 and len(d.data) >= 2:
                broadcast_al.append(_u16(d.data))
                for s in slaves.values():
                    s.al.append(_u16(d.data))
            elif d.cmd == BRD and d.ado == 0x0130 and r is not None and len(r.data) >= 2:
                status_seen.append(_u16(r.data))
            elif d.cmd == FPWR and d.adp in slaves:
                _slave_write(slaves[d.adp], d)
            elif d.cmd == FPRD and d.adp in slaves and r is not None and r.wkc:
                _slave_read(slaves[d.adp], d, r)
    return {"count": count, "slaves": slaves, "broadcast_al": broadcast_al, "status": status_seen}


def _slave_write(s: _Slave, d: Datagram) -> None:
    if d.ado == 0x0120 and len(d.data) >= 2:
        s.al.append(_u16(d.data))
    elif 0x0800 <= d.ado < 0x0880 and len(d.data) >= 8:
        for n in range(len(d.data) // 8):
            start, length, control = struct.unpack_from("<HHB", d.data, 8 * n)
            s.sm[(d.ado - 0x0800) // 8 + n] = (start, length, control)
    elif d.ado in (0x0981, 0x09A0) and d.data:
        s.dc[d.ado] = d.data[0] if d.ado == 0x0981 else struct.unpack_from("<I", d.data.ljust(4, b"\0"))[0]
    elif 0 in s.sm and d.ado == s.sm[0][0] and len(d.data) >= 16 and d.data != s.last_in:
        s.last_in = d.data
        request = _sdo_request(d.data)
        if request is not None and request["op"] != "segment":
            s.sdo.append([request, None])


def _slave_read(s: _Slave, d: Datagram, r: Datagram) -> None:
    if 1 in s.sm and d.ado == s.sm[1][0] and r.data != s.last_out:  # not SM1's repeat of the last
        s.last_out = r.data
        reply = _sdo_reply(r.data)
        if reply is None or reply["op"] in ("segment", "emergency"):
            return
        for entry in s.sdo:
            if entry[1] is None:
                entry[1] = reply
                break


# -- what the backend sends -------------------------------------------------------------------------


def expected_sdos(dc: bool) -> list[tuple[str, int, int, str | None]]:
    """The configuration SDOs of :class:`~pkmctl.hardware.ethercat.EtherCATRobot` for one drive of the
    default mapping, in order: ``(op, index, subindex, data hex or None)``.

    Parameters
    ----------
    dc : bool
        Whether the slaves have distributed clocks (then the sync modes follow).
    """
    from pkmctl.hardware.cia402 import CST, Index
    from pkmctl.hardware.ethercat import DISABLE_OPERATION_OPTION, QUICK_STOP_OPTION, SYNC_MODE_DC_SYNC0
    from pkmctl.hardware.pdo import PdoMapping

    out = [("upload", Index.MOTOR_RATED_TORQUE, 0, None),
           ("upload", Index.POSITION_ENCODER_RESOLUTION, 1, None),
           ("upload", Index.POSITION_ENCODER_RESOLUTION, 2, None), ("upload", Index.MAX_TORQUE, 0, None),
           ("download", Index.MODES_OF_OPERATION, 0, struct.pack("<b", CST).hex()),
           ("download", Index.QUICK_STOP_OPTION_CODE, 0, struct.pack("<h", QUICK_STOP_OPTION).hex()),
           ("download", Index.DISABLE_OPERATION_OPTION_CODE, 0,
            struct.pack("<h", DISABLE_OPERATION_OPTION).hex())]
    out += [("download", i, s, d.hex()) for i, s, d in PdoMapping().sdo_writes()]
    if dc:
        out += [("download", x, 1, struct.pack("<H", SYNC_MODE_DC_SYNC0).hex()) for x in (0x1C32, 0x1C33)]
    return out


def _subsequence(wanted: list, seen: list) -> tuple[int, list]:
    """How many of ``wanted`` appear in order in ``seen``; the ones missing."""
    at, found, missing = 0, 0, []
    for w in wanted:
        for k in range(at, len(seen)):
            if seen[k] == w:
                at, found = k + 1, found + 1
                break
        else:
            missing.append(w)
    return found, missing


def _fmt_sdo(op: str, index: int, sub: int, data: str | None) -> str:
    return f"{op} 0x{index:04X}:{sub:02X}" + (f" = {data}" if data else "")


def check(frames: list[tuple[int, bytes]], period_us: float | None = None) -> dict:
    """Check a capture against what the backend sends (module docstring).

    Parameters
    ----------
    frames : list of (int, bytes)
        :func:`read_capture`'s frames, made on the master's interface.
    period_us : float, optional
        The cycle the process data should keep, µs (default: SYNC0's cycle when the capture sets
        one, else the frames' median period).

    Returns
    -------
    dict
        ``checks``: a list of ``{"name", "ok", "detail"}``; ``summary``: :func:`summary`; ``ok``.
    """
    items = exchanges(frames)
    decoded = _decode(items)
    slaves = [decoded["slaves"][k] for k in sorted(decoded["slaves"])]
    checks = []

    def add(name: str, ok: bool, detail: str) -> None:
        checks.append({"name": name, "ok": bool(ok), "detail": detail})

    n = decoded["count"]
    stations = [s.station for s in slaves]
    add("scan", n is not None and n > 0 and stations == [0x1001 + k for k in range(n)],
        f"BRD 0x0000 counted {n} slaves; station addresses {[hex(s) for s in stations]}")
    # the master runs distributed clocks when it activates SYNC0, or when its cyclic frames carry the
    # system time (the FRMW of 0x0910): then every slave must have SYNC0 activated at one cycle
    dc = any(s.dc.get(0x0981) == 3 for s in slaves) or any(
        ex.cyclic and any(d.cmd == FRMW and d.ado == 0x0910 for d in ex.request[1:]) for ex in items)
    _check_states(decoded, slaves, add)
    _check_sdos(slaves, dc, add)
    cycle = next((s.dc.get(0x09A0) for s in slaves if s.dc.get(0x09A0)), None)
    add("distributed clocks", (not dc) or (bool(slaves) and all(
        s.dc.get(0x0981) == 3 and s.dc.get(0x09A0) == cycle for s in slaves)),
        f"SYNC0 activated on {sum(s.dc.get(0x0981) == 3 for s in slaves)} of {len(slaves)} slaves, cycle "
        f"{cycle} ns" if dc else "no SYNC0 activated (no DC): the slaves run free")
    period = period_us if period_us is not None else (cycle / 1000 if cycle else None)
    _check_cyclic(items, slaves, n or 0, dc, period, add)
    return {"ok": all(c["ok"] for c in checks), "checks": checks, "summary": summary(frames, items)}


def _check_states(decoded: dict, slaves: list[_Slave], add) -> None:
    wanted = [0x0002, 0x0004, 0x0008]
    per_slave = []
    for s in slaves:
        states = [v & 0x0F for v in s.al]
        found, _ = _subsequence(wanted, states)
        per_slave.append(found == 3 and bool(states) and states[-1] == 0x0001)
    first_init = decoded["broadcast_al"][:1] == [0x0011]
    reached = any(v & 0x0F == 0x08 for v in decoded["status"])
    add("EtherCAT states", bool(slaves) and all(per_slave) and first_init and reached,
        f"AL control INIT+ACK first: {first_init}; PRE-OP → SAFE-OP → OP → INIT requested for "
        f"{sum(per_slave)} of {len(slaves)} slaves; AL status OP read: {reached}")


def _check_sdos(slaves: list[_Slave], dc: bool, add) -> None:
    wanted = expected_sdos(dc)
    for k, s in enumerate(slaves):
        seen = [(r["op"], r["index"], r["sub"], r.get("data") if r["op"] == "download" else None)
                for r, _ in s.sdo if "index" in r]
        found, missing = _subsequence(wanted, seen)
        unanswered = sum(1 for _, reply in s.sdo if reply is None)
        aborts = [f"0x{r['index']:04X}:{r['sub']:02X} 0x{reply['code']:08X}" for r, reply in s.sdo
                  if reply is not None and reply["op"] == "abort"]
        detail = (f"drive {k}: {found} of {len(wanted)} configuration SDOs in order, {len(s.sdo)} SDOs in "
                  f"all, {unanswered} unanswered")
        if missing:
            detail += "; missing " + ", ".join(_fmt_sdo(*m) for m in missing[:4])
        if aborts:
            detail += "; aborted " + ", ".join(aborts[:6])
        add(f"configuration SDOs, drive {k}", not missing and not unanswered, detail)


def _check_cyclic(items: list[Exchange], slaves: list[_Slave], n: int, dc: bool, period_us, add) -> None:
    from pkmctl.hardware.cia402 import CST, State, decode_state
    from pkmctl.hardware.pdo import PdoMapping

    mapping = PdoMapping()
    rx, tx = mapping.rx_size, mapping.tx_size
    sizes_ok = all(s.sm.get(2, (0, 0, 0))[1] == rx and s.sm.get(3, (0, 0, 0))[1] == tx for s in slaves)
    add("process data sizes", bool(slaves) and sizes_ok,
        f"SM2/SM3 lengths {[(s.sm.get(2, (0, 0))[1], s.sm.get(3, (0, 0))[1]) for s in slaves]}, the default "
        f"mapping has {rx} RxPDO and {tx} TxPDO bytes")
    cyclic = [ex for ex in items if ex.cyclic]
    shape_ok = all(ex.request[0].cmd == LRW and ex.request[0].address == 0
                   and len(ex.request[0].data) == n * (rx + tx)
                   and (not dc or (len(ex.request) > 1 and ex.request[1].cmd == FRMW
                                   and ex.request[1].ado == 0x0910)) for ex in cyclic)
    lost = sum(ex.reply is None for ex in cyclic)
    late = _late(cyclic)
    short = sum(ex.reply is not None and ex.reply[0].wkc != 3 * n for ex in cyclic)
    t = np.array([ex.t_ns for ex in cyclic], dtype=np.int64)
    gaps = np.diff(t) / 1000 if t.size > 1 else np.zeros(0)
    median = float(np.median(gaps)) if gaps.size else None
    detail = (f"{len(cyclic)} cyclic frames (LRW{' + FRMW 0x0910' if dc else ''}), {lost} without a reply, "
              f"{late} answered after the next one left, {short} with a working counter other than {3 * n}")
    if gaps.size:
        detail += (f"; period median {median:.1f} µs, p99 {np.percentile(gaps, 99):.1f} µs, largest "
                   f"{gaps.max():.0f} µs")
    period_ok = median is not None and (period_us is None or abs(median - period_us) <= 0.05 * period_us)
    add("process data", bool(cyclic) and shape_ok and period_ok, detail + (
        f" (cycle {period_us:g} µs)" if period_us else ""))
    controlwords, modes, states = [], set(), set()
    for ex in cyclic:
        out = ex.request[0].data
        for k in range(n):
            values = mapping.unpack_rx(out[k * rx:(k + 1) * rx])
            controlwords.append(values[0x6040])
            modes.add(values[0x6060])
        if ex.reply is not None and ex.reply[0].wkc == 3 * n:
            data = ex.reply[0].data[n * rx:]
            for k in range(n):
                states.add(decode_state(mapping.unpack_tx(data[k * tx:(k + 1) * tx])[0x6041]))
    sequence = list(dict.fromkeys(controlwords))
    enabled, _ = _subsequence([0x07, 0x0F], sequence)
    add("CiA 402 enable", enabled == 2 and sequence[:1] in ([0x00], [0x06]) and modes <= {CST}
        and State.OPERATION_ENABLED in states,
        f"controlwords in order of appearance {[hex(c) for c in sequence[:8]]}, modes of operation "
        f"{sorted(modes)}, drive states seen {sorted(s.label for s in states if s is not None)}")


def _late(cyclic: list[Exchange]) -> int:
    """The cyclic frames answered only after the master had sent the next one: lost to a master that
    receives each frame before it sends the next (as pkmctl's backend does)."""
    return sum(ex.reply is not None and ex.t_reply_ns > nxt.t_ns
               for ex, nxt in zip(cyclic[:-1], cyclic[1:], strict=True))


def summary(frames: list[tuple[int, bytes]], items: list[Exchange] | None = None) -> dict:
    """A capture in figures: frames, datagrams by command and register, the start-up signature
    (the first frames' datagrams, repeated polls folded), SDOs per drive, the cycle's timing.

    Parameters
    ----------
    frames : list of (int, bytes)
        :func:`read_capture`'s frames.
    items : list of Exchange, optional
        Their :func:`exchanges` (computed when not given).
    """
    items = exchanges(frames) if items is None else items
    decoded = _decode(items)
    kinds: Counter = Counter()
    signature: list[str] = []
    for ex in items:
        for d in ex.request:
            label = d.name if d.cmd in (10, 11, 12) else f"{d.name} 0x{d.ado:04X}"
            kinds[label] += 1
        if not ex.cyclic:
            step = " + ".join(f"{d.name} 0x{d.ado:04X}/{len(d.data)}" for d in ex.request)
            if not signature or signature[-1] != step:
                signature.append(step)
    cyclic = [ex for ex in items if ex.cyclic]
    gaps = np.diff([ex.t_ns for ex in cyclic]) / 1000 if len(cyclic) > 1 else np.zeros(0)
    sdos = [[_fmt_sdo(r["op"], r["index"], r["sub"], r.get("data")) for r, _ in s.sdo if "index" in r]
            for _, s in sorted(decoded["slaves"].items())]
    return {"frames": len(frames), "requests": len(items),
            "replies": sum(ex.reply is not None for ex in items), "slaves": decoded["count"],
            "datagrams": dict(kinds.most_common()), "startup": signature, "sdos": sdos,
            "cyclic": {"frames": len(cyclic), "lost": sum(ex.reply is None for ex in cyclic),
                       "late": _late(cyclic),
                       "period_median_us": float(np.median(gaps)) if gaps.size else None,
                       "period_p99_us": float(np.percentile(gaps, 99)) if gaps.size else None,
                       "largest_gap_us": float(gaps.max()) if gaps.size else None}}


def compare(a: list[tuple[int, bytes]], b: list[tuple[int, bytes]]) -> dict:
    """Two captures' summaries and where their start-up sequences first differ.

    Parameters
    ----------
    a, b : list of (int, bytes)
        :func:`read_capture`'s frames of each.
    """
    sa, sb = summary(a), summary(b)
    pairs = enumerate(zip(sa["startup"], sb["startup"], strict=False))
    first = next((k for k, (x, y) in pairs if x != y), None)
    if first is None and len(sa["startup"]) != len(sb["startup"]):
        first = min(len(sa["startup"]), len(sb["startup"]))
    return {"a": sa, "b": sb, "first_difference": first,
            "at": None if first is None else [sa["startup"][first] if first < len(sa["startup"]) else None,
                                              sb["startup"][first] if first < len(sb["startup"]) else None]}


# -- command line -----------------------------------------------------------------------------------


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        print(f"capture: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="python -m pkmctl.hardware.ethercat_slave.capture",
                description="Record EtherCAT frames as pcap; check a capture against pkmctl's EtherCAT "
                "backend.")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("record", help="record the EtherCAT frames of an interface into a pcap file")
    r.add_argument("iface")
    r.add_argument("out", type=Path)
    r.add_argument("--duration", type=float, metavar="S")
    c = sub.add_parser("check", help="check a capture (pcap or pcapng) against what the backend sends")
    c.add_argument("capture", type=Path)
    c.add_argument("--period-us", type=float, help="the cycle the process data should keep, µs")
    c.add_argument("--json", action="store_true", help="print the result as JSON")
    m = sub.add_parser("compare", help="two captures side by side")
    m.add_argument("a", type=Path)
    m.add_argument("b", type=Path)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point (module docstring): exit 0, 1 when a check fails, 2 on bad input.

    Parameters
    ----------
    argv : list of str, optional
        The command line's arguments (default: ``sys.argv[1:]``).
    """
    args = _parser().parse_args(argv)
    try:
        if args.command == "record":
            count, drops = record(args.iface, args.out, args.duration,
                                  ready=lambda: print("recording", flush=True))
            print(f"{count} frames in {args.out}" + (f"; the kernel dropped {drops}" if drops else ""))
            return 0
        if args.command == "check":
            result = check(read_capture(args.capture), args.period_us)
            if args.json:
                print(json.dumps(result, indent=1))
            else:
                for c in result["checks"]:
                    print(f"{'ok  ' if c['ok'] else 'FAIL'} {c['name']}: {c['detail']}")
            return 0 if result["ok"] else 1
        print(json.dumps(compare(read_capture(args.a), read_capture(args.b)), indent=1))
        return 0
    except (PkmctlError, OSError) as err:
        print(f"capture: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
