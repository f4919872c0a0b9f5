"""On-line model updating (design §14): a constrained unscented Kalman filter on the physical
building, and the numerical buildings that follow its estimates.

The filter's state is ``x = [q (n), q̇ (n), ζ (n), θ (p)]``: floor displacements and
velocities relative to the table, each storey's elastic–perfectly-plastic force ``z = ζ s``
(``s`` its nominal yield force; ``z = K (d − d_p)``, design §2.3) and the log-parameters
``θ = ln(value / nominal)`` of the estimated storey stiffness, yield force and the
building's post-yield ratio. The storey spring is the bilinear one itself,
``V = α K d + (1 − α) z`` with ``z = clip(z₀ + K (d − d₀), ±F_y)`` (the exact return mapping
from the step's start): the filter differentiates nothing, so nothing is smoothed (a
Bouc–Wen smoothing softens before yield, and the filter then pushed the yield forces of
storeys that never yield upward; design §14). Its process is
``M q̈ + C q̇ + f(q) = −M 1 a_t`` (``a_t`` the measured table acceleration, linear over the
step), one RK4 step per loop step; its measurement the absolute floor accelerations
``−M⁻¹ (C q̇ + f)``; the damping ``C`` keeps the configured ratio (Rayleigh on the estimated
stiffness: the nominal ``C`` × √(mean stiffness factor)). Constraints: the log-parameters
keep every value positive and ``α ≤ 1``; ``z`` stays on or inside each sigma point's own
yield surface. The filter is the unscented Kalman filter with Merwe's scaled sigma points
(van der Merwe 2004), step for step filterpy's ``UnscentedKalmanFilter`` (the update's sigma
points redrawn from the prior); its kernels write into arrays allocated once.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from rtdst.config.schema import ModelUpdating
from rtdst.spd import cholesky, solve_factored
from rtdst.status import NOT_FINITE, OK

# slots of ``par``
_DT, _ALPHA, _LAM, _CDAMP = range(4)
_NPAR = 4
# slots of ``idx``: number of floors, first index of the stiffness, yield, α log-parameters
_N, _IK, _IFY, _IA, _NP = range(5)
_THETA_LIMIT = 5.0  # |θ| kept below this when evaluated (a factor e⁵ either way)


class UkfArrays(NamedTuple):
    """The filter's arrays, allocated once: ``par`` scalars (``_DT``…), ``idx`` layout,
    the building (``masses``, nominal ``cnom``, ``knom``, ``fynom``, ``zscale``), the filter
    (``x``, ``p``, ``qdiag``, ``rdiag``, ``wm``, ``wc``), scratch (``sig``, ``sigf``, ``sigh``,
    ``chol``, ``s``, ``pxz``, ``gain``, ``zp``, ``work``, ``prm``) and ``last`` (the previous
    table acceleration)."""

    par: np.ndarray
    idx: np.ndarray
    masses: np.ndarray
    cnom: np.ndarray
    knom: np.ndarray
    fynom: np.ndarray
    zscale: np.ndarray
    x: np.ndarray
    p: np.ndarray
    qdiag: np.ndarray
    rdiag: np.ndarray
    wm: np.ndarray
    wc: np.ndarray
    sig: np.ndarray
    sigf: np.ndarray
    sigh: np.ndarray
    chol: np.ndarray
    s: np.ndarray
    pxz: np.ndarray
    gain: np.ndarray
    zp: np.ndarray
    work: np.ndarray
    prm: np.ndarray
    last: np.ndarray


def merwe_weights(nx: int, alpha: float, beta: float = 2.0, kappa: float = 0.0
                  ) -> tuple[float, np.ndarray, np.ndarray]:
    """``λ`` and the mean and covariance weights of Merwe's scaled sigma points."""
    lam = alpha**2 * (nx + kappa) - nx
    wm = np.full(2 * nx + 1, 0.5 / (nx + lam))
    wc = wm.copy()
    wm[0] = lam / (nx + lam)
    wc[0] = lam / (nx + lam) + (1.0 - alpha**2 + beta)
    return lam, wm, wc


def parameter_layout(n: int, names: list[str]) -> np.ndarray:
    """``idx``: floors, then the first θ index of stiffness, yield force, α (−1: not
    estimated), then the number of log-parameters."""
    idx = np.full(5, -1, dtype=np.int64)
    idx[_N] = n
    count = 0
    for slot, name, size in ((_IK, "stiffness", n), (_IFY, "yield_force", n),
                             (_IA, "hardening_ratio", 1)):
        if name in names:
            idx[slot] = count
            count += size
    idx[_NP] = count
    return idx


