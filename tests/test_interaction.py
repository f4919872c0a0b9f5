"""The yielding specimen's pull on the table, fed forward (design §12.6): ``G_r`` against its
closed form, the shadow against the virtual lab's own specimen, the prediction, and the loop
on a yielding case (the loop with it allocates nothing: test_disturbance_observer.py)."""

from types import SimpleNamespace

import numpy as np
import pytest

from rtdst.config import paper_config, with_overrides
from rtdst.lab import VirtualLab
from rtdst.lab.base import LabSetup, TableLimits
from rtdst.lab.virtual import Specimen, TableModel
from rtdst.realtime.compensation.interaction import (
    InteractionFeedForward,
    interaction_advance,
    interaction_begin,
    interaction_step,
    residual_path,
)
from rtdst.results.criteria import tracking_criteria
from rtdst.units import G
from rtdst.workflow import build, excitation_for, run_test

pytestmark = pytest.mark.usefixtures("private_cache")

DT = 1.0 / 1024.0
SMALL = {"soil.dimension": 2, "soil.element_size": 2.0,
         "reduction.criterion": "participation"}
# the default virtual lab's force path: the 60 kN platen under a 20 Hz, ζ 0.7 tracking loop
PATH = SimpleNamespace(mass=60e3 / G, loop_frequency=20.0, loop_damping=0.7)


@pytest.fixture(scope="module")
def s1():
    return build(with_overrides(paper_config(), {**SMALL, "ground_motion.duration": 1.0})
                 ).building("S1")


def test_residual_path_is_the_closed_form():
    """One storey (mass m, k, c) on a table of mass m_t under a loop (k_t, c_t): Cramer's
    rule on ``[[(m_t+m)s² + c_t s + k_t, −m s²], [−m s², m s² + c s + k]] [e, q] = [0, −r]``
    gives ``δ_r = −s² e = m s⁴ r / D(s)``; at once (s → ∞) ``δ_r = r/m_t``."""
    m, k, c, mt = 1700.0, 2.7e6, 1.2e3, 6118.0
    wc, zc = 2 * np.pi * 20.0, 0.7
    sp = SimpleNamespace(masses=np.array([m]), stiffness_matrix=np.array([[k]]),
                         damping_matrix=np.array([[c]]))
    a, b, cc, d = residual_path(sp, mt, 20.0, zc)
    for f in (0.3, 2.0, 6.0, 20.0, 80.0):
        s = 2j * np.pi * f
        got = (cc @ np.linalg.solve(s * np.eye(a.shape[0]) - a, b) + d)[0, 0]
        big = (mt + m) * s * s + 2 * zc * wc * mt * s + wc * wc * mt
        closed = m * s**4 / (big * (m * s * s + c * s + k) - m * m * s**4)
        assert got == pytest.approx(closed, rel=1e-10)
    assert d[0, 0] == pytest.approx(1.0 / mt, rel=1e-12)


def _labs(building):
    """The default lab's CSI without its other effects, with the yielding specimen and the
    same specimen kept elastic."""
    table = TableModel(delay=0.0, servo=False, band=None, csi=True, noise_rms=0.0, lsb=0.0)
    yielding = Specimen.from_building(building)
    elastic = Specimen(yielding.masses, yielding.k1, np.full(yielding.n, np.inf),
                       yielding.alpha, yielding.damping, yielding.heights)
    labs = [VirtualLab(sp, table) for sp in (yielding, elastic)]
    for lab in labs:
        lab.open(LabSetup(DT, building.n, 4096, TableLimits(), building.name))
    return labs


