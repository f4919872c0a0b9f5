"""The safe stop of a shaking table: to rest inside its limits, then back to the centre
(design §9.4).

The table's reference motion ``[a, v, x]`` is the command through the table's high-pass and
its running double integral (trapezoid, as the table controller integrates it;
:func:`rtdst.lab.base.reference_step`). The stop is planned in that motion; the command that
produces it is ``c = a + 2ζω v + ω² x`` (the exact inverse of the discrete reference; ``c = a``
without a high-pass). A stop from ``(a₀, v₀, x₀)`` has three phases, each closed-form and
each monotone:

0. **release** — the acceleration ramps linearly from ``a₀`` to 0 over ``T₀ = |a₀| / J``
   (jerk ``J = A / stop_time``): ``v' = v₀ + a₀ T₀ / 2``, ``x' = x₀ + v₀ T₀ + a₀ T₀² / 3``;
1. **brake** — ``a = b sin(π t / T₁)``, which brings ``v'`` to 0 with ``v`` monotone:
   ``T₁ = max(π |v'| / (2 A), π √(|v'| / (2 J)))`` (peak ``|b| ≤ A``, jerk ``≤ J``), covering
   ``v' T₁ / 2``;
2. **return** — ``a = c sin(2 π t / T₂)``, a rest-to-rest move back to ``x = 0`` at a tenth
   of the velocity, acceleration and jerk limits (at least 1 s).

Sampled at the loop step, each phase's amplitude is solved from the discrete trapezoid sums so
that the table ends *exactly* at rest at the centre. :func:`stop_envelope` — the peak velocity
and the farthest displacement of that stop — is what the limit check tests on every command
(``rtdst.lab.base.limit_check``): a command is refused *before* the remaining stroke becomes
too short to stop in, so the stop from any accepted state stays inside every limit. A state
beyond that (limits changed, an external reference) gets the same stop with a note saying by
how much it overshoots.

:class:`SafeStop` holds the preallocated plan buffer (no allocation once a test has stopped).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numba import njit

from rtdst.lab.limits import TableLimits
from rtdst.solvers.newmark import average_acceleration_kinematics
from rtdst.units import G

#: the return to the centre runs at this fraction of the velocity, acceleration and jerk limits
RETURN_FRACTION = 0.1
#: shortest return to the centre (s)
RETURN_MIN_TIME = 1.0
#: the velocity, acceleration and jerk used when the table has no such limit
_DEFAULTS = (G, 1.0)  # m/s², m/s

# columns of a plan (ACHIEVED: the table acceleration measured while it is sent)
CMD, VEL, DISP, PHASE, ACHIEVED = range(5)


@njit(cache=True, nogil=True)
def stop_envelope(a0: float, v0: float, x0: float, amax: float, jerk: float,
                  dt: float) -> tuple[float, float]:
    """``(peak |v|, farthest |x|)`` of the safe stop from ``(a0, v0, x0)`` (module doc),
    with one step of margin per phase for the sampling."""
    t0 = abs(a0) / jerk if jerk < math.inf else 0.0
    v1 = v0 + 0.5 * a0 * t0
    x1 = x0 + v0 * t0 + a0 * t0 * t0 / 3.0
    t1 = 0.0
    if amax < math.inf:
        t1 = 0.5 * math.pi * abs(v1) / amax
    if jerk < math.inf:
        t1 = max(t1, math.pi * math.sqrt(abs(v1) / (2.0 * jerk)))
    x2 = x1 + 0.5 * v1 * t1
    margin = 2.0 * dt * (abs(v0) + abs(v1)) + dt * dt * abs(a0)
    far = max(abs(x1), abs(x2))
    if v0 * v1 < 0.0:  # the velocity turns during the release: its turning point
        far = max(far, abs(x0) + abs(v0) * t0)
    return max(abs(v0), abs(v1)), far + margin


@njit(cache=True, nogil=True)
def _integrate(out: np.ndarray, start: int, stop: int, a: float, v: float, x: float,
               dt: float) -> tuple[float, float, float]:
    """Trapezoidal reference through rows ``start:stop`` of ``out`` (their commands set)."""
    for i in range(start, stop):
        a1 = out[i, CMD]
        x, v = average_acceleration_kinematics(x, v, a, a1, dt)
        a = a1
        out[i, VEL] = v
        out[i, DISP] = x
    return a, v, x


@njit(cache=True, nogil=True)
def plan_stop(a0: float, v0: float, x0: float, amax: float, vmax: float, jerk: float,
              dt: float, out: np.ndarray) -> tuple[int, int]:
    """Write the safe stop from ``(a0, v0, x0)`` into ``out`` (columns: command, velocity,
    displacement, phase 0/1/2, …); returns ``(rows, rows before the return)``. ``amax``,
    ``vmax`` and ``jerk`` must be finite. Rows beyond ``out``'s capacity are dropped (the
    return is cut short: the caller says so)."""
    cap = out.shape[0]
    n = 0
    # 0. release: linear ramp of the acceleration to 0
    m0 = math.ceil(abs(a0) / (jerk * dt) - 1e-9) if a0 != 0.0 else 0
    for k in range(1, m0 + 1):
        if n < cap:
            out[n, CMD] = a0 * (1.0 - k / m0)
            out[n, PHASE] = 0.0
            n += 1
    a, v, x = _integrate(out, 0, n, a0, v0, x0, dt)
    # 1. brake: a = b sin(pi k / m1), sum of the trapezoid = dt b cot(pi / (2 m1))
    t1 = max(0.5 * math.pi * abs(v) / amax, math.pi * math.sqrt(abs(v) / (2.0 * jerk)))
    m1 = max(2, math.ceil(t1 / dt - 1e-9))
    # sampled, the peak b = v tan(pi / (2 m1)) / dt and its jerk b pi / (m1 dt) run a little
    # above the continuous values when m1 is small: lengthen until both are within bounds
    while m1 < cap and (abs(v) * math.tan(0.5 * math.pi / m1) / dt > amax or abs(v) * math.tan(
            0.5 * math.pi / m1) * math.pi / (m1 * dt * dt) > jerk):
        m1 += 1
    if v != 0.0:
        b = -v / (dt / math.tan(0.5 * math.pi / m1))
        first = n
        for k in range(1, m1 + 1):
            if n < cap:
                out[n, CMD] = b * math.sin(math.pi * k / m1) if k < m1 else 0.0
                out[n, PHASE] = 1.0
                n += 1
        a, v, x = _integrate(out, first, n, a, v, x, dt)
    braked = n
    # 2. return to the centre: a = c sin(2 pi k / m2), c from the discrete displacement
    if x != 0.0:
        d = abs(x)
        vr, ar, jr = RETURN_FRACTION * vmax, RETURN_FRACTION * amax, RETURN_FRACTION * jerk
        t2 = max(RETURN_MIN_TIME, 2.0 * d / vr, math.sqrt(2.0 * math.pi * d / ar),
                 (4.0 * math.pi**2 * d / jr) ** (1.0 / 3.0))
        m2 = max(4, math.ceil(t2 / dt - 1e-9))
        # displacement of the unit-amplitude pulse from rest (discrete trapezoid)
        vu, xu, au = 0.0, 0.0, 0.0
        for k in range(1, m2 + 1):
            a1 = math.sin(2.0 * math.pi * k / m2) if k < m2 else 0.0
            xu, vu = average_acceleration_kinematics(xu, vu, au, a1, dt)
            au = a1
        c = -(x + dt * m2 * v) / xu
        first = n
        for k in range(1, m2 + 1):
            if n < cap:
                out[n, CMD] = c * math.sin(2.0 * math.pi * k / m2) if k < m2 else 0.0
                out[n, PHASE] = 2.0
                n += 1
        _integrate(out, first, n, a, v, x, dt)
    return n, braked


def _finite(value: float, default: float) -> float:
    return value if math.isfinite(value) else default


@njit(cache=True, nogil=True)
def _to_commands(out: np.ndarray, rows: int, p: float, q: float) -> None:
    """Column ``CMD`` from the planned reference acceleration to the command that produces
    it through the high-pass ``x'' + p x' + q x = c`` (module doc)."""
    for i in range(rows):
        out[i, CMD] += p * out[i, VEL] + q * out[i, DISP]


