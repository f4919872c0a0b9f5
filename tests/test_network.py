"""A lab at the other end of a socket (design §11): rtdst's SimApp client and server against
each other, against an independent peer (tests/simapp_peer.py: plain socket + struct), and
every fault of §11.4. Loopback (127.0.0.1) only; every server is its own process
(`rtdst lab serve`), every loop is bounded in count and time.
"""

from __future__ import annotations

import json
import os
import select
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from rtdst.cli import app
from rtdst.config import load_config, paper_template
from rtdst.lab.base import InvalidMeasurement, LabError, LabSetup, LabTimeout, validate_measurement
from rtdst.lab.network import LinkLost, NetworkLab, ProtocolError
from rtdst.results import attr_flag, open_result, save
from rtdst.workflow import build, run_test
from simapp_peer import DIE, GET_DAQ, GET_DISP, GET_MASS, SET_TRIAL, PeerClient, PeerServer

HOST = "127.0.0.1"
RTDST = Path(sys.executable).with_name("rtdst")
PEER = Path(__file__).with_name("simapp_peer.py")


def _config(folder: Path, name: str, duration: float, rate: float = 1024.0) -> Path:
    """The paper's system in 2-D on a 2 m mesh (seconds to build), a short record."""
    text = paper_template().replace("dimension = 3 ", "dimension = 2 ").replace(
        "element_size = 1.0 ", "element_size = 2.0 ")
    text = text.replace("[ground_motion]\n", f"[ground_motion]\nduration = {duration}\n")
    text = text.replace("rate_hz = 1024.0", f"rate_hz = {rate}")
    text = text.replace("max_overruns = 0 ", "max_overruns = 100000 ")
    path = folder / name
    path.write_text(text)
    assert load_config(path).analysis.rate_hz == rate
    return path


class Server:
    """`rtdst lab serve` in its own process; its port read from the first stdout line."""

    def __init__(self, config: Path, records: Path, *args: str) -> None:
        self.records = records
        self.log = records.with_suffix(".log")
        self.proc = subprocess.Popen(
            [str(RTDST), "lab", "serve", str(config), "--port", "0", "--records",
             str(records), *args], stdout=subprocess.PIPE, stderr=self.log.open("w"),
            text=True)
        ready = select.select([self.proc.stdout], [], [], 60.0)[0]
        line = self.proc.stdout.readline() if ready else ""
        assert line.startswith("listening on "), (line, self.log.read_text())
        self.url = line.split()[-1]
        self.port = int(self.url.rsplit(":", 1)[1])

    def sessions(self, count: int, wait: float = 20.0) -> list:
        """The first ``count`` session records (waiting for them to be written)."""
        end = time.monotonic() + wait
        while time.monotonic() < end:
            files = sorted(self.records.glob("session-*.nc"))
            if len(files) >= count:
                return [open_result(f) for f in files[:count]]
            time.sleep(0.05)
        raise AssertionError(f"{count} session records not written: {self.log.read_text()}")

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("network")


@pytest.fixture(scope="module")
def small(folder) -> Path:
    return _config(folder, "small.toml", 0.5)


@pytest.fixture(scope="module")
def lockstep(folder, small):
    server = Server(small, folder / "lockstep", "--no-realtime", "--timeout-ms", "3000")
    yield server
    server.stop()


@pytest.fixture(scope="module")
def slow(folder) -> Path:
    """128 Hz loop: a watchdog budget of 23 ms, far above this shared machine's stalls."""
    return _config(folder, "slow.toml", 3.0, rate=128.0)


@pytest.fixture(scope="module")
def realtime(folder, slow):
    server = Server(slow, folder / "realtime", "--budget", "8")
    yield server
    server.stop()


def _compare(a, b, tol: float) -> None:
    names = [k for k in a.data_vars if a[k].dtype.kind == "f" and not k.startswith("step_")]
    assert len(names) > 20
    # only the in-process emulation knows the table's true acceleration (design §12.7)
    assert set(names) - set(b.data_vars) <= {"table_achieved_true"}
    names = [k for k in names if k in b.data_vars]
    for k in names:
        np.testing.assert_allclose(b[k].values, a[k].values, rtol=0, atol=tol, err_msg=k)


@pytest.mark.parametrize("udp", [False, True], ids=["tcp", "udp"])
def test_lockstep_server_in_its_own_process_reproduces_the_in_process_test(
        folder, small, lockstep, udp):
    """Same configuration and seed: the networked test equals the in-process virtual-lab
    test to 1e-9 (the commands and readings travel as exact doubles)."""
    cfg = load_config(small)
    model = build(cfg)
    local = run_test(model, realtime=False)
    if udp:
        server = Server(small, folder / "lockstep-udp", "--no-realtime", "--udp",
                        "--max-sessions", "1")
        try:
            net = run_test(model, realtime=False, lab=NetworkLab(cfg.test.network,
                                                                 url=server.url))
            record = server.sessions(1)[0]
        finally:
            server.stop()
        assert record.attrs["transport"] == "udp"
    else:  # through the command line, as a lab user types it
        out, summary = folder / "net.nc", folder / "net.json"
        result = CliRunner().invoke(app, ["test", str(small), "--no-realtime", "--lab",
                                          lockstep.url, "--out", str(out), "--summary",
                                          str(summary)], env={"COLUMNS": "200"})
        assert result.exit_code == 0, result.output
        assert "link round trip (tcp)" in result.output
        net = open_result(out)
        timing = json.loads(summary.read_text())["timing"]
        assert timing["link"]["round_trips"] == 513 and timing["link"]["lost"] is None
        assert set(timing["link"]["round_trip_us"]) == {"median", "p99", "p999", "max"}
    assert attr_flag(net, "completed") and net.sizes["time"] == local.sizes["time"] == 513
    _compare(local, net, 1e-9)
    assert net["link_round_trip_us"].size == 513


