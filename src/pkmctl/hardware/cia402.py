"""CiA 402 drive profile: objects, the drive state machine, error codes and units (no I/O).

The drive profile is CiA 402-2, adopted as IEC 61800-7-201 (profile type 1) and, for EtherCAT, as
ETG.6010. This module implements, as plain code:

* the **power drive system state machine** a drive implements: the eight states, decoded from the
  statusword (object 0x6041, bits 0, 1, 2, 3, 5, 6 with the masks 0x4F or 0x6F the standard gives
  per state), the controlword (object 0x6040) commands and the transition table 0–16 as data
  (:data:`TRANSITIONS`); the master's side, the sequence that steers a drive through it, is
  :mod:`pkmctl.hardware.sequencer`;
* the **modes of operation** (object 0x6060, displayed in 0x6061): cyclic synchronous position,
  velocity and torque (8, 9, 10);
* the **units**: target torque 0x6071 and torque actual value 0x6077 in per-mille of the motor rated
  torque 0x6076 (mN·m, motor side), position actual value 0x6064 as a wrapping int32;
* the error codes (0x603F) and the SDO abort codes (CiA 301) this package meets.

The PDO mapping is :mod:`pkmctl.hardware.pdo`; the simulated drives are :mod:`pkmctl.hardware.drive`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum, IntEnum, IntFlag

from pkmctl.hardware.interface import DriveConfig, HardwareError

__all__ = [
    "COMMAND_PATTERNS", "COMMUNICATION_FAULT", "CONTROLWORDS", "CSP", "CST", "CSV", "Command", "ControlBit",
    "DriveStateError", "ERROR_CODES", "Event", "INT16_MAX", "INT16_MIN", "INT32_MAX", "INT32_MIN", "Index",
    "Mode", "POWERED_STATES", "PositionUnwrapper", "SDO_ABORT_TEXT", "STATE_PATTERNS", "SdoAbortError",
    "State", "Status", "StatusBit", "TRANSITIONS", "Transition", "WATCHDOG_FAULT", "WORKSPACE_FAULT",
    "command_transition", "decode_state", "decode_statusword", "describe_error_code", "event_transition",
    "matching_commands", "permille_of", "permille_to_torque", "state_statusword", "torque_to_permille",
    "wrap_int32"
]

INT16_MIN, INT16_MAX = -(2**15), 2**15 - 1
INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1



class Index(IntEnum):
    """Object dictionary indices used here (CiA 301 communication area, CiA 402 profile area)."""

    RXPDO_MAPPING = 0x1600
    TXPDO_MAPPING = 0x1A00
    RXPDO_ASSIGN = 0x1C12
    TXPDO_ASSIGN = 0x1C13
    ERROR_CODE = 0x603F
    CONTROLWORD = 0x6040
    STATUSWORD = 0x6041
    QUICK_STOP_OPTION_CODE = 0x605A
    DISABLE_OPERATION_OPTION_CODE = 0x605C
    MODES_OF_OPERATION = 0x6060
    MODES_OF_OPERATION_DISPLAY = 0x6061
    POSITION_ACTUAL_VALUE = 0x6064
    TARGET_TORQUE = 0x6071
    MAX_TORQUE = 0x6072
    MOTOR_RATED_TORQUE = 0x6076
    TORQUE_ACTUAL_VALUE = 0x6077
    POSITION_ENCODER_RESOLUTION = 0x608F


class Mode(IntEnum):
    """Modes of operation (object 0x6060) of the cyclic synchronous family."""

    NO_MODE = 0
    CYCLIC_SYNC_POSITION = 8
    CYCLIC_SYNC_VELOCITY = 9
    CYCLIC_SYNC_TORQUE = 10


CSP, CSV, CST = Mode.CYCLIC_SYNC_POSITION, Mode.CYCLIC_SYNC_VELOCITY, Mode.CYCLIC_SYNC_TORQUE


# --------------------------------------------------------------------------------------------------
# States and the statusword (0x6041)


class State(IntEnum):
    """The eight states of the CiA 402 power drive system state machine."""

    NOT_READY_TO_SWITCH_ON = 0
    SWITCH_ON_DISABLED = 1
    READY_TO_SWITCH_ON = 2
    SWITCHED_ON = 3
    OPERATION_ENABLED = 4
    QUICK_STOP_ACTIVE = 5
    FAULT_REACTION_ACTIVE = 6
    FAULT = 7

    @property
    def label(self) -> str:
        """The state's name as the standard writes it, e.g. ``"operation enabled"``."""
        return self.name.lower().replace("_", " ")


