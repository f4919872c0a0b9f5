"""Model-based feed-forward compensation (design §12.2) on a table whose model is known."""

import numpy as np
import pytest

from conftest import loop_allocations
from rtdst.config import paper_config, with_overrides
from rtdst.lab import VirtualLab
from rtdst.lab.factory import specimen_for
from rtdst.realtime.inverse import InverseFilter
from rtdst.realtime.partitioned import PartitionedTest
from rtdst.results.criteria import criteria, tracking_criteria
from rtdst.workflow import build, excitation_for, run_test, simulate

# the paper's reduction (the platform criterion's tracking is checked below, design §13.4)
SMALL = {"soil.dimension": 2, "soil.element_size": 2.0, "ground_motion.duration": 6.0,
         "reduction.criterion": "participation"}
# a virtual table that is exactly "pure delay + 2nd-order servo": no band, no CSI, no noise
EXACT_TABLE = {"test.virtual_lab.band": [], "test.virtual_lab.csi": False,
               "test.virtual_lab.noise_rms": 0.0, "test.virtual_lab.lsb": 0.0}
EXACT_MODEL = {"delay": 0.010, "poles": [[20.0, 0.7]]}


pytestmark = pytest.mark.usefixtures("private_cache")


def _config(**overrides):
    return with_overrides(paper_config(), {**SMALL, **EXACT_TABLE,
                                           "test.compensation.method": "model",
                                           "test.table_model": EXACT_MODEL, **overrides})


@pytest.mark.parametrize("shape", ["real_pole", "butterworth"])
def test_inverse_of_a_known_servo_is_exact_in_band(shape):
    """Q(s) = F(s)/H_s(s) with H_s = ω²/(s²+2ζωs+ω²) and F = (ω_f/(s+ω_f))² (real pole) or
    the Butterworth ω_f²/(s²+√2ω_f s+ω_f²): Q H_s = F exactly, τ_F = F's DC group delay
    (2/ω_f, √2/ω_f), and the discrete filter reproduces Q's response to a sine after its
    transient."""
    from rtdst.config.schema import TableModelConfig

    model = TableModelConfig(**EXACT_MODEL)
    dt = 1.0 / 1024.0
    q = InverseFilter.design(model, dt, lowpass=100.0, shape=shape)
    w, wf = 2 * np.pi * 20.0, 2 * np.pi * 100.0
    f = np.array([0.5, 2.0, 10.0, 30.0])
    s = 2j * np.pi * f
    a1 = 2.0 if shape == "real_pole" else np.sqrt(2.0)
    np.testing.assert_allclose(q.response(f) * w**2 / (s**2 + 2 * 0.7 * w * s + w**2),
                               wf**2 / (s**2 + a1 * wf * s + wf**2), rtol=1e-12)
    assert q.tau_filter == pytest.approx(a1 / wf)
    t = np.arange(8192) * dt
    out = q.apply(np.sin(2 * np.pi * 5.0 * t))
    expect = np.abs(q.response(np.array([5.0]))[0]) * np.sin(
        2 * np.pi * 5.0 * t + np.angle(q.response(np.array([5.0]))[0]))
    # FOH of a sine sampled at 1024 Hz: error O((ω dt)²) ≈ 1e-3 of the amplitude
    np.testing.assert_allclose(out[4096:], expect[4096:], atol=2e-3)


def test_model_method_tracks_a_paper_record_within_one_percent():
    """El Centro 0.07 g, 6 s, on a table whose model is known exactly: the achieved table
    acceleration follows the target ü_g1 + ü_c1 + κ φ̈_c1 with NRMS ≤ 1 % (the goal of
    design §12.2) and a residual delay under 0.1 ms; the polynomial method on the same table
    is far worse (its NRMS is several times larger)."""
    cfg = _config()
    model = build(cfg)
    exc = excitation_for(model)
    sim = simulate(model, exc)
    ts = run_test(model, exc)
    crit = criteria(ts, sim)
    assert crit["J2"] <= 1.0
    assert abs(crit["J1"]) < 0.1
    assert crit["J4"] < 1.0 and crit["J5"] < 1.5  # S1 follows the simulation too
    poly = run_test(build(with_overrides(cfg, {"test.compensation.method": "polynomial"})),
                    exc)
    j_poly = tracking_criteria(poly["table_target"].values, poly["table_achieved"].values,
                               model.dt)
    assert j_poly["J2"] > 3 * crit["J2"]


@pytest.mark.parametrize(("overrides", "j2_max", "j5_max"), [
    # the paper's κ φ̈: measured J2 0.89 % (5.06 % when the model of S1 was its rigid-body
    # added mass), J5 1.62 % (the equivalence's own error, design §13.4)
    ({"test.rocking_equivalence": "base_shear"}, 1.0, 2.0),
    # the default modal K[φ̈] with the Butterworth inverse low-pass: the flexible platforms put
    # 19 % / 9 % of the target's RMS in 15–25 / 25–40 Hz, where the real pole's
    # |F e^{iωτ_F} − 1| is 4–8 % (J2 1.10 %), the Butterworth's 0.4–1.3 % (measured J2 0.39 %,
    # J5 0.36 %, design §13.5.1)
    ({"test.compensation.model.lowpass_shape": "butterworth"}, 0.6, 1.0),
])
def test_model_method_tracks_with_the_platform_criterion(overrides, j2_max, j5_max):
    """The same test with the platform criterion's flexible platforms: the stabilised
    coupling solves S1's model with the soil, so the prediction extrapolates only what S1
    does beyond it, and the table tracks within the goal."""
    cfg = _config(**{"reduction.criterion": "platform", **overrides})
    model = build(cfg)
    exc = excitation_for(model)
    crit = criteria(run_test(model, exc), simulate(model, exc))
    assert crit["J2"] <= j2_max
    assert abs(crit["J1"]) < 0.1
    assert crit["J4"] < 1.0 and crit["J5"] < j5_max


def test_model_method_needs_a_table_model():
    cfg = with_overrides(paper_config(), {**SMALL, "test.compensation.method": "model",
                                          "test.table_model": None})
    with pytest.raises(ValueError, match="rtdst identify"):
        run_test(build(cfg))


@pytest.mark.parametrize("drift_gain", [0.0, 3.0])
def test_model_kernel_does_not_allocate(drift_gain):
    """The loop step with the model compensator (soil prediction + inverse; and with the
    drift loop of design §12.10) allocates nothing: numba's allocation count after 10 and
    after 1000 steps is the same."""
    cfg = _config(**{"ground_motion.duration": 2.0,
                     "test.compensation.model.drift_gain": drift_gain})
    model = build(cfg)
    exc = excitation_for(model)
    lab = VirtualLab.ideal(specimen_for(cfg, model.building("S1")))
    test = PartitionedTest(model, exc, lab, compensation=cfg.test.compensation,
                           table_model=cfg.test.table_model)
    test.open()
    counts = loop_allocations(test, (10, 1000))
    assert counts[0] == counts[1]
