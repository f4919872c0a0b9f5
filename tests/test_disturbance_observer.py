"""The table's disturbance observer (design §12.6): the model it runs, the free vibration it
predicts, the loop kernel with it allocating nothing."""

from types import SimpleNamespace

import numpy as np
import pytest
import scipy.signal

from conftest import loop_allocations
from rtdst.config import paper_config, with_overrides
from rtdst.lab import VirtualLab
from rtdst.lab.factory import specimen_for
from rtdst.realtime.compensation.disturbance import (
    DisturbanceObserver,
    observer_predict,
    observer_step,
)
from rtdst.realtime.partitioned import PartitionedTest
from rtdst.workflow import build, excitation_for

DT = 1.0 / 1024.0
# a table with a lightly damped coupled mode (observed) and a servo (not: ζ > 0.2)
MODEL = SimpleNamespace(gain=0.98, delay=12 * DT, poles=[(3.0, 0.03), (20.0, 0.7)],
                        zeros=[(3.2, 0.03)], highpass=[(0.1, 0.7)])


def _observe(obs, sent, achieved, delay_steps=MODEL.delay / DT, gain=1.0, ahead=0.0):
    arrays = obs.new_arrays()
    delta = np.empty(sent.size)
    predicted = np.empty(sent.size)
    for k in range(sent.size):
        delta[k] = observer_step(arrays, sent[k], achieved[k], delay_steps, gain, k == 0)
        predicted[k] = observer_predict(arrays, ahead)
    return delta, predicted


def test_only_lightly_damped_poles_are_observed():
    obs = DisturbanceObserver.design(MODEL, DT, 0.01, 10.0, 30.0)
    assert obs.modes == [(3.0, 0.03)]
    assert DisturbanceObserver.design(SimpleNamespace(**{**vars(MODEL), "poles": [(20.0, 0.7)]}),
                                      DT, 0.01, 10.0, 30.0) is None
    with pytest.raises(ValueError, match="ratio"):
        DisturbanceObserver.design(MODEL, DT, 0.0, 10.0, 30.0)


def test_the_model_it_runs_is_the_table_model():
    """δ = achieved − â with ``achieved`` the model's response to the command computed
    independently (continuous transfer function by :func:`scipy.signal.lsim`, linear input
    between samples as the FOH assumes, delay of a whole number of steps): δ vanishes to
    the discretisation's rounding; with ``gain`` the model is scaled (δ = (1 − g) â)."""
    rng = np.random.default_rng(3)
    n = 6144
    b, a = scipy.signal.butter(4, 15.0, fs=1 / DT)
    sent = scipy.signal.lfilter(b, a, rng.standard_normal(n))
    t = np.arange(n) * DT
    num = [MODEL.gain * (2 * np.pi * 3.0) ** 2 * (2 * np.pi * 20.0) ** 2 / (2 * np.pi * 3.2) ** 2]
    num = np.polymul(np.polymul(num, [1.0, 2 * 0.03 * 2 * np.pi * 3.2, (2 * np.pi * 3.2) ** 2]),
                     [1.0, 0.0, 0.0])
    den = np.polymul(np.polymul([1.0, 2 * 0.03 * 2 * np.pi * 3.0, (2 * np.pi * 3.0) ** 2],
                                [1.0, 2 * 0.7 * 2 * np.pi * 20.0, (2 * np.pi * 20.0) ** 2]),
                     [1.0, 2 * 0.7 * 2 * np.pi * 0.1, (2 * np.pi * 0.1) ** 2])
    _, y, _ = scipy.signal.lsim((num, den), sent, t)
    achieved = np.concatenate([np.zeros(12), y[:-12]])
    obs = DisturbanceObserver.design(MODEL, DT, 0.01, 10.0, 30.0)
    delta, _ = _observe(obs, sent, achieved)
    assert np.abs(delta).max() <= 1e-6 * np.abs(achieved).max()
    delta, _ = _observe(obs, sent, 0.9 * achieved, gain=0.9)
    assert np.abs(delta).max() <= 1e-6 * np.abs(achieved).max()


def test_a_free_vibration_of_the_mode_is_predicted():
    """The disturbance a yield excursion leaves: a free vibration of the coupled mode
    ``e^{−ζωt} sin(ω_d t)`` (closed form), nothing sent. After the filter has settled
    (0.5 s) its prediction 18 steps ahead (the table's horizon) is within 1e-3 of the
    vibration's amplitude (the resonator is the mode exactly: what is left is the low-pass's
    FOH discretisation); holding the last value instead would be off by the 18-step change,
    ``2 sin(ω_d 9 dt) ≈ 0.33`` of the amplitude."""
    f, z = 3.0, 0.03
    w = 2 * np.pi * f
    wd = w * np.sqrt(1 - z * z)
    n, ahead = 4096, 18
    t = np.arange(n + ahead) * DT
    vib = np.exp(-z * w * t) * np.sin(wd * t)
    obs = DisturbanceObserver.design(MODEL, DT, 0.01, 10.0, 30.0)
    _, predicted = _observe(obs, np.zeros(n), vib[:n], ahead=float(ahead))
    settled = slice(512, n)
    future = vib[ahead:n + ahead][settled]
    envelope = np.exp(-z * w * t[ahead:n + ahead][settled])
    assert np.abs(predicted[settled] - future).max() <= 1e-3 * envelope.max()
    assert np.abs(vib[:n][settled] - future).max() >= 0.3 * envelope.max()


def test_loop_with_observer_does_not_allocate():
    """The loop step with the model compensator, its observer and the feed-forward of the
    specimen's pull (design §12.6) allocates nothing."""
    cfg = with_overrides(paper_config(), {
        "soil.dimension": 2, "soil.element_size": 2.0, "ground_motion.duration": 2.0,
        "reduction.criterion": "participation", "test.compensation.method": "model",
        "test.table_model": {"delay": 0.012, "poles": [[20.0, 0.7], [2.4, 0.03]],
                             "zeros": [[2.45, 0.03]],
                             "force_path": {"mass": 6118.0, "loop_frequency": 20.0,
                                            "loop_damping": 0.7}}})
    model = build(cfg)
    exc = excitation_for(model)
    lab = VirtualLab.ideal(specimen_for(cfg, model.building("S1")))
    test = PartitionedTest(model, exc, lab, compensation=cfg.test.compensation,
                           table_model=cfg.test.table_model)
    assert test.compensator.observer is not None
    assert test.compensator.interaction is not None
    test.open()
    counts = loop_allocations(test, (10, 1000))
    assert counts[0] == counts[1]
