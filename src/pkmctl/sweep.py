"""Parameter sweeps and Monte Carlo at scale: local processes by default, a Dask cluster on request.

A sweep is a base scenario and a list of **points**, each a mapping ``"section.key" → value``:

* ``--grid section.key=v1,v2,...`` or ``--grid section.key=start:stop:count`` (Cartesian product
  of every grid);
* ``--sample section.key=uniform(a,b)`` or ``normal(m,s)`` with ``--n`` and ``--seed`` (Monte
  Carlo; the same ``n`` draws, from ``numpy.random.default_rng(seed)``, at every grid point).

Points are numbered; a point's number and the sweep's seed fix its run, so every run is
reproducible from its row. Each run produces one **row**: its id, its parameters, every metric of
:meth:`pkmctl.run.Run.metrics` flattened to columns, ``status`` (``ok``, ``diverged``, ``invalid``)
and ``error``. A run that fails is recorded, never stops the sweep.

No lost work: runs go in small compiled batches (:func:`pkmctl.loop.run_batch`, at most 16 runs,
a few tens of milliseconds); each finished batch is appended at once, one JSON line per run, to a
log in ``DIR/rows/`` (by the worker process that ran it, locally; by the client, for a Dask
cluster). A sweep restarted
with the same command reads the logs, skips the points that are done and runs the others; a line
cut by a kill is ignored. At the end the logs are consolidated, one row per point, into
``DIR/sweep.parquet``, with ``summary.md`` and plots of the headline metrics against each swept
parameter.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import re
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pkmctl.errors import PkmctlError, ScenarioError

HEADLINE = {
    "measured.rms_mm.x": "RMS error x [mm]",
    "measured.rms_mm.z": "RMS error z [mm]",
    "measured.error_peaks_mm.x[1]": "max error x [mm]",
    "measured.stop_point_errors_mm.x[1]": "stop-point error x [mm]",
    "peak_abs_torque_Nm[0]": "peak abs. τ_1 [N·m]",
    "velocity_estimation.peak_percent[0]": "peak velocity error, joint 1 [%]",
}
"""Metrics plotted against each swept parameter (every metric is in the Parquet file)."""


# -- the points -----------------------------------------------------------------------------------


def _value(text: str):
    import tomllib

    try:
        return tomllib.loads(f"v = {text.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        return text.strip()


def parse_grid(text: str) -> tuple[str, list]:
    """``section.key=v1,v2,...`` or ``section.key=start:stop:count`` → ``(key, values)``."""
    if "=" not in text or "." not in text.split("=", 1)[0]:
        raise ScenarioError("--grid expects section.key=v1,v2,... or section.key=start:stop:count, "
                            f"got {text!r}")
    key, rhs = (s.strip() for s in text.split("=", 1))
    if re.fullmatch(r"[^:,]+:[^:,]+:\d+", rhs):
        a, b, n = rhs.split(":")
        try:
            values = np.linspace(float(a), float(b), int(n)).tolist()
        except ValueError:
            raise ScenarioError(f"--grid {text!r}: start and stop must be numbers") from None
        if int(n) < 1:
            raise ScenarioError(f"--grid {text!r}: count must be ≥ 1")
        return key, values
    values = [_value(v) for v in rhs.split(",") if v.strip()]
    if not values:
        raise ScenarioError(f"--grid {text!r} has no values")
    return key, values


_SAMPLE = re.compile(r"^\s*(uniform|normal)\(\s*([^,]+),\s*([^)]+)\)\s*$")


def parse_sample(text: str) -> tuple[str, str, float, float]:
    """``section.key=uniform(a,b)`` or ``normal(m,s)`` → ``(key, law, a, b)``."""
    if "=" not in text:
        raise ScenarioError(f"--sample expects section.key=uniform(a,b) or normal(m,s), got {text!r}")
    key, rhs = (s.strip() for s in text.split("=", 1))
    m = _SAMPLE.match(rhs)
    if not m or "." not in key:
        raise ScenarioError(f"--sample expects section.key=uniform(a,b) or normal(m,s), got {text!r}")
    try:
        a, b = float(m[2]), float(m[3])
    except ValueError:
        raise ScenarioError(f"--sample {text!r}: the law's arguments must be numbers") from None
    if m[1] == "uniform" and not a < b or m[1] == "normal" and not b > 0:
        raise ScenarioError(f"--sample {text!r}: needs a < b for uniform, s > 0 for normal")
    return key, m[1], a, b


@dataclass(frozen=True)
class SweepSpec:
    """What to sweep.

    Parameters
    ----------
    grids : list of (key, values)
        Cartesian-product axes.
    samples : list of (key, law, a, b)
        Monte Carlo laws.
    n : int
        Monte Carlo draws (per grid point).
    seed : int
        Seed of the draws.
    """

    grids: list = field(default_factory=list)
    samples: list = field(default_factory=list)
    n: int = 1
    seed: int = 0

    def keys(self) -> list[str]:
        """The swept keys, in column order."""
        return [k for k, _ in self.grids] + [s[0] for s in self.samples]

    def points(self) -> list[dict]:
        """Every point, in id order."""
        grid = [dict(zip([k for k, _ in self.grids], combo, strict=True))
                for combo in itertools.product(*[v for _, v in self.grids])]
        if not self.samples:
            return grid
        rng = np.random.default_rng(self.seed)
        draws = [[float(rng.uniform(a, b) if law == "uniform" else rng.normal(a, b))
                  for _, law, a, b in self.samples] for _ in range(self.n)]
        keys = [s[0] for s in self.samples]
        return [{**g, **dict(zip(keys, d, strict=True))} for g in grid for d in draws]

    def to_json(self) -> dict:
        """Plain data, stored in the sweep's manifest."""
        return {"grids": [[k, list(v)] for k, v in self.grids],
                "samples": [list(s) for s in self.samples], "n": self.n, "seed": self.seed}


