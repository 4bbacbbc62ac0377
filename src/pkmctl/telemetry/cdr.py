"""ROS 2 CDR messages of a fixed byte layout, encoded and decoded for a whole run at once with NumPy.

ROS 2 CDR (XCDR1, little-endian, as rmw_fastrtps and rmw_cyclonedds write it): a 4-byte
encapsulation header ``00 01 00 00``, then the fields in order, each primitive aligned to its size
counted from the byte after the header; a string is a ``uint32`` length that counts its NUL, the
bytes, the NUL; a sequence ``T[]`` is a ``uint32`` count, then the elements (the first aligned to
``T``). When the strings and sequence lengths of a message are fixed for a run (the joint names,
the joint count), every message has the same bytes but for its numbers: one **template**, and the
numbers at fixed offsets. :class:`Layout` describes them as a NumPy structured dtype, so that the
messages of a whole run are one array: written by assigning columns, read by viewing the bytes.

The ``ros2msg`` schema text of a message is its own definition followed, for each type it uses, by
a line of 80 ``=``, ``MSG: pkg/Type`` and that type's definition (as ``ros2 bag`` writes it).
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "Layout",
    "ROS_TYPES",
    "joint_state",
    "record",
    "parse_record",
    "log_message",
    "log_schema",
    "LOG_LEVELS",
    "field_name",
]

ENCAPSULATION = b"\x00\x01\x00\x00"
"""CDR, little-endian."""

SEPARATOR = "=" * 80

ROS_TYPES = {
    np.dtype("<f8"): "float64",
    np.dtype("<f4"): "float32",
    np.dtype("<i8"): "int64",
    np.dtype("<i4"): "int32",
    np.dtype("<i2"): "int16",
    np.dtype("<u8"): "uint64",
    np.dtype("<u4"): "uint32",
    np.dtype("<u2"): "uint16",
    np.dtype("i1"): "int8",
    np.dtype("u1"): "uint8",
    np.dtype("?"): "bool",
}
"""The ROS 2 primitive type of each NumPy dtype a message field can hold."""

TIME_MSGDEF = "int32 sec\nuint32 nanosec\n"
HEADER_MSGDEF = "builtin_interfaces/Time stamp\nstring frame_id\n"
DEPENDENCIES = {"std_msgs/Header": HEADER_MSGDEF, "builtin_interfaces/Time": TIME_MSGDEF}

JOINT_STATE_MSGDEF = (
    "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n"
)
"""``sensor_msgs/msg/JointState``."""

LOG_MSGDEF = (
    "builtin_interfaces/Time timestamp\nuint8 UNKNOWN=0\nuint8 DEBUG=1\nuint8 INFO=2\n"
    "uint8 WARNING=3\nuint8 ERROR=4\nuint8 FATAL=5\nuint8 level\nstring message\nstring name\n"
    "string file\nuint32 line\n"
)
"""``foxglove_msgs/msg/Log``: the ROS 2 form of ``foxglove.Log``, which Foxglove's Log panel shows."""

LOG_LEVELS = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}

_FIELD = re.compile(r"^[a-z](?:[a-z0-9]|_(?!_))*(?<!_)$")


def field_name(text: str, prefix: str = "c") -> str:
    """``text`` as a ROS 2 field name (lower case, ``[a-z0-9_]``, a letter first, no ``__``, no
    trailing ``_``); ``prefix`` goes before one that starts with a digit.

    Parameters
    ----------
    text : str
        A component's name (``q_hat1``, ``x``, ``0``).
    prefix : str
        Put before a name that does not start with a letter.
    """
    name = re.sub(r"_+", "_", re.sub(r"[^a-z0-9_]", "_", text.lower())).strip("_")
    if not name or not name[0].isalpha():
        name = f"{prefix}{name}"
    return name


def msgdef(definition: str, uses: tuple[str, ...]) -> str:
    """The ``ros2msg`` schema text: ``definition``, then each type it ``uses`` in its own block.

    Parameters
    ----------
    definition : str
        The message's own ``ros2msg`` fields.
    uses : tuple of str
        The types it refers to (keys of :data:`DEPENDENCIES`, e.g. ``std_msgs/Header``), in order.
    """
    text = definition
    for name in uses:
        text += f"{SEPARATOR}\nMSG: {name}\n{DEPENDENCIES[name]}"
    return text


