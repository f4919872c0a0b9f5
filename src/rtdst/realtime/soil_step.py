"""State-space step of the soil substructure D in the real-time test (design §2.5, paper Eq. 8).

The reduced soil ``M q̈ + C* q̇ + K* q = B_in u(t)`` (``M = I`` for the paper's coupling; for
the ``stabilised`` one the physical building's linear model is attached, :class:`AttachedBuilding`,
with the coupled mass of design §2.4) is advanced in state-space form ``x = [q, q̇]``,
``ẋ = A x + B u``, by its *exact* discretisation at the loop step ``h``:

    x_{k+1} = Φ x_k + Γ0 u_k + Γ1 u_{k+1}
    y_k     = C x_k + D u_k

with ``Φ = e^{Ah}``; ``hold="zoh"`` (input constant over the step: ``Γ0 = ∫₀ʰ e^{Aτ}dτ B``,
``Γ1 = 0``) or ``hold="foh"`` (default; input linear over the step, the triangle hold — exact
for sampled accelerations interpolated linearly, the same input model as Newmark's).
The state is the true ``x_k`` (not the shifted state of ``scipy.signal.cont2discrete``).

Outputs ``y`` are rows of ``q`` (``out_pos``, e.g. the platform readouts ``T_j φ`` giving
``u_c, φ_c``), of ``q̇`` (``out_vel``) and of ``q̈`` (``out_acc``; ``q̈ = M⁻¹(B_in u − K q − C q̇)``
has a direct feedthrough from ``u``), stacked in that order.

Two implementations behind :class:`SoilStateSpace`:

- ``dense`` — the reference: ``Φ, Γ0, Γ1`` from :func:`scipy.linalg.expm` of an augmented
  matrix; each step ``O((2m)²)``.
- ``modal`` — fast: ``A`` is diagonalised once (complex modal coordinates; one coordinate per
  conjugate pair, real eigenvalues kept real), so ``Φ`` is diagonal and the input and output
  projections are precomputed: each step is ``O(m (n_in + n_out))``. The state is scaled
  (``q`` by ``√(K_ii/M_ii)``) before the eigen-solve so that the eigenvector matrix is well
  conditioned; if its condition number still exceeds ``cond_limit`` (near-defective ``A``,
  e.g. critically damped modes) ``method="auto"`` falls back to ``dense``.

Every per-step kernel is a numba function over preallocated arrays: nothing is allocated and
no Python object is touched. To inline the soil step in a larger compiled loop, call
``ss.kernels.step(*ss.arrays, state, u_now, u_next, y_out)`` (same for ``propagate`` /
``complete`` / ``output``) from your own ``@njit`` function.

Split step (for the partitioned loop, paper §3.4): :meth:`SoilStateSpace.propagate` does the
part that needs only ``x_k, u_k`` (can run right after the table command is sent), leaving
``y_pre``; :meth:`SoilStateSpace.complete` then adds ``u_{k+1}`` when the measurement arrives:
``y_{k+1} = y_pre + E u_{k+1}`` with ``E = C Γ1 + D`` (:attr:`SoilStateSpace.E`), so the
output is affine in the new input — an implicit coupling can solve for it exactly.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal, NamedTuple

import numpy as np
import scipy.sparse as sp
from numba import njit

from rtdst.solvers.discrete import Hold, discretize

Method = Literal["auto", "modal", "dense"]

_FM = {"reassoc", "contract"}  # vectorise reductions; keep NaN/inf semantics (no nnan/ninf)


# --------------------------------------------------------------------------- dense kernels
@njit(cache=True, nogil=True, fastmath=_FM)
def _dense_propagate(phi, g0, g1, cm, e, d, work, state, u_now, y_pre):
    """``x ← Φ x + Γ0 u_now``; ``y_pre = C x``."""
    n = state.size
    n_in = u_now.size
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += phi[i, j] * state[j]
        for j in range(n_in):
            s += g0[i, j] * u_now[j]
        work[i] = s
    for i in range(n):
        state[i] = work[i]
    for r in range(y_pre.size):
        s = 0.0
        for j in range(n):
            s += cm[r, j] * state[j]
        y_pre[r] = s


@njit(cache=True, nogil=True, fastmath=_FM)
def _dense_complete(phi, g0, g1, cm, e, d, work, state, u_next, y_pre, y_out):
    """``x ← x + Γ1 u_next``; ``y_out = y_pre + E u_next``."""
    n = state.size
    n_in = u_next.size
    if g1.shape[1] > 0:
        for i in range(n):
            s = state[i]
            for j in range(n_in):
                s += g1[i, j] * u_next[j]
            state[i] = s
    for r in range(y_out.size):
        s = y_pre[r]
        for j in range(n_in):
            s += e[r, j] * u_next[j]
        y_out[r] = s


@njit(cache=True, nogil=True, fastmath=_FM)
def _dense_step(phi, g0, g1, cm, e, d, work, state, u_now, u_next, y_out):
    """One step ``x_k → x_{k+1}``, ``y_out = y_{k+1}``."""
    n = state.size
    n_in = u_now.size
    foh = g1.shape[1] > 0
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += phi[i, j] * state[j]
        for j in range(n_in):
            s += g0[i, j] * u_now[j]
        if foh:
            for j in range(n_in):
                s += g1[i, j] * u_next[j]
        work[i] = s
    for i in range(n):
        state[i] = work[i]
    for r in range(y_out.size):
        s = 0.0
        for j in range(n):
            s += cm[r, j] * state[j]
        for j in range(n_in):
            s += d[r, j] * u_next[j]
        y_out[r] = s


@njit(cache=True, nogil=True, fastmath=_FM)
def _dense_output(phi, g0, g1, cm, e, d, work, state, u, y_out):
    """``y_out = C x + D u`` (no state change)."""
    n = state.size
    for r in range(y_out.size):
        s = 0.0
        for j in range(n):
            s += cm[r, j] * state[j]
        for j in range(u.size):
            s += d[r, j] * u[j]
        y_out[r] = s


# --------------------------------------------------------------------------- modal kernels
# Modal arrays (structure of arrays, contiguous along the modes for SIMD):
#   lam (2, p)       rows Re, Im of e^{λh}
#   g0, g1 (2 n_in, p)  rows Re of input j, then Im of input j   (g1 has 0 rows for ZOH)
#   cm (2 n_out, p)  rows Re, Im of the output weights (already ×2 for conjugate pairs)
#   state (2 p,)     [Re z, Im z]


@njit(cache=True, nogil=True, fastmath=_FM)
def _modal_advance(lam, g, state, u):
    p = lam.shape[1]
    zr = state[:p]
    zi = state[p:]
    n_in = u.size
    for j in range(n_in):
        uj = u[j]
        if uj != 0.0:
            gr = g[j]
            gi = g[n_in + j]
            for i in range(p):
                zr[i] += gr[i] * uj
                zi[i] += gi[i] * uj


@njit(cache=True, nogil=True, fastmath=_FM)
def _modal_rotate(lam, state):
    p = lam.shape[1]
    zr = state[:p]
    zi = state[p:]
    lr = lam[0]
    li = lam[1]
    for i in range(p):
        a = zr[i]
        b = zi[i]
        zr[i] = lr[i] * a - li[i] * b
        zi[i] = lr[i] * b + li[i] * a


@njit(cache=True, nogil=True, fastmath=_FM)
def _modal_readout(cm, state, y):
    p = cm.shape[1]
    n_out = y.size
    zr = state[:p]
    zi = state[p:]
    for r in range(n_out):
        cr = cm[r]
        ci = cm[n_out + r]
        s = 0.0
        for i in range(p):
            s += cr[i] * zr[i] - ci[i] * zi[i]
        y[r] = s


@njit(cache=True, nogil=True, fastmath=_FM)
def _modal_propagate(lam, g0, g1, cm, e, d, state, u_now, y_pre):
    """``z ← e^{Λh} z + Γ0 u_now``; ``y_pre = C z``."""
    _modal_rotate(lam, state)
    _modal_advance(lam, g0, state, u_now)
    _modal_readout(cm, state, y_pre)


@njit(cache=True, nogil=True, fastmath=_FM)
def _modal_complete(lam, g0, g1, cm, e, d, state, u_next, y_pre, y_out):
    """``z ← z + Γ1 u_next``; ``y_out = y_pre + E u_next``."""
    if g1.shape[0] > 0:
        _modal_advance(lam, g1, state, u_next)
    for r in range(y_out.size):
        s = y_pre[r]
        for j in range(u_next.size):
            s += e[r, j] * u_next[j]
        y_out[r] = s


@njit(cache=True, nogil=True, fastmath=_FM)
def _modal_step(lam, g0, g1, cm, e, d, state, u_now, u_next, y_out):
    """One step ``x_k → x_{k+1}``, ``y_out = y_{k+1}``."""
    p = lam.shape[1]
    n_in = u_now.size
    n_out = y_out.size
    zr = state[:p]
    zi = state[p:]
    lr = lam[0]
    li = lam[1]
    foh = g1.shape[0] > 0
    for r in range(n_out):
        y_out[r] = 0.0
    # one pass over the modes per input (streaming, vectorised), then the readout
    for i in range(p):
        a = zr[i]
        b = zi[i]
        zr[i] = lr[i] * a - li[i] * b
        zi[i] = lr[i] * b + li[i] * a
    for j in range(n_in):
        u0 = u_now[j]
        gr = g0[j]
        gi = g0[n_in + j]
        if foh:
            u1 = u_next[j]
            hr = g1[j]
            hi = g1[n_in + j]
            for i in range(p):
                zr[i] += gr[i] * u0 + hr[i] * u1
                zi[i] += gi[i] * u0 + hi[i] * u1
        else:
            for i in range(p):
                zr[i] += gr[i] * u0
                zi[i] += gi[i] * u0
    _modal_readout(cm, state, y_out)
    for r in range(n_out):
        s = y_out[r]
        for j in range(n_in):
            s += d[r, j] * u_next[j]
        y_out[r] = s


@njit(cache=True, nogil=True, fastmath=_FM)
def _modal_output(lam, g0, g1, cm, e, d, state, u, y_out):
    """``y_out = C x + D u`` (no state change)."""
    _modal_readout(cm, state, y_out)
    for r in range(y_out.size):
        s = y_out[r]
        for j in range(u.size):
            s += d[r, j] * u[j]
        y_out[r] = s


class Kernels(NamedTuple):
    """The compiled per-step functions of one implementation; call as ``f(*arrays, …)``."""

    step: object
    propagate: object
    complete: object
    output: object


DENSE_KERNELS = Kernels(_dense_step, _dense_propagate, _dense_complete, _dense_output)
MODAL_KERNELS = Kernels(_modal_step, _modal_propagate, _modal_complete, _modal_output)


def _phi12(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``φ1(z) = (eᶻ−1)/z`` and ``φ2(z) = (eᶻ−1−z)/z²`` elementwise, series near 0."""
    z = np.asarray(z, complex)
    small = np.abs(z) < 0.5
    p1 = np.empty_like(z)
    p2 = np.empty_like(z)
    zb = z[~small]
    ez = np.exp(zb)
    p1[~small] = (ez - 1.0) / zb
    p2[~small] = (ez - 1.0 - zb) / zb**2
    zs = z[small]
    s1 = np.zeros_like(zs)
    s2 = np.zeros_like(zs)
    term = np.ones_like(zs)  # z^n / n!
    fact1, fact2 = 1.0, 2.0  # (n+1)!/n!, (n+2)!/n!
    for n in range(30):
        s1 += term / fact1
        s2 += term / fact2
        term = term * zs / (n + 1)
        fact1 = n + 2.0
        fact2 = (n + 2.0) * (n + 3.0)
    p1[small] = s1
    p2[small] = s2
    return p1, p2


