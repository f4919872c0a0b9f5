"""Where S1's error of a yielding case comes from (design §13.5.4): coupling or tracking.

    .venv/bin/python bench/diagnose_yielding_tracking.py [--record tianjin --pga 0.3]
        [--criteria platform participation] [--json PATH | --no-json]
        [--set 'buildings[0].yield_force=[4e6,4e6,4e6,4e6]' ...]

For each reduction criterion, on the paper's system (default virtual lab and model
compensation, deterministic):

1. **Variants** — S1 NRMS (top displacement, top acceleration, base shear), worst |peak
   error| and the final top displacement (the plastic set) against the monolithic simulation
   with the same soil: the default; sensor noise off; a perfect table (no delay, servo, CSI,
   band or noise; no compensation: only the command's one-step lag and the coupling remain)
   with the modal rocking equivalence and with the rocking applied exactly; the virtual lab
   applying the rocking exactly; the interaction feed-forward, the disturbance observer, the
   outer loop's adaptation off; the residual low-pass at 20 Hz.
2. **Attribution** (virtual lab applying the rocking exactly, so the table's target is the
   translation only): the tracking error ``a_true − target`` and the target's departure from
   the simulation's base, by band; then a fixed-base bilinear S1 (the interaction
   feed-forward's shadow, ``rtdst.realtime.compensation.interaction``) driven by the
   simulation's base acceleration, and by it plus the tracking error, whole and band by band:
   which band of the tracking error makes S1's error; the disturbance observer replayed on
   the recorded commands and table accelerations: its correction below 3 Hz over the yield
   excursions, and the tracking error without it.
   In the default lab, the yielding specimen's pull on the table: the virtual lab replayed
   under the recorded commands with S1 yielding and with S1 elastic (their difference is the
   true pull) against the feed-forward's shadow, now and predicted over the horizon under the
   true target; and the tracking error with S1 elastic under the same commands.
3. **Prediction** — the model compensator's target over its horizon with the physical
   building's soil input (the stabilised coupling's residual) extrapolated as the loop does
   against known exactly (offline, on the recorded inputs): its error by band.
4. **Conditioning** — the simulation's own S1 top-displacement NRMS for a 0.1 % change of
   the PGA.

``--set key=value`` changes the configuration of the simulation and of every test (as in
``bench_tracking.py``), e.g. an elastic S1.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
from scipy import signal

sys.path.insert(0, str(Path(__file__).parent))
from _common import add_json_option, machine, write_json
from bench_tracking import _parse_set
from rtdst.config import paper_config, with_overrides
from rtdst.lab.base import LabSetup
from rtdst.lab.factory import specimen_for, table_limits, table_model
from rtdst.lab.virtual import VirtualLab
from rtdst.realtime.compensation.disturbance import (
    DisturbanceObserver,
    observer_predict,
    observer_step,
)
from rtdst.realtime.compensation.interaction import (
    InteractionFeedForward,
    interaction_advance,
    interaction_begin,
    interaction_step,
)
from rtdst.realtime.compensation.polynomial import polynomial_fit_matrix
from rtdst.realtime.inverse import InverseFilter
from rtdst.realtime.partitioned import soil_loads, soil_state_space
from rtdst.realtime.rocking import RockingEquivalence
from rtdst.results import compare
from rtdst.results.criteria import criteria
from rtdst.results.dataset import response
from rtdst.workflow import build, excitation_for, run_test, simulate

BANDS = ((0.0, 1.0), (1.0, 3.0), (3.0, 6.0), (6.0, 10.0), (10.0, 20.0), (20.0, 40.0),
         (40.0, 512.0))
NOISE_OFF = {"test.virtual_lab.noise_rms": 0.0, "test.virtual_lab.lsb": 0.0}
PERFECT = {"test.virtual_lab.delay": 0.0, "test.virtual_lab.servo": False,
           "test.virtual_lab.csi": False, "test.virtual_lab.band": [], **NOISE_OFF,
           "test.compensation.method": "none"}
EXACT = {"test.virtual_lab.exact_rocking": True}
VARIANTS = {
    "default": {},
    "sensor noise off": NOISE_OFF,
    "perfect table, modal rocking": PERFECT,
    "perfect table, exact rocking": {**PERFECT, **EXACT},
    "virtual lab, exact rocking": EXACT,
    "interaction feed-forward off": {"test.compensation.model.interaction": False},
    "disturbance observer off": {"test.compensation.model.disturbance_ratio": 0.0},
    "outer loop adaptation off": {"test.compensation.adaptive_delay": False},
    "residual low-pass 20 Hz": {"test.residual_lowpass": 20.0},
}


def _s1(ts, sim) -> dict:
    c = compare(ts, sim)["S1"]
    top = response(ts, "S1", "top_displacement")
    return {**{f"{k}_nrms_pct": v["nrms_pct"] for k, v in c.items()},
            "peak_error_pct": max(abs(v["error_pct"]) for v in c.values()),
            "final_top_displacement_mm": 1e3 * float(top[-1]),
            "J2_achieved_pct": criteria(ts, sim).get("J2_achieved", float("nan"))}


def _bands(e: np.ndarray, ref_rms: float, dt: float) -> dict:
    spec = np.fft.rfft(e)
    f = np.fft.rfftfreq(e.size, dt)
    out = {"total": 100.0 * float(np.sqrt(np.mean(e**2))) / ref_rms}
    for lo, hi in BANDS:
        sel = (f >= lo) & (f < hi)
        out[f"{lo:g}-{hi:g} Hz"] = 100.0 * float(np.sqrt(2.0 * np.sum(np.abs(spec[sel])**2))
                                                ) / e.size / ref_rms
    return out


def _band_passed(e: np.ndarray, lo: float, hi: float, dt: float) -> np.ndarray:
    fs = 1.0 / dt
    if lo == 0.0:
        sos = signal.butter(4, hi, fs=fs, output="sos")
    else:
        sos = signal.butter(4, [lo, min(hi, 0.49 * fs)], btype="band", fs=fs, output="sos")
    return signal.sosfiltfilt(sos, e)


def _shadow_top(model, a: np.ndarray) -> np.ndarray:
    """Top-floor displacement of the fixed-base bilinear S1 under base acceleration ``a``."""
    path = SimpleNamespace(mass=1.0, loop_frequency=1.0, loop_damping=1.0)  # unused here
    arr = InteractionFeedForward.design(model.building("S1"), path, model.dt).new_arrays()
    out = np.empty(a.size)
    for k in range(a.size):
        interaction_step(arr, float(a[k]), k == 0)
        out[k] = arr.now.u[-1]
    return out


def _observer_replay(model, ts) -> dict:
    """The disturbance observer and the pull's feed-forward run again on the recorded sent
    command and measured table acceleration (as the model compensator runs them): the
    observer's correction as the table feels it (``−δ̂`` at the time it was predicted for)
    below 3 Hz, against the tracking error with and without it, per window (% of the target's
    RMS)."""
    dt, tm = model.dt, model.config.test.table_model
    s = model.config.test.compensation.model
    tau_f = InverseFilter.design(tm, dt, s.lowpass, 1.0, shape=s.lowpass_shape).tau_filter
    max_ahead = 1.0 + (2.0 * (tm.delay + tau_f) + 0.01) / dt
    obs = DisturbanceObserver.design(tm, dt, s.disturbance_ratio, s.disturbance_lowpass,
                                     max_ahead).new_arrays()
    ff = InteractionFeedForward.design(model.building("S1"), tm.force_path, dt).new_arrays()
    sent, meas = ts["table_command"].values, ts["table_achieved"].values
    delay, gain = ts["delay_estimate"].values, ts["gain_estimate"].values
    n = sent.size
    effect = np.zeros(n)
    for k in range(n):
        pull = interaction_step(ff, float(meas[k]), k == 0)
        observer_step(obs, float(sent[k]), float(meas[k]) - pull, (delay[k] - tau_f) / dt,
                      float(gain[k]), k == 0)
        at = k + round(1.0 + delay[k] / dt)
        if at < n:
            effect[at] = -observer_predict(obs, 1.0 + delay[k] / dt)
    target = ts["table_target"].values
    err = ts["table_achieved_true"].values - target
    low = signal.butter(4, 3.0, fs=1.0 / dt, output="sos")
    rms = float(np.sqrt(np.mean(target**2)))
    out = {}
    for a, b in ((0.0, 31.0), (9.0, 11.0), (11.0, 13.0), (13.0, 15.0)):
        sel = slice(int(a / dt), int(b / dt))

        def pct(x: np.ndarray, sel: slice = sel) -> float:
            return 100.0 * float(np.sqrt(np.mean(signal.sosfiltfilt(low, x)[sel]**2))) / rms

        out[f"{a:g}-{b:g} s"] = {"tracking_error": pct(err), "observer_correction": pct(effect),
                                 "tracking_error_without_it": pct(err - effect)}
    return out


def _replayed_table(cfg, building, sent: np.ndarray, dt: float) -> np.ndarray:
    """The virtual lab's true table acceleration under the commands ``sent``."""
    lab = VirtualLab(specimen_for(cfg, building), table_model(cfg), exact_rocking=False)
    lab.open(LabSetup(dt, building.n, sent.size, table_limits(cfg), building.name))
    out = np.empty(sent.size)
    for k, c in enumerate(sent):
        lab.command(k, float(c))
        lab.measure()
        out[k] = lab.truth.buffer[building.n]
    lab.close()
    return out


