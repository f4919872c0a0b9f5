"""The yielding specimen's pull on the table, fed forward (design §12.6).

The identified table model holds the *elastic* specimen's interaction. A yielding storey
adds a residual restoring force ``r = V − k₁ Δ`` (storey shear less its elastic part) that
the model does not know, and the table feels it through its force path: with the specimen
in DOFs ``x = [e, q]`` (``e`` the table's tracking error, ``a_t = a_s − ë``; the coupled
mass, damping and stiffness of the virtual lab, design §2.7)

    M ẍ + C ẋ + K x = −[0; T r]  (a_s = 0),        δ_r = −ë = G_r[r]

(``T`` puts the storeys' residuals on the floors), exactly, by linearity: the table's
acceleration is the elastic model's plus ``δ_r``. ``G_r`` needs the table's force path —
its platen mass and tracking loop (``[test.table_model.force_path]``, from the table's
controller) — and the specimen's nominal elastic model (the configuration's physical
building).

``r`` comes from a *shadow* of the specimen: its nominal bilinear model (the building of the
configuration, average-acceleration Newmark as the numerical buildings step) driven by the
measured table acceleration, so its storeys yield when the specimen's do. Each step is the
Newmark map of the elastic building under the residual at its end, iterated on that
residual (``r = −(1 − α) k₁ Δ_p`` of the storeys' return mapping): one pass while no storey
yields, a few while one does. Over the horizon the shadow is advanced on a scratch copy
with the target the compensator predicts (the table is meant to follow it), and ``G_r``
with it: ``δ̂_r(t + H)``. Nothing here feeds the *measured* force back — ``r`` moves only
while a storey yields (``∂r/∂Δ = −(1 − α) k₁``) and not with the table's acceleration
(``F_q → −M_s a_t``, design §12.5); an elastic specimen gives ``δ_r = 0`` exactly.

:func:`interaction_step` (numba, no allocation) advances the shadow and ``G_r`` to this
step and returns ``δ_r`` now; :func:`interaction_begin` copies both to scratch and
:func:`interaction_advance` steps the copy for one predicted table acceleration.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace
from typing import NamedTuple

import numpy as np
from numba import njit

from rtdst.solvers import newmark
from rtdst.solvers.discrete import discretize
from rtdst.substructures.hysteresis import epp_plastic_drift

TOLERANCE = 1e-10
"""Relative change of the residual at which the shadow's step has converged."""
MAX_ITERATIONS = 25


class Shadow(NamedTuple):
    """The shadow's floor displacements ``u``, velocities ``v``, accelerations ``a``
    (relative to the table), committed plastic drifts, storey residuals ``r`` and ``G_r``'s
    state ``x``."""

    u: np.ndarray
    v: np.ndarray
    a: np.ndarray
    plastic: np.ndarray
    r: np.ndarray
    x: np.ndarray


class InteractionArrays(NamedTuple):
    """The kernels' arrays: the shadow's storeys ``k1``, ``fy``, ``alpha`` (one entry), its
    Newmark step ``[u, v, a]' = amap [u, v, a] + emap a_t' + rmap r'``; ``G_r``'s FOH
    matrices ``phi, g0, g1`` (state × storeys), output ``c``, ``d``; the shadow ``now`` and
    its scratch copy ``ahead``; scratch ``z`` (3n), ``rt`` (n), ``tmp`` (``G_r``'s state)."""

    k1: np.ndarray
    fy: np.ndarray
    alpha: np.ndarray
    amap: np.ndarray
    emap: np.ndarray
    rmap: np.ndarray
    phi: np.ndarray
    g0: np.ndarray
    g1: np.ndarray
    c: np.ndarray
    d: np.ndarray
    now: Shadow
    ahead: Shadow
    z: np.ndarray
    rt: np.ndarray
    tmp: np.ndarray


def _floor_incidence(n: int) -> np.ndarray:
    """Storey forces to floor forces: storey i's ``+r_i`` on floor i, ``−r_i`` on floor
    i − 1."""
    return np.eye(n) - np.eye(n, k=1)


