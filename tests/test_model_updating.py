"""On-line model updating (design §14): its settings, the compiled UKF against filterpy's, the
estimates on a simulated specimen of known parameters, and the loop with updating on and off."""

from __future__ import annotations

import numpy as np
import pytest

from rtdst.config import ConfigError, paper_config, with_overrides


def _one_problem(updates: dict) -> tuple[str, str]:
    with pytest.raises(ConfigError) as info:
        with_overrides(paper_config(), updates)
    assert len(info.value.problems) == 1, info.value.problems
    return info.value.problems[0]


def test_bad_updating_settings_get_one_clear_line_each():
    """A parameter S1 does not have, a twin map that does not fit, a negative noise."""
    field, reason = _one_problem({"model_updating.enabled": True,
                                  "model_updating.parameters": ["stiffness", "damping"]})
    assert field == "model_updating.parameters[1]" and "'stiffness'" in reason
    field, reason = _one_problem({"model_updating.enabled": True,
                                  "buildings[0].yield_force": None})
    assert field == "model_updating.parameters"
    assert "'S1' has no yield_force or hardening_ratio (it is elastic" in reason
    field, reason = _one_problem({"model_updating.enabled": True,
                                  "model_updating.twin": {"S2": [1, 2, 3]}})
    assert field == "model_updating.twin.S2" and "gives 3 storeys but 'S2' has 4" in reason
    field, reason = _one_problem({"model_updating.enabled": True,
                                  "model_updating.twin": {"S2": [1, 2, 5, 4]}})
    assert field == "model_updating.twin.S2" and "storeys [5] do not exist in 'S1'" in reason
    field, reason = _one_problem({"model_updating.enabled": True,
                                  "model_updating.twin": {"S1": [1, 2, 3, 4]}})
    assert "'S1' is not a numerical building (numerical: S2)" in reason
    field, reason = _one_problem({"model_updating.state_noise": -0.1})
    assert field == "model_updating.state_noise" and "greater than or equal to 0" in reason
    field, reason = _one_problem({"model_updating.measurement_noise": -1.0})
    assert field == "model_updating.measurement_noise"
    field, reason = _one_problem({"test.virtual_lab.specimen_hardening_scale": 200.0})
    assert field == "test.virtual_lab.specimen_hardening_scale" and "above 1" in reason


def test_a_fitting_twin_map_and_the_specimen_ratios_are_taken():
    cfg = with_overrides(paper_config(), {
        "model_updating.enabled": True, "model_updating.twin": {"S2": [1, 1, 2, 4]},
        "test.virtual_lab.specimen_hardening_scale": 2.0})
    assert cfg.model_updating.twin == {"S2": [1, 1, 2, 4]}
    from rtdst.lab.factory import specimen_for
    from rtdst.substructures.building import build_building

    s1 = build_building(cfg.buildings[0])
    assert specimen_for(cfg, s1).alpha == pytest.approx(2.0 * s1.alpha, rel=1e-15)


DT = 1.0 / 1024.0
TRUE = (1.15, 0.80, 2.0)  # the specimen's stiffness, yield force, post-yield ratio factors


@pytest.fixture(scope="module")
def s1():
    from rtdst.substructures.building import build_building

    return build_building(paper_config().buildings[0])


def _filter(s1, **settings):
    from rtdst.config.schema import ModelUpdating
    from rtdst.realtime.updating import make_ukf

    return make_ukf(s1.masses, s1.damping_matrix, s1.k1, s1.fy, s1.alpha, DT,
                    ModelUpdating(**settings), 0.01)


def _specimen_run(s1, table: np.ndarray, factors=TRUE, seed: int = 3):
    """The virtual lab's specimen (exact bilinear, its own Newmark–Newton: not the filter's
    model) at ``factors`` of S1, every table effect off but the sensors' noise (0.01 m/s²
    RMS, 16-bit): the measured floor and table accelerations of ``table``."""
    from rtdst.lab.base import LabSetup, TableLimits
    from rtdst.lab.virtual import Specimen, TableModel, VirtualLab
    from rtdst.units import G

    rk, ry, ra = factors
    sp = Specimen.shear(s1.masses, s1.k1 * rk, s1.fy * ry, s1.alpha * ra, s1.damping_ratio,
                        heights=s1.heights)
    lab = VirtualLab(sp, TableModel.ideal().with_(noise_rms=0.01, lsb=4 * G / 2**16,
                                                  seed=seed))
    lab.open(LabSetup(DT, s1.n, table.size, TableLimits(100.0, 100.0, 100.0)))
    floors, achieved = np.zeros((table.size, s1.n)), np.zeros(table.size)
    for k, a in enumerate(table):
        lab.command(k, float(a))
        m = lab.measure()
        floors[k], achieved[k] = m.floor_acceleration, m.table_acceleration
    return floors, achieved