def test_independent_peer_client_against_the_server(lockstep):
    before = _session_count(lockstep)
    peer = PeerClient(HOST, lockstep.port)
    peer.send_id()
    peer.send(1)  # open
    for k in range(5):
        peer.send(SET_TRIAL, (0.0, 0.0, 0.2, k / 1024))
        peer.send(GET_DAQ)
        daq = peer.recv()
        # daq: disp [u_floor ×4, x_table], vel [v_table], accel [a_floor ×4, a_table], shear ×4
        assert all(np.isfinite(daq[:15])) and daq[15:] == (0.0,) * (256 - 15)
        peer.send(5, (0.0, 0.0, 0.2, k / 1024))  # commitState: no reply
    peer.send(GET_DISP)
    disp_only = peer.recv()
    assert disp_only[:5] == daq[:5] and disp_only[5:] == (0.0,) * 251
    peer.send(GET_MASS)
    assert peer.recv() == (0.0,) * 256  # a shaking table offers no matrices
    peer.send(DIE)
    assert peer.closed_by_server()
    record = _wait_new_record(lockstep, before)
    assert record.attrs["completed"] == 1 and record.attrs["updates"] == 5
    assert "client ended the session (DIE)" in record.attrs["stopped_because"]
    assert np.all(record["target"].values[:5] == 0.2)
    assert record["table_command"].values[-1] == 0.0  # brought to rest after the session
    assert np.all(record["phase"].values[5:] == 3)


@pytest.fixture(scope="module")
def lockstep_udp(folder, small):
    server = Server(small, folder / "lockstep-udp-any", "--no-realtime", "--udp",
                    "--timeout-ms", "3000")
    yield server
    server.stop()


def _openfresco_steps(peer: PeerClient, steps: int) -> np.ndarray:
    """``steps`` lockstep steps written as OpenFresco's generic client does — commitState,
    setTrialResponse, getDaqResponse, each its own write, then a blocking read; the time of
    each step (s)."""
    out = np.zeros(steps)
    for k in range(steps):
        t0 = time.perf_counter()
        if k:
            peer.send(5, (0.0, 0.0, 0.1, (k - 1) / 1024))
        peer.send(SET_TRIAL, (0.0, 0.0, 0.1, k / 1024))
        peer.send(GET_DAQ)
        daq = peer.recv()
        out[k] = time.perf_counter() - t0
        assert all(np.isfinite(daq[:15]))
    return out


@pytest.mark.parametrize("transport, kw", [
    ("tcp", {}), ("udp", {"datagram": 512}), ("udp", {"datagram": 512, "hello": False})],
    ids=["tcp-nagle", "udp-512", "udp-512-no-hello"])
def test_an_openfresco_like_client_runs_lockstep_at_link_speed(request, transport, kw):
    """A client that writes like OpenFresco's C library (Nagle on, one write per message;
    UDP in 512-byte datagrams, with or without the hello): each step at link speed (median
    ≤ 1 ms; with a delayed ACK it was 44 ms over TCP, and over UDP the server refused the
    512-byte parts), the replies gathered from 512-byte datagrams, the session complete."""
    server = request.getfixturevalue("lockstep" if transport == "tcp" else "lockstep_udp")
    before = _session_count(server)
    peer = PeerClient(HOST, server.port, transport == "udp", openfresco=True, **kw)
    peer.send_id()
    times = _openfresco_steps(peer, 200)
    peer.send(DIE)
    peer.close()
    record = _wait_new_record(server, before)
    assert record.attrs["completed"] == 1 and record.attrs["updates"] == 200
    assert np.median(times) <= 1e-3, np.percentile(times, [50, 90, 99])


def test_an_openfresco_like_client_runs_10_s_in_real_time_without_a_drop(folder, small):
    """The same client (Nagle on, one write per message) paced at 1024 Hz for 10 s against
    a real-time server with the default watchdog budget: no drop (before the immediate ACK
    the watchdog dropped it after update 2)."""
    from simapp_peer import paced_client

    server = Server(small, folder / "realtime-openfresco", "--max-sessions", "1")
    try:
        paced_client(HOST, server.port, 1024.0, 10240, openfresco=True)
        record = server.sessions(1)[0]
    finally:
        server.stop()
    assert record.attrs["completed"] == 1, record.attrs["stopped_because"]
    assert record.attrs["updates"] == 10240 and json.loads(record.attrs["watchdog"]) == []


