"""Monolithic numerical simulation of the soil–adjacent-structure system (paper §4.2).

Solves the coupled equations of design §2.4 — the paper's Eq. (7) with the added-mass block
``Σ B_jᵀ M_j B_j`` in its (1,1) entry —

    (M_s + Σ B_jᵀM_jB_j) q̈_D + Σ B_jᵀM_j q̈_j + C_s q̇_D + K_s q_D = −load·g − Σ B_jᵀM_j 1 ü_gj
    M_j B_j q̈_D + M_j q̈_j + C_j q̇_j + f_j(q_j) = −M_j 1 ü_gj

by Newmark-β average acceleration and Newton–Raphson on the storey springs, the linear soil
condensed out exactly (see :mod:`rtdst.solvers.kernels`). Three orders: ``reduced`` (modal
soil, dense; the whole loop compiled), ``full`` (nodal FE soil, sparse LU factored once; the
loop in Python around the compiled building step) and ``rigid`` (no soil). Building damping
acts on storey velocities relative to the moving base (design §2.3).
"""

from __future__ import annotations

import functools
import itertools
import time as _time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from rtdst import status
from rtdst.interrupts import check_stop, interruptible
from rtdst.results.history import BuildingHistory, SimulationResult
from rtdst.solvers import kernels, newmark
from rtdst.solvers.bundles import (
    BuildingArrays,
    BuildingState,
    CondensedSoil,
    DenseScratch,
    Records,
    SoilState,
    building_state,
    pack_buildings,
)

if TYPE_CHECKING:
    from rtdst.branch.model import SystemModel

Progress = Callable[[str, float], None] | None

_CHUNKS = 20


class ExcitationLike(Protocol):
    """What the solver reads from the motion stage's ``Excitation`` (design §2.6)."""

    dt: float
    time: np.ndarray
    platform: np.ndarray  # (nt, n_platforms), ü_g at each platform, model.platform_names order
    soil: np.ndarray  # (nt, k), soil load group accelerations g(t)


class ConvergenceError(RuntimeError):
    """Newton–Raphson did not converge, or the response stopped being finite."""


def _dense(a: Any) -> np.ndarray:
    return np.ascontiguousarray(a.toarray() if sp.issparse(a) else a, dtype=float)


def _check_excitation(model: SystemModel, exc: ExcitationLike) -> tuple[np.ndarray, np.ndarray]:
    ug = np.ascontiguousarray(exc.platform, dtype=float)
    nt = exc.time.size
    if ug.shape != (nt, len(model.platform_names)):
        raise ValueError(f"excitation.platform has shape {ug.shape}; expected "
                         f"({nt}, {len(model.platform_names)}) for platforms "
                         f"{model.platform_names}")
    if model.soil is None:
        return ug, np.zeros((nt, 0))
    g = np.ascontiguousarray(exc.soil, dtype=float)
    k = model.soil.load.shape[1]
    if g.shape != (nt, k):
        raise ValueError(f"excitation.soil has shape {g.shape}; expected ({nt}, {k}) "
                         "(one column per soil load group)")
    return ug, g


