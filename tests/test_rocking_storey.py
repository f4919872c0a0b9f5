"""The ``first_storey`` rocking equivalence and its dynamic reading correction (design §2.7,
§13.5.5; ``rtdst.realtime.rocking``).

Closed form: the 2-storey shear building of ``test_rocking.py`` (masses ``m``, stiffnesses
``k``, storey heights ``H``). With ``Z = M λ + K`` the first floor's responses to a translation
and to the rocking are ``m (m λ + 2k)/det Z`` and ``m H (m λ + 3k)/det Z``, so

    K_1(s) = H (m λ + 3k)/(m λ + 2k),    λ = (s² + a0 s)/(1 + a1 s)  (Rayleigh C = a0 M + a1 K):

``K_1(0) = 3H/2`` — the paper's equal-base-shear κ (storey 1's static drift is the base shear
over its stiffness) — ``K_1(∞) = H = h_1``, and at ``λ = −ω_n²`` (``m ω_n² = (3 ∓ √5)/2 k``)
``H (3 ± √5)/(1 ± √5) = H (1 ± √5)/2 = κ_n``.

The correction ``Δa = Z⁻¹(Cs + K)(h − 1 K_1) φ̈`` is checked against the difference of the
building's absolute floor accelerations on the rocking base and on the table, each computed
here with ``scipy.signal`` from the building's matrices (Tustin, the discretisation the
filter uses, so the two agree to rounding).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from rtdst.config import paper_config, with_overrides
from rtdst.lab.factory import specimen_for
from rtdst.lab.virtual import VirtualLab
from rtdst.realtime.rocking import RockingEquivalence, floor_transfer, modal_heights
from rtdst.results import compare
from rtdst.workflow import build, excitation_for, run_test, simulate
from test_rocking import DT, ZERO_DELAY, H, K, M, _two_storey


def _closed_form(b, s: np.ndarray) -> np.ndarray:
    """``K_1(s)`` of the module docstring with the building's Rayleigh coefficients."""
    c = b.damping_matrix
    a1 = -c[0, 1] / K
    a0 = (c[1, 1] - a1 * K) / M
    lam = (s * s + a0 * s) / (1.0 + a1 * s)
    return H * (M * lam + 3 * K) / (M * lam + 2 * K)


