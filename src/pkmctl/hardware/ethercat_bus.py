"""The EtherCAT network as the EtherCAT backend sees it, and its simulation.

Two abstractions: a :class:`Bus` does the acyclic work (scan, SDO, mapping, distributed clocks,
EtherCAT states, ETG.1000.6 / ETG.1020) and returns a :class:`ProcessImage` (one output and one
input byte buffer per slave, ``send()`` and ``receive()``), on which
:class:`~pkmctl.hardware.ethercat.EtherCATRobot` does the cyclic work only, so the same code runs
over pysoem (:class:`~pkmctl.hardware.pysoem_bus.PysoemBus`) and over the simulated drives of
:class:`~pkmctl.hardware.drive.SimulatedDrive` (:class:`SimulatedBus`, :class:`SimulatedImage`:
one LRW frame a cycle, working counter 3 per slave, lost frames and missed slaves on request).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import Protocol

from pkmctl.hardware.cia402 import SdoAbortError
from pkmctl.hardware.drive import SimulatedDrive
from pkmctl.hardware.interface import HardwareError

__all__ = ["EC_NOFRAME", "Bus", "ProcessImage", "SimulatedBus", "SimulatedImage", "check_sizes", "exchange"]

EC_NOFRAME = -1  # SOEM's working counter when no frame came back


class ProcessImage(Protocol):
    """The cyclic process data of the slaves, in bus order.

    Attributes
    ----------
    outputs : list of bytearray
        One RxPDO per slave (master → slave), written before :meth:`send`.
    inputs : list of bytes
        One TxPDO per slave (slave → master), as the last :meth:`receive` left them.
    expected_wkc : int
        The working counter of a frame every slave processed.
    sent_ns : int or None
        When the last frame was sent, on this host's ``CLOCK_MONOTONIC``, ns, where the drives' DC
        system time can be set against it (:meth:`pkmctl.hardware.ethercat.EtherCATRobot.robot_time`); None
        where it cannot (a simulated DC time that counts frames).
    """

    outputs: list[bytearray]
    inputs: list[bytes]
    expected_wkc: int
    sent_ns: int | None

    def send(self) -> None:
        """Send the outputs in one process-data frame."""

    def receive(self) -> int:
        """Receive the frame sent last, update :attr:`inputs`; return its working counter (−1: none)."""

    @property
    def dc_time_ns(self) -> int | None:
        """DC system time of the last frame received, ns (None without distributed clocks)."""


class Bus(Protocol):
    """The acyclic side of an EtherCAT network: scan, SDO, mapping, clocks and EtherCAT states.

    Attributes
    ----------
    emergencies : collections.deque of dict
        The last emergency (EMCY) messages the drives sent, oldest first, each ``{"drive": int,
        "error_code": int, ...}`` (empty on a bus whose drives send none).
    """

    emergencies: deque

    def open(self) -> int:
        """Open the network, scan it, bring every slave to PRE-OP; return the number of slaves."""

    def slave_name(self, slave: int) -> str:
        """The name a slave reports (0-based position).

        Parameters
        ----------
        slave : int
            The slave's position on the bus, 0-based.
        """

    def sdo_read(self, slave: int, index: int, subindex: int) -> bytes:
        """Upload one object; raise SdoAbortError or HardwareError.

        Parameters
        ----------
        slave : int
            The slave's position on the bus, 0-based.
        index, subindex : int
            The object's index and subindex in the slave's object dictionary.
        """

    def sdo_write(self, slave: int, index: int, subindex: int, data: bytes) -> None:
        """Download one object; raise SdoAbortError or HardwareError.

        Parameters
        ----------
        slave : int
            The slave's position on the bus, 0-based.
        index, subindex : int
            The object's index and subindex in the slave's object dictionary.
        data : bytes
            The object's value, little-endian.
        """

    def start(self, period_ns: int, outputs: Sequence[bytes], input_sizes: Sequence[int]) -> ProcessImage:
        """Map the process data, start DC at ``period_ns``, go SAFE-OP then OP sending ``outputs``.

        Parameters
        ----------
        period_ns : int
            The cycle (SYNC0) period, ns.
        outputs : sequence of bytes
            Each slave's initial RxPDO (master → slave), in bus order, sent from SAFE-OP on.
        input_sizes : sequence of int
            The size each slave's TxPDO must have, bytes (checked against the mapping).
        """

    def ensure_operational(self, image: ProcessImage) -> None:
        """Bring slaves that dropped out of OP back to OP (acknowledging errors).

        Parameters
        ----------
        image : ProcessImage
            The process image :meth:`start` returned.
        """

    def close(self) -> None:
        """Request INIT and release the network; safe to call twice."""


def exchange(image: ProcessImage) -> int:
    """Send the outputs and receive the frame back.

    Parameters
    ----------
    image : ProcessImage

    Returns
    -------
    int
        Its working counter.
    """
    image.send()
    return image.receive()


def check_sizes(inputs: Sequence[int], outputs: Sequence[int], rx: Sequence[int], tx: Sequence[int]) -> None:
    """Check the process-data sizes the bus mapped against those the robot packs.

    Parameters
    ----------
    inputs, outputs : sequence of int
        Bytes per slave in the bus's process image.
    rx, tx : sequence of int
        Bytes per slave of the robot's RxPDO and TxPDO.
    """
    for i, (got_in, got_out, want_rx, want_tx) in enumerate(zip(inputs, outputs, rx, tx, strict=True)):
        if (got_in, got_out) != (want_tx, want_rx):
            raise HardwareError(f"drive {i}: the bus mapped {got_out} output and {got_in} input bytes, "
                                f"the PDO mapping has {want_rx} RxPDO and {want_tx} TxPDO bytes")


class SimulatedImage:
    """:class:`ProcessImage` over :class:`SimulatedDrive` objects.

    A frame sent is processed by every drive at once; the inputs it brings back were latched
    ``latency`` cycles earlier (1, as a DC-synchronised slave that latches its inputs at SYNC0).

    Parameters
    ----------
    drives : sequence of SimulatedDrive
    period_ns : int
        Cycle time, ns (the DC time advances by it at each frame; a frame passes the drives
        :attr:`phase_ns` after its SYNC0, half a period unless set).
    latency : int
        Cycles between a drive processing its outputs and the master seeing the result (≥ 0).
    dc : bool
        Report a DC system time.
    """

    def __init__(self, drives: Sequence[SimulatedDrive], period_ns: int, latency: int, dc: bool) -> None:
        self._drives = list(drives)
        self._period_ns, self._dc = period_ns, dc
        current = [d.tx() for d in self._drives]
        self._latched = [deque([tx] * latency) for tx in current]
        self.outputs = [bytearray(d.mapping.rx_size) for d in self._drives]
        self.inputs = current
        self.expected_wkc = 3 * len(self._drives)  # LRW: +1 read, +2 write per slave
        self._frames: deque[tuple[list[bytes], int] | None] = deque()
        self._lose = 0
        self._miss: dict[int, int] = {}
        self._sent = 0
        self._dc_time = 0
        self.phase_ns = period_ns // 2
        """When the frames pass the drives after SYNC0, ns (set it to send them late)."""
        self.sent_ns = None  # its DC time counts frames: nothing on the host's clock to set it against

    def send(self) -> None:
        """Deliver the outputs to every drive (unless the frame is lost or a slave misses it)."""
        self._sent += 1
        if self._lose:
            self._lose -= 1
            self._frames.append(None)
            return
        replies, wkc = [], 0
        for i, (drive, out) in enumerate(zip(self._drives, self.outputs, strict=True)):
            if self._miss.get(i, 0):
                self._miss[i] -= 1
                replies.append(self.inputs[i])
                continue
            self._latched[i].append(drive.exchange(bytes(out)))
            replies.append(self._latched[i].popleft())
            wkc += 3
        self._frames.append((replies, wkc))

    def receive(self) -> int:
        """The frame sent first and not yet received: its working counter, −1 if lost or none."""
        if not self._frames:
            return EC_NOFRAME
        frame = self._frames.popleft()
        if frame is None:
            return EC_NOFRAME
        self.inputs, wkc = frame
        self._dc_time = self._sent * self._period_ns + self.phase_ns
        return wkc

    @property
    def dc_time_ns(self) -> int | None:
        """Simulated DC time: frames sent × period + :attr:`phase_ns`, ns (None without DC)."""
        return self._dc_time if self._dc else None

    def lose_frames(self, n: int = 1) -> None:
        """The next ``n`` frames are lost: no drive sees them, ``receive()`` returns −1.

        Parameters
        ----------
        n : int, optional
            How many frames (added to those still to lose).
        """
        self._lose += n

    def miss(self, slave: int, n: int = 1) -> None:
        """Slave ``slave`` does not process the next ``n`` frames: the working counter is 3 short.

        Parameters
        ----------
        slave : int
            The slave's position on the bus, 0-based.
        n : int, optional
            How many frames (added to those it still misses).
        """
        self._miss[slave] = self._miss.get(slave, 0) + n


class SimulatedBus:
    """:class:`Bus` over :class:`SimulatedDrive` objects (SDO goes to their object dictionaries).

    The simulated slaves have no EtherCAT state machine: once started they stay in OP.

    Parameters
    ----------
    drives : sequence of SimulatedDrive
        In bus order.
    latency : int
        See :class:`SimulatedImage`.
    dc : bool
        Simulate distributed clocks (a DC system time in each frame).
    """

    def __init__(self, drives: Sequence[SimulatedDrive], *, latency: int = 1, dc: bool = True) -> None:
        self.drives = list(drives)
        self.latency, self.dc = latency, dc
        self.image: SimulatedImage | None = None
        self.is_open = False
        self.emergencies: deque[dict] = deque(maxlen=100)  # simulated drives send no EMCY message

    def open(self) -> int:
        """Number of simulated drives."""
        self.is_open = True
        return len(self.drives)

    def slave_name(self, slave: int) -> str:
        """The drive's name.

        Parameters
        ----------
        slave : int
            The slave's position on the bus, 0-based.
        """
        return self.drives[slave].name

    def sdo_read(self, slave: int, index: int, subindex: int) -> bytes:
        """The drive's :meth:`~SimulatedDrive.sdo_read`, aborts tagged with the slave.

        Parameters
        ----------
        slave : int
            The slave's position on the bus, 0-based.
        index, subindex : int
            The object's index and subindex in the slave's object dictionary.
        """
        try:
            return self.drives[slave].sdo_read(index, subindex)
        except SdoAbortError as exc:
            raise SdoAbortError(index, subindex, exc.abort_code, slave) from None

    def sdo_write(self, slave: int, index: int, subindex: int, data: bytes) -> None:
        """The drive's :meth:`~SimulatedDrive.sdo_write`, aborts tagged with the slave.

        Parameters
        ----------
        slave : int
            The slave's position on the bus, 0-based.
        index, subindex : int
            The object's index and subindex in the slave's object dictionary.
        data : bytes
            The object's value, little-endian.
        """
        try:
            self.drives[slave].sdo_write(index, subindex, bytes(data))
        except SdoAbortError as exc:
            raise SdoAbortError(index, subindex, exc.abort_code, slave) from None

    def start(self, period_ns: int, outputs: Sequence[bytes], input_sizes: Sequence[int]) -> SimulatedImage:
        """A :class:`SimulatedImage` sized by the drives' mappings, checked against the robot's.

        Parameters
        ----------
        period_ns : int
            The cycle (SYNC0) period, ns.
        outputs : sequence of bytes
            Each slave's initial RxPDO (master → slave), in bus order, sent from SAFE-OP on.
        input_sizes : sequence of int
            The size each slave's TxPDO must have, bytes (checked against the mapping).
        """
        image = SimulatedImage(self.drives, period_ns, self.latency, self.dc)
        check_sizes([len(b) for b in image.inputs], [len(b) for b in image.outputs],
                    [len(b) for b in outputs], input_sizes)
        for buf, out in zip(image.outputs, outputs, strict=True):
            buf[:] = out
        self.image = image
        return image

    def ensure_operational(self, image: ProcessImage) -> None:
        """Nothing to do: simulated slaves do not leave OP.

        Parameters
        ----------
        image : ProcessImage
            The process image :meth:`start` returned.
        """

    def close(self) -> None:
        """Mark the bus closed."""
        self.is_open = False
        self.image = None
