"""A stable, proper inverse of an identified table model, and the model itself
(design §12.2, §12.6).

For the model ``H(s) = K e^{−sτ} R(s)`` of :mod:`rtdst.lab.identify` the feed-forward is

    Q(s) = F(s) / (K R̃(s)),     c(t) = Q[d](t + τ + τ_F)

with ``R̃`` the rational part ``R`` whose high-pass sections ``s²/(s² + 2ζω_h s + ω_h²)`` are
kept only down to a floor ``ω_l`` (inverted as ``(s² + 2ζω_h s + ω_h²)/(s² + 2ζ_l ω_l s +
ω_l²)``: a true inverse would integrate the command twice), and ``F(s)`` the low-pass of the
model's relative degree ``r`` (corner ``ω_f``) that makes ``Q`` proper: the repeated real
pole ``(ω_f/(s + ω_f))^r`` (``"real_pole"``) or the Butterworth filter with the same asymptote
``ω_f^r/s^r`` (``"butterworth"``). Its low-frequency group delay ``τ_F = a_1/a_0`` of its
denominator (``r/ω_f``; Butterworth ``√2/ω_f`` for ``r = 2``) is added to the prediction
horizon. What the prediction cannot undo is ``|F e^{iωτ_F} − 1|``: at 20 / 30 Hz (``r = 2``,
100 Hz) 3.9 / 8.4 % for the real pole, 0.4 / 1.3 % for the Butterworth (design §13.5).
``Q`` is one state-space model discretised exactly for a piecewise-linear input (first-order
hold) and stepped by :func:`filter_step` (numba, no allocation); :func:`forward_filter` is
the model's rational part ``K R(s)`` the same way (the disturbance observer's prediction of
the table, §12.6).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal
from numba import njit

from rtdst.solvers.discrete import discretize


def _section(f: float, zeta: float) -> np.ndarray:
    w = 2.0 * np.pi * f
    return np.array([1.0, 2.0 * zeta * w, w * w])


def _rational(model) -> tuple[np.ndarray, np.ndarray]:
    """Numerator and denominator of the model's rational part ``K R(s)`` (no delay)."""
    num = np.array([model.gain])
    den = np.array([1.0])
    for f, z in model.poles:
        num = num * (2 * np.pi * f) ** 2
        den = np.polymul(den, _section(f, z))
    for f, z in model.zeros:
        num = np.polymul(num, _section(f, z) / (2 * np.pi * f) ** 2)
    for f, z in model.highpass:
        num = np.polymul(num, [1.0, 0.0, 0.0])
        den = np.polymul(den, _section(f, z))
    return num, den


@dataclass
class DiscreteFilter:
    """A proper transfer function ``numerator/denominator`` (descending powers of ``s``) as
    one state-space model discretised at ``dt`` for a piecewise-linear input (FOH):
    ``phi, g0, g1, c, d``, stepped by :func:`filter_step`."""

    phi: np.ndarray
    g0: np.ndarray
    g1: np.ndarray
    c: np.ndarray
    d: float
    numerator: np.ndarray
    denominator: np.ndarray

    @classmethod
    def from_transfer(cls, num: np.ndarray, den: np.ndarray, dt: float, **extra):
        a, b, c, d = scipy.signal.tf2ss(num, den)
        if a.size == 0:
            a, b, c = np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1))
        phi, g0, g1 = discretize(a, b, dt, "foh")
        return cls(np.ascontiguousarray(phi), np.ascontiguousarray(g0[:, 0]),
                   np.ascontiguousarray(g1[:, 0]), np.ascontiguousarray(c[0]),
                   float(d[0, 0]), np.asarray(num, float), np.asarray(den, float), **extra)

    def response(self, freq: np.ndarray) -> np.ndarray:
        """The continuous design's response at ``freq`` (Hz)."""
        return np.polyval(self.numerator, 2j * np.pi * freq) / np.polyval(
            self.denominator, 2j * np.pi * freq)

    def apply(self, signal: np.ndarray) -> np.ndarray:
        """The filter applied to a whole sampled signal (from rest), e.g. for checks."""
        out = np.empty(len(signal))
        _apply(self.phi, self.g0, self.g1, self.c, self.d, self.new_state(),
               np.ascontiguousarray(signal, dtype=float), out)
        return out

    def new_state(self) -> np.ndarray:
        """A state vector for :func:`filter_step` (at rest)."""
        return np.zeros(2 * self.phi.shape[0] + 1)


