"""A telemetry ring in shared memory: one fixed record per period from a compiled loop, read elsewhere.

The loop (the runtime's period, the simulated robot's sync) is the **single producer**; one reader
process (:mod:`pkmctl.telemetry.live`) is the **single consumer**. The ring is one preallocated
block of 8-byte words, passed to the compiled code as one float64 array (header words are int64 bit
patterns, read and written through :func:`load_word` and :func:`store_word`):

* words 0–7, constant: magic, version, capacity ``N`` (a power of two), record words ``R``, and
  four words the record's owner defines (:data:`W_LAYOUT`: the runtime's state widths);
* words 8–15, the writer's cache line: ``head`` (records published), ``dropped`` (records refused
  because the ring was full), ``cached_tail`` (the writer's copy of ``tail``);
* words 16–23, the reader's cache line: ``tail`` (records consumed), the reader's pid once attached;
* words 24 … the description (JSON, what the words of a record mean; :attr:`Ring.description`),
  padded to whole words; then ``N × R`` record words. Word 0 of each record is its sequence number.

**Policy: drop the newest and count.** When ``head − tail = N`` the writer skips the record and
counts it in ``dropped``: it never waits and never overwrites, so a slow or absent reader cannot
delay the loop, and ``records read + dropped = records offered`` holds exactly. The reader copies
``[tail, head)`` and only then stores ``tail``, so the writer never writes a slot being read.

**Memory ordering.** ``head`` and ``dropped`` are written by the writer only, ``tail`` by the reader
only. ``head`` is stored with release semantics after the record's words, and loaded with acquire
semantics by the reader before it copies them (LLVM atomics via Numba intrinsics: plain ``mov`` on
x86-64, ``stlr``/``ldar`` on AArch64; they also keep the compiler from moving the record's stores
after the ``head`` store). The writer reads the reader's line only when its cached ``tail`` says the
ring is full.

**No allocation, no system call, no formatting** on the writer's side: :func:`reserve` and
:func:`commit` are a handful of loads and stores inlined into the loop's compiled code. The pages of
the block are touched when it is created (a first write to a shared-memory page faults, microseconds
in the loop). A ring of capacity 0 (:func:`off`) is the ring of a loop nobody streams: the writer
returns at once, counting nothing.
"""

from __future__ import annotations

import json
import os
import secrets
import sys

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

__all__ = ["Ring", "off", "reserve", "commit", "push", "read", "counts", "load_word", "store_word",
           "W_LAYOUT", "HEADER_WORDS", "DEFAULT_CAPACITY"]

MAGIC = 0x504B4D54  # "PKMT"
VERSION = 1
W_MAGIC, W_VERSION, W_CAP, W_REC = 0, 1, 2, 3
W_LAYOUT = 4
"""First of the four header words the record's owner defines."""
W_HEAD, W_DROPPED, W_CACHED_TAIL = 8, 9, 10
W_TAIL, W_READER = 16, 17
W_DATA, W_DESC_BYTES = 11, 12  # constants: the first record's word, the description's bytes
HEADER_WORDS = 24
DEFAULT_CAPACITY = 1 << 13
"""Records of a ring: 4.1 s at 2 kHz, room for a reader that is not scheduled for seconds."""


@intrinsic
def store_word(typingctx, arr, idx, val):
    """``arr[idx] = val`` as the int64 bit pattern, an atomic release store (``arr``: 1-D float64).

    Parameters
    ----------
    typingctx : numba typing context
        Given by Numba (``@intrinsic``); compiled callers pass only the others.
    arr : ndarray of float64, 1-D
        The ring.
    idx : int
        The word's index.
    val : int
        The value, cast to int64.
    """
    if not (isinstance(arr, types.Array) and arr.dtype == types.float64):
        return None

    def codegen(context, builder, sig, args):
        aryty = sig.args[0]
        ary = context.make_array(aryty)(context, builder, args[0])
        ptr = cgutils.get_item_pointer(context, builder, aryty, ary, [args[1]])
        ptr = builder.bitcast(ptr, ir.IntType(64).as_pointer())
        value = context.cast(builder, args[2], sig.args[2], types.int64)
        builder.store_atomic(value, ptr, "release", 8)
        return context.get_dummy_value()

    return types.void(arr, idx, val), codegen


