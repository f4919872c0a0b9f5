"""The partitioned real-time test loop (paper §3.4, design §2.5, §2.7).

References: the monolithic numerical simulation of the same system (design §2.4, itself
checked against OpenSees in test_opensees_reference.py), closed-form κ, and the spectral
radius of the linearised loop.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from numba import njit

from conftest import loop_allocations
from rtdst.config import ConfigError, paper_config, with_overrides
from rtdst.config.schema import Compensation
from rtdst.lab import LabError, LabTimeout, VirtualLab, lab_from_config
from rtdst.lab.factory import specimen_for, table_limits
from rtdst.realtime.compensation import (
    Compensator,
    CompensatorContext,
    compensator_names,
    register,
)
from rtdst.realtime.partitioned import LoopUnstable, PartitionedTest, spectral_radius
from rtdst.results import compare, open_result, save
from rtdst.workflow import build, excitation_for, run_test, simulate

# the paper's reduction; the checks that hold with the platform criterion too run both
# (design §13.4 says which do not, and by how much)
SMALL = {"soil.dimension": 2, "soil.element_size": 2.0, "ground_motion.duration": 8.0,
         "reduction.criterion": "participation"}
CRITERIA = ["participation", "platform"]


pytestmark = pytest.mark.usefixtures("private_cache")


def _case(**overrides):
    cfg = with_overrides(paper_config(), {**SMALL, **overrides})
    model = build(cfg)
    exc = excitation_for(model)
    return model, exc, simulate(model, exc)


@pytest.mark.parametrize("pga", [0.07, 0.3])
@pytest.mark.parametrize(("coupling", "criterion", "lowpass"), [
    ("paper", "participation", 0.0), ("stabilised", "participation", 0.0),
    ("stabilised", "platform", 0.0), ("stabilised", "platform", 20.0)])
def test_ideal_lab_reproduces_the_monolithic_simulation(pga: float, coupling: str,
                                                        criterion: str, lowpass: float):
    """No delay, no dynamics, no noise, exact rocking: S1's three peaks within 1 % of the
    monolithic solution, elastic (0.07 g) and yielding (0.3 g: S1's ground storey passes
    F_y = 35.9 kN). The remaining difference is the one-step lag of the exchange (with the
    platform criterion the paper coupling's S2 top acceleration is −1.03 %, design §13.4).
    A 20 Hz low-pass on the stabilised residual (design §13.5.3) keeps these bounds: in the
    ideal lab the residual is the one-step lag and, at 0.3 g, the yielding."""
    model, exc, sim = _case(**{"ground_motion.pga_g": pga, "test.lab": "ideal",
                               "test.coupling": coupling, "reduction.criterion": criterion,
                               "test.residual_lowpass": lowpass})
    ts = run_test(model, exc)
    assert ts.attrs["stopped_because"] == "completed"
    result = compare(ts, sim)
    for name in ("S1", "S2"):
        for response, metrics in result[name].items():
            assert abs(metrics["error_pct"]) < 1.0, (name, response, metrics)
            assert metrics["nrms_pct"] < 5.0, (name, response, metrics)
    if pga == 0.3:
        assert np.abs(sim["S1_shear"].values[:, 0]).max() > 35.9e3
    if coupling == "stabilised":
        # the numerical S2 and S1's model are solved with the soil: only what S1 does beyond
        # its model lags (measured ≤ 0.003 % on the peaks, ≤ 0.016 % NRMS, both criteria;
        # 0.4 % with the paper's lag)
        for metrics in result["S2"].values():
            assert abs(metrics["error_pct"]) < 0.05 and metrics["nrms_pct"] < 0.1, metrics


def _heavy_stiff_buildings(criterion: str = "participation"):
    """Buildings 20× heavier and 1e8× stiffer (T1 ≈ 0.16 ms: rigid at the loop rate) — the
    explicit added mass of the paper coupling then grows one step to the next by
    λ_max(Σ BᵀMB) ≈ 0.40… plus the soil's own feedback: measured radius 1.0033 (paper),
    0.9994 (stabilised); with the platform criterion 4.13 and 0.9994 (1.0020 while the
    stabilised coupling's model of S1 was rigid, design §13.4). With rigid buildings the
    paper coupling's radius tends to λ_max(Σ BᵀMB) itself (checked here: 3.7 at 200×
    mass)."""
    heavy = [1700.0 * 20] * 3 + [1540.0 * 20]
    stiff = [k * 1e8 for k in (3.87e6, 4.86e6, 4.86e6, 4.86e6)]
    return with_overrides(paper_config(), {
        **SMALL, "reduction.criterion": criterion,
        "buildings[0].floor_masses": heavy, "buildings[1].floor_masses": heavy,
        "buildings[0].storey_stiffness": stiff, "buildings[1].storey_stiffness": stiff,
        "buildings[0].fixed_base_period": None, "ground_motion.duration": 2.0,
        "buildings[0].yield_force": [1e15] * 4, "buildings[1].yield_force": [1e15] * 4,
        "test.lab": "ideal"})


@pytest.mark.parametrize("criterion", CRITERIA)
def test_paper_coupling_is_refused_where_unstable_and_stabilised_runs(criterion: str):
    model = build(_heavy_stiff_buildings(criterion))
    rho_paper = spectral_radius(model, "paper", model.dt, "S1", exact_rocking=True)
    rho_stab = spectral_radius(model, "stabilised", model.dt, "S1", exact_rocking=True)
    assert rho_paper > 1.0
    assert rho_stab <= 1.0 + 1e-9
    exc = excitation_for(model)
    lab = VirtualLab.ideal(specimen_for(model.config, model.building("S1")), exact_rocking=True)
    with pytest.raises(LoopUnstable, match=r"spectral radius \d\.\d+ > 1.*'stabilised'"):
        PartitionedTest(model, exc, lab, coupling="paper")
    stable = with_overrides(model.config, {"test.coupling": "stabilised"})
    rigid_lab = VirtualLab.ideal(specimen_for(model.config, model.building("S1")),
                                 exact_rocking=True, tolerance=1e-7)  # round-off at 1e14 N/m
    ts = run_test(build(stable), exc, lab=rigid_lab)
    assert ts.attrs["stopped_because"] == "completed"
    assert np.all(np.isfinite(ts["S1_displacement"].values))


@pytest.mark.parametrize("criterion", CRITERIA)
def test_stabilised_stays_stable_with_heavy_flexible_buildings(criterion: str):
    """1000× the paper's floor masses at the same storey stiffness: the flexible buildings
    filter the exchange; both couplings stay at ρ < 1 (measured 0.99999; the stabilised
    scheme lagging its numerical building too measured 1.011, and with the platform
    criterion a rigid model of S1 in place of the flexible one 1.022, design §13.4)."""
    heavy = [1700.0 * 1000] * 3 + [1540.0 * 1000]
    model = build(with_overrides(paper_config(), {
        **SMALL, "reduction.criterion": criterion, "buildings[0].floor_masses": heavy,
        "buildings[1].floor_masses": heavy, "buildings[0].fixed_base_period": None}))
    for coupling in ("paper", "stabilised"):
        assert spectral_radius(model, coupling, model.dt, "S1", exact_rocking=True) < 1.0


@pytest.mark.parametrize("criterion", CRITERIA)
def test_stabilised_is_stable_with_a_specimen_unlike_its_model(criterion: str):
    """The stabilised coupling lags only what the specimen does beyond its model: with the
    specimen's stiffness 20 % off the model's either way, or every storey at its yielded
    tangent α K1 (α = 0.01), the paper system's loop stays stable (measured 0.99971, the
    soil's own least-damped mode, in every case)."""
    model = build(with_overrides(paper_config(), {**SMALL, "reduction.criterion": criterion}))
    s1 = model.building("S1")
    for scale in (0.8, 1.25, 0.01):
        specimen = dataclasses.replace(s1, stiffness_matrix=scale * s1.stiffness_matrix)
        assert spectral_radius(model, "stabilised", model.dt, "S1",
                               specimen=specimen) < 1.0, scale


def test_residual_lowpass_is_the_butterworth_and_enters_the_stability_analysis():
    """The low-pass on the stabilised coupling's residual (design §13.5.3): a 2nd-order
    Butterworth, |H| = 1 at 0 Hz and 1/√2 at the corner (bilinear transform prewarped at
    the corner: closed form), refused at or above Nyquist. The linearised loop carries its
    states: the heavy and stiff system with the specimen 25 % stiffer than its model has
    radius 1.017 without it and 0.99954 with a 20 Hz low-pass (the mismatch's residual, at
    the rigid buildings' high frequencies, no longer reaches the soil); the paper system's
    radius stays the soil's own 0.99971 (to 1e-5) with a specimen 0.8× / 1.25× / 0.01× K1."""
    from scipy import signal

    from rtdst.realtime.partitioned import residual_filter

    dt = 1.0 / 1024
    sos = residual_filter(20.0, dt)
    _, h = signal.sosfreqz(sos, worN=[0.0, 20.0], fs=1.0 / dt)
    np.testing.assert_allclose(np.abs(h), [1.0, 2 ** -0.5], rtol=1e-12)
    np.testing.assert_array_equal(residual_filter(0.0, dt), [[1.0, 0, 0, 1.0, 0, 0]])
    with pytest.raises(ValueError, match=r"residual_lowpass = 600 Hz.*Nyquist"):
        residual_filter(600.0, dt)
    model = build(_heavy_stiff_buildings("platform"))
    s1 = model.building("S1")
    stiffer = dataclasses.replace(s1, stiffness_matrix=1.25 * s1.stiffness_matrix)
    bare = spectral_radius(model, "stabilised", model.dt, "S1", exact_rocking=True,
                           specimen=stiffer)
    filtered = spectral_radius(model, "stabilised", model.dt, "S1", exact_rocking=True,
                               specimen=stiffer, residual_lowpass=20.0)
    assert bare > 1.01 and filtered < 1.0, (bare, filtered)
    model = build(with_overrides(paper_config(), {**SMALL, "reduction.criterion": "platform"}))
    for scale in (0.8, 1.25, 0.01):
        specimen = dataclasses.replace(s1 := model.building("S1"),
                                       stiffness_matrix=scale * s1.stiffness_matrix)
        rho = spectral_radius(model, "stabilised", model.dt, "S1", specimen=specimen,
                              residual_lowpass=20.0)
        assert rho < 0.99973, (scale, rho)


def test_the_record_under_s1_loads_its_model_with_or_without_a_shared_group():
    """The stabilised coupling's model of S1 takes S1's record through the soil load group
    that carries it (the paper's cases) or, where none does, as one more soil input: the
    same loop either way (a group perturbed by 1e-15 forces the second path)."""
    model = build(with_overrides(paper_config(), {**SMALL, "ground_motion.duration": 2.0,
                                                  "reduction.criterion": "platform"}))
    exc = excitation_for(model)
    other = dataclasses.replace(exc, soil=exc.soil * (1.0 + 1e-15))
    runs = []
    for e in (exc, other):
        lab = VirtualLab.ideal(specimen_for(model.config, model.building("S1")))
        test = PartitionedTest(model, e, lab)
        runs.append((test.ss.n_in, run_test(model, e, lab=lab)))
    assert runs[1][0] == runs[0][0] + 1
    for name in ("S1_displacement", "S2_displacement", "platform_acceleration"):
        a, b = (r[1][name].values for r in runs)
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-9 * np.abs(a).max())