def _pull(model, ts, sim) -> dict:
    """The default lab's pull: true (lab replays, S1 yielding less S1 elastic) against the
    feed-forward's shadow now and 1 + h/dt steps ahead under the true target; each error
    and the tracking error with S1 elastic, as % of the target's RMS and through the
    fixed-base bilinear S1 (its top-displacement NRMS)."""
    cfg, dt, s1 = model.config, model.dt, model.building("S1")
    sent, target = ts["table_command"].values, ts["table_target"].values
    true = ts["table_achieved_true"].values
    elastic = _replayed_table(with_overrides(cfg, {"test.virtual_lab.specimen_yield_scale":
                                                   100.0}), s1, sent, dt)
    pull = _replayed_table(cfg, s1, sent, dt) - elastic
    arr = InteractionFeedForward.design(s1, cfg.test.table_model.force_path, dt).new_arrays()
    meas = ts["table_achieved"].values
    ahead = round(1.0 + float(np.median(ts["delay_estimate"].values)) / dt)
    now, predicted = np.zeros(true.size), np.zeros(true.size)
    for k in range(true.size):
        now[k] = interaction_step(arr, float(meas[k]), k == 0)
        if k + ahead < true.size:
            interaction_begin(arr)
            for s in range(1, ahead + 1):
                predicted[k + ahead] = interaction_advance(arr, float(target[k + s]))
    eq = RockingEquivalence.design(s1, cfg.test.rocking_equivalence, dt,
                                   cfg.test.rocking_damping_floor)

    def twice(x: np.ndarray) -> np.ndarray:
        return np.gradient(np.gradient(x, dt), dt)

    du = ts["platform_translation"].values[:, 0] - sim["platform_translation"].values[:, 0]
    dphi = ts["platform_rocking"].values[:, 0] - sim["platform_rocking"].values[:, 0]
    base = target - twice(du) - eq.apply(twice(dphi))  # the simulation's, through K
    d0 = _shadow_top(model, base)
    r0, rms = float(np.sqrt(np.mean(d0**2))), float(np.sqrt(np.mean(target**2)))
    out = {}
    for name, x in (("tracking error", true - target), ("true pull", pull),
                    ("pull less the shadow's now", pull - now),
                    ("pull less the shadow's prediction", pull - predicted),
                    ("tracking error, S1 elastic, same commands", elastic - target)):
        d = _shadow_top(model, base + x)
        out[name] = {"rms_pct_of_target": 100.0 * float(np.sqrt(np.mean(x**2))) / rms,
                     "shadow_top_nrms_pct":
                         100.0 * float(np.sqrt(np.mean((d - d0)**2))) / r0}
    return out


