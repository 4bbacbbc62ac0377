"""CiA 402: the state machine against the standard's tables, statusword, controlword, PDO, units."""

from __future__ import annotations

import struct

import pytest

from pkmctl.hardware.cia402 import (
    CONTROLWORDS,
    CSP,
    CST,
    INT16_MAX,
    INT32_MAX,
    INT32_MIN,
    STATE_PATTERNS,
    TRANSITIONS,
    Command,
    Event,
    Index,
    PositionUnwrapper,
    SdoAbortError,
    State,
    decode_state,
    decode_statusword,
    permille_of,
    permille_to_torque,
    torque_to_permille,
    wrap_int32,
)
from pkmctl.hardware.drive import SimulatedDrive
from pkmctl.hardware.interface import DriveConfig, HardwareError
from pkmctl.hardware.pdo import DEFAULT_RX, ERROR_CODE, PdoEntry, PdoMapping
from pkmctl.hardware.sequencer import next_controlword

S = State
NRTSO, SOD, RTSO, SO, OE, QSA, FRA, F = (S.NOT_READY_TO_SWITCH_ON, S.SWITCH_ON_DISABLED, S.READY_TO_SWITCH_ON,
                                         S.SWITCHED_ON, S.OPERATION_ENABLED, S.QUICK_STOP_ACTIVE,
                                         S.FAULT_REACTION_ACTIVE, S.FAULT)


# ----------------------------------------------------------------------------------------- helpers


def cycle(drive: SimulatedDrive, cw: int, torque: int = 0, mode: int = CST) -> dict[int, int]:
    """One process-data cycle with the drive; its TxPDO as {index: value}."""
    rx = drive.mapping.pack_rx({Index.CONTROLWORD: cw, Index.TARGET_TORQUE: torque,
                                Index.MODES_OF_OPERATION: mode})
    return drive.mapping.unpack_tx(drive.exchange(rx))


def steer(drive: SimulatedDrive, target: State, cycles: int = 40, torque: int = 0,
          mode: int = CST) -> list[int]:
    """Drive toward ``target`` with next_controlword; the controlwords sent until it got there."""
    sent: list[int] = []
    cw = 0
    for _ in range(cycles):
        cw = next_controlword(drive.state, target, cw)
        sent.append(cw)
        cycle(drive, cw, torque, mode)
        if drive.state is target:
            return sent
    raise AssertionError(f"{drive.state.label} after {cycles} cycles, wanted {target.label}")


def drive_in(state: State, **kwargs) -> SimulatedDrive:
    """A simulated drive brought into ``state`` through the state machine itself."""
    if state is NRTSO:
        return SimulatedDrive(init_cycles=10**6, **kwargs)
    if state is FRA:
        d = SimulatedDrive(init_cycles=0, fault_reaction_cycles=10**6, **kwargs)
        d.inject_fault()
        return d
    d = SimulatedDrive(init_cycles=0, **kwargs)
    cycle(d, 0)
    if state is F:
        d.inject_fault()
        for _ in range(10):
            cycle(d, 0)
    elif state is QSA:
        steer(d, OE)
        cycle(d, CONTROLWORDS[Command.QUICK_STOP])
    elif state is not SOD:
        steer(d, state)
    assert d.state is state
    return d


# ------------------------------------------------------------------------------------------- table

# The standard's transitions, written out independently of the module's table.
STANDARD = {
    (0, None, Event.POWER_ON, NRTSO),
    (1, NRTSO, Event.INITIALISED, SOD),
    (2, SOD, Command.SHUTDOWN, RTSO),
    (3, RTSO, Command.SWITCH_ON, SO),
    (3, RTSO, Command.SWITCH_ON_ENABLE_OPERATION, SO),
    (4, SO, Command.ENABLE_OPERATION, OE),
    (5, OE, Command.DISABLE_OPERATION, SO),
    (6, SO, Command.SHUTDOWN, RTSO),
    (7, RTSO, Command.QUICK_STOP, SOD),
    (7, RTSO, Command.DISABLE_VOLTAGE, SOD),
    (8, OE, Command.SHUTDOWN, RTSO),
    (9, OE, Command.DISABLE_VOLTAGE, SOD),
    (10, SO, Command.DISABLE_VOLTAGE, SOD),
    (10, SO, Command.QUICK_STOP, SOD),
    (11, OE, Command.QUICK_STOP, QSA),
    (12, QSA, Event.QUICK_STOP_COMPLETED, SOD),
    (12, QSA, Command.DISABLE_VOLTAGE, SOD),
    *((13, s, Event.FAULT, FRA) for s in (NRTSO, SOD, RTSO, SO, OE, QSA)),
    (14, FRA, Event.FAULT_REACTION_COMPLETED, F),
    (15, F, Command.FAULT_RESET, SOD),
    (16, QSA, Command.ENABLE_OPERATION, OE),
}


