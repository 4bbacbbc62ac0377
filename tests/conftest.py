"""How the suite shares the machine between its two workers (pytest-xdist, ``--dist loadgroup``).

Each test module is one group, run whole on one worker (its module and session fixtures computed
once). The modules that run paced real-time processes (the runtime, the simulated robots, the
virtual EtherCAT link, the live stream, the benchmarks, the clock) are one group between them: two of
them at once would pin their SCHED_FIFO controllers and robots to the same CPUs and make each other
late. The other worker's tests run beside them, as any other work on a busy machine would, but with
less of the CPU: each real-time test runs at nice :data:`REAL_TIME_NICE` (where the system allows
it), so that the loops the test itself runs (a pysoem master, a live client) are not starved by the
other worker. Measured without it: a test's own 2 kHz master ran at a median period of 942 µs.

On a fresh machine every kernel compiles once, and most compile when their module is imported, that
is while each worker collects: the workers import the modules in the same order, so one compiled
while the other waited on its lock (:func:`pkmctl.compile_cache.compile_lock`), 2.7 minutes of one
core measured before the first test. Each worker therefore imports the compiled modules first, one forwards
through their list and the other backwards (:func:`warm_order`), and the two compile different kernels
at once.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
from pathlib import Path

import pytest

REAL_TIME = ("tests/runtime/", "tests/hardware/", "tests/telemetry/test_live.py",
             "tests/telemetry/test_mcap_logs.py", "tests/bench/", "tests/test_clock.py")
"""The modules of the real-time group (paths from the repository's root)."""
REAL_TIME_NICE = -10
"""The nice value of a real-time test's process (and so of the processes it starts)."""


PACKAGE = Path(importlib.util.find_spec("pkmctl").origin).parent
"""The installed package's folder (finding it imports nothing heavy)."""


def compiled_modules(package: Path = PACKAGE) -> list[str]:
    """The modules of the package that compile kernels (those importing :mod:`pkmctl.compiler`), sorted.

    Parameters
    ----------
    package : Path
        The package's folder.
    """
    names = []
    for path in sorted(package.rglob("*.py")):
        if "from pkmctl.compiler import" in path.read_text(encoding="utf-8"):
            parts = path.relative_to(package.parent).with_suffix("").parts
            names.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return names


def warm_order(modules: list[str], worker: int, workers: int) -> list[str]:
    """The order worker ``worker`` of ``workers`` imports ``modules`` in: the workers in pairs, each pair
    from its own share of the list (wrapping round), the first of a pair forwards and the second
    backwards, so that two workers meet in the middle of what they compile whatever its costs.

    Parameters
    ----------
    modules : list of str
        The compiled modules.
    worker, workers : int
        The worker's index (from 0) and the number of workers.
    """
    pairs = max(1, -(-workers // 2))
    start = (worker // 2) * len(modules) // pairs
    order = modules[start:] + modules[:start]
    return order[::-1] if worker % 2 else order


def pytest_configure(config) -> None:
    """On an xdist worker, import the compiled modules before collecting, in the worker's own order
    (:func:`warm_order`), so that on a fresh machine the workers compile different kernels at once
    (module docstring)."""
    worker = getattr(config, "workerinput", None)
    if worker is None:
        return
    index, count = int(worker["workerid"].removeprefix("gw")), int(worker["workercount"])
    for name in warm_order(compiled_modules(), index, count):
        importlib.import_module(name)


def group_of(path: str) -> str:
    """The worker group of a test module: ``real-time`` or the module's own path.

    Parameters
    ----------
    path : str
        The module's path from the repository's root.
    """
    return "real-time" if path.startswith(REAL_TIME) else path


def pytest_collection_modifyitems(config, items) -> None:
    """Give every test its module's group (a group a test names itself is kept)."""
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            path = item.nodeid.split("::", 1)[0]
            item.add_marker(pytest.mark.xdist_group(group_of(path)))


@pytest.fixture(autouse=True)
def _real_time_first(request):
    """A real-time test at nice :data:`REAL_TIME_NICE`, its process's own back after it; any other test,
    or a system that refuses it, unchanged."""
    if group_of(request.node.nodeid.split("::", 1)[0]) != "real-time":
        yield
        return
    before = os.getpriority(os.PRIO_PROCESS, 0)
    try:
        os.setpriority(os.PRIO_PROCESS, 0, min(before, REAL_TIME_NICE))
    except OSError:
        yield
        return
    try:
        yield
    finally:
        os.setpriority(os.PRIO_PROCESS, 0, before)
