r"""The compiled H∞ loop-shaping controller with observer-form anti-windup (the paper's section 7.2).

Anti-windup (Åström & Wittenmark 1997, *Computer-Controlled Systems*, 3rd ed., ch. 9; Åström &
Rundqwist 1989, ACC): the discrete ``K = [A_k, B_k; C_k, D_k]`` in observer form, fed with the
applied (saturated) control::

    u_k = C_k x_k + D_k y_k,   v_k = sat(u_k)
    x_{k+1} = A_k x_k + B_k y_k + H (v_k − u_k)

equal to ``K`` while ``v = u``. The default ``H`` is model-consistent: the discrete central
controller is an observer of the shaped plant, and ``H`` feeds ``v − u`` to that observer's model
where the plant input enters, so that the model is driven by the voltage actually applied
(:func:`anti_windup_gain`). The amplifier (input ±10 V, output 0–400 V, first-order bandwidth) is
:class:`pkmctl.plant.piezo.Amplifier`; the controller's output is clipped to its
:attr:`~pkmctl.plant.piezo.Amplifier.input_limit`.
The per-period step :func:`loop_shaping_step` is compiled (Numba), allocation-free, with the packed
layout :class:`ControllerPacked`.
"""

from __future__ import annotations

import math
from enum import IntEnum

import numpy as np
from numba import types

from pkmctl.compiler import kernel
from pkmctl.control.glover_mcfarlane import LoopShapingDesign
from pkmctl.errors import SynthesisError
from pkmctl.lti import as_state_space

__all__ = [
    "ControllerPacked", "anti_windup_gain", "controller_offsets", "loop_shaping_step", "pack_controller",
    "settling_time", "simulate_loop"
]

_V = types.float64[::1]


class ControllerPacked(IntEnum):
    """Header of the packed parameters of :func:`loop_shaping_step`.

    After the header, at ``MATRICES``, row-major: ``A_k`` (n×n), ``B_k`` (n×p), ``C_k`` (m×n),
    ``D_k`` (m×p), ``H`` (n×m) (:func:`controller_offsets`). The state vector has ``2n + m``
    entries: ``x`` (n), a work area for ``x_{k+1}`` (n) and ``v − u`` of the last period (m).
    """

    N_STATES = 0
    N_MEAS = 1
    N_CTRL = 2
    U_LIMIT = 3
    """Saturation of the controller output, ±V (the amplifier's :attr:`Amplifier.input_limit`)."""
    ANTI_WINDUP = 4
    """1.0: the observer-form anti-windup is on; 0.0: off (the state ignores the saturation)."""
    MATRICES = 5


_MATRICES = int(ControllerPacked.MATRICES)


def controller_offsets(n: int, p: int, m: int) -> dict[str, int]:
    """Start of each matrix in the packed controller vector (and ``"end"``, its length).

    Parameters
    ----------
    n, p, m : int
        Controller states, measurements (accelerometers) and outputs (amplifiers).
    """
    a = _MATRICES
    offsets = {"A": a, "B": a + n * n, "C": a + n * n + n * p}
    offsets["D"] = offsets["C"] + m * n
    offsets["H"] = offsets["D"] + m * p
    offsets["end"] = offsets["H"] + n * m
    return offsets


def anti_windup_gain(design, method: str = "model", poles=None) -> np.ndarray:
    """The observer gain ``H`` of the anti-windup form (module docstring), ``A_k − H C_k`` stable.

    Parameters
    ----------
    design : LoopShapingDesign or StateSpace
        A ``"discrete"``-route design (for ``"model"``), or any discrete controller ``K``.
    method : str
        ``"model"``: the model-consistent gain. The discrete central controller is an observer of
        the shaped plant, ``x̂⁺ = A x̂ + B v + H_o(C x̂ − y)`` with ``v`` the output of ``K_∞``;
        ``H = [B_u; 0]`` adds ``B_u (sat(u) − u)`` to that model, ``B_u`` the shaped-plant
        entry of the plant input (:attr:`LoopShapingDesign.input_matrix`), so that the model
        is driven by the voltage actually applied; ``W_1``'s own states are left alone. When
        saturated for good, the controller runs as that observer (``A_k − HC_k``: the
        estimation-error dynamics). ``"place"``: ``A_k − HC_k`` gets the poles ``poles``
        (z-plane). ``"hanus"``: ``H = B_k D_k⁻¹``, the conditioned controller of Hanus, Kinnaert &
        Henrotte (1987, Automatica 23(6)); it needs the zeros of ``K`` inside the unit circle,
        which a band-pass ``W_1`` (zeros at z = ±1) does not give.
    poles : array_like, optional
        Poles of ``A_k − H C_k`` for ``"place"``.
    """
    from scipy.signal import place_poles
    K = design.K if isinstance(design, LoopShapingDesign) else as_state_space(design)
    if method == "model":
        H = _model_gain(design)
    elif method == "hanus":
        if K.shape[0] != K.shape[1] or np.linalg.cond(K.D) > 1e10:
            raise SynthesisError("the Hanus form needs a square, invertible D_k")
        H = K.B @ np.linalg.inv(K.D)
    elif method == "place":
        H = place_poles(K.A.T, K.C.T, np.asarray(poles)).gain_matrix.T
    else:
        raise ValueError(f"method must be 'model', 'place' or 'hanus', got {method!r}")
    rad = np.max(np.abs(np.linalg.eigvals(K.A - H @ K.C))) if K.n_states else 0.0
    if rad >= 1:
        raise SynthesisError(f"A_k − H C_k has spectral radius {rad:.4f} ≥ 1: choose another gain")
    return H