def test_paper_system_loop_is_stable_with_both_couplings():
    model, _, _ = _case()
    for coupling in ("paper", "stabilised"):
        assert spectral_radius(model, coupling, model.dt, "S1") < 1.0


def test_the_paper_3d_system_with_the_platform_criterion_runs_stabilised():
    """The paper's 3-D system (1 m, viscoelastic sides) with the platform criterion: the
    stabilised loop's radius is the soil's own (measured 0.99971; 1.0033, refused, while the
    model of S1 was its rigid-body added mass, design §13.5)."""
    model = build(with_overrides(paper_config(), {"reduction.criterion": "platform"}))
    assert spectral_radius(model, "stabilised", model.dt, "S1") < 1.0


def test_delay_compensation_reduces_the_error():
    """A 10 ms pure delay (no servo, no CSI, no noise): 2nd-order extrapolation over a 20 ms
    window cuts S1's top-floor peak error by more than half and its NRMS error by more than
    20× (measured: peak 0.41 % → 0.18 %, NRMS 15 % → 0.2 %, El Centro 0.07 g, 12 s)."""
    delay_only = {"test.virtual_lab.servo": False, "test.virtual_lab.csi": False,
                  "test.virtual_lab.noise_rms": 0.0, "test.virtual_lab.lsb": 0.0,
                  "test.virtual_lab.band": [], "test.compensation.method": "polynomial",
                  "test.compensation.delay_estimate": 0.010,
                  "ground_motion.duration": 12.0}
    model, exc, sim = _case(**delay_only)
    off = with_overrides(model.config, {"test.compensation.method": "none"})
    raw = compare(run_test(build(off), exc), sim)["S1"]["top_displacement"]
    ts = run_test(model, exc)
    comp = compare(ts, sim)["S1"]["top_displacement"]
    assert abs(comp["error_pct"]) < 0.5 * abs(raw["error_pct"])
    assert comp["nrms_pct"] < raw["nrms_pct"] / 20
    assert ts.attrs["delay_xcorr_ms"] == pytest.approx(10.0, abs=0.3)


