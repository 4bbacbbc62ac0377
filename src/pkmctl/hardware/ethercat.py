"""EtherCAT backend: CiA 402 drives in cyclic synchronous torque (CST) over pysoem (SOEM).

**Status.** This backend is built to the standards below and tested at the process-data level
against :class:`~pkmctl.hardware.cia402.SimulatedDrive` (the state machine, the PDO mapping by SDO,
the working counter, the units), and end to end through the real pysoem 1.1.13 (SOEM 1.4) against
the virtual drives of :mod:`pkmctl.hardware.ethercat_slave` on a virtual Ethernet link (scan, SII,
SDO, mapping, distributed clocks, the EtherCAT and CiA 402 state machines, process data, faults). It
has **not been run on hardware**.

Standards and objects:

* ETG.1000.6 (EtherCAT application layer): the EtherCAT state machine INIT → PRE-OP → SAFE-OP → OP,
  the AL status codes reported when a slave refuses a state, CoE SDO transfers;
* ETG.1020 / CiA 301: PDO assignment (0x1C12 RxPDO, 0x1C13 TxPDO) and mapping (0x1600, 0x1A00),
  written in PRE-OP; distributed clocks (SYNC0 at the robot period);
* ETG.6010 / CiA 402 (IEC 61800-7-201): modes of operation 0x6060 = 10 (CST), motor rated torque
  0x6076 (mN·m), max torque 0x6072, target torque 0x6071 and torque actual value 0x6077 in per-mille
  of the rated torque, position actual value 0x6064, the drive state machine
  (:mod:`pkmctl.hardware.cia402`).

Layers: a :class:`~pkmctl.hardware.ethercat_bus.Bus` does the acyclic work (scan, SDO, mapping, DC,
EtherCAT states) and returns a :class:`~pkmctl.hardware.ethercat_bus.ProcessImage` (one output and
one input byte buffer per slave, ``send()`` and ``receive()``); :class:`EtherCATRobot` does the
cyclic work on a process image only, so the same code runs over pysoem
(:class:`~pkmctl.hardware.pysoem_bus.PysoemBus`) and over simulated drives
(:class:`~pkmctl.hardware.ethercat_bus.SimulatedBus`). The drives are enabled and disabled by the
CiA 402 :class:`~pkmctl.hardware.sequencer.Sequencer`, one controlword per cycle.

Cycle. ``write()`` packs the torques and sends the frame; the next ``read()`` receives it (one
period later, so it does not wait) and checks its working counter: a wrong one (a lost frame, a
slave that did not answer) makes the sample stale, ``fresh = False``, and is counted. The robot
timestamp is the DC system time carried by the frame when the slaves have distributed clocks, the
host's monotonic clock otherwise. With DC, the host loop should keep a constant phase to SYNC0:
:meth:`EtherCATRobot.robot_time` says where SYNC0 is on the host's clock (the runtime sets its
deadlines there plus its phase) and ``statistics()["dc_phase_ns"]`` is the phase of the last frame.
The sample's SYNC0 is the last one before the frame's DC time; a frame that passed the drives within
``input_guard_ns`` after a SYNC0 (sent late) is stale, since its sample may still be of the SYNC0
before (``ambiguous_samples``). So a sample latched at one SYNC0 comes with the frame read one
period later, and the torque computed from it acts from the SYNC0 after that: two periods from the
sample to the torque (:attr:`EtherCATRobot.command_delay`).
SOEM's receive is made non-blocking by :class:`~pkmctl.hardware.pysoem_bus.PysoemBus`.
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Sequence

import numpy as np

from pkmctl.clock import DESCHEDULED_NS, off_cpu_ns
from pkmctl.hardware.cia402 import (
    CONTROLWORDS,
    CST,
    INT16_MAX,
    Command,
    DriveStateError,
    Index,
    PositionUnwrapper,
    SdoAbortError,
    State,
    decode_state,
    permille_of,
    permille_to_torque,
    torque_to_permille,
)
from pkmctl.hardware.ethercat_bus import Bus, ProcessImage, SimulatedBus
from pkmctl.hardware.interface import (
    Capabilities,
    Feedback,
    HardwareError,
    HardwareInfo,
    HardwareInterface,
    Lifecycle,
)
from pkmctl.hardware.pdo import PdoMapping
from pkmctl.hardware.pysoem_bus import PYSOEM_MISSING, SYNC_MODE_DC_SYNC0, PysoemBus, esm_label
from pkmctl.hardware.sequencer import FAULT_STATES, Sequencer

__all__ = ["DISABLE_OPERATION_OPTION", "PYSOEM_MISSING", "QUICK_STOP_OPTION", "SYNC_MODE_DC_SYNC0",
           "URL_SCHEME", "EtherCATRobot", "PysoemBus", "SimulatedBus", "esm_label", "parse_url"]

URL_SCHEME = "ethercat://"

_ENABLE = CONTROLWORDS[Command.ENABLE_OPERATION]
_DISABLE_VOLTAGE = CONTROLWORDS[Command.DISABLE_VOLTAGE]
_QUICK_STOP = CONTROLWORDS[Command.QUICK_STOP]
DEFAULT_INPUT_GUARD_NS = 50_000
"""The default ``input_guard_ns`` of :class:`EtherCATRobot`, ns: a tenth of a 500 µs period. A frame
the runtime sends on time leaves at its phase into the period (half of it by default), well clear of
it; only a frame sent late, or delayed on the way, passes the drives this close after a SYNC0."""
QUICK_STOP_OPTION = 2
"""0x605A written to every drive: on a quick stop, slow down on the quick-stop ramp, then *switch on
disabled* (the drive brakes by itself: the robot side of a category 0 stop)."""
DISABLE_OPERATION_OPTION = 1
"""0x605C written to every drive: on *disable operation*, slow down with the slow-down ramp, then
disable (a drive is never switched off at speed)."""


def parse_url(url: str) -> str:
    """The network interface of an ``ethercat://IFACE`` URL.

    Parameters
    ----------
    url : str
        ``ethercat://`` followed by the interface name as the OS names it (``eth0``, ``enp3s0``; on
        Windows the ``\\Device\\NPF_{…}`` name).

    Returns
    -------
    str
        The interface name.
    """
    if not url.startswith(URL_SCHEME) or len(url) == len(URL_SCHEME):
        raise HardwareError(f"an EtherCAT robot URL is ethercat://IFACE (e.g. ethercat://eth0), got {url!r}")
    return url[len(URL_SCHEME):]


_REQUIRED_RX = (Index.CONTROLWORD, Index.TARGET_TORQUE)
_REQUIRED_TX = (Index.STATUSWORD, Index.POSITION_ACTUAL_VALUE)


class _Layout:
    """Where each object sits in one drive's PDOs (None: not mapped)."""

    def __init__(self, mapping: PdoMapping) -> None:
        rx, tx = mapping.rx_slot, mapping.tx_slot
        missing = [f"0x{i:04X}" for i in _REQUIRED_RX if rx(i) is None]
        missing += [f"0x{i:04X}" for i in _REQUIRED_TX if tx(i) is None]
        if missing:
            raise ValueError(f"the PDO mapping must contain {', '.join(missing)}")
        self.mapping = mapping
        self.controlword, self.target_torque = rx(Index.CONTROLWORD), rx(Index.TARGET_TORQUE)
        self.mode, self.max_torque = rx(Index.MODES_OF_OPERATION), rx(Index.MAX_TORQUE)
        self.statusword, self.position = tx(Index.STATUSWORD), tx(Index.POSITION_ACTUAL_VALUE)
        self.torque_actual = tx(Index.TORQUE_ACTUAL_VALUE)
        self.mode_display, self.error_code = tx(Index.MODES_OF_OPERATION_DISPLAY), tx(Index.ERROR_CODE)


