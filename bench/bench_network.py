"""Benchmark the network lab over loopback (design §11.6).

    .venv/bin/python bench/bench_network.py [--json PATH | --no-json]
        [--seconds 10] [--rounds 2] [--sched default,shared-fifo,pinned-fifo] [--old-src DIR]
        [--duration SECONDS_OF_RECORD] [--no-test] [--no-ping] [--budget 3]
        [--idle poll,halt]

Every measurement runs in child processes (client and server), each preceded by a bare busy
loop of the same length in this process (the gaps between successive clock reads: the
machine's own stalls in the same minute — the machine is a 2-core VM shared by other
engineers, so figures are only comparable with that baseline):

1. **floor**: a bare Python ping-pong over loopback (plain ``socket`` + ``struct``, both
   processes, the SimApp message sizes: three 2 KiB messages out, one back, at 1024 Hz) —
   what any Python client/server pair costs on this machine — and the same in C
   (``floor_pingpong.c``, compiled with the system's ``cc``; skipped with a note if there is
   none), receivers blocking in ``recv`` and, the best case, both sides spinning: what the
   machine itself allows any program.
2. **round trip** at 1024 Hz (``rtdst lab ping``: commit + trial + getDaq, reply) over TCP
   and UDP against ``rtdst lab serve --lab virtual`` (real time, controller 2048 Hz) in
   another process: median, p99, p99.9, max, late replies; next to it a client written as
   OpenFresco's C socket library writes (Nagle on, one write per message; UDP in 512-byte
   datagrams), against the same server. Goal p99.9 ≤ 200 µs (TCP),
   ≤ 150 µs (UDP). (Watchdog budget 1000 periods: latency, not safety.) And the same client
   against two compiled SimApp site servers (``ping-c-site``: ``floor_pingpong.c``'s, TCP and
   UDP; ``ping-numba-site``: one whose message loop is a numba function calling libc, TCP):
   rtdst's numerical side alone, the lab end a compiled program as OpenFresco's site server
   is, and what rtdst's own server would reach with its message path compiled.
3. **El Centro** (paper system, full record) in real time at 1024 Hz over loopback TCP with
   the lab in another process (watchdog budget ``--budget``, default 3 loop periods):
   completed or not, overruns, round trips, the lab side's late updates and watchdog events.

``--old-src DIR`` (e.g. ``git archive main src | tar -x -C DIR``) runs every measurement
with that code too, alternating old and new in each round. ``--sched`` lists the scheduling
set-ups: ``default`` (the OS's), ``pinned`` (client on CPU 0, server on CPU 1), ``shared``
(both on CPU 1), ``fifo`` (``SCHED_FIFO`` where the OS allows it: client 50, server 51 so
that the lab's controller ticks preempt the client), and combinations (``pinned-fifo``,
``shared-fifo``); what was granted is recorded with every figure. ``--idle`` lists the idle
set-ups: ``poll`` (this process holds a CPU latency request of 0 µs through the measurement
and its baseline, so that idle CPUs poll instead of halting, design §11.11; root only, what
was granted recorded) and ``halt`` (the OS's own idle states); rtdst's lab servers are started
with ``--no-cpus-awake`` so that the bench alone decides.
"""

from __future__ import annotations

import argparse
import json
import os
import select
import shutil
import socket
import struct
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import nullcontext
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _common import add_json_option, busy_loop_gaps, machine, write_json
from rtdst.host.cpu_latency import cpus_awake

RTDST = Path(sys.executable).with_name("rtdst")
RATE = 1024.0
MESSAGE = 8 * 256  # SimApp's default dataSize of float64
FIFO_PRIORITY = 50
CPUS = {"client": 0, "server": 1}