# -- one run ----------------------------------------------------------------------------------------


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


def with_point(base: dict, point: dict) -> dict:
    """Scenario data with a point's values set (``"section.key" → value``)."""
    data = {k: (dict(v) if isinstance(v, dict) else v) for k, v in base.items()}
    for key, value in point.items():
        section, name = key.split(".", 1)
        data.setdefault(section, {})[name] = value
    return data


def _row(run_id: int, point: dict, result, signals_dir: str | None) -> dict:
    """The row of one run from its :class:`~pkmctl.run.Run` or the error that stopped it."""
    from pkmctl.errors import DivergenceError

    row = {"run_id": run_id, **point, "status": "ok", "error": ""}
    if isinstance(result, DivergenceError):
        return {**row, "status": "diverged", "error": str(result)}
    if isinstance(result, Exception):
        return {**row, "status": "invalid", "error": str(result)}
    row.update({k: v for k, v in flatten(result.metrics()).items() if not isinstance(v, str)})
    if signals_dir:
        result.save(Path(signals_dir) / f"run-{run_id:06d}.npz")
    return row


def run_chunk(base: dict, items: list[tuple[int, dict]], log_dir: str | None = None,
              signals_dir: str | None = None, threads: int | None = None) -> list[dict]:
    """Run several points as one compiled batch (:func:`pkmctl.loop.run_batch`).

    With ``log_dir``, the chunk's rows are appended to this process's log as soon as the batch
    finishes. ``threads`` sets Numba's threads for the batch (1 when processes share the cores).
    A point whose scenario is invalid or whose run diverges gets a row with its error.
    """
    import numba

    from pkmctl.loop import run_batch
    from pkmctl.scenario import scenario_from_dict

    if threads:
        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    results: dict[int, object] = {}
    scenarios = {}
    for run_id, point in items:
        try:
            scenarios[run_id] = scenario_from_dict(with_point(base, point))
        except ScenarioError as err:
            results[run_id] = err
    results.update(zip(scenarios, run_batch(list(scenarios.values())), strict=True))
    rows = [_row(run_id, point, results[run_id], signals_dir) for run_id, point in items]
    if log_dir:
        append_rows(Path(log_dir) / f"rows-{os.getpid()}.jsonl", rows)
    return rows


def append_rows(path: Path, rows: list[dict]) -> None:
    """Append rows as JSON lines, first ending a line torn by an earlier kill."""
    with open(path, "ab+") as log:
        if log.tell() > 0:
            log.seek(-1, os.SEEK_END)
            if log.read(1) != b"\n":
                log.write(b"\n")
        log.write("".join(json.dumps(row) + "\n" for row in rows).encode("utf-8"))
        log.flush()


# -- executors ----------------------------------------------------------------------------------------


