"""How well a test tracks (design §12): the paper's seven cases at their default settings, and
the robustness of the default compensation to a table that is not the one identified.

    .venv/bin/python bench/bench_tracking.py [--json PATH | --no-json]
                                             [--grid-duration 12] [--baseline]
                                             [--rocking base_shear]
                                             [--grid-record elcentro --grid-pga 0.07]
                                             [--grid-all]
                                             [--set reduction.criterion=platform ...]
                                             [--cases tianjin-0.3 ...] [--no-grid]

1. **Cases** — each of the paper's seven load cases (paper §4.1) on the built-in system with
   its defaults (virtual lab, default compensation), real-time pacing off: S1's NRMS error,
   peak error and lag against the monolithic simulation (top displacement, top acceleration,
   base shear; :func:`rtdst.results.compare`) and the table's tracking — J1–J3 of the RTHS
   benchmark against the target ``ü_g1 + ü_c1 + K[φ̈_c1]`` (:mod:`rtdst.results.criteria`),
   J2 against the loop's one-step-late ``table_desired`` as the issue measured it, and
   ``J2_achieved``: the NRMS of the table's *true* acceleration (the virtual lab's, without
   its sensors' noise) against the target — the tracking alone (design §12.7).
   ``--baseline`` repeats the cases with the polynomial method (the previous default);
   ``--rocking NAME`` repeats them with another rocking equivalence (``base_shear``: the
   paper's κ, design §2.7).
2. **Robustness** — El Centro 0.07 g (``--grid-record``, ``--grid-pga``), first
   ``--grid-duration`` s: the virtual lab's servo frequency, servo damping and pure delay
   each at 0.7, 1 and 1.3 times the values the default table model was identified on (the
   whole 3 × 3 × 3 grid), compensation unchanged. ``--grid-all``: the grid on every one of
   the seven cases instead (``--grid-duration`` s of each; 0 = the whole record).

``--set key=value`` (repeatable, dotted keys, TOML values) changes the configuration of every
case and of the grid, as on ``rtdst paper``. ``--cases`` runs only the named cases
(``record-pga``, e.g. ``tianjin-0.3``), ``--no-grid`` skips the grid (to iterate quickly).

Targets (design §12.5): S1 NRMS ≤ 3 %, |peak error| ≤ 1 %, |lag| ≤ 0.5 ms; table |J1| ≤ 0.5 ms,
J2 ≤ 5 % (measured) and J2_achieved ≤ 5 % (true); on the grid S1 NRMS ≤ 6 % and no
instability. The JSON says which are met.
Deterministic (seeded noise); the machine may be shared, so only the wall times vary.
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
import tomllib
from pathlib import Path
from types import SimpleNamespace

import numpy as np
from scipy import signal

sys.path.insert(0, str(Path(__file__).parent))
from _common import add_json_option, machine, write_json
from rtdst.campaign.paper import PAPER_PROGRAMME
from rtdst.config import paper_config, with_overrides
from rtdst.lab.factory import table_limits
from rtdst.realtime.compensation.model import table_displacement
from rtdst.results import compare
from rtdst.results.criteria import criteria, tracking_criteria
from rtdst.workflow import build, excitation_for, run_test, simulate

TARGETS = {"s1_nrms_pct": 3.0, "s1_peak_error_pct": 1.0, "s1_lag_ms": 0.5,
           "table_delay_ms": 0.5, "table_nrms_pct": 5.0, "table_nrms_achieved_pct": 5.0,
           "grid_s1_nrms_pct": 6.0}


def _scores(ts, sim, cfg) -> dict:
    """S1's errors per response, the table's J1–J3, J2 against ``table_desired``, the
    sensors' own share of J2: ``100 √(σ² + q²/12) / rms(target)`` (noise σ, quantum q), the
    tracking's share ``√(J2² − floor²)`` (the noise is independent of the motion) and J2 of
    both signals low-passed to the table's band (4th-order Butterworth, zero phase)."""
    s1 = compare(ts, sim)["S1"]
    v = cfg.test.virtual_lab
    target_rms = float(np.sqrt(np.mean(ts["table_target"].values ** 2)))
    floor = 100.0 * float(np.sqrt(v.noise_rms**2 + v.lsb**2 / 12.0)) / target_rms
    crit = criteria(ts, sim)
    dt = float(ts["time"][1] - ts["time"][0])
    loop = tracking_criteria(ts["table_desired"].values, ts["table_achieved"].values, dt)
    target, achieved = ts["table_target"].values, ts["table_achieved"].values
    if len(v.band) == 2:
        sos = signal.butter(4, v.band[1], output="sos", fs=1.0 / dt)
        target, achieved = signal.sosfiltfilt(sos, target), signal.sosfiltfilt(sos, achieved)
    in_band = tracking_criteria(target, achieved, dt)
    cmd = ts["table_command"].values
    vel = np.concatenate([[0.0], np.cumsum(0.5 * dt * (cmd[1:] + cmd[:-1]))])
    stroke = float(np.abs(np.cumsum(0.5 * dt * (vel[1:] + vel[:-1]))).max())
    limits = table_limits(cfg)
    band = SimpleNamespace(highpass=[(limits.high_pass, 1 / np.sqrt(2))]
                           if limits.high_pass > 0 else [])
    return {
        "command_double_integral_m": stroke,
        "table_displacement_reference_m": float(np.abs(table_displacement(band, dt, cmd)).max()),
        "s1": {key: {"nrms_pct": m["nrms_pct"], "peak_error_pct": m["error_pct"],
                     "lag_ms": float(m["delay_ms"])} for key, m in s1.items()},
        "table": {"J1_ms": crit["J1"], "J2_pct": crit["J2"], "J3_pct": crit["J3"],
                  "J2_vs_table_desired_pct": loop["J2"], "J2_sensor_floor_pct": floor,
                  "J2_tracking_share_pct": float(np.sqrt(max(crit["J2"]**2 - floor**2, 0.0))),
                  "J2_in_band_pct": in_band["J2"], "J2_achieved_pct": crit["J2_achieved"]},
        "criteria": {k: v for k, v in crit.items() if k.startswith("J")},
        "completed": not bool(crit["partial"]),
        "stopped_because": crit["stopped_because"],
    }