# ------------------------------------------------------------------ machine baseline
def busy_loop_gaps_fifo(seconds: float) -> dict[str, object]:
    """:func:`busy_loop_gaps` in a child pinned to the server's CPU under ``SCHED_FIFO``
    (what no ordinary process can interrupt: the hypervisor's and the kernel's own stalls),
    spinning 0.4 s then sleeping 50 ms so that Linux's real-time throttling (95 %) never
    cuts in. ``None`` where the OS refuses FIFO."""
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.close(r)
        try:
            granted = claim("server", "pinned-fifo")
            parts = []
            left = seconds
            while left > 0:
                parts.append(busy_loop_gaps(min(0.4, left)))
                left -= 0.4
                time.sleep(0.05)
            out = {"seconds": seconds, "scheduling": granted,
                   "max_gap_us": max(p["max_gap_us"] for p in parts),
                   **{k: sum(p[k] for p in parts) for k in
                      ("gaps_over_100us", "gaps_over_1ms", "gaps_over_3ms")}}
            os.write(w, json.dumps(out).encode())
        finally:
            os._exit(0)
    os.close(w)
    data = b""
    while chunk := os.read(r, 65536):
        data += chunk
    os.waitpid(pid, 0)
    return json.loads(data) if data else None


def stats(values_us: np.ndarray) -> dict[str, float]:
    v = np.asarray(values_us, float)
    q = np.percentile(v, [50.0, 99.0, 99.9]) if v.size else [np.nan] * 3
    return {"median": float(q[0]), "p99": float(q[1]), "p999": float(q[2]),
            "max": float(v.max()) if v.size else np.nan}


# ------------------------------------------------------------------ scheduling
def claim(role: str, sched: str, pid: int = 0) -> str:
    """Pin ``pid`` (0: this process) and/or make it SCHED_FIFO as ``sched`` says; returns
    what was granted."""
    parts = []
    if "pinned" in sched or "shared" in sched:
        cpu = CPUS[role] if "pinned" in sched else CPUS["server"]
        try:
            os.sched_setaffinity(pid, {cpu})
            parts.append(f"cpu {cpu}")
        except OSError as exc:
            parts.append(f"cpu refused ({exc})")
    if "fifo" in sched:
        priority = FIFO_PRIORITY + (role == "server")  # the lab's ticks preempt the client
        try:
            os.sched_setscheduler(pid, os.SCHED_FIFO, os.sched_param(priority))
            parts.append(f"SCHED_FIFO {priority}")
        except OSError as exc:
            parts.append(f"SCHED_FIFO refused ({exc})")
    return ", ".join(parts) or "default"


# ------------------------------------------------------------------ 1. the floor
def floor_server(udp: bool, ready_fd: int) -> None:
    """Echo: three messages in, one back, until the client goes (plain socket)."""
    out = bytes(MESSAGE)
    if udp:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        os.write(ready_fd, struct.pack("<i", s.getsockname()[1]))
        buf = bytearray(MESSAGE + 1)
        while True:
            n, peer = s.recvfrom_into(buf)
            if n != MESSAGE:
                return
            if buf[0] == 6:
                s.sendto(out, peer)
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(1)
    os.write(ready_fd, struct.pack("<i", listener.getsockname()[1]))
    conn, _ = listener.accept()
    conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    buf = bytearray(3 * MESSAGE)
    view = memoryview(buf)
    while True:
        got = 0
        while got < 3 * MESSAGE:
            n = conn.recv_into(view[got:], 3 * MESSAGE - got)
            if n == 0:
                return
            got += n
        conn.sendall(out)


def _paced(count: int) -> Iterator[int]:
    """``0 … count−1``, each at its deadline ``t0 + k/RATE`` (sleep, then spin the last
    0.3 ms), ``t0`` 2 ms from now: a client paced like the loop."""
    perf = time.perf_counter_ns
    period = 1e9 / RATE
    t0 = perf() + 2_000_000
    for k in range(count):
        deadline = t0 + int(k * period)
        left = deadline - perf()
        if left > 300_000:
            time.sleep((left - 300_000) * 1e-9)
        while perf() < deadline:
            pass
        yield k


