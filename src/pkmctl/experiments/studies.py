"""The studies the paper calls for as future work (section 8): other loads, higher accelerations.

* ``loads``: plate mass ``M_tp`` from 0.5 to 2.0 kg (the payload enters the plant only; the
  controllers keep the nominal model), PD and DM with the paper's gains and the HGO at 20 G:
  tracking errors and the Dual Mode's adapted parameters ``â = a_nom + θ̂`` at the end of the run.
* ``accelerations``: peak acceleration from 5 G to 40 G (Par2 reached above 40 G) on a fixed
  0.4 m stroke (the G level sets the motion time), for PD + HGO and DM with each of the paper's
  observers: tracking error and peak torque, with the 500 N·m limit marked.

Each runs its scenarios as compiled batches (:func:`pkmctl.loop.run_batch`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pkmctl.experiments import paper_scenario
from pkmctl.experiments.runs import figure_links, gain_reading
from pkmctl.loop import run_batch
from pkmctl.output import markdown_table, write_csv, write_json
from pkmctl.plotting import save_figure, subplots

__all__ = ["G_LEVELS", "M_TP", "PAIRS", "STROKE", "reproduce_accelerations", "reproduce_loads"]

M_TP = np.linspace(0.5, 2.0, 7)
G_LEVELS = np.arange(5.0, 41.0, 5.0)
PAIRS = {"PD + HGO": "table4_pd", "DM + HGO": "table6_hgo", "DM + ABG": "table6_abg",
         "DM + LL": "table6_ll"}
STROKE = 0.4


def _summary(result) -> dict | None:
    """The study's numbers of one run (None if it failed): RMS, worst peak and stop error x, peak τ."""
    if isinstance(result, Exception):
        return None
    m = result.metrics()
    x = m["measured"]
    return {"rms_x": x["rms_mm"]["x"], "max_x": float(np.max(np.abs(x["error_peaks_mm"]["x"]))),
            "stop_x": float(np.max(np.abs(x["stop_point_errors_mm"]["x"]))),
            "peak_tau": float(np.max(m["peak_abs_torque_Nm"]))}


_NAN = {"rms_x": float("nan"), "max_x": float("nan"), "stop_x": float("nan"), "peak_tau": float("nan")}


def _gains(scenario) -> str:
    """The gain reading of ``scenario``, as a Markdown paragraph."""
    return gain_reading(scenario.controller.gains_at, scenario.robot.gear_ratio) + "\n"


def reproduce_loads(out: Path, progress=None) -> list[Path]:
    """Payload study: ``loads.md``, ``loads.csv``, ``loads.json`` and its figure.

    Parameters
    ----------
    out : Path
        Folder to write into.
    progress : callable, optional
        ``progress(description)``, called before each stage (None: silent).
    """
    if progress:
        progress("Loads: PD and DM, M_tp 0.5–2.0 kg, 20 G")
    labels = {"PD": "table4_pd", "DM": "table4_dm"}
    scenarios = [(c, m, paper_scenario(name, [f"plant.payload={m - 0.5}"]))
                 for c, name in labels.items() for m in M_TP]
    results = run_batch([s for _, _, s in scenarios])
    table = {c: {"M_tp": [], "rms_x": [], "max_x": [], "stop_x": [], "a_hat": [], "status": []}
             for c in labels}
    for (c, m, sc), res in zip(scenarios, results, strict=True):
        t = table[c]
        t["M_tp"].append(float(m))
        summary = _summary(res) or _NAN
        for key in ("rms_x", "max_x", "stop_x"):
            t[key].append(summary[key])
        t["status"].append("ok" if not isinstance(res, Exception) else str(res))
        if c == "DM" and not isinstance(res, Exception):
            a_nom = sc.robot.robot().dynamics.nominal_parameters()
            t["a_hat"].append((a_nom + res["controller_state"][-1]).tolist())
    fig, (a1, a2) = subplots(1, 2, figsize=(11, 4))
    for c, t in table.items():
        a1.plot(t["M_tp"], t["rms_x"], "o-", label=f"{c}: RMS error x")
        a1.plot(t["M_tp"], t["stop_x"], "s--", label=f"{c}: worst stop-point error x")
    a1.set(xlabel="plate mass M_tp [kg]", ylabel="error [mm]", title="Tracking against payload, 20 G")
    a1.grid(alpha=0.3)
    a1.legend(fontsize=8)
    a_hat = np.array(table["DM"]["a_hat"])
    a_nom = paper_scenario("table4_dm").robot.robot().dynamics.nominal_parameters()
    for j, name in enumerate(("â1 = Î_a (joint 1)", "â2 = Î_a (joint 2)", "â3 = f̂_v", "â4 = M̂_g")):
        a2.plot(table["DM"]["M_tp"][:len(a_hat)], a_hat[:, j] / a_nom[j], "o-", label=name)
    a2.set(xlabel="plate mass M_tp [kg]", ylabel="adapted / nominal [–]",
           title="DM adapted parameters at t = 1.2 s")
    a2.grid(alpha=0.3)
    a2.legend(fontsize=8)
    figs = save_figure(fig, out / "loads_errors_and_adaptation_20G")
    rows = [[f"{m:.2f}", f"{table['PD']['rms_x'][i]:.2f}", f"{table['DM']['rms_x'][i]:.2f}",
             f"{table['PD']['stop_x'][i]:.2f}", f"{table['DM']['stop_x'][i]:.2f}",
             " / ".join(f"{v:.4g}" for v in table["DM"]["a_hat"][i])
             if i < len(table["DM"]["a_hat"]) else "—"]
            for i, m in enumerate(M_TP)]
    doc = ["# Payload study (future work of section 8)\n",
           "PD and DM with the paper's gains and the HGO at 20 G; the payload is in "
           "the plant only. Errors from the measured joints; â = a_nom + θ̂ at the end of the run "
           f"(a_nom = {', '.join(f'{v:.4g}' for v in a_nom)}; ‖θ̂‖ ≤ M_θ = 0.25 bounds the adaptation).\n",
           _gains(scenarios[0][2]),
           markdown_table(["M_tp [kg]", "PD RMS x [mm]", "DM RMS x [mm]", "PD stop x [mm]",
                           "DM stop x [mm]", "DM â = [Î_a1, Î_a2, f̂_v, M̂_g]"], rows),
           figure_links(figs, {"loads_errors_and_adaptation_20G": "Tracking error and adapted parameters "
                                                                  "against the plate mass"})]
    (out / "loads.md").write_text("\n".join(doc), encoding="utf-8")
    csv_rows = [[c, t["M_tp"][i], t["rms_x"][i], t["max_x"][i], t["stop_x"][i], t["status"][i]]
                for c, t in table.items() for i in range(len(t["M_tp"]))]
    return [out / "loads.md", write_csv(out / "loads.csv", ["controller", "M_tp_kg", "rms_x_mm", "max_x_mm",
                                                            "stop_x_mm", "status"], csv_rows),
            write_json(out / "loads.json", table)] + figs