@dataclass(frozen=True)
class Layout:
    """A message of fixed bytes but for its numbers.

    Parameters
    ----------
    name : str
        The schema's name (``sensor_msgs/msg/JointState``, ``pkmctl/msg/TaskXZ``).
    schema : str
        Its ``ros2msg`` text, dependencies included.
    template : bytes
        One message, numbers zero.
    dtype : numpy.dtype
        A structured dtype of ``len(template)`` bytes: the stamp ``sec``, ``nanosec`` and each
        numeric field (a sub-array for a sequence) at its offset.
    """

    name: str
    schema: str
    template: bytes
    dtype: np.dtype
    _fixed: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        fixed = np.ones(len(self.template), dtype=bool)  # bytes no number overwrites
        for name in self.dtype.names:
            dt, offset = self.dtype.fields[name][:2]
            fixed[offset : offset + dt.itemsize] = False
        object.__setattr__(self, "_fixed", fixed)

    @property
    def size(self) -> int:
        """Bytes of one message."""
        return len(self.template)

    def empty(self, n: int) -> np.ndarray:
        """``n`` messages of the template, to fill: a structured array of :attr:`dtype`.

        Parameters
        ----------
        n : int
            How many messages.
        """
        out = np.empty(n, dtype=self.dtype)
        out.view(np.uint8).reshape(n, self.size)[:] = np.frombuffer(self.template, np.uint8)
        return out

    def fill(self, out: np.ndarray, stamp_ns: np.ndarray, values: dict[str, np.ndarray]) -> None:
        """Write the stamps (``std_msgs/Header``) and the numbers into messages made by :meth:`empty`.

        Parameters
        ----------
        out : ndarray of :attr:`dtype`
            The messages (or a structured view of their bytes).
        stamp_ns : ndarray of int64
            Each message's stamp, ns.
        values : dict of str to ndarray
            Each numeric field's values, one row per message.
        """
        if "sec" in self.dtype.names:
            out["sec"] = stamp_ns // 1_000_000_000
            out["nanosec"] = stamp_ns % 1_000_000_000
        for name, value in values.items():
            out[name] = value

    def check(self, payloads: np.ndarray) -> bool:
        """Whether every message of ``payloads`` (``(N, size)`` uint8) has this layout's fixed bytes
        (names, counts, alignment): the messages are the ones this layout describes.

        Parameters
        ----------
        payloads : ndarray of uint8, shape (N, size)
            The messages' bytes, one row each.
        """
        fixed = np.frombuffer(self.template, np.uint8)[self._fixed]
        return bool(payloads.shape[1] == self.size and np.all(payloads[:, self._fixed] == fixed))

    def decode(self, payloads: np.ndarray) -> np.ndarray:
        """The messages ``payloads`` (``(N, size)`` uint8, contiguous) as a structured array.

        Parameters
        ----------
        payloads : ndarray of uint8, shape (N, size)
            The messages' bytes, one row each (made contiguous if they are not).
        """
        return np.ascontiguousarray(payloads).view(self.dtype).reshape(-1)


class _Builder:
    """Appends CDR fields after the encapsulation header and records where the numbers go."""

    def __init__(self) -> None:
        self.buf = bytearray()
        self.names: list[str] = []
        self.formats: list = []
        self.offsets: list[int] = []

    def _align(self, n: int) -> None:
        self.buf += b"\x00" * (-len(self.buf) % n)

    def _number(self, name: str, dtype: np.dtype, count: int | None) -> None:
        self._align(dtype.itemsize)
        self.names.append(name)
        self.formats.append(dtype if count is None else (dtype, (count,)))
        self.offsets.append(4 + len(self.buf))
        self.buf += b"\x00" * (dtype.itemsize * (1 if count is None else count))

    def u32(self, value: int) -> None:
        self._align(4)
        self.buf += struct.pack("<I", value)

    def string(self, text: str) -> None:
        data = text.encode()
        self.u32(len(data) + 1)
        self.buf += data + b"\x00"

    def stamp(self) -> None:
        self._number("sec", np.dtype("<i4"), None)
        self._number("nanosec", np.dtype("<u4"), None)

    def scalar(self, name: str, dtype: np.dtype) -> None:
        self._number(name, dtype, None)

    def sequence(self, name: str, dtype: np.dtype, count: int) -> None:
        self.u32(count)
        if count:
            self._number(name, dtype, count)

    def layout(self, name: str, schema: str) -> Layout:
        template = ENCAPSULATION + bytes(self.buf)
        dtype = np.dtype(
            {"names": self.names, "formats": self.formats, "offsets": self.offsets, "itemsize": len(template)}
        )
        return Layout(name, schema, template, dtype)