class StatusBit(IntFlag):
    """Statusword (0x6041) bits defined by CiA 402 for every mode."""

    READY_TO_SWITCH_ON = 1 << 0
    SWITCHED_ON = 1 << 1
    OPERATION_ENABLED = 1 << 2
    FAULT = 1 << 3
    VOLTAGE_ENABLED = 1 << 4
    QUICK_STOP = 1 << 5
    SWITCH_ON_DISABLED = 1 << 6
    WARNING = 1 << 7
    REMOTE = 1 << 9
    TARGET_REACHED = 1 << 10
    INTERNAL_LIMIT_ACTIVE = 1 << 11


#: (state, mask, value): the statusword of ``state`` satisfies ``statusword & mask == value``.
STATE_PATTERNS: tuple[tuple[State, int, int], ...] = (
    (State.NOT_READY_TO_SWITCH_ON, 0x4F, 0x00),
    (State.SWITCH_ON_DISABLED, 0x4F, 0x40),
    (State.READY_TO_SWITCH_ON, 0x6F, 0x21),
    (State.SWITCHED_ON, 0x6F, 0x23),
    (State.OPERATION_ENABLED, 0x6F, 0x27),
    (State.QUICK_STOP_ACTIVE, 0x6F, 0x07),
    (State.FAULT_REACTION_ACTIVE, 0x4F, 0x0F),
    (State.FAULT, 0x4F, 0x08),
)


def decode_state(statusword: int) -> State | None:
    """The drive state a statusword shows.

    Parameters
    ----------
    statusword : int
        Object 0x6041 (16 bits); only bits 0, 1, 2, 3, 5 and 6 are read.

    Returns
    -------
    State or None
        None when the bits match no state of the standard (not a valid statusword).
    """
    for state, mask, value in STATE_PATTERNS:
        if statusword & mask == value:
            return state
    return None


POWERED_STATES = frozenset({State.READY_TO_SWITCH_ON, State.SWITCHED_ON, State.OPERATION_ENABLED,
                            State.QUICK_STOP_ACTIVE})
"""The states in which a drive's power stage is on (statusword bit 4, *voltage enabled*)."""


def state_statusword(state: State) -> int:
    """The statusword a drive in ``state`` shows: the state's bits, and *voltage enabled* when powered.

    Parameters
    ----------
    state : State
        The drive's state.

    Returns
    -------
    int
        Object 0x6041 with every other bit (warning, remote, mode-specific) clear.
    """
    return int(_STATE_VALUE[state] | (StatusBit.VOLTAGE_ENABLED if state in POWERED_STATES else 0))


_STATE_VALUE = {state: value for state, _, value in STATE_PATTERNS}


@dataclass(frozen=True)
class Status:
    """A decoded statusword (0x6041).

    Attributes
    ----------
    state : State or None
        The drive state (None: no valid state pattern).
    voltage_enabled, warning, remote, target_reached, internal_limit_active : bool
        Bits 4, 7, 9, 10 and 11.
    """

    state: State | None
    voltage_enabled: bool
    warning: bool
    remote: bool
    target_reached: bool
    internal_limit_active: bool


def decode_statusword(statusword: int) -> Status:
    """Decode the state and the mode-independent flags of a statusword.

    Parameters
    ----------
    statusword : int
        Object 0x6041 (16 bits).

    Returns
    -------
    Status
    """
    return Status(
        state=decode_state(statusword),
        voltage_enabled=bool(statusword & StatusBit.VOLTAGE_ENABLED),
        warning=bool(statusword & StatusBit.WARNING),
        remote=bool(statusword & StatusBit.REMOTE),
        target_reached=bool(statusword & StatusBit.TARGET_REACHED),
        internal_limit_active=bool(statusword & StatusBit.INTERNAL_LIMIT_ACTIVE),
    )


