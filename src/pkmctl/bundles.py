"""The compiled kernels' arguments, bundled by role: the closed loop (:func:`pkmctl.closed_loop.closed_loop`)
takes one :class:`Loop`, the runtime's period (:func:`pkmctl.runtime.kernel.rt_period`) one :class:`Period`.

Each bundle is a Numba structure (``numba.experimental.structref``), as
:class:`~pkmctl.closed_loop.BoundDeriv` is for the plant's derivative:

- :class:`Role`: a component's compiled step, its parameters and its state, for the observer, the
  controller and the vibration-control stage (``OBSERVER_STEP``, ``CONTROLLER_STEP``,
  ``VIBRATION_STEP`` of :mod:`pkmctl.kernels`);
- :class:`Plant`: the plant's derivative ``ẋ = f(x, τ)``, its sensed vector and its validity check
  (``PLANT_DERIV``, ``PLANT_SENSE``, ``PLANT_CHECK``), its parameters and its initial state;
- :class:`Supervisor`: the supervisor's parameters and state (:mod:`pkmctl.supervisor`);
- :class:`Logs`: what every period logs, on a robot as in a simulation, under the names of a run's logs
  (``q_m``, ``qdot_hat``, ``tau_all``, ``observer_state``, ``controller_state``, ``supervisor_mode``),
  and :class:`LoopLogs`, what only a simulation logs (``x``, ``aux``, ``vibration_state``,
  ``X_measured``);
- :class:`Loop`: those of a simulated run with the nominal robot, the reference and the loop's settings;
- :class:`Period`: those of a runtime phase with the robot link's conversion and working arrays.

The argument lists live here once: in each bundle's fields, and in its constructor
(:func:`new_loop`, :func:`new_period`), whose parameters are the bundle's fields flattened, in order
(:func:`flat`), and whose signature is derived from the bundle's type. A simulated run's compiled steps
come bound once per combination in a :class:`Steps` (:func:`steps_of`): converting a compiled function
to a first-class function value costs about 40 µs per function and call, which a batch of short runs
would pay six times per run. A batch of runs is a
:class:`Loop` whose per-run arrays are stacked along a leading axis (:data:`LOOPS`, :func:`stacked`;
:func:`new_loop` compiles both), and :func:`run_of` is run ``r``'s :class:`Loop` in it.

The constructors are compiled with explicit signatures: a step passed from Python becomes a first-class
function of its role's type, so one compiled loop serves every component, and everything stays in the
on-disk cache (Numba's proxies would compile their constructors again in every process).
"""

from __future__ import annotations

from numba import config, njit, types
from numba.experimental import structref

from pkmctl.compiler import kernel
from pkmctl.kernels import (
    CONTROLLER_STEP,
    OBSERVER_STEP,
    PLANT_CHECK,
    PLANT_DERIV,
    PLANT_SENSE,
    VIBRATION_STEP,
)

__all__ = [
    "LOOP", "LOOPS", "PERIOD", "STEPS", "Logs", "Loop", "LoopLogs", "Period", "Plant", "Role", "Steps",
    "Supervisor", "flat", "new_loop", "new_period", "new_steps", "run_of", "stacked", "steps_of",
]


class _Bundle(types.StructRef):
    """A bundle's Numba type: its fields' literal types widened, so that one type serves every value."""

    def preprocess_fields(self, fields):
        """The fields with literal types widened (Numba's hook).

        Parameters
        ----------
        fields : sequence of (str, numba type)
            The structure's field names and types as Numba gives them.
        """
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


def _define(name: str, fields: list[str], doc: str) -> tuple[type, type]:
    """A bundle's Numba type class and its Python proxy, registered with Numba.

    Parameters
    ----------
    name : str
        The proxy's class name.
    fields : list of str
        The fields, in the constructor's order.
    doc : str
        The proxy's docstring.
    """
    typ = structref.register(type(f"{name}Type", (_Bundle,), {"__doc__": f"Numba type of :class:`{name}`.",
                                                               "__module__": __name__}))  # pickled by name
    if config.DISABLE_JIT:  # the kernels run as plain Python: a bundle is an object with its fields
        plain = {"__doc__": doc, "__module__": __name__, "fields": tuple(fields)}
        return typ, type(name, (_PlainBundle,), plain)
    proxy = type(name, (structref.StructRefProxy,), {"__doc__": doc, "__module__": __name__})
    structref.define_proxy(proxy, typ, fields)
    return typ, proxy


class _PlainBundle:
    """A bundle where Numba is disabled (``NUMBA_DISABLE_JIT=1``): its fields as attributes."""

    fields: tuple[str, ...] = ()

    def __init__(self, *values):
        for name, value in zip(self.fields, values, strict=True):
            setattr(self, name, value)