class LocalExecutor:
    """Processes on this machine (joblib/loky). ``workers = 1`` runs in this process."""

    def __init__(self, workers: int = 1):
        self.workers = max(1, int(workers))
        self.writes_logs = True
        self.max_chunk = 16

    def map_chunks(self, base: dict, chunks: list, log_dir: str | None,
                   signals_dir: str | None) -> Iterator[list[dict]]:
        """Run chunks, yielding each one's rows as it completes."""
        if self.workers == 1:  # one process: the batch uses every core through Numba's threads
            for chunk in chunks:
                yield run_chunk(base, chunk, log_dir, signals_dir)
            return
        from joblib import Parallel, delayed

        par = Parallel(n_jobs=self.workers, return_as="generator_unordered")
        yield from par(delayed(run_chunk)(base, c, log_dir, signals_dir, 1) for c in chunks)

    def map(self, func: Callable, items: Iterable) -> list:
        """``[func(x) for x in items]`` across the workers, in order (for the optimiser)."""
        items = list(items)
        if self.workers == 1:
            return [func(x) for x in items]
        from joblib import Parallel, delayed

        return Parallel(n_jobs=self.workers, prefer="processes")(delayed(func)(x) for x in items)

    def close(self) -> None:
        """Nothing to release."""


class DaskExecutor:
    """A Dask distributed cluster (``dask scheduler`` / ``dask worker``) at ``address``."""

    def __init__(self, address: str):
        try:
            from distributed import Client
        except ImportError:
            raise PkmctlError("--scheduler needs Dask: pip install 'pkmctl[distributed]'") from None
        try:
            self.client = Client(address, timeout="10s")
        except (OSError, TimeoutError) as err:
            raise PkmctlError(f"cannot reach the Dask scheduler at {address}: {err}") from None
        self.writes_logs = False
        self.workers = max(1, sum(self.client.nthreads().values()))
        self.max_chunk = 64  # larger tasks: the scheduler's per-task cost is a few milliseconds

    def map_chunks(self, base, chunks, log_dir, signals_dir) -> Iterator[list[dict]]:
        """Submit every chunk; yield each one's rows as it completes (the client logs them)."""
        from distributed import as_completed

        futures = [self.client.submit(run_chunk, base, c, None, None, 1, pure=False) for c in chunks]
        for fut in as_completed(futures):
            yield fut.result()

    def map(self, func: Callable, items: Iterable) -> list:
        """``[func(x) for x in items]`` on the cluster, in order."""
        futures = self.client.map(func, list(items), pure=False)
        return self.client.gather(futures)

    def close(self) -> None:
        """Disconnect from the scheduler."""
        self.client.close()


def executor(workers: int = 1, scheduler: str | None = None):
    """A :class:`DaskExecutor` if ``scheduler`` is given, else a :class:`LocalExecutor`."""
    return DaskExecutor(scheduler) if scheduler else LocalExecutor(workers)


# -- the sweep ----------------------------------------------------------------------------------------


def read_rows(log_dir: Path) -> dict[int, dict]:
    """Rows already logged, by run id (first one wins; a torn last line is skipped)."""
    rows: dict[int, dict] = {}
    for path in sorted(log_dir.glob("rows-*.jsonl")):
        for line in path.read_text(encoding="utf-8").splitlines():
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                continue
            rows.setdefault(int(row["run_id"]), row)
    return rows


def _chunks(items: list, size: int) -> list[list]:
    return [items[i:i + size] for i in range(0, len(items), size)]


@dataclass
class SweepResult:
    """What a sweep did: totals and where it wrote."""

    total: int
    ran: int
    skipped: int
    failed: int
    out: Path
    files: list[Path]


