"""Benchmark of the real-time building blocks.

Per-step time of the soil state-space step (design §2.5) for m = 60 … 2000 modes, modal
(O(m)) vs dense (O(m²)); the soil capacity at 1024 Hz (largest m whose step stays under half a
period at p99.9); the virtual-lab and compensation steps. Each step is timed on its own with
``time.perf_counter_ns`` around the Python call (dispatch included — what a Python-level loop
pays), the garbage collector paused, kernels compiled beforehand.

    python bench/bench_realtime.py [--json PATH | --no-json] [--quick]
                                   [--rt-priority 50]
"""

from __future__ import annotations

import argparse
import gc
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _common import add_json_option, write_json
from rtdst.host.scheduling import realtime_priority
from rtdst.host.timing import timing_stats
from rtdst.lab import LabSetup, Specimen, VirtualLab
from rtdst.realtime.compensation import AdaptiveDelayEstimator, PolynomialExtrapolator
from rtdst.realtime.soil_step import DENSE_KERNELS, MODAL_KERNELS, SoilStateSpace

RATE = 1024.0
DT = 1.0 / RATE
BUDGET_US = 0.5e6 / RATE  # half a 1024 Hz period
N_IN = 6   # 2 soil load groups + (V, Mot) of 2 platforms
N_OUT = 8  # (u_c, φ_c) and their accelerations at 2 platforms