def _worst(scores: dict) -> dict:
    s1 = scores["s1"].values()
    return {"s1_nrms_pct": max(m["nrms_pct"] for m in s1),
            "s1_peak_error_pct": max(abs(m["peak_error_pct"]) for m in s1),
            "s1_lag_ms": max(abs(m["lag_ms"]) for m in s1),
            "table_delay_ms": abs(scores["table"]["J1_ms"]),
            "table_nrms_pct": scores["table"]["J2_pct"],
            "table_nrms_achieved_pct": scores["table"]["J2_achieved_pct"]}


def _parse_set(items: list[str]) -> dict:
    """``key=value`` pairs to overrides, each value read as TOML (a bare word as a string)."""
    over = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise SystemExit(f"--set {item!r}: expected key=value")
        try:
            over[key.strip()] = tomllib.loads(f"v = {value}")["v"]
        except tomllib.TOMLDecodeError:
            over[key.strip()] = value
    return over


def run_cases(method: str | None, rocking: str | None = None,
              extra: dict | None = None, only: list[str] | None = None) -> list[dict]:
    rows = []
    for record, pga in PAPER_PROGRAMME:
        if only and f"{record}-{pga:g}" not in only:
            continue
        over = {**(extra or {}), "ground_motion.record": record, "ground_motion.pga_g": pga}
        if method is not None:
            over["test.compensation.method"] = method
        if rocking is not None:
            over["test.rocking_equivalence"] = rocking
        cfg = with_overrides(paper_config(), over)
        model = build(cfg)
        exc = excitation_for(model)
        sim = simulate(model, exc)
        t0 = time.perf_counter()
        ts = run_test(model, exc)
        wall = time.perf_counter() - t0
        scores = _scores(ts, sim, cfg)
        worst = _worst(scores)
        met = {k: bool(worst[k] <= TARGETS[k]) for k in worst}
        rows.append({"case": f"{record}-{pga:g}g", "method": cfg.test.compensation.method,
                     "rocking_equivalence": cfg.test.rocking_equivalence, **scores,
                     "worst": worst, "met": met, "test_wall_s": wall})
        print(f"{record:10s} {pga:4.2f} g [{cfg.test.compensation.method}]: S1 NRMS ≤ "
              f"{worst['s1_nrms_pct']:5.2f} %, |peak err| ≤ {worst['s1_peak_error_pct']:4.2f} %,"
              f" |lag| ≤ {worst['s1_lag_ms']:5.2f} ms; table J1 {scores['table']['J1_ms']:+.2f}"
              f" ms, J2 {scores['table']['J2_pct']:5.2f} % (sensors alone "
              f"{scores['table']['J2_sensor_floor_pct']:4.2f} %, tracking's share "
              f"{scores['table']['J2_tracking_share_pct']:4.2f} %, in band "
              f"{scores['table']['J2_in_band_pct']:4.2f} %), J2_achieved "
              f"{scores['table']['J2_achieved_pct']:4.2f} %  [{wall:.1f} s]",
              flush=True)
    return rows