@dataclass
class StopPlan:
    """A planned stop: ``rows`` of :attr:`SafeStop.buffer` (command, velocity, displacement,
    phase), ``note`` saying what it does and whether it stays inside the limits."""

    rows: int
    within_limits: bool
    note: str


class SafeStop:
    """The safe stop of one test: limits, step and a buffer preallocated before the clock.

    ``plan(a, v, x)`` fills the buffer with the stop from the table's reference state and
    says whether it stays inside the limits (it does from any state the limit check accepted).
    """

    def __init__(self, limits: TableLimits, dt: float) -> None:
        self.limits = limits
        self.dt = float(dt)
        self.amax = _finite(limits.acceleration, _DEFAULTS[0])
        self.vmax = _finite(limits.velocity, _DEFAULTS[1])
        self.jerk = self.amax / limits.stop_time
        self.filter = limits.reference_filter
        xmax = 2.0 * _finite(limits.displacement, 1.0)  # room for a stop beyond the stroke
        t0 = limits.stop_time
        v1 = self.vmax + 0.5 * self.amax * t0
        t1 = max(0.5 * math.pi * v1 / self.amax, math.pi * math.sqrt(v1 / (2 * self.jerk)))
        r = RETURN_FRACTION
        t2 = max(RETURN_MIN_TIME, 2 * xmax / (r * self.vmax),
                 math.sqrt(2 * math.pi * xmax / (r * self.amax)),
                 (4 * math.pi**2 * xmax / (r * self.jerk)) ** (1 / 3))
        rows = math.ceil((t0 + t1 + t2) / self.dt) + 8
        self.buffer = np.empty((rows, 5))
        self.buffer.fill(0.0)  # pages touched now, not during the stop
        plan_stop(0.5, 0.1, 0.0, 1.0, 1.0, 10.0, 0.01, np.zeros((8, 5)))  # compile now
        _to_commands(np.zeros((1, 5)), 1, 0.0, 0.0)

    def plan(self, a: float, v: float, x: float) -> StopPlan:
        """The stop from the reference state ``(a, v, x)`` into :attr:`buffer` (column
        ``CMD``: the commands to send; the acceleration limit bounds the reference's)."""
        a = a if math.isfinite(a) else 0.0
        v = v if math.isfinite(v) else 0.0
        x = x if math.isfinite(x) else 0.0
        rows, braked = plan_stop(a, v, x, self.amax, self.vmax, self.jerk, self.dt,
                                 self.buffer)
        plan = self.buffer[:rows]
        lim = self.limits
        peak_v = float(np.abs(plan[:, VEL]).max()) if rows else abs(v)
        peak_x = float(np.abs(plan[:, DISP]).max()) if rows else abs(x)
        peak_a = float(np.abs(plan[:, CMD]).max()) if rows else abs(a)
        inside = (peak_v <= lim.velocity * (1 + 1e-9) and peak_x <= lim.displacement
                  * (1 + 1e-9) and peak_a <= lim.acceleration * (1 + 1e-9))
        rest = f"at rest after {braked * self.dt:.3g} s"
        if rows > braked:
            rest += f", back at the centre after {rows * self.dt:.3g} s"
        note = f"safe stop from a = {a:.4g} m/s², v = {v:.4g} m/s, x = {x:.4g} m: {rest}"
        if not inside:
            note += (f"; IMPOSSIBLE within the limits from this state — best bounded stop "
                     f"reaches |a| {peak_a:.4g} m/s², |v| {peak_v:.4g} m/s, |x| {peak_x:.4g} m "
                     f"(limits {lim.acceleration:.4g}, {lim.velocity:.4g}, "
                     f"{lim.displacement:.4g})")
        if rows == self.buffer.shape[0]:
            note += "; the return to the centre was cut short (plan longer than its buffer)"
        _to_commands(self.buffer, rows, *self.filter)
        if rows and rows < self.buffer.shape[0] and self.buffer[rows - 1, PHASE] == 2.0:
            self.buffer[rows - 1, CMD] = 0.0  # at rest at the centre: v, x zero to rounding
        return StopPlan(rows, inside, note)


