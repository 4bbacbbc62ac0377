"""The ``shm`` backend: a simulated robot in another process on this host, through shared memory.

The robot (``python -m pkmctl.hardware.robot_sim SCENARIO --shm NAME``) owns the block
``/dev/shm/NAME`` (:class:`~pkmctl.hardware.protocol.ShmLayout`) and runs on its own clock; it
publishes feedback ``k`` at its sync ``t_k`` and applies, from sync ``k + 1``, the last command
written before it (one period of delay, as a CiA 402 drive in cyclic synchronous torque mode).

:class:`ShmRobot` is the controller's side (:class:`~pkmctl.hardware.interface.HardwareInterface`,
``Capabilities(paced=True, robot_time=True)``: the runtime keeps time, aligned on the robot's syncs;
the robot does not wait for it):

* :meth:`~ShmRobot.configure` attaches to the block (without handing it to Python's resource tracker,
  which would remove the robot's memory when this process ends), checks its header against the
  drives and the period, checks that the robot runs, and takes the exclusive ``flock`` of
  :func:`~pkmctl.hardware.protocol.shm_lock_path` for the controller's whole life (the kernel drops it
  when the process dies, even killed), so a second controller is refused;
* :meth:`~CyclicClient.read` is a sequence-locked copy of the feedback block, **fresh** when its
  counter is newer than the last one read (stale reads are counted);
* :meth:`~CyclicClient.write` is a sequence-locked write of the command block: the counter answered
  (that of the last feedback read), the time, this process's pid, *enable operation* and the torques;
* :meth:`~CyclicClient.on_activate` and :meth:`~CyclicClient.on_deactivate` step every drive through
  the CiA 402 state machine (:class:`~pkmctl.hardware.sequencer.Sequencer`), one controlword per robot
  period, with zero torque, within a timeout; activation resets a fault (e.g. the robot's watchdog
  tripped when a previous controller died);
* :meth:`~CyclicClient.robot_time` is the robot's period-0 sync time on ``CLOCK_MONOTONIC``, so that
  the runtime can set its deadlines at the robot's syncs plus a phase.

:class:`CyclicClient` holds what the ``shm`` and ``udp`` backends share: the drive stepping, freshness
and the sample's fields (the life cycle is :class:`~pkmctl.hardware.interface.HardwareInterface`'s).
"""

from __future__ import annotations

import fcntl
import os
import time
from abc import abstractmethod

import numpy as np

from pkmctl.clock import now_ns
from pkmctl.hardware.cia402 import CONTROLWORDS, Command, DriveStateError, State, decode_state
from pkmctl.hardware.interface import (
    Capabilities,
    Feedback,
    HardwareError,
    HardwareInfo,
    HardwareInterface,
    Lifecycle,
)
from pkmctl.hardware.protocol import ProtocolError, ShmLayout, seqlock_read, seqlock_write, shm_lock_path
from pkmctl.hardware.sequencer import FAULT_STATES, Sequencer

__all__ = ["CyclicClient", "ENABLE_OPERATION", "QUICK_STOP", "SEQLOCK_RETRIES", "ShmRobot"]

ENABLE_OPERATION = CONTROLWORDS[Command.ENABLE_OPERATION]
"""The controlword written with every torque while active (0x0F, holds *operation enabled*)."""

QUICK_STOP = CONTROLWORDS[Command.QUICK_STOP]
"""The controlword of a category 0 stop (0x02): the drives brake by themselves, then disable."""

SEQLOCK_RETRIES = 20
"""Reads of a sequence-locked block before the read counts as torn (stale)."""


