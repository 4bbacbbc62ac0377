"""The SII (slave information interface) EEPROM image of an EtherCAT slave: building it (the virtual
drives, :mod:`pkmctl.hardware.ethercat_slave`) and reading it (the master, :mod:`pkmctl.hardware.ethercat`).

ETG.2010 (and ETG.1000.6 §5.4): the image is 16-bit words, little-endian.

* Words 0x00–0x3F, the **header**: 0x00 PDI control / ESC configuration (loaded into 0x0140), 0x01
  PDI configuration, 0x02 SYNC impulse length (10 ns), 0x04 configured station alias, **0x07 the
  checksum** — CRC-8 over bytes 0–13, polynomial x⁸ + x² + x + 1 (0x07), initial value 0xFF, no
  reflection, no final XOR (:func:`crc8`) —, 0x08 vendor ID, 0x0A product code, 0x0C revision,
  0x0E serial number (u32 each), 0x14–0x17 the bootstrap mailboxes, **0x18–0x1B the standard
  mailboxes** (receive = master → slave, then send: offset and size), 0x1C the mailbox protocols
  (bit 2 CoE), 0x3E the EEPROM size ((n + 1) kibibit), 0x3F the version.
* From word 0x40, **categories**: ``u16 type, u16 length in words, data``, until type 0xFFFF. Built
  here: strings (10: a count, then per string a length byte and its characters; string 1 is the
  device name a master shows), general (30: 32 bytes, the CoE details in byte 5, bit 5 = SDO complete
  access), FMMU (40: one byte per FMMU, 1 outputs, 2 inputs, 3 mailbox state), SyncM (41: 8 bytes per
  SM: start, length, control, status, enable, type 1–4), TxPDO (50) and RxPDO (51): per PDO ``u16
  index, u8 entries, u8 SM, u8 sync, u8 name, u16 flags`` and per entry ``u16 index, u8 subindex, u8
  name, u8 data type, u8 bits, u16 flags``.

:func:`read_string` reads one string of a slave's own SII through a word reader (``eeprom_read`` of
pysoem), for a master that wants each slave's own name.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from pkmctl.hardware.pdo import PdoEntry, PdoMapping

__all__ = ["CAT_STRINGS", "CAT_GENERAL", "CAT_FMMU", "CAT_SYNCM", "CAT_TXPDO", "CAT_RXPDO", "CAT_END",
           "COE_SDO", "COE_PDO_ASSIGN", "COE_PDO_CONFIG", "COE_COMPLETE_ACCESS", "DATA_TYPES", "SiiConfig",
           "build", "crc8", "categories", "parse", "read_string"]

CAT_STRINGS, CAT_GENERAL, CAT_FMMU, CAT_SYNCM, CAT_TXPDO, CAT_RXPDO, CAT_END = 10, 30, 40, 41, 50, 51, 0xFFFF

COE_SDO, COE_SDO_INFO, COE_PDO_ASSIGN, COE_PDO_CONFIG, COE_UPLOAD_AT_START, COE_COMPLETE_ACCESS = (
    1, 2, 4, 8, 16, 32)
"""CoE details (general category, byte 5)."""

MBX_COE = 0x0004
"""Mailbox protocols word (0x1C): CoE."""

DATA_TYPES = {"b": 0x0002, "h": 0x0003, "i": 0x0004, "B": 0x0005, "H": 0x0006, "I": 0x0007, "q": 0x0015,
              "Q": 0x001B}
"""CoE data types (CiA 301 / ETG.1020) of the struct codes a PDO entry uses."""


def crc8(data: bytes) -> int:
    """The SII checksum: CRC-8, polynomial 0x07, initial 0xFF, no reflection, no final XOR.

    Parameters
    ----------
    data : bytes
        Bytes 0–13 of the SII (words 0–6).
    """
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x07) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


@dataclass(frozen=True)
class SiiConfig:
    """What one slave's SII says.

    Parameters
    ----------
    vendor, product, revision, serial : int
        Identity (u32 each).
    name : str
        String 1, the device name (a master keeps 40 characters).
    group, order : str
        Strings 2 and 3: the device group and order number.
    mapping : PdoMapping
        The default PDO mapping (RxPDO → SM2, TxPDO → SM3).
    mailbox_out, mailbox_in : tuple of int
        ``(start, length)`` of SM0 (master → slave) and SM1 (slave → master).
    outputs_start, inputs_start : int
        Start of SM2 and SM3 in process RAM.
    coe_details : int
        CoE details (general byte 5).
    alias : int
        Configured station alias (word 4).
    """

    vendor: int
    product: int
    revision: int
    serial: int
    name: str
    group: str = "Drives"
    order: str = ""
    mapping: PdoMapping = field(default_factory=PdoMapping)
    mailbox_out: tuple[int, int] = (0x1000, 128)
    mailbox_in: tuple[int, int] = (0x1080, 128)
    outputs_start: int = 0x1100
    inputs_start: int = 0x1200
    coe_details: int = COE_SDO | COE_PDO_ASSIGN | COE_PDO_CONFIG | COE_COMPLETE_ACCESS
    alias: int = 0


def _category(kind: int, data: bytes) -> bytes:
    if len(data) % 2:
        data += b"\0"
    return struct.pack("<HH", kind, len(data) // 2) + data


def _pdo(index: int, entries: Sequence[PdoEntry], sm: int) -> bytes:
    out = struct.pack("<HBBBBH", index, len(entries), sm, 0, 0, 0)
    for e in entries:
        out += struct.pack("<HBBBBH", e.index, e.subindex, 0, DATA_TYPES[e.fmt], e.bits, 0)
    return out


def build(config: SiiConfig) -> bytes:
    """The SII image of a slave (module docstring), ending with the 0xFFFF category.

    Parameters
    ----------
    config : SiiConfig
        What it says.
    """
    words = [0] * 64
    words[0x00] = 0x0005  # PDI control: SPI; ESC configuration 0 (no device emulation)
    words[0x02] = 0x03E8  # SYNC impulse length, 10 ns units
    words[0x04] = config.alias
    for at, value in ((0x08, config.vendor), (0x0A, config.product), (0x0C, config.revision),
                      (0x0E, config.serial)):
        words[at], words[at + 1] = value & 0xFFFF, value >> 16
    out_start, out_len = config.mailbox_out
    in_start, in_len = config.mailbox_in
    words[0x14:0x18] = [out_start, out_len, in_start, in_len]  # bootstrap mailboxes: the same
    words[0x18:0x1C] = [out_start, out_len, in_start, in_len]
    words[0x1C] = MBX_COE
    words[0x3E] = 0x000F  # 16 kibibit
    words[0x3F] = 0x0001
    head = bytearray(struct.pack("<64H", *words))
    head[14] = crc8(bytes(head[:14]))
    strings = [config.name, config.group, config.order]
    encoded = bytes([len(strings)]) + b"".join(bytes([len(s)]) + s.encode("ascii") for s in strings)
    general = bytearray(32)
    general[0], general[2], general[3] = 2, 3, 1  # group, order and name: strings 2, 3, 1
    general[5] = config.coe_details
    general[9] = 1  # CiA 402 channels
    struct.pack_into("<H", general, 16, 0x0011)  # ports 0 and 1: MII
    mapping = config.mapping
    layout = ((out_start, out_len, 0x26, 1), (in_start, in_len, 0x22, 2),
              (config.outputs_start, mapping.rx_size, 0x64, 3),
              (config.inputs_start, mapping.tx_size, 0x20, 4))
    sms = b"".join(struct.pack("<HHBBBB", start, length, control, 0, 1, kind)
                   for start, length, control, kind in layout)
    body = (_category(CAT_STRINGS, encoded) + _category(CAT_GENERAL, bytes(general))
            + _category(CAT_FMMU, bytes([1, 2, 3, 0xFF])) + _category(CAT_SYNCM, sms)
            + _category(CAT_TXPDO, _pdo(mapping.tx_pdo, mapping.tx, 3))
            + _category(CAT_RXPDO, _pdo(mapping.rx_pdo, mapping.rx, 2)))
    return bytes(head) + body + struct.pack("<HH", CAT_END, 0xFFFF)


def categories(image: bytes) -> dict[int, bytes]:
    """The categories of an SII image, by type (the first of each type), up to 0xFFFF.

    Parameters
    ----------
    image : bytes
        The image.
    """
    out, at = {}, 0x80
    while at + 4 <= len(image):
        kind, length = struct.unpack_from("<HH", image, at)
        if kind == CAT_END:
            break
        out.setdefault(kind, bytes(image[at + 4:at + 4 + 2 * length]))
        at += 4 + 2 * length
    return out


def _strings(data: bytes) -> list[str]:
    out, at = [], 1
    for _ in range(data[0] if data else 0):
        n = data[at]
        out.append(data[at + 1:at + 1 + n].decode("ascii", "replace"))
        at += 1 + n
    return out


def parse(image: bytes) -> dict:
    """What a master reads from an SII image: identity, checksum, mailboxes, strings, CoE details,
    SyncManagers and PDOs.

    Parameters
    ----------
    image : bytes
        The image.

    Returns
    -------
    dict
        ``vendor``, ``product``, ``revision``, ``serial``, ``crc_ok``, ``mailbox_out``, ``mailbox_in``,
        ``protocols``, ``strings``, ``name``, ``coe_details``, ``sms`` (``(start, length, control,
        enable, type)`` each), ``fmmus``, ``txpdo`` and ``rxpdo`` (``(index, [(index, subindex, bits),
        …])``), ``ends`` (the image ends with the 0xFFFF category).
    """
    w = struct.unpack_from("<64H", image, 0)
    cats = categories(image)
    strings = _strings(cats.get(CAT_STRINGS, b""))
    general = cats.get(CAT_GENERAL, bytes(32))
    sm_data = cats.get(CAT_SYNCM, b"")
    sms = [struct.unpack_from("<HHBBBB", sm_data, 8 * i) for i in range(len(sm_data) // 8)]

    def pdos(data: bytes) -> list:
        out, at = [], 0
        while at + 8 <= len(data):
            index, count = struct.unpack_from("<HB", data, at)
            entries = [struct.unpack_from("<HBBBB", data, at + 8 + 8 * j) for j in range(count)]
            out.append((index, [(e[0], e[1], e[4]) for e in entries]))
            at += 8 + 8 * count
        return out

    ends = image[-4:-2] == b"\xff\xff"
    return {"vendor": w[8] | w[9] << 16, "product": w[10] | w[11] << 16, "revision": w[12] | w[13] << 16,
            "serial": w[14] | w[15] << 16, "crc_ok": image[14] == crc8(bytes(image[:14])),
            "mailbox_out": (w[0x18], w[0x19]), "mailbox_in": (w[0x1A], w[0x1B]), "protocols": w[0x1C],
            "strings": strings, "name": strings[0] if strings else None, "coe_details": general[5],
            "sms": [(s[0], s[1], s[2], s[4], s[5]) for s in sms], "fmmus": list(cats.get(CAT_FMMU, b"")),
            "txpdo": pdos(cats.get(CAT_TXPDO, b"")), "rxpdo": pdos(cats.get(CAT_RXPDO, b"")), "ends": ends}


MAX_WORDS = 2048
"""Words a walk through a slave's categories reads at most (a master's SII window)."""


def read_string(read: Callable[[int], bytes], index: int = 1) -> str | None:
    """String ``index`` of a slave's SII (1 = its device name), read through ``read``.

    Parameters
    ----------
    read : callable
        ``read(word)`` → the bytes of the EEPROM from that word on (at least 4: pysoem's
        ``CdefSlave.eeprom_read``).
    index : int
        The string (1-based).

    Returns
    -------
    str or None
        None when the SII has no such string.
    """
    def words(at: int, count: int) -> bytes:
        out = b""
        while len(out) < 2 * count:
            out += bytes(read(at + len(out) // 2))
        return out[:2 * count]

    at = 0x40
    while at < MAX_WORDS:
        kind, length = struct.unpack("<HH", words(at, 2))
        if kind == CAT_END:
            return None
        if kind == CAT_STRINGS:
            strings = _strings(words(at + 2, length))
            return strings[index - 1] if 0 < index <= len(strings) else None
        at += 2 + length
    return None
