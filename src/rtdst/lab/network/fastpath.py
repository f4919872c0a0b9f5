"""The lab server's message path compiled (design §11.9): wait, read, decode, answer.

Between two controller ticks the real-time server (:mod:`~rtdst.lab.network.server`) waits in
one call of :func:`serve_until`, a numba kernel that calls libc (``ppoll``, ``recvmsg``,
``send``/``sendto``, ``clock_gettime``, ``setsockopt`` for ``TCP_QUICKACK`` after each TCP
read) through ctypes: over TCP a burst ``commitState,
setTrialResponse, getDaqResponse`` is read with its kernel receive stamp, decoded in place and
answered without returning to Python; over UDP each datagram is, once its source is the
client's (a message may come in datagrams of any size, gathered in the inbox; anything else,
:data:`ODD_DATAGRAM`, goes to Python: a stranger is refused with a message, a datagram too
long for the message ends the session). The kernel handles only the
ordinary messages — the ignored actions (open, setup, execute, commitState), a finite
``setTrialResponse`` and ``getDaqResponse`` — and hands everything else back to the Python path
*unconsumed*, at the front of the inbox: a garbled or unknown action, a non-finite command, the
single and matrix gets, DIE/shutdown, an end of stream, a read or send error, a signal, a
second client at the listener. The Python path then does exactly what it always did (its
messages, its faults), so the kernel changes the speed of the ordinary step and nothing else.

The bookkeeping of an update (:func:`record_update`: late updates, the predictor–corrector's
target) and of a reply (:func:`fill_reply`) are the same compiled functions on both paths.

Linux on a 64-bit machine only (the layout of ``struct msghdr``/``pollfd``/``cmsghdr``);
elsewhere :data:`AVAILABLE` is false and the server keeps its Python path.
"""

from __future__ import annotations

import ctypes
import os
import signal
import socket
import struct
import sys
from typing import NamedTuple

import numpy as np
from numba import njit, typeof

from rtdst.lab.network.channels import N_SOURCES, fill_daq, read_ctrl

#: the compiled path can run here
AVAILABLE = sys.platform == "linux" and struct.calcsize("P") == 8

# int64 session state shared by the Python path and the kernels: the messages', then the
# controller's (rtdst.lab.network.controller)
(HAVE, HAS_UPDATE, T_DEAD, T_UPDATE, UPDATES, LATE, TICKS_SINCE_UPDATE, N_GAPS, LATE_NS, ARRIVAL,
 SENT, TICK, DEADLINE, RESUMED, T_START, OVERRUNS, LAB_CODE, GAP, PHASE_SEEN, PHASE_REF,
 PHASE_SUM, PHASE_N, PHASE_SHIFT, DATAGRAM, ODD) = range(25)
N_STATE = 25
# float64 session state
TARGET, PREV_TARGET, START, COMMAND = range(4)
MAX_GAPS = 1000  # late gaps kept (ms)

# what serve_until returns
WAITED, FALLBACK, LISTENER, SEND_FAILED, ODD_DATAGRAM = 0, 1, 2, 3, 4

_SOL_SOCKET, _SCM_TIMESTAMPNS = 1, 35
_POLLIN = 1
_MSG_DONTWAIT = 0x40
_CLOCK_REALTIME, CLOCK_MONOTONIC = 0, 1
_IGNORED = (1.0, 2.0, 4.0, 5.0)  # open, setup, execute, commitState: nothing to do
_TFD_NONBLOCK_CLOEXEC, _TFD_TIMER_ABSTIME = 0o4000 | 0o2000000, 1
_IPPROTO_TCP, _TCP_QUICKACK = 6, 12


class Wire(NamedTuple):
    """A session's socket side (made once by :class:`CompiledPath`): ``fds`` a ``struct
    pollfd[4]`` as int32 pairs ``[fd, events | revents << 16]`` (the connection or UDP socket,
    the TCP listener, the tick timer, the signal wake-up pipe; negative fds absent),
    ``msghdr``/``iov``/``control``/``ts`` scratch for ``recvmsg`` and the clocks, ``addr``
    (int64[4]): empty for TCP; for UDP a ``sockaddr_in`` for each datagram's source, then the
    client's."""

    fds: np.ndarray
    msghdr: np.ndarray
    iov: np.ndarray
    control: np.ndarray
    ts: np.ndarray
    addr: np.ndarray


class Inbox(NamedTuple):
    """The session's inbox: its bytes ``raw`` (TCP ``_INBOX`` messages, UDP one and a spare
    byte) and their float64 view ``values``."""

    values: np.ndarray
    raw: np.ndarray


