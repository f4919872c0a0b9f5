"""Bilinear ("double broken line") storey springs, paper Fig. 7, design §2.3 — numba kernels.

Each storey spring is a linear spring ``α K1`` in parallel with an elastic–perfectly-plastic
spring of stiffness ``(1−α) K1`` and yield force ``(1−α) F_y``: yield at ``F_y`` (drift
``u_y = F_y / K1``), post-yield slope ``α K1``, unloading slope ``K1``, elastic range ``2 F_y``
(kinematic hardening). The return mapping of the EPP branch is exact and the tangent is the
consistent one (``K1`` elastic, ``α K1`` plastic). The kernels run every real-time step: they
write into caller-owned arrays and never allocate.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, inline="always")
def epp_plastic_drift(drift: float, k1: float, fy: float, plastic: float) -> float:
    """The EPP branch's plastic drift after the exact return mapping at ``drift`` from the
    committed ``plastic`` (its force is ``(1 − α) k1 (drift − result)``)."""
    trial = k1 * (drift - plastic)  # EPP force / (1 − α), elastic trial
    if trial > fy:
        return drift - fy / k1
    if trial < -fy:
        return drift + fy / k1
    return plastic


@njit(cache=True, nogil=True)
def bilinear_storeys(drift: np.ndarray, k1: np.ndarray, fy: np.ndarray, alpha: float,
                     plastic: np.ndarray, shear_out: np.ndarray, tangent_out: np.ndarray,
                     plastic_out: np.ndarray) -> None:
    """Storey shear, tangent and trial plastic drift at drift ``drift``.

    ``plastic`` is the committed plastic drift of the EPP branch at the start of the step;
    the caller commits ``plastic_out`` → ``plastic`` once the step has converged.
    ``fy = inf`` gives a linear spring.
    """
    for i in range(drift.size):
        d = drift[i]
        trial = k1[i] * (d - plastic[i])
        p = epp_plastic_drift(d, k1[i], fy[i], plastic[i])
        plastic_out[i] = p
        shear_out[i] = alpha * k1[i] * d + (1.0 - alpha) * k1[i] * (d - p)
        tangent_out[i] = alpha * k1[i] if trial > fy[i] or trial < -fy[i] else k1[i]


@njit(cache=True, nogil=True)
def floor_forces(shear: np.ndarray, out: np.ndarray) -> None:
    """Restoring force on each floor from the storey shears: ``f_i = V_i − V_{i+1}``."""
    n = shear.size
    for i in range(n - 1):
        out[i] = shear[i] - shear[i + 1]
    if n > 0:
        out[n - 1] = shear[n - 1]
