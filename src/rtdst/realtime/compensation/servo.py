"""The servo re-tuned on line: a second-order correction of the model's inverse (design §12.9).

The outer loop of :mod:`~rtdst.realtime.compensation.delay` corrects a gain and a delay: the
first-order part of what the identified model misses. A table whose servo is off its
identified frequency or damping leaves a second-order mismatch — magnitude growing as ``ω²``
and a phase that is no delay — that neither sees. The inverse ``Q`` holds the model's servo
pair as the polynomial ``D(s) = 1 + 2ζ_m s/ω_m + s²/ω_m²``; a table whose servo polynomial is
``D_lab`` is undone by ``Q D_lab/D``. Written as a correction of the inverse's input ``u``
(the adaptive time-series form of Chae, Kazemibidokhti & Ricles, 2013, on the inverse's
input, with the model's servo left in the denominator so that it stays proper)::

    c = Q[u] + β₁ G₁[u] + β₂ G₂[u],      G_i = (s/ω_m)^i Q₁/D,     D_lab ≈ D + β₁ s/ω_m + β₂ s²/ω_m²

``Q₁`` the inverse that leaves the high-pass alone (a varying coefficient must not act on the
boosted lowest frequencies, §12.2); ``G_i`` are fixed filters (FOH state space), the
coefficients ``β`` move slowly, so the per-step cost is four small filter steps.

*Estimating β.* With the correction on, the achieved acceleration misses the inverse's input
``q`` (delayed and scaled by the outer loop's ``τ``, ``A``) by, to first order,

    a − A q(t − τ) ≈ Σ_i (β_i − β*_i) φ_i(t − τ),      φ_i = (s/ω_m)^i/D [u]

— regressors computed from the command, not from the measured (noisy) acceleration, so the
sensors' noise is in the residual only and does not bias the fit (an output-error form).
Both pass a 2nd-order high-pass at ``band`` Hz (the servo's mismatch lives above it; a
yielding specimen's excursions and the fit's low-frequency errors below), and the residual
is regressed on ``φ`` with exponential forgetting over ``window`` s (recursive sums, one
sample a step: O(1)), ``θ = (S + ρ diag S)⁻¹ r`` (Levenberg–Marquardt ``ρ``), and
``β ← β − (dt/time) θ``: an integrator that stops where the residual is orthogonal to the
regressors. It is bounded: ``|β_i| ≤ limit``, it holds while the window lacks excitation
(the delay estimator's jerk² gate) or ``S`` is ill-conditioned, and it leaks toward the
identified model (``β = 0``) at ``leak`` per second — the delay and ``β₁`` both shape the
phase, and without a leak their split along the direction they share would wander.

:func:`servo_update` (numba, no allocation) is the estimator's step, :func:`servo_correct`
the filters' step and the command's correction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
from numba import njit

from rtdst.realtime.compensation.delay import (
    COUNT_SLOT,
    EXC_SLOT,
    GAIN_SLOT,
    HEAD_SLOT,
    MIN_EXCITATION_SLOT,
    lagrange4_weights,
)
from rtdst.realtime.inverse import DiscreteFilter, InverseFilter, filter_step

# par slots
(_ON, _LAMBDA, _RATE, _RIDGE, _LIMIT, _LEAK, _DT) = range(7)
_NPAR = 7
# state slots: β₁, β₂, S₁₁, S₁₂, S₂₂, r₁, r₂, φ₁ and φ₂ of the input sent at this step, the
# correction of the command sent at this step
(BETA1, BETA2, _S11, _S12, _S22, _R1, _R2, _P1, _P2, CORR) = range(10)
_NSTATE = 10


def servo_polynomial(model) -> tuple[float, float]:
    """``(ω_m, ζ_m)`` of the model's servo pair: its first pole section, the one the
    identification fits first (design §12.1)."""
    f, zeta = model.poles[0]
    return 2.0 * math.pi * float(f), float(zeta)


@dataclass
class ServoAdaptation:
    """The filters and settings of the on-line servo correction (module docstring)."""

    omega: float
    zeta: float
    command: tuple[DiscreteFilter, DiscreteFilter]
    regressor: tuple[DiscreteFilter, DiscreteFilter]
    prefilter: DiscreteFilter
    par: np.ndarray

    @classmethod
    def design(cls, model, dt: float, lowpass: float, shape: str, *, window: float,
               time: float, limit: float, leak: float, band: float, ridge: float = 0.01,
               enabled: bool = True) -> ServoAdaptation:
        """For the table ``model`` at step ``dt``: the inverse's low-pass ``lowpass``,
        ``shape`` (as :class:`~rtdst.realtime.inverse.InverseFilter`); the estimator's
        forgetting ``window`` (s), integration ``time`` (s), bound ``limit`` on ``|β_i|``,
        ``leak`` (1/s), the fit's high-pass ``band`` (Hz) and Levenberg–Marquardt
        ``ridge``."""
        if not model.poles:
            raise ValueError("test.compensation.model.servo_adaptation needs a servo pole "
                             "pair in [test.table_model] poles (the first section)")
        for name, value in (("window", window), ("time", time), ("limit", limit)):
            if not value > 0.0:
                raise ValueError(f"servo adaptation: {name} must be > 0, got {value}")
        w, z = servo_polynomial(model)
        den_d = np.array([1.0 / (w * w), 2.0 * z / w, 1.0])
        plain = InverseFilter.design(model, dt, lowpass, 1.0, shape=shape)
        den = np.polymul(plain.denominator, den_d)
        command, regressor = [], []
        for i in (1, 2):
            mono = np.zeros(i + 1)
            mono[0] = w ** -i  # (s/ω_m)^i
            command.append(DiscreteFilter.from_transfer(np.polymul(plain.numerator, mono),
                                                        den, dt))
            regressor.append(DiscreteFilter.from_transfer(mono, den_d, dt))
        wb = 2.0 * math.pi * band
        prefilter = DiscreteFilter.from_transfer(np.array([1.0, 0.0, 0.0]),
                                                 np.array([1.0, math.sqrt(2.0) * wb, wb * wb]),
                                                 dt)
        par = np.zeros(_NPAR)
        par[_ON] = float(enabled)
        par[_LAMBDA] = math.exp(-dt / window)
        par[_RATE] = min(1.0, dt / time)
        par[_RIDGE] = ridge
        par[_LIMIT] = limit
        par[_LEAK] = min(1.0, leak * dt)
        par[_DT] = dt
        return cls(w, z, tuple(command), tuple(regressor), prefilter, par)

    def new_arrays(self, ring: int) -> tuple:
        """``(par, state, φ₁ ring, φ₂ ring, the four filters' matrices and states, the
        high-pass's matrices and its three states)`` at rest; the rings mirrored, ``ring``
        long each half (as the delay estimator's)."""
        arrays = [self.par.copy(), np.zeros(_NSTATE), np.zeros(2 * ring), np.zeros(2 * ring)]
        for f in (*self.command, *self.regressor):
            arrays += [f.phi, f.g0, f.g1, f.c, f.d, f.new_state()]
        f = self.prefilter
        arrays += [f.phi, f.g0, f.g1, f.c, f.d, f.new_state(), f.new_state(), f.new_state()]
        return tuple(arrays)

    @classmethod
    def idle_arrays(cls, dt: float, ring: int) -> tuple:
        """Arrays of the kernels' types for a compensator without the adaptation."""
        idle = SimpleNamespace(gain=1.0, poles=[(20.0, 0.7)], zeros=[], highpass=[],
                               delay=0.0)
        return cls.design(idle, dt, 100.0, "real_pole", window=1.0, time=1.0, limit=1.0,
                          leak=0.0, band=1.0, enabled=False).new_arrays(ring)


@njit(cache=True, nogil=True)
def servo_update(sv, est_par, est_state, cbuf, achieved: float, tau: float) -> None:
    """One step of the estimator (module docstring), after the delay estimator's update of
    this step (its ring ``cbuf`` of the inverse's input and its ``τ``, ``A`` and gate): the
    regressors of the input sent at this step into the rings, the forgetting sums and ``β``."""
    par, st, ring1, ring2 = sv[0], sv[1], sv[2], sv[3]
    if par[_ON] == 0.0:
        return
    nc = ring1.size // 2
    head = int(est_state[HEAD_SLOT])
    if head < 0:
        return
    ring1[head] = st[_P1]
    ring1[head + nc] = st[_P1]
    ring2[head] = st[_P2]
    ring2[head + nc] = st[_P2]
    dt = par[_DT]
    pos = tau / dt  # the input the table answers now with (node i0 - 1 is ahead of it)
    i0 = math.floor(pos)
    if i0 < 1 or i0 + 3 > nc or est_state[COUNT_SLOT] < i0 + 4:
        return  # no stencil (delay under a step) or rings not yet filled
    w1, w0, wm1, wm2, _, _, _, _ = lagrange4_weights(pos - i0)
    k = head + nc - i0
    c = w1 * cbuf[k + 1] + w0 * cbuf[k] + wm1 * cbuf[k - 1] + wm2 * cbuf[k - 2]
    p1 = w1 * ring1[k + 1] + w0 * ring1[k] + wm1 * ring1[k - 1] + wm2 * ring1[k - 2]
    p2 = w1 * ring2[k + 1] + w0 * ring2[k] + wm1 * ring2[k - 1] + wm2 * ring2[k - 2]
    e = achieved - est_state[GAIN_SLOT] * c
    first = est_state[COUNT_SLOT] == i0 + 4
    p1 = filter_step(sv[28], sv[29], sv[30], sv[31], sv[32], sv[33], p1, first)
    p2 = filter_step(sv[28], sv[29], sv[30], sv[31], sv[32], sv[34], p2, first)
    e = filter_step(sv[28], sv[29], sv[30], sv[31], sv[32], sv[35], e, first)
    lam = par[_LAMBDA]
    st[_S11] = lam * st[_S11] + p1 * p1
    st[_S12] = lam * st[_S12] + p1 * p2
    st[_S22] = lam * st[_S22] + p2 * p2
    st[_R1] = lam * st[_R1] + p1 * e
    st[_R2] = lam * st[_R2] + p2 * e
    limit = par[_LIMIT]
    leak = 1.0 - par[_LEAK]
    st[BETA1] *= leak
    st[BETA2] *= leak
    if est_state[EXC_SLOT] < est_par[MIN_EXCITATION_SLOT]:
        return  # the delay estimator's excitation gate: hold
    a11 = st[_S11] * (1.0 + par[_RIDGE])
    a22 = st[_S22] * (1.0 + par[_RIDGE])
    a12 = st[_S12]
    det = a11 * a22 - a12 * a12
    if not det > 1e-12 * a11 * a22:
        return
    t1 = (a22 * st[_R1] - a12 * st[_R2]) / det
    t2 = (a11 * st[_R2] - a12 * st[_R1]) / det
    rate = par[_RATE]
    st[BETA1] = min(max(st[BETA1] - rate * t1, -limit), limit)
    st[BETA2] = min(max(st[BETA2] - rate * t2, -limit), limit)


@njit(cache=True, nogil=True)
def servo_correct(sv, u: float, first: bool) -> float:
    """The correction ``β₁ G₁[u] + β₂ G₂[u]`` of the command for the inverse's input ``u``
    of this step, and its regressors ``φ`` kept for the estimator's next step."""
    par, st = sv[0], sv[1]
    if par[_ON] == 0.0:
        return 0.0
    g1 = filter_step(sv[4], sv[5], sv[6], sv[7], sv[8], sv[9], u, first)
    g2 = filter_step(sv[10], sv[11], sv[12], sv[13], sv[14], sv[15], u, first)
    st[_P1] = filter_step(sv[16], sv[17], sv[18], sv[19], sv[20], sv[21], u, first)
    st[_P2] = filter_step(sv[22], sv[23], sv[24], sv[25], sv[26], sv[27], u, first)
    st[CORR] = st[BETA1] * g1 + st[BETA2] * g2
    return st[CORR]
