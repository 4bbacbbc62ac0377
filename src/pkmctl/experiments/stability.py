"""Section 5 as a report: Figure 8, Proposition 1's assumptions and the bound (57) against simulation.

Without a scenario: the numbers (38)–(41) and the curves of Figure 8. With a Dual Mode scenario:
each assumption of Proposition 1 checked on the simulated run (with the true velocity and with the
scenario's observer), with its numbers, its verdict and its margin; when the key assumption
``d̄ > d_max`` fails, the smallest d̄ that satisfies it with a stated margin (in the gain reading
the scenario uses), verified by re-simulating with it; and ``‖s(t)‖`` against the bound (57), with
the design curves of the bound around the scenario's gains.

``stability.json`` has the same content with snake_case keys (no spaces) and no NaN; ``stability.md``
is prose and tables, with the three figures linked.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from pkmctl.analysis import stability as sa
from pkmctl.control import DualMode
from pkmctl.errors import PkmctlError
from pkmctl.experiments import paper_scenario
from pkmctl.experiments.runs import figure_links, gain_reading
from pkmctl.figures import legend_below
from pkmctl.loop import simulate
from pkmctl.observers import TrueVelocity
from pkmctl.output import markdown_table, write_json
from pkmctl.plotting import save_figure, subplots

__all__ = [
    "ASSUMPTIONS", "ASSUMPTION_WORDS", "MARGIN", "OBSERVER_NAMES", "TRANSIENT", "analyse_run",
    "bound_versus_simulation", "ceil_significant", "controller_gains", "design_curves", "figure8",
    "markdown", "reproduce", "suggest_d_bar", "summary"
]

MARGIN = 0.10
"""Relative margin of the suggested d̄ over the measured d_max (10 %)."""
TRANSIENT = 0.05
"""Time after which the simulated ‖s‖ is compared with the bound, s."""

OBSERVER_NAMES = {"high_gain": "high-gain observer (HGO)", "lead_lag": "lead-lag filter (LL)",
                  "alpha_beta_gamma": "α-β-γ observer (ABG)", "finite_difference": "finite difference (FD)",
                  "kalman": "steady-state Kalman filter (KF)", "oracle": "true velocity (oracle)"}
"""Readable names of the observer kinds."""

ASSUMPTIONS = {
    "d_bar_above_d_max": ("The switching gain d̄ exceeds the peak d_max of the disturbance (62), "
                          "‖d(t)‖ ≤ d_max (the torque of the plate mass the DM model leaves out)"),
    "theta0_in_ball": "The initial parameter estimate lies in the projection ball",
    "jacobian_far_from_singular": "The Jacobian J_m stays far from singular along the desired path",
    "bounded_references": "The references q_d, q̇_d, q̈_d are bounded",
}
"""Proposition 1's assumptions in words, by the key of :func:`pkmctl.analysis.stability.assumptions`."""


def figure8(out: Path) -> tuple[dict, list[Path]]:
    """Figure 8's numbers (38)–(41) and the curves f(‖s‖) (37), written as ``fig08_f_of_s.png``.

    Parameters
    ----------
    out : Path
        Folder to write the figure into.
    """
    nums = sa.figure8_numbers()
    fig, ax = subplots(figsize=(8, 4))
    for name, n in nums.items():
        s = np.linspace(0, 1.3 * n["positive_interval_end"] + 0.5, 800)
        ax.plot(s, sa.f(s, n["d_max"], n["d_bar"], n["eps"]),
                label=f"configuration {name}: d̄ = {n['d_bar']:g} N·m, ε = {n['eps']:g} rad/s")
        ax.plot(n["s_M"], n["f_max"], "o", color=ax.lines[-1].get_color(),
                label=f"(‖s‖_M, f_max) of configuration {name}, (38)–(41)")
    ax.axhline(0, color="k", lw=0.8)
    ax.set(xlabel="‖s‖ [rad/s]", ylabel="f(‖s‖) [N·m·rad/s]",
           title="Figure 8: f(‖s‖) (37) with d_max = 200 N·m")
    ax.legend(fontsize=8, loc="lower left")
    ax.grid(alpha=0.3)
    return nums, save_figure(fig, out / "fig08_f_of_s")