def run_sweep(base: dict, spec: SweepSpec, out: Path, *, workers: int = 1, scheduler: str | None = None,
              keep_signals: bool = False, chunk_size: int | None = None,
              progress: Callable[[int, int], None] | None = None) -> SweepResult:
    """Run (or resume) a sweep into ``out``.

    Parameters
    ----------
    base : dict
        Base scenario data (a parsed scenario file with overrides applied).
    spec : SweepSpec
        The points.
    out : Path
        Output folder; holds the manifest, the row logs and the results.
    workers : int
        Local processes.
    scheduler : str, optional
        ``tcp://HOST:PORT`` of a Dask scheduler instead of local processes.
    keep_signals : bool
        Also save every run's signals (``signals/run-NNNNNN.npz``).
    chunk_size : int, optional
        Points per task, run as one compiled batch and logged when it finishes (default: at most
        16 locally, 64 on a Dask cluster, and at least 4 tasks per worker).
    progress : callable, optional
        ``progress(done, total)`` after each chunk.

    Raises
    ------
    PkmctlError
        If ``out`` holds a different sweep.
    """
    from pkmctl.scenario import scenario_from_dict

    scenario_from_dict(base)  # the base must be valid on its own
    points = spec.points()
    if not points:
        raise PkmctlError("the sweep has no points (give --grid or --sample)")
    out.mkdir(parents=True, exist_ok=True)
    logs = out / "rows"
    logs.mkdir(exist_ok=True)
    manifest = {"base": base, "spec": spec.to_json(), "points": len(points)}
    mpath = out / "sweep.json"
    if mpath.exists():
        if json.loads(mpath.read_text(encoding="utf-8")) != json.loads(json.dumps(manifest)):
            raise PkmctlError(f"{out} holds a different sweep (its sweep.json differs); "
                              "use another --out or delete it")
    else:
        tmp = mpath.with_suffix(".part")
        tmp.write_text(json.dumps(manifest, indent=1), encoding="utf-8")
        os.replace(tmp, mpath)
    signals = out / "signals" if keep_signals else None
    if signals:
        signals.mkdir(exist_ok=True)
    done = read_rows(logs)
    todo = [(i, p) for i, p in enumerate(points) if i not in done]
    ex = executor(workers, scheduler)
    size = chunk_size or max(1, min(getattr(ex, "max_chunk", 16),
                                    math.ceil(len(todo) / (4 * ex.workers)) if todo else 1))
    finished = len(done)
    if progress:
        progress(finished, len(points))
    try:
        for rows in ex.map_chunks(base, _chunks(todo, size), str(logs) if ex.writes_logs else None,
                                  str(signals) if signals and ex.writes_logs else None):
            if not ex.writes_logs:
                append_rows(logs / "rows-client.jsonl", rows)
            finished += len(rows)
            if progress:
                progress(finished, len(points))
    finally:
        ex.close()
    rows = read_rows(logs)
    files = consolidate(rows, spec, out)
    failed = sum(r["status"] != "ok" for r in rows.values())
    return SweepResult(len(points), len(todo), len(points) - len(todo), failed, out, files)


def consolidate(rows: dict[int, dict], spec: SweepSpec, out: Path) -> list[Path]:
    """Write ``sweep.parquet`` (one row per point), ``summary.md`` and the plots."""
    import pandas as pd

    frame = pd.DataFrame([rows[k] for k in sorted(rows)])
    path = out / "sweep.parquet"
    tmp = out / "sweep.parquet.part"
    frame.to_parquet(tmp, index=False)
    os.replace(tmp, path)
    files = [path, write_summary(frame, spec, out / "summary.md")]
    files += plot_metrics(frame, spec, out)
    return files


def write_summary(frame, spec: SweepSpec, path: Path) -> Path:
    """Counts by status and statistics of the headline metrics."""
    from pkmctl.experiments.output import markdown_table

    ok = frame[frame["status"] == "ok"]
    lines = ["# Sweep summary\n", f"{len(frame)} runs: " + ", ".join(
        f"{n} {s}" for s, n in frame["status"].value_counts().items()) + ".\n",
        "Swept: " + ", ".join(spec.keys()) + ".\n"]
    rows = []
    for col, label in HEADLINE.items():
        if col in ok and len(ok):
            v = ok[col].astype(float)
            rows.append([label, f"{v.mean():.4g}", f"{v.std():.4g}", f"{v.min():.4g}", f"{v.max():.4g}"])
    if rows:
        lines.append(markdown_table(["metric", "mean", "std", "min", "max"], rows))
    bad = frame[frame["status"] != "ok"].head(10)
    if len(bad):
        lines.append("First failed runs:\n")
        lines += [f"- run {int(r.run_id)}: {r.status}: {r.error}" for r in bad.itertuples()]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def plot_metrics(frame, spec: SweepSpec, out: Path) -> list[Path]:
    """One figure per swept numeric parameter: every headline metric against it."""
    from pkmctl.experiments.figures import plt, save_figure

    ok = frame[frame["status"] == "ok"]
    files = []
    metrics = [c for c in HEADLINE if c in ok]
    for key in spec.keys():
        if key not in ok or not np.issubdtype(ok[key].dtype, np.number) or not metrics:
            continue
        cols = 3
        rows = math.ceil(len(metrics) / cols)
        fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3.2 * rows), squeeze=False)
        for ax, col in zip(axes.ravel(), metrics, strict=False):
            ax.plot(ok[key], ok[col], ".", ms=4, label=f"{len(ok)} runs")
            ax.set(xlabel=key, ylabel=HEADLINE[col])
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
        for ax in axes.ravel()[len(metrics):]:
            ax.axis("off")
        fig.suptitle(f"Metrics against {key}")
        safe = re.sub(r"[^A-Za-z0-9_]+", "_", key)
        files += save_figure(fig, out / f"metrics_vs_{safe}")
    return files
