"""The drive's side of CiA 402: simulated drives that implement the state machine of
:mod:`pkmctl.hardware.cia402` (its transition table, :func:`~pkmctl.hardware.cia402.command_transition`
and :func:`~pkmctl.hardware.cia402.event_transition`, and the statusword of each state,
:func:`~pkmctl.hardware.cia402.state_statusword`).

* :class:`VirtualDrive`, at the object level, for the simulated robots (``local``, ``shm``,
  ``udp``): each period it receives a controlword (0x6040), moves through the state machine, reports
  the statusword (0x6041) of its state and applies torque only in *operation enabled*;
  :meth:`VirtualDrive.fault` puts it in *fault* (e.g. its watchdog saw no fresh command): torque off
  until a fault reset.
* :class:`SimulatedDrive`, at the process-data level (RxPDO bytes in, TxPDO bytes out), with a small
  object dictionary reachable by SDO, on which the EtherCAT backend's state machine, PDO mapping
  (:mod:`pkmctl.hardware.pdo`) and units are tested.

The master's side, the sequence that steers a drive, is :mod:`pkmctl.hardware.sequencer`.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

from pkmctl.hardware.cia402 import (
    CSP,
    CST,
    CSV,
    Command,
    Event,
    Index,
    Mode,
    SdoAbortError,
    State,
    StatusBit,
    Transition,
    command_transition,
    event_transition,
    state_statusword,
    wrap_int32,
)
from pkmctl.hardware.pdo import PdoEntry, PdoMapping

__all__ = ["SimulatedDrive", "VirtualDrive"]


class VirtualDrive:
    """One simulated drive: its CiA 402 state, driven by controlwords.

    Parameters
    ----------
    state : State
        Initial state (*switch on disabled* after power-up).
    """

    def __init__(self, state: State = State.SWITCH_ON_DISABLED):
        self.state = state
        self.previous = 0
        self.fault_code = 0

    @property
    def statusword(self) -> int:
        """The statusword of the current state (voltage-enabled bit set when powered)."""
        return state_statusword(self.state)

    @property
    def enabled(self) -> bool:
        """Whether the drive applies torque (*operation enabled*)."""
        return self.state is State.OPERATION_ENABLED

    def command(self, controlword: int) -> State:
        """Apply one period's controlword; returns the new state.

        Parameters
        ----------
        controlword : int
            The CiA 402 controlword (object 0x6040); its transition is read against the previous one
            (a fault reset needs a rising edge of bit 7).
        """
        row = command_transition(self.state, int(controlword), self.previous)
        if row is not None:
            self.state = row.target
            if self.state is not State.FAULT:
                self.fault_code = 0
        self.previous = int(controlword)
        return self.state

    def fault(self, code: int) -> None:
        """Go to *fault* (torque off) with an error code (0x603F), until a fault reset.

        Parameters
        ----------
        code : int
            The error code the drive reports in 0x603F.
        """
        self.state = State.FAULT
        self.fault_code = int(code)


# Objects of the simulated drive: index → (struct code, writable, mappable into RxPDO, into TxPDO).
_SIM_OBJECTS: dict[int, tuple[str, bool, bool, bool]] = {
    Index.ERROR_CODE: ("H", False, False, True),
    Index.CONTROLWORD: ("H", True, True, False),
    Index.STATUSWORD: ("H", False, False, True),
    Index.QUICK_STOP_OPTION_CODE: ("h", True, False, False),
    Index.MODES_OF_OPERATION: ("b", True, True, False),
    Index.MODES_OF_OPERATION_DISPLAY: ("b", False, False, True),
    Index.POSITION_ACTUAL_VALUE: ("i", False, False, True),
    Index.TARGET_TORQUE: ("h", True, True, False),
    Index.MAX_TORQUE: ("H", True, True, False),
    Index.MOTOR_RATED_TORQUE: ("I", False, False, False),
    Index.TORQUE_ACTUAL_VALUE: ("h", False, False, True),
}
_SIM_MAX_ENTRIES = 8
_SUPPORTED_MODES = (CSP, CSV, CST)


@dataclass
class _PdoObjects:
    """The simulated drive's mapping (0x1600/0x1A00) and assignment (0x1C12/0x1C13) objects."""

    rx_entries: list[int] = field(default_factory=list)
    tx_entries: list[int] = field(default_factory=list)
    rx_count: int = 0
    tx_count: int = 0
    rx_assigned: list[int] = field(default_factory=lambda: [Index.RXPDO_MAPPING])
    tx_assigned: list[int] = field(default_factory=lambda: [Index.TXPDO_MAPPING])
    rx_assign_count: int = 1
    tx_assign_count: int = 1