def controller_gains(ctrl: DualMode, gear: float) -> dict:
    """The Dual Mode gains as printed in the scenario and as applied at the joint.

    Parameters
    ----------
    ctrl : DualMode
        The scenario's controller.
    gear : float
        Gearbox ratio r; under ``gains_at = "motor"`` the joint torques of ``K s`` and
        ``d̄ Sat(αs)`` are r times the printed gains.

    Returns
    -------
    dict
        ``gains_at``, ``factor`` (r or 1), ``printed_k``, ``printed_d_bar`` and the joint-side
        ``lambda`` (1/s), ``k`` (N·m·s/rad), ``d_bar`` (N·m), ``alpha`` (s/rad), ``eps`` (rad/s),
        ``M_theta``, ``gamma``, ``theta0``.
    """
    g = gear if ctrl.gains_at == "motor" else 1.0
    return {"gains_at": ctrl.gains_at, "gear_ratio": gear, "factor": g, "printed_k": ctrl.K,
            "printed_d_bar": ctrl.d_bar, "lambda": ctrl.lambda_, "k": g * ctrl.K, "d_bar": g * ctrl.d_bar,
            "alpha": ctrl.alpha, "eps": 1 / ctrl.alpha, "M_theta": ctrl.M_theta, "gamma": ctrl.gamma,
            "theta0": list(ctrl.theta0)}


def _margins(checks: dict) -> dict:
    """The checks of :func:`~pkmctl.analysis.stability.assumptions`, each with its relative margin."""
    out = {k: dict(v) for k, v in checks.items()}
    d = out["d_bar_above_d_max"]
    d["margin"] = (d["d_bar_Nm"] - d["d_max_Nm"]) / d["d_max_Nm"]
    th = out["theta0_in_ball"]
    th["margin"] = (th["M_theta"] - th["norm_theta0"]) / th["M_theta"] if th["M_theta"] > 0 else None
    j = out["jacobian_far_from_singular"]
    j["margin"] = (j["min_singular_value_m_per_rad"] - j["upsilon"]) / j["upsilon"]
    out["bounded_references"]["margin"] = None
    return out


def _bound(C_m: float, C_M: float, p: dict, d_max: float, d_bar: float) -> sa.ResidualBound:
    return sa.ResidualBound(C_m, C_M, p["k"], p["gamma"], p["M_theta"], p["eps"], d_max, d_bar)


def _bound_summary(bound: sa.ResidualBound, t: np.ndarray, s: np.ndarray) -> tuple[dict, np.ndarray]:
    """The terms of (57), and how the simulated ``‖s(t)‖`` (rad/s) compares with it."""
    b = bound(t, s0=float(s[0]))
    after = t >= TRANSIENT
    adaptation = bound.k1 / math.sqrt(bound.gamma)
    summary = {"residual_rad_s": bound.residual, "adaptation_term_rad_s": adaptation,
               "disturbance_term_rad_s": bound.residual - adaptation, "C": bound.C, "m_per_s": bound.m,
               "k1": bound.k1, "c_of_d_bar": sa.c_of_dbar(bound.d_max, bound.d_bar),
               "f_max_Nm_rad_s": sa.f_max(bound.d_max, bound.d_bar, bound.eps),
               "peak_to_bound_after_transient": float(np.max(s[after] / b[after])),
               "bound_violated": bool(np.any(s > b))}
    return summary, b


def analyse_run(run, plant, nominal, p: dict) -> tuple[dict, sa.ResidualBound | None, tuple]:
    """Proposition 1's assumptions and the bound (57) on one Dual Mode run.

    Parameters
    ----------
    run : Run
        The simulated run.
    plant, nominal : Par2
        The plant's robot (for the disturbance (62)) and the controller's.
    p : dict
        Joint-side gains, as from :func:`controller_gains`.

    Returns
    -------
    dict
        JSON-ready case: ``assumptions`` (each with ``holds`` and ``margin``), ``d_max_Nm``,
        ``C_m_kgm2``, ``C_M_kgm2``, ``simulated_peak_norm_s_rad_s`` and ``bound`` (None when
        ``d̄ ≤ d_max``).
    ResidualBound or None
    tuple
        ``(t, ‖s(t)‖, bound(t) or None)`` for the figure.
    """
    check = sa.assumptions(run, plant, nominal, p)
    d_max = float(check["d_norm"].max())
    C_m, C_M = sa.inertia_bounds(nominal, run["q"])
    s = np.linalg.norm(sa.sliding_variable(run, p["lambda"], estimated=False), axis=1)
    case = {"assumptions": _margins(check["checks"]), "all_assumptions_hold": check["all_hold"],
            "d_max_Nm": d_max, "C_m_kgm2": C_m, "C_M_kgm2": C_M,
            "simulated_peak_norm_s_rad_s": float(s.max()), "bound": None}
    bound, b = None, None
    if p["d_bar"] > d_max:
        bound = _bound(C_m, C_M, p, d_max, p["d_bar"])
        case["bound"], b = _bound_summary(bound, run["t"], s)
    return case, bound, (run["t"], s, b)