def _attribution(model, exc, sim) -> dict:
    ts = run_test(model, exc)
    dt = model.dt
    target = ts["table_target"].values
    true = ts["table_achieved_true"].values
    du = ts["platform_translation"].values[:, 0] - sim["platform_translation"].values[:, 0]
    sim_base = target - np.gradient(np.gradient(du, dt), dt)
    err = true - target
    rms = float(np.sqrt(np.mean(target**2)))
    d0 = _shadow_top(model, sim_base)
    r0 = float(np.sqrt(np.mean(d0**2)))

    def shadow_nrms(e: np.ndarray) -> float:
        return 100.0 * float(np.sqrt(np.mean((_shadow_top(model, sim_base + e) - d0)**2))) / r0

    sim_top = response(sim, "S1", "top_displacement")
    t = ts["time"].values
    pulse = (t >= 9.0) & (t <= 15.0)
    return {
        "gain_estimate_median_9_15s": float(np.median(ts["gain_estimate"].values[pulse])),
        "tracking_error_by_band_pct": _bands(err, rms, dt),
        "target_less_simulation_base_by_band_pct": _bands(target - sim_base, rms, dt),
        "shadow_final_top_mm": {"shadow": 1e3 * float(d0[-1]),
                                "simulation": 1e3 * float(sim_top[-1])},
        "shadow_top_nrms_from_tracking_error_pct": {
            "whole": shadow_nrms(err),
            **{f"{lo:g}-{hi:g} Hz": shadow_nrms(_band_passed(err, lo, hi, dt))
               for lo, hi in BANDS}},
        "observer_below_3Hz_pct": _observer_replay(model, ts),
        "test": ts,
    }


