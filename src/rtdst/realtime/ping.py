"""``rtdst lab ping``: the link to a network lab timed by the real-time loop itself
(design §11.6) — a handshake, then round trips with a zero table command at the loop's rate.
"""

from __future__ import annotations

from rtdst.config.schema import NetworkLabConfig
from rtdst.host.timing import timing_stats
from rtdst.lab.base import LabSetup
from rtdst.lab.network.client import NetworkLab
from rtdst.realtime.executive import OverrunPolicy, run_realtime


def ping(url: str, n_floors: int, config: NetworkLabConfig | None = None, *,
         count: int = 1000, rate_hz: float = 1024.0,
         rt_priority: int | None = None, cpus_awake: bool = False) -> dict[str, object]:
    """Handshake, then ``count`` round trips with a zero table command at ``rate_hz``
    (design §11.6): the link's latency and the channel sizes, as a dict. ``rt_priority``:
    the loop under ``SCHED_FIFO`` where allowed (it then sleeps half of each period);
    ``cpus_awake``: idle CPUs poll meanwhile (design §11.11)."""
    lab = NetworkLab(config, url=url)
    lab.warmup()
    lab.open(LabSetup(1.0 / rate_hz, n_floors, count))
    spin_us = 300.0 if rt_priority is None else 0.5e6 / rate_hz
    try:
        outcome = run_realtime(lambda k: lab.command(k, 0.0), count, rate_hz,
                               overrun=OverrunPolicy(max_overruns=None), spin_us=spin_us,
                               rt_priority=rt_priority, finish=lab.close,
                               cpus_awake=cpus_awake)
    finally:
        lab.close()
    out = lab.link_timing()
    out.update({"count": count, "rate_hz": rate_hz, "stopped_because": outcome.stopped_because,
                "lateness_us": timing_stats(outcome.lateness_us), "notes": outcome.notes,
                "cpu_idle": outcome.cpu_idle})
    return out
