"""Section 7 on the flexible robot: the vibrations at the stop points and the trajectory remedies.

* modal analysis over the workspace (free structure and rotors held);
* DM with each of the paper's observers at 15, 20, 25 and 30 G on the flexible plant: residual
  vibration metrics (and, for comparison, the closed-loop ringing of the rigid plant at 15 and
  20 G), and zooms at the end of the third cycle like Figures 22–25 that show the residual platform
  oscillation in the last dwell (mm), the encoder tracking errors and the torques;
* remedies (7.1) at 20 G with DM + HGO, **all at the paper's cycle time** (0.4 s) and under the
  torque limit: ZV, ZVD and EI input shapers designed at the rotors-held frequency of the stop
  points, and an optimisation over the profile shape (jerk at the ends), the motion/dwell split
  and the shaper — a Figure 26-like table and figure, each distinct trajectory drawn once.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np

from pkmctl.analysis.modal import held_frequencies, workspace_map
from pkmctl.experiments import paper_scenario
from pkmctl.experiments.runs import JOINT_SENTENCE, figure_links, gain_reading
from pkmctl.figures import legend_below, legend_right
from pkmctl.loop import run_batch
from pkmctl.metrics import window_slices
from pkmctl.output import markdown_table, write_csv, write_json
from pkmctl.plant.flexible import Transmission, natural_frequencies
from pkmctl.plotting import save_figure, subplots
from pkmctl.robots import G_EARTH
from pkmctl.trajectory import PROFILES, Profile

__all__ = [
    "CAPTIONS", "FLEXIBLE", "G_LEVELS", "HALF_CYCLE", "MOTION_TIMES", "OBSERVERS", "RIGID_G_LEVELS",
    "SHORT", "dwell_oscillation", "growth", "merged_label", "modal", "remedies", "reproduce",
    "same_trajectories"
]

FLEXIBLE = ['plant.model="flexible"']
OBSERVERS = {"ABG": "table6_abg", "LL": "table6_ll", "HGO": "table6_hgo"}
G_LEVELS = (15.0, 20.0, 25.0, 30.0)
RIGID_G_LEVELS = (15.0, 20.0)
HALF_CYCLE = 0.2  # s: motion + dwell, kept for every remedy
MOTION_TIMES = (0.100, 0.105, 0.110, 0.115, 0.120, 0.125)


def _vib(run) -> dict:
    return run.metrics()["residual_oscillation"]


def modal(out: Path, scenario) -> tuple[dict, list[Path]]:
    """The frequency maps and their ranges.

    Parameters
    ----------
    out : Path
        Folder to write the figures into.
    scenario : Scenario
        The flexible-transmission scenario (its robot, transmission and trajectory).
    """
    robot = scenario.robot.robot()
    t = Transmission(scenario.plant.f_n, scenario.plant.zeta)
    k, _ = t.stiffness(robot)
    m = workspace_map(robot, k, np.linspace(-0.35, 0.35, 29), np.linspace(0.70, 1.10, 17))
    Xi, Xf = scenario.trajectory.for_robot(robot).endpoints()
    stops = [float(held_frequencies(robot, robot.igm(X), k)[0]) for X in (Xi, Xf)]
    fig, axes = subplots(1, 2, figsize=(11, 4))
    for ax, name, title in ((axes[0], "free_1", "first mode, free structure"),
                            (axes[1], "held_1", "first mode, rotors held (stop points)")):
        im = ax.pcolormesh(1e3 * m["x"], 1e3 * m["z"], m[name], shading="auto", cmap="viridis")
        fig.colorbar(im, ax=ax, label="frequency [Hz]")
        ax.plot(1e3 * np.array([Xi[0], Xf[0]]), 1e3 * np.array([Xi[1], Xf[1]]), "w--", label="20 G path")
        ax.set(xlabel="x [mm]", ylabel="z [mm] (down)", title=title)
        ax.invert_yaxis()
        ax.legend(fontsize=8, loc="lower right")
    files = save_figure(fig, out / "vibrations_modal_map")
    points = {"centre": robot.geometry.centre, "first stop (20 G)": Xi, "second stop (20 G)": Xf,
              "upper centre": np.array([0.0, 0.75]), "lower centre": np.array([0.0, 1.05]),
              "left, z = 1.0 m": np.array([-0.3, 1.0]), "right, z = 1.0 m": np.array([0.3, 1.0])}
    table = {}
    for name, X in points.items():
        q = robot.igm(X)
        table[name] = {"X_m": [float(v) for v in X],
                       "free_Hz": natural_frequencies(robot, q, k).tolist(),
                       "held_Hz": held_frequencies(robot, q, k).tolist()}
    summary = {"k_Nm_per_rad": k, "f_n_free_centre_Hz": t.f_n, "zeta": t.zeta,
               "held_at_stop_points_Hz": stops, "points": table}
    for name in ("free_1", "free_2", "held_1", "held_2"):
        summary[f"{name}_range_Hz"] = [float(np.nanmin(m[name])), float(np.nanmax(m[name]))]
    return summary, files


def dwell_oscillation(run, dwell: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """The residual platform oscillation in one dwell, as :mod:`pkmctl.metrics` computes it.

    Parameters
    ----------
    run : Run
        A run with the true platform position.
    dwell : tuple of float
        ``(start, end)`` of the dwell, s.

    Returns
    -------
    t : ndarray
        Time from the start of the dwell, s.
    oscillation : ndarray
        Platform deviation ``x − x_d`` (true position, mm) less its least-squares cubic trend over
        the dwell (the slow convergence of the tracking error), mm.
    """
    (sl,) = window_slices(run["t"], np.array([dwell]))
    t = run["t"][sl] - run["t"][sl][0]
    dev = -1e3 * run["e_X_true"][sl, 0]
    return t, dev - np.polyval(np.polyfit(t, dev, 3), t)


def _zoom_figure(runs: dict, g: float, out: Path) -> list[Path]:
    """Figures 22–25 at ``g``: the platform ringing in the last dwell, encoder errors and torques."""
    fig, axes = subplots(3, 2, figsize=(12, 9), gridspec_kw={"height_ratios": [1.2, 1, 1]})
    for ax in axes[0]:
        ax.remove()
    top = fig.add_subplot(axes[0, 0].get_gridspec()[0, :])
    for k, (o, run) in enumerate(runs.items()):
        dwell = run.meta["dwell_windows"][-1]
        t, osc = dwell_oscillation(run, dwell)
        cause = run.metrics()["residual_oscillation"]["cause"]
        top.plot(1e3 * t, osc, color=f"C{k}", label=f"{o}: {cause}, p-p {np.ptp(osc):.2f} mm in this dwell")
        zoom = run["t"] >= dwell[0] - 0.125
        for j in range(2):
            axes[1, j].plot(run["t"][zoom], 1e3 * (run["q_m"][zoom, j] - run["q_d"][zoom, j]),
                            color=f"C{k}", label=o)
            axes[2, j].plot(run["t"][zoom], run["tau"][zoom, j], color=f"C{k}", label=o)
    top.set(xlabel="time from the last stop [ms]",
            ylabel="platform x − x_d less its cubic trend [mm]",
            title=f"Residual platform oscillation in the last dwell, {g:g} G (true platform position)")
    top.grid(alpha=0.3)
    legend_right(top)
    for j in range(2):
        axes[1, j].sharex(axes[2, j])
        axes[1, j].tick_params(labelbottom=False)
        axes[1, j].set(ylabel=f"q_m,{j + 1} − q_d,{j + 1} [mrad]",
                       title=f"joint {j + 1}: tracking error on motor encoder {j + 1}")
        axes[2, j].set(xlabel="t [s]", ylabel=f"τ_{j + 1} applied to joint {j + 1} [N·m]")
        for ax in axes[1:, j]:
            ax.axvline(dwell[0], color="0.6", ls=":", label="last stop")
            ax.grid(alpha=0.3)
    legend_right(axes[1, 1])
    legend_right(axes[2, 1])
    n = 22 + (g == 20.0)
    fig.suptitle(f"Figures {n} and {n + 2}: end of the third cycle, DM, flexible robot, {g:g} G")
    return save_figure(fig, out / f"fig{n}_{n + 2}_vibration_zoom_{g:g}G")


def growth(out: Path) -> tuple[dict, dict, list[Path]]:
    """Residual oscillation of DM with each observer from 15 to 30 G, the rigid baseline, the zooms.

    Parameters
    ----------
    out : Path
        Folder to write the figures into.

    Returns
    -------
    table : dict
        ``{observer: {G: metrics}}`` on the flexible plant (structural vibration).
    rigid : dict
        ``{observer: {G: metrics}}`` on the rigid plant at 15 and 20 G (closed-loop ringing).
    list of Path
        The zoom figures.
    """
    cases = [(o, g, paper_scenario(name, [*FLEXIBLE, f"trajectory.peak_g={g}"]))
             for o, name in OBSERVERS.items() for g in G_LEVELS]
    rigid_cases = [(o, g, paper_scenario(name, [f"trajectory.peak_g={g}"]))
                   for o, name in OBSERVERS.items() for g in RIGID_G_LEVELS]
    runs = run_batch([c[2] for c in cases + rigid_cases])
    flexible, on_rigid = runs[:len(cases)], runs[len(cases):]
    files = []
    for g in (15.0, 20.0):
        chosen = {o: run for (o, gg, _), run in zip(cases, flexible, strict=True)
                  if gg == g and not isinstance(run, Exception)}
        files += _zoom_figure(chosen, g, out)
    return _by_observer(cases, flexible), _by_observer(rigid_cases, on_rigid), files


def _by_observer(cases: list, runs: list) -> dict:
    """``{observer: {G: residual oscillation metrics or the error}}``."""
    table = {o: {} for o, _, _ in cases}
    for (o, g, _), run in zip(cases, runs, strict=True):
        table[o][g] = ({"status": "ok", **_vib(run)} if not isinstance(run, Exception)
                       else {"status": str(run)})
    return table


def _remedy_scenario(profile: str, T: float, shaper: str, f_shape: float, zeta: float, stroke: float):
    peak_g = stroke * Profile(profile).peak_acceleration / (T**2 * G_EARTH)
    return paper_scenario("table4_dm", [
        *FLEXIBLE, f'trajectory.profile="{profile}"', f"trajectory.motion_time={T}",
        f"trajectory.dwell_time={HALF_CYCLE - T:.6f}", f"trajectory.peak_g={peak_g}",
        f'trajectory.shaper="{shaper}"', f"trajectory.shaper_hz={f_shape}", f"trajectory.shaper_zeta={zeta}"])


def remedies(out: Path, f_shape: float, zeta: float) -> tuple[dict, list[Path]]:
    """Shapers and the optimised trajectory at 20 G, same cycle time, under the torque limit.

    Parameters
    ----------
    out : Path
        Folder to write the figures into.
    f_shape : float
        Frequency the shapers are tuned to (Hz).
    zeta : float
        Damping ratio the shapers assume (dimensionless).
    """
    base = paper_scenario("table4_dm", FLEXIBLE)
    stroke = base.trajectory.length
    tau_max = base.plant.tau_max
    grid = list(itertools.product(PROFILES, MOTION_TIMES, ("none", "zv", "zvd", "ei")))
    runs = run_batch([_remedy_scenario(p, T, s, f_shape, zeta, stroke) for p, T, s in grid])
    rows = {}
    for (p, T, s), run in zip(grid, runs, strict=True):
        if isinstance(run, Exception):
            rows[(p, T, s)] = {"status": str(run)}
            continue
        m = run.metrics()
        rows[(p, T, s)] = {
            "status": "ok", "profile": p, "motion_time_s": T, "shaper": s,
            "cycle_time_s": run.meta["cycle_time"], "peak_g_reference": run.meta["peak_g_analytic"],
            "peak_torque_Nm": max(m["peak_abs_torque_Nm"]),
            "platform_p2p_mm": m["residual_oscillation"]["platform_x_mm"]["peak_to_peak"],
            "platform_rms_mm": m["residual_oscillation"]["platform_x_mm"]["rms"],
            "settling_s": m["residual_oscillation"]["platform_x_mm"]["settling_time_s"],
            "motor_p2p_mrad": m["residual_oscillation"]["motor_mrad"]["peak_to_peak"],
            "stop_error_x_mm": max(abs(v) for v in m["measured"]["stop_point_errors_mm"]["x"]),
            "run": run}
    feasible = {k: r for k, r in rows.items() if r["status"] == "ok" and r["peak_torque_Nm"] <= tau_max}

    def best(keys):
        return min(keys, key=lambda k: feasible[k]["platform_p2p_mm"])

    chosen = {"paper (quintic, 0.125 s, no shaping)": ("quintic", 0.125, "none"),
              "ZV shaper": ("quintic", 0.125, "zv"), "ZVD shaper": ("quintic", 0.125, "zvd"),
              "EI shaper": ("quintic", 0.125, "ei"),
              "optimised profile and timing (no shaper)": best(k for k in feasible if k[2] == "none"),
              "optimised (profile, timing and shaper)": best(feasible)}
    groups = same_trajectories(chosen)
    result = {label: {**{k: v for k, v in rows[key].items() if k != "run"},
                      "same_trajectory_as": [other for other in groups[key] if other != label]}
              for label, key in chosen.items()}
    files = _remedies_figure({key: rows[key]["run"] for key in groups}, groups, result, out)
    search = [{k: v for k, v in r.items() if k != "run"} for r in rows.values()]
    return {"chosen": result, "search": search, "shaper_hz": f_shape, "shaper_zeta": zeta}, files


SHORT = {"optimised (profile, timing and shaper)": "best of the search",
         "optimised profile and timing (no shaper)": "best profile and timing without shaper"}
"""Short names of the searched remedies, for legends."""


def same_trajectories(chosen: dict) -> dict:
    """``{trajectory key: [remedy labels]}``: the remedies that are one and the same trajectory.

    Parameters
    ----------
    chosen : dict
        Remedy label → key of its trajectory.
    """
    groups: dict = {}
    for label, key in chosen.items():
        groups.setdefault(key, []).append(label)
    return groups


def merged_label(labels: list[str]) -> str:
    """One legend entry for remedies that are one trajectory, e.g. ``ZVD shaper (= best of the search)``.

    Parameters
    ----------
    labels : list of str
        Labels of remedies that are one trajectory, the first kept in full.
    """
    first, *others = labels
    return first + (f" (= {' = '.join(SHORT.get(o, o) for o in others)})" if others else "")


def _remedies_figure(runs: dict, groups: dict, result: dict, out: Path) -> list[Path]:
    """Figure 26: each distinct remedy trajectory once — its ringing in the last dwell and its p-p.

    The bars take the colours of the curves, whose legend names them; remedies that are the same
    trajectory share one curve, one bar and one legend entry.
    """
    fig, (a1, a2) = subplots(1, 2, figsize=(13, 4.8), width_ratios=[1.15, 1])
    names = [merged_label(groups[key]) for key in runs]
    for k, run in enumerate(runs.values()):
        t, osc = dwell_oscillation(run, run.meta["dwell_windows"][-1])
        a1.plot(1e3 * t, osc, color=f"C{k}", label=names[k])
    a1.set(xlabel="time from the last stop [ms]", ylabel="platform x − x_d less its cubic trend [mm]",
           title="Residual platform oscillation in the last dwell, 20 G stroke")
    a1.grid(alpha=0.3)
    legend_below(a1, ncol=2, fontsize=7)
    p2p = [result[groups[key][0]]["platform_p2p_mm"] for key in runs]
    a2.barh(range(len(names)), p2p, color=[f"C{k}" for k in range(len(names))])
    a2.set_yticks(range(len(names)), [n.replace(" (= ", "\n(= ") for n in names], fontsize=8)
    a2.set(xlabel="platform residual oscillation, peak-to-peak, worst dwell [mm]",
           title="Figure 26: remedies at the paper's cycle time")
    a2.invert_yaxis()
    a2.grid(alpha=0.3, axis="x")
    return save_figure(fig, out / "fig26_remedies_20G")


CAPTIONS = {
    "vibrations_modal_map": "First natural frequency over the workspace, free and rotors held",
    "fig22_24_vibration_zoom_15G": ("Figures 22 and 24, 15 G: residual platform oscillation (structural "
                                    "vibration, mm) in the last dwell; encoder tracking errors and "
                                    "torques of joints 1 and 2 at the end of the third cycle"),
    "fig23_25_vibration_zoom_20G": ("Figures 23 and 25, 20 G: residual platform oscillation (structural "
                                    "vibration, mm) in the last dwell; encoder tracking errors and "
                                    "torques of joints 1 and 2 at the end of the third cycle"),
    "fig26_remedies_20G": ("Figure 26: residual platform oscillation of each distinct remedy trajectory "
                           "at the paper's cycle time"),
}

_CSV = ("profile", "motion_time_s", "shaper", "cycle_time_s", "peak_g_reference", "peak_torque_Nm",
        "platform_p2p_mm", "platform_rms_mm", "settling_s", "motor_p2p_mrad", "stop_error_x_mm", "status")


def reproduce(out: Path, progress=None) -> list[Path]:
    """Write ``vibrations.md``, ``vibrations.json``, ``vibrations_remedies.csv`` and the figures.

    Parameters
    ----------
    out : Path
        Folder to write into.
    progress : callable, optional
        Called three times, before each stage.

    Returns
    -------
    list of Path
        The files written.
    """
    base = paper_scenario("table4_dm", FLEXIBLE)
    if progress:
        progress("Vibrations: modal analysis and 15–30 G on the flexible robot")
    modes, figs = modal(out, base)
    table, rigid, more = growth(out)
    figs += more
    if progress:
        progress("Vibrations: input shapers and trajectory optimisation at 20 G")
    f_shape = float(np.mean(modes["held_at_stop_points_Hz"]))
    fixes, more = remedies(out, f_shape, base.plant.zeta)
    figs += more
    if progress:
        progress("Vibrations: report")
    doc = [_markdown(base, modes, table, rigid, fixes), figure_links(figs, CAPTIONS)]
    (out / "vibrations.md").write_text("\n".join(doc), encoding="utf-8")

    def by_g(t):
        return {o: {str(g): v for g, v in per.items()} for o, per in t.items()}

    files = [out / "vibrations.md",
             write_json(out / "vibrations.json", {"modal": modes, "growth": by_g(table),
                                                  "rigid_baseline": by_g(rigid), "remedies": fixes}),
             write_csv(out / "vibrations_remedies.csv", list(_CSV),
                       [[r.get(k, "") for k in _CSV] for r in fixes["search"]])]
    return files + figs


def _num(v, fmt: str, scale: float = 1.0) -> str:
    return "—" if v is None else format(scale * v, fmt)


def _oscillation_rows(table: dict) -> list[list[str]]:
    """One row per observer and G: the residual oscillation on the platform and the encoders."""
    rows = []
    for o, per in table.items():
        for g, v in per.items():
            if v["status"] != "ok":
                rows.append([o, f"{g:g}", v["status"]] + [""] * 6)
                continue
            pl, mo = v["platform_x_mm"], v["motor_mrad"]
            rows.append([o, f"{g:g}", v["cause"], _num(pl["peak_to_peak"], ".3f"), _num(pl["rms"], ".3f"),
                         _num(pl["settling_time_s"], ".1f", 1e3), _num(pl["dominant_hz"], ".1f"),
                         _num(mo["peak_to_peak"], ".3f"), _num(mo["dominant_hz"], ".1f")])
    return rows


_OSC_HEADER = ["observer", "G", "cause", "platform p-p [mm]", "platform RMS [mm]", "settling [ms]",
               "platform f [Hz]", "encoder p-p [mrad]", "encoder f [Hz]"]


def _remedy_rows(chosen: dict) -> list[list[str]]:
    rows = []
    for label, r in chosen.items():
        others = ", ".join(r["same_trajectory_as"])
        same = f" — same trajectory as {others}" if others else ""
        rows.append([label + same, f"{r['profile']}, T = {r['motion_time_s'] * 1e3:.0f} ms, {r['shaper']}",
                     f"{r['cycle_time_s']:.3f}", f"{r['peak_g_reference']:.1f}", f"{r['peak_torque_Nm']:.0f}",
                     f"{r['platform_p2p_mm']:.3f}", f"{r['motor_p2p_mrad']:.3f}",
                     _num(r["settling_s"], ".1f", 1e3), f"{r['stop_error_x_mm']:.2f}"])
    return rows


def _markdown(base, modes: dict, table: dict, rigid: dict, fixes: dict) -> str:
    p = base.plant
    return "\n".join([
        "# Vibrations at the stop points (section 7), on the flexible robot\n",
        f"Flexible plant: a compliant transmission per chain between rotor and arm, first natural "
        f"frequency of the free structure {p.f_n:g} Hz at the workspace centre, damping ratio {p.zeta:g} "
        f"(k = {modes['k_Nm_per_rad']:.0f} N·m/rad), encoders on the motors. Controllers and observers "
        "unchanged: they believe the robot rigid, as in the paper. Modal analysis: first mode "
        f"{modes['free_1_range_Hz'][0]:.1f}–{modes['free_1_range_Hz'][1]:.1f} Hz free, "
        f"{modes['held_1_range_Hz'][0]:.1f}–{modes['held_1_range_Hz'][1]:.1f} Hz with the rotors held "
        f"over the mapped workspace; {modes['held_at_stop_points_Hz'][0]:.1f} Hz at the stop points, "
        "which is what the residual vibration rings at.\n",
        gain_reading(base.controller.gains_at, base.robot.gear_ratio) + " " + JOINT_SENTENCE + "\n",
        markdown_table(["point", "X [m]", "free: modes 1, 2 [Hz]", "rotors held: modes 1, 2 [Hz]"],
                       [[name, f"({v['X_m'][0]:.3f}, {v['X_m'][1]:.3f})",
                         " / ".join(f"{f:.1f}" for f in v["free_Hz"]),
                         " / ".join(f"{f:.1f}" for f in v["held_Hz"])]
                        for name, v in modes["points"].items()]),
        "Residual oscillation over the dwells (worst dwell): the deviation from the reference less its "
        "cubic trend (the slow convergence of the tracking error), peak-to-peak and RMS; the settling "
        "time into ±0.1 mm; the dominant frequency; on the true platform x (mm) and on the motor "
        "encoders (mrad at the joint, the worst joint: what the paper saw). On the flexible plant it "
        "is the structural vibration:\n",
        markdown_table(_OSC_HEADER, _oscillation_rows(table)),
        "For comparison, the same controllers on the rigid plant, which has no elastic mode: what is "
        "left in the dwells is the closed-loop ringing of the control loop, not a vibration:\n",
        markdown_table(_OSC_HEADER, _oscillation_rows(rigid)),
        f"Remedies at the 20 G stroke with DM + HGO, all at the paper's cycle time and under the "
        f"{base.plant.tau_max:g} N·m limit; shapers designed at {fixes['shaper_hz']:.1f} Hz, "
        f"ζ = {fixes['shaper_zeta']:g}; the optimisation searched {len(fixes['search'])} candidates "
        "(profile × motion time with the dwell making up the half cycle × shaper):\n",
        markdown_table(["remedy", "trajectory", "cycle [s]", "peak [G]", "peak τ [N·m]",
                        "platform p-p [mm]", "encoder p-p [mrad]", "settling [ms]", "stop error x [mm]"],
                       _remedy_rows(fixes["chosen"]))])