def floor_client(udp: bool, port: int, count: int) -> np.ndarray:
    """``count`` paced round trips at 1024 Hz (sleep, then spin the last 0.3 ms)."""
    if udp:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.connect(("127.0.0.1", port))
    else:
        s = socket.create_connection(("127.0.0.1", port))
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    burst = bytearray(3 * MESSAGE)
    burst[2 * MESSAGE] = 6
    out = memoryview(burst)
    parts = [out[i * MESSAGE:(i + 1) * MESSAGE] for i in range(3)]
    reply = memoryview(bytearray(MESSAGE))
    rtt = np.zeros(count)
    perf = time.perf_counter_ns
    for k in _paced(count):
        a = perf()
        if udp:
            for p in parts:
                s.send(p)
            s.recv_into(reply)
        else:
            s.sendall(out)
            got = 0
            while got < MESSAGE:
                got += s.recv_into(reply[got:], MESSAGE - got)
        rtt[k] = (perf() - a) * 1e-3
    if udp:
        s.send(b"x")
    s.close()
    return rtt


def child_floor(transport: str, seconds: float, sched: str) -> dict[str, object]:
    udp = transport == "udp"
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the server process
        os.close(r)
        claim("server", sched)
        floor_server(udp, w)
        os._exit(0)
    os.close(w)
    port = struct.unpack("<i", os.read(r, 4))[0]
    granted = claim("client", sched)
    rtt = floor_client(udp, port, int(seconds * RATE))
    os.waitpid(pid, 0)
    return {"round_trip_us": stats(rtt), "count": int(rtt.size), "scheduling": granted}


def build_c_floor() -> Path | None:
    """``floor_pingpong.c`` compiled into a temporary folder, or None without a compiler."""
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        return None
    exe = Path(tempfile.mkdtemp(prefix="rtdst-floor-")) / "floor_pingpong"
    subprocess.run([cc, "-O2", "-o", str(exe), str(Path(__file__).with_name(
        "floor_pingpong.c"))], check=True)
    return exe


def child_c_floor(transport: str, seconds: float, sched: str, mode: str,
                  exe: str) -> dict[str, object]:
    """The C floor: server and client processes, each claimed as ``sched`` says."""
    granted: dict[str, str] = {}
    server = subprocess.Popen([exe, "server", transport, mode], stdout=subprocess.PIPE,
                              text=True, preexec_fn=lambda: claim("server", sched))
    try:
        port = server.stdout.readline().strip()
        granted["server"] = claim("server", sched, server.pid)
        out = Path(tempfile.mkdtemp(prefix="rtdst-floor-")) / "rtt.f64"
        count = int(seconds * RATE)
        subprocess.run([exe, "client", transport, mode, port, str(count), str(out)],
                       check=True, timeout=seconds + 60,
                       preexec_fn=lambda: claim("client", sched))
        rtt = np.fromfile(out, dtype=np.float64)
    finally:  # the server leaves when the client does; it is killed if it has not
        try:
            server.wait(timeout=10)
        except subprocess.TimeoutExpired:
            server.kill()
    return {"round_trip_us": stats(rtt), "count": int(rtt.size), "scheduling": granted,
            "wait": mode}


def numba_site_server() -> None:
    """A minimal SimApp site server (TCP) whose message loop is one numba function calling
    libc's ``recv``/``send`` through ctypes — no Python between a message and its reply:
    what rtdst's lab server would reach with its message path compiled (design §11.8)."""
    import ctypes

    from numba import njit

    libc = ctypes.CDLL(None)
    recv, send = libc.recv, libc.send
    for f in (recv, send):  # buffers passed as addresses (size_t): the C ABI is the same
        f.argtypes = [ctypes.c_int, ctypes.c_size_t, ctypes.c_size_t, ctypes.c_int]
        f.restype = ctypes.c_ssize_t

    @njit
    def serve_messages(fd: int, inbox: np.ndarray, out: np.ndarray, nb: int) -> int:
        ip, op = inbox.ctypes.data, out.ctypes.data
        while True:
            got = 0
            while got < nb:
                r = recv(fd, ip + got, nb - got, 0)
                if r <= 0:
                    return 0
                got += r
            action = int(inbox[0])
            if action >= 98:
                return action
            if 6 <= action <= 15:
                send(fd, op, nb, 0)

    listener = socket.create_server(("127.0.0.1", 0))
    print(listener.getsockname()[1], flush=True)
    while True:  # one client after another, until killed
        conn, _ = listener.accept()
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        ident = np.frombuffer(conn.recv(44, socket.MSG_WAITALL), "<i4")
        size = int(ident[10])
        serve_messages(conn.fileno(), np.zeros(size), np.zeros(size), 8 * size)
        conn.close()