class SessionState(NamedTuple):
    """The session's state shared with Python: int64 ``ist`` and float64 ``fst`` (the
    slots above) and the late gaps ``gaps`` (ms)."""

    ist: np.ndarray
    fst: np.ndarray
    gaps: np.ndarray


class ChannelArrays(NamedTuple):
    """The resolved channel map (:class:`~rtdst.lab.network.channels.ChannelMap`) and the
    vectors it maps between: the ctrl sources ``src`` (SI) read through ``ctrl_code``/
    ``ctrl_factor``; the reply ``tx`` filled from the readings ``ext`` through ``daq_dest``/
    ``daq_factor``."""

    src: np.ndarray
    ctrl_code: np.ndarray
    ctrl_factor: np.ndarray
    tx: np.ndarray
    ext: np.ndarray
    daq_dest: np.ndarray
    daq_factor: np.ndarray


def _libc_functions():
    libc = ctypes.CDLL(None)
    size, ssize = ctypes.c_size_t, ctypes.c_ssize_t
    spec = {"ppoll": ([size, ctypes.c_ulong, size, size], ctypes.c_int),
            "recvmsg": ([ctypes.c_int, size, ctypes.c_int], ssize),
            "send": ([ctypes.c_int, size, size, ctypes.c_int], ssize),
            "sendto": ([ctypes.c_int, size, size, ctypes.c_int, size, ctypes.c_uint], ssize),
            "clock_gettime": ([ctypes.c_int, size], ctypes.c_int),
            "read": ([ctypes.c_int, size, size], ssize),
            "timerfd_create": ([ctypes.c_int, ctypes.c_int], ctypes.c_int),
            "timerfd_settime": ([ctypes.c_int, ctypes.c_int, size, size], ctypes.c_int),
            "setsockopt": ([ctypes.c_int, ctypes.c_int, ctypes.c_int, size, ctypes.c_uint],
                           ctypes.c_int)}
    out = []
    for name, (argtypes, restype) in spec.items():  # pointers passed as addresses (size_t)
        f = getattr(libc, name)
        f.argtypes, f.restype = argtypes, restype
        out.append(f)
    return out


if AVAILABLE:
    (_ppoll, _recvmsg, _send, _sendto, _clock_gettime, _read, _timerfd_create,
     _timerfd_settime, _setsockopt) = _libc_functions()


@njit(cache=True, nogil=True)
def arrival_from_stamp(stamp_ns: int, wall_minus_perf: int, now: int, not_before: int) -> int:
    """A kernel receive stamp (CLOCK_REALTIME, ns) on the performance counter's scale; ``now``
    when it is absent (``stamp_ns`` 0), in the future, or over 1 ms before ``not_before`` (a
    step of the wall clock), else not before ``not_before`` (design §11.3)."""
    if stamp_ns == 0:
        return now
    at = stamp_ns - wall_minus_perf
    if not_before - 1_000_000 <= at <= now:
        return max(at, not_before)
    return now


@njit(cache=True, nogil=True)
def record_update(ist: np.ndarray, fst: np.ndarray, gaps: np.ndarray, a: float, now: int,
                  realtime: bool) -> None:
    """Update ``a`` received at ``now``: counted late when it came more than ``LATE_NS`` after
    the previous one or the reply it waited for (the later); the corrector starts from the
    command where the table is."""
    if ist[HAS_UPDATE] and realtime:
        gap = now - ist[T_DEAD]
        if gap > ist[LATE_NS]:
            ist[LATE] += 1
            if ist[N_GAPS] < gaps.size:
                gaps[ist[N_GAPS]] = round(gap * 1e-6, 3)
                ist[N_GAPS] += 1
    ist[T_UPDATE] = now
    ist[T_DEAD] = now
    ist[UPDATES] += 1
    fst[PREV_TARGET] = fst[TARGET] if ist[HAS_UPDATE] else a
    fst[TARGET] = a
    fst[START] = fst[COMMAND]
    ist[TICKS_SINCE_UPDATE] = 0
    ist[HAS_UPDATE] = 1


@njit(cache=True, nogil=True)
def fill_reply(tx: np.ndarray, ext: np.ndarray, dest: np.ndarray, factor: np.ndarray,
               keep_start: int, keep_stop: int) -> None:
    """The reply to a get: the DAQ vector, zero outside ``[keep_start, keep_stop)`` (a single
    get keeps its own slot; a matrix get keeps none)."""
    fill_daq(tx, ext, dest, factor)
    for i in range(keep_start):
        tx[i] = 0.0
    for i in range(keep_stop, tx.size):
        tx[i] = 0.0