def ceil_significant(x: float, digits: int = 3) -> float:
    """``x`` rounded up to ``digits`` significant figures (so that the rounded value is ≥ ``x``).

    Parameters
    ----------
    x : float
        The value (0 for a non-positive one).
    digits : int
        Significant figures kept.
    """
    if x <= 0:
        return 0.0
    step = 10.0 ** (math.floor(math.log10(x)) - digits + 1)
    return round(math.ceil(round(x / step, 9)) * step, 12)


def suggest_d_bar(scenario, p: dict, d_max: float, plant, nominal, margin: float = MARGIN,
                  tries: int = 5) -> tuple[dict, tuple]:
    """The smallest d̄ clearing ``d_max`` by ``margin``, verified by re-simulating ``scenario`` with it.

    The disturbance (62) depends on the tracking errors, so d_max moves when d̄ changes: the
    scenario is re-simulated with the suggested d̄, and d̄ is raised (to ``(1 + margin)`` times
    the new d_max) until the re-simulated run keeps at least half the margin.

    Parameters
    ----------
    scenario : Scenario
        The case's scenario (with its observer).
    p : dict
        Its gains, as from :func:`controller_gains`.
    d_max : float
        The measured peak of ‖d(t)‖, N·m (joint side).
    plant, nominal : Par2
        As for :func:`analyse_run`.
    margin : float
        Required relative margin of d̄ over d_max.
    tries : int
        Re-simulations allowed.

    Returns
    -------
    dict
        ``margin_required``, ``minimum_joint_Nm`` / ``minimum_printed_Nm`` (d̄ must exceed these),
        ``printed_Nm`` (the value to write in the scenario, ``controller.d_bar``), ``applied_joint_Nm``
        (what acts at the joint), ``resimulated`` (the case analysed on the re-simulated run).
    tuple
        The re-simulated run's curves ``(t, ‖s(t)‖, bound(t) or None)``.
    """
    factor, target = p["factor"], d_max
    for _ in range(tries):
        printed = ceil_significant((1 + margin) * target / factor)
        q = {**p, "d_bar": factor * printed}
        run = simulate(scenario.set("controller.d_bar", printed))
        case, _, curves = analyse_run(run, plant, nominal, q)
        if case["assumptions"]["d_bar_above_d_max"]["margin"] >= margin / 2:
            break
        target = max(target, case["d_max_Nm"])
    return {"margin_required": margin, "minimum_joint_Nm": d_max, "minimum_printed_Nm": d_max / factor,
            "printed_Nm": printed, "applied_joint_Nm": round(factor * printed, 10),
            "resimulated": case}, curves


def _bound_figure(scenario, cases: dict, curves: dict, out: Path) -> list[Path]:
    """‖s(t)‖ of each case against its bound (57), and the re-simulated runs with a suggested d̄."""
    fig, ax = subplots(figsize=(11, 5.5))
    for k, (key, case) in enumerate(cases.items()):
        t, s, b = curves[key]
        ax.plot(t, s, color=f"C{k}", lw=1.2, label=f"‖s(t)‖ simulated, {case['title']}")
        if b is not None:
            ax.plot(t, b, "--", color=f"C{k}", label=f"bound (57), {case['title']}")
        if f"{key}_suggested" in curves:
            t2, s2, b2 = curves[f"{key}_suggested"]
            d_bar = case["suggested_d_bar"]["applied_joint_Nm"]
            ax.plot(t2, s2, color=f"C{k}", lw=0.8, alpha=0.5,
                    label=f"‖s(t)‖ re-simulated with d̄ = {d_bar:.4g} N·m, {case['title']}")
            if b2 is not None:
                ax.plot(t2, b2, ":", color=f"C{k}", lw=1.5,
                        label=f"bound (57) with d̄ = {d_bar:.4g} N·m, {case['title']}")
    ax.set_yscale("log")
    ax.set(xlabel="t [s]", ylabel="‖s‖ [rad/s]",
           title=f"{scenario.name}: sliding variable s = ė + λe against the residual bound (57)")
    ax.grid(alpha=0.3, which="both")
    legend_below(ax, ncol=2)
    return save_figure(fig, out / f"stability_bound_vs_simulation_{scenario.name}")


