"""Benchmark the real-time test loop: per-step compute, real-time runs, capacity.

    .venv/bin/python bench/bench_test_loop.py [--json PATH | --no-json] [--key NAME]
        [--duration 31.2] [--rates 1024 2048 4096] [--modes 60 200 500 1000 2000]
        [--rt-priority 50] [--compensation polynomial] [--set key=value ...] [--busy 10]

1. Per-step compute of everything in the loop — virtual lab (servo, delay, CSI, noise),
   rocking correction, S2's Newmark–Newton step, coupling forces, the soil's FOH step,
   compensation and delay estimation — run as fast as it goes (real time off), for the
   paper's 3-D system and for modal soils padded to ``--modes`` (the paper's retained modes
   plus higher ones with small coupling: the cost depends on the sizes only).
2. The full El Centro test in real time at each of ``--rates`` (overruns, timing).
3. Capacity: the largest mode count whose step stays under half a 1024 Hz period at p99.9.

``--busy S``: a bare busy loop of ``S`` s before the runs (:func:`_common.busy_loop_gaps`),
the machine's own stalls of the same minutes. ``--key NAME``: the figures go under ``NAME``
in the JSON file, its other keys kept (e.g. runs before and after a change of the loop).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _common import add_json_option, busy_loop_gaps, machine, write_json
from bench_tracking import _parse_set
from rtdst.config import paper_config, with_overrides
from rtdst.workflow import build, excitation_for, run_test


def padded_model(model, m: int, seed: int = 0):
    """The model with its soil padded to ``m`` modes (higher, lightly coupled ones)."""
    soil = model.soil
    m0 = soil.size
    if m <= m0:
        return model
    rng = np.random.default_rng(seed)
    omega0 = np.sqrt(np.diag(soil.stiffness))
    extra = np.geomspace(omega0.max() * 1.05, omega0.max() * 20, m - m0)
    omega = np.concatenate([omega0, extra])
    damping = np.zeros((m, m))
    damping[:m0, :m0] = soil.damping
    zeta = 0.05
    damping[m0:, m0:] = np.diag(2 * zeta * extra)
    scale = np.abs(np.concatenate(list(soil.readout.values()), axis=0)).max()
    readout = {p: np.hstack([t, 0.01 * scale * rng.standard_normal((2, m - m0))])
               for p, t in soil.readout.items()}
    load = np.vstack([soil.load, 0.01 * np.abs(soil.load).max()
                      * rng.standard_normal((m - m0, soil.load.shape[1]))])
    new_soil = replace(soil, mass=np.eye(m), damping=damping, stiffness=np.diag(omega**2),
                       readout=readout, load=load, info={**soil.info, "modes": m})
    coupling = {b.name: np.column_stack([np.ones(b.n), b.heights]) @ readout[b.platform]
                for b in model.buildings}
    return replace(model, soil=new_soil, coupling=coupling)


def _run(model, exc, realtime: bool, rt_priority: int | None):
    t0 = time.perf_counter()
    ds = run_test(model, exc, realtime=realtime, rt_priority=rt_priority)
    wall = time.perf_counter() - t0
    timing = json.loads(ds.attrs["timing"])
    return {"wall_s": wall, "compute_us": timing["compute_us"],
            "lateness_us": timing["lateness_us"], "overruns": timing["overruns"],
            "steps": timing["steps"], "stopped_because": ds.attrs["stopped_because"],
            "soil_state_space": ds.attrs.get("soil_state_space", "")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_json_option(parser, "test_loop")
    parser.add_argument("--duration", type=float, default=None)
    parser.add_argument("--rates", type=float, nargs="*", default=[1024.0, 2048.0, 4096.0])
    parser.add_argument("--modes", type=int, nargs="*", default=[60, 200, 500, 1000, 2000])
    parser.add_argument("--rt-priority", type=int, default=None,
                        help="SCHED_FIFO priority of the real-time runs (default: none)")
    parser.add_argument("--no-compute", action="store_true", help="real-time runs only")
    parser.add_argument("--compensation", default=None,
                        help="test.compensation.method (default: the configuration's)")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE",
                        help="configuration override (repeatable, as on bench_tracking.py)")
    parser.add_argument("--busy", type=float, default=0.0, metavar="S",
                        help="seconds of bare busy loop before the runs (the machine's stalls)")
    parser.add_argument("--key", default=None,
                        help="file the figures under this key of the JSON, keeping its others")
    args = parser.parse_args()
    over: dict[str, object] = {"ground_motion.duration": args.duration} if args.duration \
        else {}
    if args.compensation:
        over["test.compensation.method"] = args.compensation
    over.update(_parse_set(args.overrides))
    out: dict[str, object] = {"machine": machine(), "overrides": over}
    if args.busy > 0.0:
        gaps = busy_loop_gaps(args.busy)
        out["busy_loop"] = gaps
        print(f"busy loop {gaps['seconds']:.1f} s: p99.9 {gaps['p999_us']:.2f} µs, max "
              f"{gaps['max_gap_us']:.0f} µs, {gaps['gaps_over_1ms']} stalls > 1 ms")

    cfg = with_overrides(paper_config(), over)
    model = build(cfg)
    exc = excitation_for(model)
    print(f"paper 3-D system: {model.soil.size} soil modes, {exc.time.size} steps at "
          f"{1 / exc.dt:g} Hz")
    compute = {}
    for m in [] if args.no_compute else [model.soil.size, *args.modes]:
        r = _run(padded_model(model, m), exc, realtime=False, rt_priority=None)
        compute[str(m)] = r
        c = r["compute_us"]
        print(f"  {m:5d} modes, real time off: median {c['median']:.1f} µs, p99 {c['p99']:.1f}, "
              f"p99.9 {c['p999']:.1f}, max {c['max']:.1f} ({r['soil_state_space']})")
    if compute:
        out["compute_real_time_off"] = compute
        half = 0.5e6 / 1024.0
        fits = [int(m) for m, r in compute.items() if r["compute_us"]["p999"] < half]
        out["capacity_modes_under_half_period_p999"] = max(fits) if fits else 0
        print(f"  capacity (p99.9 < {half:.0f} µs): "
              f"{out['capacity_modes_under_half_period_p999']} modes (largest measured)")

    realtime = {}
    for rate in args.rates:
        # count every overrun over the whole record instead of stopping at the first
        cfg_r = with_overrides(paper_config(), {**over, "analysis.rate_hz": rate,
                                                "test.max_overruns": 10**9})
        model_r = build(cfg_r)
        r = _run(model_r, excitation_for(model_r), realtime=True, rt_priority=args.rt_priority)
        realtime[str(int(rate))] = r
        c, lt = r["compute_us"], r["lateness_us"]
        print(f"  real time {rate:g} Hz: {r['steps']} steps, overruns {r['overruns']}, "
              f"compute median {c['median']:.1f} / p99.9 {c['p999']:.1f} µs, lateness p99.9 "
              f"{lt['p999']:.1f} µs — {r['stopped_because']}")
    out["real_time"] = realtime
    if args.key and args.json is not None:
        kept = json.loads(args.json.read_text()) if args.json.exists() else {}
        out = {**kept, args.key: out}
    write_json(out, args.json)


if __name__ == "__main__":
    main()
