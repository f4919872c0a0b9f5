"""The model compensator's preview of the soil in O(modes) per step (design §12.2).

The target at ``t_{k+1} + h`` needs the soil's platform accelerations ``y_{k+s}`` (``ü_c``,
``φ̈_c`` of the physical platform) ``s = 1 … steps`` ahead, from the state ``x_k`` and the
input ``u_k`` of step ``k``, with the record ahead known and the buildings' inputs
extrapolated (their polynomial fit, :mod:`~rtdst.realtime.compensation.polynomial`). The
soil is linear and its FOH step exact (:mod:`rtdst.realtime.soil_step`), so with the
Markov parameters ``H_0 = E = C Γ1 + D``, ``H_j = C Φ^{j−1} Γ0 + C Φ^j Γ1``::

    y_{k+s} = w_k[s] + Σ_{i=1…s} H_{s−i} [0; b(i)]
    w_k[s]  = C Φ^s x_k + C Φ^{s−1} Γ0 u_k + Σ_{i=1…s} H_{s−i} [r_{k+i}; 0]

``r`` the record's load groups, ``b(i) = Σ_m a_m i^m`` the buildings' extrapolated inputs.
The second term is the coefficients ``a`` times the soil's responses to the basis ``i^m``,
computed once (:attr:`PreviewArrays.basis`). The window ``w_k[1 … W]`` (``W`` the longest
horizon the delay estimate can reach) is advanced recursively as the loop advances the soil
(``x_{k+1} = Φ x_k + Γ0 u_k + Γ1 u_{k+1}``)::

    w_{k+1}[s] = w_k[s+1] + H_s (u_{k+1} − [r_{k+1}; 0]),      s < W

and only its far end ``w_{k+1}[W]`` is read from the state, through ``C Φ^W``: O(modes)
per step, not O(modes × horizon). At ``k = 0`` the window starts from the free response of
the state the loop starts from (:attr:`PreviewArrays.start`, computed before the clock).
The result is the soil's own steps over the horizon up to rounding.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from rtdst.realtime.soil_step import SoilStateSpace

_FM = {"reassoc", "contract"}  # vectorise the readout's reduction (as the soil's kernels)


class PreviewArrays(NamedTuple):
    """The preview's arrays (two outputs ``rows``; ``W`` the window, ``n_b`` the buildings'
    inputs, ``n_m`` the extrapolation's coefficients each): Markov parameters ``h``
    (``W+1 × 2 × n_in``), ``m0[s−1] = C Φ^{s−1} Γ0`` (``W × 2 × n_in``), the far end's
    readout ``far = C Φ^W`` (``2 × n_state``), the responses to the extrapolation's basis
    (``W+1 × 2 × n_b × n_m``), the start state's free response ``start[s] = C Φ^s x_0``
    (``W+1 × 2``), the window ``w[s]`` (``W+1 × 2``) and the step's coefficients ``coef``
    (``n_b × n_m``)."""

    rows: np.ndarray
    h: np.ndarray
    m0: np.ndarray
    far: np.ndarray
    basis: np.ndarray
    start: np.ndarray
    window: np.ndarray
    coef: np.ndarray

    @classmethod
    def design(cls, soil: SoilStateSpace, rows: tuple[int, int], window: int, groups: int,
               n_coef: int, state: np.ndarray) -> PreviewArrays:
        """For outputs ``rows`` of ``soil`` over ``window`` steps, its first ``groups``
        inputs the record's and the rest extrapolated with ``n_coef`` coefficients, the loop
        starting from ``state``; the Markov parameters from the soil's own steps on unit
        impulses."""
        n_in, w = soil.n_in, window
        sel = list(rows)
        h = np.zeros((w + 1, 2, n_in))
        m0 = np.zeros((w, 2, n_in))
        for j in range(n_in):
            u = np.zeros((w + 2, n_in))
            u[1, j] = 1.0  # an impulse at step 1: y_{1+s} = H_s e_j
            h[:, :, j] = soil.simulate(u)[1:, sel]
            u = np.zeros((w + 1, n_in))
            u[0, j] = 1.0  # at step 0 (through Γ0 only): y_s = C Φ^{s−1} Γ0 e_j
            m0[:, :, j] = soil.simulate(u)[1:, sel]
        powers = np.arange(1, w + 1, dtype=float)[:, None] ** np.arange(n_coef)[None, :]
        basis = np.zeros((w + 1, 2, n_in - groups, n_coef))
        for s in range(1, w + 1):
            basis[s] = np.einsum("irc,im->rcm", h[s - 1::-1, :, groups:], powers[:s])
        start = np.zeros((w + 1, 2))
        x, zero, y = state.copy(), np.zeros(n_in), np.zeros(soil.n_out)
        for s in range(1, w + 1):
            soil.step(x, zero, zero, y)
            start[s] = y[sel]
        return cls(np.array(sel, np.int64), h, m0, soil.free_readout(sel, w), basis, start,
                   np.zeros((w + 1, 2)), np.zeros((n_in - groups, n_coef)))


@njit(cache=True, nogil=True, fastmath=_FM)
def _far_readout(far, state):
    """``C Φ^W x`` for the two outputs, one pass over the state."""
    a = 0.0
    b = 0.0
    f0 = far[0]
    f1 = far[1]
    for i in range(state.size):
        a += f0[i] * state[i]
        b += f1[i] * state[i]
    return a, b


@njit(cache=True, nogil=True)
def _entry(pv, k, s, r, free, u_now, g):
    """``w_k[s]`` of output ``r`` given the free response ``free = C Φ^s x_k``."""
    groups = g.shape[1]
    last = g.shape[0] - 1
    acc = free
    for j in range(u_now.size):
        acc += pv.m0[s - 1, r, j] * u_now[j]
    for i in range(1, s + 1):
        kk = min(k + i, last)
        for c in range(groups):
            acc += pv.h[s - i, r, c] * g[kk, c]
    return acc


@njit(cache=True, nogil=True)
def preview_advance(pv, k, state, u_now, g, fit, hist):
    """Step ``k``'s window from the loop's soil state ``state = x_k`` and input ``u_now``
    (the record's load groups ``g``), and the buildings' extrapolation coefficients from
    their ``hist`` (newest first) through ``fit``. The loop calls it at ``k = 0, 1, …``."""
    coef = pv.coef
    for c in range(coef.shape[0]):
        for m in range(coef.shape[1]):
            acc = 0.0
            for i in range(hist.shape[1]):
                acc += fit[m, i] * hist[c, i]
            coef[c, m] = acc
    win = pv.window
    w = win.shape[0] - 1
    if k == 0:
        for s in range(1, w + 1):
            for r in range(2):
                win[s, r] = _entry(pv, k, s, r, pv.start[s, r], u_now, g)
        return
    groups = g.shape[1]
    h = pv.h
    for s in range(1, w):
        for r in range(2):
            acc = win[s + 1, r]
            for j in range(groups):
                acc += h[s, r, j] * (u_now[j] - g[k, j])
            for j in range(groups, u_now.size):
                acc += h[s, r, j] * u_now[j]
            win[s, r] = acc
    a, b = _far_readout(pv.far, state)
    win[w, 0] = _entry(pv, k, w, 0, a, u_now, g)
    win[w, 1] = _entry(pv, k, w, 1, b, u_now, g)


@njit(cache=True, nogil=True)
def preview_output(pv, s):
    """The two outputs ``y_{k+s}`` (``1 ≤ s ≤ W``) of the step's preview."""
    a = pv.window[s, 0]
    b = pv.window[s, 1]
    coef = pv.coef
    for c in range(coef.shape[0]):
        for m in range(coef.shape[1]):
            a += coef[c, m] * pv.basis[s, 0, c, m]
            b += coef[c, m] * pv.basis[s, 1, c, m]
    return a, b