# the kernels that call libc hold ctypes function pointers: numba cannot cache them on disk,
# they are compiled when the server starts (fastpath.warmup, before it listens)
@njit(nogil=True)
def now_ns(clock: int, ts: np.ndarray) -> int:
    """``clock_gettime(clock)`` in ns (``ts`` a 2-slot int64 scratch)."""
    _clock_gettime(clock, ts.ctypes.data)
    return ts[0] * 1_000_000_000 + ts[1]


@njit(nogil=True)
def serve_until(deadline: int, nb: int, wire: Wire, box: Inbox, state: SessionState,
                chan: ChannelArrays) -> int:
    """Serve ordinary messages of ``nb`` bytes on ``wire.fds[0]`` until ``deadline``
    (perf-counter ns; returns :data:`WAITED`; a deadline passed: what is there now, without
    waiting), or hand back to Python (:data:`FALLBACK`: the message at the front of the
    inbox, ``ist[HAVE]`` bytes there, came at ``ist[ARRIVAL]``; :data:`LISTENER`: a client at
    the listener ``fds[2]``; :data:`SEND_FAILED`: the reply's first ``ist[SENT]`` bytes went
    out; :data:`ODD_DATAGRAM`: a datagram of ``ist[ODD]`` bytes from another address or too
    long for the message begun (``ist[HAVE]`` bytes of it in), read and not handled, its
    source ``addr[:2]``). Over UDP a message may come in several datagrams, gathered in the
    inbox; the reply goes out in datagrams of the size the client's message began with
    (``ist[DATAGRAM]``); replies go to the client's address (``addr[2:]``), and a datagram
    from elsewhere is not the client's.

    With the tick timer (``fds[4]``, a periodic timerfd expiring at every ``deadline`` the
    caller waits for) a wait sleeps, without a timeout of its own, until a message or the
    timer's expiry (which returns :data:`WAITED`): no timer is armed and cancelled for each
    message (design §11.10). The signal wake-up pipe ``fds[6]`` (Python writes a byte there at
    every signal) makes a signal that came while the kernel was not waiting still hand back
    to Python (:data:`FALLBACK`)."""
    fds, msghdr, iov, control, ts, addr = (wire.fds, wire.msghdr, wire.iov, wire.control,
                                           wire.ts, wire.addr)
    inbox, inbox_bytes = box.values, box.raw
    ist, fst, gaps = state.ist, state.fst, state.gaps
    src, tx = chan.src, chan.tx
    nd = nb // 8
    cap = inbox_bytes.size
    udp = addr.size == 4
    fds_p = fds.ctypes.data
    tsp = ts.ctypes.data
    nfds = fds.size // 2
    timer = fds[4] >= 0
    msghdr[2] = iov.ctypes.data
    msghdr[3] = 1
    msghdr[4] = control.ctypes.data
    while True:
        left = max(deadline - now_ns(CLOCK_MONOTONIC, ts), 0)  # past: one look, no wait
        ts[0] = left // 1_000_000_000
        ts[1] = left % 1_000_000_000
        for i in range(nfds):
            fds[2 * i + 1] = _POLLIN
        r = _ppoll(fds_p, nfds, 0 if timer and left > 0 else tsp, 0)  # 0: no timeout
        if r < 0:  # a signal: Python's handler runs on the way back
            ist[ARRIVAL] = now_ns(CLOCK_MONOTONIC, ts)
            return FALLBACK
        if nfds > 3 and fds[7] >> 16 != 0:  # a signal came while the kernel ran (design §9.3)
            _read(fds[6], ts.ctypes.data, 8)  # drained; Python's handler runs on the way back
            ist[ARRIVAL] = now_ns(CLOCK_MONOTONIC, ts)
            return FALLBACK
        if timer and fds[5] >> 16 != 0:  # the tick is due (messages wait for the next look)
            _read(fds[4], ts.ctypes.data, 8)
            return WAITED
        if r == 0:
            if left == 0:
                return WAITED
            continue
        if fds[3] >> 16 != 0:
            return LISTENER
        if fds[1] >> 16 == 0:
            continue
        have = ist[HAVE]
        iov[0] = inbox_bytes.ctypes.data + have
        iov[1] = cap - have
        if udp:
            msghdr[0] = addr.ctypes.data  # the source of the datagram
            msghdr[1] = 16
        msghdr[5] = control.size * 8
        msghdr[6] = 0
        n = _recvmsg(fds[0], msghdr.ctypes.data, _MSG_DONTWAIT)
        if n > 0 and not udp:  # ACK at once, re-armed: Linux clears it (design §11.1)
            ts[0] = 1
            _setsockopt(fds[0], _IPPROTO_TCP, _TCP_QUICKACK, tsp, 4)
        now = now_ns(CLOCK_MONOTONIC, ts)
        stamp = 0
        if n > 0 and msghdr[5] >= 32 and control[1] == _SOL_SOCKET + (_SCM_TIMESTAMPNS << 32):
            stamp = control[2] * 1_000_000_000 + control[3]
        ist[ARRIVAL] = arrival_from_stamp(stamp, now_ns(_CLOCK_REALTIME, ts) - now, now,
                                          ist[T_DEAD])
        if n <= 0:  # end of stream, reset, nothing after all: the Python path says which
            return FALLBACK
        if udp:  # a message may come in datagrams of any size (design §11.1)
            if have + n > nb or addr[0] != addr[2] or addr[1] != addr[3]:
                ist[ODD] = n
                return ODD_DATAGRAM
            if have == 0:
                ist[DATAGRAM] = n  # the client's datagram size: the replies' too
        have += n
        ist[HAVE] = have
        if have < nb:
            continue
        k = 0
        while (k + 1) * nb <= have:
            values = inbox[k * nd:(k + 1) * nd]
            action = values[0]
            if action == 3.0:
                read_ctrl(values, chan.ctrl_code, chan.ctrl_factor, src)
                if not np.isfinite(src[2]):
                    break
                record_update(ist, fst, gaps, src[2], ist[ARRIVAL], True)
            elif action == 6.0:
                fill_reply(tx, chan.ext, chan.daq_dest, chan.daq_factor, 0, tx.size)
                sent = 0
                if udp:  # in the client's datagram size, each whole or not at all
                    dg = ist[DATAGRAM] if ist[DATAGRAM] > 0 else nb
                    while sent < nb:
                        m = min(dg, nb - sent)
                        if _sendto(fds[0], tx.ctypes.data + sent, m, 0,
                                   addr.ctypes.data + 16, 16) != m:
                            break
                        sent += m
                else:
                    while sent < nb:
                        s = _send(fds[0], tx.ctypes.data + sent, nb - sent, 0)
                        if s <= 0:
                            break
                        sent += s
                ist[T_DEAD] = now_ns(CLOCK_MONOTONIC, ts)
                if sent < nb:
                    ist[SENT] = sent
                    k += 1
                    _shift(inbox_bytes, k * nb, have, ist)
                    return SEND_FAILED
            elif action not in _IGNORED:
                break
            k += 1
        _shift(inbox_bytes, k * nb, have, ist)
        if ist[HAVE] >= nb:
            return FALLBACK