class _FailingLab(VirtualLab):
    """A virtual lab that goes wrong at a given step: a NaN reading, or its measurements stop
    arriving (the table still takes the ramp-down through ``safe_command``)."""

    def __init__(self, spec, fail_at: int, how: str):
        super().__init__(spec, exact_rocking=False)
        self.fail_at, self.how, self.sent = fail_at, how, []

    def command(self, step: int, table_acceleration: float) -> None:
        if step >= self.fail_at and self.how == "silent":
            raise LabTimeout("measurement", 0.01, step)
        super().command(step, table_acceleration)

    def _command(self, step: int, table_acceleration: float) -> None:
        self.sent.append(table_acceleration)
        super()._command(step, table_acceleration)
        if step >= self.fail_at and self.how == "nan":
            self._meas.buffer[1] = np.nan


@pytest.mark.parametrize(("how", "cause"), [
    ("nan", "non-finite measurement at step 300: floor_acceleration[1] = nan"),
    ("silent", "LabTimeout"),
])
def test_a_failing_lab_stops_safely_and_keeps_the_data(tmp_path: Path, how: str, cause: str):
    model, exc, _ = _case(**{"ground_motion.duration": 2.0})
    lab = _FailingLab(specimen_for(model.config, model.building("S1")), 300, how)
    ts = run_test(model, exc, lab=lab)
    assert cause in ts.attrs["stopped_because"]
    assert "safe stop from" in ts.attrs["stopped_because"] and ts.attrs["stop_cause"] == "lab"
    assert ts.attrs["completed"] == 0
    assert ts.sizes["time"] == 300
    ramp = np.array(lab.sent[301:] if how == "nan" else lab.sent[300:])
    # the safe stop (design §9.4) as sent, recorded in the file with its phases
    np.testing.assert_array_equal(ramp, ts["stop_command"].values)
    assert ramp[-1] == 0.0 and ts["stop_phase"].values[-1] == 2
    assert abs(ts["stop_velocity"].values[-1]) < 1e-12
    assert abs(ts["stop_displacement"].values[-1]) < 1e-12
    path = save(ts, tmp_path / "stopped.nc")
    back = open_result(path)
    assert back.sizes["time"] == 300
    np.testing.assert_array_equal(back["stop_command"].values, ramp)
    np.testing.assert_array_equal(back["S1_displacement"].values, ts["S1_displacement"].values)


