r"""The H∞ loop-shaping routes compared on the loop they will run in, and SLICOT as a second solver.

Each route of :func:`pkmctl.control.glover_mcfarlane.loop_shaping_design` (continuous, Tustin, direct
discrete, w-plane) is synthesised with SciPy and, where installed, with SLICOT (SB10FD, SB10DD, and
SB10AD through python-control's ``hinfsyn``, on the generalised plant of the four-block problem
``‖[I; K](I − G_s K)⁻¹ [I, G_s]‖∞``), then verified in discrete time on the zero-order-hold plant:
closed-loop poles, the achieved margin ``b(G, K)`` against the claim ``1/γ``, and the band damping.

Numerics, measured on a 30 Hz mode (ζ = 0.02) behind the 1 kHz amplifier at 2 kHz
(:func:`compare_routes`): SciPy and SLICOT (SB10FD, SB10DD, and SB10AD through python-control's
``hinfsyn``, whose γ iteration lands on γ_min to 1e-8) give the same γ_min and the same achieved
margins to 1e-7 on a balanced realisation, which :func:`loop_shaping_design` uses by default. On a
companion-form realisation the Riccati solutions have condition numbers of 1e12; SciPy still
delivers (its solvers balance the Hamiltonian / symplectic pencil), SB10DD misses its own claim by
4 %. The Tustin route meets the continuous claim only for moderate weights and margins: it loses
8 % of ε at margin 1e-4, 29 % with a ten times stronger weight at margin 0.01, and the loop is
unstable with a fifty times stronger one; the direct discrete and w-plane routes meet their claims
in all these cases, the DARE route with a third-Riccati condition number growing as 1/margin.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from pkmctl.control.coprime_factors import RiccatiReport, ncf_controller, ncf_riccati
from pkmctl.control.glover_mcfarlane import band_damping, loop_shaping_design, shaping_weights
from pkmctl.lti import (
    TS_DEFAULT,
    StateSpace,
    as_state_space,
    c2d,
    closed_loop_poles,
    four_block,
    series,
    stability_margin,
)

__all__ = ["RouteResult", "compare_routes", "ncf_generalized_plant", "slycot_controller"]


def ncf_generalized_plant(shaped) -> StateSpace:
    """The generalised plant whose lower LFT with ``K`` is :func:`four_block`.

    Inputs ``[w_1 (p), w_2 (m), u (m)]``, outputs ``[y (p), u (m), y (p)]``:
    ``ẋ = Ax + B(w_2 + u)``, ``y = Cx + w_1 + D(w_2 + u)``. For SLICOT's general H∞ routines
    (SB10FD, SB10AD, SB10DD), which have no loop-shaping entry in slycot 0.7.1.

    Parameters
    ----------
    shaped : StateSpace
        Shaped plant.
    """
    Gs = as_state_space(shaped)
    A, B, C, D = Gs.A, Gs.B, Gs.C, Gs.D
    p, m = Gs.shape
    n = Gs.n_states
    Bp = np.hstack([np.zeros((n, p)), B, B])
    Cp = np.vstack([C, np.zeros((m, n)), C])
    Dy = np.hstack([np.eye(p), D, D])
    Dp = np.vstack([Dy, np.hstack([np.zeros((m, p + m)), np.eye(m)]), Dy])
    return StateSpace(A, Bp, Cp, Dp, Gs.dt)


def slycot_controller(shaped, gamma: float | None = None) -> tuple[StateSpace, float, np.ndarray]:
    """``K_∞`` of the shaped plant from SLICOT (requires slycot; python-control for ``gamma=None``).

    Continuous: SB10FD at ``gamma``, or python-control's ``hinfsyn`` (SB10AD, γ iteration to the
    optimum) when ``gamma`` is None. Discrete: SB10DD at ``gamma``.

    Parameters
    ----------
    shaped : StateSpace
        Shaped plant.
    gamma : float, optional
        Performance level; None: search the optimum (continuous only).

    Returns
    -------
    K : StateSpace
        Positive-feedback controller.
    gamma : float
        The level used or found.
    rcond : ndarray
        SLICOT's reciprocal condition estimates (the last two: the X and Z Riccati equations).
    """
    import slycot

    Gs = as_state_space(shaped)
    P = ncf_generalized_plant(Gs)
    p, m = Gs.shape
    dims = (P.n_states, p + 2 * m, 2 * p + m, m, p)
    if gamma is None:
        if Gs.is_discrete:
            raise ValueError("the optimal-γ search (SB10AD) is continuous-time only")
        import control

        K, _, g, rcond = control.hinfsyn(control.ss(P.A, P.B, P.C, P.D), p, m)
        return as_state_space(K, 0.0), float(g), np.asarray(rcond)
    if Gs.is_discrete:
        out = slycot.sb10dd(*dims, gamma, P.A, P.B, P.C, P.D)
        return StateSpace(*out[1:5], dt=Gs.dt), float(gamma), np.asarray(out[-1])
    Ak, Bk, Ck, Dk, rcond = slycot.sb10fd(*dims, gamma, P.A, P.B, P.C, P.D)
    return StateSpace(Ak, Bk, Ck, Dk), float(gamma), np.asarray(rcond)


@dataclass(frozen=True)
class RouteResult:
    """One design route verified on the loop it will run in.

    Parameters
    ----------
    route : str
        ``"continuous"``, ``"tustin"``, ``"discrete"`` or ``"w-plane"``.
    solver : str
        ``"scipy"`` (this module), ``"slycot sb10fd"``, ``"slycot sb10dd"``, ``"python-control hinfsyn"``.
    gamma_min : float
        ``γ_min`` the route computed (continuous for ``"continuous"`` and ``"tustin"``).
    gamma : float
        Level synthesised for.
    epsilon_claimed : float
        ``1/γ``.
    epsilon_achieved : float
        ``b(G_s, K_∞)`` on the loop verified: continuous for ``"continuous"``, the zero-order-hold
        shaped plant ``W_2 G_zoh W_1d`` for the others. 0 if unstable.
    stable : bool
        Closed-loop poles in the left half-plane / unit disc.
    mode_damping : float
        Smallest closed-loop damping ratio in the band of the mode (``[f/3, 3f]``).
    riccati : tuple of RiccatiReport
        SciPy Riccati diagnostics (empty for SLICOT routes).
    rcond : tuple of float
        SLICOT's reciprocal condition estimates (empty for SciPy routes).
    seconds : float
        Synthesis wall time, s.
    error : str
        Why the route failed, or ``""``.
    """

    route: str
    solver: str
    gamma_min: float
    gamma: float
    epsilon_claimed: float
    epsilon_achieved: float
    stable: bool
    mode_damping: float
    riccati: tuple[RiccatiReport, ...] = ()
    rcond: tuple[float, ...] = ()
    seconds: float = 0.0
    error: str = ""

    @property
    def shortfall(self) -> float:
        """Relative shortfall of the achieved margin below the claim (≤ 0 when the claim holds)."""
        return 1.0 - self.epsilon_achieved / self.epsilon_claimed


def _verify(route, solver, Gs, K_inf, gmin, gamma, f_mode, dt_poles, t0, **kw) -> RouteResult:
    seconds = time.perf_counter() - t0
    poles = closed_loop_poles(Gs, K_inf)
    stable = four_block(Gs, K_inf).is_stable()
    b = stability_margin(Gs, K_inf) if stable else 0.0
    zeta = band_damping(poles, f_mode / 3, 3 * f_mode, dt_poles)
    return RouteResult(route, solver, gmin, gamma, 1 / gamma, b, stable, zeta, seconds=seconds, **kw)


def _failed(route, solver, exc) -> RouteResult:
    return RouteResult(route, solver, math.nan, math.nan, math.nan, 0.0, False, math.nan,
                       error=f"{type(exc).__name__}: {exc}")


def compare_routes(plant, W1, W2=None, Ts: float = TS_DEFAULT, margin: float = 0.1,
                   f_mode_hz: float = 30.0, slycot: bool = True, balance: bool = True) -> list[RouteResult]:
    """Design the same loop by every route and verify each on the loop it will run in.

    Routes: continuous (SciPy; SLICOT SB10FD at the same γ; python-control ``hinfsyn`` at its
    own optimal γ), continuous then Tustin prewarped at ``f_mode_hz`` (SciPy and SB10FD
    controllers), direct discrete on ``W_2 G_zoh W_1d`` (SciPy DAREs; SLICOT SB10DD) and w-plane.
    ``W_1d`` is ``W_1`` by Tustin prewarped at the mode, in every discrete route.

    Parameters
    ----------
    plant : StateSpace
        Continuous plant ``G``.
    W1 : StateSpace
        Continuous pre-compensator.
    W2 : float or array_like, optional
        Static post-compensator.
    Ts : float
        Sampling period, s.
    margin : float
        ``γ = (1 + margin)γ_min`` in every route.
    f_mode_hz : float
        Frequency of the mode, Hz: prewarping and the band of the damping figure.
    slycot : bool
        Include the SLICOT routes (needs slycot and python-control).
    balance : bool
        Every route works on the balanced realisations of the shaped plants; False: on the
        realisations of the cascade ``W_2 G W_1`` as given.
    """
    G = as_state_space(plant)
    W1c, W2s = shaping_weights(G, W1, W2)
    Gs = series(W1c, G, W2s)
    Gsd = series(c2d(W1c, Ts, "tustin", f_mode_hz), c2d(G, Ts, "zoh"), W2s)
    Gs, Gsd = (Gs.balanced(), Gsd.balanced()) if balance else (Gs, Gsd)
    out = []

    def run(route, solver, fn):
        t0 = time.perf_counter()
        try:
            out.append(fn(t0))
        except Exception as exc:  # a route that fails is a result, not the end of the comparison
            out.append(_failed(route, solver, exc))

    def scipy_continuous():
        ric = ncf_riccati(Gs)
        g = (1 + margin) * ric.gamma_min
        return ric, g, ncf_controller(Gs, g, ric)

    def cont(t0):
        ric, g, K = scipy_continuous()
        return _verify("continuous", "scipy", Gs, K, ric.gamma_min, g, f_mode_hz, 0.0, t0,
                       riccati=ric.reports)

    def tustin(t0):
        ric, g, K = scipy_continuous()
        Kd = c2d(K, Ts, "tustin", f_mode_hz)
        return _verify("tustin", "scipy", Gsd, Kd, ric.gamma_min, g, f_mode_hz, Ts, t0, riccati=ric.reports)

    def disc(t0):
        d = loop_shaping_design(Gsd, None, None, margin, "discrete", balance=False)
        return _verify("discrete", "scipy", Gsd, d.K_inf, d.gamma_min, d.gamma, f_mode_hz, Ts, t0,
                       riccati=d.reports)

    def wplane(t0):
        d = loop_shaping_design(Gsd, None, None, margin, "w-plane", balance=False)
        return _verify("w-plane", "scipy", Gsd, d.K_inf, d.gamma_min, d.gamma, f_mode_hz, Ts, t0,
                       riccati=d.reports)

    run("continuous", "scipy", cont)
    run("tustin", "scipy", tustin)
    run("discrete", "scipy", disc)
    run("w-plane", "scipy", wplane)
    if slycot:
        _slycot_routes(Gs, Gsd, Ts, margin, f_mode_hz, run)
    return out


def _slycot_routes(Gs, Gsd, Ts, margin, f_mode_hz, run) -> None:
    """Run the SLICOT routes of :func:`compare_routes` through ``run``."""

    def sb10fd(t0):
        gmin = ncf_riccati(Gs).gamma_min
        K, g, rc = slycot_controller(Gs, (1 + margin) * gmin)
        return _verify("continuous", "slycot sb10fd", Gs, K, gmin, g, f_mode_hz, 0.0, t0, rcond=tuple(rc))

    def hinfsyn(t0):
        K, g, rc = slycot_controller(Gs, None)
        return _verify("continuous", "python-control hinfsyn", Gs, K, g, g, f_mode_hz, 0.0, t0,
                       rcond=tuple(rc))

    def tustin(t0):
        gmin = ncf_riccati(Gs).gamma_min
        K, g, rc = slycot_controller(Gs, (1 + margin) * gmin)
        Kd = c2d(K, Ts, "tustin", f_mode_hz)
        return _verify("tustin", "slycot sb10fd", Gsd, Kd, gmin, g, f_mode_hz, Ts, t0, rcond=tuple(rc))

    def sb10dd(t0):
        gmin = ncf_riccati(Gsd).gamma_min
        K, g, rc = slycot_controller(Gsd, (1 + margin) * gmin)
        return _verify("discrete", "slycot sb10dd", Gsd, K, gmin, g, f_mode_hz, Ts, t0, rcond=tuple(rc))

    for route, solver, fn in (("continuous", "slycot sb10fd", sb10fd),
                              ("continuous", "python-control hinfsyn", hinfsyn),
                              ("tustin", "slycot sb10fd", tustin), ("discrete", "slycot sb10dd", sb10dd)):
        run(route, solver, fn)