def test_table_is_the_standards():
    rows = {(t.number, t.source, t.trigger, t.target) for t in TRANSITIONS}
    assert rows == STANDARD
    assert len(rows) == len(TRANSITIONS)
    assert {t.number for t in TRANSITIONS} == set(range(17))


COMMAND_ROWS = [t for t in TRANSITIONS if isinstance(t.trigger, Command)]


@pytest.mark.parametrize("row", COMMAND_ROWS, ids=lambda t: f"{t.number}-{t.trigger.name}")
def test_every_command_transition(row):
    option = 5 if row.number == 16 else 2
    d = drive_in(row.source, quick_stop_option_code=option)
    cycle(d, CONTROLWORDS[row.trigger])
    if row.trigger is Command.SWITCH_ON_ENABLE_OPERATION:
        assert d.state is OE and d.history[-2:] == [3, 4]  # 3 + 4
    else:
        assert d.state is row.target
        assert d.history[-1] == row.number


def test_event_transitions_0_1_12_14():
    d = SimulatedDrive(init_cycles=2)
    assert d.state is NRTSO and d.history == [0]
    cycle(d, 0x06)  # commands are not accepted while initialising
    cycle(d, 0x06)
    assert d.state is NRTSO
    cycle(d, 0)
    assert d.state is SOD and d.history == [0, 1]
    steer(d, OE)
    cycle(d, CONTROLWORDS[Command.QUICK_STOP])
    assert d.state is QSA
    for _ in range(d.quick_stop_cycles):
        cycle(d, CONTROLWORDS[Command.QUICK_STOP])
        assert d.state is QSA
    cycle(d, CONTROLWORDS[Command.QUICK_STOP])
    assert d.state is SOD and d.history[-1] == 12
    d.inject_fault()
    assert d.state is FRA
    for _ in range(d.fault_reaction_cycles):
        cycle(d, 0x80)  # no command is accepted in fault reaction active
        assert d.state is FRA
    cycle(d, 0x80)
    assert d.state is F and d.history[-2:] == [13, 14]


@pytest.mark.parametrize("state", [NRTSO, SOD, RTSO, SO, OE, QSA])
def test_transition_13_from_every_state(state):
    d = drive_in(state)
    d.inject_fault(0x7500)
    assert d.state is FRA and d.history[-1] == 13 and d.error_code == 0x7500


def test_fault_reset_is_a_rising_edge_and_a_latched_fault_stays():
    d = drive_in(F)
    cycle(d, 0x80)
    assert d.state is SOD and d.history[-1] == 15 and d.error_code == 0
    d = drive_in(F)
    cycle(d, 0x80)
    assert d.state is SOD
    d.inject_fault(latched=True)
    for _ in range(5):
        cycle(d, 0x80)  # bit 7 held high: no edge
    assert d.state is F
    cycle(d, 0x00)
    cycle(d, 0x80)
    assert d.state is F  # the cause persists
    d.clear_fault()
    cycle(d, 0x00)
    cycle(d, 0x80)
    assert d.state is SOD


def test_quick_stop_option_codes():
    d = drive_in(QSA, quick_stop_option_code=2)
    cycle(d, 0x0F)  # enable operation does not return for codes 0-4
    assert d.state is QSA
    d = drive_in(QSA, quick_stop_option_code=6)
    for _ in range(10):
        cycle(d, 0x02)
    assert d.state is QSA  # codes 5-8 stay in quick stop active
    cycle(d, 0x0F)
    assert d.state is OE and d.history[-1] == 16


