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
- ``modal`` (default) — ``r = K(s)[φ̈]`` with the transfer function that makes the top floor's
  response to the translation equal to its response to the rocking::

      K(s) = e_Nᵀ Z(s)⁻¹ M h / e_Nᵀ Z(s)⁻¹ M 1 = Σ_n Φ_Nn Γ_n κ_n H_n(s) / Σ_n Φ_Nn Γ_n H_n(s)

  (``Z = M s² + C s + K``, ``H_n`` the modal receptances): each mode's ``κ_n`` weighted by
  that mode's share of the top floor's response, so ``K(iω_n) ≈ κ_n`` at every mode and the
  top floor's displacement and acceleration are exact for a linear specimen. Its poles are
  the top floor's antiresonances (zeros of ``e_Nᵀ Z⁻¹ M 1``), stable for a damped building
  but as lightly damped as it (gain 25 at 8 Hz on the paper's S1); a yielding specimen's
  antiresonances move, and that ringing then drives it wrongly, so the poles' damping is
  raised to ``rocking_damping_floor`` (default 0.05, design §12.8), the static gain kept.

Each is a discrete filter (second-order sections, Tustin), stepped once per loop step by
:func:`rocking_step` (allocates nothing) and applied offline by :meth:`RockingEquivalence.apply`
to the recorded ``φ̈`` (the test's ``table_target``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.linalg
from numba import njit
from scipy import signal

from rtdst.substructures.building import ShearBuilding

Equivalence = Literal["base_shear", "first_mode", "modal"]
EQUIVALENCES: tuple[str, ...] = ("base_shear", "first_mode", "modal")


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


def modal_transfer(building: ShearBuilding) -> tuple[np.ndarray, np.ndarray, float]:
    """``(zeros, poles, gain)`` of the ``modal`` equivalence ``K(s)`` (module docstring), in
    rad/s: the zeros of the top floor's response to the rocking load (``h φ̈`` per unit
    mass), the poles those of its response to a translation (``1``), the gain their
    high-frequency ratio ``h_N`` (both fall off as the top floor's own load over ``s²``)."""
    n = building.n
    minv = np.diag(1.0 / building.masses)
    a = np.block([[np.zeros((n, n)), np.eye(n)],
                  [-minv @ building.stiffness_matrix, -minv @ building.damping_matrix]])
    top = np.zeros(2 * n)
    top[n - 1] = 1.0
    translation = np.concatenate([np.zeros(n), np.ones(n)])
    rocking = np.concatenate([np.zeros(n), building.heights])
    return (_transmission_zeros(a, rocking, top), _transmission_zeros(a, translation, top),
            float(building.heights[-1]))


@dataclass(frozen=True)
class RockingEquivalence:
    """One equivalence as a discrete filter: ``name``, second-order sections ``sos``
    (``scipy.signal`` layout, ``(n, 6)``), the static gain ``kappa`` (m), the building's
    modal ``(ω_n, κ_n)`` and the ``modal`` filter's ``damping_floor``, for the record."""

    name: str
    sos: np.ndarray
    kappa: float
    omega: np.ndarray
    kappa_modes: np.ndarray
    damping_floor: float = 0.0

    @classmethod
    def design(cls, building: ShearBuilding, name: str, dt: float,
               damping_floor: float = 0.0) -> RockingEquivalence:
        """The equivalence ``name`` (:data:`EQUIVALENCES`) for ``building`` at step ``dt``;
        ``modal``'s poles damped to at least ``damping_floor`` (0: the exact ``K(s)``), its
        static gain kept."""
        if name not in EQUIVALENCES:
            raise ValueError(f"test.rocking_equivalence: unknown {name!r}; choose one of "
                             f"{', '.join(EQUIVALENCES)}")
        omega, kappa_modes = modal_heights(building)
        if name == "base_shear":
            sos = _static(building.kappa)
        elif name == "first_mode":
            if not np.isfinite(kappa_modes[0]):
                raise ValueError(f"building {building.name!r}: its first mode is not excited "
                                 "by a translation; no first-mode equivalence height")
            sos = _static(float(kappa_modes[0]))
        else:
            zeros, poles, gain = modal_transfer(building)
            if poles.size and float(poles.real.max()) >= 0.0:
                raise ValueError(
                    f"building {building.name!r}: the modal rocking equivalence needs a damped "
                    f"building (its top floor's antiresonances are the filter's poles; one is "
                    f"at Re s = {poles.real.max():.3g} rad/s); use rocking_equivalence = "
                    "'base_shear' or give the building damping")
            poles, gain = _damped(zeros, poles, gain, damping_floor)
            if building.n == 1:
                sos = _static(gain)
            else:
                z, p, k = signal.bilinear_zpk(zeros, poles, gain, fs=1.0 / dt)
                sos = signal.zpk2sos(z, p, k)
        return cls(name, np.ascontiguousarray(sos, dtype=float),
                   float(np.real(signal.sosfreqz(sos, worN=[0.0])[1][0])), omega, kappa_modes,
                   damping_floor if name == "modal" else 0.0)

    def new_state(self) -> np.ndarray:
        """A filter state at rest, ``(n_sections, 2)``."""
        return np.zeros((self.sos.shape[0], 2))

    def apply(self, rocking: np.ndarray) -> np.ndarray:
        """``r = K[φ̈]`` of a whole recorded ``φ̈`` history, from rest (as the loop steps it)."""
        return signal.sosfilt(self.sos, np.asarray(rocking, dtype=float))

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
