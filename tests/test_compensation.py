"""Delay compensation: polynomial extrapolation, adaptive delay, cross-correlation delay."""

from __future__ import annotations

import numpy as np
import pytest

from rtdst.realtime.compensation import (
    AdaptiveDelayEstimator,
    PolynomialExtrapolator,
    estimate_delay_xcorr,
    polynomial_fit_matrix,
)

DT = 1.0 / 1024.0


def _band_limited(n: int, f_lo: float, f_hi: float, seed: int, delay: float = 0.0,
                  pad: int = 4096) -> np.ndarray:
    """Band-limited Gaussian noise, delayed exactly (FFT phase shift) by ``delay`` s."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=n + pad)
    spec = np.fft.rfft(x)
    f = np.fft.rfftfreq(x.size, DT)
    spec[(f < f_lo) | (f > f_hi)] = 0.0
    out = np.fft.irfft(spec * np.exp(-2j * np.pi * f * delay), x.size)[pad // 2:pad // 2 + n]
    return out / np.abs(out).max()


@pytest.mark.parametrize("order", [1, 2, 3])
@pytest.mark.parametrize("extra", [0, 3])
def test_extrapolation_exact_for_polynomials(order: int, extra: int) -> None:
    """Order p (Lagrange with p+1 samples or least squares with more) is exact to degree p."""
    ex = PolynomialExtrapolator(order, DT, n_samples=order + 1 + extra)
    rng = np.random.default_rng(order)
    coef = rng.normal(size=order + 1)
    delay = 0.0123  # 12.6 samples ahead
    t = np.arange(40) * DT
    out = [ex(float(np.polyval(coef, tk)), delay) for tk in t]
    expect = np.polyval(coef, t + delay)
    k0 = order + extra  # from then on the history holds only polynomial samples
    np.testing.assert_allclose(out[k0:], expect[k0:], rtol=1e-9, atol=1e-9)


def test_horiuchi_weights() -> None:
    ex = PolynomialExtrapolator(3, DT)
    np.testing.assert_allclose(ex.weights(DT), [4.0, -6.0, 4.0, -1.0], atol=1e-12)
    np.testing.assert_allclose(PolynomialExtrapolator(1, DT).weights(DT), [2.0, -1.0],
                               atol=1e-12)
    with pytest.raises(ValueError, match="order"):
        polynomial_fit_matrix(4, 5)
    with pytest.raises(ValueError, match="samples"):
        polynomial_fit_matrix(3, 3)


@pytest.mark.parametrize("order", [1, 2, 3])
def test_extrapolation_compensates_sine_delay(order: int) -> None:
    """A 10 ms delay on a 2 Hz sine: the compensated, delayed command tracks the desired."""
    nd = round(0.010 / DT)  # the table delays by 10 samples (9.8 ms)
    t = np.arange(4096) * DT
    desired = np.sin(2 * np.pi * 2.0 * t)
    ex = PolynomialExtrapolator(order, DT)
    sent = np.array([ex(x, nd * DT) for x in desired])
    achieved_comp = np.concatenate([np.zeros(nd), sent[:-nd]])
    achieved_raw = np.concatenate([np.zeros(nd), desired[:-nd]])
    sl = slice(200, None)
    err_comp = np.max(np.abs(achieved_comp[sl] - desired[sl]))
    err_raw = np.max(np.abs(achieved_raw[sl] - desired[sl]))
    factor = {1: 10.0, 2: 100.0, 3: 1000.0}[order]
    assert err_comp < err_raw / factor, (order, err_raw, err_comp)


def test_xcorr_recovers_fractional_delay() -> None:
    delay = 0.0103  # 10.55 samples
    cmd = _band_limited(8192, 0.2, 20.0, seed=1)
    ach = _band_limited(8192, 0.2, 20.0, seed=1, delay=delay)
    est = estimate_delay_xcorr(cmd, ach, DT, max_delay=0.1)
    assert abs(est - delay) < 0.2e-3
    assert abs(estimate_delay_xcorr(ach, cmd, DT) + delay) < 0.2e-3  # sign: lead < 0
    # noise on the achieved signal does not move the estimate
    rng = np.random.default_rng(9)
    est_noisy = estimate_delay_xcorr(cmd, ach + 0.05 * rng.normal(size=ach.size), DT, 0.1)
    assert abs(est_noisy - delay) < 0.2e-3
    with pytest.raises(ValueError, match="constant"):
        estimate_delay_xcorr(np.ones(10), np.ones(10), DT)


@pytest.mark.parametrize("gain", [1.0, 0.85])
def test_adaptive_estimator_converges(gain: float) -> None:
    delay = 0.0215
    n = 3 * 1024
    cmd = _band_limited(n, 0.3, 15.0, seed=3)
    ach = gain * _band_limited(n, 0.3, 15.0, seed=3, delay=delay)
    est = AdaptiveDelayEstimator(DT, initial_delay=0.0, max_delay=0.08)
    taus = np.array([est.update(c, a) for c, a in zip(cmd, ach, strict=True)])
    assert abs(taus[-1] - delay) < 0.1e-3
    assert abs(est.gain - gain) < 0.01
    assert np.all(np.diff(taus) <= DT / 4 + 1e-15)  # rate limit per update
    # converged within 1.5 s of data and stays there
    assert np.max(np.abs(taus[int(1.5 * 1024):] - delay)) < 0.5e-3


def test_adaptive_estimator_holds_without_excitation() -> None:
    est = AdaptiveDelayEstimator(DT, initial_delay=0.005, max_delay=0.05, window=64)
    for _ in range(500):
        tau = est.update(0.0, 0.0)
    assert tau == 0.005
    with pytest.raises(ValueError, match="initial_delay"):
        AdaptiveDelayEstimator(DT, initial_delay=0.2, max_delay=0.1)


def test_adaptive_tracks_a_change_of_delay() -> None:
    n = 4 * 1024
    cmd = _band_limited(n, 0.3, 15.0, seed=4)
    a1 = _band_limited(n, 0.3, 15.0, seed=4, delay=0.010)
    a2 = _band_limited(n, 0.3, 15.0, seed=4, delay=0.016)
    ach = np.where(np.arange(n) < n // 2, a1, a2)
    est = AdaptiveDelayEstimator(DT, initial_delay=0.010, max_delay=0.05)
    taus = np.array([est.update(c, a) for c, a in zip(cmd, ach, strict=True)])
    assert abs(taus[n // 2 - 1] - 0.010) < 0.2e-3
    assert abs(taus[-1] - 0.016) < 0.2e-3
