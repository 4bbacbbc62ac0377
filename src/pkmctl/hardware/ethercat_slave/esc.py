"""A line of emulated EtherCAT slave controllers (ESCs): registers, SyncManagers, FMMUs, DC, watchdog
and the EtherCAT state machine.

Each ESC is the register image of ETG.1000.4 (its reset values in :func:`reset_image`, the bytes
the master may write in :data:`WRITABLE`) plus 8 KiB of process RAM; :func:`.frames.process_frame`
moves the frames through it, compiled, and this module does what an ESC's application (its
microcontroller, behind the PDI) does between frames:

* the **EtherCAT state machine** (ETG.1000.6 §6.4, :meth:`Esc.request`): INIT → PRE-OP (the mailbox
  SyncManagers configured as the SII says, else AL status code 0x0016) → SAFE-OP (SM2 and SM3 sized
  for the PDO mapping, else 0x001D / 0x001E; the drive's synchronisation accepted, else its code) →
  OP (once an output buffer has arrived since SAFE-OP); any state down; BOOT refused (0x0013), an
  unknown state (0x0012) or any other step up (0x0011). A refusal sets the error flag (bit 4 of
  0x0130) and the code (0x0134); it stays until acknowledged (bit 4 of 0x0120);
* the **SM watchdog** (0x0400 divider, 0x0420 time; 100 ms by default): in OP, no output buffer
  for longer than that → SAFE-OP + error, code 0x001B, 0x0440 bit 0 cleared, 0x0442 counted;
* leaving OP with an error **deactivates the output SM by the PDI** (its PDI control bit 0, as an
  ESC's firmware does when it stops the outputs): the master's LRW then counts 2 less per drive
  until the error is acknowledged;
* the **mailbox** SyncManagers (SM0 master → slave, SM1 slave → master): a full SM0 is handed to
  the mailbox (:mod:`.mailbox`) and emptied; its replies go to SM1, one at a time, padded to the
  SM's length; SM1's repeat request (activate bit 1 toggled) puts the last reply back;
* the **SII EEPROM interface** (0x0502–0x050F): read (8 bytes, bit 6 of 0x0502 says so), write
  (with the write enable bit), reload; never busy;
* **distributed clocks**: each ESC's local clock is ``CLOCK_MONOTONIC`` plus a constant of its own;
  system time (0x0910) = local + offset (0x0920, written by the master); SYNC0 is active when the
  master sets 0x0981 bits 0 and 1, at start time 0x0990 + m · cycle 0x09A0 (:attr:`EscLine.sync0`).

What is not emulated: the second port (the line is closed at the last ESC), forwarding delays,
drift between the clocks (every ESC ticks on the host's clock), DC drift compensation (writes to
0x0910 are ignored), SYNC1, latch units, the PDI, bit-granular FMMUs, ESC error counters.
"""

from __future__ import annotations

import struct

import numpy as np

from pkmctl.hardware.ethercat_slave import frames
from pkmctl.hardware.ethercat_slave.frames import (
    EV_AL,
    EV_DC,
    EV_EEPROM,
    EV_MBX_IN,
    EV_MBX_OUT,
    EV_PD,
    EV_SM,
    MEM_SIZE,
    REGISTERS,
)

__all__ = ["INIT", "PREOP", "BOOT", "SAFEOP", "OP", "ERROR", "AL_CODES", "WRITABLE", "Esc", "EscLine",
           "frame_benchmark", "reset_image", "state_label"]

INIT, PREOP, BOOT, SAFEOP, OP = 1, 2, 3, 4, 8
ERROR = 0x10
"""The error flag of AL status (0x0130) and the acknowledge bit of AL control (0x0120)."""

AL_CODES = {
    0x0000: "no error",
    0x0011: "invalid requested state change",
    0x0012: "unknown requested state",
    0x0013: "bootstrap not supported",
    0x0016: "invalid mailbox configuration",
    0x0017: "invalid sync manager configuration",
    0x001A: "synchronization error",
    0x001B: "sync manager watchdog",
    0x001D: "invalid output configuration",
    0x001E: "invalid input configuration",
    0x0030: "invalid DC SYNC configuration",
    0x0035: "invalid DC sync cycle time",
}
"""AL status codes (ETG.1000.6 Table 11) this emulation sets."""