# --------------------------------------------------------------------------------------------------
# Commands and the controlword (0x6040)


class ControlBit(IntFlag):
    """Controlword (0x6040) bits of the state machine."""

    SWITCH_ON = 1 << 0
    ENABLE_VOLTAGE = 1 << 1
    QUICK_STOP = 1 << 2  # active low: 0 commands a quick stop
    ENABLE_OPERATION = 1 << 3
    FAULT_RESET = 1 << 7
    HALT = 1 << 8


class Command(Enum):
    """Device control commands, encoded in controlword bits 7, 3, 2, 1, 0."""

    SHUTDOWN = "shutdown"
    SWITCH_ON = "switch on"
    SWITCH_ON_ENABLE_OPERATION = "switch on + enable operation"
    DISABLE_VOLTAGE = "disable voltage"
    QUICK_STOP = "quick stop"
    DISABLE_OPERATION = "disable operation"
    ENABLE_OPERATION = "enable operation"
    FAULT_RESET = "fault reset"


class Event(Enum):
    """Internal events that trigger the transitions no command triggers."""

    POWER_ON = "power on or reset"
    INITIALISED = "initialisation and self-test completed"
    QUICK_STOP_COMPLETED = "quick stop function completed"
    FAULT = "fault occurred"
    FAULT_REACTION_COMPLETED = "fault reaction completed"


#: Command → (mask, value) over bits 7, 3, 2, 1, 0 (``x`` bits are out of the mask). Fault reset is
#: the rising edge of bit 7, see :func:`matching_commands`.
COMMAND_PATTERNS: dict[Command, tuple[int, int]] = {
    Command.SHUTDOWN: (0x87, 0x06),  # 0 x 1 1 0
    Command.SWITCH_ON: (0x8F, 0x07),  # 0 0 1 1 1
    Command.SWITCH_ON_ENABLE_OPERATION: (0x8F, 0x0F),  # 0 1 1 1 1
    Command.DISABLE_VOLTAGE: (0x82, 0x00),  # 0 x x 0 x
    Command.QUICK_STOP: (0x86, 0x02),  # 0 x 0 1 x
    Command.DISABLE_OPERATION: (0x8F, 0x07),  # 0 0 1 1 1
    Command.ENABLE_OPERATION: (0x8F, 0x0F),  # 0 1 1 1 1
    Command.FAULT_RESET: (0x80, 0x80),  # rising edge of bit 7
}

#: The controlword this module sends for each command (bits 4–6 and 8–15 zero).
CONTROLWORDS: dict[Command, int] = {
    Command.SHUTDOWN: 0x06,
    Command.SWITCH_ON: 0x07,
    Command.SWITCH_ON_ENABLE_OPERATION: 0x0F,
    Command.DISABLE_VOLTAGE: 0x00,
    Command.QUICK_STOP: 0x02,
    Command.DISABLE_OPERATION: 0x07,
    Command.ENABLE_OPERATION: 0x0F,
    Command.FAULT_RESET: 0x80,
}


def matching_commands(controlword: int, previous: int = 0) -> frozenset[Command]:
    """The commands a controlword encodes (two commands can share a code, e.g. 0x07).

    Parameters
    ----------
    controlword : int
        Object 0x6040 (16 bits) received this cycle.
    previous : int
        The controlword of the previous cycle (fault reset is a 0 → 1 edge of bit 7).

    Returns
    -------
    frozenset of Command
    """
    found = set()
    for command, (mask, value) in COMMAND_PATTERNS.items():
        if command is Command.FAULT_RESET:
            if controlword & 0x80 and not previous & 0x80:
                found.add(command)
        elif controlword & mask == value:
            found.add(command)
    return frozenset(found)


# --------------------------------------------------------------------------------------------------
# The transition table


