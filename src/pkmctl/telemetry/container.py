"""The MCAP container (https://mcap.dev/spec): a file written whole from NumPy rows, and read back whole.

**Writing.** A run's channels each have one message per sample, all on one time base. Their
message records are laid side by side in one *row* per sample (record header, then the message's
bytes), built for a chunk of rows at a time by filling a template, then compressed (zstd, lz4 or
none) into a Chunk record followed by its Message Index records. No Python runs per message: the
pure-Python ``mcap`` writer costs about 2.7 µs per message, 5 s for the 1.8 million messages of a
60 s run at 2 kHz. The few messages at their own times (a supervisor's trip) are put between the
rows at their time. Schemas and channels come first, then the chunks, metadata and attachments,
then the summary (schemas, channels, statistics, chunk, attachment and metadata indexes, summary
offsets) and the footer with its CRC, as the ``mcap`` library writes them (its record classes
serialise everything but the messages).

**Reading.** The file is read whole (a missing or altered end is found before anything is
believed): magic at both ends, the footer, then every record of the data section in order; each
chunk is decompressed, its CRC checked and its records scanned by a compiled loop, so that every
channel's messages come out as one array of log times and one ``(N, size)`` array of bytes when
their size is fixed. Whatever does not hold is a :class:`ContainerError` naming it.
"""

from __future__ import annotations

import os
import struct
import threading
import zlib
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from pkmctl.compiler import kernel
from pkmctl.errors import ContainerError

__all__ = ["ContainerError", "McapWriter", "Container", "read_container", "COMPRESSIONS", "MAGIC"]

MAGIC = b"\x89MCAP0\r\n"
COMPRESSIONS = ("zstd", "lz4", "none")
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_MESSAGE_INDEX = 1, 2, 3, 4, 5, 6, 7
OP_ATTACHMENT, OP_METADATA, OP_DATA_END = 0x09, 0x0C, 0x0F
MESSAGE_HEADER = 31
"""Bytes of a Message record before its data: opcode, length, channel id, sequence, log and publish time."""
WORKERS = max(1, min(4, os.cpu_count() or 1))
"""Threads compressing chunks while the next one is built."""
MAX_CHUNK = 1 << 30
"""Largest decompressed chunk a file may declare (pkmctl writes 1 MiB)."""


def _compressor(compression: str):
    """``compress(bytes) -> bytes``, safe to call from several threads (a zstd context per thread)."""
    if compression == "zstd":
        import zstandard

        local = threading.local()

        def compress(data: bytes) -> bytes:
            if not hasattr(local, "ctx"):
                local.ctx = zstandard.ZstdCompressor(level=3)
            return local.ctx.compress(data)

        return compress
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.compress
    if compression == "none":
        return None
    raise ValueError(f"MCAP compression must be one of {', '.join(COMPRESSIONS)}, got {compression!r}")


@dataclass
class Dense:
    """A channel with one message per row: its id, message size, template and a ``fill(out, i0, i1)``
    that writes the numbers of rows ``i0:i1`` into ``out`` (the messages' bytes, ``(i1 - i0, size)``
    uint8, viewable as a structured dtype)."""

    channel_id: int
    template: bytes
    fill: object


