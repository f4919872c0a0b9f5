"""The numerical side's lab: any SimApp site server at the other end of a socket (design §11.2).

Per loop step ``k`` one round trip::

    [commitState k−1] setTrialResponse k (table disp, vel, accel, …, time)  getDaqResponse
                                    ──────────────►  one send (TCP: one segment)
                                    ◄──────────────  daq: floor accelerations, table motion …

The table velocity and displacement sent with the acceleration are the table's reference
motion: the command through the table's high-pass (``[test.limits] high_pass``), integrated
by trapezoid — the motion the table makes and the one the limits check (design §11.2; with
no high-pass, the plain double integral). The three messages are slots of one preallocated
buffer, written in place by one compiled kernel; the reply is read in place and mapped into
the lab's :class:`~rtdst.lab.base.Measurement` by another. Every round trip is timed into a
preallocated array (:meth:`NetworkLab.link_timing`). Once the link is lost, every later call
fails at once (the lab side's watchdog brings the table down, design §11.4).
"""

from __future__ import annotations

import math
import time

import numpy as np

from rtdst.config.schema import NetworkLabConfig
from rtdst.host.memory import prefaulted
from rtdst.host.timing import timing_stats
from rtdst.interrupts import interruptible
from rtdst.lab.base import Lab, LabError, LabSetup, LimitExceeded, Measurement
from rtdst.lab.network import channels
from rtdst.lab.network.channels import N_SOURCES, ChannelMap
from rtdst.lab.network.link import ClientLink, LinkLost, LinkReset
from rtdst.lab.network.simapp import Action, Frame

_SPARE_STEPS = 1 << 16  # room for the ramp-down after the planned steps
_WARM_ROUND_TRIPS = 16  # getDaqResponse round trips before the clock (design §11.2)


