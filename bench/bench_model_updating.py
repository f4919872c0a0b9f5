"""On-line model updating (design §14): S2 scored against the truth with and without it.

    .venv/bin/python bench/bench_model_updating.py [--json PATH | --no-json]
                                                   [--duration 0] [--cases tianjin-0.3 ...]
                                                   [--grid] [--set key=value ...]

The virtual specimen S1 is at stiffness ×1.15, yield force ×0.80, post-yield ratio ×2 (every
storey, ``[test.virtual_lab] specimen_*``), the paper's system otherwise at its defaults
(virtual lab, default compensation), real-time pacing off. Per case (Tianjin 0.3 g, El
Centro 0.2 g: the cases that yield) three runs: the monolithic simulation with both buildings
at the specimen's parameters (the truth, :func:`rtdst.workflow.simulate_truth`), the test
without updating and the test with it (``[model_updating] enabled``). JSON per case under
``"cases"``: ``s2_nrms_truth_updated`` and ``s2_nrms_truth_nominal`` (%, the worse of S2's
top displacement and base shear NRMS against the truth), both responses, S1's parameter
errors at the end (%; the yield force of the storeys that yielded only: the others are
only bounded from below), the filter's per-step cost (µs, its own compiled step timed
alone on the test's measurements) and the loop's. ``--grid``: the table's servo frequency,
servo damping and pure delay at 0.7 and 1.3 times their values (the corners of the
tracking benchmark's ±30 % grid) on Tianjin 0.3 g (first ``--grid-duration`` s) with
updating on: stable, and S2's error. Each case also runs the test with every S2 storey
following S1's storey 1 (``twin = {S2 = [1, 1, 1, 1]}``: the same steel, and storey 1 the
one that yields), and says when S1 and (in the truth) S2 first yield: S2 cannot follow a
yield force S1 has not shown yet. ``--realtime SECONDS``: El Centro 0.2 g's first seconds in
real time with and without updating, each beside a busy loop of the same length (a shared
machine's stalls are not the loop's).
Targets (issue): S2 NRMS ≤ 3 % with updating; estimates within 5 %; ≤ 50 µs per step.
The machine may be shared: the costs are CPU time of this process, quoted with its load.
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _common import add_json_option, busy_loop_gaps, machine, write_json
from rtdst.config import paper_config, with_overrides
from rtdst.realtime.updating import make_ukf, ukf_step
from rtdst.results.compare import compare_histories
from rtdst.results.dataset import response
from rtdst.workflow import _sensor_noise, build, run_test, simulate_truth

FACTORS = {"test.virtual_lab.specimen_stiffness_scale": 1.15,
           "test.virtual_lab.specimen_yield_scale": 0.80,
           "test.virtual_lab.specimen_hardening_scale": 2.0}
CASES = {"tianjin-0.3": ("tianjin", 0.3), "elcentro-0.2": ("elcentro", 0.2)}


def _s2_scores(test, truth) -> dict[str, float]:
    dt = float(test["time"].values[1] - test["time"].values[0])
    out = {key: compare_histories(response(test, "S2", key), response(truth, "S2", key),
                                  dt)["nrms_pct"]
           for key in ("top_displacement", "base_shear")}
    out["worst"] = max(out.values())
    return out


def _parameter_errors(ds, cfg) -> dict[str, object]:
    """S1's estimates at the end against the specimen's parameters (%)."""
    from rtdst.lab.factory import true_config
    from rtdst.substructures.building import build_building

    s1 = build_building(true_config(cfg).buildings[0])
    names = [str(n) for n in ds["updated_parameter"].values]
    est = ds["S1_estimate"].values[-1]
    truth = {**{f"k1_{i + 1}": s1.k1[i] for i in range(s1.n)},
             **{f"fy_{i + 1}": s1.fy[i] for i in range(s1.n)}, "alpha": s1.alpha}
    errors = {n: 100.0 * (float(v) / truth[n] - 1.0) for n, v in zip(names, est, strict=True)}
    yielded = _yielded_storeys(ds, s1)
    scored = {n: e for n, e in errors.items()
              if not n.startswith("fy_") or int(n[3:]) - 1 in yielded}
    return {"errors_pct": errors, "yielded_storeys": [i + 1 for i in yielded],
            "worst_scored_pct": max(abs(e) for e in scored.values()),
            "scored": sorted(scored)}


def _yielded_storeys(ds, s1) -> list[int]:
    """The storeys the virtual lab took through a plastic excursion of at least half the
    yield drift (peak shear ≥ F_y (1 + α/2)); one that only touches its yield force bounds
    it from below."""
    shear = np.abs(ds["S1_shear"].values).max(axis=0)
    return [i for i in range(s1.n) if shear[i] >= s1.fy[i] * (1.0 + 0.5 * s1.alpha)]


def _filter_cost(ds, cfg) -> dict[str, float]:
    """CPU µs per step of the filter's compiled step alone, on the test's measurements: the
    mean over the record, and the least of its 1 s chunks (the least disturbed by a shared
    machine)."""
    from rtdst.substructures.building import build_building

    s1 = build_building(cfg.buildings[0])
    y = np.ascontiguousarray(ds["S1_measured_acceleration"].values)
    table = np.ascontiguousarray(ds["table_achieved"].values)
    a = make_ukf(s1.masses, s1.damping_matrix, s1.k1, s1.fy, s1.alpha,
                 1.0 / cfg.analysis.rate_hz, cfg.model_updating, _sensor_noise(cfg))
    ukf_step(a, y[0], float(table[0]), True)
    chunk = int(cfg.analysis.rate_hz)
    chunks = []
    for start in range(1, table.size - chunk, chunk):
        t0 = time.process_time()
        for k in range(start, start + chunk):
            ukf_step(a, y[k], float(table[k]), False)
        chunks.append(1e6 * (time.process_time() - t0) / chunk)
    return {"mean": float(np.mean(chunks)), "least_1s": float(np.min(chunks))}


def _config(name: str, settings: dict, duration: float):
    record, pga = CASES[name]
    overrides = {**FACTORS, **settings, "ground_motion.record": record,
                 "ground_motion.pga_g": pga}
    if duration > 0:
        overrides["ground_motion.duration"] = duration
    return with_overrides(paper_config(), overrides)


def _updated(cfg, truth, twin: list[int] | None = None) -> tuple[object, dict, float]:
    """The test with updating on (``twin``: every S2 storey following that S1 storey list),
    its S2 scores against ``truth`` and its loop's CPU µs per step."""
    on = {"model_updating.enabled": True}
    if twin is not None:
        on["model_updating.twin"] = {"S2": twin}
    cfg_on = with_overrides(cfg, on)
    start = time.process_time()
    ds = run_test(build(cfg_on))
    loop_us = 1e6 * (time.process_time() - start) / ds["time"].size
    return ds, _s2_scores(ds, truth), loop_us