def _session_count(server: Server) -> int:
    return len(list(server.records.glob("session-*.nc")))


def _wait_new_record(server: Server, before: int):
    records = server.sessions(before + 1)
    return records[-1]


def test_second_client_is_refused_and_the_first_goes_on(lockstep):
    before = _session_count(lockstep)
    first = PeerClient(HOST, lockstep.port)
    first.send_id()
    first.send(SET_TRIAL, (0.0, 0.0, 0.1, 0.0))
    first.send(GET_DAQ)
    first.recv()
    second = PeerClient(HOST, lockstep.port)
    assert second.closed_by_server(5.0)
    first.send(GET_DAQ)
    assert len(first.recv()) == 256
    first.send(DIE)
    record = _wait_new_record(lockstep, before)
    assert record.attrs["completed"] == 1
    assert "another client is connected (one at a time)" in lockstep.log.read_text()


@pytest.mark.parametrize("fault, message", [
    ("sizes", "sizeDaq[accel] = 4 (expected 5)"),
    ("garbled", "garbled message: action 3.5"),
    ("unknown", "unknown action 42"),
    ("nan", "non-finite table command nan"),
    ("short", "short message"),
])
def test_each_malformed_message_ends_the_session_safely(lockstep, fault, message):
    """Message, ramp-down, complete reopenable record — and the server serves on."""
    before = _session_count(lockstep)
    peer = PeerClient(HOST, lockstep.port)
    if fault == "sizes":
        peer.send_id(daq=(5, 1, 4, 4, 0))
    else:
        peer.send_id()
        for k in range(3):
            peer.send(SET_TRIAL, (0.0, 0.0, 0.3, k / 1024))
            peer.send(GET_DAQ)
            peer.recv()
        if fault == "garbled":
            peer.send(3.5)
        elif fault == "unknown":
            peer.send(42)
        elif fault == "nan":
            peer.send(SET_TRIAL, (0.0, 0.0, float("nan"), 0.0))
        else:
            peer.sock.sendall(peer.pack(SET_TRIAL)[:100])
            peer.sock.shutdown(1)
    assert peer.closed_by_server()
    record = _wait_new_record(lockstep, before)
    assert message in record.attrs["stopped_because"], record.attrs["stopped_because"]
    assert record.attrs["completed"] == 0
    if fault != "sizes":
        assert record.attrs["updates"] == 3
        assert record["table_command"].values[-1] == 0.0
        assert "table ramped to zero" in record.attrs["stopped_because"]
        assert json.loads(record.attrs["watchdog"])[0]["update"] == 3


def test_client_size_mismatch_is_named_on_both_sides(lockstep, small):
    """A client map without the storey shears: the server refuses the handshake."""
    cfg = load_config(small).test.network
    lab = NetworkLab(cfg.model_copy(update={"daq": cfg.daq.model_copy(update={"force": []})}),
                     url=lockstep.url)
    before = _session_count(lockstep)
    with pytest.raises(LinkLost, match=r"(closed|reset) the connection.*; the lab dropped "
                                       r"the link before its first reply"):
        lab.open(LabSetup(1 / 1024, 4, 10))  # its round trips before the clock
    lab.close()
    record = _wait_new_record(lockstep, before)
    assert "sizeDaq[force] = 0 (expected 4)" in record.attrs["stopped_because"]


