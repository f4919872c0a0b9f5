"""The lab server's compiled message path (design §11.9) on a real loopback TCP pair: what it
answers itself, and that everything else is handed back unconsumed, at the inbox's front.

Messages are built with ``struct`` here, not with the codec; a small map: ctrl = [accel]
(``src[2]``, factor 1), daq = ext[0..2] with factor 2 (so a reply entry is ext/2)."""

from __future__ import annotations

import os
import signal
import socket
import struct
import subprocess
import sys
import time

import numpy as np
import pytest

from rtdst.lab.network import fastpath as fp
from rtdst.lab.network.server import _ANC, _SO_TIMESTAMPNS

pytestmark = pytest.mark.skipif(not fp.AVAILABLE, reason="the compiled path is Linux's")

ND = 4  # dataSize (float64 per message)
NB = 8 * ND


def msg(action: float, *values: float) -> bytes:
    v = [action, *values] + [0.0] * (ND - 1 - len(values))
    return struct.pack(f"<{ND}d", *v)


class Side:
    """The server's end: inbox, scratch and state as a session holds them."""

    def __init__(self, conn: socket.socket, listener: socket.socket | None = None,
                 peer: tuple[str, int] | None = None) -> None:
        conn.setblocking(False)
        conn.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
        self.conn = conn
        self.path = fp.CompiledPath(conn.fileno(),
                                    None if listener is None else listener.fileno(), peer)
        self.inbox = np.zeros(8 * NB if peer is None else NB + 8, np.uint8)
        self.ist = np.zeros(fp.N_STATE, np.int64)
        self.ist[fp.LATE_NS] = 10**9
        self.fst = np.zeros(4)
        self.fst[fp.TARGET] = np.nan
        self.gaps = np.zeros(fp.MAX_GAPS)
        self.src = np.zeros(6)
        self.ext = np.array([2.0, 4.0, 6.0])
        self.tx = np.zeros(ND)
        self.box = fp.Inbox(self.inbox.view(np.float64), self.inbox)
        self.state = fp.SessionState(self.ist, self.fst, self.gaps)
        self.chan = fp.ChannelArrays(self.src, np.array([2]), np.ones(1), self.tx, self.ext,
                                     np.array([0, 1, 2, -1]), np.full(4, 2.0))

    def serve(self, wait_s: float = 0.05) -> int:
        return self.serve_until(time.perf_counter_ns() + int(wait_s * 1e9))

    def serve_until(self, deadline: int) -> int:
        return fp.serve_until(deadline, NB, self.path.wire, self.box, self.state, self.chan)

    def front(self) -> float:
        return float(self.inbox[:8].view(np.float64)[0])


@pytest.fixture
def pair():
    listener = socket.create_server(("127.0.0.1", 0))
    client = socket.create_connection(listener.getsockname())
    client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    conn, _ = listener.accept()
    side = Side(conn, listener)
    fp.warmup()  # compiled before any timing
    for _ in range(100):  # Linux turns receive stamping on from a work queue, a bit later
        client.sendall(b"w")
        time.sleep(0.005)
        if conn.recvmsg_into([bytearray(1)], _ANC)[1]:
            break
    yield client, side, listener
    client.close()
    conn.close()
    listener.close()


def test_a_step_s_burst_is_answered_in_the_kernel(pair):
    client, side, _ = pair
    sent = time.perf_counter_ns()
    client.sendall(msg(5, 0.0) + msg(3, 1.5) + msg(6))
    time.sleep(0.03)  # read 30 ms after it came: the kernel's stamp, not the read, times it
    assert side.serve() == fp.WAITED
    reply = struct.unpack(f"<{ND}d", client.recv(NB, socket.MSG_WAITALL))
    assert reply == (1.0, 2.0, 3.0, 0.0)  # ext / factor; the ignored entry 0
    ist = side.ist
    assert ist[fp.UPDATES] == 1 and ist[fp.HAVE] == 0 and ist[fp.HAS_UPDATE] == 1
    assert side.fst[fp.TARGET] == 1.5 and side.fst[fp.PREV_TARGET] == 1.5
    # timed when it came (kernel stamp on the perf-counter scale: the clocks agree to ~10 µs;
    # 10 ms for this shared machine's stalls), not when it was read
    assert sent - 1_000_000 <= ist[fp.T_UPDATE] <= sent + 10_000_000
    assert ist[fp.T_DEAD] >= ist[fp.T_UPDATE]  # the reply went after it


