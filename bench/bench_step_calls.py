"""Per-call cost of the Python calls in one loop step (design §10.7).

    .venv/bin/python bench/bench_step_calls.py [--modes 14 200] [--clock wall|cpu]
        [--json PATH | --no-json]

The paper's 3-D system (soil padded to ``--modes``, as in ``bench_test_loop.py``), the
virtual lab, polynomial compensation, real time off. Each step is timed call by call —
``lab.command`` (limit check and the virtual lab's kernel), ``lab.measure`` with its
validation, the loop kernel, the storey-shear copy — then a second run times
``PartitionedTest.step`` whole. Medians in µs of wall time (``time.perf_counter_ns``) or of
the calling thread's CPU time (``--clock cpu``, ``time.thread_time_ns``: another process's
load on a shared machine does not count, cache and core sharing still do; each reading costs
~0.3 µs). Runs on older trees too (``PYTHONPATH``).
"""

from __future__ import annotations

import argparse
import gc
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _common import add_json_option, machine, write_json
from bench_test_loop import padded_model
from rtdst.config import paper_config, with_overrides
from rtdst.lab.base import validate_measurement
from rtdst.realtime.partitioned import PartitionedTest
from rtdst.workflow import build, excitation_for, lab_from_config, table_limits


def _test(model, exc, cfg):
    tc = cfg.test
    physical = next(b for b in model.buildings if b.role == "physical")
    lab = lab_from_config(cfg, physical, None)
    test = PartitionedTest(model, exc, lab, coupling=tc.coupling, force=tc.force,
                           compensation=tc.compensation, limits=table_limits(cfg))
    test.open()
    return test, lab


def _kernel_call(test):
    """The loop kernel's Python call as ``step`` makes it (older trees: flat arguments)."""
    if hasattr(test, "_frame"):
        entry, frame = test._entry, test._frame
        return lambda k, buf: entry(k, buf, frame)
    kernel, args = getattr(test, "_entry", test._kernel), test._args
    return lambda k, buf: kernel(k, buf, *args)


def measure(model, exc, cfg, clock) -> dict[str, float]:
    test, lab = _test(model, exc, cfg)
    n = test.n_steps
    call = _kernel_call(test)
    cmd = test._live.cmd if hasattr(test, "_live") else test._arrays["cmd"]
    t = np.zeros((n, 5))
    gc.disable()
    try:
        for k in range(n):
            t0 = clock()
            lab.command(k, cmd[0])
            t1 = clock()
            m = lab.measure()
            validate_measurement(m, k)
            t2 = clock()
            call(k, m.buffer)
            t3 = clock()
            if test.lab_shear is not None:
                test.lab_shear[k] = lab.storey_shear
            t4 = clock()
            t[k] = (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t4 - t0)
        test.close()
        test, _ = _test(model, exc, cfg)
        whole = np.zeros(n)
        for k in range(n):
            t0 = clock()
            test.step(k)
            whole[k] = clock() - t0
        test.close()
    finally:
        gc.enable()
    med = np.median(t, axis=0) / 1e3
    names = ("lab_command", "measure_validate", "loop_kernel", "storey_shear", "sum")
    return {**dict(zip(names, med.round(3).tolist(), strict=True)),
            "step": round(float(np.median(whole)) / 1e3, 3)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--modes", type=int, nargs="*", default=[14, 200])
    parser.add_argument("--clock", choices=("wall", "cpu"), default="wall")
    add_json_option(parser, "step_calls")
    args = parser.parse_args()
    cfg = with_overrides(paper_config(), {"test.compensation.method": "polynomial"})
    model = build(cfg)
    exc = excitation_for(model)
    clock = time.thread_time_ns if args.clock == "cpu" else time.perf_counter_ns
    out: dict[str, object] = {"machine": machine(), "clock": args.clock, "median_us": {}}
    for m in args.modes:
        r = measure(padded_model(model, m), exc, cfg, clock)
        out["median_us"][str(m)] = r
        print(f"{m:5d} modes: " + ", ".join(f"{k} {v:.2f}" for k, v in r.items()) + " µs")
    write_json(out, args.json)


if __name__ == "__main__":
    main()