def reproduce_accelerations(out: Path, progress=None) -> list[Path]:
    """Acceleration study: ``accelerations.md``, ``.csv``, ``.json`` and its figure.

    Parameters
    ----------
    out : Path
        Folder to write into.
    progress : callable, optional
        ``progress(description)``, called before each stage (None: silent).
    """
    if progress:
        progress("Accelerations: 5–40 G, four controller–observer pairs")
    over = ["trajectory.mode=\"fixed_stroke\"", f"trajectory.stroke={STROKE}"]
    scenarios = [(p, g, paper_scenario(name, [*over, f"trajectory.peak_g={g}"]))
                 for p, name in PAIRS.items() for g in G_LEVELS]
    results = run_batch([s for _, _, s in scenarios])
    table = {p: {"G": [], "rms_x": [], "stop_x": [], "peak_tau": [], "status": []} for p in PAIRS}
    for (p, g, _), res in zip(scenarios, results, strict=True):
        t = table[p]
        t["G"].append(float(g))
        summary = _summary(res) or _NAN
        for key in ("rms_x", "stop_x", "peak_tau"):
            t[key].append(summary[key])
        t["status"].append("ok" if not isinstance(res, Exception) else str(res))
    fig, (a1, a2) = subplots(1, 2, figsize=(11, 4))
    for p, t in table.items():
        a1.semilogy(t["G"], t["rms_x"], "o-", label=p)
        a2.plot(t["G"], t["peak_tau"], "o-", label=p)
    a2.axhline(500, color="r", ls="--", label="torque limit 500 N·m")
    a1.set(xlabel="peak acceleration [G]", ylabel="RMS error x [mm]",
           title=f"Tracking against acceleration ({STROKE} m stroke)")
    a2.set(xlabel="peak acceleration [G]", ylabel="peak |τ| [N·m]", title="Peak torque")
    for ax in (a1, a2):
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    figs = save_figure(fig, out / "accelerations_error_and_torque")
    header = ["G"] + [f"{p}: RMS x [mm] / peak τ [N·m]" for p in PAIRS]
    rows = [[f"{g:g}"] + [(f"{table[p]['rms_x'][i]:.3g} / {table[p]['peak_tau'][i]:.0f}"
                           if table[p]["status"][i] == "ok" else "diverged") for p in PAIRS]
            for i, g in enumerate(G_LEVELS)]
    doc = ["# Acceleration study (future work of section 8)\n",
           f"Fixed stroke {STROKE} m along x at z = 0.9 m (the G level sets the motion time), 3 cycles, "
           "paper gains, Table 5 observers. Errors from the measured joints.\n",
           _gains(scenarios[0][2]),
           markdown_table(header, rows),
           figure_links(figs, {"accelerations_error_and_torque": "Tracking error and peak torque against "
                                                                 "the peak acceleration"})]
    (out / "accelerations.md").write_text("\n".join(doc), encoding="utf-8")
    csv_rows = [[p, t["G"][i], t["rms_x"][i], t["stop_x"][i], t["peak_tau"][i], t["status"][i]]
                for p, t in table.items() for i in range(len(t["G"]))]
    return [out / "accelerations.md",
            write_csv(out / "accelerations.csv", ["pair", "peak_g", "rms_x_mm", "stop_x_mm", "peak_tau_Nm",
                                                  "status"], csv_rows),
            write_json(out / "accelerations.json", table)] + figs