def residual_path(specimen, mass: float, loop_frequency: float, loop_damping: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Continuous ``(A, B, C, D)`` of ``G_r``: the storeys' residual forces ``r`` (N, bottom
    up) to the table's acceleration ``δ_r`` (m/s²), the table of ``mass`` (kg) under a
    tracking loop of ``loop_frequency`` (Hz) and ``loop_damping`` carrying ``specimen``
    (``masses``, ``stiffness_matrix``, ``damping_matrix``), the virtual lab's force loop
    (design §2.7)."""
    m = np.asarray(specimen.masses, float)
    n = m.size
    wc = 2.0 * np.pi * loop_frequency
    mb = np.zeros((n + 1, n + 1))
    mb[0, 0] = mass + m.sum()
    mb[0, 1:] = mb[1:, 0] = -m
    mb[1:, 1:] = np.diag(m)
    cb = np.zeros((n + 1, n + 1))
    cb[0, 0] = 2.0 * loop_damping * wc * mass
    cb[1:, 1:] = specimen.damping_matrix
    kb = np.zeros((n + 1, n + 1))
    kb[0, 0] = wc * wc * mass
    kb[1:, 1:] = specimen.stiffness_matrix
    t = np.vstack([np.zeros((1, n)), _floor_incidence(n)])
    minv = np.linalg.inv(mb)
    a = np.block([[np.zeros((n + 1, n + 1)), np.eye(n + 1)], [-minv @ kb, -minv @ cb]])
    b = np.vstack([np.zeros((n + 1, n)), -minv @ t])
    # δ_r = −ë = row 0 of M⁻¹ (K x + C ẋ + T r)
    c = np.concatenate([minv[0] @ kb, minv[0] @ cb])[None, :]
    d = (minv[0] @ t)[None, :]
    return a, b, c, d


@dataclass
class InteractionFeedForward:
    """The feed-forward of the module docstring for ``specimen`` (a
    :class:`~rtdst.substructures.building.ShearBuilding`) on a table whose force path is
    ``force_path`` (``mass``, ``loop_frequency``, ``loop_damping``), at step ``dt``."""

    specimen: object
    dt: float
    path: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]

    @classmethod
    def design(cls, specimen, force_path, dt: float) -> InteractionFeedForward:
        if not dt > 0.0:
            raise ValueError(f"interaction feed-forward: dt must be > 0, got {dt}")
        return cls(specimen, float(dt), residual_path(specimen, force_path.mass,
                                                      force_path.loop_frequency,
                                                      force_path.loop_damping))

    def new_arrays(self) -> InteractionArrays:
        """The kernels' arrays, the shadow at rest."""
        sp = self.specimen
        n = np.asarray(sp.masses).size
        coef = newmark.coefficients(self.dt)
        m = np.diag(np.asarray(sp.masses, float))
        c, k = np.asarray(sp.damping_matrix, float), np.asarray(sp.stiffness_matrix, float)
        amap, emap, _ = newmark.linear_step_map(m, c, k, coef)  # emap per floor's base
        # the storeys' residual r' on the floors enters like the base's −M ι: q' += −K_eff⁻¹ T r'
        x = -np.linalg.solve(coef[newmark.MA0] * m + coef[newmark.A1] * c + k,
                             _floor_incidence(n))
        rmap = np.vstack([x, coef[newmark.A1] * x, coef[newmark.A0] * x])
        a, b, cc, d = self.path
        phi, g0, g1 = discretize(a, b, self.dt, "foh")
        ns = phi.shape[0]

        def shadow() -> Shadow:
            return Shadow(*(np.zeros(n) for _ in range(5)), np.zeros(ns))

        contiguous = np.ascontiguousarray
        return InteractionArrays(
            k1=np.array(sp.k1, float), fy=np.array(sp.fy, float),
            alpha=np.array([float(sp.alpha)]), amap=contiguous(amap),
            emap=contiguous(emap.sum(axis=1)), rmap=contiguous(rmap), phi=contiguous(phi),
            g0=contiguous(g0), g1=contiguous(g1), c=contiguous(cc[0]), d=contiguous(d[0]),
            now=shadow(), ahead=shadow(), z=np.zeros(3 * n), rt=np.zeros(n),
            tmp=np.zeros(ns))

    @staticmethod
    def idle_arrays(dt: float) -> InteractionArrays:
        """Arrays of the kernels' types for a compensator without the feed-forward."""
        one = SimpleNamespace(masses=np.ones(1), k1=np.ones(1), fy=np.ones(1), alpha=0.0,
                              stiffness_matrix=np.ones((1, 1)),
                              damping_matrix=np.zeros((1, 1)))
        path = SimpleNamespace(mass=1.0, loop_frequency=1.0, loop_damping=1.0)
        return InteractionFeedForward.design(one, path, dt).new_arrays()


