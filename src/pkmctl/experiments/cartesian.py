"""Cartesian and dual-space control against the joint-space Dual Mode (the paper's future work, §8).

Four controllers on Par2, each with its best velocity observer:

* **Joint DM** — the paper's Dual Mode (the stable adaptation sign of :mod:`pkmctl.control.dual_mode`),
  Table 3's gains;
* **Cartesian CT** — computed torque in task space (:mod:`pkmctl.control.computed_torque`);
* **Cartesian DM** — the DM's sliding surface and adaptation in task space
  (:mod:`pkmctl.control.cartesian_dual_mode`);
* **Dual space** — the joint DM plus a Cartesian correction and the platform's task-space
  feed-forward (:mod:`pkmctl.control.dual_space`).

Every controller has its shipped defaults (each module states its design rule; the task-space ones are
matched to the joint DM's bandwidth at the workspace centre). The runs, each a compiled batch
(:func:`pkmctl.loop.run_batch`):

1. **observer selection** at 20 G: every controller with each of the high-gain (HGO), lead-lag (LL),
   α-β-γ (ABG) and steady-state Kalman (KF) observers at their Table 5 / shipped parameters; the best
   one of each controller, by the RMS of the task-space error vector, is used everywhere after;
2. **20 G and 40 G** on the paper's cycle: the 0.530 m segment of Table 4 (the 20 G stroke of the
   0.125 s quintic) through the workspace centre, go, 75 ms dwell, return, 75 ms dwell, 3 cycles; the G
   level sets the motion time (``fixed_stroke``), so 20 G is Table 4's motion;
3. **the highest G under 500 N·m**, per controller, by bisection on that cycle: a level passes when
   the run completes and the commanded torque never exceeds 500 N·m (no period at the limit); each
   bisection step is one batch of the four controllers' runs, from the bracket [20, 120] G down to a
   width of :data:`G_TOL` (0.25 G);
4. **payloads** 0–2 kg added to the plate (the plant only; every controller keeps the nominal model) at
   20 G;
5. the same four controllers on the **five-bar and the Delta** (their :mod:`pkmctl.experiments.robots`
   cases, gains by its rule: torque gains, γ and M_θ scaled by the joint-inertia ratio, at the joint;
   the CT's acceleration gains and the correction's bandwidth kept).

Errors are ``X_d − DGM(q_m)`` from the measured joints (mm; z points down). Writes ``cartesian.md``,
``cartesian.csv``, ``cartesian_metrics.json`` and the figures.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pkmctl.experiments import paper_scenario
from pkmctl.experiments.runs import JOINT_SENTENCE, figure_links
from pkmctl.figures import legend_right
from pkmctl.loop import run_batch
from pkmctl.output import markdown_table, write_csv, write_json
from pkmctl.plotting import save_figure, subplots
from pkmctl.trajectory import PickAndPlace

__all__ = [
    "ADAPTIVE", "CONTROLLERS", "G_BRACKET", "G_LEVELS", "G_TOL", "OBSERVERS", "PAYLOADS", "ROW_TITLES",
    "STEPS", "STROKE", "Study", "TAU_LIMIT", "adaptation_table", "bisect_max_g", "comparison_table",
    "error_figure", "frozen_adaptation", "max_g_figure", "payload_figure", "reproduce", "robot_gains",
    "robot_scenario", "scenario", "select_observers", "summary"
]

CONTROLLERS = {"Joint DM": "dual_mode", "Cartesian CT": "cartesian_computed_torque",
               "Cartesian DM": "cartesian_dual_mode", "Dual space": "dual_space"}
"""The compared controllers: label to ``controller.kind``."""

OBSERVERS = {"HGO": "high_gain", "LL": "lead_lag", "ABG": "alpha_beta_gamma", "KF": "kalman"}
"""The candidate observers: label to ``observer.kind`` (parameters: Table 5, the Kalman's default)."""

TAU_LIMIT = 500.0
"""The torque limit of the study, N·m per joint (the Par2 motors)."""

STROKE = PickAndPlace(peak_g=20.0).length
"""The paper's cycle: the stroke of Table 4's 20 G quintic of 0.125 s, m (0.530)."""

G_LEVELS = (20.0, 40.0)
"""The fixed comparison levels, G."""

G_BRACKET = (20.0, 120.0)
"""Initial bracket of the bisection, G."""

G_TOL = 0.25
"""Width at which the bisection stops, G: the reported level is within this below the true limit."""

PAYLOADS = (0.0, 0.5, 1.0, 1.5, 2.0)
"""Masses added to the plate, kg."""

_STYLES = ("-", "--", "-.", ":")


@dataclass(frozen=True)
class Study:
    """The sizes of the study (the defaults are the report's; tests run a reduced one).

    Parameters
    ----------
    cycles : int
        Cycles of every run.
    observers : tuple of str
        Candidate observer labels (keys of :data:`OBSERVERS`).
    levels : tuple of float
        Fixed comparison levels, G.
    bracket : tuple of float
        Initial bisection bracket, G.
    tol : float
        Bisection tolerance, G.
    payloads : tuple of float
        Masses added to the plate, kg.
    robots : tuple of str
        ``robot.kind`` of the other robots compared (cases of :mod:`pkmctl.experiments.robots`).
    extra : tuple of str
        Further ``--set`` overrides of every run (e.g. ``"simulation.Ts=0.001"`` in a quick test).
    """

    cycles: int = 3
    observers: tuple[str, ...] = tuple(OBSERVERS)
    levels: tuple[float, ...] = G_LEVELS
    bracket: tuple[float, float] = G_BRACKET
    tol: float = G_TOL
    payloads: tuple[float, ...] = PAYLOADS
    robots: tuple[str, ...] = ("five_bar", "delta")
    extra: tuple[str, ...] = ()

    @property
    def bisection_steps(self) -> int:
        """Bisection steps from the bracket down to the tolerance."""
        lo, hi = self.bracket
        return max(0, math.ceil(math.log2((hi - lo) / self.tol)))

    @property
    def steps(self) -> int:
        """Progress steps :func:`reproduce` reports."""
        return 3 + self.bisection_steps + (1 if self.robots else 0)


STEPS = Study().steps
"""Progress steps of the full study (the ``Experiment`` record's count)."""


def _quoted(key: str, value) -> str:
    return f'{key}="{value}"' if isinstance(value, str) else f"{key}={value!r}"


def scenario(controller: str, observer: str, peak_g: float = 20.0, payload: float = 0.0, cycles: int = 3,
             extra: tuple[str, ...] = ()):
    """One run of the study on the paper's cycle.

    Parameters
    ----------
    controller : str
        ``controller.kind`` (its shipped defaults; the DM-like ones keep Table 3's gains).
    observer : str
        ``observer.kind``.
    peak_g : float
        Peak acceleration, G (it sets the motion time on the :data:`STROKE` segment).
    payload : float
        Mass added to the plate in the plant, kg.
    cycles : int
        Cycles.
    extra : tuple of str
        Further ``--set`` overrides.

    Returns
    -------
    Scenario
    """
    name = f"cartesian_{controller}_{observer}_{peak_g:g}G_{payload:g}kg".replace(".", "p")
    sets = [_quoted("controller.kind", controller), _quoted("observer.kind", observer),
            'trajectory.mode="fixed_stroke"', f"trajectory.stroke={STROKE!r}",
            f"trajectory.peak_g={peak_g!r}",
            f"trajectory.cycles={cycles}", f"plant.payload={payload!r}", f"plant.tau_max={TAU_LIMIT!r}",
            *extra]
    return paper_scenario("table4_dm", sets).replace(name=name)


def _study_run(study: Study, best: dict, label: str, peak_g: float, payload: float = 0.0, extra=()):
    """:func:`scenario` of controller ``label`` with its best observer, the study's cycles and overrides."""
    return scenario(CONTROLLERS[label], OBSERVERS[best[label]], peak_g, payload, study.cycles,
                    (*study.extra, *extra))


def summary(result) -> dict:
    """The study's numbers of one run (or the reason it has none).

    Parameters
    ----------
    result : Run or Exception
        What :func:`~pkmctl.loop.run_batch` returned for the run.

    Returns
    -------
    dict
        ``ok``; when ok, per axis (mm) ``rms``, ``peak`` (largest |error|), ``rms_true``; per joint
        ``peak_tau_cmd`` (N·m, the command before saturation), ``saturation_percent`` (periods whose
        command exceeded the limit), the worst of each (``peak_tau``, ``saturation``), ``rms_norm``
        (the error vector's RMS, mm) and the supervisor's first trip (``trip``, or None); else
        ``status``, the error message.
    """
    if isinstance(result, Exception):
        return {"ok": False, "status": str(result)}
    m = result.metrics()
    meas, axes = m["measured"], result.meta["axes"]
    cmd = np.max(np.abs(result["tau_cmd"]), axis=0)
    sat = [100.0 * v for v in m["saturation"]["fraction"]]
    trip = result.meta["safety"]["trip"]
    return {"ok": True, "status": "ok", "axes": axes,
            "rms": {ax: meas["rms_mm"][ax] for ax in axes},
            "peak": {ax: float(np.max(np.abs(meas["error_peaks_mm"][ax]))) for ax in axes},
            "rms_true": dict(m["true"]["rms_mm"]),
            "rms_norm": float(math.sqrt(sum(v * v for v in meas["rms_mm"].values()))),
            "peak_tau_cmd": cmd.tolist(), "peak_tau": float(np.max(cmd)),
            "saturation_percent": sat, "saturation": float(max(sat)),
            "trip": None if trip is None else f"{trip['reason']} at t = {trip['t']:.3f} s"}


def _batch(scenarios: list) -> list[dict]:
    return [summary(r) for r in run_batch(scenarios)]


def select_observers(study: Study) -> tuple[dict, dict, dict]:
    """Every controller with every candidate observer at 20 G; the best observer of each.

    Parameters
    ----------
    study : Study
        The sizes of the study (cycles, candidate observers, extra overrides).

    Returns
    -------
    best : dict
        Controller label to observer label (the smallest RMS error vector among completed runs).
    table : dict
        ``table[controller][observer]`` = :func:`summary` of the run.
    runs : dict
        Controller label to the :class:`~pkmctl.run.Run` with its best observer (for the figures).
    """
    keys = [(c, o) for c in CONTROLLERS for o in study.observers]
    scs = [scenario(CONTROLLERS[c], OBSERVERS[o], 20.0, cycles=study.cycles, extra=study.extra)
           for c, o in keys]
    results = run_batch(scs)
    table: dict = {c: {} for c in CONTROLLERS}
    for (c, o), res in zip(keys, results, strict=True):
        table[c][o] = summary(res)
    best, runs = {}, {}
    for c in CONTROLLERS:
        done = {o: s for o, s in table[c].items() if s["ok"]}
        best[c] = min(done, key=lambda o: done[o]["rms_norm"]) if done else study.observers[0]
        runs[c] = results[keys.index((c, best[c]))]
    return best, table, runs


def _passes(s: dict) -> bool:
    return s["ok"] and s["peak_tau"] <= TAU_LIMIT


def bisect_max_g(best: dict, study: Study, progress=None, hi_runs: dict | None = None) -> dict:
    """The highest G under the torque limit, per controller, by bisection; every step one batch.

    Parameters
    ----------
    best : dict
        Controller label to observer label.
    study : Study
        Bracket and tolerance.
    progress : callable, optional
        ``progress(description)`` before each step.
    hi_runs : dict, optional
        Summaries at the bracket's two ends already computed (``{label: (lo, hi)}``).

    Returns
    -------
    dict
        Per controller: ``max_g`` (the highest level that passed), ``bracket`` (its final bracket),
        ``history`` (every level tried, with its summary) and ``note`` (when the bracket's end itself
        passed or its start failed).
    """
    lo_g, hi_g = study.bracket
    state = {}
    for c in CONTROLLERS:
        lo_s, hi_s = hi_runs[c] if hi_runs else (None, None)
        state[c] = {"lo": lo_g, "hi": hi_g, "history": [], "note": ""}
        for g, s in ((lo_g, lo_s), (hi_g, hi_s)):
            if s is not None:
                state[c]["history"].append({"G": g, **s})
    if hi_runs is None:
        ends = [(c, g) for c in CONTROLLERS for g in (lo_g, hi_g)]
        for (c, g), s in zip(ends, _batch([_study_run(study, best, c, g) for c, g in ends]), strict=True):
            state[c]["history"].append({"G": g, **s})
    active = []
    for c, st in state.items():
        lo_ok, hi_ok = (_passes(next(h for h in st["history"] if h["G"] == g)) for g in (lo_g, hi_g))
        if hi_ok:
            st["lo"], st["note"] = hi_g, f"passes at the bracket's end, {hi_g:g} G: the limit is higher"
        elif not lo_ok:
            st["hi"], st["lo"], st["note"] = lo_g, None, f"fails at {lo_g:g} G already"
        else:
            active.append(c)
    for k in range(study.bisection_steps):
        if progress:
            progress(f"Cartesian: bisection step {k + 1}/{study.bisection_steps} (max G under "
                     f"{TAU_LIMIT:g} N·m)")
        todo = [c for c in active if state[c]["hi"] - state[c]["lo"] > study.tol]
        if not todo:
            continue
        mids = {c: 0.5 * (state[c]["lo"] + state[c]["hi"]) for c in todo}
        for c, s in zip(todo, _batch([_study_run(study, best, c, mids[c]) for c in todo]), strict=True):
            state[c]["history"].append({"G": mids[c], **s})
            state[c]["lo" if _passes(s) else "hi"] = mids[c]
    return {c: {"max_g": st["lo"], "bracket": [st["lo"], st["hi"]], "note": st["note"],
                "history": sorted(st["history"], key=lambda h: h["G"])} for c, st in state.items()}


ADAPTIVE = tuple(c for c, kind in CONTROLLERS.items() if kind != "cartesian_computed_torque")
"""The compared controllers that adapt θ̂ (the DM's (8)–(11))."""


def frozen_adaptation(best: dict, study: Study, peak_g: float) -> dict:
    """The adaptive controllers at ``peak_g`` with ``γ = 0`` (``θ̂`` frozen at 0): what the adaptation
    itself costs or brings there.

    Parameters
    ----------
    best : dict
        Controller label to observer label.
    study : Study
        Cycles and overrides.
    peak_g : float
        Level, G.

    Returns
    -------
    dict
        Controller label (of :data:`ADAPTIVE`) to :func:`summary`.
    """
    runs = _batch([_study_run(study, best, c, peak_g, extra=("controller.gamma=0.0",)) for c in ADAPTIVE])
    return dict(zip(ADAPTIVE, runs, strict=True))


def adaptation_table(adapted: dict, frozen: dict) -> str:
    """Markdown table: RMS error vector and peak torque command with the adaptation and with γ = 0.

    Parameters
    ----------
    adapted, frozen : dict
        Controller label to :func:`summary`, with the shipped γ and with γ = 0.
    """
    def cell(s, key, fmt):
        return format(s[key], fmt) if s["ok"] else "failed"

    rows = [[c, cell(adapted[c], "rms_norm", ".3f"), cell(frozen[c], "rms_norm", ".3f"),
             cell(adapted[c], "peak_tau", ".1f"), cell(frozen[c], "peak_tau", ".1f")] for c in frozen]
    return markdown_table(["Controller", "RMS error vector, adapting [mm]", "RMS error vector, γ = 0 [mm]",
                           "Peak torque command, adapting [N·m]", "Peak torque command, γ = 0 [N·m]"], rows)


def _cells(s: dict, axes: tuple[str, ...]) -> list[str]:
    """Table cells of one run: RMS, peak |error| per axis, peak command, time at the limit."""
    if not s["ok"]:
        return ["failed"] * 4
    return [" / ".join(f"{s['rms'][a]:.3f}" for a in axes), " / ".join(f"{s['peak'][a]:.3f}" for a in axes),
            " / ".join(f"{v:.1f}" for v in s["peak_tau_cmd"]),
            " / ".join(f"{v:.1f}" for v in s["saturation_percent"])]


ROW_TITLES = ("RMS error {axes} [mm]", "Peak abs. error {axes} [mm]", "Peak torque command, {joints} [N·m]",
              "Time at the torque limit, {joints} [% of periods]")


def comparison_table(summaries: dict, best: dict, axes: tuple[str, ...], n: int,
                     first: list | None = None) -> str:
    """Markdown table: one column per controller (with its observer), the rows of :data:`ROW_TITLES`.

    Parameters
    ----------
    summaries : dict
        Controller label to :func:`summary`.
    best : dict
        Controller label to observer label.
    axes : tuple of str
        Task axes.
    n : int
        Joints.
    first : list, optional
        A first row (title, then one cell per controller).
    """
    joints = "joint " + " / ".join(str(i + 1) for i in range(n))
    header = ["Performance", *[f"{c} + {best[c]}" for c in summaries]]
    cells = {c: _cells(s, axes) for c, s in summaries.items()}
    rows = [first] if first else []
    rows += [[t.format(axes=" / ".join(axes), joints=joints)] + [cells[c][i] for c in summaries]
             for i, t in enumerate(ROW_TITLES)]
    trips = [s.get("trip") or "none" if s["ok"] else "—" for s in summaries.values()]
    rows.append(["Supervisor (monitor): first trip", *trips])
    return markdown_table(header, rows)


def _csv_rows(condition: str, summaries: dict, best: dict, peak_g: dict, payload: float) -> list[list]:
    rows = []
    for c, s in summaries.items():
        base = [condition, c, best[c], peak_g[c] if isinstance(peak_g, dict) else peak_g, payload]
        if not s["ok"]:
            rows.append(base + [""] * 7 + [s["status"]])
            continue
        ax = s["axes"]
        rows.append(base + [s["rms"][ax[0]], s["rms"][ax[-1]], s["peak"][ax[0]], s["peak"][ax[-1]],
                            s["rms_norm"], s["peak_tau"], s["saturation"], "ok"])
    return rows


def error_figure(runs: dict, path: Path, best: dict) -> list[Path]:
    """One-cycle task-space errors (mm) of every controller at each level: axes by row, levels by column.

    Parameters
    ----------
    runs : dict
        ``runs[level][controller]`` = Run.
    path : Path
        File stem.
    best : dict
        Controller label to observer label (legends).
    """
    levels = list(runs)
    first = next(iter(runs[levels[0]].values()))
    axes = first.meta["axes"]
    fig, panels = subplots(len(axes), len(levels), figsize=(5.2 * len(levels) + 2.5, 2.6 * len(axes) + 0.8),
                           squeeze=False)
    for j, g in enumerate(levels):
        for i, ax_name in enumerate(axes):
            ax = panels[i, j]
            for (c, run), ls in zip(runs[g].items(), _STYLES, strict=False):
                mask = run["t"] < run.meta["cycle_time"]
                ax.plot(run["t"][mask], 1e3 * run["e_X_measured"][mask, i], ls, lw=1.2,
                        label=f"{c} + {best[c]}")
            ax.set(xlabel="t [s]", ylabel=f"e_{ax_name} = {ax_name}_d − {ax_name} [mm]")
            ax.set_title(f"{g:g} G, one cycle, error {ax_name}", fontsize=10)
            ax.grid(alpha=0.3)
    legend_right(panels[0, -1])
    return save_figure(fig, path)


def max_g_figure(bisection: dict, path: Path, best: dict) -> list[Path]:
    """Peak torque command and RMS error against the G level of every run of the bisection.

    Parameters
    ----------
    bisection : dict
        :func:`bisect_max_g`'s result.
    path : Path
        File stem.
    best : dict
        Controller label to observer label (legends).
    """
    fig, (a1, a2) = subplots(1, 2, figsize=(12.5, 4.3))
    for k, (c, b) in enumerate(bisection.items()):
        done = [h for h in b["history"] if h["ok"]]
        gs = [h["G"] for h in done]
        label = f"{c} + {best[c]}"
        a1.plot(gs, [h["peak_tau"] for h in done], "o-", ms=3.5, color=f"C{k}", label=label)
        a2.semilogy(gs, [h["rms_norm"] for h in done], "o-", ms=3.5, color=f"C{k}", label=label)
        if b["max_g"] is not None:
            a1.axvline(b["max_g"], color=f"C{k}", ls=":", lw=1)
    a1.axhline(TAU_LIMIT, color="r", ls="--", lw=1, label=f"limit {TAU_LIMIT:g} N·m")
    a1.set(xlabel="peak acceleration [G]", ylabel="peak |τ_cmd| over the joints [N·m]",
           title="Bisection runs: peak torque command (dotted: the max G found)")
    a2.set(xlabel="peak acceleration [G]", ylabel="RMS task-space error vector [mm]",
           title="Bisection runs: tracking error")
    for ax in (a1, a2):
        ax.grid(alpha=0.3, which="both")
    a1.legend(fontsize=8, loc="upper left")
    legend_right(a2)
    return save_figure(fig, path)


def payload_figure(payloads: dict, path: Path, best: dict) -> list[Path]:
    """RMS error per axis and peak torque command against the payload.

    Parameters
    ----------
    payloads : dict
        ``payloads[mass][controller]`` = :func:`summary`.
    path : Path
        File stem.
    best : dict
        Controller label to observer label (legends).
    """
    masses = sorted(payloads)
    axes = next(s for s in payloads[masses[0]].values() if s["ok"])["axes"]
    fig, panels = subplots(1, len(axes) + 1, figsize=(4.6 * (len(axes) + 1) + 2.5, 4.0), squeeze=False)
    for k, c in enumerate(CONTROLLERS):
        ok = [m for m in masses if payloads[m][c]["ok"]]
        for i, a in enumerate(axes):
            panels[0, i].plot(ok, [payloads[m][c]["rms"][a] for m in ok], "o-", color=f"C{k}",
                              label=f"{c} + {best[c]}")
        panels[0, -1].plot(ok, [payloads[m][c]["peak_tau"] for m in ok], "o-", color=f"C{k}",
                           label=f"{c} + {best[c]}")
    for i, a in enumerate(axes):
        panels[0, i].set(xlabel="payload on the plate [kg]", ylabel=f"RMS error {a} [mm]",
                         title=f"RMS error {a}, 20 G")
    panels[0, -1].set(xlabel="payload on the plate [kg]", ylabel="peak |τ_cmd| [N·m]",
                      title="Peak torque, 20 G")
    for ax in panels[0]:
        ax.grid(alpha=0.3)
    legend_right(panels[0, -1])
    return save_figure(fig, path)


def robot_gains(kind: str, controller: str) -> dict[str, object]:
    """The gain keys of ``controller`` on one of :mod:`pkmctl.experiments.robots`' cases, by its rule.

    The DM-like keys (``K``, ``d_bar``, ``gamma``, ``M_theta``) are Par2's joint-side values times the
    joint-inertia ratio, at the joint; the computed torque's gains are accelerations per error and the
    dual-space correction's a bandwidth, so they are kept.

    Parameters
    ----------
    kind : str
        ``robot.kind`` of the case.
    controller : str
        ``controller.kind``.

    Returns
    -------
    dict
        ``controller.KEY`` to value (empty for the computed torque).
    """
    from pkmctl.experiments import robots as robots_exp

    if controller == "cartesian_computed_torque":
        return {}
    case = next(c for c in robots_exp.CASES if c.kind == kind)
    robot = paper_scenario("table4_dm", case.settings).robot.robot()
    keys = robots_exp.scaled_gains(paper_scenario("table4_dm"), robots_exp.inertia_ratio(robot),
                                   robot.n_joints)
    if controller != "dual_mode":
        keys.pop("controller.theta0", None)
    return keys


def robot_scenario(kind: str, controller: str, observer: str, cycles: int = 3, extra: tuple[str, ...] = ()):
    """One run on one of :mod:`pkmctl.experiments.robots`' cases (its cycle, torque limit and
    :func:`robot_gains`).

    Parameters
    ----------
    kind : str
        ``robot.kind`` of the case (``"five_bar"``, ``"delta"``).
    controller : str
        ``controller.kind``.
    observer : str
        ``observer.kind``.
    cycles : int
        Cycles.
    extra : tuple of str
        Further ``--set`` overrides.

    Returns
    -------
    Scenario
    """
    from pkmctl.experiments import robots as robots_exp

    case = next(c for c in robots_exp.CASES if c.kind == kind)
    keys = robot_gains(kind, controller)
    sets = [*case.settings, _quoted("controller.kind", controller), _quoted("observer.kind", observer),
            f"trajectory.cycles={cycles}", *extra,
            *[_quoted(k, v) if not isinstance(v, list) else f"{k}={v!r}" for k, v in keys.items()]]
    return paper_scenario("table4_dm", sets).replace(name=f"cartesian_{kind}_{controller}_{observer}")


def _other_robot_scenarios(kind: str, best: dict, study: Study) -> tuple[object, dict, dict]:
    """The four controllers on one of :mod:`pkmctl.experiments.robots`' cases, gains by its rule."""
    from pkmctl.experiments import robots as robots_exp

    case = next(c for c in robots_exp.CASES if c.kind == kind)
    out = {c: robot_scenario(kind, ctrl, OBSERVERS[best[c]], study.cycles, study.extra)
           for c, ctrl in CONTROLLERS.items()}
    return case, out, {c: robot_gains(kind, ctrl) for c, ctrl in CONTROLLERS.items()}


def _pct(a: float, b: float) -> str:
    return f"{100 * (1 - a / b):.0f} %" if b > 0 else "—"


def _finding(s20: dict, smax: dict, bis: dict) -> str:
    """One paragraph computed from the numbers."""
    dm = s20["Joint DM"]["rms_norm"]
    parts = [f"{c}: {s['rms_norm']:.3f} mm ({_pct(s['rms_norm'], dm)} below the joint DM's {dm:.3f} mm)"
             for c, s in s20.items() if c != "Joint DM" and s["ok"]]
    best = max((c for c in bis if bis[c]["max_g"] is not None), key=lambda c: bis[c]["max_g"], default=None)
    text = "**At 20 G**, RMS task-space error vector: " + "; ".join(parts) + "."
    if best:
        text += (f" **Highest level under {TAU_LIMIT:g} N·m:** " + ", ".join(
            f"{c} {b['max_g']:.2f} G" for c, b in bis.items() if b["max_g"] is not None)
                 + f" (highest: {best}).")
    return text + "\n"


def _introduction(runs20: dict, robot, study: Study) -> list[str]:
    """The report's first paragraphs, with the settings the runs used."""
    first = runs20["Joint DM"]
    settings = {c: r.meta["scenario"]["controller"] for c, r in runs20.items()
                if not isinstance(r, Exception)}
    ct = settings.get("Cartesian CT", {})
    ds = settings.get("Dual space", {})
    gains = (f"CT K_p = {ct['K_p']:g} 1/s², K_d = {ct['K_d']:g} 1/s, the DM's two error poles at the "
             "workspace centre" if ct else "")
    centre = ", ".join(f"{v:g}" for v in robot.centre)
    return [
        "# Cartesian and dual-space control against the joint-space Dual Mode\n",
        "The paper's future work asks for \"new control schemes in the task (Cartesian) space\". Four "
        "controllers on the simulated Par2 (rigid plant, quantized encoders "
        f"{first.meta['encoder_resolution_rad']:.3g} rad at the joint, T_s = {first.meta['Ts'] * 1e3:g} ms): "
        "the **joint DM** (the paper's Dual Mode, Table 3), **Cartesian CT** (computed torque on the "
        "task-space error X_d − DGM(q_m), through J_m⁻¹ and the nominal full model), the **Cartesian DM** "
        "(the DM's sliding surface s_X = ė_X + λe_X and adaptation in task space, the platform mass in "
        "the regressor) and **dual space** (the joint DM plus J_mᵀ[M̂_tot(Ẍ_d − g) + K_X e_X + D_X ė_X]). "
        "Equations, sources, stability notes and design rules: `docs/cartesian.md`. The task-space "
        f"controllers' defaults match the joint DM's bandwidth ({gains}; the Cartesian DM's gains are "
        "Table 3's carried to the platform by the RMS singular value of J_m; the dual-space correction is "
        f"critically damped at ω_c = {ds.get('omega_c', float('nan')):g} rad/s = λ on the platform's "
        "inertia), so the comparison is one of structure. Every controller keeps the nominal model; "
        "payloads are in the plant only.\n",
        f"**The paper's cycle:** the {STROKE:.3f} m segment of Table 4 along x through ({centre}) m, "
        f"quintic, go, {first.meta['scenario']['trajectory']['dwell_time'] * 1e3:g} ms dwell, return, "
        f"dwell, {study.cycles} cycles; the G level sets the motion time (0.125 s at 20 G, as in Table 4). "
        "Errors are X_d − DGM(q_m) from the measured joints, in mm (z points down); torques are the "
        f"commands before the {TAU_LIMIT:g} N·m saturation; the time at the limit is the share of the "
        f"periods whose command exceeded it. {JOINT_SENTENCE}\n",
        "## Observer selection (20 G)\n",
        "Each controller ran with each observer (HGO ε = 2 ms, LL τ_1 = 1 ms, ABG 0.95/0.5/0.5 as printed "
        "— Table 5 — and the steady-state Kalman filter, not in the paper, at its default); the best, by "
        "the RMS of the task-space error vector, is used in every table below.\n"]


def reproduce(out: Path, progress=None, study: Study | None = None) -> list[Path]:
    """Run the study; write ``cartesian.md``, ``cartesian.csv``, ``cartesian_metrics.json`` and figures.

    Parameters
    ----------
    out : Path
        A (staging) folder to write into.
    progress : callable, optional
        Called as ``progress(description)`` :attr:`Study.steps` times.
    study : Study, optional
        The sizes (default: the report's).

    Returns
    -------
    list of Path
        The files written.
    """
    study = study or Study()

    def say(text):
        if progress:
            progress(text)

    say(f"Cartesian: {len(CONTROLLERS)} controllers × {len(study.observers)} observers at 20 G")
    best, selection, runs20 = select_observers(study)
    s20 = {c: selection[c][best[c]] for c in CONTROLLERS}

    say("Cartesian: the fixed levels and the bisection's bracket")
    levels = [g for g in study.levels if g != 20.0]
    lo_g, hi_g = study.bracket
    keys = [(c, g) for g in [*levels, hi_g] for c in CONTROLLERS]
    scs = [_study_run(study, best, c, g) for c, g in keys]
    results = run_batch(scs)
    at = {g: {} for g in [*levels, hi_g]}
    level_runs = {20.0: {c: r for c, r in runs20.items() if not isinstance(r, Exception)},
                  **{g: {} for g in levels}}
    for (c, g), res in zip(keys, results, strict=True):
        at[g][c] = summary(res)
        if g in level_runs and not isinstance(res, Exception):
            level_runs[g][c] = res
    ends = {c: (s20[c] if lo_g == 20.0 else None, at[hi_g][c]) for c in CONTROLLERS}
    if lo_g != 20.0:
        lo = _batch([_study_run(study, best, c, lo_g)
                     for c in CONTROLLERS])
        ends = {c: (s, at[hi_g][c]) for c, s in zip(CONTROLLERS, lo, strict=True)}
    bis = bisect_max_g(best, study, progress, ends)
    top = max(study.levels)
    adapted = s20 if top == 20.0 else at[top]
    frozen = frozen_adaptation(best, study, top)
    smax = {}
    for c, b in bis.items():
        hit = [h for h in b["history"] if h["G"] == b["max_g"]]
        smax[c] = hit[0] if hit else {"ok": False, "status": b["note"]}

    say(f"Cartesian: payloads {', '.join(f'{m:g}' for m in study.payloads)} kg at 20 G")
    pkeys = [(m, c) for m in study.payloads if m != 0.0 for c in CONTROLLERS]
    pres = _batch([_study_run(study, best, c, 20.0, m)
                   for m, c in pkeys])
    payloads = {m: {} for m in study.payloads}
    if 0.0 in payloads:
        payloads[0.0] = dict(s20)
    for (m, c), s in zip(pkeys, pres, strict=True):
        payloads[m][c] = s

    others = {}
    if study.robots:
        say(f"Cartesian: the four controllers on the {' and the '.join(study.robots)}")
        for kind in study.robots:
            case, scs_o, rule = _other_robot_scenarios(kind, best, study)
            others[kind] = {"case": case, "rule": rule, "runs": dict(zip(scs_o, _batch(list(scs_o.values())),
                                                                         strict=True)),
                            "robot": scs_o["Joint DM"].robot.robot()}

    robot = scs[0].robot.robot()
    axes, n = tuple(robot.axes), robot.n_joints
    doc = _introduction(runs20, robot, study)
    sel_rows = [[f"{c}: RMS error vector [mm]"] + [
        (f"**{selection[c][o]['rms_norm']:.3f}**" if o == best[c] else f"{selection[c][o]['rms_norm']:.3f}")
        if selection[c][o]["ok"] else "failed" for o in study.observers] for c in CONTROLLERS]
    doc.append(markdown_table(["Controller", *study.observers], sel_rows))
    doc.append("Best observer: " + ", ".join(f"{c} → {best[c]}" for c in CONTROLLERS) + ".\n")
    doc += ["## 20 G\n", comparison_table(s20, best, axes, n)]
    for g in levels:
        doc += [f"## {g:g} G\n", comparison_table(at[g], best, axes, n)]
    doc += [f"## The highest G under {TAU_LIMIT:g} N·m\n",
            f"Bisection on the paper's cycle, bracket [{lo_g:g}, {hi_g:g}] G, tolerance {study.tol:g} G "
            f"({study.bisection_steps} steps, each one batch of the four controllers' runs): a level passes "
            f"when the run completes and no torque command exceeds {TAU_LIMIT:g} N·m. The reported level "
            f"passed; the true limit is below it plus {study.tol:g} G. The supervisor monitors (its default "
            "limits, e.g. 25 rad/s, are for the 20 G experiment; a trip is reported, not acted on).\n",
            comparison_table(smax, best, axes, n, ["Highest G under the limit"] + [
                f"{bis[c]['max_g']:.2f}" if bis[c]["max_g"] is not None else bis[c]["note"]
                for c in CONTROLLERS])]
    notes = [f"{c}: {b['note']}" for c, b in bis.items() if b["note"]]
    if notes:
        doc.append("Notes: " + "; ".join(notes) + ".\n")
    doc += [f"## The adaptation at {top:g} G\n",
            "The DM's adaptation is a discrete gradient step whose gain grows with the square of the "
            "regressor, i.e. with the reference acceleration: the same controllers with γ = 0 (θ̂ frozen at "
            "0, everything else unchanged) show what the adaptation costs or brings at the top level.\n",
            adaptation_table(adapted, frozen)]
    doc += ["## Payloads (20 G)\n",
            "Mass added to the plate (nominal M_tp = 0.5 kg); the controllers keep the nominal model. RMS "
            f"error {' / '.join(axes)} [mm] and peak torque command [N·m] per controller.\n"]
    prow = [[f"{m:g}"] + [(f"{payloads[m][c]['rms'][axes[0]]:.3f} / {payloads[m][c]['rms'][axes[1]]:.3f} · "
                           f"{payloads[m][c]['peak_tau']:.0f}") if payloads[m][c]["ok"] else "failed"
                          for c in CONTROLLERS] for m in study.payloads]
    doc.append(markdown_table(["Payload [kg]", *[f"{c} + {best[c]}" for c in CONTROLLERS]], prow))
    doc.append(_finding(s20, smax, bis))
    figs = error_figure({g: level_runs[g] for g in (20.0, *levels) if level_runs[g]},
                        out / "cartesian_errors_20G_40G", best)
    figs += max_g_figure(bis, out / "cartesian_max_g_bisection", best)
    figs += payload_figure(payloads, out / "cartesian_payloads_20G", best)
    csv_rows = _csv_rows("20G", s20, best, 20.0, 0.0)
    for g in levels:
        csv_rows += _csv_rows(f"{g:g}G", at[g], best, g, 0.0)
    csv_rows += _csv_rows("max_G", smax, best, {c: bis[c]["max_g"] for c in CONTROLLERS}, 0.0)
    for m in study.payloads:
        csv_rows += _csv_rows(f"payload_{m:g}kg", payloads[m], best, 20.0, m)
    for c in CONTROLLERS:
        for o in study.observers:
            csv_rows += _csv_rows(f"observer_selection_{o}", {c: selection[c][o]}, {c: o}, 20.0, 0.0)
    other_json = {}
    if others:
        doc += ["## The five-bar and the Delta\n",
                "The same four controllers with the observers chosen on Par2, on the cases of the robots "
                "comparison (five-bar: DexTAR-like, horizontal, 0.3 m at 15 G under 20 N·m; Delta: the "
                "25/305/25 mm arch at 20 G under 320 N·m). Gains by that comparison's rule: the DM-like keys "
                "(K, d̄, γ, M_θ) are Par2's joint-side values times the joint-inertia ratio, at the joint; "
                "the CT's acceleration gains and the dual-space correction's bandwidth are kept (they are "
                "bandwidths).\n"]
        for kind, o in others.items():
            sums = o["runs"]
            r = o["robot"]
            doc += [f"### {o['case'].title}\n", comparison_table(sums, best, tuple(r.axes), r.n_joints)]
            csv_rows += _csv_rows(f"{kind}", sums, best, o["case"].peak_g, 0.0)
            other_json[kind] = {"title": o["case"].title, "gains_from_rule": o["rule"], "runs": sums}
    doc.append(figure_links(figs, {
        "cartesian_errors_20G_40G": "One-cycle task-space errors of the four controllers at 20 G and 40 G",
        "cartesian_max_g_bisection": f"Peak torque command and error of every bisection run (limit "
                                     f"{TAU_LIMIT:g} N·m)",
        "cartesian_payloads_20G": "RMS errors and peak torque against the payload, 20 G"}))
    (out / "cartesian.md").write_text("\n".join(doc), encoding="utf-8")
    header = ["condition", "controller", "observer", "peak_g", "payload_kg", "rms_x_mm", "rms_z_mm",
              "peak_abs_x_mm", "peak_abs_z_mm", "rms_norm_mm", "peak_tau_cmd_Nm", "saturation_percent",
              "status"]
    data = {"experiment": "cartesian", "controllers": CONTROLLERS, "observers": OBSERVERS,
            "best_observer": best,
            "tau_limit_Nm": TAU_LIMIT, "stroke_m": STROKE, "cycles": study.cycles,
            "observer_selection": selection, "levels": {"20": s20, **{f"{g:g}": at[g] for g in levels}},
            "bisection": {"bracket": list(study.bracket), "tolerance_G": study.tol,
                          "steps": study.bisection_steps,
                          "controllers": bis},
            "adaptation": {"peak_g": top, "adapting": {c: adapted[c] for c in ADAPTIVE}, "gamma_0": frozen},
            "max_g": smax, "payloads": {f"{m:g}": payloads[m] for m in study.payloads},
            "other_robots": other_json,
            "controller_settings": {c: runs20[c].meta["scenario"]["controller"] for c in CONTROLLERS
                                    if not isinstance(runs20[c], Exception)}}
    return [out / "cartesian.md", write_csv(out / "cartesian.csv", header, csv_rows),
            write_json(out / "cartesian_metrics.json", data)] + figs
