"""A stop is always a stop (design §9.3): SIGINT, SIGTERM and SIGHUP at moments spread over a
whole ``rtdst test`` — start-up, configuration, model build, simulation, compilation (one with
an empty numba cache), the loop, the ramp-down, the write — end it promptly with the
documented exit code, and a file with every sample and the stop whenever a sample exists.

The runs of one schedule share a subprocess (:data:`_HARNESS`), which runs the command line's
``app`` once per run as ``rtdst`` does: the loop kernel is compiled once per process, and a
run costs seconds instead of a compilation. The harness marks where a run is (``PHASE …``,
``STEP k``) and, at a marker the schedule stops at, waits there until the signal has arrived
(at most 20 s), so that the signal lands in that phase however loaded the machine is; other
moments are plain delays after a marker.
"""

from __future__ import annotations

import math
import os
import queue
import signal
import subprocess
import sys
import textwrap
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from rtdst import exitcodes
from rtdst.interrupts import STOP, request_stop, stop_signals
from rtdst.results import attr_flag, open_result

DURATION = 1.0
RATE = 1024
N_STEPS = int(DURATION * RATE) + 1
ARGS = ["test", "--set", "soil.dimension=2", "--set", "soil.element_size=2.0", "--lab",
        "ideal", "--duration", str(DURATION), "--set", "test.max_overruns=1000000000",
        "--set", "test.watchdog=60"]

_HARNESS = textwrap.dedent("""
    import json, signal, sys, threading, time
    from rtdst import interrupts, results, workflow
    from rtdst.__main__ import run as rtdst
    from rtdst.lab import stopping
    from rtdst.realtime import partitioned

    for s in interrupts.STOP_SIGNALS:  # recorded between runs too, never Python's default
        signal.signal(s, interrupts.request_stop)

    plan = json.loads(sys.argv[1])   # per run: [marker to wait at or null, args]
    run = {"wait": None, "last": -1}

    def mark(text):
        print(text, flush=True)
        if run["wait"] == text:  # hold here until the signal has come
            t = time.perf_counter()
            while not interrupts.stop_requested() and time.perf_counter() - t < 20:
                time.sleep(0.005)

    def marked(owner, name, text):
        original = getattr(owner, name)
        def wrapper(*a, **k):
            mark(text)
            return original(*a, **k)
        setattr(owner, name, wrapper)

    marked(workflow, "build", "PHASE build")
    marked(workflow, "simulate", "PHASE simulate")
    marked(partitioned.PartitionedTest, "_warm_kernel", "PHASE compile")
    marked(results, "save", "PHASE write")
    step = partitioned.PartitionedTest.step
    def stepped(self, k):
        if k == 0:
            mark("SAMPLE")
        step(self, k)
        run["last"] = k
        if k % 200 == 100:
            mark(f"STEP {k}")
    partitioned.PartitionedTest.step = stepped
    send = stopping.LabStop.send
    def ramp(self, k, a):
        send(self, k, a)
        if self.sent == 10:  # the second signal comes in the middle of the ramp-down
            print("RAMPING", flush=True)
            t, seen = time.perf_counter(), interrupts.ignored()
            while interrupts.ignored() == seen and time.perf_counter() - t < 20:
                time.sleep(0.005)
    stopping.LabStop.send = ramp

    for i, (wait, args) in enumerate(plan):
        t = time.perf_counter()  # threads a stop abandoned end at their next safe point
        while (any(th.name == "rtdst-interruptible" for th in threading.enumerate())
               and time.perf_counter() - t < 5):
            time.sleep(0.01)
        run.update(wait=wait, last=-1)
        with interrupts.stop_signals():  # one request per run, from the RUN line on
            print(f"RUN {i}", flush=True)
            code = rtdst(args)
        print(f"EXIT {i} {code} {run['last']}", flush=True)
""")


@dataclass(frozen=True)
class Moment:
    """Send ``signum`` ``delay`` s after the line ``marker`` (the harness waits at it when
    ``hold``); ``again``: a second signal during the ramp-down."""

    marker: str
    signum: int
    delay: float = 0.0
    hold: bool = False
    again: bool = False