def _prediction(model, exc, ts) -> dict:
    """The compensator's prediction over its horizon, the physical building's soil input
    extrapolated (order 2 over 24 ms, as the default) against known, offline."""
    dt = model.dt
    ss = soil_state_space(model, "stabilised", dt, "S1", exc)
    loads = soil_loads(model, exc, "stabilised", "S1")
    npl = ts["coupling_shear"].shape[1]
    u = np.column_stack([loads] + [np.column_stack([ts["coupling_shear"].values[:, p],
                                                    ts["coupling_moment"].values[:, p]])
                                   for p in range(npl)])
    kgrp, (n, n_in) = loads.shape[1], u.shape
    kern, arr = ss.kernels, ss.arrays
    x, y = ss.new_state(), np.zeros(ss.n_out)
    kern.output(*arr, x, u[0], y)
    states = [x.copy()]
    for k in range(1, n):
        kern.step(*arr, x, u[k - 1], u[k], y)
        states.append(x.copy())
    horizon = 1 + round(float(np.median(ts["delay_estimate"].values)) / dt)
    fit = polynomial_fit_matrix(2, round(0.024 / dt))
    lags = np.arange(fit.shape[1])

    def ahead(k: int, extrapolate: bool) -> float:
        xs, ua, ub, yy = states[k].copy(), u[k].copy(), np.empty(n_in), np.zeros(ss.n_out)
        for s in range(1, horizon + 1):
            ub[:] = u[min(k + s, n - 1)]
            if extrapolate:
                for c in (0, 1):  # the physical platform's V, Mot (P1 first)
                    co = fit @ u[np.maximum(k - lags, 0), kgrp + c]
                    ub[kgrp + c] = co[0] + co[1] * s + co[2] * s * s
            kern.step(*arr, xs, ua, ub, yy)
            ua[:] = ub
        return yy[2 * npl]

    ks = np.arange(200, n - horizon)
    e = np.array([ahead(k, True) - ahead(k, False) for k in ks])
    rms = float(np.sqrt(np.mean(ts["table_target"].values**2)))
    return {"horizon_steps": horizon, "translation_error_by_band_pct": _bands(e, rms, dt)}


