"""Speed measurements behind ``pkmctl bench`` (benchmarks, not timed tests).

For the Table 4 DM + HGO closed loop at the default substeps it measures:

* the wall time per sampling period of the compiled loop, median of ``repeats`` runs after
  compilation (the plant, observer and controller steps; logging included);
* the time of a whole :func:`~pkmctl.loop.simulate` call (reference, loop, DGM, Run);
* the integration error of the default substeps against a 256-substep replay of the same torques;
* the compile time: a fresh process with an empty Numba cache (cold), and a fresh process with the
  cache filled (warm), each importing pkmctl and running one simulation.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from pkmctl.experiments import paper_scenario
from pkmctl.loop import integrate_held, prepare, run_compiled, simulate

_CHILD = ("import time; t = time.perf_counter(); from pkmctl.experiments import paper_scenario; "
          "from pkmctl.loop import simulate; simulate(paper_scenario('table4_dm')); "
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


def integration_error(scenario, parts: dict, logs: dict, fine_substeps: int = 256) -> float:
    """Max joint-angle difference (rad) between the default substeps and a fine replay."""
    plant = parts["plant"]
    n = parts["vhat0"].size
    tau = logs["tau_all"][:, n:]
    Ts = scenario.simulation.Ts
    coarse = integrate_held(plant.step, plant.params, plant.state0, tau, Ts, scenario.plant.substeps)
    fine = integrate_held(plant.step, plant.params, plant.state0, tau, Ts, fine_substeps)
    return float(np.max(np.abs(coarse[:, :n] - fine[:, :n])))


def run(repeats: int = 15, compile_check: bool = True) -> dict:
    """Measure; returns a JSON-ready dict of the figures described in the module docstring."""
    scenario = paper_scenario("table4_dm")
    parts = prepare(scenario)
    logs = run_compiled(scenario, parts)
    periods = parts["reference"].t.size
    loop_times, sim_times = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run_compiled(scenario, parts)
        loop_times.append(time.perf_counter() - t0)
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
        "integration_error_rad": integration_error(scenario, parts, logs),
        "integration_reference": "same torques replayed with 256 RK4 substeps per period",
        "repeats": repeats,
        "target_per_period_us": 5.0,
    }
    if compile_check:
        out.update(compile_times())
    return out
