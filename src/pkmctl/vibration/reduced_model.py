r"""Identification of a low-order model from an input/output experiment (the paper's section 7.2).

The experiment of the piezo loop: the amplifier input voltage ``u`` (V) is excited, the platform
acceleration ``y`` (m/s²) is sampled at ``f_s`` (2 kHz), the input held between samples (zero-order
hold). Three steps:

1. **Excitation.** A periodic PRBS — a maximum-length sequence (``scipy.signal.max_len_seq``, the
   register seeded) of ``2^b − 1`` bits, each held ``h`` samples, flat to about ``0.44 f_s/h`` —
   or a logarithmic chirp (``scipy.signal.chirp``). Repeating either whole periods makes the
   estimate below leakage-free.
2. **Empirical frequency response.** With a periodic excitation of period ``N`` samples, the first
   period(s) (transient) are dropped and the DFTs of the ``P`` remaining periods are averaged at
   the excited harmonics, ``Ĝ(f_k) = Ȳ(f_k)/Ū(f_k)``, with the standard deviation of the mean
   from the period-to-period scatter (Pintelon & Schoukens 2012, *System Identification: A
   Frequency Domain Approach*, 2nd ed., §2.4). Otherwise the Welch H1 estimate
   ``Ĝ = S_uy/S_uu`` with the coherence ``γ² = |S_uy|²/(S_uu S_yy)`` and
   ``std Ĝ ≈ |Ĝ| sqrt((1 − γ²)/(2 n_d γ²))`` (Bendat & Piersol 2010, *Random Data*, 4th ed.,
   §9.2), or the plain ETFE ``Y(f)/U(f)`` of the record (Ljung 1999, *System Identification*,
   §6.3).
3. **Low-order fit.** The model is a sum of lightly damped modes, optional real poles and a
   feedthrough::

       G(s) = d + Σ_i (b_i1 s + b_i0)/(s² + 2ζ_i ω_i s + ω_i²) + Σ_j r_j/(s + a_j)

   fitted by nonlinear least squares in the frequency domain with variable projection (Golub &
   Pereyra 1973, SIAM J. Numer. Anal. 10(2)): for fixed poles ``(ω_i, ζ_i, a_j)`` the residues and
   ``d`` solve a linear least-squares problem, and ``scipy.optimize.least_squares`` (trust region
   with bounds) moves the poles. The data come from a sampled experiment, so by default each
   basis function is evaluated through its exact zero-order-hold discretisation at
   ``z = e^{jωT}`` (``Φ = e^{AT}``, ``Γ = A⁻¹(Φ − I)B``): the fitted continuous model reproduces
   the measured sampled response without the half-sample delay bias of the hold. The cost is
   weighted by ``1/std Ĝ`` when the estimate has one (maximum likelihood for Gaussian errors),
   else by ``1/|Ĝ|`` (relative error).

The result is a continuous state-space model ``(A, B, C, D)`` in real modal form (one 2×2 block
``[[σ, ω_d], [−ω_d, σ]]`` per mode, ``σ = −ζω``, ``ω_d = ω sqrt(1 − ζ²)``) with the identified
frequencies and damping ratios and the relative error over the band, ready for
:mod:`pkmctl.control.glover_mcfarlane`. Single input, single output.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
from scipy.optimize import least_squares

from pkmctl.compiler import kernel
from pkmctl.errors import IdentificationError

__all__ = [
    "FrequencyResponse", "ModalFit", "fit_modal_model", "frequency_response", "identify", "initial_modes",
    "log_chirp", "modal_model", "prbs", "simulate_experiment"
]

# --------------------------------------------------------------------------------------------
# Excitation signals and the simulated experiment
# --------------------------------------------------------------------------------------------


def prbs(n_bits: int = 12, hold: int = 4, periods: int = 1, amplitude: float = 1.0, seed: int = 0
         ) -> np.ndarray:
    """A periodic pseudo-random binary sequence (maximum-length), ``±amplitude``.

    Parameters
    ----------
    n_bits : int
        Register length ``b``: ``2^b − 1`` bits per period.
    hold : int
        Samples per bit ``h``; the spectrum is flat within 3 dB up to about ``0.44 f_s/h``.
    periods : int
        Number of periods (one more than used, to discard the transient).
    amplitude : float
        Level, V.
    seed : int
        Seed of the register's initial state (the sequence is a circular shift of the MLS).
    """
    from scipy import signal
    if not (2 <= n_bits <= 32 and hold >= 1 and periods >= 1):
        raise ValueError("need 2 ≤ n_bits ≤ 32, hold ≥ 1 and periods ≥ 1")
    state = np.random.default_rng(seed).integers(0, 2, n_bits)
    state[0] = 1 if not state.any() else state[0]
    bits = signal.max_len_seq(n_bits, state=state)[0]
    one = np.repeat(2.0 * bits - 1.0, hold) * amplitude
    return np.tile(one, periods)


def log_chirp(fs: float, duration: float, f0: float, f1: float, amplitude: float = 1.0,
              periods: int = 1) -> np.ndarray:
    """A logarithmic swept sine from ``f0`` to ``f1`` Hz, starting at zero, repeated ``periods`` times.

    Parameters
    ----------
    fs : float
        Sampling rate, Hz.
    duration : float
        Length of one sweep, s (rounded to whole samples).
    f0, f1 : float
        Start and end frequencies, Hz (``0 < f0 < f1 < fs/2``).
    amplitude : float
        Amplitude, V.
    periods : int
        Number of repetitions (periodic excitation: see :func:`frequency_response`).
    """
    from scipy import signal
    if not (0 < f0 < f1 < fs / 2):
        raise ValueError(f"need 0 < f0 < f1 < fs/2, got f0={f0}, f1={f1}, fs={fs}")
    n = int(round(duration * fs))
    t = np.arange(n) / fs
    one = amplitude * signal.chirp(t, f0, t[-1], f1, method="logarithmic", phi=-90.0)
    return np.tile(one, periods)


def simulate_experiment(system, u, fs: float, noise_rms: float = 0.0, seed: int = 0) -> np.ndarray:
    """The sampled output of a continuous SISO system driven by ``u`` through a zero-order hold.

    Exact discretisation (``scipy.signal.cont2discrete``, ZOH) run in state space from a zero
    state (compiled loop), plus white Gaussian measurement noise.

    Parameters
    ----------
    system : tuple or object with A, B, C, D
        Continuous model (e.g. :func:`modal_model`), V → m/s².
    u : array_like
        Input samples, V.
    fs : float
        Sampling rate, Hz.
    noise_rms : float
        Standard deviation of the measurement noise, m/s².
    seed : int
        Seed of the noise.
    """
    from scipy import signal
    A, B, C, D = _abcd(system)
    Ad, Bd, Cd, Dd, _ = signal.cont2discrete((A, B, C, D), 1.0 / fs, method="zoh")
    y = _run_siso(np.ascontiguousarray(Ad), np.ascontiguousarray(Bd[:, 0]), np.ascontiguousarray(Cd[0]),
                  float(Dd[0, 0]), np.ascontiguousarray(u, dtype=float))
    return y + noise_rms * np.random.default_rng(seed).standard_normal(y.shape)


@kernel
def _run_siso(A, b, c, d, u):
    """``y_k = c·x_k + d u_k``, ``x_{k+1} = A x_k + b u_k`` from ``x_0 = 0``."""
    n = b.shape[0]
    x = np.zeros(n)
    xn = np.zeros(n)
    y = np.empty(u.shape[0])
    for k in range(u.shape[0]):
        acc = d * u[k]
        for i in range(n):
            acc += c[i] * x[i]
        y[k] = acc
        for i in range(n):
            s = b[i] * u[k]
            for j in range(n):
                s += A[i, j] * x[j]
            xn[i] = s
        for i in range(n):
            x[i] = xn[i]
    return y


def _abcd(system):
    if isinstance(system, tuple):
        return tuple(np.atleast_2d(np.asarray(m, dtype=float)) for m in system)
    return tuple(np.atleast_2d(np.asarray(getattr(system, k), dtype=float)) for k in "ABCD")


# --------------------------------------------------------------------------------------------
# Empirical frequency response
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FrequencyResponse:
    """An estimated frequency response.

    Parameters
    ----------
    f_hz : ndarray
        Frequencies, Hz.
    response : ndarray
        Complex ``Ĝ(f)``, output unit per input unit (m/s² per V).
    fs : float
        Sampling rate of the experiment, Hz.
    std : ndarray or None
        Standard deviation of ``Ĝ`` (same unit), when the method gives one.
    coherence : ndarray or None
        Magnitude-squared coherence (Welch only).
    method : str
        ``"periodic"``, ``"welch"`` or ``"etfe"``.
    """

    f_hz: np.ndarray
    response: np.ndarray
    fs: float
    std: np.ndarray | None = None
    coherence: np.ndarray | None = None
    method: str = ""

    def band(self, f_lo: float, f_hi: float) -> FrequencyResponse:
        """The estimate restricted to ``[f_lo, f_hi]`` Hz.

        Parameters
        ----------
        f_lo, f_hi : float
            Band edges (Hz).
        """
        sel = (self.f_hz >= f_lo) & (self.f_hz <= f_hi)
        if np.count_nonzero(sel) < 4:
            raise IdentificationError(f"fewer than 4 frequencies in the band [{f_lo}, {f_hi}] Hz")
        pick = (lambda a: None if a is None else a[sel])  # noqa: E731
        return FrequencyResponse(self.f_hz[sel], self.response[sel], self.fs, pick(self.std),
                                 pick(self.coherence), self.method)


def frequency_response(u, y, fs: float, period: int | None = None, transient_periods: int = 1,
                       method: str | None = None, nperseg: int | None = None) -> FrequencyResponse:
    """The empirical frequency response of an experiment (module docstring, step 2).

    Parameters
    ----------
    u, y : array_like
        Input (V) and output (m/s²) samples.
    fs : float
        Sampling rate, Hz.
    period : int, optional
        Samples per period of a periodic excitation: selects the ``"periodic"`` method.
    transient_periods : int
        Periods discarded at the start (periodic method).
    method : str, optional
        ``"periodic"`` (needs ``period``), ``"welch"`` or ``"etfe"``; default ``"periodic"`` if
        ``period`` is given, else ``"welch"``.
    nperseg : int, optional
        Welch segment length (Hann window, 50 % overlap); default ``len(u)//8``.
    """
    u, y = np.asarray(u, dtype=float), np.asarray(y, dtype=float)
    if u.shape != y.shape or u.ndim != 1:
        raise ValueError("u and y must be 1-D arrays of the same length")
    method = method or ("periodic" if period else "welch")
    if method == "periodic":
        if not period:
            raise ValueError("the periodic method needs the period (samples)")
        return _periodic(u, y, fs, int(period), transient_periods)
    if method == "welch":
        return _welch(u, y, fs, nperseg or len(u) // 8)
    if method == "etfe":
        U, Y = np.fft.rfft(u), np.fft.rfft(y)
        f = np.fft.rfftfreq(len(u), 1 / fs)
        keep = (np.abs(U) > 1e-9 * np.abs(U).max()) & (f > 0)
        return FrequencyResponse(f[keep], Y[keep] / U[keep], fs, method="etfe")
    raise ValueError(f"method must be 'periodic', 'welch' or 'etfe', got {method!r}")


def _periodic(u, y, fs, N, skip) -> FrequencyResponse:
    P = len(u) // N - skip
    if P < 2:
        raise IdentificationError(f"need at least {skip + 2} whole periods of {N} samples, "
                                  f"got {len(u) / N:.2f}")
    seg = slice(skip * N, (skip + P) * N)
    U = np.fft.rfft(u[seg].reshape(P, N), axis=1)
    Y = np.fft.rfft(y[seg].reshape(P, N), axis=1)
    Um = U.mean(axis=0)
    f = np.fft.rfftfreq(N, 1 / fs)
    keep = (np.abs(Um) > 1e-6 * np.abs(Um).max()) & (f > 0)
    G = Y[:, keep] / U[:, keep]
    Gm = Y[:, keep].mean(axis=0) / Um[keep]
    std = np.std(G, axis=0, ddof=1) / math.sqrt(P)
    return FrequencyResponse(f[keep], Gm, fs, std, None, "periodic")


def _welch(u, y, fs, nperseg) -> FrequencyResponse:
    from scipy import signal
    f, Suu = signal.welch(u, fs, nperseg=nperseg)
    _, Suy = signal.csd(u, y, fs, nperseg=nperseg)
    _, Syy = signal.welch(y, fs, nperseg=nperseg)
    keep = (Suu > 1e-12 * Suu.max()) & (f > 0)
    G = Suy[keep] / Suu[keep]
    coh = np.abs(Suy[keep]) ** 2 / (Suu[keep] * Syy[keep])
    n_d = max(1, 2 * len(u) // nperseg - 1)
    std = np.abs(G) * np.sqrt((1 - np.minimum(coh, 1 - 1e-12)) / (2 * n_d * np.maximum(coh, 1e-12)))
    return FrequencyResponse(f[keep], G, fs, std, coh, "welch")


# --------------------------------------------------------------------------------------------
# Modal model, its basis functions and the fit
# --------------------------------------------------------------------------------------------


def modal_model(frequencies_hz, damping, numerators, feedthrough: float = 0.0, real_poles=(),
                real_residues=()) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(A, B, C, D)`` of ``d + Σ (b_1 s + b_0)/(s² + 2ζω s + ω²) + Σ r/(s + a)`` in real modal form.

    Parameters
    ----------
    frequencies_hz, damping : array_like
        Natural frequency (Hz) and damping ratio (< 1) of each mode.
    numerators : array_like
        ``(b_1, b_0)`` per mode, shape ``(n, 2)``: output unit·s⁻¹ and output unit·s⁻² per input
        unit.
    feedthrough : float
        ``d``.
    real_poles, real_residues : array_like
        ``a_j`` (rad/s, > 0) and ``r_j`` of the first-order terms.
    """
    w = 2 * np.pi * np.atleast_1d(np.asarray(frequencies_hz, dtype=float))
    z = np.atleast_1d(np.asarray(damping, dtype=float))
    num = np.asarray(numerators, dtype=float).reshape(len(w), 2)
    if np.any(z >= 1) or np.any(z <= -1):
        raise ValueError("modal form needs |ζ| < 1")
    blocks, Bs, Cs = [], [], []
    for wi, zi, (b1, b0) in zip(w, z, num, strict=True):
        s, wd = -zi * wi, wi * math.sqrt(1 - zi * zi)
        c = np.array([(b0 + b1 * s) / wd, b1])
        beta = math.sqrt(max(float(np.linalg.norm(c)), 1e-300))
        blocks.append(np.array([[s, wd], [-wd, s]]))
        Bs.append(np.array([0.0, beta]))
        Cs.append(c / beta)
    for a, r in zip(np.atleast_1d(real_poles), np.atleast_1d(real_residues), strict=True):
        beta = math.sqrt(max(abs(float(r)), 1e-300))
        blocks.append(np.array([[-float(a)]]))
        Bs.append(np.array([beta]))
        Cs.append(np.array([float(r) / beta]))
    A = sla.block_diag(*blocks) if blocks else np.zeros((0, 0))
    B = np.concatenate(Bs).reshape(-1, 1) if Bs else np.zeros((0, 1))
    C = np.concatenate(Cs).reshape(1, -1) if Cs else np.zeros((1, 0))
    return A, B, C, np.array([[float(feedthrough)]])