def _schedule(realtime: bool) -> list[Moment]:
    term, intr, hup = signal.SIGTERM, signal.SIGINT, signal.SIGHUP
    loop_marker = "STEP 300" if realtime else "STEP 500"
    return [
        Moment("PHASE compile", intr, 0.3),       # the first run compiles the loop kernel
        Moment("RUN", term, 0.0),                 # configuration
        Moment("RUN", hup, 0.4),
        Moment("PHASE build", intr, hold=True),   # model build (cached reduction)
        Moment("PHASE simulate", term, hold=True),  # the monolithic simulation
        Moment("PHASE simulate", hup, 0.02),
        Moment("PHASE compile", term, hold=True),   # compilation, warm-up, lab open
        Moment("SAMPLE", hup, hold=True),         # the loop's first step
        Moment("STEP 100", intr, hold=True),
        Moment(loop_marker, term, hold=True, again=True),  # + a second one in the ramp-down
        Moment("STEP 700", hup, hold=True),
        Moment("STEP 900", intr, 0.05),
        Moment("PHASE write", term, hold=True),   # after every step ran, before the file
        *([Moment("running the test in real time at 1024 Hz …", term)] if realtime else []),
    ]  # the last: as the clock starts, before the first sample or in the first steps


@dataclass
class Run:
    code: int
    last_step: int
    lines: list[str]
    took: float


class _Harness:
    """The harness subprocess and its lines, read in a thread."""

    def __init__(self, plan: list, env: dict[str, str]) -> None:
        import json

        self.proc = subprocess.Popen([sys.executable, "-c", _HARNESS, json.dumps(plan)],
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True, env=env)
        self.lines: queue.Queue[tuple[float, str]] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.put((time.perf_counter(), line.rstrip("\n")))
        self.lines.put((time.perf_counter(), "\0EOF"))

    def until(self, test, seen: list[str], timeout: float = 300.0) -> tuple[float, str]:
        end = time.perf_counter() + timeout
        while True:
            t, line = self.lines.get(timeout=max(0.1, end - time.perf_counter()))
            seen.append(line)
            if line == "\0EOF":
                raise AssertionError("the harness ended early:\n" + "\n".join(seen[-40:]))
            if test(line):
                return t, line

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(timeout=30)


def _drive(harness: _Harness, i: int, m: Moment) -> Run:
    seen: list[str] = []
    harness.until(lambda line: line == f"RUN {i}", seen)
    if m.marker != "RUN":
        harness.until(lambda line: line == m.marker or line.startswith(f"EXIT {i} "), seen)
    time.sleep(m.delay)
    if seen[-1].startswith("EXIT"):
        raise AssertionError(f"run {i} ended before {m.marker}:\n" + "\n".join(seen[-40:]))
    while not harness.lines.empty():  # what came during the delay
        t, line = harness.lines.get()
        seen.append(line)
        if line.startswith(f"EXIT {i} "):  # a fast machine ran past the moment: no signal sent
            _, _, code, step = line.split()
            return Run(int(code), int(step), seen, math.nan)
    sent = time.perf_counter()
    harness.proc.send_signal(m.signum)
    if m.again:
        harness.until(lambda line: line == "RAMPING", seen)
        harness.proc.send_signal(m.signum)
    t, last = harness.until(lambda line: line.startswith(f"EXIT {i} "), seen)
    _, _, code, step = last.split()
    return Run(int(code), int(step), seen, t - sent)


