"""The servo re-tuned on line (design §12.9): bounded, quiet without excitation, and it
recovers a servo 30 % off the identified one."""

import numpy as np
import pytest

from rtdst.config import paper_config, with_overrides
from rtdst.config.schema import TableModelConfig
from rtdst.realtime.compensation.delay import AdaptiveDelayEstimator, adaptive_delay_update
from rtdst.realtime.compensation.servo import (
    BETA1,
    BETA2,
    ServoAdaptation,
    servo_correct,
    servo_update,
)
from rtdst.results.criteria import tracking_criteria
from rtdst.workflow import build, excitation_for, run_test

pytestmark = pytest.mark.usefixtures("private_cache")

DT = 1.0 / 1024.0
MODEL = TableModelConfig(delay=0.010, poles=[[20.0, 0.7]])
SMALL = {"soil.dimension": 2, "soil.element_size": 2.0, "ground_motion.duration": 8.0,
         "reduction.criterion": "participation"}
# a virtual table that is exactly "pure delay + 2nd-order servo" (no band, CSI or noise),
# identified as 10 ms + 20 Hz, ζ 0.7
EXACT_TABLE = {"test.virtual_lab.band": [], "test.virtual_lab.csi": False,
               "test.virtual_lab.noise_rms": 0.0, "test.virtual_lab.lsb": 0.0,
               "test.compensation.method": "model",
               "test.table_model": {"delay": 0.010, "poles": [[20.0, 0.7]]}}