class CyclicClient(HardwareInterface):
    """The controller's side of a simulated robot: the CiA 402 stepping, freshness, the sample's fields.

    A backend provides ``_receive()`` (update the newest sample from the robot, without blocking),
    ``_send(controlwords, torque, counter)`` (one command), ``on_configure``, ``on_close`` and
    ``where`` (the robot's address, for messages).

    Parameters
    ----------
    info : HardwareInfo
        The drives (one per joint), the robot's period (s) and, optionally, the identity the robot
        must have (:func:`pkmctl.hardware.protocol.robot_identity` of the controller's scenario):
        checked against what the robot says it is in :meth:`configure`, before anything is enabled.
    state_timeout : float
        Longest activation or deactivation, s.

    Attributes
    ----------
    torque_applied : ndarray, shape (n,)
        The torque the robot applies over the period of the newest sample, joint-side N·m.
    fault_code : int or None
        The robot's error code in the newest sample (None when the transport does not carry it).
    enabled_at : int or None
        The robot counter of the sample in which :meth:`activate` saw every drive enabled.
    """

    capabilities = Capabilities(paced=True, robot_time=True)
    where = "the robot"
    command_delay = 1
    """Periods between a sample and the torque answering it acting (cyclic synchronous torque)."""

    def __init__(self, info: HardwareInfo, state_timeout: float = 2.0):
        super().__init__(info)
        self._period_ns = round(self.period * 1e9)
        if self.n_joints < 1 or not self._period_ns > 0:
            raise HardwareError(f"a robot needs at least one drive and a positive period, got "
                                f"{self.n_joints} drives and {info.period!r} s")
        if not state_timeout > 0:
            raise HardwareError(f"state_timeout must be positive, got {state_timeout!r} s")
        self.state_timeout = float(state_timeout)
        self._counter = -1
        self._timestamp = 0
        self._delivered = -1
        self._counts = np.zeros(self.n_joints, dtype=np.int64)
        self._status = np.zeros(self.n_joints, dtype=np.int64)
        self.torque_applied = np.zeros(self.n_joints)
        self.fault_code: int | None = None
        self.enabled_at: int | None = None
        self._zero = np.zeros(self.n_joints)
        self.identity = info.identity

    # ---- backend hooks
    @abstractmethod
    def _receive(self) -> None:
        """Update the newest sample from the robot, without blocking."""

    @abstractmethod
    def _send(self, controlwords, torque: np.ndarray, counter: int) -> None:
        """Send one command: controlwords, joint-side torques (N·m), the feedback counter answered."""

    # ---- life cycle
    def on_activate(self) -> None:
        """Enable every drive: fault reset if needed, then shutdown → switch on → enable operation.

        One controlword per robot period, with zero torque. The sample in which every drive is first
        seen enabled is left unread, so the runtime's first :meth:`read` returns it.

        Raises
        ------
        DriveStateError
            A drive faults again after its fault was reset, or the drives are not enabled within
            ``state_timeout`` (naming the drive and its state).
        HardwareError
            The robot sends no feedback.
        """
        self._drive_to(State.OPERATION_ENABLED)
        self.enabled_at = self._counter

    def on_deactivate(self) -> None:
        """Torque off and every drive to *switch on disabled* (faults are reset)."""
        self._drive_to(State.SWITCH_ON_DISABLED)

    def _drive_to(self, target: State) -> None:
        """Step every drive toward ``target``: one command per new sample, until settled or timeout."""
        deadline = time.monotonic() + self.state_timeout
        sequencer = Sequencer(self.n_joints, target, self.where, self._describe_now,
                              lambda i: self.fault_code)
        answered = None
        while True:
            self._receive()
            if self._counter >= 0 and self._counter != answered:
                states = self._states()
                if not sequencer.late(states):
                    return
                if target is State.OPERATION_ENABLED:
                    sequencer.check_faults(states)
                self._send(sequencer.controlwords(states), self._zero, self._counter)
                answered = self._counter
            if time.monotonic() > deadline:
                if answered is None:
                    raise HardwareError(f"{self.where} sent no feedback within {self.state_timeout:g} s")
                raise sequencer.timeout_error(self._states(), self.state_timeout)
            time.sleep(self.period / 4)

    def _states(self) -> list[State | None]:
        return [decode_state(int(s)) for s in self._status]

    def _describe_now(self, i: int) -> str:
        return self._describe(i, decode_state(int(self._status[i])))

    def _describe(self, i: int, state: State | None) -> str:
        text = (f"drive {i} is {state.label}" if state is not None
                else f"drive {i} has an invalid statusword 0x{int(self._status[i]):04X}")
        if state in FAULT_STATES and self.fault_code:
            text += f" (error code 0x{self.fault_code:04X})"
        return text

    def check_identity(self, robot: dict) -> None:
        """Refuse a robot that is not the one the controller's scenario describes.

        Parameters
        ----------
        robot : dict
            What the robot says it is: ``kind``, ``robot_hash`` (and the joints, encoder and gear,
            checked by the backend).

        Raises
        ------
        HardwareError
            Naming what differs.
        """
        want = self.identity
        if not want:
            return
        if robot.get("kind") != want["kind"]:
            kind = robot.get("kind") or "robot of unknown kind"
            raise HardwareError(f"{self.where} simulates a {kind}, the scenario a {want['kind']}: start "
                                "pkmctl robot-sim with the same scenario")
        if robot.get("robot_hash") != want["robot_hash"]:
            raise HardwareError(f"{self.where} simulates a {want['kind']} whose [robot] section differs from "
                                f"the scenario's (hash {robot.get('robot_hash')} against "
                                f"{want['robot_hash']}): start pkmctl robot-sim with the same scenario")

    def check_drives(self, cpr: int, gear: float) -> None:
        """Refuse drives whose encoder or gear is not the simulated robot's (direction 1, offset 0).

        Parameters
        ----------
        cpr : int
            The robot's encoder counts per motor revolution.
        gear : float
            The robot's gear ratio.
        """
        for i, d in enumerate(self.drives):
            if d.counts_per_rev != cpr or abs(d.gear_ratio - gear) > 1e-9:
                raise HardwareError(f"drive {i}: {self.where} has {cpr} counts/rev and gear {gear:g}, its "
                                    f"DriveConfig says {d.counts_per_rev} and {d.gear_ratio:g}")
            if d.direction != 1 or d.offset != 0:
                raise HardwareError(f"drive {i}: the simulated robot counts with direction 1 and offset 0, "
                                    f"its DriveConfig says {d.direction} and {d.offset}")

    # ---- cyclic interface
    def on_read(self, feedback: Feedback) -> bool:
        """Fill ``feedback`` with the robot's newest sample, without blocking.

        Parameters
        ----------
        feedback : Feedback
            Filled in place when the sample is newer than the last one read (``fresh``); left as it
            was, with ``fresh = False``, otherwise.

        Returns
        -------
        bool
            ``feedback.fresh``.

        Raises
        ------
        DriveStateError
            While active, when a fresh sample shows a drive out of *operation enabled* (e.g. the
            robot's watchdog faulted it); ``feedback`` is filled first.
        """
        self._receive()
        fresh = self._counter > self._delivered
        feedback.fresh = fresh
        if not fresh:
            return False
        self._delivered = self._counter
        feedback.counter = self._counter
        feedback.timestamp_ns = self._timestamp
        feedback.counts[:] = self._counts
        feedback.statusword[:] = self._status
        if self.lifecycle is Lifecycle.ACTIVE and not self.halting:
            self._check_enabled()
        return True

    def _check_enabled(self) -> None:
        for i, sw in enumerate(self._status):
            state = decode_state(int(sw))
            if state is not State.OPERATION_ENABLED:
                raise DriveStateError(f"{self.where}: drive {i} left operation enabled: "
                                      f"{self._describe(i, state)}", i, state, self.fault_code)

    def on_write(self, torque) -> None:
        """Send one torque per joint (joint-side N·m), applied by the robot from its next sync.

        Parameters
        ----------
        torque : array_like, shape (n_joints,)
            Joint-side torques, N·m (the robot saturates them to its ``tau_max``).

        Raises
        ------
        HardwareError
            A non-finite torque (not sent).
        """
        if self.halting:
            self._send([QUICK_STOP] * self.n_joints, self._zero, self._delivered)
            return
        tau = np.asarray(torque, dtype=float)
        if tau.shape != (self.n_joints,):
            raise HardwareError(f"torque must have shape ({self.n_joints},), got {tau.shape}")
        if not np.all(np.isfinite(tau)):
            raise HardwareError(f"non-finite torque command {tau.tolist()}: not sent")
        self._send([ENABLE_OPERATION] * self.n_joints, tau, self._delivered)

    def robot_time(self) -> int:
        """The robot's period-0 sync time, ns on its ``CLOCK_MONOTONIC``: sync ``k`` is at this + k·period.

        Raises
        ------
        HardwareError
            No sample has been received yet (configure first).
        """
        if self._counter < 0:
            raise HardwareError(f"no sample from {self.where} yet: configure() it first")
        return self._timestamp - self._counter * self._period_ns

    def statistics(self) -> dict:
        """Counters: ``reads``, ``fresh``, ``stale`` (no newer sample), ``writes``, and the backend's."""
        return {**self._stats, "counter": self._counter, "enabled_at": self.enabled_at}