def bound_versus_simulation(scenario, out: Path):
    """Assumptions and the bound (57) against ``‖s(t)‖`` simulated with the oracle and the observer.

    Parameters
    ----------
    scenario : Scenario
        A Dual Mode scenario (its controller, robot, plant and observer).
    out : Path
        Folder to write the figures into.

    Returns
    -------
    dict
        JSON-ready results: ``gains`` and ``cases`` (``true_velocity`` and ``<kind>_observer``).
    ResidualBound or None
        The bound for the design curves: the observer case's, else the oracle's, else the one
        with the suggested d̄.
    str
        The title of the case that bound belongs to.
    list of Path
        The figure files.
    """
    if not isinstance(scenario.controller, DualMode):
        raise PkmctlError("the stability analysis is for the Dual Mode controller "
                          f"(controller.kind = 'dual_mode'), got {scenario.controller.kind!r}")
    p = controller_gains(scenario.controller, scenario.robot.gear_ratio)
    nominal = scenario.robot.robot()
    plant = nominal.with_payload(scenario.plant.payload)
    kind = scenario.observer.kind
    scenarios = {"true_velocity": scenario.replace(observer=TrueVelocity()), f"{kind}_observer": scenario}
    titles = {"true_velocity": OBSERVER_NAMES["oracle"], f"{kind}_observer": OBSERVER_NAMES.get(kind, kind)}
    cases, curves, bounds = {}, {}, {}
    for key, sc in scenarios.items():
        case, bound, curves[key] = analyse_run(simulate(sc), plant, nominal, p)
        case = {"title": titles[key], **case, "suggested_d_bar": None}
        if bound is not None:
            bounds[key] = (bound, titles[key])
        else:
            case["suggested_d_bar"], curves[f"{key}_suggested"] = suggest_d_bar(
                sc, p, case["d_max_Nm"], plant, nominal)
        cases[key] = case
    chosen = _design_bound(cases, bounds, p, list(scenarios))
    files = _bound_figure(scenario, cases, curves, out)
    return {"gains": p, "cases": cases}, chosen[0], chosen[1], files


def _design_bound(cases: dict, bounds: dict, p: dict, order: list[str]) -> tuple:
    """The bound the design curves vary: a realizable case's first, then one with a suggested d̄."""
    for key in reversed(order):
        if key in bounds:
            return bounds[key]
    for key in reversed(order):
        sug = cases[key]["suggested_d_bar"]
        res = sug["resimulated"] if sug else None
        if res and res["bound"] is not None:
            q = {**p, "d_bar": sug["applied_joint_Nm"]}
            return (_bound(res["C_m_kgm2"], res["C_M_kgm2"], q, res["d_max_Nm"], q["d_bar"]),
                    f"{cases[key]['title']}, with the suggested d̄ = {q['d_bar']:.4g} N·m")
    return None, None


def design_curves(bound: sa.ResidualBound, out: Path, case: str = "") -> tuple[dict, list[Path]]:
    """How the residual of (57) shrinks with γ, d̄, ε and k around ``bound``'s gains (one panel each).

    Parameters
    ----------
    bound : ResidualBound
        The analysed bound; each panel varies one of its gains.
    out : Path
        Folder of ``stability_design_curves.png``.
    case : str
        Which run the bound belongs to (for the title).

    Returns
    -------
    dict
        Per gain (``gamma``, ``d_bar``, ``eps``, ``k``): ``values`` and ``residual_rad_s``.
    list of Path
        The figure files.
    """
    sweeps = {"gamma": np.geomspace(bound.gamma / 10, bound.gamma * 100, 60),
              "d_bar": np.linspace(bound.d_max * 1.001, bound.d_max * 4, 60),
              "eps": np.geomspace(bound.eps / 100, bound.eps * 2, 60),
              "k": np.geomspace(bound.k / 10, bound.k * 10, 60)}
    labels = {"gamma": "adaptation gain γ [Table 3 units]", "d_bar": "d̄ at the joint [N·m]",
              "eps": "boundary layer ε = 1/α [rad/s]", "k": "k at the joint [N·m·s/rad]"}
    fig, axes = subplots(2, 2, figsize=(11, 7))
    curves = {}
    for ax, (name, values) in zip(axes.ravel(), sweeps.items(), strict=True):
        res = [dataclasses.replace(bound, **{name: float(v)}).residual for v in values]
        curves[name] = {"values": values.tolist(), "residual_rad_s": res}
        ax.plot(values, res, label="residual of (57)")
        value = getattr(bound, name)
        ax.axvline(value, color="k", ls=":", label=f"analysed value {value:.4g}")
        ax.set(xlabel=labels[name], ylabel="residual bound on ‖s‖ [rad/s]",
               xscale="log" if name != "d_bar" else "linear")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    where = f"{case}, " if case else ""
    fig.suptitle(f"Residual bound (57) against each gain, the others fixed "
                 f"({where}d_max = {bound.d_max:.4g} N·m)")
    return curves, save_figure(fig, out / "stability_design_curves")


