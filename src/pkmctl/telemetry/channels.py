"""Which MCAP channel carries which signal of a log, in which message: the one map, both ways.

A log is named arrays with one row per sample (a :class:`~pkmctl.run.Run`'s signals, or the
simulated robot's own log) and its metadata. Every array goes into exactly one channel, one message
per sample, in ROS 2 CDR with a ``ros2msg`` schema (the encoding Foxglove and PlotJuggler both plot,
from a file and live):

* joints, ``sensor_msgs/msg/JointState`` named ``q1 … qn``: ``/joints/measured`` (position ``q_m``,
  velocity ``qdot_hat``, the observer's estimate, effort ``tau``, the applied torque),
  ``/joints/true`` (``q``, ``qdot``), ``/joints/reference`` (``q_d``, ``qdot_d``),
  ``/joints/command`` (effort ``tau_cmd``), ``/joints/motor`` (``theta_m``, ``theta_m_dot``); the
  simulated robot's log: ``/robot/joints`` (``q``, ``qdot``, ``tau``);
* everything else in messages of named fields after a ``std_msgs/Header``: the task space
  (``/task/reference``, ``/task/measured``, ``/task/error_measured``, … fields ``x``, ``z``), the
  components' states (``/observer/state``, ``/controller/state`` with the Dual Mode's
  ``theta_hat1 …``, ``/plant/state``), ``/supervisor/state``, ``/timing`` (lateness, compute,
  I/O, s), the accelerometer and piezo amplifiers (``/vibration/…``), the sample time ``/run/time``
  (``t`` in s, exact), and any other signal under ``/signals/NAME``;
* the supervisor's changes of state and its trip, and the robot's events, as
  ``foxglove_msgs/msg/Log`` messages (Foxglove's Log panel) on ``/supervisor/log`` and
  ``/robot/events``.

Each message's stamp and log time is the sample's time from the start of the run (ns). The map is
written into the file (:func:`manifest`): reading follows it back to the same arrays, bit for bit.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from pkmctl.telemetry import cdr

__all__ = ["ChannelPlan", "plan", "manifest", "decode", "log_times", "log_messages", "KINDS"]

KINDS = ("run", "robot")
"""A Run (simulation, robot experiment or session) and a simulated robot's own log."""

JOINT_STATES = {
    "run": (
        ("/joints/measured", ("q_m", "qdot_hat", "tau")),
        ("/joints/true", ("q", "qdot", None)),
        ("/joints/reference", ("q_d", "qdot_d", None)),
        ("/joints/command", (None, None, "tau_cmd")),
        ("/joints/motor", ("theta_m", "theta_m_dot", None)),
    ),
    "robot": (("/robot/joints", ("q", "qdot", "tau")),),
}
"""JointState channels: the signals in ``position``, ``velocity``, ``effort``."""

VECTORS = {
    "X_d": "/task/reference",
    "Xdot_d": "/task/reference_velocity",
    "Xddot_d": "/task/reference_acceleration",
    "X_measured": "/task/measured",
    "X_true": "/task/true",
    "e_X_measured": "/task/error_measured",
    "e_X_true": "/task/error_true",
    "qddot_d": "/joints/reference_acceleration",
    "controller_state": "/controller/state",
    "observer_state": "/observer/state",
    "x": "/plant/state",
    "eta": "/plant/modes",
    "y_aux": "/vibration/accelerometer",
    "u_aux": "/vibration/piezo_command",
    "piezo_voltage": "/vibration/piezo_voltage",
    "vibration_state": "/vibration/state",
}
"""Signals with a channel of their own (one field per column)."""

GROUPS = {
    "run": {
        "/run/time": (("t", "t"),),
        "/supervisor/state": (("supervisor_mode", "mode"),),
        "/timing": (
            ("timing_lateness_s", "lateness_s"),
            ("timing_compute_s", "compute_s"),
            ("timing_io_s", "io_s"),
            ("lateness", "lateness_s"),
            ("compute", "compute_s"),
            ("io", "io_s"),
            ("missed", "missed"),
            ("overrun", "overrun"),
        ),
    },
    "robot": {"/robot/drives": (("counter", "counter"), ("enabled", "enabled"), ("braking", "braking"))},
}
"""Channels of one-column signals, by kind of log: (signal, field)."""

