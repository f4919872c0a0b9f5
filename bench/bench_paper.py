"""Time the paper's programme (seven cases, design §3) as ``rtdst paper`` runs it.

    .venv/bin/python bench/bench_paper.py [--json PATH | --no-json]
                                          [--workers 1,2] [--no-test]

Each run starts from a cold soil-reduction cache (a fresh ``$RTDST_CACHE_DIR``) and an empty
output folder, on a new local dask cluster of the given number of single-threaded worker
processes; real-time pacing is off. The wall time includes the soil reduction (done once in
the client), the cluster start-up and every case (simulation, rigid-base simulation and, unless
``--no-test``, the test). Numba's own
on-disk compilation cache is left as it is. The machine may be shared: each run records the
load average before it, and every case its CPU time beside its wall time.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _common import add_json_option, machine, write_json
from rtdst.campaign import paper_campaign, run_campaign


def _run(workers: int, test: bool) -> dict:
    """One cold run of the paper campaign on ``workers`` workers."""
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="rtdst-bench-") as tmp:
        os.environ["RTDST_CACHE_DIR"] = str(Path(tmp) / "cache")
        t0 = time.perf_counter()
        result = run_campaign(paper_campaign(test=test), Path(tmp) / "out", workers=workers)
        wall = time.perf_counter() - t0
    row = {
        "workers": workers,
        "wall_s": wall,
        "timings_s": result.timings,
        "load_average_before": load,
        "case_seconds": {c["id"]: c["seconds"] for c in result.cases},
        "case_cpu_seconds": {c["id"]: c.get("cpu_seconds") for c in result.cases},
        "done": result.done,
        "failed": {c["id"]: c["error"] for c in result.cases if c["status"] == "failed"},
    }
    print(f"workers={workers}: wall {wall:.1f} s (reduction {result.timings['reduction']:.1f} s,"
          f" cluster start {result.timings.get('cluster', 0.0):.1f} s), "
          f"{len(result.done)} done, {len(result.failed)} failed; load average before "
          f"{load:.2f}")
    for case_id, seconds in row["case_seconds"].items():
        print(f"    {case_id:18s} {seconds:6.2f} s (CPU {row['case_cpu_seconds'][case_id]:.2f} s)")
    for case_id, error in row["failed"].items():
        print(f"    FAILED {case_id}: {error}")
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_json_option(parser, "paper")
    parser.add_argument("--workers", default="1,2", help="comma-separated worker counts")
    parser.add_argument("--no-test", action="store_true",
                        help="simulations only (soil and rigid base), no real-time test")
    args = parser.parse_args()

    test = not args.no_test
    counts = [int(n) for n in args.workers.split(",")]
    rows = [_run(n, test) for n in counts]
    base = rows[0]["wall_s"]
    for row in rows:
        row["speedup"] = base / row["wall_s"]
    print("scaling: " + ", ".join(f"{r['workers']} worker(s) {r['wall_s']:.1f} s "
                                  f"(x{r['speedup']:.2f})" for r in rows))
    report = {
        "benchmark": "paper programme (7 cases, 3-D soil, 1024 Hz), cold reduction cache, "
                     "real time off",
        "test_included": test,
        "machine": machine(),
        "runs": rows,
    }
    write_json(report, args.json)


if __name__ == "__main__":
    main()