def make_ukf(masses: np.ndarray, damping: np.ndarray, k1: np.ndarray, fy: np.ndarray,
             alpha: float, dt: float, settings: ModelUpdating, measurement_noise: float
             ) -> UkfArrays:
    """The filter's arrays for a building of ``masses``, ``damping`` (on floor velocities
    relative to the table), initial storey stiffness ``k1``, yield force ``fy`` (``inf``:
    elastic), post-yield ratio ``alpha``, at rest, the parameters at their nominal values."""
    n = masses.size
    idx = parameter_layout(n, list(settings.parameters))
    npar = int(idx[_NP])
    nx = 3 * n + npar
    lam, wm, wc = merwe_weights(nx, settings.spread)
    zscale = np.where(np.isfinite(fy), fy, k1 * 0.01)
    par = np.zeros(_NPAR)
    par[_DT], par[_ALPHA], par[_LAM] = dt, alpha, lam
    par[_CDAMP] = 1.0 if idx[_IK] >= 0 else 0.0
    # process noise per step: white floor acceleration of RMS state_noise over the step
    sa = settings.state_noise
    qdiag = np.empty(nx)
    qdiag[:n] = (0.5 * sa * dt * dt) ** 2
    qdiag[n:2 * n] = (sa * dt) ** 2
    qdiag[2 * n:3 * n] = (k1 / zscale * 0.5 * sa * dt * dt) ** 2
    qdiag[3 * n:] = settings.parameter_noise**2 * dt
    p = np.diag(np.concatenate([qdiag[:3 * n], np.full(npar, settings.initial_std**2)]))
    m = 2 * nx + 1
    return UkfArrays(
        par=par, idx=idx, masses=np.array(masses, float), cnom=np.array(damping, float),
        knom=np.array(k1, float), fynom=np.array(fy, float), zscale=zscale,
        x=np.zeros(nx), p=p, qdiag=qdiag, rdiag=np.full(n, measurement_noise**2), wm=wm, wc=wc,
        sig=np.zeros((m, nx)), sigf=np.zeros((m, nx)), sigh=np.zeros((m, n)),
        chol=np.zeros((nx, nx)), s=np.zeros((n, n)), pxz=np.zeros((nx, n)),
        gain=np.zeros((nx, n)), zp=np.zeros(n), work=np.zeros(10 * n),
        prm=np.zeros((3, n)), last=np.zeros(1))


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _parameters(par, idx, knom, fynom, x, prm) -> float:
    """The storey stiffness, yield force (``prm[0]``, ``prm[1]``) and α of state ``x``;
    ``prm[2, 0]`` the damping's factor."""
    n, ik, ify, ia = idx[_N], idx[_IK], idx[_IFY], idx[_IA]
    off = 3 * n
    mean = 0.0
    for i in range(n):
        fk = 1.0
        if ik >= 0:
            fk = math.exp(min(max(x[off + ik + i], -_THETA_LIMIT), _THETA_LIMIT))
        prm[0, i] = knom[i] * fk
        mean += fk
        fy = fynom[i]
        if ify >= 0:
            fy *= math.exp(min(max(x[off + ify + i], -_THETA_LIMIT), _THETA_LIMIT))
        prm[1, i] = fy
    prm[2, 0] = math.sqrt(mean / n) if par[_CDAMP] != 0.0 else 1.0
    alpha = par[_ALPHA]
    if ia >= 0:
        alpha *= math.exp(min(max(x[off + ia], -_THETA_LIMIT), _THETA_LIMIT))
    return min(alpha, 1.0)


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _accelerations(n, s, so, x, alpha, prm, masses, cnom, zscale, out, aoff) -> None:
    """Relative floor accelerations less the table's, ``−M⁻¹(C q̇ + f)``, into
    ``out[aoff:]``, at the floors' motion ``s[so:] = [q, q̇]`` from the committed state ``x``:
    each storey's EPP force ``z = clip(z₀ + K (d − d₀), ±F_y)`` (the exact return mapping,
    design §2.3; offsets, not slices: a slice costs a reference count)."""
    csc = prm[2, 0]
    upper = 0.0
    for i in range(n - 1, -1, -1):
        d = s[so + i] - (s[so + i - 1] if i > 0 else 0.0)
        d0 = x[i] - (x[i - 1] if i > 0 else 0.0)
        z = x[2 * n + i] * zscale[i] + prm[0, i] * (d - d0)
        z = min(max(z, -prm[1, i]), prm[1, i])
        shear = alpha * prm[0, i] * d + (1.0 - alpha) * z
        out[aoff + i] = upper - shear          # −(V_i − V_{i+1})
        upper = shear
    for i in range(n):
        damp = 0.0
        for j in range(n):
            damp += cnom[i, j] * s[so + n + j]
        out[aoff + i] = (out[aoff + i] - csc * damp) / masses[i]


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _derivative(n, s, x, ag, alpha, prm, masses, cnom, zscale, out, off) -> None:
    """``[q̇, q̈]`` at the floors' motion ``s = [q, q̇]`` (from ``x``) under table
    acceleration ``ag``, into ``out[off:]``."""
    for i in range(n):
        out[off + i] = s[n + i]
    _accelerations(n, s, 0, x, alpha, prm, masses, cnom, zscale, out, off + n)
    for i in range(n):
        out[off + n + i] -= ag