class McapWriter:
    """Writes one MCAP file into an open binary file object.

    Parameters
    ----------
    fh : file object
        Opened for binary writing, at its start.
    compression : str
        ``"zstd"``, ``"lz4"`` or ``"none"``: every chunk's (given explicitly; zstd needs ``zstandard``).
    chunk_size : int
        Uncompressed bytes of rows per chunk (at least one row).
    profile, library : str
        The Header record's fields.
    """

    def __init__(
        self, fh, compression: str, chunk_size: int = 1 << 20, profile: str = "", library: str = "pkmctl"
    ):
        from mcap.records import Header

        self._compress = _compressor(compression)
        self._compression = "" if compression == "none" else compression
        self.fh, self.chunk_size = fh, max(1, int(chunk_size))
        self.pos = 0
        self.schemas, self.channels, self.chunk_indexes = {}, {}, []
        self.metadata_indexes, self.attachment_indexes = [], []
        self.counts: dict[int, int] = {}
        self.t_min, self.t_max = None, None
        self._write(MAGIC)
        self._record(Header(profile=profile, library=library))

    def _write(self, data: bytes) -> None:
        self.fh.write(data)
        self.pos += len(data)

    def _record(self, rec) -> tuple[int, int]:
        from mcap.data_stream import RecordBuilder

        builder = RecordBuilder()
        rec.write(builder)
        data = builder.end()
        start = self.pos
        self._write(data)
        return start, len(data)

    def schema(self, name: str, encoding: str, data: bytes) -> int:
        """Register a schema; its id.

        Parameters
        ----------
        name : str
            The schema's name (``sensor_msgs/msg/JointState``).
        encoding : str
            Its encoding (``ros2msg``).
        data : bytes
            Its text.
        """
        from mcap.records import Schema

        sid = len(self.schemas) + 1
        self.schemas[sid] = Schema(id=sid, name=name, encoding=encoding, data=data)
        self._record(self.schemas[sid])
        return sid

    def channel(self, topic: str, encoding: str, schema_id: int, metadata: dict | None = None) -> int:
        """Register a channel; its id.

        Parameters
        ----------
        topic : str
            The channel's topic.
        encoding : str
            Its messages' encoding (``cdr``).
        schema_id : int
            Its schema (:meth:`schema`'s id).
        metadata : dict of str to str, optional
            The channel's metadata (units, fields).
        """
        from mcap.records import Channel

        cid = len(self.channels) + 1
        self.channels[cid] = Channel(
            id=cid, topic=topic, message_encoding=encoding, schema_id=schema_id, metadata=dict(metadata or {})
        )
        self._record(self.channels[cid])
        self.counts[cid] = 0
        return cid

    def metadata(self, name: str, values: dict[str, str]) -> None:
        """A Metadata record (strings to strings).

        Parameters
        ----------
        name : str
            The record's name.
        values : dict of str to str
            Its entries.
        """
        from mcap.records import Metadata, MetadataIndex

        start, length = self._record(Metadata(name=name, metadata=values))
        self.metadata_indexes.append(MetadataIndex(offset=start, length=length, name=name))

    def attachment(self, name: str, media_type: str, data: bytes, log_time: int = 0) -> None:
        """An Attachment record (a file carried along: the scenario, the metadata as JSON).

        Parameters
        ----------
        name : str
            The file's name.
        media_type : str
            Its media type (``application/json``).
        data : bytes
            Its content.
        log_time : int, optional
            Its creation and log time, ns.
        """
        from mcap.records import Attachment, AttachmentIndex

        start, length = self._record(
            Attachment(create_time=log_time, log_time=log_time, name=name, media_type=media_type, data=data)
        )
        self.attachment_indexes.append(
            AttachmentIndex(
                offset=start,
                length=length,
                create_time=log_time,
                log_time=log_time,
                data_size=len(data),
                name=name,
                media_type=media_type,
            )
        )

    def messages(self, times: np.ndarray, dense: list[Dense], sparse: list[tuple[int, int, bytes]]) -> None:
        """Write every message, in chunks.

        Parameters
        ----------
        times : ndarray of int64, shape (N,)
            Log (and publish) time of each row, ns, non-decreasing.
        dense : list of Dense
            The channels with one message per row.
        sparse : list of (channel id, log time ns, bytes)
            The other messages.
        """
        times = np.asarray(times, dtype=np.int64)
        n = times.size
        sizes = [MESSAGE_HEADER + len(d.template) for d in dense]
        offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        width = int(offsets[-1])
        row = np.empty(width, np.uint8)
        for d, o in zip(dense, offsets[:-1], strict=False):
            row[o : o + MESSAGE_HEADER] = np.frombuffer(
                struct.pack(
                    "<BQHIQQ", OP_MESSAGE, MESSAGE_HEADER - 9 + len(d.template), d.channel_id, 0, 0, 0
                ),
                np.uint8,
            )
            row[o + MESSAGE_HEADER : o + MESSAGE_HEADER + len(d.template)] = np.frombuffer(
                d.template, np.uint8
            )
        sparse = sorted(sparse, key=lambda m: m[1])
        per = max(1, self.chunk_size // max(width, 1))
        bounds = np.array(list(range(0, n, per)) + [n] if n else [0, 0], dtype=np.int64)
        rows_before = np.searchsorted(times, [m[1] for m in sparse], side="right")
        home = np.searchsorted(bounds[1:], rows_before, side="left")  # the chunk each one goes into
        pending: deque = deque()
        with ThreadPoolExecutor(max_workers=WORKERS) as pool:  # compress while the next chunk is built
            for c, (i0, i1) in enumerate(zip(bounds[:-1].tolist(), bounds[1:].tolist(), strict=True)):
                extra = [m for m, h in zip(sparse, home.tolist(), strict=True) if h == c]
                body, index = self._chunk(times, i0, i1, dense, offsets, row, extra)
                pending.append((pool.submit(self._pack, body), len(body), index))
                while len(pending) > WORKERS:
                    self._write_chunk(*pending.popleft())
            while pending:
                self._write_chunk(*pending.popleft())

    def _pack(self, body: bytes) -> tuple[bytes, int]:
        """A chunk's compressed bytes and the CRC of its uncompressed ones (in a worker thread: both
        release the GIL)."""
        return (body if self._compress is None else self._compress(body)), zlib.crc32(body)

    def _chunk(self, times, i0, i1, dense, offsets, row, extra) -> tuple[bytes, dict]:
        m, width = i1 - i0, row.size
        rows = np.empty((m, width), np.uint8)
        rows[:] = row
        t = times[i0:i1]
        seq = (np.arange(i0, i1, dtype=np.int64) % (1 << 32)).astype("<u4")
        for d, o in zip(dense, offsets[:-1], strict=False):
            rows[:, o + 11 : o + 15].view("<u4")[:, 0] = seq
            rows[:, o + 15 : o + 23].view("<i8")[:, 0] = t
            rows[:, o + 23 : o + 31].view("<i8")[:, 0] = t
            d.fill(rows[:, o + MESSAGE_HEADER : o + MESSAGE_HEADER + len(d.template)], i0, i1)
        # the sparse messages between the rows, at their times
        cut = np.searchsorted(t, [s[1] for s in extra], side="right")
        pieces, shift = [], np.zeros(m + 1, dtype=np.int64)
        index: dict[int, list] = {}
        done, pos = 0, 0
        for (cid, when, data), k in zip(extra, cut, strict=True):
            pieces.append(rows[done:k].tobytes())
            pos += (k - done) * width
            rec = (
                struct.pack("<BQHIQQ", OP_MESSAGE, MESSAGE_HEADER - 9 + len(data), cid, 0, when, when) + data
            )
            index.setdefault(cid, []).append((when, pos))
            pieces.append(rec)
            pos += len(rec)
            shift[k:] += len(rec)
            done = k
        pieces.append(rows[done:].tobytes())
        body = b"".join(pieces)
        base = np.arange(m, dtype=np.int64) * width + shift[:m]
        for d, o in zip(dense, offsets[:-1], strict=False):
            index.setdefault(d.channel_id, []).append((t, base + o))
        return body, index

    def _write_chunk(self, packed, size: int, index: dict) -> None:
        from mcap.records import Chunk, ChunkIndex

        times = [np.atleast_1d(np.asarray(w, dtype=np.int64)) for parts in index.values() for w, _ in parts]
        allt = np.concatenate(times) if times else np.empty(0, np.int64)
        if not allt.size:  # no message (a log of no samples)
            return
        start_t, end_t = int(allt.min()), int(allt.max())
        data, crc = packed.result()
        start, length = self._record(
            Chunk(
                compression=self._compression,
                data=data,
                message_start_time=start_t,
                message_end_time=end_t,
                uncompressed_crc=crc,
                uncompressed_size=size,
            )
        )
        offsets, index_start = {}, self.pos
        for cid in sorted(index):
            parts = index[cid]
            t = np.concatenate([np.atleast_1d(np.asarray(w, dtype=np.int64)) for w, _ in parts])
            o = np.concatenate([np.atleast_1d(np.asarray(p, dtype=np.int64)) for _, p in parts])
            order = np.argsort(t, kind="stable")
            pairs = np.empty((t.size, 2), dtype="<u8")
            pairs[:, 0], pairs[:, 1] = t[order], o[order]
            offsets[cid] = self.pos
            self._write(
                struct.pack("<BQHI", OP_MESSAGE_INDEX, 6 + 16 * t.size, cid, 16 * t.size) + pairs.tobytes()
            )
            self.counts[cid] += t.size
        self.chunk_indexes.append(
            ChunkIndex(
                message_start_time=start_t,
                message_end_time=end_t,
                chunk_start_offset=start,
                chunk_length=length,
                message_index_offsets=offsets,
                message_index_length=self.pos - index_start,
                compression=self._compression,
                compressed_size=len(data),
                uncompressed_size=size,
            )
        )
        self.t_min = start_t if self.t_min is None else min(self.t_min, start_t)
        self.t_max = end_t if self.t_max is None else max(self.t_max, end_t)

    def finish(self) -> None:
        """The data end, the summary and the footer."""
        from mcap.data_stream import RecordBuilder
        from mcap.opcode import Opcode
        from mcap.records import DataEnd, Footer, Statistics, SummaryOffset

        self._record(DataEnd(data_section_crc=0))
        summary_start = self.pos
        builder = RecordBuilder()
        groups = []
        stats = Statistics(
            attachment_count=len(self.attachment_indexes),
            channel_count=len(self.channels),
            channel_message_counts=dict(self.counts),
            chunk_count=len(self.chunk_indexes),
            message_count=sum(self.counts.values()),
            message_end_time=self.t_max or 0,
            message_start_time=self.t_min or 0,
            metadata_count=len(self.metadata_indexes),
            schema_count=len(self.schemas),
        )
        for opcode, records in (
            (Opcode.SCHEMA, self.schemas.values()),
            (Opcode.CHANNEL, self.channels.values()),
            (Opcode.STATISTICS, [stats]),
            (Opcode.CHUNK_INDEX, self.chunk_indexes),
            (Opcode.ATTACHMENT_INDEX, self.attachment_indexes),
            (Opcode.METADATA_INDEX, self.metadata_indexes),
        ):
            first = builder.count
            for rec in records:
                rec.write(builder)
            if builder.count > first:
                groups.append(
                    SummaryOffset(
                        group_opcode=opcode,
                        group_start=summary_start + first,
                        group_length=builder.count - first,
                    )
                )
        offsets_start = summary_start + builder.count
        for group in groups:
            group.write(builder)
        summary = builder.end()
        crc = zlib.crc32(
            struct.pack("<BQQQ", OP_FOOTER, 20, summary_start, offsets_start), zlib.crc32(summary)
        )
        self._write(summary)
        self._record(Footer(summary_start=summary_start, summary_offset_start=offsets_start, summary_crc=crc))
        self._write(MAGIC)


# -- reading ------------------------------------------------------------------------------------------


@kernel(cache=True)
def _scan(buf, start, end, out):
    """Records of ``buf[start:end]``: their opcode, start and length into ``out`` (K, 3); the count,
    or ``-1`` when a record runs past the end."""
    k = 0
    p = start
    while p < end:
        if end - p < 9 or k == out.shape[0]:
            return -1
        length = 0
        for b in range(8):
            length |= np.int64(buf[p + 1 + b]) << (8 * b)
        if length < 0 or length > end - p - 9:
            return -1
        out[k, 0], out[k, 1], out[k, 2] = buf[p], p, length
        k += 1
        p += 9 + length
    return k


@dataclass
class Messages:
    """Every message of one channel: per chunk, the buffer, the log times (ns), where each message's
    data starts and how long it is."""

    parts: list = field(default_factory=list)

    def times(self) -> np.ndarray:
        """The log times in order, ns."""
        return np.sort(self._times(), kind="stable")

    def _times(self) -> np.ndarray:
        return np.concatenate([p[1] for p in self.parts]) if self.parts else np.empty(0, np.int64)

    def payloads(self, size: int) -> np.ndarray:
        """The messages' bytes in log-time order, ``(N, size)`` uint8.

        Parameters
        ----------
        size : int
            The bytes every message must have.

        Raises
        ------
        ContainerError
            If a message has another size.
        """
        blocks = []
        for buf, _, starts, lengths in self.parts:
            if np.any(lengths != size):
                raise ContainerError(f"a message has {int(lengths[lengths != size][0])} bytes, not {size}")
            blocks.append(_rows(buf, starts, size))
        if not blocks:
            return np.empty((0, size), np.uint8)
        out = np.concatenate(blocks)
        times = self._times()
        return out if np.all(times[1:] >= times[:-1]) else out[np.argsort(times, kind="stable")]


def _rows(buf: np.ndarray, starts: np.ndarray, size: int) -> np.ndarray:
    """``buf[s:s + size]`` for each start, as one ``(len(starts), size)`` array (a strided view copied
    when the starts are evenly spaced, as in the rows pkmctl writes)."""
    if starts.size > 1 and np.all(np.diff(starts) == starts[1] - starts[0]) and starts[1] > starts[0]:
        view = np.lib.stride_tricks.as_strided(
            buf[starts[0] :],
            shape=(starts.size, size),
            strides=(int(starts[1] - starts[0]), 1),
            writeable=False,
        )
        return view.copy()
    return buf[starts[:, None] + np.arange(size)]


@dataclass
class Container:
    """What an MCAP file holds."""

    profile: str
    library: str
    schemas: dict
    channels: dict
    messages: dict
    metadata: dict
    attachments: dict


def _u(fmt: str, data, pos: int):
    return struct.unpack_from(fmt, data, pos)


def _string(data, pos: int) -> tuple[str, int]:
    (n,) = _u("<I", data, pos)
    if pos + 4 + n > len(data):
        raise ContainerError("a string runs past its record")
    return bytes(data[pos + 4 : pos + 4 + n]).decode("utf-8"), pos + 4 + n


def _string_map(data, pos: int) -> tuple[dict, int]:
    (n,) = _u("<I", data, pos)
    end, pos, out = pos + 4 + n, pos + 4, {}
    if end > len(data):
        raise ContainerError("a map runs past its record")
    while pos < end:
        key, pos = _string(data, pos)
        out[key], pos = _string(data, pos)
    return out, pos


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if size > MAX_CHUNK:
        raise ContainerError(f"a chunk declares {size} bytes")
    if compression == "":
        out = data
    elif compression == "zstd":
        import zstandard

        out = zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    elif compression == "lz4":
        import lz4.frame

        out = lz4.frame.decompress(data)
    else:
        raise ContainerError(f"a chunk is compressed with {compression!r}, which pkmctl cannot read")
    if len(out) != size:
        raise ContainerError("a chunk does not decompress to its declared size")
    return out


def _records(buf: np.ndarray, start: int, end: int) -> np.ndarray:
    out = np.empty(((end - start) // 9 + 1, 3), dtype=np.int64)
    k = _scan(buf, start, end, out)
    if k < 0:
        raise ContainerError("a record runs past its end: the file is truncated or altered")
    return out[:k]


def read_container(data: bytes) -> Container:
    """Parse a whole MCAP file.

    Parameters
    ----------
    data : bytes
        The file's bytes.

    Raises
    ------
    ContainerError
        Naming what does not hold (the magic, the footer, a record, a chunk, a CRC).
    """
    if len(data) < 2 * len(MAGIC) + 29 or data[:8] != MAGIC:
        raise ContainerError("it does not start with the MCAP magic")
    if data[-8:] != MAGIC:
        raise ContainerError("it does not end with the MCAP magic: the file is truncated")
    if data[-37] != OP_FOOTER:
        raise ContainerError("it has no footer: the file is truncated or altered")
    buf = np.frombuffer(data, np.uint8)
    out = Container("", "", {}, {}, {}, {}, {})
    raw: dict[int, list] = {}
    records = _records(buf, 8, len(data) - 8)
    ended = False
    for op, start, length in records.tolist():
        body = memoryview(data)[start + 9 : start + 9 + length]
        if op == OP_DATA_END:
            ended = True
            break
        _top_record(op, body, out, raw, buf, start)
    if not ended:
        raise ContainerError("it has no data end record")
    out.messages = {cid: Messages(parts) for cid, parts in raw.items()}
    return out


def _top_record(op: int, body, out: Container, raw: dict, buf: np.ndarray, start: int) -> None:
    if op == OP_HEADER:
        out.profile, pos = _string(body, 0)
        out.library, _ = _string(body, pos)
    elif op == OP_SCHEMA:
        _schema(body, out)
    elif op == OP_CHANNEL:
        _channel(body, out)
    elif op == OP_CHUNK:
        _chunk(body, out, raw)
    elif op == OP_MESSAGE:
        _messages(buf, np.array([[OP_MESSAGE, start, len(body)]], dtype=np.int64), raw, out)
    elif op == OP_METADATA:
        name, pos = _string(body, 0)
        out.metadata[name], _ = _string_map(body, pos)
    elif op == OP_ATTACHMENT:
        _, _, name = *_u("<QQ", body, 0), _string(body, 16)[0]
        pos = 16 + 4 + len(name.encode())
        media, pos = _string(body, pos)
        (n,) = _u("<Q", body, pos)
        if pos + 8 + n + 4 > len(body):
            raise ContainerError(f"attachment {name!r} runs past its record")
        payload = bytes(body[pos + 8 : pos + 8 + n])
        (crc,) = _u("<I", body, pos + 8 + n)
        if crc and crc != zlib.crc32(bytes(body[: pos + 8 + n])):
            raise ContainerError(f"attachment {name!r} fails its CRC")
        out.attachments[name] = (media, payload)


def _schema(body, out: Container) -> None:
    (sid,) = _u("<H", body, 0)
    name, pos = _string(body, 2)
    encoding, pos = _string(body, pos)
    (n,) = _u("<I", body, pos)
    if pos + 4 + n > len(body):
        raise ContainerError(f"schema {name!r} runs past its record")
    out.schemas[sid] = (name, encoding, bytes(body[pos + 4 : pos + 4 + n]))


def _channel(body, out: Container) -> None:
    cid, sid = _u("<HH", body, 0)
    topic, pos = _string(body, 4)
    encoding, pos = _string(body, pos)
    meta, _ = _string_map(body, pos)
    out.channels[cid] = (topic, encoding, sid, meta)


def _chunk(body, out: Container, raw: dict) -> None:
    _, _, size, crc = _u("<QQQI", body, 0)
    compression, pos = _string(body, 28)
    (n,) = _u("<Q", body, pos)
    if pos + 8 + n > len(body):
        raise ContainerError("a chunk runs past its record")
    data = _decompress(compression, bytes(body[pos + 8 : pos + 8 + n]), size)
    if crc and zlib.crc32(data) != crc:
        raise ContainerError("a chunk fails its CRC: the file is altered")
    inner = np.frombuffer(data, np.uint8)
    recs = _records(inner, 0, inner.size)
    for op, start, length in recs[recs[:, 0] != OP_MESSAGE].tolist():
        body = memoryview(data)[start + 9 : start + 9 + length]
        if op == OP_SCHEMA:
            _schema(body, out)
        elif op == OP_CHANNEL:
            _channel(body, out)
    _messages(inner, recs[recs[:, 0] == OP_MESSAGE], raw, out)


def _messages(buf: np.ndarray, recs: np.ndarray, raw: dict, out: Container) -> None:
    """Group the Message records ``recs`` of ``buf`` by channel (their times and data offsets)."""
    if not recs.size:
        return
    start, length = recs[:, 1], recs[:, 2]
    if np.any(length < MESSAGE_HEADER - 9):
        raise ContainerError("a message record is too short")
    cid = _rows(buf, start + 9, 2).view("<u2")[:, 0].astype(np.int64)
    t = _rows(buf, start + 15, 8).view("<i8")[:, 0]
    for c in np.unique(cid).tolist():
        sel = cid == c
        raw.setdefault(int(c), []).append(
            (buf, t[sel], start[sel] + MESSAGE_HEADER, length[sel] - (MESSAGE_HEADER - 9))
        )
