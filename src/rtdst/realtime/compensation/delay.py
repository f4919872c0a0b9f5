"""Delay of the shaking table: on-line adaptive estimate and offline cross-correlation
(design §2.7, §10.3).

- :class:`AdaptiveDelayEstimator` — on-line estimate of the table's delay ``τ`` (and gain)
  from the command that was *sent* and the achieved table acceleration, so the extrapolation
  horizon follows the table (a simplified form of Chae et al.'s adaptive time-series
  compensation): every ``update_every`` steps, one Gauss–Newton step of the sliding-window
  least-squares fit ``a(t) ≈ A · c(t − τ)`` over the last ``window`` samples (``c`` between
  samples by 4-point Lagrange interpolation), with the step size clipped and ``τ`` held in
  ``[0, max_delay]``; it holds still while the window lacks excitation.
- :func:`estimate_delay_xcorr` — offline: the lag of the cross-correlation peak, refined to
  sub-sample by a parabola through the peak and its neighbours (the "tracking delay" of the
  RTHS benchmark metrics).

The per-step parts are numba kernels over preallocated arrays (no allocation); any
compensator may use the estimator (:mod:`rtdst.realtime.compensation.polynomial` does).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# --------------------------------------------------------------------------- adaptive delay
# state vector layout of the estimator (float64):
_TAU, GAIN_SLOT, _COUNT, _HEAD, _NUPD, _EXC = 0, 1, 2, 3, 4, 5
_NSTATE = 8
COUNT_SLOT, HEAD_SLOT, EXC_SLOT = _COUNT, _HEAD, _EXC
"""Slots another estimator may read (:mod:`~rtdst.realtime.compensation.servo`): pairs
recorded, the rings' head, the window's mean ``ċ²`` (the excitation gate)."""
MIN_EXCITATION_SLOT = 4
"""Slot of ``par`` holding the gate's threshold, the least mean ``ċ²`` that adapts."""


@njit(cache=True, nogil=True)
def lagrange4_weights(f: float) -> tuple[float, float, float, float, float, float, float,
                                         float]:
    """4-point Lagrange weights for a point ``f ∈ [0, 1)`` samples *behind* node 0.

    Nodes at forward times ``x = +1, 0, −1, −2`` (samples), point at ``x = −f``; returns the
    value weights ``(w₊₁, w₀, w₋₁, w₋₂)`` and the d/dx weights in the same order.
    """
    x = -f
    l_p1 = x * (x + 1.0) * (x + 2.0) / 6.0
    l_0 = -(x - 1.0) * (x + 1.0) * (x + 2.0) / 2.0
    l_m1 = (x - 1.0) * x * (x + 2.0) / 2.0
    l_m2 = -(x - 1.0) * x * (x + 1.0) / 6.0
    d_p1 = (3.0 * x * x + 6.0 * x + 2.0) / 6.0
    d_0 = -(3.0 * x * x + 4.0 * x - 1.0) / 2.0
    d_m1 = (3.0 * x * x + 2.0 * x - 2.0) / 2.0
    d_m2 = -(3.0 * x * x - 1.0) / 6.0
    return l_p1, l_0, l_m1, l_m2, d_p1, d_0, d_m1, d_m2


@njit(cache=True, nogil=True, inline="always")
def _record_pair(st: np.ndarray, cbuf: np.ndarray, abuf: np.ndarray, sent: float,
                 achieved: float) -> None:
    """Push one (sent, achieved) pair into the mirrored rings and count it."""
    nc = cbuf.size // 2
    head = (int(st[_HEAD]) + 1) % nc
    st[_HEAD] = head
    cbuf[head] = sent
    cbuf[head + nc] = sent
    abuf[head] = achieved
    abuf[head + nc] = achieved
    st[_COUNT] += 1.0


