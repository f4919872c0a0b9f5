"""Compiled step kernels of the monolithic simulation (design §2.4) — numba, no allocation.

The integrator is :mod:`rtdst.solvers.newmark`'s coefficient vector ``coef`` (Newmark average
acceleration or the generalised-α method; ``MA0`` the mass coefficient of the step's Newton
matrix, ``W``/``Z`` the known state's mass/damping terms), Newton–Raphson on the storey
springs.
The soil rows of the coupled equations are linear, so the soil is condensed out exactly: with
``A_ss = MA0 M_s' + a1 C_s + K_s`` (``M_s' = M_s + Σ B_jᵀ M_j B_j``) and ``G = A_ss⁻¹ MA0 BᵀM``,

    q_D = y − G q_b,    y = A_ss⁻¹ r_s   (r_s: the soil rows' known right-hand side)

and each Newton iteration solves only the buildings' Schur complement
``S = MA0 M_b + a1 C_b − MA0 M_b B G + K_T(q_b)`` (``slin`` below is ``S`` without ``K_T``):
the building rows are the paper's Eq. (9)–(10) with the soil acceleration eliminated rather
than lagged. Newton stops when ``max|R| ≤ tol · max(|rhs|, |f|)`` (the force residual
relative to the step's largest load or spring force).

Concatenated building arrays (``nb`` = total storeys) hold all buildings one after another;
``bstart`` gives each building's first storey, ``bplat`` each storey's platform column.
``work`` rows: 0 trial ``q_b``, 1 right-hand side, 2 drift, 3 shear, 4 tangent, 5 trial
plastic drift, 6 floor force, 7 residual, 8 correction, 9 floor force of the last step.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from rtdst.solvers.bundles import (
    BuildingArrays,
    BuildingState,
    CondensedSoil,
    DenseScratch,
    Records,
    SoilState,
)
from rtdst.solvers.newmark import AF, MA0, corrector, damping_history, mass_history
from rtdst.status import NOT_CONVERGED, NOT_FINITE, OK
from rtdst.substructures.hysteresis import bilinear_storeys, floor_forces

# reassociation/contraction only for the dense products (vectorised); NaN/inf stay detectable
_FAST = {"reassoc", "contract", "nsz", "arcp"}



@njit(cache=True, nogil=True)
def solve_dense(a: np.ndarray, b: np.ndarray) -> None:
    """Solve ``a x = b`` in place (``b`` ← ``x``, ``a`` destroyed), partial pivoting."""
    n = b.size
    for k in range(n):
        p = k
        big = abs(a[k, k])
        for i in range(k + 1, n):
            if abs(a[i, k]) > big:
                big = abs(a[i, k])
                p = i
        if p != k:
            for j in range(n):
                t = a[k, j]
                a[k, j] = a[p, j]
                a[p, j] = t
            t = b[k]
            b[k] = b[p]
            b[p] = t
        inv = 1.0 / a[k, k]
        for i in range(k + 1, n):
            f = a[i, k] * inv
            if f != 0.0:
                for j in range(k + 1, n):
                    a[i, j] -= f * a[k, j]
                b[i] -= f * b[k]
    for k in range(n - 1, -1, -1):
        s = b[k]
        for j in range(k + 1, n):
            s -= a[k, j] * b[j]
        b[k] = s / a[k, k]


@njit(cache=True, nogil=True)
def storey_forces(u: np.ndarray, bstart: np.ndarray, bk1: np.ndarray, bfy: np.ndarray,
                  balpha: np.ndarray, plastic: np.ndarray, drift: np.ndarray,
                  shear: np.ndarray, tangent: np.ndarray, ptrial: np.ndarray,
                  fint: np.ndarray) -> None:
    """Drifts, storey shears, tangents, trial plastic drifts and floor restoring forces of
    every building at floor displacements ``u`` (buildings stacked, ``bstart`` offsets)."""
    for j in range(balpha.size):
        s0 = bstart[j]
        s1 = bstart[j + 1]
        drift[s0] = u[s0]
        for i in range(s0 + 1, s1):
            drift[i] = u[i] - u[i - 1]
        bilinear_storeys(drift[s0:s1], bk1[s0:s1], bfy[s0:s1], balpha[j], plastic[s0:s1],
                         shear[s0:s1], tangent[s0:s1], ptrial[s0:s1])
        floor_forces(shear[s0:s1], fint[s0:s1])


@njit(cache=True, nogil=True)
def add_update(x: np.ndarray, dx: np.ndarray, start: int) -> bool:
    """``x += dx[start:start + x.size]``; True when the update is at rounding level
    (``max|dx| ≤ 1e-13 max|x|``), i.e. a Newton iteration can go no further."""
    dmax = 0.0
    xmax = 0.0
    for i in range(x.size):
        d = dx[start + i]
        x[i] += d
        dmax = max(dmax, abs(d))
        xmax = max(xmax, abs(x[i]))
    return dmax <= 1e-13 * xmax


@njit(cache=True, nogil=True)
def add_storey_tangent(kmat: np.ndarray, tangent: np.ndarray, bstart: np.ndarray) -> None:
    """Add the tridiagonal shear-building tangent of every building to ``kmat``."""
    for j in range(bstart.size - 1):
        for i in range(bstart[j], bstart[j + 1]):
            kmat[i, i] += tangent[i]
            if i + 1 < bstart[j + 1]:
                kmat[i, i] += tangent[i + 1]
                kmat[i, i + 1] -= tangent[i + 1]
                kmat[i + 1, i] -= tangent[i + 1]


@njit(cache=True, nogil=True)
def newton_buildings(soil_rhs: np.ndarray, ug: np.ndarray, coef: np.ndarray, tol: float,
                     max_iter: int, b: BuildingArrays, slin: np.ndarray,
                     st: BuildingState) -> tuple[int, int]:
    """Advance all buildings ``b`` (state ``st``) one step; return ``(iterations, status)``.

    ``soil_rhs = M_b B (W_s − MA0 y)`` carries the soil into the building rows (zero on a rigid
    base); ``ug`` is the ground acceleration of each platform at the new step (``+ A_F`` times
    the last step's for the generalised-α method). On success the state and ``work[9]``
    (floor forces) are committed and ``work[2]``/``work[3]`` hold drift/shear.
    """
    ub, vb, ab, plastic, work, kmat = st
    bm, bc, bplat, bstart, bk1, bfy, balpha = b.m, b.c, b.plat, b.start, b.k1, b.fy, b.alpha
    nb = ub.size
    u = work[0]
    rhs = work[1]
    drift = work[2]
    shear = work[3]
    tangent = work[4]
    ptrial = work[5]
    fint = work[6]
    res = work[7]
    du = work[8]
    fprev = work[9]
    af = coef[AF]
    for i in range(nb):
        rhs[i] = (bm[i] * (mass_history(ub[i], vb[i], ab[i], coef) - ug[bplat[i]])
                  + soil_rhs[i] - af * fprev[i])
        u[i] = ub[i]
    for i in range(nb):
        s = 0.0
        for k in range(nb):
            s += bc[i, k] * damping_history(ub[k], vb[k], ab[k], coef)
        rhs[i] += s
    iterations = 0
    while True:
        storey_forces(u, bstart, bk1, bfy, balpha, plastic, drift, shear, tangent, ptrial, fint)
        rnorm = 0.0
        scale = 0.0
        finite = True
        for i in range(nb):
            s = rhs[i] - fint[i]
            for k in range(nb):
                s -= slin[i, k] * u[k]
            res[i] = s
            finite = finite and np.isfinite(s)
            rnorm = max(rnorm, abs(s))
            scale = max(scale, abs(rhs[i]), abs(fint[i]))
        if not finite:
            return iterations, NOT_FINITE
        if rnorm <= tol * scale:
            break
        if iterations == max_iter:
            return iterations, NOT_CONVERGED
        for i in range(nb):
            for k in range(nb):
                kmat[i, k] = slin[i, k]
            du[i] = res[i]
        add_storey_tangent(kmat, tangent, bstart)
        solve_dense(kmat, du)
        for i in range(nb):
            u[i] += du[i]
        iterations += 1
    for i in range(nb):
        vb[i], ab[i] = corrector(u[i], ub[i], vb[i], ab[i], coef)
        ub[i] = u[i]
        plastic[i] = ptrial[i]
        fprev[i] = fint[i]
    return iterations, OK


@njit(cache=True, nogil=True, fastmath=_FAST)
def _gemv(a: np.ndarray, x: np.ndarray, out: np.ndarray) -> None:
    """``out = a @ x`` (row-major ``a``)."""
    for i in range(a.shape[0]):
        s = 0.0
        for k in range(x.size):
            s += a[i, k] * x[k]
        out[i] = s


@njit(cache=True, nogil=True, fastmath=_FAST)
def _gemv_t(at: np.ndarray, x: np.ndarray, out: np.ndarray, accumulate: bool) -> None:
    """``out (+)= atᵀ @ x`` by columns (``at`` row-major: contiguous axpy per row)."""
    if not accumulate:
        for i in range(out.size):
            out[i] = 0.0
    for r in range(at.shape[0]):
        x_r = x[r]
        if x_r != 0.0:
            for i in range(out.size):
                out[i] += at[r, i] * x_r


@njit(cache=True, nogil=True)
def run_reduced(n0: int, n1: int, coef: np.ndarray, tol: float, max_iter: int,
                ug_all: np.ndarray, g_all: np.ndarray, soil: CondensedSoil, b: BuildingArrays,
                slin: np.ndarray, ss: SoilState, st: BuildingState, scratch: DenseScratch,
                stats: np.ndarray, out: Records) -> None:
    """Steps ``n0 → n1`` of the dense (reduced or rigid-base) simulation; records ``n0+1..n1``.

    ``soil.pt`` stacks ``[(A_ss⁻¹M_s')ᵀ; (A_ss⁻¹C_s)ᵀ; (A_ss⁻¹BᵀM)ᵀ; (A_ss⁻¹ load)ᵀ]`` so that
    ``y = ptᵀ [W_s; Z_s; W_b − ü_g; −g]`` (``W``, ``Z`` of :mod:`rtdst.solvers.newmark`; the
    loads at the new step ``+ A_F`` times the last step's), plus ``ktᵀ q_D`` (``kt`` =
    ``−A_F (A_ss⁻¹ K_s)ᵀ``) for the generalised-α stiffness history. ``stats`` = [total
    iterations, max iterations, status, failed step]; ``out.us/vs/vb`` only when they have rows.
    """
    us, vs, as_ = ss
    xs, y, soil_rhs, ug_eff = scratch
    ub, vb, ab = st.u, st.v, st.a
    pt, gt, mbb, bb, tread, kt = soil
    work = st.work
    rec_u, rec_a, rec_drift, rec_shear, rec_plat, rec_us, rec_vs, rec_vb = out
    ns = us.size
    nb = ub.size
    nx = xs.size
    af = coef[AF]
    bplat = b.plat
    for n in range(n0, n1):
        for p in range(ug_eff.size):
            ug_eff[p] = ug_all[n + 1, p] + af * ug_all[n, p]
        for i in range(ns):
            xs[i] = mass_history(us[i], vs[i], as_[i], coef)
            xs[ns + i] = damping_history(us[i], vs[i], as_[i], coef)
        for i in range(nb):
            xs[2 * ns + i] = mass_history(ub[i], vb[i], ab[i], coef) - ug_eff[bplat[i]]
        for k in range(nx - 2 * ns - nb):
            xs[2 * ns + nb + k] = -(g_all[n + 1, k] + af * g_all[n, k])
        _gemv_t(pt, xs, y, False)
        if kt.shape[0] > 0:
            _gemv_t(kt, us, y, True)  # − A_F A_ss⁻¹ K_s q_D
        for i in range(ns):
            xs[i] -= coef[MA0] * y[i]  # W_s − MA0 y
        _gemv(mbb, xs[:ns], soil_rhs)
        iterations, status = newton_buildings(soil_rhs, ug_eff, coef, tol, max_iter, b, slin,
                                              st)
        stats[0] += iterations
        stats[1] = max(stats[1], iterations)
        if status != OK:
            stats[2] = status
            stats[3] = n + 1
            return
        minus_ub = work[8]  # the Newton correction row is free after convergence
        for i in range(nb):
            minus_ub[i] = -ub[i]
        _gemv_t(gt, minus_ub, y, True)  # q_D = y − G q_b
        for i in range(ns):
            vs[i], as_[i] = corrector(y[i], us[i], vs[i], as_[i], coef)
            us[i] = y[i]
        ug = ug_all[n + 1]
        _gemv(bb, as_, rec_a[n + 1])
        for i in range(nb):
            rec_a[n + 1, i] += ug[bplat[i]] + ab[i]
            rec_u[n + 1, i] = ub[i]
            rec_drift[n + 1, i] = work[2, i]
            rec_shear[n + 1, i] = work[3, i]
        _gemv(tread, us, rec_plat[n + 1])
        if rec_us.shape[0] > 0:
            for i in range(ns):
                rec_us[n + 1, i] = us[i]
                rec_vs[n + 1, i] = vs[i]
            for i in range(nb):
                rec_vb[n + 1, i] = vb[i]