def joint_state(joints: list[str], fields: tuple[bool, bool, bool]) -> Layout:
    """``sensor_msgs/msg/JointState`` of the named joints; ``fields`` says which of ``position``,
    ``velocity``, ``effort`` the messages carry (the others are empty sequences).

    Parameters
    ----------
    joints : list of str
        The joints' names (``q1``, ``q2``).
    fields : tuple of bool
        Whether ``position``, ``velocity`` and ``effort`` are filled.
    """
    b = _Builder()
    b.stamp()
    b.string("")  # frame_id
    b.u32(len(joints))
    for name in joints:
        b.string(name)
    f8 = np.dtype("<f8")
    for name, present in zip(("position", "velocity", "effort"), fields, strict=True):
        b.sequence(name, f8, len(joints) if present else 0)
    return b.layout(
        "sensor_msgs/msg/JointState",
        msgdef(JOINT_STATE_MSGDEF, ("std_msgs/Header", "builtin_interfaces/Time")),
    )


def record(name: str, fields: list[tuple[str, np.dtype]]) -> Layout:
    """A custom message: a ``std_msgs/Header``, then one named primitive per field.

    Parameters
    ----------
    name : str
        The schema's name, ``pkg/msg/Type``.
    fields : list of (str, numpy.dtype)
        Field names (valid ROS 2 names, :func:`field_name`) and their types (:data:`ROS_TYPES`).
    """
    b = _Builder()
    b.stamp()
    b.string("")
    text = "std_msgs/Header header\n"
    for fname, dtype in fields:
        dtype = np.dtype(dtype)
        b.scalar(fname, dtype)
        text += f"{ROS_TYPES[dtype]} {fname}\n"
    return b.layout(name, msgdef(text, ("std_msgs/Header", "builtin_interfaces/Time")))


def parse_record(schema: str) -> list[tuple[str, np.dtype]]:
    """The fields of a custom message's ``ros2msg`` text written by :func:`record`.

    Parameters
    ----------
    schema : str
        The schema text.

    Raises
    ------
    ValueError
        If it is not a header followed by named primitives.
    """
    types = {v: k for k, v in ROS_TYPES.items()}
    lines = schema.split(SEPARATOR)[0].splitlines()
    if not lines or lines[0] != "std_msgs/Header header":
        raise ValueError("the message does not start with a std_msgs/Header")
    out = []
    for line in lines[1:]:
        kind, _, name = line.partition(" ")
        if kind not in types or not _FIELD.match(name):
            raise ValueError(f"unexpected field {line!r}")
        out.append((name, types[kind]))
    return out


def log_schema() -> str:
    """The ``ros2msg`` text of ``foxglove_msgs/msg/Log``."""
    return msgdef(LOG_MSGDEF, ("builtin_interfaces/Time",))


def log_message(stamp_ns: int, level: str, message: str, name: str) -> bytes:
    """One ``foxglove_msgs/msg/Log`` message (a supervisor's trip, a robot's event).

    Parameters
    ----------
    stamp_ns : int
        When, ns.
    level : str
        ``debug``, ``info``, ``warning``, ``error`` or ``fatal``.
    message : str
        The text.
    name : str
        Who says it (``supervisor``, ``robot``).
    """
    b = _Builder()
    b.buf += struct.pack("<iIB", stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000, LOG_LEVELS[level])
    for text in (message, name, ""):
        b.string(text)
    b.u32(0)  # line
    return ENCAPSULATION + bytes(b.buf)