_STATES = {INIT: "INIT", PREOP: "PRE-OP", BOOT: "BOOT", SAFEOP: "SAFE-OP", OP: "OP"}


def state_label(status: int) -> str:
    """``"SAFE-OP+ERROR"``: an AL status (0x0130) in words.

    Parameters
    ----------
    status : int
        The AL status: the state in the low nibble, the error flag.
    """
    return _STATES.get(status & 0x0F, f"state {status & 0x0F}") + ("+ERROR" if status & ERROR else "")


def _writable() -> np.ndarray:
    mask = np.zeros(REGISTERS, dtype=np.uint8)
    for lo, hi in ((0x0010, 0x0014), (0x0100, 0x0104), (0x0120, 0x0122), (0x0200, 0x0204),
                   (0x0300, 0x0310), (0x0400, 0x0402), (0x0410, 0x0412), (0x0420, 0x0422),
                   (0x0442, 0x0444), (0x0500, 0x0501), (0x0502, 0x0510), (0x0600, 0x0700),
                   (0x0800, 0x0880), (0x0900, 0x0904), (0x0920, 0x0930), (0x0930, 0x0938),
                   (0x0980, 0x0982), (0x0990, 0x0998), (0x09A0, 0x09A8)):
        mask[lo:hi] = 1
    for s in range(16):  # SM status and PDI control belong to the ESC
        mask[0x0805 + 8 * s] = mask[0x0807 + 8 * s] = 0
    return mask


WRITABLE = _writable()
"""1 for each register byte the master may write (ETG.1000.4 §6; the rest is read-only to it)."""

DL_STATUS_MIDDLE = 0x0A33
"""DL status (0x0110) of an ESC with an ESC behind it: PDI operational, watchdog fine, link and
communication on ports 0 and 1, both loops open."""
DL_STATUS_LAST = 0x0613
"""DL status of the last ESC of the line: port 0 open with communication, port 1 closed."""
WATCHDOG_DIVIDER = 0x09C2
"""0x0400 at reset: 2498 + 2 ticks of 40 ns = 100 µs."""
WATCHDOG_TIME = 0x03E8
"""0x0410 and 0x0420 at reset: 1000 × 100 µs = 100 ms."""
EEPROM_IDLE = 0x0040
"""0x0502 when idle: bit 6, reads return 8 bytes."""