@njit(cache=True, nogil=True, error_model="numpy")
def _process(par, idx, knom, fynom, zscale, masses, cnom, prm, w, x, a0, a1, out) -> None:
    """RK4 of the floors' motion over the step (``w``: the stage state, then its four
    slopes, flat), then each storey's EPP force at the new drift."""
    n = idx[_N]
    m = 2 * n
    dt = par[_DT]
    am = 0.5 * (a0 + a1)
    alpha = _parameters(par, idx, knom, fynom, x, prm)
    _derivative(n, x, x, a0, alpha, prm, masses, cnom, zscale, w, m)
    for i in range(m):
        w[i] = x[i] + 0.5 * dt * w[m + i]
    _derivative(n, w, x, am, alpha, prm, masses, cnom, zscale, w, 2 * m)
    for i in range(m):
        w[i] = x[i] + 0.5 * dt * w[2 * m + i]
    _derivative(n, w, x, am, alpha, prm, masses, cnom, zscale, w, 3 * m)
    for i in range(m):
        w[i] = x[i] + dt * w[3 * m + i]
    _derivative(n, w, x, a1, alpha, prm, masses, cnom, zscale, w, 4 * m)
    for i in range(m):
        out[i] = x[i] + dt / 6.0 * (w[m + i] + 2.0 * w[2 * m + i] + 2.0 * w[3 * m + i]
                                    + w[4 * m + i])
    for i in range(n):
        d = out[i] - (out[i - 1] if i > 0 else 0.0)
        d0 = x[i] - (x[i - 1] if i > 0 else 0.0)
        z = x[2 * n + i] * zscale[i] + prm[0, i] * (d - d0)
        out[2 * n + i] = min(max(z, -prm[1, i]), prm[1, i]) / zscale[i]
    for i in range(3 * n, x.size):
        out[i] = x[i]


@njit(cache=True, nogil=True, error_model="numpy")
def _measurement(par, idx, knom, fynom, zscale, masses, cnom, prm, x, out) -> None:
    n = idx[_N]
    alpha = _parameters(par, idx, knom, fynom, x, prm)
    _accelerations(n, x, 0, x, alpha, prm, masses, cnom, zscale, out, 0)


@njit(cache=True, nogil=True, error_model="numpy")
def process(a: UkfArrays, x: np.ndarray, a0: float, a1: float, out: np.ndarray) -> None:
    """The filter's process over one step from ``x`` to ``out``, the table acceleration going
    linearly from ``a0`` to ``a1``: one RK4 step, ``z`` clipped to the yield surface."""
    _process(a.par, a.idx, a.knom, a.fynom, a.zscale, a.masses, a.cnom, a.prm, a.work, x,
             a0, a1, out)


@njit(cache=True, nogil=True, error_model="numpy")
def measurement(a: UkfArrays, x: np.ndarray, out: np.ndarray) -> None:
    """The absolute floor accelerations the filter expects in state ``x``."""
    _measurement(a.par, a.idx, a.knom, a.fynom, a.zscale, a.masses, a.cnom, a.prm, x, out)


