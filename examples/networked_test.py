"""A real-time test whose lab sits at the other end of a socket (design §11).

Starts ``rtdst lab serve --lab virtual`` in its own process on 127.0.0.1 (a free port), runs
the paper's test against it over OpenFresco's SimApp protocol (TCP), runs the same test with
the virtual lab in-process, and shows that the two agree to the last bit (lockstep mode, same
seed), the link's round-trip times and the lab side's own record of the session.

    python examples/networked_test.py            # paper system, 4 s of El Centro
    RTDST_EXAMPLE_QUICK=1 python examples/networked_test.py   # 2-D, 0.5 s: seconds
"""

from __future__ import annotations

import json
import os
import select
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from rtdst.config import dumps_config, paper_config, with_overrides
from rtdst.lab.network import NetworkLab
from rtdst.results import open_result
from rtdst.workflow import build, run_test

QUICK = os.environ.get("RTDST_EXAMPLE_QUICK") == "1"


def main() -> None:
    over = {"ground_motion.duration": 0.5 if QUICK else 4.0}
    if QUICK:
        over.update({"soil.dimension": 2, "soil.element_size": 2.0})
    cfg = with_overrides(paper_config(), over)
    work = Path(tempfile.mkdtemp(prefix="rtdst-networked-"))
    config = work / "system.toml"
    config.write_text(dumps_config(cfg))

    # the lab side, in its own process (lockstep: one table step per update)
    rtdst = Path(sys.executable).with_name("rtdst")
    server = subprocess.Popen([str(rtdst), "lab", "serve", str(config), "--port", "0",
                               "--no-realtime", "--max-sessions", "1",
                               "--records", str(work / "lab")],
                              stdout=subprocess.PIPE, text=True)
    try:
        if not select.select([server.stdout], [], [], 120)[0]:
            raise RuntimeError("the lab server did not start")
        url = server.stdout.readline().split()[-1]
        print(f"lab server {url}")
        model = build(cfg)
        networked = run_test(model, realtime=False, lab=NetworkLab(cfg.test.network, url=url))
        server.wait(60)
    finally:
        if server.poll() is None:
            server.kill()
    local = run_test(model, realtime=False)

    # every history both record (only the in-process lab knows the table's true acceleration)
    worst = max(float(np.max(np.abs(networked[k].values - local[k].values)))
                for k in local.data_vars
                if local[k].dtype.kind == "f" and local[k].size and not k.startswith("step_")
                and k in networked.data_vars)
    link = json.loads(networked.attrs["timing"])["link"]
    rt = link["round_trip_us"]
    print(f"{networked.sizes['time']} steps over {link['transport']}: round trip median "
          f"{rt['median']:.0f} µs, p99.9 {rt['p999']:.0f} µs; sizes {link['sizes']}")
    print(f"largest difference from the in-process test: {worst:.3g} (same seed)")
    record = open_result(next((work / "lab").glob("session-*.nc")))
    print(f"lab side: {record.attrs['updates']} updates, {record.attrs['stopped_because']}")
    assert worst <= 1e-9, worst


if __name__ == "__main__":
    main()