SITES = {"c": "the C SimApp site server of floor_pingpong.c",
         "numba": "a SimApp site server whose message loop is compiled (numba + libc)"}


def child_ping_site(site: str, transport: str, seconds: float, sched: str,
                    exe: str) -> dict[str, object]:
    """rtdst's numerical side alone: ``rtdst lab ping``'s client against a compiled SimApp
    site server (:data:`SITES`; receiver blocking), the lab end a compiled program as an
    OpenFresco site server is."""
    from rtdst.config import paper_config
    from rtdst.realtime.ping import ping

    cfg = paper_config()
    cmd = ([exe, "simapp", transport, "block"] if site == "c"
           else [sys.executable, __file__, "--child", "numba-site"])
    server = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True,
                              preexec_fn=lambda: claim("server", sched))
    try:
        url = f"{transport}://127.0.0.1:{server.stdout.readline().strip()}"
        server_sched = claim("server", sched, server.pid)
        ping(url, 4, cfg.test.network, count=200, rate_hz=RATE)  # kernels compiled, warm
        granted = claim("client", sched)
        r = ping(url, 4, cfg.test.network, count=int(seconds * RATE), rate_hz=RATE)
    finally:
        server.kill()
        server.wait()
    return {"site": SITES[site], "round_trip_us": r["round_trip_us"], "count": r["round_trips"],
            "late_replies": r["late_replies"], "stopped_because": r["stopped_because"],
            "lateness_us": r["lateness_us"],
            "scheduling": {"client": granted, "server": server_sched}}


# ------------------------------------------------------------------ 2./3. rtdst
def start_server(config: Path, records: Path, env: dict, sched: str,
                 *args: str) -> tuple[subprocess.Popen, str, str]:
    records.mkdir(parents=True, exist_ok=True)
    from rtdst.lab.network import ServeOptions

    if "cpus_awake" in ServeOptions.__dataclass_fields__:  # the bench holds the request
        args = ("--no-cpus-awake", *args)
    proc = subprocess.Popen([str(RTDST), "lab", "serve", str(config), "--port", "0",
                             "--records", str(records), *args], stdout=subprocess.PIPE,
                            stderr=(records / "server.log").open("w"), text=True, env=env)
    if not select.select([proc.stdout], [], [], 180)[0]:
        proc.kill()
        raise RuntimeError("the lab server did not start")
    url = proc.stdout.readline().split()[-1]
    return proc, url, claim("server", sched, proc.pid)


def stop(proc: subprocess.Popen) -> None:
    proc.send_signal(2)
    try:
        proc.wait(30)
    except subprocess.TimeoutExpired:
        proc.kill()


def _warm(url: str, cfg, records: Path) -> None:
    """One short session first (every kernel compiled and cached on both sides), and its
    record written before the measured session starts."""
    from rtdst.realtime.ping import ping

    ping(url, 4, cfg.test.network.model_copy(update={"timeout_ms": 120e3}), count=200,
         rate_hz=RATE)
    end = time.monotonic() + 60
    while not list(records.glob("session-*.nc")) and time.monotonic() < end:
        time.sleep(0.05)