@dataclass(frozen=True)
class Transition:
    """One row of the state machine's transition table.

    Attributes
    ----------
    number : int
        The transition's number in the standard (0–16).
    source : State or None
        The state it leaves (None for transition 0, from power on).
    trigger : Command or Event
        The controlword command or internal event that fires it.
    target : State
        The state it enters.
    """

    number: int
    source: State | None
    trigger: Command | Event
    target: State


def _fault_rows() -> tuple[Transition, ...]:
    """Transition 13: a fault in any state but the two fault states."""
    return tuple(Transition(13, s, Event.FAULT, State.FAULT_REACTION_ACTIVE)
                 for s in State if s not in (State.FAULT_REACTION_ACTIVE, State.FAULT))


_S = State
_C = Command

#: Transitions 0–16. A transition fired by two commands has two rows; transition 3 by "switch on +
#: enable operation" is followed by transition 4 at once; transition 16 exists only for quick stop
#: option codes 5–8 (object 0x605A); transition 12 fires by itself, for option codes 0–4, when the
#: quick stop is completed.
TRANSITIONS: tuple[Transition, ...] = (
    Transition(0, None, Event.POWER_ON, _S.NOT_READY_TO_SWITCH_ON),
    Transition(1, _S.NOT_READY_TO_SWITCH_ON, Event.INITIALISED, _S.SWITCH_ON_DISABLED),
    Transition(2, _S.SWITCH_ON_DISABLED, _C.SHUTDOWN, _S.READY_TO_SWITCH_ON),
    Transition(3, _S.READY_TO_SWITCH_ON, _C.SWITCH_ON, _S.SWITCHED_ON),
    Transition(3, _S.READY_TO_SWITCH_ON, _C.SWITCH_ON_ENABLE_OPERATION, _S.SWITCHED_ON),
    Transition(4, _S.SWITCHED_ON, _C.ENABLE_OPERATION, _S.OPERATION_ENABLED),
    Transition(5, _S.OPERATION_ENABLED, _C.DISABLE_OPERATION, _S.SWITCHED_ON),
    Transition(6, _S.SWITCHED_ON, _C.SHUTDOWN, _S.READY_TO_SWITCH_ON),
    Transition(7, _S.READY_TO_SWITCH_ON, _C.DISABLE_VOLTAGE, _S.SWITCH_ON_DISABLED),
    Transition(7, _S.READY_TO_SWITCH_ON, _C.QUICK_STOP, _S.SWITCH_ON_DISABLED),
    Transition(8, _S.OPERATION_ENABLED, _C.SHUTDOWN, _S.READY_TO_SWITCH_ON),
    Transition(9, _S.OPERATION_ENABLED, _C.DISABLE_VOLTAGE, _S.SWITCH_ON_DISABLED),
    Transition(10, _S.SWITCHED_ON, _C.DISABLE_VOLTAGE, _S.SWITCH_ON_DISABLED),
    Transition(10, _S.SWITCHED_ON, _C.QUICK_STOP, _S.SWITCH_ON_DISABLED),
    Transition(11, _S.OPERATION_ENABLED, _C.QUICK_STOP, _S.QUICK_STOP_ACTIVE),
    Transition(12, _S.QUICK_STOP_ACTIVE, Event.QUICK_STOP_COMPLETED, _S.SWITCH_ON_DISABLED),
    Transition(12, _S.QUICK_STOP_ACTIVE, _C.DISABLE_VOLTAGE, _S.SWITCH_ON_DISABLED),
    *_fault_rows(),
    Transition(14, _S.FAULT_REACTION_ACTIVE, Event.FAULT_REACTION_COMPLETED, _S.FAULT),
    Transition(15, _S.FAULT, _C.FAULT_RESET, _S.SWITCH_ON_DISABLED),
    Transition(16, _S.QUICK_STOP_ACTIVE, _C.ENABLE_OPERATION, _S.OPERATION_ENABLED),
)