def test_ping_command(lockstep, small):
    result = CliRunner().invoke(app, ["lab", "ping", lockstep.url, "--config", str(small),
                                      "--count", "50"], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    text = " ".join(result.output.split())  # the console's width is fixed at its import
    assert "50 round trips" in text and "p99.9" in text
    assert "daq [disp 5, vel 1, accel 5, force 4], dataSize 256" in text
    refused = CliRunner().invoke(app, ["lab", "ping", "tcp://127.0.0.1:9", "--count", "5"])
    assert refused.exit_code == 4 and "connection refused" in refused.output  # LAB_FAILURE


# ------------------------------------------------------------------ rtdst's client vs a peer
@pytest.mark.parametrize("udp", [False, True], ids=["tcp", "udp"])
def test_client_against_an_independent_peer_server(udp):
    """ID message, ctrl layout (command, its trapezoidal integrals, time), commitState of the
    previous step, DIE; DAQ mapped with units (accelerations in g on the wire)."""
    g = 9.80665
    peer = PeerServer(udp=udp, daq=lambda k: [0.001 * k] * 5 + [0.5] + [k * 1.0] * 5
                      + [10.0] * 4)
    peer.start()
    from rtdst.config.schema import NetworkLabConfig, WireUnits

    cfg = NetworkLabConfig(url=f"{'udp' if udp else 'tcp'}://{HOST}:{peer.port}",
                           units=WireUnits(accel="g"))
    lab = NetworkLab(cfg)
    dt = 0.01
    lab.open(LabSetup(dt, 4, 3))
    commands = [1.0, 3.0, -1.0]
    for k, a in enumerate(commands):
        lab.command(k, a)
        m = lab.measure()
        np.testing.assert_allclose(m.floor_acceleration, k * g)
        assert m.table_acceleration == pytest.approx(k * g)
        assert m.table_velocity == 0.5 and m.table_displacement == pytest.approx(0.001 * k)
        np.testing.assert_allclose(m.floor_displacement, 0.001 * k)
        np.testing.assert_allclose(lab.storey_shear, 10.0)
    lab.close()
    peer.join(5)
    assert peer.error is None
    assert peer.id == (1, 1, 1, 0, 1, 5, 1, 5, 4, 0, 256)
    trials = [m for m in peer.messages if m[0] == SET_TRIAL]
    v = [0.0, 0.5 * dt * (1 + 3), 0.5 * dt * (1 + 3) + 0.5 * dt * (3 - 1)]
    x = [0.0, dt * 0 + 0.25 * dt * dt * 4, 0.0]
    x[2] = x[1] + dt * v[1] + 0.25 * dt * dt * 2
    for k, m in enumerate(trials):
        # [action, disp, vel, accel (g), time]
        assert m[1] == pytest.approx(x[k]) and m[2] == pytest.approx(v[k])
        assert m[3] == pytest.approx(commands[k] / g) and m[4] == pytest.approx(k * dt)
    actions = [int(m[0]) for m in peer.messages]
    # open, getDaq round trips before the clock, then commit k−1 before trial k
    assert actions == [1] + [6] * 16 + [3, 6, 5, 3, 6, 5, 3, 6, 5, 99]
    assert peer.messages[19][1:5] == trials[0][1:5]


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler (cc)")
@pytest.mark.parametrize("transport", ["tcp", "udp"])
def test_ping_against_a_c_simapp_site_server(tmp_path, transport):
    """A second, compiled peer: bench/floor_pingpong.c's SimApp site server (C, as
    OpenFresco's is; the benchmark measures rtdst's client against it) takes the handshake
    and 300 round trips, each reply of the announced 256 float64."""
    from rtdst.realtime.ping import ping

    exe = tmp_path / "floor_pingpong"
    source = Path(__file__).parents[1] / "bench" / "floor_pingpong.c"
    subprocess.run([shutil.which("cc"), "-O2", "-o", str(exe), str(source)], check=True)
    server = subprocess.Popen([str(exe), "simapp", transport, "block"], stdout=subprocess.PIPE,
                              text=True)
    try:
        url = f"{transport}://{HOST}:{server.stdout.readline().strip()}"
        for _ in range(2):  # one client after another, as a site server serves them
            r = ping(url, 4, count=300, rate_hz=2048.0)
            assert r["round_trips"] == 300 and r["lost"] is None
            assert r["stopped_because"].startswith("completed")
            assert r["sizes"].endswith("dataSize 256")
    finally:
        server.kill()
        server.wait()


def test_the_table_reference_sent_is_the_band_limited_motion_the_limits_check():
    """With the table's high-pass (0.5 Hz) the disp/vel references sent with each command
    are the limits' reference motion (``Lab.reference``, to round-off), and for a constant
    command ``c`` from rest they follow the closed-form step response of
    ``x'' + √2 ω x' + ω² x = c`` (ζ = 1/√2; trapezoid at ω·dt = 0.031: ≤ 1e-3 of the
    static displacement ``c/ω²``) — bounded, where the plain double integral grows as
    ``c t²/2`` (here 50 m after 10 s)."""
    from rtdst.config.schema import NetworkLabConfig
    from rtdst.lab.base import TableLimits

    peer = PeerServer()
    peer.start()
    lab = NetworkLab(NetworkLabConfig(url=f"tcp://{HOST}:{peer.port}"))
    dt, n, c, f = 0.01, 1000, 1.0, 0.5
    lab.open(LabSetup(dt, 4, n, limits=TableLimits(high_pass=f)))
    reference = []
    for k in range(n):
        lab.command(k, c)
        reference.append(lab.reference)
    lab.close()
    peer.join(5)
    assert peer.error is None
    trials = np.array([m[1:3] for m in peer.messages if m[0] == SET_TRIAL])
    ref = np.array(reference)
    np.testing.assert_allclose(trials[:, 0], ref[:, 2], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(trials[:, 1], ref[:, 1], rtol=1e-12, atol=1e-15)
    w = 2 * np.pi * f
    z = 1 / np.sqrt(2)
    wd = w * np.sqrt(1 - z * z)
    t = np.arange(n) * dt
    x = c / w**2 * (1 - np.exp(-z * w * t) * (np.cos(wd * t) + z / np.sqrt(1 - z * z)
                                                * np.sin(wd * t)))
    np.testing.assert_allclose(trials[:, 0], x, atol=1e-3 * c / w**2)
    assert abs(trials[-1, 0] - c / w**2) < 1e-3 * c / w**2


@pytest.mark.parametrize("fault, error, match", [
    ("close", LinkLost, r"closed the connection.* at step 2"),
    ("nan", InvalidMeasurement, "non-finite measurement at step 1"),
    ("silent", LabTimeout, "no reply from tcp"),
    ("oversize", ProtocolError, "oversized datagram"),
    ("oversize-tcp", ProtocolError, "unexpected bytes from tcp.* before step 2"),
])
def test_client_faults_with_a_peer_server(fault, error, match):
    udp = fault == "oversize"
    kw = {"close": {"close_after": 2}, "nan": {"reply_nan_at": 2}, "silent": {"silent_at": 2},
          "oversize": {"oversize_at": 2}, "oversize-tcp": {"oversize_at": 2}}[fault]
    peer = PeerServer(udp=udp, **kw)
    peer.start()
    from rtdst.config.schema import NetworkLabConfig

    lab = NetworkLab(NetworkLabConfig(url=f"{'udp' if udp else 'tcp'}://{HOST}:{peer.port}",
                                      timeout_ms=300))
    lab.open(LabSetup(0.01, 4, 5))
    lab.command(0, 0.1)
    t0 = time.monotonic()
    with pytest.raises(error, match=match):
        lab.command(1, 0.1)
        validate_measurement(lab.measure(), 1)
        lab.command(2, 0.1)
    assert time.monotonic() - t0 < 3.0
    lab.close()


@pytest.mark.parametrize("reset", [False, True], ids=["closed", "reset"])
def test_ping_exits_4_when_the_server_drops_the_link_mid_way(tmp_path, reset):
    """`rtdst lab ping` against a server that drops the link after 36 of 100 round trips:
    exit 4 (lab failure), said on screen, the figures still written; a reset connection is
    named a reset, an orderly close points at the lab's record (its watchdog)."""
    peer = PeerServer(close_after=36, reset=reset)
    peer.start()
    out = tmp_path / "ping.json"
    result = CliRunner().invoke(app, ["lab", "ping", f"tcp://{HOST}:{peer.port}", "--count",
                                      "100", "--rate", "512", "--json", str(out)],
                                env={"COLUMNS": "200"})
    peer.join(10)
    assert result.exit_code == 4, result.output
    text = " ".join(result.output.split())
    assert "the link failed: 36 of 100 round trips" in text, text
    if reset:
        assert "reset the connection" in text and "watchdog" not in text
    else:
        assert "closed the connection" in text and "watchdog" in text
    figures = json.loads(out.read_text())
    assert figures["round_trips"] == 36 and figures["lost"]


def test_connection_refused_is_named():
    lab = NetworkLab(url="tcp://127.0.0.1:9")
    with pytest.raises(LabError, match=r"connection refused by tcp://127\.0\.0\.1:9"):
        lab.open(LabSetup(0.01, 4, 5))


# ------------------------------------------------------------------ real time, watchdog
def test_late_update_inside_the_budget_goes_on_beyond_it_the_watchdog_ramps_down(realtime):
    """128 Hz loop, controller 256 Hz, budget 8 periods (62.5 ms; late beyond 1.5 periods,
    11.7 ms): a pause of 2.5 periods (≥ 19.5 ms) is counted late and the test goes on; one
    of 16 periods (125 ms) trips the watchdog, which ramps the table to zero by itself. The
    margins (≥ 40 ms either side) are far above this shared machine's stalls."""
    from simapp_peer import paced_client

    before = _session_count(realtime)
    paced_client(HOST, realtime.port, 128.0, 60, gaps={30: 2.5})
    ok = _wait_new_record(realtime, before)
    assert ok.attrs["completed"] == 1 and ok.attrs["updates"] == 60
    assert ok.attrs["late_updates"] >= 1
    assert max(json.loads(ok.attrs["late_gaps_ms"])) >= 2.5e3 / 128
    phases = ok["phase"].values
    assert {1, 2, 3} <= set(phases)  # corrector, predictor during the pause, ramp at the end
    assert ok.attrs["controller_rate_hz"] == 256.0

    before += 1
    with pytest.raises((ConnectionError, OSError, AssertionError)):
        paced_client(HOST, realtime.port, 128.0, 60, gaps={30: 16.0})
    tripped = _wait_new_record(realtime, before)
    why = tripped.attrs["stopped_because"]
    assert "watchdog: no update for" in why and "> budget 8 loop periods" in why, why
    assert tripped.attrs["completed"] == 0 and tripped.attrs["updates"] == 30
    cmd = tripped["table_command"].values
    assert cmd[-1] == 0.0 and np.any(cmd[tripped["phase"].values == 3] != 0.0)
    assert json.loads(tripped.attrs["watchdog"])[0]["reason"].startswith("watchdog")


@pytest.fixture(scope="module")
def realtime_udp(folder, slow):
    server = Server(slow, folder / "realtime-udp", "--udp", "--budget", "8")
    yield server
    server.stop()


@pytest.mark.parametrize("transport", ["tcp", "udp"])
def test_the_compiled_controller_steps_the_lab_as_lab_command_does(request, transport, slow):
    """With the virtual lab in real time the whole controller loop is one kernel (design
    §11.9), over TCP and UDP. Its record, replayed command by command through a fresh lab of
    the same configuration — ``Lab.command`` with its limit check for every tick,
    ``safe_command`` for the ramp-down — gives every reading again to round-off (the virtual
    lab is deterministic, its noise seeded): the kernel checks, steps and records the lab as
    the Python loop does. Over UDP a stranger's datagram in the middle is refused with a
    message and the session goes on."""
    from rtdst.cli.lab import _physical
    from rtdst.lab.factory import lab_from_config, table_limits
    from simapp_peer import paced_client

    server = request.getfixturevalue("realtime" if transport == "tcp" else "realtime_udp")
    before = _session_count(server)
    udp = transport == "udp"
    client = threading.Thread(target=paced_client, args=(HOST, server.port, 128.0, 48),
                              kwargs={"udp": udp})
    client.start()
    if udp:
        time.sleep(0.2)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as stranger:
            stranger.sendto(b"x" * 16, (HOST, server.port))
    client.join(30)
    rec = _wait_new_record(server, before)
    assert rec.attrs["controller"] == "compiled" and rec.attrs["completed"] == 1
    assert rec.attrs["updates"] == 48
    from rtdst.host.cpu_latency import DEVICE  # `lab serve` asks by default (§11.11)
    idle = "idle CPUs poll" if os.access(DEVICE, os.W_OK) else "CPU latency request refused"
    assert f"idle CPUs: {idle}" in rec.attrs["scheduling"], rec.attrs["scheduling"]
    if udp:
        assert "another client is connected (one at a time); 16-byte datagram ignored" in \
            server.log.read_text()
    cfg = load_config(slow)
    building = _physical(cfg)
    lab = lab_from_config(cfg, building)
    lab.open(LabSetup(0.5 / cfg.analysis.rate_hz, building.n, None, table_limits(cfg),
                      building.name))
    phase = rec["phase"].values
    readings = np.column_stack([rec["floor_acceleration"].values,
                                rec["table_acceleration"].values,
                                rec["table_displacement"].values,
                                rec["table_velocity"].values,
                                rec["floor_displacement"].values,
                                rec["storey_shear"].values])
    assert len(phase) > 100 and set(phase) >= {1, 3}
    for k, c in enumerate(rec["table_command"].values):
        (lab.safe_command if phase[k] == 3 else lab.command)(k, float(c))
        again = np.concatenate([lab.measure().buffer, lab.storey_shear])
        np.testing.assert_allclose(again, readings[k], rtol=1e-12, atol=1e-12,
                                   err_msg=f"tick {k}")
    lab.close()
    assert np.all(np.diff(rec["time"].values) == pytest.approx(0.5 / 128.0))


def test_killed_client_process_the_server_ramps_down_and_keeps_its_record(realtime):
    before = _session_count(realtime)
    client = subprocess.Popen([sys.executable, str(PEER), HOST, str(realtime.port), "128",
                               "100000"])
    try:
        time.sleep(1.0)
    finally:
        client.kill()
        client.wait(5)
    record = _wait_new_record(realtime, before)
    why = record.attrs["stopped_because"]
    assert ("client closed the connection" in why or "reset" in why), why
    assert record.attrs["updates"] > 20
    assert record["table_command"].values[-1] == 0.0
    assert "table ramped to zero" in why


def test_killed_server_process_the_client_stops_and_keeps_every_step(folder, slow):
    """Real-time test at 128 Hz against a real-time server killed after 0.6 s: the client
    stops with the message, tries the ramp (the link is gone), and its file is complete."""
    server = Server(slow, folder / "killed")
    cfg = load_config(slow)
    model = build(cfg)

    def kill_after_handshake() -> None:
        end = time.monotonic() + 300  # the client builds its test first: slow when loaded
        while "handshake" not in server.log.read_text() and time.monotonic() < end:
            time.sleep(0.02)
        time.sleep(0.6)
        server.proc.kill()

    killer = threading.Thread(target=kill_after_handshake, daemon=True)
    killer.start()
    try:
        ds = run_test(model, realtime=True, lab=NetworkLab(cfg.test.network, url=server.url))
    finally:
        killer.join(310)
        server.stop()
    why = ds.attrs["stopped_because"]
    assert not attr_flag(ds, "completed")
    assert "closed the connection" in why or "reset" in why, why
    assert "interrupted after 0 of" in why  # the ramp met the lost link at once
    n = ds.sizes["time"]
    assert 5 < n < 3 * 128  # stopped well before the end of the 3 s record
    path = save(ds, folder / "killed.nc")
    back = open_result(path)
    assert back.sizes["time"] == n and np.all(np.isfinite(back["S1_acceleration"].values))
    assert json.loads(back.attrs["timing"])["link"]["lost"] is not None


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_ctrl_c_on_the_lab_side_ramps_down_and_tells_the_client(folder, small, signum):
    """SIGINT, SIGTERM or SIGHUP to `rtdst lab serve` mid-session: it drops the link, ramps
    its table to zero, writes the record and exits 130; the client's next round trip fails
    at once."""
    name = signal.Signals(signum).name
    server = Server(small, folder / f"interrupted-{name}", "--no-realtime")
    try:
        peer = PeerClient(HOST, server.port)
        peer.send_id()
        for k in range(3):
            peer.send(SET_TRIAL, (0.0, 0.0, 0.4, k / 1024))
            peer.send(GET_DAQ)
            peer.recv()
        server.proc.send_signal(signum)
        assert peer.closed_by_server(wait=30.0)  # a bound, not a timing: a loaded CI is slow
        assert server.proc.wait(20) == 130
        record = server.sessions(1)[0]
    finally:
        server.stop()
    assert f"interrupted on the lab side ({name})" in record.attrs["stopped_because"]
    assert record["table_command"].values[-1] == 0.0 and record.attrs["updates"] == 3


def test_sigterm_to_the_lab_server_mid_test_stops_both_sides_with_their_codes(folder, slow):
    """`rtdst lab serve` (real time) gets SIGTERM while `rtdst test` runs against it: the
    server ramps its table to zero, writes the session record and exits 130; the client hears
    the link go, stops, writes every step it ran and exits 4 (the lab failed)."""
    server = Server(slow, folder / "sigterm-mid-test", "--budget", "8")
    out = folder / "sigterm-mid-test.nc"
    try:
        client = subprocess.Popen(
            [str(RTDST), "test", str(slow), "--lab", server.url, "--out", str(out)],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        end = time.monotonic() + 300  # the client compiles its loop first (a bound)
        while "handshake" not in server.log.read_text():
            assert client.poll() is None and time.monotonic() < end, client.stdout.read()
            time.sleep(0.05)
        time.sleep(1.0)  # mid-session: the record is 3 s long
        server.proc.send_signal(signal.SIGTERM)
        assert server.proc.wait(30) == 130, server.log.read_text()
        text = client.communicate(timeout=60)[0]
        assert client.returncode == 4, text
        record = server.sessions(1)[0]
    finally:
        server.stop()
    assert "interrupted on the lab side (SIGTERM)" in record.attrs["stopped_because"]
    assert "ramped to zero" in record.attrs["stopped_because"]
    assert record["table_command"].values[-1] == 0.0
    ds = open_result(out)
    assert ds.attrs["stop_cause"] == "lab" and 0 < ds.sizes["time"] < 3 * 128 + 1
    assert "Traceback" not in text


def test_ctrl_c_on_the_numerical_side_ramps_down_over_the_live_link(lockstep):
    """Ctrl-C in the loop: the executive's ramp-down goes to the lab through the link, then
    DIE; the lab side records every ramp command, ending on exactly zero."""
    from rtdst.realtime.executive import RampDown, run_realtime

    before = _session_count(lockstep)
    lab = NetworkLab(url=lockstep.url)
    lab.open(LabSetup(1 / 1024, 4, 200))

    def step(k: int) -> None:
        if k == 50:
            raise KeyboardInterrupt
        lab.command(k, 0.5)

    outcome = run_realtime(step, 200, 1024.0, realtime=False,
                           ramp=RampDown(lab.safe_command, lambda: 0.5, duration=0.1))
    lab.close()
    assert "stopped by SIGINT at step 50" in outcome.stopped_because
    assert "ramped to zero (102 commands" in outcome.stopped_because
    record = _wait_new_record(lockstep, before)
    assert record.attrs["completed"] == 1 and record.attrs["updates"] == 50 + 102
    target = record["target"].values
    assert target[49] == 0.5 and target[50 + 101] == 0.0 and np.all(np.diff(target[49:152]) <= 0)


# ------------------------------------------------------------------ security, served labs
def test_allow_list_refuses_other_clients_and_public_binds_warn(small):
    """The server (in a thread here) refuses a client not on its allow-list and says so; a
    bind to anything but loopback is warned about (checked without binding one)."""
    from rtdst.lab.network import ChannelMap, LabServer, ServeOptions
    from rtdst.lab.network.server import bind_warning

    cfg = load_config(small)
    lines: list[str] = []
    server = LabServer(lambda: _ideal_lab(cfg, None), ChannelMap.resolve(cfg.test.network, 4),
                       ServeOptions(loop_dt=1 / 1024, port=0, allow=("10.9.8.7",),
                                    realtime=False, record_dir=small.parent / "allow"),
                       log=lines.append)
    _, port = server.bind()
    thread = threading.Thread(target=server.serve, daemon=True)
    thread.start()
    peer = PeerClient(HOST, port)
    assert peer.closed_by_server(10.0)
    server.close()
    thread.join(10)
    assert any("refused 127.0.0.1" in line and "not in the allow-list" in line
               for line in lines), lines
    assert server.sessions == []
    assert bind_warning("127.0.0.1", ()) is None
    warn = bind_warning("192.0.2.10", ())
    assert "no authentication" in warn and "--allow" in warn
    assert "only 192.0.2.1 are accepted" in bind_warning("192.0.2.10", ("192.0.2.1",))


def _ideal_lab(cfg, building):
    """A user's lab factory, as `rtdst lab serve --lab module:Class` names one."""
    from rtdst.lab.factory import lab_from_config
    from rtdst.substructures.building import build_building

    physical = next(b for b in cfg.buildings if b.role == "physical")
    return lab_from_config(cfg, building or build_building(physical), kind="ideal")


def test_a_user_lab_named_module_colon_factory(small):
    from rtdst.lab.factory import lab_from_config
    from rtdst.lab.virtual import VirtualLab
    from rtdst.substructures.building import build_building

    cfg = load_config(small)
    s1 = build_building(next(b for b in cfg.buildings if b.role == "physical"))
    assert isinstance(lab_from_config(cfg, s1, kind="test_network:_ideal_lab"), VirtualLab)
    with pytest.raises(LabError, match="cannot import 'nothing' from 'test_network'"):
        lab_from_config(cfg, s1, kind="test_network:nothing")
    with pytest.raises(LabError, match=r"returned str, not a rtdst\.lab\.Lab"):
        lab_from_config(cfg, s1, kind="test_network:_not_a_lab")


def _not_a_lab(cfg, building) -> str:
    return "a lab"


def test_scheduling_claims_fall_back_and_say_what_was_granted():
    """A CPU the machine has not is refused and said so; nothing asked: the OS's default."""
    from rtdst.lab.network.server import claim_scheduling

    before = os.sched_getaffinity(0)
    assert "refused" in claim_scheduling(4096, None)
    assert os.sched_getaffinity(0) == before
    assert claim_scheduling(None, None).startswith("default (cpus ")


def test_an_update_is_timed_by_the_kernel_s_receive_stamp_not_by_the_read():
    """A message that waited 30 ms in the socket (the server busy or stalled) is timed when
    it came (Linux ``SO_TIMESTAMPNS``; within 1 ms before the send — the wall clock and the
    performance counter agree to some 10 µs — and 10 ms after it, this shared machine's
    stalls); a stamp from before the previous reply (a wall-clock step) falls back to the
    time of the read."""
    from rtdst.lab.network.server import _ANC, _SO_TIMESTAMPNS, arrival_time

    if _SO_TIMESTAMPNS is None:
        pytest.skip("receive timestamps are Linux's")
    a, b = socket_pair()
    b.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
    for _ in range(100):  # Linux turns receive stamping on from a work queue, a bit later
        a.sendall(b"w")
        if b.recvmsg_into([bytearray(1)], _ANC)[1]:
            break
        time.sleep(0.01)
    sent = time.perf_counter_ns()
    a.sendall(b"x" * 64)
    time.sleep(0.03)
    n, anc, _, _ = b.recvmsg_into([bytearray(64)], _ANC)
    read = time.perf_counter_ns()
    got = arrival_time(anc, 0)
    assert n == 64 and sent - 1_000_000 <= got <= sent + 10_000_000
    assert read - got >= 20_000_000
    assert arrival_time(anc, read + 2_000_000) >= read
    assert arrival_time([], 0) >= read
    a.close()
    b.close()


def socket_pair():
    """A connected TCP pair on loopback (timestamps are an IP socket's)."""

    listener = socket.create_server((HOST, 0))
    a = socket.create_connection(listener.getsockname())
    b, _ = listener.accept()
    listener.close()
    return a, b


# ------------------------------------------------------------------ which side guards what
@pytest.fixture(scope="module")
def el_centro(folder) -> Path:
    """The paper's system with its defaults (El Centro, whole record), 2-D on a 2 m mesh."""
    path = folder / "el_centro.toml"
    path.write_text(paper_template().replace("dimension = 3 ", "dimension = 2 ").replace(
        "element_size = 1.0 ", "element_size = 2.0 "))
    return path


def _max_table_displacement(record) -> float:
    return float(np.abs(record["table_displacement"].values).max())


@pytest.mark.parametrize("limited", ["none", "client", "lab"])
def test_the_stroke_is_guarded_on_the_motion_the_table_makes(folder, el_centro, limited):
    """The whole El Centro record over loopback (lockstep) with the defaults completes: the
    numerical side checks its limits on the command through the table's high-pass (the
    identified table model's), not on a plain double integral that drifted to −0.99 m while
    the table moved 0.05 m. A real stroke overrun still stops inside the limit (0.03 m)
    whichever side has it: the numerical side refuses the command (and ramps down over the
    link), or the lab side refuses it (and drops the link, ramping down itself) — inside it
    to the virtual table's tracking error of its reference (0.7 % here)."""
    lab_args = ["--set", "test.limits.displacement=0.03"] if limited == "lab" else []
    server = Server(el_centro, folder / f"stroke-{limited}", "--no-realtime",
                    "--max-sessions", "1", *lab_args)
    try:
        client_args = ["--set", "test.limits.displacement=0.03"] if limited == "client" else []
        result = CliRunner().invoke(app, ["test", str(el_centro), "--no-realtime", "--lab",
                                          server.url, "--summary", str(folder / f"{limited}.json"),
                                          *client_args], env={"COLUMNS": "200"})
        record = server.sessions(1, wait=60)[0]
    finally:
        server.stop()
    text = " ".join(result.output.split())
    if limited == "none":
        assert result.exit_code == 0, text
        assert record.attrs["completed"] == 1 and record.attrs["updates"] == 31929
        assert 0.02 < _max_table_displacement(record) < 0.2
        return
    assert result.exit_code in (3, 4), text
    # the limits act on the reference motion; the table follows it to its tracking error
    assert _max_table_displacement(record) <= 0.03 * 1.02
    if limited == "client":
        assert "table displacement limit" in text and result.exit_code == 3, text
        assert "client ended the session" in record.attrs["stopped_because"]
    else:
        assert "table displacement limit" in record.attrs["stopped_because"]
        assert record.attrs["completed"] == 0 and result.exit_code == 4, text
