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
import os
import threading
import time
from pathlib import Path

from pkmctl.errors import DivergenceError, PkmctlError, ScenarioError
from pkmctl.sweep.log import append_rows


def flatten(d: dict, prefix: str = "") -> dict:
    """Nested metrics → flat columns (``a.b.c``; list items as ``a.b[i]``)."""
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
    """The row of one run from its :class:`~pkmctl.run.Run` or the error that stopped it."""
    row = {"run_id": run_id, **point, "status": "ok", "error": ""}
    if isinstance(result, DivergenceError):
        return {**row, "status": "diverged", "error": str(result)}
    if isinstance(result, Exception):
        return {**row, "status": "invalid", "error": str(result)}
    row.update({k: v for k, v in flatten(result.metrics()).items() if not isinstance(v, str)})
    return row


_watched: set[int] = set()


def watch_parent(parent_pid: int | None, poll: float = 0.5) -> None:
    """In a worker process, exit as soon as the process ``parent_pid`` is gone (once per process).

    A sweep's worker must not outlive the sweep: when its main process is killed, nothing else
    would stop the worker, which would go on holding memory.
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
              return_signals: bool = False) -> list[dict]:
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

    Returns
    -------
    list of dict
        The rows, in the order of ``items``.
    """
    import numba

    from pkmctl.loop import run_batch
    from pkmctl.registry import load_plugins
    from pkmctl.scenario import scenario_from_dict, scenario_with, set_keys

    watch_parent(parent_pid)
    load_plugins()  # a worker process knows the user's kinds as the client does
    if threads:
        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    with _no_cyclic_gc():  # a chunk's objects are freed by reference counting; the collector only costs
        results: dict[int, object] = {}
        scenarios = {}
        scenario = _base_scenario(base)
        for run_id, point in items:
            try:
                scenarios[run_id] = (scenario_from_dict(set_keys(base, point.items())[0]) if scenario is None
                                     else scenario_with(scenario, base, point.items()))
            except ScenarioError as err:
                results[run_id] = err
        results.update(zip(scenarios, run_batch(list(scenarios.values())), strict=True))
        rows = []
        for run_id, point in items:
            try:
                row = row_of(run_id, point, results[run_id])
            except PkmctlError as err:
                row = row_of(run_id, point, err)
            if row["status"] == "ok" and (signals_dir or return_signals):
                _keep_signals(row, results[run_id], signals_dir, return_signals)
            rows.append(row)
    if log_dir:
        append_rows(Path(log_dir) / f"rows-{os.getpid()}.jsonl", [_loggable(r) for r in rows])
    return rows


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