@njit(cache=True, nogil=True)
def _shift(inbox_bytes: np.ndarray, used: int, have: int, ist: np.ndarray) -> None:
    """Drop the first ``used`` bytes of the inbox (keep the rest at its front)."""
    if used:
        for i in range(have - used):
            inbox_bytes[i] = inbox_bytes[used + i]
    ist[HAVE] = have - used


@njit(nogil=True)
def rearm_ticks(fds: np.ndarray, first_ns: int, period_ns: int, ts: np.ndarray) -> bool:
    """The tick timer ``fds[4]`` (if any) moved to expire at ``first_ns`` and every
    ``period_ns`` after (``ts[2:6]`` its itimerspec); whether it worked."""
    if fds[4] < 0:
        return True
    ts[2] = period_ns // 1_000_000_000
    ts[3] = period_ns % 1_000_000_000
    ts[4] = first_ns // 1_000_000_000
    ts[5] = first_ns % 1_000_000_000
    return _timerfd_settime(fds[4], _TFD_TIMER_ABSTIME, ts.ctypes.data + 16, 0) == 0


class CompiledPath:
    """The scratch a session's :func:`serve_until` needs, made once per session: for TCP the
    connection and the listener, for UDP the socket and the client's address ``peer``."""

    def __init__(self, conn_fd: int, listener_fd: int | None,
                 peer: tuple[str, int] | None = None) -> None:
        self.fds = np.array([conn_fd, 0, -1 if listener_fd is None else listener_fd, 0, -1, 0,
                             -1, 0], np.int32)
        self._wakeup: tuple[int, int, int] | None = None  # pipe ends, the previous wake-up fd
        self.msghdr = np.zeros(7, np.int64)
        self.iov = np.zeros(2, np.int64)
        self.control = np.zeros(8, np.int64)
        self.ts = np.zeros(6, np.int64)  # a timespec, then an itimerspec (rearm_ticks)
        self.addr = np.zeros(0 if peer is None else 4, np.int64)
        if peer is not None:
            self.addr[2:] = np.frombuffer(sockaddr_in(*peer), np.int64)
        self.wire = Wire(self.fds, self.msghdr, self.iov, self.control, self.ts, self.addr)

    def arm_ticks(self, first_ns: int, period_ns: int) -> None:
        """The tick timer: a timerfd expiring at ``first_ns`` (CLOCK_MONOTONIC, the
        performance counter's clock) and every ``period_ns`` after, on absolute times."""
        self._close_timer()
        fd = _timerfd_create(CLOCK_MONOTONIC, _TFD_NONBLOCK_CLOEXEC)
        if fd < 0:
            raise OSError(ctypes.get_errno(), "timerfd_create failed")
        self.fds[4] = fd
        if not rearm_ticks(self.fds, first_ns, period_ns, self.ts):
            self._close_timer()
            raise OSError(ctypes.get_errno(), "timerfd_settime failed")

    def watch_signals(self) -> bool:
        """Signals wake the kernel (``fds[6]``): the read end of a pipe that Python's signal
        handling writes to (``signal.set_wakeup_fd``) while the session runs. Only the main
        thread can; elsewhere nothing changes and ``False`` is returned."""
        if self._wakeup is not None:
            return True
        r, w = os.pipe2(os.O_NONBLOCK | os.O_CLOEXEC)
        try:
            old = signal.set_wakeup_fd(w, warn_on_full_buffer=False)
        except ValueError:  # not the main thread
            os.close(r)
            os.close(w)
            return False
        self._wakeup = (r, w, old)
        self.fds[6] = r
        return True

    def _close_timer(self) -> None:
        if self.fds[4] >= 0:
            os.close(int(self.fds[4]))
            self.fds[4] = -1

    def close(self) -> None:
        """Release the tick timer and the signal wake-up (idempotent)."""
        self._close_timer()
        if self._wakeup is not None:
            r, w, old = self._wakeup
            self._wakeup = None
            self.fds[6] = -1
            try:
                signal.set_wakeup_fd(old, warn_on_full_buffer=False)
            except ValueError:  # pragma: no cover - closed from another thread
                pass
            os.close(r)
            os.close(w)

    def source(self) -> tuple[str, int]:
        """The source ``(host, port)`` of the last datagram (UDP)."""
        raw = self.addr[:2].tobytes()
        return socket.inet_ntoa(raw[4:8]), int.from_bytes(raw[2:4], "big")


