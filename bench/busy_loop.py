"""A bare busy loop: how much the machine itself steals, to quote beside timing figures.

    .venv/bin/python bench/busy_loop.py [--seconds 5] [--json bench/results/busy_loop.json]

Reads ``time.perf_counter_ns`` back to back for ``--seconds`` (at most 6 million reads); a
gap between two reads is time the process did not run. Prints and writes the p99, p99.9 and
largest gap (µs) and the number of stalls over 1 ms.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _common import machine, write_json


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--json", type=Path, default=Path("bench/results/busy_loop.json"))
    args = parser.parse_args()
    clock = time.perf_counter_ns
    n = 6_000_000
    t = np.empty(n, dtype=np.int64)
    end = clock() + int(args.seconds * 1e9)
    i = 0
    while i < n:
        t[i] = clock()
        if t[i] > end:
            break
        i += 1
    gaps = np.diff(t[:i]) / 1e3
    out = {"machine": machine(), "seconds": args.seconds, "samples": int(gaps.size),
           "p99_us": float(np.percentile(gaps, 99)), "p999_us": float(np.percentile(gaps, 99.9)),
           "max_us": float(gaps.max()), "stalls_over_1ms": int((gaps > 1e3).sum())}
    print(f"busy loop {args.seconds:g} s: p99 {out['p99_us']:.2f} µs, p99.9 "
          f"{out['p999_us']:.2f} µs, max {out['max_us']:.0f} µs, "
          f"{out['stalls_over_1ms']} stalls > 1 ms")
    write_json(out, args.json)


if __name__ == "__main__":
    main()
