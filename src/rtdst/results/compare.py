"""How well a test matched the numerical simulation: the metrics of the RTHS benchmark problem.

For each building and each of the paper's three responses (top-floor displacement, top-floor
absolute acceleration, ground-storey shear — paper §4.2, Figs. 11–17):

- ``error_pct`` — peak error, ``100 (max|test| − max|num|) / max|num|`` (the paper's "error");
- ``nrms_pct`` — normalised RMS error, ``100 · rms(test − num) / rms(num)`` over the common
  time span (the J-type criterion of the RTHS benchmark problems);
- ``delay_ms`` — tracking delay, the lag that maximises the cross-correlation of the two
  histories, refined to a fraction of a step by a parabola through the peak; positive when the
  test lags the simulation.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from rtdst.results.dataset import RESPONSES, building_names, response


def tracking_delay(reference: np.ndarray, signal: np.ndarray, dt: float,
                   max_lag: float = 0.1) -> float:
    """Lag (s) of ``signal`` behind ``reference`` by cross-correlation, sub-step refined."""
    a = np.asarray(reference, dtype=float) - np.mean(reference)
    b = np.asarray(signal, dtype=float) - np.mean(signal)
    n = min(a.size, b.size)
    a, b = a[:n], b[:n]
    if not np.any(a) or not np.any(b):
        return 0.0
    lags = int(min(n - 1, round(max_lag / dt)))
    size = 1 << int(np.ceil(np.log2(2 * n)))
    corr = np.fft.irfft(np.conj(np.fft.rfft(a, size)) * np.fft.rfft(b, size), size)
    window = np.concatenate([corr[-lags:], corr[:lags + 1]]) if lags else corr[:1]
    # normalise each lag by the energies of the overlapping parts (correlation coefficient),
    # so that neither a shrinking overlap nor a decaying record biases the peak
    ea, eb = np.concatenate([[0.0], np.cumsum(a**2)]), np.concatenate([[0.0], np.cumsum(b**2)])
    lag = np.arange(-lags, lags + 1)
    pos = np.maximum(lag, 0)
    neg = np.maximum(-lag, 0)
    energy_a = ea[n - pos] - ea[neg]
    energy_b = eb[n - neg] - eb[pos]
    window = window / np.sqrt(np.maximum(energy_a * energy_b, 1e-300))
    k = int(np.argmax(window))
    shift = 0.0
    if 0 < k < window.size - 1:
        y0, y1, y2 = window[k - 1], window[k], window[k + 1]
        denom = y0 - 2 * y1 + y2
        shift = 0.5 * (y0 - y2) / denom if denom != 0 else 0.0
    return (k - lags + shift) * dt


def compare_histories(test: np.ndarray, numerical: np.ndarray, dt: float) -> dict[str, float]:
    """Peak values, peak error %, NRMS error % and tracking delay of one response."""
    n = min(test.size, numerical.size)
    t, s = np.asarray(test[:n], dtype=float), np.asarray(numerical[:n], dtype=float)
    peak_t, peak_s = float(np.abs(t).max()), float(np.abs(s).max())
    rms = float(np.sqrt(np.mean(s**2)))
    return {
        "test": peak_t,
        "numerical": peak_s,
        "error_pct": 100.0 * (peak_t - peak_s) / peak_s if peak_s else float("nan"),
        "nrms_pct": 100.0 * float(np.sqrt(np.mean((t - s) ** 2))) / rms if rms else float("nan"),
        "delay_ms": 1e3 * tracking_delay(s, t, dt),
    }


def compare(test: xr.Dataset, numerical: xr.Dataset) -> dict[str, dict[str, dict[str, float]]]:
    """``{building: {response: metrics}}`` for every building in both datasets."""
    dt_t = float(test["time"][1] - test["time"][0])
    dt_s = float(numerical["time"][1] - numerical["time"][0])
    if not np.isclose(dt_t, dt_s, rtol=1e-9):
        raise ValueError(f"compare: the test's step {dt_t:g} s differs from the simulation's "
                         f"{dt_s:g} s; run both at the same rate")
    names = [n for n in building_names(test) if n in building_names(numerical)]
    if not names:
        raise ValueError("compare: the two files have no building in common")
    return {name: {key: compare_histories(response(test, name, key),
                                          response(numerical, name, key), dt_t)
                   for key in RESPONSES}
            for name in names}
