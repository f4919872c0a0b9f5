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
configuration, Newmark–Newton as the numerical buildings step) driven by the measured
table acceleration, so its storeys yield when the specimen's do. Over the horizon the
shadow is advanced on a scratch copy with the target the compensator predicts (the table
is meant to follow it), and ``G_r`` with it: ``δ̂_r(t + H)``. Nothing here feeds the
*measured* force back — ``r`` moves only while a storey yields (``∂r/∂Δ = −(1 − α) k₁``)
and not with the table's acceleration (``F_q → −M_s a_t``, design §12.5); an elastic
specimen gives ``δ_r = 0`` exactly.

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
from rtdst.solvers.bundles import BuildingArrays, BuildingState, building_state, pack_buildings
from rtdst.solvers.discrete import discretize
from rtdst.solvers.kernels import newton_buildings
from rtdst.status import OK

TOLERANCE = 1e-10
"""Relative residual of the shadow's Newton iterations (the virtual lab's)."""
MAX_ITERATIONS = 25


class InteractionArrays(NamedTuple):
    """The kernels' arrays: Newmark ``coef``, the shadow building ``b`` and its linear
    Newton matrix ``slin``, its state ``st`` and scratch copy ``sc``, base acceleration
    ``ug`` (one entry), zero soil load ``zero``; ``G_r``'s FOH matrices ``phi, g0, g1``
    (state × storeys), output ``c``, ``d``; its state ``x`` and scratch ``xs``, the residual
    of the last step ``r`` and its scratch ``rs``, and ``tmp``."""

    coef: np.ndarray
    b: BuildingArrays
    slin: np.ndarray
    st: BuildingState
    sc: BuildingState
    ug: np.ndarray
    zero: np.ndarray
    phi: np.ndarray
    g0: np.ndarray
    g1: np.ndarray
    c: np.ndarray
    d: np.ndarray
    x: np.ndarray
    xs: np.ndarray
    r: np.ndarray
    rs: np.ndarray
    tmp: np.ndarray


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
    t = np.zeros((n + 1, n))  # storey i's residual: +r_i on floor i, −r_i on floor i − 1
    for i in range(n):
        t[1 + i, i] = 1.0
        if i > 0:
            t[i, i] = -1.0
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
        b = pack_buildings([sp], [sp.platform])
        slin = coef[newmark.MA0] * np.diag(b.m) + coef[newmark.A1] * b.c
        a, bm, c, d = self.path
        phi, g0, g1 = discretize(a, bm, self.dt, "foh")
        ns = phi.shape[0]
        return InteractionArrays(
            coef=coef, b=b, slin=np.ascontiguousarray(slin), st=building_state(n),
            sc=building_state(n), ug=np.zeros(1), zero=np.zeros(n),
            phi=np.ascontiguousarray(phi), g0=np.ascontiguousarray(g0),
            g1=np.ascontiguousarray(g1), c=np.ascontiguousarray(c[0]),
            d=np.ascontiguousarray(d[0]), x=np.zeros(ns), xs=np.zeros(ns), r=np.zeros(n),
            rs=np.zeros(n), tmp=np.zeros(ns))

    @staticmethod
    def idle_arrays(dt: float) -> InteractionArrays:
        """Arrays of the kernels' types for a compensator without the feed-forward."""
        one = SimpleNamespace(masses=np.ones(1), k1=np.ones(1), fy=np.ones(1), alpha=0.0,
                              n=1, platform="table", heights=np.ones(1),
                              stiffness_matrix=np.ones((1, 1)),
                              damping_matrix=np.zeros((1, 1)))
        path = SimpleNamespace(mass=1.0, loop_frequency=1.0, loop_damping=1.0)
        return InteractionFeedForward.design(one, path, dt).new_arrays()


@njit(cache=True, nogil=True)
def _shadow_step(arr, st, x, r, a_table: float, first: bool) -> float:
    """The shadow ``st`` one step under the table's ``a_table``, ``G_r`` (state ``x``, last
    residual ``r``) with it; returns ``δ_r`` (the last value if Newton fails: a held
    prediction, never a stopped test)."""
    b, tmp = arr.b, arr.tmp
    n = b.m.size
    ns = x.size
    if first:  # at rest: relative acceleration from equilibrium, nothing yielded
        for i in range(n):
            st.u[i] = 0.0
            st.v[i] = 0.0
            st.a[i] = -a_table
            st.plastic[i] = 0.0
            st.work[9, i] = 0.0
            r[i] = 0.0
        for i in range(ns):
            x[i] = 0.0
        return 0.0
    arr.ug[0] = a_table
    _, code = newton_buildings(arr.zero, arr.ug, arr.coef, TOLERANCE, MAX_ITERATIONS, b,
                               arr.slin, st)
    drift, shear = st.work[2], st.work[3]
    for i in range(ns):
        s = 0.0
        for j in range(ns):
            s += arr.phi[i, j] * x[j]
        for j in range(n):
            rj = shear[j] - b.k1[j] * drift[j] if code == OK else r[j]
            s += arr.g0[i, j] * r[j] + arr.g1[i, j] * rj
        tmp[i] = s
    for i in range(ns):
        x[i] = tmp[i]
    out = 0.0
    for j in range(n):
        if code == OK:
            r[j] = shear[j] - b.k1[j] * drift[j]
        out += arr.d[j] * r[j]
    for i in range(ns):
        out += arr.c[i] * x[i]
    return out


@njit(cache=True, nogil=True)
def interaction_step(arr, a_table: float, first: bool) -> float:
    """The shadow and ``G_r`` to this step under the measured table acceleration; ``δ_r``
    now (m/s²)."""
    return _shadow_step(arr, arr.st, arr.x, arr.r, a_table, first)


@njit(cache=True, nogil=True)
def interaction_begin(arr) -> None:
    """Copy the shadow and ``G_r`` to their scratch (the start of a prediction)."""
    st, sc = arr.st, arr.sc
    for i in range(st.u.size):
        sc.u[i] = st.u[i]
        sc.v[i] = st.v[i]
        sc.a[i] = st.a[i]
        sc.plastic[i] = st.plastic[i]
        sc.work[9, i] = st.work[9, i]
        arr.rs[i] = arr.r[i]
    for i in range(arr.x.size):
        arr.xs[i] = arr.x[i]


@njit(cache=True, nogil=True)
def interaction_advance(arr, a_table: float) -> float:
    """The scratch copy one step on under a predicted table acceleration; ``δ̂_r`` then."""
    return _shadow_step(arr, arr.sc, arr.xs, arr.rs, a_table, False)