class EtherCATRobot(HardwareInterface):
    """A robot of CiA 402 drives in CST on one EtherCAT network (:class:`HardwareInterface`).

    At :meth:`configure` every drive is told how to stop by itself (quick stop option code 0x605A =
    :data:`QUICK_STOP_OPTION`, disable operation option code 0x605C = :data:`DISABLE_OPERATION_OPTION`;
    a drive that refuses them keeps its own, counted in the statistics): :meth:`quick_stop`, the
    runtime's category 0, then sends the quick-stop controlword every cycle with zero torque.

    Parameters
    ----------
    info : HardwareInfo
        ``address`` the network interface (``IFACE`` of ``ethercat://IFACE``); the drives, one per
        drive in bus order (the joints' order); the cycle time, s (SYNC0 period).
    mapping : PdoMapping or sequence of PdoMapping, optional
        PDO mapping written to every drive (or one per drive). It must map the controlword and the
        target torque (RxPDO) and the statusword and position actual value (TxPDO); the modes of
        operation display, the torque actual value and the error code are used when mapped. RxPDO
        entries other than these are sent as 0, the max torque 0x6072 as the torque limit.
    max_permille : int or sequence of int, optional
        Torque saturation, per-mille of the rated torque. Default: each drive's max torque (0x6072)
        read at :meth:`configure`; when given, the smaller of the two.
    state_timeout : float
        Timeout of activation, deactivation and EtherCAT state changes, s.
    receive_timeout_us : int
        Timeout of receiving a frame, µs (the frame was sent a period earlier).
    sync0_shift_ns : int
        SYNC0 shift, ns.
    input_guard_ns : int
        With DC, a frame that passed the drives less than this after a SYNC0 (its DC time) is read
        as stale and counted in ``ambiguous_samples``, ns: the drives may not have copied that
        SYNC0's latch into their inputs yet, so its sample could be of the SYNC0 before, and read as
        one period newer than it is (a speed estimate off by the ratio of the periods). Set it to
        the drives' calc-and-copy time (ETG.1020, 0x1C33:06) where it is longer. Default
        :data:`DEFAULT_INPUT_GUARD_NS`, or a tenth of the period if that is shorter.
    bus : Bus, optional
        The network; default :class:`PysoemBus` on the URL's interface.
    """

    capabilities = Capabilities(paced=True, robot_time=True)

    command_delay = 2
    """Periods between a sample and the torque answering it acting: the drives latch the sample at a
    SYNC0, the frame that carries it is read one period later, and the torque computed then acts from
    the next SYNC0 (cyclic synchronous torque)."""

    def __init__(self, info: HardwareInfo, *, mapping: PdoMapping | Sequence[PdoMapping] | None = None,
                 max_permille: int | Sequence[int] | None = None, state_timeout: float = 3.0,
                 receive_timeout_us: int = 200, sync0_shift_ns: int = 0,
                 input_guard_ns: int | None = None, bus: Bus | None = None) -> None:
        super().__init__(self.info_of(info))
        self.url = URL_SCHEME + self.info.address
        self.ifname = parse_url(self.url)
        self.where = f"the robot at {self.url}"
        self._period_ns = round(self.period * 1e9)
        if self.n_joints < 1 or not (0 < self._period_ns < 2**32):
            raise ValueError(f"need at least one drive and 0 < period < 4.29 s, got {self.n_joints}, "
                             f"{self.period}")
        self.mappings = _per_drive(mapping if mapping is not None else PdoMapping(), self.n_joints, "mapping")
        self._layouts = [_Layout(m) for m in self.mappings]
        self._max_user = (None if max_permille is None
                          else _per_drive(max_permille, self.n_joints, "max_permille"))
        self.state_timeout = float(state_timeout)
        self._bus: Bus = bus if bus is not None else PysoemBus(
            self.ifname, receive_timeout_us=receive_timeout_us, state_timeout=state_timeout,
            sync0_shift_ns=sync0_shift_ns)
        self._shift_ns = sync0_shift_ns
        if input_guard_ns is None:
            input_guard_ns = min(DEFAULT_INPUT_GUARD_NS, self._period_ns // 10)
        if not 0 <= input_guard_ns < self._period_ns // 2:
            raise ValueError(f"input_guard_ns must be in [0, period/2) = [0, {self._period_ns // 2}), "
                             f"got {input_guard_ns}")
        self._guard_ns = int(input_guard_ns)
        self._image: ProcessImage | None = None
        self._reset_cyclic_state()

    def _reset_cyclic_state(self) -> None:
        n = self.n_joints
        self.states: list[State | None] = [None] * n
        self.statusword = np.zeros(n, dtype=np.int64)
        self.counts = np.zeros(n, dtype=np.int64)
        self.torque_actual = np.zeros(n)
        self.mode_display: list[int | None] = [None] * n
        self.error_code: list[int | None] = [None] * n
        self.torque_limit = [INT16_MAX] * n
        self._unwrappers = [PositionUnwrapper() for _ in range(n)]
        self._rx_values = [self._rx_template(layout) for layout in self._layouts]
        self._controlword = [_DISABLE_VOLTAGE] * n
        self._in_flight = False
        self._cycle = 0
        self._sample_cycle = 0
        self._sample_time = 0
        self._stats.update(dict.fromkeys((
            "frames_fresh", "frames_stale", "lost_frames", "lost_frames_descheduled", "wkc_errors",
            "repeated_samples", "ambiguous_samples", "unread_frames", "reads_without_frame", "saturated",
            "mode_sdo_refused", "stop_option_refused", "failed_disables", "error_code_reads_failed"),
            0))
        self._last_wkc = 0
        self._error_code_failure: list[str] = [""] * n  # why a faulted drive's 0x603F could not be read
        self._dc_sample: tuple[int, int] | None = None  # (sent, DC time) of the last fresh frame
        self._closed_image: dict | None = None
        self.halting = False

    def _rx_template(self, layout: _Layout) -> list[int]:
        values = [0] * len(layout.mapping.rx)
        if layout.mode is not None:
            values[layout.mode] = CST
        return values

    # ---- configure
    def on_configure(self) -> None:
        """Scan the bus, check and configure every drive by SDO, start DC and bring the bus to OP.

        Raises
        ------
        HardwareError
            No pysoem, the interface cannot be opened, the slave count differs from the drives, a
            drive's rated torque (0x6076) or encoder resolution (0x608F) differs from its
            DriveConfig, an SDO is refused, or a slave does not reach SAFE-OP or OP (with its AL
            status code).
        """
        self._image = None
        self._reset_cyclic_state()
        n = self._bus.open()
        if n != self.n_joints:
            raise HardwareError(f"{n} EtherCAT slaves on {self.ifname}, the robot has {self.n_joints} drives")
        for i in range(n):
            self._configure_drive(i)
        outputs = []
        for i in range(n):
            self._pack(i, _DISABLE_VOLTAGE, 0)
            outputs.append(self.mappings[i].rx_struct.pack(*self._rx_values[i]))
        sizes = [m.tx_size for m in self.mappings]
        self._image = self._bus.start(self._period_ns, outputs, sizes)
        self._exchange(_DISABLE_VOLTAGE)

    def _configure_drive(self, i: int) -> None:
        self._check_rated_torque(i)
        self._check_resolution(i)
        self.torque_limit[i] = self._read_torque_limit(i)
        self._set_mode(i)
        self._set_stop_options(i)
        for index, subindex, data in self.mappings[i].sdo_writes():
            self._bus.sdo_write(i, index, subindex, data)

    def _sdo_value(self, i: int, index: int, subindex: int, fmt: str) -> int:
        data = self._bus.sdo_read(i, index, subindex)
        size = struct.calcsize("<" + fmt)
        if len(data) < size:
            raise HardwareError(f"drive {i}: SDO 0x{index:04X}:{subindex:02X} returned {len(data)} bytes, "
                                f"expected {size}")
        return struct.unpack_from("<" + fmt, data)[0]

    def _check_rated_torque(self, i: int) -> None:
        try:
            rated_mNm = self._sdo_value(i, Index.MOTOR_RATED_TORQUE, 0, "I")
        except HardwareError as exc:
            raise HardwareError(f"drive {i}: cannot read the motor rated torque 0x6076, the unit of the "
                                f"per-mille torques: {exc}") from exc
        expected = self.drives[i].rated_torque
        if not math.isclose(rated_mNm / 1000.0, expected, rel_tol=1e-3, abs_tol=5e-4):
            raise HardwareError(f"drive {i}: motor rated torque (0x6076) is {rated_mNm / 1000.0:.3f} N·m, "
                                f"its DriveConfig says {expected:.3f} N·m")

    def _check_resolution(self, i: int) -> None:
        try:
            increments = self._sdo_value(i, Index.POSITION_ENCODER_RESOLUTION, 1, "I")
            revolutions = self._sdo_value(i, Index.POSITION_ENCODER_RESOLUTION, 2, "I")
        except SdoAbortError:
            return  # the drive has no 0x608F: nothing to check
        expected = self.drives[i].counts_per_rev
        if revolutions and increments != expected * revolutions:
            raise HardwareError(f"drive {i}: position encoder resolution (0x608F) is "
                                f"{increments}/{revolutions} counts per revolution, "
                                f"its DriveConfig says {expected}")

    def _read_torque_limit(self, i: int) -> int:
        user = None if self._max_user is None else int(self._max_user[i])
        try:
            drive_max = self._sdo_value(i, Index.MAX_TORQUE, 0, "H")
        except SdoAbortError:
            drive_max = None
        if user is None and drive_max is None:
            raise HardwareError(f"drive {i}: its max torque 0x6072 cannot be read; pass max_permille")
        return min(v for v in (user, drive_max, INT16_MAX) if v is not None)

    def _set_mode(self, i: int) -> None:
        try:
            self._bus.sdo_write(i, Index.MODES_OF_OPERATION, 0, struct.pack("<b", CST))
        except SdoAbortError:
            if self._layouts[i].mode is None:
                raise
            self._stats["mode_sdo_refused"] += 1  # the RxPDO carries the mode every cycle

    def _set_stop_options(self, i: int) -> None:
        for index, value in ((Index.QUICK_STOP_OPTION_CODE, QUICK_STOP_OPTION),
                             (Index.DISABLE_OPERATION_OPTION_CODE, DISABLE_OPERATION_OPTION)):
            try:
                self._bus.sdo_write(i, index, 0, struct.pack("<h", value))
            except SdoAbortError:
                self._stats["stop_option_refused"] += 1  # the drive keeps its own stop behaviour

    @property
    def fault_code(self) -> int | None:
        """The first error code (0x603F) a drive reports in the process data, else that of the last
        emergency a drive sent (None: neither)."""
        code = next((int(c) for c in self.error_code if c), None)
        if code is None:
            code = next((e["error_code"] for e in reversed(self._bus.emergencies)
                         if e["error_code"]), None)
        return code

    def robot_time(self) -> int | None:
        """A SYNC0 pulse on this host's ``CLOCK_MONOTONIC``, ns: the runtime sets its deadlines at SYNC0
        plus its phase (None without distributed clocks or before a frame came back).

        It is the time the last fresh frame was sent (it reaches the first drive right after) less
        that frame's DC system time past SYNC0 (the phase of ``statistics()["dc_phase_ns"]``);
        exact when the drives' clock is the host's (the virtual drives), good to the host's drift from
        the DC reference clock over the run otherwise.
        """
        if self._dc_sample is None:
            return None
        sent, dc = self._dc_sample
        return sent - (dc - self._shift_ns) % self._period_ns

    # ---- cyclic core
    def _pack(self, i: int, controlword: int, permille: int) -> None:
        """Set drive ``i``'s RxPDO values (and its output buffer once the bus is started)."""
        layout, values = self._layouts[i], self._rx_values[i]
        values[layout.controlword] = controlword
        values[layout.target_torque] = permille
        if layout.max_torque is not None:
            values[layout.max_torque] = self.torque_limit[i]
        self._controlword[i] = controlword
        if self._image is not None:
            self.mappings[i].rx_struct.pack_into(self._image.outputs[i], 0, *values)

    def _receive(self) -> bool:
        wall, cpu = time.monotonic_ns(), time.thread_time_ns()
        wkc = self._image.receive()
        self._in_flight = False
        self._cycle += 1
        self._last_wkc = wkc
        if wkc != self._image.expected_wkc:
            self._stats["frames_stale"] += 1
            self._stats["lost_frames" if wkc < 0 else "wkc_errors"] += 1
            if wkc < 0 and off_cpu_ns(wall, cpu) >= DESCHEDULED_NS:
                self._stats["lost_frames_descheduled"] += 1
            return False
        dc = self._image.dc_time_ns
        # the drives' cycle: with DC, the SYNC0 the sample was latched at (a frame sent late, after a
        # SYNC0, brings a sample one cycle newer, and the counter says so), else the frames received
        cycle = (dc - self._shift_ns) // self._period_ns if dc is not None else self._cycle
        if dc is not None and (dc - self._shift_ns) % self._period_ns < self._guard_ns:
            self._stats["frames_stale"] += 1  # just after a SYNC0: of that SYNC0 or the one before?
            self._stats["ambiguous_samples"] += 1
            return False
        if dc is not None and cycle <= self._sample_cycle and self._stats["frames_fresh"]:
            self._stats["frames_stale"] += 1  # the sample of a SYNC0 already read (after a late frame)
            self._stats["repeated_samples"] += 1
            return False
        self._stats["frames_fresh"] += 1
        for i, data in enumerate(self._image.inputs):
            self._decode(i, data)
        self._sample_time = dc if dc is not None else time.monotonic_ns()
        sent = self._image.sent_ns
        if dc is not None and sent:
            self._dc_sample = (sent, dc)
        self._sample_cycle = cycle
        return True

    def _decode(self, i: int, data: bytes) -> None:
        layout = self._layouts[i]
        values = self.mappings[i].tx_struct.unpack(data)
        sw = values[layout.statusword]
        self.statusword[i] = sw
        self.states[i] = decode_state(sw)
        self.counts[i] = self._unwrappers[i].update(values[layout.position])
        if layout.mode_display is not None:
            self.mode_display[i] = values[layout.mode_display]
        if layout.error_code is not None:
            self.error_code[i] = values[layout.error_code]
        if layout.torque_actual is not None:
            self.torque_actual[i] = permille_to_torque(values[layout.torque_actual], self.drives[i])

    def _exchange(self, controlwords: int | Sequence[int]) -> bool:
        """One blocking cycle with zero torque (activation, deactivation, reads while inactive)."""
        if isinstance(controlwords, int):
            controlwords = [controlwords] * self.n_joints
        self._drain()
        for i, cw in enumerate(controlwords):
            self._pack(i, cw, 0)
        self._image.send()
        return self._receive()

    def _drain(self) -> None:
        if self._in_flight:
            self._receive()
            self._stats["unread_frames"] += 1

    # ---- life cycle
    def on_activate(self) -> None:
        """Enable every drive: fault reset if needed, then shutdown → switch on → enable operation.

        Process data is exchanged every period with zero torque and modes of operation CST; a drive
        is enabled only once its mode display (when mapped) shows CST. A fault present when this
        starts (or raised by a drive's self-test) is reset; a fault that occurs later in the
        sequence, a reset that does not clear or a timeout raises, after every drive has been
        brought back to *switch on disabled* (:meth:`on_error`).

        Raises
        ------
        DriveStateError
            Naming the drive, its state and (when known) its error code 0x603F.
        """
        self._bus.ensure_operational(self._image)
        self._drive_to(State.OPERATION_ENABLED, reset_new_faults=False)
        self._drain()
        for i in range(self.n_joints):
            self._pack(i, _ENABLE, 0)
        # the frame the first read() receives: sent a period after the last one was received, so that
        # it brings the sample of a later SYNC0 (a frame sent at once would bring the same sample
        # again, stale, and the session would start on the sample it read before enabling)
        time.sleep(self.period)
        self._image.send()
        self._in_flight = True

    def on_deactivate(self) -> None:
        """Torque off and every drive to *switch on disabled* (disable voltage; faults are reset)."""
        self._drive_to(State.SWITCH_ON_DISABLED, reset_new_faults=True)

    def on_close(self) -> None:
        """Request INIT and release the interface."""
        self._closed_image = self._image_figures()  # statistics() after close still tells them
        self._bus.close()
        self._image = None

    def on_error(self, call: str, error: BaseException) -> None:
        """A failed configuration closes the bus; a failed enabling brings every drive back to *switch
        on disabled* (best effort: the enabling's error is the one raised).

        Parameters
        ----------
        call : str
            The callback that raised: ``"configure"``, ``"activate"``, ``"read"``, ``"write"``,
            ``"deactivate"`` or ``"close"``.
        error : BaseException
            What it raised.
        """
        if call == "configure":
            self._image = None
            self._bus.close()
        elif call == "activate" and isinstance(error, DriveStateError):
            try:
                self._drive_to(State.SWITCH_ON_DISABLED, reset_new_faults=True)
            except HardwareError:
                self._stats["failed_disables"] += 1

    def _drive_to(self, target: State, reset_new_faults: bool) -> None:
        sequencer = Sequencer(self.n_joints, target, self.where, self._describe_drive, self._error_code_of,
                              previous=self._controlword)
        tick = time.monotonic()
        deadline = tick + self.state_timeout
        while True:
            fresh = self._exchange(sequencer.controlwords(self.states, self._ready()))
            if fresh:
                if not sequencer.late(self.states, self._ready()):
                    return
                if not reset_new_faults:
                    sequencer.check_faults(self.states)
            if time.monotonic() > deadline:
                raise sequencer.timeout_error(self.states, self.state_timeout, self._ready())
            tick = _sleep_until(tick + self.period)

    def _ready(self) -> list[bool]:
        """Whether each drive may be enabled: its mode display (when mapped) shows CST."""
        return [m in (None, CST) for m in self.mode_display]

    def _state_error(self, i: int, what: str) -> DriveStateError:
        return DriveStateError(f"{self.where}: drive {i} {what}: {self._describe_drive(i)}", i,
                               self.states[i], self._error_code_of(i))

    def _describe_drive(self, i: int) -> str:
        state = self.states[i]
        text = f"drive {i} is {state.label}" if state is not None else \
            f"drive {i} has an invalid statusword 0x{int(self.statusword[i]):04X}"
        code = self._error_code_of(i)
        if code:
            text += f", error code 0x{code:04X}"
        elif self._error_code_failure[i]:
            text += f", its error code (0x603F) unread: {self._error_code_failure[i]}"
        mode = self.mode_display[i]
        if mode is not None and mode != CST:
            text += f", mode of operation display {mode} (not CST = 10)"
        return text

    def _error_code_of(self, i: int) -> int | None:
        if self.error_code[i] is not None or self.states[i] not in FAULT_STATES:
            return self.error_code[i]
        try:
            return self._sdo_value(i, Index.ERROR_CODE, 0, "H")
        except HardwareError as exc:  # the fault is reported without its code, and says why
            self._stats["error_code_reads_failed"] += 1
            self._error_code_failure[i] = str(exc)
            return None

    # ---- cyclic interface
    def on_read(self, feedback: Feedback) -> bool:
        """Receive the frame the last :meth:`write` sent and fill ``feedback``.

        Parameters
        ----------
        feedback : Feedback
            Filled in place when the sample is fresh (counts unwrapped, statuswords, cycle counter,
            DC or host timestamp); left as it was, with ``fresh = False``, when it is stale.

        Returns
        -------
        bool
            ``feedback.fresh``.

        Raises
        ------
        DriveStateError
            While active, when a drive is no longer *operation enabled* (after filling ``feedback``).
        """
        if self.lifecycle is Lifecycle.INACTIVE:
            return self._fill(feedback, self._exchange(_DISABLE_VOLTAGE))
        if not self._in_flight:
            self._stats["reads_without_frame"] += 1
            feedback.fresh = False
            return False
        fresh = self._receive()
        self._fill(feedback, fresh)
        if fresh and not self.halting:
            for i, state in enumerate(self.states):
                if state is not State.OPERATION_ENABLED:
                    raise self._state_error(i, "left operation enabled")
        return fresh

    def _fill(self, feedback: Feedback, fresh: bool) -> bool:
        feedback.fresh = fresh
        if fresh:
            feedback.counter = self._sample_cycle
            feedback.timestamp_ns = self._sample_time
            feedback.counts[:] = self.counts
            feedback.statusword[:] = self.statusword
        return fresh

    def on_write(self, torque: np.ndarray) -> None:
        """Pack one torque per joint (N·m, joint side) as per-mille target torques and send the frame.

        Parameters
        ----------
        torque : array_like, shape (n_joints,)
            Joint-side torques, N·m; saturated at each drive's torque limit (counted).
        """
        if self.halting:
            self._drain()
            for i in range(self.n_joints):
                self._pack(i, _QUICK_STOP, 0)
            self._image.send()
            self._in_flight = True
            return
        tau = np.asarray(torque, dtype=float)
        if tau.shape != (self.n_joints,):
            raise ValueError(f"torque must have shape ({self.n_joints},), got {tau.shape}")
        if not np.all(np.isfinite(tau)):
            raise HardwareError(f"non-finite torque command {tau.tolist()}: not sent")
        self._drain()
        for i, drive in enumerate(self.drives):
            limit = self.torque_limit[i]
            if abs(permille_of(tau[i], drive)) > limit:
                self._stats["saturated"] += 1
            self._pack(i, _ENABLE, torque_to_permille(tau[i], drive, limit))
        self._image.send()
        self._in_flight = True

    def statistics(self) -> dict:
        """Counters of the cyclic exchange.

        Returns
        -------
        dict
            The reads' ``reads``, ``fresh``, ``stale``, ``writes`` and ``errors``
            (:class:`HardwareInterface`); the frames': ``cycles`` (frames received or due),
            ``frames_fresh``, ``frames_stale`` (= ``lost_frames`` + ``wkc_errors`` +
            ``repeated_samples`` + ``ambiguous_samples``: with DC, a frame whose sample is of a
            SYNC0 already read, or that passed the drives within ``input_guard_ns`` after a SYNC0),
            ``lost_frames_descheduled`` (those of ``lost_frames`` lost in a receive this thread spent
            :data:`DESCHEDULED_NS` or more off the CPU: preempted, in interrupts or stolen by a
            hypervisor, so that the reply may have come in time and found no one polling: a busy host,
            not the network), ``unread_frames`` (a frame sent and never read), ``reads_without_frame``,
            ``saturated`` (torque commands clipped), ``mode_sdo_refused``, ``failed_disables`` (a
            failed activation whose clean-up also failed), ``error_code_reads_failed`` (a faulted
            drive's 0x603F that could not be read by SDO: the fault is reported without its code, and
            its message says why), ``expected_wkc``,
            ``last_wkc``, ``torque_limit_permille``, ``distributed_clocks`` and ``dc_phase_ns`` (phase
            of the last frame's DC time to SYNC0, in [−period/2, period/2), or None); with pysoem also
            ``drives`` (each slave's name), ``emergencies`` (the first ones: drive, error code and
            register), ``bus`` (SOEM's socket made non-blocking, 0x1C32/0x1C33 refused, the
            EtherCAT state and AL status code of each slave at close).
        """
        out = {**self._stats, "cycles": self._cycle, "last_wkc": self._last_wkc,
               "torque_limit_permille": list(self.torque_limit), **self._image_figures()}
        if isinstance(self._bus, PysoemBus):
            out.update({"drives": self._bus.names, "emergencies": list(self._bus.emergencies)[:20],
                        "bus": dict(self._bus.report)})
        return out

    def _image_figures(self) -> dict:
        """The process image's ``expected_wkc``, ``distributed_clocks`` and ``dc_phase_ns`` (those it
        had at :meth:`close` once closed; None before the bus is started)."""
        if self._image is None:
            return self._closed_image or {
                "expected_wkc": None, "distributed_clocks": False, "dc_phase_ns": None}
        dc = self._image.dc_time_ns
        phase = None
        if dc is not None:
            phase = (dc - self._shift_ns + self._period_ns // 2) % self._period_ns - self._period_ns // 2
        return {"expected_wkc": self._image.expected_wkc, "distributed_clocks": dc is not None,
                "dc_phase_ns": phase}


def _per_drive(value, n: int, name: str) -> list:
    if isinstance(value, (PdoMapping, int, np.integer)):
        return [value] * n
    values = list(value)
    if len(values) != n:
        raise ValueError(f"{name} needs one value per drive ({n}), got {len(values)}")
    return values


def _sleep_until(t: float) -> float:
    """Sleep until monotonic time ``t`` (s); return the tick to count the next period from."""
    now = time.monotonic()
    if t > now:
        time.sleep(t - now)
        return t
    return now
