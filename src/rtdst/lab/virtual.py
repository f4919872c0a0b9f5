"""Virtual laboratory: the physical building emulated on an emulated shaking table (design §2.7,
paper §3.4).

Signal chain of one step (every effect switchable in :class:`TableModel`)::

    command c_k ─► pure delay d ─► servo H_s(s) ─► band 0.1–50 Hz ─► a_s (reference)
                   (ring buffer,   (2nd order,      (2nd-order
                    linear interp.) 20 Hz, ζ 0.7)    Butterworth HP, LP)
                                                         │ control–structure interaction
       table + specimen:  a_t = a_s − ë,  M q̈ + C q̇ + f(q) = −M 1 a_t
                                                         │
       accelerometers aᵢ = a_t + q̈ᵢ and a_t ─► + noise (Gaussian, seeded) ─► quantiser (LSB)

- **Actuator dynamics**: ``H_s = ω²/(s² + 2ζωs + ω²)`` (ω = 2π·20 Hz, ζ = 0.7: −3 dB near 20 Hz,
  equivalent low-frequency delay ``2ζ/ω ≈ 11 ms``); the band limit is a 2nd-order Butterworth
  high-pass at 0.1 Hz and low-pass at 50 Hz (paper §3.4: "frequency range 0.1–50 Hz"). The
  cascade is one small state-space model discretised exactly (first-order hold, like the
  delayed command it receives). ``a_s`` is what the bare table would do.
- **Pure delay** (default 10 ms): a ring buffer, linear interpolation for fractional delays.
- **Control–structure interaction** — force-loop model. The table (mass ``m_t``: the paper's
  60 kN platform, ``60e3/g`` kg) is driven by the actuator force
  ``F = (m_t + M_s) a_s + m_t (2ζ_c ω_c ė + ω_c² e)``: a feed-forward tuned for the *rigid*
  payload (table + specimen mass ``M_s``) plus the table's tracking loop (displacement and
  velocity feedback, bandwidth ``ω_c``, default 20 Hz like the servo model it stands for,
  ζ_c 0.7) on the tracking error
  ``e = x_s − x_t`` (``x_s`` the reference displacement of ``a_s``). The specimen pushes back
  with its base shear ``V_b = Σ mᵢ (a_t + q̈ᵢ)``; ``m_t a_t = F − V_b`` gives

      (m_t + M_s) ë + m_t (2ζ_c ω_c ė + ω_c² e) − Σ mᵢ q̈ᵢ = 0,      a_t = a_s − ë,

  which joins the specimen's equations as one more (linear) degree of freedom; the coupled
  mass matrix ``[[m_t + M_s, −mᵀ], [−m, M]]`` is positive definite. A rigid specimen is
  followed exactly; the flexible specimen's inertia pulls the table near its resonance (the
  classic notch at the specimen's fixed-base frequency, and an amplification at the coupled
  table–specimen mode above it, damped by the tracking loop; ``ω_c = 0`` is a pure force
  drive, where that mode is damped by the specimen alone). For the paper's S1 (6.6 t on the
  6.1 t platen) the default loop lowers the top-floor RMS response to broadband input by
  about 12 %; at 5 Hz it would halve it, and a pure force drive amplifies the table 3×.
- **Specimen**: shear building, Newmark average acceleration + Newton–Raphson on bilinear
  storeys (:mod:`rtdst.substructures.hysteresis`), Rayleigh damping on relative velocities;
  at rest at ``t_0`` (initial acceleration from equilibrium) — the monolithic solver's scheme,
  so that :meth:`VirtualLab.ideal` reproduces it to integration accuracy.
- **Sensors**: absolute floor accelerations and the table acceleration get Gaussian noise of
  RMS ``noise_rms`` (splitmix64 + Box–Muller, seeded: reproducible) then quantisation to
  ``lsb``; table displacement/velocity and floor displacements (rel. to the table) are exact.

With every effect off (:meth:`TableModel.ideal`) the achieved table acceleration equals the
command exactly. One step is one numba kernel over arrays allocated at :meth:`open`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np
from numba import njit, typeof, uint64
from numba.core import types
from numba.experimental import structref

from rtdst import status
from rtdst.lab.base import Lab, LabError, LabSetup, Measurement, first_nonfinite, limit_check
from rtdst.solvers import newmark
from rtdst.solvers.discrete import discretize
from rtdst.solvers.kernels import add_storey_tangent, add_update, storey_forces
from rtdst.spd import cholesky, solve_factored
from rtdst.units import G

TABLE_MASS_PAPER = 60e3 / G  # kg, paper §3.4 "platform weight 60 kN"


@dataclass(frozen=True)
class Specimen:
    """The physical building as the lab emulates it (bottom-up arrays, SI units).

    ``masses`` floor masses, ``k1`` initial storey stiffness, ``fy`` storey yield force
    (``inf`` = elastic), ``alpha`` hardening ratio ``K2/K1``, ``damping`` the ``n × n`` damping
    matrix on velocities relative to the table, ``heights`` floor heights above the base.
    """

    masses: np.ndarray
    k1: np.ndarray
    fy: np.ndarray
    alpha: float
    damping: np.ndarray
    heights: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = np.asarray(self.masses).size
        for name in ("masses", "k1", "fy"):
            arr = np.asarray(getattr(self, name), float).ravel()
            if arr.size != n:
                raise ValueError(f"specimen {name} has {arr.size} entries, expected {n}")
            object.__setattr__(self, name, arr)
        if np.any(self.masses <= 0) or np.any(self.k1 <= 0) or np.any(self.fy <= 0):
            raise ValueError("specimen masses, stiffness and yield forces must be positive")
        if not 0.0 <= self.alpha <= 1.0:
            raise ValueError(f"hardening ratio alpha must be in [0, 1], got {self.alpha}")
        c = np.asarray(self.damping, float)
        if c.shape != (n, n):
            raise ValueError(f"specimen damping must be {n}×{n}, got {c.shape}")
        object.__setattr__(self, "damping", c)
        object.__setattr__(self, "alpha", float(self.alpha))

    @property
    def n(self) -> int:
        return self.masses.size

    @property
    def total_mass(self) -> float:
        return float(self.masses.sum())

    @classmethod
    def from_building(cls, b) -> Specimen:
        """From a :class:`rtdst.substructures.building.ShearBuilding` (same parameters)."""
        return cls(np.array(b.masses, float), np.array(b.k1, float), np.array(b.fy, float),
                   float(b.alpha), np.array(b.damping_matrix, float),
                   np.array(b.heights, float))

    @classmethod
    def shear(cls, masses, stiffness, yield_force=None, alpha: float = 0.01,
              damping_ratio: float = 0.02, heights=None) -> Specimen:
        """Explicit parameters; Rayleigh damping ``damping_ratio`` at fixed-base modes 1, 2."""
        from rtdst.substructures.building import rayleigh_damping, shear_stiffness_matrix

        m = np.asarray(masses, float)
        k = np.asarray(stiffness, float)
        fy = np.full(m.size, np.inf) if yield_force is None else np.asarray(yield_force, float)
        c = rayleigh_damping(np.diag(m), shear_stiffness_matrix(k), damping_ratio)
        return cls(m, k, fy, alpha, c, None if heights is None else np.asarray(heights, float))


@dataclass(frozen=True)
class TableModel:
    """The emulated shaking table; each effect off with its switch / zero value.

    ``delay`` pure delay (s, 0 = off); ``servo`` 2nd-order actuator model of natural frequency
    ``servo_frequency`` (Hz) and damping ``servo_damping``; ``band`` (high-pass, low-pass)
    corner frequencies (Hz) or ``None``; ``csi`` control–structure interaction with a table of
    mass ``table_mass`` (kg) under a tracking loop of ``csi_loop_frequency`` (Hz, 0 = pure
    force drive) and ``csi_loop_damping``; accelerometer ``noise_rms`` (m/s²) and ``lsb``
    (m/s², 0 = no quantisation), ``seed`` of the noise.
    """

    delay: float = 0.010
    servo: bool = True
    servo_frequency: float = 20.0
    servo_damping: float = 0.7
    band: tuple[float, float] | None = (0.1, 50.0)
    csi: bool = True
    table_mass: float = TABLE_MASS_PAPER
    csi_loop_frequency: float = 20.0
    csi_loop_damping: float = 0.7
    noise_rms: float = 0.01
    lsb: float = 4.0 * G / 2**16  # 16-bit ADC over ±2 g
    seed: int = 0

    def __post_init__(self) -> None:
        if self.delay < 0:
            raise ValueError(f"delay must be ≥ 0, got {self.delay}")
        if self.servo and not (self.servo_frequency > 0 and self.servo_damping > 0):
            raise ValueError("servo frequency and damping must be positive")
        if self.band is not None and not (0 <= self.band[0] < self.band[1]):
            raise ValueError(f"band must be (low, high) with 0 ≤ low < high, got {self.band}")
        if not self.table_mass > 0:
            raise ValueError(f"table mass must be positive, got {self.table_mass}")
        if self.csi_loop_frequency < 0 or self.csi_loop_damping < 0:
            raise ValueError("csi loop frequency and damping must be ≥ 0")
        if self.noise_rms < 0 or self.lsb < 0:
            raise ValueError("noise_rms and lsb must be ≥ 0")

    @classmethod
    def ideal(cls) -> TableModel:
        """Every effect off: the table follows the command exactly, sensors are perfect."""
        return cls(delay=0.0, servo=False, band=None, csi=False, noise_rms=0.0, lsb=0.0)

    def with_(self, **changes) -> TableModel:
        return replace(self, **changes)


# --------------------------------------------------------------------------- filter chain
def _second_order(omega: float, zeta: float, kind: str):
    """2nd-order section in scaled states ``[y_L, ẏ_L/ω]`` (y_L the low-pass response)."""
    a = np.array([[0.0, omega], [-omega, -2.0 * zeta * omega]])
    b = np.array([[0.0], [omega]])
    if kind == "low":
        c = np.array([[1.0, 0.0]])
        d = np.array([[0.0]])
    else:  # high-pass s²/(s²+2ζωs+ω²) = 1 − (ω² + 2ζωs)/(…) = 1 − y_L − 2ζ ẏ_L/ω
        c = np.array([[-1.0, -2.0 * zeta]])
        d = np.array([[1.0]])
    return a, b, c, d


def _series(first, second):
    a1, b1, c1, d1 = first
    a2, b2, c2, d2 = second
    n1, n2 = a1.shape[0], a2.shape[0]
    a = np.zeros((n1 + n2, n1 + n2))
    a[:n1, :n1] = a1
    a[n1:, :n1] = b2 @ c1
    a[n1:, n1:] = a2
    b = np.vstack([b1, b2 @ d1])
    c = np.hstack([d2 @ c1, c2])
    return a, b, c, d2 @ d1


def table_filter(table: TableModel):
    """Continuous ``(A, B, C, D)`` from the delayed command to ``a_s`` (``None`` if no filter)."""
    sections = []
    if table.servo:
        sections.append(_second_order(2 * np.pi * table.servo_frequency, table.servo_damping,
                                      "low"))
    if table.band is not None:
        lo, hi = table.band
        if lo > 0:
            sections.append(_second_order(2 * np.pi * lo, 1 / math.sqrt(2), "high"))
        if math.isfinite(hi):
            sections.append(_second_order(2 * np.pi * hi, 1 / math.sqrt(2), "low"))
    if not sections:
        return None
    sys = sections[0]
    for s in sections[1:]:
        sys = _series(sys, s)
    return sys


# --------------------------------------------------------------------------- kernels
_GOLDEN = uint64(0x9E3779B97F4A7C15)
_MIX1 = uint64(0xBF58476D1CE4E5B9)
_MIX2 = uint64(0x94D049BB133111EB)


@njit(cache=True, nogil=True)
def _splitmix64(rng):
    s = rng[0] + _GOLDEN
    rng[0] = s
    z = s
    z = (z ^ (z >> uint64(30))) * _MIX1
    z = (z ^ (z >> uint64(27))) * _MIX2
    return z ^ (z >> uint64(31))


@njit(cache=True, nogil=True)
def gaussian(rng) -> float:
    """A standard normal deviate from the splitmix64 state ``rng`` (``uint64[1]``)."""
    u1 = (float(_splitmix64(rng) >> uint64(11)) + 1.0) * (1.0 / 9007199254740992.0)
    u2 = float(_splitmix64(rng) >> uint64(11)) * (1.0 / 9007199254740992.0)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


@njit(cache=True, nogil=True)
def _cholesky_solve(a, b, x) -> bool:
    """Solve ``a x = b`` for SPD ``a`` (overwritten by its Cholesky factor); False if not SPD."""
    if not cholesky(a, 1.0, a):
        return False
    solve_factored(a, b, x)
    return True


# par slots
_DT, _ND, _OFF, _NOISE, _LSB, _TOL, _MAXIT, _KTAB = range(8)
_NPAR = 8
# sc (scalar state) slots
_HEAD, _UPREV, _AT, _VT, _XT, _STARTED, _ITER, _AS, _ROCK = range(9)
_NSC = 9
DT_SLOT, ROCK_SLOT = _DT, _ROCK  # for a compiled caller (rtdst.lab.network.controller)
# sst rows (length n1 = n + off; DOF 0 is the table tracking error e when off = 1):
#   x, v, a, plastic, shear (plastic/shear use the last n entries)
# wvec rows: drift, shear, tangent, p_trial, force, resid, dq, x_new, a_new, v_new
_NW = 10


class VirtualLabArrays(NamedTuple):
    """Everything the virtual lab's kernel works on (allocated at :meth:`VirtualLab.open`).

    ``par`` parameters (slots ``_DT``…), ``coef`` the specimen's Newmark coefficients,
    ``dbuf`` the delay ring; the filter's discrete ``fphi``, ``fg`` (``[Γ0 Γ1]``), ``fc``
    (``C``, ``D`` and scratch) and state ``fx``; the specimen (+ table error DOF) ``load``,
    ``hload`` (rocking), ``mbig``, ``cbig``, storeys ``k1``, ``fy``, ``bstart``, ``balpha``;
    ``sst`` rows ``x, v, a, plastic, shear``; ``sc`` scalar state (slots ``_HEAD``…);
    Newton scratch ``wmat``, ``wvec``; the noise state ``rng``; the ``meas`` and ``truth``
    buffers.
    """

    par: np.ndarray
    coef: np.ndarray
    dbuf: np.ndarray
    fphi: np.ndarray
    fg: np.ndarray
    fc: np.ndarray
    load: np.ndarray
    hload: np.ndarray
    mbig: np.ndarray
    cbig: np.ndarray
    k1: np.ndarray
    fy: np.ndarray
    bstart: np.ndarray
    balpha: np.ndarray
    sst: np.ndarray
    fx: np.ndarray
    sc: np.ndarray
    wmat: np.ndarray
    wvec: np.ndarray
    rng: np.ndarray
    meas: np.ndarray
    truth: np.ndarray


# The stages take the arrays they use, not the bundle: an inlined call binds its arguments,
# and binding the bundle counts a reference to each of its 22 arrays (design §10.7).
@njit(cache=True, nogil=True, inline="always")
def _pure_delay(par, dbuf, sc, cmd: float) -> float:
    """The command after the pure delay (ring buffer, linear interpolation)."""
    nd = par[_ND]
    if nd <= 0.0:
        return cmd
    nb = dbuf.size
    head = (int(sc[_HEAD]) + 1) % nb
    sc[_HEAD] = head
    dbuf[head] = cmd
    i = math.floor(nd)
    f = nd - i
    return (1.0 - f) * dbuf[(head - i) % nb] + f * dbuf[(head - i - 1) % nb]


@njit(cache=True, nogil=True, inline="always")
def _actuator(fphi, fg, fc, fx, u_prev: float, u: float, first: bool) -> float:
    """``a_s``: the actuator and band filter (exact FOH) on the delayed command ``u`` (the
    last one ``u_prev``), at rest at ``t_0``."""
    nf = fx.size
    if nf == 0:
        return u
    if first:
        for i in range(nf):
            fx[i] = 0.0
    else:
        for i in range(nf):
            s = fg[i, 0] * u_prev + fg[i, 1] * u
            for j in range(nf):
                s += fphi[i, j] * fx[j]
            fc[nf + 1 + i] = s  # scratch slots after C and D
        for i in range(nf):
            fx[i] = fc[nf + 1 + i]
    a_s = fc[nf] * u
    for i in range(nf):
        a_s += fc[i] * fx[i]
    return a_s


@njit(cache=True, nogil=True, inline="always")
def _specimen_forces(xn, off, n, bstart, k1, fy, balpha, sst, wvec, ktab: float) -> None:
    """Storey forces at the trial ``xn`` (``wvec`` rows) and the table's spring on ``e``."""
    storey_forces(xn[off:], bstart, k1, fy, balpha, sst[3, off:],
                  wvec[0, :n], wvec[1, :n], wvec[2, :n], wvec[3, :n], wvec[4, off:])
    if off:
        wvec[4, 0] = ktab * xn[0]


