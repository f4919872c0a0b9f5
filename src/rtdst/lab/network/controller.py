"""The lab server's controller tick: predictor–corrector, watchdog, record (design §11.3, §11.9).

One controller tick of the real-time server is :func:`controller_tick` (the clock, the
dead-man watchdog and the predictor–corrector's command) followed by the lab's step and the
record row (:func:`record_row`). Both are compiled and shared by the two ways the server
runs its loop:

- for any :class:`~rtdst.lab.base.Lab` the loop is Python: the tick's command goes through
  ``Lab.command`` (its limit check, the lab's own ``_command``);
- for the :class:`~rtdst.lab.virtual.VirtualLab` (TCP or UDP) the whole loop is one numba kernel,
  :func:`control_virtual`: it waits and answers in :func:`~rtdst.lab.network.fastpath.
  serve_until`, and at each tick checks the limits (:func:`~rtdst.lab.base.limit_check`, as
  ``Lab.command`` does), steps the virtual lab's kernel and writes the row, without returning
  to Python. It hands back for what the Python path does (a message it does not handle, a
  second client, a failed send), a full record block, a watchdog, a limit or a failed
  specimen step; the server then does exactly what its Python loop would, and goes on.

So a message that arrives during a tick waits for a compiled tick (a few µs) instead of a
Python one (20–30 µs), and the Python interpreter is off the lab's hot path altogether.
Once per session both loops phase the tick grid to the updates (:func:`phase_to_updates`,
design §11.12), so that on a shared core no round trip meets a tick's timer wake-up.

The state lives in the session's arrays: the int64 ``ist`` (slots of
:mod:`~rtdst.lab.network.fastpath`, and the controller's below), the float64 ``fst``, the
int64 parameters ``ctl`` (:func:`parameters`) and the record's position ``pos``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from rtdst import status
from rtdst.lab.base import limit_check
from rtdst.lab.network import fastpath
from rtdst.lab.network.channels import N_SOURCES
from rtdst.lab.network.fastpath import (
    CLOCK_MONOTONIC,
    COMMAND,
    DEADLINE,
    GAP,
    HAS_UPDATE,
    LAB_CODE,
    OVERRUNS,
    PHASE_N,
    PHASE_REF,
    PHASE_SEEN,
    PHASE_SHIFT,
    PHASE_SUM,
    PREV_TARGET,
    RESUMED,
    START,
    T_DEAD,
    T_START,
    T_UPDATE,
    TARGET,
    TICK,
    TICKS_SINCE_UPDATE,
    UPDATES,
    WAITED,
    ChannelArrays,
    Inbox,
    SessionState,
    Wire,
    now_ns,
    rearm_ticks,
    serve_until,
)
from rtdst.lab.virtual import DT_SLOT, ROCK_SLOT, VirtualLabArrays, virtual_lab_step

# the controller's parameters (int64 ``ctl``)
PERIOD, BUDGET, FIRST, SPIN, NPER, ROCK = range(6)
N_PARAMETERS = 6
# the phase of a row
WAITING, CORRECTOR, PREDICTOR, RAMP = 0, 1, 2, 3
# what controller_tick and control_virtual return besides serve_until's codes (after them)
TICKED, NO_FIRST_UPDATE, WATCHDOG, LIMIT, LAB_FAILED, BLOCK_FULL = range(
    fastpath.ODD_DATAGRAM + 1, fastpath.ODD_DATAGRAM + 7)
TOUCH = 512  # float64 per page: one page of the spare record block touched per row
# the updates whose arrival phases the clock (design §11.12): not the first ones (the first
# command goes before the numerical side's clock starts)
PHASE_FIRST, PHASE_LAST = 3, 10


class RecordBlock(NamedTuple):
    """Where the compiled loop writes its rows: the record's current ``block``, its
    position ``pos`` (rows so far, the spare's next page) and the ``spare`` block (flat)."""

    block: np.ndarray
    pos: np.ndarray
    spare: np.ndarray


class VirtualSide(NamedTuple):
    """The virtual lab as the compiled loop steps it: its kernel arrays ``lab``, its
    ``limits`` and reference motion ``ref`` (:func:`~rtdst.lab.base.limit_check`), its storey
    shears ``shear`` (a view); the specimen's ``weights`` and rigid-body ``mass`` at the base
    (:class:`~rtdst.lab.network.channels.BaseInertia`)."""

    lab: VirtualLabArrays
    limits: np.ndarray
    ref: np.ndarray
    shear: np.ndarray
    weights: np.ndarray
    mass: np.ndarray


def parameters(period_ns: int, budget_ns: int, first_ns: int, spin_ns: int, nper: int,
               rocking: bool) -> np.ndarray:
    """``ctl``: the tick ``period_ns``, the watchdog's ``budget_ns``, the wait for the first
    update ``first_ns``, the spin before a tick ``spin_ns``, ticks per loop period ``nper``,
    and whether each tick passes the update's rocking to the lab."""
    ctl = np.zeros(N_PARAMETERS, np.int64)
    ctl[PERIOD], ctl[BUDGET], ctl[FIRST], ctl[SPIN] = period_ns, budget_ns, first_ns, spin_ns
    ctl[NPER], ctl[ROCK] = nper, int(rocking)
    return ctl


def start(ist: np.ndarray, ctl: np.ndarray, now: int) -> None:
    """The clock starts at ``now``: first tick one period later (its phase not yet set)."""
    ist[T_START] = now
    ist[DEADLINE] = now + ctl[PERIOD]
    ist[RESUMED] = 0
    ist[PHASE_SEEN] = ist[PHASE_REF] = ist[PHASE_SUM] = ist[PHASE_N] = ist[PHASE_SHIFT] = 0


@njit(cache=True, nogil=True)
def controller_tick(ist: np.ndarray, fst: np.ndarray, ctl: np.ndarray, now: int
                    ) -> tuple[int, float, int]:
    """The tick due at ``ist[DEADLINE] ≤ now``: ``(TICKED, command, phase)``, or
    ``(NO_FIRST_UPDATE | WATCHDOG, 0, 0)`` (the gap in ``ist[GAP]``).

    A tick more than a period late is this process's own stall (counted; the client could not
    answer meanwhile either). The watchdog's budget runs from the last update, the reply it
    waited for, or the end of that stall, whichever is latest. The command: over the ``nper``
    ticks after an update the corrector goes from where the table is to the update; after
    that the predictor goes on along the last slope for one more period, then holds."""
    period = ctl[PERIOD]
    if now - ist[DEADLINE] > period:
        ist[OVERRUNS] += 1
        ist[RESUMED] = now
    ist[DEADLINE] += period
    if not ist[HAS_UPDATE]:
        if now - ist[T_START] > ctl[FIRST]:
            return NO_FIRST_UPDATE, 0.0, WAITING
        return TICKED, 0.0, WAITING
    gap = now - max(ist[T_DEAD], ist[RESUMED])
    if gap > ctl[BUDGET]:
        ist[GAP] = gap
        return WATCHDOG, 0.0, WAITING
    ist[TICKS_SINCE_UPDATE] += 1
    m = ist[TICKS_SINCE_UPDATE]
    nper = ctl[NPER]
    target = fst[TARGET]
    if m <= nper:
        return TICKED, fst[START] + (m / nper) * (target - fst[START]), CORRECTOR
    ahead = min(m - nper, nper) / nper
    return TICKED, target + ahead * (target - fst[PREV_TARGET]), PREDICTOR


@njit(cache=True, nogil=True)
def phase_to_updates(ist: np.ndarray, ctl: np.ndarray) -> bool:
    """After a tick: once, the clock's phase set so that updates arrive mid-way between ticks
    (design §11.12). The arrival of each update ``PHASE_FIRST … PHASE_LAST`` (its kernel
    stamp) is taken modulo the tick period, unwrapped about the first; after the last, the
    tick grid (``T_START``, ``DEADLINE``) moves by less than half a period so that their mean
    falls half a period after a tick (the shift in ``ist[PHASE_SHIFT]``). Returns True when it
    moved (the caller re-arms its tick timer)."""
    if ist[PHASE_N] < 0 or ist[UPDATES] == ist[PHASE_SEEN] or ist[UPDATES] < PHASE_FIRST:
        return False
    ist[PHASE_SEEN] = ist[UPDATES]
    period = ctl[PERIOD]
    half = period // 2
    p = (ist[T_UPDATE] - ist[T_START]) % period
    if ist[PHASE_N] == 0:
        ist[PHASE_REF] = p
    ist[PHASE_SUM] += (p - ist[PHASE_REF] + half) % period - half
    ist[PHASE_N] += 1
    if ist[UPDATES] < PHASE_LAST:
        return False
    mean = ist[PHASE_REF] + ist[PHASE_SUM] // ist[PHASE_N]
    shift = mean % period - half
    ist[T_START] += shift
    ist[DEADLINE] += shift
    ist[PHASE_SHIFT] = shift
    ist[PHASE_N] = -1
    return True


@njit(cache=True, nogil=True)
def take_readings(ext: np.ndarray, buffer: np.ndarray, shear: np.ndarray, weights: np.ndarray,
                  mass: np.ndarray, command: float, rocking: float, t: float) -> None:
    """``ext = [measurement buffer, storey shears (if any), t, base shear, base moment]``:
    the base shear and moment ``weights @ a_floor`` less the rigid-body inertia ``mass @
    [command, rocking]`` of the commanded base motion (design §11.13)."""
    nb = buffer.size
    for i in range(nb):
        ext[i] = buffer[i]
    for i in range(shear.size):
        ext[nb + i] = shear[i]
    n = weights.shape[1]
    k = ext.size - 3
    ext[k] = t
    for r in range(2):
        f = -mass[r, 0] * command - mass[r, 1] * rocking
        for i in range(n):
            f += weights[r, i] * buffer[i]
        ext[k + 1 + r] = f


@njit(cache=True, nogil=True)
def record_row(block: np.ndarray, pos: np.ndarray, spare: np.ndarray, t: float,
               target: float, command: float, phase: int, readings: np.ndarray) -> bool:
    """Row ``[t, target, command, phase, readings…]`` at ``pos[0]`` (rows so far) in the
    current ``block``; one page more of the ``spare`` block (flat) touched (``pos[1]``), so
    that the next block's pages are mapped before the loop writes them. Returns whether the
    block is now full (the next row goes to the spare)."""
    rows = block.shape[0]
    i = pos[0] % rows
    block[i, 0] = t
    block[i, 1] = target
    block[i, 2] = command
    block[i, 3] = phase
    for j in range(block.shape[1] - 4):
        block[i, 4 + j] = readings[j]
    pos[0] += 1
    if pos[1] < spare.size:
        spare[pos[1]] = 0.0
        pos[1] += TOUCH
    return pos[0] % rows == 0


@njit(nogil=True)
def control_virtual(nb: int, wire: Wire, box: Inbox, state: SessionState,
                    chan: ChannelArrays, ctl: np.ndarray, side: VirtualSide,
                    record: RecordBlock) -> int:
    """The real-time controller loop with the virtual lab, compiled (module docstring), until
    something for Python: a code of :func:`~rtdst.lab.network.fastpath.serve_until` other
    than ``WAITED``, ``NO_FIRST_UPDATE``/``WATCHDOG`` (:func:`controller_tick`), ``LIMIT``
    (``ist[LAB_CODE]`` the limit check's code, ``ref[3:5]`` value and bound), ``LAB_FAILED``
    (``ist[LAB_CODE]`` the specimen's status), ``BLOCK_FULL`` (the record's block). Arguments:
    those of ``serve_until`` but the deadline, then ``ctl``, the virtual lab and the record."""
    ist, fst, src, ext = state.ist, state.fst, chan.src, chan.ext
    fds, ts = wire.fds, wire.ts
    lab = side.lab
    dt = lab.par[DT_SLOT]
    while True:
        left = ist[DEADLINE] - now_ns(CLOCK_MONOTONIC, ts)
        if left > ctl[SPIN]:
            code = serve_until(ist[DEADLINE] - ctl[SPIN], nb, wire, box, state, chan)
            if code != WAITED:
                return code
            continue
        code = serve_until(0, nb, wire, box, state, chan)
        if code != WAITED:
            return code
        now = now_ns(CLOCK_MONOTONIC, ts)
        if now < ist[DEADLINE]:
            continue
        code, c, phase = controller_tick(ist, fst, ctl, now)
        if code != TICKED:
            return code
        if phase_to_updates(ist, ctl) and not rearm_ticks(fds, ist[DEADLINE] - ctl[SPIN],
                                                          ctl[PERIOD], ts):
            ist[T_START] -= ist[PHASE_SHIFT]  # the timer stayed: so does the grid
            ist[DEADLINE] -= ist[PHASE_SHIFT]
            ist[PHASE_SHIFT] = 0
        if ctl[ROCK]:
            lab.sc[ROCK_SLOT] = src[3]
        check = limit_check(side.limits, side.ref, c, dt, ist[TICK] == 0)  # as Lab.command
        if check != status.OK:
            ist[LAB_CODE] = check
            return LIMIT
        step = virtual_lab_step(lab, c)
        if step != status.OK:
            ist[LAB_CODE] = step
            return LAB_FAILED
        fst[COMMAND] = c
        t = ist[TICK] * dt
        take_readings(ext, lab.meas, side.shear, side.weights, side.mass, c, src[3], t)
        ist[TICK] += 1
        if record_row(record.block, record.pos, record.spare, t, fst[TARGET], c, phase, ext):
            return BLOCK_FULL


def warmup() -> None:
    """Compile the shared tick functions (the compiled loop: :func:`warmup_virtual`)."""
    ist = np.zeros(fastpath.N_STATE, np.int64)
    ctl = parameters(1, 1, 1, 0, 1, False)
    controller_tick(ist, np.zeros(4), ctl, 0)
    phase_to_updates(ist, ctl)
    take_readings(np.zeros(5), np.zeros(1), np.zeros(1), np.zeros((2, 1)), np.zeros((2, 2)),
                  0.0, 0.0, 0.0)
    record_row(np.zeros((2, 5)), np.zeros(2, np.int64), np.zeros(1), 0.0, 0.0, 0.0, 0,
               np.zeros(1))


def warmup_virtual(lab: VirtualLabArrays, limits: np.ndarray, shear: np.ndarray,
                   n_ext: int, weights: np.ndarray) -> None:
    """Compile :func:`control_virtual` for ``lab``'s arrays (a lab allocated for the
    purpose, not the one a session uses): a clock with no update returns at the first tick."""
    import socket

    a, b = socket.socketpair()
    try:
        nb = 16
        buf = np.zeros(4 * nb, np.uint8)
        ist = np.zeros(fastpath.N_STATE, np.int64)
        ctl = parameters(1, 1, 0, 0, 1, False)
        path = fastpath.CompiledPath(b.fileno(), None)
        code = np.zeros(1, np.int64)
        control_virtual(nb, path.wire, Inbox(buf.view(np.float64), buf),
                        SessionState(ist, np.zeros(4), np.zeros(fastpath.MAX_GAPS)),
                        ChannelArrays(np.zeros(N_SOURCES), code, np.ones(1), np.zeros(2),
                                      np.zeros(n_ext), code, np.ones(1)),
                        ctl, VirtualSide(lab, limits, np.zeros(5), shear, weights,
                                         np.zeros((2, 2))),
                        RecordBlock(np.zeros((2, n_ext + 3)), np.zeros(2, np.int64),
                                    np.zeros(1)))
    finally:
        a.close()
        b.close()