def _check(run: Run, m: Moment, out: Path, realtime: bool) -> None:
    name = signal.Signals(m.signum).name
    text = "\n".join(run.lines)
    if math.isnan(run.took):  # the run ended within the moment's delay: it must be whole
        assert not m.hold and run.code == exitcodes.COMPLETE, text
        assert attr_flag(open_result(out), "completed"), text
        return
    assert "Traceback" not in text and "Exception ignored" not in text, text
    assert run.code != exitcodes.COMPLETE, f"{name} at {m.marker} was ignored:\n{text}"
    sampled = "SAMPLE" in run.lines
    if not sampled:  # stopped before the loop: nothing recorded, nothing written
        assert run.code == exitcodes.INTERRUPTED, text
        assert f"error: interrupted ({name})" in text and not out.exists(), text
        assert run.took < 10.0, run  # prompt (a bound: this machine is shared and loaded)
        return
    ds = open_result(out)  # a sample exists: the file exists, with every sample
    assert ds.sizes["time"] == run.last_step + 1
    if run.code == exitcodes.STOPPED:  # the loop stopped: short of the record's end
        assert ds.attrs["stop_cause"] == "signal" and not attr_flag(ds, "completed")
        assert f"stopped by {name} at step {run.last_step + 1}" in ds.attrs["stopped_because"]
        assert ds.sizes["time"] < N_STEPS
        if ds.sizes["stop_time"]:  # the table brought to rest (after step 0 it is at rest)
            assert ds["stop_command"].values[-1] == 0.0
        else:
            assert "at rest after 0 s (0 commands" in ds.attrs["stopped_because"]
        if m.hold and m.marker.startswith("STEP"):  # the stop came during that very step
            assert run.last_step == int(m.marker.split()[1])
        if m.again:
            assert "1 signal(s) ignored during the stop" in ds.attrs["stopped_because"]
            assert f"rtdst: {name} ignored: the table is ramping down" in text
    else:  # every step had run when the signal came
        assert run.code == exitcodes.INTERRUPTED, text
        # where it landed: the last phase or step the run reached (a held moment is there by
        # construction; a delayed one may land later than its marker on a fast machine)
        landed = [line for line in run.lines if line.startswith(("PHASE", "STEP"))][-1]
        assert landed in ("PHASE write", "STEP 900"), text
        assert not m.hold or m.marker == landed, text
        assert attr_flag(ds, "completed") and ds.sizes["time"] == N_STEPS
        if "stop_requested" in ds.attrs:  # it came before the write: the file says so
            assert ds.attrs["stop_requested"] == f"{name} after the last step (every step ran)"
    if realtime:
        assert run.lines.index("SAMPLE") > next(  # the line is true when it is printed
            i for i, line in enumerate(run.lines) if line.startswith("running the test"))


@pytest.fixture(scope="module")
def env(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    cache = tmp_path_factory.mktemp("cache")
    return {**os.environ, "RTDST_CACHE_DIR": str(cache), "COLUMNS": "200"}


@pytest.mark.parametrize("realtime", [False, True], ids=["rehearsal", "realtime"])
def test_signals_at_moments_over_a_whole_test_each_stop_it(env, tmp_path, realtime):
    moments = _schedule(realtime)
    mode = [] if realtime else ["--no-realtime"]
    outs = [tmp_path / f"run{i}.nc" for i in range(len(moments))]
    plan = [[m.marker if m.hold else None, [*ARGS, *mode, "--out", str(out)]]
            for m, out in zip(moments, outs, strict=True)]
    harness = _Harness(plan, env)
    try:
        for i, (m, out) in enumerate(zip(moments, outs, strict=True)):
            run = _drive(harness, i, m)
            _check(run, m, out, realtime)
        harness.proc.wait(timeout=60)
    finally:
        harness.close()


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_stop_during_a_forced_recompile_ends_the_command(env, tmp_path, signum):
    """An empty numba cache: every kernel compiles (llvmlite's ctypes callbacks run all the
    time, where a raising handler's exception was swallowed)."""
    out = tmp_path / "run.nc"
    numba_cache = tmp_path / "numba"
    numba_cache.mkdir()
    plan = [[None, [*ARGS, "--no-realtime", "--out", str(out)]]]
    marker = "PHASE simulate" if signum == signal.SIGTERM else "PHASE compile"
    harness = _Harness(plan, {**env, "NUMBA_CACHE_DIR": str(numba_cache)})
    try:
        run = _drive(harness, 0, Moment(marker, signum, 0.5))
        _check(run, Moment(marker, signum, 0.5), out, False)
        assert run.code == exitcodes.INTERRUPTED, run
    finally:
        harness.close()


def test_the_handler_never_raises(capfd: pytest.CaptureFixture[str]) -> None:
    """Called as Python calls it, any number of times, with stderr closed or not: it records
    the first signal and returns."""
    with stop_signals():
        assert STOP[0] == 0
        for signum in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP, 99999):
            request_stop(signum, None)
        saved = os.dup(2)
        os.close(2)
        try:
            request_stop(signal.SIGINT, None)  # its message cannot be written: still fine
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        assert STOP[0] == signal.SIGTERM
        os.kill(os.getpid(), signal.SIGHUP)  # delivered for real: recorded, nothing raised
        time.sleep(0.01)
    assert STOP[0] == signal.SIGTERM
    assert "SIGINT ignored: the command is already stopping" in capfd.readouterr().err