def reproduce(out: Path, progress=None, scenario=None, box=None) -> list[Path]:
    """Write the stability report (JSON, Markdown, figures) for ``scenario`` (default Table 4 DM).

    Parameters
    ----------
    out : Path
        Folder to write into.
    progress : callable, optional
        Called once, before the simulations.
    scenario : Scenario, optional
        A Dual Mode scenario; default the Table 4 DM one.
    box : tuple of float, optional
        ``(x_min, x_max, z_min, z_max)`` in m: also report ``C_m, C_M`` over that workspace box.

    Returns
    -------
    list of Path
        The files written.
    """
    if progress:
        progress("Stability: Figure 8 and bound (57) against simulation")
    fig8, figs = figure8(out)
    scenario = scenario or paper_scenario("table4_dm")
    analysis, bound, case, more = bound_versus_simulation(scenario, out)
    figs += more
    if box is not None:
        C_m, C_M = sa.inertia_bounds_box(scenario.robot.robot(), box[:2], box[2:])
        analysis["workspace_box"] = {"box_m": list(box), "C_m_kgm2": C_m, "C_M_kgm2": C_M}
    analysis["design_curves"] = None
    if bound is not None:
        curves, more = design_curves(bound, out, case)
        analysis["design_curves"] = {"case": case, "curves": curves}
        figs += more
    written = [write_json(out / "stability.json", {"figure8": fig8, "scenario": scenario.name,
                                                    "analysis": analysis})]
    written.append(out / "stability.md")
    written[-1].write_text(markdown(fig8, analysis, figs, scenario.name), encoding="utf-8")
    return written + figs


# --- the Markdown report -------------------------------------------------------------------------

def _pct(x: float) -> str:
    return f"{100 * x:+.3g} %"


def _verdict(c: dict) -> str:
    word = "**holds**" if c["holds"] else "**fails**"
    return word if c.get("margin") is None else f"{word}, margin {_pct(c['margin'])}"


def _assumption_cell(key: str, c: dict) -> str:
    """What was measured for one assumption, with its verdict and margin."""
    if key == "d_bar_above_d_max":
        measured = f"d_max = {c['d_max_Nm']:.4g} N·m at t = {c['t_of_d_max_s']:.4g} s"
    elif key == "theta0_in_ball":
        measured = f"‖θ̂(0)‖ = {c['norm_theta0']:.4g}"
    elif key == "jacobian_far_from_singular":
        measured = f"σ_min(J_m) = {c['min_singular_value_m_per_rad']:.4g} m/rad"
    else:
        measured = (f"max ‖q̇_d‖_∞ = {c['max_abs_qdot_d_rad_s']:.4g} rad/s, "
                    f"max ‖q̈_d‖_∞ = {c['max_abs_qddot_d_rad_s2']:.4g} rad/s², all finite")
    return f"{measured}: {_verdict(c)}"


def _requirement(key: str, c: dict, p: dict) -> str:
    if key == "d_bar_above_d_max":
        printed = (f" ({p['printed_d_bar']:g} N·m printed × {p['factor']:g})" if p["factor"] != 1 else "")
        return f"d̄ = {c['d_bar_Nm']:.4g} N·m{printed} > d_max"
    if key == "theta0_in_ball":
        return f"‖θ̂(0)‖ ≤ M_θ = {c['M_theta']:g}"
    if key == "jacobian_far_from_singular":
        return f"σ_min(J_m) > υ = {c['upsilon']:g} m/rad (pkmctl's choice; the paper gives no value)"
    return "finite on the whole run"


