"""The master's side of CiA 402: the sequence that steers drives to a state, written once for every
backend that has drives (the simulated robots in this process, ``shm``, ``udp``, ``ethercat``).

:func:`next_controlword` walks the transition table of :mod:`pkmctl.hardware.cia402` toward a
target state: from *switch on disabled* to *operation enabled* the commands shutdown (0x06),
switch on (0x07) and enable operation (0x0F); from *fault* a fault reset (0x80, on a rising edge of
bit 7) first. :class:`Sequencer` applies it to every drive once per sample, tells which drives
have not settled yet, refuses a fault that occurs after a drive obeyed commands (a fault present when the
sequence starts is reset) and names each late drive when the sequence times out. How the
controlwords reach the drives and how long a backend waits is the backend's (its transport).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence

from pkmctl.hardware.cia402 import CONTROLWORDS, TRANSITIONS, Command, DriveStateError, State

__all__ = ["FAULT_STATES", "HOLD_CONTROLWORD", "Sequencer", "next_controlword"]

FAULT_STATES = (State.FAULT_REACTION_ACTIVE, State.FAULT)
"""The states a drive is in after a fault."""

#: States :func:`next_controlword` can steer to, and the controlword that holds each.
HOLD_CONTROLWORD: dict[State, int] = {
    State.SWITCH_ON_DISABLED: CONTROLWORDS[Command.DISABLE_VOLTAGE],
    State.READY_TO_SWITCH_ON: CONTROLWORDS[Command.SHUTDOWN],
    State.SWITCHED_ON: CONTROLWORDS[Command.SWITCH_ON],
    State.OPERATION_ENABLED: CONTROLWORDS[Command.ENABLE_OPERATION],
}

# Commands used to plan a path: fault reset is handled apart (edge), transition 16 depends on the
# drive's quick stop option code, and "switch on + enable operation" duplicates transition 3.
_PLANNING_EXCLUDED = (Command.FAULT_RESET, Command.SWITCH_ON_ENABLE_OPERATION)


def _first_commands() -> dict[tuple[State, State], Command]:
    """For every (state, target) pair, the first command of a shortest path through the table."""
    edges = [r for r in TRANSITIONS if isinstance(r.trigger, Command) and r.source is not None
             and r.trigger not in _PLANNING_EXCLUDED and r.number != 16]
    plan: dict[tuple[State, State], Command] = {}
    for target in HOLD_CONTROLWORD:
        first: dict[State, Command] = {}
        frontier = deque([target])
        while frontier:  # breadth-first search backwards from the target
            reached = frontier.popleft()
            for row in edges:
                if row.target is reached and row.source not in first and row.source is not target:
                    first[row.source] = row.trigger
                    frontier.append(row.source)
        plan.update({(source, target): command for source, command in first.items()})
    return plan


_FIRST_COMMAND = _first_commands()


def next_controlword(state: State | None, target: State, previous: int = 0) -> int:
    """The controlword to send this cycle to move a drive from ``state`` toward ``target``.

    Parameters
    ----------
    state : State or None
        The state the drive reports (None: its statusword is not valid yet).
    target : State
        Switch on disabled, ready to switch on, switched on or operation enabled.
    previous : int
        The controlword sent the previous cycle: in *fault* a fault reset (0x80) is sent only after a
        cycle with bit 7 low, so that the drive sees a rising edge.

    Returns
    -------
    int
        The controlword (0x6040). In *fault*: fault reset (transition 15) then onward. In *not ready
        to switch on* and *fault reaction active*, which only the drive leaves: disable voltage
        (0x00), harmless there and keeping bit 7 low. At the target: the command that holds it.
    """
    if target not in HOLD_CONTROLWORD:
        raise ValueError(f"cannot steer a drive to {target.label}")
    if state is None or state in (State.NOT_READY_TO_SWITCH_ON, State.FAULT_REACTION_ACTIVE):
        return CONTROLWORDS[Command.DISABLE_VOLTAGE]
    if state is State.FAULT:
        return 0x00 if previous & 0x80 else CONTROLWORDS[Command.FAULT_RESET]
    if state is target:
        return HOLD_CONTROLWORD[target]
    return CONTROLWORDS[_FIRST_COMMAND[(state, target)]]


class Sequencer:
    """Steers ``n`` drives to ``target``, one controlword per drive per sample.

    Parameters
    ----------
    n : int
        Drives.
    target : State
        Switch on disabled, ready to switch on, switched on or operation enabled.
    where : str
        The robot, in messages.
    describe : callable
        ``describe(i)``: drive ``i``'s state in words, for messages.
    error_code : callable, optional
        ``error_code(i)``: drive ``i``'s error code 0x603F, or None (carried by the errors raised).
    previous : sequence of int, optional
        The controlword each drive received last (default 0: bit 7 low).

    Attributes
    ----------
    previous : list of int
        The controlword of each drive sent last.
    """

    def __init__(self, n: int, target: State, where: str, describe: Callable[[int], str],
                 error_code: Callable[[int], int | None] | None = None,
                 previous: Sequence[int] | None = None):
        if target not in HOLD_CONTROLWORD:
            raise ValueError(f"cannot steer a drive to {target.label}")
        self.target, self.where = target, where
        self._describe, self._error_code = describe, error_code or (lambda i: None)
        self.previous = [0] * n if previous is None else [int(c) for c in previous]
        self._may_reset = [True] * n

    def _goal(self, ready: bool) -> State:
        """A drive not ``ready`` for operation (e.g. its mode display not yet CST) waits switched on."""
        if self.target is State.OPERATION_ENABLED and not ready:
            return State.SWITCHED_ON
        return self.target

    def controlwords(self, states: Sequence[State | None], ready: Sequence[bool] | None = None) -> list[int]:
        """The controlwords to send now, one per drive (kept as :attr:`previous`).

        Parameters
        ----------
        states : sequence of State or None
            Each drive's state (None: an invalid statusword).
        ready : sequence of bool, optional
            Whether each drive may be enabled (default: all).
        """
        for i, state in enumerate(states):
            goal = self._goal(True if ready is None else ready[i])
            self.previous[i] = next_controlword(state, goal, self.previous[i])
        return list(self.previous)

    def late(self, states: Sequence[State | None], ready: Sequence[bool] | None = None) -> list[int]:
        """The drives not yet at the target, or at it but not ready (none: the sequence is done).

        Parameters
        ----------
        states : sequence of State or None
            Each drive's state.
        ready : sequence of bool, optional
            Whether each drive may be enabled (default: all).
        """
        enabling = self.target is State.OPERATION_ENABLED
        return [i for i, s in enumerate(states)
                if s is not self.target or (enabling and ready is not None and not ready[i])]

    def check_faults(self, states: Sequence[State | None]) -> None:
        """Refuse a fault that occurred after the drive obeyed commands (one present at the start is
        reset by the sequence).

        Parameters
        ----------
        states : sequence of State or None
            Each drive's state.

        Raises
        ------
        DriveStateError
            Naming the drive, its state and its error code.
        """
        for i, state in enumerate(states):
            if state in FAULT_STATES and not self._may_reset[i]:
                text = f"drive {i} faulted while being brought to {self.target.label}: {self._describe(i)}"
                raise DriveStateError(f"{self.where}: {text}", i, state, self._error_code(i))
            if state not in (None, State.NOT_READY_TO_SWITCH_ON, *FAULT_STATES):
                self._may_reset[i] = False  # it obeys commands: a fault from now on is a new one

    def timeout_error(self, states: Sequence[State | None], seconds: float,
                      ready: Sequence[bool] | None = None) -> DriveStateError:
        """The error of a sequence that did not settle within ``seconds``, naming each late drive.

        Parameters
        ----------
        states : sequence of State or None
            Each drive's state.
        seconds : float
            The time it had, s.
        ready : sequence of bool, optional
            Whether each drive may be enabled (default: all).
        """
        late = self.late(states, ready)
        parts = "; ".join(self._describe(i) for i in late)
        first = late[0] if late else 0
        return DriveStateError(f"{self.where}: drives not {self.target.label} after {seconds:g} s: {parts}",
                               first, states[first], self._error_code(first))