def test_a_message_cut_short_waits_for_its_rest(pair):
    client, side, _ = pair
    data = msg(3, 2.0) + msg(3, 3.0)
    client.sendall(data[:NB + 10])
    assert side.serve(0.02) == fp.WAITED
    assert side.ist[fp.UPDATES] == 1 and side.ist[fp.HAVE] == 10
    client.sendall(data[NB + 10:])
    assert side.serve(0.02) == fp.WAITED
    assert side.ist[fp.UPDATES] == 2 and side.ist[fp.HAVE] == 0
    assert side.fst[fp.TARGET] == 3.0 and side.fst[fp.PREV_TARGET] == 2.0


@pytest.mark.parametrize("odd", [msg(3.5), msg(42), msg(3, float("nan")), msg(99), msg(7)],
                         ids=["garbled", "unknown", "nan-command", "die", "single-get"])
def test_anything_else_is_handed_back_at_the_front(pair, odd):
    client, side, _ = pair
    client.sendall(msg(3, 1.0) + odd + msg(3, 2.0))
    assert side.serve() == fp.FALLBACK
    assert side.ist[fp.UPDATES] == 1  # the ordinary message before it was handled
    assert side.ist[fp.HAVE] == 2 * NB  # it and what follows are left, unconsumed
    assert bytes(side.inbox[:NB]) == odd


def test_end_of_stream_and_a_second_client_go_back_to_python(pair):
    client, side, listener = pair
    other = socket.create_connection(listener.getsockname())
    assert side.serve() == fp.LISTENER
    listener.accept()[0].close()
    other.close()
    client.close()
    assert side.serve() == fp.FALLBACK and side.ist[fp.HAVE] == 0


def test_a_late_update_is_counted_as_the_python_path_counts_it(pair):
    client, side, _ = pair
    side.ist[fp.LATE_NS] = 5_000_000  # 5 ms
    client.sendall(msg(3, 1.0))
    side.serve(0.01)
    time.sleep(0.02)
    client.sendall(msg(3, 2.0))
    side.serve(0.01)
    assert side.ist[fp.LATE] == 1 and side.ist[fp.N_GAPS] == 1
    assert 15.0 <= side.gaps[0] <= 60.0  # ms, the 20 ms sleep on this shared machine


# ------------------------------------------------------------------ UDP
@pytest.fixture
def udp_pair():
    """The server's UDP socket and its client, and a stranger at another port."""
    server = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    server.bind(("127.0.0.1", 0))
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.bind(("127.0.0.1", 0))
    client.connect(server.getsockname())
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stranger.bind(("127.0.0.1", 0))
    side = Side(server, peer=client.getsockname())
    fp.warmup()
    yield client, side, stranger, server.getsockname()
    for s in (client, stranger, server):
        s.close()


def test_udp_datagrams_are_answered_in_the_kernel(udp_pair):
    """One datagram a message: an update and a DAQ request are handled, the reply goes to
    the client's address (``sendto``) — decoded here with ``struct``."""
    client, side, _, _ = udp_pair
    client.send(msg(3, 1.5))
    client.send(msg(6))
    time.sleep(0.01)
    assert side.serve() == fp.WAITED
    assert side.ist[fp.UPDATES] == 1 and side.fst[fp.TARGET] == 1.5 and side.ist[fp.HAVE] == 0
    assert struct.unpack(f"<{ND}d", client.recv(NB + 1)) == (1.0, 2.0, 3.0, 0.0)


def test_a_stranger_s_or_a_too_long_datagram_goes_to_python(udp_pair):
    """A datagram from another address, or one past the message's end, is read and handed
    back with its size (``ODD``) and source, the part of the message gathered so far kept
    (the client's update after it waits for the next call)."""
    client, side, stranger, address = udp_pair
    stranger.sendto(msg(3, 9.0), address)
    client.send(msg(3, 1.0))
    time.sleep(0.01)
    assert side.serve() == fp.ODD_DATAGRAM
    assert side.ist[fp.ODD] == NB and side.path.source() == stranger.getsockname()
    assert side.ist[fp.UPDATES] == 0 and side.ist[fp.HAVE] == 0
    assert side.serve(0.01) == fp.WAITED and side.fst[fp.TARGET] == 1.0
    client.send(msg(3, 2.0) + b"x")
    time.sleep(0.01)
    assert side.serve() == fp.ODD_DATAGRAM and side.ist[fp.ODD] == NB + 1
    assert side.path.source() == client.getsockname()
    client.send(msg(3, 2.0)[:8])  # a part, then a stranger, then a part too long
    stranger.sendto(b"y" * 8, address)
    client.send(msg(3, 2.0)[8:] + b"z")
    time.sleep(0.01)
    assert side.serve() == fp.ODD_DATAGRAM and side.path.source() == stranger.getsockname()
    assert side.ist[fp.HAVE] == 8 and side.ist[fp.ODD] == 8
    assert side.serve() == fp.ODD_DATAGRAM and side.ist[fp.ODD] == NB - 8 + 1
    assert side.ist[fp.HAVE] == 8 and side.ist[fp.UPDATES] == 1  # only the first


