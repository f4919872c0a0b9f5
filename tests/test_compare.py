"""Comparison metrics (RTHS benchmark): peak error, NRMS error, tracking delay."""

from __future__ import annotations

import numpy as np
import pytest

from rtdst.results import compare_histories, tracking_delay


def _band_limited(n: int, dt: float, seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    spectrum = np.fft.rfft(rng.standard_normal(n))
    spectrum[np.fft.rfftfreq(n, dt) > 15.0] = 0.0
    return np.fft.irfft(spectrum, n)


@pytest.mark.parametrize("delay", [0.0, 0.0042, 0.0105, -0.003])
def test_tracking_delay_recovers_a_known_sub_step_delay(delay: float):
    """A band-limited signal delayed by a non-integer number of steps (Fourier shift)."""
    dt, n = 1 / 1024, 8192
    ref = _band_limited(n, dt)
    freq = np.fft.rfftfreq(n, dt)
    late = np.fft.irfft(np.fft.rfft(ref) * np.exp(-2j * np.pi * freq * delay), n)
    assert tracking_delay(ref, late, dt) == pytest.approx(delay, abs=2e-4)


def test_peak_and_nrms_errors_closed_form():
    """test = 1.1 × numerical: peak error 10 %, NRMS error 10 %, no delay."""
    t = np.linspace(0, 10, 5001)
    num = np.sin(2 * np.pi * 1.3 * t) * np.exp(-0.1 * t)
    m = compare_histories(1.1 * num, num, t[1] - t[0])
    assert m["error_pct"] == pytest.approx(10.0)
    assert m["nrms_pct"] == pytest.approx(10.0)
    assert m["delay_ms"] == pytest.approx(0.0, abs=1e-6)
    assert m["test"] == pytest.approx(1.1 * np.abs(num).max())
