"""The lab server's controller tick (design §11.3, §11.9): the predictor–corrector's command
and the watchdog against their closed forms, the record's blocks, and the compiled loop with
the virtual lab on a socket pair — what it hands back, and that the lab it stepped is the lab
``Lab.command`` steps.

Messages are built with ``struct`` here, not with the codec: ctrl = [accel] (``src[2]``),
daq = ext[0..2]."""

from __future__ import annotations

import socket
import struct
import time

import numpy as np
import pytest

from rtdst import status
from rtdst.lab.base import LabSetup, TableLimits
from rtdst.lab.network import controller as ctrl
from rtdst.lab.network import fastpath as fp
from rtdst.lab.virtual import Specimen, TableModel, VirtualLab

MS = 1_000_000


def _state(nper: int = 2, budget_ms: float = 5.0, first_ms: float = 50.0):
    ist = np.zeros(fp.N_STATE, np.int64)
    fst = np.zeros(4)
    ctl = ctrl.parameters(MS, int(budget_ms * MS), int(first_ms * MS), 0, nper, False)
    ctrl.start(ist, ctl, 0)
    return ist, fst, ctl


def _update(ist, fst, a: float, at: int) -> None:
    fp.record_update(ist, fst, np.zeros(4), a, at, True)


@pytest.mark.parametrize(("phase_us", "jitter_us"), [(100, 0), (700, 30), (20, 40), (990, 40)])
def test_the_clock_is_phased_once_so_that_updates_arrive_mid_way_between_ticks(phase_us,
                                                                              jitter_us):
    """Ticks every 1 ms (``nper`` 2, so updates every 2 ms) from t = 0; update k arrives at
    2k ms + ``phase_us`` ± ``jitter_us`` (alternating, mean zero; 20 and 990 µs straddle a
    tick, the wrap-around). After update PHASE_LAST the grid moves, once and by less than half
    a period, so that the arrivals' mean phase is half a period after a tick: ticks at
    ``phase − 500 µs`` modulo 1 ms. Later updates change nothing; no tick is an overrun."""
    ist, fst, ctl = _state(budget_ms=50.0)
    arrivals = [2 * k * MS + phase_us * 1000 + (-1) ** k * jitter_us * 1000
                for k in range(1, 16)]
    moved = []  # (updates so far, whether the grid moved) after each tick
    while arrivals:  # the events in time order: a tick at its deadline, an update
        if arrivals[0] < ist[fp.DEADLINE]:
            _update(ist, fst, 1.0, arrivals.pop(0))
            continue
        assert ctrl.controller_tick(ist, fst, ctl, int(ist[fp.DEADLINE]))[0] == ctrl.TICKED
        moved.append((int(ist[fp.UPDATES]), ctrl.phase_to_updates(ist, ctl)))
    assert [n for n, m in moved if m] == [ctrl.PHASE_LAST]
    shift = int(ist[fp.PHASE_SHIFT])
    assert -MS // 2 <= shift < MS // 2
    expected = (phase_us * 1000 - MS // 2) % MS  # the new grid's phase
    assert (ist[fp.T_START] - expected) % MS in (0, MS - 1, 1)  # 1 ns of integer rounding
    assert (ist[fp.DEADLINE] - ist[fp.T_START]) % MS == 0
    assert ist[fp.OVERRUNS] == 0


def test_the_predictor_corrector_and_the_watchdog_follow_their_rule():
    """After updates 1.0 then 2.0 (``nper`` = 2): the corrector goes from the last command to
    2.0 in two equal steps; with no next update the predictor goes on along the slope 1.0 for
    one more loop period (two ticks) and then holds 3.0; the watchdog trips at the first tick
    more than the budget after the update, with the gap."""
    ist, fst, ctl = _state()
    code, c, phase = ctrl.controller_tick(ist, fst, ctl, MS)
    assert (code, c, phase) == (ctrl.TICKED, 0.0, ctrl.WAITING)
    _update(ist, fst, 1.0, MS + 10)
    fst[fp.COMMAND] = 0.4  # where the table is
    _update(ist, fst, 2.0, MS + 20)
    seen = []
    for k in range(2, 7):
        code, c, phase = ctrl.controller_tick(ist, fst, ctl, k * MS)
        assert code == ctrl.TICKED
        seen.append((c, phase))
    assert seen == [(0.4 + 0.5 * 1.6, 1), (2.0, 1), (2.5, 2), (3.0, 2), (3.0, 2)]
    code, _, _ = ctrl.controller_tick(ist, fst, ctl, 7 * MS)
    assert code == ctrl.WATCHDOG and ist[fp.GAP] == 7 * MS - (MS + 20)
    assert ist[fp.OVERRUNS] == 0


def test_a_stall_of_its_own_is_counted_and_restarts_the_budget():
    """A tick more than a period late is the process's own stall: counted, and the budget
    runs from its end (the client could not answer meanwhile)."""
    ist, fst, ctl = _state(budget_ms=3.0)
    _update(ist, fst, 1.0, MS // 2)
    code, _, _ = ctrl.controller_tick(ist, fst, ctl, 10 * MS)  # due at 1 ms: 9 ms late
    assert code == ctrl.TICKED and ist[fp.OVERRUNS] == 1 and ist[fp.RESUMED] == 10 * MS
    while ist[fp.DEADLINE] <= 10 * MS:  # the ticks it missed, at once (no gap: budget ok)
        assert ctrl.controller_tick(ist, fst, ctl, 10 * MS)[0] == ctrl.TICKED
    assert ist[fp.OVERRUNS] == 8  # each tick more than a period late (due at 1…8 ms)
    for k in (11, 12, 13):  # on time again: 1, 2, 3 ms after the stall's end, within 3 ms
        assert ctrl.controller_tick(ist, fst, ctl, k * MS)[0] == ctrl.TICKED
    assert ctrl.controller_tick(ist, fst, ctl, 14 * MS)[0] == ctrl.WATCHDOG
    assert ist[fp.GAP] == 4 * MS


def test_no_first_update_within_the_timeout():
    ist, fst, ctl = _state(first_ms=5.0)
    assert ctrl.controller_tick(ist, fst, ctl, 5 * MS)[0] == ctrl.TICKED
    assert ctrl.controller_tick(ist, fst, ctl, 5 * MS + 1)[0] == ctrl.NO_FIRST_UPDATE


def test_record_rows_fill_a_block_and_map_the_spare_a_page_a_row():
    block = np.zeros((3, 6))
    spare = np.empty(3 * 6 * 200)
    pos = np.zeros(2, np.int64)
    full = [ctrl.record_row(block, pos, spare, 0.1 * i, 1.0, 2.0, 1, np.array([5.0, i]))
            for i in range(3)]
    assert full == [False, False, True] and pos[0] == 3
    assert pos[1] == 3 * ctrl.TOUCH  # one value per 4 KiB page of the spare
    np.testing.assert_array_equal(block[2], [0.2, 1.0, 2.0, 1.0, 5.0, 2.0])


# ------------------------------------------------------------------ the compiled loop
ND = 4
NB = 8 * ND


def _msg(action: float, *values: float) -> bytes:
    return struct.pack(f"<{ND}d", action, *values, *[0.0] * (ND - 1 - len(values)))


@pytest.fixture
def lab_pair():
    """A socket pair, and a virtual lab of a 2-storey specimen (every table effect on,
    seeded noise) opened at a 1 ms controller step with ``limits``."""
    a, b = socket.socketpair()
    b.setblocking(False)
    made = []

    def make(limits: TableLimits) -> VirtualLab:
        lab = VirtualLab(Specimen.shear([2e3, 2e3], [4e6, 4e6]), TableModel())
        lab.open(LabSetup(1e-3, 2, None, limits))
        made.append(lab)
        return lab

    yield a, b, make
    for lab in made:
        lab.close()
    a.close()
    b.close()


def _run(b, lab: VirtualLab, ist, fst, ctl, rows: int = 64):
    path = fp.CompiledPath(b.fileno(), None)
    inbox = np.zeros(8 * NB, np.uint8)
    block, pos, spare = np.zeros((rows, 4 + 3 * 2 + 3)), np.zeros(2, np.int64), np.empty(64)
    arrays, limits, ref, shear = lab.controller_args
    ext = np.zeros(3 * 2 + 6)
    tx = np.zeros(ND)
    code = ctrl.control_virtual(
        NB, path.wire, fp.Inbox(inbox.view(np.float64), inbox),
        fp.SessionState(ist, fst, np.zeros(fp.MAX_GAPS)),
        fp.ChannelArrays(np.zeros(8), np.array([2]), np.ones(1), tx, ext, np.array([0, 1, 2]),
                         np.ones(3)), ctl,
        ctrl.VirtualSide(arrays, limits, ref, shear, np.zeros((2, 2)), np.zeros((2, 2))),
        ctrl.RecordBlock(block, pos, spare))
    return code, block[:pos[0]], ref


def _clock(nper: int = 2, budget_ms: float = 200.0):
    ist = np.zeros(fp.N_STATE, np.int64)
    ist[fp.LATE_NS] = 10**9
    fst = np.zeros(4)
    fst[fp.TARGET] = np.nan
    ctl = ctrl.parameters(MS, int(budget_ms * MS), 10**9, 0, nper, False)
    ctrl.start(ist, ctl, time.perf_counter_ns())
    return ist, fst, ctl


def test_the_compiled_loop_stops_at_a_limit_before_the_lab_steps(lab_pair):
    """Update 0.5 m/s² against a 0.3 m/s² limit: the corrector's first tick (0.25) is
    stepped, recorded and answers the DAQ request; the second (0.5) is refused by the limit
    check with the value and the bound, the lab not stepped; the recorded tick is the one
    ``Lab.command`` gives a fresh lab."""
    a, b, make = lab_pair
    limits = TableLimits(acceleration=0.3)
    lab = make(limits)
    ist, fst, ctl = _clock()
    a.sendall(_msg(3.0, 0.5) + _msg(6.0))
    code, rows, ref = _run(b, lab, ist, fst, ctl)
    assert code == ctrl.LIMIT and ist[fp.LAB_CODE] == status.ACCELERATION_LIMIT
    assert (ref[3], ref[4]) == (0.5, 0.3)
    assert ist[fp.TICK] == 1 and len(rows) == 1 and rows[0, 2] == 0.25
    assert len(a.recv(4096)) == NB  # the DAQ request was answered in the wait
    fresh = make(limits)
    fresh.command(0, 0.25)
    expected = np.concatenate([fresh.measure().buffer, fresh.storey_shear])
    np.testing.assert_array_equal(rows[0, 4:], expected)


def test_the_compiled_loop_predicts_holds_and_trips_the_watchdog(lab_pair):
    """One update, then silence: corrector (2 ticks), predictor (2 ticks, the slope from the
    first update is zero: it holds), hold — until the budget passes; the row's times are the
    ticks' on the controller's step."""
    a, b, make = lab_pair
    lab = make(TableLimits())
    ist, fst, ctl = _clock(budget_ms=8.0)
    a.sendall(_msg(3.0, 0.2))
    code, rows, _ = _run(b, lab, ist, fst, ctl, rows=256)
    assert code == ctrl.WATCHDOG and ist[fp.GAP] > 8 * MS
    n = len(rows)
    assert n >= 6 and (ist[fp.OVERRUNS] > 0 or n <= 9)  # a stall of its own: budget anew
    np.testing.assert_array_equal(rows[:, 0], np.arange(n) * 1e-3)
    np.testing.assert_array_equal(rows[:, 2], [0.1, 0.2] + [0.2] * (n - 2))
    np.testing.assert_array_equal(rows[:, 3], [1, 1] + [2] * (n - 2))


def test_the_compiled_loop_hands_back_a_full_block(lab_pair):
    a, b, make = lab_pair
    lab = make(TableLimits())
    ist, fst, ctl = _clock()
    a.sendall(_msg(3.0, 0.2))
    code, rows, _ = _run(b, lab, ist, fst, ctl, rows=3)
    assert code == ctrl.BLOCK_FULL and len(rows) == 3 and ist[fp.TICK] == 3
