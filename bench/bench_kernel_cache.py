"""Benchmark the start of a test in a fresh process: the loop's kernels compiled or loaded.

    .venv/bin/python bench/bench_kernel_cache.py [--json PATH | --no-json] [--set key=value ...]

Each run is a fresh Python process that builds the paper's default system (3-D soil, its
reduction from the cache), the lab of ``[test]`` and the :class:`PartitionedTest`, opens it
and takes the first loop step; wall and CPU time of ``PartitionedTest(...)``, and of
``open()`` + ``step(0)``, are what a test pays before its clock starts. ``cold``: an empty kernel
directory (``RTDST_KERNEL_CACHE``, design §10.3), the specialised kernels compile; ``warm``:
the same directory again, they load from numba's cache. The rest of rtdst's kernels load from
their own cache in both.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _common import add_json_option, machine, write_json

_CHILD = r"""
import json, sys, time
from rtdst.config import paper_config, with_overrides
from rtdst.lab.factory import lab_from_config, table_limits
from rtdst.realtime.partitioned import PartitionedTest
from rtdst.workflow import build, excitation_for

cfg = with_overrides(paper_config(), json.loads(sys.argv[1]))
model = build(cfg)
exc = excitation_for(model)
tc = cfg.test
physical = next(b for b in model.buildings if b.role == "physical")
lab = lab_from_config(cfg, physical)
compensation = tc.compensation
if tc.lab == "ideal":
    compensation = compensation.model_copy(update={"method": "none"})
w0, c0 = time.perf_counter(), time.process_time()
test = PartitionedTest(model, exc, lab, coupling=tc.coupling, compensation=compensation,
                       table_model=getattr(tc, "table_model", None), limits=table_limits(cfg),
                       force=tc.force, rocking=(tc.rocking_equivalence,
                                                tc.rocking_damping_floor),
                       residual_lowpass=tc.residual_lowpass)
w1, c1 = time.perf_counter(), time.process_time()
test.open()
test.step(0)
w2, c2 = time.perf_counter(), time.process_time()
test.close()
stats = {}
for name in ("_kernel", "_entry"):
    kern = getattr(test, name, None)
    if hasattr(kern, "stats"):
        stats[name] = {"hits": sum(kern.stats.cache_hits.values()),
                       "misses": sum(kern.stats.cache_misses.values())}
print(json.dumps({"construct_wall_s": w1 - w0, "construct_cpu_s": c1 - c0,
                  "open_step_wall_s": w2 - w1, "open_step_cpu_s": c2 - c1,
                  "total_wall_s": w2 - w0, "total_cpu_s": c2 - c0, "loop_kernel": stats}))
"""


def fresh_start(overrides: dict[str, object], kernel_dir: str) -> dict[str, object]:
    """One fresh process: the test built, opened and stepped once (module docstring)."""
    env = {**os.environ, "RTDST_KERNEL_CACHE": kernel_dir}
    out = subprocess.run([sys.executable, "-c", _CHILD, json.dumps(overrides)], env=env,
                         capture_output=True, text=True, check=True, timeout=900)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a configuration override (JSON value), e.g. test.lab=\"ideal\"")
    add_json_option(ap, "kernel_cache")
    args = ap.parse_args()
    overrides = {k: json.loads(v) for k, v in (s.split("=", 1) for s in args.set)}
    report: dict[str, object] = {"machine": machine(), "overrides": overrides}
    with tempfile.TemporaryDirectory(prefix="rtdst-kernels-") as kernels:
        for name in ("cold", "warm"):
            report[name] = fresh_start(overrides, kernels)
            r = report[name]
            print(f"{name}: PartitionedTest() {r['construct_wall_s']:.2f} s wall / "
                  f"{r['construct_cpu_s']:.2f} s CPU, open + first step "
                  f"{r['open_step_wall_s']:.2f} s wall / {r['open_step_cpu_s']:.2f} s CPU; "
                  f"loop kernel {r['loop_kernel']}")
    write_json(report, args.json)


if __name__ == "__main__":
    main()