RoleType, Role = _define("Role", ["step", "params", "state"],
                         "A component's compiled step, its parameters and its state.")
PlantType, Plant = _define("Plant", ["deriv", "sense", "check", "params", "state"],
                           "The plant's compiled derivative, sensed vector and check, its parameters and "
                           "initial state.")
SupervisorType, Supervisor = _define("Supervisor", ["params", "state"],
                                     "The supervisor's parameters and state.")
LogsType, Logs = _define("Logs", ["q_m", "qdot_hat", "tau_all", "observer_state", "controller_state",
                                  "supervisor_mode"], "What every period logs, row by row.")
LoopLogsType, LoopLogs = _define("LoopLogs", ["x", "aux", "vibration_state", "X_measured"],
                                 "What only a simulated period logs, row by row.")
StepsType, Steps = _define("Steps", ["deriv", "sense", "check", "observer", "controller", "vibration"],
                           "A run's compiled steps, bound once (:func:`steps_of`).")
LoopType, Loop = _define("Loop", ["plant", "observer", "controller", "vibration", "supervisor", "logs",
                                  "loop_logs", "robot", "reference", "vhat0", "tau_max", "encoder", "aux",
                                  "Ts", "substeps", "delay", "oracle", "compute_delay"],
                         "A simulated run's components, logs and settings (:func:`new_loop`).")
PeriodType, Period = _define("Period", ["observer", "controller", "supervisor", "logs", "reference", "robot",
                                        "vhat", "joint_per_count", "direction", "offset", "Ts", "qm", "X",
                                        "tau_prev", "tau_cmd", "tau_out", "link", "facts"],
                             "A runtime phase's components, logs, link conversion and working arrays "
                             "(:func:`new_period`).")

_V, _M, _A = types.float64[::1], types.float64[:, ::1], types.float64[:, :]

STEPS = StepsType([("deriv", types.FunctionType(PLANT_DERIV)), ("sense", types.FunctionType(PLANT_SENSE)),
                   ("check", types.FunctionType(PLANT_CHECK)),
                   ("observer", types.FunctionType(OBSERVER_STEP)),
                   ("controller", types.FunctionType(CONTROLLER_STEP)),
                   ("vibration", types.FunctionType(VIBRATION_STEP))])
"""A run's compiled steps (:class:`Steps`)."""


def _role(step) -> types.StructRef:
    return RoleType([("step", types.FunctionType(step)), ("params", _V), ("state", _V)])


def _logs(state_log) -> types.StructRef:
    return LogsType([("q_m", _M), ("qdot_hat", _M), ("tau_all", _M), ("observer_state", state_log),
                     ("controller_state", state_log), ("supervisor_mode", _V)])


LOOP = LoopType([
    ("plant", PlantType([("deriv", types.FunctionType(PLANT_DERIV)),
                         ("sense", types.FunctionType(PLANT_SENSE)),
                         ("check", types.FunctionType(PLANT_CHECK)), ("params", _V), ("state", _V)])),
    ("observer", _role(OBSERVER_STEP)), ("controller", _role(CONTROLLER_STEP)),
    ("vibration", _role(VIBRATION_STEP)), ("supervisor", SupervisorType([("params", _V), ("state", _V)])),
    ("logs", _logs(_M)),
    ("loop_logs", LoopLogsType([("x", _M), ("aux", _M), ("vibration_state", _M), ("X_measured", _M)])),
    ("robot", _V), ("reference", _M), ("vhat0", _V), ("tau_max", _V), ("encoder", _V), ("aux", _V),
    ("Ts", types.float64), ("substeps", types.int64), ("delay", types.int64), ("oracle", types.int64),
    ("compute_delay", types.float64),
])
"""A simulated run (:class:`Loop`): per-run arrays ``(…)``, logs ``(N, …)``."""

PERIOD = PeriodType([
    ("observer", _role(OBSERVER_STEP)), ("controller", _role(CONTROLLER_STEP)),
    ("supervisor", SupervisorType([("params", _V), ("state", _V)])), ("logs", _logs(_A)),
    ("reference", _M), ("robot", _V), ("vhat", _V), ("joint_per_count", _V), ("direction", _V),
    ("offset", types.int64[::1]), ("Ts", types.float64), ("qm", _V), ("X", _V), ("tau_prev", _V),
    ("tau_cmd", _V), ("tau_out", _V), ("link", _V), ("facts", _V),
])
"""A runtime phase (:class:`Period`). Its state logs are the phase's columns of the session's (views)."""