@njit(cache=True, nogil=True, error_model="numpy")
def _sigma_points(a: UkfArrays, out: np.ndarray) -> bool:
    """Merwe's sigma points of ``(x, P)``: ``x``, ``x ± `` the columns of the Cholesky factor
    of ``(n + λ) P``; False if ``P`` is not positive definite even lifted."""
    x = a.x
    nx = x.size
    tries = 0
    while not cholesky(a.p, nx + a.par[_LAM], a.chol):
        # rounding made P indefinite: lift its diagonal by a step's noise and 1e-9 of itself
        tries += 1
        if tries > 4:
            return False
        for j in range(nx):
            a.p[j, j] += a.qdiag[j] + 1e-9 * abs(a.p[j, j])
    for j in range(nx):
        out[0, j] = x[j]
    for k in range(nx):
        for j in range(nx):
            out[k + 1, j] = x[j] + a.chol[j, k]
            out[nx + k + 1, j] = x[j] - a.chol[j, k]
    return True


@njit(cache=True, nogil=True, error_model="numpy")
def ukf_predict(a: UkfArrays, a1: float) -> int:
    """Predict to the next step under table acceleration ``a1`` (from ``a.last``)."""
    x, p, sig, sigf = a.x, a.p, a.sig, a.sigf
    nx = x.size
    if not _sigma_points(a, sig):
        return NOT_FINITE
    par, idx, knom, fynom, zs, ms, cn, prm, w = (a.par, a.idx, a.knom, a.fynom, a.zscale,
                                                 a.masses, a.cnom, a.prm, a.work)
    a0 = a.last[0]
    for i in range(sig.shape[0]):
        _process(par, idx, knom, fynom, zs, ms, cn, prm, w, sig[i], a0, a1, sigf[i])
    a.last[0] = a1
    for j in range(nx):
        v = 0.0
        for i in range(sigf.shape[0]):
            v += a.wm[i] * sigf[i, j]
        x[j] = v
    for j in range(nx):
        for k in range(j, nx):
            v = 0.0
            for i in range(sigf.shape[0]):
                v += a.wc[i] * (sigf[i, j] - x[j]) * (sigf[i, k] - x[k])
            p[j, k] = v
            p[k, j] = v
        p[j, j] += a.qdiag[j]
    # the update's sigma points are redrawn from the prior, process noise included
    return OK if _sigma_points(a, sigf) else NOT_FINITE


@njit(cache=True, nogil=True, error_model="numpy")
def ukf_update(a: UkfArrays, y: np.ndarray) -> int:
    """Update with the measured absolute floor accelerations ``y`` (``sigf``: the prior's
    sigma points)."""
    x, p, sigf, sigh, zp, s, pxz, gain = a.x, a.p, a.sigf, a.sigh, a.zp, a.s, a.pxz, a.gain
    nx, ny, m = x.size, y.size, sigf.shape[0]
    par, idx, knom, fynom, zs, ms, cn, prm = (a.par, a.idx, a.knom, a.fynom, a.zscale,
                                              a.masses, a.cnom, a.prm)
    for i in range(m):
        _measurement(par, idx, knom, fynom, zs, ms, cn, prm, sigf[i], sigh[i])
    for j in range(ny):
        v = 0.0
        for i in range(m):
            v += a.wm[i] * sigh[i, j]
        zp[j] = v
    for j in range(ny):
        for k in range(j, ny):
            v = 0.0
            for i in range(m):
                v += a.wc[i] * (sigh[i, j] - zp[j]) * (sigh[i, k] - zp[k])
            s[j, k] = v
            s[k, j] = v
        s[j, j] += a.rdiag[j]
    for j in range(nx):
        for k in range(ny):
            v = 0.0
            for i in range(m):
                v += a.wc[i] * (sigf[i, j] - x[j]) * (sigh[i, k] - zp[k])
            pxz[j, k] = v
    # gain = Pxz S⁻¹ by S's Cholesky factor (in chol's corner)
    ls = a.chol[:ny, :ny]
    if not cholesky(s, 1.0, ls):
        return NOT_FINITE
    for r in range(nx):
        solve_factored(ls, pxz[r], gain[r])
    for r in range(nx):
        v = 0.0
        for j in range(ny):
            v += gain[r, j] * (y[j] - zp[j])
        x[r] += v
    # P −= K S Kᵀ (pxz, no longer needed, takes K S)
    for r in range(nx):
        for j in range(ny):
            v = 0.0
            for i in range(ny):
                v += gain[r, i] * s[i, j]
            pxz[r, j] = v
    for r in range(nx):
        for c in range(r, nx):
            v = 0.0
            for j in range(ny):
                v += pxz[r, j] * gain[c, j]
            p[r, c] -= v
            if c != r:
                p[c, r] = p[r, c]
    for r in range(nx):
        if not math.isfinite(x[r]):
            return NOT_FINITE
    return OK