def test_a_command_beyond_its_limit_stops_safely():
    model, exc, _ = _case(**{"ground_motion.pga_g": 0.3, "test.limits.acceleration": 1.0})
    ts = run_test(model, exc)
    stop = ts.attrs["stopped_because"]
    assert "LimitExceeded" in stop and "acceleration limit" in stop and "safe stop" in stop
    assert 0 < ts.sizes["time"] < exc.time.size
    assert np.abs(ts["table_command"].values).max() <= 1.0


def test_replay_lab_reproduces_a_recorded_test(tmp_path: Path):
    """Driving the loop with a test's own measurements gives the same histories."""
    model, exc, _ = _case(**{"ground_motion.duration": 2.0})
    first = run_test(model, exc)
    path = save(first, tmp_path / "first.nc")
    replay = with_overrides(model.config, {"test.lab": "replay",
                                           "test.replay_file": str(path)})
    again = run_test(build(replay), exc)
    np.testing.assert_allclose(again["S2_displacement"].values,
                               first["S2_displacement"].values, rtol=0, atol=1e-12)
    with pytest.raises(LabError, match="needs 4097 steps but only 2049"):
        run_test(build(with_overrides(replay, {"ground_motion.duration": 4.0})))


@pytest.mark.parametrize("coupling, rocking", [("paper", "modal"), ("stabilised", "modal"),
                                               ("stabilised", "first_storey")])
