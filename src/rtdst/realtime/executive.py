"""Real-time executive: the fixed-rate loop of a test (paper §3.4; design §7).

:func:`run_realtime` calls ``step_fn(k)`` for ``k = 0 … n_steps−1`` at ``rate_hz``, each step
released at its absolute deadline ``t0 + k/rate`` (``time.perf_counter_ns``; sleep until
shortly before, then spin) so that late steps never shift the later ones — no drift. ``t0``
is the moment step 0 is released: nothing has been exchanged on the clock before it. Per step
it records the compute time and the *lateness* (start − deadline) into preallocated arrays.

A step **overruns** when it finishes more than ``threshold_periods`` periods after its
deadline (threshold 1: the next step cannot start on time). The loop stops on

- more overruns than :attr:`OverrunPolicy.max_overruns` (real-time mode only),
- any exception from the step (a NaN, :class:`~rtdst.lab.base.LabTimeout`,
  :class:`~rtdst.lab.base.LimitExceeded`, …),
- a step that has not returned after ``watchdog_s`` (:mod:`~rtdst.realtime.watchdog`: a lab
  call that never returns),
- SIGINT, SIGTERM or SIGHUP (all three alike, design §9.3): the handler only records the
  request (:data:`rtdst.interrupts.STOP`), which the loop reads before every step,

and then, if a ramp is given, stops the table: a :class:`RampDown` brings the command from
its last value to exactly zero (linear or cosine, over ``duration`` s), a
:class:`~rtdst.lab.stopping.LabStop` sends the planned safe stop (at rest inside the limits,
then back to the centre; design §9.4) — either prepared before the clock starts, sent at the
loop rate, a second signal ignored with a message. It then calls
``on_abort(steps_done, stopped_because)`` and returns a :class:`RunOutcome` saying why it
stopped (``cause``: ``completed``, ``signal``, ``overrun``, ``limit``, ``lab``,
``watchdog``, ``nonfinite`` or ``error``). Everything the step recorded up to the stop stays
in the caller's arrays; ``RunOutcome.steps_done`` says how many steps are complete.

``realtime=False`` runs as fast as possible with the same bookkeeping (lateness 0;
overruns — steps slower than a period — are counted, never enforced). The garbage collector
is paused during the loop. Compile every kernel before the clock starts (``warmup``).
``rt_priority`` (opt-in) runs the loop under ``SCHED_FIFO`` at that priority where the OS
allows it (Linux, root or CAP_SYS_NICE), so that ordinary processes cannot preempt a step;
the previous policy is restored afterwards, and a refusal is noted in ``RunOutcome.notes``.
``cpus_awake`` (opt-in, real time only) holds a CPU latency request of 0 µs for the loop's
duration, so that idle CPUs poll instead of halting (:mod:`~rtdst.host.cpu_latency`);
what was granted is ``RunOutcome.cpu_idle``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np

from rtdst import interrupts
from rtdst.host import cpu_latency
from rtdst.host.memory import paused_gc, prefaulted
from rtdst.host.scheduling import realtime_priority
from rtdst.host.timing import timing_stats
from rtdst.interrupts import StopSignal, signal_name, stop_signals
from rtdst.lab.base import LabError, LimitExceeded
from rtdst.lab.stopping import ramp_values
from rtdst.realtime.watchdog import LabUnresponsive, Watchdog

#: periods between the clock's start and the first deadline
LEAD_PERIODS = 2.0


@dataclass(frozen=True)
class OverrunPolicy:
    """When a step counts as an overrun and how many are tolerated before the loop stops.

    ``threshold_periods``: a step overruns when it finishes more than this many periods after
    its deadline. ``max_overruns``: stop at the first overrun beyond this count (0: stop at the
    first); ``None`` never stops.
    """

    threshold_periods: float = 1.0
    max_overruns: int | None = 0


class Ramp(Protocol):
    """What the executive needs to stop the table: ``prepare(rate_hz)`` before the clock
    (allocate), ``commands()`` → the commands to send and a note, ``send(step, a)``."""

    def prepare(self, rate_hz: float) -> None: ...

    def commands(self) -> tuple[np.ndarray, str]: ...

    def send(self, step: int, a: float) -> None: ...


@dataclass
class RampDown:
    """The command ramped to zero after a stop (no knowledge of the table's limits; a test
    through a lab uses :class:`~rtdst.lab.stopping.LabStop`).

    ``send(step, a)`` sends one command (e.g. ``lab.safe_command``); ``last_command()`` is the
    last command sent; the ramp runs ``duration`` s at the loop rate, ``shape`` ``"cosine"``
    (smooth) or ``"linear"``, and always ends on exactly 0.
    """

    send: Callable[[int, float], None]
    last_command: Callable[[], float]
    duration: float = 0.5
    shape: Literal["linear", "cosine"] = "cosine"
    _weights: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    _out: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)

    def prepare(self, rate_hz: float) -> None:
        self._weights = ramp_values(1.0, max(1, round(self.duration * rate_hz)), self.shape)
        self._out = np.zeros_like(self._weights)

    def commands(self) -> tuple[np.ndarray, str]:
        try:
            start = float(self.last_command())
        except Exception as exc:  # the last command is unknown: still end at 0
            start, note = 0.0, f"last command unknown ({exc}); "
        else:
            note = ""
        if not math.isfinite(start):
            start = 0.0
        np.multiply(self._weights, start, out=self._out)
        return self._out, f"{note}table command ramped to zero"


@dataclass
class RunOutcome:
    """What a run did: steps completed, why it stopped, and its timing (µs arrays)."""

    steps_done: int
    n_steps: int
    stopped_because: str
    rate_hz: float
    realtime: bool
    compute_us: np.ndarray
    lateness_us: np.ndarray
    overruns: int
    elapsed_s: float
    ramp_commands: np.ndarray = field(default_factory=lambda: np.zeros(0))
    error: BaseException | None = None
    notes: list[str] = field(default_factory=list)
    cause: str = "completed"
    cpu_idle: str = "not asked"

    @property
    def completed(self) -> bool:
        return self.steps_done == self.n_steps and self.error is None

    @property
    def stats(self) -> dict[str, dict[str, float]]:
        return {"compute_us": timing_stats(self.compute_us),
                "lateness_us": timing_stats(self.lateness_us)}

    def timing_summary(self) -> dict[str, object]:
        """The ``"timing"`` block of a test summary (design §4)."""
        st = self.stats
        return {"rate_hz": self.rate_hz, "steps": self.steps_done, "realtime": self.realtime,
                "compute_us": st["compute_us"], "lateness_us": st["lateness_us"],
                "overruns": self.overruns, "stopped_because": self.stopped_because,
                "stop_cause": self.cause, "elapsed_s": self.elapsed_s,
                "cpu_idle": self.cpu_idle}

    def __str__(self) -> str:
        c = timing_stats(self.compute_us)
        return (f"{self.steps_done}/{self.n_steps} steps at {self.rate_hz:g} Hz "
                f"({'real time' if self.realtime else 'as fast as possible'}): "
                f"{self.stopped_because}; compute median {c['median']:.1f} µs, "
                f"p99.9 {c['p999']:.1f} µs, max {c['max']:.1f} µs; overruns {self.overruns}")


def _wait_until(deadline_ns: int, spin_ns: int) -> int:
    """Sleep until ``spin_ns`` before ``deadline_ns``, then spin; returns the time reached."""
    now = time.perf_counter_ns()
    remaining = deadline_ns - now
    if remaining > spin_ns:
        time.sleep((remaining - spin_ns) * 1e-9)
    now = time.perf_counter_ns()
    while now < deadline_ns:
        now = time.perf_counter_ns()
    return now


def stop_cause(error: BaseException | None) -> str:
    """The kind of stop an exception from a step means (selects the exit code, design §9.2)."""
    if error is None:
        return "completed"
    if isinstance(error, KeyboardInterrupt):
        return "signal"
    if isinstance(error, LabUnresponsive):
        return "watchdog"
    if isinstance(error, LimitExceeded):
        return "limit"
    if isinstance(error, LabError):
        return "lab"
    if isinstance(error, FloatingPointError):
        return "nonfinite"
    return "error"


@dataclass
class _Loop:
    """Where the loop of :func:`run_realtime` ended."""

    done: int = 0
    overruns: int = 0
    #: the clock's start (ns): step 0's release in real time
    t0: int = 0
    reason: str = "completed"
    cause: str = "completed"
    error: BaseException | None = None

    @property
    def aborted(self) -> bool:
        return self.cause != "completed"

    def stop(self, exc: BaseException, where: str, watchdog: Watchdog | None) -> None:
        self.cause = stop_cause(exc)
        if isinstance(exc, KeyboardInterrupt):
            interrupts.honour()  # this stop is the request's: what follows lets it finish
            self.reason = f"stopped by {signal_name(exc)} {where}"
            return
        self.error = exc
        text = watchdog.message if isinstance(exc, LabUnresponsive) and watchdog else str(exc)
        self.reason = f"{where.replace('at step', 'step')} raised {type(exc).__name__}: {text}"


def _run_steps(step_fn: Callable[[int], object], n_steps: int, period_ns: float,
               realtime: bool, policy: OverrunPolicy, spin_ns: int, t0: int,
               compute: np.ndarray, late: np.ndarray, beat: np.ndarray | None,
               watchdog: Watchdog | None) -> _Loop:
    """The fixed-rate loop itself; fills ``compute``/``late`` (µs) step by step."""
    perf = time.perf_counter_ns
    limit_ns = policy.threshold_periods * period_ns
    stop = interrupts.STOP  # the stop signals' record, read before every step
    loop = _Loop(t0=t0)
    try:
        for k in range(n_steps):
            if realtime:
                deadline = t0 + int(k * period_ns)
                start = _wait_until(deadline, spin_ns)
                if k == 0:
                    # the clock starts as step 0 is released: a late wake-up before the first
                    # step (a loaded host) shifts the schedule, it is no overrun (design §11.2)
                    t0 = deadline = loop.t0 = start
                lateness = start - deadline
            else:
                start = perf()
                lateness = 0
            if stop[0]:
                loop.stop(StopSignal(int(stop[0])), f"at step {k}", watchdog)
                return loop
            try:
                if beat is not None:
                    beat[1] = k
                    beat[0] = start
                step_fn(k)
                if beat is not None:
                    beat[0] = 0
            except (Exception, KeyboardInterrupt) as exc:
                if beat is not None:
                    beat[0] = 0
                loop.stop(exc, f"at step {k}", watchdog)
                return loop
            end = perf()
            compute[k] = (end - start) * 1e-3
            late[k] = lateness * 1e-3
            loop.done = k + 1
            if lateness + (end - start) > limit_ns:
                loop.overruns += 1
                if (realtime and policy.max_overruns is not None
                        and loop.overruns > policy.max_overruns):
                    loop.cause = "overrun"
                    loop.reason = (
                        f"overrun at step {k}: finished {(lateness + end - start) * 1e-6:.3f} "
                        f"ms after its deadline (limit {limit_ns * 1e-6:.3f} ms = "
                        f"{policy.threshold_periods:g} period(s)); overruns {loop.overruns} > "
                        f"{policy.max_overruns} allowed")
                    return loop
        if realtime:
            _wait_until(t0 + int(n_steps * period_ns), spin_ns)
    except KeyboardInterrupt as exc:  # SIGINT where Python's own handler is installed
        loop.stop(exc, f"after {loop.done} steps", watchdog)
    return loop


@contextmanager
def _loop_conditions(rt_priority: int | None,
                     notes: list[str]) -> Iterator[None]:
    """Garbage collector paused, real-time priority (opt-in), stop signals raised."""
    restore = realtime_priority(rt_priority, notes) if rt_priority is not None else None
    try:
        with paused_gc(), stop_signals():
            yield
    finally:
        if restore is not None:
            restore()


def run_realtime(step_fn: Callable[[int], object], n_steps: int, rate_hz: float, *,
                 realtime: bool = True, overrun: OverrunPolicy | None = None,
                 ramp: Ramp | None = None,
                 on_abort: Callable[[int, str], None] | None = None,
                 warmup: Callable[[], object] | None = None,
                 spin_us: float = 300.0, rt_priority: int | None = None,
                 watchdog_s: float | None = None,
                 finish: Callable[[], object] | None = None,
                 cpus_awake: bool = False,
                 on_start: Callable[[], object] | None = None) -> RunOutcome:
    """Run ``step_fn(0 … n_steps−1)`` at ``rate_hz`` on absolute deadlines (see module doc).

    ``warmup()`` runs before the clock starts; ``spin_us`` is the busy-wait before each
    deadline (sleep before that); the first deadline is :data:`LEAD_PERIODS` after the start;
    ``watchdog_s`` (``None``: no watchdog) stops a step, or a ramp command, that has not
    returned after that many seconds. ``finish()`` (e.g. closing the lab) runs at the end,
    still under the loop's priority: a network lab hears that the test ended at once, not
    after the process has gone back to ordinary scheduling (where, on a shared core, it may
    wait longer than the lab side's watchdog allows). ``cpus_awake``: idle CPUs poll while
    the loop runs in real time (design §11.11). ``on_start()`` runs last before the clock
    starts, after everything slow (say there that the test runs). A stop requested before
    then raises :class:`~rtdst.interrupts.StopSignal` (no step has run).
    """
    if n_steps < 0:
        raise ValueError(f"n_steps must be ≥ 0, got {n_steps}")
    if not (rate_hz > 0 and math.isfinite(rate_hz)):
        raise ValueError(f"rate_hz must be positive and finite, got {rate_hz}")
    policy = overrun if overrun is not None else OverrunPolicy()
    period_ns = 1e9 / rate_hz
    spin_ns = int(spin_us * 1e3)
    compute = prefaulted(n_steps)
    late = prefaulted(n_steps)
    if ramp is not None:
        ramp.prepare(rate_hz)
    if warmup is not None:
        warmup()
    notes: list[str] = []
    ramp_cmds = np.zeros(0)
    cpu_idle = "not asked"
    with ExitStack() as stack:
        if cpus_awake and realtime:
            cpu_idle = stack.enter_context(cpu_latency.cpus_awake())
        stack.enter_context(_loop_conditions(rt_priority, notes))
        dog = stack.enter_context(Watchdog(watchdog_s)) if watchdog_s is not None else None
        beat = dog.beat if dog is not None else None
        interrupts.check_stop()
        if on_start is not None:
            on_start()
        t0 = time.perf_counter_ns() + int(LEAD_PERIODS * period_ns)
        loop = _run_steps(step_fn, n_steps, period_ns, realtime, policy, spin_ns, t0,
                          compute, late, beat, dog)
        elapsed = (time.perf_counter_ns() - loop.t0) * 1e-9
        if loop.aborted and ramp is not None:
            ramp_cmds, ramp_note = _stop_table(ramp, loop.done, rate_hz, realtime, spin_ns,
                                               beat)
            loop.reason = f"{loop.reason}; {ramp_note}"
        if loop.aborted and interrupts.pending():  # a signal during another stop's ramp
            loop.reason += f"; {signal_name(StopSignal(interrupts.honour()))} during the stop"
        if loop.aborted and on_abort is not None:
            on_abort(loop.done, loop.reason)
        if finish is not None:
            finish()
    return RunOutcome(loop.done, n_steps, loop.reason, float(rate_hz), realtime,
                      compute[:loop.done].copy(), late[:loop.done].copy(), loop.overruns,
                      elapsed, ramp_cmds, loop.error, notes, loop.cause, cpu_idle)


def _stop_table(ramp: Ramp, first_step: int, rate_hz: float, realtime: bool, spin_ns: int,
                beat: np.ndarray | None) -> tuple[np.ndarray, str]:
    """Send the ramp's commands at the loop rate; returns the commands sent and a note."""
    try:
        values, note = ramp.commands()
    except Exception as exc:
        return np.zeros(0), f"table stop impossible: {type(exc).__name__}: {exc}"
    n = values.shape[0]
    period_ns = 1e9 / rate_hz
    t0 = time.perf_counter_ns() + int(period_ns)
    before = interrupts.ignored()
    with interrupts.phase("the table is ramping down to rest, the safe way out"):
        for i in range(n):  # a second signal does not cut the stop short
            if realtime:
                _wait_until(t0 + int(i * period_ns), spin_ns)
            if beat is not None:
                beat[1] = first_step + i
                beat[0] = time.perf_counter_ns()
            try:
                ramp.send(first_step + i, float(values[i]))
            except Exception as exc:
                if beat is not None:
                    beat[0] = 0
                return values[:i].copy(), (f"{note}; table stop interrupted after {i} of {n} "
                                           f"commands: {type(exc).__name__}: {exc}")
            if beat is not None:
                beat[0] = 0
    ignored = interrupts.ignored() - before
    if ignored:
        note += f" ({ignored} signal(s) ignored during the stop)"
    return values[:n].copy(), f"{note} ({n} commands over {n / rate_hz:.3g} s)"