@njit(cache=True, nogil=True, error_model="numpy")
def ukf_step(a: UkfArrays, y: np.ndarray, table: float, first: bool) -> int:
    """One loop step: predict from the last step to this one under the measured table
    acceleration ``table`` (at the first step the state is at rest: the prior's sigma points
    instead) and update with this step's absolute floor accelerations ``y``."""
    if first:
        a.last[0] = table
        if not _sigma_points(a, a.sigf):
            return NOT_FINITE
    else:
        code = ukf_predict(a, table)
        if code != OK:
            return code
    return ukf_update(a, y)


@njit(cache=True, nogil=True, error_model="numpy")
def estimates(a: UkfArrays, values: np.ndarray, variances: np.ndarray) -> None:
    """The estimated parameters (SI: stiffness, yield force per storey, then α) and the
    variances of their logarithms (≈ relative variances), in θ's order."""
    n, ik, ify, ia, npar = a.idx[_N], a.idx[_IK], a.idx[_IFY], a.idx[_IA], a.idx[_NP]
    off = 3 * n
    for j in range(npar):
        variances[j] = a.p[off + j, off + j]
        theta = a.x[off + j]
        if ik >= 0 and ik <= j < ik + n:
            values[j] = a.knom[j - ik] * math.exp(theta)
        elif ify >= 0 and ify <= j < ify + n:
            values[j] = a.fynom[j - ify] * math.exp(theta)
        elif j == ia:
            values[j] = a.par[_ALPHA] * math.exp(theta)


def parameter_names(n: int, names: list[str]) -> list[str]:
    """The estimated parameters' names in θ's order: ``k1_1`` … ``fy_1`` … ``alpha``."""
    out: list[str] = []
    if "stiffness" in names:
        out += [f"k1_{i + 1}" for i in range(n)]
    if "yield_force" in names:
        out += [f"fy_{i + 1}" for i in range(n)]
    if "hardening_ratio" in names:
        out.append("alpha")
    return out


# slots of ``Follower.par``
_EVERY, _START, _LOW, _HIGH, _FAILED, _YIELDED, _AK, _AY, _AA, _SURE = range(10)
_YIELD_REACHED = 0.99  # a storey has yielded once the filter's |z| reaches this of its F_y


class Follower(NamedTuple):
    """How the numerical buildings follow the filter (design §14), allocated once: ``par``
    (``_EVERY`` steps between updates from step ``_START``, the factors' bounds, whether the
    filter failed, whether any storey has yielded), per numerical storey ``twin`` the
    physical storey it follows and ``owner`` its building, their nominal ``k1``, ``fy``,
    ``alpha`` (per building), ``c`` and ``slin`` (the lagged coupling's Newmark matrix), the
    physical storeys' ``yielded`` flags, and per step the estimates ``values``, their log
    variances ``variances`` and the factors applied to the first numerical storey
    (stiffness, yield force, α: ``applied``)."""

    par: np.ndarray
    twin: np.ndarray
    owner: np.ndarray
    k1: np.ndarray
    fy: np.ndarray
    alpha: np.ndarray
    c: np.ndarray
    slin: np.ndarray
    yielded: np.ndarray
    factors: np.ndarray
    values: np.ndarray
    variances: np.ndarray
    applied: np.ndarray


def make_follower(settings: ModelUpdating, physical_n: int, numerical: list, b, slin,
                  n_steps: int, npar: int, dt: float) -> Follower:
    """The :class:`Follower` of the numerical buildings ``numerical`` (packed as ``b``, with
    the lagged coupling's ``slin``): each storey follows the physical storey its ``twin`` map
    names (1-based in the settings), storey i ↔ i by default."""
    twin, owner = [], []
    for j, nb in enumerate(numerical):
        storeys = settings.twin.get(nb.name, list(range(1, nb.n + 1)))
        if len(storeys) != nb.n or max(storeys) > physical_n:
            raise ValueError(f"model_updating.twin.{nb.name}: {storeys} does not fit "
                             f"{nb.n} storeys following {physical_n}")
        twin += [s - 1 for s in storeys]
        owner += [j] * nb.n
    par = np.zeros(10)
    par[_SURE] = settings.confidence
    par[_AK] = par[_AY] = par[_AA] = 1.0
    par[_EVERY] = max(1, round(settings.interval / dt))
    par[_START] = round(settings.start / dt)
    par[_LOW], par[_HIGH] = settings.bounds
    return Follower(
        par=par, twin=np.array(twin, np.int64), owner=np.array(owner, np.int64),
        k1=b.k1.copy(), fy=b.fy.copy(), alpha=b.alpha.copy(), c=b.c.copy(), slin=slin.copy(),
        yielded=np.zeros(physical_n), factors=np.ones((3, physical_n)),
        values=np.full((n_steps, npar), np.nan), variances=np.full((n_steps, npar), np.nan),
        applied=np.full((n_steps, 3), np.nan))