def run(criterion: str, record: str, pga: float, extra: dict) -> dict:
    base = with_overrides(paper_config(), {**extra, "reduction.criterion": criterion,
                                           "ground_motion.record": record,
                                           "ground_motion.pga_g": pga})
    model = build(base)
    exc = excitation_for(model)
    sim = simulate(model, exc)
    rows, default = {}, None
    for name, over in VARIANTS.items():
        ts = run_test(build(with_overrides(base, over)), exc)
        default = ts if name == "default" else default
        rows[name] = _s1(ts, sim)
        r = rows[name]
        print(f"{criterion:13s} {name:30s} S1 NRMS d/a/V {r['top_displacement_nrms_pct']:5.2f}/"
              f"{r['top_acceleration_nrms_pct']:5.2f}/{r['base_shear_nrms_pct']:5.2f} %, "
              f"|peak| ≤ {r['peak_error_pct']:4.2f} %, final top "
              f"{r['final_top_displacement_mm']:6.3f} mm, J2_achieved "
              f"{r['J2_achieved_pct']:4.2f} %", flush=True)
    pull = _pull(model, default, sim)
    for name, v in pull.items():
        print(f"{criterion:13s} default lab, {name}: {v['rms_pct_of_target']:.2f} % of the "
              f"target's RMS; through the bilinear S1 {v['shadow_top_nrms_pct']:.2f} %")
    exact = build(with_overrides(base, EXACT))
    att = _attribution(exact, exc, sim)
    pred = _prediction(exact, exc, att.pop("test"))
    print(f"{criterion:13s} tracking error by band (% of the target's RMS): "
          f"{_fmt(att['tracking_error_by_band_pct'])}")
    print(f"{criterion:13s} target − simulation's base by band: "
          f"{_fmt(att['target_less_simulation_base_by_band_pct'])}")
    print(f"{criterion:13s} fixed-base bilinear S1, top-displacement NRMS from the tracking "
          f"error: {_fmt(att['shadow_top_nrms_from_tracking_error_pct'])} (final top "
          f"{att['shadow_final_top_mm']['shadow']:.3f} mm, simulation "
          f"{att['shadow_final_top_mm']['simulation']:.3f} mm); outer loop's gain estimate "
          f"(median 9-15 s) {att['gain_estimate_median_9_15s']:.4f}")
    for span, v in att["observer_below_3Hz_pct"].items():
        print(f"{criterion:13s} below 3 Hz, {span}: tracking error {v['tracking_error']:.2f} %, "
              f"observer's correction {v['observer_correction']:.2f} %, without it "
              f"{v['tracking_error_without_it']:.2f} %")
    print(f"{criterion:13s} prediction error from extrapolating S1's residual by band: "
          f"{_fmt(pred['translation_error_by_band_pct'])}", flush=True)
    cfg = with_overrides(base, {"ground_motion.pga_g": 1.001 * pga})
    perturbed = build(cfg)
    d1 = response(simulate(perturbed, excitation_for(perturbed)), "S1", "top_displacement")
    d0 = response(sim, "S1", "top_displacement")
    cond = 100.0 * float(np.sqrt(np.mean((d1 - d0)**2) / np.mean(d0**2)))
    print(f"{criterion:13s} simulation, PGA × 1.001: S1 top-displacement NRMS {cond:.2f} %",
          flush=True)
    return {"variants": rows, "pull_default_lab": pull, "attribution": att, "prediction": pred,
            "simulation_pga_0.1pct_top_nrms_pct": cond}


def _fmt(d: dict) -> str:
    return ", ".join(f"{k} {v:.2f}" for k, v in d.items())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--record", default="tianjin")
    parser.add_argument("--pga", type=float, default=0.3)
    parser.add_argument("--criteria", nargs="+", default=["platform", "participation"])
    add_json_option(parser, "yielding_trace")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE", help="configuration override (repeatable)")
    args = parser.parse_args()
    extra = _parse_set(args.overrides)
    report = {"benchmark": "trace of S1's error in a yielding case (design §13.5.4)",
              "record": args.record, "pga_g": args.pga,
              "overrides": extra,
              "criteria": {c: run(c, args.record, args.pga, extra) for c in args.criteria},
              "machine": machine()}
    write_json(report, args.json)


if __name__ == "__main__":
    main()
