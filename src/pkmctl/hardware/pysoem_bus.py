"""The EtherCAT network over pysoem (SOEM): the :class:`~pkmctl.hardware.ethercat_bus.Bus` of real
drives.

ETG.1000.6 (EtherCAT application layer): the EtherCAT state machine INIT → PRE-OP → SAFE-OP → OP,
the AL status codes reported when a slave refuses a state, CoE SDO transfers; ETG.1020 / CiA 301:
distributed clocks (SYNC0 at the robot period, sync mode 0x1C32/0x1C33 = 2).

SOEM's receive. SOEM waits for a frame in ``recv`` on a socket whose 1 µs receive timeout Linux
rounds up to a scheduler tick (4 ms at ``HZ=250``), so a frame that never comes back stalled
``receive_processdata`` 6–10 ms whatever its timeout (measured). :class:`PysoemBus` sets SOEM's
socket non-blocking once it is open: SOEM then polls until the timeout, and a lost frame costs the
receive timeout (200 µs by default), no more.
"""

from __future__ import annotations

import os
import socket
import stat
import struct
import time
from collections import deque
from collections.abc import Iterator, Sequence
from contextlib import contextmanager

from pkmctl.hardware.cia402 import SdoAbortError
from pkmctl.hardware.ethercat_bus import ProcessImage, check_sizes, exchange
from pkmctl.hardware.interface import HardwareError

__all__ = ["PYSOEM_MISSING", "SDO_ATTEMPTS", "SYNC_MODE_DC_SYNC0", "PysoemBus", "PysoemImage", "esm_label",
           "import_pysoem"]

PYSOEM_MISSING = "the ethercat backend needs pysoem: pip install 'pkmctl[ethercat]'"


def import_pysoem():
    """Import pysoem, or raise HardwareError saying how to install it."""
    try:
        import pysoem
    except ImportError as exc:
        raise HardwareError(PYSOEM_MISSING) from exc
    return pysoem


_ESM_NAMES = {1: "INIT", 2: "PRE-OP", 3: "BOOT", 4: "SAFE-OP", 8: "OP"}


def esm_label(state: int) -> str:
    """Name of an EtherCAT state as SOEM reports it (low nibble; bit 4 = error flag).

    Parameters
    ----------
    state : int
        The state as SOEM gives it (``slave.state``).
    """
    name = _ESM_NAMES.get(state & 0x0F, f"state 0x{state & 0x0F:X}")
    return name + ("+ERROR" if state & 0x10 else "")


class PysoemImage:
    """:class:`ProcessImage` over a pysoem ``Master`` after ``config_map``.

    Parameters
    ----------
    master : pysoem.Master
    receive_timeout_us : int
        Timeout of ``receive_processdata``, µs.
    dc : bool
        True when the slaves run distributed clocks (the frame carries the DC system time).
    """

    def __init__(self, master, receive_timeout_us: int, dc: bool) -> None:
        self._master = master
        self._slaves = list(master.slaves)
        self._timeout = int(receive_timeout_us)
        self._dc = dc
        self.outputs = [bytearray(len(s.output)) for s in self._slaves]
        self.inputs = [s.input for s in self._slaves]
        self.expected_wkc = master.expected_wkc
        self.sent_ns = 0  # when the last frame was sent, ns (CLOCK_MONOTONIC)

    def send(self) -> None:
        """Copy the outputs into the IO map and ``send_processdata()``."""
        for slave, out in zip(self._slaves, self.outputs, strict=True):
            slave.output = bytes(out)
        self.sent_ns = time.monotonic_ns()
        self._master.send_processdata()

    def receive(self) -> int:
        """``receive_processdata(timeout)`` and copy each slave's inputs."""
        wkc = self._master.receive_processdata(self._timeout)
        self.inputs = [s.input for s in self._slaves]
        return wkc

    @property
    def dc_time_ns(self) -> int | None:
        """``Master.dc_time`` (ns, EtherCAT epoch) with DC, else None."""
        return int(self._master.dc_time) if self._dc else None


