"""Fault injection on the simulated robot's UDP packets (:class:`FaultInjector`, seeded): a drop
probability, a garbage probability (random bytes in place of the packet), a duplicate probability
(sent twice), a reorder probability (swapped with the next packet) and an added delay (every packet
released ``delay_ms`` later, in order, at the first sync after it is due). Every injected fault is
counted.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, fields

import numpy as np

from pkmctl.hardware.interface import HardwareError

__all__ = ["FaultConfig", "FaultInjector"]


@dataclass(frozen=True)
class FaultConfig:
    """What the fault injector does to the cyclic UDP packets.

    Parameters
    ----------
    drop : float
        Probability that a packet is lost.
    delay_ms : float
        Delay added to every packet, ms (released in order, at the first sync after it is due).
    duplicate : float
        Probability that a packet is sent twice.
    reorder : float
        Probability that a packet is swapped with the next one.
    garbage : float
        Probability that random bytes go in place of a packet.
    """

    drop: float = 0.0
    delay_ms: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    garbage: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise HardwareError(f"fault injection {f.name} must be a finite number, got {v!r}")
            if f.name == "delay_ms":
                if not 0 <= v <= 10_000:
                    raise HardwareError(f"fault injection delay_ms must be in [0, 10000] ms, got {v}")
            elif not 0 <= v <= 1:
                raise HardwareError(f"fault injection {f.name} is a probability in [0, 1], got {v}")

    @property
    def active(self) -> bool:
        """Whether any fault is injected."""
        return any(getattr(self, f.name) for f in fields(self))


class FaultInjector:
    """Drops, damages, duplicates, swaps and delays packets, from a seeded generator.

    Each packet draws four uniform numbers (drop, garbage, duplicate, reorder), so a seed gives the
    same faults on the same traffic. A dropped packet is gone; a garbage packet is replaced by
    random bytes (and neither duplicated nor swapped); a duplicated one is queued twice; a swapped
    one is held and queued right after the next packet that is neither dropped nor garbage (or
    released alone after ``hold_ns``). Every packet is released ``delay_ms`` after it was pushed, in
    order.

    Parameters
    ----------
    config : FaultConfig
        The probabilities and the delay.
    rng : numpy.random.Generator
        The random source.
    hold_ns : int
        Longest time a packet waits for the packet it is swapped with, ns.
    """

    def __init__(self, config: FaultConfig, rng: np.random.Generator, hold_ns: int = 10_000_000):
        self.config = config
        self._rng = rng
        self._delay_ns = round(config.delay_ms * 1e6)
        self._hold_ns = int(hold_ns)
        self._queue: deque = deque()
        self._held: tuple | None = None
        self.counts = dict.fromkeys(("packets", "dropped", "garbage", "duplicated", "reordered", "delayed"),
                                    0)

    def push(self, data: bytes, address, now: int) -> None:
        """Submit one packet for ``address`` at time ``now`` (ns).

        Parameters
        ----------
        data : bytes
            The packet.
        address
            Where it goes (a socket address), handed back with it by :meth:`due`.
        now : int
            The time it is pushed, ns (monotonic clock).
        """
        c, cfg = self.counts, self.config
        c["packets"] += 1
        r = self._rng.random(4)
        if r[0] < cfg.drop:
            c["dropped"] += 1
            return
        release = now + self._delay_ns
        if self._delay_ns:
            c["delayed"] += 1
        if r[1] < cfg.garbage:
            c["garbage"] += 1
            size = int(self._rng.integers(1, 2 * len(data) + 1))
            self._queue.append((release, self._rng.bytes(size), address))  # a held packet waits on
            return
        items = [(release, data, address)]
        if r[2] < cfg.duplicate:
            c["duplicated"] += 1
            items.append((release, data, address))
        if self._held is None and r[3] < cfg.reorder:
            self._held = (now, items)
            return
        self._enqueue(items)

    def _enqueue(self, items: list) -> None:
        self._queue.extend(items)
        if self._held is not None:
            self.counts["reordered"] += 1
            self._queue.extend(self._held[1])
            self._held = None

    def due(self, now: int) -> list:
        """The packets to deliver at ``now`` (ns), in order, as ``(data, address)``.

        Parameters
        ----------
        now : int
            The time, ns (the clock of :meth:`push`).
        """
        if self._held is not None and now - self._held[0] > self._hold_ns:
            self._queue.extend(self._held[1])
            self._held = None
        out = []
        while self._queue and self._queue[0][0] <= now:
            _, data, address = self._queue.popleft()
            out.append((data, address))
        return out