class SimulatedDrive:
    """A CiA 402 drive at the process-data level: RxPDO bytes in, TxPDO bytes out, once a cycle.

    It runs the state machine of :data:`TRANSITIONS` (commands from the controlword, the fault
    reaction, the quick stop with its option code, the fault reset edge), applies the target
    torque only in *operation enabled* with the mode display at CST, saturates it at the max torque
    (0x6072) and reports the position of an attached motor (:attr:`motor_counts`). Its PDO mapping
    and a few objects are read and written by SDO (:meth:`sdo_read`, :meth:`sdo_write`), with the
    abort codes of CiA 301 for what it refuses.

    Parameters
    ----------
    mapping : PdoMapping
        The mapping the drive starts with (its "factory" mapping).
    rated_torque_mNm : int
        Motor rated torque (0x6076), mN·m.
    max_torque_permille : int
        Max torque (0x6072), per-mille of the rated torque.
    counts_per_rev : int
        Position encoder resolution (0x608F: increments per motor revolution).
    quick_stop_option_code : int
        Object 0x605A: 0–4 end a quick stop in *switch on disabled* (transition 12), 5–8 stay in
        *quick stop active* (transition 16 allowed).
    quick_stop_cycles, fault_reaction_cycles, init_cycles : int
        Cycles the quick stop, the fault reaction and the initialisation take (≥ 0).
    mode : int
        Initial modes of operation (0x6060).
    modes : tuple of int
        Modes it supports, among CSP, CSV, CST (others are refused by SDO and ignored by PDO).
    name : str
        As the bus reports it.
    """

    def __init__(self, mapping: PdoMapping | None = None, *, rated_torque_mNm: int = 2500,
                 max_torque_permille: int = 3000, counts_per_rev: int = 8192, quick_stop_option_code: int = 2,
                 quick_stop_cycles: int = 2, fault_reaction_cycles: int = 2, init_cycles: int = 1,
                 mode: int = Mode.NO_MODE, modes: tuple[int, ...] = (CSP, CSV, CST),
                 name: str = "simulated CiA 402 drive") -> None:
        mapping = PdoMapping() if mapping is None else mapping
        self.name = name
        self.counts_per_rev = counts_per_rev
        self._modes = (Mode.NO_MODE, *(m for m in modes if m in _SUPPORTED_MODES))
        self._armed: dict[int, tuple[int, bool]] = {}
        self._od: dict[int, int] = {i: 0 for i in _SIM_OBJECTS}
        self._od.update({Index.MOTOR_RATED_TORQUE: rated_torque_mNm, Index.MAX_TORQUE: max_torque_permille,
                         Index.QUICK_STOP_OPTION_CODE: quick_stop_option_code,
                         Index.MODES_OF_OPERATION: mode})
        self._pdo = _PdoObjects()
        self._install(mapping)
        self.quick_stop_cycles, self.fault_reaction_cycles = quick_stop_cycles, fault_reaction_cycles
        self.state = State.NOT_READY_TO_SWITCH_ON  # transition 0
        self.history: list[int] = [0]
        self.motor_counts = 0
        self.warning = False
        self.applied_torque = 0
        self._countdown = init_cycles
        self._previous_cw = 0
        self._fault_latched = False
        self._limited = False
        self._od[Index.MODES_OF_OPERATION_DISPLAY] = mode if mode in self._modes else Mode.NO_MODE
        self._refresh_inputs()

    # ---- mapping
    def _install(self, mapping: PdoMapping) -> None:
        for column, entries in ((2, mapping.rx), (3, mapping.tx)):
            for e in entries:
                spec = _SIM_OBJECTS.get(e.index)
                if spec is None or spec[0] != e.fmt or not spec[column] or e.subindex:
                    raise ValueError(f"the simulated drive cannot map {e.name or hex(e.index)} as {e.fmt!r} "
                                     f"in its {'RxPDO' if column == 2 else 'TxPDO'}")
        rx, tx = mapping.mapping_values()
        self._pdo.rx_entries, self._pdo.tx_entries = list(rx), list(tx)
        self._pdo.rx_count, self._pdo.tx_count = len(rx), len(tx)
        self._mapping = mapping

    @property
    def mapping(self) -> PdoMapping:
        """The mapping in force (as assigned by 0x1C12/0x1C13)."""
        return self._mapping

    def _rebuild_mapping(self) -> None:
        p = self._pdo
        rx = p.rx_entries[: p.rx_count] if p.rx_assign_count else []
        tx = p.tx_entries[: p.tx_count] if p.tx_assign_count else []
        self._mapping = PdoMapping(tuple(_entry_of(v) for v in rx), tuple(_entry_of(v) for v in tx))

    # ---- process data
    def exchange(self, rx: bytes) -> bytes:
        """One cycle: take the RxPDO, step the drive, return the TxPDO.

        Parameters
        ----------
        rx : bytes
            RxPDO of :attr:`mapping`, little-endian.

        Returns
        -------
        bytes
            TxPDO of :attr:`mapping` after this cycle.
        """
        if len(rx) != self._mapping.rx_size:
            raise ValueError(f"RxPDO of {len(rx)} bytes, the mapping has {self._mapping.rx_size}")
        self._od.update(self._mapping.unpack_rx(rx))
        self._update_mode()
        self._step_state()
        self._apply_torque()
        self._refresh_inputs()
        return self.tx()

    def tx(self) -> bytes:
        """The TxPDO the drive shows now, without running a cycle."""
        return self._mapping.pack_tx(self._od)

    def _update_mode(self) -> None:
        mode = self._od[Index.MODES_OF_OPERATION]
        if mode in self._modes:
            self._od[Index.MODES_OF_OPERATION_DISPLAY] = mode

    def _step_state(self) -> None:
        cw, previous = self._od[Index.CONTROLWORD], self._previous_cw
        self._previous_cw = cw
        if self.state is State.NOT_READY_TO_SWITCH_ON:
            self._count_down(Event.INITIALISED)
        elif self.state is State.FAULT_REACTION_ACTIVE:
            self._count_down(Event.FAULT_REACTION_COMPLETED)
        else:
            row = command_transition(self.state, cw, previous)
            if row is not None and self._allowed(row):
                self._enter(row)
                if row.trigger is Command.SWITCH_ON_ENABLE_OPERATION and self.state is State.SWITCHED_ON:
                    self._enter(command_transition(self.state, cw, cw))  # 3 + 4
            elif self.state is State.QUICK_STOP_ACTIVE and self._quick_stop_ends():
                self._count_down(Event.QUICK_STOP_COMPLETED)

    def _allowed(self, row: Transition) -> bool:
        if row.number == 16:
            return not self._quick_stop_ends()
        return not (row.number == 15 and self._fault_latched)

    def _quick_stop_ends(self) -> bool:
        return 0 <= self._od[Index.QUICK_STOP_OPTION_CODE] <= 4

    def _count_down(self, event: Event) -> None:
        if self._countdown <= 0:
            self._enter(event_transition(self.state, event))
        else:
            self._countdown -= 1

    def _enter(self, row: Transition) -> None:
        self.state = row.target
        self.history.append(row.number)
        if row.target is State.QUICK_STOP_ACTIVE:
            self._countdown = self.quick_stop_cycles
        elif row.target is State.FAULT_REACTION_ACTIVE:
            self._countdown = self.fault_reaction_cycles
        elif row.number == 15:
            self._od[Index.ERROR_CODE] = 0
        if row.number in self._armed:
            self.inject_fault(*self._armed.pop(row.number))

    def _apply_torque(self) -> None:
        target, limit = self._od[Index.TARGET_TORQUE], self._od[Index.MAX_TORQUE]
        enabled = (self.state is State.OPERATION_ENABLED
                   and self._od[Index.MODES_OF_OPERATION_DISPLAY] == CST)
        self.applied_torque = max(-limit, min(limit, target)) if enabled else 0
        self._limited = enabled and self.applied_torque != target

    def _refresh_inputs(self) -> None:
        self._od[Index.STATUSWORD] = self.statusword
        self._od[Index.POSITION_ACTUAL_VALUE] = wrap_int32(self.motor_counts)
        self._od[Index.TORQUE_ACTUAL_VALUE] = self.applied_torque

    @property
    def statusword(self) -> int:
        """The statusword (0x6041) of the current state and flags."""
        base = state_statusword(self.state)
        if self.warning:
            base |= StatusBit.WARNING
        if self.state is State.OPERATION_ENABLED:
            base |= StatusBit.INTERNAL_LIMIT_ACTIVE if self._limited else StatusBit.TARGET_REACHED
        return int(base | StatusBit.REMOTE)

    @property
    def mode_display(self) -> int:
        """Modes of operation display (0x6061)."""
        return self._od[Index.MODES_OF_OPERATION_DISPLAY]

    @property
    def error_code(self) -> int:
        """Error code (0x603F) of the last fault, 0 after a fault reset."""
        return self._od[Index.ERROR_CODE]

    # ---- faults
    def inject_fault(self, error_code: int = 0x5530, latched: bool = False) -> None:
        """A fault occurs (transition 13, then 14 after the fault reaction).

        Parameters
        ----------
        error_code : int
            Reported in 0x603F (CiA 402 / CiA 301 error code).
        latched : bool
            True: a fault reset does nothing until :meth:`clear_fault` (the cause persists).
        """
        self._od[Index.ERROR_CODE] = error_code
        self._fault_latched = latched
        row = event_transition(self.state, Event.FAULT)
        if row is not None:
            self._enter(row)
        self._refresh_inputs()

    def fault_when(self, transition: int, error_code: int = 0x2310, latched: bool = False) -> None:
        """Arm a fault that occurs right after the drive next makes ``transition`` (e.g. 4: on enable).

        Parameters
        ----------
        transition : int
            Transition number (0–16).
        error_code, latched
            See :meth:`inject_fault`.
        """
        self._armed[transition] = (error_code, latched)

    def clear_fault(self) -> None:
        """The cause of a latched fault is gone: the next fault reset succeeds."""
        self._fault_latched = False

    # ---- SDO
    def sdo_read(self, index: int, subindex: int = 0) -> bytes:
        """SDO upload of one object (expedited, little-endian).

        Parameters
        ----------
        index, subindex : int

        Returns
        -------
        bytes

        Raises
        ------
        SdoAbortError
            0x06020000 for an unknown object, 0x06090011 for an unknown sub-index.
        """
        pdo = self._pdo_value(index, subindex)
        if pdo is not None:
            return pdo
        if index == Index.POSITION_ENCODER_RESOLUTION:
            return _encoder_resolution(self.counts_per_rev, subindex)
        if index not in _SIM_OBJECTS:
            raise SdoAbortError(index, subindex, 0x06020000)
        if subindex != 0:
            raise SdoAbortError(index, subindex, 0x06090011)
        return struct.pack("<" + _SIM_OBJECTS[index][0], self._od[index])

    def _pdo_value(self, index: int, subindex: int) -> bytes | None:
        p = self._pdo
        tables = {Index.RXPDO_MAPPING: (p.rx_count, p.rx_entries, "I"),
                  Index.TXPDO_MAPPING: (p.tx_count, p.tx_entries, "I"),
                  Index.RXPDO_ASSIGN: (p.rx_assign_count, p.rx_assigned, "H"),
                  Index.TXPDO_ASSIGN: (p.tx_assign_count, p.tx_assigned, "H")}
        if index not in tables:
            return None
        count, values, fmt = tables[index]
        if subindex == 0:
            return struct.pack("<B", count)
        if subindex > len(values):
            raise SdoAbortError(index, subindex, 0x06090011)
        return struct.pack("<" + fmt, values[subindex - 1])

    def sdo_write(self, index: int, subindex: int, data: bytes) -> None:
        """SDO download of one object.

        Parameters
        ----------
        index, subindex : int
        data : bytes
            Little-endian value of the object's exact size.

        Raises
        ------
        SdoAbortError
            With the CiA 301 code: unknown object, read-only, wrong length, an entry written while
            sub 0 is not 0, an object that cannot be mapped, a mapping too long, a mapping object
            other than 0x1600/0x1A00 assigned, an unsupported mode.
        """
        if index in (Index.RXPDO_MAPPING, Index.TXPDO_MAPPING):
            self._write_mapping(index, subindex, data)
        elif index in (Index.RXPDO_ASSIGN, Index.TXPDO_ASSIGN):
            self._write_assign(index, subindex, data)
        else:
            self._write_object(index, subindex, data)

    def _write_object(self, index: int, subindex: int, data: bytes) -> None:
        if index not in _SIM_OBJECTS:
            raise SdoAbortError(index, subindex, 0x06020000)
        fmt, writable, _, _ = _SIM_OBJECTS[index]
        if subindex != 0:
            raise SdoAbortError(index, subindex, 0x06090011)
        if not writable:
            raise SdoAbortError(index, subindex, 0x06010002)
        value = _unpack_exact(index, subindex, fmt, data)
        if index == Index.MODES_OF_OPERATION and value not in self._modes:
            raise SdoAbortError(index, subindex, 0x06090030)
        self._od[index] = value
        if index == Index.MODES_OF_OPERATION:
            self._update_mode()
            self._refresh_inputs()

    def _write_mapping(self, index: int, subindex: int, data: bytes) -> None:
        rx = index == Index.RXPDO_MAPPING
        p = self._pdo
        entries = p.rx_entries if rx else p.tx_entries
        if subindex == 0:
            count = _unpack_exact(index, 0, "B", data)
            self._check_mapping(index, entries, count, rx)
            if rx:
                p.rx_count = count
            else:
                p.tx_count = count
        else:
            if (p.rx_count if rx else p.tx_count) != 0:
                raise SdoAbortError(index, subindex, 0x08000022)
            if subindex > _SIM_MAX_ENTRIES:
                raise SdoAbortError(index, subindex, 0x06090011)
            value = _unpack_exact(index, subindex, "I", data)
            entries.extend([0] * (subindex - len(entries)))
            entries[subindex - 1] = value
        self._rebuild_mapping()

    def _check_mapping(self, index: int, entries: list[int], count: int, rx: bool) -> None:
        if count > len(entries) or count > _SIM_MAX_ENTRIES:
            raise SdoAbortError(index, 0, 0x06040042)
        for value in entries[:count]:
            obj = value >> 16
            spec = _SIM_OBJECTS.get(obj)
            mappable = spec is not None and spec[2 if rx else 3]
            if not mappable or value & 0xFF != 8 * struct.calcsize(spec[0]) or (value >> 8) & 0xFF:
                raise SdoAbortError(index, 0, 0x06040041)

    def _write_assign(self, index: int, subindex: int, data: bytes) -> None:
        rx = index == Index.RXPDO_ASSIGN
        p = self._pdo
        if subindex == 0:
            count = _unpack_exact(index, 0, "B", data)
            if count > 1:
                raise SdoAbortError(index, 0, 0x06090030)
            if rx:
                p.rx_assign_count = count
            else:
                p.tx_assign_count = count
        else:
            if (p.rx_assign_count if rx else p.tx_assign_count) != 0:
                raise SdoAbortError(index, subindex, 0x08000022)
            if subindex != 1:
                raise SdoAbortError(index, subindex, 0x06090011)
            value = _unpack_exact(index, subindex, "H", data)
            if value != (Index.RXPDO_MAPPING if rx else Index.TXPDO_MAPPING):
                raise SdoAbortError(index, subindex, 0x06090030)
        self._rebuild_mapping()


def _encoder_resolution(counts_per_rev: int, subindex: int) -> bytes:
    """Object 0x608F: sub 1 encoder increments, sub 2 motor revolutions."""
    if subindex == 0:
        return struct.pack("<B", 2)
    if subindex in (1, 2):
        return struct.pack("<I", counts_per_rev if subindex == 1 else 1)
    raise SdoAbortError(Index.POSITION_ENCODER_RESOLUTION, subindex, 0x06090011)


def _unpack_exact(index: int, subindex: int, fmt: str, data: bytes) -> int:
    if len(data) != struct.calcsize("<" + fmt):
        raise SdoAbortError(index, subindex, 0x06070010)
    return struct.unpack("<" + fmt, data)[0]


def _entry_of(value: int) -> PdoEntry:
    index = value >> 16
    return PdoEntry(index, (value >> 8) & 0xFF, _SIM_OBJECTS[index][0], Index(index).name.lower())
