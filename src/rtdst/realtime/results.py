"""A test's records as a :class:`~rtdst.results.SimulationResult` (the simulation's layout).

The physical building's histories are what a lab measures: floor displacements relative to
the table, absolute floor accelerations corrected for the rocking equivalence (design §2.7),
and storey shears — the springs' own where the lab reports them (an emulation does), else
from the accelerations, ``V_i = −Σ_{k ≥ i} m_k a_k`` (spring plus damping force: about 0.1 %
above the spring force in an elastic response, a few % while yielding).
``{B}_inertial_shear`` always holds the latter.

The safe stop after an early stop (design §9.4) is in the file too, on its own time axis
``stop_time`` (after the last step): ``stop_command`` (sent), ``stop_achieved`` (measured),
the reference ``stop_velocity`` and ``stop_displacement``, and ``stop_phase`` (0 release of
the acceleration, 1 braking to rest, 2 return to the centre) — empty when the test completed.
"""

from __future__ import annotations

import json

import numpy as np

from rtdst.lab.stopping import ACHIEVED, CMD, DISP, PHASE, VEL
from rtdst.realtime.compensation import estimate_delay_xcorr
from rtdst.realtime.executive import RunOutcome
from rtdst.realtime.partitioned import PartitionedTest
from rtdst.results import BuildingHistory, SimulationResult


def result_of_test(test: PartitionedTest, outcome: RunOutcome) -> SimulationResult:
    """Every step recorded up to ``outcome.steps_done``, with the timing arrays."""
    done = outcome.steps_done
    rec = test.rec[:done]
    cols = test.cols
    exc = test.excitation
    buildings, inertial = _buildings(test, rec)
    extra = {
        f"{test.physical.name}_inertial_shear": (
            ("time", f"{test.physical.name}_storey"), inertial,
            {"units": "N", "long_name": "storey shear from the corrected measured "
             "accelerations, −Σ_{k≥i} m_k a_k (spring + damping)"}),
        **_loop_signals(test, rec), **_soil_signals(rec, cols), **_table_truth(test, done),
        "step_compute_us": (("time",), outcome.compute_us,
                            {"units": "us", "long_name": "compute time of the loop step"}),
        "step_lateness_us": (("time",), outcome.lateness_us,
                             {"units": "us", "long_name": "start of the step after its "
                              "deadline"}),
        **_stop_histories(test, exc.time[done - 1] if done else 0.0),
        **_updating_signals(test, done),
    }
    return SimulationResult(
        time=exc.time[:done], buildings=buildings, platform_names=list(test.model.platform_names),
        platform_translation=rec[:, cols.block("translation")],
        platform_rocking=rec[:, cols.block("rocking")],
        ground_acceleration=exc.platform[:done], extra=extra, meta=_meta(test, rec))


def _buildings(test: PartitionedTest, rec: np.ndarray
               ) -> tuple[dict[str, BuildingHistory], np.ndarray]:
    """Histories of the physical building (as measured) and the numerical ones, and the
    physical building's inertial storey shears."""
    cols, phys = test.cols, test.physical
    disp = rec[:, cols.block("phys_displacement")]
    acc = rec[:, cols.block("phys_corrected")]
    inertial = -np.cumsum((phys.masses * acc)[:, ::-1], axis=1)[:, ::-1]
    spring = None if test.lab_shear is None else test.lab_shear[:rec.shape[0]]
    buildings = {phys.name: BuildingHistory(
        displacement=disp, acceleration=acc, drift=np.diff(disp, axis=1, prepend=0.0),
        shear=inertial if spring is None else spring)}
    start = 0
    blocks = {key: rec[:, cols.block(f"num_{key}")]
              for key in ("displacement", "acceleration", "drift", "shear")}
    for b in test.numerical:
        part = slice(start, start + b.n)
        buildings[b.name] = BuildingHistory(**{k: v[:, part] for k, v in blocks.items()})
        start += b.n
    return buildings, inertial


def _loop_signals(test: PartitionedTest, rec: np.ndarray) -> dict[str, tuple]:
    """The table's command chain and the compensator's estimates, per step."""
    col = test.cols.fixed
    phys = test.physical.name
    exc, done = test.excitation, rec.shape[0]
    pp = test.model.platform_names.index(test.physical.platform)
    plat = rec[:, test.cols.block("platform_acc")]

    def series(name: str, units: str, long_name: str) -> tuple:
        return (("time",), rec[:, col(name)], {"units": units, "long_name": long_name})

    return {
        "table_desired": series("desired", "m/s2",
                                "table command before compensation (ü_g1 + ü_c + K[φ̈_c])"),
        "table_target": (("time",), exc.platform[:done, pp] + plat[:, 2 * pp]
                         + test.rocking.apply(plat[:, 2 * pp + 1]),
                         {"units": "m/s2", "long_name": "what the numerical substructures ask "
                          "the table for at t_k, ü_g1 + ü_c1 + K[φ̈_c1], K the rocking "
                          "equivalence (design §2.7, §12.4)"}),
        "table_command": series("sent", "m/s2", "table command sent (compensated)"),
        "table_achieved": series("achieved", "m/s2", "measured table acceleration"),
        "delay_estimate": series("delay", "s", "on-line delay estimate"),
        "gain_estimate": series("gain", "1", "on-line table gain estimate"),
        "newton_iterations": series("iterations", "1",
                                    "Newton iterations of the numerical buildings"),
        f"{phys}_measured_acceleration": (
            ("time", f"{phys}_storey"), rec[:, test.cols.block("phys_measured")],
            {"units": "m/s2", "long_name": "absolute floor acceleration as measured "
             "(before the rocking correction)"}),
    }


