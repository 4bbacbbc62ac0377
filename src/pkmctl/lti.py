"""Linear time-invariant systems: state-space models, their series and feedback connections,
discretisation (ZOH, Tustin prewarped) and the bilinear map back, frequency responses, the H∞ norm,
the four-block closed loop, stability margins and modal damping.

The toolbox the piezo loop's H∞ synthesis (:mod:`pkmctl.control.glover_mcfarlane`), the piezo actuator
(:mod:`pkmctl.plant.piezo`) and the clamped-arm bench (:mod:`pkmctl.plant.clamped_arm`) share. Sign
convention: **positive feedback**, ``u = K y`` (McFarlane & Glover); systems are continuous
(``dt = 0``) or discrete (``dt = T_s``). The stability margin is Vinnicombe's
``b(G, K) = 1/‖[I; K](I − GK)⁻¹ [I, G]‖∞`` (Vinnicombe 2001, *Uncertainty and Feedback*); the H∞ norm
is the peak of the largest singular value over a logarithmic grid refined around its maximum.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import scipy.linalg as sla
from scipy.optimize import minimize_scalar

from pkmctl.errors import SynthesisError

__all__ = ["StateSpace", "as_state_space", "band_pass_weight", "c2d", "closed_loop_poles",
           "d2c_bilinear", "four_block", "hinf_norm", "modal_damping", "series", "sigma_max",
           "stability_margin", "static_gain", "transfer_function"]

TS_DEFAULT = 0.5e-3
"""Sampling period of the controller, s (the paper's 2 kHz)."""


# --------------------------------------------------------------------------------------------
# State-space models
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class StateSpace:
    """A linear time-invariant system ``[A, B; C, D]``.

    Parameters
    ----------
    A, B, C, D : array_like
        State, input, output and feedthrough matrices (2-D, shapes ``(n, n)``, ``(n, m)``,
        ``(p, n)``, ``(p, m)``). Units are those of the signals: for the piezo plant, inputs in V
        and outputs in m/s².
    dt : float
        0 for continuous time, else the sampling period in s (``ẋ = Ax + Bu`` or
        ``x_{k+1} = A x_k + B u_k``).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float = 0.0

    def __post_init__(self) -> None:
        D = np.atleast_2d(np.asarray(self.D, dtype=float))
        n = np.asarray(self.A).shape[0] if np.size(self.A) else 0
        A = np.asarray(self.A, dtype=float).reshape(n, n)
        B = np.asarray(self.B, dtype=float).reshape(n, D.shape[1])
        C = np.asarray(self.C, dtype=float).reshape(D.shape[0], n)
        for name, value in (("A", A), ("B", B), ("C", C), ("D", D)):
            object.__setattr__(self, name, value)
        if not (math.isfinite(self.dt) and self.dt >= 0):
            raise ValueError(f"dt must be 0 (continuous) or a positive period, got {self.dt!r}")

    @property
    def n_states(self) -> int:
        """Number of states ``n``."""
        return self.A.shape[0]

    @property
    def shape(self) -> tuple[int, int]:
        """``(outputs p, inputs m)``."""
        return self.D.shape

    @property
    def is_discrete(self) -> bool:
        """Whether ``dt > 0``."""
        return self.dt > 0

    def poles(self) -> np.ndarray:
        """Eigenvalues of ``A`` (rad/s in continuous time, z in discrete time)."""
        return np.linalg.eigvals(self.A)

    def is_stable(self) -> bool:
        """All poles strictly in the left half-plane (continuous) or the unit disc (discrete)."""
        return self.stability_abscissa() < 0

    def stability_abscissa(self) -> float:
        """Largest real part (continuous) or ``|z| − 1`` (discrete) of the poles; −inf if n = 0."""
        if self.n_states == 0:
            return -math.inf
        p = self.poles()
        return float(np.max(np.abs(p)) - 1.0) if self.is_discrete else float(np.max(p.real))

    def freqresp(self, f_hz) -> np.ndarray:
        """Frequency response at ``f_hz`` (Hz), shape ``(len(f_hz), p, m)``, complex.

        Parameters
        ----------
        f_hz : array_like
            Frequencies, Hz: ``s = j2πf`` or ``z = exp(j2πf·dt)``.
        """
        f = np.atleast_1d(np.asarray(f_hz, dtype=float))
        w = 2 * np.pi * f
        lam = np.exp(1j * w * self.dt) if self.is_discrete else 1j * w
        n = self.n_states
        if n == 0:
            return np.broadcast_to(self.D.astype(complex), (f.size, *self.shape)).copy()
        M = lam[:, None, None] * np.eye(n) - self.A
        return self.C @ np.linalg.solve(M, np.broadcast_to(self.B, (f.size, n, self.B.shape[1]))) + self.D

    def transformed(self, T: np.ndarray) -> StateSpace:
        """The same system in the coordinates ``x = T x̃``.

        Parameters
        ----------
        T : ndarray, shape (n, n)
            The invertible change of coordinates, ``x = T x̃``.
        """
        Ti = np.linalg.inv(T)
        return replace(self, A=Ti @ self.A @ T, B=Ti @ self.B, C=self.C @ T)

    def balanced(self) -> StateSpace:
        """The balanced realisation (equal, diagonal Gramians) of a stable minimal system.

        Balancing makes the Riccati solutions of the loop-shaping design well conditioned: on the
        piezo loop it brings cond(X) from 1.6e7 to 1.3e2 and SLICOT's Riccati condition estimates
        from 7e-5 to 8e-3, with the same γ_min to 13 digits. Unstable or non-minimal systems are
        returned unchanged.
        """
        return self.transformed(self.balancing_transform())

    def balancing_transform(self) -> np.ndarray:
        """``T`` with ``x = T x̃`` in :meth:`balanced` (the identity when it does not apply)."""
        n = self.n_states
        if n == 0 or not self.is_stable():
            return np.eye(n)
        if self.is_discrete:
            Wc = sla.solve_discrete_lyapunov(self.A, self.B @ self.B.T, method="bilinear")
            Wo = sla.solve_discrete_lyapunov(self.A.T, self.C.T @ self.C, method="bilinear")
        else:
            Wc = sla.solve_continuous_lyapunov(self.A, -self.B @ self.B.T)
            Wo = sla.solve_continuous_lyapunov(self.A.T, -self.C.T @ self.C)
        try:
            R = np.linalg.cholesky((Wc + Wc.T) / 2)
        except np.linalg.LinAlgError:
            return np.eye(n)
        U, hsv2, _ = np.linalg.svd(R.T @ ((Wo + Wo.T) / 2) @ R)
        if hsv2[-1] <= 1e-24 * hsv2[0]:
            return np.eye(n)
        return R @ U @ np.diag(hsv2**-0.25)


def as_state_space(system, dt: float | None = None) -> StateSpace:
    """``system`` as a :class:`StateSpace`.

    Parameters
    ----------
    system : StateSpace, tuple, or object with A, B, C, D attributes, or scalar / 2-D array
        A tuple ``(A, B, C, D)``, an identified model, a python-control ``StateSpace``, or a static
        gain.
    dt : float, optional
        Sampling period, s, if ``system`` does not carry one (0: continuous).
    """
    if isinstance(system, StateSpace):
        return system if dt is None or system.n_states == 0 else replace(system, dt=dt)
    if isinstance(system, tuple) and len(system) == 4:
        return StateSpace(*system, dt=dt or 0.0)
    if all(hasattr(system, k) for k in "ABCD"):
        own = getattr(system, "dt", 0.0)
        own = 0.0 if own in (None, True) else float(own)
        return StateSpace(system.A, system.B, system.C, system.D, dt=own if dt is None else dt)
    return static_gain(system, dt or 0.0)


def static_gain(K, dt: float = 0.0) -> StateSpace:
    """A static gain ``y = K u`` as a 0-state system.

    Parameters
    ----------
    K : float or array_like
        Gain matrix, output units per input unit.
    dt : float
        Sampling period, s (0: continuous).
    """
    D = np.atleast_2d(np.asarray(K, dtype=float))
    return StateSpace(np.zeros((0, 0)), np.zeros((0, D.shape[1])), np.zeros((D.shape[0], 0)), D, dt)


def _common_dt(systems) -> float:
    dts = {s.dt for s in systems if s.n_states > 0}
    if len(dts) > 1:
        raise ValueError(f"systems with different sampling periods {sorted(dts)} cannot be connected")
    return dts.pop() if dts else 0.0


def series(*systems) -> StateSpace:
    """The cascade of ``systems`` in signal order: ``series(W1, G, W2) = W2·G·W1``.

    Parameters
    ----------
    *systems : StateSpace or convertible
        At least one system; each one's inputs are the previous one's outputs.
    """
    ss_list = [as_state_space(s) for s in systems]
    dt = _common_dt(ss_list)
    out = ss_list[0]
    for nxt in ss_list[1:]:
        if nxt.shape[1] != out.shape[0]:
            raise ValueError(f"cannot connect {out.shape[0]} outputs to {nxt.shape[1]} inputs")
        n1, n2 = out.n_states, nxt.n_states
        A = np.block([[out.A, np.zeros((n1, n2))], [nxt.B @ out.C, nxt.A]])
        out = StateSpace(A, np.vstack([out.B, nxt.B @ out.D]), np.hstack([nxt.D @ out.C, nxt.C]),
                         nxt.D @ out.D, dt)
    return replace(out, dt=dt) if out.n_states else out


def transfer_function(num, den, dt: float = 0.0) -> StateSpace:
    """A SISO transfer function as a :class:`StateSpace`, balanced when stable.

    Parameters
    ----------
    num, den : array_like
        Polynomial coefficients in ``s`` (or ``z``), highest power first.
    dt : float
        Sampling period, s (0: continuous).
    """
    from scipy.signal import tf2ss
    A, B, C, D = tf2ss(num, den)
    return StateSpace(A, B, C, D, dt).balanced()


def band_pass_weight(f_hz: float, gain: float, zeta: float = 0.7) -> StateSpace:
    """The band-pass pre-compensator ``W_1(s) = gain·2ζω s / (s² + 2ζω s + ω²)``, ``ω = 2πf``.

    Unit gain and zero phase at ``f``; a differentiator below it (no action on the accelerometer's
    offset and the quasi-static motion), an integrator above it (acceleration turned into
    velocity feedback, and roll-off towards noise and unmodelled modes).

    Parameters
    ----------
    f_hz : float
        Centre frequency, Hz (the mode to damp).
    gain : float
        Gain at the centre, V per (m/s²) for the piezo loop.
    zeta : float
        Damping of the weight; its half-power band is ``f·(sqrt(1 + ζ²) ± ζ)``.
    """
    w = 2 * np.pi * f_hz
    A = np.array([[0.0, w], [-w, -2 * zeta * w]])
    return StateSpace(A, [[0.0], [w]], [[0.0, 2 * zeta * gain]], [[0.0]])


# --------------------------------------------------------------------------------------------
# Discretisation
# --------------------------------------------------------------------------------------------


def c2d(system, Ts: float = TS_DEFAULT, method: str = "tustin",
        prewarp_hz: float | None = None) -> StateSpace:
    """Discretise a continuous system.

    Parameters
    ----------
    system : StateSpace
        Continuous system.
    Ts : float
        Sampling period, s.
    method : str
        ``"zoh"`` (exact under a held input: the plant behind the DAC) or ``"tustin"``
        (``s = (2/T)(z − 1)/(z + 1)``, for controllers).
    prewarp_hz : float, optional
        Tustin only: frequency (Hz) at which the discrete response equals the continuous one
        exactly, by ``s = (ω/tan(ωT/2))(z − 1)/(z + 1)``, i.e. Tustin with the period
        ``T' = 2 tan(ωT/2)/ω``.
    """
    from scipy.signal import cont2discrete
    sys = as_state_space(system)
    if sys.is_discrete:
        raise ValueError("system is already discrete")
    if sys.n_states == 0:
        return replace(sys, dt=Ts)
    if method == "zoh":
        Ad, Bd, Cd, Dd, _ = cont2discrete((sys.A, sys.B, sys.C, sys.D), Ts, method="zoh")
    elif method == "tustin":
        T = Ts
        if prewarp_hz:
            w = 2 * np.pi * prewarp_hz
            if not w * Ts < np.pi:
                raise ValueError(f"prewarp frequency {prewarp_hz} Hz is beyond Nyquist")
            T = 2 * math.tan(w * Ts / 2) / w
        Ad, Bd, Cd, Dd, _ = cont2discrete((sys.A, sys.B, sys.C, sys.D), T, method="bilinear")
    else:
        raise ValueError(f"method must be 'zoh' or 'tustin', got {method!r}")
    return StateSpace(Ad, Bd, Cd, Dd, Ts)


def d2c_bilinear(system) -> StateSpace:
    """The inverse Tustin map of a discrete system (its w-plane image), ``z = (1 + sT/2)/(1 − sT/2)``.

    ``A_c = (2/T)(A − I)(A + I)⁻¹``, ``B_c = (2/T)(A + I)⁻¹B``, ``C_c = 2C(A + I)⁻¹``,
    ``D_c = D − C(A + I)⁻¹B``. Poles in the unit disc map to the open left half-plane and the
    response at ``z = e^{jθ}`` is the continuous one at ``ω = (2/T) tan(θ/2)``: stability and the
    H∞ norm are preserved.

    Parameters
    ----------
    system : StateSpace
        Discrete system with no pole at ``z = −1``.
    """
    sys = as_state_space(system)
    if not sys.is_discrete:
        raise ValueError("system is not discrete")
    n, T = sys.n_states, sys.dt
    if n == 0:
        return replace(sys, dt=0.0)
    lu = sla.lu_factor(sys.A + np.eye(n))
    AiB = sla.lu_solve(lu, sys.B)
    CAi = sla.lu_solve(lu, sys.C.T, trans=1).T
    Ac = (2 / T) * sla.lu_solve(lu, sys.A - np.eye(n))
    return StateSpace(Ac, (2 / T) * AiB, 2 * CAi, sys.D - sys.C @ AiB, 0.0)


# --------------------------------------------------------------------------------------------
# Norms and closed loops
# --------------------------------------------------------------------------------------------


def sigma_max(system, f_hz) -> np.ndarray:
    """Largest singular value of the frequency response at ``f_hz`` (Hz).

    Parameters
    ----------
    system : StateSpace or anything :func:`as_state_space` takes
        The system.
    f_hz : array_like
        Frequencies, Hz.
    """
    return np.linalg.svd(as_state_space(system).freqresp(f_hz), compute_uv=False)[:, 0]


def _grid(sys: StateSpace, per_decade: int) -> np.ndarray:
    """Frequencies (Hz) that bracket every resonance of ``sys``."""
    p = sys.poles().astype(complex)
    p = p[p != 0]
    s = np.log(p) / sys.dt if sys.is_discrete else p
    w, wd = np.abs(s), np.abs(s.imag)
    w = w[w > 0]
    f_lo = (w.min() if w.size else 1.0) / (2 * np.pi) / 1e3
    f_hi = 0.5 / sys.dt if sys.is_discrete else (w.max() if w.size else 1.0) / (2 * np.pi) * 1e3
    n = max(int(per_decade * np.log10(f_hi / f_lo)), 16)
    extra = np.concatenate([w, wd]) / (2 * np.pi)
    f = np.concatenate([np.geomspace(f_lo, f_hi, n), extra[(extra > f_lo) & (extra < f_hi)]])
    return np.unique(np.concatenate([[0.0], f, [f_hi]]))


def hinf_norm(system, per_decade: int = 200, refine: int = 6) -> tuple[float, float]:
    """The H∞ norm ``sup_ω σ_max(G(jω))`` of a stable system and the frequency (Hz) of its peak.

    A grid that brackets every pole's frequency, then a bounded scalar search (Brent) around the
    ``refine`` largest local maxima to a relative frequency tolerance of 1e-10. Agrees with the
    Hamiltonian method of SLICOT AB13DD (:func:`control.linfnorm`) to 1e-8 on the loops of this
    module (tested).

    Parameters
    ----------
    system : StateSpace
        Stable continuous or discrete system (unstable: returns ``inf``).
    per_decade : int
        Grid points per decade.
    refine : int
        Number of local maxima refined.
    """
    sys = as_state_space(system)
    if not sys.is_stable():
        return math.inf, math.nan
    if sys.n_states == 0:
        return float(np.linalg.norm(sys.D, 2)), 0.0
    f = _grid(sys, per_decade)
    s = sigma_max(sys, f)
    best, f_best = float(s.max()), float(f[s.argmax()])
    interior = np.flatnonzero((s[1:-1] >= s[:-2]) & (s[1:-1] >= s[2:])) + 1
    for i in interior[np.argsort(s[interior])[::-1][:refine]]:
        res = minimize_scalar(lambda x: -sigma_max(sys, [x])[0], bounds=(f[i - 1], f[i + 1]),
                              method="bounded", options={"xatol": 1e-10 * f[i]})
        if -res.fun > best:
            best, f_best = float(-res.fun), float(res.x)
    if not sys.is_discrete:
        best = max(best, float(np.linalg.norm(sys.D, 2)))
    return best, f_best


def _loop_maps(G: StateSpace, K: StateSpace):
    """``u = Ux x + Uk x_k + Uw [w1; w2]`` for ``y = Cx + D(u + w2) + w1``, ``u = K y``."""
    E = np.eye(G.shape[1]) - K.D @ G.D
    if np.linalg.cond(E) > 1e12:
        raise SynthesisError("the loop is ill-posed: I − D_K D is singular")
    Ei = np.linalg.inv(E)
    return Ei @ K.D @ G.C, Ei @ K.C, Ei @ K.D @ np.hstack([np.eye(G.shape[0]), G.D])


def four_block(G, K) -> StateSpace:
    """The closed loop ``[y; u] = [I; K](I − GK)⁻¹ [I, G] [w_1; w_2]`` of ``u = K y``.

    ``w_1`` is added at the plant output and ``w_2`` at the plant input; its H∞ norm is the
    inverse of the stability margin :func:`stability_margin`.

    Parameters
    ----------
    G : StateSpace
        Plant, ``p`` outputs and ``m`` inputs.
    K : StateSpace
        Controller (positive feedback), ``m`` outputs and ``p`` inputs, same ``dt``.
    """
    G, K = as_state_space(G), as_state_space(K)
    dt = _common_dt([G, K])
    p, m = G.shape
    Ux, Uk, Uw = _loop_maps(G, K)
    Bw2 = np.hstack([np.zeros((G.n_states, p)), G.B])
    Dw_y = np.hstack([np.eye(p), G.D])
    Yx, Yk, Yw = G.C + G.D @ Ux, G.D @ Uk, Dw_y + G.D @ Uw
    A = np.block([[G.A + G.B @ Ux, G.B @ Uk], [K.B @ Yx, K.A + K.B @ Yk]])
    B = np.vstack([Bw2 + G.B @ Uw, K.B @ Yw])
    C = np.block([[Yx, Yk], [Ux, Uk]])
    return StateSpace(A, B, C, np.vstack([Yw, Uw]), dt)


def closed_loop_poles(G, K) -> np.ndarray:
    """Poles of the positive-feedback loop ``u = K y`` (rad/s, or z in discrete time).

    Parameters
    ----------
    G : StateSpace
        Plant, ``p`` outputs and ``m`` inputs.
    K : StateSpace
        Controller (positive feedback), ``m`` outputs and ``p`` inputs, same ``dt``.
    """
    return four_block(G, K).poles()


def stability_margin(G, K) -> float:
    """The normalised-coprime-factor stability margin ``b(G, K) = 1/‖[I; K](I − GK)⁻¹[I, G]‖∞``.

    0 if the loop is unstable. ``b ≤ ε_max = 1/γ_min`` for every controller, and any plant within
    the gap ``b`` of ``G`` is stabilised by ``K`` (Vinnicombe 2001).

    Parameters
    ----------
    G : StateSpace
        Plant.
    K : StateSpace
        Positive-feedback controller.
    """
    T = four_block(G, K)
    return 0.0 if not T.is_stable() else 1.0 / hinf_norm(T)[0]


def modal_damping(poles, dt: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Natural frequencies (Hz) and damping ratios of poles, one per complex pair, sorted by frequency.

    Parameters
    ----------
    poles : array_like
        Poles in rad/s (``dt = 0``) or in the z-plane (``dt > 0``, mapped by ``s = ln(z)/dt``).
    dt : float
        Sampling period, s.
    """
    p = np.asarray(poles, dtype=complex)
    s = np.log(p) / dt if dt > 0 else p
    s = s[s.imag >= 0]
    wn = np.abs(s)
    order = np.argsort(wn)
    zeta = np.where(wn > 0, -s.real / np.where(wn > 0, wn, 1.0), 1.0)
    return wn[order] / (2 * np.pi), zeta[order]
