"""The CoE object dictionary of one virtual drive: CiA 301 communication objects and the CiA 402
objects the EtherCAT backend uses, backed by the simulated robot.

The drive's **state** is the robot's: its CiA 402 state machine is the robot's
:class:`~pkmctl.hardware.drive.VirtualDrive` for this joint (the transition table of
:mod:`pkmctl.hardware.cia402`, as for the ``shm`` and ``udp`` robots), its position the robot's
encoder, its torque the robot's. The **PDO mapping** and the drive parameters are kept by a
:class:`~pkmctl.hardware.cia402.SimulatedDrive` used as storage only (its rules for 0x1600/0x1A00/
0x1C12/0x1C13, 0x6060, 0x6072, 0x6076, 0x608F and 0x605A; its own state machine never runs).

=============  ==============  =====================================================================
object         access          value
=============  ==============  =====================================================================
0x1000:00      u32 RO          device type 0x00020192 (CiA 402 servo drive)
0x1001:00      u8 RO           error register (bit 0: a fault)
0x1008:00      string RO       device name (the SII's)
0x1018:00–04   u8, u32 RO      identity: vendor, product, revision, serial (the SII's)
0x1600, 0x1A00 u8, u32         RxPDO / TxPDO mapping, written in PRE-OP only
0x1C00:00–04   u8 RO           SyncManager types 1 (mailbox out), 2 (mailbox in), 3 (outputs), 4
0x1C12, 0x1C13 u8, u16         RxPDO / TxPDO assignment, written in PRE-OP only
0x1C32, 0x1C33 u8, u16, u32    SM output / input synchronisation: sub 1 type (0 free run, 2 DC SYNC0;
                               written in PRE-OP; until written, SYNC0 when the master activates it),
                               2 cycle time, 4 types supported (free run, DC SYNC0), 5 minimum cycle
                               time (the robot's period: the only one it runs at)
0x2000:00      string RO       the simulated robot this drive belongs to (JSON: kind, hash, joint)
0x2001:00      512 bytes RW    user data the drive keeps (a domain, for segmented transfers)
0x603F:00      u16 RO          error code (the robot's: 0x8130 watchdog, 0xFF01 plant, injected)
0x6040:00      u16 RW, RxPDO   controlword
0x6041:00      u16 RO, TxPDO   statusword
0x605A:00      i16 RW          quick stop option code: 1 or 2 (slow down, then switch on disabled:
                               the robot's brake); the others refused (0x06090030)
0x605C:00      i16 RW          disable operation option code: 1 (slow down, then disable); 0 refused
0x6060:00      i8 RW, RxPDO    modes of operation: 0 or 10 (CST)
0x6061:00      i8 RO, TxPDO    modes of operation display
0x6064:00      i32 RO, TxPDO   position actual value (the robot's motor encoder counts, wrapped)
0x6071:00      i16 RW, RxPDO   target torque, ‰ of 0x6076
0x6072:00      u16 RW, RxPDO   max torque, ‰ (the plant's torque limit)
0x6076:00      u32 RO          motor rated torque, mN·m
0x6077:00      i16 RO, TxPDO   torque actual value, ‰ (the torque the robot applies)
0x608F:00–02   u8, u32 RO      position encoder resolution: counts per motor revolution, 1
=============  ==============  =====================================================================

Complete access (:meth:`DriveObjects.read_complete`) returns subindex 0 as one byte, one padding
byte, then every entry at its size (ETG.1000.6 §5.6.2.1.2); a complete download writes the entries,
then subindex 0.
"""

from __future__ import annotations

import json
import struct

from pkmctl.hardware.cia402 import CST, INT16_MAX, INT16_MIN, Index, SdoAbortError, permille_of, wrap_int32
from pkmctl.hardware.drive import SimulatedDrive
from pkmctl.hardware.interface import DriveConfig
from pkmctl.hardware.pdo import PdoMapping

__all__ = ["DEVICE_TYPE", "SYNC_FREE_RUN", "SYNC_DC_SYNC0", "USER_DATA_SIZE", "DriveObjects"]

DEVICE_TYPE = 0x00020192
"""0x1000: CiA 402 (0x0192), servo drive (0x0002)."""
SYNC_FREE_RUN, SYNC_DC_SYNC0 = 0, 2
"""0x1C32:01 / 0x1C33:01 synchronisation types the drive supports."""
USER_DATA_SIZE = 512
"""Bytes of the user data domain 0x2001."""

