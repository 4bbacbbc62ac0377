"""The PDO mapping of a CiA 402 drive (CiA 301 / ETG.1000.6 CoE, ETG.1020), as plain code.

RxPDO mapping 0x1600 and TxPDO mapping 0x1A00, whose entries are 32-bit values ``0xIIIISSLL``
(index, sub-index, length in bits), assigned to the sync managers by 0x1C12 and 0x1C13, and the
little-endian packing of the process data; the SDO downloads that set a mapping in PRE-OP.
"""

from __future__ import annotations

import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property

from pkmctl.hardware.cia402 import Index

__all__ = [
    "CONTROLWORD", "DEFAULT_RX", "DEFAULT_TX", "ERROR_CODE", "MAX_TORQUE", "MODES_OF_OPERATION",
    "MODES_OF_OPERATION_DISPLAY", "POSITION_ACTUAL_VALUE", "PdoEntry", "PdoMapping", "STATUSWORD",
    "TARGET_TORQUE", "TORQUE_ACTUAL_VALUE"
]

_FORMATS = {"b": "int8", "B": "uint8", "h": "int16", "H": "uint16", "i": "int32", "I": "uint32",
            "q": "int64", "Q": "uint64"}


@dataclass(frozen=True)
class PdoEntry:
    """One object mapped into a PDO.

    Parameters
    ----------
    index : int
        Object index (e.g. 0x6040).
    subindex : int
        Object sub-index.
    fmt : str
        Its type as a :mod:`struct` code: ``b``/``B`` (int8/uint8), ``h``/``H``, ``i``/``I``,
        ``q``/``Q``.
    name : str
        For messages.
    """

    index: int
    subindex: int
    fmt: str
    name: str = ""

    def __post_init__(self) -> None:
        if self.fmt not in _FORMATS:
            raise ValueError(f"PDO entry 0x{self.index:04X}: fmt must be one of {sorted(_FORMATS)}, "
                             f"got {self.fmt!r}")
        if not (0 <= self.index <= 0xFFFF and 0 <= self.subindex <= 0xFF):
            raise ValueError(f"PDO entry index/subindex out of range: 0x{self.index:X}:{self.subindex:X}")

    @property
    def size(self) -> int:
        """Bytes."""
        return struct.calcsize("<" + self.fmt)

    @property
    def bits(self) -> int:
        """Bits."""
        return 8 * self.size

    @property
    def mapping_value(self) -> int:
        """The 32-bit value of this entry in a mapping object: ``0xIIIISSLL``."""
        return (self.index << 16) | (self.subindex << 8) | self.bits


CONTROLWORD = PdoEntry(Index.CONTROLWORD, 0, "H", "controlword")
TARGET_TORQUE = PdoEntry(Index.TARGET_TORQUE, 0, "h", "target torque")
MODES_OF_OPERATION = PdoEntry(Index.MODES_OF_OPERATION, 0, "b", "modes of operation")
MAX_TORQUE = PdoEntry(Index.MAX_TORQUE, 0, "H", "max torque")
STATUSWORD = PdoEntry(Index.STATUSWORD, 0, "H", "statusword")
POSITION_ACTUAL_VALUE = PdoEntry(Index.POSITION_ACTUAL_VALUE, 0, "i", "position actual value")
TORQUE_ACTUAL_VALUE = PdoEntry(Index.TORQUE_ACTUAL_VALUE, 0, "h", "torque actual value")
MODES_OF_OPERATION_DISPLAY = PdoEntry(Index.MODES_OF_OPERATION_DISPLAY, 0, "b", "modes of operation display")
ERROR_CODE = PdoEntry(Index.ERROR_CODE, 0, "H", "error code")

DEFAULT_RX: tuple[PdoEntry, ...] = (CONTROLWORD, TARGET_TORQUE, MODES_OF_OPERATION)
DEFAULT_TX: tuple[PdoEntry, ...] = (STATUSWORD, POSITION_ACTUAL_VALUE, TORQUE_ACTUAL_VALUE,
                                    MODES_OF_OPERATION_DISPLAY)