def test_loop_kernel_does_not_allocate(coupling: str, rocking: str):
    """The compiled loop step allocates nothing: numba's allocation count after 10 and after
    2000 steps (driven from a compiled loop, so no Python boundary is counted) is the same;
    also with the ``first_storey`` equivalence's dynamic reading correction."""
    model, exc, _ = _case(**{"ground_motion.duration": 3.0, "test.coupling": coupling})
    lab = VirtualLab.ideal(specimen_for(model.config, model.building("S1")))
    test = PartitionedTest(model, exc, lab, coupling=coupling, rocking=(rocking, 0.05))
    test.open()
    counts = loop_allocations(test, (10, 2000))
    assert counts[0] == counts[1]


def test_the_paper_system_completes_the_whole_record():
    """The paper's 3-D system, default virtual lab, the whole El Centro record (31.2 s at
    1024 Hz): every step converges, including the quiet tail where the responses are at
    round-off level (a relative-only Newton test once failed there at t = 29.65 s)."""
    model = build(paper_config())
    ts = run_test(model)
    assert ts.attrs["stopped_because"] == "completed"
    assert ts.sizes["time"] == 31929


@njit(cache=False, nogil=True)
def _half_kernel(k, desired, achieved, sent, arrays):
    """Test compensator: logs what the loop passes, sends half the desired command."""
    log = arrays[1]
    log[k, 0] = desired
    log[k, 1] = achieved
    log[k, 2] = sent
    return 0.5 * desired


@register("half (test)")
class _Half(Compensator):
    def __init__(self, context: CompensatorContext) -> None:
        self.arrays = (np.array([0.003, 0.5]), np.zeros((context.n_steps, 3)))
        self.kernel = _half_kernel


def test_a_registered_compensator_drives_the_table_command():
    """The compensator seam (design §10.3): a registered method is chosen by name, its kernel
    gets (desired k+1, achieved k, sent k) and what it returns is the next command sent; its
    diag vector (delay, gain) is recorded every step."""
    model, exc, _ = _case(**{"ground_motion.duration": 1.0})
    lab = VirtualLab.ideal(specimen_for(model.config, model.building("S1")))
    test = PartitionedTest(model, exc, lab, compensation=Compensation(method="half (test)"))
    test.open()
    for k in range(test.n_steps):
        test.step(k)
    test.close()
    rec, log = test.rec, test.compensator.arrays[1]
    desired, sent, achieved = (rec[:, test.cols.fixed(c)] for c in ("desired", "sent", "achieved"))
    np.testing.assert_array_equal(log[:-1, 0], desired[1:])
    np.testing.assert_array_equal(log[:, 1], achieved)  # the ideal table achieves the command
    np.testing.assert_array_equal(log[:, 2], sent)
    np.testing.assert_array_equal(sent[1:], 0.5 * desired[1:])
    assert np.abs(desired).max() > 0.1  # the record is on
    ts_delay, ts_gain = rec[:, test.cols.fixed("delay")], rec[:, test.cols.fixed("gain")]
    assert np.all(ts_delay == 0.003) and np.all(ts_gain == 0.5)


def test_an_unknown_compensation_method_lists_the_known_ones():
    with pytest.raises(ConfigError, match=r"unknown compensation method 'smith'.*none.*polynomial"):
        with_overrides(paper_config(), {"test.compensation.method": "smith"})
    assert {"none", "polynomial"} <= set(compensator_names())


