"""The table's low-frequency tracking error fed back (design §12.10), against closed forms."""

import numpy as np
import pytest
from scipy import signal

from rtdst.config import paper_config, with_overrides
from rtdst.realtime.compensation.drift import DriftLoop, drift_step
from rtdst.workflow import build, excitation_for, run_test

DT = 1.0 / 1024.0


@pytest.mark.parametrize("rolloff", [0.0, 6.0])
def test_lowpass_is_its_closed_form(rolloff):
    """A unit error from t = 0 (constant, so piecewise linear: FOH is exact) gives the step
    response of ``L``: ``g (1 − e^{−ω_d t})``, and with the roll-off pole ``ω_r``
    ``g (1 − (ω_r e^{−ω_d t} − ω_d e^{−ω_r t})/(ω_r − ω_d))``, to 1e-12; gain 0 gives
    exactly 0."""
    loop = DriftLoop.design(DT, gain=2.5, band=1.5, limit=10.0, rolloff=rolloff)
    arrays = loop.new_arrays()
    t = np.arange(2048) * DT
    out = np.array([drift_step(arrays, 1.0, 0.0, k == 0) for k in range(t.size)])
    wd, wr = 2 * np.pi * 1.5, 2 * np.pi * rolloff
    step = 1.0 - np.exp(-wd * t) if rolloff == 0.0 else \
        1.0 - (wr * np.exp(-wd * t) - wd * np.exp(-wr * t)) / (wr - wd)
    # the filter starts at rest with the input 1 at t = 0, held (piecewise linear) after
    np.testing.assert_allclose(out, 2.5 * step, rtol=0, atol=1e-12)
    idle = DriftLoop.idle_arrays(DT)
    assert all(drift_step(idle, 1.0, 0.0, k == 0) == 0.0 for k in range(10))


def test_correction_is_bounded():
    loop = DriftLoop.design(DT, gain=5.0, band=1.0, limit=0.03)
    arrays = loop.new_arrays()
    out = np.array([drift_step(arrays, 100.0 * (-1) ** (k // 500), 0.0, k == 0)
                    for k in range(4000)])
    assert np.abs(out).max() == pytest.approx(0.03, abs=0)
    assert out.min() == pytest.approx(-0.03, abs=0)


@pytest.mark.parametrize("f0", [0.3, 1.0, 8.0])
def test_closed_loop_through_a_delay_is_the_sensitivity(f0):
    """The loop around a table that answers a correction ``n`` steps late (``a = w + u(t −
    h)``, ``w`` the error it would make alone, target 0): the steady error is ``W / (1 + g
    L(iω) e^{−iωh})`` (``L = ω_d/(s + ω_d)``), amplitude within 0.5 %. Reduced 3.5× at
    0.3 Hz (g = 3, 1 Hz, h = 14 ms); at 8 Hz amplified by 17 % (the sensitivity's peak is
    1.23 at 13 Hz: the price of feedback through a delay)."""
    g, band, n = 3.0, 1.0, 14
    arrays = DriftLoop.design(DT, gain=g, band=band, limit=1e9).new_arrays()
    steps = round(40.0 / DT)
    t = np.arange(steps) * DT
    w = np.sin(2 * np.pi * f0 * t)
    u = np.zeros(steps + n)
    err = np.empty(steps)
    for k in range(steps):
        achieved = w[k] + u[k]  # u[k] holds the correction sent n steps before
        err[k] = -achieved
        u[k + n] = drift_step(arrays, 0.0, achieved, k == 0)
    s = 2j * np.pi * f0
    wd = 2 * np.pi * band
    sens = 1.0 / abs(1.0 + g * wd / (s + wd) * np.exp(-s * n * DT))
    tail = t > 20.0
    amplitude = np.sqrt(2.0 * np.mean(err[tail] ** 2))
    assert amplitude == pytest.approx(sens, rel=5e-3)
    if f0 == 0.3:
        assert amplitude < 1 / 3.4
    if f0 == 8.0:
        assert 1.1 < amplitude < 1.2


def test_model_compensation_with_a_gain_error_tracks_better_below_one_hertz():
    """The model method on a table whose model's gain is 3 % off (exact delay and servo, no
    band, CSI or noise; outer loop and observer off, so nothing else corrects it; El Centro
    0.07 g, 8 s): the table's error below 1 Hz (both signals zero-phase low-passed) drops by
    about ``1/|1 + g L|`` (0.26–0.35 below 1 Hz for g = 3, 1 Hz; measured 0.31×, asserted
    ≤ 0.35×) and the whole error does not grow (measured 0.95×)."""
    base = with_overrides(paper_config(), {
        "soil.dimension": 2, "soil.element_size": 2.0, "ground_motion.duration": 8.0,
        "reduction.criterion": "participation",
        "test.virtual_lab.band": [], "test.virtual_lab.csi": False,
        "test.virtual_lab.noise_rms": 0.0, "test.virtual_lab.lsb": 0.0,
        "test.compensation.method": "model", "test.compensation.adaptive_delay": False,
        "test.compensation.model.disturbance_ratio": 0.0,
        "test.table_model": {"delay": 0.010, "poles": [[20.0, 0.7]], "gain": 1.03}})
    sos = signal.butter(4, 1.0, output="sos", fs=1.0 / DT)
    low, whole = [], []
    for gain in (0.0, 3.0):
        cfg = with_overrides(base, {"test.compensation.model.drift_gain": gain})
        model = build(cfg)
        ts = run_test(model, excitation_for(model))
        target, achieved = ts["table_target"].values, ts["table_achieved_true"].values
        e = signal.sosfiltfilt(sos, achieved - target)
        low.append(np.sqrt(np.mean(e**2)))
        whole.append(np.sqrt(np.mean((achieved - target) ** 2)))
    assert low[1] <= 0.35 * low[0]
    assert whole[1] <= 1.02 * whole[0]
