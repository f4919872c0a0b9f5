"""An independent SimApp peer (client and server roles) written from OpenFresco's protocol with
plain ``socket`` + ``struct`` — none of rtdst's codec — to check rtdst against (design §11.1).

Facts used: the client first sends 11 little-endian int32 (sizeCtrl[5], sizeDaq[5],
dataSize; kinds disp, vel, accel, force, time); every message after that is dataSize
float64, entry 0 the action (1 open … 6 getDaqResponse … 15 getMass, 98 shutdown, 99 DIE);
ctrl vectors from entry 1, daq vectors from entry 0; only actions 6–15 are answered.
UDP: a 1-byte hello each way first.

Run as a script, it is a paced client (``python simapp_peer.py HOST PORT RATE_HZ STEPS``)
that a test can kill mid-test.
"""

from __future__ import annotations

import socket
import struct
import sys
import threading
import time

SET_TRIAL, COMMIT, GET_DAQ, GET_DISP, GET_MASS, DIE = 3, 5, 6, 7, 15, 99
N_FLOORS = 4
# rtdst's default channel map for a 4-floor building
CTRL = (1, 1, 1, 0, 1)
DAQ = (N_FLOORS + 1, 1, N_FLOORS + 1, N_FLOORS, 0)
DATA_SIZE = 256


class PeerClient:
    """A SimApp client: ``hello`` → ``send_id`` → ``send(action, values)`` / ``recv()``.

    ``openfresco=True`` writes like OpenFresco's C socket library
    (``SRC/simApplicationClient/c/tcp_socket.c``, ``udp_socket.c``): TCP without
    ``TCP_NODELAY`` (Nagle's algorithm on), one write per message; UDP in datagrams of at
    most ``datagram`` bytes; ``hello=False`` skips UDP's 1-byte hello."""

    def __init__(self, host: str, port: int, udp: bool = False, timeout: float = 5.0, *,
                 openfresco: bool = False, datagram: int = 9126, hello: bool = True) -> None:
        self.udp = udp
        self.addr = (host, port)
        self.datagram = datagram
        if udp:
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.settimeout(timeout)
            self.sock.connect(self.addr)
            if hello:
                self.sock.send(b"a")
                assert self.sock.recv(1) == b"b"
        else:
            self.sock = socket.create_connection(self.addr, timeout=timeout)
            if not openfresco:
                self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.data_size = DATA_SIZE

    def send_id(self, ctrl=CTRL, daq=DAQ, data_size=DATA_SIZE) -> None:
        self.data_size = data_size
        self._write(struct.pack("<11i", *ctrl, *daq, data_size))

    def _write(self, data: bytes) -> None:
        if not self.udp:
            self.sock.sendall(data)
            return
        for a in range(0, len(data), self.datagram):
            self.sock.send(data[a:a + self.datagram])

    def pack(self, action: float, values=()) -> bytes:
        body = [float(action), *map(float, values)]
        body += [0.0] * (self.data_size - len(body))
        return struct.pack(f"<{self.data_size}d", *body)

    def send(self, action: float, values=()) -> None:
        self._write(self.pack(action, values))

    def recv(self) -> tuple[float, ...]:
        n = 8 * self.data_size
        if self.udp:  # datagrams of any size, gathered
            data = b""
            while len(data) < n:
                data += self.sock.recv(n + 1 - len(data))
        else:
            data = b""
            while len(data) < n:
                part = self.sock.recv(n - len(data))
                if not part:
                    raise ConnectionError("server closed the connection")
                data += part
        assert len(data) == n, len(data)
        return struct.unpack(f"<{self.data_size}d", data)

    def closed_by_server(self, wait: float = 5.0) -> bool:
        """Whether the server closes the connection within ``wait`` s (TCP)."""
        self.sock.settimeout(wait)
        try:
            while True:
                if not self.sock.recv(65536):
                    return True
        except (ConnectionResetError, BrokenPipeError):
            return True
        except TimeoutError:
            return False

    def close(self) -> None:
        self.sock.close()


