"""Disturbance observer of the table: what the identified model does not predict, predicted
over the table's delay (design §12.6).

The identified model ``H(s) = K e^{−sτ} R(s)`` (:mod:`rtdst.lab.identify`) holds the
*elastic* specimen's interaction (its zero–pole pairs); a yielding specimen pulls the table
differently. With ``R_s`` the specimen's relative inertia force, the table's acceleration is
``a_t = C a_s − C s²T r`` (``C`` the interaction factor the model holds, ``T`` the table's
force loop, ``r = R_s − S_lin a_t`` the nonlinear residual of the specimen's force), so the
residual shows in the table's acceleration as

    δ_k = a_k − â_k,        â = K e^{−sτ} R(s) [c]        (the model run on the commands sent)

— the specimen's nonlinear force as the table feels it, with no need for ``T`` and ``S_lin``
separately, which the identification does not give. Feeding ``δ`` back is a loop through the
table of gain ``≈ P (H/H_model − 1)`` (``P`` the predictor below): zero on an exact model, so
it does not have the instability of feeding back the measured force itself (``F_q →
−M_s a_t`` at high frequency, design §12.5).

``δ`` has to be predicted ``h`` (≈ 15 ms) ahead, which no filter does for broadband content.
But after a yield excursion the specimen is elastic again about a plastic offset, and the
difference to the elastic specimen is a *free vibration of the coupled table–specimen system*
— at the identified model's own lightly damped poles, and free vibrations are predictable.
So ``δ`` is modelled as the outputs of second-order resonators at those poles (``ζ <``
:data:`MAX_DAMPING`) driven by white noise of intensity ``ratio · σ²`` per mode, observed
with noise ``σ²``; a steady-state Kalman filter estimates their state and the prediction
``δ̂(t_k + H) = C Φ^H x_k`` is exact for a free vibration (``Φ^H`` tabulated for integer
``H``, linear between). ``ratio`` sets the observer's bandwidth: larger follows faster and
lets more sensor noise and more of the unpredictable forced part through.

:func:`observer_step` (numba, no allocation) runs the model on the command sent, forms
``δ_k`` from the achieved acceleration and updates the filter; :func:`observer_predict`
gives ``δ̂`` ahead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
import scipy.linalg
from numba import njit

from rtdst.realtime.inverse import DiscreteFilter, filter_step, forward_filter

MAX_DAMPING = 0.2
"""Poles of the table model more damped than this are not modelled (their free vibration
has died out within the horizon: nothing to predict)."""


def _van_loan(a: np.ndarray, gqg: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``Φ = e^{A dt}`` and the discrete process noise ``∫₀^dt e^{Aτ} G Q Gᵀ e^{Aᵀτ} dτ``."""
    n = a.shape[0]
    big = np.zeros((2 * n, 2 * n))
    big[:n, :n] = -a
    big[:n, n:] = gqg
    big[n:, n:] = a.T
    e = scipy.linalg.expm(big * dt)
    phi = e[n:, n:].T
    q = phi @ e[:n, n:]
    return phi, 0.5 * (q + q.T)


def _resonator(f: float, zeta: float) -> np.ndarray:
    """``A`` of ``ω²/(s² + 2ζωs + ω²)`` in the states ``[y, ẏ/ω]`` (input on the second
    with weight ``ω``, output the first)."""
    w = 2 * np.pi * f
    return np.array([[0.0, w], [-w, -2.0 * zeta * w]])


