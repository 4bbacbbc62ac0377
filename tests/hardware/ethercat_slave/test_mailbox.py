"""The virtual drive's mailbox and CoE SDO server (:mod:`pkmctl.hardware.ethercat_slave.mailbox`) and
its object dictionary (:mod:`.objects`): the byte layouts of ETG.1000.6 that SOEM checks."""

from __future__ import annotations

import struct

import pytest

from pkmctl.hardware.cia402 import SdoAbortError
from pkmctl.hardware.ethercat_slave.mailbox import Mailbox
from pkmctl.hardware.pdo import PdoMapping
from tests.hardware.ethercat_slave.helpers import drive_line

PREOP, SAFEOP = 2, 4


class Client:
    """The master's side of one SDO exchange at a time, as SOEM frames them (counter 1…7)."""

    def __init__(self, mailbox: Mailbox, state: int = PREOP):
        self.mailbox, self.state, self.counter = mailbox, state, 0

    def send(self, body: bytes) -> bytes:
        self.counter = self.counter % 7 + 1
        raw = struct.pack("<HHBB", len(body), 0, 0, 3 | self.counter << 4) + body
        self.mailbox.receive(raw.ljust(128, b"\0"), self.state)
        reply = self.mailbox.next_reply()
        assert reply is not None and self.mailbox.next_reply() is None
        return reply

    def request(self, command: int, index: int, sub: int, data: bytes = bytes(4),
                extra: bytes = b"") -> bytes:
        return self.send(struct.pack("<HBHB", 0x2000, command, index, sub) + data + extra)


@pytest.fixture
def drive():
    line, objects, robot = drive_line(1)
    return Client(line.escs[0].mailbox), objects[0], robot


def test_expedited_upload_says_its_size_in_the_command(drive):
    client, _, _ = drive
    reply = client.request(0x40, 0x1018, 1)
    length, _, _, kind, coe, command, index, sub, value = struct.unpack_from("<HHBBHBHBI", reply)
    assert (length, kind & 0x0F, coe >> 12, command, index, sub) == (10, 3, 3, 0x43, 0x1018, 1)
    assert value == 0x504B4D43
    reply = client.request(0x40, 0x1C12, 0)  # one byte
    assert reply[8] == 0x4F and reply[12] == 1


def test_normal_and_segmented_uploads(drive):
    client, obj, _ = drive
    reply = client.request(0x40, 0x1008, 0)  # the name: one normal transfer
    assert reply[8] == 0x41 and struct.unpack_from("<I", reply, 12)[0] == len(obj.name)
    assert reply[16:16 + len(obj.name)] == obj.name.encode()
    reply = client.request(0x40, 0x2001, 0)  # 512 bytes: 112 in the first reply, then segments
    assert reply[8] == 0x41 and struct.unpack_from("<I", reply, 12)[0] == 512
    data, toggle = bytearray(reply[16:6 + struct.unpack_from("<H", reply)[0]]), 0
    while True:
        seg = client.send(struct.pack("<HB", 0x2000, 0x60 | toggle) + bytes(7))
        command, length = seg[8], struct.unpack_from("<H", seg)[0]
        assert command & 0xE0 == 0 and command & 0x10 == toggle
        data += seg[9:6 + length] if length > 10 else seg[9:9 + 7 - ((command >> 1) & 7)]
        toggle ^= 0x10
        if command & 1:
            break
    assert bytes(data) == obj.user_data and len(data) == 512


def test_a_segmented_download_then_the_object_reads_back(drive):
    client, obj, _ = drive
    payload = bytes((7 * k) & 0xFF for k in range(512))
    reply = client.request(0x21, 0x2001, 0, struct.pack("<I", 512), payload[:112])
    assert reply[8] == 0x60
    at, toggle = 112, 0
    while at < len(payload):
        seg = payload[at:at + 119]
        last = at + len(seg) >= len(payload)
        command = toggle | (1 if last else 0)
        body = struct.pack("<HB", 0x2000, command) + seg
        if len(seg) < 7:
            body = struct.pack("<HB", 0x2000, command | (7 - len(seg)) << 1) + seg.ljust(7, b"\0")
        reply = client.send(body)
        assert reply[8] == 0x20 | toggle
        at, toggle = at + len(seg), toggle ^ 0x10
    assert obj.user_data == payload


def test_an_abort_is_service_2_with_command_0x80_exactly(drive):
    """SOEM raises an SdoError only for this: a service-3 reply would pass as success."""
    client, _, _ = drive
    for command, index, sub, data, code in ((0x40, 0x7777, 0, bytes(4), 0x06020000),
                                            (0x2B, 0x6041, 0, bytes(4), 0x06010002),
                                            (0x23, 0x6040, 0, bytes(4), 0x06070010),
                                            (0x40, 0x1018, 9, bytes(4), 0x06090011)):
        reply = client.request(command, index, sub, data)
        coe, command_back, index_back, sub_back, abort = struct.unpack_from("<HBHBI", reply, 6)
        assert (coe >> 12, command_back, index_back, sub_back, abort) == (2, 0x80, index, sub, code)


