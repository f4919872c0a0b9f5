"""Compiled Cholesky factor and solve of a small symmetric positive-definite matrix, in place
and allocation-free, for the step kernels: the virtual lab's implicit storeys and the model
updating filter's gain (design §14)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, error_model="numpy")
def cholesky(a: np.ndarray, scale: float, out: np.ndarray) -> bool:
    """Lower Cholesky factor of ``scale · a`` into ``out`` (``out`` may be ``a``; its upper
    triangle is zeroed); False if not positive definite."""
    n = a.shape[0]
    for j in range(n):
        d = scale * a[j, j]
        for k in range(j):
            d -= out[j, k] * out[j, k]
        if not d > 0.0:
            return False
        d = math.sqrt(d)
        out[j, j] = d
        for i in range(j + 1, n):
            v = scale * a[i, j]
            for k in range(j):
                v -= out[i, k] * out[j, k]
            out[i, j] = v / d
        for i in range(j):
            out[i, j] = 0.0
    return True


@njit(cache=True, nogil=True, error_model="numpy")
def solve_factored(low: np.ndarray, b: np.ndarray, x: np.ndarray) -> None:
    """``x`` ← ``(L Lᵀ)⁻¹ b`` for the lower factor ``low`` = L (``x`` may be ``b``)."""
    n = b.size
    for i in range(n):
        t = b[i]
        for k in range(i):
            t -= low[i, k] * x[k]
        x[i] = t / low[i, i]
    for i in range(n - 1, -1, -1):
        t = x[i]
        for k in range(i + 1, n):
            t -= low[k, i] * x[k]
        x[i] = t / low[i, i]
