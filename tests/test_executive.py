"""Real-time executive: absolute-time pacing, stops, ramp-down, timing statistics."""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest

from rtdst.host.timing import timing_stats
from rtdst.lab import LabSetup, LimitExceeded, Specimen, TableLimits, VirtualLab
from rtdst.lab.stopping import ramp_values
from rtdst.realtime.executive import OverrunPolicy, RampDown, RunOutcome, run_realtime

# a loaded machine may make any step late: tests not about overruns tolerate them
TOLERANT = OverrunPolicy(max_overruns=None)


def test_no_drift_at_1000_hz() -> None:
    starts: list[int] = []
    out = run_realtime(lambda k: starts.append(time.perf_counter_ns()), 2000, 1000.0,
                       overrun=TOLERANT)
    assert out.completed and out.steps_done == 2000
    assert abs(out.elapsed_s - 2.0) < 2e-3
    # start times keep to the absolute schedule: lateness does not accumulate
    t = (np.array(starts) - starts[0]) * 1e-9
    assert np.median(np.abs(t - np.arange(2000) * 1e-3)) < 0.2e-3
    assert np.mean(out.lateness_us[-200:]) < 500.0
    assert out.compute_us.shape == out.lateness_us.shape == (2000,)


def test_exception_at_step_k_stops_with_cause_and_keeps_k_steps() -> None:
    def step(k: int) -> None:
        if k == 37:
            raise FloatingPointError("NaN in the soil state")

    aborted: list[tuple[int, str]] = []
    out = run_realtime(step, 100, 2000.0, on_abort=lambda n, why: aborted.append((n, why)),
                       overrun=TOLERANT)
    assert out.steps_done == 37 and not out.completed
    assert out.stopped_because.startswith("step 37 raised FloatingPointError: NaN in the soil")
    assert isinstance(out.error, FloatingPointError)
    assert out.compute_us.size == out.lateness_us.size == 37
    assert aborted == [(37, out.stopped_because)]


@pytest.mark.parametrize("fail_at", [None, 5])
def test_finish_runs_last_still_under_the_loop_s_conditions(fail_at) -> None:
    """``finish`` (closing the lab) comes after the last step — or after the ramp-down of a
    stop — and before the garbage collector (and any real-time priority) is given back."""
    import gc

    events: list[str] = []

    def step(k: int) -> None:
        if k == fail_at:
            raise FloatingPointError("NaN")

    ramp = RampDown(lambda k, a: events.append("ramp"), lambda: 1.0, duration=0.002)
    out = run_realtime(step, 10, 2000.0, ramp=ramp, overrun=TOLERANT,
                       finish=lambda: events.append(f"finish gc={gc.isenabled()}"))
    assert events[-1] == "finish gc=False" and events.count(events[-1]) == 1
    assert ("ramp" in events) == (fail_at is not None) and out.completed == (fail_at is None)
    assert gc.isenabled()


def test_keyboard_interrupt_stops_safely() -> None:
    def step(k: int) -> None:
        if k == 3:
            raise KeyboardInterrupt

    sent: list[float] = []
    ramp = RampDown(lambda k, a: sent.append(a), lambda: 1.0, duration=0.01)
    out = run_realtime(step, 10, 1000.0, ramp=ramp, overrun=TOLERANT)
    assert out.steps_done == 3
    assert "stopped by SIGINT at step 3" in out.stopped_because
    assert "ramped to zero" in out.stopped_because and out.cause == "signal"
    assert sent[-1] == 0.0 and len(sent) == 10


@pytest.mark.parametrize("shape", ["linear", "cosine"])
def test_ramp_down_decreases_monotonically_to_exactly_zero(shape: str) -> None:
    sent: list[tuple[int, float]] = []

    def step(k: int) -> None:
        if k == 20:
            raise RuntimeError("lab lost")

    ramp = RampDown(lambda k, a: sent.append((k, a)), lambda: -2.5, duration=0.05, shape=shape)
    out = run_realtime(step, 100, 1000.0, ramp=ramp, overrun=TOLERANT)
    values = np.array([a for _, a in sent])
    assert values.size == 50 and values[-1] == 0.0
    assert np.all(np.diff(np.abs(values)) < 0) and abs(values[0]) < 2.5
    assert [k for k, _ in sent] == list(range(20, 70))
    np.testing.assert_array_equal(out.ramp_commands, values)
    assert ramp_values(1.0, 1).tolist() == [0.0]
    with pytest.raises(ValueError, match="shape"):
        ramp_values(1.0, 3, "step")


def test_limit_exceeded_through_a_lab_ramps_the_table_down() -> None:
    spec = Specimen.shear([1000.0, 1000.0], [1e6, 1e6])
    lab = VirtualLab.ideal(spec)
    lab.warmup()
    lab.open(LabSetup(1e-3, 2, 500, TableLimits(acceleration=1.0)))
    commands = np.linspace(0.0, 2.0, 500)
    achieved: list[float] = []
    last = [0.0]

    def step(k: int) -> None:
        lab.command(k, float(commands[k]))
        last[0] = float(commands[k])

    def send(k: int, a: float) -> None:
        lab.safe_command(k, a)
        achieved.append(lab.measure().table_acceleration)

    out = run_realtime(step, 500, 1000.0, realtime=False,
                       ramp=RampDown(send, lambda: last[0], duration=0.1))
    assert isinstance(out.error, LimitExceeded)
    k_stop = int(np.argmax(commands > 1.0))
    assert out.steps_done == k_stop
    assert f"step {k_stop} raised LimitExceeded: table acceleration limit" in out.stopped_because
    assert achieved[-1] == 0.0 and np.all(np.diff(achieved) < 0)
    assert achieved[0] < last[0] <= 1.0


