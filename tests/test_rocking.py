"""The rocking-to-table equivalences (design §2.7, §12.8; ``rtdst.realtime.rocking``).

Closed form: a 2-storey shear building, floor masses ``m``, storey stiffnesses ``k``, storey
heights ``H`` (``h = H, 2H``). Its modes are ``Φ_n = [1, (1 ± √5)/2]`` at
``ω² = (3 ∓ √5)/2 · k/m``, so ``κ_n = (φ_1 h_1 + φ_2 h_2)/(φ_1 + φ_2) = H (1 ± √5)/2``
(1.618 H and −0.618 H), against the paper's ``κ = 1.5 H``. With ``Z = M s² + K`` the top
floor's responses to a translation and to the rocking are ``m (m s² + 3k)/det Z`` and
``m H (2 m s² + 5k)/det Z``, so the modal equivalence is
``K(s) = H (2 m λ + 5k)/(m λ + 3k)`` with ``λ = s²`` — and with Rayleigh damping
``C = a0 M + a1 K`` the same with ``λ = (s² + a0 s)/(1 + a1 s)`` (``Z = (1 + a1 s)(M λ + K)``).
At ``λ = −ω_n²`` it gives ``κ_n`` exactly.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from rtdst.config import Building, paper_config, with_overrides
from rtdst.lab.factory import specimen_for
from rtdst.lab.virtual import VirtualLab
from rtdst.realtime.rocking import RockingEquivalence, modal_heights, modal_transfer
from rtdst.results import compare
from rtdst.substructures.building import build_building
from rtdst.workflow import build, excitation_for, run_test, simulate

M, K, H = 1000.0, 1.0e6, 0.5
DT = 1.0 / 1024


def _two_storey(damping: float = 0.02):
    return build_building(Building(name="B", role="physical", floor_masses=[M, M],
                                   storey_heights=[H, H], storey_stiffness=[K, K],
                                   damping_ratio=damping))


def _closed_form(b, s: np.ndarray) -> np.ndarray:
    """``K(s)`` of the module docstring with the building's Rayleigh coefficients."""
    c = b.damping_matrix
    # C = a0 M + a1 K: from C[0, 1] = −a1 k and C[1, 1] = a0 m + a1 k
    a1 = -c[0, 1] / K
    a0 = (c[1, 1] - a1 * K) / M
    lam = (s * s + a0 * s) / (1.0 + a1 * s)
    return H * (2 * M * lam + 5 * K) / (M * lam + 3 * K)


def test_modal_heights_of_a_two_storey_building():
    b = _two_storey()
    omega, kappa = modal_heights(b)
    np.testing.assert_allclose(omega**2, [(3 - 5**0.5) / 2 * K / M, (3 + 5**0.5) / 2 * K / M],
                               rtol=1e-12)
    np.testing.assert_allclose(kappa, [H * (1 + 5**0.5) / 2, H * (1 - 5**0.5) / 2], rtol=1e-12)
    assert b.kappa == pytest.approx(1.5 * H, rel=1e-12)
    # the scalar equivalences are pure gains
    for name, value in (("base_shear", 1.5 * H), ("first_mode", kappa[0])):
        eq = RockingEquivalence.design(b, name, DT)
        assert eq.kappa == pytest.approx(value, rel=1e-12)
        np.testing.assert_allclose(eq.apply(np.array([1.0, -2.0, 3.0])), [value, -2 * value,
                                                                          3 * value])


def test_modal_filter_is_the_closed_form():
    """Exact ``K(s)`` (damping floor 0) against the closed form to 1e-9 from 0.01 to 40 Hz;
    at the undamped modal frequencies of an (almost) undamped building it is ``κ_n``; the
    discrete filter (Tustin at 1024 Hz) follows it within 0.5 % up to 5 Hz."""
    b = _two_storey()
    zeros, poles, gain = modal_transfer(b)
    s = 2j * np.pi * np.geomspace(0.01, 40.0, 200)
    exact = gain * np.prod(s[:, None] - zeros, axis=1) / np.prod(s[:, None] - poles, axis=1)
    np.testing.assert_allclose(exact, _closed_form(b, s), rtol=1e-9)
    light = _two_storey(1e-6)
    omega, kappa = modal_heights(light)
    z, p, g = modal_transfer(light)
    at_modes = g * np.prod(1j * omega[:, None] - z, axis=1) / np.prod(1j * omega[:, None] - p,
                                                                     axis=1)
    np.testing.assert_allclose(at_modes, kappa, rtol=1e-4)
    eq = RockingEquivalence.design(b, "modal", DT)
    low = 2 * np.pi * np.linspace(0.05, 5.0, 50)
    np.testing.assert_allclose(eq.response(low, DT), _closed_form(b, 1j * low), rtol=5e-3)
    assert eq.kappa == pytest.approx(5 * H / 3, rel=1e-9)  # K(0) = 5H/3


def _top_displacement(b, load: np.ndarray) -> np.ndarray:
    """Relative top-floor displacement of the linear building under per-floor base
    accelerations ``load`` (``(T, n)``), exact FOH steps."""
    n = b.n
    minv = np.diag(1.0 / b.masses)
    a = np.block([[np.zeros((n, n)), np.eye(n)],
                  [-minv @ b.stiffness_matrix, -minv @ b.damping_matrix]])
    bmat = np.vstack([np.zeros((n, n)), -np.eye(n)])
    ad, bd, *_ = signal.cont2discrete((a, bmat, np.eye(2 * n), np.zeros((2 * n, n))), DT,
                                      method="foh")
    _, y, _ = signal.dlsim((ad, bd, np.eye(2 * n), np.zeros((2 * n, n)), DT), load)
    return y[:, n - 1]