def _figure8_md(fig8: dict) -> list[str]:
    rows = [[name, f"{n['d_bar']:g}", f"{n['eps']:g}", f"{n['positive_interval_end']:.4g}",
             f"{n['s_M']:.4g}", f"{n['c_dbar']:.4g}", f"{n['f_max']:.4g}"] for name, n in fig8.items()]
    d_max = next(iter(fig8.values()))["d_max"]
    return ["## Figure 8: the function f(‖s‖) (37)\n",
            f"With a disturbance bound d_max = {d_max:g} N·m, f(‖s‖) = ‖s‖ d_max − d̄ ‖s‖²/(‖s‖ + ε) "
            "is positive from 0 up to ‖s‖ = d_max ε/(d̄ − d_max) and largest at ‖s‖_M (38), where it "
            "equals f_max = ε d_max c(d̄) (39)–(41); f_max sets the disturbance term of the bound (57). "
            "Both of the paper's configurations are reproduced:\n",
            markdown_table(["configuration", "d̄ [N·m]", "ε [rad/s]", "f ≥ 0 up to ‖s‖ [rad/s]",
                            "‖s‖_M (38) [rad/s]", "c(d̄) (39) [–]", "f_max (41) [N·m·rad/s]"], rows)]


def _gains_md(p: dict, box: dict | None) -> list[str]:
    g = p["factor"]
    doc = ["## Gains of the analysis\n",
           gain_reading(p["gains_at"], p["gear_ratio"]) + " The analysis works with the joint-side "
           f"values: λ = {p['lambda']:g} 1/s; k = {g:g} × {p['printed_k']:g} = {p['k']:.4g} N·m·s/rad; "
           f"d̄ = {g:g} × {p['printed_d_bar']:g} = {p['d_bar']:.4g} N·m; α = {p['alpha']:g} s/rad, so "
           f"ε = 1/α = {p['eps']:.4g} rad/s; M_θ = {p['M_theta']:g}; γ = {p['gamma']:g}; "
           f"‖θ̂(0)‖ = {float(np.linalg.norm(p['theta0'])):g}.\n"]
    if box:
        b = box["box_m"]
        doc.append(f"Over the workspace box x ∈ [{b[0]:g}, {b[1]:g}] m, z ∈ [{b[2]:g}, {b[3]:g}] m the "
                   f"inertia I_eq(q) has eigenvalues between C_m = {box['C_m_kgm2']:.4g} kg·m² and "
                   f"C_M = {box['C_M_kgm2']:.4g} kg·m².\n")
    return doc


def _assumptions_md(analysis: dict, name: str) -> list[str]:
    cases, p = analysis["cases"], analysis["gains"]
    first = next(iter(cases.values()))["assumptions"]
    rows = [[text, _requirement(key, first[key], p)]
            + [_assumption_cell(key, c["assumptions"][key]) for c in cases.values()]
            for key, text in ASSUMPTIONS.items()]
    titles = [f"with the {c['title']}" for c in cases.values()]
    verdicts = "; ".join(f"with the {c['title']} they "
                         + ("all hold" if c["all_assumptions_hold"] else "do not all hold")
                         for c in cases.values())
    verdicts = verdicts[0].upper() + verdicts[1:]
    return ["## Proposition 1 on the simulated run\n",
            f"Proposition 1 bounds every signal of the Dual Mode loop and drives the sliding variable "
            f"s = ė + λe into the residual ball (57) if four assumptions hold. They are checked on the "
            f"simulated run of `{name}`, once with the true velocity in the controller and once with "
            "the observer the robot uses. The disturbance d(t) (62) is evaluated along each run with "
            "the plant's mass; the margin is the distance to the limit relative to the limit "
            f"(negative: violated). {verdicts}.\n",
            markdown_table(["assumption", "required"] + titles, rows)]


def _reading(p: dict, printed: float) -> str:
    """How a printed d̄ acts at the joint, in words."""
    if p["factor"] == 1:
        return f"{printed:g} N·m, which acts at the joint as it is"
    return (f"{printed:g} N·m as printed, applied at the joint as {p['factor']:g} × {printed:g} = "
            f"{p['factor'] * printed:.4g} N·m under `gains_at = \"{p['gains_at']}\"`")