def test_the_pull_is_the_yielding_specimen_s_on_the_lab(s1):
    """The virtual lab (its own coupled Newmark–Newton of table and specimen) driven twice
    by the same command, S1 yielding and S1 elastic: the difference of their table
    accelerations is the pull of the yield. The feed-forward, fed only the yielding lab's
    table acceleration, gives it within 0.5 % of its peak (the lab's Newmark against the
    exact FOH of ``G_r``: O((ω dt)²) at the 12–20 Hz table loop), and the pull is not small
    (over 10 % of the table's peak acceleration)."""
    n = 3 * 1024
    t = np.arange(n) * DT
    command = 1.5 * np.sin(2 * np.pi * 2.4 * t) * np.sin(np.pi * t / t[-1]) ** 2
    yielding, elastic = _labs(s1)
    ff = InteractionFeedForward.design(s1, PATH, DT)
    arr = ff.new_arrays()
    truth, pull, plastic = np.empty(n), np.empty(n), 0.0
    for k in range(n):
        yielding.command(k, command[k])
        elastic.command(k, command[k])
        a_t = yielding.measure().buffer[s1.n]
        truth[k] = a_t - elastic.measure().buffer[s1.n]
        pull[k] = interaction_step(arr, a_t, k == 0)
        plastic = max(plastic, float(np.abs(arr.now.plastic).max()))
    assert plastic > 0.005  # S1's first storey yielded (by more than 5 mm)
    assert np.abs(truth).max() > 0.1 * np.abs(command).max()
    assert np.abs(pull - truth).max() <= 5e-3 * np.abs(truth).max()


def test_the_prediction_is_the_pull_ahead(s1):
    """Advanced on scratch under the table accelerations that come, the prediction ``H``
    steps ahead is the pull the shadow gives when it gets there (to rounding), and
    predicting leaves the shadow as it was."""
    n, ahead = 2048, 18
    t = np.arange(n + ahead) * DT
    table = 6.0 * np.sin(2 * np.pi * 2.4 * t) * np.minimum(t, 1.0)
    arr = InteractionFeedForward.design(s1, PATH, DT).new_arrays()
    now, predicted = np.empty(n + ahead), np.full(n + ahead, np.nan)
    for k in range(n):
        now[k] = interaction_step(arr, table[k], k == 0)
        interaction_begin(arr)
        for s in range(1, ahead + 1):
            value = interaction_advance(arr, table[k + s])
        predicted[k + ahead] = value
    for k in range(n, n + ahead):
        now[k] = interaction_step(arr, table[k], False)
    assert float(np.abs(arr.now.plastic).max()) > 0.005
    assert np.abs(now).max() > 0.1
    np.testing.assert_allclose(predicted[ahead:], now[ahead:], rtol=0, atol=1e-9)


def _tianjin(**over):
    cfg = with_overrides(paper_config(), {**SMALL, "ground_motion.record": "tianjin",
                                          "ground_motion.pga_g": 0.3,
                                          "ground_motion.duration": 12.5, **over})
    return cfg, build(cfg)


def test_feed_forward_tracks_the_yielding_case():
    """Tianjin 0.3 g (S1's first storey yields from 9.3 s), the default virtual lab and
    compensation, 12.5 s: over the yield excursions (9–12.5 s) the table's NRMS error
    against the target, net of the sensors' noise, falls to less than half with the
    feed-forward (measured on this soil: 5.02 → 1.42 %; the whole record: design §12.6),
    and before any yield (0–9 s) nothing changes (the pull is zero while S1 is elastic: the
    commands agree to rounding)."""
    runs = {}
    for on in (False, True):
        cfg, model = _tianjin(**{"test.compensation.model.interaction": on})
        exc = excitation_for(model)
        runs[on] = run_test(model, exc)
    span = slice(int(9.0 / model.dt), None)
    v = cfg.test.virtual_lab
    floor = float(np.hypot(v.noise_rms, v.lsb / np.sqrt(12.0)))

    def net(ts):
        target = ts["table_target"].values[span]
        j2 = tracking_criteria(target, ts["table_achieved"].values[span], model.dt)["J2"]
        noise = 100.0 * floor / float(np.sqrt(np.mean(target**2)))
        return float(np.sqrt(j2**2 - noise**2))

    assert net(runs[True]) < 0.5 * net(runs[False])
    before = slice(0, int(9.0 / model.dt))
    np.testing.assert_allclose(runs[True]["table_command"].values[before],
                               runs[False]["table_command"].values[before], rtol=1e-9,
                               atol=1e-12)

