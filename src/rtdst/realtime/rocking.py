"""The rocking-to-table equivalence of a horizontal shaking table (paper §3.4, design §2.7).

The table translates only; the platform under the physical building also rocks. The table
is therefore sent ``ü_g1 + ü_c1 + r`` with ``r = K[φ̈_c1]`` standing in for the floors'
rocking load ``h_i φ̈``, and the measured floor accelerations are corrected by
``h_i φ̈ − r`` before they enter Eq. 8. With relative floor coordinates ``q`` the specimen
feels ``M q̈ + C q̇ + K q = −M 1 (a + r)`` on the table against ``−M (1 a + h φ̈)`` on the
rocking platform, so mode ``n`` (``Φ_n``, ``Γ_n = Φ_nᵀ M 1``, ``Γ^φ_n = Φ_nᵀ M h``) is driven
right by a translation ``κ_n φ̈``, ``κ_n = Γ^φ_n / Γ_n``, and a single height matches one mode
only. The equivalences (``[test] rocking_equivalence``):

- ``base_shear`` — the paper's: ``r = κ φ̈``, ``κ = Σ m_i h_i / Σ m_i`` (equal rigid base
  shear);
- ``first_mode`` — ``r = κ_1 φ̈``;
- ``modal`` — ``r = K(s)[φ̈]`` with the transfer function that makes the top floor's
  response to the translation equal to its response to the rocking::

      K(s) = e_Nᵀ Z(s)⁻¹ M h / e_Nᵀ Z(s)⁻¹ M 1 = Σ_n Φ_Nn Γ_n κ_n H_n(s) / Σ_n Φ_Nn Γ_n H_n(s)

  (``Z = M s² + C s + K``, ``H_n`` the modal receptances): each mode's ``κ_n`` weighted by
  that mode's share of the top floor's response, so ``K(iω_n) ≈ κ_n`` at every mode and the
  top floor's displacement and acceleration are exact for a linear specimen. Its poles are
  the top floor's antiresonances (zeros of ``e_Nᵀ Z⁻¹ M 1``), stable for a damped building
  but as lightly damped as it (gain 25 at 8 Hz on the paper's S1); a yielding specimen's
  antiresonances move, and that ringing then drives it wrongly, so the poles' damping is
  raised to ``rocking_damping_floor`` (default 0.05, design §12.8), the static gain kept;
- ``first_storey`` (default) — the same construction for floor 1,
  ``K_1(s) = e_1ᵀ Z⁻¹ M h / e_1ᵀ Z⁻¹ M 1``, makes storey 1's drift (the base shear) exact
  for a linear specimen; ``K_1(0) = κ`` and its high-frequency gain is ``h_1``, where
  ``modal``'s is ``h_N``: above the specimen's modes the floors stand still and storey 1
  alone drifts by the base motion, so the storey that yields first feels the rocking as on
  the platform. Its poles are floor 1's antiresonances, damped to the same floor. The floors
  above are then not exact, and a kinematic correction ``h_i φ̈ − r`` of the readings would
  be wrong wherever they do not follow the base (at high frequency it leaves
  ``(h_N − h_1) φ̈`` in the top acceleration); so with this equivalence the readings are
  corrected *dynamically* by the linear model's difference between the floors' absolute
  accelerations on the rocking base and on the table::

      Δa(s) = Z(s)⁻¹ (C s + K) (h − 1 K_1(s)) φ̈

  whose quasi-static limit (``Z⁻¹(Cs + K) → I``) is the kinematic ``h φ̈ − r``: for a linear
  specimen every floor's corrected acceleration is its acceleration on the rocking platform,
  and a yielding one's is that plus its own departure from the model (design §13.5.5).

Each is a discrete filter (second-order sections, Tustin), stepped once per loop step by
:func:`rocking_step` (allocates nothing) and applied offline by :meth:`RockingEquivalence.apply`
to the recorded ``φ̈`` (the test's ``table_target``); ``first_storey``'s reading correction is
a discrete state-space model of the same Tustin discretisation (:class:`ReadingCorrection`,
stepped by :func:`correction_step`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np
import scipy.linalg
from numba import njit
from scipy import signal

from rtdst.substructures.building import ShearBuilding

Equivalence = Literal["base_shear", "first_mode", "modal", "first_storey"]
EQUIVALENCES: tuple[str, ...] = ("base_shear", "first_mode", "modal", "first_storey")


def modal_heights(building: ShearBuilding) -> tuple[np.ndarray, np.ndarray]:
    """``(ω_n, κ_n)``: the fixed-base circular frequencies (rad/s, ascending) and each mode's
    equivalence height ``κ_n = Φ_nᵀ M h / Φ_nᵀ M 1`` (m; ``inf`` for a mode that a
    translation does not excite)."""
    m = np.diag(building.masses)
    w2, phi = scipy.linalg.eigh(building.stiffness_matrix, m)
    gamma = phi.T @ m @ np.ones(building.n)
    gamma_phi = phi.T @ m @ building.heights
    with np.errstate(divide="ignore"):
        kappa = np.where(np.abs(gamma) > 1e-12 * np.abs(gamma).max(), gamma_phi / gamma, np.inf)
    return np.sqrt(w2), kappa


def _transmission_zeros(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Finite zeros of the single-input single-output ``(A, b, c, 0)``: the finite generalised
    eigenvalues of the Rosenbrock pencil ``[[A, b], [c, 0]] − s [[I, 0], [0, 0]]``."""
    n = a.shape[0]
    pencil = np.block([[a, b[:, None]], [c[None, :], np.zeros((1, 1))]])
    mask = np.zeros((n + 1, n + 1))
    mask[:n, :n] = np.eye(n)
    z = scipy.linalg.eigvals(pencil, mask)
    return z[np.isfinite(z) & (np.abs(z) < 1e12)]


