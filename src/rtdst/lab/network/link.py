"""Sockets of a SimApp link: URL, connect, exact-size send and receive (design §11.1, §11.5).

TCP is a byte stream (a message is complete when its ``8·dataSize`` bytes are in; bytes
beyond an expected reply are an oversized message). Over UDP a message is sent in datagrams
of at most ``udp_datagram`` bytes (OpenSees' ``UDP_Socket``: 9126) and gathered from
datagrams of any size (a datagram past the message's end is an oversized message), after
the one-byte hello each way (optional: ``udp_hello``). Every TCP socket sets
``TCP_NODELAY`` (OpenSees leaves it off) and acknowledges at once (``TCP_QUICKACK``,
re-armed after each receive: Linux clears it), so that a peer which keeps Nagle's algorithm
on and writes a step as several sends is not held up by a delayed ACK (design §11.1).

Per step the client's socket is blocking with the kernel's own timeouts (``SO_RCVTIMEO``,
``SO_SNDTIMEO``): one system call per send and per receive. (A Python socket with a timeout
polls before every call: two.) Design §11.6.
"""

from __future__ import annotations

import ipaddress
import select
import socket
import struct
from dataclasses import dataclass

from rtdst.lab.base import LabError, LabTimeout
from rtdst.lab.network.simapp import (
    ID_BYTES,
    MAX_UDP_DATAGRAM,
    UDP_HELLO,
    UDP_REPLY,
    ProtocolError,
    Sizes,
)


class LinkLost(LabError):
    """The other end closed the connection or vanished."""


class LinkReset(LinkLost):
    """The other end reset the connection (its process ended or was killed, or its machine
    dropped the connection): not an orderly close, nor the lab's watchdog."""


def _reset(address: Address, exc: OSError, step: int | None) -> LinkReset:
    return LinkReset(f"the lab at {address} reset the connection ({exc}): its process ended "
                     "or was killed, or its machine dropped the connection" + _at(step))


@dataclass(frozen=True)
class Address:
    """A parsed ``tcp://host:port`` or ``udp://host:port``."""

    scheme: str
    host: str
    port: int

    @classmethod
    def parse(cls, url: str) -> Address:
        scheme, sep, rest = url.partition("://")
        host, colon, port = rest.rpartition(":")
        if not sep or scheme not in ("tcp", "udp") or not colon or not host:
            raise ValueError(f"lab address {url!r}: expected tcp://host:port or udp://host:port")
        try:
            number = int(port)
        except ValueError:
            number = -1
        if not 0 <= number <= 65535:
            raise ValueError(f"lab address {url!r}: port {port!r} is not 0 … 65535")
        return cls(scheme, host.strip("[]"), number)

    @property
    def udp(self) -> bool:
        return self.scheme == "udp"

    def __str__(self) -> str:
        return f"{self.scheme}://{self.host}:{self.port}"


def is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


#: Linux's TCP_QUICKACK (absent from Python's socket module on other systems)
TCP_QUICKACK = getattr(socket, "TCP_QUICKACK", None)


def set_nodelay(sock: socket.socket) -> None:
    """``TCP_NODELAY`` and an immediate ACK (:func:`quickack`) on a TCP socket."""
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    quickack(sock)


def quickack(sock: socket.socket) -> None:
    """Acknowledge at once what has come and what comes next (Linux ``TCP_QUICKACK``; the
    kernel falls back to delayed ACKs after it sends, so this is re-armed after every
    receive). Without it a peer with Nagle's algorithm on waits up to 40 ms for the ACK of
    its first write before its second goes out (design §11.1)."""
    if TCP_QUICKACK is not None:
        try:
            sock.setsockopt(socket.IPPROTO_TCP, TCP_QUICKACK, 1)
        except OSError:  # not a TCP socket (a socket pair in a test): nothing to acknowledge
            pass


