r"""Glover–McFarlane H∞ loop shaping for the piezo active-damping loop (the paper's section 7.2).

Piezo patches on the arms, an accelerometer on the platform: the plant ``G`` maps the amplifier
input voltage (V) to the platform acceleration (m/s²). The design, its discretisation at
``T_s = 0.5 ms`` and its verification are here; the synthesis is
:mod:`pkmctl.control.coprime_factors`, the routes' comparison :mod:`pkmctl.control.hinf_routes`, the
compiled anti-windup controller :mod:`pkmctl.control.anti_windup`; the identified
reduced model comes from :mod:`pkmctl.vibration.reduced_model`.

Sign convention: **positive feedback**, ``u = K y`` (as in McFarlane & Glover). All systems are
:class:`~pkmctl.lti.StateSpace` objects, continuous (``dt = 0``) or discrete (``dt = T_s``).

Design procedure (McFarlane & Glover 1990, 1992; Skogestad & Postlethwaite 2005, §9.4):

1. Shaped plant ``G_s = W_2 G W_1`` (``W_1`` a band-pass around the mode, ``W_2`` static).
2. The central controller ``K_∞`` of the normalised coprime factors at ``γ = (1 + margin)·γ_min``
   (:mod:`pkmctl.control.coprime_factors`, equations there); the final controller is ``K = W_1 K_∞ W_2``.
3. Verification: closed-loop poles, and the achieved margin ``b(G, K) = 1/‖[I; K](I − GK)⁻¹
   [I, G]‖∞`` (Vinnicombe 2001, *Uncertainty and Feedback*), which must lie in ``[1/γ, ε_max]``.

Discrete time (``T_s = 0.5 ms``). Three routes are offered and compared
(:func:`pkmctl.control.hinf_routes.compare_routes`):

* ``"tustin"``: the continuous design, ``K`` discretised by Tustin prewarped at the mode, verified
  on the zero-order-hold plant ``G_zoh``;
* ``"discrete"``: a direct design on ``G_s,zoh = [A, B; C, 0]`` with the discrete AREs (the
  method of SLICOT SB10KD; Gu, Petkov & Konstantinov, *Robust Control Design with MATLAB*,
  Springer 2005)::

      P = AᵀPA − AᵀPB (I + BᵀPB)⁻¹ BᵀPA + CᵀC,   Q = AQAᵀ − AQCᵀ (I + CQCᵀ)⁻¹ CQAᵀ + BBᵀ
      γ_min = sqrt(1 + λ_max(QP))

  then a third, indefinite DARE for the controller
  (:func:`pkmctl.control.coprime_factors.ncf_controller_discrete`);
* ``"w-plane"``: the bilinear image ``G_w`` of ``G_s,zoh`` (``z = (1 + sT/2)/(1 − sT/2)``) is
  designed with the continuous formulas and ``K_∞`` mapped back. The bilinear map preserves
  stability and H∞ norms, so this is an exact discrete design.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from pkmctl.control.coprime_factors import RiccatiReport, ncf_controller, ncf_controller_discrete, ncf_riccati
from pkmctl.lti import (
    TS_DEFAULT,
    StateSpace,
    as_state_space,
    c2d,
    closed_loop_poles,
    d2c_bilinear,
    modal_damping,
    series,
    stability_margin,
)

__all__ = [
    "LoopShapingDesign", "ROUTES", "band_damping", "discretise_design", "loop_responses",
    "loop_shaping_design", "margin_sweep", "shaping_weights"
]

ROUTES = ("continuous", "discrete", "w-plane", "tustin")
"""Design routes: continuous AREs; discrete AREs; bilinear w-plane; continuous then Tustin."""


@dataclass(frozen=True)
class LoopShapingDesign:
    """A Glover–McFarlane design and the numbers that qualify it.

    Parameters
    ----------
    plant : StateSpace
        Plant ``G`` (V → m/s² for the piezo loop); the zero-order-hold plant for discrete routes.
    W1, W2 : StateSpace
        Pre- and post-compensators (``W_2`` static).
    shaped : StateSpace
        ``G_s = W_2 G W_1``.
    K_inf : StateSpace
        Controller of the shaped plant (positive feedback).
    K : StateSpace
        Final controller ``W_1 K_∞ W_2`` (positive feedback, ``u = K y``).
    gamma_min : float
        Optimal four-block norm of ``G_s``; ``ε_max = 1/γ_min``.
    gamma : float
        Level the controller was synthesised for, ``(1 + margin)·γ_min``.
    route : str
        One of :data:`ROUTES`.
    reports : tuple of RiccatiReport
        Residuals and conditioning of the Riccati solutions used.
    input_matrix : ndarray, optional
        How a signal added at the plant input enters the state of ``shaped`` (n_s × m); the
        model-consistent anti-windup gain is built from it
        (:func:`pkmctl.control.anti_windup.anti_windup_gain`).
    """

    plant: StateSpace
    W1: StateSpace
    W2: StateSpace
    shaped: StateSpace
    K_inf: StateSpace
    K: StateSpace
    gamma_min: float
    gamma: float
    route: str
    reports: tuple[RiccatiReport, ...] = ()
    input_matrix: np.ndarray | None = None

    @property
    def epsilon_max(self) -> float:
        """Largest achievable margin ``1/γ_min`` of the shaped plant."""
        return 1.0 / self.gamma_min

    @property
    def epsilon_claimed(self) -> float:
        """Margin the synthesis guarantees, ``1/γ``."""
        return 1.0 / self.gamma

    def achieved_margin(self) -> float:
        """``b(G_s, K_∞)`` of the designed loop (0 if unstable)."""
        return stability_margin(self.shaped, self.K_inf)

    def closed_loop_poles(self) -> np.ndarray:
        """Poles of ``G`` with ``K`` (rad/s or z)."""
        return closed_loop_poles(self.plant, self.K)


def shaping_weights(plant: StateSpace, W1, W2) -> tuple[StateSpace, StateSpace]:
    """The weights ``W_1`` (input side, dynamic) and ``W_2`` (output side, static) of ``G_s = W_2 G W_1``
    as state-space systems, identities where not given.

    Parameters
    ----------
    plant : StateSpace
        ``G``, ``p`` outputs (m/s²) and ``m`` inputs (V).
    W1 : StateSpace or array_like or None
        Input weight, ``m × m``.
    W2 : array_like or None
        Output gain matrix, ``p × p``.

    Raises
    ------
    ValueError
        If ``W2`` has dynamics.
    """
    p, m = plant.shape
    W1s = as_state_space(np.eye(m) if W1 is None else W1)
    W2s = as_state_space(np.eye(p) if W2 is None else W2)
    if W2s.n_states:
        raise ValueError("W2 must be static (a gain matrix); put dynamics in W1")
    return W1s, W2s


def loop_shaping_design(plant, W1=None, W2=None, margin: float = 0.1, route: str | None = None,
                        balance: bool = True) -> LoopShapingDesign:
    """Glover–McFarlane loop-shaping design (module docstring).

    Parameters
    ----------
    plant : StateSpace
        Plant ``G``: continuous for the ``"continuous"`` route, discrete (the zero-order-hold
        plant, :func:`c2d` with ``"zoh"``) for ``"discrete"`` and ``"w-plane"``.
    W1 : StateSpace, optional
        Pre-compensator (same time domain as ``plant``); identity if omitted.
    W2 : float or array_like, optional
        Static post-compensator; identity if omitted.
    margin : float
        ``γ = (1 + margin)·γ_min``; the central controller's conditioning degrades as
        ``margin → 0`` (``L = (1 − γ²)I + XZ`` becomes singular).
    route : str, optional
        ``"continuous"``, ``"discrete"`` (DAREs) or ``"w-plane"``; default from ``plant.dt``
        (``"continuous"`` or ``"discrete"``).
    balance : bool
        Synthesise on the balanced realisation of ``G_s`` (:meth:`StateSpace.balanced`), which
        conditions the Riccati equations; ``shaped`` and ``K_inf`` are then in its coordinates.
    """
    G = as_state_space(plant)
    route = route or ("discrete" if G.is_discrete else "continuous")
    if route not in ROUTES[:3] or (route == "continuous") == G.is_discrete:
        raise ValueError(f"route {route!r} does not fit a {'discrete' if G.is_discrete else 'continuous'} "
                         "plant (continuous: 'continuous'; discrete: 'discrete' or 'w-plane')")
    if not margin > 0:
        raise ValueError(f"margin must be positive, got {margin!r}")
    W1s, W2s = shaping_weights(G, W1, W2)
    Gs = series(W1s, G, W2s)
    T = Gs.balancing_transform() if balance else np.eye(Gs.n_states)
    Gs = Gs.transformed(T)
    B_in = np.linalg.solve(T, _plant_input_matrix(W1s, G))
    K_inf, gmin, reports = _synthesise(Gs, margin, route)
    K = series(W2s, K_inf, W1s)
    return LoopShapingDesign(G, W1s, W2s, Gs, K_inf, K, gmin, (1 + margin) * gmin, route, reports, B_in)


def _plant_input_matrix(W1: StateSpace, G: StateSpace) -> np.ndarray:
    """State matrix of an input added at ``G``'s input in ``series(W1, G, W2)`` (states ``[x_W1, x_G]``)."""
    return np.vstack([np.zeros((W1.n_states, G.shape[1])), G.B])