def command_transition(state: State, controlword: int, previous: int = 0) -> Transition | None:
    """The row of :data:`TRANSITIONS` a controlword fires from ``state``, if any.

    Parameters
    ----------
    state : State
        The drive's current state.
    controlword : int
        Object 0x6040 received this cycle.
    previous : int
        The controlword of the previous cycle (for the fault reset edge).

    Returns
    -------
    Transition or None
        None: the controlword is no command defined in ``state``, which does not change.
    """
    commands = matching_commands(controlword, previous)
    for row in TRANSITIONS:
        if row.source is state and row.trigger in commands:
            return row
    return None


def event_transition(state: State, event: Event) -> Transition | None:
    """The row of :data:`TRANSITIONS` an internal event fires from ``state``, if any.

    Parameters
    ----------
    state : State
    event : Event

    Returns
    -------
    Transition or None
    """
    for row in TRANSITIONS:
        if row.source is state and row.trigger is event:
            return row
    return None


# --------------------------------------------------------------------------------------------------
# SDO aborts


#: CiA 301 SDO abort codes (those this package raises or meets most).
SDO_ABORT_TEXT: dict[int, str] = {
    0x05040000: "SDO protocol timed out",
    0x06010000: "unsupported access to an object",
    0x06010002: "attempt to write a read only object",
    0x06020000: "object does not exist in the object dictionary",
    0x06040041: "object cannot be mapped to the PDO",
    0x06040042: "the number and length of the objects to be mapped would exceed the PDO length",
    0x06070010: "data type does not match, length of service parameter does not match",
    0x06090011: "sub-index does not exist",
    0x06090030: "value range of parameter exceeded",
    0x08000020: "data cannot be transferred or stored to the application",
    0x08000021: "data cannot be transferred or stored because of local control",
    0x08000022: "data cannot be transferred or stored because of the present device state",
}


WATCHDOG_FAULT = 0x8130
"""Error code (0x603F) of a drive whose controller stopped commanding (CiA 301: life guard or
heartbeat error); the simulated robots' watchdog."""

COMMUNICATION_FAULT = 0x7500
"""Error code of a communication fault (CiA 301)."""

WORKSPACE_FAULT = 0xFF01
"""Error code of a simulated robot whose plant left its valid configurations (the workspace, a
singularity, a non-finite state): in CiA 402's manufacturer-specific range 0xFF00–0xFFFF."""

ERROR_CODES = {
    0x0000: "no error",
    0x2310: "continuous over-current",
    0x3210: "DC link over-voltage",
    0x3220: "DC link under-voltage",
    0x4310: "drive over-temperature",
    0x5441: "safe torque off (STO) active",
    0x7300: "sensor (encoder) fault",
    COMMUNICATION_FAULT: "communication fault",
    0x8110: "CAN/process data overrun",
    WATCHDOG_FAULT: "heartbeat/watchdog: the controller stopped commanding",
    0x8611: "following error",
    WORKSPACE_FAULT: "the simulated robot left its workspace or met a singularity",
}
"""Words for the error codes (object 0x603F, EMCY) a robot may report (CiA 301 / CiA 402)."""


def describe_error_code(code: int | None) -> str:
    """``"0x8130 = heartbeat/watchdog: …"``: the code in hex with its words (or its range's).

    Parameters
    ----------
    code : int or None
        The error code (0x603F); None when the robot did not say.
    """
    if code is None:
        return "no error code"
    code = int(code)
    words = ERROR_CODES.get(code)
    if words is None:
        words = "manufacturer-specific" if code >= 0xFF00 else {
            0x1: "generic", 0x2: "current", 0x3: "voltage", 0x4: "temperature", 0x5: "device hardware",
            0x6: "device software", 0x7: "additional modules", 0x8: "monitoring", 0x9: "external",
            0xF: "additional functions"}.get(code >> 12, "unknown") + " error"
    return f"0x{code:04X} = {words}"


class SdoAbortError(HardwareError):
    """A drive refused an SDO read or write (CiA 301 abort code).

    Parameters
    ----------
    index, subindex : int
        The object.
    abort_code : int
        The 32-bit abort code.
    slave : int, optional
        Position of the drive on the bus (0-based), when known.
    """

    def __init__(self, index: int, subindex: int, abort_code: int, slave: int | None = None) -> None:
        self.index, self.subindex, self.abort_code, self.slave = index, subindex, abort_code, slave
        where = "" if slave is None else f"drive {slave}: "
        text = SDO_ABORT_TEXT.get(abort_code, "unknown abort code")
        super().__init__(f"{where}SDO 0x{index:04X}:{subindex:02X} aborted with 0x{abort_code:08X} ({text})")