def simulate_monolithic(model: SystemModel, excitation: ExcitationLike, progress: Progress = None,
                        *, record_state: bool = False) -> SimulationResult:
    """Numerical simulation of ``model`` under ``excitation`` (design §2.4, paper §4.2).

    The integrator is ``analysis.integrator`` (design §10.2). ``record_state`` also stores the
    soil coordinates ``q_D``, ``q̇_D`` and the building velocities in ``extra`` (for energy
    checks). Raises :class:`ConvergenceError` naming the step and time if Newton–Raphson fails
    or the response is not finite.
    """
    t_start = _time.perf_counter()
    ug, g = _check_excitation(model, excitation)
    dt = float(excitation.dt)
    nt = excitation.time.size
    names = [b.name for b in model.buildings]
    bld = pack_buildings(model.buildings, model.platform_names)
    soil = model.soil
    order = "rigid" if soil is None else soil.kind
    an = model.config.analysis
    coef = newmark.integrator_coefficients(dt, an.integrator, an.rho_inf)
    b = _coupling(model, names, bld.nb)
    out = Records(*_allocate(nt, bld.nb, len(model.platform_names),
                             0 if soil is None else soil.size, record_state))
    run = _run_full if order == "full" else _run_dense
    stats = run(model, bld, b, ug, g, coef, out, progress)
    if stats[2] != status.OK:
        step = int(stats[3])
        what = ("did not converge in "
                f"{model.config.analysis.max_newton_iterations} Newton iterations"
                if stats[2] == status.NOT_CONVERGED else "gave a non-finite response")
        raise ConvergenceError(f"monolithic simulation ({order}): step {step} of {nt - 1} "
                               f"(t = {excitation.time[step]:.6g} s) {what}")
    return _result(model, bld, names, excitation, ug, out, stats, order, coef,
                   _time.perf_counter() - t_start)


def _allocate(nt: int, nb: int, n_plat: int, ns: int, record_state: bool) -> list[np.ndarray]:
    """The :class:`Records` arrays (state histories with rows only if ``record_state``)."""
    rows = nt if record_state else 0
    return [np.zeros((nt, nb)), np.zeros((nt, nb)), np.zeros((nt, nb)), np.zeros((nt, nb)),
            np.zeros((nt, 2 * n_plat)), np.zeros((rows, ns)), np.zeros((rows, ns)),
            np.zeros((rows, nb))]


def _coupling(model: SystemModel, names: list[str], nb: int) -> np.ndarray:
    """``B`` of all buildings stacked, ``nb × n_s`` (zero columns on a rigid base)."""
    if model.soil is None:
        return np.zeros((nb, 0))
    return np.ascontiguousarray(np.vstack([_dense(model.coupling[name]) for name in names]))


def _readout(model: SystemModel, ns: int) -> np.ndarray:
    """Platform readout rows ``[u_c(P1), φ_c(P1), u_c(P2), …]``, ``2 n_p × n_s``."""
    if ns == 0:
        return np.zeros((2 * len(model.platform_names), 0))
    return np.vstack([_dense(model.soil.readout[p]) for p in model.platform_names])


def _initial_state(ms: Any, load: np.ndarray, b: np.ndarray, bld: BuildingArrays,
                   ug0: np.ndarray, g0: np.ndarray) -> tuple[SoilState, BuildingState]:
    """At rest in coupled equilibrium: ``M_s q̈_D = −load·g``, ``q̈_b = −1 ü_g − B q̈_D``."""
    ns = b.shape[1]
    as0 = np.zeros(ns)
    if ns and np.any(g0):
        rhs = -load @ g0
        as0 = spla.spsolve(sp.csc_array(ms), rhs) if sp.issparse(ms) else np.linalg.solve(ms, rhs)
    st = building_state(bld.nb)
    st.a[:] = -ug0[bld.plat] - b @ as0
    return SoilState(np.zeros(ns), np.zeros(ns), as0), st