def _synthesise(Gs: StateSpace, margin: float, route: str):
    if route == "w-plane":
        Gw = d2c_bilinear(Gs)
        ric = ncf_riccati(Gw)
        K = c2d(ncf_controller(Gw, (1 + margin) * ric.gamma_min, ric), Gs.dt, "tustin")
        return K, ric.gamma_min, ric.reports
    ric = ncf_riccati(Gs)
    gamma = (1 + margin) * ric.gamma_min
    if route == "continuous":
        return ncf_controller(Gs, gamma, ric), ric.gamma_min, ric.reports
    K, rep = ncf_controller_discrete(Gs, gamma, ric)
    return K, ric.gamma_min, (*ric.reports, rep)


def discretise_design(design: LoopShapingDesign, Ts: float = TS_DEFAULT,
                      prewarp_hz: float | None = None) -> LoopShapingDesign:
    """The ``"tustin"`` route: a continuous design with ``W_1`` and ``K_∞`` discretised by Tustin.

    The plant becomes its zero-order-hold equivalent, so that :meth:`LoopShapingDesign.
    achieved_margin` and the closed-loop poles are those of the sampled loop; ``gamma`` and
    ``gamma_min`` keep the continuous claim, to be compared with what is achieved.

    Parameters
    ----------
    design : LoopShapingDesign
        A ``"continuous"`` design.
    Ts : float
        Sampling period, s.
    prewarp_hz : float, optional
        Tustin prewarping frequency, Hz (the mode).
    """
    if design.route != "continuous":
        raise ValueError("only a continuous design can be discretised")
    Gd = c2d(design.plant, Ts, "zoh")
    W1d = c2d(design.W1, Ts, "tustin", prewarp_hz)
    W2d = replace(design.W2, dt=0.0)
    K_inf = c2d(design.K_inf, Ts, "tustin", prewarp_hz)
    return LoopShapingDesign(Gd, W1d, W2d, series(W1d, Gd, W2d), K_inf, series(W2d, K_inf, W1d),
                             design.gamma_min, design.gamma, "tustin", design.reports,
                             _plant_input_matrix(W1d, Gd))


