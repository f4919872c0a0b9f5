"""The stages joined: configuration → model → excitation → solver → Dataset.

This is the Python face of ``rtdst simulate``::

    cfg = rtdst.load_config("paper.toml")
    model = rtdst.build(cfg)                  # cached reduction of the soil
    ds = rtdst.simulate(model)                # record, PGA, travelling wave from cfg
    ds = rtdst.simulate(model, rtdst.load_record("my.AT2"))
    ts = rtdst.run_test(model, realtime=False)  # the partitioned test with the configured lab
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Literal

import numpy as np
import xarray as xr

from rtdst.branch.model import Progress, SystemModel, build
from rtdst.branch.section import SoilModes
from rtdst.config import SystemConfig, dumps_config
from rtdst.config.plausible import plausibility_warnings
from rtdst.config.sizes import (
    available_bytes,
    check_soil_size,
    check_steps,
    record_fit_warnings,
    record_warnings,
)
from rtdst.interrupts import StopSignal, check_stop, interruptible, stop_requested
from rtdst.lab import Lab, lab_from_config
from rtdst.lab.factory import table_limits, true_config
from rtdst.motion import Excitation, G, Record, load_record, make_excitation, prepare
from rtdst.motion.processing import resample, trimmed
from rtdst.realtime.executive import OverrunPolicy, run_realtime
from rtdst.realtime.partitioned import PartitionedTest
from rtdst.realtime.results import result_of_test
from rtdst.results import to_dataset
from rtdst.solvers import simulate_monolithic
from rtdst.substructures.building import build_building

__all__ = ["build", "check_run_size", "excitation_for", "run_test", "simulate", "simulate_truth"]


def check_run_size(cfg: SystemConfig, base_dir: Path | None = None, order: str = "reduced",
                   test: bool = False, available: int | None = None) -> list[str]:
    """Every size check of a run before it starts; returns warnings (to show the user)."""
    free = available_bytes() if available is None else available
    check_soil_size(cfg, order, free)
    gm = cfg.ground_motion
    rec = load_record(gm.record, base_dir=base_dir, units=gm.units, dt=gm.record_dt)
    check_steps(cfg, rec.duration, test, free)
    return [*plausibility_warnings(cfg, test), *record_warnings(rec.name, rec.dt, rec.duration),
            *record_fit_warnings(cfg, rec.name, rec.dt, rec.duration, rec.pga)]


def excitation_for(model: SystemModel, motion: Record | None = None,
                   base_dir: Path | None = None) -> Excitation:
    """The excitation of ``model``: the configured record (or ``motion``) at the analysis step.

    A ``Record`` given here is used as it is (no PGA scaling): resampled to the analysis step
    and trimmed to the configured duration. The run's size is checked before the record is
    resampled (:func:`rtdst.config.sizes.check_steps`, design §9.6).
    """
    cfg = model.config
    gm = cfg.ground_motion
    if motion is None:
        raw = load_record(gm.record, base_dir=base_dir, units=gm.units, dt=gm.record_dt)
        check_steps(cfg, raw.duration, test=False)
        for text in record_warnings(raw.name, raw.dt, raw.duration):
            warnings.warn(text, stacklevel=2)
        record = prepare(gm, model.dt, base_dir)
    else:
        record = resample(motion, model.dt)
        if gm.duration is not None:
            record = trimmed(record, gm.duration)
    soil_waves = None if model.soil is None else model.soil.waves
    return make_excitation(record, model.platform_waves, soil_waves, model.dt, gm.duration)


def simulate(model: SystemModel, motion: Record | Excitation | None = None,
             progress: Progress = None, base_dir: Path | None = None) -> xr.Dataset:
    """Monolithic numerical simulation of the coupled system (paper §4.2, design §2.4)."""
    exc = motion if isinstance(motion, Excitation) else excitation_for(model, motion, base_dir)
    result = simulate_monolithic(model, exc, progress)
    return _with_soil_modes(to_dataset(result, dumps_config(model.config),
                                       _run_attrs(model, exc, "simulation")), model)


def simulate_truth(model: SystemModel, motion: Record | Excitation | None = None,
                   progress: Progress = None, base_dir: Path | None = None) -> xr.Dataset:
    """The monolithic simulation with every building at the virtual specimen's parameters
    (:func:`~rtdst.lab.factory.true_config`): the truth a test's numerical buildings are
    scored against when the specimen differs from its model (design §14)."""
    cfg = true_config(model.config)
    truth = replace(model, config=cfg, buildings=[build_building(b) for b in cfg.buildings])
    ds = simulate(truth, motion, progress, base_dir)
    ds.attrs["reference"] = "truth"
    return ds


def run_test(model: SystemModel, motion: Record | Excitation | None = None, *,
             realtime: bool = False, lab: Lab | None = None, progress: Progress = None,
             base_dir: Path | None = None, rt_priority: int | None = None,
             cpus_awake: bool = False, on_start: Callable[[], object] | None = None
             ) -> xr.Dataset:
    """The real-time test (paper §3.4): partitioned loop against the lab of ``[test]``.

    Returns the simulation's Dataset layout plus the table command/achieved motion, the
    measured and corrected accelerations, the coupling forces and the timing arrays. A test
    that stops early (overrun, NaN, lost lab, limit) still returns every step recorded up to
    the stop; ``attrs["stopped_because"]`` says why. ``rt_priority`` and ``cpus_awake``: the
    loop's real-time conditions (:func:`~rtdst.realtime.executive.run_realtime`).
    ``on_start()`` is called once everything slow is done (compilation, warm-up, the lab
    connected), just before the clock starts. A stop signal before the first sample raises
    :class:`~rtdst.interrupts.StopSignal` at the next safe point (design §9.3).
    """
    cfg = model.config
    tc = cfg.test
    exc = motion if isinstance(motion, Excitation) else excitation_for(model, motion, base_dir)
    physical = next((b for b in model.buildings if b.role == "physical"), None)
    if physical is None:
        raise ValueError("a real-time test needs a building with role = 'physical'")
    check_stop()
    lab = lab if lab is not None else lab_from_config(cfg, physical, base_dir)
    compensation = tc.compensation
    if tc.lab == "ideal":  # no delay: nothing to compensate
        compensation = compensation.model_copy(update={"method": "none"})
    test = interruptible(lambda: PartitionedTest(  # compiles: a stop ends it (design §9.3)
        model, exc, lab, coupling=tc.coupling, compensation=compensation,
        table_model=getattr(tc, "table_model", None), limits=table_limits(cfg),
        force=tc.force, rocking=(tc.rocking_equivalence, tc.rocking_damping_floor),
        residual_lowpass=tc.residual_lowpass, updating=cfg.model_updating,
        measurement_noise=_sensor_noise(cfg)))
    check_stop()
    step = test.step
    if progress is not None and not realtime:
        every = max(1, test.n_steps // 50)

        def step(k: int) -> None:
            test.step(k)
            if k % every == 0:
                progress("testing (real time off)", k / test.n_steps)

    # The loop busy-waits for its deadlines: waking from a sleep costs up to milliseconds on
    # a virtual machine. Under SCHED_FIFO it sleeps half of each period, because a real-time
    # task that never sleeps is throttled by Linux (sched_rt_runtime_us, 95 %).
    period_us = 1e6 * test.dt
    spin_us = period_us if rt_priority is None else 0.5 * period_us
    try:
        test.open()
        outcome = run_realtime(
            step, test.n_steps, 1.0 / test.dt, realtime=realtime,
            overrun=OverrunPolicy(tc.overrun_periods, tc.max_overruns),
            ramp=test.stop, spin_us=spin_us, rt_priority=rt_priority,
            watchdog_s=tc.watchdog, finish=test.close, cpus_awake=cpus_awake,
            on_start=on_start)
    finally:
        test.close()  # idempotent: closed already unless the loop itself failed
    if outcome.steps_done == 0 and outcome.cause == "signal":
        # stopped as the clock started, before a first sample: as a stop before the loop,
        # nothing to keep (design §9.3)
        raise StopSignal(stop_requested())
    result = result_of_test(test, outcome)
    attrs = _run_attrs(model, exc, "test")
    attrs.update({"coupling": tc.coupling, "lab": cfg.test.lab,
                  "spectral_radius": test.radius, "stopped_because": outcome.stopped_because,
                  "stop_cause": outcome.cause, "completed": outcome.completed,
                  "timing": json.dumps(_timing(outcome, lab))})
    attrs.update(result.meta)
    ds = _with_soil_modes(to_dataset(result, dumps_config(cfg), attrs), model)
    if hasattr(lab, "round_trips_us"):  # a network lab (design §11.6)
        ds["link_round_trip_us"] = ("link_step", np.array(lab.round_trips_us), {
            "units": "us", "long_name": "round trip of each command (ramp-down included)"})
    return ds


def _sensor_noise(cfg: SystemConfig) -> float:
    """The accelerometers' noise the filter assumes (m/s² RMS): ``measurement_noise``, else
    the virtual lab's noise and quantisation, ``√(noise² + lsb²/12)`` (design §14)."""
    given = cfg.model_updating.measurement_noise
    v = cfg.test.virtual_lab
    return float(given) if given is not None else float(np.hypot(v.noise_rms,
                                                                 v.lsb / np.sqrt(12.0)))