class PysoemBus:
    """:class:`Bus` over pysoem 1.1.

    Parameters
    ----------
    ifname : str
        Network interface.
    receive_timeout_us : int
        Timeout of ``receive_processdata``, µs.
    state_timeout : float
        Timeout of each EtherCAT state change, s.
    sync0_shift_ns : int
        SYNC0 shift, ns.
    """

    def __init__(self, ifname: str, *, receive_timeout_us: int = 200, state_timeout: float = 5.0,
                 sync0_shift_ns: int = 0) -> None:
        self.ifname = ifname
        self._receive_timeout_us = receive_timeout_us
        self._state_timeout = state_timeout
        self._sync0_shift_ns = sync0_shift_ns
        self._master = None
        self._pysoem = None
        self._dc = False
        self._names: list[str] = []
        self.emergencies: deque[dict] = deque(maxlen=100)
        self.report: dict = {"nonblocking_receive": False, "sync_mode_refused": 0, "sdo_retries": 0,
                             "emergencies": 0, "states_at_close": None}

    # ---- scan
    def open(self) -> int:
        """``Master.open(ifname)``, SOEM's socket non-blocking, ``config_init()``, each slave's own name
        and emergencies taken, wait for PRE-OP; return the slave count."""
        pysoem = self._pysoem = import_pysoem()
        master = pysoem.Master()
        before = _packet_sockets()
        try:
            master.open(self.ifname)
        except ConnectionError as exc:
            raise HardwareError(f"cannot open the network interface {self.ifname!r} ({exc}); raw EtherCAT "
                                "needs root or CAP_NET_RAW") from exc
        self._master = master
        self.report["nonblocking_receive"] = _nonblocking(_packet_sockets() - before)
        n = master.config_init()
        if n <= 0:
            raise HardwareError(f"no EtherCAT slave answers on {self.ifname}")
        self._names = _own_names(master.slaves)
        for slave in master.slaves:
            slave.add_emergency_callback(self._emergency)
        self._require_state(pysoem.PREOP_STATE)
        return n

    def _emergency(self, emcy) -> None:
        """A CoE emergency from a slave (received during an SDO): kept, with its error code."""
        self.report["emergencies"] += 1
        self.emergencies.append({"drive": int(emcy.slave_pos) - 1, "error_code": int(emcy.error_code),
                                 "error_register": int(emcy.error_reg)})

    @property
    def names(self) -> list[str]:
        """Every slave's name (:meth:`slave_name`), as found at :meth:`open`."""
        return list(self._names)

    def slave_name(self, slave: int) -> str:
        """The name in the slave's own SII (SOEM gives a slave of the same identity as an earlier one
        that one's name).

        Parameters
        ----------
        slave : int
            The slave's position on the bus, 0-based.
        """
        return self._names[slave] if slave < len(self._names) else self._master.slaves[slave].name

    # ---- SDO
    def sdo_read(self, slave: int, index: int, subindex: int) -> bytes:
        """``slaves[i].sdo_read(index, subindex)``, tried again when no answer came.

        Parameters
        ----------
        slave : int
            The slave's position on the bus, 0-based.
        index, subindex : int
            The object's index and subindex in the slave's object dictionary.
        """
        return self._sdo(slave, index, subindex, lambda s: s.sdo_read(index, subindex))

    def sdo_write(self, slave: int, index: int, subindex: int, data: bytes) -> None:
        """``slaves[i].sdo_write(index, subindex, data)``, tried again when no answer came.

        Parameters
        ----------
        slave : int
            The slave's position on the bus, 0-based.
        index, subindex : int
            The object's index and subindex in the slave's object dictionary.
        data : bytes
            The object's value, little-endian.
        """
        self._sdo(slave, index, subindex, lambda s: s.sdo_write(index, subindex, bytes(data)))

    def _sdo(self, slave: int, index: int, subindex: int, call):
        """One SDO transfer; a transfer SOEM gave up on for want of an answer (``WkcError``: a mailbox
        frame lost, or a slave that did not answer within SOEM's timeouts) or on an answer that was not
        its own (``PacketError``: an unexpected mailbox frame, e.g. one a busy host read late) is tried
        :data:`SDO_ATTEMPTS` times in all (counted). An upload or a download of a value is the same
        transfer the second time; an abort (``SdoError``) is the slave's answer and is not retried."""
        pysoem = self._pysoem
        for attempt in range(SDO_ATTEMPTS):
            try:
                with _sdo_errors(pysoem, slave, index, subindex):
                    return call(self._master.slaves[slave])
            except HardwareError as exc:
                again = isinstance(exc.__cause__, (pysoem.WkcError, pysoem.PacketError))
                if attempt + 1 == SDO_ATTEMPTS or not again:
                    raise
                self.report["sdo_retries"] += 1
        return None

    # ---- start
    def start(self, period_ns: int, outputs: Sequence[bytes], input_sizes: Sequence[int]) -> PysoemImage:
        """``config_dc()``, ``dc_sync()`` per slave, ``config_map()``, SAFE-OP, outputs, OP.

        Parameters
        ----------
        period_ns : int
            The cycle (SYNC0) period, ns.
        outputs : sequence of bytes
            Each slave's initial RxPDO (master → slave), in bus order, sent from SAFE-OP on.
        input_sizes : sequence of int
            The size each slave's TxPDO must have, bytes (checked against the mapping).
        """
        master, pysoem = self._master, self._pysoem
        self._dc = bool(master.config_dc())
        if self._dc:
            for i, slave in enumerate(master.slaves):
                self._sync_mode(i)
                slave.dc_sync(True, int(period_ns), self._sync0_shift_ns)
        try:
            master.config_map()
        except pysoem.ConfigMapError as exc:
            errors = "; ".join(_describe(e) for e in exc.error_list)
            raise HardwareError(f"config_map failed: {errors}") from exc
        self._require_state(pysoem.SAFEOP_STATE)
        image = PysoemImage(master, self._receive_timeout_us, self._dc)
        check_sizes([len(b) for b in image.inputs], [len(b) for b in image.outputs],
                    [len(b) for b in outputs], input_sizes)
        for buf, out in zip(image.outputs, outputs, strict=True):
            buf[:] = out
        self._go_operational(image)
        return image

    def _sync_mode(self, i: int) -> None:
        """0x1C32:01 and 0x1C33:01 = 2 (DC SYNC0), which many drives need before SAFE-OP; a drive that
        refuses them keeps its own (counted)."""
        for index in (0x1C32, 0x1C33):
            try:
                self.sdo_write(i, index, 1, struct.pack("<H", SYNC_MODE_DC_SYNC0))
            except SdoAbortError:
                self.report["sync_mode_refused"] += 1

    def ensure_operational(self, image: ProcessImage) -> None:
        """``read_state()``; acknowledge SAFE-OP+ERROR, then request OP again if any slave left it.

        Parameters
        ----------
        image : ProcessImage
            The process image :meth:`start` returned.
        """
        master, pysoem = self._master, self._pysoem
        if master.read_state() == pysoem.OP_STATE:
            return
        for i, slave in enumerate(master.slaves):
            if slave.state == pysoem.SAFEOP_STATE + pysoem.STATE_ERROR:
                slave.state = pysoem.SAFEOP_STATE + pysoem.STATE_ACK
                slave.write_state()
            elif slave.state & 0x0F < pysoem.SAFEOP_STATE:
                raise HardwareError(f"EtherCAT slave {i} ({self.slave_name(i)}) fell back to "
                                    f"{esm_label(slave.state)}: configure the robot again")
        self._go_operational(image)

    def _go_operational(self, image: ProcessImage) -> None:
        master, pysoem = self._master, self._pysoem
        exchange(image)
        master.state = pysoem.OP_STATE
        master.write_state()
        deadline = time.monotonic() + self._state_timeout
        while time.monotonic() < deadline:
            exchange(image)  # slaves need valid outputs to enter OP
            if master.state_check(pysoem.OP_STATE, 10_000) == pysoem.OP_STATE:
                return
        raise HardwareError("the EtherCAT slaves did not reach OP: " + self._state_report(pysoem.OP_STATE))

    def _require_state(self, state: int) -> None:
        if self._master.state_check(state, int(self._state_timeout * 1e6)) != state:
            raise HardwareError(f"the EtherCAT slaves did not reach {esm_label(state)}: "
                                + self._state_report(state))

    def _state_report(self, expected: int) -> str:
        master, pysoem = self._master, self._pysoem
        master.read_state()
        parts = [f"slave {i} ({self.slave_name(i)}) in {esm_label(s.state)}, AL status 0x{s.al_status:04X} "
                 f"({pysoem.al_status_code_to_string(s.al_status)})"
                 for i, s in enumerate(master.slaves) if s.state != expected]
        return "; ".join(parts) or "state check timed out"

    def close(self) -> None:
        """Request INIT (``state = INIT_STATE``, ``write_state()``) and ``close()``."""
        master, self._master = self._master, None
        if master is None:
            return
        try:
            master.read_state()
            self.report["states_at_close"] = [{"state": esm_label(s.state), "al_code": int(s.al_status)}
                                              for s in master.slaves]
            master.state = self._pysoem.INIT_STATE
            master.write_state()
        finally:
            master.close()