def test_overrun_policy_stops_and_counts() -> None:
    def slow_at_5(k: int) -> None:
        if k == 5:
            time.sleep(0.030)  # three periods at 100 Hz

    out = run_realtime(slow_at_5, 50, 100.0)
    assert out.steps_done == 6 and out.overruns == 1
    assert out.stopped_because.startswith("overrun at step 5")
    tolerant = run_realtime(slow_at_5, 20, 100.0, overrun=TOLERANT)
    assert tolerant.completed and tolerant.overruns >= 1
    # the steps after the slow one catch up with the absolute schedule
    assert tolerant.lateness_us[6] > 10_000 and np.median(tolerant.lateness_us[10:]) < 1000


def test_the_clock_starts_as_step_0_is_released(monkeypatch: pytest.MonkeyPatch) -> None:
    """A wake-up 30 ms late before the first step (a loaded host) shifts the schedule: with
    no overrun allowed the run completes, and the later steps keep to the shifted clock."""
    from rtdst.realtime import executive

    real_wait = executive._wait_until
    calls = [0]

    def late_first(deadline_ns: int, spin_ns: int) -> int:
        calls[0] += 1
        now = real_wait(deadline_ns, spin_ns)
        if calls[0] == 1:
            time.sleep(0.030)  # three periods at 100 Hz
            return time.perf_counter_ns()
        return now

    monkeypatch.setattr(executive, "_wait_until", late_first)
    starts: list[int] = []
    out = run_realtime(lambda k: starts.append(time.perf_counter_ns()), 20, 100.0)
    assert out.completed and out.overruns == 0 and out.lateness_us[0] == 0.0
    # steps 1… keep 10 ms from step 0 (not from the planned start, 30 ms before it)
    gaps = np.diff(np.array(starts)) * 1e-6
    assert np.median(gaps) == pytest.approx(10.0, abs=2.0)


def test_as_fast_as_possible_keeps_the_bookkeeping() -> None:
    def step(k: int) -> None:
        if k == 2:
            time.sleep(0.003)

    t0 = time.perf_counter()
    out = run_realtime(step, 1000, 1000.0, realtime=False)
    assert time.perf_counter() - t0 < 0.5
    assert out.completed and np.all(out.lateness_us == 0.0)
    assert out.overruns >= 1 and out.compute_us[2] > 2500  # counted, not enforced
    summary = out.timing_summary()
    assert summary["steps"] == 1000 and summary["stopped_because"] == "completed"
    assert set(summary["compute_us"]) == {"median", "p99", "p999", "max"}
    assert "1000/1000 steps" in str(out)


def test_timing_statistics_on_synthetic_arrays() -> None:
    v = np.arange(1.0, 1001.0)
    st = timing_stats(v)
    assert st["median"] == 500.5 and st["max"] == 1000.0
    assert st["p99"] == pytest.approx(990.01) and st["p999"] == pytest.approx(999.001)
    rng = np.random.default_rng(0)
    w = rng.permutation(v)
    assert timing_stats(w) == st
    assert all(np.isnan(x) for x in timing_stats(np.zeros(0)).values())
    out = RunOutcome(3, 3, "completed", 1024.0, True, np.array([1.0, 2.0, 9.0]),
                     np.array([0.0, 5.0, 1.0]), 0, 0.003)
    assert out.stats["compute_us"]["median"] == 2.0
    assert out.stats["lateness_us"]["max"] == 5.0


def test_warmup_runs_before_the_clock() -> None:
    calls: list[str] = []
    out = run_realtime(lambda k: calls.append("step"), 3, 1000.0,
                       warmup=lambda: calls.append("warmup"), overrun=TOLERANT)
    assert calls == ["warmup", "step", "step", "step"] and out.completed
    with pytest.raises(ValueError, match="rate"):
        run_realtime(lambda k: None, 1, 0.0)


def test_package_warmup_compiles_every_kernel() -> None:
    from rtdst.realtime import warmup

    warmup()  # compiles or loads from numba's cache; must not touch any state


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_a_signal_stops_the_loop_before_the_next_step_and_a_second_is_ignored(
        signum: int, capfd: pytest.CaptureFixture[str]) -> None:
    sent: list[float] = []

    def send(k: int, a: float) -> None:
        if len(sent) == 3:  # a second signal in the middle of the ramp-down
            os.kill(os.getpid(), signum)
        sent.append(a)

    def step(k: int) -> None:
        if k == 1:
            os.kill(os.getpid(), signum)  # delivered here; the handler only records it

    out = run_realtime(step, 5, 1000.0, ramp=RampDown(send, lambda: 1.0, duration=0.01),
                       overrun=TOLERANT)
    name = signal.Signals(signum).name
    assert out.steps_done == 2 and out.cause == "signal"  # step 1 finished, step 2 never ran
    assert f"stopped by {name} at step 2" in out.stopped_because
    assert sent[-1] == 0.0 and len(sent) == 10  # the ramp ran to its end
    assert "1 signal(s) ignored during the stop" in out.stopped_because
    assert f"rtdst: {name} ignored: the table is ramping down" in capfd.readouterr().err
