"""Model-based feed-forward compensation (``method = "model"``, design §12.2).

The command for step ``k+1`` is the identified table model's inverse applied to the target
predicted ``h = τ + τ_F`` ahead (:mod:`rtdst.realtime.inverse`)::

    c_{k+1} = Q[ d̂ ](t_{k+1} + h) / A,      d̂(t) = ü_g1(t) + ü_c1(t) + K[φ̈_c1](t)

The prediction guesses nothing that is known: the record ahead ``ü_g1``, ``g`` is read from
the excitation, the soil's response over the horizon is the loop's own soil state-space
model's from its current state (in O(modes) per step, :mod:`~rtdst.realtime.compensation.
preview`), and the rocking equivalence ``K`` (design §2.7) is run by its filter from the
loop's state; only the buildings' part of the soil input (base shears and moments, small
beside the record's load) is extrapolated, by a least-squares polynomial through its recent
history. The target so predicted is also one step ahead of the loop's ``desired`` (formed
from the soil's output at ``t_k``), which removes the loop's own one-step lag.

An outer loop corrects what the model misses: the adaptive estimator of
:mod:`~rtdst.realtime.compensation.delay` fits ``a(t) ≈ A q(t − h)`` to the achieved table
acceleration against the inverse's input ``q`` — ideally ``h`` exactly and ``A = 1`` — and the
horizon and gain follow it (``adaptive_delay``; ``A`` within ``gain_limits``, smoothed over
``gain_time``: the estimate wobbles with the signal in its window, and a wobble correlated
with the command would multiply into a mean, i.e. a drift of its stroke). The gain acts
on the command of an inverse that leaves the table's high-pass alone, ``c = Q q + (1/A − 1)
Q₁ q``: on the full inverse's boosted lowest frequencies a varying gain would drift the
table's displacement, which the table limits check.
A servo off its identified frequency or damping leaves a second-order mismatch that the gain
and delay do not see; :mod:`~rtdst.realtime.compensation.servo` re-tunes the model's servo
pair on line, as a correction of the command through fixed filters (design §12.9).

What the model and the outer loop still miss — a yielding specimen's force, design §12.6 —
is predicted over the same horizon and ``Q₁`` of the prediction taken off the command: the
specimen's pull fed forward from its nominal model
(:mod:`~rtdst.realtime.compensation.interaction`), and what is left as the disturbance
observer of :mod:`~rtdst.realtime.compensation.disturbance` sees it. What all of these
leave in the specimen's own band (below ~1 Hz) can be fed back from the table's measured
error against the target (:mod:`~rtdst.realtime.compensation.drift`, ``drift_gain``, off by
default; design §12.10).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from scipy import signal

from rtdst.realtime.compensation.base import Compensator, CompensatorContext, register
from rtdst.realtime.compensation.delay import (
    GAIN_SLOT,
    AdaptiveDelayEstimator,
    adaptive_delay_update,
)
from rtdst.realtime.compensation.disturbance import (
    DisturbanceObserver,
    observer_predict,
    observer_step,
)
from rtdst.realtime.compensation.drift import DriftLoop, drift_step
from rtdst.realtime.compensation.interaction import (
    InteractionFeedForward,
    interaction_advance,
    interaction_begin,
    interaction_step,
)
from rtdst.realtime.compensation.polynomial import polynomial_fit_matrix
from rtdst.realtime.compensation.preview import (
    PreviewArrays,
    preview_advance,
    preview_output,
)
from rtdst.realtime.compensation.servo import (
    CORR,
    ServoAdaptation,
    servo_correct,
    servo_update,
)
from rtdst.realtime.inverse import InverseFilter, filter_step
from rtdst.realtime.rocking import rocking_step

# parameter slots
(_DT, _HORIZON, _PLAT, _KGRP, _ADAPT, _GMIN, _GMAX, _GRATE, _OBS, _TAUF,
 _CSI) = range(11)
_NPAR = 11
# diag slots: horizon (s, recorded as the delay estimate), gain, the inverse's last input
_D_DELAY, _D_GAIN, _D_INPUT = 0, 1, 2

FLOORS = tuple(float(x) for x in np.round(np.geomspace(0.1, 1.0, 13), 4))
"""High-pass floors (``ω_l/ω_h``) tried when ``highpass_floor`` is not set …"""
FLOOR_DAMPINGS = (0.1, 0.15, 0.2, 0.3, 0.5, 0.7)
"""… each with these ``ζ_l``."""


@njit(cache=True, nogil=True)
def model_kernel(k, desired, achieved, sent, arrays):
    """The command for step ``k+1`` (module docstring; the seam of design §10.3); one kernel
    for every soil (the preview holds what depends on it)."""
    (diag, par, ug, g, state, u_now, lag, fit, hist, iphi, ig0, ig1, ic, idv, ist, gphi, gg0,
     gg1, gc, gdv, gst, est_par, est_state, cbuf, abuf, obs, ost, cmd, rsos, rstate, rscratch,
     csi, servo, drift, pv) = arrays
    dt = par[_DT]
    p = int(par[_PLAT])
    kgrp = int(par[_KGRP])
    last = ug.shape[0] - 1
    n_in = u_now.size
    nh = hist.shape[1]
    # the buildings' soil inputs of step k into their history (newest first)
    for c in range(n_in - kgrp):
        for i in range(nh - 1, 0, -1):
            hist[c, i] = hist[c, i - 1]
        hist[c, 0] = u_now[kgrp + c]
    # outer loop: the table's delay and gain behind the inverse's input sent at step k
    if k == 0:
        diag[_D_DELAY] = par[_HORIZON]
        diag[_D_GAIN] = 1.0
    elif par[_ADAPT] != 0.0:
        diag[_D_DELAY] = adaptive_delay_update(est_par, est_state, cbuf, abuf,
                                               diag[_D_INPUT], achieved)
        # the gain estimate moves with the signal inside its window; smoothed (time
        # constant gain_time) so that its wobble does not multiply into the command
        target = min(max(est_state[GAIN_SLOT], par[_GMIN]), par[_GMAX])
        diag[_D_GAIN] += par[_GRATE] * (target - diag[_D_GAIN])
        # and the servo's second-order mismatch behind the same input (design §12.9)
        servo_update(servo, est_par, est_state, cbuf, achieved, diag[_D_DELAY])
    # the target at t_{k+1} + h: the soil's response from its state by its own model,
    # record ahead as it is, the buildings' inputs extrapolated (preview.py); the delay
    # estimate stays within max_delay, so steps ≤ the preview's window
    ahead = 1.0 + diag[_D_DELAY] / dt
    steps = max(1, math.ceil(ahead))
    preview_advance(pv, k, state, u_now, g, fit, hist)
    for i in range(rstate.shape[0]):
        rscratch[i, 0] = rstate[i, 0]
        rscratch[i, 1] = rstate[i, 1]
    before = ug[k, p] + lag[p, 0] + cmd[3]
    value = before
    # the table's error against the target at t_k, in the specimen's band (§12.10)
    low = drift_step(drift, before, achieved, k == 0)
    # the yielding specimen's pull on the table: its shadow to t_k under the measured
    # table acceleration, then over the horizon under the target
    pull = 0.0
    if par[_CSI] != 0.0:
        pull = interaction_step(csi, achieved, k == 0)
        interaction_begin(csi)
    pull_now = pull
    pull_before = pull
    for s in range(1, steps + 1):
        kk = min(k + s, last)
        translation, rocking = preview_output(pv, s)
        before = value
        value = ug[kk, p] + translation + rocking_step(rsos, rscratch, rocking)
        if par[_CSI] != 0.0:
            pull_before = pull
            pull = interaction_advance(csi, value)
    frac = ahead - (steps - 1)
    predicted = before + frac * (value - before)
    # the gain corrects the command of an inverse that leaves the high-pass alone: the
    # full inverse boosts the lowest frequencies, and a varying gain on them would drift
    # the table's displacement (its stroke)
    diag[_D_INPUT] = predicted / diag[_D_GAIN]
    full = filter_step(iphi, ig0, ig1, ic, idv, ist, predicted, k == 0)
    plain = filter_step(gphi, gg0, gg1, gc, gdv, gst, predicted, k == 0)
    command = full + (1.0 / diag[_D_GAIN] - 1.0) * plain
    # what the model does not predict — the yielding specimen's pull fed forward, and
    # what the observer still sees — predicted over the same horizon and taken off
    # through the inverse that leaves the high-pass alone
    correction = pull_before + frac * (pull - pull_before) - low
    if par[_OBS] != 0.0:
        # the observer's model runs with the outer loop's delay and gain, so it sees only
        # what neither explains (else it would undo the outer loop's correction), and
        # without the pull the feed-forward accounts for
        # the command sent less its servo correction: the identified model on it is the
        # re-tuned table's response to the command (design §12.9)
        observer_step(obs, sent - servo[1][CORR], achieved - pull_now,
                      (diag[_D_DELAY] - par[_TAUF]) / dt, diag[_D_GAIN], k == 0)
        correction += observer_predict(obs, ahead)
    if par[_OBS] != 0.0 or par[_CSI] != 0.0 or drift[0][0] != 0.0:
        command -= filter_step(gphi, gg0, gg1, gc, gdv, ost, correction, k == 0)
    # the servo re-tuned on the whole input of the inverse (design §12.9)
    command += servo_correct(servo, diag[_D_INPUT] - correction, k == 0)
    return command



def table_displacement(model, dt: float, command: np.ndarray) -> np.ndarray:
    """The displacement reference the table follows for ``command``: through the model's
    high-pass sections and integrated twice, by trapezoid (Tustin) as the lab's limit check
    integrates it (``rtdst.lab.base.reference_step``, design §12.3)."""
    num, den = np.array([1.0]), np.array([1.0, 0.0, 0.0])  # 1/s²
    for f, z in model.highpass:
        w = 2 * np.pi * f
        num, den = np.polymul(num, [1.0, 0.0, 0.0]), np.polymul(den, [1.0, 2 * z * w, w * w])
    b, a = signal.bilinear(num, den, fs=1.0 / dt)
    return signal.lfilter(b, a, command)


def choose_floor(model, dt: float, excitation, platform: int, lowpass: float,
                 stroke: float, shape: str = "real_pole") -> tuple[float, float]:
    """``(floor, ζ_l)`` of the high-pass inversion: of :data:`FLOORS` × :data:`FLOOR_DAMPINGS`,
    the one whose composite (table high-pass × its partial inverse) is closest to 1 over
    1–10 Hz (largest complex error) among those that keep the table's displacement
    reference (:func:`table_displacement`) for the record ahead within ``stroke`` m."""
    record = np.asarray(excitation.platform[:, platform], float)
    freq = np.linspace(1.0, 10.0, 91)
    s = 2j * np.pi * freq
    best, best_err = (1.0, 0.7), np.inf
    for floor in FLOORS:
        for zeta in FLOOR_DAMPINGS:
            composite = np.ones_like(s)
            for f, z in model.highpass:
                w, wl = 2 * np.pi * f, 2 * np.pi * f * floor
                composite *= s * s / (s * s + 2 * zeta * wl * s + wl * wl) if floor < 1.0 \
                    else s * s / (s * s + 2 * z * w * s + w * w)
            err = float(np.abs(composite - 1.0).max())
            if err >= best_err:
                continue
            cmd = InverseFilter.design(model, dt, lowpass, floor, zeta, shape).apply(record)
            x = table_displacement(model, dt, cmd)
            if x.size == 0 or float(np.abs(x).max()) <= stroke:
                best, best_err = (floor, zeta), err
    return best


@register("model")
class ModelCompensator(Compensator):
    """Feed-forward through the inverse of ``[test.table_model]`` with the target predicted
    by the soil model (module docstring); settings in ``[test.compensation.model]``."""

    def __init__(self, context: CompensatorContext) -> None:
        tm = context.table_model
        if tm is None:
            raise ValueError("test.compensation.method = 'model' needs a [test.table_model] "
                             "section: identify the table with `rtdst identify`")
        s = context.settings.model
        dt = context.dt
        floor, zeta = s.highpass_floor, s.floor_damping
        if floor is None:
            floor, zeta = choose_floor(tm, dt, context.excitation, context.platform,
                                       s.lowpass, s.stroke, s.lowpass_shape)
        self.inverse = InverseFilter.design(tm, dt, s.lowpass, floor, zeta, s.lowpass_shape)
        plain = InverseFilter.design(tm, dt, s.lowpass, 1.0, shape=s.lowpass_shape)
        self.highpass_floor = (floor, zeta)
        horizon = tm.delay + self.inverse.tau_filter
        soil, live, exc = context.soil, context.live, context.excitation
        kgrp = exc.soil.shape[1]
        par = np.zeros(_NPAR)
        par[[_DT, _HORIZON, _PLAT, _KGRP]] = dt, horizon, context.platform, kgrp
        par[_ADAPT] = float(context.settings.adaptive_delay)
        par[[_GMIN, _GMAX]] = s.gain_limits
        par[_GRATE] = min(1.0, dt / s.gain_time)
        jerk = np.diff(exc.platform[:, context.platform]) / dt
        gate = 0.05 * float(np.mean(jerk**2)) if jerk.size else 0.0
        max_delay = 2.0 * horizon + 0.01
        self.estimator = AdaptiveDelayEstimator(dt, initial_delay=horizon,
                                                max_delay=max_delay,
                                                min_excitation=max(gate, 1e-6))
        n_hist = max(s.order + 1, round(s.history / dt))
        est = self.estimator
        diag = np.array([horizon, 1.0, 0.0])
        q = self.inverse
        self.observer = DisturbanceObserver.design(tm, dt, s.disturbance_ratio,
                                                   s.disturbance_lowpass,
                                                   1.0 + max_delay / dt) \
            if s.disturbance_ratio > 0.0 else None
        par[_OBS] = float(self.observer is not None)
        par[_TAUF] = self.inverse.tau_filter
        obs = (self.observer.new_arrays() if self.observer is not None
               else DisturbanceObserver.idle_arrays(dt))
        path = getattr(tm, "force_path", None)
        self.interaction = InteractionFeedForward.design(context.specimen, path, dt) \
            if s.interaction and path is not None and context.specimen is not None else None
        par[_CSI] = float(self.interaction is not None)
        csi = (self.interaction.new_arrays() if self.interaction is not None
               else InteractionFeedForward.idle_arrays(dt))
        ring = est.cbuf.size // 2
        self.servo = ServoAdaptation.design(
            tm, dt, s.lowpass, s.lowpass_shape, window=s.servo_window, time=s.servo_time,
            limit=s.servo_limit, leak=s.servo_leak, band=s.servo_band) \
            if s.servo_adaptation and context.settings.adaptive_delay and tm.poles else None
        servo = (self.servo.new_arrays(ring) if self.servo is not None
                 else ServoAdaptation.idle_arrays(dt, ring))
        peak = float(np.abs(exc.platform[:, context.platform]).max()) \
            if exc.platform.size else 0.0
        self.drift = DriftLoop.design(dt, s.drift_gain, s.drift_band,
                                      max(s.drift_limit * peak, 1e-9), s.drift_rolloff) \
            if s.drift_gain > 0.0 else None
        fit = polynomial_fit_matrix(s.order, n_hist) if s.order > 0 else _hold(n_hist)
        # the preview's window reaches the longest horizon the delay estimate allows
        npl = live["lag"].shape[0]
        rows = (2 * npl + 2 * context.platform, 2 * npl + 2 * context.platform + 1)
        self.preview = PreviewArrays.design(soil, rows, max(1, math.ceil(1.0 + max_delay / dt)),
                                            kgrp, fit.shape[0], live["state"])
        self.arrays = (diag, par, np.ascontiguousarray(exc.platform),
                       np.ascontiguousarray(exc.soil), live["state"], live["u_now"],
                       live["lag"], fit, np.zeros((soil.n_in - kgrp, n_hist)), q.phi, q.g0,
                       q.g1, q.c,
                       q.d, q.new_state(), plain.phi, plain.g0, plain.g1, plain.c, plain.d,
                       plain.new_state(), est.par, est.state, est.cbuf, est.abuf, obs,
                       plain.new_state(), live["cmd"], context.rocking.sos,
                       live["rock_state"], context.rocking.new_state(), csi, servo,
                       self.drift.new_arrays() if self.drift is not None
                       else DriftLoop.idle_arrays(dt), self.preview)
        self.kernel = model_kernel


def _hold(n: int) -> np.ndarray:
    """The order-0 "fit": hold the newest sample."""
    out = np.zeros((1, n))
    out[0, 0] = 1.0
    return out