def _mode_basis(w, z, f_hz, T) -> np.ndarray:
    """Responses of ``1/Δ`` and ``s/Δ``, ``Δ = s² + 2ζωs + ω²``, at ``f_hz``; ZOH-sampled if T > 0."""
    s = 2j * np.pi * f_hz
    if T <= 0:
        d = s * s + 2 * z * w * s + w * w
        return np.stack([1 / d, s / d], axis=1)
    A = np.array([[0.0, 1.0], [-w * w, -2 * z * w]])
    return _zoh_basis(A, np.array([0.0, 1.0]), np.eye(2), s, T)


def _real_basis(a, f_hz, T) -> np.ndarray:
    """Response of ``1/(s + a)`` at ``f_hz``; ZOH-sampled if T > 0."""
    s = 2j * np.pi * f_hz
    if T <= 0:
        return (1 / (s + a))[:, None]
    return _zoh_basis(np.array([[-a]]), np.array([1.0]), np.eye(1), s, T)


def _zoh_basis(A, b, Cs, s, T) -> np.ndarray:
    """``C_i (zI − Φ)⁻¹ Γ`` for each row ``C_i`` of ``Cs``, ``z = e^{sT}``, the exact ZOH of ``(A, b)``."""
    n = A.shape[0]
    M = sla.expm(np.block([[A, b[:, None]], [np.zeros((1, n + 1))]]) * T)
    Phi, Gam = M[:n, :n], M[:n, n]
    zI = np.exp(s * T)[:, None, None] * np.eye(n) - Phi
    x = np.linalg.solve(zI, np.broadcast_to(Gam, (len(s), n))[..., None])[..., 0]
    return x @ Cs.T