@dataclass
class DisturbanceObserver:
    """The observer of the module docstring for a table ``model`` at step ``dt``:
    ``modes`` the resonators ``(f, ζ)``, ``ratio`` their noise intensity over the sensors',
    ``lowpass`` (Hz) the Butterworth low-pass through which ``δ`` is observed (part of the
    filter's model, so it costs no phase in the prediction; it keeps the sensors' noise and
    the table's unmodelled high frequencies out of the loop)."""

    modes: list[tuple[float, float]]
    forward: DiscreteFilter
    lowpass: DiscreteFilter
    max_delay_steps: float
    gain: np.ndarray
    phi: np.ndarray
    rows: np.ndarray
    ratio: float

    @classmethod
    def design(cls, model, dt: float, ratio: float, lowpass: float, max_ahead: float
               ) -> DisturbanceObserver | None:
        """``max_ahead`` the longest prediction and the longest delay (steps); ``None`` when
        the model has no lightly damped pole (nothing to observe)."""
        if not ratio > 0.0 or not lowpass > 0.0:
            raise ValueError(f"disturbance observer: ratio and lowpass must be > 0, got "
                             f"{ratio}, {lowpass}")
        modes = [(float(f), float(z)) for f, z in model.poles if z < MAX_DAMPING]
        if not modes:
            return None
        m = len(modes)
        n = 2 * m + 2  # the resonators, then the low-pass on their sum
        a = np.zeros((n, n))
        g = np.zeros((n, m))
        wl = 2 * np.pi * lowpass
        for i, (f, z) in enumerate(modes):
            a[2 * i:2 * i + 2, 2 * i:2 * i + 2] = _resonator(f, z)
            g[2 * i + 1, i] = 2 * np.pi * f
            a[n - 1, 2 * i] = wl
        a[n - 2:, n - 2:] = _resonator(lowpass, 1 / math.sqrt(2))
        measured = np.zeros((1, n))
        measured[0, n - 2] = 1.0
        predicted = np.zeros(n)
        predicted[0:2 * m:2] = 1.0
        # intensities relative to the sensors' (σ² = 1): only the ratio sets the gain
        phi, qd = _van_loan(a, ratio * g @ g.T, dt)
        p = scipy.linalg.solve_discrete_are(phi.T, measured.T, qd, np.array([[1.0]]))
        gain = (p @ measured.T / (measured @ p @ measured.T + 1.0))[:, 0]
        steps = math.ceil(max_ahead) + 2
        rows = np.empty((steps + 1, n))
        rows[0] = measured[0]
        power = np.eye(n)
        for j in range(steps):
            rows[j + 1] = predicted @ power
            power = phi @ power
        return cls(modes, forward_filter(model, dt),
                   DiscreteFilter.from_transfer([wl * wl], [1.0, math.sqrt(2) * wl, wl * wl],
                                                dt),
                   float(max_ahead), np.ascontiguousarray(gain), np.ascontiguousarray(phi),
                   np.ascontiguousarray(rows), float(ratio))

    def new_arrays(self) -> tuple:
        """``(par, forward filter…, its state, output ring, low-pass…, its state, Kalman gain,
        Φ, rows, x, scratch)`` at rest, for :func:`observer_step` and
        :func:`observer_predict`; ``rows[0]`` is the measured output, ``rows[1 + j]`` the
        disturbance ``j`` steps ahead."""
        fw, lp = self.forward, self.lowpass
        n = self.phi.shape[0]
        par = np.array([-1.0])  # ring head
        ring = np.zeros(math.floor(self.max_delay_steps) + 3)
        return (par, fw.phi, fw.g0, fw.g1, fw.c, fw.d, fw.new_state(), ring, lp.phi, lp.g0,
                lp.g1, lp.c, lp.d, lp.new_state(), self.gain, self.phi, self.rows,
                np.zeros(n), np.zeros(n))

    @classmethod
    def idle_arrays(cls, dt: float) -> tuple:
        """Arrays of the kernels' types for a compensator without an observer."""
        idle = SimpleNamespace(gain=1.0, poles=[(1.0, 0.1)], zeros=[], highpass=[], delay=0.0)
        return cls.design(idle, dt, 1.0, 10.0, 1.0).new_arrays()


@njit(cache=True, nogil=True)
def observer_step(obs, sent: float, achieved: float, delay: float, gain: float,
                  first: bool) -> float:
    """The model on the command ``sent`` at this step, with the pure ``delay`` (steps) and
    ``gain`` the outer loop estimates; ``δ = achieved − â``; one Kalman update. Returns
    ``δ``."""
    (par, fphi, fg0, fg1, fc, fd, fst, ring, lphi, lg0, lg1, lc, ld, lst, kalman, phi, rows,
     x, tmp) = obs
    y = filter_step(fphi, fg0, fg1, fc, fd, fst, sent, first)
    nb = ring.size
    head = (int(par[0]) + 1) % nb
    par[0] = head
    if first:  # the table at rest before the first command
        for i in range(nb):
            ring[i] = 0.0
    ring[head] = y
    nd = min(max(delay, 0.0), nb - 2.000001)
    i0 = math.floor(nd)
    f = nd - i0
    model = gain * ((1.0 - f) * ring[(head - i0) % nb] + f * ring[(head - i0 - 1) % nb])
    delta = achieved - model
    measured = filter_step(lphi, lg0, lg1, lc, ld, lst, delta, first)
    n = x.size
    if first:
        for i in range(n):
            x[i] = 0.0
    for i in range(n):  # predict to this step
        s = 0.0
        for j in range(n):
            s += phi[i, j] * x[j]
        tmp[i] = s
    innovation = measured
    for i in range(n):
        innovation -= rows[0, i] * tmp[i]
    for i in range(n):
        x[i] = tmp[i] + kalman[i] * innovation
    return delta


@njit(cache=True, nogil=True)
def observer_predict(obs, ahead: float) -> float:
    """``δ̂`` ``ahead`` steps (fractional, within the table) after this step."""
    rows, x = obs[16], obs[17]
    j = 1.0 + min(max(ahead, 0.0), rows.shape[0] - 2.000001)
    i0 = math.floor(j)
    f = j - i0
    out = 0.0
    for i in range(x.size):
        out += ((1.0 - f) * rows[i0, i] + f * rows[i0 + 1, i]) * x[i]
    return out
