"""The partitioned real-time test loop (paper §2.4 Eq. 8–10, §3.4 steps 1–4; design §2.5).

One step ``k`` of the loop, at ``t_k``::

    1. table  ← c_k = ü_g1(t_k) + ü_c1 + r_1,  r_1 = K[φ̈_c1]  (soil output of step k−1: the lag)
    2. lab    → a_1 measured (absolute floor accelerations of the physical building S1)
               a_1 += h φ̈_c1 − r_1                     (rocking-equivalence correction §2.7)
    3. S2     ← base ü_g2(t_k) + ü_c2 + h φ̈_c2, one Newmark–Newton step → a_2   (Eq. 9–10)
    4. soil   ← u_k = [g(t_k), V_p, Mot_p per platform], V = Σ m a, Mot = Σ m h a  (Eq. 8)
               exact FOH state-space step x_{k−1} → x_k, output ü_c, φ̈_c at t_k
    5. c_{k+1} from step 1, extrapolated by the estimated delay (compensation)

Couplings (design §2.5):

- ``paper`` — Eq. 8 as written: the soil (``M* = I``) is loaded by the buildings' *absolute*
  accelerations, whose rigid-body part ``B_j q̈_D`` is one step old: an explicit added mass,
  stable only while ``Σ B_jᵀ M_j B_j`` is small against the soil's modal mass;
- ``stabilised`` — nothing known is lagged: a linear model of the physical building (its
  configured masses, damping and initial stiffness) is solved *with* the soil, as in the
  monolithic equations (its storeys join the soil's state, :class:`AttachedBuilding`), and
  only what the specimen does beyond that model enters the load one step late — the
  measured absolute accelerations less the model's own under the base motion that was
  commanded (:class:`PhysicalModel`, the same Newmark step as the specimen's). The numerical
  buildings are solved with the soil in one Newton iteration on ``[q_j, ü_c, φ̈_c]`` (the
  soil's FOH output is affine in the step's input, ``y_k = y_pre + E u_k``). In the rigid
  limit the model is the rigid-body added mass ``B_Pᵀ M_P B_P`` on the soil's left-hand side.

:func:`spectral_radius` gives the radius of the linearised coupled step (elastic buildings,
ideal lab) for either coupling; :class:`PartitionedTest` refuses a loop whose radius exceeds
one unless told otherwise. The per-step work is one compiled kernel (:func:`loop_step`),
specialised at build time on the soil's and the compensator's kernels and cached on disk
(:mod:`rtdst.realtime.specialise`), over arrays allocated once.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal, NamedTuple

import numpy as np
from numba import njit, typeof
from numba.core import types
from numba.experimental import structref
from scipy import signal

from rtdst.branch.model import SystemModel
from rtdst.config.schema import Compensation, ModelUpdating
from rtdst.host.memory import prefaulted
from rtdst.interrupts import check_stop, interruptible
from rtdst.lab.base import (
    Lab,
    LabSetup,
    TableLimits,
    first_nonfinite,
    limit_check,
    validate_measurement,
)
from rtdst.lab.stopping import LabStop
from rtdst.lab.virtual import ROCK_SLOT, virtual_lab_step
from rtdst.motion import Excitation
from rtdst.realtime.compensation import Compensator, CompensatorContext, build_compensator
from rtdst.realtime.compensation.none import passthrough_kernel
from rtdst.realtime.rocking import (
    Equivalence,
    ReadingCorrection,
    RockingEquivalence,
    correction_step,
    rocking_step,
)
from rtdst.realtime.soil_step import DENSE_KERNELS, AttachedBuilding, SoilStateSpace
from rtdst.realtime.specialise import specialise
from rtdst.realtime.updating import (
    Follower,
    UkfArrays,
    make_follower,
    make_ukf,
    parameter_names,
    updating_step,
)
from rtdst.solvers import newmark
from rtdst.solvers.bundles import building_state, pack_buildings
from rtdst.solvers.kernels import (
    add_storey_tangent,
    add_update,
    newton_buildings,
    solve_dense,
    storey_forces,
)
from rtdst.status import NOT_CONVERGED, NOT_FINITE, OK, describe
from rtdst.substructures.building import ShearBuilding

Coupling = Literal["paper", "stabilised"]

# slots of the parameter vector
_TOL, _MAXIT, _EXACT, _STAB, _PHYS = range(5)
_NPAR = 5
# fixed record columns; per-platform and per-floor blocks follow (see PartitionedTest.columns)
FIXED_COLUMNS = ("desired", "sent", "achieved", "delay", "gain", "iterations")
_DESIRED, _SENT, _ACHIEVED, _DELAY, _GAIN, _ITERS = range(6)
_NFIXED = len(FIXED_COLUMNS)


class LoopUnstable(RuntimeError):
    """The coupled step's spectral radius exceeds one (design §2.5)."""


def nominal_model(model: SystemModel, physical: str) -> AttachedBuilding:
    """The physical building as configured, linear (initial stiffness): the model the
    ``stabilised`` coupling solves with the soil (design §2.5)."""
    b = model.building(physical)
    return AttachedBuilding(b.platform, model.coupling[b.name], b.masses, b.damping_matrix,
                            b.stiffness_matrix)


def soil_state_space(model: SystemModel, coupling: Coupling, dt: float, physical: str,
                     excitation: Excitation | None = None) -> SoilStateSpace:
    """Eq. 8 as an exact FOH state-space model; ``stabilised`` solves the physical
    building's linear model with the soil (inputs: the load groups, its record where no
    group of ``excitation`` is the same, then ``V, Mot`` per platform; the numerical
    buildings are solved with the soil in the loop)."""
    if coupling != "stabilised":
        return SoilStateSpace.for_branch(model.soil, model.platform_names, dt)
    group = None if excitation is None else _ground_group(model, excitation, physical)
    return SoilStateSpace.for_branch(model.soil, model.platform_names, dt,
                                     building=nominal_model(model, physical),
                                     ground_group=group)


def _ground_group(model: SystemModel, excitation: Excitation, physical: str) -> int | None:
    """The soil load group whose acceleration is the physical building's record, if any."""
    p = model.platform_names.index(model.building(physical).platform)
    record = excitation.platform[:, p]
    for i in range(excitation.soil.shape[1]):
        if np.array_equal(excitation.soil[:, i], record):
            return i
    return None