def oracle(state: State, cw: int, previous: int, option: int) -> State:
    """The next state by the standard's command table (bits 7, 3, 2, 1, 0), written independently."""
    fr, eo, qs, ev, so = (cw >> 7) & 1, (cw >> 3) & 1, (cw >> 2) & 1, (cw >> 1) & 1, cw & 1
    if state is F:
        return SOD if fr and not previous & 0x80 else F
    if fr or state in (NRTSO, FRA):
        return state
    dv, quick = not ev, ev and not qs
    shutdown = ev and qs and not so
    switch_on = ev and qs and so and not eo
    enable = ev and qs and so and eo
    if state is SOD:
        return RTSO if shutdown else SOD
    if state is RTSO:
        return SOD if dv or quick else SO if switch_on else OE if enable else RTSO
    if state is SO:
        return SOD if dv or quick else RTSO if shutdown else OE if enable else SO
    if state is OE:
        return SOD if dv else QSA if quick else RTSO if shutdown else SO if switch_on else OE
    return SOD if dv else OE if enable and option >= 5 else QSA  # quick stop active


def raise_bit7(d: SimulatedDrive) -> None:
    """One cycle with bit 7 set that leaves the drive in its state (so the next cycle has no edge)."""
    state = d.state
    if state is F:
        d.inject_fault(latched=True)  # the reset edge of this cycle is refused
        cycle(d, 0x80)
        d.clear_fault()
    else:
        hold = {SOD: 0x00, RTSO: 0x06, SO: 0x07, OE: 0x0F, QSA: 0x02}.get(state, 0x00)
        cycle(d, 0x80 | hold)
    assert d.state is state


@pytest.mark.parametrize("state", list(State))
def test_every_controlword_in_every_state(state):
    """All 256 low bytes (bits 8-15 clear and set), with and without a bit-7 edge: only the table moves."""
    option = 5  # quick stop active stays, so that a command that does nothing is visible
    for cw_low in range(256):
        for high in (0x0000, 0xFF00):
            for previous in (0x00, 0x80):
                d = drive_in(state, quick_stop_option_code=option)
                if previous:
                    raise_bit7(d)
                cycle(d, cw_low | high)
                want = oracle(state, cw_low, previous, option)
                assert d.state is want, (state, hex(cw_low | high), hex(previous))


# -------------------------------------------------------------------------------------- statusword


def state_by_bits(sw: int) -> State | None:
    """The standard's statusword table (bits 6, 5, 3, 2, 1, 0), written independently."""
    b = [(sw >> k) & 1 for k in range(7)]
    low, sod, qs, fault = (b[0], b[1], b[2]), b[6], b[5], b[3]
    if not fault:
        if low == (0, 0, 0):
            return SOD if sod else NRTSO
        if sod:
            return None
        table = {(1, 0, 0): RTSO, (1, 1, 0): SO, (1, 1, 1): OE}
        if qs:
            return table.get(low)
        return QSA if low == (1, 1, 1) else None
    if sod:
        return None
    return {(1, 1, 1): FRA, (0, 0, 0): F}.get(low)


def test_decode_every_statusword():
    for sw in range(2**16):
        assert decode_state(sw) is state_by_bits(sw), hex(sw)


@pytest.mark.parametrize("state,mask,value", STATE_PATTERNS, ids=lambda x: getattr(x, "name", hex(x)))
def test_decode_with_irrelevant_bits_set(state, mask, value):
    assert decode_state(value) is state
    assert decode_state(value | (~mask & 0xFFFF)) is state
    assert decode_state(value | 0xFF90) is state  # bits 4, 7, 8-15


def test_statusword_flags():
    s = decode_statusword(0x0027 | 0x0010 | 0x0080 | 0x0200 | 0x0400 | 0x0800)
    assert (s.state, s.voltage_enabled, s.warning, s.remote, s.target_reached, s.internal_limit_active) == \
        (OE, True, True, True, True, True)
    s = decode_statusword(0x0040)
    assert s.state is SOD and not (s.voltage_enabled or s.warning or s.remote or s.target_reached
                                   or s.internal_limit_active)
    assert decode_statusword(0x0001).state is None


def test_simulated_statusword_decodes_to_its_state():
    for state in State:
        d = drive_in(state)
        d.warning = True
        status = decode_statusword(d.statusword)
        assert status.state is state and status.warning and status.remote


# ------------------------------------------------------------------------------------- controlword