class StoppableTable(Protocol):
    """What the safe stop needs of a lab (:class:`rtdst.lab.base.Lab` is one): its reference
    state ``(a, v, x)``, a command sent without the limit check, and the measurement after it."""

    @property
    def reference(self) -> tuple[float, float, float]: ...

    def safe_command(self, step: int, acceleration: float) -> None: ...

    def measure(self) -> Any: ...


class LabStop:
    """The safe stop of a test through ``lab`` (the executive's ramp, design §9.4): planned
    from the lab's reference state when the test stops, sent by ``lab.safe_command``, with the
    achieved table acceleration of each command recorded in :attr:`planner` ``.buffer``."""

    def __init__(self, lab: StoppableTable, limits: TableLimits, dt: float) -> None:
        self.lab = lab
        self.planner = SafeStop(limits, dt)
        self.plan: StopPlan | None = None
        self.sent = 0
        self._first = -1

    def prepare(self, rate_hz: float) -> None:
        """Nothing to allocate: the buffer exists since construction."""

    def commands(self) -> tuple[np.ndarray, str]:
        a, v, x = self.lab.reference
        self.plan = self.planner.plan(a, v, x)
        self.sent = 0
        return self.planner.buffer[:self.plan.rows, CMD], self.plan.note

    def send(self, step: int, a: float) -> None:
        self.lab.safe_command(step, a)
        self.planner.buffer[self.sent, ACHIEVED] = self.lab.measure().table_acceleration
        self.sent += 1

    @property
    def record(self) -> np.ndarray:
        """The rows sent: command, reference velocity and displacement, phase, achieved."""
        return self.planner.buffer[:self.sent]


def ramp_values(start: float, n: int, shape: str = "cosine") -> np.ndarray:
    """``n`` commands from just below ``start`` to exactly 0, monotone in magnitude."""
    if n < 1:
        return np.zeros(0)
    s = np.arange(1, n + 1) / n
    if shape == "linear":
        w = 1.0 - s
    elif shape == "cosine":
        w = 0.5 * (1.0 + np.cos(np.pi * s))
    else:
        raise ValueError(f"ramp shape must be 'linear' or 'cosine', not {shape!r}")
    out = start * w
    out[-1] = 0.0
    return out