def _schur(bld: BuildingArrays, b: np.ndarray, gmat: np.ndarray,
           coef: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``M_b B`` and the constant part of the buildings' Schur complement (kernels module)."""
    ma0, a1 = coef[newmark.MA0], coef[newmark.A1]
    mbb = bld.m[:, None] * b
    slin = np.diag(ma0 * bld.m) + a1 * bld.c - ma0 * (mbb @ gmat)
    return np.ascontiguousarray(mbb), np.ascontiguousarray(slin)


def _run_dense(model: SystemModel, bld: BuildingArrays, b: np.ndarray, ug: np.ndarray,
               g: np.ndarray, coef: np.ndarray, out: Records, progress: Progress) -> np.ndarray:
    """Reduced (dense modal) soil or rigid base: the whole loop in :func:`kernels.run_reduced`."""
    soil = model.soil
    ns = b.shape[1]
    ma0, a1, af = coef[newmark.MA0], coef[newmark.A1], coef[newmark.AF]
    nt = ug.shape[0]
    kt = np.zeros((0, ns))
    if ns:
        ms = _dense(soil.mass)
        mbt = (bld.m[:, None] * b).T  # BᵀM, ns × nb
        mprime = ms + mbt @ b
        ks = _dense(soil.stiffness)
        lu = scipy.linalg.lu_factor(ma0 * mprime + a1 * _dense(soil.damping) + ks)
        load = _dense(soil.load)
        rhs = np.hstack([mprime, _dense(soil.damping), mbt, load])
        pt = scipy.linalg.lu_solve(lu, rhs).T
        gmat = ma0 * pt[2 * ns:2 * ns + bld.nb].T
        if af != 0.0:
            kt = -af * scipy.linalg.lu_solve(lu, ks).T
    else:
        ms = np.zeros((0, 0))
        load = np.zeros((0, 0))
        pt = np.zeros((bld.nb, 0))
        gmat = np.zeros((0, bld.nb))
    mbb, slin = _schur(bld, b, gmat, coef)
    cond = CondensedSoil(np.ascontiguousarray(pt), np.ascontiguousarray(gmat.T), mbb, b,
                         np.ascontiguousarray(_readout(model, ns)), np.ascontiguousarray(kt))
    ss, st = _initial_state(ms, load, b, bld, ug[0], g[0])
    out.a[0] = ug[0, bld.plat] + st.a + b @ ss.a
    scratch = DenseScratch(np.zeros(pt.shape[0]), np.zeros(ns), np.zeros(bld.nb),
                           np.zeros(len(model.platform_names)))
    stats = np.zeros(4, dtype=np.int64)
    an = model.config.analysis
    edges = np.linspace(0, nt - 1, min(_CHUNKS, max(nt - 1, 1)) + 1).astype(int)
    order = "rigid" if soil is None else "reduced"
    for n0, n1 in itertools.pairwise(edges):
        if progress is not None:
            progress(f"monolithic {order}: step {n0} of {nt - 1}", n0 / max(nt - 1, 1))
        interruptible(functools.partial(  # a stop ends the run between chunks (design §9.3)
            kernels.run_reduced, int(n0), int(n1), coef, an.newton_tolerance,
            an.max_newton_iterations, ug, g, cond, bld, slin, ss, st, scratch, stats, out))
        if stats[2] != status.OK:
            break
    if progress is not None and stats[2] == status.OK:
        progress(f"monolithic {order}: done", 1.0)
    return stats


def _run_full(model: SystemModel, bld: BuildingArrays, b: np.ndarray, ug: np.ndarray,
              g: np.ndarray, coef: np.ndarray, out: Records, progress: Progress) -> np.ndarray:
    """Full-order nodal soil: sparse LU of ``A_ss`` once, Python loop, compiled building step."""
    soil = model.soil
    ma0, a1, af = coef[newmark.MA0], coef[newmark.A1], coef[newmark.AF]
    bsp = sp.csr_array(b)
    ms = sp.csr_array(soil.mass)
    cs = sp.csr_array(soil.damping)
    ks = sp.csr_array(soil.stiffness)
    added = (bsp.T @ sp.diags_array(bld.m) @ bsp).tocsr()
    lu = spla.splu((ma0 * (ms + added) + a1 * cs + ks).tocsc())
    load = _dense(soil.load)
    mbt = (bld.m[:, None] * b).T
    gmat = np.ascontiguousarray(ma0 * lu.solve(np.asfortranarray(mbt)))
    mbb, slin = _schur(bld, b, gmat, coef)
    tread = _readout(model, soil.size)
    nt = ug.shape[0]
    ss, st = _initial_state(ms, load, b, bld, ug[0], g[0])
    us, vs, as_ = ss
    out.a[0] = ug[0, bld.plat] + st.a + b @ as_
    stats = np.zeros(4, dtype=np.int64)
    an = model.config.analysis
    tol, max_iter = an.newton_tolerance, an.max_newton_iterations
    every = max(1, (nt - 1) // _CHUNKS)
    for n in range(nt - 1):
        if n % every == 0:
            check_stop()  # a safe point for a stop signal (design §9.3)
            if progress is not None:
                progress(f"monolithic full: step {n} of {nt - 1}", n / (nt - 1))
        ug_eff = ug[n + 1] + af * ug[n]
        ws = newmark.mass_history(us, vs, as_, coef)
        wb = newmark.mass_history(st.u, st.v, st.a, coef) - ug_eff[bld.plat]
        zs = newmark.damping_history(us, vs, as_, coef)
        r = ms @ ws + cs @ zs - load @ (g[n + 1] + af * g[n]) + mbt @ (b @ ws + wb)
        if af != 0.0:
            r -= af * (ks @ us)
        y = lu.solve(r)
        soil_rhs = mbb @ (ws - ma0 * y)
        iterations, code = kernels.newton_buildings(soil_rhs, ug_eff, coef, tol, max_iter, bld,
                                                    slin, st)
        stats[0] += iterations
        stats[1] = max(stats[1], iterations)
        if code != status.OK:
            stats[2], stats[3] = code, n + 1
            break
        y -= gmat @ st.u
        vs, as_ = newmark.corrector(y, us, vs, as_, coef)
        us = y
        out.u[n + 1] = st.u
        out.a[n + 1] = ug[n + 1, bld.plat] + st.a + b @ as_
        out.drift[n + 1] = st.work[2]
        out.shear[n + 1] = st.work[3]
        out.plat[n + 1] = tread @ us
        if out.us.shape[0]:
            out.us[n + 1], out.vs[n + 1], out.vb[n + 1] = us, vs, st.v
    if progress is not None and stats[2] == status.OK:
        progress("monolithic full: done", 1.0)
    return stats


def _result(model: SystemModel, bld: BuildingArrays, names: list[str],
            excitation: ExcitationLike, ug: np.ndarray, out: Records, stats: np.ndarray,
            order: str, coef: np.ndarray, wall: float) -> SimulationResult:
    buildings = {
        name: BuildingHistory(
            displacement=out.u[:, s].copy(), acceleration=out.a[:, s].copy(),
            drift=out.drift[:, s].copy(), shear=out.shear[:, s].copy())
        for name, s in bld.slices(names)
    }
    extra: dict[str, tuple[tuple[str, ...], np.ndarray, dict[str, str]]] = {}
    if out.us.shape[0]:
        extra["soil_displacement"] = (("time", "soil_dof"), out.us,
                                      {"units": "m", "long_name": "soil coordinates q_D"})
        extra["soil_velocity"] = (("time", "soil_dof"), out.vs,
                                  {"units": "m/s", "long_name": "soil velocities"})
        for name, s in bld.slices(names):
            extra[f"{name}_velocity"] = (
                ("time", f"{name}_storey"), out.vb[:, s].copy(),
                {"units": "m/s", "long_name": f"{name} floor velocity relative to its base"})
    steps = max(excitation.time.size - 1, 1)
    meta = {
        "solver": "monolithic",
        "order": order,
        "integrator": f"{newmark.describe(coef)} + newton-raphson",
        "dt": float(excitation.dt),
        "soil_size": 0 if model.soil is None else int(model.soil.size),
        "newton_iterations_total": int(stats[0]),
        "newton_iterations_max": int(stats[1]),
        "newton_iterations_mean": float(stats[0]) / steps,
        "damping_reference": "relative",
        "wall_time_s": float(wall),
    }
    return SimulationResult(
        time=np.asarray(excitation.time, dtype=float),
        buildings=buildings,
        platform_names=list(model.platform_names),
        platform_translation=np.ascontiguousarray(out.plat[:, 0::2]),
        platform_rocking=np.ascontiguousarray(out.plat[:, 1::2]),
        ground_acceleration=ug,
        extra=extra,
        meta=meta,
    )