def _model_gain(design) -> np.ndarray:
    if not isinstance(design, LoopShapingDesign) or design.route != "discrete":
        raise SynthesisError("the model-consistent anti-windup gain needs a design of the 'discrete' route, "
                             "whose K_inf is an observer of the shaped plant")
    n_w = design.W1.n_states
    return np.vstack([design.input_matrix, np.zeros((n_w, design.input_matrix.shape[1]))])


def pack_controller(design, u_limit: float, H=None, anti_windup: bool = True
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Parameters and initial state of :func:`loop_shaping_step` for a discrete controller.

    Parameters
    ----------
    design : LoopShapingDesign or StateSpace
        A discrete design (its ``K``) or a discrete positive-feedback controller, measured
        acceleration (m/s²) → amplifier input (V).
    u_limit : float
        Output saturation, ±V (normally :attr:`Amplifier.input_limit`).
    H : array_like, optional
        Anti-windup gain (n×m); default :func:`anti_windup_gain` ``(design)`` (model-consistent,
        needs a ``"discrete"``-route design), zeros if ``anti_windup`` is False.
    anti_windup : bool
        Whether the anti-windup is on (False: the classic implementation, for comparison).

    Returns
    -------
    params : ndarray
        Packed parameters (:class:`ControllerPacked`).
    state0 : ndarray
        Zero initial state, ``2n + m`` entries.
    """
    K = design.K if isinstance(design, LoopShapingDesign) else as_state_space(design)
    if not K.is_discrete:
        raise ValueError("the compiled step runs a discrete controller: discretise it first")
    if not (math.isfinite(u_limit) and u_limit > 0):
        raise ValueError(f"u_limit must be a positive finite voltage, got {u_limit!r}")
    n, (m, p) = K.n_states, K.shape
    if H is None:
        Hm = anti_windup_gain(design) if anti_windup else np.zeros((n, m))
    else:
        Hm = np.asarray(H, dtype=float).reshape(n, m)
    off = controller_offsets(n, p, m)
    params = np.zeros(off["end"])
    params[[ControllerPacked.N_STATES, ControllerPacked.N_MEAS, ControllerPacked.N_CTRL]] = n, p, m
    params[ControllerPacked.U_LIMIT] = u_limit
    params[ControllerPacked.ANTI_WINDUP] = 1.0 if anti_windup else 0.0
    for name, M in (("A", K.A), ("B", K.B), ("C", K.C), ("D", K.D), ("H", Hm)):
        params[off[name]:off[name] + M.size] = M.ravel()
    return params, np.zeros(2 * n + m)


@kernel(types.float64(_V, _V, _V, _V))
def loop_shaping_step(cp, state, y, u):
    """One period of the loop-shaping controller with observer-form anti-windup (allocation-free).

    ``u_raw = C_k x + D_k y``; ``u = clip(u_raw, ±U_LIMIT)``;
    ``x ← A_k x + B_k y + ANTI_WINDUP·H (u − u_raw)``.

    Parameters
    ----------
    cp : ndarray
        :func:`pack_controller` parameters.
    state : ndarray
        Controller state (``2n + m`` entries), updated in place.
    y : ndarray
        Measured accelerations of this period, m/s² (p entries).
    u : ndarray
        Output: amplifier input voltages to hold over the period, V (m entries).

    Returns
    -------
    float
        ``u[0]``, the amplifier input voltage of the first channel, V.
    """
    n = int(cp[ControllerPacked.N_STATES])
    p = int(cp[ControllerPacked.N_MEAS])
    m = int(cp[ControllerPacked.N_CTRL])
    lim = cp[ControllerPacked.U_LIMIT]
    aw = cp[ControllerPacked.ANTI_WINDUP]
    oa = _MATRICES
    ob = oa + n * n
    oc = ob + n * p
    od = oc + m * n
    oh = od + m * p
    for j in range(m):
        raw = 0.0
        for i in range(n):
            raw += cp[oc + j * n + i] * state[i]
        for k in range(p):
            raw += cp[od + j * p + k] * y[k]
        u[j] = min(max(raw, -lim), lim)
        state[2 * n + j] = aw * (u[j] - raw)
    for i in range(n):
        acc = 0.0
        for k in range(n):
            acc += cp[oa + i * n + k] * state[k]
        for k in range(p):
            acc += cp[ob + i * p + k] * y[k]
        for j in range(m):
            acc += cp[oh + i * m + j] * state[2 * n + j]
        state[n + i] = acc
    for i in range(n):
        state[i] = state[n + i]
    return u[0]


def simulate_loop(plant, params: np.ndarray, state0: np.ndarray, n_steps: int, x0=None,
                  disturbance=None, noise=None) -> dict[str, np.ndarray]:
    """Run the compiled controller on a discrete LTI plant (verification and design plots).

    Period ``k``: ``y_k = C x_k + D_w w_k + n_k``; ``u_k`` = :func:`loop_shaping_step`;
    ``x_{k+1} = A x_k + B_u u_k + B_w w_k``.

    Parameters
    ----------
    plant : StateSpace
        Discrete plant (zero-order hold), inputs ``[u (m), w (q)]`` with no feedthrough from
        ``u``; outputs the p accelerations, m/s².
    params, state0 : ndarray
        From :func:`pack_controller` (``state0`` is copied).
    n_steps : int
        Number of periods.
    x0 : array_like, optional
        Initial plant state (e.g. the modal velocity of a vibration at a stop point).
    disturbance : array_like, optional
        ``w``, shape ``(n_steps, q)``.
    noise : array_like, optional
        Measurement noise, m/s², shape ``(n_steps, p)``.

    Returns
    -------
    dict of ndarray
        ``"t"`` (s), ``"y"`` (m/s², ``(n_steps, p)``), ``"u"`` (V, ``(n_steps, m)``).
    """
    G = as_state_space(plant)
    p, m = G.shape[0], int(params[ControllerPacked.N_CTRL])
    if not G.is_discrete or np.any(G.D[:, :m] != 0):
        raise ValueError("the plant must be discrete with no feedthrough from the control input")
    q = G.shape[1] - m
    w = np.zeros((n_steps, q)) if disturbance is None else np.asarray(disturbance, float).reshape(n_steps, q)
    nz = np.zeros((n_steps, p)) if noise is None else np.asarray(noise, float).reshape(n_steps, p)
    x = np.zeros(G.n_states) if x0 is None else np.array(x0, dtype=float)
    st = np.array(state0, dtype=float)
    Y, U = np.empty((n_steps, p)), np.empty((n_steps, m))
    yk, uk = np.empty(p), np.empty(m)
    Bu, Bw, Dw = G.B[:, :m], G.B[:, m:], G.D[:, m:]
    for k in range(n_steps):
        yk[:] = G.C @ x + Dw @ w[k] + nz[k]
        loop_shaping_step(params, st, yk, uk)
        Y[k], U[k] = yk, uk
        x = G.A @ x + Bu @ uk + Bw @ w[k]
    return {"t": np.arange(n_steps) * G.dt, "y": Y, "u": U}


def settling_time(y, dt: float, fraction: float = 0.02) -> float:
    """Time (s) after which ``|y|`` stays below ``fraction`` of its peak (the envelope's settling).

    Parameters
    ----------
    y : array_like
        Signal, one row per period (any unit; the largest channel counts).
    dt : float
        Period, s.
    fraction : float
        Threshold relative to ``max |y|``.
    """
    e = np.max(np.abs(np.asarray(y, dtype=float).reshape(len(y), -1)), axis=1)
    above = np.flatnonzero(e > fraction * e.max())
    return float((above[-1] + 1) * dt) if above.size else 0.0