def _relative_system(building: ShearBuilding) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A, C_abs, minv)`` of the relative floor motion ``x = [q, q̇]`` under a per-floor base
    acceleration ``p``: ``ẋ = A x − [0; I] p``, absolute accelerations ``p + q̈ = C_abs x``."""
    n = building.n
    minv = np.diag(1.0 / building.masses)
    c_abs = np.hstack([-minv @ building.stiffness_matrix, -minv @ building.damping_matrix])
    a = np.block([[np.zeros((n, n)), np.eye(n)], [c_abs]])
    return a, c_abs, minv


def floor_transfer(building: ShearBuilding, floor: int) -> tuple[np.ndarray, np.ndarray, float]:
    """``(zeros, poles, gain)`` of ``K_i(s) = e_iᵀ Z⁻¹ M h / e_iᵀ Z⁻¹ M 1`` for floor index
    ``floor`` (module docstring), in rad/s: the zeros of floor i's response to the rocking
    load (``h φ̈`` per unit mass), the poles those of its response to a translation (``1``),
    the gain their high-frequency ratio ``h_i`` (both fall off as floor i's own load over
    ``s²``)."""
    n = building.n
    a = _relative_system(building)[0]
    out = np.zeros(2 * n)
    out[floor] = 1.0
    translation = np.concatenate([np.zeros(n), np.ones(n)])
    rocking = np.concatenate([np.zeros(n), building.heights])
    return (_transmission_zeros(a, rocking, out), _transmission_zeros(a, translation, out),
            float(building.heights[floor]))


def modal_transfer(building: ShearBuilding) -> tuple[np.ndarray, np.ndarray, float]:
    """``(zeros, poles, gain)`` of the ``modal`` equivalence ``K(s)``: :func:`floor_transfer`
    of the top floor, gain ``h_N``."""
    return floor_transfer(building, building.n - 1)


class ReadingCorrection(NamedTuple):
    """``first_storey``'s dynamic reading correction ``Δa = Z⁻¹(Cs + K)(h − 1 K_1) φ̈``
    (module docstring) as a discrete state-space model ``x ← a x + b φ̈``, ``Δa = c x + d φ̈``
    (Tustin, as the equivalence's sections), its state ``x``, scratch ``work`` and the last
    step's ``out`` (per floor); empty arrays (``x.size == 0``) for the kinematic correction
    ``h φ̈ − r``."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    x: np.ndarray
    work: np.ndarray
    out: np.ndarray


def _sections_state_space(sos: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                     float]:
    """``(a, b, c, d)`` of second-order sections in series, each section's state that of the
    transposed direct form II (``scipy.signal.sosfilt``, :func:`rocking_step`)."""
    ns = sos.shape[0]
    a, b = np.zeros((2 * ns, 2 * ns)), np.zeros(2 * ns)
    c_in, d_in = np.zeros(2 * ns), 1.0  # the current section's input = c_in · x + d_in · u
    for i, (b0, b1, b2, _, a1, a2) in enumerate(sos):
        j = 2 * i
        # y = s0 + b0 x;  s0' = b1 x − a1 y + s1;  s1' = b2 x − a2 y
        c_out = b0 * c_in
        c_out[j] += 1.0
        d_out = b0 * d_in
        a[j] += b1 * c_in - a1 * c_out
        a[j, j + 1] += 1.0
        a[j + 1] += b2 * c_in - a2 * c_out
        b[j] = b1 * d_in - a1 * d_out
        b[j + 1] = b2 * d_in - a2 * d_out
        c_in, d_in = c_out, d_out
    return a, b, c_in, float(d_in)


def reading_correction(building: ShearBuilding, sos: np.ndarray, dt: float
                       ) -> tuple[np.ndarray, ...]:
    """``(a, b, c, d)`` of the discrete correction for the equivalence's discrete sections
    ``sos``: ``K``'s state space in series with the specimen's relative floor motion under
    the per-floor base ``p = h φ̈ − 1 K[φ̈]`` (Tustin at ``dt``, as the sections), output the
    floors' absolute accelerations. Joined in discrete time — the Tustin map of a series
    connection is the series of the maps — with the sections' own states (transposed direct
    form II, as :func:`rocking_step`), whose coefficients are of order one."""
    n = building.n
    ak, bk, ck, dk = _sections_state_space(sos)
    ab, c_abs, _ = _relative_system(building)
    load = np.vstack([np.zeros((n, n)), -np.eye(n)])  # ẋ_b = A x_b − [0; I] p
    abd, bbd, cbd, dbd, _ = signal.cont2discrete((ab, load, c_abs, np.zeros((n, n))), dt,
                                                 method="bilinear")
    ones, h = np.ones(n), np.asarray(building.heights, float)
    nk = ak.shape[0]
    a = np.block([[ak, np.zeros((nk, 2 * n))], [-np.outer(bbd @ ones, ck), abd]])
    b = np.concatenate([bk, bbd @ (h - dk * ones)])
    c = np.hstack([-np.outer(dbd @ ones, ck), cbd])
    d = dbd @ (h - dk * ones)
    return (np.ascontiguousarray(a), np.ascontiguousarray(b), np.ascontiguousarray(c),
            np.ascontiguousarray(d))


@dataclass(frozen=True)
class RockingEquivalence:
    """One equivalence as a discrete filter: ``name``, second-order sections ``sos``
    (``scipy.signal`` layout, ``(n, 6)``), the static gain ``kappa`` (m), the building's
    modal ``(ω_n, κ_n)``, the filtered equivalences' ``damping_floor``, for the record, and
    the reading correction's discrete ``(a, b, c, d)`` (``first_storey``; empty: kinematic)."""

    name: str
    sos: np.ndarray
    kappa: float
    omega: np.ndarray
    kappa_modes: np.ndarray
    damping_floor: float = 0.0
    correction: tuple[np.ndarray, ...] = ()

    @classmethod
    def design(cls, building: ShearBuilding, name: str, dt: float,
               damping_floor: float = 0.0) -> RockingEquivalence:
        """The equivalence ``name`` (:data:`EQUIVALENCES`) for ``building`` at step ``dt``;
        ``modal``'s and ``first_storey``'s poles damped to at least ``damping_floor`` (0: the
        exact ``K(s)``), the static gain kept."""
        if name not in EQUIVALENCES:
            raise ValueError(f"test.rocking_equivalence: unknown {name!r}; choose one of "
                             f"{', '.join(EQUIVALENCES)}")
        omega, kappa_modes = modal_heights(building)
        correction: tuple[np.ndarray, ...] = ()
        if name == "base_shear":
            sos = _static(building.kappa)
        elif name == "first_mode":
            if not np.isfinite(kappa_modes[0]):
                raise ValueError(f"building {building.name!r}: its first mode is not excited "
                                 "by a translation; no first-mode equivalence height")
            sos = _static(float(kappa_modes[0]))
        else:
            floor = building.n - 1 if name == "modal" else 0
            zeros, poles, gain = floor_transfer(building, floor)
            if poles.size and float(poles.real.max()) >= 0.0:
                raise ValueError(
                    f"building {building.name!r}: the {name} rocking equivalence needs a "
                    f"damped building (floor {floor + 1}'s antiresonances are the filter's "
                    f"poles; one is at Re s = {poles.real.max():.3g} rad/s); use "
                    "rocking_equivalence = 'base_shear' or give the building damping")
            poles, gain = _damped(zeros, poles, gain, damping_floor)
            if building.n == 1:
                sos = _static(gain)
            else:
                z, p, k = signal.bilinear_zpk(zeros, poles, gain, fs=1.0 / dt)
                sos = signal.zpk2sos(z, p, k)
            if name == "first_storey":
                correction = reading_correction(building, sos, dt)
        return cls(name, np.ascontiguousarray(sos, dtype=float),
                   float(np.real(signal.sosfreqz(sos, worN=[0.0])[1][0])), omega, kappa_modes,
                   damping_floor if name in ("modal", "first_storey") else 0.0, correction)

    def new_state(self) -> np.ndarray:
        """A filter state at rest, ``(n_sections, 2)``."""
        return np.zeros((self.sos.shape[0], 2))

    def apply(self, rocking: np.ndarray) -> np.ndarray:
        """``r = K[φ̈]`` of a whole recorded ``φ̈`` history, from rest (as the loop steps it);
        an empty history (a test stopped before its first step) gives an empty one."""
        rocking = np.asarray(rocking, dtype=float)
        return signal.sosfilt(self.sos, rocking) if rocking.size else rocking.copy()

    def new_correction(self) -> ReadingCorrection:
        """The reading correction's arrays, at rest (empty for the kinematic one)."""
        if not self.correction:
            return ReadingCorrection(np.zeros((0, 0)), np.zeros(0), np.zeros((0, 0)),
                                     np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0))
        a, b, c, d = self.correction
        return ReadingCorrection(a, b, c, d, np.zeros(b.size), np.zeros(b.size),
                                 np.zeros(d.size))

    def correct(self, heights: np.ndarray, rocking: np.ndarray) -> np.ndarray:
        """The readings' correction ``(steps, floors)`` of a whole ``φ̈`` history from rest, as
        the loop applies it to the floors at ``heights`` (m): the kinematic ``h φ̈ − K[φ̈]``,
        or for ``first_storey`` the dynamic ``Δa`` (module docstring)."""
        rocking = np.asarray(rocking, dtype=float)
        if not self.correction:
            return np.asarray(heights, float)[None, :] * rocking[:, None] - \
                self.apply(rocking)[:, None]
        a, b, c, d = self.correction
        return signal.dlsim((a, b[:, None], c, d[:, None], 1.0), rocking)[1]

    def response(self, omega: np.ndarray, dt: float) -> np.ndarray:
        """The discrete filter's complex gain at circular frequencies ``omega`` (rad/s)."""
        return signal.sosfreqz(self.sos, worN=np.asarray(omega, float) * dt)[1]