def _dense(x) -> np.ndarray:
    return np.asarray(x.toarray() if sp.issparse(x) else x, dtype=float)


class AttachedBuilding(NamedTuple):
    """A linear shear building solved with the soil (design §2.4): branch coupling
    ``coupling = B_j`` (``n × m``), floor ``masses``, ``damping`` and ``stiffness`` on the
    floor displacements relative to the moving base, standing on ``platform``."""

    platform: str
    coupling: np.ndarray
    masses: np.ndarray
    damping: np.ndarray
    stiffness: np.ndarray

    def attach(self, mass: np.ndarray, damping: np.ndarray, stiffness: np.ndarray,
               b_in: np.ndarray, readout: np.ndarray, n_groups: int, group: int | None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The soil's ``M, C, K, B_in`` and platform readout with the building's storeys
        appended; its record ``ü_gj`` loads through load group ``group`` when that group
        carries the same record, else as one more input after the ``n_groups`` groups."""
        m, n = mass.shape[0], self.masses.size
        bj = np.asarray(self.coupling, float)
        mj = np.diag(np.asarray(self.masses, float))
        big_m = np.block([[mass + bj.T @ mj @ bj, bj.T @ mj], [mj @ bj, mj]])
        big_c = np.zeros((m + n, m + n))
        big_k = np.zeros((m + n, m + n))
        big_c[:m, :m], big_c[m:, m:] = damping, self.damping
        big_k[:m, :m], big_k[m:, m:] = stiffness, self.stiffness
        ground = -np.concatenate([bj.T @ self.masses, self.masses])[:, None]
        inputs = np.vstack([b_in, np.zeros((n, b_in.shape[1]))])
        if group is not None:
            inputs[:, group] += ground[:, 0]
            big_b = inputs
        else:
            big_b = np.hstack([inputs[:, :n_groups], ground, inputs[:, n_groups:]])
        return big_m, big_c, big_k, big_b, np.hstack([readout, np.zeros((readout.shape[0], n))])


# --------------------------------------------------------------------------- the class
class SoilStateSpace:
    """Exact discrete state-space model of ``M q̈ + C q̇ + K q = B_in u`` (design §2.5).

    Parameters: ``K_star``, ``C_star`` (``m × m``; ``C*`` may be full), ``B_in`` (``m × n_in``),
    ``dt``; ``M_star`` (default ``I``); output readouts ``out_pos``, ``out_vel``, ``out_acc``
    (each ``n_r × m`` or ``None``), stacked in that order in ``y``; ``hold`` ``"foh"`` (default)
    or ``"zoh"``; ``method`` ``"auto"`` (modal unless ill-conditioned), ``"modal"`` (raise if
    ill-conditioned) or ``"dense"``; ``cond_limit`` on the 1-norm condition number of the
    (scaled) eigenvector matrix.

    State vectors come from :meth:`new_state`; their layout depends on :attr:`method`
    (physical ``[q, q̇]`` for dense, ``[Re z, Im z]`` for modal): use :meth:`physical` /
    :meth:`new_state` to convert. The per-step methods write into the caller's arrays.
    """

    def __init__(self, K_star, C_star, B_in, dt: float, *, M_star=None,
                 out_pos: np.ndarray | None = None, out_vel: np.ndarray | None = None,
                 out_acc: np.ndarray | None = None, hold: Hold = "foh", method: Method = "auto",
                 cond_limit: float = 1e8) -> None:
        k = _dense(K_star)
        c = _dense(C_star)
        b_in = np.atleast_2d(_dense(B_in))
        m = k.shape[0]
        if b_in.shape[0] != m and b_in.shape[1] == m:
            raise ValueError(f"B_in must be m × n_in = {m} × n_in, got {b_in.shape}")
        if k.shape != (m, m) or c.shape != (m, m) or b_in.shape[0] != m:
            raise ValueError(f"K*, C* must be {m}×{m} and B_in {m}×n_in; got {k.shape}, "
                             f"{c.shape}, {b_in.shape}")
        if dt <= 0.0:
            raise ValueError(f"dt must be positive, got {dt}")
        if hold not in ("zoh", "foh"):
            raise ValueError(f"hold must be 'zoh' or 'foh', not {hold!r}")
        if method not in ("auto", "modal", "dense"):
            raise ValueError(f"method must be 'auto', 'modal' or 'dense', not {method!r}")
        mm = np.eye(m) if M_star is None else _dense(M_star)
        self.m = m
        self.n_in = b_in.shape[1]
        self.dt = float(dt)
        self.hold: Hold = hold
        # continuous state space x = [q, v]
        minv_k = np.linalg.solve(mm, k)
        minv_c = np.linalg.solve(mm, c)
        minv_b = np.linalg.solve(mm, b_in)
        a = np.zeros((2 * m, 2 * m))
        a[:m, m:] = np.eye(m)
        a[m:, :m] = -minv_k
        a[m:, m:] = -minv_c
        b = np.zeros((2 * m, self.n_in))
        b[m:] = minv_b
        rows_c, rows_d = [], []
        for kind, t in (("pos", out_pos), ("vel", out_vel), ("acc", out_acc)):
            if t is None:
                continue
            t = np.atleast_2d(np.asarray(t, float))
            if t.shape[1] != m:
                raise ValueError(f"out_{kind} must have {m} columns, got {t.shape}")
            cc = np.zeros((t.shape[0], 2 * m))
            dd = np.zeros((t.shape[0], self.n_in))
            if kind == "pos":
                cc[:, :m] = t
            elif kind == "vel":
                cc[:, m:] = t
            else:
                cc[:, :m] = -t @ minv_k
                cc[:, m:] = -t @ minv_c
                dd = t @ minv_b
            rows_c.append(cc)
            rows_d.append(dd)
        self.C = np.vstack(rows_c) if rows_c else np.zeros((0, 2 * m))
        self.D = np.vstack(rows_d) if rows_d else np.zeros((0, self.n_in))
        self.n_out = self.C.shape[0]
        self.A = a
        self.B = b
        self.cond = float("nan")
        self.info: dict[str, object] = {}

        chosen = method
        if method in ("auto", "modal"):
            ok, why = self._build_modal(k, mm, cond_limit)
            if not ok:
                if method == "modal":
                    raise ValueError(f"modal form rejected: {why}")
                chosen = "dense"
                self.info["fallback"] = why
            else:
                chosen = "modal"
        if chosen == "dense":
            self._build_dense()
        self.method: Literal["modal", "dense"] = chosen
        self.n_state = 2 * self.m if chosen == "dense" else 2 * self.arrays[0].shape[1]
        self.input_names: list[str] = [f"u{j}" for j in range(self.n_in)]
        self.output_names: list[str] = [f"y{r}" for r in range(self.n_out)]

    # ------------------------------------------------------------------ construction
    def _build_dense(self) -> None:
        phi, g0, g1 = discretize(self.A, self.B, self.dt, self.hold)
        cm = np.ascontiguousarray(self.C)
        d = np.ascontiguousarray(self.D)
        e = cm @ g1 + d if g1.shape[1] else d.copy()
        self.E = e
        work = np.zeros(2 * self.m)
        self.arrays = (np.ascontiguousarray(phi), np.ascontiguousarray(g0),
                       np.ascontiguousarray(g1), cm, np.ascontiguousarray(e), d, work)
        self.kernels = DENSE_KERNELS

    def _build_modal(self, k: np.ndarray, mm: np.ndarray, cond_limit: float
                     ) -> tuple[bool, str]:
        m = self.m
        # scale q by s = √(K_ii/M_ii) so that the eigenvectors of lightly damped modes are
        # near-orthogonal (for K* = diag ω², M* = I each 2×2 block becomes ω[[0,1],[−1,−2ζ]])
        dk = np.abs(np.diag(k))
        dm = np.abs(np.diag(mm))
        s = np.sqrt(np.where((dk > 0) & (dm > 0), dk / np.where(dm > 0, dm, 1.0), 1.0))
        s = np.where(s > 0, s, 1.0)
        sc = np.concatenate([s, np.ones(m)])
        a_s = self.A * sc[:, None] / sc[None, :]
        try:
            lam, v = np.linalg.eig(a_s)
        except np.linalg.LinAlgError as exc:  # pragma: no cover
            return False, f"eigen-solve failed: {exc}"
        if not np.all(np.isfinite(lam)):
            return False, "non-finite eigenvalues"
        try:
            vinv = np.linalg.inv(v)
        except np.linalg.LinAlgError:
            return False, "singular eigenvector matrix (defective state matrix)"
        cond = float(np.linalg.norm(v, 1) * np.linalg.norm(vinv, 1))
        self.cond = cond
        if not np.isfinite(cond) or cond > cond_limit:
            return False, f"eigenvector condition number {cond:.3g} > {cond_limit:.3g}"
        resid = float(np.abs(a_s @ v - v * lam[None, :]).max()
                      / max(np.abs(a_s).max(), 1e-300))
        if resid > 1e-8:
            return False, f"eigen residual {resid:.3g}"
        if float(np.real(lam).max()) >= 0.0:
            self.info["unstable_eigenvalue"] = float(np.real(lam).max())
        # one coordinate per conjugate pair (Im > 0) and every real eigenvalue
        pair = lam.imag > 0.0
        real = lam.imag == 0.0
        n_neg = int(np.count_nonzero(lam.imag < 0.0))
        if n_neg != int(np.count_nonzero(pair)):
            return False, "eigenvalues not in conjugate pairs"
        sel = pair | real
        weight = np.where(pair[sel], 2.0, 1.0)
        lam_s = lam[sel]
        v_s = v[:, sel]
        w_s = vinv[sel]
        # real eigenvalues: LAPACK returns real vectors; enforce
        rr = real[sel]
        v_s[:, rr] = v_s[:, rr].real
        w_s[rr] = w_s[rr].real
        h = self.dt
        z = lam_s * h
        p1, p2 = _phi12(z)
        bw = w_s @ (self.B * sc[:, None])  # Ṽ⁻¹ S B
        if self.hold == "foh":
            g0c = (h * (p1 - p2))[:, None] * bw
            g1c = (h * p2)[:, None] * bw
        else:
            g0c = (h * p1)[:, None] * bw
            g1c = np.zeros((lam_s.size, 0), complex)
        cmc = (self.C / sc[None, :]) @ v_s * weight[None, :]  # C S⁻¹ Ṽ, ×2 for pairs
        g0c[rr] = g0c[rr].real
        if g1c.shape[1]:
            g1c[rr] = g1c[rr].real
        ez = np.exp(z)
        ez[rr] = ez[rr].real
        lam_arr = np.ascontiguousarray(np.vstack([ez.real, ez.imag]))

        def ri(x: np.ndarray) -> np.ndarray:  # (p, n) complex → (2n, p) real [Re; Im]
            return np.ascontiguousarray(np.vstack([x.real.T, x.imag.T]))

        g0 = ri(g0c)
        g1 = ri(g1c) if g1c.shape[1] else np.zeros((0, lam_s.size))
        cm = np.ascontiguousarray(np.vstack([cmc.real, cmc.imag]))
        d = np.ascontiguousarray(self.D)
        e = d + (np.real(cmc @ g1c) if g1c.shape[1] else 0.0)
        self.E = np.ascontiguousarray(e)
        self.arrays = (lam_arr, g0, g1, cm, self.E, d)
        self.kernels = MODAL_KERNELS
        self._modal = {"v": v_s / sc[:, None], "w": w_s * sc[None, :], "weight": weight,
                       "real": rr, "lam": lam_s}
        self.info.update(cond=cond, eig_residual=resid, pairs=int(pair.sum()),
                         real_modes=int(real.sum()))
        return True, ""

    # ------------------------------------------------------------------ state handling
    def new_state(self, q0: np.ndarray | None = None, v0: np.ndarray | None = None
                  ) -> np.ndarray:
        """A state vector for the kernels, from physical ``q, q̇`` (zeros by default)."""
        x = np.zeros(2 * self.m)
        if q0 is not None:
            x[:self.m] = q0
        if v0 is not None:
            x[self.m:] = v0
        if self.method == "dense":
            return x
        z = self._modal["w"] @ x
        return np.concatenate([z.real, z.imag])

    def physical(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(q, q̇)`` of a state vector."""
        if self.method == "dense":
            return state[:self.m].copy(), state[self.m:].copy()
        p = state.size // 2
        z = state[:p] + 1j * state[p:]
        x = np.real(self._modal["v"] @ (z * self._modal["weight"]))
        return x[:self.m], x[self.m:]

    # ------------------------------------------------------------------ per-step calls
    def step(self, state: np.ndarray, u_now: np.ndarray, u_next: np.ndarray,
             y_out: np.ndarray) -> None:
        """Advance ``state`` from ``t_k`` to ``t_{k+1}``; ``y_out ← y_{k+1}`` (uses ``u_next``)."""
        self.kernels.step(*self.arrays, state, u_now, u_next, y_out)

    def propagate(self, state: np.ndarray, u_now: np.ndarray, y_pre: np.ndarray) -> None:
        """First half of a step: ``x ← Φ x + Γ0 u_k``; ``y_pre ← C x`` (see module doc)."""
        self.kernels.propagate(*self.arrays, state, u_now, y_pre)

    def complete(self, state: np.ndarray, u_next: np.ndarray, y_pre: np.ndarray,
                 y_out: np.ndarray) -> None:
        """Second half: ``x ← x + Γ1 u_{k+1}``; ``y_out ← y_pre + E u_{k+1}``."""
        self.kernels.complete(*self.arrays, state, u_next, y_pre, y_out)

    def output(self, state: np.ndarray, u: np.ndarray, y_out: np.ndarray) -> None:
        """``y_out ← C x + D u`` at the current state."""
        self.kernels.output(*self.arrays, state, u, y_out)

    def simulate(self, u: np.ndarray, q0: np.ndarray | None = None,
                 v0: np.ndarray | None = None) -> np.ndarray:
        """Offline run over an input history ``u`` (``N × n_in``); returns ``y`` (``N × n_out``)."""
        u = np.ascontiguousarray(np.atleast_2d(np.asarray(u, float)))
        if u.shape[1] != self.n_in and u.shape[0] == self.n_in:
            u = np.ascontiguousarray(u.T)
        state = self.new_state(q0, v0)
        y = np.zeros((u.shape[0], self.n_out))
        if u.shape[0] == 0:
            return y
        self.output(state, u[0], y[0])
        step = self.kernels.step
        arrays = self.arrays
        for k in range(u.shape[0] - 1):
            step(*arrays, state, u[k], u[k + 1], y[k + 1])
        return y

    # ------------------------------------------------------------------ analysis
    def discrete_matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                         np.ndarray]:
        """Physical-coordinate ``(Φ, Γ0, Γ1, C, D)`` (dense; for stability analysis, small m)."""
        if self.method == "dense":
            phi, g0, g1 = self.arrays[0], self.arrays[1], self.arrays[2]
            return phi.copy(), g0.copy(), g1.copy(), self.C.copy(), self.D.copy()
        return (*discretize(self.A, self.B, self.dt, self.hold), self.C.copy(), self.D.copy())

    def free_readout(self, rows: Sequence[int], steps: int) -> np.ndarray:
        """``C[rows] Φ^steps`` on the kernels' state vector (``len(rows) × n_state``): the
        outputs ``rows`` of the free response ``steps`` steps after a state (zero input)."""
        rows = list(rows)
        if self.method == "dense":
            phi, cm = self.arrays[0], self.arrays[3]
            return np.ascontiguousarray(cm[rows] @ np.linalg.matrix_power(phi, steps))
        lam_arr, cm = self.arrays[0], self.arrays[3]
        power = np.ones(lam_arr.shape[1], complex)
        lam = lam_arr[0] + 1j * lam_arr[1]
        for _ in range(steps):  # as the kernel rotates, step by step
            power = power * lam
        c = (cm[rows] + 1j * cm[[self.n_out + r for r in rows]]) * power[None, :]
        return np.ascontiguousarray(np.hstack([c.real, -c.imag]))

    def warmup(self) -> None:
        """Compile (or load from cache) the kernels on copies; no effect on any state."""
        st = self.new_state()
        u = np.zeros(self.n_in)
        y = np.zeros(self.n_out)
        yp = np.zeros(self.n_out)
        arrays = tuple(a.copy() for a in self.arrays)
        self.kernels.step(*arrays, st, u, u, y)
        self.kernels.propagate(*arrays, st, u, yp)
        self.kernels.complete(*arrays, st, u, yp, y)
        self.kernels.output(*arrays, st, u, y)

    # ------------------------------------------------------------------ the branch model
    @classmethod
    def for_branch(cls, soil, platforms: Sequence[str], dt: float, *,
                   building: AttachedBuilding | None = None, ground_group: int | None = None,
                   hold: Hold = "foh",
                   method: Method = "auto", cond_limit: float = 1e8) -> SoilStateSpace:
        """Eq. 8 for a :class:`rtdst.branch.model.SoilModel` (reduced or small full-order).

        Inputs ``u = [g_1 … g_k, V_p1, Mot_p1, V_p2, Mot_p2, …]``: the ``k`` soil load-group
        accelerations (``F* = −load · g``) then, per platform in ``platforms``, the base shear
        and overturning moment ``R_jᵀ M_j a_j`` of the building(s) on it (summed when several
        stand on one), so ``B_in = [−load, −T_p1ᵀ, −T_p2ᵀ, …]`` (``B_jᵀ M_j a_j = T_jᵀ [V, Mot]``).
        Outputs ``y = [u_c, φ_c per platform …, ü_c, φ̈_c per platform …]``.

        ``building`` (the ``stabilised`` coupling's model of the physical building, design
        §2.5) is solved with the soil as in the monolithic equations (design §2.4): the
        state gains its storeys ``q_j`` (relative to the moving base), ``M = [[M_s + B_jᵀ
        M_j B_j, B_jᵀ M_j], [M_j B_j, M_j]]``, and the record under it ``ü_gj`` loads
        ``−[B_jᵀ; I] M_j 1 ü_gj``: through load group ``ground_group`` where that group is
        the same record, else as one more input after the load groups. Its platform's ``V,
        Mot`` are then what the building does beyond the model.
        """
        mass = _dense(soil.mass)
        stiffness, damping = _dense(soil.stiffness), _dense(soil.damping)
        readouts = [np.asarray(soil.readout[p], float) for p in platforms]
        load = -np.asarray(soil.load, float)
        m, k = mass.shape[0], load.shape[1]
        b_in = np.hstack([load] + [-t.T for t in readouts])
        t_all = np.vstack(readouts) if readouts else np.zeros((0, m))
        ground: list[str] = []
        if building is not None:
            mass, damping, stiffness, b_in, t_all = building.attach(
                mass, damping, stiffness, b_in, t_all, k, ground_group)
            ground = [f"ug[{building.platform}]"] if ground_group is None else []
        ss = cls(stiffness, damping, b_in, dt, M_star=mass, out_pos=t_all, out_acc=t_all,
                 hold=hold, method=method, cond_limit=cond_limit)
        ss.input_names = [f"g{i}" for i in range(k)] + ground + [
            f"{q}[{p}]" for p in platforms for q in ("V", "Mot")]
        ss.output_names = ([f"{q}[{p}]" for p in platforms for q in ("u_c", "phi_c")]
                           + [f"{q}[{p}]" for p in platforms for q in ("a_c", "phi_dd_c")])
        return ss

    def __repr__(self) -> str:
        return (f"SoilStateSpace(m={self.m}, n_in={self.n_in}, n_out={self.n_out}, "
                f"dt={self.dt:g}, hold={self.hold!r}, method={self.method!r}, "
                f"cond={self.cond:.3g})")