def child_ping(transport: str, seconds: float, sched: str, work: Path,
               spin_us: float = 0.0) -> dict[str, object]:
    from rtdst.config import dumps_config, paper_config
    from rtdst.realtime.ping import ping

    cfg = paper_config()
    config = work / "paper.toml"
    config.write_text(dumps_config(cfg))
    proc, url, server_sched = start_server(config, work / transport, dict(os.environ), sched,
                                           "--budget", "1000", "--spin-us", f"{spin_us:g}",
                                           *(["--udp"] if transport == "udp" else []))
    try:
        _warm(url, cfg, work / transport)
        granted = claim("client", sched)
        r = ping(url, 4, cfg.test.network, count=int(seconds * RATE), rate_hz=RATE)
    finally:
        stop(proc)
    sessions = sorted((work / transport).glob("session-*.nc"))
    lab = _lab_side(sessions[-1]) if sessions else {}
    return {"round_trip_us": r["round_trip_us"], "count": r["round_trips"],
            "late_replies": r["late_replies"], "stopped_because": r["stopped_because"],
            "lateness_us": r["lateness_us"], "scheduling": {"client": granted,
                                                            "server": server_sched},
            "lab_side": lab}


def openfresco_client(udp: bool, port: int, count: int, datagram: int = 512) -> np.ndarray:
    """``count`` paced round trips at 1024 Hz written as OpenFresco's C socket library writes
    them (``SRC/simApplicationClient/c/tcp_socket.c``, ``udp_socket.c``): no ``TCP_NODELAY``
    (Nagle on), one write per message — commitState, setTrialResponse, getDaqResponse — then
    a blocking read; UDP in datagrams of at most ``datagram`` bytes, the reply gathered. The
    ID message and sizes of rtdst's default map for the paper's 4-floor S1."""
    if udp:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.connect(("127.0.0.1", port))
        s.send(b"a")
        s.recv(1)
    else:
        s = socket.create_connection(("127.0.0.1", port))

    def write(data: bytes) -> None:
        if not udp:
            s.sendall(data)
            return
        for a in range(0, len(data), datagram):
            s.send(data[a:a + datagram])

    write(struct.pack("<11i", 1, 1, 1, 0, 1, 5, 1, 5, 4, 0, 256))
    commit, trial, get = (bytearray(MESSAGE) for _ in range(3))
    commit[:8], trial[:8], get[:8] = (struct.pack("<d", a) for a in (5.0, 3.0, 6.0))
    reply = bytearray(MESSAGE + 1)
    view = memoryview(reply)
    rtt = np.zeros(count)
    perf = time.perf_counter_ns
    for k in _paced(count):
        a = perf()
        if k:
            write(commit)
        write(trial)
        write(get)
        got = 0
        while got < MESSAGE:
            got += s.recv_into(view[got:])
        rtt[k] = (perf() - a) * 1e-3
    write(struct.pack("<d", 99.0) + bytes(MESSAGE - 8))
    s.close()
    return rtt


def child_ping_openfresco(transport: str, seconds: float, sched: str, work: Path
                          ) -> dict[str, object]:
    """:func:`openfresco_client` against ``rtdst lab serve`` (real time, as ``child_ping``)."""
    from rtdst.config import dumps_config, paper_config

    cfg = paper_config()
    config = work / "paper.toml"
    config.write_text(dumps_config(cfg))
    records = work / f"openfresco-{transport}"
    proc, url, server_sched = start_server(config, records, dict(os.environ), sched,
                                           "--budget", "1000",
                                           *(["--udp"] if transport == "udp" else []))
    port = int(url.rsplit(":", 1)[1])
    try:
        _warm(url, cfg, records)
        granted = claim("client", sched)
        rtt = openfresco_client(transport == "udp", port, int(seconds * RATE))
    finally:
        stop(proc)
    sessions = sorted(records.glob("session-*.nc"))
    return {"round_trip_us": stats(rtt), "count": int(rtt.size),
            "late_replies": int(np.sum(rtt > 1e6 / RATE)),
            "scheduling": {"client": granted, "server": server_sched},
            "client": "OpenFresco-like: Nagle on, one write per message"
                      + ("; 512-byte datagrams" if transport == "udp" else ""),
            "lab_side": _lab_side(sessions[-1]) if sessions else {}}


def _lab_side(path: Path) -> dict[str, object]:
    from rtdst.results import open_result

    a = open_result(path).attrs
    return {"late_updates": int(a["late_updates"]), "watchdog": json.loads(a["watchdog"]),
            "controller_overruns": int(a["controller_overruns"]),
            "stopped_because": a["stopped_because"]}