def _table(record: str, pga_g: float, duration: float) -> np.ndarray:
    from rtdst.motion.processing import resample, scale_to_pga, trimmed
    from rtdst.motion.records import load_record

    return resample(trimmed(scale_to_pga(load_record(record), pga_g), duration),
                    DT).acceleration


def test_the_compiled_ukf_equals_filterpys_step_by_step(s1):
    """filterpy's UnscentedKalmanFilter with MerweScaledSigmaPoints (α = 1, β = 2, κ = 0),
    on the same process and measurement functions (the compiled ones) and the same data — a
    specimen's 0.3 s, storey 1 yielding from 0.14 s — gives the same mean and covariance at
    every step to 1e-9 of each state's scale (its standard deviation + its size; found
    3e-10). At a storey's first yield the information on its yield force is a difference of
    nearly equal numbers: rounding differences grow there (to 3e-7 by 0.4 s, storey 4)."""
    from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

    from rtdst.realtime.updating import measurement, process, ukf_step

    t = np.arange(int(0.3 / DT)) * DT
    floors, table = _specimen_run(s1, 6.0 * np.sin(2 * np.pi * 2.4 * t))
    a = _filter(s1)
    nx = a.x.size
    points = MerweScaledSigmaPoints(nx, alpha=1.0, beta=2.0, kappa=0.0)

    def fx(x, dt, a0, a1):
        out = np.empty_like(x)
        process(a, x, a0, a1, out)
        return out

    def hx(x):
        out = np.empty(s1.n)
        measurement(a, x, out)
        return out

    ref = UnscentedKalmanFilter(nx, s1.n, DT, hx, fx, points)
    ref.x, ref.P = a.x.copy(), a.p.copy()
    ref.Q, ref.R = np.diag(a.qdiag), np.diag(a.rdiag)
    plastic = False
    worst_x = worst_p = 0.0
    for k in range(t.size):
        if k == 0:
            ref.sigmas_f = points.sigma_points(ref.x, ref.P)
        else:
            ref.predict(a0=table[k - 1], a1=table[k])
        ref.update(floors[k])
        assert ukf_step(a, floors[k], table[k], k == 0) == 0
        scale = np.sqrt(np.diag(ref.P)) + np.abs(ref.x)
        worst_x = max(worst_x, float(np.max(np.abs(a.x - ref.x) / scale)))
        worst_p = max(worst_p, float(np.max(np.abs(a.p - ref.P) / np.outer(scale, scale))))
        plastic = plastic or abs(a.x[2 * s1.n] * a.zscale[0]) >= 0.999 * s1.fy[0] * TRUE[1]
    assert worst_x <= 1e-9 and worst_p <= 1e-9
    assert plastic  # the comparison went through the yield branch


def _estimated(s1, pga: float) -> tuple[np.ndarray, np.ndarray]:
    """The filter run over 8 s of El Centro at ``pga`` on the specimen: the estimates and
    their variances at the end (every step of the filter succeeding)."""
    from rtdst.realtime.updating import estimates, ukf_step

    table = _table("elcentro", pga, 8.0)
    floors, achieved = _specimen_run(s1, table)
    a = _filter(s1)
    for k in range(table.size):
        assert ukf_step(a, floors[k], achieved[k], k == 0) == 0
    values, variances = np.zeros(9), np.zeros(9)
    estimates(a, values, variances)
    return values, variances


def test_the_estimates_converge_on_a_specimen_of_known_parameters(s1):
    """El Centro 0.2 g, 8 s, on a specimen at stiffness ×1.15, yield force ×0.80, post-yield
    ratio ×2 (all storeys) with 0.01 m/s² sensor noise: every storey's stiffness, the yield
    force of the storey that yields (storey 1) and α end within 5 % of truth (found within
    0.2 %, 0.1 %, 1 %); the storeys that stay elastic keep a yield force at or above their
    truth (they only bound it)."""
    values, variances = _estimated(s1, 0.2)
    k1, fy, alpha = values[:4], values[4:8], values[8]
    np.testing.assert_allclose(k1, s1.k1 * TRUE[0], rtol=0.05)
    assert fy[0] == pytest.approx(s1.fy[0] * TRUE[1], rel=0.05)
    assert alpha == pytest.approx(s1.alpha * TRUE[2], rel=0.05)
    assert np.all(fy[1:] >= 0.99 * s1.fy[1:] * TRUE[1])
    assert np.all(variances[:4] < 1e-4)  # stiffness known to 1 % (std of its logarithm)


def test_no_drift_while_the_specimen_stays_elastic(s1):
    """El Centro 0.07 g (elastic), 8 s: the stiffness within 5 % of truth and the yield
    forces and α, unobserved, where they started (nominal) within 1 %."""
    values, _ = _estimated(s1, 0.07)
    np.testing.assert_allclose(values[:4], s1.k1 * TRUE[0], rtol=0.05)
    np.testing.assert_allclose(values[4:8], s1.fy, rtol=0.01)
    assert values[8] == pytest.approx(s1.alpha, rel=0.01)


