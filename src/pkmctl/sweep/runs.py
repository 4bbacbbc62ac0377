"""The runs of a sweep: a chunk of points simulated as one compiled batch, and their rows.

Each run produces one **row**: its id, its parameters, every metric of
:meth:`pkmctl.run.Run.metrics` flattened to columns (``measured.rms_mm.x``, ``peak_abs_torque_Nm[0]``),
``status`` (``ok``, ``diverged``, ``invalid``) and ``error``. A run that fails is recorded, never
stops the sweep.
"""

from __future__ import annotations

import contextlib
import gc
import io
import math
import os
import threading
import time
from pathlib import Path

from pkmctl.errors import DivergenceError, PkmctlError, ScenarioError
from pkmctl.sweep.log import append_rows

__all__ = ["flatten", "memory_batches", "row_of", "run_chunk", "watch_parent"]


def flatten(d: dict, prefix: str = "") -> dict:
    """Nested metrics → flat columns (``a.b.c``; list items as ``a.b[i]``).

    Parameters
    ----------
    d : dict
        Nested mapping of metrics (dicts, lists of values or of dicts, values).
    prefix : str
        Text put before every column name (the path of ``d`` in the whole).
    """
    out = {}
    for k, v in d.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, name + "."))
        elif isinstance(v, list | tuple):
            for i, x in enumerate(v):
                if isinstance(x, dict):
                    out.update(flatten(x, f"{name}[{i}]."))
                else:
                    out[f"{name}[{i}]"] = x
        else:
            out[name] = v
    return out


def row_of(run_id: int, point: dict, result) -> dict:
    """The row of one run from its :class:`~pkmctl.run.Run` or the error that stopped it.

    Parameters
    ----------
    run_id : int
        The point's number.
    point : dict
        The point's swept values, ``"section.key" → value``.
    result : Run or Exception
        The finished run, or the error that stopped it (a :class:`DivergenceError` makes a
        ``diverged`` row, any other an ``invalid`` one).
    """
    row = {"run_id": run_id, **point, "status": "ok", "error": "", "trip": ""}
    if isinstance(result, DivergenceError):
        return {**row, "status": "diverged", "error": str(result)}
    if isinstance(result, Exception):
        return {**row, "status": "invalid", "error": str(result)}
    metrics = result.metrics()
    row.update({k: v for k, v in flatten(metrics).items() if not isinstance(v, str)})
    supervisor = metrics["supervisor"]
    if supervisor["acted"]:
        row["status"], row["error"] = "stopped", f"the supervisor {supervisor['text']}"
    row["trip"] = supervisor["reason"] or ""
    return row


_watched: set[int] = set()


def watch_parent(parent_pid: int | None, poll: float = 0.5) -> None:
    """In a worker process, exit as soon as the process ``parent_pid`` is gone (once per process).

    A sweep's worker must not outlive the sweep: when its main process is killed, nothing else
    would stop the worker, which would go on holding memory.

    Parameters
    ----------
    parent_pid : int or None
        The process to watch (None, or this process's own id: nothing is watched).
    poll : float
        Seconds between checks.
    """
    if parent_pid is None or parent_pid == os.getpid() or parent_pid in _watched:
        return
    _watched.add(parent_pid)

    def watch():
        while True:
            time.sleep(poll)
            try:
                os.kill(parent_pid, 0)
            except ProcessLookupError:
                os._exit(1)
            except PermissionError:  # the pid was reused by another user's process
                os._exit(1)

    threading.Thread(target=watch, name="pkmctl-parent-watch", daemon=True).start()