def _drive(command: np.ndarray, achieved: np.ndarray, limit: float = 2.0) -> tuple:
    """The delay estimator and the servo estimator on given (input, achieved) series, as
    the model kernel calls them; returns the servo state and the largest |correction|."""
    est = AdaptiveDelayEstimator(DT, initial_delay=0.0124, max_delay=0.035,
                                 min_excitation=1.0)
    sv = ServoAdaptation.design(MODEL, DT, 100.0, "real_pole", window=0.5, time=0.5,
                                limit=limit, leak=0.02, band=3.0).new_arrays(
        est.cbuf.size // 2)
    largest = 0.0
    last = 0.0
    for k in range(command.size):
        tau = adaptive_delay_update(est.par, est.state, est.cbuf, est.abuf, last,
                                    achieved[k])
        servo_update(sv, est.par, est.state, est.cbuf, achieved[k], tau)
        largest = max(largest, abs(servo_correct(sv, command[k], k == 0)))
        last = command[k]
    return sv[1], largest


def test_quiet_signal_leaves_the_model_alone():
    """No excitation (the input at rest, the achieved acceleration only the sensors' white
    noise, 0.01 m/s²): the jerk² gate holds the estimator, so the coefficients stay exactly
    at the identified model's (β = 0) and the correction is exactly 0."""
    rng = np.random.default_rng(0)
    n = 4096
    state, largest = _drive(np.zeros(n), 0.01 * rng.standard_normal(n))
    assert state[BETA1] == 0.0 and state[BETA2] == 0.0
    assert largest == 0.0


def test_coefficients_stay_bounded_on_an_unrelated_response():
    """An excited input with an achieved acceleration unrelated to it (independent noise of
    the same RMS, the worst case for a fit): the coefficients never leave ±limit and the
    correction stays finite (bounded by limit × the filters' gains × the input)."""
    rng = np.random.default_rng(1)
    n = 8192
    command = np.cumsum(rng.standard_normal(n)) * 0.05  # a random walk: plenty of jerk
    state, largest = _drive(command, np.std(command) * rng.standard_normal(n), limit=0.5)
    assert abs(state[BETA1]) <= 0.5 and abs(state[BETA2]) <= 0.5
    assert np.isfinite(largest)


def _j2(servo_frequency: float, on: bool) -> tuple[float, float]:
    cfg = with_overrides(paper_config(), {
        **SMALL, **EXACT_TABLE, "test.virtual_lab.servo_frequency": servo_frequency,
        "test.compensation.model.servo_adaptation": on})
    model = build(cfg)
    ts = run_test(model, excitation_for(model))
    late = ts["time"].values >= 4.0  # after El Centro's first strong seconds
    whole = tracking_criteria(ts["table_target"].values, ts["table_achieved"].values,
                              model.dt)["J2"]
    window = tracking_criteria(ts["table_target"].values[late],
                               ts["table_achieved"].values[late], model.dt)["J2"]
    return whole, window


def test_recovers_a_servo_thirty_percent_slow():
    """El Centro 0.07 g, 8 s, on an exact table (delay + servo) identified at 20 Hz whose
    servo is at 14 Hz (× 0.7). With gain and delay only the table misses the target by
    J2 = 2.98 % over 4–8 s (3.03 % overall; measured); re-tuning the servo brings it to
    1.29 % (1.62 %). Asserted: at most 0.6 × the gain-and-delay figure over 4–8 s and
    ≤ 1.6 % there (tolerance ~25 % over the measured values). On the table the model
    describes (20 Hz) it changes nothing that matters: J2 0.31 % against 0.37 % over 4–8 s,
    asserted within 10 % of gain-and-delay or better."""
    off_all, off = _j2(14.0, False)
    on_all, on = _j2(14.0, True)
    assert on <= 0.6 * off and on <= 1.6
    assert on_all < off_all
    exact_off = _j2(20.0, False)[1]
    exact_on = _j2(20.0, True)[1]
    assert exact_on <= 1.1 * exact_off


def test_filters_are_the_servo_polynomial_forms():
    """``G_i = (s/ω_m)^i Q₁/D`` and ``φ_i = (s/ω_m)^i/D`` with ``D = 1 + 2ζ s/ω + s²/ω²`` of
    the model's servo (20 Hz, ζ 0.7) and ``Q₁`` the inverse that leaves the high-pass alone,
    from their closed forms (1e-12); so that ``c = Q[u] + β₁G₁[u] + β₂G₂[u]`` is the inverse
    of a servo ``D + β₁ s/ω + β₂ s²/ω²`` exactly: checked at β = (0.6, 1.04), the 14 Hz,
    ζ 0.7 servo written in the 20 Hz one's terms."""
    from rtdst.realtime.inverse import InverseFilter

    servo = ServoAdaptation.design(MODEL, DT, 100.0, "real_pole", window=0.5, time=0.5,
                                   limit=2.0, leak=0.0, band=3.0)
    f = np.array([0.5, 3.0, 12.0, 40.0])
    s = 2j * np.pi * f
    w = 2 * np.pi * 20.0
    d = 1.0 + 1.4 * s / w + (s / w) ** 2
    q1 = InverseFilter.design(MODEL, DT, 100.0, 1.0).response(f)
    for i in (1, 2):
        np.testing.assert_allclose(servo.command[i - 1].response(f), (s / w) ** i * q1 / d,
                                   rtol=1e-12)
        np.testing.assert_allclose(servo.regressor[i - 1].response(f), (s / w) ** i / d,
                                   rtol=1e-12)
    wl = 2 * np.pi * 14.0
    beta = (1.4 * w / wl - 1.4, (w / wl) ** 2 - 1.0)
    corrected = (q1 + beta[0] * servo.command[0].response(f)
                 + beta[1] * servo.command[1].response(f))
    q_exact = InverseFilter.design(TableModelConfig(delay=0.010, poles=[[14.0, 0.7]]), DT,
                                   100.0, 1.0).response(f)
    np.testing.assert_allclose(corrected, q_exact, rtol=1e-10)


def test_a_model_without_a_servo_pair_is_refused():
    with pytest.raises(ValueError, match="servo pole"):
        ServoAdaptation.design(TableModelConfig(delay=0.01), DT, 100.0, "real_pole",
                               window=0.5, time=0.5, limit=2.0, leak=0.0, band=3.0)
