"""Table 4-like comparisons on the three robots: PD against Dual Mode, and each observer with the DM.

On every robot the same four runs — PD + high-gain observer (HGO), DM + HGO, DM + lead-lag (LL),
DM + α-β-γ (ABG) — are built from the shipped Par2 scenarios by overrides (``robot.kind``, the
trajectory, the torque limit, the gains) and simulated as compiled batches
(:func:`pkmctl.loop.run_batch`):

* the **five-bar** (DexTAR-like, horizontal plane, direct drive): a 0.3 m segment along x through
  its workspace centre at 15 G, under the 20 N·m of its torque motors;
* the **Delta**: the standard 25/305/25 mm arch (``trajectory.path = "arch"``) across its centre
  at 20 G, under 320 N·m at the joints;
* **Par2** at 20 G with the paper's gains, for reference (its PD and DM columns are Table 4's runs).

**Gain rule.** Table 3's gains are Par2's: joint-side ``r × printed`` with ``r = 21``. For another
robot every gain that is a torque per error (``K_p``, ``K_d``, ``K``, ``d̄``) and the adaptation's
``γ`` and ``M_θ`` (parameters that are inertias, frictions and weights) are multiplied by the ratio
``k`` of the robot's joint inertia to Par2's — the mean diagonal of the full model's joint-space
inertia at the workspace centre — and applied at the joint (``gains_at = "joint"``); ``λ``, ``α``
and the observers' Table 5 parameters (time constants and dimensionless gains) are kept. The
closed loops then have Par2's bandwidths and damping (``K_p/I`` and ``K_d/I`` unchanged). On Par2
``k = 1`` and the rule is Table 3 itself.

Writes ``robots.md`` (one table per robot), ``robots.csv``, ``robots_metrics.json`` and, per robot,
figures of the tracking errors, the torques and the robot at its stop points.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pkmctl.experiments import paper_scenario
from pkmctl.experiments.runs import figure_links
from pkmctl.figures import legend_right
from pkmctl.loop import run_batch
from pkmctl.output import markdown_table, write_csv, write_json
from pkmctl.plotting import save_figure, subplots
from pkmctl.robots import Par2
from pkmctl.trajectory import sample_reference

__all__ = [
    "CAPTIONS", "CASES", "Case", "INTRO", "MUJOCO_RUN", "PER_JOINT", "RUNS", "SCALED", "TORQUE_SIDE",
    "error_figure", "inertia_ratio", "joint_inertia", "mujoco_comparison", "mujoco_section",
    "reference_needs", "reproduce", "rms_norm", "scaled_gains", "scenarios", "simulate_case",
    "sketch_figure", "table", "torque_figure"
]

RUNS = {"PD + HGO": "table4_pd", "DM + HGO": "table4_dm", "DM + LL": "table6_ll", "DM + ABG": "table6_abg"}
"""The four runs on every robot and the shipped scenario each starts from."""

SCALED = {"pd": ("K_p", "K_d"), "dual_mode": ("K", "d_bar", "gamma", "M_theta")}
"""The controller keys the gain rule multiplies by the inertia ratio k."""

TORQUE_SIDE = {"K_p", "K_d", "K", "d_bar"}
"""Keys that ``gains_at = "motor"`` multiplies by the gear ratio (the others are read as they are)."""

_STYLES = ("--", "-", ":", "-.")


@dataclass(frozen=True)
class Case:
    """One robot's comparison.

    Parameters
    ----------
    kind : str
        ``robot.kind``.
    name : str
        The robot's name in titles.
    what : str
        The reference and the robot's variant, for the section title (the peak G is appended).
    peak_g : float
        Requested peak acceleration, G.
    tau_max : float
        Torque limit per joint, N·m.
    limit_reason : str
        Where the torque limit comes from (one sentence).
    overrides : tuple of str
        Further ``--set`` overrides of the robot and the trajectory (besides the gains).
    scale_gains : bool
        Apply the gain rule (False: the shipped Table 3 gains, Par2's own).
    """

    kind: str
    name: str
    what: str
    peak_g: float
    tau_max: float
    limit_reason: str
    overrides: tuple[str, ...] = ()
    scale_gains: bool = True

    @property
    def title(self) -> str:
        """Section title."""
        return f"{self.name}, {self.what} at {self.peak_g:g} G"

    @property
    def settings(self) -> list[str]:
        """Every ``--set`` override of the case except the gains."""
        return [*self.overrides, f"trajectory.peak_g={float(self.peak_g)!r}",
                f"plant.tau_max={float(self.tau_max)!r}"]


CASES = (
    Case("five_bar", "Five-bar", "DexTAR-like in a horizontal plane, 0.3 m segment", 15.0, 20.0,
         "τ_max = 20 N·m per joint, the peak torque of the direct-drive torque motors the five-bar's "
         "dynamics are sized for",
         ("robot.kind=five_bar", 'trajectory.mode="fixed_stroke"', "trajectory.stroke=0.3")),
    Case("delta", "Delta", "standard 25/305/25 mm arch", 20.0, 320.0,
         "τ_max = 320 N·m per joint: the peak of the Delta's 1.5 kW servos, about 14.3 N·m (three "
         "times the 4.8 N·m rated at 3000 rpm), through the 22.4:1 gearbox",
         ("robot.kind=delta", 'trajectory.path="arch"', 'trajectory.mode="fixed_stroke"',
          "trajectory.stroke=0.305", "trajectory.lift=0.025", "trajectory.direction_deg=90.0")),
    Case("par2", "Par2", "the paper's robot and gains (reference), 0.53 m segment", 20.0, 500.0,
         "τ_max = 500 N·m per joint, the paper's limit", scale_gains=False),
)
"""The robots compared, in the report's order."""


def joint_inertia(robot) -> float:
    """Mean diagonal of the full model's joint-space inertia at the workspace centre, kg·m².

    Parameters
    ----------
    robot : Robot
        The robot.
    """
    return float(np.mean(np.diag(robot.inertia(robot.igm(robot.centre)))))


def inertia_ratio(robot) -> float:
    """The gain rule's ``k``: :func:`joint_inertia` of ``robot`` over Par2's.

    Parameters
    ----------
    robot : Robot
        The robot the gains are for.
    """
    return joint_inertia(robot) / joint_inertia(Par2())


def scaled_gains(base, k: float, n_joints: int) -> dict[str, object]:
    """The controller keys of the gain rule for a robot of inertia ratio ``k`` (joint-side gains).

    Parameters
    ----------
    base : Scenario
        The shipped Par2 scenario (Table 3 gains, read at its ``gains_at``).
    k : float
        Inertia ratio to Par2.
    n_joints : int
        Joints of the robot (the DM's ``θ̂(0)`` has ``n + 2`` entries).

    Returns
    -------
    dict
        ``controller.KEY`` to value, ``gains_at = "joint"`` included.
    """
    ctrl = base.controller
    gear = base.robot.gear_ratio if ctrl.gains_at == "motor" else 1.0
    out: dict[str, object] = {"controller.gains_at": "joint"}
    for key in SCALED[ctrl.kind]:
        value = getattr(ctrl, "lambda_" if key == "lambda" else key)
        out[f"controller.{key}"] = k * value * (gear if key in TORQUE_SIDE else 1.0)
    return out


def _override(key: str, value) -> str:
    if isinstance(value, str):
        return f'{key}="{value}"'
    return f"{key}={value!r}"


def scenarios(case: Case) -> tuple[dict, dict]:
    """The four scenarios of ``case`` and the gains each got from the rule.

    Parameters
    ----------
    case : Case
        The robot's comparison.

    Returns
    -------
    scenarios : dict of label to Scenario
    gains : dict of label to dict
        The controller keys set by the rule (empty when ``case.scale_gains`` is False).
    """
    out, gains = {}, {}
    robot = paper_scenario(RUNS["DM + HGO"], case.settings).robot.robot()
    for label, name in RUNS.items():
        gains[label] = (scaled_gains(paper_scenario(name), inertia_ratio(robot), robot.n_joints)
                        if case.scale_gains else {})
        extra = [_override(k, v) for k, v in gains[label].items()]
        stem = f"robots_{case.kind}_{label.lower().replace(' + ', '_')}"
        out[label] = paper_scenario(name, [*case.settings, *extra]).replace(name=stem)
    return out, gains


def _joints(n: int) -> str:
    return "joint " + " / ".join(str(i + 1) for i in range(n))


def _pair(v, sep: str) -> str:
    return sep.join("—" if x is None else f"{x:.2f}" for x in v)


PER_JOINT = (
    ("Peak abs. torque", "peak_abs_torque_Nm", "N·m", lambda m: m["peak_abs_torque_Nm"], 1),
    ("Torque roughness RMS(Δτ)", "torque_roughness_Nm", "N·m", lambda m: m["torque_roughness_Nm"], 2),
    ("Time at the torque limit", "saturation_percent", "% of the periods",
     lambda m: [100 * v for v in m["saturation"]["fraction"]], 1),
    ("Peak velocity-estimation error", "velocity_peak_percent", "% of amplitude",
     lambda m: m["velocity_estimation"]["peak_percent"], 2),
    ("RMS velocity-estimation error", "velocity_rms_percent", "% of amplitude",
     lambda m: m["velocity_estimation"]["rms_percent"], 2),
)
"""The per-joint rows: title, CSV key, unit, the values from a run's metrics, decimals."""


def _axis_rows(metrics: dict, axes: tuple[str, ...]) -> list[list]:
    """Markdown rows of the task-space errors: peaks and stop-point errors per axis, RMS."""
    labels = list(metrics)
    rows = [[f"Error peaks ({ax}) [mm]"] + [
        "[" + _pair(metrics[c]["measured"]["error_peaks_mm"][ax], ", ") + "]" for c in labels] for ax in axes]
    rows += [[f"Err. around stop points ({ax}) [mm]"] + [
        _pair(metrics[c]["measured"]["stop_point_errors_mm"][ax], " & ") for c in labels] for ax in axes]
    rows.append([f"RMS error {' / '.join(axes)} [mm]"] + [
        " / ".join(f"{metrics[c]['measured']['rms_mm'][ax]:.2f}" for ax in axes) for c in labels])
    return rows


def table(metrics: dict, axes: tuple[str, ...], n: int) -> tuple[list[str], list[list], list[list]]:
    """Markdown header and rows, and CSV rows, of one robot's comparison.

    Parameters
    ----------
    metrics : dict of label to dict
        :meth:`Run.metrics` of each run.
    axes : tuple of str
        Task axes.
    n : int
        Joints.
    """
    labels = list(metrics)
    rows, csv_rows = _axis_rows(metrics, axes), []
    for title, key, unit, get, digits in PER_JOINT:
        rows.append([f"{title}, {_joints(n)} [{unit}]"] + [
            " / ".join(f"{v:.{digits}f}" for v in get(metrics[c])) for c in labels])
        csv_rows += [[key, f"joint {j + 1}", c, v, ""] for c in labels for j, v in enumerate(get(metrics[c]))]
    for c in labels:
        m = metrics[c]["measured"]
        for ax in axes:
            csv_rows.append(["error_peaks_mm", ax, c, *m["error_peaks_mm"][ax]])
            csv_rows.append(["stop_point_errors_mm", ax, c, *m["stop_point_errors_mm"][ax]])
            csv_rows.append(["rms_mm", ax, c, m["rms_mm"][ax], ""])
    return ["Performance", *labels], rows, csv_rows


def reference_needs(sc) -> dict[str, float]:
    """What the reference alone asks of the nominal robot of ``sc`` (inverse dynamics, no feedback).

    Parameters
    ----------
    sc : Scenario
        The run's scenario.

    Returns
    -------
    dict
        ``torque_Nm`` (peak |τ| at a joint), ``joint_speed_rad_s`` (peak |q̇_d|) and
        ``motor_speed_rpm`` (that speed at the motor, through the gearbox).
    """
    robot = sc.robot.robot()
    ref = sample_reference(sc.trajectory, robot, sc.simulation.Ts)
    speed = float(np.max(np.abs(ref.qd)))
    return {"torque_Nm": float(np.max(np.abs(robot.inverse_dynamics(ref.q, ref.qd, ref.qdd)))),
            "joint_speed_rad_s": speed, "motor_speed_rpm": speed * sc.robot.gear_ratio * 30 / np.pi}


def _gain_text(case: Case, scs: dict, gains: dict) -> str:
    """The gains of one robot, as a Markdown paragraph."""
    robot = scs["DM + HGO"].robot.robot()
    if not case.scale_gains:
        return ("**Gains:** Table 3 as printed, read at the motor side of the 21:1 gearbox "
                "(`gains_at = \"motor\"`: joint torques 21 × K_p e + 21 × K_d ė for the PD, "
                "Y â + 21 × (K s + d̄ Sat(αs)) for the DM); observers: Table 5.\n")
    pd, dm = gains["PD + HGO"], gains["DM + HGO"]
    k, dmc = inertia_ratio(robot), scs["DM + HGO"].controller
    return (f"**Gains (the rule, k = {joint_inertia(robot):.4g} / {joint_inertia(Par2()):.4g} kg·m² = "
            f"{k:.4f}), at the joint:** PD K_p = {pd['controller.K_p']:.4g} N·m/rad, "
            f"K_d = {pd['controller.K_d']:.4g} N·m·s/rad; DM λ = {dmc.lambda_:g} 1/s, "
            f"K = {dm['controller.K']:.4g} N·m·s/rad, d̄ = {dm['controller.d_bar']:.4g} N·m, "
            f"α = {dmc.alpha:g} s/rad, γ = {dm['controller.gamma']:.4g}, "
            f"M_θ = {dm['controller.M_theta']:.4g}, θ̂(0) = 0; observers: Table 5 (HGO ε = "
            f"{scs['DM + HGO'].observer.epsilon * 1e3:g} ms, LL τ_1 = "
            f"{scs['DM + LL'].observer.tau_1 * 1e3:g} ms, ABG α, β, γ = "
            f"{scs['DM + ABG'].observer.alpha:g}, {scs['DM + ABG'].observer.beta:g}, "
            f"{scs['DM + ABG'].observer.gamma:g}).\n")


def _setup_text(case: Case, sc, run, need: dict) -> str:
    """What one robot's runs are (reference, limit, sensor), as a Markdown paragraph; ``need`` is
    :func:`reference_needs`."""
    tr = sc.trajectory
    shape = (f"the {tr.lift * 1e3:g}/{tr.length * 1e3:g}/{tr.lift * 1e3:g} mm arch (lift over the first "
             f"{tr.lift_fraction:.0%} of each motion, descent over the last)" if tr.path == "arch"
             else f"a {tr.length:.3g} m straight segment")
    centre = ", ".join(f"{v:g}" for v in sc.robot.robot().centre)
    return (f"**Reference:** {shape} through the workspace centre ({centre}) m, direction "
            f"{tr.direction_deg:g}° ({tr.profile} profile, motion time {tr.duration * 1e3:.1f} ms, dwell "
            f"{tr.dwell_time * 1e3:g} ms, {tr.cycles} cycles); requested peak acceleration "
            f"{tr.peak_g:g} G, exact on the continuous path ({run.meta['peak_g_analytic']:.6g} G), "
            f"{run.meta['peak_g_sampled']:.4f} G on the samples. The reference alone needs "
            f"{need['torque_Nm']:.1f} N·m (inverse dynamics) and turns the joints at up to "
            f"{need['joint_speed_rad_s']:.1f} rad/s ({need['motor_speed_rpm']:.0f} rpm at the motor); "
            f"{case.limit_reason}. Encoders: "
            f"{sc.sensor.counts_per_rev} counts per motor turn through {sc.robot.gear_ratio:g}:1, "
            f"{run.meta['encoder_resolution_rad']:.3g} rad at the joint; "
            f"T_s = {sc.simulation.Ts * 1e3:g} ms, rigid plant.\n")


def simulate_case(case: Case) -> tuple[dict, dict, dict]:
    """Simulate the four runs of ``case`` in one batch.

    Parameters
    ----------
    case : Case
        The robot's comparison.

    Returns
    -------
    scenarios, gains : dict
        As :func:`scenarios`.
    runs : dict of label to Run

    Raises
    ------
    PkmctlError
        The first run's error if one failed (invalid, unreachable or diverged).
    """
    scs, gains = scenarios(case)
    runs = dict(zip(scs, run_batch(list(scs.values())), strict=True))
    for result in runs.values():
        if isinstance(result, Exception):
            raise result
    return scs, gains, runs


def _one_cycle(run) -> np.ndarray:
    return run["t"] < run.meta["cycle_time"]


def error_figure(runs: dict, axes: tuple[str, ...], path: Path, title: str) -> list[Path]:
    """Task-space tracking errors of every run over the whole run, one panel per axis, mm.

    Parameters
    ----------
    runs : dict of label to Run
        The runs, in legend order.
    axes : tuple of str
        Names of the task axes.
    path : Path
        File stem of the figure.
    title : str
        Title of the top panel.
    """
    fig, panels = subplots(len(axes), 1, figsize=(11, 2.3 * len(axes) + 1), sharex=True, squeeze=False)
    first = next(iter(runs.values()))
    for i, (ax, name) in enumerate(zip(panels[:, 0], axes, strict=True)):
        for (label, run), ls in zip(runs.items(), _STYLES, strict=False):
            ax.plot(run["t"], 1e3 * run["e_X_measured"][:, i], linestyle=ls, label=label)
        for k, (a, b) in enumerate(first.stop_windows):
            ax.axvspan(a, b, color="0.85", lw=0, label="stop-point windows" if k == 0 else None)
        ax.set(ylabel=f"e_{name} = {name}_d − {name} [mm]")
        ax.grid(alpha=0.3)
    legend_right(panels[0, 0])
    panels[0, 0].set_title(f"{title} (from the measured joints)")
    panels[-1, 0].set_xlabel("t [s]")
    return save_figure(fig, path)


def torque_figure(runs: dict, tau_max: float, path: Path, title: str) -> list[Path]:
    """One-cycle torque applied to each joint for every run, with the limit, N·m.

    Parameters
    ----------
    runs : dict of label to Run
        The runs, in legend order.
    tau_max : float
        Torque limit per joint, N·m.
    path : Path
        File stem of the figure.
    title : str
        Start of each panel's title.
    """
    first = next(iter(runs.values()))
    n = first["tau"].shape[1]
    fig, panels = subplots(1, n, figsize=(4.3 * n + 2, 4), squeeze=False)
    mask = _one_cycle(first)
    for j, ax in enumerate(panels[0]):
        for (label, run), ls in zip(runs.items(), _STYLES, strict=False):
            ax.plot(run["t"][mask], run["tau"][mask, j], linestyle=ls, label=label)
        for sign in (-1, 1):
            ax.axhline(sign * tau_max, color="r", ls="--", lw=1,
                       label=f"±τ_max = {tau_max:g} N·m" if sign > 0 else None)
        ax.set(xlabel="t [s]", ylabel=f"τ_{j + 1} [N·m]", title=f"{title}: joint {j + 1}")
        ax.grid(alpha=0.3)
    legend_right(panels[0, -1])
    return save_figure(fig, path)


def _views(robot, chord: np.ndarray) -> list[tuple[str, np.ndarray, str, str, bool]]:
    """Projections of the sketch: (title, 2 × m projection, x label, y label, y down)."""
    m = len(robot.axes)
    if m == 2:
        vertical = robot.kind != "five_bar" or robot.dynamics.plane == "vertical"
        ylabel = f"{robot.axes[1]} [mm]" + (" (down)" if vertical else "")
        return [("in its plane", np.eye(2), f"{robot.axes[0]} [mm]", ylabel, vertical)]
    v = robot.vertical_axis
    h = np.delete(np.eye(m), v, axis=0)
    u = chord / np.linalg.norm(chord)
    side = np.vstack([u, np.eye(m)[v]])
    hnames = [a for i, a in enumerate(robot.axes) if i != v]
    return [("seen from above", h, f"{hnames[0]} [mm]", f"{hnames[1]} [mm]", False),
            ("seen from the side, in the vertical plane of the path", side,
             "along the path [mm]", f"{robot.axes[v]} [mm] (down)", True)]


def sketch_figure(run, robot, path: Path, title: str) -> list[Path]:
    """The robot at its two stop points and the desired path, mm (2-D projections for a Delta).

    The stop points are those of the metrics: the first at the end of the go motion, the second at
    the end of the return.

    Parameters
    ----------
    run : Run
        A run of the robot (its reference gives the stop poses and the path).
    robot : Robot
        The robot (:meth:`~pkmctl.robots.base.Robot.sketch`).
    path : Path
        File stem of the figure.
    title : str
        Start of each panel's title.
    """
    t, X = run["t"], run["X_d"]
    stops = {f"{which} stop point (end of the {motion})": int(np.searchsorted(t, run.stop_windows[w, 0]))
             for w, (which, motion) in enumerate((("first", "go"), ("second", "return")))}
    first, second = stops.values()
    views = _views(robot, X[first] - X[second])
    fig, panels = subplots(1, len(views), figsize=(6 * len(views) + 2.5, 5), squeeze=False)
    for ax, (name, P, xlabel, ylabel, down) in zip(panels[0], views, strict=True):
        for c, (label, k) in enumerate(stops.items()):
            for i, line in enumerate(robot.sketch(run["q_d"][k])):
                xy = 1e3 * line @ P.T
                ax.plot(xy[:, 0], xy[:, 1], "o-", ms=3, lw=2, color=f"C{c}", label=label if i == 0 else None)
        path_xy = 1e3 * X[_one_cycle(run)] @ P.T
        ax.plot(path_xy[:, 0], path_xy[:, 1], "k:", lw=1.5, label="desired path (one cycle)")
        ax.set(xlabel=xlabel, ylabel=ylabel, title=f"{title}, {name}")
        if down:
            ax.invert_yaxis()
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    legend_right(panels[0, -1])
    return save_figure(fig, path)


def rms_norm(metrics: dict) -> float:
    """RMS of the task-space error vector (the axes' RMS errors combined), mm.

    Parameters
    ----------
    metrics : dict
        :meth:`Run.metrics` of one run.
    """
    return float(np.sqrt(sum(v**2 for v in metrics["measured"]["rms_mm"].values())))


def _finding(metrics: dict) -> str:
    """One sentence computed from the numbers: PD against DM, and the best observer."""
    norms = {label: rms_norm(m) for label, m in metrics.items()}
    best = min(norms, key=norms.get)
    return (f"RMS error (vector over the axes): PD + HGO {norms['PD + HGO']:.2f} mm, DM + HGO "
            f"{norms['DM + HGO']:.2f} mm ({100 * (1 - norms['DM + HGO'] / norms['PD + HGO']):.0f} % less); "
            f"the most precise run is {best} ({norms[best]:.2f} mm).\n")


CAPTIONS = {
    "errors": "task-space tracking errors of the four runs (from the measured joints)",
    "torques": "one-cycle torque applied to each joint, with the torque limit",
    "sketch": "the robot at its two stop points and the desired path",
}


def _section(case: Case, out: Path) -> tuple[list[str], list[list], dict, list[Path]]:
    """Simulate one robot; its Markdown section, CSV rows, JSON entry and figures."""
    scs, gains, runs = simulate_case(case)
    metrics = {label: run.metrics() for label, run in runs.items()}
    first, sc = runs["DM + HGO"], scs["DM + HGO"]
    robot = sc.robot.robot()
    header, rows, csv_rows = table(metrics, tuple(robot.axes), robot.n_joints)
    stem = f"robots_{case.kind}"
    figs = error_figure(runs, tuple(robot.axes), out / f"{stem}_errors", f"{case.name}: tracking errors")
    figs += torque_figure(runs, sc.plant.tau_max, out / f"{stem}_torques", f"{case.name}: one-cycle torque")
    figs += sketch_figure(first, robot, out / f"{stem}_sketch", case.name)
    captions = {p.stem: f"{case.title}: {CAPTIONS[p.stem.rsplit('_', 1)[1]]}" for p in figs}
    need = reference_needs(sc)
    doc = [f"## {case.title}\n", _setup_text(case, sc, first, need), _gain_text(case, scs, gains),
           markdown_table(header, rows), _finding(metrics), figure_links(figs, captions)]
    entry = {"title": case.title, "trajectory": sc.to_dict()["trajectory"], "tau_max_Nm": sc.plant.tau_max,
             "limit": case.limit_reason, "inertia_ratio": inertia_ratio(robot),
             "joint_inertia_kgm2": joint_inertia(robot), "reference_needs": need,
             "peak_g_analytic": first.meta["peak_g_analytic"], "peak_g_sampled": first.meta["peak_g_sampled"],
             "controllers": {label: s.to_dict()["controller"] for label, s in scs.items()},
             "observers": {label: s.to_dict()["observer"] for label, s in scs.items()},
             "gains_from_rule": gains, "runs": metrics}
    return doc, [[case.kind, *row] for row in csv_rows], entry, figs


INTRO = (
    "On each robot four runs, as in Table 4 and Table 6: PD + high-gain observer (HGO) against "
    "DM + HGO, and the DM with each observer (HGO, lead-lag LL, α-β-γ ABG). Rigid plant, quantized "
    "encoders, 3 cycles of go, dwell, return, dwell. Errors are X_d − X from the measured joints "
    "through the DGM, in mm (the vertical axis points down); stop-point errors are the worst signed "
    "error in the first 50 ms of the dwells at the first stop point (end of the go) and the second "
    "(end of the return); the time at the torque limit is the share of the periods whose command "
    "exceeded τ_max; the torque roughness is the RMS change of the applied torque from one period to "
    "the next; the velocity-estimation error is |q̇̂ − q̇| in % of the joint's velocity amplitude. "
    "τ_i is the torque applied to joint i.\n",
    "**Gain rule.** Table 3's gains are tuned for Par2's 21:1 gearbox and inertia. For the other "
    "robots every gain that is a torque per error (K_p, K_d, K, d̄) and the adaptation's γ and M_θ "
    "are Par2's joint-side values (21 × printed for the torque gains) multiplied by "
    "k = I_robot / I_Par2, the ratio of the mean diagonals of the joint-space inertia at the "
    "workspace centres, and applied at the joint (`gains_at = \"joint\"`); λ, α and the observers' "
    "Table 5 parameters are kept. The closed loops so keep Par2's bandwidth and damping "
    "(K_p/I and K_d/I unchanged); on Par2 the rule is Table 3 itself (k = 1).\n",
)


def reproduce(out: Path, progress=None) -> list[Path]:
    """Run the comparison on every robot; write ``robots.md``, ``.csv``, ``_metrics.json`` and figures.

    Parameters
    ----------
    out : Path
        A (staging) folder to write into.
    progress : callable, optional
        Called as ``progress(description)`` before each robot's runs.

    Returns
    -------
    list of Path
        The files written.
    """
    doc = ["# Robots — PD versus Dual Mode and the three observers on the five-bar, the Delta and Par2\n",
           *INTRO]
    csv_rows, entries, figs = [], {}, []
    for case in CASES:
        if progress:
            progress(f"Robots: {case.kind}, four runs")
        section, rows, entries[case.kind], case_figs = _section(case, out)
        doc += section
        csv_rows += rows
        figs += case_figs
    if progress:
        progress("Robots: MuJoCo as the plant")
    mujoco_doc, mujoco_entries = mujoco_section()
    doc += mujoco_doc
    (out / "robots.md").write_text("\n".join(doc), encoding="utf-8")
    header = ["robot", "metric", "axis_or_joint", "run", "value_1", "value_2"]
    written = [out / "robots.md", write_csv(out / "robots.csv", header, csv_rows),
               write_json(out / "robots_metrics.json", {"experiment": "robots", "rule": INTRO[1],
                                                        "robots": entries, "mujoco": mujoco_entries})]
    return written + figs


MUJOCO_RUN = "DM + HGO"
"""The run each robot repeats with MuJoCo as its plant."""


def mujoco_comparison(case: Case) -> dict:
    """The ``MUJOCO_RUN`` of ``case`` on pkmctl's rigid plant and on MuJoCo's model of the robot.

    Parameters
    ----------
    case : Case
        The robot's comparison.

    Returns
    -------
    dict
        ``rms_mm`` of each plant (measured task-space error per axis, mm), the largest difference of
        the true platform positions (µm) and of the true joint angles (µrad), each plant's peak
        torque (N·m).
    """
    from pkmctl.simulation import simulate

    scenario = scenarios(case)[0][MUJOCO_RUN]
    ours, theirs = simulate(scenario), simulate(scenario.set("plant.model", "mujoco"))
    m_ours, m_theirs = ours.metrics(), theirs.metrics()
    return {"rms_mm": {"pkmctl": m_ours["measured"]["rms_mm"], "mujoco": m_theirs["measured"]["rms_mm"]},
            "max_dX_um": float(1e6 * np.max(np.abs(ours["X_true"] - theirs["X_true"]))),
            "max_dq_urad": float(1e6 * np.max(np.abs(ours["q"] - theirs["q"]))),
            "peak_torque_Nm": {"pkmctl": float(np.max(np.abs(ours["tau"]))),
                               "mujoco": float(np.max(np.abs(theirs["tau"])))}}


def mujoco_section() -> tuple[list[str], dict]:
    """The report's "MuJoCo as the plant" section: every robot's ``MUJOCO_RUN`` on both plants."""
    from pkmctl.plant.mujoco import MujocoMissingError

    doc = ["## MuJoCo as the plant\n",
           f"Each robot's {MUJOCO_RUN} run again with `plant.model = \"mujoco\"`: MuJoCo integrates its own "
           "model of the robot (generated MJCF, loops closed by `connect` equalities) at the control rate, "
           "behind the same encoders, zero-order hold and saturation. It checks the plant, and every "
           "controller and observer with it, against an independent physics engine.\n"]
    try:
        entries = {case.kind: mujoco_comparison(case) for case in CASES}
    except MujocoMissingError as err:
        return doc + [f"Not run: {err}\n"], {}
    rows = []
    for case in CASES:
        e = entries[case.kind]
        axes = list(e["rms_mm"]["pkmctl"])
        rows.append([case.name, " / ".join(f"{e['rms_mm']['pkmctl'][a]:.3f}" for a in axes),
                     " / ".join(f"{e['rms_mm']['mujoco'][a]:.3f}" for a in axes),
                     f"{e['max_dX_um']:.2f}", f"{e['max_dq_urad']:.2f}",
                     f"{e['peak_torque_Nm']['pkmctl']:.1f} / {e['peak_torque_Nm']['mujoco']:.1f}"])
    doc.append(markdown_table(["robot", "RMS error, pkmctl plant [mm]", "RMS error, MuJoCo [mm]",
                               "max |ΔX_true| [µm]", "max |Δq| [µrad]", "peak |τ| pkmctl / MuJoCo [N·m]"],
                              rows))
    doc.append("\nRMS errors are per axis (x / z for Par2, x / y for the five-bar, x / y / z for the Delta). "
               "The two plants agree to micrometres over the whole run: the encoders' quantization hides "
               "most of the difference from the controller.\n")
    return doc, entries