def child_test(sched: str, work: Path, duration: float | None,
               budget: float) -> dict[str, object]:
    from rtdst.config import dumps_config, paper_config, with_overrides
    from rtdst.lab.network import NetworkLab
    from rtdst.workflow import build, excitation_for, run_test

    over = {"ground_motion.duration": duration} if duration else {}
    cfg = with_overrides(paper_config(), {**over, "test.max_overruns": 10**9})
    config = work / "paper.toml"
    config.write_text(dumps_config(cfg))
    model = build(cfg)
    exc = excitation_for(model)
    proc, url, server_sched = start_server(config, work / "test", dict(os.environ), sched,
                                           "--budget", str(budget))
    try:
        _warm(url, cfg, work / "test")
        granted = claim("client", sched.replace("fifo", ""))  # the loop claims FIFO itself
        ds = run_test(model, exc, realtime=True, lab=NetworkLab(cfg.test.network, url=url),
                      rt_priority=FIFO_PRIORITY if "fifo" in sched else None)
        end = time.monotonic() + 60  # the lab side ramps down, then writes its record
        while (len(list((work / "test").glob("session-*.nc"))) < 2
               and time.monotonic() < end):
            time.sleep(0.1)
    finally:
        stop(proc)
    timing = json.loads(ds.attrs["timing"])
    lab = _lab_side(sorted((work / "test").glob("session-*.nc"))[-1])
    return {"steps": timing["steps"], "of": int(exc.time.size),
            "watchdog_budget_periods": budget,
            "completed": bool(int(ds.attrs["completed"])),
            "stopped_because": ds.attrs["stopped_because"],
            "overruns": timing["overruns"], "compute_us": timing["compute_us"],
            "lateness_us": timing["lateness_us"],
            "link_round_trip_us": timing["link"]["round_trip_us"],
            "late_replies": timing["link"]["late_replies"], "lab_side": lab,
            "notes": timing.get("notes"),
            "scheduling": {"client": granted + (f", SCHED_FIFO {FIFO_PRIORITY} (loop)"
                                                if "fifo" in sched else ""),
                           "server": server_sched}}


# ------------------------------------------------------------------ driver
def run_child(kind: str, sched: str, args: list[str], src: Path | None,
              seconds: float, idle: str) -> dict:
    """One measurement in a child process (``src``: the code to run), next to a busy loop
    of ``seconds`` in this process just before it (and, for a FIFO set-up, a FIFO one); with
    ``idle`` = ``poll`` this process holds the CPU latency request for both (design §11.11),
    the lab servers being told not to ask themselves, so that ``halt`` is the OS's own."""
    with cpus_awake() if idle == "poll" else nullcontext("not asked") as granted:
        base = busy_loop_gaps(seconds)
        fifo_base = busy_loop_gaps_fifo(min(seconds, 10.0)) if "fifo" in sched else None
        env = dict(os.environ)
        if src is not None:
            env["PYTHONPATH"] = str(src)
        out = subprocess.run([sys.executable, __file__, "--child", kind, *args], env=env,
                             capture_output=True, text=True, timeout=3600)
    if out.returncode:
        return {"error": out.stderr[-2000:], "busy_loop_baseline": base, "idle": idle}
    result = json.loads(out.stdout.strip().splitlines()[-1])
    result["idle"] = idle
    result["cpu_latency_request"] = granted
    result["busy_loop_baseline"] = base
    if fifo_base is not None:
        result["busy_loop_baseline_fifo"] = fifo_base
    return result