@pytest.mark.parametrize("name, limit", [("modal", 0.3), ("base_shear", None)])
def test_the_translation_drives_the_top_floor_as_the_rocking_does(name: str, limit):
    """A linear 2-storey specimen under a band-limited random rocking ``φ̈`` (0–15 Hz, 20 s,
    seeded) and a translation ``a``: its top floor on a table that carries ``a + K[φ̈]``
    moves as on the rocking base within 0.3 % (NRMS; measured 0.02 %, the Tustin
    discretisation of ``K``) with the modal equivalence, and 3 % off or more with the
    paper's ``κ`` (measured 9.0 %: the second mode's κ_2 = −0.618 H against 1.5 H)."""
    b = _two_storey()
    rng = np.random.default_rng(7)
    sos = signal.butter(4, 15.0, output="sos", fs=1 / DT)
    phi = signal.sosfilt(sos, rng.standard_normal(20 * 1024))
    a = 0.3 * signal.sosfilt(sos, rng.standard_normal(phi.size))
    rocking = _top_displacement(b, a[:, None] + b.heights[None, :] * phi[:, None])
    eq = RockingEquivalence.design(b, name, DT, 0.0)
    table = _top_displacement(b, np.repeat((a + eq.apply(phi))[:, None], b.n, axis=1))
    nrms = 100 * np.sqrt(np.mean((table - rocking) ** 2) / np.mean(rocking**2))
    if limit is not None:
        assert nrms < limit
    else:
        assert nrms > 3.0


def test_damping_floor_raises_the_poles_damping_and_keeps_the_static_gain():
    s1 = next(b for b in build(paper_config()).buildings if b.role == "physical")
    exact = RockingEquivalence.design(s1, "modal", DT)
    floored = RockingEquivalence.design(s1, "modal", DT, 0.05)
    assert floored.kappa == pytest.approx(exact.kappa, rel=1e-9)
    for eq, low in ((exact, 0.0), (floored, 0.05)):
        # the discrete poles mapped back by log: Tustin moves the damping by ~1e-4 here
        poles = np.log(signal.sos2zpk(eq.sos)[1]) / DT
        assert (-poles.real / np.abs(poles)).min() >= low - 1e-3
    # the paper's S1: κ_n = 1.807, −0.879, 0.499, −0.697 m; κ = 1.602 m (paper: 1.6)
    np.testing.assert_allclose(exact.kappa_modes, [1.807, -0.879, 0.499, -0.697], atol=1e-3)
    with pytest.raises(ValueError, match="damped building"):
        RockingEquivalence.design(_two_storey(0.0), "modal", DT)
    with pytest.raises(ValueError, match="unknown 'tilt'"):
        RockingEquivalence.design(s1, "tilt", DT)


#: the model method on a zero-delay table model: nothing to compensate on an ideal table
ZERO_DELAY = {"ground_motion.record": "artificial", "ground_motion.duration": 12.0,
              "test.table_model.poles": [], "test.table_model.zeros": [],
              "test.table_model.highpass": [], "test.table_model.delay": 0.0,
              "test.table_model.gain": 1.0,
              "test.compensation.adaptive_delay": False,
              "test.compensation.model.disturbance_ratio": 0.0}


def test_the_loop_with_a_perfect_table():
    """Artificial record, 0.07 g, 12 s, a table without dynamics, delay or noise: S1's top
    acceleration is 1.4 % (NRMS) off the simulation with the paper's κ and within 0.3 %
    with the exact modal equivalence (measured 1.49 / 0.15 %); the recorded target and the
    loop's one-step-late command hold the same ``K[φ̈]``; the readings are corrected by
    ``h φ̈ − K[φ̈]`` of the step before."""
    base = with_overrides(paper_config(), ZERO_DELAY)
    model = build(base)
    exc = excitation_for(model)
    sim = simulate(model, exc)
    errors = {}
    for name in ("base_shear", "modal"):
        cfg = with_overrides(base, {"test.rocking_equivalence": name,
                                    "test.rocking_damping_floor": 0.0})
        lab = VirtualLab.ideal(specimen_for(cfg, model.building("S1")))  # the table translates
        ts = run_test(build(cfg), exc, lab=lab)
        errors[name] = compare(ts, sim)["S1"]["top_acceleration"]["nrms_pct"]
    assert errors["base_shear"] > 1.0
    assert errors["modal"] < 0.3
    # the last run (modal): target, command and correction from one filter
    s1 = model.building("S1")
    eq = RockingEquivalence.design(s1, "modal", model.dt)
    phi = ts["platform_rocking_acceleration"].values[:, 0]
    r = eq.apply(phi)
    ug = exc.platform[: phi.size, 0]
    target = ts["table_target"].values
    np.testing.assert_allclose(target, ug + ts["platform_acceleration"].values[:, 0] + r,
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(ts["table_desired"].values[1:], target[:-1] + ug[1:] - ug[:-1],
                               rtol=0, atol=1e-9)
    correction = ts["S1_acceleration"].values - ts["S1_measured_acceleration"].values
    np.testing.assert_allclose(correction[1:],
                               s1.heights[None, :] * phi[:-1, None] - r[:-1, None],
                               rtol=0, atol=1e-9)
    assert ts.attrs["rocking_equivalence"] == "modal"


def test_an_empty_rocking_history_filters_to_an_empty_one():
    """A test stopped as its clock started has no samples: the equivalence's filter of its
    recorded rocking is empty too (it was an error from scipy's sosfilt)."""
    cfg = paper_config()
    s1 = build_building(next(b for b in cfg.buildings if b.name == "S1"))
    for name in ("first_storey", "base_shear"):
        eq = RockingEquivalence.design(s1, name, DT)
        assert eq.apply(np.zeros(0)).shape == (0,)
        assert eq.apply(np.ones(3)).shape == (3,)