@njit(cache=True, nogil=True, inline="always")
def _specimen_at_rest(lab, a_s: float, rock: float) -> int:
    """The first step: at rest, accelerations from equilibrium under ``a_s`` (once a test)."""
    sst, wmat, resid = lab.sst, lab.wmat, lab.wvec[5]
    load, hload, mbig = lab.load, lab.hload, lab.mbig
    for i in range(load.size):
        sst[0, i] = 0.0
        sst[1, i] = 0.0
        sst[3, i] = 0.0
        sst[4, i] = 0.0
        resid[i] = -load[i] * a_s - hload[i] * rock
        for j in range(load.size):
            wmat[i, j] = mbig[i, j]
    if not _cholesky_solve(wmat, resid, sst[2]):
        return status.NOT_POSITIVE_DEFINITE
    return status.OK


@njit(cache=True, nogil=True, inline="always")
def _specimen_step(par, coef, mbig, cbig, load, hload, bstart, k1, fy, balpha, sst, wmat,
                   wvec, sc, a_s: float) -> int:
    """Specimen (+ table tracking error) one Newmark–Newton step under ``a_s``:
    ``mbig ẍ + cbig ẋ + [k_t e, f(q)] = −load · a_s``; iterations in ``sc[_ITER]``."""
    n1 = load.size
    off = int(par[_OFF])
    n = n1 - off
    x, v, acc = sst[0], sst[1], sst[2]
    force, resid, dq, xn, an, vn = wvec[4], wvec[5], wvec[6], wvec[7], wvec[8], wvec[9]
    knewton, tangent = wmat[off:, off:], wvec[2, :n]
    c1 = coef[newmark.MA0]
    c2 = coef[newmark.A1]
    tol = par[_TOL]
    maxit = int(par[_MAXIT])
    ktab = par[_KTAB]
    rock = sc[_ROCK]
    for i in range(n1):
        xn[i] = newmark.predictor(x[i], v[i], acc[i], coef)
    iters = 0
    converged = False
    while True:
        _specimen_forces(xn, off, n, bstart, k1, fy, balpha, sst, wvec, ktab)
        for i in range(n1):
            vn[i], an[i] = newmark.corrector(xn[i], x[i], v[i], acc[i], coef)
        rmax = 0.0
        ref = 0.0
        for i in range(n1):
            inert = 0.0
            damp = 0.0
            for j in range(n1):
                inert += mbig[i, j] * an[j]
                damp += cbig[i, j] * vn[j]
            ld = load[i] * a_s + hload[i] * rock
            r = inert + damp + force[i] + ld
            resid[i] = -r
            rmax = max(rmax, abs(r))
            ref = max(ref, abs(inert), abs(damp), abs(force[i]), abs(ld))
        if rmax <= tol * ref:
            converged = True
            break
        if iters >= maxit:
            break
        # Newton matrix c1 M + c2 C + K_t (tridiagonal shear stiffness, + k_t on e)
        for i in range(n1):
            for j in range(n1):
                wmat[i, j] = c1 * mbig[i, j] + c2 * cbig[i, j]
        if off:
            wmat[0, 0] += ktab
        add_storey_tangent(knewton, tangent, bstart)
        if not _cholesky_solve(wmat, resid, dq):
            return status.NOT_POSITIVE_DEFINITE
        small = add_update(xn, dq, 0)
        iters += 1
        if small:  # converged to rounding: the residual is noise now
            _specimen_forces(xn, off, n, bstart, k1, fy, balpha, sst, wvec, ktab)
            for i in range(n1):
                vn[i], an[i] = newmark.corrector(xn[i], x[i], v[i], acc[i], coef)
            converged = True
            break
    sc[_ITER] = iters
    if not converged:
        return status.NOT_CONVERGED
    for i in range(n1):
        x[i] = xn[i]
        v[i] = vn[i]
        acc[i] = an[i]
    for i in range(n):
        sst[3, off + i] = wvec[3, i]
        sst[4, off + i] = wvec[1, i]
    return status.OK


