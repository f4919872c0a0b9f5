"""What every benchmark records beside its figures: the machine, and the JSON file."""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

_CHUNK = 1 << 20  # clock reads per chunk of a busy loop
_BINS = np.geomspace(1e-3, 1e7, 2001)  # µs: gap histogram for the percentiles


def machine() -> dict[str, Any]:
    """Python, processor, CPU count and load average at the time of the run."""
    return {"python": platform.python_version(), "processor": platform.processor(),
            "cpus": os.cpu_count(), "load_average": os.getloadavg()}


RESULTS = Path(__file__).resolve().parent / "results"
"""One current JSON per benchmark, ``<name>.json``, overwritten by each run (git keeps the
history; bench/README.md quotes each)."""


def add_json_option(parser: argparse.ArgumentParser, name: str) -> None:
    """``--json PATH`` (default ``bench/results/<name>.json``) and ``--no-json`` (print only,
    e.g. for a smoke run that should not replace the current figures)."""
    default = RESULTS / f"{name}.json"
    shown = default.relative_to(RESULTS.parents[1])
    parser.add_argument("--json", type=Path, default=default,
                        help=f"write the figures here (default {shown})")
    parser.add_argument("--no-json", dest="json", action="store_const", const=None,
                        help="write no JSON")


def write_json(report: dict[str, Any], path: Path | None) -> None:
    """Write ``report`` to ``path`` (folders made) and say so; nothing when ``path`` is None."""
    if path is None:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {path}")


def busy_loop_gaps(seconds: float) -> dict[str, Any]:
    """A bare busy loop for ``seconds``: how much the machine itself steals, quoted beside
    timing figures. Gaps (µs) between back-to-back ``perf_counter_ns`` reads are time the
    process did not run. Reads go in chunks of a preallocated array, each reduced to counts
    and a histogram (the reduction's own time is not a gap); p99 / p99.9 from the histogram
    (upper edges of bins 1.2 % wide)."""
    clock = time.perf_counter_ns
    t = np.empty(_CHUNK, dtype=np.int64)
    hist = np.zeros(_BINS.size - 1, dtype=np.int64)
    worst = 0.0
    over = {100.0: 0, 1e3: 0, 3e3: 0}
    start = clock()
    end = start + int(seconds * 1e9)
    last = start
    while last < end:
        i = 0
        while i < _CHUNK:
            last = clock()
            t[i] = last
            i += 1
            if last > end:
                break
        gaps = np.diff(t[:i]) * 1e-3
        hist += np.histogram(np.clip(gaps, _BINS[0], _BINS[-1]), _BINS)[0]
        if gaps.size:
            worst = max(worst, float(gaps.max()))
        for limit in over:
            over[limit] += int(np.count_nonzero(gaps > limit))
    cum = np.cumsum(hist) / max(int(hist.sum()), 1)

    def percentile(q: float) -> float:
        return float(_BINS[1 + min(int(np.searchsorted(cum, q)), hist.size - 1)])

    return {"seconds": (last - start) * 1e-9, "samples": int(hist.sum()),
            "p99_us": percentile(0.99), "p999_us": percentile(0.999), "max_gap_us": worst,
            "gaps_over_100us": over[100.0], "gaps_over_1ms": over[1e3],
            "gaps_over_3ms": over[3e3], "load_average": os.getloadavg()}