def reset_image(mem: np.ndarray, sii: bytes, last: bool, dc: bool) -> None:
    """Put one ESC's registers in their state after power-on.

    Parameters
    ----------
    mem : ndarray of uint8, shape (MEM_SIZE,)
        The ESC's address space.
    sii : bytes
        Its SII image (words 0, 1 and 4 are loaded into 0x0140, 0x0150 and 0x0012).
    last : bool
        Whether it is the last ESC of the line.
    dc : bool
        Whether it has distributed clocks (ESC features 0x0008 bits 2 and 3).
    """
    mem[:] = 0
    image = memoryview(mem)

    def put(fmt: str, at: int, value: int) -> None:
        struct.pack_into(fmt, image, at, value)

    put("<B", 0x0000, 0x11)  # type
    put("<H", 0x0002, 0x0002)  # build
    put("<B", 0x0004, 8)  # FMMUs
    put("<B", 0x0005, 8)  # SyncManagers
    put("<B", 0x0006, (MEM_SIZE - REGISTERS) // 1024)  # process RAM, KiB
    put("<B", 0x0007, 0x0F)  # port descriptor: ports 0 and 1 MII
    put("<H", 0x0008, 0x000C if dc else 0x0000)  # features: DC, 64-bit DC
    put("<H", 0x0012, struct.unpack_from("<H", sii, 8)[0])  # station alias
    put("<I", 0x0100, 0x00000001)  # DL control
    put("<H", 0x0110, DL_STATUS_LAST if last else DL_STATUS_MIDDLE)
    put("<H", 0x0120, INIT)
    put("<H", 0x0130, INIT)
    put("<H", 0x0140, struct.unpack_from("<H", sii, 0)[0])  # PDI control, ESC configuration
    put("<H", 0x0150, struct.unpack_from("<H", sii, 2)[0])  # PDI configuration
    put("<H", 0x0400, WATCHDOG_DIVIDER)
    put("<H", 0x0410, WATCHDOG_TIME)
    put("<H", 0x0420, WATCHDOG_TIME)
    put("<H", 0x0440, 0x0001)
    put("<H", 0x0502, EEPROM_IDLE)


class Esc:
    """One ESC of the line: the application side of its registers (module docstring).

    Parameters
    ----------
    line : EscLine
        The line it is in.
    k : int
        Its position (0 = next to the master).
    sii : bytes
        Its SII image.
    mailbox : Mailbox
        Its mailbox protocol handler (:class:`~.mailbox.Mailbox`).
    drive : object
        Its application: ``rx_size`` and ``tx_size`` (the PDO mapping's bytes), ``sync_refusal(sync0)``
        (0 or the AL status code that refuses SAFE-OP), ``on_state(old, new)``.
    """

    def __init__(self, line: EscLine, k: int, sii: bytes, mailbox, drive):
        self.line, self.k = line, k
        self.mem = line.mem[k]
        self.sii = bytearray(sii)
        self.mailbox, self.drive = mailbox, drive
        self.outputs_since_safe_op = False
        self.transitions: list[tuple[int, int, int]] = []  # (from, to, AL status code)
        self.watchdog_trips = 0
        self._sm_shadow = bytes(self.mem[0x0800:0x0880])
        self._mbx_sm = tuple(struct.unpack_from("<HH", self.sii, 2 * w) for w in (0x18, 0x1A))

    # ---- registers
    def u16(self, at: int) -> int:
        """Register ``at`` as u16.

        Parameters
        ----------
        at : int
            The register's address (its low byte; little-endian).
        """
        return int(self.mem[at]) | int(self.mem[at + 1]) << 8

    def put16(self, at: int, value: int) -> None:
        """Set register ``at`` (u16).

        Parameters
        ----------
        at : int
            The register's address (its low byte; little-endian).
        value : int
            The value (its low 16 bits are written).
        """
        self.mem[at], self.mem[at + 1] = value & 0xFF, (value >> 8) & 0xFF

    @property
    def status(self) -> int:
        """AL status (0x0130): the state and the error flag."""
        return self.u16(0x0130)

    @property
    def state(self) -> int:
        """The EtherCAT state (INIT, PREOP, SAFEOP or OP)."""
        return self.status & 0x0F

    @property
    def al_code(self) -> int:
        """AL status code (0x0134)."""
        return self.u16(0x0134)

    def sm(self, n: int) -> tuple[int, int, int, int, int]:
        """SyncManager ``n``: ``(start, length, control, status, activate)``.

        Parameters
        ----------
        n : int
            The SyncManager (0–15; registers at ``0x0800 + 8n``).
        """
        start, length, ctrl, status, act = struct.unpack_from("<HHBBB", self.mem, 0x0800 + 8 * n)
        return start, length, ctrl, status, act

    @property
    def sync0(self) -> tuple[int, int] | None:
        """This ESC's SYNC0: ``(first pulse, cycle)`` in ns of ``CLOCK_MONOTONIC``, or None when it is not
        active (0x0981 bits 0 and 1, a cycle 0x09A0 > 0) or the ESC has no distributed clocks."""
        m = self.mem
        cycle = struct.unpack_from("<I", m, 0x09A0)[0]
        if not self.line.dc or m[0x0981] & 0x03 != 0x03 or cycle == 0:
            return None
        start = struct.unpack_from("<Q", m, 0x0990)[0]
        offset = struct.unpack_from("<q", m, 0x0920)[0]
        return start - offset - int(self.line.clock[self.k]), cycle

    def sm_enabled(self, n: int) -> bool:
        """Whether SM ``n`` is activated by the master and not deactivated by the PDI.

        Parameters
        ----------
        n : int
            The SyncManager (0–15).
        """
        b = 0x0800 + 8 * n
        return bool(self.mem[b + 6] & 1) and not self.mem[b + 7] & 1

    # ---- events of a frame
    def handle(self, events: int, now: int) -> None:
        """Do what the frame's ``events`` ask (SM changes first, then the EEPROM, the state, the
        mailbox, the outputs).

        Parameters
        ----------
        events : int
            :mod:`.frames` event bits.
        now : int
            The time, ns.
        """
        if events & EV_SM:
            self._sm_written()
        if events & EV_EEPROM:
            self._eeprom()
        if events & EV_AL:
            self.request(self.u16(0x0120), now)
        if events & EV_MBX_IN:
            self._mailbox_in()
        if events & EV_MBX_OUT:
            self._feed_mailbox()
        if events & EV_PD and self.state in (SAFEOP, OP):
            self.outputs_since_safe_op = True
            if self.state == SAFEOP and self.u16(0x0120) & 0x0F == OP and not self.status & ERROR:
                self.request(self.u16(0x0120), now)  # a pending SAFE-OP → OP
        if events & EV_DC:
            self.line.sync_changed = True

    # ---- the EtherCAT state machine
    def request(self, control: int, now: int) -> None:
        """The master wrote AL control ``control`` (0x0120): change state, or refuse with a code.

        Parameters
        ----------
        control : int
            Requested state (bits 0–3) and error acknowledge (bit 4).
        now : int
            The time, ns (OP starts the SM watchdog).
        """
        target, ack = control & 0x0F, bool(control & ERROR)
        cur, err = self.state, bool(self.status & ERROR)
        if err and not ack:
            if target < cur and target in (INIT, PREOP, SAFEOP):
                self._enter(target, now, keep_error=True)
            return
        if ack and err:
            self._set_status(cur, 0)
            if cur == SAFEOP:
                self._pdi_outputs(True)
        if target == cur:
            return
        if target not in _STATES:
            return self.refuse(0x0012)
        if target == BOOT:
            return self.refuse(0x0013)
        if target < cur:
            return self._enter(target, now)
        if (cur, target) == (INIT, PREOP):
            return self.refuse(0x0016) if not self._mailbox_configured() else self._enter(PREOP, now)
        if (cur, target) == (PREOP, SAFEOP):
            code = self._safe_op_refusal()
            return self.refuse(code) if code else self._enter(SAFEOP, now)
        if (cur, target) == (SAFEOP, OP):
            if self.outputs_since_safe_op:
                self._enter(OP, now)
            return  # else SAFE-OP until an output buffer arrives
        return self.refuse(0x0011)

    def refuse(self, code: int) -> None:
        """Stay in the state with the error flag and AL status code ``code``.

        Parameters
        ----------
        code : int
            The AL status code (0x0134) telling why the transition is refused.
        """
        self._set_status(self.state | ERROR, code)
        self.transitions.append((self.state, self.state, code))

    def fail(self, code: int, now: int) -> None:
        """An error in the slave (a lost synchronisation, a watchdog): down to SAFE-OP + error with
        ``code``, the outputs stopped (their SM deactivated by the PDI).

        Parameters
        ----------
        code : int
            AL status code.
        now : int
            The time, ns.
        """
        if self.state < SAFEOP:
            self.refuse(code)
            return
        old = self.state
        self._set_status(SAFEOP | ERROR, code)
        self._pdi_outputs(False)
        self.transitions.append((old, SAFEOP, code))
        self.drive.on_state(old, SAFEOP)

    def _set_status(self, status: int, code: int) -> None:
        self.put16(0x0130, status)
        self.put16(0x0134, code)

    def _enter(self, state: int, now: int, keep_error: bool = False) -> None:
        old = self.state
        error = self.status & ERROR if keep_error else 0
        self._set_status(state | error, self.al_code if keep_error else 0)
        if state <= PREOP:
            self.outputs_since_safe_op = False
            self._pdi_outputs(True)
        if state == INIT:
            self.mailbox.reset()
            for n in (0, 1):
                self.mem[0x0805 + 8 * n] &= 0xF7
        if state == SAFEOP and old == PREOP:
            self.outputs_since_safe_op = False
        if state == OP:
            self.line.pd_time[self.k] = now  # the watchdog's clock starts
            self.put16(0x0440, 1)
        self.transitions.append((old, state, 0))
        self.drive.on_state(old, state)

    def _pdi_outputs(self, on: bool) -> None:
        """Activate (the default) or deactivate by the PDI the SMs the master writes, but SM0."""
        for n in range(2, 8):
            b = 0x0800 + 8 * n
            if self.mem[b + 4] & 0x0C == 0x04 and self.mem[b + 4] & 0x03 != 0x02:
                self.mem[b + 7] = self.mem[b + 7] & 0xFE | (0 if on else 1)

    def _mailbox_configured(self) -> bool:
        (out_start, out_len), (in_start, in_len) = self._mbx_sm
        s0, s1 = self.sm(0), self.sm(1)
        return (bool(s0[4] & 1 and s1[4] & 1) and s0[:2] == (out_start, out_len)
                and s1[:2] == (in_start, in_len) and s0[2] & 0x0F == 0x06 and s1[2] & 0x0F == 0x02)

    def _safe_op_refusal(self) -> int:
        s2, s3 = self.sm(2), self.sm(3)
        if not (s2[4] & 1 and s2[1] == self.drive.rx_size and s2[2] & 0x0F == 0x04):
            return 0x001D
        if not (s3[4] & 1 and s3[1] == self.drive.tx_size and s3[2] & 0x0F == 0x00):
            return 0x001E
        return self.drive.sync_refusal(self.sync0)

    # ---- the SM watchdog
    def watchdog(self, now: int) -> bool:
        """Check the process data watchdog at ``now`` (ns); True when it expired now.

        Parameters
        ----------
        now : int
            The time, ns (the line's clock); the watchdog expires ``40 ns · (divider + 2) · 0x0420``
            after the last process data.
        """
        if self.status != OP or not self.mem[0x0814] & 0x40:
            return False
        ticks = self.u16(0x0420) * (self.u16(0x0400) + 2)
        if not ticks:
            return False
        if now - int(self.line.pd_time[self.k]) <= 40 * ticks:
            return False
        self.put16(0x0440, 0)
        self.mem[0x0442] = min(255, int(self.mem[0x0442]) + 1)
        self.watchdog_trips += 1
        self.fail(0x001B, now)
        return True

    # ---- SyncManagers and mailbox
    def _sm_written(self) -> None:
        old, new = self._sm_shadow, bytes(self.mem[0x0800:0x0880])
        self._sm_shadow = new
        for n in range(8):
            b = 8 * n
            if old[b:b + 5] != new[b:b + 5] or not new[b + 6] & 1:
                self.mem[0x0805 + 8 * n] &= 0xF7  # (re)configured or disabled: empty
            if n == 1 and (old[b + 6] ^ new[b + 6]) & 0x02 and new[b + 6] & 1:
                self._repeat()

    def _repeat(self) -> None:
        """SM1's repeat request: the last reply back in SM1, acknowledged in its PDI control bit 1."""
        last = self.mailbox.last_sent
        if last:
            self._put_sm1(last)
        b = 0x0808
        self.mem[b + 7] = self.mem[b + 7] & 0xFD | self.mem[b + 6] & 0x02

    def _mailbox_in(self) -> None:
        start, length = self.sm(0)[:2]
        message = bytes(self.mem[start:start + length])
        self.mem[0x0805] &= 0xF7
        self.mailbox.receive(message, self.state)
        self._feed_mailbox()

    def _feed_mailbox(self) -> None:
        if not self.sm_enabled(1) or self.mem[0x080D] & 0x08:
            return
        reply = self.mailbox.next_reply()
        if reply is not None:
            self._put_sm1(reply)

    def _put_sm1(self, message: bytes) -> None:
        start, length = self.sm(1)[:2]
        self.mem[start:start + length] = np.frombuffer(message[:length].ljust(length, b"\0"), dtype=np.uint8)
        self.mem[0x080D] |= 0x08

    def send_pending(self) -> None:
        """Move the next queued mailbox message (e.g. an emergency) into SM1 if it is empty."""
        self._feed_mailbox()

    # ---- EEPROM
    def _eeprom(self) -> None:
        control = self.u16(0x0502)
        command = (control >> 8) & 0x07
        word = struct.unpack_from("<I", self.mem, 0x0504)[0]
        if command == 1:
            chunk = bytes(self.sii[2 * word:2 * word + 8]).ljust(8, b"\xff")
            self.mem[0x0508:0x0510] = np.frombuffer(chunk, dtype=np.uint8)
        elif command == 2 and control & 0x0001 and 2 * word + 2 <= len(self.sii):
            self.sii[2 * word:2 * word + 2] = bytes(self.mem[0x0508:0x050A])
        self.put16(0x0502, EEPROM_IDLE)


_WARM_UP = frames.frame_bytes([frames.Datagram(frames.BRD, 0, 0, 0x0130, bytes(2), 0, True),
                               frames.Datagram(frames.LRW, 0, 0, 0, bytes(4), 0, True),
                               frames.Datagram(frames.FPWR, 0, 0x1001, 0x0120, bytes(2), 0, False)])


class EscLine:
    """The ESCs behind one network interface, in line order.

    Parameters
    ----------
    siis : sequence of bytes
        One SII image per ESC.
    mailboxes : sequence of Mailbox
        One mailbox handler per ESC.
    drives : sequence
        One application per ESC (see :class:`Esc`).
    dc : bool
        Whether the ESCs have distributed clocks.
    clock_spread_ns : int
        ESC ``k``'s local clock is ``CLOCK_MONOTONIC + k · clock_spread_ns`` (distinct clocks, as on
        a real line, so that the master's offsets are exercised).
    """

    def __init__(self, siis, mailboxes, drives, dc: bool = True, clock_spread_ns: int = 1_000_003):
        n = len(siis)
        self.n = n
        self.dc = dc
        self.mem = np.zeros((n, MEM_SIZE), dtype=np.uint8)
        self.clock = np.arange(n, dtype=np.int64) * int(clock_spread_ns)
        self.pd_count = np.zeros(n, dtype=np.int64)
        self.pd_time = np.zeros(n, dtype=np.int64)
        self.events = np.zeros(n, dtype=np.int64)
        self.scratch = np.zeros(2048, dtype=np.uint8)
        for k, sii in enumerate(siis):
            reset_image(self.mem[k], sii, k == n - 1, dc)
        self.escs = [Esc(self, k, sii, mbx, drive)
                     for k, (sii, mbx, drive) in enumerate(zip(siis, mailboxes, drives, strict=True))]
        self.sync_changed = False
        self.warm_up()

    def warm_up(self) -> None:
        """Run the compiled per-frame path once on copies (loaded or compiled now, not on a frame)."""
        frame = np.zeros(64, dtype=np.uint8)
        frame[:len(_WARM_UP)] = np.frombuffer(_WARM_UP, dtype=np.uint8)
        frames.process_frame(frame, len(_WARM_UP), self.mem.copy(), WRITABLE, self.clock.copy(),
                             self.pd_count.copy(), self.pd_time.copy(), self.events.copy(), self.scratch, 0)

    def process(self, frame: np.ndarray, length: int, now: int) -> int:
        """Pass one received frame through the line and do what it asked of the ESCs.

        Parameters
        ----------
        frame : ndarray of uint8
            The frame, modified in place into the reply.
        length : int
            Its length, bytes.
        now : int
            The time it is processed at, ns.

        Returns
        -------
        int
            Datagrams processed (-1: not an EtherCAT frame; nothing to send back).
        """
        count = frames.process_frame(frame, length, self.mem, WRITABLE, self.clock, self.pd_count,
                                     self.pd_time, self.events, self.scratch, now)
        if count > 0 and self.events.any():
            for k in np.flatnonzero(self.events):
                events = int(self.events[k])
                self.events[k] = 0
                self.escs[k].handle(events, now)
        return count

    @property
    def sync0(self) -> tuple[int, int] | None:
        """SYNC0 of the first ESC (:attr:`Esc.sync0`), the line's clock."""
        return self.escs[0].sync0

    def system_time(self, k: int, now: int) -> int:
        """ESC ``k``'s DC system time at ``now`` (ns).

        Parameters
        ----------
        k : int
            The ESC's position (0 = next to the master).
        now : int
            The time, ns (the line's clock).
        """
        offset = struct.unpack_from("<q", self.mem[k], 0x0920)[0]
        return now + int(self.clock[k]) + offset

    def watchdog(self, now: int) -> int:
        """Check every ESC's SM watchdog; how many expired now.

        Parameters
        ----------
        now : int
            The time, ns (the line's clock).
        """
        return sum(esc.watchdog(now) for esc in self.escs)


class _Idle:
    """A drive application that only sizes the process data (for :func:`frame_benchmark`)."""

    def __init__(self, rx_size: int, tx_size: int):
        self.rx_size, self.tx_size = rx_size, tx_size

    def sync_refusal(self, sync0) -> int:
        return 0

    def on_state(self, old: int, new: int) -> None:
        pass


def frame_benchmark(n_drives: int = 2, count: int = 20_000, dc: bool = True) -> dict:
    """Time the per-frame path on a cycle's frame: an LRW over every drive's outputs and inputs, and
    with DC the FRMW of the system time, through a line of ``n_drives`` ESCs in OP.

    Parameters
    ----------
    n_drives : int
        Drives in the line.
    count : int
        Frames timed.
    dc : bool
        With distributed clocks (the FRMW datagram).

    Returns
    -------
    dict
        ``median_us``, ``p99_us``, ``max_us`` of :meth:`EscLine.process` (frame in, reply ready),
        ``n_drives``, ``frames`` (timed), and ``wkc`` (the reply's working counter: 3 per drive).
    """
    import time

    from pkmctl.hardware.ethercat_slave.mailbox import Mailbox
    from pkmctl.hardware.pdo import PdoMapping
    from pkmctl.hardware.sii import SiiConfig, build

    mapping = PdoMapping()
    rx, tx = mapping.rx_size, mapping.tx_size
    siis = [build(SiiConfig(0, 0, 0, k + 1, "benchmark", mapping=mapping)) for k in range(n_drives)]
    line = EscLine(siis, [Mailbox(None) for _ in siis], [_Idle(rx, tx) for _ in siis], dc=dc)
    for k, m in enumerate(line.mem):
        struct.pack_into("<H", m, 0x0010, 0x1001 + k)
        struct.pack_into("<HHBBBB", m, 0x0810, 0x1100, rx, 0x64, 0, 1, 0)
        struct.pack_into("<HHBBBB", m, 0x0818, 0x1200, tx, 0x20, 0, 1, 0)
        struct.pack_into("<IHBBHBBB", m, 0x0600, rx * k, rx, 0, 7, 0x1100, 0, 2, 1)
        struct.pack_into("<IHBBHBBB", m, 0x0610, rx * n_drives + tx * k, tx, 0, 7, 0x1200, 0, 1, 1)
        struct.pack_into("<H", m, 0x0130, OP)
    size = (rx + tx) * n_drives
    items = [frames.Datagram(frames.LRW, 0, 0, 0, bytes(size), 0, dc)]
    if dc:
        items.append(frames.Datagram(frames.FRMW, 1, 0x1001, 0x0910, bytes(8), 0, False))
    raw = frames.frame_bytes(items)
    buffer = np.zeros(1536, dtype=np.uint8)
    times = np.empty(count, dtype=np.int64)
    for i in range(count):
        buffer[:len(raw)] = np.frombuffer(raw, dtype=np.uint8)
        t0 = time.perf_counter_ns()
        line.process(buffer, len(raw), time.monotonic_ns())
        times[i] = time.perf_counter_ns() - t0
    wkc = frames.datagrams(frames.ecat_payload(bytes(buffer[:len(raw)])))[0].wkc
    return {"n_drives": n_drives, "frames": count, "median_us": float(np.median(times)) / 1e3,
            "p99_us": float(np.percentile(times, 99)) / 1e3, "max_us": float(times.max()) / 1e3, "wkc": wkc}