def forward_filter(model, dt: float) -> DiscreteFilter:
    """The model's rational part ``K R(s)`` (its delay left to the caller)."""
    return DiscreteFilter.from_transfer(*_rational(model), dt)


@dataclass
class InverseFilter(DiscreteFilter):
    """``Q`` of the module docstring, discretised at ``dt``, with the extra prediction
    ``tau_filter`` (s) its low-pass costs."""

    tau_filter: float = 0.0

    @classmethod
    def design(cls, model, dt: float, lowpass: float = 100.0, highpass_floor: float = 0.3,
               floor_damping: float = 0.3, shape: str = "real_pole") -> InverseFilter:
        """From a fitted model (``gain``, ``poles``, ``zeros``, ``highpass`` lists of
        ``(f, ζ)``): ``lowpass`` the corner of ``F`` (Hz), ``highpass_floor`` the ratio
        ``ω_l/ω_h`` down to which each high-pass section is inverted (1 = not at all) and
        ``floor_damping`` its ``ζ_l`` (the phase lead left at ``f`` is ``≈ 2ζ_l f_l / f``),
        ``shape`` that of ``F`` (module docstring)."""
        if not 0.0 < highpass_floor <= 1.0:
            raise ValueError(f"highpass_floor must be in (0, 1], got {highpass_floor}")
        num = np.array([1.0 / model.gain])
        den = np.array([1.0])
        for f, z in model.poles:  # inverse of ω²/(…): (…)/ω²
            num = np.polymul(num, _section(f, z) / (2 * np.pi * f) ** 2)
        for f, z in model.zeros:
            den = np.polymul(den, _section(f, z) / (2 * np.pi * f) ** 2)
        for f, z in model.highpass:
            if highpass_floor < 1.0:
                num = np.polymul(num, _section(f, z))
                den = np.polymul(den, _section(f * highpass_floor, floor_damping))
        order = (num.size - 1) - (den.size - 1)
        wf = 2 * np.pi * lowpass
        tau = 0.0
        if order > 0:
            if shape == "butterworth":
                lp = scipy.signal.butter(order, wf, analog=True, output="ba")[1]
            elif shape == "real_pole":
                lp = np.poly(np.full(order, -wf))
            else:
                raise ValueError(f"inverse low-pass shape must be 'real_pole' or "
                                 f"'butterworth', got {shape!r}")
            lp = lp / lp[-1]
            tau = float(lp[-2])
            den = np.polymul(den, lp)
        if np.any(np.roots(den).real >= 0) if den.size > 1 else False:
            raise ValueError("table model inverse: the model has a zero in the right "
                             "half-plane (not minimum phase); refit with fewer sections")
        return cls.from_transfer(num, den, dt, tau_filter=tau)


@njit(cache=True, nogil=True)
def filter_step(phi, g0, g1, c, d, st, u, first) -> float:
    """One FOH step of a :class:`DiscreteFilter` for input ``u`` at this step; ``st`` holds the
    state (``n``), scratch (``n``) and the last input; returns ``Q``'s output now."""
    n = phi.shape[0]
    if first:
        for i in range(n):
            st[i] = 0.0
    else:
        up = st[2 * n]
        for i in range(n):
            s = g0[i] * up + g1[i] * u
            for j in range(n):
                s += phi[i, j] * st[j]
            st[n + i] = s
        for i in range(n):
            st[i] = st[n + i]
    st[2 * n] = u
    y = d * u
    for i in range(n):
        y += c[i] * st[i]
    return y


@njit(cache=True, nogil=True)
def _apply(phi, g0, g1, c, d, st, signal, out) -> None:
    for k in range(signal.size):
        out[k] = filter_step(phi, g0, g1, c, d, st, signal[k], k == 0)