@intrinsic
def load_word(typingctx, arr, idx):
    """``arr[idx]`` as the int64 bit pattern, an atomic acquire load (``arr``: 1-D float64).

    Parameters
    ----------
    typingctx : numba typing context
        Given by Numba (``@intrinsic``); compiled callers pass only the others.
    arr : ndarray of float64, 1-D
        The ring.
    idx : int
        The word's index.
    """
    if not (isinstance(arr, types.Array) and arr.dtype == types.float64):
        return None

    def codegen(context, builder, sig, args):
        aryty = sig.args[0]
        ary = context.make_array(aryty)(context, builder, args[0])
        ptr = cgutils.get_item_pointer(context, builder, aryty, ary, [args[1]])
        ptr = builder.bitcast(ptr, ir.IntType(64).as_pointer())
        return builder.load_atomic(ptr, "acquire", 8)

    return types.int64(arr, idx), codegen


@njit(inline="always")
def reserve(ring):
    """The index in ``ring`` of the next record's first payload word (after its sequence number), or
    −1: the ring is off, or full (then the drop is counted). Write the payload, then :func:`commit`.

    Parameters
    ----------
    ring : ndarray of float64
        The ring's block (:attr:`Ring.array`, or :func:`off`).
    """
    cap = load_word(ring, W_CAP)
    if cap == 0:
        return -1
    head = load_word(ring, W_HEAD)
    if head - load_word(ring, W_CACHED_TAIL) >= cap:
        tail = load_word(ring, W_TAIL)  # the reader's line, only when the ring looks full
        store_word(ring, W_CACHED_TAIL, tail)
        if head - tail >= cap:
            store_word(ring, W_DROPPED, load_word(ring, W_DROPPED) + 1)
            return -1
    base = load_word(ring, W_DATA) + (head & (cap - 1)) * load_word(ring, W_REC)
    ring[base] = head
    return base + 1


@njit(inline="always")
def commit(ring):
    """Publish the record written since :func:`reserve` (``head`` + 1, a release store).

    Parameters
    ----------
    ring : ndarray of float64
        The ring's block.
    """
    store_word(ring, W_HEAD, load_word(ring, W_HEAD) + 1)


@njit(cache=True)
def push(ring, record):
    """Copy ``record`` (``R − 1`` words) into the ring; False if it was dropped (or the ring is off).

    Parameters
    ----------
    ring : ndarray of float64
        The ring's block.
    record : ndarray of float64
        The payload.
    """
    base = reserve(ring)
    if base < 0:
        return False
    for j in range(record.shape[0]):
        ring[base + j] = record[j]
    commit(ring)
    return True


@njit(cache=True)
def read(ring, out):
    """The reader's side: copy the records ``[tail, head)`` (at most ``out.shape[0]``) into ``out``
    (rows of ``R`` words, the sequence number first), then publish the new ``tail``; their count.

    Parameters
    ----------
    ring : ndarray of float64
        The ring's block.
    out : ndarray of float64, shape (M, R)
        Where the records go.
    """
    tail = load_word(ring, W_TAIL)
    head = load_word(ring, W_HEAD)
    n = min(head - tail, out.shape[0])
    cap, rec, start = load_word(ring, W_CAP), load_word(ring, W_REC), load_word(ring, W_DATA)
    for k in range(n):
        base = start + ((tail + k) & (cap - 1)) * rec
        for j in range(rec):
            out[k, j] = ring[base + j]
    store_word(ring, W_TAIL, tail + n)  # after the copies: the writer may now reuse the slots
    return n


def counts(ring: np.ndarray) -> dict:
    """The ring's counters: records offered, published, dropped (ring full) and read.

    Parameters
    ----------
    ring : ndarray of float64
        The ring's block.
    """
    words = ring[:HEADER_WORDS].view(np.int64)
    head, dropped = int(words[W_HEAD]), int(words[W_DROPPED])
    return {"offered": head + dropped, "published": head, "dropped": dropped, "read": int(words[W_TAIL])}


def off() -> np.ndarray:
    """The ring of a loop nobody streams: capacity 0, every record refused and nothing counted."""
    return np.zeros(HEADER_WORDS)