def line(name: str, r: dict) -> str:
    if "error" in r:
        return f"{name}: FAILED {r['error'].splitlines()[-1] if r['error'] else ''}"
    b = r["busy_loop_baseline"]
    base = (f"| busy loop: max gap {b['max_gap_us']:.0f} µs, {b['gaps_over_100us']} > 100 µs, "
            f"{b['gaps_over_1ms']} > 1 ms, load {b['load_average'][0]:.1f}")
    f = r.get("busy_loop_baseline_fifo")
    if f:
        base += (f"; FIFO busy loop: max gap {f['max_gap_us']:.0f} µs, "
                 f"{f['gaps_over_100us']} > 100 µs, {f['gaps_over_1ms']} > 1 ms")
    if "steps" in r:
        lab = r["lab_side"]
        return (f"{name}: {r['steps']}/{r['of']} steps, completed {r['completed']}, overruns "
                f"{r['overruns']}, lab late updates {lab['late_updates']}, watchdog "
                f"{len(lab['watchdog'])}, round trip p99.9 "
                f"{r['link_round_trip_us']['p999']:.0f} µs {base}")
    rt = r["round_trip_us"]
    lab = r.get("lab_side", {})
    extra = (f", lab late {lab.get('late_updates')}, ctrl overruns "
             f"{lab.get('controller_overruns')}" if lab else "")
    return (f"{name}: median {rt['median']:.1f} µs, p99 {rt['p99']:.1f}, p99.9 "
            f"{rt['p999']:.1f}, max {rt['max']:.0f}{extra} {base}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_json_option(parser, "network")
    parser.add_argument("--seconds", type=float, default=10.0, help="of each ping run")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--sched", default="default,shared-fifo,pinned-fifo")
    parser.add_argument("--old-src", type=Path, default=None, help="code to compare with")
    parser.add_argument("--duration", type=float, default=None, help="s of record (test)")
    parser.add_argument("--no-test", action="store_true", help="round trips only")
    parser.add_argument("--no-ping", action="store_true", help="the El Centro test only")
    parser.add_argument("--no-floor", action="store_true", help="no bare ping-pong")
    parser.add_argument("--server-spin-us", type=float, default=0.0,
                        help="the lab server spins (polling its socket) this long before "
                             "each tick (ping)")
    parser.add_argument("--sites", default="c,numba",
                        help="compiled lab ends to ping too (c, numba; '' none)")
    parser.add_argument("--idle", default="poll,halt",
                        help="idle CPUs during each measurement: poll (a CPU latency request "
                             "of 0 µs held, design §11.11; root only), halt (the OS's own)")
    parser.add_argument("--budget", type=float, default=3.0,
                        help="watchdog budget of the test's lab server, loop periods")
    parser.add_argument("--child", default=None, help=argparse.SUPPRESS)
    parser.add_argument("child_args", nargs="*", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        a = args.child_args
        work = Path(tempfile.mkdtemp(prefix="rtdst-bench-net-"))
        if args.child == "floor":
            out = child_floor(a[0], float(a[1]), a[2])
        elif args.child == "c-floor":
            out = child_c_floor(a[0], float(a[1]), a[2], a[3], a[4])
        elif args.child == "ping":
            out = child_ping(a[0], float(a[1]), a[2], work, float(a[3]))
        elif args.child == "ping-openfresco":
            out = child_ping_openfresco(a[0], float(a[1]), a[2], work)
        elif args.child == "numba-site":
            numba_site_server()
            return
        elif args.child.startswith("ping-site-"):
            out = child_ping_site(args.child.removeprefix("ping-site-"), a[0], float(a[1]),
                                  a[2], a[3])
        else:
            out = child_test(a[0], work, float(a[1]) or None, float(a[2]))
        print(json.dumps(out))
        return
    codes = [("new", None)] + ([("old", args.old_src.resolve())] if args.old_src else [])
    report: dict[str, object] = {
        "machine": machine(), "rate_hz": RATE, "seconds": args.seconds,
        "note": "2-core VM shared by other engineers during the run; compare each figure "
                "with the busy-loop baseline measured just before it",
        "scheduling_setups": {"pinned": CPUS, "fifo_priority": FIFO_PRIORITY},
        "codes": {name: str(src) if src else "this tree" for name, src in codes},
        "goal_p999_us": {"tcp": 200.0, "udp": 150.0}, "runs": []}
    runs: list[dict] = report["runs"]
    scheds = args.sched.split(",")
    c_floor = build_c_floor()
    if c_floor is None:
        report["c_floor"] = "not measured: no C compiler (cc) on this machine"
    idles = args.idle.split(",")
    for rnd in range(args.rounds):
        for sched, idle in [(a, b) for a in scheds for b in idles]:
            if not args.no_floor:
                for transport in ("tcp", "udp"):
                    r = run_child("floor", sched, [transport, str(args.seconds), sched], None,
                                  args.seconds, idle)
                    runs.append({"kind": "floor", "code": "bare socket + struct",
                                 "transport": transport, "sched": sched, "round": rnd, **r})
                    print(line(f"[{rnd}] floor {transport} {sched} {idle}", r), flush=True)
                    # two spinning FIFO processes on one CPU: the higher starves the other
                    modes = ("block",) if "shared" in sched and "fifo" in sched else (
                        "block", "spin")
                    for mode in modes if c_floor else ():
                        r = run_child("c-floor", sched, [transport, str(args.seconds), sched,
                                                         mode, str(c_floor)], None,
                                      args.seconds, idle)
                        runs.append({"kind": f"c-floor-{mode}", "code": "bare C",
                                     "transport": transport, "sched": sched, "round": rnd,
                                     **r})
                        print(line(f"[{rnd}] C floor ({mode}) {transport} {sched} {idle}", r),
                              flush=True)
            if args.no_ping:
                continue
            for transport in ("tcp", "udp"):
                for name, src in codes:
                    r = run_child("ping", sched, [transport, str(args.seconds), sched,
                                                  str(args.server_spin_us)], src, args.seconds,
                                  idle)
                    runs.append({"kind": "ping", "code": name, "transport": transport,
                                 "sched": sched, "round": rnd,
                                 "server_spin_us": args.server_spin_us, **r})
                    print(line(f"[{rnd}] ping {transport} {name} {sched} {idle}", r),
                          flush=True)
                    r = run_child("ping-openfresco", sched, [transport, str(args.seconds),
                                                             sched], src, args.seconds, idle)
                    runs.append({"kind": "ping-openfresco-client", "code": name,
                                 "transport": transport, "sched": sched, "round": rnd, **r})
                    print(line(f"[{rnd}] OpenFresco-like client {transport} {name} {sched} "
                               f"{idle}", r), flush=True)
                    for site in [x for x in args.sites.split(",") if x]:
                        if c_floor is None if site == "c" else transport == "udp":
                            continue  # no compiler; the numba site serves TCP only
                        r = run_child(f"ping-site-{site}", sched,
                                      [transport, str(args.seconds), sched, str(c_floor)], src,
                                      args.seconds, idle)
                        runs.append({"kind": f"ping-{site}-site", "code": name,
                                     "transport": transport, "sched": sched, "round": rnd,
                                     **r})
                        print(line(f"[{rnd}] ping {transport} {name} vs {site} site {sched} "
                                   f"{idle}", r), flush=True)
    if not args.no_test:
        seconds = args.duration or 31929 / RATE
        for sched, idle in [(a, b) for a in scheds for b in idles]:
            for name, src in codes:
                r = run_child("test", sched, [sched, str(args.duration or 0), str(args.budget)],
                              src, seconds, idle)
                runs.append({"kind": "el_centro_realtime_tcp", "code": name, "sched": sched,
                             **r})
                print(line(f"El Centro real time TCP {name} {sched} {idle}", r), flush=True)
    report["summary"] = _summary(runs)
    write_json(report, args.json)


def _summary(runs: list[dict]) -> dict[str, object]:
    """Per (kind, code, transport, sched): the median over rounds of each percentile."""
    groups: dict[str, list[dict]] = {}
    for r in runs:
        if "round_trip_us" in r:
            key = f"{r['kind']} {r['code']} {r['transport']} {r['sched']} {r['idle']}"
            groups.setdefault(key, []).append(r["round_trip_us"])
    return {k: {q: float(np.median([g[q] for g in v])) for q in ("median", "p99", "p999",
                                                                  "max")}
            for k, v in groups.items()}


if __name__ == "__main__":
    main()