class DriveStateError(HardwareError):
    """A drive is in a state it should not be (a fault, or it left *operation enabled*).

    Parameters
    ----------
    message : str
        What happened, naming the drive and its state.
    drive : int
        Index of the drive (0-based, as the joints).
    state : State or None
        Its state.
    error_code : int, optional
        Its error code (object 0x603F), when it could be read.
    """

    def __init__(self, message: str, drive: int, state: State | None, error_code: int | None = None) -> None:
        super().__init__(message)
        self.drive, self.state, self.error_code = drive, state, error_code


# --------------------------------------------------------------------------------------------------
# Units


def permille_of(torque: float, drive: DriveConfig) -> float:
    """Target torque (unrounded, unclipped) of a joint-side torque.

    Parameters
    ----------
    torque : float
        Joint-side torque, N·m.
    drive : DriveConfig
        Gear ratio (motor revolutions per joint revolution), direction and rated torque (N·m, motor
        side).

    Returns
    -------
    float
        ``1000 · direction · torque / (gear_ratio · rated_torque)``, per-mille of the rated torque.
    """
    return 1000.0 * drive.direction * torque / (drive.gear_ratio * drive.rated_torque)


def torque_to_permille(torque: float, drive: DriveConfig, max_permille: int = INT16_MAX) -> int:
    """Target torque (object 0x6071) of a joint-side torque, rounded and saturated.

    Parameters
    ----------
    torque : float
        Joint-side torque, N·m; must be finite.
    drive : DriveConfig
        See :func:`permille_of`.
    max_permille : int
        Saturation, per-mille of the rated torque (≥ 0); the result is also clipped to int16.

    Returns
    -------
    int
        ``round(permille_of(torque, drive))`` clipped to ``±min(max_permille, 32767)``.
    """
    if max_permille < 0:
        raise ValueError(f"max_permille must be >= 0, got {max_permille}")
    p = permille_of(torque, drive)
    if not math.isfinite(p):
        raise ValueError(f"torque must be finite, got {torque!r}")
    limit = min(int(max_permille), INT16_MAX)
    return round(min(max(p, -limit), limit))


def permille_to_torque(permille: int, drive: DriveConfig) -> float:
    """Joint-side torque of a torque value in per-mille (objects 0x6071, 0x6077).

    Parameters
    ----------
    permille : int
        Per-mille of the motor rated torque, in the drive's direction.
    drive : DriveConfig

    Returns
    -------
    float
        ``direction · permille / 1000 · rated_torque · gear_ratio``, N·m on the joint side.
    """
    return drive.direction * permille / 1000.0 * drive.rated_torque * drive.gear_ratio


def wrap_int32(counts: int) -> int:
    """Counts as the int32 the drive reports in 0x6064 (two's complement wrap).

    Parameters
    ----------
    counts : int
        The position, counts (any integer).
    """
    return (counts - INT32_MIN) % 2**32 + INT32_MIN


class PositionUnwrapper:
    """Unwraps the int32 position actual value (0x6064) into an unbounded count.

    The first sample sets the count; each later sample adds its difference to the previous one taken
    modulo 2³² in [−2³¹, 2³¹), so a wrap at ±2³¹ is continuous as long as the motor moves less than
    2³¹ counts between two reads.
    """

    def __init__(self) -> None:
        self._last: int | None = None
        self.value = 0

    def update(self, raw: int) -> int:
        """Take one sample.

        Parameters
        ----------
        raw : int
            Position actual value, int32 counts.

        Returns
        -------
        int
            The unwrapped count (fits int64 for any realistic run).
        """
        if self._last is None:
            self.value = raw
        else:
            self.value += wrap_int32(raw - self._last)
        self._last = raw
        return self.value

    def reset(self) -> None:
        """Forget the history: the next sample sets the count again."""
        self._last = None
