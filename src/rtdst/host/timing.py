"""Timing statistics every run reports (µs)."""

from __future__ import annotations

import math

import numpy as np


def timing_stats(values_us: np.ndarray) -> dict[str, float]:
    """``{median, p99, p999, max}`` of a timing array (µs); NaNs when empty."""
    v = np.asarray(values_us, float)
    if v.size == 0:
        return {"median": math.nan, "p99": math.nan, "p999": math.nan, "max": math.nan}
    q = np.percentile(v, [50.0, 99.0, 99.9])
    return {"median": float(q[0]), "p99": float(q[1]), "p999": float(q[2]),
            "max": float(v.max())}