@dataclass(frozen=True)
class ModalFit:
    """An identified low-order model and its quality.

    Parameters
    ----------
    frequencies_hz, damping : ndarray
        Identified natural frequencies (Hz, ascending) and damping ratios of the modes.
    numerators : ndarray
        ``(b_1, b_0)`` per mode.
    real_poles, real_residues : ndarray
        First-order terms ``r/(s + a)`` (``a`` in rad/s).
    feedthrough : float
        ``d``.
    A, B, C, D : ndarray
        Continuous state-space model (real modal form), input V, output m/s².
    f_hz : ndarray
        Frequencies of the fit, Hz.
    measured, fitted : ndarray
        Estimated and model responses there (the model's ZOH response if fitted with the hold).
    relative_error : float
        ``‖Ĝ − G‖₂/‖Ĝ‖₂`` over the band (unweighted).
    max_relative_error : float
        ``max |Ĝ − G|/|Ĝ|`` over the band.
    hold : str
        ``"zoh"`` or ``"none"``.
    """

    frequencies_hz: np.ndarray
    damping: np.ndarray
    numerators: np.ndarray
    real_poles: np.ndarray
    real_residues: np.ndarray
    feedthrough: float
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    f_hz: np.ndarray
    measured: np.ndarray
    fitted: np.ndarray
    relative_error: float
    max_relative_error: float
    hold: str

    @property
    def abcd(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(A, B, C, D)``."""
        return self.A, self.B, self.C, self.D

    def freqresp(self, f_hz) -> np.ndarray:
        """Continuous frequency response of the model at ``f_hz`` (Hz), complex.

        Parameters
        ----------
        f_hz : float or array_like
            Frequencies (Hz).
        """
        s = 2j * np.pi * np.atleast_1d(np.asarray(f_hz, dtype=float))
        n = self.A.shape[0]
        x = np.linalg.solve(s[:, None, None] * np.eye(n) - self.A,
                            np.broadcast_to(self.B[:, 0], (s.size, n))[..., None])[..., 0]
        return x @ self.C[0] + self.D[0, 0]


def initial_modes(fr: FrequencyResponse, n_modes: int) -> tuple[np.ndarray, np.ndarray]:
    """Peak-picking guesses of the modes: the ``n_modes`` most prominent peaks of ``|Ĝ|``.

    Peaks of ``log|Ĝ|`` smoothed by a running mean over 1 % of the points (at least 5), ranked
    by prominence; damping from the half-power bandwidth ``Δf/(2f)``, clipped to [0.002, 0.3].

    Parameters
    ----------
    fr : FrequencyResponse
        Estimate, restricted to the band of interest.
    n_modes : int
        Number of modes wanted.
    """
    from scipy import signal
    width = max(5, fr.f_hz.size // 100) | 1
    mag = np.exp(np.convolve(np.log(np.abs(fr.response)), np.ones(width) / width, mode="same"))
    peaks, props = signal.find_peaks(np.log(mag), prominence=0.0)
    if peaks.size < n_modes:
        raise IdentificationError(f"found {peaks.size} peaks of |G| for {n_modes} modes: give initial_hz")
    top = np.sort(peaks[np.argsort(props["prominences"])[::-1][:n_modes]])
    zeta = []
    for i in top:
        half = mag[i] / math.sqrt(2)
        lo = i - np.argmax(mag[i::-1] < half) if np.any(mag[:i + 1] < half) else 0
        hi = i + np.argmax(mag[i:] < half) if np.any(mag[i:] < half) else len(mag) - 1
        zeta.append((fr.f_hz[hi] - fr.f_hz[lo]) / (2 * fr.f_hz[i]))
    return fr.f_hz[top], np.clip(np.array(zeta), 0.002, 0.3)


class _Projection:
    """Variable projection: poles → weighted residual after the linear solve for residues and d."""

    def __init__(self, fr, n_modes, n_real, T, weights, feedthrough):
        self.f, self.G, self.T = fr.f_hz, fr.response, T
        self.n, self.r, self.w, self.d = n_modes, n_real, weights, feedthrough

    def basis(self, theta) -> np.ndarray:
        w, z = np.exp(theta[:self.n]), theta[self.n:2 * self.n]
        a = np.exp(theta[2 * self.n:])
        cols = [_mode_basis(wi, zi, self.f, self.T) for wi, zi in zip(w, z, strict=True)]
        cols += [_real_basis(ai, self.f, self.T) for ai in a]
        if self.d:
            cols.append(np.ones((self.f.size, 1)))
        return np.hstack(cols)

    def solve(self, theta) -> tuple[np.ndarray, np.ndarray]:
        Phi = self.basis(theta) * self.w[:, None]
        M = np.vstack([Phi.real, Phi.imag])
        h = np.concatenate([(self.G * self.w).real, (self.G * self.w).imag])
        scale = np.linalg.norm(M, axis=0)
        scale[scale == 0] = 1.0
        c = np.linalg.lstsq(M / scale, h, rcond=None)[0] / scale
        return c, M @ c - h

    def residual(self, theta) -> np.ndarray:
        return self.solve(theta)[1]


def fit_modal_model(fr: FrequencyResponse, n_modes: int, band_hz: tuple[float, float] | None = None,
                    n_real: int = 0, hold: str = "zoh", initial_hz=None, initial_damping=None,
                    weights=None, feedthrough: bool = True) -> ModalFit:
    """Fit ``d + Σ modes + Σ real poles`` to an estimated frequency response (module docstring).

    Parameters
    ----------
    fr : FrequencyResponse
        The estimate (:func:`frequency_response`).
    n_modes : int
        Number of lightly damped modes.
    band_hz : (float, float), optional
        Frequencies used, Hz; default all.
    n_real : int
        Number of real poles (e.g. 1 for the amplifier's first-order lag).
    hold : str
        ``"zoh"``: the data are a sampled experiment with a held input (exact ZOH basis);
        ``"none"``: the data are a continuous frequency response.
    initial_hz, initial_damping : array_like, optional
        Starting modes; default :func:`initial_modes`.
    weights : array_like, optional
        Weights of the frequencies; default ``1/std`` if ``fr`` has one, else ``1/|Ĝ|``.
    feedthrough : bool
        Fit ``d``; False forces a strictly proper model (``d = 0``), e.g. when the amplifier's lag
        is modelled by a real pole, as the discrete loop-shaping route needs.
    """
    data = fr.band(*band_hz) if band_hz else fr
    if hold not in ("zoh", "none"):
        raise ValueError(f"hold must be 'zoh' or 'none', got {hold!r}")
    w0, z0 = _starting_modes(data, n_modes, initial_hz, initial_damping)
    proj = _Projection(data, n_modes, n_real, 1.0 / data.fs if hold == "zoh" else 0.0,
                       _weights(data, weights), feedthrough)
    f_hi = data.f_hz.max()
    a0 = 2 * np.pi * f_hi * np.geomspace(2.0, 8.0, n_real) if n_real else np.zeros(0)
    theta0 = np.concatenate([np.log(2 * np.pi * w0), z0, np.log(a0) if n_real else []])
    lo = np.concatenate([np.log(2 * np.pi * w0 / 1.5), np.full(n_modes, 1e-4),
                         np.full(n_real, math.log(2 * np.pi * data.f_hz.min() / 10))])
    hi = np.concatenate([np.log(2 * np.pi * w0 * 1.5), np.full(n_modes, 0.9),
                         np.full(n_real, math.log(2 * np.pi * data.fs * 50))])
    sol = least_squares(proj.residual, np.clip(theta0, lo + 1e-9, hi - 1e-9), bounds=(lo, hi),
                        x_scale="jac", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=2000)
    return _assemble(data, proj, sol.x, hold)


def _starting_modes(data, n_modes, initial_hz, initial_damping):
    if initial_hz is None:
        return initial_modes(data, n_modes)
    f = np.atleast_1d(np.asarray(initial_hz, dtype=float))
    if f.size != n_modes:
        raise ValueError(f"initial_hz has {f.size} entries for {n_modes} modes")
    z = np.full(n_modes, 0.02) if initial_damping is None else np.atleast_1d(initial_damping)
    return f, np.asarray(z, dtype=float)


def _weights(data: FrequencyResponse, weights) -> np.ndarray:
    if weights is not None:
        w = np.asarray(weights, dtype=float)
    elif data.std is not None and np.all(data.std > 0):
        w = 1.0 / data.std
    else:
        w = 1.0 / np.maximum(np.abs(data.response), 1e-3 * np.abs(data.response).max())
    return w / w.max()


def _assemble(data, proj, theta, hold) -> ModalFit:
    c, _ = proj.solve(theta)
    n, r = proj.n, proj.r
    w, z, a = np.exp(theta[:n]), theta[n:2 * n], np.exp(theta[2 * n:])
    num = c[:2 * n].reshape(n, 2)[:, ::-1]
    res, d = c[2 * n:2 * n + r], float(c[-1]) if proj.d else 0.0
    order = np.argsort(w)
    fitted = proj.basis(theta) @ c
    err = fitted - data.response
    A, B, C, D = modal_model(w[order] / (2 * np.pi), z[order], num[order], d, a, res)
    return ModalFit(w[order] / (2 * np.pi), z[order], num[order], a, res, d, A, B, C, D, data.f_hz,
                    data.response, fitted, float(np.linalg.norm(err) / np.linalg.norm(data.response)),
                    float(np.max(np.abs(err) / np.abs(data.response))), hold)


def identify(u, y, fs: float, n_modes: int, period: int | None = None, band_hz=None, n_real: int = 0,
             **fit_options) -> ModalFit:
    """Estimate the frequency response of an experiment and fit the modal model, in one call.

    Parameters
    ----------
    u, y : array_like
        Input (V) and output (m/s²) samples.
    fs : float
        Sampling rate, Hz.
    n_modes : int
        Number of modes.
    period : int, optional
        Samples per period of a periodic excitation (recommended: :func:`prbs` or a repeated
        :func:`log_chirp`).
    band_hz : (float, float), optional
        Band of the fit, Hz.
    n_real : int
        Number of real poles.
    **fit_options
        Passed to :func:`fit_modal_model`.
    """
    return fit_modal_model(frequency_response(u, y, fs, period), n_modes, band_hz, n_real, **fit_options)