def set_kernel_timeouts(sock: socket.socket, timeout_s: float) -> None:
    """Blocking socket whose every send/receive gives up after ``timeout_s`` in the kernel
    (``EAGAIN``, raised as :class:`BlockingIOError`)."""
    sock.settimeout(None)
    us = max(1, round(timeout_s * 1e6))  # a zero timeval would mean "never"
    tv = struct.pack("@ll", us // 1_000_000, us % 1_000_000)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO, tv)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDTIMEO, tv)


def udp_chunks(nbytes: int, datagram: int = MAX_UDP_DATAGRAM) -> list[tuple[int, int]]:
    """``(start, stop)`` of the datagrams one message of ``nbytes`` travels in."""
    return [(a, min(a + datagram, nbytes)) for a in range(0, nbytes, datagram)]


class ClientLink:
    """The numerical side's socket: blocking with a timeout, exact sizes, no allocation per
    message beyond what the socket module does. ``hello``/``datagram``: UDP's optional
    1-byte hello and the largest datagram sent."""

    def __init__(self, url: str, timeout_s: float, *, hello: bool = True,
                 datagram: int = MAX_UDP_DATAGRAM) -> None:
        self.address = Address.parse(url)
        self.timeout_s = float(timeout_s)
        self.hello = hello
        self.datagram = int(datagram)
        self.sock: socket.socket | None = None
        self._poll: select.poll | None = None
        self._chunks: list[tuple[int, int]] = []

    def connect(self) -> None:
        a = self.address
        try:
            if a.udp:
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                sock.settimeout(self.timeout_s)
                sock.connect((a.host, a.port))
                if self.hello:
                    sock.send(UDP_HELLO)
                    reply = sock.recv(1)
                    if reply != UDP_REPLY:
                        raise ProtocolError(f"{a}: the UDP hello got {reply!r}, expected "
                                            f"{UDP_REPLY!r}")
            else:
                sock = socket.create_connection((a.host, a.port), timeout=self.timeout_s)
                set_nodelay(sock)
        except ConnectionRefusedError:
            raise LinkLost(f"connection refused by {a}: is the lab server running "
                           f"(`rtdst lab serve`) on that port?") from None
        except TimeoutError:
            raise LabTimeout(f"answer from {a} to the connection", self.timeout_s) from None
        except OSError as exc:
            raise LinkLost(f"cannot reach the lab at {a}: {exc}") from None
        set_kernel_timeouts(sock, self.timeout_s)
        self.sock = sock
        self._poll = select.poll()
        self._poll.register(sock, select.POLLIN)

    def send_id(self, sizes: Sizes) -> None:
        self.send(memoryview(sizes.encode()), ID_BYTES)
        self._chunks = udp_chunks(sizes.nbytes, self.datagram)

    def send(self, view: memoryview, nbytes: int) -> None:
        sock = self._require()
        try:
            if self.address.udp and nbytes > self.datagram:
                for a, b in (self._chunks if self._chunks and nbytes == self._chunks[-1][1]
                             else udp_chunks(nbytes, self.datagram)):
                    sock.send(view[a:b])
            else:
                sock.sendall(view[:nbytes] if len(view) != nbytes else view)
        except ConnectionResetError as exc:
            raise _reset(self.address, exc, None) from None
        except (BrokenPipeError, ConnectionRefusedError) as exc:
            raise LinkLost(f"the lab at {self.address} closed the connection ({exc})") from None
        except (BlockingIOError, TimeoutError):
            raise LabTimeout(f"room to send to {self.address}", self.timeout_s) from None

    def recv_into(self, view: memoryview, nbytes: int, step: int | None) -> None:
        """Exactly ``nbytes`` into ``view``; raises :class:`LinkLost`, :class:`LabTimeout` or
        :class:`ProtocolError` (oversized datagram). Over UDP the message is gathered from
        datagrams of any size, straight into ``view``, which has a spare byte past
        ``nbytes``: a datagram that runs past the message's end shows there."""
        sock = self._require()
        try:
            if self.address.udp:
                got = 0
                while got < nbytes:
                    got += sock.recv_into(view[got:] if got else view)
                if got > nbytes:
                    raise ProtocolError(f"oversized datagram from {self.address}: the "
                                        f"message ran to {got} bytes, expected {nbytes}"
                                        + _at(step))
            else:
                got = 0
                while got < nbytes:
                    n = sock.recv_into(view[got:] if got else view, nbytes - got)
                    if n == 0:
                        raise LinkLost(f"the lab at {self.address} closed the connection"
                                       + (f" after {got} of {nbytes} bytes" if got else "")
                                       + _at(step))
                    got += n
                quickack(sock)
        except (BlockingIOError, TimeoutError):
            raise LabTimeout(f"reply from {self.address}", self.timeout_s, step) from None
        except ConnectionResetError as exc:
            raise _reset(self.address, exc, step) from None
        except (BrokenPipeError, ConnectionRefusedError) as exc:
            raise LinkLost(f"the lab at {self.address} closed the connection ({exc})"
                           + _at(step)) from None

    def check_idle(self, step: int | None) -> None:
        """Before a request: nothing may be waiting. Bytes nobody asked for are an oversized
        or stray message (:class:`ProtocolError`); an end of stream is a closed link."""
        if self._poll is None or not self._poll.poll(0):
            return
        try:
            peek = self.sock.recv(1, socket.MSG_PEEK | socket.MSG_DONTWAIT)
        except BlockingIOError:
            return
        except ConnectionResetError as exc:
            raise _reset(self.address, exc, step) from None
        except ConnectionRefusedError as exc:
            raise LinkLost(f"the lab at {self.address} closed the connection ({exc})"
                           + _at(step)) from None
        if not peek:
            raise LinkLost(f"the lab at {self.address} closed the connection" + _at(step))
        raise ProtocolError(f"unexpected bytes from {self.address}" + _at(step).replace(
            " at ", " before ") + " (an oversized or unrequested reply)")

    def close(self) -> None:
        if self.sock is not None:
            try:
                self.sock.close()
            finally:
                self.sock = None
                self._poll = None

    def _require(self) -> socket.socket:
        if self.sock is None:
            raise LinkLost(f"not connected to {self.address}")
        return self.sock


def _at(step: int | None) -> str:
    return "" if step is None else f" at step {step}"
