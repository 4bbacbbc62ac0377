"""The machine's own latency floor: how often a CPU is taken away from a program that only reads the clock.

A real-time period can be no more punctual than the CPU it runs on. :func:`spin_floor` measures that
floor the way ``hwlatdetect`` and ``cyclictest``'s busy mode do: a compiled loop that does nothing
but read ``CLOCK_MONOTONIC`` (through libc's ``clock_gettime``, no Python between two reads) for a
while, on one CPU, and records every gap between two consecutive reads longer than a threshold. A
gap is time the loop did not run: an interrupt, a kernel thread, or — on a virtual machine — the
hypervisor running something else on the physical CPU (the guest's ``steal`` counter does not always
show it). No pacing, priority or language can make a period on that CPU more punctual than these
gaps allow: a deadline that falls in a gap is late by the rest of the gap.

The figures are the gaps per second and per 10⁴ periods of the given period, by threshold, and the
longest gap. The loop calls a C function through a ctypes pointer, which Numba cannot cache on
disk: it is compiled (about a second) the first time :func:`spin_floor` is called in a process.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import os

import numpy as np
from numba import njit

__all__ = ["BINS", "BIN_NS", "CLOCK_MONOTONIC", "THRESHOLDS_US", "spin_floor"]

THRESHOLDS_US = (20, 50, 100, 500, 1000)
"""Gap lengths counted, µs (multiples of :data:`BIN_NS`)."""
BIN_NS = 10_000
"""Histogram bin, ns."""
BINS = 10_000
"""Histogram bins (the last collects every gap of 100 ms and more)."""
CLOCK_MONOTONIC = 1


@functools.lru_cache(maxsize=1)
def _spin_kernel():
    """The compiled loop, bound to libc's ``clock_gettime`` (compiled once per process)."""
    libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    clock_gettime = libc.clock_gettime
    clock_gettime.argtypes = [ctypes.c_int, ctypes.c_void_p]
    clock_gettime.restype = ctypes.c_int

    @njit(cache=False)  # a ctypes pointer is a dynamic global: Numba cannot cache this on disk
    def spin(duration_ns, threshold_ns, histogram):
        ts = np.zeros(2, np.int64)
        p = ts.ctypes.data
        clock_gettime(CLOCK_MONOTONIC, p)
        start = ts[0] * 1_000_000_000 + ts[1]
        last, longest, reads = start, 0, 0
        while True:
            clock_gettime(CLOCK_MONOTONIC, p)
            now = ts[0] * 1_000_000_000 + ts[1]
            reads += 1
            gap = now - last
            longest = max(longest, gap)
            if gap > threshold_ns:
                histogram[min(gap // BIN_NS, histogram.shape[0] - 1)] += 1
            last = now
            if now - start >= duration_ns:
                return now - start, longest, reads

    return spin


def spin_floor(duration: float = 10.0, cpu: int | None = None, period: float = 0.5e-3) -> dict:
    """Measure the gaps a clock-reading loop sees on ``cpu`` for ``duration`` seconds.

    Parameters
    ----------
    duration : float
        Length of the measurement, s.
    cpu : int, optional
        The CPU to measure (this process is pinned to it meanwhile); None: wherever it runs.
    period : float
        The control period the figures are scaled to, s.

    Returns
    -------
    dict
        ``cpu``, ``duration_s``, ``reads`` (clock reads), ``max_gap_us`` (the longest time between
        two reads), and per threshold of
        :data:`THRESHOLDS_US` (µs, as a string key) the gaps longer than it: ``count``,
        ``per_s`` and ``per_1e4_periods`` (the first threshold: longer than; the others: at least).
    """
    if not duration > 0 or not period > 0:
        raise ValueError(f"the measurement's duration and period must be positive, not {duration!r} s and "
                         f"{period!r} s")
    spin = _spin_kernel()
    histogram = np.zeros(BINS, np.int64)
    spin(1_000_000, THRESHOLDS_US[0] * 1000, np.zeros(BINS, np.int64))  # compile outside the measurement
    affinity = os.sched_getaffinity(0)
    try:
        if cpu is not None:
            os.sched_setaffinity(0, {int(cpu)})
        elapsed, longest, reads = spin(int(duration * 1e9), THRESHOLDS_US[0] * 1000, histogram)
    finally:
        os.sched_setaffinity(0, affinity)
    seconds = elapsed * 1e-9
    periods = seconds / period
    gaps = {}
    for us in THRESHOLDS_US:  # multiples of the bin: the bins from its own on hold the gaps ≥ it
        count = int(histogram[us * 1000 // BIN_NS:].sum())
        gaps[str(us)] = {"count": count, "per_s": count / seconds, "per_1e4_periods": count / periods * 1e4}
    return {"cpu": cpu, "duration_s": seconds, "reads": int(reads), "max_gap_us": longest / 1e3,
            "period_s": period, "gaps_over_us": gaps}