@njit(cache=True, nogil=True, inline="always")
def _table_motion(par, sst, sc, a_s: float, first: bool) -> float:
    """The table's acceleration (``a_s − ë`` with CSI) and its integrated motion."""
    a_t = a_s - sst[2, 0] if par[_OFF] else a_s
    if first:
        x_t, v_t = 0.0, 0.0
    else:
        x_t, v_t = newmark.average_acceleration_kinematics(sc[_XT], sc[_VT], sc[_AT], a_t,
                                                           par[_DT])
    sc[_AT] = a_t
    sc[_VT] = v_t
    sc[_XT] = x_t
    return a_t


@njit(cache=True, nogil=True, inline="always")
def _sensors(par, load, hload, sst, sc, rng, truth, meas, a_t: float) -> None:
    """True motions into ``truth``; accelerations with noise and quantisation into ``meas``."""
    off = int(par[_OFF])
    n = load.size - off
    rock = sc[_ROCK]
    for i in range(n):
        truth[i] = a_t + sst[2, off + i] + hload[off + i] / load[off + i] * rock
        truth[n + 3 + i] = sst[0, off + i]
    truth[n] = a_t
    truth[n + 1] = sc[_XT]
    truth[n + 2] = sc[_VT]
    noise = par[_NOISE]
    lsb = par[_LSB]
    for i in range(2 * n + 3):
        meas[i] = truth[i]
    for i in range(n + 1):
        val = truth[i]
        if noise > 0.0:
            val += noise * gaussian(rng)
        if lsb > 0.0:
            val = lsb * math.floor(val / lsb + 0.5)
        meas[i] = val