def stacked(typ):
    """``typ`` with every array one dimension more, along a leading batch axis (scalars and steps shared).

    Parameters
    ----------
    typ : numba type
        An array type, a bundle's type, or a scalar or function type (returned as it is).
    """
    if isinstance(typ, types.Array):
        return types.Array(typ.dtype, typ.ndim + 1, "C")
    if isinstance(typ, _Bundle):
        return type(typ)([(name, stacked(t)) for name, t in typ.field_dict.items()])
    return typ


LOOPS = stacked(LOOP)
"""A batch of simulated runs: :data:`LOOP` with each array stacked along a leading axis of runs."""


def flat(typ, functions: bool = True) -> list:
    """The types of a bundle's constructor parameters: its fields in order, a bundle among them by its own.

    Parameters
    ----------
    typ : numba type
        A bundle's type.
    functions : bool
        Include the compiled steps (False: they come bound in one :class:`Steps`).
    """
    out = []
    for t in typ.field_dict.values():
        if isinstance(t, _Bundle):
            out.extend(flat(t, functions))
        elif functions or not isinstance(t, types.FunctionType):
            out.append(t)
    return out


@kernel(STEPS(*flat(STEPS)))
def new_steps(deriv, sense, check, observer, controller, vibration):
    """A :class:`Steps`: a run's compiled steps as first-class functions.

    Parameters
    ----------
    deriv, sense, check : PLANT_DERIV, PLANT_SENSE, PLANT_CHECK
        The plant's compiled derivative, sensed vector and validity check.
    observer, controller, vibration : OBSERVER_STEP, CONTROLLER_STEP, VIBRATION_STEP
        The components' compiled steps.
    """
    return Steps(deriv, sense, check, observer, controller, vibration)


_BOUND: dict[tuple, tuple] = {}


def steps_of(kernels: dict) -> Steps:
    """``kernels``' :class:`Steps`, bound once per combination of compiled steps and kept.

    Converting a compiled function to a first-class function value costs about 40 µs per function and
    call; bound once, a run's bundle costs its arrays only.

    Parameters
    ----------
    kernels : dict
        The steps by :class:`Steps`' field names (:meth:`pkmctl.loop.PreparedRun.kernels`).
    """
    functions = tuple(kernels[name] for name in STEPS.field_dict)
    key = tuple(map(id, functions))
    if key not in _BOUND:
        _BOUND[key] = (functions, new_steps(*functions))  # the functions kept: their ids stay theirs
    return _BOUND[key][1]


def new_loop(steps, plant_params, x0, observer_params, observer_state, controller_params, controller_state,
             vibration_params, vibration_state, supervisor_params, supervisor_state, log_q_m, log_qdot_hat,
             log_tau_all, log_observer_state, log_controller_state, log_supervisor_mode, log_x, log_aux,
             log_vibration_state, log_X_measured, robot, reference, vhat0, tau_max, encoder, aux, Ts,
             substeps, delay, oracle, compute_delay):
    """A :class:`Loop` (or, with every array stacked along a batch axis, a batch of them).

    Called by keyword from Python (:func:`pkmctl.loop.loop_bundle`); ``log_NAME`` is the run's log
    ``NAME``.

    Parameters
    ----------
    steps : Steps
        The run's compiled steps (:func:`steps_of`).
    plant_params, x0 : ndarray
        The plant's parameters (the truth) and initial state ``[q (rad), q̇ (rad/s), ...]``.
    observer_params, observer_state : ndarray
        The velocity observer's parameters and state (advanced in place by the loop).
    controller_params, controller_state : ndarray
        The controller's.
    vibration_params, vibration_state : ndarray
        The vibration-control stage's.
    supervisor_params, supervisor_state : ndarray
        The supervisor's (``supervisor_state[0]``: its mode).
    log_q_m, log_qdot_hat, log_tau_all, log_observer_state, log_controller_state, log_supervisor_mode : \
ndarray
        The period's logs (rad, rad/s, N·m, the states' logged parts, the mode), one row per period.
    log_x, log_aux, log_vibration_state, log_X_measured : ndarray
        The simulation's: the plant's state, the auxiliary commands and measurements, the stage's state, the
        supervisor's ``DGM(q_m)`` (m).
    robot : ndarray
        The packed nominal robot.
    reference : ndarray, shape (N, 3n + 3m)
        The reference rows, one per period.
    vhat0, tau_max : ndarray, shape (n,)
        The estimate at k = 0 (rad/s); the torque limit per joint (N·m).
    encoder, aux : ndarray
        The encoder's parameters (:class:`pkmctl.plant.sensors.EncoderPacked`); the auxiliary channels
        (:class:`pkmctl.plant.auxiliary.AuxPacked`).
    Ts : float
        Sampling period, s.
    substeps, delay, oracle : int
        RK4 steps per period; periods of command delay; 1 if the estimate is the plant's true rate.
    compute_delay : float
        Fraction of the period during which the previous input still acts.
    """
    return Loop(Plant(steps.deriv, steps.sense, steps.check, plant_params, x0),
                Role(steps.observer, observer_params, observer_state),
                Role(steps.controller, controller_params, controller_state),
                Role(steps.vibration, vibration_params, vibration_state),
                Supervisor(supervisor_params, supervisor_state),
                Logs(log_q_m, log_qdot_hat, log_tau_all, log_observer_state, log_controller_state,
                     log_supervisor_mode),
                LoopLogs(log_x, log_aux, log_vibration_state, log_X_measured), robot, reference, vhat0,
                tau_max, encoder, aux, Ts, substeps, delay, oracle, compute_delay)


