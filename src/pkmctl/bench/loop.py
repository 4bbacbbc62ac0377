"""Speed measurements behind ``pkmctl bench`` (benchmarks, not timed tests).

For the Table 4 DM + HGO closed loop at the default substeps it measures:

* the wall time per sampling period of the compiled loop, median of ``repeats`` runs after
  compilation (the plant, observer and controller steps; logging included);
* the time of a whole :func:`~pkmctl.loop.simulate` call (reference, loop, DGM, Run);
* the integration error of the default substeps against a 256-substep replay of the same torques;
* the compile time: a fresh process with an empty Numba cache (cold), and a fresh process with the
  cache filled (warm), each importing pkmctl and running one simulation;
* batch throughput: a Monte Carlo sweep of Table 4 DM runs (plate payload uniform in [0, 1.5] kg),
  each run counting everything it needs (scenario, reference trajectory, closed loop, metrics, row
  log, Parquet), in sampling periods per second — one process with one thread ("serial"), one
  process with Numba's threads ("prange"), all cores as processes ("processes"), and a Dask cluster
  of local worker processes ("dask") — with the peak resident memory of the whole process tree. The
  libraries of the sweep's outputs (pandas, PyArrow, Matplotlib: most of a second to import) are
  loaded before the first mode is timed, so that no mode pays their import and the others not (the
  first mode timed paid it alone before). ``pkmctl sweep`` itself imports them in a thread while its
  workers run (:func:`pkmctl.sweep.outputs.prepare_outputs`).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
from numba.core.errors import NumbaExperimentalFeatureWarning

from pkmctl.compiler import kernel
from pkmctl.loop import integrate_held, prepare, run_compiled, simulate
from pkmctl.period import control_period
from pkmctl.scenario import load_scenario

__all__ = [
    "FORKING_FIRST", "PERIODS_PER_RUN", "PeakMemory", "batch_throughput", "compile_times",
    "integration_error", "loop_cost_us", "period_compute", "run", "steady_rate", "wall_efficiency"
]

_CHILD = ("import time; t = time.perf_counter(); from pkmctl.scenario import load_scenario; "
          "from pkmctl.loop import simulate; simulate(load_scenario('table4_dm')); "
          "print(time.perf_counter() - t)")


def _child_seconds(env: dict) -> float:
    out = subprocess.run([sys.executable, "-c", _CHILD], env=env, capture_output=True, text=True,
                         check=True)
    return float(out.stdout.strip().splitlines()[-1])


def compile_times() -> dict[str, float]:
    """Seconds for import + one simulation in a fresh process, cold and warm Numba cache."""
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        cold = _child_seconds(env)
        warm = _child_seconds(env)
    return {"cold_cache_s": cold, "warm_cache_s": warm}


def integration_error(prepared, logs: dict, fine_substeps: int = 256) -> float:
    """Max joint-angle difference (rad) between the default substeps and a fine replay.

    Parameters
    ----------
    prepared : PreparedRun
        The prepared closed loop (:func:`pkmctl.loop.prepare`): its plant, joints ``n``, sampling
        period ``Ts`` (s) and default substeps.
    logs : dict
        The logs of its compiled run (:func:`pkmctl.loop.run_compiled`); the torques held over each
        period (``tau_all`` after the first ``n`` columns, N·m) are replayed.
    fine_substeps : int
        RK4 substeps per sampling period of the reference replay.
    """
    plant, n = prepared.plant, prepared.n
    tau = logs["tau_all"][:, n:]
    Ts = prepared.scenario.simulation.Ts
    substeps = prepared.scenario.plant.substeps
    coarse = integrate_held(plant.deriv, plant.params, plant.state0, tau, Ts, substeps)
    fine = integrate_held(plant.deriv, plant.params, plant.state0, tau, Ts, fine_substeps)
    return float(np.max(np.abs(coarse[:, :n] - fine[:, :n])))


class PeakMemory:
    """Peak resident memory of this process and its children, sampled every 50 ms (MiB)."""

    def __init__(self):
        import threading

        self.peak = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)

    @staticmethod
    def _tree_rss(pid: int) -> float:
        total = 0.0
        pids = [pid]
        while pids:
            p = pids.pop()
            try:
                with open(f"/proc/{p}/status") as fh:
                    total += next(int(line.split()[1]) for line in fh if line.startswith("VmRSS"))
                with open(f"/proc/{p}/task/{p}/children") as fh:
                    pids += [int(c) for c in fh.read().split()]
            except (OSError, StopIteration, ValueError):
                continue
        return total / 1024

    def _sample(self):
        while not self._stop.wait(0.05):
            self.peak = max(self.peak, self._tree_rss(os.getpid()))

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()


def batch_throughput(runs: int, mode: str) -> dict:
    """Run a Monte Carlo sweep of ``runs`` Table 4 DM runs in ``mode``; periods per second.

    Parameters
    ----------
    runs : int
        Points of the sweep (plate payload uniform in [0, 1.5] kg, seed 0).
    mode : str
        ``"serial"`` (one process, one Numba thread), ``"prange"`` (one process, Numba's threads),
        ``"processes"`` (one local worker process per core) or ``"dask"`` (a local Dask cluster of
        one single-threaded worker process per core).

    Returns
    -------
    dict
        ``mode``, ``runs``, ``failed``, ``seconds`` (wall time, s), ``workers`` (how they started),
        ``periods_per_s``, ``peak_rss_MiB``, ``cores_used`` and the :func:`steady_rate` figures.
    """
    import numba

    from pkmctl.sweep import SweepSpec, run_sweep
    from pkmctl.sweep.outputs import prepare_outputs

    base = load_scenario("table4_dm").to_dict()
    spec = SweepSpec(samples=[("plant.payload", "uniform", 0.0, 1.5)], n=runs, seed=0)
    prepare_outputs().join()  # every mode writes its outputs with their libraries loaded, not only the later
    cores = os.cpu_count() or 1
    # asking Numba for its threads starts its thread pool (OpenMP's, where installed), after which the
    # processes mode could not fork warm workers: the configured count is read instead, and the pool is
    # started only by the modes that use it
    threads = numba.config.NUMBA_NUM_THREADS
    cluster = None
    try:
        kwargs = {"workers": 1}
        if mode == "serial":
            numba.set_num_threads(1)
        elif mode == "processes":
            kwargs = {"workers": cores}
        elif mode == "dask":
            from distributed import LocalCluster

            cluster = LocalCluster(n_workers=cores, threads_per_worker=1, processes=True,
                                   dashboard_address=None)
            kwargs = {"scheduler": cluster.scheduler_address}
        marks: list[tuple[float, int]] = []
        with tempfile.TemporaryDirectory() as out, PeakMemory() as mem:
            t0 = time.perf_counter()
            result = run_sweep(base, spec, Path(out), progress=lambda done, _: marks.append(
                (time.perf_counter(), done)), **kwargs)
            elapsed = time.perf_counter() - t0
    finally:
        if mode in ("serial", "prange"):
            numba.set_num_threads(threads)
        if cluster is not None:
            cluster.close()
    periods = runs * PERIODS_PER_RUN
    workers = 1 if mode in ("serial", "prange") else cores  # processes finishing chunks
    return {"mode": mode, "runs": runs, "failed": result.failed, "seconds": elapsed,
            "workers": result.started, "periods_per_s": periods / elapsed, "peak_rss_MiB": mem.peak,
            "cores_used": 1 if mode == "serial" else (threads if mode == "prange" else cores),
            **steady_rate(marks, t0, t0 + elapsed, workers)}


FORKING_FIRST = ("processes", "dask", "serial", "prange")
"""The order the batch modes run in: those that start worker processes before those that start Numba's
thread pool, which, with the ``omp`` layer, keeps the process from forking warm workers after it
(:mod:`pkmctl.sweep.executors`); a user's ``pkmctl sweep --workers N`` forks before any."""


def wall_efficiency(batches: list[dict], loop_cost_us: float) -> dict:
    """The processes mode's wall-clock efficiency, start-up and outputs included, two ways.

    Parameters
    ----------
    batches : list of dict
        :func:`batch_throughput` results of one session.
    loop_cost_us : float
        The compiled loop's cost, µs per period.

    Returns
    -------
    dict
        ``of_loop_cost``: periods per second over ``cores / loop cost`` (every run's own Python work,
        start-up and outputs count against it); ``of_serial``: the speed-up over the serial mode divided
        by the cores (the usual parallel efficiency). Empty without a processes mode.
    """
    by_mode = {b["mode"]: b for b in batches if "skipped" not in b}
    proc = by_mode.get("processes")
    if proc is None:
        return {}
    out = {"of_loop_cost": proc["periods_per_s"] * 1e-6 * loop_cost_us / proc["cores_used"]}
    if "serial" in by_mode:
        out["of_serial"] = by_mode["serial"]["seconds"] / (proc["seconds"] * proc["cores_used"])
    return out


PERIODS_PER_RUN = 2400
"""Sampling periods of one Table 4 run (3 cycles at 2 kHz)."""


def steady_rate(marks: list[tuple[float, int]], t0: float, t1: float, workers: int) -> dict:
    """A sweep's rate once every worker is running, apart from its start-up and its outputs.

    Parameters
    ----------
    marks : list of (float, int)
        ``(time, rows done)`` at each progress report (after each finished chunk), s.
    t0, t1 : float
        The sweep's start and end, s.
    workers : int
        Processes running chunks: the rate is counted from the ``workers``-th finished chunk (by then
        every worker has started), to the last.

    Returns
    -------
    dict
        ``steady_periods_per_s``, ``start_up_s`` (to the first finished chunk) and ``outputs_s``
        (after the last: the sweep's Parquet, summary and plot); empty with too few chunks.
    """
    done = [(t, d) for t, d in marks if d > 0]
    if len(done) < workers + 2:
        return {}
    (ta, da), (tb, db) = done[workers - 1], done[-1]
    return {"steady_periods_per_s": PERIODS_PER_RUN * (db - da) / (tb - ta), "start_up_s": done[0][0] - t0,
            "outputs_s": t1 - tb}


def run(repeats: int = 15, compile_check: bool = True) -> dict:
    """Measure; returns a JSON-ready dict of the figures described in the module docstring.

    Parameters
    ----------
    repeats : int
        Timed runs of the compiled loop, and of :func:`~pkmctl.loop.simulate` (medians reported).
    compile_check : bool
        Also time import + one simulation in two fresh processes, cold and warm Numba cache
        (:func:`compile_times`).
    """
    scenario = load_scenario("table4_dm")
    prepared = prepare(scenario)
    logs = run_compiled(prepared)
    periods = prepared.periods
    loop_times, sim_times = _loop_times(prepared, repeats), []
    for _ in range(repeats):
        t0 = time.perf_counter()
        simulate(scenario)
        sim_times.append(time.perf_counter() - t0)
    med = float(np.median(loop_times))
    out = {
        "scenario": "table4_dm (DM + HGO, 20 G, 3 cycles)",
        "periods": periods,
        "substeps": scenario.plant.substeps,
        "per_period_us_median": 1e6 * med / periods,
        "per_period_us_min": 1e6 * min(loop_times) / periods,
        "loop_ms_median": 1e3 * med,
        "simulate_ms_median": 1e3 * float(np.median(sim_times)),
        "integration_error_rad": integration_error(prepared, logs),
        "integration_reference": "same torques replayed with 256 RK4 substeps per period",
        "repeats": repeats,
        "target_per_period_us": 5.0,
    }
    if compile_check:
        out.update(compile_times())
    return out


def loop_cost_us(repeats: int = 15) -> float:
    """Median cost of the Table 4 closed loop, µs per period, over ``repeats`` runs (measured again
    after the batches: a disturbance of a few tens of ms during the first measurement, which takes
    about 40 ms, would otherwise skew every ratio against it).

    Parameters
    ----------
    repeats : int
        Timed runs of the compiled loop, after one untimed run.
    """
    prepared = prepare(load_scenario("table4_dm"))
    run_compiled(prepared)
    return 1e6 * float(np.median(_loop_times(prepared, repeats))) / prepared.periods


def _loop_times(prepared, repeats: int) -> list[float]:
    """Wall time of ``repeats`` compiled runs of ``prepared``, s each (compiled already)."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run_compiled(prepared)
        times.append(time.perf_counter() - t0)
    return times


@kernel
def _periods(k0, period, qm_log):
    """The control periods of a :class:`~pkmctl.bundles.Period` on the rows of ``qm_log`` from ``k0``."""
    o, c, s = period.observer, period.controller, period.supervisor
    obs_step, op, ostate, ctrl_step, cp, cstate = o.step, o.params, o.state, c.step, c.params, c.state
    sp, sst = s.params, s.state  # read once: a bundle's field read per period costs a reference count
    rows, rp, vhat, X, tau_prev, tau_cmd, tau_out = (period.reference, period.robot, period.vhat, period.X,
                                                    period.tau_prev, period.tau_cmd, period.tau_out)
    for k in range(k0, qm_log.shape[0]):
        control_period(k, k, k > 0, qm_log[k], True, False, False, rows[k], tau_prev, rp, obs_step, op,
                       ostate, vhat, ctrl_step, cp, cstate, tau_cmd, sp, sst, X, tau_out)
        for i in range(tau_prev.shape[0]):
            tau_prev[i] = tau_out[i]
    return tau_out[0]


def period_compute(repeats: int = 15, name: str = "table4_dm") -> dict:
    """The control period's own compute (observer + controller + supervisor), ns, in compiled code.

    The period kernel the runtime calls (:func:`pkmctl.period.control_period`) runs over the
    measurements of a simulated Table 4 run, with the supervisor acting; median of ``repeats``.

    Parameters
    ----------
    repeats : int
        Timed passes over the run's periods, after one untimed pass.
    name : str
        The bundled scenario whose run is replayed.

    Returns
    -------
    dict
        ``per_period_ns_median`` (ns), ``periods`` (per pass) and ``what``.
    """
    from pkmctl.context import BuildContext
    from pkmctl.runtime.kernel import bind, work_arrays

    scenario = load_scenario(name)
    prepared = prepare(scenario)
    run = simulate(scenario)
    qm = np.ascontiguousarray(run["q_m"])
    rows = prepared.reference.rows()
    ctx = BuildContext(prepared.robot, scenario.simulation.Ts, reference=prepared.reference, act=True)
    sp, sst0 = scenario.safety.build(ctx)
    n, m = prepared.n, len(prepared.robot.axes)
    drives = (np.full(n, prepared.delta), np.ones(n), np.zeros(n, dtype=np.int64))
    logs = {name: log[:2] for name, log in prepared.logs().items()}  # the bundle's; the bench writes none

    def once():
        period = bind(prepared.observer, prepared.controller, (sp, sst0.copy()), prepared.vhat0.copy(), rows,
                      prepared.robot.packed(), drives, scenario.simulation.Ts, work_arrays(n, m), logs)
        t0 = time.perf_counter()
        _periods(0, period, qm)
        return time.perf_counter() - t0

    with warnings.catch_warnings():  # Numba calls reading a step out of a bundle "experimental"
        warnings.simplefilter("ignore", NumbaExperimentalFeatureWarning)
        once()
    times = [once() for _ in range(repeats)]
    return {"per_period_ns_median": 1e9 * float(np.median(times)) / qm.shape[0], "periods": qm.shape[0],
            "what": "observer + controller + supervisor (acting), compiled, Table 4 DM + HGO"}
