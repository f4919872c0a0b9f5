"""The client's UDP messages of one step in one ``sendmmsg`` (design §11.11): on a real
loopback UDP pair, with a plain ``socket`` receiver (not the code under test), each message
arrives as one datagram of its own bytes, in order; a lab that has gone is a lost link."""

from __future__ import annotations

import socket
import sys
import time

import numpy as np
import pytest

from rtdst.lab.network.link import ClientLink, LinkLost
from rtdst.lab.network.simapp import MAX_UDP_DATAGRAM

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="sendmmsg is Linux's")
NB = 2048


def _link_to(port: int) -> ClientLink:
    link = ClientLink(f"udp://127.0.0.1:{port}", 1.0)
    link.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    link.sock.connect(("127.0.0.1", port))
    return link


def _messages(count: int) -> bytearray:
    """``count`` messages of NB bytes, message i filled with float64 i+1 (its own bytes)."""
    return bytearray(np.repeat(np.arange(1.0, count + 1), NB // 8).tobytes())


@pytest.mark.parametrize(("first", "count"), [(0, 3), (1, 2), (2, 1)])
def test_each_message_is_one_datagram_of_its_own_bytes_in_order(first, count):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as lab:
        lab.bind(("127.0.0.1", 0))
        lab.settimeout(2.0)
        link = _link_to(lab.getsockname()[1])
        buffer = _messages(3)
        try:
            assert link.prepare_batch(buffer, NB)
            link.send_batch(first, count)
            got = [lab.recv(NB + 1) for _ in range(count)]
            lab.settimeout(0.05)
            with pytest.raises(TimeoutError):  # nothing more than asked for
                lab.recv(NB + 1)
        finally:
            link.close()
    assert [len(d) for d in got] == [NB] * count
    for i, d in enumerate(got):
        assert d == bytes(buffer[(first + i) * NB:(first + i + 1) * NB])


def test_the_batch_sends_what_the_buffer_holds_when_sent_not_when_prepared():
    """The headers point into the step's buffer: a message encoded after prepare_batch (as
    every step's is) goes out as it is at the send."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as lab:
        lab.bind(("127.0.0.1", 0))
        lab.settimeout(2.0)
        link = _link_to(lab.getsockname()[1])
        buffer = _messages(2)
        try:
            link.prepare_batch(buffer, NB)
            np.frombuffer(buffer, np.float64)[NB // 8] = 42.0
            link.send_batch(1, 1)
            assert np.frombuffer(lab.recv(NB + 1), np.float64)[0] == 42.0
        finally:
            link.close()


def test_no_batch_over_tcp_or_for_a_message_of_several_datagrams():
    assert not ClientLink("tcp://127.0.0.1:9", 1.0).prepare_batch(bytearray(3 * NB), NB)
    big = MAX_UDP_DATAGRAM + 8
    assert not ClientLink("udp://127.0.0.1:9", 1.0).prepare_batch(bytearray(3 * big), big)


def test_a_lab_that_has_gone_is_a_lost_link():
    """Sending to a loopback port nobody holds: Linux answers with an ICMP port unreachable,
    which the next send reports (ECONNREFUSED) — a lost link, with the address."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as gone:
        gone.bind(("127.0.0.1", 0))
        port = gone.getsockname()[1]
    link = _link_to(port)
    buffer = _messages(3)
    try:
        link.prepare_batch(buffer, NB)
        with pytest.raises(LinkLost, match=rf"udp://127\.0\.0\.1:{port} closed the connection "
                                           r"\(ECONNREFUSED"):
            for _ in range(20):
                link.send_batch(0, 3)
                time.sleep(0.01)
    finally:
        link.close()