NOT_EXIST, NO_SUBINDEX, READ_ONLY, VALUE_RANGE, LENGTH, STATE, UNSUPPORTED = (
    0x06020000, 0x06090011, 0x06010002, 0x06090030, 0x06070010, 0x08000022, 0x06010000)

_PRE_OP_ONLY = (Index.RXPDO_MAPPING, Index.TXPDO_MAPPING, Index.RXPDO_ASSIGN, Index.TXPDO_ASSIGN)
_STORED = (Index.RXPDO_MAPPING, Index.TXPDO_MAPPING, Index.RXPDO_ASSIGN, Index.TXPDO_ASSIGN,
           Index.CONTROLWORD, Index.MODES_OF_OPERATION, Index.TARGET_TORQUE, Index.MAX_TORQUE,
           Index.MOTOR_RATED_TORQUE, Index.POSITION_ENCODER_RESOLUTION, Index.QUICK_STOP_OPTION_CODE)
_SYNC_OBJECTS = (0x1C32, 0x1C33)
_PREOP = 2


class DriveObjects:
    """The object dictionary of the virtual drive of one joint (module docstring).

    Parameters
    ----------
    robot : SimulatedRobot
        The robot (its drives, encoder counts, applied torques).
    joint : int
        The joint (0-based).
    drive : DriveConfig
        The motor: encoder counts per revolution, gear ratio, rated torque.
    identity : tuple of int
        ``(vendor, product, revision, serial)``.
    name : str
        The device name.
    period_ns : int
        The robot's period, ns (the drive's only cycle time).
    max_torque : float
        The plant's torque limit for this joint, N·m joint side (0x6072 in ‰).
    mapping : PdoMapping, optional
        The mapping the drive starts with.
    """

    def __init__(self, robot, joint: int, drive: DriveConfig, identity: tuple[int, int, int, int], name: str,
                 period_ns: int, max_torque: float, mapping: PdoMapping | None = None):
        self.robot, self.joint, self.drive = robot, joint, drive
        self.identity, self.name, self.period_ns = tuple(identity), name, int(period_ns)
        limit = min(INT16_MAX, max(1, round(abs(permille_of(max_torque, drive)))))
        self.store = SimulatedDrive(mapping, rated_torque_mNm=round(1000 * drive.rated_torque),
                                    max_torque_permille=limit, counts_per_rev=drive.counts_per_rev,
                                    modes=(CST,), name=name)
        self.al_state = 1
        self.sync_type: list[int | None] = [None, None]  # 0x1C32:01, 0x1C33:01 (None: not written)
        self.disable_option = 1
        self.sync0: tuple[int, int] | None = None  # SYNC0 as the ESC has it, kept up to date by the port
        self.user_data = bytes(USER_DATA_SIZE)
        self.description = json.dumps({"robot": robot.identity, "joint": joint + 1, "joints": robot.n},
                                      sort_keys=True)
        r, j = robot, joint
        self._measured = {  # the process values, from the robot: (struct code, value)
            Index.STATUSWORD: ("<H", lambda: int(r.statusword[j])),
            Index.POSITION_ACTUAL_VALUE: ("<i", lambda: wrap_int32(int(r.counts[j]))),
            Index.TORQUE_ACTUAL_VALUE: ("<h", self._torque_actual),
            Index.ERROR_CODE: ("<H", lambda: r.drives[j].fault_code & 0xFFFF),
            Index.MODES_OF_OPERATION_DISPLAY: ("<b", lambda: self.mode_display)}
        self._constant = {  # the other one-subindex objects, as bytes
            Index.DISABLE_OPERATION_OPTION_CODE: lambda: struct.pack("<h", self.disable_option),
            0x1000: lambda: struct.pack("<I", DEVICE_TYPE),
            0x1001: lambda: struct.pack("<B", 1 if r.drives[j].fault_code else 0),
            0x1008: lambda: self.name.encode("ascii"),
            0x2000: lambda: self.description.encode("ascii"),
            0x2001: lambda: self.user_data}

    # ---- the mapping
    @property
    def mapping(self) -> PdoMapping:
        """The PDO mapping in force."""
        return self.store.mapping

    @property
    def rx_size(self) -> int:
        """RxPDO bytes (SM2's length)."""
        return self.mapping.rx_size

    @property
    def tx_size(self) -> int:
        """TxPDO bytes (SM3's length)."""
        return self.mapping.tx_size

    def sync_mode(self, sync0) -> int:
        """The synchronisation in force: 0x1C32:01 if written, else DC SYNC0 when SYNC0 is active.

        Parameters
        ----------
        sync0 : tuple of int or None
            ``(first pulse, cycle)`` ns, or None when SYNC0 is not active.
        """
        written = self.sync_type[0]
        if written is not None:
            return written
        return SYNC_DC_SYNC0 if sync0 is not None else SYNC_FREE_RUN

    def sync_refusal(self, sync0) -> int:
        """The AL status code that refuses SAFE-OP for this synchronisation (0: accepted).

        Parameters
        ----------
        sync0 : tuple of int or None
            ``(first pulse, cycle)`` ns, or None when SYNC0 is not active.
        """
        if self.sync_mode(sync0) == SYNC_DC_SYNC0:
            if sync0 is None:
                return 0x0030
            if sync0[1] != self.period_ns:
                return 0x0035
        return 0

    def on_state(self, old: int, new: int) -> None:
        """The ESC changed state.

        Parameters
        ----------
        old, new : int
            The EtherCAT states before and after (INIT 1, PRE-OP 2, SAFE-OP 4, OP 8).
        """
        self.al_state = new

    # ---- process data
    def take_outputs(self, rx: bytes) -> None:
        """An RxPDO received: its objects take the values (a value the drive refuses is ignored, as a
        PDO cannot be refused).

        Parameters
        ----------
        rx : bytes
            The RxPDO, laid out by the mapping in force.
        """
        at = 0
        for entry in self.mapping.rx:
            size = entry.size
            try:
                self.store.sdo_write(entry.index, entry.subindex, rx[at:at + size])
            except SdoAbortError:
                pass
            at += size

    def inputs(self) -> bytes:
        """The TxPDO now."""
        measured = self._measured
        return self.mapping.pack_tx({e.index: measured[e.index][1]() for e in self.mapping.tx})

    def value(self, index: int) -> int:
        """The value of a stored one-subindex object (the controlword, the target torque, …).

        Parameters
        ----------
        index : int
            ``0x6040`` (controlword), ``0x6071`` (target torque, ‰ of the rated torque), ``0x6060``
            (mode of operation) or ``0x6072`` (max torque, ‰).
        """
        entry = {Index.CONTROLWORD: "<H", Index.TARGET_TORQUE: "<h", Index.MODES_OF_OPERATION: "<b",
                 Index.MAX_TORQUE: "<H"}[index]
        return struct.unpack(entry, self.store.sdo_read(index, 0))[0]

    @property
    def mode_display(self) -> int:
        """Modes of operation display (0x6061)."""
        return self.store.mode_display

    # ---- SDO
    def read(self, index: int, subindex: int) -> bytes:
        """Upload one object (module docstring); SdoAbortError with the CiA 301 code.

        Parameters
        ----------
        index, subindex : int
            The object's index and subindex.
        """
        if index in _STORED:
            return self.store.sdo_read(index, subindex)
        if index in self._measured or index in self._constant:
            if subindex != 0:
                raise SdoAbortError(index, subindex, NO_SUBINDEX)
            if index in self._measured:
                fmt, value = self._measured[index]
                return struct.pack(fmt, value())
            return self._constant[index]()
        if index == 0x1018:
            return _record(index, subindex, "I", self.identity)
        if index == 0x1C00:
            return _record(index, subindex, "B", (1, 2, 3, 4))
        if index in _SYNC_OBJECTS:
            return self._read_sync(index, subindex)
        raise SdoAbortError(index, subindex, NOT_EXIST)

    def _torque_actual(self) -> int:
        p = round(permille_of(float(self.robot.applied[self.joint]), self.drive))
        return max(INT16_MIN, min(INT16_MAX, p))

    def _read_sync(self, index: int, subindex: int) -> bytes:
        values = {0: ("B", 5), 1: ("H", self.sync_mode(self.sync0)), 2: ("I", self.period_ns),
                  3: ("I", 0), 4: ("H", 0x0005), 5: ("I", self.period_ns)}
        if subindex not in values:
            raise SdoAbortError(index, subindex, NO_SUBINDEX)
        fmt, value = values[subindex]
        return struct.pack("<" + fmt, value)

    def write(self, index: int, subindex: int, data: bytes) -> None:
        """Download one object (module docstring); SdoAbortError with the CiA 301 code.

        Parameters
        ----------
        index, subindex : int
            The object's index and subindex.
        data : bytes
            The value, little-endian.
        """
        if index in _PRE_OP_ONLY and self.al_state != _PREOP:
            raise SdoAbortError(index, subindex, STATE)
        if index == Index.QUICK_STOP_OPTION_CODE:
            value = _exact(index, subindex, "h", data)
            if value not in (1, 2):
                raise SdoAbortError(index, subindex, VALUE_RANGE)
        if index in _STORED:
            return self.store.sdo_write(index, subindex, data)
        if index == Index.DISABLE_OPERATION_OPTION_CODE:
            value = _exact(index, subindex, "h", data)
            if value != 1:
                raise SdoAbortError(index, subindex, VALUE_RANGE)
            self.disable_option = value
        elif index in _SYNC_OBJECTS:
            self._write_sync(index, subindex, data)
        elif index == 0x2001:
            if subindex != 0:
                raise SdoAbortError(index, subindex, NO_SUBINDEX)
            if len(data) != USER_DATA_SIZE:
                raise SdoAbortError(index, subindex, LENGTH)
            self.user_data = bytes(data)
        else:
            self.read(index, subindex)  # an object that does not exist says so first
            raise SdoAbortError(index, subindex, READ_ONLY)

    def _write_sync(self, index: int, subindex: int, data: bytes) -> None:
        if subindex != 1:
            self._read_sync(index, subindex)
            raise SdoAbortError(index, subindex, READ_ONLY)
        if self.al_state != _PREOP:
            raise SdoAbortError(index, subindex, STATE)
        value = _exact(index, subindex, "H", data)
        if value not in (SYNC_FREE_RUN, SYNC_DC_SYNC0):
            raise SdoAbortError(index, subindex, VALUE_RANGE)
        self.sync_type[_SYNC_OBJECTS.index(index)] = value

    # ---- complete access
    def read_complete(self, index: int, subindex: int) -> bytes:
        """Complete access upload from ``subindex`` (0 or 1): sub 0 as u8 plus a padding byte, then
        every entry.

        Parameters
        ----------
        index : int
            The object's index.
        subindex : int
            0 (sub 0 included) or 1.
        """
        if subindex > 1:
            raise SdoAbortError(index, subindex, UNSUPPORTED)
        head = self.read(index, 0)
        if len(head) != 1:
            raise SdoAbortError(index, subindex, UNSUPPORTED)
        count = head[0]
        entries = b"".join(self.read(index, s) for s in range(1, count + 1))
        return head + b"\0" + entries if subindex == 0 else entries

    def write_complete(self, index: int, subindex: int, data: bytes) -> None:
        """Complete access download from ``subindex`` (0 or 1): sub 0 cleared, the entries, sub 0.

        Parameters
        ----------
        index : int
            The object's index (a PDO mapping or assignment).
        subindex : int
            0 (``data`` starts with sub 0 as u8 and a padding byte) or 1 (the entries alone).
        data : bytes
            The entries, 2 bytes each (an assignment) or 4 (a mapping), little-endian.
        """
        if index not in _PRE_OP_ONLY or subindex > 1:
            raise SdoAbortError(index, subindex, UNSUPPORTED)
        size = 2 if index in (Index.RXPDO_ASSIGN, Index.TXPDO_ASSIGN) else 4
        if subindex == 0:
            if len(data) < 2:
                raise SdoAbortError(index, subindex, LENGTH)
            count, data = data[0], data[2:]
        else:
            count = len(data) // size
        if len(data) != count * size:
            raise SdoAbortError(index, subindex, LENGTH)
        self.write(index, 0, b"\0")
        for s in range(count):
            self.write(index, s + 1, data[s * size:(s + 1) * size])
        self.write(index, 0, bytes([count]))


def _record(index: int, subindex: int, fmt: str, values: tuple) -> bytes:
    if subindex == 0:
        return struct.pack("<B", len(values))
    if subindex > len(values):
        raise SdoAbortError(index, subindex, NO_SUBINDEX)
    return struct.pack("<" + fmt, values[subindex - 1])


def _exact(index: int, subindex: int, fmt: str, data: bytes) -> int:
    if len(data) != struct.calcsize("<" + fmt):
        raise SdoAbortError(index, subindex, LENGTH)
    return struct.unpack("<" + fmt, data)[0]