@njit(cache=True, nogil=True)
def virtual_lab_step(lab: VirtualLabArrays, cmd: float) -> int:
    """One step of the virtual lab for command ``cmd``; fills ``lab.truth`` and ``lab.meas``.

    The signal chain of the module docstring: pure delay → actuator and band filter →
    specimen (DOFs ``x = [e, q]`` with CSI, ``e`` the table's tracking error, ``a_t = a_s −
    ë``; ``x = q`` without) → table motion → sensors. Returns a :mod:`rtdst.status` code
    (``OK``, ``NOT_CONVERGED``, ``NOT_POSITIVE_DEFINITE``); the Newton iterations are left in
    ``sc[_ITER]``. Buffers: ``[a_floor (n), a_table, x_table, v_table, u_floor (n)]``.
    """
    par, sc, sst = lab.par, lab.sc, lab.sst
    first = sc[_STARTED] == 0.0
    u = _pure_delay(par, lab.dbuf, sc, cmd)
    a_s = _actuator(lab.fphi, lab.fg, lab.fc, lab.fx, sc[_UPREV], u, first)
    sc[_UPREV] = u
    sc[_AS] = a_s
    if first:
        sc[_ITER] = 0
        code = _specimen_at_rest(lab, a_s, sc[_ROCK])
    else:
        code = _specimen_step(par, lab.coef, lab.mbig, lab.cbig, lab.load, lab.hload,
                              lab.bstart, lab.k1, lab.fy, lab.balpha, sst, lab.wmat, lab.wvec,
                              sc, a_s)
    if code != status.OK:
        return code
    a_t = _table_motion(par, sst, sc, a_s, first)
    sc[_STARTED] = 1.0
    _sensors(par, lab.load, lab.hload, sst, sc, lab.rng, lab.truth, lab.meas, a_t)
    return status.OK