MODE_TEXT = {
    0: "running",
    1: "stopping (category 1: controlled stop)",
    2: "stopped, torque off",
    3: "torque off (category 0), the drives braking",
}


def _camel(text: str) -> str:
    return "".join(w[:1].upper() + w[1:] for w in re.split(r"[^A-Za-z0-9]+", text) if w) or "Value"


@dataclass(frozen=True)
class ChannelPlan:
    """One channel: its topic, message layout, and which signal fills which field.

    Parameters
    ----------
    topic : str
        The channel's topic.
    layout : cdr.Layout
        Its messages.
    parts : tuple of (str, tuple of str)
        Each signal and its fields: one field of ``n`` values (a JointState sequence) or one field
        per column.
    units : str
        Each part's unit, for the channel's metadata.
    """

    topic: str
    layout: cdr.Layout
    parts: tuple
    units: str

    def fill(self, signals: dict, stamps: np.ndarray):
        """The writer's ``fill(out, i0, i1)`` for this channel's messages of rows ``i0:i1``.

        Parameters
        ----------
        signals : dict of str to ndarray
            The log's arrays, one row per sample (the ones named in :attr:`parts` are read).
        stamps : ndarray of int64
            Each sample's stamp, ns (:func:`log_times`).
        """

        def fill(out, i0, i1):
            msg = out.view(self.layout.dtype)[:, 0]
            values = {}
            for name, fields in self.parts:
                value = signals[name][i0:i1]
                if len(fields) == 1 and value.ndim == 2 and self.layout.dtype[fields[0]].shape:
                    values[fields[0]] = value
                elif value.ndim == 1:
                    values[fields[0]] = value
                else:
                    values.update({f: value[:, j] for j, f in enumerate(fields)})
            self.layout.fill(msg, stamps[i0:i1], values)

        return fill


def log_times(signals: dict, meta: dict, kind: str) -> np.ndarray:
    """Each sample's log time, ns from the start of the run: ``t`` of a Run, the sync counter times
    the period of a robot's log.

    Parameters
    ----------
    signals : dict of str to ndarray
        The log's arrays.
    meta : dict
        Its metadata (``period_s`` of a robot's log).
    kind : str
        ``run`` or ``robot``.
    """
    if kind == "robot":
        period = round(float(meta.get("period_s", 0.0)) * 1e9)
        counter = np.asarray(signals["counter"], dtype=np.int64)
        return (counter - min(int(counter.min()), 0) if counter.size else counter) * period
    t = np.asarray(signals["t"], dtype=float)
    ns = np.round(t * 1e9).astype(np.int64)
    return ns - min(int(ns[0]), 0) if ns.size else ns


def _unit_map(signals: dict, meta: dict) -> tuple[dict, dict, tuple]:
    """Components and units of each 2-D signal, one-column units, and the joints (the one naming rule,
    :mod:`pkmctl.columns`)."""
    from pkmctl.columns import channels, joint_names

    comps, units = {}, {}
    for ch in channels(signals, meta if isinstance(meta, dict) else {}):
        comps.setdefault(ch.signal, []).append(ch.component)
        units.setdefault(ch.signal, []).append(ch.unit)
    return comps, units, joint_names(signals)