@njit(cache=True, nogil=True, error_model="numpy")
def _follow(a: UkfArrays, f: Follower, b, slin, coef_a1: float) -> None:
    """Set the numerical buildings' storeys to nominal × (estimate / physical nominal),
    each factor within the bounds, from the estimates known to ``_SURE`` (the standard
    deviation of their logarithm; until then a factor holds, 1 at first); a yield force
    (and α) only once the physical storey (any storey) has yielded: before, the filter only
    bounds it from below."""
    n, ik, ify, ia = a.idx[_N], a.idx[_IK], a.idx[_IFY], a.idx[_IA]
    off = 3 * n
    lo, hi, sure = f.par[_LOW], f.par[_HIGH], f.par[_SURE] ** 2
    fac = f.factors
    for i in range(n):
        j = off + ik + i
        if ik >= 0 and a.p[j, j] < sure:
            fac[0, i] = min(max(math.exp(a.x[j]), lo), hi)
        j = off + ify + i
        if ify >= 0 and f.yielded[i] != 0.0 and a.p[j, j] < sure:
            fac[1, i] = min(max(math.exp(a.x[j]), lo), hi)
    j = off + ia
    if ia >= 0 and f.par[_YIELDED] != 0.0 and a.p[j, j] < sure:
        fac[2, 0] = min(max(math.exp(a.x[j]), lo), hi)
    fa = fac[2, 0]
    for j in range(f.alpha.size):
        b.alpha[j] = min(1.0, f.alpha[j] * fa)
    nb = f.twin.size
    for r in range(nb):
        t = f.twin[r]
        b.k1[r] = f.k1[r] * fac[0, t]
        b.fy[r] = f.fy[r] * fac[1, t]
    # the damping keeps its ratio: Rayleigh on the new stiffness, √(mean factor) per building
    for r in range(nb):
        owner = f.owner[r]
        mean, count = 0.0, 0
        for q in range(nb):
            if f.owner[q] == owner:
                mean += fac[0, f.twin[q]]
                count += 1
        scale = math.sqrt(mean / count)
        for q in range(nb):
            b.c[r, q] = f.c[r, q] * scale
            slin[r, q] = f.slin[r, q] + coef_a1 * (b.c[r, q] - f.c[r, q])
    f.par[_AK] = fac[0, f.twin[0]] if nb else 1.0
    f.par[_AY] = fac[1, f.twin[0]] if nb else 1.0
    f.par[_AA] = fa


@njit(cache=True, nogil=True, error_model="numpy")
def updating_step(k: int, meas: np.ndarray, a: UkfArrays, f: Follower, b, slin,
                  coef_a1: float) -> int:
    """The filter's step ``k`` on the lab's measurement buffer ``meas`` (floor
    accelerations, then the table's), the estimates recorded, and every ``_EVERY`` steps
    from ``_START`` the numerical buildings set to follow. A failed filter (its covariance
    lost) stops following and keeps the last factors; the test goes on. Returns the
    filter's status."""
    if f.par[_FAILED] != 0.0:
        return OK
    n = a.idx[_N]
    code = ukf_step(a, meas[:n], meas[n], k == 0)
    if code != OK:
        f.par[_FAILED] = 1.0
        return code
    estimates(a, f.values[k], f.variances[k])
    ify = a.idx[_IFY]
    for i in range(n):
        fy = a.fynom[i]
        if ify >= 0:
            fy = a.fynom[i] * math.exp(a.x[3 * n + ify + i])
        if abs(a.x[2 * n + i] * a.zscale[i]) >= _YIELD_REACHED * fy:
            f.yielded[i] = 1.0
            f.par[_YIELDED] = 1.0
    start, every = int(f.par[_START]), int(f.par[_EVERY])
    if k >= start and (k - start) % every == 0:
        _follow(a, f, b, slin, coef_a1)
    f.applied[k, 0], f.applied[k, 1], f.applied[k, 2] = f.par[_AK], f.par[_AY], f.par[_AA]
    return OK