class ShmRobot(CyclicClient):
    """The simulated robot ``NAME`` in another process of this host, through shared memory.

    Parameters
    ----------
    info : HardwareInfo or Scenario
        ``address`` the robot's shared-memory name (``robot_sim --shm NAME``); the drives, one per
        joint, whose encoder and gear must be the robot's (direction 1, offset 0); the controller's
        period, s, which must be the robot's; the identity the robot must have, if any.
    state_timeout : float
        Longest activation or deactivation, and wait for the robot's first samples, s.

    Notes
    -----
    :meth:`statistics` adds ``retries`` (sequence-lock re-reads) and ``torn`` (reads that never
    settled, counted stale) to the common counters.
    """

    def __init__(self, info, *, state_timeout: float = 2.0):
        info = self.info_of(info)
        super().__init__(info, state_timeout)
        self.name = info.address
        self.where = f"robot shm://{self.name}"
        self._layout = ShmLayout(self.n_joints)
        self._shm = None
        self._lock_fd: int | None = None
        self._fb = self._cmd = None
        self._pid = os.getpid()
        self._stats.update(retries=0, torn=0)

    # ---- configure
    def on_configure(self) -> None:
        """Attach to the robot's block, check it, claim it, and wait for it to run.

        Raises
        ------
        HardwareError
            No robot of that name, a header that does not match the drives or the period, another
            controller holding the robot, or a robot whose counter does not advance.
        """
        try:
            self._attach()
            self._check_header(ShmLayout.read_header(self._shm.buf))
            self._lock()
            self._repair_command_lock()
            self._wait_running()
        except ProtocolError as err:
            raise HardwareError(f"shared memory {self.name}: {err}") from None

    def on_error(self, call: str, error: BaseException) -> None:
        """A failed configuration releases the block and the lock (the robot stays free).

        Parameters
        ----------
        call : str
            The callback that raised: ``"configure"``, ``"activate"``, ``"read"``, ``"write"``,
            ``"deactivate"`` or ``"close"``.
        error : BaseException
            What it raised.
        """
        if call == "configure":
            self._release()

    def _attach(self) -> None:
        from multiprocessing import resource_tracker, shared_memory

        try:
            self._shm = shared_memory.SharedMemory(self.name)
        except FileNotFoundError:
            raise HardwareError(f"no simulated robot named {self.name}: start pkmctl robot-sim --shm "
                                f"{self.name}") from None
        except (OSError, ValueError) as err:
            raise HardwareError(f"cannot attach to shared memory {self.name}: {err}") from None
        # Python < 3.13 registers every attached block with the resource tracker, which unlinks it when
        # this process ends: the robot's memory is not ours to remove.
        resource_tracker.unregister(self._shm._name, "shared_memory")

    def _check_header(self, header: dict) -> None:
        name, n = self.name, self.n_joints
        self.check_identity(header)  # the robot's kind first: it explains a joint count that differs
        if header["n"] != n:
            raise HardwareError(f"robot {name} has {header['n']} joints, the controller {n}")
        if self._shm.size < self._layout.size:
            raise HardwareError(f"shared memory {name} is {self._shm.size} bytes, a {n}-joint robot needs "
                                f"{self._layout.size}")
        if header["period_ns"] != self._period_ns:
            raise HardwareError(f"robot {name} runs at a period of {header['period_ns'] / 1e6:g} ms, the "
                                f"controller at {self._period_ns / 1e6:g} ms")
        self.check_drives(header["counts_per_rev"], header["gear_ratio"])
        self._fb = self._layout.feedback_arrays(self._shm.buf)
        self._cmd = self._layout.command_arrays(self._shm.buf)

    def _lock(self) -> None:
        path = shm_lock_path(self.name)
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o600)
        except OSError as err:
            raise HardwareError(f"cannot open the lock file {path}: {err.strerror}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise HardwareError(f"robot {self.name} is already driven by another controller") from None
        self._lock_fd = fd

    def _repair_command_lock(self) -> None:
        """A controller killed inside a write leaves the command sequence odd; we are the only writer now."""
        head = self._cmd["head"]
        if int(head[0]) & 1:
            head[0] += 1

    def _wait_running(self) -> None:
        """Return once the robot's counter advances (a block left by a killed robot does not)."""
        deadline = time.monotonic() + self.state_timeout
        first = None
        while True:
            self._receive()
            if self._counter >= 0:
                if first is None:
                    first = self._counter
                elif self._counter != first:
                    return
            if time.monotonic() > deadline:
                raise HardwareError(f"robot {self.name} does not run (its feedback counter stays at "
                                    f"{self._counter}): restart pkmctl robot-sim --shm {self.name}")
            time.sleep(self.period / 4)

    # ---- transport
    def _receive(self) -> None:
        head = self._fb["head"]
        if int(head[0]) == 0:
            return  # nothing published yet
        for _ in range(SEQLOCK_RETRIES):
            value = seqlock_read(head, self._copy_feedback, retries=1)
            if value is not None:
                break
            self._stats["retries"] += 1
        else:
            self._stats["torn"] += 1
            return
        counter, timestamp, counts, status, torque, fault = value
        if counter < self._counter:
            return
        self._counter, self._timestamp, self.fault_code = counter, timestamp, fault
        self._counts, self._status, self.torque_applied = counts, status, torque

    def _copy_feedback(self):
        fb = self._fb
        head = fb["head"]
        return (int(head[1]), int(head[2]), fb["counts"].copy(), fb["status"].copy(), fb["torque"].copy(),
                int(fb["fault"][0]))

    def _send(self, controlwords, torque: np.ndarray, counter: int) -> None:
        cmd = self._cmd

        def write():
            cmd["head"][1] = counter
            cmd["head"][2] = now_ns()
            cmd["head"][3] = self._pid
            cmd["control"][:] = controlwords
            cmd["torque"][:] = torque

        seqlock_write(cmd["head"], write)

    # ---- close
    def on_close(self) -> None:
        """Release the lock and the mapping."""
        self._release()

    def _release(self) -> None:
        self._fb = self._cmd = None
        if self._shm is not None:
            self._shm.close()
            self._shm = None
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None