def test_the_mapping_is_written_in_pre_op_only(drive):
    client, obj, _ = drive
    reply = client.request(0x2F, 0x1C12, 0, bytes(4))
    assert reply[8] == 0x60 and struct.unpack_from("<HB", reply, 9) == (0x1C12, 0)  # download: index echoed
    client.state = SAFEOP
    reply = client.request(0x2F, 0x1C12, 0, b"\x01\0\0\0")
    assert reply[8] == 0x80 and struct.unpack_from("<I", reply, 12)[0] == 0x08000022
    assert (obj.rx_size, obj.tx_size) == (0, PdoMapping().tx_size)  # RxPDO unassigned, as left in PRE-OP


def test_complete_access_reads_sub_0_as_a_byte_then_a_pad(drive):
    client, _, _ = drive
    for index, image in ((0x1C00, bytes([4, 0, 1, 2, 3, 4])), (0x1C12, bytes([1, 0, 0x00, 0x16])),
                         (0x1600, bytes.fromhex("0300" "10004060" "10007160" "08006060"))):
        reply = client.request(0x50, index, 0)
        assert reply[8] == 0x41 and struct.unpack_from("<I", reply, 12)[0] == len(image)
        assert reply[16:16 + len(image)] == image


def test_a_message_sent_again_is_dropped_and_an_unknown_protocol_is_an_error(drive):
    client, _, _ = drive
    raw = struct.pack("<HHBBHBHBI", 10, 0, 0, 0x13, 0x2000, 0x40, 0x1000, 0, 0).ljust(128, b"\0")
    mbx = client.mailbox
    mbx.receive(raw, PREOP)
    mbx.receive(raw, PREOP)  # the same counter: the master's retry
    assert mbx.pending == 1 and mbx.stats["duplicates"] == 1
    mbx.next_reply()
    mbx.receive(struct.pack("<HHBB", 4, 0, 0, 0x24).ljust(128, b"\0"), PREOP)  # EoE: not spoken here
    reply = mbx.next_reply()
    assert reply[5] & 0x0F == 0 and struct.unpack_from("<HH", reply, 6) == (1, 0x0002)


def test_an_emergency_carries_the_error_code(drive):
    client, _, _ = drive
    client.mailbox.emergency(0x2310, 0x01)
    reply = client.mailbox.next_reply()
    assert reply[5] & 0x0F == 3 and struct.unpack_from("<HHB", reply, 6) == (0x1000, 0x2310, 0x01)


def test_the_objects_are_the_robots(drive):
    _, obj, robot = drive
    robot.counts[0] = 2**31 + 5  # position actual value wraps as an int32
    robot.applied[0] = 52.5  # N·m joint side = 1000 ‰ of 2.5 N·m × 21
    robot.drives[0].fault(0x8130)
    robot.statusword[0] = robot.drives[0].statusword
    assert struct.unpack("<i", obj.read(0x6064, 0))[0] == -(2**31) + 5
    assert struct.unpack("<h", obj.read(0x6077, 0))[0] == 1000
    assert struct.unpack("<H", obj.read(0x603F, 0))[0] == 0x8130 and obj.read(0x1001, 0) == b"\x01"
    assert struct.unpack("<H", obj.read(0x6041, 0))[0] & 0x4F == 0x08  # fault
    assert struct.unpack("<I", obj.read(0x6076, 0))[0] == 2500
    assert struct.unpack("<II", obj.read(0x608F, 1) + obj.read(0x608F, 2)) == (8192, 1)


def test_stop_options_the_robot_cannot_honour_are_refused(drive):
    _, obj, _ = drive
    obj.write(0x605A, 0, struct.pack("<h", 2))
    obj.write(0x605C, 0, struct.pack("<h", 1))
    for index, value in ((0x605A, 0), (0x605A, 6), (0x605C, 0)):  # coast, stay in quick stop, coast
        with pytest.raises(SdoAbortError) as err:
            obj.write(index, 0, struct.pack("<h", value))
        assert err.value.abort_code == 0x06090030


def test_dc_synchronisation_is_refused_without_sync0_or_at_another_cycle(drive):
    _, obj, _ = drive
    obj.on_state(1, PREOP)
    assert obj.sync_refusal(None) == 0  # free run: the drive keeps its own cycle
    obj.write(0x1C32, 1, struct.pack("<H", 2))
    assert obj.sync_refusal(None) == 0x0030
    assert obj.sync_refusal((0, 1_000_000)) == 0x0035
    assert obj.sync_refusal((0, 500_000)) == 0
    with pytest.raises(SdoAbortError):
        obj.write(0x1C32, 1, struct.pack("<H", 1))  # SM-synchronous: not supported
