"""Sections 7.2 and 7.3 on the robot with bending arms: piezo H∞ loop shaping with and without
anti-windup, end-point velocity feedback, input shaping (7.1), compared at 20, 30 and 40 G.

The robot: Par2 with one bending mode per arm (40 Hz with the hubs held, ζ = 0.01), a pair of piezo
patches per arm (k_p = 0.010 N·m/V, the ±10 V → 0–400 V amplifier), the platform accelerometer;
DM + HGO as in Table 4. The paper's cycle: the 20 G stroke and the 75 ms dwell kept at every G
(``mode = "fixed_stroke"``: the motion time shortens as G grows). Remedies: none; the best input
shaper (7.1); the piezo loop (7.2) designed at the nominal point (20 G's last stop point) with and
without anti-windup (the default weight, and a 60 times stronger one that saturates the amplifier),
and scheduled over the workspace; the two section 7.3 controllers, end-point velocity feedback on
top of the DM and the flexibility-aware LQG (computed torque plus LQ feedback of the rigid and elastic
coordinates, Kalman-estimated from the encoders and the accelerometer); the combinations (shaper + a
stage). The targets are checked against the measured rows (:func:`targets`). Robustness at 20 G: the
designs kept, the bending frequency ±20 % and the payload +1 kg. Design plots: the identified model
against its experiment, the singular values of the plant, the shaped plant, the controller and the
closed-loop sensitivity, ε claimed against achieved over the margin; the LQG's platform error and its
estimate of the arms' bending.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pkmctl.control.glover_mcfarlane import loop_responses, margin_sweep
from pkmctl.control.hinf_routes import compare_routes
from pkmctl.experiments import paper_scenario
from pkmctl.experiments.runs import figure_links
from pkmctl.experiments.vibrations import dwell_oscillation
from pkmctl.figures import legend_below
from pkmctl.loop import prepare, run_compiled
from pkmctl.lti import StateSpace, band_pass_weight
from pkmctl.output import markdown_table, write_json
from pkmctl.plant.auxiliary import AuxPacked
from pkmctl.plotting import save_figure, subplots
from pkmctl.run import assemble_run
from pkmctl.vibration import VIBRATION

__all__ = [
    "BENDING", "CAPTIONS", "COMPOSITE", "END_POINT", "F_BEND", "G_LEVELS", "HIGH_GAIN", "PIEZO", "RIGID",
    "SHAPERS", "TARGETS", "best_shaper", "composite_summary", "design_figures", "design_summary",
    "lqg_figure", "markdown", "metrics", "piezo_designs", "reproduce", "robustness_cases", "route_rows",
    "run_with", "saturation_figure", "scenario", "scheduled_case", "stages", "targets", "zoom_figures"
]

F_BEND = 40.0
BENDING = [f"plant.bending_hz={F_BEND}", "plant.bending_zeta=0.01", "plant.substeps=4", "plant.piezo=true",
           "sensor.accelerometer=true"]
G_LEVELS = (20.0, 30.0, 40.0)
SHAPERS = ("zv", "zvd", "ei")
END_POINT = {"feedback": "end_point", "damping": 100.0, "observer_hz": 5.0, "filter_hz": 500.0}
PIEZO = {"weight_gain": 1.0, "margin": 0.3}
COMPOSITE = "flexibility-aware LQG (7.3)"
"""The name of the ``[vibration] kind = "composite"`` remedy in the tables."""
HIGH_GAIN = 60.0
"""Weight gain of the aggressive piezo design, V/(m/s²): it saturates the amplifier at every G."""


def scenario(g: float, extra=(), stroke: float | None = None):
    """The paper's cycle at ``g`` G on the bending robot (stroke of the 20 G cycle unless given).

    Parameters
    ----------
    g : float
        Requested peak acceleration (G).
    extra : iterable of str
        Further ``--set`` overrides (they take precedence over the bending robot's).
    stroke : float, optional
        Stroke (m); default the 20 G cycle's.
    """
    base = paper_scenario("table4_dm")
    L = stroke if stroke is not None else base.trajectory.length
    given = {e.split("=")[0] for e in extra}
    bending = [b for b in BENDING if b.split("=")[0] not in given]  # extra overrides the robot's defaults
    return paper_scenario("table4_dm", [*bending, 'trajectory.mode="fixed_stroke"', f"trajectory.stroke={L}",
                                        f"trajectory.peak_g={g}", *extra])


def run_with(sc, stage=None):
    """Simulate ``sc`` with the vibration stage ``stage`` (a built Component) in place of its own.

    Parameters
    ----------
    sc : Scenario
        The scenario.
    stage : Component, optional
        A built vibration stage replacing the scenario's own (None: keep it).
    """
    prepared = prepare(sc)
    if stage is not None:
        aux = prepared.aux.copy()
        aux[AuxPacked.STAGE] = 1.0
        prepared = prepared.replace(vibration=stage, aux=aux)
    return assemble_run(prepared, run_compiled(prepared))


def metrics(run) -> dict:
    """The comparison's metrics of one run.

    Parameters
    ----------
    run : Run
        A simulated run.
    """
    m = run.metrics()
    ro = m["residual_oscillation"]["platform_x_mm"]
    out = {"platform_p2p_mm": ro["peak_to_peak"], "settling_s": ro["settling_time_s"],
           "stop_error_mm": max(abs(v) for v in m["true"]["stop_point_errors_mm"]["x"]),
           "peak_torque_Nm": max(m["peak_abs_torque_Nm"]), "cycle_time_s": run.meta["cycle_time"],
           "dwell_s": float(np.diff(run.meta["dwell_windows"][-1])[0])}
    Ts = run.meta["Ts"]
    if "piezo_voltage" in run.signals and "u_aux" in run.signals:
        v = run["piezo_voltage"]
        out["peak_piezo_V"] = float(np.max(np.abs(v - 200.0)))
        out["saturated_s"] = float(np.sum(np.any(np.abs(run["u_aux"]) >= 10.0 * (1 - 1e-9), axis=1)) * Ts)
    else:
        out["peak_piezo_V"], out["saturated_s"] = 0.0, 0.0
    return out


def _cut(p2p: float, ref: float) -> float:
    return 100.0 * (1.0 - p2p / ref)


def best_shaper(g: float = 20.0) -> tuple[list[str], dict]:
    """The shaper (type, frequency) with the smallest residual at ``g``: its overrides and the search.

    Parameters
    ----------
    g : float
        Requested peak acceleration (G).
    """
    none = run_with(scenario(g))
    f_ring = none.metrics()["residual_oscillation"]["platform_x_mm"]["dominant_hz"]
    search = {}
    for f in sorted({round(f_ring, 1), F_BEND}):
        for s in SHAPERS:
            extra = [f'trajectory.shaper="{s}"', f"trajectory.shaper_hz={f}", "trajectory.shaper_zeta=0.05"]
            search[(s, f)] = (extra, metrics(run_with(scenario(g, extra))))
    key = min(search, key=lambda k: search[k][1]["platform_p2p_mm"])
    return search[key][0], {f"{s} at {f:g} Hz": r for (s, f), (_, r) in search.items()} | {"best": list(key)}


def piezo_designs(schedule_points: int = 1, stroke: float | None = None, **kw):
    """The loop-shaping kind and its designs on the nominal 20 G scenario (or another stroke).

    Parameters
    ----------
    schedule_points : int
        Design points along the path.
    stroke : float, optional
        Stroke (m); default the 20 G cycle's.
    kw : dict
        Further fields of the loop-shaping kind (e.g. ``weight_gain``, ``schedule``).
    """
    kind = VIBRATION["loop_shaping"](**{**PIEZO, "schedule_points": schedule_points, **kw})
    sc = scenario(20.0, ['vibration.kind="loop_shaping"'], stroke)
    prepared = prepare(scenario(20.0, stroke=stroke))
    aux = prepared.aux
    return kind, kind.designs(prepared.replace(scenario=sc, aux=aux))


def stages(designs, kind, nominal, hot=None) -> dict:
    """The compiled stages of the remedies, built once on the nominal run (``hot``: the designs of
    :data:`HIGH_GAIN`).

    Parameters
    ----------
    designs : list of Design
        The nominal loop-shaping designs.
    kind : LoopShapingDamping
        Their kind (schedule, axis).
    nominal : PreparedRun
        The nominal 20 G run the stages are built on.
    hot : list of Design, optional
        The designs of :data:`HIGH_GAIN` (None: not built).
    """
    from pkmctl.vibration.piezo_damping import stage

    ep = VIBRATION["end_point"](**END_POINT)
    out = {"piezo H∞, anti-windup": stage(nominal, designs, True, kind.schedule, kind.axis),
           "piezo H∞, no anti-windup": stage(nominal, designs, False, kind.schedule, kind.axis)}
    if hot is not None:
        out["piezo H∞ high gain, anti-windup"] = stage(nominal, hot, True, kind.schedule, kind.axis)
        out["piezo H∞ high gain, no anti-windup"] = stage(nominal, hot, False, kind.schedule, kind.axis)
    lqg = VIBRATION["composite"]()
    return out | {"end-point feedback (7.3)": ep.build(nominal), COMPOSITE: lqg.build(nominal)}


def reproduce(out: Path, progress=None, g_levels=G_LEVELS, robustness: bool = True,
              scheduled: bool = True) -> list[Path]:
    """Write ``vibration-control.md``, ``vibration-control.json`` and the figures.

    Parameters
    ----------
    out : Path
        Folder to write into.
    progress : callable, optional
        Called before each of the four stages.
    g_levels : tuple of float
        Peak accelerations compared, G.
    robustness : bool
        Run the ±20 % bending-frequency and +1 kg payload cases.
    scheduled : bool
        Run the scheduled design off its design points.

    Returns
    -------
    list of Path
        The files written.
    """
    out.mkdir(parents=True, exist_ok=True)
    say = progress or (lambda s: None)
    say("Vibration control: identification and loop-shaping design at the stop point")
    kind, designs = piezo_designs()
    _, hot = piezo_designs(weight_gain=HIGH_GAIN)
    nominal = prepare(scenario(20.0))
    built = stages(designs, kind, nominal, hot)
    figs = design_figures(designs[0], kind, out)
    say("Vibration control: the best input shaper at 20 G")
    shaper, shaper_search = best_shaper(20.0)
    say("Vibration control: remedies at " + ", ".join(f"{g:g}" for g in g_levels) + " G")
    table, runs = {}, {}
    for g in g_levels:
        cases = {"no remedy (DM + HGO)": ([], None), "best shaper (7.1)": (shaper, None)}
        cases |= {name: ([], st) for name, st in built.items()}
        cases |= {f"shaper + {name}": (shaper, st) for name, st in built.items()
                  if "no anti" not in name and "high" not in name}
        for name, (extra, st) in cases.items():
            r = run_with(scenario(g, extra), st)
            runs[(g, name)] = r
            table.setdefault(g, {})[name] = metrics(r)
        ref = table[g]["no remedy (DM + HGO)"]["platform_p2p_mm"]
        for row in table[g].values():
            row["cut_pct"] = _cut(row["platform_p2p_mm"], ref)
    say("Vibration control: robustness, scheduling and report")
    robust = robustness_cases(built, shaper) if robustness else {}
    sched = scheduled_case(kind) if scheduled else {}
    figs += zoom_figures(runs, g_levels, out)
    figs += saturation_figure(runs, g_levels, out)
    figs += lqg_figure(runs, g_levels, out)
    rigid = metrics(run_with(scenario(20.0, RIGID)))
    by_g = {str(g): v for g, v in table.items()}
    summary = {"targets": targets(by_g, robust, rigid) if 20.0 in table else [],
               "rigid_robot": rigid,
               "composite_design": composite_summary(nominal),
               "designs": [design_summary(d) for d in designs],
               "high_gain_designs": [design_summary(d) for d in hot],
               "shaper": shaper,
               "shaper_search": shaper_search,
               "remedies": {str(g): v for g, v in table.items()}, "robustness": robust, "scheduled": sched,
               "route_comparison": route_rows(designs[0], kind)}
    md = markdown(summary, g_levels) + "\n" + figure_links(figs, CAPTIONS)
    (out / "vibration-control.md").write_text(md, encoding="utf-8")
    return [out / "vibration-control.md", write_json(out / "vibration-control.json", summary), *figs]


TARGETS = {"no shaper": 80.0, "with a shaper": 95.0, "piezo, bending ±20 %": 60.0}
"""The targets at 20 G: the cut of the platform's residual vibration against DM + HGO alone, %."""


def _best(rows: dict, keep) -> tuple[str, dict]:
    name = max((k for k in rows if keep(k)), key=lambda k: rows[k]["cut_pct"])
    return name, rows[name]


RIGID = ["plant.bending_hz=0", "plant.piezo=false", "sensor.accelerometer=false"]
"""The same robot with rigid arms: what DM + HGO leaves without any bending."""


def targets(remedies: dict, robust: dict, rigid: dict | None = None) -> list[dict]:
    """The targets at 20 G against the measured rows: what each asks, the remedy that comes closest and
    whether it is met (settling within the dwell is part of the first).

    With ``rigid`` (the metrics of DM + HGO on the rigid-arm robot), a remedy added after DM + HGO that
    acts on the bending is estimated to do no better than the rigid robot: its **ceiling** in each case
    is ``1 − p2p_rigid / p2p_case`` (the piezo loop's rows give the worst case's; an estimate, since
    peak-to-peak values do not subtract).

    Parameters
    ----------
    remedies : dict
        ``{G: {remedy: metrics row}}``, G as text (``"20.0"``).
    robust : dict
        :func:`robustness_cases`'s rows (may be empty).
    rigid : dict, optional
        The metrics of DM + HGO on the rigid-arm robot at 20 G.
    """
    rows = remedies["20.0"]
    plain, r = _best(rows, lambda k: not k.startswith("shaper +") and k not in ("best shaper (7.1)",
                                                                               "no remedy (DM + HGO)"))
    first = f"best remedy without a shaper: cut ≥ {TARGETS['no shaper']:g} % and settled in the dwell"
    out = [{"target": first,
            "remedy": plain, "cut_pct": r["cut_pct"],
            "met": r["cut_pct"] >= TARGETS["no shaper"] and r["settling_s"] < r["dwell_s"] - 1e-9}]
    shaped, r = _best(rows, lambda k: k.startswith("shaper +"))
    out.append({"target": f"with a shaper: cut ≥ {TARGETS['with a shaper']:g} %", "remedy": shaped,
                "cut_pct": r["cut_pct"], "met": r["cut_pct"] >= TARGETS["with a shaper"]})
    cases = [k for k in robust if k.startswith("bending")]
    for name in ("piezo H∞, anti-windup", COMPOSITE):
        if cases and all(name in robust[c] for c in cases):
            worst = min(robust[c][name]["cut_pct"] for c in cases)
            row = {"target": f"bending frequency ±20 %: cut ≥ {TARGETS['piezo, bending ±20 %']:g} % "
                             "(asked of the piezo loop)",
                   "remedy": name, "cut_pct": worst, "met": worst >= TARGETS["piezo, bending ±20 %"]}
            if rigid is not None and name != COMPOSITE:
                base = [robust[c]["no remedy (DM + HGO)"]["platform_p2p_mm"] for c in cases]
                row["ceiling_pct"] = min(_cut(rigid["platform_p2p_mm"], b) for b in base)
            out.append(row)
    return out


def robustness_cases(built: dict, shaper) -> dict:
    """At 20 G with the nominal designs: bending frequency ±20 %, payload +1 kg.

    Parameters
    ----------
    built : dict
        The built stages by remedy name (:func:`stages`).
    shaper : list of str
        The best shaper's overrides (:func:`best_shaper`).
    """
    cases = {"bending −20 %": [f"plant.bending_hz={0.8 * F_BEND}"],
             "bending +20 %": [f"plant.bending_hz={1.2 * F_BEND}"],
             "payload +1 kg": ["plant.payload=1.0"]}
    out = {}
    for label, extra in cases.items():
        ref = metrics(run_with(scenario(20.0, extra)))
        rows = {"no remedy (DM + HGO)": ref}
        for name, st in built.items():
            rows[name] = metrics(run_with(scenario(20.0, extra), st))
        rows["best shaper (7.1)"] = metrics(run_with(scenario(20.0, [*extra, *shaper])))
        for row in rows.values():
            row["cut_pct"] = _cut(row["platform_p2p_mm"], ref["platform_p2p_mm"])
        out[label] = rows
    return out


def scheduled_case(kind) -> dict:
    """Three designs over a longer segment (the paper's stop points lie between them), interpolated.

    Parameters
    ----------
    kind : LoopShapingDamping
        The nominal kind (its axis).
    """
    from pkmctl.vibration.piezo_damping import stage

    base = paper_scenario("table4_dm").trajectory.length
    _, designs = piezo_designs(3, stroke=1.3 * base, schedule="interpolated")
    nominal = prepare(scenario(20.0))
    out = {"design_points_m": [d.identified.X.tolist() for d in designs],
           "mode_hz": [d.mode_hz for d in designs]}
    ref = {g: metrics(run_with(scenario(g)))["platform_p2p_mm"] for g in (20.0, 40.0)}
    for schedule in ("nearest", "interpolated"):
        st = stage(nominal, designs, True, schedule, kind.axis)
        for g in (20.0, 40.0):
            m = metrics(run_with(scenario(g), st))
            m["cut_pct"] = _cut(m["platform_p2p_mm"], ref[g])
            out[f"{schedule}, {g:g} G"] = m
    return out


def composite_summary(nominal) -> dict:
    """The flexibility-aware LQG's gains checked: the worst spectral radii of its closed loop and estimator
    along the reference.

    Parameters
    ----------
    nominal : PreparedRun
        The nominal 20 G run the design is made on.
    """
    from pkmctl.vibration.composite import composite_design

    d = composite_design(VIBRATION["composite"](), nominal)
    return {"closed_loop_spectral_radius": d["radii"]["closed_loop"],
            "estimator_spectral_radius": d["radii"]["estimator"], "states": len(d["names"]),
            "controlled_states": len(d["ctrl"])}


def design_summary(d) -> dict:
    """The identified model and the design's verification numbers.

    Parameters
    ----------
    d : Design
        A verified loop-shaping design and its identification.
    """
    fit = d.identified.fit
    return {"X_m": d.identified.X.tolist(), "direction": d.identified.direction.tolist(),
            "modes_hz": fit.frequencies_hz.tolist(), "damping": fit.damping.tolist(),
            "fit_relative_error": fit.relative_error, "mode_hz": d.mode_hz, **d.verification(),
            "riccati_condition": [r.condition for r in d.design.reports]}


def route_rows(d, kind) -> list[dict]:
    """SciPy against SLICOT on the identified model at 2 kHz, each route's claim against what it achieves.

    Parameters
    ----------
    d : Design
        A verified loop-shaping design and its identification.
    kind : LoopShapingDamping
        Its kind (weight gain and damping, margin).
    """
    fit = d.identified.fit
    G = StateSpace(*fit.abcd)
    W1 = band_pass_weight(d.mode_hz, kind.weight_gain, kind.weight_zeta)
    rows = compare_routes(G, W1, None, 0.5e-3, kind.margin, d.mode_hz)
    return [{"route": r.route, "solver": r.solver, "stable": r.stable, "gamma_min": r.gamma_min,
             "epsilon_claimed": r.epsilon_claimed, "epsilon_achieved": r.epsilon_achieved,
             "shortfall": None if r.error else r.shortfall, "error": r.error} for r in rows]


# --------------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------------


def design_figures(d, kind, out: Path) -> list[Path]:
    """The identified model against its experiment; singular values; ε claimed against achieved.

    Parameters
    ----------
    d : Design
        A verified loop-shaping design and its identification.
    kind : LoopShapingDamping
        Its kind.
    out : Path
        Folder to write the figures into.
    """
    from pkmctl.vibration import reduced_model as rm

    idf, fit = d.identified, d.identified.fit
    fr = rm.frequency_response(idf.u, idf.y, 2000.0, 2046)
    band = (fr.f_hz > 2) & (fr.f_hz < 900)
    f = np.geomspace(2.0, 990.0, 400)
    resp = loop_responses(d.design, f)
    fig, ax = subplots(1, 3, figsize=(15, 4.4))
    ax[0].loglog(fr.f_hz[band], np.abs(fr.response[band]), ".", ms=2, color="0.6", label="experiment (PRBS)")
    ax[0].loglog(f, np.abs(fit.freqresp(f)), "C0", label=f"fit: {fit.frequencies_hz[0]:.1f} Hz, "
                 f"ζ = {fit.damping[0]:.3f}")
    ax[0].set(xlabel="frequency [Hz]", ylabel="|G| [(m/s²)/V]",
              title="Piezo input → platform acceleration at the stop point")
    for name, style in (("G", "C0"), ("G_s", "C1"), ("K", "C2"), ("S", "C3")):
        ax[1].loglog(f, resp[name][:, 0], style, label={"G": "plant G [(m/s²)/V]", "G_s": "shaped plant W₁G",
                                                         "K": "controller K [V/(m/s²)]",
                                                         "S": "sensitivity (1 − GK)⁻¹"}[name])
    ax[1].set(xlabel="frequency [Hz]", ylabel="singular value [unit in the legend]",
              title="Loop-shaping design (discrete, 2 kHz)")
    sweep = margin_sweep(d.design.plant, d.design.W1, None, margins=(0.01, 0.03, 0.1, 0.3, 1.0, 3.0),
                            route="discrete")
    ax[2].semilogx(sweep["margin"], sweep["epsilon_max"], "k--", label="ε_max = 1/γ_min")
    ax[2].semilogx(sweep["margin"], sweep["epsilon_claimed"], "C0o-", label="claimed 1/γ")
    ax[2].semilogx(sweep["margin"], sweep["epsilon_achieved"], "C1x-", label="achieved b(G_s, K∞)")
    ax[2].axvline(kind.margin, color="0.6", ls=":", label=f"chosen margin {kind.margin:g}")
    ax[2].set(xlabel="design margin [1] (γ = (1 + margin) γ_min)", ylabel="stability margin ε [1]",
              title="Stability margin, claimed and achieved")
    for a in ax:
        a.grid(alpha=0.3, which="both")
        a.legend(fontsize=7)
    return save_figure(fig, out / "vibration_control_design")


def zoom_figures(runs: dict, g_levels, out: Path) -> list[Path]:
    """Like Figures 22–26: the platform's residual oscillation in the last dwell per remedy, and p-p.

    Parameters
    ----------
    runs : dict
        ``{(G, remedy): Run}``.
    g_levels : sequence of float
        The peak accelerations compared (G).
    out : Path
        Folder to write the figure into.
    """
    fig, axes = subplots(2, len(g_levels), figsize=(5 * len(g_levels), 8), squeeze=False)
    for j, g in enumerate(g_levels):
        names = [name for (gg, name) in runs if gg == g]
        p2p = []
        for k, name in enumerate(names):
            run = runs[(g, name)]
            t, osc = dwell_oscillation(run, run.meta["dwell_windows"][-1])
            axes[0, j].plot(1e3 * t, osc, color=f"C{k}", label=name)
            p2p.append(metrics(run)["platform_p2p_mm"])
        axes[0, j].set(xlabel="time from the last stop [ms]", ylabel="platform x − x_d less cubic trend [mm]",
                       title=f"Residual oscillation in the last dwell, {g:g} G")
        axes[0, j].grid(alpha=0.3)
        axes[1, j].barh(range(len(names)), p2p, color=[f"C{k}" for k in range(len(names))])
        axes[1, j].set_yticks(range(len(names)), names, fontsize=7)
        axes[1, j].invert_yaxis()
        axes[1, j].set(xlabel="platform residual peak-to-peak, worst dwell [mm]", title=f"{g:g} G")
        axes[1, j].grid(alpha=0.3, axis="x")
    legend_below(axes[0, 0], ncol=2, fontsize=7)
    return save_figure(fig, out / "vibration_control_remedies")


def saturation_figure(runs: dict, g_levels, out: Path) -> list[Path]:
    """The piezo voltage with and without anti-windup at the highest G: the saturation.

    Parameters
    ----------
    runs : dict
        ``{(G, remedy): Run}``.
    g_levels : sequence of float
        The peak accelerations compared (G).
    out : Path
        Folder to write the figure into.
    """
    g = max(g_levels)
    fig, ax = subplots(2, 1, figsize=(11, 6), sharex=True)
    for k, name in enumerate(("piezo H∞, anti-windup", "piezo H∞, no anti-windup")):
        run = runs[(g, name)]
        ax[0].plot(run["t"], run["piezo_voltage"][:, 0], color=f"C{k}", lw=0.8, label=f"{name}: patch 1")
        ax[1].plot(run["t"], -1e3 * run["e_X_true"][:, 0], color=f"C{k}", lw=0.8, label=name)
    ax[0].axhline(0, color="k", lw=0.5)
    ax[0].axhline(400, color="k", lw=0.5)
    ax[0].set(ylabel="amplifier output [V] (range 0–400 V)", title=f"Piezo voltage at {g:g} G")
    ax[1].set(xlabel="t [s]", ylabel="platform x − x_d [mm]")
    return _finished(fig, ax, out / "vibration_control_saturation")


def _finished(fig, axes, path: Path) -> list[Path]:
    """``fig`` saved at ``path`` once each of its ``axes`` has a grid and a legend."""
    for a in axes:
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    return save_figure(fig, path)


def lqg_figure(runs: dict, g_levels, out: Path) -> list[Path]:
    """The flexibility-aware LQG at the lowest G: the platform's error against DM + HGO, and its
    Kalman filter's estimate of an arm's bending against the truth.

    Parameters
    ----------
    runs : dict
        ``{(G, remedy): Run}``.
    g_levels : sequence of float
        The peak accelerations compared (G).
    out : Path
        Folder to write the figure into.
    """
    g = min(g_levels)
    names = ("no remedy (DM + HGO)", COMPOSITE, f"shaper + {COMPOSITE}")
    fig, ax = subplots(2, 1, figsize=(11, 6.5), sharex=True)
    for k, name in enumerate(names):
        run = runs[(g, name)]
        ax[0].plot(run["t"], -1e3 * run["e_X_true"][:, 0], color=f"C{k}", lw=0.8, label=name)
    lqg = runs[(g, COMPOSITE)]
    names_hat = lqg.meta["vibration_state_names"]
    ax[1].plot(lqg["t"], 1e3 * lqg["eta"][:, 0], "k", lw=1.2, label="arm 1 deflection η₁ (true)")
    ax[1].plot(lqg["t"], 1e3 * lqg["vibration_state"][:, names_hat.index("eta1_1_hat")], "C1--", lw=0.9,
               label="η̂₁, Kalman filter of the encoders and the accelerometer")
    ax[0].set(ylabel="platform x − x_d [mm]", title=f"Flexibility-aware LQG (7.3) at {g:g} G")
    ax[1].set(xlabel="t [s]", ylabel="modal deflection [mm]")
    return _finished(fig, ax, out / "vibration_control_lqg")


CAPTIONS = {
    "vibration_control_lqg": ("The flexibility-aware LQG: the platform's error against DM + HGO alone, "
                              "and the estimated arm bending against the true one"),
    "vibration_control_design": ("Loop-shaping design at the stop point: identified model against the PRBS "
                                 "experiment; singular values of the plant, the shaped plant, the controller "
                                 "and the closed-loop sensitivity; stability margin claimed and achieved"),
    "vibration_control_remedies": ("Residual platform oscillation in the last dwell and its peak-to-peak, "
                                   "per remedy"),
    "vibration_control_saturation": ("Piezo voltage and platform error at the highest G, with and without "
                                     "anti-windup"),
}


# --------------------------------------------------------------------------------------------
# Markdown
# --------------------------------------------------------------------------------------------

_HEADER = ["remedy", "p-p [mm]", "cut [%]", "settling ±0.1 mm [ms]", "stop error [mm]", "peak τ [N·m]",
           "peak piezo [V]", "saturated [ms]", "cycle [s]"]


def _row(name: str, r: dict) -> list[str]:
    settle = "—" if r["settling_s"] is None else f"{1e3 * r['settling_s']:.1f}"
    never = r["settling_s"] is not None and r["settling_s"] >= r["dwell_s"] - 1e-9
    return [name, f"{r['platform_p2p_mm']:.3f}", f"{r.get('cut_pct', 0.0):.0f}",
            "not settled" if never else settle, f"{r['stop_error_mm']:.2f}", f"{r['peak_torque_Nm']:.0f}",
            f"{r['peak_piezo_V']:.0f}", f"{1e3 * r['saturated_s']:.1f}", f"{r['cycle_time_s']:.3f}"]


def markdown(summary: dict, g_levels) -> str:
    """The report section.

    Parameters
    ----------
    summary : dict
        The experiment's plain data (targets, designs, remedies, robustness …).
    g_levels : sequence of float
        The peak accelerations compared (G).
    """
    d = summary["designs"][0]
    lines = ["# Vibration control (sections 7.2 and 7.3) on the robot with bending arms\n",
             f"Par2 with one bending mode per arm ({F_BEND:g} Hz with the hubs held, ζ = 0.01), a pair of "
             "piezo patches per arm (k_p = 0.010 N·m/V; amplifier ±10 V in, 0–400 V out, 1 kHz), an "
             "accelerometer on the platform (±200 g, 100 µg/√Hz, 1 kHz); DM + HGO as in Table 4. The paper's "
             "cycle: the 20 G stroke and the 75 ms dwell at every G (the motion time shortens as G grows).\n",
             f"**Design.** PRBS identification at the nominal stop point X = ({d['X_m'][0]:.3f}, "
             f"{d['X_m'][1]:.3f}) m, the robot held by its DM: fitted mode {d['mode_hz']:.1f} Hz, "
             f"ζ = {d['damping'][0]:.3f}, relative fit error {d['fit_relative_error']:.2f}. Discrete "
             f"Glover–McFarlane design at 2 kHz: ε_max = {d['epsilon_max']:.4f}, claimed "
             f"{d['epsilon_claimed']:.4f}, achieved {d['epsilon_achieved']:.4f}, closed loop "
             f"{'stable' if d['stable'] else 'UNSTABLE'}.\n",
             "Solvers at 2 kHz on this model (ε claimed and achieved; shortfall = 1 − achieved/claimed):\n",
             markdown_table(["route", "solver", "stable", "ε claimed", "ε achieved", "shortfall / error"],
                            [[r["route"], r["solver"], str(r["stable"]), f"{r['epsilon_claimed']:.4f}",
                              f"{r['epsilon_achieved']:.4f}",
                              r["error"][:60] if r["error"] else f"{r['shortfall']:.2e}"]
                             for r in summary["route_comparison"]]),
             f"Best input shaper (7.1) at 20 G: {summary['shaper_search']['best'][0]} at "
             f"{summary['shaper_search']['best'][1]:g} Hz.\n"]
    if summary["targets"]:
        cd = summary["composite_design"]
        rigid = summary["rigid_robot"]["platform_p2p_mm"]
        lines += ["**Targets at 20 G** (cut against DM + HGO alone):\n",
                  markdown_table(["target", "closest remedy", "cut [%]", "met", "ceiling [%]"],
                                 [[t["target"], t["remedy"], f"{t['cut_pct']:.0f}",
                                   "yes" if t["met"] else "no",
                                   f"{t['ceiling_pct']:.0f}" if "ceiling_pct" in t else "—"]
                                  for t in summary["targets"]]),
                  "The ceiling is estimated for a remedy added after DM + HGO that acts on the bending (the "
                  f"piezo loop): DM + HGO on the same robot with rigid arms leaves {rigid:.3f} mm, which "
                  "removing the bending does not remove; the ceiling is the cut that would leave exactly "
                  "that, in the worst case (an estimate, not a bound: peak-to-peak values do not "
                  "subtract).\n",
                  "The flexibility-aware LQG's gains, designed where the reference starts and checked at "
                  "rest points along it: worst closed-loop spectral radius "
                  f"{cd['closed_loop_spectral_radius']:.4f}, worst estimator spectral radius "
                  f"{cd['estimator_spectral_radius']:.4f} (both < 1).\n"]
    for g in g_levels:
        rows = summary["remedies"][str(g)]
        lines += [f"**{g:g} G.**\n", markdown_table(_HEADER, [_row(k, v) for k, v in rows.items()])]
    for label, rows in summary["robustness"].items():
        lines += [f"**Robustness at 20 G, {label}** (designs of the nominal robot):\n",
                  markdown_table(_HEADER, [_row(k, v) for k, v in rows.items()])]
    if summary["scheduled"]:
        sc = summary["scheduled"]
        pts = ", ".join(f"({x:.3f}, {z:.3f})" for x, z in sc["design_points_m"])
        lines += [f"**Scheduled piezo design**: three designs at {pts} m (modes "
                  + ", ".join(f"{f:.1f}" for f in sc["mode_hz"])
                  + " Hz), run on the paper's cycle whose stop "
                  "points lie between them:\n",
                  markdown_table(_HEADER, [_row(k, v) for k, v in sc.items() if isinstance(v, dict)])]
    return "\n".join(lines)