SDO_ATTEMPTS = 3
"""Times an SDO transfer without an answer is tried (:meth:`PysoemBus._sdo`)."""

SYNC_MODE_DC_SYNC0 = 2
"""0x1C32:01 / 0x1C33:01: synchronised with the distributed clocks' SYNC0 (ETG.1020)."""


def _packet_sockets() -> set[int]:
    """This process's file descriptors that are raw packet sockets (Linux; empty elsewhere)."""
    if not hasattr(socket, "AF_PACKET") or not os.path.isdir("/proc/self/fd"):
        return set()
    found = set()
    for name in os.listdir("/proc/self/fd"):
        try:
            fd = int(name)
            if not stat.S_ISSOCK(os.fstat(fd).st_mode):
                continue
            with socket.socket(fileno=os.dup(fd)) as s:
                if s.family == socket.AF_PACKET:
                    found.add(fd)
        except (OSError, ValueError):
            continue
    return found


def _nonblocking(fds: set[int]) -> bool:
    """Make SOEM's socket non-blocking (module docstring); whether exactly one was found and set."""
    for fd in fds:
        os.set_blocking(fd, False)
    return len(fds) == 1


def _own_names(slaves) -> list[str]:
    """Each slave's name from its own SII, read only for a slave whose vendor, product and revision an
    earlier one has (SOEM copied that one's)."""
    from pkmctl.hardware.sii import read_string

    names, seen = [], set()
    for slave in slaves:
        identity = (slave.man, slave.id, slave.rev)
        name = slave.name
        if identity in seen:
            try:
                name = read_string(slave.eeprom_read, 1) or name
            except Exception:  # noqa: BLE001 - an EEPROM that cannot be read: SOEM's name stays
                pass
        seen.add(identity)
        names.append(name)
    return names


@contextmanager
def _sdo_errors(pysoem, slave: int, index: int, subindex: int) -> Iterator[None]:
    """Turn pysoem's SDO exceptions into SdoAbortError (with the abort code) or HardwareError (an
    emergency raised in place of the SDO's result, when no callback took it, included)."""
    try:
        yield
    except pysoem.SdoError as exc:
        raise SdoAbortError(index, subindex, exc.abort_code, slave) from exc
    except (pysoem.WkcError, pysoem.MailboxError, pysoem.PacketError, pysoem.Emergency) as exc:
        where = f"drive {slave}: SDO 0x{index:04X}:{subindex:02X}"
        raise HardwareError(f"{where} failed: {_describe(exc)}") from exc


def _describe(exc: Exception) -> str:
    """One line for a pysoem exception (SdoError, MailboxError, PacketError, WkcError, Emergency)."""
    names = ("slave_pos", "index", "subindex", "abort_code", "error_code", "wkc")
    fields = [f"{k}={getattr(exc, k)!r}" for k in names if getattr(exc, k, None) is not None]
    desc = getattr(exc, "desc", None) or str(exc)
    return f"{type(exc).__name__}({', '.join(fields)}) {desc}".strip()
