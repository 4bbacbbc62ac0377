"""The SII EEPROM image of a virtual drive (:mod:`pkmctl.hardware.sii`), as ETG.2010
lays it out and SOEM reads it."""

from __future__ import annotations

import numpy as np

from pkmctl.hardware.pdo import PdoMapping
from pkmctl.hardware.sii import COE_COMPLETE_ACCESS, SiiConfig, build, crc8, parse, read_string


def config(**kw) -> SiiConfig:
    return SiiConfig(0x504B4D43, 0x402, 0x10000, 7, "pkmctl CiA 402 drive, par2 joint 1", **kw)


def _division(data: bytes) -> int:
    """The same checksum written as the polynomial division it is: the message's bits shifted through an
    8-bit register, 8 zero bits appended; 0x48 is the register that makes the initial value 0xFF."""
    crc = 0x48
    for bit in [(b >> (7 - i)) & 1 for b in data for i in range(8)] + [0] * 8:
        top = crc & 0x80
        crc = ((crc << 1) & 0xFF) | bit
        if top:
            crc ^= 0x07
    return crc


def test_the_checksum_is_the_crc8_of_the_sii_standard():
    """x⁸ + x² + x + 1, initial value 0xFF, no reflection: on "123456789" it is CRC-8/SMBUS's catalogued
    check value 0xF4 (the same polynomial from 0) plus, the code being linear, the register 0xFF
    carries through nine zero bytes; and the division written out agrees on any header."""
    assert crc8(b"123456789") == 0xF4 ^ crc8(bytes(9)) == 0xFB
    rng = np.random.default_rng(5)
    for _ in range(20):
        data = rng.integers(0, 256, 14, dtype=np.uint8).tobytes()
        assert crc8(data) == _division(data)
    image = build(config())
    assert image[14] == crc8(image[:14]) and image[15] == 0


def test_an_image_reads_back_as_a_master_reads_it():
    mapping = PdoMapping()
    info = parse(build(config(mapping=mapping)))
    identity = (info["vendor"], info["product"], info["revision"], info["serial"])
    assert identity == (0x504B4D43, 0x402, 0x10000, 7)
    assert info["crc_ok"] and info["ends"]  # a walk through the categories stops at 0xFFFF
    assert info["name"] == "pkmctl CiA 402 drive, par2 joint 1"
    assert info["mailbox_out"] == (0x1000, 128) and info["mailbox_in"] == (0x1080, 128)
    assert info["protocols"] == 0x0004 and info["coe_details"] & COE_COMPLETE_ACCESS
    assert info["sms"] == [(0x1000, 128, 0x26, 1, 1), (0x1080, 128, 0x22, 1, 2),
                           (0x1100, mapping.rx_size, 0x64, 1, 3), (0x1200, mapping.tx_size, 0x20, 1, 4)]
    rx, tx = mapping.mapping_values()
    assert info["rxpdo"] == [(0x1600, [(v >> 16, (v >> 8) & 0xFF, v & 0xFF) for v in rx])]
    assert info["txpdo"] == [(0x1A00, [(v >> 16, (v >> 8) & 0xFF, v & 0xFF) for v in tx])]


def test_a_string_is_read_through_4_byte_eeprom_reads():
    image = build(config())
    reads = []

    def eeprom_read(word: int) -> bytes:
        reads.append(word)
        return image[2 * word:2 * word + 4].ljust(4, b"\xff")

    assert read_string(eeprom_read, 1) == "pkmctl CiA 402 drive, par2 joint 1"
    assert read_string(eeprom_read, 2) == "Drives"
    assert read_string(eeprom_read, 9) is None
    assert min(reads) == 0x40 and max(reads) < len(image) // 2  # the header is not read