class Ring:
    """A ring in a named shared-memory block (``/dev/shm/NAME``).

    Parameters
    ----------
    shm : multiprocessing.shared_memory.SharedMemory
        The block.
    owner : bool
        Whether this process created it (and removes it in :meth:`close`).
    """

    def __init__(self, shm, owner: bool) -> None:
        self._shm, self.owner = shm, owner
        self.name = shm.name
        self.array = np.ndarray((shm.size // 8,), np.float64, buffer=shm.buf)
        self._words = self.array[:HEADER_WORDS].view(np.int64)

    @classmethod
    def create(cls, record_words: int, description: dict, capacity: int = DEFAULT_CAPACITY,
               layout=(), name: str | None = None) -> Ring:
        """A new ring, its pages touched, its description written.

        Parameters
        ----------
        record_words : int
            Words of a record, its sequence number included.
        description : dict
            What the records' words mean (JSON-able), for the reader.
        capacity : int
            Records (a power of two).
        layout : tuple of int
            Up to four words for the record's owner (:data:`W_LAYOUT`).
        name : str, optional
            The block's name (default: a fresh ``pkmctl-ring-…``).
        """
        from multiprocessing import shared_memory

        if capacity <= 0 or capacity & (capacity - 1):
            raise ValueError(f"a ring's capacity is a power of two, got {capacity}")
        if len(layout) > 4:
            raise ValueError("a ring's layout has at most four words")
        desc = json.dumps(description).encode()
        words = HEADER_WORDS + (len(desc) + 7) // 8 + capacity * record_words
        shm = shared_memory.SharedMemory(name or f"pkmctl-ring-{os.getpid()}-{secrets.token_hex(4)}",
                                         create=True, size=8 * words)
        ring = cls(shm, owner=True)
        ring.array[:] = np.nan  # every page touched now, not in the loop
        w = ring._words
        w[:] = 0
        shm.buf[8 * HEADER_WORDS : 8 * HEADER_WORDS + len(desc)] = desc
        w[W_CAP], w[W_REC], w[W_DESC_BYTES] = capacity, record_words, len(desc)
        w[W_DATA] = HEADER_WORDS + (len(desc) + 7) // 8
        w[W_LAYOUT : W_LAYOUT + len(layout)] = layout
        w[W_VERSION] = VERSION
        w[W_MAGIC] = MAGIC  # last: a reader that sees the magic sees the rest
        return ring

    @classmethod
    def attach(cls, name: str) -> Ring:
        """The ring another process created, for reading.

        Parameters
        ----------
        name : str
            The block's name.

        Raises
        ------
        FileNotFoundError
            If there is no such block.
        ValueError
            If the block is not a ring of this version.
        """
        from multiprocessing import resource_tracker, shared_memory

        shm = shared_memory.SharedMemory(name)
        if sys.version_info < (3, 13):  # attaching registers the block, which the tracker would remove
            resource_tracker.unregister(shm._name, "shared_memory")
        ring = cls(shm, owner=False)
        if ring._words[W_MAGIC] != MAGIC or ring._words[W_VERSION] != VERSION:
            ring.close()
            raise ValueError(f"{name} is not a pkmctl telemetry ring of version {VERSION}")
        return ring

    def ready(self) -> None:
        """Say (in the reader's line) that this process reads the ring from now on: its pid."""
        self._words[W_READER] = os.getpid()

    @property
    def description(self) -> dict:
        """What the records' words mean, as the writer described them."""
        n = int(self._words[W_DESC_BYTES])
        return json.loads(bytes(self._shm.buf[8 * HEADER_WORDS : 8 * HEADER_WORDS + n]))

    @property
    def record_words(self) -> int:
        """Words of a record, its sequence number included."""
        return int(self._words[W_REC])

    @property
    def capacity(self) -> int:
        """Records the ring holds."""
        return int(self._words[W_CAP])

    @property
    def reader(self) -> int:
        """The pid of the reader, once it is ready to read (0: none yet; :meth:`ready`)."""
        return int(self._words[W_READER])

    def counts(self) -> dict:
        """:func:`counts` of this ring."""
        return counts(self.array)

    def close(self) -> None:
        """Unmap the block (and remove its name, if this process created it)."""
        self.array = self._words = None
        try:
            self._shm.close()
        except BufferError:  # a view still exported: the mapping goes with the process
            pass
        if self.owner:
            try:
                self._shm.unlink()
            except FileNotFoundError:
                pass
