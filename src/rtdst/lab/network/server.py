"""The lab side: a SimApp site server around any :class:`~rtdst.lab.base.Lab` (design §11.3).

``rtdst lab serve`` runs this in its own process — the end a table controller replaces. One
client at a time; after it leaves the server waits for the next. Two modes:

- **real time** (default): the table runs on the server's own clock at the controller rate
  (default 2× the loop rate). Between numerical updates a **predictor–corrector** (OpenFresco's
  three-loop idea) makes the command: when update ``a_k`` arrives the command moves from where
  it is to ``a_k`` over one loop period (corrector); if the next update is late the command
  goes on along the last slope ``(a_k − a_{k−1})`` for one more period, then holds
  (predictor). An update more than
  ``late_periods`` after the previous one (or after the reply that it waited for, when that
  was later) is **late** (counted); none for ``budget_periods`` (counted from the later of
  those and the end of the server's own last stall) trips the **dead-man
  watchdog**: the server drops the link, ramps its table to zero by
  itself and records why. DAQ requests are answered at once with the latest reading.
  Between ticks the server waits for messages (in the compiled message path of
  :mod:`~rtdst.lab.network.fastpath`, design §11.9; with the virtual lab the whole loop is
  compiled, :mod:`~rtdst.lab.network.controller`); every message is timed by the kernel's
  receive stamp and everything waiting is taken in before each tick, so neither its own
  ticks nor its own stalls make an update late.
- **lockstep** (``realtime=False``): one table step per update, no clock — a rehearsal that
  reproduces an in-process test exactly; the watchdog is then a plain timeout.

Every session ends with the table brought to rest (a ramp from the last command to zero) and
a complete record written atomically: the command, the latest update, the phase
(waiting/corrector/predictor/ramp) and every reading of every controller tick, plus the late
updates and watchdog events. Faults (garbled or unknown action, NaN, short or oversized
message, size mismatch, lost client, Ctrl-C) each end the session that way with a message.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import select
import socket
import struct
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import xarray as xr

from rtdst import interrupts, status
from rtdst.host import cpu_latency
from rtdst.host.memory import paused_gc, prefaulted
from rtdst.host.scheduling import realtime_priority
from rtdst.interrupts import (
    check_stop,
    deferred_signals,
    honour,
    interruptible,
    signal_name,
)
from rtdst.lab.base import Lab, LabError, LabSetup, LimitExceeded, TableLimits
from rtdst.lab.network import channels, controller, fastpath
from rtdst.lab.network.channels import N_SOURCES, BaseInertia, ChannelMap
from rtdst.lab.network.controller import (
    CORRECTOR,
    RAMP,
    RecordBlock,
    VirtualSide,
    control_virtual,
    controller_tick,
    record_row,
    take_readings,
)
from rtdst.lab.network.fastpath import (
    ARRIVAL,
    COMMAND,
    DATAGRAM,
    GAP,
    HAVE,
    LAB_CODE,
    LATE,
    LATE_NS,
    MAX_GAPS,
    N_GAPS,
    ODD,
    OVERRUNS,
    PHASE_SHIFT,
    SENT,
    T_DEAD,
    TARGET,
    TICK,
    UPDATES,
    ChannelArrays,
    CompiledPath,
    Inbox,
    SessionState,
    arrival_from_stamp,
    fill_reply,
    record_update,
    serve_until,
)
from rtdst.lab.network.link import LinkLost, is_loopback, quickack, set_nodelay
from rtdst.lab.network.simapp import (
    ID_BYTES,
    MAX_UDP_DATAGRAM,
    REPLIES,
    SINGLE_GET,
    UDP_REPLY,
    Action,
    Frame,
    HandshakeMismatch,
    ProtocolError,
    Sizes,
)
from rtdst.lab.stopping import ramp_values
from rtdst.lab.virtual import VirtualLab

PHASES = "0 waiting for the first update, 1 corrector, 2 predictor (update late), 3 ramp-down"
_BLOCK = 1 << 16  # record rows per block
_INBOX = 64  # TCP: messages one read can take in
_MAX_READS = 4  # reads in a row before the controller looks at its clock again
# the kernel's receive time of each read (Linux SO_TIMESTAMPNS, a struct timespec on
# CLOCK_REALTIME; absent from Python's socket module)
_SO_TIMESTAMPNS = 35 if sys.platform == "linux" else None
_TIMESPEC = struct.Struct("@ll")
_ANC = socket.CMSG_SPACE(_TIMESPEC.size)


#: the watchdog's default budget: this many seconds, or 3 loop periods when longer (design
#: §11.8: a loopback session on a shared 2-core machine has gaps up to ~10 ms)
DEFAULT_BUDGET_S = 0.025


@dataclass
class ServeOptions:
    """How the server runs (see module doc). ``loop_dt`` the numerical side's step (s);
    ``budget_periods`` ``None``: :data:`DEFAULT_BUDGET_S` or 3 periods, the longer."""

    loop_dt: float
    host: str = "127.0.0.1"
    port: int = 8090
    udp: bool = False
    allow: tuple[str, ...] = ()
    realtime: bool = True
    controller_rate: float | None = None
    budget_periods: float | None = None
    late_periods: float = 1.5
    ramp_down: float = 0.5
    timeout_s: float = 5.0
    record_dir: Path = Path("lab-records")
    max_sessions: int | None = None
    spin_us: float = 0.0
    cpu: int | None = None
    rt_priority: int | None = None
    cpus_awake: bool = False

    def __post_init__(self) -> None:
        if not self.loop_dt > 0:
            raise ValueError(f"loop step must be positive, got {self.loop_dt}")
        rate = self.controller_rate if self.controller_rate is not None else 2.0 / self.loop_dt
        factor = rate * self.loop_dt
        if round(factor) < 1 or abs(factor - round(factor)) > 1e-6:
            raise ValueError(f"controller rate {rate:g} Hz must be a whole multiple of the loop"
                             f" rate {1 / self.loop_dt:g} Hz")
        self.controller_rate = float(rate)
        if self.budget_periods is None:
            self.budget_periods = max(3.0, DEFAULT_BUDGET_S / self.loop_dt)
        if not 1.0 <= self.late_periods < self.budget_periods:
            raise ValueError(f"need 1 ≤ late_periods ({self.late_periods}) < budget_periods "
                             f"({self.budget_periods})")
        for name in ("ramp_down", "timeout_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if not 0.0 <= self.spin_us <= 1e6 / self.controller_rate:
            raise ValueError(f"spin_us {self.spin_us} outside 0 … one controller period "
                             f"({1e6 / self.controller_rate:.0f} µs)")

    @property
    def factor(self) -> int:
        """Controller ticks per loop period."""
        return round(self.controller_rate * self.loop_dt)

    @property
    def tick_dt(self) -> float:
        """The lab's step (s): a controller tick in real time, a loop step in lockstep."""
        return self.loop_dt / (self.factor if self.realtime else 1)