def _failing_md(case: dict, p: dict) -> str:
    """Which d̄ satisfies d̄ > d_max, verified on the re-simulated run, and the bound it gives."""
    sug, short = case["suggested_d_bar"], -100 * case["assumptions"]["d_bar_above_d_max"]["margin"]
    res = sug["resimulated"]
    text = (f"**With the {case['title']}, d̄ > d_max fails:** d̄ = {p['d_bar']:.4g} N·m is {short:.3g} % "
            f"below d_max = {case['d_max_Nm']:.4g} N·m. d̄ must exceed {sug['minimum_joint_Nm']:.4g} N·m at "
            "the joint" + (f" ({sug['minimum_printed_Nm']:.4g} N·m as printed)" if p["factor"] != 1 else "")
            + " on this run; the "
            f"smallest d̄ with a {100 * sug['margin_required']:g} % margin is "
            f"`--set controller.d_bar={sug['printed_Nm']:g}`, i.e. {_reading(p, sug['printed_Nm'])}. "
            "The disturbance depends on the tracking errors, so the run was simulated again with this "
            f"d̄: d_max = {res['d_max_Nm']:.4g} N·m, and the assumption "
            f"{_verdict(res['assumptions']['d_bar_above_d_max'])}. ")
    return text + (_bound_sentence(res["bound"], res["simulated_peak_norm_s_rad_s"])
                   if res["bound"] else "The bound (57) is still not computable.")


def _slim_md(case: dict, p: dict) -> str:
    """A note for an assumption d̄ > d_max that holds by less than :data:`MARGIN`."""
    c = case["assumptions"]["d_bar_above_d_max"]
    printed = ceil_significant((1 + MARGIN) * c["d_max_Nm"] / p["factor"])
    return (f"**With the {case['title']}, d̄ > d_max holds by only {_pct(c['margin'])}**, less than "
            f"the {100 * MARGIN:g} % margin; on this run's d_max that margin needs "
            f"`--set controller.d_bar={printed:g}`, i.e. {_reading(p, printed)}.")


def _suggestion_md(analysis: dict) -> list[str]:
    p, doc = analysis["gains"], []
    for case in analysis["cases"].values():
        if case["suggested_d_bar"] is not None:
            doc.append(_failing_md(case, p) + "\n")
        elif case["assumptions"]["d_bar_above_d_max"]["margin"] < MARGIN:
            doc.append(_slim_md(case, p) + "\n")
    return (["## The d̄ that satisfies d̄ > d_max\n"] + doc) if doc else []


def _bound_sentence(bound: dict, peak: float) -> str:
    return (f"The bound (57) would then be {bound['residual_rad_s']:.4g} rad/s against a simulated peak "
            f"‖s‖ of {peak:.4g} rad/s (largest ratio after {1e3 * TRANSIENT:g} ms: "
            f"{bound['peak_to_bound_after_transient']:.3g}; "
            + ("violated)." if bound["bound_violated"] else "never violated)."))


def _bound_md(analysis: dict) -> list[str]:
    cases = list(analysis["cases"].values())

    def row(title, fn):
        return [title] + [fn(c) if c["bound"] else "—" for c in cases]

    rows = [["bound defined (d̄ > d_max)"] + ["yes" if c["bound"] else "no" for c in cases],
            ["[C_m, C_M] along the run [kg·m²]"] + [f"[{c['C_m_kgm2']:.4g}, {c['C_M_kgm2']:.4g}]"
                                                     for c in cases],
            row("C = √(C_M/C_m) [–]", lambda c: f"{c['bound']['C']:.4g}"),
            row("decay rate m = 2k/C_M [1/s]", lambda c: f"{c['bound']['m_per_s']:.4g}"),
            row("adaptation term k_1/√γ [rad/s]", lambda c: f"{c['bound']['adaptation_term_rad_s']:.4g}"),
            row("disturbance term C√(ε d_max c(d̄)/k) [rad/s]",
                lambda c: f"{c['bound']['disturbance_term_rad_s']:.4g}"),
            row("**residual bound (57) [rad/s]**", lambda c: f"**{c['bound']['residual_rad_s']:.4g}**"),
            ["simulated peak ‖s‖ [rad/s]"] + [f"{c['simulated_peak_norm_s_rad_s']:.4g}" for c in cases],
            row(f"largest ‖s‖ / bound after {1e3 * TRANSIENT:g} ms [–]",
                lambda c: f"{c['bound']['peak_to_bound_after_transient']:.3g}"),
            row("bound violated", lambda c: "yes" if c["bound"]["bound_violated"] else "no")]
    held = [c for c in cases if c["bound"]]
    summary = " ".join(
        f"With the {c['title']} the simulated ‖s‖ stays "
        + ("above" if c["bound"]["bound_violated"] else "below")
        + f" the bound, at most {c['bound']['peak_to_bound_after_transient']:.3g} of it after the "
        f"transient: the bound is valid and about {1 / c['bound']['peak_to_bound_after_transient']:.0f} "
        "times conservative." for c in held) or (
        "The bound is defined in no case; the section above gives the d̄ that makes it computable.")
    return ["## Bound (57) against the simulation\n",
            "‖s(t)‖ ≤ C ‖s(0)‖ exp(−mt/2) + k_1/√γ + C √(ε d_max c(d̄)/k), with s = ė + λe computed "
            "from the true joint velocity, the inertia bounds C_m, C_M taken along the run and d_max "
            f"measured on it. {summary}\n",
            markdown_table(["quantity"] + [c["title"] for c in cases], rows)]