@njit(cache=True, nogil=True, fastmath={"reassoc", "contract"}, inline="always")
def _window_sums(tau: float, gain: float, dt: float, window: int, st: np.ndarray,
                 cbuf: np.ndarray, abuf: np.ndarray
                 ) -> tuple[float, float, float, float, float]:
    """Sums of the Gauss–Newton normal equations over the window at the current ``τ``:
    ``Σ c², Σ c ċ, Σ ċ², Σ e c, Σ e ċ`` with ``c = c(t − τ)`` (4-point Lagrange between
    samples) and ``e = a − A c``."""
    # window j = 1 … W samples back (the stencil needs one sample ahead of the point);
    # the point of sample j is pos0 + j back: node i = ⌊pos0⌋ + j, fraction f constant
    pos0 = tau / dt
    i0 = math.floor(pos0)
    w1, w0, wm1, wm2, d1, d0, dm1, dm2 = lagrange4_weights(pos0 - i0)
    inv_dt = 1.0 / dt
    top = int(st[_HEAD]) + cbuf.size // 2  # index of the newest sample in the upper copy
    s_cc = 0.0
    s_cd = 0.0
    s_dd = 0.0
    s_ec = 0.0
    s_ed = 0.0
    for j in range(1, window + 1):
        k = top - i0 - j  # node at back-distance i0 + j
        y1 = cbuf[k + 1]
        y0 = cbuf[k]
        ym1 = cbuf[k - 1]
        ym2 = cbuf[k - 2]
        c = w1 * y1 + w0 * y0 + wm1 * ym1 + wm2 * ym2
        dc = (d1 * y1 + d0 * y0 + dm1 * ym1 + dm2 * ym2) * inv_dt
        e = abuf[top - j] - gain * c
        s_cc += c * c
        s_cd += c * dc
        s_dd += dc * dc
        s_ec += e * c
        s_ed += e * dc
    return s_cc, s_cd, s_dd, s_ec, s_ed


@njit(cache=True, nogil=True)
def adaptive_delay_update(par: np.ndarray, st: np.ndarray, cbuf: np.ndarray,
                          abuf: np.ndarray, sent: float, achieved: float) -> float:
    """Record one (sent command, achieved) pair; maybe refine ``τ``; return ``τ`` (s).

    ``par = [dt, window, max_delay, max_step, min_excitation, update_every, fit_gain, τ0]``.
    ``cbuf``/``abuf`` are mirrored rings of length ``2 L`` (each sample written at ``head``
    and ``head + L``) so that any window of the last ``L`` samples is contiguous.
    """
    dt = par[0]
    window = int(par[1])
    max_delay = par[2]
    max_step = par[3]
    _record_pair(st, cbuf, abuf, sent, achieved)
    tau = st[_TAU]
    reach = window + max_delay / dt + 4.0
    if st[_COUNT] < reach or reach > cbuf.size // 2:
        return tau  # window not yet filled (or buffers too short: never read outside)
    st[_NUPD] += 1.0
    if int(st[_NUPD]) % int(par[5]) != 0:
        return tau
    gain = st[GAIN_SLOT]
    s_cc, s_cd, s_dd, s_ec, s_ed = _window_sums(tau, gain, dt, window, st, cbuf, abuf)
    st[_EXC] = s_dd / window
    if s_dd / window < par[MIN_EXCITATION_SLOT]:
        return tau
    # model m = A c(t − τ): J = [∂m/∂A, ∂m/∂τ] = [c, −A ċ];  Δ = (JᵀJ)⁻¹ Jᵀ e
    if par[6] > 0.5:
        j11 = s_cc
        j12 = -gain * s_cd
        j22 = gain * gain * s_dd
        r1 = s_ec
        r2 = -gain * s_ed
        det = j11 * j22 - j12 * j12
        if det <= 1e-12 * j11 * j22:
            return tau
        d_gain = (j22 * r1 - j12 * r2) / det
        d_tau = (j11 * r2 - j12 * r1) / det
        new_gain = gain + d_gain
        if 0.2 < new_gain < 5.0:
            st[GAIN_SLOT] = new_gain
    else:
        d_tau = -s_ed / (gain * s_dd)
    tau = min(max(tau + min(max(d_tau, -max_step), max_step), 0.0), max_delay)
    st[_TAU] = tau
    return tau


