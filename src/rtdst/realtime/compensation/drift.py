"""The table's low-frequency tracking error fed back (design §12.10).

A yielding specimen integrates the table's error in its own band (below ~3 Hz, where its
plastic set is made) into a permanent offset; the feed-forward, the outer loop and the
disturbance observer leave a few tenths of a percent there (they act on all frequencies at
once, and a target rich in 20–40 Hz, where the model and the inverse are inexact, biases
them). What is left is measured directly: the error of the table's acceleration against the
target at the same step, ``e_k = d_k − a_k``, low-passed, is fed back as a correction of the
inverse's input,

    u_k = clip(g L[e]_k, ±u_max),      L(s) = ω_d/(s + ω_d)

(``g`` the loop gain, ``ω_d = 2π f_d`` its band, ``u_max`` the bound). Through the table
(``≈ e^{−sh}`` in that band) the error becomes ``E/(1 + g L e^{−sh})``: reduced by ``1 + g``
well inside the band, and — a first-order ``L`` — hardly amplified above it (the sensitivity's
peak is ``1/|1 + g L e^{−sh}|``, small for ``g L`` small where ``ωh`` is large). The sensors'
noise enters only through ``L``'s band. :func:`drift_step` (numba, no allocation) is one step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from rtdst.realtime.inverse import DiscreteFilter, filter_step

# par slots: loop gain, bound of the correction
_GAIN, _LIMIT = 0, 1


@dataclass
class DriftLoop:
    """The low-frequency feedback of the module docstring: loop ``gain``, its band
    ``lowpass`` (Hz) and the bound ``limit`` (m/s²) of its correction, at step ``dt``."""

    gain: float
    lowpass: DiscreteFilter
    limit: float

    @classmethod
    def design(cls, dt: float, gain: float, band: float, limit: float,
               rolloff: float = 0.0) -> DriftLoop:
        if not gain >= 0.0 or not band > 0.0 or not limit > 0.0 or not rolloff >= 0.0:
            raise ValueError(f"drift loop: gain and rolloff must be ≥ 0, band and limit > 0;"
                             f" got gain {gain}, band {band} Hz, limit {limit} m/s², "
                             f"rolloff {rolloff} Hz")
        w = 2.0 * math.pi * band
        num, den = np.array([w]), np.array([1.0, w])
        if rolloff > 0.0:
            wr = 2.0 * math.pi * rolloff
            num, den = num * wr, np.polymul(den, [1.0, wr])
        return cls(float(gain), DiscreteFilter.from_transfer(num, den, dt), float(limit))

    def new_arrays(self) -> tuple:
        """``(par, low-pass matrices…, its state)`` at rest, for :func:`drift_step`."""
        f = self.lowpass
        return (np.array([self.gain, self.limit]), f.phi, f.g0, f.g1, f.c, f.d,
                f.new_state())

    @classmethod
    def idle_arrays(cls, dt: float) -> tuple:
        """Arrays of the kernels' types for a compensator without the loop (gain 0)."""
        return cls.design(dt, 0.0, 1.0, 1.0).new_arrays()


@njit(cache=True, nogil=True)
def drift_step(dr, target: float, achieved: float, first: bool) -> float:
    """The correction ``u_k`` of the inverse's input for the table's ``achieved``
    acceleration against the ``target`` at this step (0 for a loop of gain 0)."""
    par = dr[0]
    if par[_GAIN] == 0.0:
        return 0.0
    low = filter_step(dr[1], dr[2], dr[3], dr[4], dr[5], dr[6], target - achieved, first)
    return min(max(par[_GAIN] * low, -par[_LIMIT]), par[_LIMIT])