def markdown(fig8: dict, analysis: dict | None, figures: list[Path] = (), name: str = "") -> str:
    """The stability report in Markdown: prose, tables and the figures among ``figures``.

    Parameters
    ----------
    fig8 : dict
        Figure 8's numbers (:func:`figure8`).
    analysis : dict or None
        The results of :func:`bound_versus_simulation` (None: Figure 8 only).
    figures : list of Path
        The figure files to link.
    name : str
        The analysed scenario's name (it names its figures).
    """
    links = {p.stem: figure_links([p], _captions(analysis, name)) for p in figures}
    doc = ["# Stability analysis (section 5)\n"] + _figure8_md(fig8) + [links.get("fig08_f_of_s", "")]
    if analysis:
        doc += _gains_md(analysis["gains"], analysis.get("workspace_box"))
        doc += _assumptions_md(analysis, name) + _suggestion_md(analysis) + _bound_md(analysis)
        doc.append(links.get(f"stability_bound_vs_simulation_{name}", ""))
        if analysis.get("design_curves"):
            doc += ["## Design curves\n",
                    "How the residual of (57) moves when one gain changes and the others stay at the "
                    f"analysed values ({analysis['design_curves']['case']}): it shrinks as γ, d̄ or k "
                    "grow and as ε shrinks, as the paper says; d̄ only helps while it stays above d_max.\n",
                    links.get("stability_design_curves", "")]
    return "\n".join(d for d in doc if d) + "\n"


def _captions(analysis: dict | None, name: str) -> dict[str, str]:
    return {"fig08_f_of_s": "Figure 8: f(‖s‖) (37) for the paper's two configurations, d_max = 200 N·m",
            f"stability_bound_vs_simulation_{name}": (
                f"Sliding variable ‖s(t)‖ simulated on {name} against the residual bound (57), with the "
                "true velocity and with the observer"),
            "stability_design_curves": "Design curves: the residual bound (57) against γ, d̄, ε and k"}


ASSUMPTION_WORDS = {"d_bar_above_d_max": "d̄ > d_max", "theta0_in_ball": "‖θ̂(0)‖ ≤ M_θ",
                    "jacobian_far_from_singular": "σ_min(J_m) > υ",
                    "bounded_references": "bounded references"}
"""Proposition 1's assumptions in the summary's words."""


def summary(data: dict) -> list[str]:
    """A few lines of what the analysis found (the report's ``stability.json``): Figure 8's numbers, the
    assumptions of Proposition 1 per velocity source, and the bound (57) against the simulation.

    Parameters
    ----------
    data : dict
        The analysis, as :func:`reproduce` writes it to ``stability.json``.
    """
    lines = []
    for name, f in data["figure8"].items():
        lines.append(f"Figure 8, configuration {name} (d̄ = {f['d_bar']:g} N·m, ε = {f['eps']:g}): f ≥ 0 "
                     f"up to ‖s‖ = {f['positive_interval_end']:.4g} rad/s, ‖s‖_M = {f['s_M']:.3g} rad/s, "
                     f"c(d̄) = {f['c_dbar']:.3g}, f_max = {f['f_max']:.3g} N·m·rad/s")
    for case in data["analysis"]["cases"].values():
        failed = [ASSUMPTION_WORDS.get(name, name) for name, a in case["assumptions"].items()
                  if not a["holds"]]
        verdict = "all assumptions hold" if not failed else "fails: " + ", ".join(failed)
        bound = case.get("bound")
        if bound:
            verdict += (f"; bound (57) = {bound['residual_rad_s']:.3g} rad/s, the simulated ‖s‖ reaches "
                        f"{bound['peak_to_bound_after_transient']:.3g} of it after the transient"
                        + (" (violated)" if bound["bound_violated"] else ""))
        suggested = case.get("suggested_d_bar")
        if suggested:
            verdict += f"; d̄ with a 10 % margin: --set controller.d_bar={suggested['printed_Nm']:g}"
        lines.append(f"{data['scenario']} with the {case['title']}: {verdict}")
    return lines