class NetworkLab(Lab):
    """A :class:`~rtdst.lab.base.Lab` whose table is driven over SimApp (TCP or UDP).

    ``config`` the ``[test.network]`` section (URL, timeout, channel map, units).
    """

    name = "network"

    def __init__(self, config: NetworkLabConfig | None = None, **overrides) -> None:
        super().__init__()
        cfg = config if config is not None else NetworkLabConfig()
        self.config = cfg.model_copy(update=overrides) if overrides else cfg
        self.url = self.config.url
        self.link = ClientLink(self.url, self.config.timeout_ms * 1e-3,
                               hello=self.config.udp_hello, datagram=self.config.udp_datagram)
        self.map: ChannelMap | None = None
        self._meas: Measurement | None = None
        self._ext = np.zeros(0)
        self._src = np.zeros(N_SOURCES)
        self._rtt = np.zeros(0)
        self._n_rtt = 0
        self._late = 0
        self._lost: str | None = None
        self._committed = -1
        self._dt = 0.0
        self._period_ns = 0
        self._guard_readings = False

    # ------------------------------------------------------------------ Lab
    @property
    def applies_rocking(self) -> bool:
        """Whether the channel map sends the rocking acceleration (a lab that rocks itself)."""
        return "rocking_acceleration" in self.config.vectors()[0].accel

    def set_rocking(self, acceleration: float) -> None:
        if not self.applies_rocking:
            super().set_rocking(acceleration)
        self._src[3] = acceleration

    def _open(self, setup: LabSetup) -> None:
        try:
            self.map = ChannelMap.resolve(self.config, setup.n_floors)
            self.map.require_floor_readings()
        except ValueError as exc:
            raise LabError(f"network lab: {exc} (building {setup.building})") from None
        sizes = self.map.sizes
        nb = sizes.nbytes
        # one send per step over TCP: [commitState k−1] setTrialResponse k, getDaqResponse,
        # three slots of one buffer, encoded in place
        self._burst = bytearray(3 * nb)
        self._commit = Frame(sizes, self._burst, 0)
        self._tx = Frame(sizes, self._burst, nb)
        self._get = Frame(sizes, self._burst, 2 * nb)
        self._get.set_action(Action.GET_DAQ_RESPONSE)
        self._commit.set_action(Action.COMMIT_STATE)
        self._tx.set_action(Action.SET_TRIAL_RESPONSE)
        self._burst_view = memoryview(self._burst)
        self._first_burst = self._burst_view[nb:]  # trial 0, getDaq (no commit before it)
        rx = bytearray(nb + 1)  # the spare byte shows an oversized datagram
        self._rx = Frame(sizes, rx)
        self._rx_view = memoryview(rx)
        self._motion = np.zeros(3)
        self._meas = Measurement(setup.n_floors)
        n = setup.n_floors
        self._guard_readings = bool(np.isin([n + 1, n + 2], self.map.daq_dest).all())
        self._ext = np.zeros(self.map.ext_size)
        self._src[:] = 0.0
        steps = (setup.n_steps or 0) + _SPARE_STEPS
        self._rtt = prefaulted(steps)
        self._n_rtt = 0
        self._late = 0
        self._lost = None
        self._committed = -1
        self._dt = setup.dt
        self._period_ns = int(setup.dt * 1e9)
        interruptible(self.link.connect)  # a stop ends the wait for the lab (design §9.3)
        try:
            self.link.send_id(sizes)
            self._tx.values[1:] = 0.0
            self._tx.set_action(Action.OPEN)
            self.link.send(self._tx.view, nb)
            self._tx.set_action(Action.SET_TRIAL_RESPONSE)
            self._warm_link(nb)
        except LabError as exc:
            self.link.close()
            if isinstance(exc, LinkLost):
                raise LinkLost(f"{exc}; the lab dropped the link before its first reply — "
                               f"does it expect these sizes ({sizes.describe()})? its log "
                               "names any mismatch") from None
            raise

    def _warm_link(self, nb: int) -> None:
        """Round trips of getDaqResponse alone (no table command, nothing counted) before
        the clock starts: the first waits for the lab side to finish opening its session,
        the rest bring both ends' code paths and caches in, so that the loop's first steps
        run at link speed (design §11.2)."""
        get = self._burst_view[2 * nb:]
        for _ in range(_WARM_ROUND_TRIPS):
            self.link.send(get, nb)
            self.link.recv_into(self._rx_view, nb, None)

    def warmup(self) -> None:
        super().warmup()
        channels.warmup()

    def _command(self, step: int, table_acceleration: float) -> None:
        if self._lost is not None:
            raise LinkLost(f"network lab: the link to {self.url} is lost (step "
                           f"{self.last_step + 1}); the lab side's watchdog brings its table "
                           "to rest")
        mp = self.map
        channels.next_trial(self._commit.values, self._tx.values, self._src, self._motion,
                            self._limits, mp.ctrl_code, mp.ctrl_factor,
                            table_acceleration, self._dt, step * self._dt, self._committed < 0)
        nb = mp.sizes.nbytes
        try:
            self.link.check_idle(step)
            t0 = time.perf_counter_ns()
            self._send_step(step, nb)
            self.link.recv_into(self._rx_view, nb, step)
            rtt = time.perf_counter_ns() - t0
        except LinkLost as exc:
            if self._n_rtt == 0:  # dropped at once: most likely a refused handshake
                exc = LinkLost(f"{exc}; the lab dropped the link before its first reply — "
                               f"does it expect these sizes ({mp.sizes.describe()})? its log "
                               "names any mismatch")
                self._lost = str(exc)
                raise exc from None
            if not isinstance(exc, LinkReset):  # an orderly close: the lab chose it
                exc = LinkLost(f"{exc}; the lab side's session record says why (its watchdog "
                               "drops the link when updates come late beyond its budget)")
            self._lost = str(exc)
            raise exc from None
        except LabError as exc:
            self._lost = str(exc)
            raise
        if self._n_rtt < self._rtt.size:
            self._rtt[self._n_rtt] = rtt * 1e-3
            self._n_rtt += 1
        if rtt > self._period_ns:
            self._late += 1
        channels.read_reply(self._rx.values, mp.daq_dest, mp.daq_factor, self._ext,
                            self._meas.buffer)
        self._meas.step = step
        if self._guard_readings:
            self._check_readings(step)

    def _check_readings(self, step: int) -> None:
        """The table's own displacement and velocity readings against the limits (where the
        lab reports them): the table's motion, not only its reference, is guarded on the
        numerical side too (design §11.2); the lab side keeps its own limits."""
        m, lim = self._meas, self._limits
        for name, value, bound in (("displacement", m.table_displacement, lim[2]),
                                   ("velocity", m.table_velocity, lim[1])):
            if abs(value) > bound:
                raise LimitExceeded(name, float(value), float(bound), step)

    def _send_step(self, step: int, nb: int) -> None:
        """[commitState k−1] setTrialResponse k, getDaqResponse: TCP in one send (one segment
        with ``TCP_NODELAY``), UDP one datagram each."""
        link = self.link
        first = self._committed < 0
        self._committed = step
        if link.address.udp:
            if not first:
                link.send(self._commit.view, nb)
            link.send(self._tx.view, nb)
            link.send(self._get.view, nb)
        elif first:
            link.send(self._first_burst, 2 * nb)
        else:
            link.send(self._burst_view, 3 * nb)

    def measure(self) -> Measurement:
        if self._meas is None or self._meas.step < 0:
            raise LabError("network lab: measure() before the first command")
        return self._meas

    def _close(self) -> None:
        if self._lost is None and self.link.sock is not None:
            try:
                nb = self.map.sizes.nbytes
                np.copyto(self._commit.values, self._tx.values)
                self._commit.values[0] = Action.COMMIT_STATE
                if self._committed >= 0:
                    self.link.send(self._commit.view, nb)
                self._commit.set_action(Action.DIE)
                self.link.send(self._commit.view, nb)
            except LabError:
                pass
        self.link.close()

    # ------------------------------------------------------------------ extras
    @property
    def storey_shear(self) -> np.ndarray:
        """Storey shears the lab reports (N), when the map carries ``storey_shear``."""
        if self.map is None or not self.map.carries_shear:
            raise AttributeError("storey_shear: the channel map does not carry it")
        n = self.map.n_floors
        return self._ext[2 * n + 3:3 * n + 3]

    @property
    def lab_time(self) -> float:
        """The lab's own clock from the daq ``time`` entry (NaN when not mapped)."""
        return float(self._ext[self.map.time_slot]) if self.map is not None else math.nan

    @property
    def round_trips_us(self) -> np.ndarray:
        """Round-trip time of every step so far (µs), ramp-down included."""
        return self._rtt[:self._n_rtt]

    def link_timing(self) -> dict[str, object]:
        """The ``timing.link`` block of a summary (design §11.6)."""
        sizes = self.map.sizes if self.map is not None else None
        return {"url": self.url, "transport": self.link.address.scheme,
                "round_trip_us": timing_stats(self.round_trips_us),
                "round_trips": self._n_rtt,
                "late_replies": self._late,
                "lost": self._lost,
                "sizes": None if sizes is None else sizes.describe()}
