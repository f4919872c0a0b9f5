"""Idle CPUs kept polling during a real-time run (design §11.11): the CPU latency request
(:mod:`rtdst.host.cpu_latency`) — what it writes and holds, its refusal, the loop's record
of it, and, where this machine lets a test ask, that Linux's idle governor obeys it."""

from __future__ import annotations

import os
import struct
import time
from pathlib import Path

import pytest

from rtdst.host import cpu_latency
from rtdst.host.cpu_latency import DEVICE, cpus_awake
from rtdst.realtime.executive import OverrunPolicy, run_realtime


def _open_on(path: Path) -> bool:
    """Whether this process holds a file descriptor on ``path``."""
    fds = Path("/proc/self/fd")
    return any(os.path.realpath(fd) == str(path.resolve()) for fd in fds.iterdir())


@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="needs /proc")
@pytest.mark.parametrize("bound", [0, 50])
def test_the_request_is_the_bound_as_int32_held_open_for_the_block(tmp_path, bound):
    """The PM QoS ABI: a native int32 of µs written once, the file kept open for the request's
    lifetime and closed at the end of the block (the kernel then withdraws the request)."""
    device = tmp_path / "cpu_dma_latency"
    device.touch()
    with cpus_awake(bound, device) as granted:
        assert device.read_bytes() == struct.pack("=i", bound)
        assert _open_on(device)
        assert ("idle CPUs poll" in granted) == (bound == 0) and str(device) in granted
    assert not _open_on(device)


def test_a_refused_request_is_said_and_the_block_runs(tmp_path):
    ran = []
    with cpus_awake(0, tmp_path / "absent" / "cpu_dma_latency") as granted:
        ran.append(True)
    assert ran and granted.startswith("CPU latency request refused (No such file")
    assert "CPUs may halt when idle" in granted


@pytest.mark.parametrize("bound", [-1, 2**31, 1.5, "0"])
def test_a_bound_that_is_not_whole_microseconds_is_refused(bound):
    with pytest.raises(ValueError, match="CPU latency bound"), cpus_awake(bound):
        pass


def test_the_loop_holds_the_request_in_real_time_only_and_records_it(tmp_path, monkeypatch):
    device = tmp_path / "cpu_dma_latency"
    device.touch()
    monkeypatch.setattr(cpu_latency, "DEVICE", device)
    held = []
    real = run_realtime(lambda k: held.append(_open_on(device)), 20, 2000.0, cpus_awake=True,
                        overrun=OverrunPolicy(max_overruns=None))  # /proc reads take a while
    assert all(held) and len(held) == 20 and not _open_on(device)
    assert real.cpu_idle.startswith("idle CPUs poll")
    assert real.timing_summary()["cpu_idle"] == real.cpu_idle
    rehearsal = run_realtime(lambda k: None, 20, 2000.0, realtime=False, cpus_awake=True)
    assert rehearsal.cpu_idle == "not asked"
    assert run_realtime(lambda k: None, 5, 2000.0).cpu_idle == "not asked"


def _poll_entries() -> int:
    """Entries into the polling idle state (``POLL``) summed over the CPUs."""
    total = 0
    for state in Path("/sys/devices/system/cpu").glob("cpu[0-9]*/cpuidle/state0"):
        if (state / "name").read_text().strip() == "POLL":
            total += int((state / "usage").read_text())
    return total


@pytest.mark.skipif(not os.access(DEVICE, os.W_OK) or not list(
    Path("/sys/devices/system/cpu").glob("cpu0/cpuidle/state0/usage")),
    reason="needs root and Linux's cpuidle (the real request)")
def test_linux_idles_by_polling_while_the_request_is_held():
    """The real device: while the request is held, CPUs that go idle (this process sleeping
    100 times for 1 ms) enter the POLL state — its entry count, the kernel's own, grows by at
    least that many sleeps' worth."""
    with cpus_awake(0) as granted:
        assert granted.startswith("idle CPUs poll")
        before = _poll_entries()
        for _ in range(100):
            time.sleep(1e-3)
        after = _poll_entries()
    assert after - before >= 50, (before, after)