def run_case(name: str, settings: dict, duration: float) -> dict[str, object]:
    cfg = _config(name, settings, duration)
    model = build(cfg)
    truth = simulate_truth(model)
    nominal = run_test(model)
    s_off = _s2_scores(nominal, truth)
    updated, s_on, loop_us = _updated(cfg, truth)
    _, s_uni, _ = _updated(cfg, truth, [1] * len(cfg.buildings[1].floor_masses))
    out = {"s2_nrms_truth_updated": s_on["worst"], "s2_nrms_truth_nominal": s_off["worst"],
           "s2_nrms_truth_updated_uniform_twin": s_uni["worst"],
           "s2_updated": s_on, "s2_nominal": s_off, "s2_updated_uniform_twin": s_uni,
           "parameters": _parameter_errors(updated, cfg),
           "s1_first_yield_s": _first_yield(updated, "S1", truth_cfg(cfg)),
           "s2_first_yield_truth_s": _first_yield(truth, "S2", truth_cfg(cfg)),
           "filter_step_us": _filter_cost(updated, cfg),
           "loop_step_us_with_updating": loop_us,
           "completed": bool(updated.attrs.get("completed", True)),
           "model_updating": updated.attrs.get("model_updating", "")}
    print(f"{name}: S2 vs truth {s_on['worst']:.2f} % updated ({s_uni['worst']:.2f} % with "
          f"every S2 storey following S1's first), {s_off['worst']:.2f} % nominal; S1 "
          f"parameters worst {out['parameters']['worst_scored_pct']:.2f} % "
          f"({', '.join(out['parameters']['scored'])}); filter {out['filter_step_us']['mean']:.1f} "
          f"µs/step (least 1 s: {out['filter_step_us']['least_1s']:.1f})")
    return out