@pytest.mark.parametrize("start,to_enabled,back", [
    (SOD, [0x06, 0x07, 0x0F], [0x00]),
    (RTSO, [0x07, 0x0F], [0x00]),
    (SO, [0x0F], [0x00]),
    (OE, [0x0F], [0x00]),
    (QSA, [0x00, 0x06, 0x07, 0x0F], [0x00]),
    (F, [0x80, 0x06, 0x07, 0x0F], [0x00]),
])
def test_controlword_sequences(start, to_enabled, back):
    d = drive_in(start)
    assert steer(d, OE) == to_enabled
    assert steer(d, SOD) == back
    assert d.state is SOD


def test_controlword_waits_and_edges():
    assert next_controlword(None, OE) == 0x00
    assert next_controlword(NRTSO, OE) == 0x00
    assert next_controlword(FRA, OE, previous=0x80) == 0x00
    assert next_controlword(F, OE, previous=0x00) == 0x80
    assert next_controlword(F, OE, previous=0x80) == 0x00  # bit 7 low first, for a rising edge
    assert next_controlword(OE, RTSO) == 0x06 and next_controlword(OE, SO) == 0x07
    assert next_controlword(RTSO, SOD) == 0x00
    with pytest.raises(ValueError):
        next_controlword(SOD, F)


def test_fault_reaction_then_reset_to_enabled():
    d = drive_in(OE)
    d.inject_fault()
    sent = steer(d, OE)
    assert sent[:d.fault_reaction_cycles + 1] == [0x00] * (d.fault_reaction_cycles + 1)
    assert sent[-4:] == [0x80, 0x06, 0x07, 0x0F]
    assert sent == [0x00] * (d.fault_reaction_cycles + 1) + [0x80, 0x06, 0x07, 0x0F]
    assert d.history[-6:] == [13, 14, 15, 2, 3, 4]


# -------------------------------------------------------------------------------- torque and units

PAR2 = DriveConfig()  # 21:1, 2.5 N·m rated


def test_permille_conversion():
    assert torque_to_permille(52.5, PAR2) == 1000  # 52.5 / 21 = 2.5 N·m = rated
    assert torque_to_permille(-52.5, PAR2) == -1000
    assert torque_to_permille(0.02, PAR2) == 0  # 0.38 ‰ rounds to 0
    reverse = DriveConfig(gear_ratio=10.0, rated_torque=1.0, direction=-1)
    assert torque_to_permille(1.0, reverse) == -100
    assert torque_to_permille(-2.344, reverse) == 234
    assert torque_to_permille(-2.346, reverse) == 235
    assert permille_of(1.0, reverse) == pytest.approx(-100.0)
    assert permille_to_torque(-100, reverse) == pytest.approx(1.0)
    assert permille_to_torque(1000, PAR2) == pytest.approx(52.5)


def test_permille_saturation():
    assert torque_to_permille(500.0, PAR2) == 9524  # the paper's 500 N·m limit
    assert torque_to_permille(500.0, PAR2, max_permille=3000) == 3000
    assert torque_to_permille(-500.0, PAR2, max_permille=3000) == -3000
    assert torque_to_permille(1e9, PAR2, max_permille=10**6) == INT16_MAX  # int16 whatever the max
    assert torque_to_permille(-1e9, PAR2) == -INT16_MAX
    reverse = DriveConfig(gear_ratio=10.0, rated_torque=1.0, direction=-1)
    assert torque_to_permille(100.0, reverse, max_permille=500) == -500
    with pytest.raises(ValueError):
        torque_to_permille(float("nan"), PAR2)
    with pytest.raises(ValueError):
        torque_to_permille(1.0, PAR2, max_permille=-1)


def test_permille_round_trip():
    for drive in (PAR2, DriveConfig(gear_ratio=7.5, rated_torque=0.64, direction=-1)):
        for p in range(-INT16_MAX, INT16_MAX + 1, 97):
            assert torque_to_permille(permille_to_torque(p, drive), drive) == p


# ---------------------------------------------------------------------------------------- position


def test_wrap_int32():
    assert wrap_int32(2**31) == INT32_MIN
    assert wrap_int32(-(2**31) - 1) == INT32_MAX
    assert wrap_int32(5) == 5 and wrap_int32(-5) == -5
    assert wrap_int32(3 * 2**32 + 7) == 7