def soil_loads(model: SystemModel, excitation: Excitation, coupling: Coupling,
               physical: str) -> np.ndarray:
    """The soil model's load-group inputs per step: the soil's groups, and for
    ``stabilised`` the physical building's record after them where no group is the same
    (:func:`soil_state_space`)."""
    if coupling != "stabilised" or _ground_group(model, excitation, physical) is not None:
        return np.ascontiguousarray(excitation.soil)
    p = model.platform_names.index(model.building(physical).platform)
    return np.ascontiguousarray(np.column_stack([excitation.soil, excitation.platform[:, p]]))


# --------------------------------------------------------------------------- stability
def spectral_radius(model: SystemModel, coupling: Coupling, dt: float,
                    physical: str | None = None, exact_rocking: bool = False,
                    specimen: ShearBuilding | None = None,
                    residual_lowpass: float = 0.0) -> float:
    """Spectral radius of the linearised partitioned step (elastic buildings, ideal lab).

    The loop state ``[x_soil, u_{k−1}, (ü_c, φ̈_c)_{k−1}, (q, q̇, q̈)_j, (q, q̇, q̈)_model]``
    (and, with ``residual_lowpass``, the residual filter's states per floor, design §13.5.3)
    maps linearly onto itself over one step with no ground motion; its largest eigenvalue
    modulus decides stability (> 1: the test diverges). ``specimen`` is the physical
    building as it is (linear; default: as configured) where it differs from the model the
    ``stabilised`` coupling solves with the soil (a mismatch, a yielded tangent). The table
    carries the paper's ``κ φ̈`` here: the states of a filtered rocking equivalence (design
    §2.7) are not part of the map.
    """
    ss = soil_state_space(model, coupling, dt, physical or "")
    phi, g0, g1, c_out, d_out = ss.discrete_matrices()
    ns2, n_in, n_out = phi.shape[0], g0.shape[1], c_out.shape[0]
    npl = len(model.platform_names)
    kgrp = n_in - 2 * npl
    coef = newmark.coefficients(dt)  # the loop's numerical buildings: average acceleration

    def step_map(b: ShearBuilding) -> tuple[np.ndarray, np.ndarray]:
        return newmark.linear_step_map(np.diag(b.masses), b.damping_matrix,
                                       b.stiffness_matrix, coef)[:2]

    actual = [specimen if specimen is not None and b.name == physical else b
              for b in model.buildings]
    maps = [step_map(b) for b in actual]
    implicit = coupling == "stabilised"
    nominal = model.building(physical) if implicit and physical else None
    nominal_map = step_map(nominal) if nominal is not None else None
    # the residual's low-pass as a discrete state space x ← A x + B r, out C x + D r
    fa, fb, fc, fd = signal.zpk2ss(*signal.sos2zpk(residual_filter(residual_lowpass, dt)))
    nf = fa.shape[0] if nominal is not None and residual_lowpass > 0.0 else 0
    sizes = [ns2, n_in, 2 * npl] + [3 * b.n for b in model.buildings] + (
        [3 * nominal.n, nf * nominal.n] if nominal is not None else [])
    offs = np.concatenate([[0], np.cumsum(sizes)])
    dim = int(offs[-1])

    def buildings(s: np.ndarray, lag: np.ndarray, now: np.ndarray, out: np.ndarray
                  ) -> np.ndarray:
        """Building steps and the soil input; numerical ones see ``now`` if implicit."""
        u = np.zeros(n_in)
        for j, (b, (a_map, e_map)) in enumerate(zip(actual, maps, strict=True)):
            p = model.platform_names.index(b.platform)
            is_phys = b.name == physical
            seen = now if implicit and not is_phys else lag
            rigid = seen[p, 0] + b.heights * seen[p, 1]
            if is_phys and not exact_rocking:
                base = np.full(b.n, seen[p, 0] + b.kappa * seen[p, 1])
            else:
                base = rigid
            z = a_map @ s[offs[3 + j]:offs[4 + j]] + e_map @ base
            out[offs[3 + j]:offs[4 + j]] = z
            acc = base + z[2 * b.n:]
            if implicit and is_phys:  # less the model's response to the same base
                m_map, m_load = nominal_map
                zm = m_map @ s[offs[-3]:offs[-2]] + m_load @ base
                out[offs[-3]:offs[-2]] = zm
                acc = acc - base - zm[2 * b.n:]
                if nf:  # the residual's low-pass
                    xf = s[offs[-2]:offs[-1]].reshape(nf, b.n)
                    out[offs[-2]:offs[-1]] = (fa @ xf + fb @ acc[None, :]).ravel()
                    acc = (fc @ xf).ravel() + fd[0, 0] * acc
            elif is_phys and not exact_rocking:
                acc = acc + (b.heights - b.kappa) * seen[p, 1]
            u[kgrp + 2 * p] += b.masses @ acc
            u[kgrp + 2 * p + 1] += (b.masses * b.heights) @ acc
        return u

    def step(s: np.ndarray) -> np.ndarray:
        x, u_prev, lag = s[:ns2], s[ns2:ns2 + n_in], s[offs[2]:offs[3]].reshape(npl, 2)
        out = np.zeros(dim)
        x_pre = phi @ x + g0 @ u_prev
        y_pre = c_out[n_out // 2:] @ x_pre
        e_acc = (c_out @ g1 + d_out)[n_out // 2:]
        # y_acc = y_pre + E u(y_acc): affine in y_acc; solve (I − E U) y = y_pre + E u0
        u0 = buildings(s, lag, np.zeros((npl, 2)), out)
        if implicit:
            cols = [buildings(s, lag, e.reshape(npl, 2), out) - u0 for e in np.eye(2 * npl)]
            umat = np.column_stack(cols)
            y_acc = np.linalg.solve(np.eye(2 * npl) - e_acc @ umat, y_pre + e_acc @ u0)
            u = buildings(s, lag, y_acc.reshape(npl, 2), out)
        else:
            u = u0
        x_new = x_pre + g1 @ u
        y = c_out @ x_new + d_out @ u
        out[:ns2] = x_new
        out[ns2:ns2 + n_in] = u
        out[offs[2]:offs[3]] = y[n_out // 2:]
        return out

    g = np.column_stack([step(col) for col in np.eye(dim)])
    return float(np.abs(np.linalg.eigvals(g)).max())


def residual_filter(corner: float, dt: float) -> np.ndarray:
    """Second-order sections of the low-pass on the ``stabilised`` coupling's residual
    (measured less model floor accelerations, design §13.5.3): a 2nd-order Butterworth at
    ``corner`` Hz, unit gain at 0 Hz; one pass-through section for ``corner = 0``."""
    if corner <= 0.0:
        return np.array([[1.0, 0.0, 0.0, 1.0, 0.0, 0.0]])
    nyquist = 0.5 / dt
    if corner >= nyquist:
        raise ValueError(f"test.residual_lowpass = {corner:g} Hz must lie below the loop's "
                         f"Nyquist frequency {nyquist:g} Hz")
    return np.ascontiguousarray(signal.butter(2, corner, fs=1.0 / dt, output="sos"))


class LoopLive(NamedTuple):
    """The loop's live arrays: soil ``state``, soil input of the last and this step
    (``u_prev``, ``u_now``), soil output ``y``, each platform's last ``(ü_c, φ̈_c)`` (``lag``),
    ``cmd`` = (command to send, desired command, rocking acceleration φ̈, its equivalent
    translation ``r = K[φ̈]``), the rocking equivalence's sections and state and its reading
    correction (:mod:`rtdst.realtime.rocking`), and scratch."""

    state: np.ndarray
    u_prev: np.ndarray
    u_now: np.ndarray
    y: np.ndarray
    lag: np.ndarray
    cmd: np.ndarray
    ypre: np.ndarray
    uknown: np.ndarray
    soil_rhs: np.ndarray
    zero_ug: np.ndarray
    rock_sos: np.ndarray
    rock_state: np.ndarray
    rock_corr: ReadingCorrection


class PhysicalModel(NamedTuple):
    """The ``stabilised`` coupling's linear model of the physical building under the base
    motion commanded to the specimen (design §2.5): one Newmark step ``z ← step z + load ·
    base`` of ``z = [q, q̇, q̈]`` (:func:`rtdst.solvers.newmark.linear_step_map`, the
    specimen's own integrator), ``work`` scratch, and the low-pass on the measured-less-model
    residual (``sos`` sections, ``zf`` per-floor state ``n × sections × 2``; one pass-through
    section when off, design §13.5.3)."""

    step: np.ndarray
    load: np.ndarray
    z: np.ndarray
    work: np.ndarray
    sos: np.ndarray
    zf: np.ndarray


class CoupledScratch(NamedTuple):
    """The stabilised coupling's Newton on ``[q_j, ü_c, φ̈_c]``: the soil's output matrix
    ``e_out`` (``y = y_pre + E u``), the Jacobian, the right-hand side and the trial
    platform accelerations."""

    e_out: np.ndarray
    jac: np.ndarray
    zvec: np.ndarray
    yacc: np.ndarray


#: the loop kernel's bundles, in the order of :class:`LoopFrame`'s fields
LOOP_FIELDS = ("par", "coef", "ug", "g", "soil", "live", "phys_m", "phys_h", "spec", "b", "slin",
               "bstate", "imp", "comp", "rec")


@structref.register
class LoopFrameType(types.StructRef):
    """numba type of a :class:`LoopFrame`."""


class LoopFrame(structref.StructRefProxy):
    """Every argument of the loop kernel after ``(k, meas)`` in one object (fields
    :data:`LOOP_FIELDS`: parameters, Newmark coefficients, excitation, soil arrays,
    :class:`LoopLive`, the physical building's masses, heights and :class:`PhysicalModel`,
    the numerical buildings' :class:`~rtdst.solvers.bundles.BuildingArrays`, linear Newton
    matrix and :class:`~rtdst.solvers.bundles.BuildingState`, :class:`CoupledScratch`, the
    compensator's arrays, the record). A call from Python unboxes this one reference instead
    of every array of the bundles (design §10.7); the kernel reads the bundles as fields."""


structref.define_proxy(LoopFrame, LoopFrameType, list(LOOP_FIELDS))


@njit(cache=True)
def new_loop_frame(par, coef, ug, g, soil, live, phys_m, phys_h, spec, b, slin, bstate, imp,
                   comp, rec):
    """A :class:`LoopFrame` of the bundles (in the order of :data:`LOOP_FIELDS`), by a
    compiled constructor numba caches on disk: ``LoopFrame(...)`` from Python compiles one in
    every process, seconds for this many arrays (design §10.7)."""
    return LoopFrame(par, coef, ug, g, soil, live, phys_m, phys_h, spec, b, slin, bstate, imp,
                     comp, rec)


@njit(cache=True, nogil=True, inline="always")
def _coupled_residual(k, coef, ug, live, kgrp, b, st, imp):
    """Residuals of the stabilised Newton at the trial ``(q, y_acc)`` into ``imp.zvec``;
    ``live.u_now`` ← the soil input they imply. Returns (max building residual, its scale,
    max soil-output residual, its scale)."""
    u_now, uknown, ypre = live.u_now, live.uknown, live.ypre
    e_out, zvec, yacc = imp.e_out, imp.zvec, imp.yacc
    work = st.work
    u, tangent, ptrial, fint, qdd, qd = work[0], work[4], work[5], work[6], work[7], work[8]
    nb = b.m.size
    ny = yacc.size
    storey_forces(u, b.start, b.k1, b.fy, b.alpha, st.plastic, work[2], work[3], tangent,
                  ptrial, fint)
    for i in range(nb):
        qd[i], qdd[i] = newmark.corrector(u[i], st.u[i], st.v[i], st.a[i], coef)
    for j in range(u_now.size):
        u_now[j] = uknown[j]
    rmax = 0.0
    scale = 0.0
    for i in range(nb):
        p = b.plat[i]
        base = ug[k, p] + yacc[2 * p] + b.h[i] * yacc[2 * p + 1]
        inertia = b.m[i] * (base + qdd[i])
        u_now[kgrp + 2 * p] += inertia
        u_now[kgrp + 2 * p + 1] += inertia * b.h[i]
        damp = 0.0
        for j in range(nb):
            damp += b.c[i, j] * qd[j]
        res = inertia + damp + fint[i]
        zvec[i] = -res
        rmax = max(rmax, abs(res))
        scale = max(scale, abs(inertia), abs(damp), abs(fint[i]))
    ymax = 0.0
    yscale = 0.0
    for r in range(ny):
        val = ypre[ny + r]
        size = abs(val)  # the terms' own magnitude: the residual's round-off floor
        for j in range(u_now.size):
            term = e_out[ny + r, j] * u_now[j]
            val += term
            size += abs(term)
        res = yacc[r] - val
        zvec[nb + r] = -res
        ymax = max(ymax, abs(res))
        yscale = max(yscale, size, abs(yacc[r]))
    return rmax, scale, ymax, yscale


@njit(cache=True, nogil=True, inline="always")
def _coupled_jacobian(coef, kgrp, b, st, imp):
    """The stabilised Newton's Jacobian in ``b``'s storeys and the platforms' outputs."""
    e_out, jac = imp.e_out, imp.jac
    ma0, a1 = coef[newmark.MA0], coef[newmark.A1]
    nb = b.m.size
    ny = imp.yacc.size
    n = nb + ny
    for i in range(n):
        for j in range(n):
            jac[i, j] = 0.0
    for i in range(nb):
        for j in range(nb):
            jac[i, j] = a1 * b.c[i, j]
        jac[i, i] += ma0 * b.m[i]
    add_storey_tangent(jac, st.work[4], b.start)
    for r in range(ny):
        jac[nb + r, nb + r] = 1.0
    for i in range(nb):
        p = b.plat[i]
        m, h = b.m[i], b.h[i]
        jac[i, nb + 2 * p] = m
        jac[i, nb + 2 * p + 1] = m * h
        for r in range(ny):
            e0 = e_out[ny + r, kgrp + 2 * p]
            e1 = e_out[ny + r, kgrp + 2 * p + 1]
            jac[nb + r, i] = -ma0 * m * (e0 + e1 * h)
            jac[nb + r, nb + 2 * p] -= m * (e0 + e1 * h)
            jac[nb + r, nb + 2 * p + 1] -= m * h * (e0 + e1 * h)


@njit(cache=True, nogil=True, inline="always")
def _implicit_buildings_and_soil(k, par, coef, ug, live, kgrp, b, st, imp):
    """Numerical buildings and the soil's platform accelerations at ``t_k`` together.

    Unknowns ``z = [q (numerical floors), ü_c, φ̈_c per platform]``; equations: Newmark on
    each floor, ``m q̈ + (C q̇)_i + f_i(q) + m (ü_g + ü_c + h φ̈_c) = 0``, and the soil's
    output, affine in the step's input, ``y_acc = y_pre + E u(z)`` (the buildings' base shear
    and moment from their absolute accelerations). ``live.u_now`` holds the known inputs on
    entry (load groups, physical building) and the full input on return. Returns
    ``(iterations, status)``.
    """
    tol = par[_TOL]
    maxit = int(par[_MAXIT])
    u = st.work[0]
    nb = b.m.size
    ny = imp.yacc.size
    for j in range(live.u_now.size):
        live.uknown[j] = live.u_now[j]
    for i in range(nb):
        u[i] = newmark.predictor(st.u[i], st.v[i], st.a[i], coef)
    for r in range(ny):
        imp.yacc[r] = live.ypre[ny + r]
    iters = 0
    step_small = False
    while True:
        rmax, scale, ymax, yscale = _coupled_residual(k, coef, ug, live, kgrp, b, st, imp)
        if not (np.isfinite(rmax) and np.isfinite(ymax)):
            return iters, NOT_FINITE
        if rmax <= tol * scale and ymax <= tol * yscale:
            break
        if iters > 0 and step_small:  # the last update was at rounding level
            break
        if iters >= maxit:
            return iters, NOT_CONVERGED
        _coupled_jacobian(coef, kgrp, b, st, imp)
        solve_dense(imp.jac, imp.zvec)
        small_u = add_update(u, imp.zvec, 0)
        step_small = add_update(imp.yacc, imp.zvec, nb) and small_u
        iters += 1
    work = st.work
    for i in range(nb):
        st.u[i] = u[i]
        st.v[i] = work[8, i]
        st.a[i] = work[7, i]
        st.plastic[i] = work[5, i]
    return iters, OK


# --------------------------------------------------------------------------- the kernel
@njit(cache=True, nogil=True, inline="always")
def _model_response(k, par, ug, lag, rock, phys_h, spec):
    """The physical building's model one step on the base motion commanded to the specimen,
    ``ü_g + ü_c + r`` with the table's rocking stand-in ``r = K[φ̈_c]`` (``h φ̈_c`` where
    the lab applies the rocking), from the platform's accelerations of step ``k−1``;
    ``spec.work[:n]`` ← its absolute floor accelerations. At ``k = 0`` it starts at rest
    (``q̈ = −base``)."""
    step, load, z, work = spec.step, spec.load, spec.z, spec.work
    n = phys_h.size
    pp = int(par[_PHYS])
    for i in range(n):
        rocking = phys_h[i] * lag[pp, 1] if par[_EXACT] != 0.0 else rock
        work[i] = ug[k, pp] + lag[pp, 0] + rocking
    if k == 0:
        for i in range(3 * n):
            z[i] = 0.0
        for i in range(n):
            z[2 * n + i] = -work[i]
    else:
        for r in range(3 * n):
            acc = 0.0
            for c in range(3 * n):
                acc += step[r, c] * z[c]
            for c in range(n):
                acc += load[r, c] * work[c]
            work[n + r] = acc
        for r in range(3 * n):
            z[r] = work[n + r]
    for i in range(n):
        work[i] += z[2 * n + i]


@njit(cache=True, nogil=True, inline="always")
def _physical_building(k, meas, par, ug, g, live, phys_m, phys_h, spec, row, col):
    """Step 2: the soil input of step ``k`` from the load groups and the physical building's
    measured floor accelerations, corrected for the rocking equivalence (design §2.7): the
    table carried ``r = K[φ̈]`` (``live.cmd[3]``) where floor i should feel ``h_i φ̈`` (or
    the model's dynamic correction, ``first_storey``); ``stabilised``: the measured less its
    model's under the same commanded base (the model, solved with the soil, carries the
    rocking itself), low-passed (design §13.5.3)."""
    u_now, lag, rock = live.u_now, live.lag, live.cmd[3]
    n_p = phys_m.size
    kgrp = g.shape[1]
    pp = int(par[_PHYS])
    stab = par[_STAB] != 0.0
    if stab:
        _model_response(k, par, ug, lag, rock, phys_h, spec)
    corr = live.rock_corr
    dynamic = corr.x.size > 0 and par[_EXACT] == 0.0
    if dynamic:
        correction_step(corr, lag[pp, 1])
    for j in range(u_now.size):
        u_now[j] = 0.0
    for j in range(kgrp):
        u_now[j] = g[k, j]
    for i in range(n_p):
        a = meas[i]
        row[col + i] = a
        if dynamic:
            a += corr.out[i]
        elif par[_EXACT] == 0.0:
            a += phys_h[i] * lag[pp, 1] - rock
        row[col + n_p + i] = a
        row[col + 2 * n_p + i] = meas[n_p + 3 + i]
        if stab:
            a = rocking_step(spec.sos, spec.zf[i], meas[i] - spec.work[i])
        u_now[kgrp + 2 * pp] += phys_m[i] * a
        u_now[kgrp + 2 * pp + 1] += phys_m[i] * phys_h[i] * a


@njit(cache=True, nogil=True, inline="always")
def _lagged_buildings(k, par, coef, ug, kgrp, live, b, slin, st, row, col):
    """Step 3 (``paper`` coupling): the numerical buildings on the platforms' accelerations
    of step ``k−1``, Newmark–Newton; their base shear and moment join the soil input.
    Returns ``(iterations, status)``."""
    lag, u_now, soil_rhs = live.lag, live.u_now, live.soil_rhs
    nb = b.m.size
    iters = 0
    if nb == 0:
        return iters, OK
    for i in range(nb):
        p = b.plat[i]
        soil_rhs[i] = -b.m[i] * (ug[k, p] + lag[p, 0] + b.h[i] * lag[p, 1])
    if k == 0:
        for i in range(nb):
            st.a[i] = soil_rhs[i] / b.m[i]
    else:
        iters, code = newton_buildings(soil_rhs, live.zero_ug, coef, par[_TOL],
                                       int(par[_MAXIT]), b, slin, st)
        if code != OK:
            return iters, code
    for i in range(nb):
        p = b.plat[i]
        a = ug[k, p] + lag[p, 0] + b.h[i] * lag[p, 1] + st.a[i]
        row[col + i] = st.u[i]
        row[col + nb + i] = a
        row[col + 2 * nb + i] = st.work[2, i] if k > 0 else 0.0
        row[col + 3 * nb + i] = st.work[3, i] if k > 0 else 0.0
        u_now[kgrp + 2 * p] += b.m[i] * a
        u_now[kgrp + 2 * p + 1] += b.m[i] * b.h[i] * a
    return iters, OK


@njit(cache=True, nogil=True, inline="always")
def _record_coupled_buildings(k, ug, npl, live, b, st, row, col):
    """The numerical buildings' histories after the stabilised step (absolute accelerations
    on the platforms' accelerations of this step)."""
    y = live.y
    nb = b.m.size
    for i in range(nb):
        p = b.plat[i]
        row[col + i] = st.u[i]
        row[col + nb + i] = ug[k, p] + y[2 * npl + 2 * p] + b.h[i] * y[2 * npl + 2 * p + 1] \
            + st.a[i]
        row[col + 2 * nb + i] = st.work[2, i]
        row[col + 3 * nb + i] = st.work[3, i]


@njit(cache=True, nogil=True, inline="always")
def _record_soil(kgrp, live, row) -> bool:
    """Step 4's outputs: platform motion and coupling forces recorded, ``lag`` ← this step's
    platform accelerations, ``u_prev`` ← ``u_now``; False if an output is not finite."""
    lag, y, u_now = live.lag, live.y, live.u_now
    npl = lag.shape[0]
    finite = True
    for p in range(npl):
        lag[p, 0] = y[2 * npl + 2 * p]
        lag[p, 1] = y[2 * npl + 2 * p + 1]
        row[_NFIXED + 2 * p] = y[2 * p]
        row[_NFIXED + 2 * p + 1] = y[2 * p + 1]
        row[_NFIXED + 2 * npl + 2 * p] = lag[p, 0]
        row[_NFIXED + 2 * npl + 2 * p + 1] = lag[p, 1]
        row[_NFIXED + 4 * npl + 2 * p] = u_now[kgrp + 2 * p]
        row[_NFIXED + 4 * npl + 2 * p + 1] = u_now[kgrp + 2 * p + 1]
        finite = finite and np.isfinite(lag[p, 0]) and np.isfinite(lag[p, 1])
    for j in range(u_now.size):
        live.u_prev[j] = u_now[j]
    return finite


# The kernels the loop step is built around (design §10.3): placeholders, bound per test by
# :func:`~rtdst.realtime.specialise.specialise` (these defaults: the dense soil, no compensation).
soil_step, soil_propagate, soil_complete, soil_output = DENSE_KERNELS
compensate = passthrough_kernel


@njit(cache=True, nogil=True)
def loop_step(k, meas, frame):
    """Steps 2–5 of the loop at step ``k`` (module docstring) on a :class:`LoopFrame`;
    returns a status code. A template: each test runs it specialised on its soil's and
    compensator's kernels (:func:`~rtdst.realtime.specialise.specialise`, design §10.3)."""
    par, coef, ug, g, soil_arrays = frame.par, frame.coef, frame.ug, frame.g, frame.soil
    live, phys_m, phys_h, spec = frame.live, frame.phys_m, frame.phys_h, frame.spec
    b, slin = frame.b, frame.slin
    st, imp, comp, rec = frame.bstate, frame.imp, frame.comp, frame.rec
    npl = live.lag.shape[0]
    kgrp = g.shape[1]
    row = rec[k]
    cmd, lag = live.cmd, live.lag
    col = _NFIXED + 6 * npl
    _physical_building(k, meas, par, ug, g, live, phys_m, phys_h, spec, row, col)
    col += 3 * phys_m.size
    if par[_STAB] != 0.0 and k > 0:
        # 3+4 solved together: numerical buildings and the soil's output at t_k
        soil_propagate(*soil_arrays, live.state, live.u_prev, live.ypre)
        iters, code = _implicit_buildings_and_soil(k, par, coef, ug, live, kgrp, b, st, imp)
        if code != OK:
            return code
        soil_complete(*soil_arrays, live.state, live.u_now, live.ypre, live.y)
        _record_coupled_buildings(k, ug, npl, live, b, st, row, col)
    else:
        iters, code = _lagged_buildings(k, par, coef, ug, kgrp, live, b, slin, st, row, col)
        if code != OK:
            return code
        # 4. the soil (Eq. 8): exact FOH step to t_k, outputs at t_k
        if k == 0:
            soil_output(*soil_arrays, live.state, live.u_now, live.y)
        else:
            soil_step(*soil_arrays, live.state, live.u_prev, live.u_now, live.y)
    finite = _record_soil(kgrp, live, row)
    # 5. the next table command ü_g1 + ü_c + K[φ̈_c], compensated from what was sent at
    # k and what the table achieved (the last step only updates the estimates)
    pp = int(par[_PHYS])
    achieved = meas[phys_m.size]
    sent = cmd[0]
    last = k + 1 >= ug.shape[0]
    cmd[3] = rocking_step(live.rock_sos, live.rock_state, lag[pp, 1])
    if not last:
        cmd[1] = ug[k + 1, pp] + lag[pp, 0] + cmd[3]
        cmd[2] = lag[pp, 1]
    command = compensate(k, cmd[1], achieved, sent, comp)
    if not last:
        cmd[0] = command
        finite = finite and np.isfinite(command)
        rec[k + 1, _DESIRED] = cmd[1]
    diag = comp[0]
    row[_SENT] = sent
    row[_ACHIEVED] = achieved
    row[_DELAY] = diag[0]
    row[_GAIN] = diag[1]
    row[_ITERS] = iters
    return OK if finite else NOT_FINITE


#: the in-process lab's bundle of the whole step, in the order of :class:`LabFrame`'s fields
LAB_FIELDS = ("lab", "limits", "ref", "par", "stage", "shear", "shear_rec", "truth_rec")
# slots of LabFrame.par: loop step, the lab applies the rocking
_L_DT, _L_EXACT = range(2)
#: where :func:`whole_step` stopped (``LabFrame.stage[0]``): the command's check, the lab's
#: step, the measurement's check, the loop kernel
AT_COMMAND, AT_LAB, AT_MEASUREMENT, AT_LOOP = range(1, 5)


@structref.register
class LabFrameType(types.StructRef):
    """numba type of a :class:`LabFrame`."""


class LabFrame(structref.StructRefProxy):
    """What the whole step needs of an in-process lab (fields :data:`LAB_FIELDS`): its kernel
    arrays, limits and reference motion (:attr:`~rtdst.lab.virtual.VirtualLab.controller_args`),
    ``par`` (loop step, rocking applied), ``stage`` where the step stopped, its storey shears
    and the records of them and of the true table acceleration."""


structref.define_proxy(LabFrame, LabFrameType, list(LAB_FIELDS))


@njit(cache=True)
def new_lab_frame(lab, limits, ref, par, stage, shear, shear_rec, truth_rec):
    """A :class:`LabFrame` by a compiled constructor numba caches (as :func:`new_loop_frame`)."""
    return LabFrame(lab, limits, ref, par, stage, shear, shear_rec, truth_rec)


@njit(cache=True, nogil=True)
def whole_step(k, frame, lab):
    """One loop step with an in-process lab, one compiled call: the command (and rocking)
    checked and sent as :meth:`Lab.command <rtdst.lab.base.Lab.command>` does, the lab's
    step, the measurement checked, :func:`loop_step`, the lab's storey shears and true table
    acceleration recorded. Returns a status code, ``lab.stage[0]`` where it was returned."""
    cmd = frame.live.cmd
    arrays = lab.lab
    c = cmd[0]
    if lab.par[_L_EXACT] != 0.0:
        arrays.sc[ROCK_SLOT] = cmd[2]
    lab.stage[0] = AT_COMMAND
    if not np.isfinite(c):
        return NOT_FINITE
    code = limit_check(lab.limits, lab.ref, c, lab.par[_L_DT], k == 0)
    if code != OK:
        return code
    lab.stage[0] = AT_LAB
    code = virtual_lab_step(arrays, c)
    if code != OK:
        return code
    meas = arrays.meas
    lab.stage[0] = AT_MEASUREMENT
    if first_nonfinite(meas) >= 0:
        return NOT_FINITE
    lab.stage[0] = AT_LOOP
    code = loop_step(k, meas, frame)
    shear, rec = lab.shear, lab.shear_rec
    for i in range(shear.size):
        rec[k, i] = shear[i]
    lab.truth_rec[k] = arrays.truth[frame.phys_m.size]  # the table's true acceleration
    return code


@dataclass
class Columns:
    """Where each history lives in the record array ``rec`` (``n_steps × n_columns``)."""

    platforms: int
    physical: int
    numerical: int

    def block(self, name: str) -> slice:
        """Columns of one history: per platform (``translation``, ``rocking``; interleaved
        pairs ``platform_acc`` = (ü_c, φ̈_c), ``coupling`` = (V, Mot)) or per floor."""
        npl = self.platforms
        if name in ("translation", "rocking"):
            first = _NFIXED + (name == "rocking")
            return slice(first, _NFIXED + 2 * npl, 2)
        sizes = [("platform_acc", 2 * npl), ("coupling", 2 * npl),
                 ("phys_measured", self.physical), ("phys_corrected", self.physical),
                 ("phys_displacement", self.physical), ("num_displacement", self.numerical),
                 ("num_acceleration", self.numerical), ("num_drift", self.numerical),
                 ("num_shear", self.numerical)]
        base = _NFIXED + 2 * npl
        for key, size in sizes:
            if key == name:
                return slice(base, base + size)
            base += size
        raise KeyError(name)

    @staticmethod
    def fixed(name: str) -> int:
        """Column of a per-step scalar: ``desired`` (table command before compensation),
        ``sent``, ``achieved`` (table acceleration), ``delay`` and ``gain`` (the
        compensator's estimates), ``iterations`` (Newton, numerical buildings)."""
        return FIXED_COLUMNS.index(name)

    @property
    def total(self) -> int:
        return _NFIXED + 6 * self.platforms + 3 * self.physical + 4 * self.numerical


def _physical_of(model: SystemModel) -> ShearBuilding:
    """The one physical building of a model the loop can run (reduced soil)."""
    if model.soil is None:
        raise ValueError("a real-time test needs a soil substructure (soil.kind = 'fe')")
    if model.soil.kind != "reduced":
        raise ValueError("a real-time test runs on the reduced soil (branch modes)")
    phys = [b for b in model.buildings if b.role == "physical"]
    if len(phys) != 1:
        raise ValueError("a real-time test needs exactly one building with role = "
                         f"'physical' (found {len(phys)})")
    return phys[0]


def _copied(x):
    """A deep copy of a kernel argument (arrays inside plain and named tuples copied)."""
    if isinstance(x, np.ndarray):
        return x.copy()
    if isinstance(x, tuple):
        items = [_copied(v) for v in x]
        return type(x)(*items) if hasattr(x, "_fields") else tuple(items)
    return x


class PartitionedTest:
    """The loop of one test: model, excitation, lab and the compiled step, ready to run.

    ``step(k)`` performs paper §3.4 steps 1–5 for step ``k`` (command the lab, measure, the
    numerical substructures, the soil, the next command); :mod:`rtdst.realtime.executive`
    calls it at the loop rate. Every history is written into :attr:`rec`. ``rocking`` the
    rocking equivalence and its damping floor (:mod:`rtdst.realtime.rocking`, design §2.7).
    """

    def __init__(self, model: SystemModel, excitation: Excitation, lab: Lab, *,
                 coupling: Coupling = "stabilised", compensation: Compensation | None = None,
                 table_model: object | None = None, limits: TableLimits | None = None,
                 force: bool = False,
                 rocking: tuple[Equivalence, float] = ("first_storey", 0.05),
                 residual_lowpass: float = 0.0, updating: ModelUpdating | None = None,
                 measurement_noise: float = 0.01) -> None:
        self.physical = _physical_of(model)
        self.model, self.excitation, self.lab, self.coupling = model, excitation, lab, coupling
        self.numerical = [b for b in model.buildings if b.role != "physical"]
        dt = excitation.dt
        if not np.isclose(dt, model.dt, rtol=1e-9):
            raise ValueError(f"excitation step {dt:g} s differs from the model's {model.dt:g} s")
        self.dt = dt
        #: corner (Hz) of the low-pass on the stabilised coupling's residual, 0 = off
        self.residual_lowpass = float(residual_lowpass)
        self.exact_rocking = bool(lab.applies_rocking)
        #: the table's stand-in for the rocking (design §2.7); a lab that applies the rocking
        #: loads the floors by ``m_i (h_i − κ) φ̈`` over the paper's ``κ φ̈`` on the table
        self.rocking = RockingEquivalence.design(
            self.physical, "base_shear" if self.exact_rocking else rocking[0], dt, rocking[1])
        self._check_stability(force)
        self.ss = soil_state_space(model, coupling, dt, self.physical.name, excitation)
        #: the soil model's load-group inputs per step (:func:`soil_loads`)
        self.loads = soil_loads(model, excitation, coupling, self.physical.name)
        names = model.platform_names
        self.cols = Columns(len(names), self.physical.n, sum(b.n for b in self.numerical))
        self.n_steps = excitation.time.size
        self.rec = prefaulted(self.n_steps, self.cols.total)
        self.par = self._parameters()
        bundles = self._pack()
        live = self._live
        self.compensator: Compensator = build_compensator(CompensatorContext(
            dt=dt, n_steps=self.n_steps, excitation=replace(excitation, soil=self.loads),
            platform=int(self.par[_PHYS]), rocking=self.rocking, soil=self.ss,
            live={"state": live.state, "u_now": live.u_now, "lag": live.lag, "cmd": live.cmd,
                  "rock_state": live.rock_state},
            settings=compensation or Compensation(), table_model=table_model,
            specimen=self.physical))
        #: the kernel's arguments after ``(k, meas)``, in the order of :data:`LOOP_FIELDS`
        self._bundles = (*bundles, self.compensator.arrays, self.rec)
        self._frame = new_loop_frame(*self._bundles)
        kern = self.ss.kernels
        self._kernel = specialise(loop_step, soil_step=kern.step, soil_output=kern.output,
                                  soil_propagate=kern.propagate, soil_complete=kern.complete,
                                  compensate=self.compensator.kernel)
        #: the whole step compiled, for a lab the loop steps itself (design §10.7), else None
        self._whole = specialise(whole_step, loop_step=self._kernel) if lab.in_process else None
        self._lab_frame: LabFrame | None = None
        self.setup = LabSetup(dt, self.physical.n, self.n_steps, limits or TableLimits(),
                              self.physical.name)
        #: the safe stop, its plan buffer allocated now (design §9.4)
        self.stop = LabStop(lab, self.setup.limits, dt)
        #: storey shears the lab reports (an emulation knows its springs), else None
        self.lab_shear: np.ndarray | None = None
        #: the table's true acceleration where the lab knows it (an emulation), else None
        self.table_truth: np.ndarray | None = None
        self.status_text = ""
        #: on-line model updating (design §14): the filter on the physical building and how
        #: the numerical buildings follow it; ``None`` when off
        self.ukf: UkfArrays | None = None
        self.follower: Follower | None = None
        self.updating_failed_at = -1
        if updating is not None and updating.enabled:
            self._updating(updating, measurement_noise)
            # the filter is a second compiled call after the loop's, on the measurement the
            # Python seam holds: with updating on, every lab takes that seam (design §14)
            self._whole = None

    def _updating(self, settings: ModelUpdating, noise: float) -> None:
        """The filter and the follower over the numerical buildings' packed arrays."""
        phys = self.physical
        self.ukf = make_ukf(phys.masses, phys.damping_matrix, phys.k1, phys.fy, phys.alpha,
                            self.dt, settings, noise)
        names = parameter_names(phys.n, list(settings.parameters))
        b, slin = self._frame_field("b"), self._frame_field("slin")
        self.follower = make_follower(settings, phys.n, self.numerical, b, slin, self.n_steps,
                                      len(names), self.dt)
        self.updated_parameters = names
        self._a1 = float(newmark.coefficients(self.dt)[newmark.A1])

    def _frame_field(self, name: str):
        """The kernel's argument ``name`` of :data:`LOOP_FIELDS` (the same arrays)."""
        return self._bundles[LOOP_FIELDS.index(name)]

    def _check_stability(self, force: bool) -> None:
        """The spectral radius of the coupled step; refuse a divergent loop unless forced."""
        self.radius = spectral_radius(self.model, self.coupling, self.dt, self.physical.name,
                                      self.exact_rocking, residual_lowpass=self.residual_lowpass)
        if self.radius > 1.0 + 1e-9 and not force:
            raise LoopUnstable(
                f"the coupled step is unstable with coupling {self.coupling!r}: spectral "
                f"radius {self.radius:.4f} > 1 (the buildings' added mass is too large for the "
                "exchange one step late); use test.coupling = 'stabilised', or test.force = "
                "true to run it anyway")

    def _parameters(self) -> np.ndarray:
        an = self.model.config.analysis
        par = np.zeros(_NPAR)
        par[[_TOL, _MAXIT]] = (an.newton_tolerance, an.max_newton_iterations)
        par[_EXACT] = float(self.exact_rocking)
        par[_STAB] = float(self.coupling == "stabilised")
        par[_PHYS] = self.model.platform_names.index(self.physical.platform)
        return par

    def _pack(self) -> tuple:
        """The loop kernel's bundles up to the compensator's (allocated once)."""
        names = self.model.platform_names
        npl = len(names)
        ss = self.ss
        coef = newmark.coefficients(self.dt)  # the numerical buildings: average acceleration
        b = pack_buildings(self.numerical, names)
        nb = b.nb
        live = LoopLive(state=ss.new_state(), u_prev=np.zeros(ss.n_in), u_now=np.zeros(ss.n_in),
                        y=np.zeros(ss.n_out), lag=np.zeros((npl, 2)), cmd=np.zeros(4),
                        ypre=np.zeros(ss.n_out), uknown=np.zeros(ss.n_in),
                        soil_rhs=np.zeros(nb), zero_ug=np.zeros(npl),
                        rock_sos=self.rocking.sos, rock_state=self.rocking.new_state(),
                        rock_corr=self.rocking.new_correction())
        imp = CoupledScratch(e_out=np.ascontiguousarray(ss.E),
                             jac=np.zeros((nb + 2 * npl, nb + 2 * npl)),
                             zvec=np.zeros(nb + 2 * npl), yacc=np.zeros(2 * npl))
        slin = coef[newmark.MA0] * np.diag(b.m) + coef[newmark.A1] * b.c
        phys = self.physical
        step, load = newmark.linear_step_map(np.diag(phys.masses), phys.damping_matrix,
                                             phys.stiffness_matrix, coef)[:2]
        sos = residual_filter(self.residual_lowpass, self.dt)
        spec = PhysicalModel(np.ascontiguousarray(step), np.ascontiguousarray(load),
                             np.zeros(3 * phys.n), np.zeros(4 * phys.n), sos,
                             np.zeros((phys.n, sos.shape[0], 2)))
        self._live = live
        return (self.par, coef, np.ascontiguousarray(self.excitation.platform), self.loads,
                ss.arrays, live, np.array(phys.masses, float), np.array(phys.heights, float),
                spec, b, slin, building_state(nb), imp)

    # ------------------------------------------------------------------ running
    def open(self) -> None:
        """Connect the lab, compile the kernel, prime the first command (before the clock).
        The compilation runs while stop signals are looked at (design §9.3)."""
        interruptible(self._warm_kernel)
        interruptible(self.lab.warmup)
        check_stop()
        self.lab.open(self.setup)
        check_stop()
        if hasattr(self.lab, "storey_shear"):
            self.lab_shear = prefaulted(self.n_steps, self.physical.n)
        if hasattr(self.lab, "truth"):
            self.table_truth = prefaulted(self.n_steps)
        if self._whole is not None:
            interruptible(self._warm_whole)
        first = float(self.excitation.platform[0, int(self.par[_PHYS])])
        self._live.cmd[:] = (first, first, 0.0, 0.0)
        self.rec[0, _DESIRED] = first

    def _warm_kernel(self) -> None:
        """Compile the loop kernel on copies of every array (no effect on the test)."""
        meas = np.zeros(2 * self.physical.n + 3)
        self._kernel(0, meas, new_loop_frame(*_copied(self._bundles)))
        # the compiled entry for exactly these argument types: a call skips numba's per-call
        # type dispatch (design §10.7)
        self._entry = self._kernel.compile((typeof(0), typeof(meas), typeof(self._frame)))
        if self.ukf is not None:
            b, slin = self._frame_field("b"), self._frame_field("slin")
            self._update_args = (self.ukf, self.follower, b, slin, self._a1)
            updating_step(0, meas, *_copied((self.ukf, self.follower, b, slin)), self._a1)
            self._update = updating_step.compile((typeof(0), typeof(meas), typeof(self.ukf),
                                                  typeof(self.follower), typeof(b),
                                                  typeof(slin), typeof(self._a1)))

    def _warm_whole(self) -> None:
        """The whole step's frame on the open lab's arrays, its compiled entry (no call)."""
        arrays, limits, ref, shear = self.lab.controller_args
        par = np.array([self.dt, float(self.exact_rocking)])
        self._lab_stage = np.zeros(1, np.int64)
        self._lab_frame = new_lab_frame(arrays, limits, ref, par, self._lab_stage, shear,
                                        self.lab_shear, self.table_truth)
        self._whole_entry = self._whole.compile(
            (typeof(0), typeof(self._frame), typeof(self._lab_frame)))

    def step(self, k: int) -> None:
        """One loop step (paper §3.4); raises on a bad measurement or a failed step. With an
        in-process lab, one compiled call (:func:`whole_step`)."""
        lab = self.lab
        if self._lab_frame is not None:
            code = self._whole_entry(k, self._frame, self._lab_frame)
            if code == OK:
                lab.advanced_to(k)
                return
            self._whole_failed(k, code)
        cmd = self._live.cmd
        if self.exact_rocking:
            lab.set_rocking(cmd[2])
        lab.command(k, cmd[0])
        m = lab.measure()
        validate_measurement(m, k)
        code = self._entry(k, m.buffer, self._frame)
        if self.ukf is not None and code == OK and self.updating_failed_at < 0:
            # after the step: the numerical buildings follow from the next step on
            if self._update(k, m.buffer, *self._update_args) != OK:
                self.updating_failed_at = k
        if self.lab_shear is not None:
            self.lab_shear[k] = lab.storey_shear
        if self.table_truth is not None:
            self.table_truth[k] = lab.truth.buffer[self.physical.n]
        if code != OK:
            raise self._failure(k, code)

    def _failure(self, k: int, code: int) -> FloatingPointError:
        return FloatingPointError(f"step {k} (t = {k * self.dt:.4f} s), numerical buildings: "
                                  f"{describe(code)}")

    def _whole_failed(self, k: int, code: int) -> None:
        """Raise what the Python seam raises where :func:`whole_step` stopped with ``code``."""
        lab, stage = self.lab, int(self._lab_stage[0])
        if stage == AT_COMMAND:  # nothing was sent: the same check on the same reference
            lab.command(k, float(self._live.cmd[0]))  # raises
        if stage == AT_LAB:
            raise lab.failure(k, code)
        lab.advanced_to(k)
        if stage == AT_MEASUREMENT:
            validate_measurement(lab.measure(), k)
        raise self._failure(k, code)

    @property
    def last_command(self) -> float:
        return float(self._live.cmd[0])

    def close(self) -> None:
        self.lab.close()