def _updating_signals(test: PartitionedTest, done: int) -> dict[str, tuple]:
    """The model updating's estimates of the physical building, their log variances and the
    factors the numerical buildings took (design §14); nothing when off."""
    f = test.follower
    if f is None:
        return {}
    phys = test.physical.name
    dims = ("time", "updated_parameter")
    return {
        "updated_parameter": (("updated_parameter",), np.array(test.updated_parameters), {
            "long_name": "estimated parameter: k1_i initial stiffness, fy_i yield force of "
            "storey i, alpha the post-yield ratio"}),
        f"{phys}_estimate": (dims, f.values[:done].copy(), {
            "units": "SI (N/m, N, 1)", "long_name": "the filter's estimate of the physical "
            "building's parameter"}),
        f"{phys}_estimate_log_variance": (dims, f.variances[:done].copy(), {
            "units": "1", "long_name": "variance of the estimate's logarithm (≈ relative "
            "variance)"}),
        "updating_factor": (("time", "updated_kind"), f.applied[:done].copy(), {
            "units": "1", "long_name": "factors on the first numerical storey's nominal "
            "stiffness, yield force and α"}),
        "updated_kind": (("updated_kind",), np.array(["stiffness", "yield_force",
                                                      "hardening_ratio"]), {}),
    }


def _table_truth(test: PartitionedTest, done: int) -> dict[str, tuple]:
    """The table's true acceleration (no sensor noise), where the lab knows it: an emulation
    (design §12.7)."""
    if test.table_truth is None:
        return {}
    return {"table_achieved_true": (("time",), test.table_truth[:done].copy(), {
        "units": "m/s2", "long_name": "achieved table acceleration as the virtual lab made it "
        "(no sensor noise or quantisation)"})}


def _soil_signals(rec: np.ndarray, cols) -> dict[str, tuple]:
    """The soil's platform accelerations and the interaction forces on it (Eq. 8)."""
    platform_acc = rec[:, cols.block("platform_acc")]
    coupling = rec[:, cols.block("coupling")]
    dims = ("time", "platform")
    return {
        "platform_acceleration": (dims, platform_acc[:, 0::2],
                                  {"units": "m/s2", "long_name": "platform translational "
                                   "acceleration ü_c (soil output)"}),
        "platform_rocking_acceleration": (dims, platform_acc[:, 1::2],
                                          {"units": "rad/s2", "long_name": "platform rocking "
                                           "acceleration φ̈_c (soil output)"}),
        "coupling_shear": (dims, coupling[:, 0::2],
                           {"units": "N", "long_name": "interaction force input to the soil "
                            "model: base shear Σ m a of the building(s) on the platform (Eq. "
                            "8); stabilised coupling: the physical building's beyond its "
                            "model (design §2.5)"}),
        "coupling_moment": (dims, coupling[:, 1::2],
                            {"units": "N m", "long_name": "interaction moment input to the soil "
                             "model: Σ m h a (Eq. 8), as coupling_shear"}),
    }


def _meta(test: PartitionedTest, rec: np.ndarray) -> dict[str, object]:
    done = rec.shape[0]
    col = test.cols.fixed
    sent, achieved = rec[:, col("sent")], rec[:, col("achieved")]
    unavailable: dict[str, str] = {}
    try:
        delay = (estimate_delay_xcorr(sent, achieved, test.dt, max_delay=0.1)
                 if done > 16 and np.any(sent) else 0.0)
    except ValueError as exc:  # a metric that cannot be computed (design §9.2): said why
        delay = float("nan")
        unavailable["delay_xcorr_ms"] = str(exc)
    phys = test.physical
    return {
        "unavailable": json.dumps(unavailable),
        "solver": "partitioned branch-mode loop (paper §3.4)",
        "order": "reduced",
        "integrator": "newmark (beta=0.25, gamma=0.5) for the numerical buildings; "
                      "exact first-order hold for the soil",
        "damping_reference": "relative",
        "soil_state_space": test.ss.method,
        "compensation": test.compensator.name,
        "delay_xcorr_ms": 1e3 * delay,
        "delay_estimate_ms": 1e3 * float(rec[-1, col("delay")]) if done else 0.0,
        "kappa": phys.kappa,
        "physical": phys.name,
        "shear_source": ("inertial (−Σ m a of the measured accelerations)"
                         if test.lab_shear is None else "storey springs reported by the lab"),
        "rocking": ("exact (emulated)" if test.exact_rocking
                    else f"{test.rocking.name} equivalence (design §2.7)"),
        "rocking_equivalence": test.rocking.name,
        **({} if test.follower is None else {"model_updating": "ukf" + (
            f" (failed at step {test.updating_failed_at})"
            if test.updating_failed_at >= 0 else "")}),
    }


def _stop_histories(test: PartitionedTest, t_last: float) -> dict[str, tuple]:
    """The safe stop's commands as sent, on the ``stop_time`` axis after ``t_last``."""
    rows = test.stop.record
    dims = ("stop_time",)
    time = t_last + test.dt * np.arange(1, rows.shape[0] + 1)
    out: dict[str, tuple] = {"stop_time": (dims, time, {"units": "s", "long_name":
                                                         "time of the safe stop's commands"})}
    for name, col, units, text in (
            ("stop_command", CMD, "m/s2", "safe-stop table command sent"),
            ("stop_achieved", ACHIEVED, "m/s2", "measured table acceleration during the stop"),
            ("stop_velocity", VEL, "m/s", "reference table velocity of the stop"),
            ("stop_displacement", DISP, "m", "reference table displacement of the stop"),
            ("stop_phase", PHASE, "1", "safe-stop phase: 0 release, 1 braking, 2 return")):
        out[name] = (dims, rows[:, col].copy(), {"units": units, "long_name": text})
    return out