def test_unwrap_across_the_int32_limits():
    u = PositionUnwrapper()
    assert u.update(INT32_MAX - 1) == INT32_MAX - 1  # the first sample sets the count
    assert u.update(INT32_MIN + 1) == INT32_MAX + 2  # +3 counts across +2^31
    assert u.update(INT32_MAX) == INT32_MAX  # and back
    d = PositionUnwrapper()
    d.update(INT32_MIN + 2)
    assert d.update(INT32_MAX - 1) == INT32_MIN - 2  # -4 counts across -2^31


def test_unwrap_many_turns():
    u = PositionUnwrapper()
    true = INT32_MAX - 100
    u.update(wrap_int32(true))
    for _ in range(20):  # 20 × 2^30 counts: five wraps of the int32
        true += 2**30 - 1
        assert u.update(wrap_int32(true)) == true
    for _ in range(45):
        true -= 2**30 + 3
        assert u.update(wrap_int32(true)) == true
    u.reset()
    assert u.update(7) == 7


# --------------------------------------------------------------------------------------------- PDO


def test_default_mapping_values_and_sizes():
    m = PdoMapping()
    assert m.mapping_values() == ((0x60400010, 0x60710010, 0x60600008),
                                  (0x60410010, 0x60640020, 0x60770010, 0x60610008))
    assert (m.rx_size, m.tx_size) == (5, 9)
    assert ERROR_CODE.mapping_value == 0x603F0010
    assert m.rx_slot(Index.TARGET_TORQUE) == 1 and m.tx_slot(Index.ERROR_CODE) is None


def test_pack_unpack_round_trips():
    m = PdoMapping()
    rx = {Index.CONTROLWORD: 0x000F, Index.TARGET_TORQUE: -2, Index.MODES_OF_OPERATION: 10}
    assert m.pack_rx(rx) == b"\x0f\x00\xfe\xff\x0a"
    assert m.unpack_rx(m.pack_rx(rx)) == rx
    for extreme in ((0xFFFF, 2**31 - 1, 2**15 - 1, 127), (0, -(2**31), -(2**15), -128)):
        tx = dict(zip((Index.STATUSWORD, Index.POSITION_ACTUAL_VALUE, Index.TORQUE_ACTUAL_VALUE,
                       Index.MODES_OF_OPERATION_DISPLAY), extreme, strict=True))
        data = m.pack_tx(tx)
        assert len(data) == 9 and m.unpack_tx(data) == tx
    assert m.pack_tx({Index.STATUSWORD: 0x0237, Index.POSITION_ACTUAL_VALUE: -1}) == \
        b"\x37\x02\xff\xff\xff\xff\x00\x00\x00"
    custom = PdoMapping(rx=(*DEFAULT_RX, PdoEntry(Index.MAX_TORQUE, 0, "H")), tx=(ERROR_CODE,))
    assert custom.rx_size == 7 and custom.tx_size == 2
    assert custom.unpack_rx(custom.pack_rx({Index.MAX_TORQUE: 65535}))[Index.MAX_TORQUE] == 65535


def test_sdo_write_sequence():
    writes = PdoMapping().sdo_writes()
    assert writes[:7] == [
        (0x1C12, 0, b"\x00"), (0x1600, 0, b"\x00"),
        (0x1600, 1, struct.pack("<I", 0x60400010)), (0x1600, 2, struct.pack("<I", 0x60710010)),
        (0x1600, 3, struct.pack("<I", 0x60600008)), (0x1600, 0, b"\x03"), (0x1C12, 1, b"\x00\x16")]
    assert writes[7] == (0x1C12, 0, b"\x01")
    assert writes[8:10] == [(0x1C13, 0, b"\x00"), (0x1A00, 0, b"\x00")]
    assert writes[-3:] == [(0x1A00, 0, b"\x04"), (0x1C13, 1, b"\x00\x1a"), (0x1C13, 0, b"\x01")]


def test_mapping_validation():
    with pytest.raises(ValueError):
        PdoEntry(0x6040, 0, "f")
    with pytest.raises(ValueError):
        PdoMapping(rx=(DEFAULT_RX[0], DEFAULT_RX[0]))
    with pytest.raises(ValueError):
        PdoMapping(rx_pdo=0x1A00)


