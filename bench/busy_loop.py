"""A bare busy loop: how much the machine itself steals, to quote beside timing figures.

    .venv/bin/python bench/busy_loop.py [--seconds 5] [--json PATH | --no-json]

Runs :func:`_common.busy_loop_gaps` for ``--seconds`` and prints and writes the p99, p99.9
and largest gap (µs) between back-to-back clock reads and the number of stalls over 1 ms.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _common import add_json_option, busy_loop_gaps, machine, write_json


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0)
    add_json_option(parser, "busy_loop")
    args = parser.parse_args()
    gaps = busy_loop_gaps(args.seconds)
    out = {"machine": machine(), "seconds": gaps["seconds"], "samples": gaps["samples"],
           "p99_us": gaps["p99_us"], "p999_us": gaps["p999_us"], "max_us": gaps["max_gap_us"],
           "stalls_over_1ms": gaps["gaps_over_1ms"]}
    print(f"busy loop {out['seconds']:.1f} s: p99 {out['p99_us']:.2f} µs, p99.9 "
          f"{out['p999_us']:.2f} µs, max {out['max_us']:.0f} µs, "
          f"{out['stalls_over_1ms']} stalls > 1 ms")
    write_json(out, args.json)


if __name__ == "__main__":
    main()