def plan(signals: dict, meta: dict, kind: str) -> list[ChannelPlan]:
    """The channels of a log, in topic order of the module docstring.

    Parameters
    ----------
    signals : dict of str to ndarray
        Arrays of one row per sample (1-D or 2-D), numeric.
    meta : dict
        The log's metadata (the state names, the axes).
    kind : str
        ``run`` or ``robot``.
    """
    comps, units, joints = _unit_map(signals, meta)
    f8 = np.dtype("<f8")
    plans, taken = [], set()
    for topic, names in JOINT_STATES[kind]:
        present = [
            s if s in signals and _joint_columns(signals[s], joints) and signals[s].dtype == f8 else None
            for s in names
        ]
        if not any(present):
            continue
        layout = cdr.joint_state(list(joints), tuple(s is not None for s in present))
        parts = tuple(
            (s, (f,)) for s, f in zip(present, ("position", "velocity", "effort"), strict=True) if s
        )
        plans.append(ChannelPlan(topic, layout, parts, _units(parts, units)))
        taken.update(s for s in present if s)
    for topic, members in GROUPS[kind].items():
        parts = tuple(
            (s, (f,)) for s, f in members if s in signals and s not in taken and signals[s].ndim == 1
        )
        if parts:
            fields = [(f[0], signals[s].dtype) for s, f in parts]
            plans.append(
                ChannelPlan(
                    topic, cdr.record(_schema_name(topic, fields), fields), parts, _units(parts, units)
                )
            )
            taken.update(s for s, _ in parts)
    for name in signals:
        value = signals[name]
        if name in taken or (value.ndim == 2 and value.shape[1] == 0):
            continue
        topic = VECTORS.get(name, f"/signals/{cdr.field_name(name, 's')}")
        fields = _fields(name, value, comps)
        parts = ((name, tuple(f for f, _ in fields)),)
        plans.append(
            ChannelPlan(
                topic,
                cdr.record(_schema_name(topic, fields, name, meta), fields),
                parts,
                _units(parts, units),
            )
        )
    return plans


def _joint_columns(value: np.ndarray, joints: tuple) -> bool:
    return value.ndim == 2 and value.shape[1] == len(joints) > 0


def _fields(name: str, value: np.ndarray, comps: dict) -> list[tuple[str, np.dtype]]:
    """One field per column, named by the column's component (unique, valid ROS 2 names)."""
    if value.ndim == 1:
        return [("value", value.dtype)]
    out, seen = [], set()
    for j, comp in enumerate(comps.get(name) or [str(j) for j in range(value.shape[1])]):
        field = cdr.field_name(str(comp), "c")
        while field in seen or field in ("sec", "nanosec"):
            field = f"{field}_{j}"
        seen.add(field)
        out.append((field, value.dtype))
    return out


def _schema_name(topic: str, fields: list, signal: str | None = None, meta: dict | None = None) -> str:
    """``pkmctl/msg/Type``: ``TaskXZ`` for task vectors, ``JointsN``, a component's ``…StateK``,
    else the topic's name and field count (PlotJuggler keeps one parser per schema name)."""
    names = [f for f, _ in fields]
    if topic.startswith("/task/"):
        return "pkmctl/msg/Task" + "".join(n.upper() for n in names)
    if signal == "qddot_d":
        return f"pkmctl/msg/Joints{len(names)}"
    component = {
        "controller_state": "controller",
        "observer_state": "observer",
        "x": "plant",
        "vibration_state": "vibration",
    }.get(signal or "")
    if component and isinstance((meta or {}).get(component), str):
        return f"pkmctl/msg/{_camel(meta[component])}State{len(names)}"
    return f"pkmctl/msg/{_camel(topic)}{len(names)}"


def _units(parts: tuple, units: dict) -> str:
    out = []
    for name, _ in parts:
        u = units.get(name, [""])
        out.append(f"{name} [{u[0] if len(set(u)) == 1 else ', '.join(u)}]" if any(u) else name)
    return "; ".join(out)


def manifest(plans: list[ChannelPlan], signals: dict) -> list[dict]:
    """Where each array went: name, dtype, shape, topic (None for an array of no column), fields.

    Parameters
    ----------
    plans : list of ChannelPlan
        The log's channels (:func:`plan`).
    signals : dict of str to ndarray
        The log's arrays, every one listed.
    """
    where = {name: (p.topic, list(fields)) for p in plans for name, fields in p.parts}
    return [
        {
            "name": name,
            "dtype": value.dtype.str,
            "shape": list(value.shape),
            "topic": where.get(name, (None, []))[0],
            "fields": where.get(name, (None, []))[1],
        }
        for name, value in signals.items()
    ]


def decode(entries: list[dict], messages: dict, n: int) -> dict[str, np.ndarray]:
    """The arrays back from the decoded messages of each topic.

    Parameters
    ----------
    entries : list of dict
        :func:`manifest`.
    messages : dict of str to ndarray
        Each topic's messages as a structured array (:meth:`cdr.Layout.decode`).
    n : int
        Samples.

    Raises
    ------
    ValueError
        If an entry does not match its messages (names a field or a shape).
    """
    out = {}
    for e in entries:
        dtype, shape = np.dtype(e["dtype"]), tuple(int(s) for s in e["shape"])
        if e["topic"] is None:
            out[e["name"]] = np.empty(shape, dtype=dtype)
            continue
        msg = messages[e["topic"]]
        cols = [msg[f] for f in e["fields"]]
        value = cols[0] if len(cols) == 1 else np.stack(cols, axis=1)
        out[e["name"]] = np.ascontiguousarray(value, dtype=dtype).reshape(shape)
    return out