new_loop = kernel([LOOP(STEPS, *flat(LOOP, functions=False)),
                   LOOPS(STEPS, *flat(LOOPS, functions=False))])(new_loop)


def new_period(observer_step, observer_params, observer_state, controller_step, controller_params,
               controller_state, supervisor_params, supervisor_state, log_q_m, log_qdot_hat, log_tau_all,
               log_observer_state, log_controller_state, log_supervisor_mode, reference, robot, vhat,
               joint_per_count, direction, offset, Ts, qm, X, tau_prev, tau_cmd, tau_out, link, facts):
    """A :class:`Period`: a runtime phase's bundle, made once per phase.

    Called by keyword from Python (:meth:`pkmctl.runtime.session.Session`); ``log_NAME`` is the session's
    log ``NAME``.

    Parameters
    ----------
    observer_step, observer_params, observer_state : OBSERVER_STEP, ndarray, ndarray
        The phase's velocity observer (its state advanced in place).
    controller_step, controller_params, controller_state : CONTROLLER_STEP, ndarray, ndarray
        The phase's controller.
    supervisor_params, supervisor_state : ndarray
        The phase's supervisor parameters; the session's supervisor state (shared by its phases).
    log_q_m, log_qdot_hat, log_tau_all, log_supervisor_mode : ndarray
        The session's logs (rad, rad/s, N·m, the mode).
    log_observer_state, log_controller_state : ndarray
        The phase's columns of the session's state logs (its components' ``logged`` widths).
    reference : ndarray, shape (N, 3n + 3m)
        The phase's reference rows.
    robot : ndarray
        The packed nominal robot.
    vhat : ndarray, shape (n,)
        The velocity estimate, rad/s (advanced in place).
    joint_per_count, direction : ndarray, shape (n,)
        Per drive: joint angle of one count (rad) and ±1.
    offset : ndarray of int64, shape (n,)
        Counts at q = 0.
    Ts : float
        The period, s.
    qm, X, tau_prev, tau_cmd, tau_out, link, facts : ndarray
        The session's working arrays (:func:`pkmctl.runtime.kernel.rt_period`).
    """
    return Period(Role(observer_step, observer_params, observer_state),
                  Role(controller_step, controller_params, controller_state),
                  Supervisor(supervisor_params, supervisor_state),
                  Logs(log_q_m, log_qdot_hat, log_tau_all, log_observer_state, log_controller_state,
                       log_supervisor_mode),
                  reference, robot, vhat, joint_per_count, direction, offset, Ts, qm, X, tau_prev, tau_cmd,
                  tau_out, link, facts)


new_period = kernel(PERIOD(*flat(PERIOD)))(new_period)


@njit(inline="always")
def run_of(loops, r):
    """Run ``r``'s :class:`Loop` in a batch (:data:`LOOPS`): views of its rows, the shared steps and settings.

    Parameters
    ----------
    loops : LOOPS
        The batch.
    r : int
        The run.
    """
    p, o, c, v, s = loops.plant, loops.observer, loops.controller, loops.vibration, loops.supervisor
    g, h = loops.logs, loops.loop_logs
    return Loop(Plant(p.deriv, p.sense, p.check, p.params[r], p.state[r]),
                Role(o.step, o.params[r], o.state[r]),
                Role(c.step, c.params[r], c.state[r]), Role(v.step, v.params[r], v.state[r]),
                Supervisor(s.params[r], s.state[r]),
                Logs(g.q_m[r], g.qdot_hat[r], g.tau_all[r], g.observer_state[r], g.controller_state[r],
                     g.supervisor_mode[r]),
                LoopLogs(h.x[r], h.aux[r], h.vibration_state[r], h.X_measured[r]), loops.robot[r],
                loops.reference[r], loops.vhat0[r], loops.tau_max[r], loops.encoder[r], loops.aux[r],
                loops.Ts, loops.substeps, loops.delay, loops.oracle, loops.compute_delay)
