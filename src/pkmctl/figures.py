"""Figures of runs, in the paper's style: task-space tracking, errors, torques (Figures 9, 11–21).

Every axis is labelled with its unit (mm, s, N·m, rad/s) and every figure has a legend, placed
outside the axes where the curves fill them, so that it hides no curve and no limit line. Joint i
is the actuated joint i (the paper's "Motor i"), measured by the encoder of motor i through the
21:1 gear; ``τ_i`` is the torque applied to that joint. Figures are written as PNG (and SVG on
request) with names that say what they show.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pkmctl.plotting import save_figure, subplots

__all__ = [
    "JOINT_NOTE", "TORQUE_NOTE", "error_figure", "legend_below", "legend_right", "path_figure",
    "torque_figure", "tracking_figure", "trajectory_figure", "velocity_error_figure",
    "velocity_tracking_figure"
]

_STYLES = ("--", "-", ":", "-.", (0, (5, 1, 1, 1)))
JOINT_NOTE = "joint i: actuated joint i, measured by the encoder of motor i through the 21:1 gear"
TORQUE_NOTE = "τ_i: torque applied to joint i, at the arm side of the 21:1 gearbox"


def _one_cycle(run, cycle: int = 0) -> np.ndarray:
    """Mask of the samples of cycle number ``cycle``."""
    t, period = run["t"], run.meta["cycle_time"]
    return (t >= cycle * period) & (t < (cycle + 1) * period)


def legend_right(ax, fontsize: int = 8) -> None:
    """A legend outside ``ax``, to its right: it covers no curve.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
        The axes whose labelled artists the legend lists.
    fontsize : int
        Font size of the entries, points.
    """
    ax.legend(fontsize=fontsize, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)


def legend_below(ax, ncol: int, fontsize: int = 8) -> None:
    """A legend outside ``ax``, below its x label, in ``ncol`` columns: it covers no curve.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
        The axes whose labelled artists the legend lists.
    ncol : int
        Columns of entries.
    fontsize : int
        Font size of the entries, points.
    """
    ax.legend(fontsize=fontsize, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=ncol,
              borderaxespad=0.0)


def trajectory_figure(run, robot, path: Path) -> list[Path]:
    """Figure 9: the robot in its two stop poses and the desired x–z path, mm.

    Parameters
    ----------
    run : Run
        A Par2 run (``X_d``, ``q_d``, ``meta["cycle_time"]``).
    robot : Robot
        The Par2 robot (its geometry: ``x_p``, ``l``, ``d_tp``, ``z0``, m).
    path : Path
        Output path without suffix (:func:`pkmctl.plotting.save_figure` adds ``.png``).
    """
    fig, (ax1, ax2) = subplots(1, 2, figsize=(11, 4.5))
    X = run["X_d"] * 1e3
    geo = robot.geometry
    for k, label in ((0, "first stop point"), (int(np.argmax(X[:, 0])), "second stop point")):
        q = run["q_d"][k]
        pivots = np.array([[-geo.x_p, 0.0], [geo.x_p, 0.0]])
        elbows = pivots + geo.l * np.c_[np.cos(q), np.sin(q)]
        plate = run["X_d"][k]
        ends = plate + np.array([[-geo.d_tp / 2, 0.0], [geo.d_tp / 2, 0.0]])
        for i in range(2):
            ax1.plot(*(1e3 * np.array([pivots[i], elbows[i], ends[i]]).T), "o-", lw=2,
                     color="C0" if k == 0 else "C1", label=label if i == 0 else None)
        ax1.plot(*(1e3 * ends.T), "-", lw=4, color="C0" if k == 0 else "C1")
    ax1.plot(X[:, 0], X[:, 1], "k:", label="desired path")
    ax1.set(xlabel="x [mm]", ylabel="z [mm] (down)", title="Par2 at the two stop points")
    ax1.invert_yaxis()
    ax1.set_aspect("equal")
    ax1.legend(loc="upper center", fontsize=8)
    mask = _one_cycle(run)
    ax2.plot(run["t"][mask], X[mask, 0], label="x_d")
    ax2.plot(run["t"][mask], X[mask, 1] - 1e3 * geo.z0, label="z_d − z0")
    ax2.set(xlabel="t [s]", ylabel="position [mm]", title="Desired task-space trajectory (one cycle)")
    ax2.legend(loc="center right", fontsize=8)
    ax2.grid(alpha=0.3)
    return save_figure(fig, path)


def _cycle_panels(runs: dict, path: Path, signal: str, reference: str | None, scale: float,
                  ylabel: str, title: str, prefix: str = "", note: str = "") -> list[Path]:
    """One cycle of ``signal`` (× ``scale``) for every run, one panel per column, reference grey.

    ``ylabel`` and ``title`` are formatted with ``i`` (joint number) and ``axis`` (x or z); the one
    legend is outside the right panel; ``note`` (what the signal is) goes below the panels.
    """
    fig, axes = subplots(1, 2, figsize=(12, 4))
    first = next(iter(runs.values()))
    mask = _one_cycle(first)
    t = first["t"][mask]
    for i, ax in enumerate(axes):
        if reference:
            ax.plot(t, scale * first[reference][mask, i], "k-", lw=2.5, alpha=0.35, label="desired")
        for (label, run), ls in zip(runs.items(), _STYLES, strict=False):
            ax.plot(t, scale * run[signal][mask, i], linestyle=ls, label=f"{prefix}{label}")
        ax.set(xlabel="t [s]", ylabel=ylabel.format(i=i + 1, axis="xz"[i]),
               title=title.format(i=i + 1, axis="xz"[i]))
        ax.grid(alpha=0.3)
    legend_right(axes[-1])
    if note:
        fig.supxlabel(note, fontsize=9)
    return save_figure(fig, path)


def tracking_figure(runs: dict, path: Path, title: str) -> list[Path]:
    """Figures 11/15: one-cycle task-space tracking (desired and measured) for several runs, mm.

    Parameters
    ----------
    runs : dict of str to Run
        Legend label → run, drawn in order; the first run's time base, cycle and reference are used.
    path : Path
        Output path without suffix (:func:`pkmctl.plotting.save_figure` adds ``.png``).
    title : str
        Title (of each panel).
    """
    return _cycle_panels(runs, path, "X_measured", "X_d", 1e3, "{axis} [mm] (measured: DGM of encoders)",
                         f"{title}: {{axis}} axis")


def error_figure(runs: dict, path: Path, title: str) -> list[Path]:
    """Figures 12/16: task-space tracking errors over the whole run, from the measured joints, mm.

    Parameters
    ----------
    runs : dict of str to Run
        Legend label → run, drawn in order; the first run's time base, cycle and reference are used.
    path : Path
        Output path without suffix (:func:`pkmctl.plotting.save_figure` adds ``.png``).
    title : str
        Title (of each panel).
    """
    fig, axes = subplots(2, 1, figsize=(11, 6), sharex=True)
    first = next(iter(runs.values()))
    for i, ax in enumerate(axes):
        for (label, run), ls in zip(runs.items(), _STYLES, strict=False):
            ax.plot(run["t"], 1e3 * run["e_X_measured"][:, i], linestyle=ls, label=label)
        for k, (a, b) in enumerate(first.stop_windows):
            ax.axvspan(a, b, color="0.85", lw=0, label="stop-point windows" if k == 0 else None)
        ax.set(ylabel=f"e_{'xz'[i]} = {'xz'[i]}_d − {'xz'[i]} [mm]")
        ax.grid(alpha=0.3)
    legend_right(axes[0])
    axes[0].set_title(f"{title} (from the measured joints)")
    axes[1].set_xlabel("t [s]")
    return save_figure(fig, path)


def torque_figure(runs: dict, path: Path, title: str) -> list[Path]:
    """Figures 13/20–21: one-cycle torque applied to each joint (arm side of the gearbox), N·m.

    Parameters
    ----------
    runs : dict of str to Run
        Legend label → run, drawn in order; the first run's time base, cycle and reference are used.
    path : Path
        Output path without suffix (:func:`pkmctl.plotting.save_figure` adds ``.png``).
    title : str
        Title (of each panel).
    """
    return _cycle_panels(runs, path, "tau", None, 1.0, "τ_{i} [N·m]", f"{title}: joint {{i}}",
                         note=TORQUE_NOTE)


def path_figure(runs: dict, path: Path, title: str) -> list[Path]:
    """Figure 14: one-cycle path in the x–z plane (desired and measured), mm.

    Parameters
    ----------
    runs : dict of str to Run
        Legend label → run, drawn in order; the first run's time base, cycle and reference are used.
    path : Path
        Output path without suffix (:func:`pkmctl.plotting.save_figure` adds ``.png``).
    title : str
        Title (of each panel).
    """
    fig, ax = subplots(figsize=(10, 4))
    first = next(iter(runs.values()))
    mask = _one_cycle(first)
    ax.plot(1e3 * first["X_d"][mask, 0], 1e3 * first["X_d"][mask, 1], "k-", lw=2.5, alpha=0.35,
            label="desired")
    for (label, run), ls in zip(runs.items(), _STYLES, strict=False):
        ax.plot(1e3 * run["X_measured"][mask, 0], 1e3 * run["X_measured"][mask, 1], linestyle=ls,
                label=label)
    ax.set(xlabel="x [mm]", ylabel="z [mm] (down)", title=title)
    ax.invert_yaxis()
    ax.grid(alpha=0.3)
    legend_right(ax)
    return save_figure(fig, path)


def velocity_tracking_figure(runs: dict, path: Path, title: str) -> list[Path]:
    """Figure 17: one-cycle joint velocity — desired, true and each observer's estimate, rad/s.

    Top row: the velocities; bottom row: the velocity tracking error ``q̇_d − q̇`` of the true
    velocity (solid) and ``q̇_d − q̇̂`` of the estimate the controller uses (dotted), one colour per
    observer.

    Parameters
    ----------
    runs : dict of str to Run
        Legend label → run, drawn in order; the first run's time base, cycle and reference are used.
    path : Path
        Output path without suffix (:func:`pkmctl.plotting.save_figure` adds ``.png``).
    title : str
        Title (of each panel).
    """
    fig, axes = subplots(2, 2, figsize=(12, 6.5), sharex=True)
    first = next(iter(runs.values()))
    mask = _one_cycle(first)
    t = first["t"][mask]
    for i in range(2):
        top, bottom = axes[0, i], axes[1, i]
        top.plot(t, first["qdot_d"][mask, i], "k-", lw=3, alpha=0.3, label="desired q̇_d")
        for k, (label, run) in enumerate(runs.items()):
            true, est = run["qdot"][mask, i], run["qdot_hat"][mask, i]
            top.plot(t, true, "-", color=f"C{k}", lw=1.2, label=f"{label}: true q̇")
            top.plot(t, est, ":", color=f"C{k}", lw=1.6, label=f"{label}: estimate q̇̂")
            bottom.plot(t, run["qdot_d"][mask, i] - true, "-", color=f"C{k}", lw=1.2)
            bottom.plot(t, run["qdot_d"][mask, i] - est, ":", color=f"C{k}", lw=1.6)
        top.set(ylabel=f"q̇_{i + 1} [rad/s]", title=f"{title}: joint {i + 1}")
        bottom.set(xlabel="t [s]", ylabel=f"q̇_d,{i + 1} − q̇_{i + 1} or − q̇̂_{i + 1} [rad/s]",
                   title=f"velocity tracking error, joint {i + 1}")
        for ax in (top, bottom):
            ax.grid(alpha=0.3)
    legend_right(axes[0, 1])
    fig.supxlabel(JOINT_NOTE + "; solid: true velocity, dotted: the observer's estimate", fontsize=9)
    return save_figure(fig, path)


def velocity_error_figure(runs: dict, joint: int, path: Path, title: str, limit: float = 5.0) -> list[Path]:
    """Figures 18–19: one-cycle velocity-estimation error of one joint, % of amplitude and rad/s.

    Parameters
    ----------
    runs : dict of str to Run
        Legend label → run, drawn in order; the first run's time base, cycle and reference are used.
    joint : int
        Joint index, from 0 (drawn as joint ``joint + 1``).
    path : Path
        Output path without suffix (:func:`pkmctl.plotting.save_figure` adds ``.png``).
    title : str
        Title (of each panel).
    limit : float
        The acceptance band drawn at ``±limit``, % of the first run's velocity amplitude (rad/s).
    """
    fig, ax = subplots(figsize=(10, 4.6))
    first = next(iter(runs.values()))
    mask = _one_cycle(first)
    amp = np.abs(first["qdot"][:, joint]).max()
    for (label, run), ls in zip(runs.items(), _STYLES, strict=False):
        err = run["qdot_hat"][mask, joint] - run["qdot"][mask, joint]
        ax.plot(run["t"][mask], 100 * err / amp, linestyle=ls, label=label)
    for sign in (-1, 1):
        ax.axhline(sign * limit, color="r", ls="--", lw=1,
                   label=f"±{limit:g} % (paper's limit)" if sign > 0 else None)
    ax.set(xlabel="t [s]", ylabel="q̇̂ − q̇ [% of velocity amplitude]",
           title=f"{title}: joint {joint + 1} (motor {joint + 1} encoder), amplitude {amp:.2f} rad/s")
    sec = ax.secondary_yaxis("right", functions=(lambda p: p * amp / 100, lambda v: 100 * v / amp))
    sec.set_ylabel("q̇̂ − q̇ [rad/s]")
    ax.grid(alpha=0.3)
    legend_below(ax, ncol=len(runs) + 1)
    return save_figure(fig, path)