def run_grid(duration: float, record: str = "elcentro", pga: float = 0.07,
             extra: dict | None = None) -> list[dict]:
    span = {"ground_motion.duration": duration} if duration > 0 else {}
    base = with_overrides(paper_config(), {**(extra or {}), "ground_motion.record": record,
                                           "ground_motion.pga_g": pga, **span})
    model = build(base)
    exc = excitation_for(model)
    sim = simulate(model, exc)
    v = base.test.virtual_lab
    rows = []
    for fs, zs, ds in itertools.product((0.7, 1.0, 1.3), repeat=3):
        cfg = with_overrides(base, {
            "test.virtual_lab.servo_frequency": v.servo_frequency * fs,
            "test.virtual_lab.servo_damping": v.servo_damping * zs,
            "test.virtual_lab.delay": v.delay * ds})
        try:
            ts = run_test(build(cfg), exc)
            scores = _scores(ts, sim, cfg)
            nrms = max(m["nrms_pct"] for m in scores["s1"].values())
            stable = scores["completed"] and bool(np.isfinite(nrms)) and nrms < 100.0
            error = None
        except (RuntimeError, ValueError, FloatingPointError) as exc_:
            scores, nrms, stable, error = None, float("nan"), False, str(exc_)
        rows.append({"servo_frequency_factor": fs, "servo_damping_factor": zs,
                     "delay_factor": ds, "s1_nrms_pct": nrms, "stable": stable,
                     "met": bool(stable and nrms <= TARGETS["grid_s1_nrms_pct"]),
                     "table": None if scores is None else scores["table"], "error": error})
        print(f"  servo f ×{fs:.1f}, ζ ×{zs:.1f}, delay ×{ds:.1f}: S1 NRMS ≤ {nrms:6.2f} %"
              f"{'' if stable else '  UNSTABLE/STOPPED'}", flush=True)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_json_option(parser, "tracking")
    parser.add_argument("--grid-duration", type=float, default=12.0,
                        help="s of the record for the robustness grid")
    parser.add_argument("--grid-record", default="elcentro",
                        help="record of the robustness grid (a paper record)")
    parser.add_argument("--grid-pga", type=float, default=0.07,
                        help="its peak ground acceleration, g")
    parser.add_argument("--grid-all", action="store_true",
                        help="run the grid on all seven paper cases")
    parser.add_argument("--baseline", action="store_true",
                        help="also run the cases with the polynomial method")
    parser.add_argument("--rocking", default=None,
                        help="also run the cases with this rocking equivalence (base_shear: "
                             "the paper's)")
    parser.add_argument("--cases", nargs="+", default=None, metavar="RECORD-PGA",
                        help="only these cases, e.g. tianjin-0.3 elcentro-0.07")
    parser.add_argument("--no-grid", action="store_true", help="skip the robustness grid")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE",
                        help="configuration override for every run (repeatable), e.g. "
                             "reduction.criterion=platform")
    args = parser.parse_args()
    extra = _parse_set(args.overrides)
    t0 = time.perf_counter()
    print("the seven paper cases, default settings:")
    cases = run_cases(None, extra=extra, only=args.cases)
    baseline = None
    if args.baseline:
        print("the same with the polynomial method (previous default):")
        baseline = run_cases("polynomial", extra=extra, only=args.cases)
    other = None
    if args.rocking:
        print(f"the same with rocking_equivalence = {args.rocking!r}:")
        other = run_cases(None, args.rocking, extra, args.cases)
    grid_cases = PAPER_PROGRAMME if args.grid_all else [(args.grid_record, args.grid_pga)]
    if args.no_grid:
        grid_cases = []
    grids = []
    for record, pga in grid_cases:
        print(f"robustness grid ({record} {pga:g} g, "
              f"{args.grid_duration:g} s{' = whole record' if args.grid_duration <= 0 else ''}):")
        points = run_grid(args.grid_duration, record, pga, extra)
        grids.append({"record": record, "pga_g": pga, "duration_s": args.grid_duration,
                      "all_stable": all(r["stable"] for r in points),
                      "worst_s1_nrms_pct": max(r["s1_nrms_pct"] for r in points),
                      "points_meeting_target": sum(r["met"] for r in points),
                      "points": points})
        print(f"  {record} {pga:g} g: all stable {grids[-1]['all_stable']}, worst S1 NRMS "
              f"{grids[-1]['worst_s1_nrms_pct']:.2f} %, "
              f"{grids[-1]['points_meeting_target']}/27 within "
              f"{TARGETS['grid_s1_nrms_pct']:g} %", flush=True)
    grid = [r for g in grids for r in g["points"]]
    summary = {
        "cases_meeting_every_target": [c["case"] for c in cases if all(c["met"].values())],
        "targets_met_by_case": {c["case"]: c["met"] for c in cases},
        "grid_all_stable": all(r["stable"] for r in grid),
        "grid_worst_s1_nrms_pct": max((r["s1_nrms_pct"] for r in grid), default=float("nan")),
        "grid_points_meeting_target": sum(r["met"] for r in grid),
        "grid_points": len(grid),
    }
    print(f"cases meeting every target: {summary['cases_meeting_every_target'] or 'none'}; "
          f"grid: all stable {summary['grid_all_stable']}, worst S1 NRMS "
          f"{summary['grid_worst_s1_nrms_pct']:.2f} %, "
          f"{summary['grid_points_meeting_target']}/{len(grid)} within "
          f"{TARGETS['grid_s1_nrms_pct']:g} %")
    report = {
        "benchmark": "tracking of the paper's seven cases (default settings, real time off) "
                     "and robustness grid of the default compensation",
        "targets": TARGETS, "summary": summary, "cases": cases, "baseline": baseline,
        "overrides": extra, "other_rocking": other,
        "grid": grids[0] if len(grids) == 1 else None,
        "grids": grids if len(grids) > 1 else None,
        "wall_s": time.perf_counter() - t0, "machine": machine(),
    }
    write_json(report, args.json)


if __name__ == "__main__":
    main()