def _timing(outcome, lab: Lab) -> dict[str, object]:
    """The loop's timing, plus the link's for a network lab (design §11.6)."""
    timing = outcome.timing_summary()
    if hasattr(lab, "link_timing"):
        timing["link"] = lab.link_timing()
    return timing


def _with_soil_modes(ds: xr.Dataset, model: SystemModel) -> xr.Dataset:
    """``ds`` with the kept soil modes and their mesh section, what a report shows of the
    soil (design §10.8); unchanged on a rigid base."""
    if model.reduction is None:
        return ds
    variables, attrs = SoilModes.of(model.reduction).dataset_parts()
    ds = ds.assign(variables)
    ds.attrs.update(attrs)
    return ds


def _run_attrs(model: SystemModel, exc: Excitation, kind: str) -> dict[str, object]:
    cfg: SystemConfig = model.config
    soil = model.soil
    order: Literal["reduced", "full", "rigid"] = "rigid" if soil is None else soil.kind
    attrs: dict[str, object] = {
        "run_kind": kind,
        "title": cfg.title,
        "soil_order": order,
        "record": exc.record.name,
        "record_source": exc.record.source,
        "pga_g": float(exc.record.pga / G),  # of the input as run (after any trimming)
        "record_processing": "; ".join(exc.record.processing),
        "dt": float(exc.dt),
    }
    if soil is not None:
        attrs.update({f"soil_{k}": v for k, v in soil.info.items()})
    return attrs