@dataclass(frozen=True)
class PdoMapping:
    """The process data of one drive: one RxPDO (master → drive) and one TxPDO (drive → master).

    Parameters
    ----------
    rx : tuple of PdoEntry
        RxPDO entries in order (default: controlword, target torque, modes of operation).
    tx : tuple of PdoEntry
        TxPDO entries in order (default: statusword, position actual value, torque actual value,
        modes of operation display).
    rx_pdo, tx_pdo : int
        The mapping objects that hold them (0x1600 and 0x1A00).
    """

    rx: tuple[PdoEntry, ...] = DEFAULT_RX
    tx: tuple[PdoEntry, ...] = DEFAULT_TX
    rx_pdo: int = Index.RXPDO_MAPPING
    tx_pdo: int = Index.TXPDO_MAPPING

    def __post_init__(self) -> None:
        object.__setattr__(self, "rx", tuple(self.rx))
        object.__setattr__(self, "tx", tuple(self.tx))
        for name, entries in (("rx", self.rx), ("tx", self.tx)):
            keys = [(e.index, e.subindex) for e in entries]
            if len(set(keys)) != len(keys):
                raise ValueError(f"PdoMapping.{name} maps an object twice: {keys}")
            if len(entries) > 254:
                raise ValueError(f"PdoMapping.{name} has {len(entries)} entries, at most 254")
        if not (0x1600 <= self.rx_pdo <= 0x17FF and 0x1A00 <= self.tx_pdo <= 0x1BFF):
            raise ValueError("rx_pdo must be in 0x1600–0x17FF and tx_pdo in 0x1A00–0x1BFF")

    @cached_property
    def rx_struct(self) -> struct.Struct:
        """Little-endian packing of the RxPDO."""
        return struct.Struct("<" + "".join(e.fmt for e in self.rx))

    @cached_property
    def tx_struct(self) -> struct.Struct:
        """Little-endian packing of the TxPDO."""
        return struct.Struct("<" + "".join(e.fmt for e in self.tx))

    @property
    def rx_size(self) -> int:
        """RxPDO bytes."""
        return self.rx_struct.size

    @property
    def tx_size(self) -> int:
        """TxPDO bytes."""
        return self.tx_struct.size

    def rx_slot(self, index: int) -> int | None:
        """Position of object ``index`` in the RxPDO (None: not mapped).

        Parameters
        ----------
        index : int
            The object's index (``0x6040``).
        """
        return _slot(self.rx, index)

    def tx_slot(self, index: int) -> int | None:
        """Position of object ``index`` in the TxPDO (None: not mapped).

        Parameters
        ----------
        index : int
            The object's index (``0x6040``).
        """
        return _slot(self.tx, index)

    def pack_rx(self, values: Mapping[int, int]) -> bytes:
        """RxPDO bytes from ``{index: value}``; objects not given are 0.

        Parameters
        ----------
        values : mapping of int to int
            Each mapped object's value, by index (raw integers, in the object's own unit).
        """
        return self.rx_struct.pack(*(values.get(e.index, 0) for e in self.rx))

    def unpack_rx(self, data: bytes) -> dict[int, int]:
        """``{index: value}`` of RxPDO bytes.

        Parameters
        ----------
        data : bytes
            One RxPDO, exactly the mapping's size.
        """
        return dict(zip((e.index for e in self.rx), self.rx_struct.unpack(data), strict=True))

    def pack_tx(self, values: Mapping[int, int]) -> bytes:
        """TxPDO bytes from ``{index: value}``; objects not given are 0.

        Parameters
        ----------
        values : mapping of int to int
            Each mapped object's value, by index (raw integers, in the object's own unit).
        """
        return self.tx_struct.pack(*(values.get(e.index, 0) for e in self.tx))

    def unpack_tx(self, data: bytes) -> dict[int, int]:
        """``{index: value}`` of TxPDO bytes.

        Parameters
        ----------
        data : bytes
            One TxPDO, exactly the mapping's size.
        """
        return dict(zip((e.index for e in self.tx), self.tx_struct.unpack(data), strict=True))

    def mapping_values(self) -> tuple[tuple[int, ...], tuple[int, ...]]:
        """The 32-bit ``0xIIIISSLL`` entry values of the RxPDO and TxPDO mapping objects."""
        return tuple(e.mapping_value for e in self.rx), tuple(e.mapping_value for e in self.tx)

    def sdo_writes(self) -> list[tuple[int, int, bytes]]:
        """The SDO downloads that set this mapping in a drive in PRE-OP, in order.

        Returns
        -------
        list of (index, subindex, data)
            Per direction (ETG.1020 order): clear the assignment (0x1C12/0x1C13 sub 0 = 0), clear
            the mapping (sub 0 = 0), write the entries (subs 1…n, u32 ``0xIIIISSLL``), set the
            mapping's count, assign the mapping object (sub 1, u16) and set the assignment count 1.
        """
        writes: list[tuple[int, int, bytes]] = []
        for assign, pdo, entries in ((Index.RXPDO_ASSIGN, self.rx_pdo, self.rx),
                                     (Index.TXPDO_ASSIGN, self.tx_pdo, self.tx)):
            writes.append((assign, 0, struct.pack("<B", 0)))
            writes.append((pdo, 0, struct.pack("<B", 0)))
            writes += [(pdo, k, struct.pack("<I", e.mapping_value)) for k, e in enumerate(entries, start=1)]
            writes.append((pdo, 0, struct.pack("<B", len(entries))))
            writes.append((assign, 1, struct.pack("<H", pdo)))
            writes.append((assign, 0, struct.pack("<B", 1)))
        return writes


def _slot(entries: Sequence[PdoEntry], index: int) -> int | None:
    for k, e in enumerate(entries):
        if e.index == index:
            return k
    return None