def log_messages(signals: dict, meta: dict, kind: str, times: np.ndarray) -> list[tuple[str, int, bytes]]:
    """The ``foxglove_msgs/msg/Log`` messages: (topic, log time ns, CDR bytes).

    A Run's supervisor: each change of ``supervisor_mode`` and the trip latched (its words, joint,
    value and limit; in simulation's monitor mode, the trip it would have made); a robot's log: its
    events (enable, faults, brakes, link down).

    Parameters
    ----------
    signals : dict of str to ndarray
        The log's arrays (``supervisor_mode`` of a Run's).
    meta : dict
        Its metadata (the trip and ``safety`` of a Run's; ``statistics`` events and ``period_s`` of a
        robot's).
    kind : str
        ``run`` or ``robot``.
    times : ndarray of int64
        Each sample's log time, ns (:func:`log_times`).
    """
    out = []
    if kind == "robot":
        stats = meta.get("statistics") if isinstance(meta.get("statistics"), dict) else {}
        period = round(float(meta.get("period_s", 0.0)) * 1e9)
        for ev in stats.get("events") or []:
            if isinstance(ev, dict) and isinstance(ev.get("period"), int):
                text = ", ".join(f"{k} {v}" for k, v in ev.items() if k not in ("period", "event"))
                msg = f"{ev.get('event')}" + (f" ({text})" if text else "") + f" at sync {ev['period']}"
                out.append(
                    (
                        "/robot/events",
                        ev["period"] * period,
                        cdr.log_message(ev["period"] * period, "info", msg, "robot"),
                    )
                )
        return out
    mode = signals.get("supervisor_mode")
    if mode is not None and mode.ndim == 1 and mode.size:
        change = np.flatnonzero(np.diff(mode) != 0) + 1
        for k in change.tolist():
            level = "error" if mode[k] >= 3 else "warning" if mode[k] > 0 else "info"
            text = f"supervisor: {MODE_TEXT.get(int(mode[k]), f'mode {mode[k]:g}')}"
            out.append(
                ("/supervisor/log", int(times[k]), cdr.log_message(int(times[k]), level, text, "supervisor"))
            )
    trip = _trip(meta)
    if trip is not None and times.size:
        t = int(round(float(trip.get("t", 0.0)) * 1e9)) if kind == "run" and "phases" not in meta else None
        if t is None:
            moved = np.flatnonzero(mode != 0) if mode is not None and mode.ndim == 1 else np.empty(0, int)
            t = int(times[moved[0]]) if moved.size else int(times[-1])
        t = min(max(t, int(times[0])), int(times[-1]))
        monitored = isinstance(meta.get("safety"), dict) and meta["safety"].get("mode") == "monitor"
        out.append(
            (
                "/supervisor/log",
                t,
                cdr.log_message(
                    t, "warning" if monitored else "error", _trip_text(trip, monitored), "supervisor"
                ),
            )
        )
    return out


def _trip(meta: dict) -> dict | None:
    safety = meta.get("safety")
    trip = safety.get("trip") if isinstance(safety, dict) else meta.get("trip")
    return trip if isinstance(trip, dict) else None


def _trip_text(trip: dict, monitored: bool) -> str:
    joint = f", joint {trip['joint']}" if trip.get("joint") else ""
    what = f"{trip.get('text', trip.get('reason', 'trip'))}{joint}"
    value, limit = trip.get("value"), trip.get("limit")
    if isinstance(value, int | float) and isinstance(limit, int | float):
        what += f" (value {value:.4g}, limit {limit:.4g})"
    head = "would have tripped (monitor mode)" if monitored else "trip"
    text = f"{head}: {what} at period {trip.get('period')}"
    off = trip.get("torque_off")
    if isinstance(off, dict):
        text += f"; torque off at period {off.get('period')}: {off.get('text', off.get('reason'))}"
    return text