def claim_scheduling(cpu: int | None, rt_priority: int | None) -> str:
    """Pin this process to ``cpu`` and switch it to ``SCHED_FIFO`` at ``rt_priority`` where
    the OS allows it (each optional, each tried and fallen back from); returns what was
    granted, for the log and the records (design §11.6)."""
    parts = []
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {int(cpu)})
            parts.append(f"cpu {cpu}")
        except (AttributeError, OSError, ValueError) as exc:
            parts.append(f"cpu {cpu} refused ({exc})")
    if rt_priority is not None:
        notes: list[str] = []
        if realtime_priority(rt_priority, notes) is not None:
            parts.append(f"SCHED_FIFO {rt_priority}")
        else:
            parts.append(f"SCHED_OTHER ({'; '.join(notes)})")
    try:
        where = sorted(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        where = []
    return ", ".join(parts) if parts else f"default (cpus {where}, SCHED_OTHER)"


def arrival_time(ancillary: list, not_before: int) -> int:
    """When the kernel received what a read returned, on the ``perf_counter_ns`` scale: the
    socket's receive timestamp (``SO_TIMESTAMPNS``) in ``ancillary`` (``recvmsg``'s), else
    now (Linux starts stamping a little after the first socket asks); now too when the
    stamp is in the future or over 1 ms before ``not_before`` (a step of the wall clock;
    the two clocks agree to some 10 µs). An update that came while the server was not
    running (a tick, a stall of its own) is thus timed when it came, not when it was read
    (design §11.3)."""
    now = time.perf_counter_ns()
    for _, kind, data in ancillary:
        if kind == _SO_TIMESTAMPNS and len(data) >= _TIMESPEC.size:
            sec, nsec = _TIMESPEC.unpack_from(data)
            return arrival_from_stamp(sec * 1_000_000_000 + nsec, time.time_ns() - now, now,
                                      not_before)
    return now


def bind_warning(host: str, allow: tuple[str, ...]) -> str | None:
    """The warning for a server bound to ``host`` (None on loopback, design §11.5)."""
    if is_loopback(host):
        return None
    who = ("restrict clients with --allow" if not allow
           else f"only {', '.join(allow)} are accepted")
    return (f"WARNING: bound to {host}, reachable from other machines. The SimApp protocol "
            f"has no authentication: whoever reaches this port drives the table; {who}.")


class _Record:
    """Rows of one session in preallocated blocks: the first pre-faulted, each next one
    mapped while the one before fills, a page per row (:func:`~rtdst.lab.network.controller.
    record_row`), so that no tick maps a block (up to 512 values a row)."""

    def __init__(self, width: int) -> None:
        self.width = width
        self.blocks = [prefaulted(_BLOCK, width)]
        self.pos = np.zeros(2, np.int64)  # rows, spare's touched values
        self.spare = np.empty((_BLOCK, width))
        self.spare_flat = self.spare.reshape(-1)

    @property
    def n(self) -> int:
        return int(self.pos[0])

    def add(self, t: float, target: float, command: float, phase: int,
            readings: np.ndarray) -> None:
        """One row ``[t, target, command, phase, readings…]``."""
        if record_row(self.blocks[-1], self.pos, self.spare_flat, t, target, command, phase,
                      readings):
            self.next_block()

    def next_block(self) -> None:
        """The current block is full: the spare is next."""
        self.blocks.append(self.spare)
        self.spare = np.empty((_BLOCK, self.width))
        self.spare_flat = self.spare.reshape(-1)
        self.pos[1] = 0

    def array(self) -> np.ndarray:
        if not self.n:
            return np.zeros((0, self.width))
        return np.concatenate(self.blocks)[:self.n]


@dataclass
class SessionSummary:
    """What one client's session did (also the attributes of its record)."""

    client: str
    transport: str
    stopped_because: str = ""
    completed: bool = False
    updates: int = 0
    late_updates: int = 0
    late_gaps_ms: list[float] = field(default_factory=list)
    watchdog: list[dict[str, object]] = field(default_factory=list)
    controller_overruns: int = 0
    controller: str = ""  # "compiled" (the whole loop, design §11.9) or "python"
    tick_phase_shift_us: float = 0.0  # the clock phased to the updates (design §11.12)
    scheduling: str = ""
    sizes: str = ""
    record: Path | None = None


#: the matrix gets answered with the specimen's own (``LabServer.matrices``' index)
_MATRIX = {Action.GET_INITIAL_STIFF: 0, Action.GET_TANGENT_STIFF: 0, Action.GET_MASS: 1}


def _wrong_size(n: int, nb: int) -> ProtocolError:
    """A datagram of ``n`` bytes where a message has ``nb``."""
    return ProtocolError(f"{'short' if n < nb else 'oversized'} message: {n} bytes, expected "
                         f"{nb}")


class _SessionEnd(Exception):
    """Ends a session; ``clean`` when the client said DIE/shutdown."""

    def __init__(self, reason: str, clean: bool = False) -> None:
        super().__init__(reason)
        self.clean = clean


class LabServer:
    """Serve ``make_lab()`` over SimApp for the physical building ``building`` (``n_floors``).

    ``channel_map`` the sizes every client must announce (the ``[test.network]`` map resolved
    for the building); ``limits`` the table's; ``inertia`` the building at the platform (base
    shear and moment, the stiffness and mass replies; default: none known, zeros); ``log``
    receives one line per event.
    """

    def __init__(self, make_lab: Callable[[], Lab], channel_map: ChannelMap,
                 options: ServeOptions, *, limits: TableLimits | None = None,
                 building: str = "S1", inertia: BaseInertia | None = None,
                 log: Callable[[str], None] = print, config_toml: str = "") -> None:
        self.make_lab = make_lab
        self.map = channel_map
        self.inertia = inertia or BaseInertia.none(channel_map.n_floors)
        # the replies to the matrix gets (design §11.13): stiffness, mass
        self.matrices = channel_map.wire_matrices(self.inertia)
        self.opt = options
        self.limits = limits or TableLimits()
        self.building = building
        self.log = log
        self.config_toml = config_toml
        self.sock: socket.socket | None = None
        self.sessions: list[SessionSummary] = []
        self.interrupted = False
        self.scheduling = ""
        self._lab: Lab | None = None
        self._pending_id: bytes | None = None  # a UDP client's ID that came without hello

    # ------------------------------------------------------------------ socket
    def bind(self) -> tuple[str, int]:
        """Bind and listen; returns the address (port 0 → the one the OS chose)."""
        o = self.opt
        o.record_dir.mkdir(parents=True, exist_ok=True)  # fail now, not after a test
        kind = socket.SOCK_DGRAM if o.udp else socket.SOCK_STREAM
        sock = socket.socket(socket.AF_INET, kind)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((o.host, o.port))
        if not o.udp:
            sock.listen(2)
        self.sock = sock
        host, port = sock.getsockname()[:2]
        warning = bind_warning(o.host, o.allow)
        if warning:
            self.log(warning)
        return host, port

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None

    def prepare(self) -> Lab:
        """Make the lab, compile every kernel and claim the CPU/scheduler asked for — before
        the server says it is listening, so that no client waits on a compiler."""
        if self._lab is None:
            lab = self.make_lab()
            interruptible(lambda: self._compile(lab))  # a stop ends it (design §9.3)
            self.scheduling = claim_scheduling(self.opt.cpu, self.opt.rt_priority)
            self.log(f"scheduling: {self.scheduling}")
            self._lab = lab
        return self._lab

    def _compile(self, lab: Lab) -> None:
        lab.warmup()
        channels.warmup()
        controller.warmup()
        if fastpath.AVAILABLE:
            fastpath.warmup()
            if self._compiled_controller(lab):
                lab.open(self.lab_setup())
                try:
                    arrays, limits, _, shear = lab.controller_args
                    controller.warmup_virtual(arrays, limits, shear, self.map.ext_size,
                                              self.inertia.weights)
                finally:
                    lab.close()

    def serve(self) -> list[SessionSummary]:
        """Serve clients one at a time until ``max_sessions`` or Ctrl-C."""
        if self.sock is None:
            self.bind()
        lab = self.prepare()
        try:
            with self._idle_cpus():
                while (self.sock is not None and not self.interrupted
                       and (self.opt.max_sessions is None
                            or len(self.sessions) < self.opt.max_sessions)):
                    try:
                        client = self._wait_for_client()
                    except KeyboardInterrupt:
                        self.log("interrupted while waiting for a client: server stops")
                        self.interrupted = True
                        break
                    except OSError:  # the socket was closed under us (close() from elsewhere)
                        break
                    if client is None:
                        continue
                    summary = self._session(lab, *client)
                    self.sessions.append(summary)
        finally:
            self.close()
        return self.sessions

    @contextmanager
    def _idle_cpus(self) -> Iterator[None]:
        """While serving in real time, idle CPUs poll (``cpus_awake``, design §11.11); what
        was granted is logged and goes into every session's ``scheduling``."""
        awake = (cpu_latency.cpus_awake() if self.opt.cpus_awake and self.opt.realtime
                 else nullcontext("not asked"))
        with awake as idle:
            self.log(f"idle CPUs: {idle}")
            self.scheduling = f"{self.scheduling}; idle CPUs: {idle}"
            yield

    def lab_setup(self) -> LabSetup:
        """The setup every session opens the lab with (the controller's step in real time)."""
        return LabSetup(self.opt.tick_dt, self.map.n_floors, None, self.limits, self.building)

    def _compiled_controller(self, lab: Lab) -> bool:
        """Whether sessions run the whole controller loop compiled (design §11.9): the
        virtual lab itself (not a subclass, which may step differently) in real time."""
        return fastpath.AVAILABLE and type(lab) is VirtualLab and self.opt.realtime

    def _allowed(self, host: str) -> bool:
        return not self.opt.allow or host in self.opt.allow

    def _wait_for_client(self):
        """``(conn, peer)`` for TCP, ``(None, peer)`` for UDP after the hello (answered) or
        the ID message itself (kept for the handshake: the hello is optional); None if
        refused. Waits at a safe point for stop signals every 0.1 s (design §9.3)."""
        sock = self.sock
        while not select.select([sock], [], [], 0.1)[0]:
            check_stop()
        if self.opt.udp:
            sock.setblocking(True)  # a session leaves it non-blocking
            data, peer = sock.recvfrom(MAX_UDP_DATAGRAM + 1)
            if not self._allowed(peer[0]):
                self.log(f"refused {peer[0]}:{peer[1]}: not in the allow-list")
                return None
            if len(data) == ID_BYTES:  # a client that skips the hello (design §11.1)
                self._pending_id = data
                return None, peer
            if len(data) != 1:
                self.log(f"ignored a {len(data)}-byte datagram from {peer[0]}:{peer[1]} "
                         "(no session open; a SimApp UDP client starts with a 1-byte hello "
                         "or its ID message)")
                return None
            sock.sendto(UDP_REPLY, peer)
            return None, peer
        conn, peer = sock.accept()
        if not self._allowed(peer[0]):
            self.log(f"refused {peer[0]}:{peer[1]}: not in the allow-list")
            conn.close()
            return None
        set_nodelay(conn)
        return conn, peer

    # ------------------------------------------------------------------ session
    def _session(self, lab: Lab, conn: socket.socket | None, peer) -> SessionSummary:
        o = self.opt
        who = f"{peer[0]}:{peer[1]}"
        summary = SessionSummary(client=who, transport="udp" if o.udp else "tcp",
                                 scheduling=self.scheduling)
        self.log(f"client {who} connected ({summary.transport})")
        s = _Session(self, lab, conn, peer, summary)
        try:
            s.run()
        finally:
            s.sync_summary()
            if conn is not None:
                conn.close()
        try:
            with deferred_signals():
                self._write_record(s)
        except KeyboardInterrupt:
            self.interrupted = True
        self.log(f"client {who}: {summary.stopped_because}; {summary.updates} updates, "
                 f"{summary.late_updates} late, record {summary.record}")
        return summary

    def _write_record(self, s: _Session) -> None:
        from rtdst.results import save
        from rtdst.version import __version__

        o, sm, n = self.opt, s.summary, self.map.n_floors
        rows = s.rec.array()
        floor = ("tick", "floor")
        ds = xr.Dataset(
            {
                "target": (("tick",), rows[:, 1], {"units": "m/s2", "long_name": "latest "
                                                   "numerical update (table acceleration)"}),
                "table_command": (("tick",), rows[:, 2], {"units": "m/s2", "long_name":
                                                          "command given to the table"}),
                "phase": (("tick",), rows[:, 3].astype(np.int8), {"long_name": PHASES}),
                "floor_acceleration": (floor, rows[:, 4:4 + n], {"units": "m/s2"}),
                "table_acceleration": (("tick",), rows[:, 4 + n], {"units": "m/s2"}),
                "table_displacement": (("tick",), rows[:, 5 + n], {"units": "m"}),
                "table_velocity": (("tick",), rows[:, 6 + n], {"units": "m/s"}),
                "floor_displacement": (floor, rows[:, 7 + n:7 + 2 * n], {"units": "m"}),
                "storey_shear": (floor, rows[:, 7 + 2 * n:7 + 3 * n], {"units": "N"}),
            },
            coords={"time": (("tick",), rows[:, 0], {"units": "s", "long_name": "lab time"}),
                    "floor": ("floor", np.arange(1, n + 1))},
        )
        ds.attrs.update({
            "run_kind": "lab_session", "rtdst_version": __version__, "client": sm.client,
            "transport": sm.transport, "building": self.building, "lab": s.lab.name,
            "realtime": int(o.realtime), "loop_rate_hz": 1.0 / o.loop_dt,
            "controller_rate_hz": o.controller_rate if o.realtime else 1.0 / o.loop_dt,
            "budget_periods": o.budget_periods, "late_periods": o.late_periods,
            "stopped_because": sm.stopped_because, "completed": int(sm.completed),
            "updates": sm.updates, "late_updates": sm.late_updates,
            "late_gaps_ms": json.dumps(sm.late_gaps_ms), "watchdog": json.dumps(sm.watchdog),
            "controller_overruns": sm.controller_overruns, "controller": sm.controller,
            "tick_phase_shift_us": sm.tick_phase_shift_us,
            "scheduling": sm.scheduling, "sizes": sm.sizes,
            "config": self.config_toml,
        })
        stamp = _dt.datetime.now(_dt.UTC).strftime("%Y%m%dT%H%M%S.%f")
        path = o.record_dir / f"session-{len(self.sessions) + 1:03d}-{stamp}.nc"
        sm.record = save(ds, path)  # atomic, completeness marker last (design §9.1)


class _Session:
    """One client: handshake, message loop, predictor–corrector ticks, ramp-down."""

    def __init__(self, server: LabServer, lab: Lab, conn, peer, summary: SessionSummary):
        self.srv, self.lab, self.conn, self.peer, self.summary = server, lab, conn, peer, summary
        self.opt = server.opt
        self.map = server.map
        self.udp = conn is None
        n = self.map.n_floors
        self.ext = np.zeros(self.map.ext_size)
        self.src = np.zeros(N_SOURCES)
        self.rec = _Record(7 + 3 * n)  # time, target, command, phase, readings
        # the session's state, shared with the compiled message path (fastpath's slots)
        self.ist = np.zeros(fastpath.N_STATE, np.int64)
        self.ist[LATE_NS] = int(self.opt.late_periods * self.opt.loop_dt * 1e9)
        self.fst = np.zeros(4)
        self.fst[TARGET] = math.nan
        self.gaps = np.zeros(MAX_GAPS)
        self._compiled: CompiledPath | None = None
        self._controlled = False  # the whole controller loop compiled (design §11.9)
        self._shear = hasattr(type(lab), "storey_shear")
        self._at_commit = self.map.step_at_commit and not self.opt.realtime
        self._trial = False  # a trial not yet stepped to (lockstep, step_at_commit)
        # step_at_commit: the readings of the last two steps, and extrapolated to the next
        self._last = np.zeros(self.map.ext_size)
        self._ahead = np.zeros(self.map.ext_size)
        self._no_shear = np.zeros(0)

    # ---------------------------------------------------------------- transport
    def _recv_exact(self, view: memoryview, nbytes: int, deadline_ns: int) -> None:
        """Blocking read of one message (handshake): exact size or an error."""
        if self.udp:
            sock = self.srv.sock
            while True:
                check_stop()
                left = (deadline_ns - time.perf_counter_ns()) * 1e-9
                if left <= 0 or not select.select([sock], [], [], min(left, 0.1))[0]:
                    if left > 0.1:
                        continue
                    raise _SessionEnd(f"no message from the client within "
                                      f"{self.opt.timeout_s:g} s (timeout)")
                data, peer = sock.recvfrom(MAX_UDP_DATAGRAM + 1)
                if peer != self.peer:
                    self._stranger(peer, len(data))
                    continue
                if len(data) != nbytes:
                    raise _wrong_size(len(data), nbytes)
                view[:nbytes] = data
                return
        got = 0
        while got < nbytes:
            check_stop()
            left = (deadline_ns - time.perf_counter_ns()) * 1e-9
            if 0.1 < left and not select.select([self.conn], [], [], 0.1)[0]:
                continue
            if left <= 0 or not select.select([self.conn], [], [], left)[0]:
                raise _SessionEnd(f"no message from the client within {self.opt.timeout_s:g} s"
                                  " (timeout)" + (f"; {got} of {nbytes} bytes came (short "
                                                  "message)" if got else ""))
            n = self.conn.recv_into(view[got:], nbytes - got)
            if n == 0:
                raise LinkLost("client closed the connection" + (
                    f" after {got} of {nbytes} bytes (short message)" if got else ""))
            quickack(self.conn)
            got += n

    @property
    def tick(self) -> int:
        """Controller ticks so far (the next command's step)."""
        return int(self.ist[TICK])

    def sync_summary(self) -> None:
        """Updates, late updates and their gaps, the controller's overruns into the summary."""
        sm, ist = self.summary, self.ist
        sm.updates, sm.late_updates = int(ist[UPDATES]), int(ist[LATE])
        sm.controller_overruns = int(ist[OVERRUNS])
        sm.tick_phase_shift_us = float(ist[PHASE_SHIFT]) * 1e-3
        sm.late_gaps_ms = [float(g) for g in self.gaps[:ist[N_GAPS]]]

    def _stranger(self, peer, nbytes: int) -> None:
        self.srv.log(f"refused {peer[0]}:{peer[1]}: another client is connected (one at a "
                     f"time); {nbytes}-byte datagram ignored")

    # ---------------------------------------------------------------- run
    def run(self) -> None:
        sm, o = self.summary, self.opt
        try:
            try:
                self._handshake()
            except (ProtocolError, LinkLost, _SessionEnd, OSError) as exc:
                sm.stopped_because = f"handshake failed: {exc}"
                self.srv.log(f"client {sm.client}: {sm.stopped_because}")
                return
            except KeyboardInterrupt:  # the table has not moved: nothing to ramp
                honour()
                sm.stopped_because = "interrupted on the lab side during the handshake"
                self.srv.interrupted = True
                return
            try:
                self.lab.open(self.srv.lab_setup())
            except (LabError, ValueError) as exc:
                sm.stopped_because = f"the lab could not be opened: {exc}"
                self.srv.log(f"client {sm.client}: {sm.stopped_because}")
                return
            try:
                with paused_gc():
                    if o.realtime:
                        self._run_realtime()
                    else:
                        self._run_lockstep()
                reason, clean = "completed", True
            except _SessionEnd as end:
                reason, clean = str(end), end.clean
            except KeyboardInterrupt as stop:
                reason = f"interrupted on the lab side ({signal_name(stop)})"
                clean = False
                honour()  # this session's stop: the ramp-down and the record follow
                self.srv.interrupted = True
            except (LabError, OSError) as exc:
                reason, clean = f"{type(exc).__name__}: {exc}", False
            except Exception as exc:  # a fault of the served lab: the table still comes down
                reason, clean = f"internal error {type(exc).__name__}: {exc}", False
            try:
                with deferred_signals("the table is ramping down to rest, the safe way out"):
                    self._drop_link()
                    if not clean:
                        sm.watchdog.append({"tick": self.tick, "time_s": self._lab_time(),
                                            "update": int(self.ist[UPDATES]),
                                            "reason": reason})
                        self.srv.log(f"client {sm.client}: {reason} — ramping the table to "
                                     "zero")
                    note = self._ramp_to_rest()
                    sm.completed = clean
                    sm.stopped_because = reason + ("" if not note else f"; {note}")
            except KeyboardInterrupt:
                self.srv.interrupted = True
        finally:
            if self._compiled is not None:
                self._compiled.close()
            self.lab.close()

    def _handshake(self) -> None:
        o = self.opt
        pending, self.srv._pending_id = self.srv._pending_id, None
        buf = bytearray(ID_BYTES)
        if pending is not None:  # came without hello (UDP)
            buf[:] = pending
        else:
            self._recv_exact(memoryview(buf), ID_BYTES,
                             time.perf_counter_ns() + int(o.timeout_s * 1e9))
        sizes = Sizes.decode(buf)
        expected = self.map.sizes
        self.summary.sizes = sizes.describe()
        diff = sizes.mismatch(expected)
        if diff:
            raise HandshakeMismatch(
                f"size mismatch with building {self.srv.building} ({self.map.n_floors} "
                f"floors): {diff}; the client announced {sizes.describe()}, this lab expects "
                f"{expected.describe()} — use the same [test.network] channel map on both "
                "sides")
        self.sizes = sizes
        self.tx = Frame(sizes)
        self.srv.log(f"client {self.summary.client}: handshake {sizes.describe()}")

    def _drop_link(self) -> None:
        if self.conn is not None:
            try:
                self.conn.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass

    # ---------------------------------------------------------------- messages
    def _wait(self, wait_s: float) -> bool:
        """Sleep until data comes or ``wait_s`` passes (a second client is refused), then
        :meth:`_drain`. Returns whether a setTrialResponse came."""
        ready = select.select(self._watch, [], [], wait_s)[0]
        if not ready:
            return False
        updated = self._drain()  # first: a DIE that came with a new client's call ends this
        if self._listener is not None and self._listener in ready:  # session before it
            self._refuse()
        return updated

    def _refuse(self) -> None:
        """A second client at the listener: accepted and closed with a message."""
        conn, peer = self._listener.accept()
        self.srv.log(f"refused {peer[0]}:{peer[1]}: another client is connected (one at a "
                     "time)")
        conn.close()

    def _drain(self) -> bool:
        """Take in and handle every complete message waiting, without blocking: over TCP one
        read for everything there (into the inbox, handled in place), over UDP one read per
        datagram. Returns whether a setTrialResponse came."""
        return self._drain_udp() if self.udp else self._drain_tcp()

    def _drain_tcp(self) -> bool:
        nb, cap, view, sock = self.sizes.nbytes, self._cap, self._inbox_view, self._sock
        ist = self.ist
        updated = False
        for _ in range(_MAX_READS):  # bounded: the clock must tick
            have = int(ist[HAVE])
            try:
                n, anc, _, _ = sock.recvmsg_into((view[have:] if have else view,), _ANC)
            except BlockingIOError:
                break
            except ConnectionResetError as exc:
                raise LinkLost(f"client reset the connection ({exc})") from None
            if n == 0:
                raise LinkLost("client closed the connection" + (
                    f" in the middle of a message ({have} of {nb} bytes: short message)"
                    if have else " without DIE"))
            quickack(sock)
            ist[HAVE] = have + n
            updated |= self._handle_inbox(arrival_time(anc, int(ist[T_DEAD])))
            if have + n < cap:  # the read took everything there was
                break
        return updated

    def _handle_inbox(self, arrival: int) -> bool:
        """Handle the whole messages at the front of the inbox (TCP; over UDP the datagram
        the compiled path handed back); a message cut short stays there for the next read.
        Returns whether a setTrialResponse came."""
        nb, view, ist = self.sizes.nbytes, self._inbox_view, self.ist
        have = int(ist[HAVE])
        whole = have // nb
        updated = False
        for i in range(whole):
            updated |= self._handle(self._inbox[i], arrival)
        rest = have - whole * nb
        if rest and whole:
            view[:rest] = view[whole * nb:have]
        ist[HAVE] = rest
        return updated

    def _drain_udp(self) -> bool:
        """One read per datagram; a message may come in several (gathered in the inbox, the
        first one's size kept for the reply, design §11.1)."""
        nb, sock, frame, ist = self.sizes.nbytes, self._sock, self._inbox[0], self.ist
        updated = False
        for _ in range(_MAX_READS * _INBOX):
            have = int(ist[HAVE])
            try:
                n, anc, _, peer = sock.recvmsg_into((self._inbox_view[have:],), _ANC)
            except BlockingIOError:
                break
            if peer != self.peer:
                self._stranger(peer, n)
                continue
            if have + n > nb:
                raise _wrong_size(have + n, nb)
            if not have:
                ist[DATAGRAM] = n
            ist[HAVE] = have + n
            if have + n == nb:
                ist[HAVE] = 0
                updated |= self._handle(frame, arrival_time(anc, int(ist[T_DEAD])))
        return updated

    def _send_udp(self, view: memoryview) -> None:
        """``view`` to the client in datagrams of the size its messages came in."""
        size = int(self.ist[DATAGRAM]) or self.sizes.nbytes
        for a in range(0, len(view), size):
            self.srv.sock.sendto(view[a:a + size], self.peer)

    def _handle(self, frame: Frame, arrival: int) -> bool:
        action = frame.action()
        if action == Action.SET_TRIAL_RESPONSE:
            channels.read_ctrl(frame.values, self.map.ctrl_code, self.map.ctrl_factor,
                               self.src)
            a = self.src[2]
            if not math.isfinite(a):
                raise ProtocolError(f"non-finite table command {a} in update "
                                    f"{int(self.ist[UPDATES])}")
            self._update(a, arrival)
            return True
        if action in REPLIES:
            self._reply(action)
        elif action == Action.COMMIT_STATE:
            self._commit()
        elif action in (Action.DIE, Action.SHUTDOWN):
            raise _SessionEnd(f"client ended the session ({Action(action).name})", clean=True)
        return False

    def _reply(self, action: int) -> None:
        tx = self.tx
        keep = (self.sizes.daq_slices()[SINGLE_GET[Action(action)]] if action in SINGLE_GET
                else slice(0, tx.values.size if action == Action.GET_DAQ_RESPONSE else 0))
        readings = self._ahead if self._at_commit else self.ext
        fill_reply(tx.values, readings, self.map.daq_dest, self.map.daq_factor, keep.start,
                   keep.stop)  # a matrix get: zeros, but the specimen's own (design §11.13)
        matrix = _MATRIX.get(action)
        if matrix is not None:
            values = self.srv.matrices[matrix]
            tx.values[:values.size] = values
        if self.udp:
            self._send_udp(tx.view)
        else:
            self.conn.sendall(tx.view)
        self.ist[T_DEAD] = time.perf_counter_ns()  # the client cannot answer before this

    def _update(self, a: float, now: int) -> None:
        """Update ``a`` received at ``now`` (:meth:`_arrival`); in lockstep the table steps to
        it, or at the commit that follows (:attr:`ChannelMap.step_at_commit`)."""
        record_update(self.ist, self.fst, self.gaps, a, now, self.opt.realtime)
        if not self.opt.realtime:
            if self._at_commit:
                self._trial = True
            else:
                self._step(a, CORRECTOR)

    def _commit(self) -> None:
        """``commitState`` in lockstep with genericClient's layout: the table steps to the
        last trial (once, however many trials came since the last commit)."""
        if self._trial and self._at_commit:
            self._trial = False
            self._step(float(self.fst[TARGET]), CORRECTOR)

    # ---------------------------------------------------------------- table
    def _step(self, command: float, phase: int) -> None:
        lab = self.lab
        if self.map.carries_rocking and lab.applies_rocking:
            lab.set_rocking(self.src[3])
        if phase == RAMP:
            lab.safe_command(self.tick, command)
        else:
            lab.command(self.tick, command)
        self.fst[COMMAND] = command
        t = self._lab_time()
        inertia = self.srv.inertia
        take_readings(self.ext, lab.measure().buffer,
                      lab.storey_shear if self._shear else self._no_shear, inertia.weights,
                      inertia.mass, command, self.src[3], t)
        self.ist[TICK] += 1
        self.rec.add(t, self.fst[TARGET], command, phase, self.ext)
        if self._at_commit:  # the trial's step is not run before its commit: the readings
            np.multiply(self.ext, 2.0, out=self._ahead)  # for its gets extrapolated from the
            self._ahead -= self._last  # last two steps (design §11.13)
            self._last[:] = self.ext

    def _lab_time(self) -> float:
        return self.tick * self.opt.tick_dt

    def _setup_reader(self) -> None:
        """The inbox: TCP ``_INBOX`` message slots of one buffer (one read takes in all that
        is there, decoded in place); UDP one slot and a spare byte (an oversized datagram)."""
        nb = self.sizes.nbytes
        self.ist[HAVE] = 0
        self._cap = nb + 1 if self.udp else _INBOX * nb
        buffer = bytearray(max(self._cap, MAX_UDP_DATAGRAM + 1) if self.udp else self._cap)
        self._inbox = [Frame(self.sizes, buffer, i * nb) for i in range(1 if self.udp
                                                                         else _INBOX)]
        self._inbox_view = memoryview(buffer)
        self._inbox_bytes = np.frombuffer(buffer, np.uint8)
        self._sock = self.srv.sock if self.udp else self.conn
        self._listener = None if self.udp else self.srv.sock
        self._watch = [self._sock] if self.udp else [self._sock, self._listener]
        self._sock.setblocking(False)
        if _SO_TIMESTAMPNS is not None:
            try:
                self._sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
            except OSError:  # no receive timestamps: the time of the read stands in
                pass
        if fastpath.AVAILABLE and self.opt.realtime:
            self._compiled = (CompiledPath(self._sock.fileno(), None, self.peer) if self.udp
                              else CompiledPath(self._sock.fileno(), self._listener.fileno()))
            self._compiled.watch_signals()  # a stop wakes the compiled loop (design §9.3)
            whole = self._inbox_bytes.size // 8 * 8
            self._box = Inbox(self._inbox_bytes[:whole].view(np.float64), self._inbox_bytes)
            mp = self.map
            self._state = SessionState(self.ist, self.fst, self.gaps)
            self._chan = ChannelArrays(self.src, mp.ctrl_code, mp.ctrl_factor, self.tx.values,
                                       self.ext, mp.daq_dest, mp.daq_factor)
            self._serve_until = fastpath.entry(serve_until, 0, self.sizes.nbytes,
                                               self._compiled.wire, self._box, self._state,
                                               self._chan)
            self._controlled = self.srv._compiled_controller(self.lab)

    def _run_lockstep(self) -> None:
        self._setup_reader()
        timeout = self.opt.timeout_s
        while True:
            check_stop()  # a safe point at every update and every 0.2 s without one
            t0 = time.perf_counter()
            while not self._wait(min(timeout, 0.2)):
                check_stop()
                if time.perf_counter() - t0 > timeout:
                    raise _SessionEnd(f"watchdog: no update for {timeout:g} s after update "
                                      f"{int(self.ist[UPDATES])} (timeout)")

    def _run_realtime(self) -> None:
        """The controller loop: a tick every ``dt_c`` on absolute deadlines. Between ticks
        it waits until a message comes (handled at once: a DAQ request is answered within the
        wait — by the compiled path, :meth:`_serve`) or the next tick is ``spin_us``
        away, then spins. Before each tick it takes in whatever has arrived, so that an
        update that came while this process was not running (a tick, a stall of its own) is
        never judged missing. The tick itself is :func:`~rtdst.lab.network.controller.
        controller_tick`, after which the grid is phased once to the updates
        (:func:`~rtdst.lab.network.controller.phase_to_updates`, design §11.12); with the
        virtual lab the whole loop is compiled (:meth:`_run_compiled`)."""
        self._setup_reader()
        o = self.opt
        ctl = controller.parameters(
            int(o.tick_dt * 1e9), int(o.budget_periods * o.loop_dt * 1e9),
            int(o.timeout_s * 1e9), int(o.spin_us * 1e3), o.factor,
            self.map.carries_rocking and self.lab.applies_rocking)
        controller.start(self.ist, ctl, time.perf_counter_ns())
        if self._compiled is not None:  # the waits sleep until a message or this timer
            self._compiled.arm_ticks(int(self.ist[controller.DEADLINE] - ctl[controller.SPIN]),
                                     int(ctl[controller.PERIOD]))
        self.summary.controller = "compiled" if self._controlled else "python"
        if self._controlled:
            self._run_compiled(ctl)
        spin_ns = int(ctl[controller.SPIN])
        perf = time.perf_counter_ns
        ist, fst = self.ist, self.fst
        stop = interrupts.STOP  # the stop signals' record, read at every turn (design §9.3)
        while True:
            if stop[0]:
                check_stop()
            left = ist[controller.DEADLINE] - perf()
            if left > spin_ns:
                if self._compiled is not None:
                    self._serve(int(ist[controller.DEADLINE]) - spin_ns)
                else:
                    self._wait((left - spin_ns) * 1e-9)
                continue
            if self._compiled is not None:
                self._serve(0)
            else:
                self._drain()
            now = perf()
            if now < ist[controller.DEADLINE]:
                continue
            code, c, phase = controller_tick(ist, fst, ctl, now)
            if code != controller.TICKED:
                self._watchdog(code)
            if controller.phase_to_updates(ist, ctl) and self._compiled is not None:
                self._compiled.arm_ticks(int(ist[controller.DEADLINE] - spin_ns),
                                         int(ctl[controller.PERIOD]))
            self._step(c, phase)

    def _run_compiled(self, ctl: np.ndarray) -> None:
        """The controller loop as one kernel (:func:`~rtdst.lab.network.controller.
        control_virtual`); what it hands back is done here as the Python loop does it."""
        rec, nb = self.rec, self.sizes.nbytes
        lab: VirtualLab = self.lab
        side = VirtualSide(*lab.controller_args, self.srv.inertia.weights,
                           self.srv.inertia.mass)
        ref = side.ref
        args = (nb, self._compiled.wire, self._box, self._state, self._chan, ctl, side)
        kernel = fastpath.entry(control_virtual, *args,
                                RecordBlock(rec.blocks[-1], rec.pos, rec.spare_flat))
        while True:
            code = kernel(*args, RecordBlock(rec.blocks[-1], rec.pos, rec.spare_flat))
            if self.tick:
                lab.advanced_to(self.tick - 1)
            check_stop()  # the kernel returns at a signal, Python's handler ran on the way
            if code == controller.BLOCK_FULL:
                rec.next_block()
            elif code == controller.LIMIT:
                check = int(self.ist[LAB_CODE])
                raise LimitExceeded(status.LIMIT_QUANTITY[check], float(ref[3]),
                                    float(ref[4]), self.tick, stopping=check in status.STOPPING)
            elif code == controller.LAB_FAILED:
                raise LabError(f"virtual lab, the specimen at step {self.tick}: "
                               f"{status.describe(int(self.ist[LAB_CODE]))}")
            elif code in (controller.NO_FIRST_UPDATE, controller.WATCHDOG):
                self._watchdog(code)
            else:
                self._handback(code)

    def _watchdog(self, code: int) -> None:
        """The watchdog's message for :func:`~rtdst.lab.network.controller.controller_tick`'s
        ``code``."""
        o = self.opt
        if code == controller.NO_FIRST_UPDATE:
            raise _SessionEnd(f"watchdog: no first update within {o.timeout_s:g} s (timeout)")
        budget_ms = o.budget_periods * o.loop_dt * 1e3
        raise _SessionEnd(
            f"watchdog: no update for {self.ist[GAP] * 1e-6:.1f} ms > budget "
            f"{o.budget_periods:g} loop periods ({budget_ms:.1f} ms) after update "
            f"{int(self.ist[UPDATES])}")

    def _serve(self, until_ns: int) -> None:
        """Wait until ``until_ns`` in the compiled message path (design §11.9)."""
        self._handback(self._serve_until(until_ns, self.sizes.nbytes, self._compiled.wire,
                                         self._box, self._state, self._chan))

    def _handback(self, code: int) -> None:
        """What the compiled message path handed back, done as the Python path does it."""
        if code == fastpath.LISTENER:
            self._refuse()
        elif code == fastpath.SEND_FAILED:
            if self.udp:
                self._send_udp(self.tx.view[int(self.ist[SENT]):])
            else:
                self.conn.sendall(self.tx.view[int(self.ist[SENT]):])
            self.ist[T_DEAD] = time.perf_counter_ns()
        elif code == fastpath.FALLBACK:
            self._handle_inbox(int(self.ist[ARRIVAL]))
            self._drain()
        elif code == fastpath.ODD_DATAGRAM:
            n, nb = int(self.ist[ODD]), self.sizes.nbytes
            source = self._compiled.source()
            if source != self.peer:
                self._stranger(source, n)
            else:
                raise _wrong_size(int(self.ist[HAVE]) + n, nb)

    def _ramp_to_rest(self) -> str:
        """Bring the table from its last command to exactly zero (paced in real time)."""
        o = self.opt
        dt = o.tick_dt
        n = max(1, round(o.ramp_down / dt))
        values = ramp_values(self.fst[COMMAND], n, "cosine")
        period = int(dt * 1e9)
        t0 = time.perf_counter_ns()
        for i in range(n):  # called with stop signals deferred: nothing cuts it short
            if o.realtime:
                while time.perf_counter_ns() < t0 + i * period:
                    pass
            try:
                self._step(float(values[i]), RAMP)
            except LabError as exc:
                return f"ramp-down failed after {i} of {n} commands: {exc}"
        return f"table ramped to zero over {n * dt:.3g} s"