def _floors(b, base: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Relative floor displacements and absolute floor accelerations of the linear building
    under per-floor base accelerations ``base`` ``(T, n)``: ``M q̈ + C q̇ + K q = −M base``,
    Tustin at ``DT``."""
    n = b.n
    minv = np.diag(1.0 / b.masses)
    acc = np.hstack([-minv @ b.stiffness_matrix, -minv @ b.damping_matrix])  # base + q̈
    a = np.vstack([np.hstack([np.zeros((n, n)), np.eye(n)]), acc])
    bmat = np.vstack([np.zeros((n, n)), -np.eye(n)])
    c = np.vstack([np.hstack([np.eye(n), np.zeros((n, n))]), acc])
    d = np.zeros((2 * n, n))
    sysd = signal.cont2discrete((a, bmat, c, d), DT, method="bilinear")
    y = signal.dlsim((*sysd[:4], DT), base)[1]
    return y[:, :n], y[:, n:]


def _record(seconds: float = 20.0, seed: int = 11) -> tuple[np.ndarray, np.ndarray]:
    """A band-limited random translation and rocking (0–30 Hz, seeded)."""
    rng = np.random.default_rng(seed)
    sos = signal.butter(4, 30.0, output="sos", fs=1 / DT)
    steps = int(seconds / DT)
    return (signal.sosfilt(sos, rng.standard_normal(steps)),
            0.5 * signal.sosfilt(sos, rng.standard_normal(steps)))


def test_first_storey_filter_is_the_closed_form():
    """``K_1`` (damping floor 0) against the closed form to 1e-9 from 0.01 to 40 Hz; its
    static gain is the paper's κ and its high-frequency gain ``h_1``, both to 1e-9, also of
    the discrete filter (Tustin maps s = ∞ to Nyquist); at the modal frequencies of an
    (almost) undamped building it is ``κ_n`` (1e-4)."""
    b = _two_storey()
    zeros, poles, gain = floor_transfer(b, 0)
    s = 2j * np.pi * np.geomspace(0.01, 40.0, 200)
    exact = gain * np.prod(s[:, None] - zeros, axis=1) / np.prod(s[:, None] - poles, axis=1)
    np.testing.assert_allclose(exact, _closed_form(b, s), rtol=1e-9)
    assert gain == pytest.approx(H, rel=1e-12)
    eq = RockingEquivalence.design(b, "first_storey", DT, 0.0)
    assert eq.kappa == pytest.approx(b.kappa, rel=1e-9)
    assert b.kappa == pytest.approx(1.5 * H, rel=1e-12)
    nyquist = signal.sosfreqz(eq.sos, worN=[np.pi])[1][0]
    assert nyquist == pytest.approx(H, rel=1e-9)
    light = _two_storey(1e-6)
    omega, kappa = modal_heights(light)
    z, p, g = floor_transfer(light, 0)
    at_modes = g * np.prod(1j * omega[:, None] - z, axis=1) / np.prod(1j * omega[:, None] - p,
                                                                     axis=1)
    np.testing.assert_allclose(at_modes, kappa, rtol=1e-4)


def test_paper_s1_first_storey_gains_and_damping():
    """The paper's S1: ``K_1(0)`` = κ = 1.602 m and ``K_1(∞)`` = ``h_1`` = 0.68 m to 1e-9 with
    the default damping floor (0.05, static gain kept); its poles (floor 1's antiresonances,
    5.5, 10.1, 13.1 Hz) damped to at least the floor and stable."""
    s1 = next(b for b in build(paper_config()).buildings if b.role == "physical")
    eq = RockingEquivalence.design(s1, "first_storey", DT, 0.05)
    assert eq.kappa == pytest.approx(s1.kappa, rel=1e-9)
    assert signal.sosfreqz(eq.sos, worN=[np.pi])[1][0] == pytest.approx(s1.heights[0], rel=1e-9)
    poles = signal.sos2zpk(eq.sos)[1]
    assert np.abs(poles).max() < 1.0
    cont = np.log(poles) / DT
    assert (-cont.real / np.abs(cont)).min() >= 0.05 - 1e-3
    np.testing.assert_allclose(np.sort(np.abs(cont)) / (2 * np.pi), [5.54, 5.54, 10.15, 10.15,
                                                                     13.14, 13.14], atol=0.02)
    assert eq.damping_floor == 0.05
    assert np.abs(np.linalg.eigvals(eq.correction[0])).max() < 1.0


@pytest.mark.parametrize("floor", [0.0, 0.05])
def test_corrected_readings_of_a_linear_specimen_are_those_on_the_rocking_base(floor: float):
    """A linear 2-storey specimen under a random translation ``a`` and rocking ``φ̈`` (20 s):
    on the table (``a + K_1[φ̈]``) plus the dynamic correction its absolute floor accelerations
    are those on the rocking base (``a + h φ̈``) to 1e-8 of their RMS (measured 3e-13), with
    or without the damping floor (the correction is built from whichever ``K_1`` the table
    gets), where the kinematic ``h φ̈ − r`` leaves the top floor > 5 % off (measured 35 / 23 %);
    with the exact ``K_1`` storey 1's drift is that on the rocking base to 1e-8 as well
    (measured 9e-14), and the top floor's displacement is not (it needs the top floor's
    ``K``: > 1 %, measured 6.7 %)."""
    b = _two_storey()
    a, phi = _record()
    eq = RockingEquivalence.design(b, "first_storey", DT, floor)
    q_rock, acc_rock = _floors(b, a[:, None] + b.heights[None, :] * phi[:, None])
    q_table, acc_table = _floors(b, np.repeat((a + eq.apply(phi))[:, None], b.n, axis=1))
    corrected = acc_table + eq.correct(b.heights, phi)
    rms = np.sqrt(np.mean(acc_rock**2, axis=0))
    assert (np.abs(corrected - acc_rock).max(axis=0) / rms).max() < 1e-8
    kinematic = acc_table + b.heights[None, :] * phi[:, None] - eq.apply(phi)[:, None]
    assert np.sqrt(np.mean((kinematic[:, -1] - acc_rock[:, -1])**2)) / rms[-1] > 0.05
    if floor == 0.0:
        drift = np.abs(q_table[:, 0] - q_rock[:, 0]).max() / np.sqrt(np.mean(q_rock[:, 0]**2))
        assert drift < 1e-8
        top = np.sqrt(np.mean((q_table[:, 1] - q_rock[:, 1])**2) / np.mean(q_rock[:, 1]**2))
        assert top > 0.01


def test_the_kinematic_equivalences_correct_by_h_phi_less_r():
    """For the other equivalences ``correct`` is the kinematic ``h φ̈ − K[φ̈]``."""
    b = _two_storey()
    phi = _record(1.0)[1]
    for name in ("base_shear", "first_mode", "modal"):
        eq = RockingEquivalence.design(b, name, DT)
        assert eq.correction == ()
        np.testing.assert_allclose(eq.correct(b.heights, phi),
                                   b.heights[None, :] * phi[:, None] - eq.apply(phi)[:, None],
                                   rtol=0, atol=1e-15)


@pytest.mark.parametrize("criterion", ["participation", "platform"])
def test_the_loop_with_a_perfect_table(criterion: str):
    """Artificial record, 0.07 g, 12 s, a table without dynamics, delay or noise, the
    ``first_storey`` equivalence (default damping floor): S1's three responses within 0.5 %
    NRMS of the simulation and its peaks within 0.5 % (measured with participation / platform:
    top displacement 0.25 / 0.41 %, top acceleration 0.03 / 0.06 %, base shear 0.04 / 0.20 %,
    peaks within 0.09 / 0.28 %; the modal equivalence's top acceleration with its floor off
    0.15 %, ``test_rocking.py``); the target carries ``K_1[φ̈]`` and the readings' correction
    is the dynamic one of the step before, to 1e-9."""
    base = with_overrides(paper_config(), {**ZERO_DELAY, "reduction.criterion": criterion,
                                           "test.rocking_equivalence": "first_storey"})
    model = build(base)
    exc = excitation_for(model)
    sim = simulate(model, exc)
    lab = VirtualLab.ideal(specimen_for(base, model.building("S1")))
    ts = run_test(model, exc, lab=lab)
    s1 = compare(ts, sim)["S1"]
    for key, m in s1.items():
        assert m["nrms_pct"] < 0.5, key
        assert abs(m["error_pct"]) < 0.5, key
    b = model.building("S1")
    eq = RockingEquivalence.design(b, "first_storey", model.dt, 0.05)
    phi = ts["platform_rocking_acceleration"].values[:, 0]
    ug = exc.platform[: phi.size, 0]
    np.testing.assert_allclose(ts["table_target"].values,
                               ug + ts["platform_acceleration"].values[:, 0] + eq.apply(phi),
                               rtol=0, atol=1e-12)
    correction = ts["S1_acceleration"].values - ts["S1_measured_acceleration"].values
    np.testing.assert_allclose(correction[1:], eq.correct(b.heights, phi)[:-1], rtol=0,
                               atol=1e-9)
    assert ts.attrs["rocking_equivalence"] == "first_storey"