def run_chunk(base: dict, items: list[tuple[int, dict]], log_dir: str | None = None,
              signals_dir: str | None = None, threads: int | None = None, *, parent_pid: int | None = None,
              return_signals: bool = False, share: int = 1) -> list[dict]:
    """Run several points as one compiled batch (:func:`pkmctl.loop.run_batch`).

    Parameters
    ----------
    base : dict
        Base scenario data.
    items : list of (int, dict)
        ``(run_id, point)`` pairs.
    log_dir : str, optional
        Append the chunk's rows to this process's log there as soon as the batch finishes.
    signals_dir : str, optional
        Save each finished run's signals there (``run-NNNNNN.npz``).
    threads : int, optional
        Numba's threads for the batch (1 when processes share the cores).
    parent_pid : int, optional
        Exit when this process dies (local worker processes).
    return_signals : bool
        Put each finished run's ``.npz`` bytes in its row under ``"__signals__"`` (for a client that
        saves them, as with a Dask cluster).
    share : int
        Processes running chunks side by side on this machine: the chunk runs in batches within
        ``simulation.memory_limit_mb / share`` (:func:`memory_batches`).

    Returns
    -------
    list of dict
        The rows, in the order of ``items``.
    """
    import numba

    from pkmctl.registry import load_plugins
    from pkmctl.scenario import scenario_from_dict, scenario_with, set_keys
    from pkmctl.simulation import run_batch

    watch_parent(parent_pid)
    load_plugins()  # a worker process knows the user's kinds as the client does
    if threads:
        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    points = dict(items)
    with _no_cyclic_gc():  # a chunk's objects are freed by reference counting; the collector only costs
        done: dict[int, dict] = {}
        scenarios = {}
        scenario = _base_scenario(base)
        for run_id, point in items:
            try:
                scenarios[run_id] = (scenario_from_dict(set_keys(base, point.items())[0]) if scenario is None
                                     else scenario_with(scenario, base, point.items()))
            except ScenarioError as err:
                done[run_id] = row_of(run_id, point, err)
        for batch in memory_batches(scenarios, share):  # each batch's Runs freed once they are rows
            for run_id, result in zip(batch, run_batch([scenarios[i] for i in batch]), strict=True):
                done[run_id] = _row(run_id, points[run_id], result, signals_dir, return_signals)
        rows = [done[run_id] for run_id, _ in items]
    if log_dir:
        append_rows(Path(log_dir) / f"rows-{os.getpid()}.jsonl", [_loggable(r) for r in rows])
    return rows


def _row(run_id: int, point: dict, result, signals_dir: str | None, return_signals: bool) -> dict:
    """The row of a finished run (its signals kept as asked), or of the error its metrics raised."""
    try:
        row = row_of(run_id, point, result)
    except PkmctlError as err:
        return row_of(run_id, point, err)
    if row["status"] == "ok" and (signals_dir or return_signals):
        _keep_signals(row, result, signals_dir, return_signals)
    return row


def memory_batches(scenarios: dict, share: int = 1) -> list[list[int]]:
    """The run ids of ``scenarios`` (id → Scenario) in consecutive batches whose estimated memory
    (:func:`pkmctl.loop.estimate_memory`) stays within the smallest ``simulation.memory_limit_mb`` of
    their runs divided by ``share`` (the processes that run chunks side by side on this machine); a
    run alone in its batch whatever its size (a run above its limit is refused when prepared).

    Parameters
    ----------
    scenarios : dict
        Run id → validated scenario, in run order.
    share : int
        Processes sharing the machine's memory.
    """
    from pkmctl.loop import estimate_memory

    batches: list[list[int]] = []
    used, limit = 0.0, math.inf
    for run_id, sc in scenarios.items():
        need = estimate_memory(sc)[1]
        limit_here = min(limit, sc.simulation.memory_limit_mb * 2**20 / max(share, 1))
        if batches and used + need <= limit_here:
            batches[-1].append(run_id)
            used, limit = used + need, limit_here
        else:
            batches.append([run_id])
            used, limit = need, sc.simulation.memory_limit_mb * 2**20 / max(share, 1)
    return batches


def _base_scenario(base: dict):
    """The sweep's base scenario, or None if it is invalid alone (a point may set the key that fixes
    it: each point is then validated whole)."""
    from pkmctl.scenario import scenario_from_dict

    try:
        return scenario_from_dict(base)
    except ScenarioError:
        return None


@contextlib.contextmanager
def _no_cyclic_gc():
    """Python's cyclic garbage collector off for the block (measured: 5 % of a serial sweep's time),
    back as it was after."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def _keep_signals(row: dict, run, signals_dir: str | None, return_bytes: bool) -> None:
    name = f"run-{row['run_id']:06d}.npz"
    if signals_dir:
        run.save(Path(signals_dir) / name)
    if return_bytes:
        buffer = io.BytesIO()
        run.write_npz(buffer)
        row["__signals__"] = buffer.getvalue()


def _loggable(row: dict) -> dict:
    return {k: v for k, v in row.items() if k != "__signals__"}