def test_simulated_drive_takes_its_mapping_by_sdo():
    d = SimulatedDrive()
    new = PdoMapping(tx=(*PdoMapping().tx, ERROR_CODE))
    for index, sub, data in new.sdo_writes():
        d.sdo_write(index, sub, data)
    assert d.mapping.mapping_values() == new.mapping_values()
    assert d.sdo_read(0x1A00, 0) == b"\x05" and d.sdo_read(0x1A00, 5) == struct.pack("<I", 0x603F0010)
    assert d.sdo_read(0x1C13, 1) == b"\x00\x1a"
    d.inject_fault(0x3210)
    tx = d.mapping.unpack_tx(d.exchange(new.pack_rx({})))
    assert tx[Index.ERROR_CODE] == 0x3210 and decode_state(tx[Index.STATUSWORD]) in (FRA, F)


@pytest.mark.parametrize("index,sub,data,code", [
    (0x1600, 1, struct.pack("<I", 0x60400010), 0x08000022),  # entry written while sub 0 != 0
    (0x6041, 0, b"\x00\x00", 0x06010002),  # read only
    (0x6099, 0, b"\x00", 0x06020000),  # no such object
    (0x6060, 0, b"\x0a\x00", 0x06070010),  # wrong length
    (0x6060, 0, b"\x01", 0x06090030),  # profile position: not supported
    (0x1C12, 1, b"\x01\x16", 0x08000022),  # assignment changed while sub 0 != 0
])
def test_simulated_drive_sdo_aborts(index, sub, data, code):
    with pytest.raises(SdoAbortError) as info:
        SimulatedDrive().sdo_write(index, sub, data)
    assert info.value.abort_code == code and f"0x{code:08X}" in str(info.value)
    assert isinstance(info.value, HardwareError)


def test_simulated_drive_refuses_unmappable_objects():
    d = SimulatedDrive()
    d.sdo_write(0x1600, 0, b"\x00")
    d.sdo_write(0x1600, 1, struct.pack("<I", 0x60760020))  # motor rated torque: not mappable
    with pytest.raises(SdoAbortError) as info:
        d.sdo_write(0x1600, 0, b"\x01")
    assert info.value.abort_code == 0x06040041
    with pytest.raises(SdoAbortError) as info:
        d.sdo_read(0x6076, 3)
    assert info.value.abort_code == 0x06090011
    assert d.sdo_read(0x6076, 0) == struct.pack("<I", 2500)
    assert d.sdo_read(0x608F, 1) == struct.pack("<I", 8192)


# ----------------------------------------------------------------------------- torque in the drive


def test_torque_only_in_operation_enabled_with_cst():
    d = drive_in(SO)
    assert cycle(d, 0x07, torque=300)[Index.TORQUE_ACTUAL_VALUE] == 0
    steer(d, OE, torque=300)
    assert d.applied_torque == 300
    tx = cycle(d, 0x0F, torque=-400)
    assert tx[Index.TORQUE_ACTUAL_VALUE] == -400 and decode_statusword(tx[Index.STATUSWORD]).target_reached
    tx = cycle(d, 0x0F, torque=250, mode=CSP)
    assert d.mode_display == CSP and tx[Index.TORQUE_ACTUAL_VALUE] == 0  # not in CST: no torque
    cycle(d, 0x02, torque=250)
    assert d.state is QSA and d.applied_torque == 0


def test_torque_saturates_at_max_torque_with_internal_limit():
    d = drive_in(OE, max_torque_permille=1500)
    tx = cycle(d, 0x0F, torque=-3000)
    status = decode_statusword(tx[Index.STATUSWORD])
    assert tx[Index.TORQUE_ACTUAL_VALUE] == -1500
    assert status.internal_limit_active and not status.target_reached


def test_position_reported_as_wrapping_int32():
    d = drive_in(OE)
    for counts in (INT32_MAX, INT32_MAX + 1, -(2**31) - 10, 5 * 2**32 + 3):
        d.motor_counts = counts
        assert cycle(d, 0x0F)[Index.POSITION_ACTUAL_VALUE] == wrap_int32(counts)


def test_armed_fault_fires_on_its_transition():
    d = drive_in(SO)
    d.fault_when(4, error_code=0x2220)
    cycle(d, 0x0F)
    assert d.state is FRA and d.error_code == 0x2220 and d.history[-2:] == [4, 13]


def test_modes_the_drive_lacks_are_refused():
    d = SimulatedDrive(modes=(CSP,))
    with pytest.raises(SdoAbortError):
        d.sdo_write(0x6060, 0, struct.pack("<b", CST))
    cycle(d, 0, mode=CST)
    assert d.mode_display == 0
