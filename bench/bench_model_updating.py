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
tracking benchmark's ±30 % grid) on Tianjin 0.3 g with updating on: stable, and S2's error.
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
from _common import add_json_option, machine, write_json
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
    """The storeys whose spring the virtual lab took past its yield force."""
    shear = np.abs(ds["S1_shear"].values).max(axis=0)
    return [i for i in range(s1.n) if shear[i] >= 0.999 * s1.fy[i]]


def _filter_cost(ds, cfg) -> float:
    """CPU µs per step of the filter's compiled step alone, on the test's measurements."""
    from rtdst.substructures.building import build_building

    s1 = build_building(cfg.buildings[0])
    y = np.ascontiguousarray(ds["S1_measured_acceleration"].values)
    table = np.ascontiguousarray(ds["table_achieved"].values)
    a = make_ukf(s1.masses, s1.damping_matrix, s1.k1, s1.fy, s1.alpha,
                 1.0 / cfg.analysis.rate_hz, cfg.model_updating, _sensor_noise(cfg))
    ukf_step(a, y[0], float(table[0]), True)
    start = time.process_time()
    for k in range(1, table.size):
        ukf_step(a, y[k], float(table[k]), False)
    return 1e6 * (time.process_time() - start) / max(1, table.size - 1)


def run_case(name: str, settings: dict, duration: float) -> dict[str, object]:
    record, pga = CASES[name]
    overrides = {**FACTORS, **settings, "ground_motion.record": record,
                 "ground_motion.pga_g": pga}
    if duration > 0:
        overrides["ground_motion.duration"] = duration
    cfg = with_overrides(paper_config(), overrides)
    model = build(cfg)
    truth = simulate_truth(model)
    nominal = run_test(model)
    cfg_on = with_overrides(cfg, {"model_updating.enabled": True})
    model_on = build(cfg_on)
    start = time.process_time()
    updated = run_test(model_on)
    loop_s = time.process_time() - start
    s_on, s_off = _s2_scores(updated, truth), _s2_scores(nominal, truth)
    out = {"s2_nrms_truth_updated": s_on["worst"], "s2_nrms_truth_nominal": s_off["worst"],
           "s2_updated": s_on, "s2_nominal": s_off,
           "parameters": _parameter_errors(updated, cfg),
           "filter_step_us": _filter_cost(updated, cfg_on),
           "loop_step_us_with_updating": 1e6 * loop_s / updated["time"].size,
           "completed": bool(updated.attrs.get("completed", True)),
           "model_updating": updated.attrs.get("model_updating", "")}
    print(f"{name}: S2 vs truth {s_on['worst']:.2f} % updated, {s_off['worst']:.2f} % "
          f"nominal; S1 parameters worst {out['parameters']['worst_scored_pct']:.2f} % "
          f"({', '.join(out['parameters']['scored'])}); filter {out['filter_step_us']:.1f} "
          "µs/step")
    return out


def run_grid(settings: dict, duration: float) -> list[dict[str, object]]:
    """Corners of the ±30 % grid of the table's dynamics, Tianjin 0.3 g, updating on."""
    base = paper_config().test.virtual_lab
    rows = []
    for fs, zs, dl in itertools.product((0.7, 1.3), repeat=3):
        table = {"test.virtual_lab.servo_frequency": base.servo_frequency * fs,
                 "test.virtual_lab.servo_damping": base.servo_damping * zs,
                 "test.virtual_lab.delay": base.delay * dl}
        try:
            case = run_case("tianjin-0.3", {**settings, **table}, duration)
            rows.append({"factors": [fs, zs, dl], "stable": case["completed"],
                         "s2_nrms_truth_updated": case["s2_nrms_truth_updated"],
                         "s2_nrms_truth_nominal": case["s2_nrms_truth_nominal"]})
        except (FloatingPointError, RuntimeError, ValueError) as exc:
            rows.append({"factors": [fs, zs, dl], "stable": False, "error": str(exc)})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_json_option(parser, "model_updating")
    parser.add_argument("--duration", type=float, default=0.0,
                        help="first this many s of each record (0 = the whole record)")
    parser.add_argument("--cases", nargs="*", default=list(CASES), choices=list(CASES))
    parser.add_argument("--grid", action="store_true", help="also the table-dynamics grid")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args()
    settings = {k: tomllib.loads(f"v = {v}")["v"]
                for k, v in (item.split("=", 1) for item in args.set)}
    report: dict[str, object] = {"machine": machine(), "factors": FACTORS,
                                 "settings": settings, "duration_s": args.duration,
                                 "cases": {c: run_case(c, settings, args.duration)
                                           for c in args.cases}}
    if args.grid:
        report["grid"] = run_grid(settings, args.duration)
    report["load_average_after"] = machine()["load_average"]
    write_json(report, args.json)


if __name__ == "__main__":
    main()
