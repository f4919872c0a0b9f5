"""Round trip against the phase of the lab server's ticks (design §11.12).

    .venv/bin/python bench/bench_tick_phase.py [--json PATH | --no-json]
        [--segment 1024] [--segments 10] [--runs 2] [--udp] [--old-src DIR]

One session of ``rtdst lab serve --lab virtual`` (real time, controller 2048 Hz) and a
numerical side at 1024 Hz, both on CPU 1 under ``SCHED_FIFO`` (server 51, client 50: the
shared-core set-up of §11.8), with idle CPUs polling (§11.11). The client's deadlines move
``segments`` times within the session, by a tenth of a controller period each time, so that
its messages sweep every phase relative to the server's ticks. Each segment gives the round
trip's percentiles. With ``--old-src`` the same run alternates with another version of the
code (the server takes ``PYTHONPATH``).

A tick whose timer wake-up coincides with a round trip delays it. With the clock phased to
the updates (§11.12) the session's own phase (segment 0) is half a period from the ticks, and
the delay shows where the sweep crosses a tick.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _common import add_json_option, busy_loop_gaps, machine, write_json

RTDST = Path(sys.executable).with_name("rtdst")
RATE = 1024.0
CPU, SERVER_PRIORITY, CLIENT_PRIORITY = 1, 51, 50


def child(segment: int, segments: int, udp: bool) -> dict[str, object]:
    """One session with the phase sweep; run in a child process (its code from PYTHONPATH)."""
    from rtdst.config import paper_config
    from rtdst.host.cpu_latency import cpus_awake
    from rtdst.lab.base import LabSetup
    from rtdst.lab.network import NetworkLab
    from rtdst.results import open_result

    records = Path(tempfile.mkdtemp(prefix="rtdst-tick-phase-"))
    server = subprocess.Popen(
        ["taskset", "-c", str(CPU), "chrt", "-f", str(SERVER_PRIORITY), str(RTDST), "lab",
         "serve", "--port", "0", "--budget", "100000", "--records", str(records),
         "--no-cpus-awake", *(["--udp"] if udp else [])],
        stdout=subprocess.PIPE, stderr=(records / "server.log").open("w"), text=True)
    url = server.stdout.readline().split()[-1]
    period = 1e9 / RATE
    n = segment * segments
    with cpus_awake() as idle:
        lab = NetworkLab(paper_config().test.network, url=url, timeout_ms=60000)
        lab.warmup()
        lab.open(LabSetup(1.0 / RATE, 4, n + 10))
        lab.command(0, 0.0)
        os.sched_setaffinity(0, {CPU})
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(CLIENT_PRIORITY))
        t0 = time.perf_counter_ns() + 2 * period
        step = 1
        for s in range(segments):
            shift = s * (period / 2) / segments
            for _ in range(segment):
                deadline = int(t0 + step * period + shift)
                left = deadline - time.perf_counter_ns()
                if left > 400_000:
                    time.sleep((left - 400_000) * 1e-9)
                while time.perf_counter_ns() < deadline:
                    pass
                lab.command(step, 0.0)
                step += 1
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        rtt = lab.round_trips_us[1:].copy()
        lab.close()
    server.send_signal(2)
    server.wait(60)
    sessions = sorted(records.glob("session-*.nc"))
    attrs = open_result(sessions[-1]).attrs if sessions else {}
    out = []
    for s in range(segments):
        r = rtt[s * segment:(s + 1) * segment]
        q = np.percentile(r, [10, 50, 90, 99])
        out.append({"client_shift_us": s * (period / 2) / segments * 1e-3,
                    **{f"p{k}": float(v) for k, v in zip((10, 50, 90, 99), q, strict=True)}})
    return {"segments": out, "cpu_idle": idle,
            "tick_phase_shift_us": attrs.get("tick_phase_shift_us"),
            "controller_overruns": int(attrs.get("controller_overruns", -1))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_json_option(parser, "tick_phase")
    parser.add_argument("--segment", type=int, default=1024, help="round trips per phase")
    parser.add_argument("--segments", type=int, default=10)
    parser.add_argument("--runs", type=int, default=2)
    parser.add_argument("--udp", action="store_true")
    parser.add_argument("--old-src", type=Path, default=None, help="code to compare with")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(child(args.segment, args.segments, args.udp)))
        return
    codes = [("new", None)] + ([("old", args.old_src.resolve())] if args.old_src else [])
    report = {"machine": machine(), "rate_hz": RATE, "transport": "udp" if args.udp else "tcp",
              "set_up": f"server and client on CPU {CPU}, SCHED_FIFO {SERVER_PRIORITY} / "
                        f"{CLIENT_PRIORITY}, idle CPUs polling",
              "codes": {k: str(v) if v else "this tree" for k, v in codes}, "runs": []}
    for run in range(args.runs):
        for name, src in codes:
            base = busy_loop_gaps(5.0)
            env = dict(os.environ)
            if src is not None:
                env["PYTHONPATH"] = str(src)
            out = subprocess.run([sys.executable, __file__, "--child", "--segment",
                                  str(args.segment), "--segments", str(args.segments),
                                  *(["--udp"] if args.udp else [])], env=env,
                                 capture_output=True, text=True, timeout=600)
            if out.returncode:
                print(f"[{run}] {name}: FAILED {out.stderr[-500:]}")
                continue
            r = json.loads(out.stdout.strip().splitlines()[-1])
            r.update({"run": run, "code": name, "busy_loop_baseline": base})
            report["runs"].append(r)
            print(f"[{run}] {name}: tick phase shift {r['tick_phase_shift_us']} µs | busy loop:"
                  f" max gap {base['max_gap_us']:.0f} µs, {base['gaps_over_100us']} > 100 µs")
            for seg in r["segments"]:
                print(f"    client shift {seg['client_shift_us']:6.1f} µs: round trip p10 "
                      f"{seg['p10']:.1f}, median {seg['p50']:.1f}, p90 {seg['p90']:.1f}, p99 "
                      f"{seg['p99']:.1f} µs", flush=True)
    write_json(report, args.json)


if __name__ == "__main__":
    main()