class PeerServer(threading.Thread):
    """A SimApp site server on 127.0.0.1 for one client. Replies to getDaqResponse with
    ``daq(k)`` (a function of the number of trials so far); records every message.

    ``close_after``: close the connection after that many trials (``reset``: with a reset,
    as the kernel does for a killed process with unread bytes); ``reply_nan_at``: a NaN
    in the reply to that trial; ``oversize_at``: (UDP) a reply one double too long;
    ``silent_at``: never answer that trial.
    """

    def __init__(self, udp: bool = False, daq=None, close_after=None, reply_nan_at=None,
                 oversize_at=None, silent_at=None, reset=False) -> None:
        super().__init__(daemon=True)
        self.udp = udp
        kind = socket.SOCK_DGRAM if udp else socket.SOCK_STREAM
        self.sock = socket.socket(socket.AF_INET, kind)
        self.sock.bind(("127.0.0.1", 0))
        if not udp:
            self.sock.listen(1)
        self.sock.settimeout(10.0)
        self.port = self.sock.getsockname()[1]
        self.daq = daq or (lambda k: [float(k)] * sum(DAQ))
        self.close_after, self.reply_nan_at = close_after, reply_nan_at
        self.oversize_at, self.silent_at, self.reset = oversize_at, silent_at, reset
        self.id: tuple[int, ...] = ()
        self.messages: list[tuple[float, ...]] = []
        self.error: BaseException | None = None

    def run(self) -> None:
        try:
            self._serve()
        except BaseException as exc:  # reported to the test
            self.error = exc

    def _serve(self) -> None:
        if self.udp:
            hello, peer = self.sock.recvfrom(16)
            assert hello == b"a"
            self.sock.sendto(b"b", peer)
            raw, _ = self.sock.recvfrom(64)
            conn = None
        else:
            conn, peer = self.sock.accept()
            conn.settimeout(10.0)
            raw = self._read(conn, 44)
        self.id = struct.unpack("<11i", raw)
        size = self.id[10]
        trials = 0
        while True:
            if self.udp:
                data, _ = self.sock.recvfrom(8 * size + 1)
            else:
                data = self._read(conn, 8 * size)
                if not data:
                    return
            msg = struct.unpack(f"<{size}d", data)
            self.messages.append(msg)
            action = int(msg[0])
            if action == SET_TRIAL:
                trials += 1
                if self.close_after is not None and trials > self.close_after:
                    if conn is not None and self.reset:  # SO_LINGER 0: close sends RST
                        conn.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER,
                                        struct.pack("ii", 1, 0))
                    elif conn is not None:  # orderly: read the step's request, then FIN
                        self._read(conn, 8 * size)
                        conn.shutdown(socket.SHUT_RDWR)
                    (conn or self.sock).close()
                    return
            elif action == GET_DAQ:
                if trials == self.silent_at:
                    continue
                values = list(self.daq(trials - 1))
                if trials == self.reply_nan_at:
                    values[0] = float("nan")
                n = size + (1 if trials == self.oversize_at else 0)
                out = struct.pack(f"<{n}d", *values, *[0.0] * (n - len(values)))
                if self.udp:
                    self.sock.sendto(out, peer)
                else:
                    conn.sendall(out)
            elif action == DIE:
                (conn or self.sock).close()
                return

    @staticmethod
    def _read(conn, n: int) -> bytes:
        data = b""
        while len(data) < n:
            part = conn.recv(n - len(data))
            if not part:
                return b""
            data += part
        return data


def paced_client(host: str, port: int, rate_hz: float, steps: int, gaps=None,
                 udp: bool = False, **kw) -> None:
    """Handshake, then ``steps`` trial/getDaq round trips at ``rate_hz`` (sleep, then spin
    the last millisecond to each deadline); before step ``k`` a pause of ``gaps[k]`` loop
    periods (a sleep, after which the deadlines start again); then DIE. ``kw`` go to
    :class:`PeerClient` (``openfresco``, ``datagram``, ``hello``)."""
    peer = PeerClient(host, port, udp, **kw)
    peer.send_id()
    period = 1.0 / rate_hz
    t0 = time.perf_counter() + period
    for k in range(steps):
        if gaps and k in gaps:
            time.sleep(gaps[k] * period)
            t0 = time.perf_counter() - k * period
        deadline = t0 + k * period
        if deadline - time.perf_counter() > 1e-3:
            time.sleep(deadline - time.perf_counter() - 1e-3)
        while time.perf_counter() < deadline:
            pass
        a = 0.5 * (1.0 if (k // 16) % 2 else -1.0)
        peer.send(SET_TRIAL, (0.0, 0.0, a, k * period))
        peer.send(GET_DAQ)
        peer.recv()
    peer.send(DIE)
    peer.close()


if __name__ == "__main__":
    paced_client(sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4]))
