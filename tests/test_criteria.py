"""RTHS benchmark criteria J1–J9 (design §12.4) on signals with closed-form answers."""

import numpy as np
import pytest

from rtdst.results.criteria import nrms_error, peak_error, tracking_criteria

DT = 1.0 / 1024.0


def _signal(n: int = 8192, seed: int = 3) -> np.ndarray:
    """Band-limited random signal (0.5–20 Hz), smooth enough for a sub-step delay."""
    rng = np.random.default_rng(seed)
    spec = np.fft.rfft(rng.standard_normal(n))
    f = np.fft.rfftfreq(n, DT)
    spec[(f < 0.5) | (f > 20.0)] = 0.0
    return np.fft.irfft(spec, n)


def _delayed(x: np.ndarray, delay: float) -> np.ndarray:
    """``x(t − delay)`` of a periodic band-limited signal, exact (Fourier shift)."""
    f = np.fft.rfftfreq(x.size, DT)
    return np.fft.irfft(np.fft.rfft(x) * np.exp(-2j * np.pi * f * delay), x.size)


@pytest.mark.parametrize("steps", [0.0, 3.0, 7.4, -2.5])
def test_j1_of_a_pure_delay_is_the_delay(steps):
    # a periodic signal shifted by τ: the correlation peak is at τ; the parabola through three
    # samples of a smooth peak is accurate to far below a step (1 % of a step here)
    x = _signal()
    j = tracking_criteria(x, _delayed(x, steps * DT), DT)
    assert j["J1"] == pytest.approx(1e3 * steps * DT, abs=0.01 * 1e3 * DT)


def test_scaled_copy_gives_known_nrms_and_peak_errors():
    # a = (1 + ε) d: a − d = ε d, so J2 = J3 = 100 |ε| and J1 = 0
    x = _signal()
    j = tracking_criteria(x, 1.03 * x, DT)
    assert j["J2"] == pytest.approx(3.0, rel=1e-12)
    assert j["J3"] == pytest.approx(3.0, rel=1e-12)
    assert j["J1"] == pytest.approx(0.0, abs=1e-9)


def test_sine_delay_nrms_closed_form():
    # d = sin ωt, a = sin ω(t − τ): rms(a − d)/rms(d) = 2 |sin(ωτ/2)| over whole periods
    w, tau = 2 * np.pi * 2.0, 0.004
    t = np.arange(4096) * DT  # 4 s = 8 whole periods
    d, a = np.sin(w * t), np.sin(w * (t - tau))
    assert nrms_error(d, a) == pytest.approx(100 * 2 * abs(np.sin(w * tau / 2)), rel=1e-9)
    assert peak_error(d, a) == pytest.approx(100 * 2 * abs(np.sin(w * tau / 2)), rel=1e-4)


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="at least 3"):
        tracking_criteria([1.0], [1.0], DT)
    with pytest.raises(ValueError, match="non-finite"):
        nrms_error([1.0, np.nan, 2.0], [1.0, 1.0, 1.0])


@pytest.fixture(scope="module")
def simulation():
    from rtdst.config import paper_config, with_overrides
    from rtdst.workflow import build, simulate

    cfg = with_overrides(paper_config(), {"soil.dimension": 2, "soil.element_size": 2.0,
                                          "ground_motion.duration": 2.0})
    return simulate(build(cfg))


def _as_test(sim, scale: float):
    """A 'test' whose S1 histories are ``scale`` × the simulation's and whose table follows
    its target with the same factor."""
    ts = sim.copy(deep=True)
    for name in ("S1_displacement", "S1_acceleration", "S1_shear"):
        ts[name] = ts[name] * scale
    target = ts["ground_acceleration"].values[:, 0]
    ts["table_target"] = ("time", target)
    ts["table_achieved"] = ("time", scale * target)
    ts.attrs.update(physical="S1", completed=1, stopped_because="completed")
    return ts