@structref.register
class VirtualLabFrameType(types.StructRef):
    """numba type of a :class:`VirtualLabFrame`."""


class VirtualLabFrame(structref.StructRefProxy):
    """The :class:`VirtualLabArrays` in one object: a call from Python unboxes this one
    reference instead of each of its arrays (design §10.7)."""


structref.define_proxy(VirtualLabFrame, VirtualLabFrameType, ["lab"])


@njit(cache=True)
def new_virtual_lab_frame(lab: VirtualLabArrays) -> VirtualLabFrame:
    """A :class:`VirtualLabFrame` by a compiled constructor numba caches on disk (the one
    behind ``VirtualLabFrame(...)`` compiles in every process, design §10.7)."""
    return VirtualLabFrame(lab)


@njit(cache=True, nogil=True)
def _virtual_lab_step_frame(frame, cmd: float) -> int:
    """:func:`virtual_lab_step` on a :class:`VirtualLabFrame` (the call from Python)."""
    return virtual_lab_step(frame.lab, cmd)


class VirtualLab(Lab):
    """A :class:`~rtdst.lab.base.Lab` whose physical substructure is an emulation.

    ``specimen`` the building on the table; ``table`` the table model (default: every effect
    on with the defaults of :class:`TableModel`); Newton ``tolerance`` (relative residual) and
    ``max_iterations`` of the specimen integration.
    """

    name = "virtual"

    def __init__(self, specimen: Specimen, table: TableModel | None = None, *,
                 tolerance: float = 1e-10, max_iterations: int = 25,
                 exact_rocking: bool = False) -> None:
        super().__init__()
        if exact_rocking and specimen.heights is None:
            raise LabError("virtual lab: exact rocking needs the specimen's floor heights")
        self.specimen = specimen
        self.exact_rocking = bool(exact_rocking)
        self.table = TableModel() if table is None else table
        self.tolerance = float(tolerance)
        self.max_iterations = int(max_iterations)
        self._buf: VirtualLabArrays | None = None
        self._shear = np.zeros(0)
        self._meas = Measurement(specimen.n)
        self.truth = Measurement(specimen.n)
        self.iterations = 0

    @classmethod
    def ideal(cls, specimen: Specimen, **kw) -> VirtualLab:
        """No delay, no actuator dynamics, no CSI, perfect sensors (design §2.7 check)."""
        return cls(specimen, TableModel.ideal(), **kw)

    @property
    def applies_rocking(self) -> bool:
        """An exact-rocking emulation loads floor i with ``m_i (h_i − κ) φ̈`` on top of the
        table's uniform motion, so each floor feels ``ü_c + h_i φ̈`` exactly; its measured
        floor accelerations are then the true absolute ones (no κ correction needed)."""
        return self.exact_rocking

    def set_rocking(self, acceleration: float) -> None:
        """Platform rocking acceleration φ̈ (rad/s²) for the next command."""
        if not self.exact_rocking:
            super().set_rocking(acceleration)
        self._require_open()
        self._buf.sc[_ROCK] = acceleration

    # ------------------------------------------------------------------ Lab
    def _open(self, setup: LabSetup) -> None:
        sp = self.specimen
        if setup.n_floors != sp.n:
            raise LabError(f"virtual lab: setup has {setup.n_floors} floors, the specimen "
                           f"{sp.n}")
        self._buf = self._allocate(setup.dt)
        self._frame = new_virtual_lab_frame(self._buf)
        # the compiled entry for the frame's type: no per-call type dispatch (design §10.7)
        self._entry = _virtual_lab_step_frame.compile((typeof(self._frame), types.float64))
        self._shear = self._buf.sst[4, int(self._buf.par[_OFF]):]
        self._meas.step = -1
        self.truth.step = -1

    def _allocate(self, dt: float) -> VirtualLabArrays:
        sp, tb = self.specimen, self.table
        n = sp.n
        nd = tb.delay / dt
        filt = table_filter(tb)
        if filt is None:
            fphi = np.zeros((0, 0))
            fg = np.zeros((0, 2))
            fc = np.array([1.0])
        else:
            a, b, c, d = filt
            phi, g0, g1 = discretize(a, b, dt, "foh")
            nf = a.shape[0]
            fphi = np.ascontiguousarray(phi)
            fg = np.ascontiguousarray(np.hstack([g0, g1]))
            fc = np.zeros(2 * nf + 1)
            fc[:nf] = c[0]
            fc[nf] = d[0, 0]
        m = sp.masses
        if tb.csi:
            # DOFs [e, q]: table tracking error e (a_t = a_s − ë) and the storeys
            off = 1
            mt = tb.table_mass
            wc = 2 * np.pi * tb.csi_loop_frequency
            mbig = np.zeros((n + 1, n + 1))
            mbig[0, 0] = mt + m.sum()
            mbig[0, 1:] = mbig[1:, 0] = -m
            mbig[1:, 1:] = np.diag(m)
            cbig = np.zeros((n + 1, n + 1))
            cbig[0, 0] = 2.0 * tb.csi_loop_damping * wc * mt
            cbig[1:, 1:] = sp.damping
            load = np.concatenate([[0.0], m])
            ktab = mt * wc**2
        else:
            off = 0
            mbig = np.diag(m)
            cbig = np.array(sp.damping, float)
            load = m.copy()
            ktab = 0.0
        n1 = n + off
        hload = np.zeros(n1)
        if self.exact_rocking:
            h = sp.heights
            hload[off:] = m * (h - (m @ h) / m.sum())
        par = np.zeros(_NPAR)
        par[_DT] = dt
        par[_ND] = nd
        par[_OFF] = off
        par[_NOISE] = tb.noise_rms
        par[_LSB] = tb.lsb
        par[_TOL] = self.tolerance
        par[_MAXIT] = self.max_iterations
        par[_KTAB] = ktab
        buf = VirtualLabArrays(
            par=par, coef=newmark.coefficients(dt),
            dbuf=np.zeros(math.floor(nd) + 3),
            fphi=fphi, fg=fg, fc=fc,
            load=load, hload=hload, mbig=np.ascontiguousarray(mbig),
            cbig=np.ascontiguousarray(cbig),
            k1=sp.k1.copy(), fy=sp.fy.copy(),
            bstart=np.array([0, n], dtype=np.int64), balpha=np.array([sp.alpha]),
            sst=np.zeros((5, n1)), fx=np.zeros(fphi.shape[0]), sc=np.zeros(_NSC),
            wmat=np.zeros((n1, n1)), wvec=np.zeros((_NW, n1)),
            rng=np.array([(int(tb.seed) * 0x9E3779B97F4A7C15 + 0x632BE59BD9B4E019)
                          % 2**64], dtype=np.uint64),
            meas=self._meas.buffer, truth=self.truth.buffer,
        )
        buf.sc[_HEAD] = -1.0
        return buf

    def _command(self, step: int, table_acceleration: float) -> None:
        buf = self._buf
        code = self._entry(self._frame, table_acceleration)
        if code != status.OK:
            raise self.failure(step, code)
        self.iterations = int(buf.sc[_ITER])
        self._meas.step = step
        self.truth.step = step

    def measure(self) -> Measurement:
        return self._meas

    @staticmethod
    def failure(step: int, code: int) -> LabError:
        """The error of a step at which the specimen's integration failed with ``code``."""
        return LabError(f"virtual lab, the specimen at step {step}: {status.describe(code)}")

    # ------------------------------------------------------------------ extras
    @property
    def in_process(self) -> bool:
        """Whether a compiled loop may step this lab itself (:attr:`kernel_args`,
        :func:`virtual_lab_step`, :attr:`controller_args`) as :meth:`command` and
        :meth:`measure` would: not where a subclass changes how it is commanded, measured
        or reports its storey shears."""
        cls = type(self)
        return all(getattr(cls, name) is getattr(VirtualLab, name)
                   for name in ("command", "_command", "measure", "set_rocking", "storey_shear"))

    @property
    def storey_shear(self) -> np.ndarray:
        """Storey spring shears of the last step (N, view)."""
        return self._shear

    @property
    def servo_output(self) -> float:
        """``a_s`` of the last step: what the table would do without CSI."""
        return float(self._buf.sc[_AS])

    @property
    def controller_args(self) -> tuple[VirtualLabArrays, np.ndarray, np.ndarray, np.ndarray]:
        """``(arrays, limits, reference, storey shears)`` for a compiled loop that commands
        this lab itself (:meth:`advanced_to` after it)."""
        self._require_open()
        return self._buf, self._limits, self._ref, self._shear

    def advanced_to(self, step: int) -> None:
        super().advanced_to(step)
        self.iterations = int(self._buf.sc[_ITER])
        self._meas.step = step
        self.truth.step = step

    @property
    def kernel_args(self) -> tuple[VirtualLabArrays]:
        """``virtual_lab_step(*kernel_args, cmd)`` — for calling from a compiled loop."""
        return (self._buf,)

    def warmup(self) -> None:
        super().warmup()
        frame = new_virtual_lab_frame(self._allocate(1e-3))
        _virtual_lab_step_frame(frame, 0.0)
        _virtual_lab_step_frame(frame, 0.1)
        first_nonfinite(np.zeros(2))
        limit_check(np.full(3, np.inf), np.zeros(5), 0.0, 1e-3, True)