@pytest.fixture(scope="module")
def loop_runs():
    """A short test of the paper's system on a coarse 2-D soil, El Centro 0.2 g, 4 s, the
    specimen at the benchmark's factors: updating absent (today's), present but off (every
    other setting changed), and on."""
    from rtdst.workflow import build, run_test

    cfg = with_overrides(paper_config(), {
        "soil.dimension": 2, "soil.element_size": 2.0, "ground_motion.record": "elcentro",
        "ground_motion.pga_g": 0.2, "ground_motion.duration": 4.0,
        "test.virtual_lab.specimen_stiffness_scale": TRUE[0],
        "test.virtual_lab.specimen_yield_scale": TRUE[1],
        "test.virtual_lab.specimen_hardening_scale": TRUE[2]})
    off = with_overrides(cfg, {"model_updating.interval": 0.5, "model_updating.spread": 0.5,
                               "model_updating.parameters": ["stiffness"]})
    on = with_overrides(cfg, {"model_updating.enabled": True})
    return cfg, run_test(build(cfg)), run_test(build(off)), run_test(build(on))


def test_with_updating_off_the_results_are_todays(loop_runs):
    """Every history of a test with ``[model_updating]`` off (its other settings changed) is
    bit for bit the one without the section, and the file has nothing of the updating."""
    _, plain, off, _ = loop_runs
    timing = {"step_compute_us", "step_lateness_us"}
    assert set(plain.data_vars) == set(off.data_vars)
    assert "S1_estimate" not in off and "model_updating" not in off.attrs
    for name in set(plain.data_vars) - timing:
        np.testing.assert_array_equal(plain[name].values, off[name].values, err_msg=name)


def test_the_report_draws_the_estimates(loop_runs, tmp_path):
    """The report's figure of the updating: one panel per kind of parameter; a test without
    updating has none to draw (a clear error)."""
    from rtdst.report.figures import plot_model_updating

    _, plain, _, on = loop_runs
    path = plot_model_updating(on, tmp_path / "updating.png")
    assert path.stat().st_size > 10_000
    with pytest.raises(ValueError, match="no S1_estimate"):
        plot_model_updating(plain, tmp_path / "none.png")


def test_in_the_loop_s1_is_estimated_and_s2_follows(loop_runs):
    """With updating on, the file holds S1's estimates and their variances every step; by
    4 s every storey's stiffness is within 5 % of the specimen's (×1.15) and S2's storeys
    follow it (the factor applied within 5 % of 1.15), S2 then differs from the run
    without updating; the filter has not failed."""
    from rtdst.substructures.building import build_building

    cfg, plain, _, on = loop_runs
    s1 = build_building(cfg.buildings[0])
    names = list(on["updated_parameter"].values)
    assert names[:4] == ["k1_1", "k1_2", "k1_3", "k1_4"] and names[-1] == "alpha"
    est = on["S1_estimate"].values
    assert est.shape == (on["time"].size, 9) and np.isfinite(est).all()
    np.testing.assert_allclose(est[-1, :4], TRUE[0] * s1.k1, rtol=0.05)
    assert np.all(on["S1_estimate_log_variance"].values[-1, :4] < 0.02**2)
    assert on["updating_factor"].values[-1, 0] == pytest.approx(TRUE[0], rel=0.05)
    assert on["updating_factor"].values[0, 0] == 1.0
    assert on.attrs["model_updating"] == "ukf"
    assert not np.array_equal(on["S2_displacement"].values, plain["S2_displacement"].values)


def test_the_updating_step_allocates_nothing(s1):
    """The filter's and the follower's compiled step, driven from a compiled loop, allocates
    nothing per step (numba's allocation statistics)."""
    from numba import njit
    from numba.core.runtime import _nrt_python as nrt
    from numba.core.runtime import rtsys

    from rtdst.config.schema import ModelUpdating
    from rtdst.realtime.updating import make_follower, updating_step
    from rtdst.solvers.bundles import pack_buildings

    @njit
    def drive(n, meas, a, f, b, slin):
        status = 0
        for k in range(n):
            meas[0] = 1e-3 * k
            status += updating_step(k, meas, a, f, b, slin, 0.1)
        return status

    if not nrt.memsys_stats_enabled():
        nrt.memsys_enable_stats()
    settings = ModelUpdating(enabled=True, start=0.0, interval=DT)
    b = pack_buildings([s1], [s1.platform])
    slin = np.eye(s1.n)
    a = _filter(s1)
    f = make_follower(settings, s1.n, [s1], b, slin, 400, 9, DT)
    meas = np.zeros(2 * s1.n + 3)
    drive(2, meas, a, f, b, slin)
    counts = []
    for n in (100, 300):
        before = rtsys.get_allocation_stats().alloc
        assert drive(n, meas, a, f, b, slin) == 0
        counts.append(rtsys.get_allocation_stats().alloc - before)
    assert counts[0] == counts[1]  # the same for 100 and 300 steps: nothing per step