def test_a_stroke_limit_stop_ends_at_rest_inside_the_stroke():
    """The case of design §9.4: a 10 mm stroke on the paper's El Centro test at 0.3 g. The
    whole table reference — the commands of the test, then the safe stop's, integrated here
    by the trapezoid from rest — stays inside the stroke and the velocity and acceleration
    limits and ends at rest at the centre (the old ramp ended 3.4× past the stroke, moving)."""
    model, exc, _ = _case(**{"ground_motion.pga_g": 0.3, "test.limits.displacement": 0.01,
                             "test.limits.velocity": 0.2,
                             "test.limits.high_pass": 0.0})  # the plain double integral
    # (through the table's high-pass: test_safe_stop.py, integrated by scipy)
    ts = run_test(model, exc)
    assert ts.attrs["stop_cause"] == "limit" and "displacement limit" in ts.attrs[
        "stopped_because"]
    commands = np.concatenate([ts["table_command"].values, ts["stop_command"].values])
    a = commands[1:]
    v = np.concatenate([[0.0], np.cumsum(0.5 * model.dt * (commands[:-1] + a))])
    x = np.concatenate([[0.0], np.cumsum(model.dt * v[:-1] + 0.25 * model.dt**2
                                         * (commands[:-1] + a))])
    lim = model.config.test.limits
    assert np.abs(x).max() <= lim.displacement * (1 + 1e-9)
    assert np.abs(v).max() <= lim.velocity * (1 + 1e-9)
    assert np.abs(commands).max() <= lim.acceleration
    assert commands[-1] == 0.0 and abs(v[-1]) < 1e-12 and abs(x[-1]) < 1e-12
    np.testing.assert_allclose(ts["stop_displacement"].values, x[ts.sizes["time"]:],
                               atol=1e-12)


class _SeamLab(VirtualLab):
    """The virtual lab with its measurement overridden (unchanged): the loop then steps it
    through the Python seam, not inside its compiled step."""

    def measure(self):
        return super().measure()


def _steps_until_stopped(test: PartitionedTest) -> tuple[int, str]:
    """Every step of an opened test, or up to the one that raised: (steps, the error)."""
    for k in range(test.n_steps):
        try:
            test.step(k)
        except (LabError, FloatingPointError) as exc:
            return k, f"{type(exc).__name__}: {exc}"
    return test.n_steps, ""


@pytest.mark.parametrize(("lab_kind", "overrides"), [
    ("virtual", {"test.compensation.method": "model",
                 "test.table_model": {"delay": 0.010, "poles": [[20.0, 0.7]]}}),
    ("ideal", {"test.coupling": "paper"}),
    ("virtual", {"ground_motion.pga_g": 0.3, "test.limits.acceleration": 1.0})],
    ids=["virtual-model", "ideal-paper", "limit"])
def test_the_whole_step_compiled_records_what_the_python_seam_records(lab_kind, overrides):
    """An in-process lab is stepped inside the loop's compiled step (design §10.7), a lab
    that changes its measurement through the Python seam. The same test both ways: every
    record equal exactly (the same kernels on the same numbers), and a command beyond the
    table's limit stops both at the same step with the same error."""
    cfg = with_overrides(paper_config(), {**SMALL, "ground_motion.duration": 3.0,
                                          "test.lab": lab_kind, **overrides})
    model = build(cfg)
    exc = excitation_for(model)
    runs = []
    for seam in (False, True):
        lab = lab_from_config(cfg, model.building("S1"))
        if seam:
            lab.__class__ = _SeamLab
        test = PartitionedTest(model, exc, lab, coupling=cfg.test.coupling,
                               compensation=cfg.test.compensation,
                               table_model=cfg.test.table_model, limits=table_limits(cfg))
        test.open()
        assert (test._lab_frame is None) == seam
        runs.append((_steps_until_stopped(test), test.rec, test.lab_shear, test.table_truth))
        test.close()
    (done, error), *records = runs[0]
    assert runs[1][0] == (done, error)
    assert ("acceleration limit" in error) == ("test.limits.acceleration" in overrides), error
    for compiled, seam in zip(records, runs[1][1:], strict=True):
        np.testing.assert_array_equal(compiled[:done], seam[:done])