def _damped(zeros: np.ndarray, poles: np.ndarray, gain: float, floor: float
            ) -> tuple[np.ndarray, float]:
    """``poles`` with their damping ratio raised to at least ``floor`` (frequencies kept), and
    the gain that keeps ``K(0)``."""
    if floor <= 0.0 or poles.size == 0:
        return poles, gain
    if not 0.0 < floor < 1.0:
        raise ValueError(f"rocking equivalence: damping floor {floor} is not in [0, 1)")
    w = np.abs(poles)
    zeta = np.maximum(-poles.real / w, floor)
    damped = -zeta * w + 1j * np.sign(poles.imag) * w * np.sqrt(1.0 - zeta**2)
    static = np.prod(-zeros) / np.prod(-poles)
    return damped, gain * float(np.real(static / (np.prod(-zeros) / np.prod(-damped))))


def _static(kappa: float) -> np.ndarray:
    """A pure gain as one second-order section."""
    return np.array([[kappa, 0.0, 0.0, 1.0, 0.0, 0.0]])


@njit(cache=True, nogil=True)
def correction_step(corr, rocking):
    """One step of :class:`ReadingCorrection` ``corr`` on ``φ̈``: ``corr.out[i]`` ← floor i's
    ``Δa``, ``corr.x`` advanced in place (``corr.work`` scratch)."""
    a, b, c, d, x, work, out = corr.a, corr.b, corr.c, corr.d, corr.x, corr.work, corr.out
    for i in range(out.size):
        acc = d[i] * rocking
        for j in range(x.size):
            acc += c[i, j] * x[j]
        out[i] = acc
    for i in range(x.size):
        acc = b[i] * rocking
        for j in range(x.size):
            acc += a[i, j] * x[j]
        work[i] = acc
    for i in range(x.size):
        x[i] = work[i]


@njit(cache=True, nogil=True)
def rocking_step(sos, state, rocking):
    """One step of the equivalence filter (transposed direct form II per section, as
    ``scipy.signal.sosfilt``): ``state`` advanced in place; returns ``r`` (m/s²)."""
    x = rocking
    for i in range(sos.shape[0]):
        y = sos[i, 0] * x + state[i, 0]
        state[i, 0] = sos[i, 1] * x - sos[i, 4] * y + state[i, 1]
        state[i, 1] = sos[i, 2] * x - sos[i, 5] * y
        x = y
    return x