def synthetic_soil(m: int, seed: int = 0):
    """A reduced soil like the paper's: 1.5–60 Hz modes, Rayleigh + full boundary damping."""
    rng = np.random.default_rng(seed)
    f = np.sort(np.concatenate([[1.5], rng.uniform(1.5, 60.0, m - 1)]))
    omega = 2 * np.pi * f
    k = np.diag(omega**2)
    w1, w2 = omega[0], omega[-1]
    a0 = 2 * 0.05 * w1 * w2 / (w1 + w2)
    a1 = 2 * 0.05 / (w1 + w2)
    dash = rng.normal(size=(m, 24)) / np.sqrt(m)
    c = a0 * np.eye(m) + a1 * k + 0.5 * dash @ dash.T * omega.mean()
    b = rng.normal(size=(m, N_IN)) * 0.01
    t = rng.normal(size=(N_OUT // 2, m)) * 0.01
    return k, c, b, t


RT_PRIORITY: int | None = None  # set by --rt-priority: SCHED_FIFO during the timed loops only


def time_calls(fn, n: int, *args) -> np.ndarray:
    """Per-call times (µs) of ``fn(*args)`` over ``n`` calls (under SCHED_FIFO if asked)."""
    out = np.empty(n)
    perf = time.perf_counter_ns
    restore = realtime_priority(RT_PRIORITY) if RT_PRIORITY is not None else None
    try:
        for i in range(n):
            t0 = perf()
            fn(*args)
            out[i] = perf() - t0
    finally:
        if restore is not None:
            restore()
    return out * 1e-3


def bench_soil(m: int, method: str, n_steps: int) -> dict:
    k, c, b, t = synthetic_soil(m)
    t0 = time.perf_counter()
    ss = SoilStateSpace(k, c, b, DT, out_pos=t, out_acc=t, method=method)
    build = time.perf_counter() - t0
    ss.warmup()
    st = ss.new_state()
    u0 = np.full(N_IN, 1e-3)
    u1 = np.full(N_IN, 2e-3)
    y = np.zeros(ss.n_out)
    step, arrays = ss.kernels.step, ss.arrays

    def one() -> None:
        step(*arrays, st, u0, u1, y)

    times = time_calls(one, n_steps)
    res = {"m": m, "method": ss.method, "steps_timed": n_steps, "build_s": round(build, 3),
           **{k_: round(v, 2) for k_, v in timing_stats(times).items()}}
    if ss.method == "modal":
        res["eigvec_cond"] = float(f"{ss.cond:.3g}")
    return res


def bench_soil_timing_only(m: int, method: str, n_steps: int) -> dict:
    """Step time with arrays of the right shapes but no physics (no eigen-solve/expm)."""
    rng = np.random.default_rng(1)
    if method == "modal":
        lam = np.vstack([np.full(m, 0.999), np.full(m, 0.01)])
        arrays = (lam, rng.normal(size=(2 * N_IN, m)) * 1e-6,
                  rng.normal(size=(2 * N_IN, m)) * 1e-6, rng.normal(size=(2 * N_OUT, m)),
                  np.zeros((N_OUT, N_IN)), np.zeros((N_OUT, N_IN)))
        kern = MODAL_KERNELS.step
    else:
        n = 2 * m
        arrays = (np.eye(n) * 0.999, rng.normal(size=(n, N_IN)) * 1e-6,
                  rng.normal(size=(n, N_IN)) * 1e-6, rng.normal(size=(N_OUT, n)),
                  np.zeros((N_OUT, N_IN)), np.zeros((N_OUT, N_IN)), np.zeros(n))
        kern = DENSE_KERNELS.step
    st = np.zeros(2 * m)
    u = np.full(N_IN, 1e-3)
    y = np.zeros(N_OUT)
    kern(*arrays, st, u, u, y)

    def one() -> None:
        kern(*arrays, st, u, u, y)

    times = time_calls(one, n_steps)
    return {"m": m, "method": method, "timing_only": True, "steps_timed": n_steps,
            **{k_: round(v, 2) for k_, v in timing_stats(times).items()}}


def capacity(n_steps: int, start: int = 2000, limit: int = 200_000) -> dict:
    """Largest modal m under half a 1024 Hz period at p99.9 (timing-only arrays, bisection)."""
    lo, hi = 0, start
    while hi <= limit and bench_soil_timing_only(hi, "modal", n_steps)["p999"] < BUDGET_US:
        lo, hi = hi, 2 * hi
    while hi - lo > max(50, lo // 50):
        mid = (lo + hi) // 2
        if bench_soil_timing_only(mid, "modal", n_steps)["p999"] < BUDGET_US:
            lo = mid
        else:
            hi = mid
    return {"largest_m_timing_only": lo, "budget_us": round(BUDGET_US, 2)}


def bench_lab(n_steps: int) -> dict:
    spec = Specimen.shear([1700.0, 1700.0, 1700.0, 1540.0],
                          np.array([3.87e6, 4.86e6, 4.86e6, 4.86e6]) * 0.694,
                          [35.9e3, 38.8e3, 38.8e3, 38.8e3], 0.01, 0.02)
    tt = np.arange(n_steps + 1) * DT
    cmd = 5.0 * np.sin(2 * np.pi * 2.2 * tt) * np.minimum(tt, 1.0)  # yields from ~1 s
    out = {}
    for name, lab in (("default", VirtualLab(spec)), ("ideal", VirtualLab.ideal(spec))):
        lab.warmup()
        lab.open(LabSetup(DT, 4, n_steps + 1))
        lab.command(0, 0.0)
        k = [0]

        def one(lab=lab, k=k) -> None:
            k[0] += 1
            lab.command(k[0], float(cmd[k[0]]))
            lab.measure()

        times = time_calls(one, n_steps)
        out[f"command_measure_{name}"] = {k_: round(v, 2)
                                          for k_, v in timing_stats(times).items()}
    return out


def bench_compensation(n_steps: int) -> dict:
    ex = PolynomialExtrapolator(3, DT)
    est = AdaptiveDelayEstimator(DT, max_delay=0.1)
    ex.warmup()
    est.warmup()
    x = np.sin(np.arange(n_steps + 2000) * DT * 2 * np.pi * 3)
    for i in range(2000):  # fill the estimator's window so that it works every step
        est.update(x[i], x[i - 10])
    k = [2000]

    def one() -> None:
        i = k[0]
        k[0] += 1
        ex(x[i], 0.02)
        est.update(x[i], x[i - 20])

    times = time_calls(one, n_steps)
    return {"extrapolate_plus_adaptive": {k_: round(v, 2)
                                          for k_, v in timing_stats(times).items()},
            "window": int(est.par[1])}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_json_option(ap, "realtime")
    ap.add_argument("--quick", action="store_true", help="small sizes, few steps (smoke)")
    ap.add_argument("--rt-priority", type=int, default=None, metavar="P",
                    help="time under SCHED_FIFO priority P (Linux, root): no preemption by "
                         "ordinary processes")
    args = ap.parse_args()
    global RT_PRIORITY
    granted = False
    if args.rt_priority is not None:
        notes: list[str] = []
        probe = realtime_priority(args.rt_priority, notes)
        for note in notes:
            print(note)
        if probe is not None:
            probe()
            granted = True
            RT_PRIORITY = args.rt_priority
    sizes = [60, 200] if args.quick else [60, 200, 500, 1000, 2000]
    n_fast = 2000 if args.quick else 20000
    n_dense = 500 if args.quick else 3000
    gc_was = gc.isenabled()
    gc.disable()
    try:
        soil = []
        for m in sizes:
            r = bench_soil(m, "modal", n_fast)
            soil.append(r)
            print(f"soil m={m:5d} modal : median {r['median']:8.2f} µs  p99 {r['p99']:8.2f}  "
                  f"p99.9 {r['p999']:8.2f}  max {r['max']:8.2f}  (build {r['build_s']} s, "
                  f"cond {r.get('eigvec_cond')})", flush=True)
            if m <= 1000:
                r = bench_soil(m, "dense", n_dense if m > 200 else n_fast)
            else:
                r = bench_soil_timing_only(m, "dense", n_dense // 10)
            soil.append(r)
            tag = " (timing only)" if r.get("timing_only") else f"  (build {r['build_s']} s)"
            print(f"soil m={m:5d} dense : median {r['median']:8.2f} µs  p99 {r['p99']:8.2f}  "
                  f"p99.9 {r['p999']:8.2f}  max {r['max']:8.2f}{tag}", flush=True)
        under = [r["m"] for r in soil if r["method"] == "modal" and not r.get("timing_only")
                 and r["p999"] < BUDGET_US]
        dense_under = [r["m"] for r in soil if r["method"] == "dense"
                       and r["p999"] < BUDGET_US]
        cap = capacity(n_fast if not args.quick else 1000)
        cap["largest_measured_m_modal"] = max(under) if under else 0
        cap["largest_measured_m_dense"] = max(dense_under) if dense_under else 0
        print(f"capacity at {RATE:g} Hz (p99.9 < {BUDGET_US:.1f} µs): measured modal "
              f"{cap['largest_measured_m_modal']}, dense {cap['largest_measured_m_dense']}; "
              f"modal timing-only search {cap['largest_m_timing_only']}", flush=True)
        lab = bench_lab(n_fast)
        for k, v in lab.items():
            print(f"virtual lab {k}: median {v['median']:.2f} µs  p99 {v['p99']:.2f}  "
                  f"p99.9 {v['p999']:.2f}  max {v['max']:.2f}", flush=True)
        comp = bench_compensation(n_fast)
        v = comp["extrapolate_plus_adaptive"]
        print(f"compensation (order-3 extrapolation + adaptive, window {comp['window']}): "
              f"median {v['median']:.2f} µs  p99.9 {v['p999']:.2f}", flush=True)
    finally:
        if gc_was:
            gc.enable()
    result = {
        "rate_hz": RATE, "budget_us": round(BUDGET_US, 2), "n_in": N_IN, "n_out": N_OUT,
        "soil": soil, "capacity": cap, "virtual_lab": lab, "compensation": comp,
        "machine": {"python": platform.python_version(), "cpu_count": os.cpu_count(),
                    "processor": platform.processor() or platform.machine()},
        "quick": args.quick,
        "rt_priority": args.rt_priority if granted else None,
        "load_average": [round(x, 2) for x in os.getloadavg()],
    }
    write_json(result, args.json)


if __name__ == "__main__":
    main()