def test_j4_to_j9_of_a_scaled_structure(simulation):
    # y = (1 + ε) y_ref on every history: every NRMS and peak error is 100 |ε| exactly
    from rtdst.results.criteria import criteria

    crit = criteria(_as_test(simulation, 1.02), simulation)
    for key in ("J2", "J3", "J4", "J5", "J6", "J7", "J8", "J9"):
        assert crit[key] == pytest.approx(2.0, rel=1e-9), key
    assert crit["floors"]["nrms_pct"] == pytest.approx([2.0] * 4, rel=1e-9)
    assert crit["partial"] is False
    assert crit["samples"] == simulation.sizes["time"]


def test_a_stopped_test_is_compared_over_its_samples_and_marked_partial(simulation):
    from rtdst.results.criteria import criteria, criteria_block

    full = _as_test(simulation, 1.0)
    n = simulation.sizes["time"] // 2
    stopped = full.isel(time=slice(0, n))
    stopped.attrs.update(completed=0, stopped_because="table displacement limit")
    crit = criteria(stopped, simulation)
    assert crit["partial"] is True and crit["samples"] == n
    assert crit["span_s"] == pytest.approx(n * float(simulation["time"][1]), rel=1e-9)
    assert any("stopped early" in note for note in crit["notes"])
    assert crit["J4"] == pytest.approx(0.0, abs=1e-9)  # identical over the samples it has
    # runs that are not comparable: an error in the summary, not an exception
    other = simulation.copy(deep=True)
    other["ground_acceleration"] = other["ground_acceleration"] * 2.0
    assert "scaling" in criteria_block(full, other)["error"]


def test_j2_achieved_is_the_true_tables_nrms(simulation):
    """``J2_achieved`` scores the table's true acceleration, J2 the measured one: a true
    table ``(1 + ε)`` × the target read through white noise of RMS ``σ`` gives
    ``J2_achieved = 100 ε`` exactly and ``J2 = 100 √(ε² + σ²/rms²)`` (noise independent of
    the motion; within 2 % at 2049 samples); without the truth there is no ``J2_achieved``."""
    from rtdst.results.criteria import criteria

    ts = _as_test(simulation, 1.01)
    target = ts["table_target"].values
    rms = float(np.sqrt(np.mean(target**2)))
    sigma = 0.03 * rms
    truth = ts["table_achieved"].values.copy()
    ts["table_achieved_true"] = ("time", truth)
    ts["table_achieved"] = ("time", truth + sigma * np.random.default_rng(5).standard_normal(
        truth.size))
    crit = criteria(ts, simulation)
    assert crit["J2_achieved"] == pytest.approx(1.0, rel=1e-9)
    assert crit["J2"] == pytest.approx(100 * np.hypot(0.01, 0.03), rel=0.02)
    assert "J2_achieved" not in criteria(_as_test(simulation, 1.01), simulation)


def test_a_virtual_lab_records_the_true_table_acceleration(simulation):
    """The default virtual lab (noise 0.01 m/s², 16-bit LSB) on 2 s of El Centro: the record
    holds the table's true acceleration; the measured minus the true is the sensors' noise,
    RMS within 10 % of ``√(σ² + q²/12)``; ``J2_achieved`` < J2."""
    from rtdst.config import paper_config, with_overrides
    from rtdst.results.criteria import criteria
    from rtdst.workflow import build, run_test

    cfg = with_overrides(paper_config(), {"soil.dimension": 2, "soil.element_size": 2.0,
                                          "ground_motion.duration": 2.0})
    ts = run_test(build(cfg))
    lab = cfg.test.virtual_lab
    noise = ts["table_achieved"].values - ts["table_achieved_true"].values
    floor = float(np.sqrt(lab.noise_rms**2 + lab.lsb**2 / 12.0))
    assert float(np.sqrt(np.mean(noise**2))) == pytest.approx(floor, rel=0.1)
    crit = criteria(ts, simulation)
    assert crit["J2_achieved"] < crit["J2"]