@njit(cache=True, nogil=True, inline="always")
def _shadow_step(arr, sh, a_table: float, first: bool) -> float:
    """The shadow ``sh`` one step under the table's ``a_table`` and ``G_r`` with it; returns
    ``δ_r``. The step's equation ``M a' + C v' + K₁ u' + T r(u') = −M 1 a_t'`` is solved by
    fixed-point iteration on the residual ``r`` (each pass the Newmark map, exact for a given
    ``r'``; the bilinear storeys' ``r = −(1 − α) k₁ Δ_p`` after their return mapping): it
    contracts by about ``(1 − α) k₁ / (4 m / dt²)`` (1e-3 here) and takes one pass while no
    storey yields. Not converged, the shadow holds (a held prediction, never a stopped
    test)."""
    z, rt, tmp = arr.z, arr.rt, arr.tmp
    amap, emap, rmap, k1, fy = arr.amap, arr.emap, arr.rmap, arr.k1, arr.fy
    phi, g0, g1, c, d = arr.phi, arr.g0, arr.g1, arr.c, arr.d
    u, v, acc, plastic, r, x = sh
    n = u.size
    ns = x.size
    if first:  # at rest: relative acceleration from equilibrium, nothing yielded
        for i in range(n):
            u[i] = 0.0
            v[i] = 0.0
            acc[i] = -a_table
            plastic[i] = 0.0
            r[i] = 0.0
        for i in range(ns):
            x[i] = 0.0
        return 0.0
    alpha = arr.alpha[0]
    for i in range(n):
        rt[i] = r[i]
    converged = False
    for _ in range(MAX_ITERATIONS):
        for i in range(3 * n):
            s = emap[i] * a_table
            for j in range(n):
                s += amap[i, j] * u[j] + amap[i, n + j] * v[j] + amap[i, 2 * n + j] * acc[j] \
                    + rmap[i, j] * rt[j]
            z[i] = s
        change = 0.0
        scale = 0.0
        for i in range(n):
            drift = z[i] - (z[i - 1] if i > 0 else 0.0)
            new = -(1.0 - alpha) * k1[i] * epp_plastic_drift(drift, k1[i], fy[i], plastic[i])
            change = max(change, abs(new - rt[i]))
            scale = max(scale, abs(k1[i] * drift), abs(new))
            rt[i] = new
        if change <= TOLERANCE * scale:
            converged = True
            break
    if converged:
        for i in range(n):
            u[i] = z[i]
            v[i] = z[n + i]
            acc[i] = z[2 * n + i]
        for i in range(n):  # the storeys' plastic drifts committed
            drift = z[i] - (z[i - 1] if i > 0 else 0.0)
            plastic[i] = epp_plastic_drift(drift, k1[i], fy[i], plastic[i])
    for i in range(ns):  # G_r over the step, r linear in between (FOH)
        s = 0.0
        for j in range(ns):
            s += phi[i, j] * x[j]
        for j in range(n):
            s += g0[i, j] * r[j] + g1[i, j] * (rt[j] if converged else r[j])
        tmp[i] = s
    out = 0.0
    for i in range(ns):
        x[i] = tmp[i]
        out += c[i] * x[i]
    for j in range(n):
        if converged:
            r[j] = rt[j]
        out += d[j] * r[j]
    return out


@njit(cache=True, nogil=True, inline="always")
def interaction_step(arr, a_table: float, first: bool) -> float:
    """The shadow and ``G_r`` to this step under the measured table acceleration; ``δ_r``
    now (m/s²)."""
    return _shadow_step(arr, arr.now, a_table, first)


@njit(cache=True, nogil=True, inline="always")
def interaction_begin(arr) -> None:
    """Copy the shadow and ``G_r`` to their scratch (the start of a prediction)."""
    now, ahead = arr.now, arr.ahead
    for f in range(len(now)):
        src, dst = now[f], ahead[f]
        for i in range(src.size):
            dst[i] = src[i]


@njit(cache=True, nogil=True, inline="always")
def interaction_advance(arr, a_table: float) -> float:
    """The scratch copy one step on under a predicted table acceleration; ``δ̂_r`` then."""
    return _shadow_step(arr, arr.ahead, a_table, False)