def entry(kernel, *args):
    """``kernel``'s compiled entry for the types of ``args``: a call from Python then skips
    numba's type dispatch, which for named tuples of arrays costs more than the call itself
    (design §10.7); compiled here if it was not yet."""
    return kernel.compile(tuple(typeof(a) for a in args))


def sockaddr_in(host: str, port: int) -> bytes:
    """Linux's ``struct sockaddr_in`` (16 bytes) of an IPv4 ``(host, port)``."""
    return struct.pack("=H", socket.AF_INET) + struct.pack("!H4s", port,
                                                          socket.inet_aton(host)) + bytes(8)


def warmup() -> None:
    """Compile the kernels on a socket pair (before any clock runs), TCP's and UDP's."""
    a, b = socket.socketpair()
    try:
        nb = 16
        buf = np.zeros(4 * nb, np.uint8)
        ist = np.zeros(N_STATE, np.int64)
        code = np.zeros(1, np.int64)
        for peer in (None, ("127.0.0.1", 9)):
            path = CompiledPath(b.fileno(), None, peer)
            a.send(np.array([3.0, 0.0]).tobytes())
            serve_until(0, nb, path.wire, Inbox(buf.view(np.float64), buf),
                        SessionState(ist, np.zeros(4), np.zeros(MAX_GAPS)),
                        ChannelArrays(np.zeros(N_SOURCES), code, np.ones(1), np.zeros(2),
                                      np.zeros(3), code, np.ones(1)))
            rearm_ticks(path.fds, 0, 1, path.ts)  # no timer here: compiled, nothing armed
        arrival_from_stamp(0, 0, 0, 0)
        record_update(ist, np.zeros(4), np.zeros(1), 0.0, 0, False)
        fill_reply(np.zeros(2), np.zeros(3), code, np.ones(1), 0, 2)
    finally:
        a.close()
        b.close()