def truth_cfg(cfg):
    from rtdst.lab.factory import true_config

    return true_config(cfg)


def _first_yield(ds, building: str, cfg) -> float | None:
    """When any storey of ``building`` first reaches its (true) yield force, s."""
    from rtdst.substructures.building import build_building

    b = build_building(next(x for x in cfg.buildings if x.name == building))
    hit = np.abs(ds[f"{building}_shear"].values) >= 0.999 * b.fy
    steps = np.flatnonzero(hit.any(axis=1))
    return float(ds["time"].values[steps[0]]) if steps.size else None


def run_grid(settings: dict, duration: float) -> list[dict[str, object]]:
    """Corners of the ±30 % grid of the table's dynamics, Tianjin 0.3 g, updating on."""
    base = paper_config().test.virtual_lab
    cfg = _config("tianjin-0.3", settings, duration)
    truth = simulate_truth(build(cfg))
    rows = []
    for fs, zs, dl in itertools.product((0.7, 1.3), repeat=3):
        table = {"test.virtual_lab.servo_frequency": base.servo_frequency * fs,
                 "test.virtual_lab.servo_damping": base.servo_damping * zs,
                 "test.virtual_lab.delay": base.delay * dl}
        try:
            ds, scores, _ = _updated(with_overrides(cfg, table), truth)
            rows.append({"factors": [fs, zs, dl],
                         "stable": bool(ds.attrs.get("completed", True)),
                         "model_updating": ds.attrs.get("model_updating", ""),
                         "s2_nrms_truth_updated": scores["worst"]})
        except (FloatingPointError, RuntimeError, ValueError) as exc:
            rows.append({"factors": [fs, zs, dl], "stable": False, "error": str(exc)})
        print("grid", rows[-1])
    return rows


def run_realtime(settings: dict, seconds: float) -> dict[str, object]:
    """El Centro 0.2 g's first ``seconds`` in real time (overruns counted, not stopped at),
    with updating and without, each beside a busy loop of the same length just after."""
    import json

    out: dict[str, object] = {}
    for label, on in (("updated", True), ("nominal", False)):
        cfg = with_overrides(_config("elcentro-0.2", settings, seconds),
                             {"model_updating.enabled": on, "test.max_overruns": 10**9})
        ds = run_test(build(cfg), realtime=True)
        timing = json.loads(ds.attrs["timing"])
        out[label] = {"completed": bool(ds.attrs.get("completed", True)),
                      "steps": int(ds["time"].size), "overruns": timing["overruns"],
                      "compute_us": timing["compute_us"],
                      "busy_loop": busy_loop_gaps(seconds)}
        print(f"real time, {label}: {timing['overruns']} overruns of {ds['time'].size} "
              f"steps, compute median {timing['compute_us']['median']:.1f} µs; busy loop "
              f"{out[label]['busy_loop']['gaps_over_1ms']} stalls > 1 ms")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_json_option(parser, "model_updating")
    parser.add_argument("--duration", type=float, default=0.0,
                        help="first this many s of each record (0 = the whole record)")
    parser.add_argument("--cases", nargs="*", default=list(CASES), choices=list(CASES))
    parser.add_argument("--grid", action="store_true", help="also the table-dynamics grid")
    parser.add_argument("--grid-duration", type=float, default=12.0,
                        help="first this many s of Tianjin 0.3 g on the grid")
    parser.add_argument("--realtime", type=float, default=0.0, metavar="SECONDS",
                        help="also this many s in real time, with and without updating")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args()
    settings = {k: tomllib.loads(f"v = {v}")["v"]
                for k, v in (item.split("=", 1) for item in args.set)}
    report: dict[str, object] = {"machine": machine(), "factors": FACTORS,
                                 "settings": settings, "duration_s": args.duration,
                                 "cases": {c: run_case(c, settings, args.duration)
                                           for c in args.cases}}
    if args.grid:
        report["grid"] = run_grid(settings, args.grid_duration)
    if args.realtime > 0:
        report["realtime"] = run_realtime(settings, args.realtime)
    report["load_average_after"] = machine()["load_average"]
    write_json(report, args.json)


if __name__ == "__main__":
    main()