# --------------------------------------------------------------------------------------------
# Design data and verification
# --------------------------------------------------------------------------------------------


def loop_responses(design: LoopShapingDesign, f_hz) -> dict[str, np.ndarray]:
    """Singular values of the design's frequency responses, for the design plots.

    Parameters
    ----------
    design : LoopShapingDesign
        A design.
    f_hz : array_like
        Frequencies, Hz (below Nyquist for a discrete design).

    Returns
    -------
    dict of ndarray
        ``"f_hz"`` and, each of shape ``(len(f_hz), k)`` (singular values, largest first): ``"G"``,
        ``"G_s"``, ``"K"``, ``"K_inf"``, the loop ``"L" = −GK`` (negative-feedback reading of
        ``u = K y``), the output sensitivity ``"S" = (I − GK)⁻¹`` and ``"T" = I − S``.
    """
    f = np.atleast_1d(np.asarray(f_hz, dtype=float))
    Gf, Kf = design.plant.freqresp(f), design.K.freqresp(f)
    L = -Gf @ Kf
    S = np.linalg.inv(np.eye(Gf.shape[1]) + L)
    T = np.eye(Gf.shape[1]) - S
    sv = {"G": Gf, "G_s": design.shaped.freqresp(f), "K": Kf, "K_inf": design.K_inf.freqresp(f),
          "L": L, "S": S, "T": T}
    return {"f_hz": f, **{k: np.linalg.svd(v, compute_uv=False) for k, v in sv.items()}}


def margin_sweep(plant, W1=None, W2=None, margins=(0.01, 0.03, 0.1, 0.3, 1.0), route: str | None = None
                 ) -> dict[str, np.ndarray]:
    """Achieved against claimed stability margin over a range of ``margin`` (design plot data).

    Parameters
    ----------
    plant, W1, W2, route
        As :func:`loop_shaping_design`.
    margins : sequence of float
        Values of ``margin`` (``γ = (1 + margin)γ_min``).

    Returns
    -------
    dict of ndarray
        ``"margin"``, ``"epsilon_max"`` (``1/γ_min``), ``"epsilon_claimed"`` (``1/γ``),
        ``"epsilon_achieved"`` (``b(G_s, K_∞)``).
    """
    rows = []
    for mg in margins:
        d = loop_shaping_design(plant, W1, W2, mg, route)
        rows.append((mg, d.epsilon_max, d.epsilon_claimed, d.achieved_margin()))
    cols = np.array(rows).T
    return dict(zip(("margin", "epsilon_max", "epsilon_claimed", "epsilon_achieved"), cols, strict=True))


def band_damping(poles, f_lo: float, f_hi: float, dt: float = 0.0) -> float:
    """Smallest damping ratio of the poles whose natural frequency is in ``[f_lo, f_hi]`` Hz (1 if none).

    Parameters
    ----------
    poles : array_like
        Poles (rad/s, or z when ``dt > 0``).
    f_lo, f_hi : float
        Band, Hz.
    dt : float
        Sampling period, s.
    """
    f, z = modal_damping(poles, dt)
    sel = (f >= f_lo) & (f <= f_hi)
    return float(z[sel].min()) if np.any(sel) else 1.0