@pytest.mark.parametrize("datagram", [8, 12, NB])
def test_a_message_in_datagrams_of_any_size_is_gathered_and_answered_in_that_size(
        udp_pair, datagram):
    """OpenFresco's and OpenSees' UDP sockets split a message into datagrams of a fixed
    largest size (design §11.1): the parts are gathered into one message and the reply
    goes out in datagrams of the size the request came in."""
    client, side, _, _ = udp_pair
    for m in (msg(3, 1.5), msg(6)):
        for a in range(0, NB, datagram):
            client.send(m[a:a + datagram])
    time.sleep(0.01)
    assert side.serve() == fp.WAITED
    assert side.ist[fp.UPDATES] == 1 and side.fst[fp.TARGET] == 1.5 and side.ist[fp.HAVE] == 0
    assert side.ist[fp.DATAGRAM] == datagram
    parts = [client.recv(NB + 1) for _ in range(-(-NB // datagram))]
    assert [len(p) for p in parts] == [min(datagram, NB - a) for a in range(0, NB, datagram)]
    assert struct.unpack(f"<{ND}d", b"".join(parts)) == (1.0, 2.0, 3.0, 0.0)


def test_udp_anything_else_is_handed_back_whole(udp_pair):
    client, side, _, _ = udp_pair
    client.send(msg(42))
    time.sleep(0.01)
    assert side.serve() == fp.FALLBACK and side.ist[fp.HAVE] == NB
    assert bytes(side.inbox[:NB]) == msg(42)


# ------------------------------------------------------------------ the tick timer
def test_with_the_tick_timer_a_wait_ends_at_its_expiry_and_answers_meanwhile(pair):
    """The tick timer (a periodic timerfd) ends a wait at its expiry — not before, and not
    at the deadline passed, which is then only the caller's — and a request that comes
    during the wait is answered in it. Times with 5 ms margins for this shared machine."""
    client, side, _ = pair
    period = 40_000_000  # 40 ms
    start = time.perf_counter_ns()
    side.path.arm_ticks(start + period, period)
    try:
        client.sendall(msg(3, 1.0) + msg(6))
        code = side.serve_until(start + 10 * period)
        woke = time.perf_counter_ns()
        assert code == fp.WAITED and side.ist[fp.UPDATES] == 1
        assert start + period <= woke <= start + period + 5_000_000
        assert len(client.recv(NB, socket.MSG_WAITALL)) == NB
        time.sleep(2.5 * period * 1e-9)  # two expiries missed: one read takes them both
        assert side.serve(0.0) == fp.WAITED
        woke = time.perf_counter_ns()
        side.serve(1.0)  # the next expiry, at start + 4 periods
        assert time.perf_counter_ns() - woke <= period + 5_000_000
    finally:
        side.path.close()
        side.path.close()
    assert side.path.fds[4] == -1


def test_warmup_compiles_every_kernel_the_server_calls_with_its_clock_running():
    """In a fresh process (nothing compiled yet): after ``fastpath.warmup()`` the kernels that
    are not cached on disk (they hold libc pointers) are compiled, so that no session compiles
    one with its clock running (``rearm_ticks`` took 627 ms when it was not)."""
    code = ("from rtdst.lab.network import fastpath as fp\n"
            "fp.warmup()\n"
            "print([f.__name__ for f in (fp.serve_until, fp.rearm_ticks, fp.now_ns)"
            " if not f.signatures])\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


def test_a_signal_that_came_while_the_kernel_ran_still_hands_back_to_python(pair):
    """A stop signal delivered while the kernel was busy (not in ``ppoll``) would otherwise
    be seen only at its next return: the wake-up pipe makes the next wait return at once
    (design §9.3), drained, so the wait after it sleeps its whole deadline again."""
    _, side, _ = pair
    seen: list[int] = []
    before = signal.set_wakeup_fd(-1)  # whatever the test runner had
    signal.set_wakeup_fd(before)
    old = signal.signal(signal.SIGUSR1, lambda signum, frame: seen.append(signum))
    try:
        assert side.path.watch_signals()
        os.kill(os.getpid(), signal.SIGUSR1)  # delivered now, before the kernel waits
        start = time.perf_counter()
        code = side.serve(5.0)
        waited = time.perf_counter() - start
        assert code == fp.FALLBACK and waited < 2.0, (code, waited)
        assert seen == [signal.SIGUSR1]
        assert side.serve(0.05) == fp.WAITED  # drained: no second hand-back
        side.path.close()
        assert side.path.fds[6] == -1
        assert signal.set_wakeup_fd(before) == before  # the previous wake-up fd restored
    finally:
        side.path.close()
        signal.signal(signal.SIGUSR1, old)