class AdaptiveDelayEstimator:
    """On-line estimate of the table delay from sent command vs achieved acceleration.

    ``dt`` loop step; ``window`` samples in the least-squares window (default 0.25 s);
    ``initial_delay``; ``max_delay`` upper bound (s); ``max_step`` largest change of ``τ`` per
    update (s, default ``dt/4``); ``min_excitation`` the least mean ``ċ²`` in the window
    ((m/s³)²) before it adapts; ``update_every`` steps between updates; ``fit_gain`` also fits
    the amplitude ``A`` (kept in :attr:`gain`) so a gain error does not bias ``τ``.
    """

    def __init__(self, dt: float, *, window: int | None = None, initial_delay: float = 0.0,
                 max_delay: float = 0.1, max_step: float | None = None,
                 min_excitation: float = 1e-6, update_every: int = 1,
                 fit_gain: bool = True) -> None:
        self.dt = float(dt)
        win = int(window if window is not None else round(0.25 / dt))
        if win < 8:
            raise ValueError(f"window must be at least 8 samples, got {win}")
        if not 0.0 <= initial_delay <= max_delay:
            raise ValueError(f"initial_delay {initial_delay} outside [0, max_delay={max_delay}]")
        step = max_step if max_step is not None else dt / 4.0
        self.par = np.array([dt, win, max_delay, step, min_excitation, max(1, update_every),
                             1.0 if fit_gain else 0.0, initial_delay])
        n_c = win + math.ceil(max_delay / dt) + 8
        self.cbuf = np.zeros(2 * n_c)  # mirrored rings (see adaptive_delay_update)
        self.abuf = np.zeros(2 * n_c)
        self.state = np.zeros(_NSTATE)
        self.reset()

    def reset(self) -> None:
        self.cbuf[:] = 0.0
        self.abuf[:] = 0.0
        self.state[:] = 0.0
        self.state[_TAU] = self.par[7]
        self.state[GAIN_SLOT] = 1.0
        self.state[_HEAD] = -1.0

    def update(self, sent: float, achieved: float) -> float:
        """Record the command sent at this step and the table acceleration achieved; → ``τ``."""
        return adaptive_delay_update(self.par, self.state, self.cbuf, self.abuf, sent, achieved)

    @property
    def delay(self) -> float:
        return float(self.state[_TAU])

    @property
    def gain(self) -> float:
        return float(self.state[GAIN_SLOT])

    def warmup(self) -> None:
        adaptive_delay_update(self.par.copy(), self.state.copy(), self.cbuf.copy(),
                              self.abuf.copy(), 0.0, 0.0)


# --------------------------------------------------------------------------- offline
def estimate_delay_xcorr(command: np.ndarray, achieved: np.ndarray, dt: float,
                         max_delay: float | None = None) -> float:
    """Delay (s) by which ``achieved`` lags ``command``: cross-correlation peak, sub-sample.

    Both signals are de-meaned; the peak of ``r(ℓ) = Σ a[i+ℓ] c[i]`` is searched over
    ``|ℓ| ≤ max_delay/dt`` (whole record by default) and refined by a parabola through the
    peak and its two neighbours. Negative when ``achieved`` leads.
    """
    c = np.asarray(command, float).ravel()
    a = np.asarray(achieved, float).ravel()
    if c.size != a.size:
        raise ValueError(f"command and achieved differ in length: {c.size} vs {a.size}")
    n = c.size
    if n < 3:
        raise ValueError("need at least 3 samples")
    c = c - c.mean()
    a = a - a.mean()
    if not (np.any(c) and np.any(a)):
        raise ValueError("a signal is constant: no delay can be estimated")
    nfft = 1 << math.ceil(math.log2(2 * n))
    r = np.fft.irfft(np.fft.rfft(a, nfft) * np.conj(np.fft.rfft(c, nfft)), nfft)
    lmax = n - 1 if max_delay is None else min(n - 1, math.ceil(max_delay / dt) + 1)
    lags = np.arange(-lmax, lmax + 1)
    vals = r[lags % nfft]
    i = int(np.argmax(vals))
    shift = 0.0
    if 0 < i < vals.size - 1:
        y0, y1, y2 = vals[i - 1], vals[i], vals[i + 1]
        den = y0 - 2.0 * y1 + y2
        if den < 0.0:
            shift = 0.5 * (y0 - y2) / den
    return float((lags[i] + shift) * dt)
