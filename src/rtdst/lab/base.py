"""The laboratory interface of a real-time test (design §2.7, §5).

Modelled on OpenFresco's split of *setup* (what is connected: step, channels, limits) and
*control* (sending commands, reading back): a :class:`Lab` is opened with a :class:`LabSetup`,
then each loop step sends one table command and reads one :class:`Measurement`::

    lab.open(LabSetup(dt=1/1024, n_floors=4, n_steps=n, limits=TableLimits(displacement=0.1)))
    for k in range(n):
        lab.command(k, a_cmd)        # horizontal table acceleration for t_k (m/s²)
        meas = lab.measure()         # the response at t_k
    lab.close()

Timing convention: ``measure()`` after ``command(k, ·)`` returns the physical substructure's
state at ``t_k`` — the response to every command up to and including step ``k`` as the table
delivered it (any delay or actuator lag is the lab's, and is what the test compensates).

Limits (:class:`TableLimits`) apply to the table's reference motion, the command passed
through the table's high-pass ``high_pass`` (the band the table applies, design §12.3) and
integrated twice (trapezoidal, the displacement reference a table controller follows; with
``high_pass = 0`` the plain double integral of the command), checked on every command
*before* it reaches the table — and to the safe stop from the state the command leads to
(:mod:`rtdst.lab.stopping`, design §9.4): a command is refused while the table can still be
stopped inside its stroke and velocity limit. A violation raises :class:`LimitExceeded`
naming the limit. :meth:`Lab.safe_command` sends the planned stop once the test has stopped
(no checks; the reference keeps integrating). Step numbers must be consecutive.

The :class:`Measurement` a lab returns is the lab's own buffer, refreshed in place by each
step (no allocation per step): copy what you keep.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
from numba import njit

from rtdst import status
from rtdst.lab.limits import TableLimits
from rtdst.lab.stopping import stop_envelope
from rtdst.solvers.newmark import average_acceleration_kinematics


class LabError(RuntimeError):
    """The laboratory cannot go on (lost connection, bad data, failed emulation, …)."""


class LabTimeout(LabError):
    """The laboratory did not answer within its time limit."""

    def __init__(self, what: str, timeout_s: float, step: int | None = None) -> None:
        where = "" if step is None else f" at step {step}"
        super().__init__(f"lab timeout{where}: no {what} within {timeout_s * 1e3:.3g} ms")
        self.what = what
        self.timeout_s = timeout_s
        self.step = step


class LimitExceeded(LabError):
    """A table limit would be exceeded; nothing beyond it was sent to the table."""

    UNITS: ClassVar[dict[str, str]] = {"acceleration": "m/s²", "velocity": "m/s",
                                       "displacement": "m"}

    def __init__(self, limit: str, value: float, bound: float, step: int,
                 stopping: bool = False) -> None:
        unit = self.UNITS.get(limit, "")
        what = (f"table {limit} limit: at step {step} the table could no longer stop inside it "
                f"(the safe stop would reach |{value:.6g}| {unit} > {bound:.6g} {unit})"
                if stopping else f"table {limit} limit exceeded at step {step}: "
                f"|{value:.6g}| {unit} > {bound:.6g} {unit}")
        super().__init__(what)
        self.stopping = stopping
        self.limit = limit
        self.value = value
        self.bound = bound
        self.step = step


class InvalidMeasurement(LabError):
    """A measured value is NaN or infinite."""

    def __init__(self, channel: str, value: float, step: int) -> None:
        super().__init__(f"non-finite measurement at step {step}: {channel} = {value}")
        self.channel = channel
        self.value = value
        self.step = step


@dataclass(frozen=True)
class LabSetup:
    """What the loop connects: step ``dt`` (s), ``n_floors`` of the physical building,
    ``n_steps`` planned (``None`` = open-ended), table ``limits``, building ``name``."""

    dt: float
    n_floors: int
    n_steps: int | None = None
    limits: TableLimits = field(default_factory=TableLimits)
    building: str = "S1"

    def __post_init__(self) -> None:
        if not self.dt > 0.0:
            raise ValueError(f"dt must be positive, got {self.dt}")
        if self.n_floors < 1:
            raise ValueError(f"n_floors must be ≥ 1, got {self.n_floors}")


class Measurement:
    """One step's readings, views into a flat buffer ``[a_floor (n), a_table, x_table,
    v_table, u_floor (n)]``.

    - ``floor_acceleration`` — absolute floor accelerations (m/s²), bottom-up, ``(n,)``
    - ``table_acceleration`` — achieved table acceleration (m/s²)
    - ``table_displacement`` / ``table_velocity`` — table motion (m, m/s)
    - ``floor_displacement`` — floor displacements relative to the table (m) or ``None``
    """

    __slots__ = ("_floor_disp", "buffer", "floor_acceleration", "floor_displacement_view", "n",
                 "step")

    def __init__(self, n_floors: int, has_floor_displacement: bool = True) -> None:
        self.n = n_floors
        self.buffer = np.zeros(2 * n_floors + 3)
        self.floor_acceleration = self.buffer[:n_floors]
        self.floor_displacement_view = self.buffer[n_floors + 3:]
        self._floor_disp = has_floor_displacement
        self.step = -1

    @property
    def table_acceleration(self) -> float:
        return float(self.buffer[self.n])

    @property
    def table_displacement(self) -> float:
        return float(self.buffer[self.n + 1])

    @property
    def table_velocity(self) -> float:
        return float(self.buffer[self.n + 2])

    @property
    def floor_displacement(self) -> np.ndarray | None:
        return self.floor_displacement_view if self._floor_disp else None

    def copy(self) -> Measurement:
        out = Measurement(self.n, self._floor_disp)
        out.buffer[:] = self.buffer
        out.step = self.step
        return out

    def __repr__(self) -> str:
        return (f"Measurement(step={self.step}, floor_acceleration={self.floor_acceleration}, "
                f"table_acceleration={self.table_acceleration:.6g})")


@njit(cache=True, nogil=True)
def first_nonfinite(buf: np.ndarray) -> int:
    """Index of the first NaN/inf in ``buf`` or −1."""
    for i in range(buf.size):
        if not math.isfinite(buf[i]):
            return i
    return -1


def validate_measurement(m: Measurement, step: int | None = None) -> None:
    """Raise :class:`InvalidMeasurement` naming the channel and step if a value is NaN/inf."""
    i = first_nonfinite(m.buffer)
    if i < 0:
        return
    n = m.n
    if i < n:
        channel = f"floor_acceleration[{i}]"
    elif i == n:
        channel = "table_acceleration"
    elif i == n + 1:
        channel = "table_displacement"
    elif i == n + 2:
        channel = "table_velocity"
    else:
        if not m._floor_disp:
            return
        channel = f"floor_displacement[{i - n - 3}]"
    raise InvalidMeasurement(channel, float(m.buffer[i]), m.step if step is None else step)


# --------------------------------------------------------------------------- limit check
@njit(cache=True, nogil=True)
def reference_step(limits: np.ndarray, a0: float, v0: float, x0: float, cmd: float,
                   dt: float) -> tuple[float, float, float]:
    """``(a, v, x)`` of the reference after command ``cmd``: ``x'' = cmd − p x' − q x``
    (``p, q = limits[4:6]``, the table's high-pass; absent: ``x'' = cmd``), trapezoid."""
    p = limits[4] if limits.size > 5 else 0.0
    q = limits[5] if limits.size > 5 else 0.0
    a1 = (cmd - p * (v0 + 0.5 * dt * a0) - q * (x0 + dt * v0 + 0.25 * dt * dt * a0)) / (
        1.0 + 0.5 * dt * p + 0.25 * dt * dt * q)
    x1, v1 = average_acceleration_kinematics(x0, v0, a0, a1, dt)
    return a1, v1, x1


@njit(cache=True, nogil=True)
def advance_reference(limits: np.ndarray, ref: np.ndarray, cmd: float, dt: float) -> None:
    """Advance the reference motion ``ref = [a, v, x]`` by one command (:func:`reference_step`)."""
    ref[0], ref[1], ref[2] = reference_step(limits, ref[0], ref[1], ref[2], cmd, dt)


@njit(cache=True, nogil=True)
def limit_check(limits: np.ndarray, ref: np.ndarray, cmd: float, dt: float, first: bool) -> int:
    """Check ``cmd`` and advance the reference motion ``ref = [a, v, x]`` (the command
    through the table's high-pass, integrated by trapezoid: :func:`reference_step`).

    The acceleration limit bounds both the command and the table's acceleration.
    Returns ``status.OK`` (accepted, ``ref`` advanced) or ``status.ACCELERATION_LIMIT`` /
    ``VELOCITY_LIMIT`` / ``DISPLACEMENT_LIMIT``, or ``STOPPING_VELOCITY_LIMIT`` /
    ``STOPPING_DISPLACEMENT_LIMIT`` when the safe stop from the new state would leave the
    velocity / displacement limit (``limits[3]``, the jerk bound, given; design §9.4) —
    ``ref`` unchanged, its slots 3–4 hold the offending value and bound. ``first``: the
    first command of a test (from rest).
    """
    if first:
        a1, v1, x1 = cmd, 0.0, 0.0
    else:
        a1, v1, x1 = reference_step(limits, ref[0], ref[1], ref[2], cmd, dt)
    if not math.isfinite(cmd) or max(abs(cmd), abs(a1)) > limits[0]:
        ref[3] = cmd if abs(cmd) >= abs(a1) or not math.isfinite(cmd) else a1
        ref[4] = limits[0]
        return status.ACCELERATION_LIMIT
    if abs(v1) > limits[1]:
        ref[3] = v1
        ref[4] = limits[1]
        return status.VELOCITY_LIMIT
    if abs(x1) > limits[2]:
        ref[3] = x1
        ref[4] = limits[2]
        return status.DISPLACEMENT_LIMIT
    if limits.size > 3 and (limits[1] < math.inf or limits[2] < math.inf):
        vpeak, xfar = stop_envelope(a1, v1, x1, limits[0], limits[3], dt)
        if vpeak > limits[1]:
            ref[3] = vpeak
            ref[4] = limits[1]
            return status.STOPPING_VELOCITY_LIMIT
        if xfar > limits[2]:
            ref[3] = xfar
            ref[4] = limits[2]
            return status.STOPPING_DISPLACEMENT_LIMIT
    ref[0] = a1
    ref[1] = v1
    ref[2] = x1
    return status.OK


class Lab(ABC):
    """A laboratory as the real-time loop sees it (OpenFresco-like setup/control split).

    Subclasses implement :meth:`_open`, :meth:`_command`, :meth:`measure`, :meth:`_close`.
    This base class holds the setup, enforces consecutive steps, and checks the limits.
    """

    name = "lab"

    @property
    def applies_rocking(self) -> bool:
        """Whether the lab applies the platform rocking itself (an emulation can; a real,
        horizontal-only table cannot, and the loop then uses a rocking equivalence, design
        §2.7)."""
        return False

    @property
    def in_process(self) -> bool:
        """Whether the loop may command and measure this lab inside its own compiled step
        (an emulation in this process, design §10.7); else through :meth:`command` and
        :meth:`measure`."""
        return False

    def set_rocking(self, acceleration: float) -> None:
        """Rocking acceleration φ̈ for the next command (only where :attr:`applies_rocking`)."""
        raise LabError(f"{self.name}: this lab cannot apply rocking (horizontal table only)")

    def __init__(self) -> None:
        self.setup: LabSetup | None = None
        self._step = -1
        self._ref = np.zeros(5)
        self._limits = TableLimits().as_array()

    # ------------------------------------------------------------------ interface
    def open(self, setup: LabSetup) -> None:
        """Connect and prepare for a test described by ``setup``; state at rest."""
        self.setup = setup
        self._limits = setup.limits.as_array()
        self._ref[:] = 0.0
        self._step = -1
        self._open(setup)

    def command(self, step: int, table_acceleration: float) -> None:
        """Send the table acceleration for ``t_step`` (m/s²) after checking the limits."""
        setup = self._require_open()
        if step != self._step + 1:
            raise LabError(f"{self.name}: command for step {step} but the next step is "
                           f"{self._step + 1} (steps must be consecutive)")
        if not math.isfinite(table_acceleration):
            raise LabError(f"{self.name}: non-finite table command {table_acceleration} at "
                           f"step {step}")
        code = limit_check(self._limits, self._ref, table_acceleration, setup.dt, step == 0)
        if code:
            raise LimitExceeded(status.LIMIT_QUANTITY[code], float(self._ref[3]),
                                float(self._ref[4]), step, stopping=code in status.STOPPING)
        self._command(step, table_acceleration)
        self._step = step

    def safe_command(self, step: int, table_acceleration: float) -> None:
        """Send a command without limit checks (the safe stop after a test stopped, design
        §9.4); any later step. The reference motion keeps integrating."""
        setup = self._require_open()
        if step <= self._step:
            step = self._step + 1
        self._command(step, table_acceleration)
        if self._step >= 0:
            advance_reference(self._limits, self._ref, table_acceleration, setup.dt)
        self._step = step

    @abstractmethod
    def measure(self) -> Measurement:
        """The measurement of the last commanded step (the lab's buffer: copy to keep)."""

    def advanced_to(self, step: int) -> None:
        """Steps up to ``step`` were commanded by a compiled loop through this lab's own
        kernel, with :meth:`command`'s limit check in it (the lab server's controller, design
        §11.9): the bookkeeping of :meth:`command`."""
        self._require_open()
        self._step = step

    def close(self) -> None:
        """Release the laboratory (idempotent)."""
        if self.setup is not None:
            self._close()
        self.setup = None

    # ------------------------------------------------------------------ for subclasses
    @abstractmethod
    def _open(self, setup: LabSetup) -> None: ...

    @abstractmethod
    def _command(self, step: int, table_acceleration: float) -> None: ...

    def _close(self) -> None:
        return None

    def warmup(self) -> None:
        """Compile the lab's kernels before the clock starts (override when there are any)."""
        first_nonfinite(np.zeros(3))
        limit_check(np.full(4, np.inf), np.zeros(5), 0.0, 1e-3, False)
        limit_check(np.ones(4), np.zeros(5), 0.0, 1e-3, False)
        advance_reference(np.zeros(6), np.zeros(5), 0.0, 1e-3)

    # ------------------------------------------------------------------ helpers
    @property
    def last_step(self) -> int:
        return self._step

    @property
    def reference(self) -> tuple[float, float, float]:
        """The reference motion ``(a, v, x)`` after the last command: the command through
        the table's high-pass and its integrated velocity and displacement."""
        return float(self._ref[0]), float(self._ref[1]), float(self._ref[2])

    def _require_open(self) -> LabSetup:
        if self.setup is None:
            raise LabError(f"{self.name}: not open (call open(setup) first)")
        return self.setup

    def __enter__(self) -> Lab:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
