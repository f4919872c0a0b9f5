"""Stop signals: SIGINT, SIGTERM and SIGHUP all stop a command the same way (design §9.3).

A real-time test must ramp the table down and write its file whatever ends it: Ctrl-C
(SIGINT), a ``kill`` or a scheduler's stop (SIGTERM), or a closed terminal (SIGHUP).

The handler never raises: Python runs it between two bytecodes of whatever the main thread
is doing — inside llvmlite's ctypes callbacks while numba compiles or loads a kernel, for
instance, where an exception is printed and swallowed and the command runs on. It only
records the request (:data:`STOP`, the signal's number) and returns. Each phase of a command
looks at it at its own *safe points* — :func:`check_stop` raises :class:`StopSignal` there,
from known Python code — and the real-time loop reads :data:`STOP` before every step.

- :func:`stop_signals` — while active (main thread only), the three signals are recorded;
  nested uses share one request.
- :func:`honour` — the phase that took the request up (the loop stops, the table ramps
  down) says so: later safe points let that stop finish, and the command's exit code is the
  stop's.
- :func:`phase` / :func:`deferred_signals` — a phase that must finish once begun (the
  ramp-down, a file write): a signal inside is noted with a message and acted on after it;
  a repeated one is ignored with a message (SIGKILL still ends the process).

Outside the main thread :func:`stop_signals` is a no-op (Python runs signal handlers in the
main thread only); :func:`check_stop` works in any thread.
"""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType
from typing import TypeVar

import numpy as np

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

STOP = np.zeros(1, dtype=np.int64)
"""The number of the first stop signal of the running command, 0 while none came."""

_state: dict[str, object] = {"depth": 0, "honoured": False, "phase": "", "ignored": 0,
                             "old": {}}

T = TypeVar("T")


class StopSignal(KeyboardInterrupt):
    """A stop signal (SIGINT, SIGTERM, SIGHUP) received; ``signum`` says which."""

    def __init__(self, signum: int) -> None:
        self.signum = int(signum)
        super().__init__(f"{signal.Signals(signum).name} received")

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name


def signal_name(exc: BaseException) -> str:
    """``SIGTERM``, ``SIGHUP`` or ``SIGINT`` for a ``KeyboardInterrupt``."""
    return exc.name if isinstance(exc, StopSignal) else "SIGINT"


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def _say(text: str) -> None:
    """One line on stderr by a single ``write`` (a buffered stream may be mid-write)."""
    try:
        os.write(2, text.encode())
    except OSError:  # stderr closed: the request still counts
        pass


def request_stop(signum: int, frame: FrameType | None = None) -> None:
    """The stop signals' handler: record the request and return — it never raises."""
    try:
        name = signal.Signals(signum).name
    except ValueError:
        name = f"signal {signum}"
    phase = str(_state["phase"])
    if STOP[0] == 0:
        STOP[0] = signum
        if phase:
            _say(f"rtdst: {name}: {phase} first, then the command stops\n")
        return
    _state["ignored"] = int(_state["ignored"]) + 1  # type: ignore[call-overload]
    _say(f"rtdst: {name} ignored: {phase or 'the command is already stopping'} "
         "(SIGKILL would cut it short)\n")


def stop_requested() -> int:
    """The signal number of the stop requested, 0 if none."""
    return int(STOP[0])


def pending() -> int:
    """The signal number of a stop requested and not yet taken up by a phase, else 0."""
    return 0 if _state["honoured"] else int(STOP[0])


def check_stop() -> None:
    """A safe point: raise :class:`StopSignal` if a stop was requested and no phase has
    taken it up yet."""
    signum = pending()
    if signum:
        raise StopSignal(signum)


def honour() -> int:
    """The running phase takes the requested stop up; returns its signal number."""
    _state["honoured"] = True
    return int(STOP[0])


def ignored() -> int:
    """How many repeated stop signals were ignored so far in this command."""
    return int(_state["ignored"])  # type: ignore[call-overload]


@contextmanager
def stop_signals() -> Iterator[None]:
    """The three stop signals recorded (:func:`request_stop`) inside the block; the previous
    handlers are restored afterwards. The outermost block starts with no request."""
    if not _in_main_thread():
        yield
        return
    depth = int(_state["depth"])  # type: ignore[call-overload]
    if depth == 0:
        STOP[0] = 0
        _state.update(honoured=False, ignored=0, phase="",
                      old={s: signal.signal(s, request_stop) for s in STOP_SIGNALS})
    _state["depth"] = depth + 1
    try:
        yield
    finally:
        _state["depth"] = depth
        if depth == 0:
            for s, handler in dict(_state["old"]).items():  # type: ignore[call-overload]
                signal.signal(s, handler)


@contextmanager
def phase(what: str) -> Iterator[None]:
    """A phase that must finish once begun (``what`` it is, for the messages): a signal
    inside is recorded with a message saying it is acted on after; a repeated one is
    ignored with a message. The caller decides what a request means afterwards."""
    before = _state["phase"]
    _state["phase"] = what
    try:
        yield
    finally:
        _state["phase"] = before


@contextmanager
def deferred_signals(what: str = "the file is being written") -> Iterator[None]:
    """:func:`phase` ``what`` with the stop signals recorded; a stop requested meanwhile is
    raised once it is done (unless a phase has taken the stop up already)."""
    if not _in_main_thread():
        yield
        return
    with stop_signals():
        with phase(what):
            yield
        check_stop()


def interruptible(work: Callable[[], T], poll_s: float = 0.02) -> T:
    """``work()`` in a helper thread while this one waits at safe points: a stop during a
    long call into compiled or foreign code (a numba compilation) ends the command within
    ``poll_s`` instead of after it. The abandoned thread is a daemon and finishes alone."""
    if not _in_main_thread() or not _state["depth"]:
        return work()
    out: list[T] = []
    failure: list[BaseException] = []

    def run() -> None:
        try:
            out.append(work())
        except BaseException as exc:  # handed to the waiting thread
            failure.append(exc)

    helper = threading.Thread(target=run, name="rtdst-interruptible", daemon=True)
    helper.start()
    while helper.is_alive():
        check_stop()
        helper.join(poll_s)
    check_stop()
    if failure:
        raise failure[0]
    return out[0]
