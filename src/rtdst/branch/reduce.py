"""Modal reduction of the soil substructure D (paper Eq. 1–3, design §2.1).

Candidate modes of ``K φ = λ M φ`` (Eq. 1) are mass-normalised (``φᵀ M φ = I``), ranked by
their effective mass in ``x`` (``Γ_i = φ_iᵀ M r_x``, ratio ``Γ_i² / r_xᵀ M r_x``) and kept,
largest first, until the cumulative ratio reaches the target (paper Table 3: 95 %) or a
given count (Eq. 2). The retained basis gives ``M* = I``, ``K* = diag ω²`` and the full
``C* = φᵀ (a0 M + a1 K + C_boundary) φ`` (Eq. 3; with boundary dashpots it is not diagonal).

How the eigenproblem is solved, and why (measured on the paper's 3-D block: 10,692 nodes,
30,294 free DOFs, viscoelastic sides, 2 cores):

- **Mirror symmetry.** On the whole model one SuperLU factorisation takes ~8 s, each solve
  ~0.1 s, and 95 % needs 160 candidates: 115 s. The block, its layers, its boundary and the
  paper's platforms are mirror-symmetric about ``y = W/2`` and ``x = L/2``. A mirror ``S``
  (a signed permutation of the DOFs) that commutes with ``K`` and ``M`` splits the modes into
  ``S``-even and ``S``-odd ones; ``r_x`` has a definite parity (even for the ``y`` mirror, odd
  for the ``x`` mirror), so modes of the other parity have ``Γ = φᵀ M r_x = 0`` exactly and
  are never retained. The eigenproblem is therefore solved in the subspace of ``r_x``'s
  parity, ``K_s = Qᵀ K Q`` with ``Q`` the orthonormal basis of orbit sums: its modes are
  *exactly* the modes of the full model that can participate (same 14 modes, same
  frequencies). The mirrors are found numerically (mid-planes of the node bounding box,
  horizontal axes) and used only if ``S K Sᵀ = K`` and ``S M Sᵀ = M`` to round-off and
  ``S r_x = ±r_x``; otherwise the full model is solved. The paper's block becomes a quarter
  (7,497 DOFs: LU ~0.7 s, solve ~10 ms, 40 candidates, 2–5 s in all). For the same count
  the subspace's candidates reach higher frequencies than the full model's, so with a count
  the ranking may pick a participating mode the full model's pool did not reach.
  (The dropped ``x``-even modes, platforms moving in opposition, have no ``x`` participation:
  the ranking of the paper drops them too; the static correction restores their static part.)
- **Shift-invert Lanczos** (ARPACK ``eigsh``), ``σ = 0`` (the bottom is fixed), one SuperLU
  factorisation reused through ``OPinv``. Candidates come in batches of 40: when they do not
  reach the target, the next batch is computed on the operator deflated by the modes found
  (``(I − Φ Φᵀ M) K⁻¹``), so growing never repeats work. With a fixed count ``m`` the
  ``min(2 m, max_candidates)`` lowest modes are the candidates. Problems of at most 300 DOFs,
  or asking for more than half of the modes, are solved densely.

Design §13 adds what follows. ``criterion = "platform"`` keeps, beyond the participation
modes, those that bound the platforms' dynamic flexibility error up to a band, and always
applies the static correction (§13.1). The default eigen-solver is block Krylov from the loads
(load-dependent Ritz vectors, one sparse factorisation of :data:`FACTORISATIONS`): it computes
only the modes the loads excite, with the same candidate pool as the Lanczos solver described above,
which stays available as ``solver = "lanczos"`` (§13.2).

The optional static (residual-flexibility) correction augments the basis with ``K⁻¹ f`` for
the platform interface loads ``f = T_jᵀ e`` (unit force and moment) and the earthquake
pattern ``M r_x``, M-orthogonalised against the modes, followed by a Rayleigh–Ritz step so
that the basis keeps ``M* = I``, ``K* = diag ω²``; ``K⁻¹ f`` is exact (assembled from the
mirror subspaces). The platforms' static flexibility ``T K⁻¹ Tᵀ`` is then exact (to 1e-13);
with the 95 % modes alone it is far too stiff: on the paper's 3-D soil 73 % low in
translation and 99 % in rocking (2-D: 42 % and 96 %).
"""

from __future__ import annotations

import importlib.util
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal, NoReturn

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.spatial import cKDTree

from rtdst.branch.section import ModeSection, SoilModes
from rtdst.interrupts import check_stop

if TYPE_CHECKING:
    from rtdst.config import SystemConfig

Progress = Callable[[str, float], None] | None
Criterion = Literal["participation", "platform"]
Solver = Literal["krylov", "lanczos"]

_DENSE_LIMIT = 300          # solve eigenproblems of at most this many DOFs densely
_BATCH = 40                 # candidates per Lanczos batch (ncv = 2 b + 1)
_SYMMETRY_RTOL = 1e-10      # relative Frobenius tolerance of the mirror commutation checks
_ORTHO_RTOL = 1e-10         # static vectors below this relative M-norm are dependent
_RITZ_RTOL = 1e-4           # Ritz pair converged: residual below this fraction of its value
_KRYLOV_STEP = 64           # at least this many vectors (or 10 %) between checks
_START_BANDS = 32           # the Krylov start block splits M r_x into this many loads


class ReductionError(RuntimeError):
    """The modal reduction cannot meet what the configuration asks for."""


@dataclass(frozen=True)
class DofLayout:
    """Where each (free) DOF lives; it lets :func:`find_symmetry` look for mirrors.

    ``owner[node * dim + component]`` is the free DOF that carries that nodal displacement
    (−1 if fixed); several nodal displacements may share one free DOF (tied sides).
    """

    coords: np.ndarray      # (n_nodes, dim), x first, vertical last
    owner: np.ndarray       # (n_nodes * dim,) free DOF index or −1
    node: np.ndarray        # (n_dofs,) a node of each free DOF
    component: np.ndarray   # (n_dofs,) its component: 0 = x, then y (3-D), vertical last

    @classmethod
    def from_nodes(cls, coords: np.ndarray, node: np.ndarray,
                   component: np.ndarray) -> DofLayout:
        """Each free DOF is the displacement ``component`` of ``node``."""
        coords = np.asarray(coords, dtype=float)
        node, component = np.asarray(node), np.asarray(component)
        owner = np.full(coords.size, -1)
        owner[node * coords.shape[1] + component] = np.arange(node.size)
        return cls(coords, owner, node, component)

    @classmethod
    def from_expansion(cls, coords: np.ndarray, P: sp.sparray) -> DofLayout | None:
        """From a 0/1 expansion ``u_full = P u_free`` with node-interleaved full DOFs.

        (scikit-fem's ``ElementVector`` numbering, ``node * dim + component``); ``None`` if
        ``P`` is not of that kind.
        """
        coords = np.asarray(coords, dtype=float)
        n_full = coords.size
        P = sp.csc_array(P)
        if P.shape[0] != n_full:
            P = sp.csc_array(P.T)
        if P.shape[0] != n_full or not np.allclose(P.data, 1.0):
            return None
        counts = np.diff(P.indptr)
        rows = np.bincount(P.indices, minlength=n_full)
        if np.any(counts == 0) or np.any(rows > 1):
            return None
        owner = np.full(n_full, -1)
        owner[P.indices] = np.repeat(np.arange(P.shape[1]), counts)
        first = P.indices[P.indptr[:-1]]
        dim = coords.shape[1]
        return cls(coords, owner, first // dim, first % dim)


@dataclass(frozen=True)
class Candidates:
    """Every candidate mode computed (frequency order): the data of the mode table."""

    frequencies_hz: np.ndarray
    ratio: np.ndarray


@dataclass
class ModalBasis:
    """Result of :func:`modal_reduction` on plain matrices (Eq. 2–3), frequency order."""

    omega: np.ndarray               # (m,) rad/s
    shapes: np.ndarray              # (n, m), φᵀ M φ = I
    damping: np.ndarray             # (m, m) C* = φᵀ C_D φ, full
    rayleigh: tuple[float, float]   # (a0, a1)
    participation: np.ndarray       # (m,) Γ_i² / r_xᵀ M r_x
    total_mass: float               # r_xᵀ M r_x
    candidates: Candidates
    is_static: np.ndarray           # (m,) True for static-correction (Ritz) vectors
    info: dict[str, Any] = field(default_factory=dict)


# --------------------------------------------------------------------------------------------
# mirror symmetry


@dataclass(frozen=True)
class _Mirror:
    """Signed permutation ``S e_i = sign_i e_{perm_i}`` (an involution) of a mirror plane."""

    axis: int
    position: float
    perm: np.ndarray
    sign: np.ndarray

    def apply(self, v: np.ndarray) -> np.ndarray:
        return self.sign * v[self.perm]

    def commutes(self, a: sp.sparray) -> bool:
        a = sp.csr_array(a)
        d = sp.diags_array(self.sign)
        diff = d @ a[self.perm][:, self.perm] @ d - a
        return _fro(diff) <= _SYMMETRY_RTOL * _fro(a)


def _fro(a: sp.sparray) -> float:
    a = sp.csr_array(a)
    return float(np.sqrt(np.sum(a.data**2)))


def _mirror(layout: DofLayout, axis: int, position: float) -> _Mirror | None:
    coords = layout.coords
    reflected = coords.copy()
    reflected[:, axis] = 2.0 * position - reflected[:, axis]
    tol = 1e-7 * max(float(np.ptp(coords, axis=0).max()), 1.0)
    dist, image = cKDTree(coords).query(reflected, distance_upper_bound=tol)
    if not np.all(np.isfinite(dist)):
        return None
    dim = coords.shape[1]
    perm = layout.owner[image[layout.node] * dim + layout.component]
    if np.any(perm < 0) or np.any(perm[perm] != np.arange(perm.size)):
        return None
    sign = np.where(layout.component == axis, -1.0, 1.0)
    return _Mirror(axis, float(position), perm, sign)


@dataclass
class _Symmetry:
    """Commuting mirrors of (K, M) and ``r_x``'s parity under each (+1 even, −1 odd)."""

    mirrors: list[_Mirror]
    parity: tuple[float, ...]

    def describe(self) -> list[str]:
        names = "xyz"
        return [f"{names[m.axis]} = {m.position:g} ({'even' if p > 0 else 'odd'})"
                for m, p in zip(self.mirrors, self.parity, strict=True)]

    def characters(self) -> list[tuple[float, ...]]:
        """All parity combinations, ``r_x``'s first."""
        out = [self.parity]
        for bits in range(1 << len(self.mirrors)):
            c = tuple(-1.0 if bits >> i & 1 else 1.0 for i in range(len(self.mirrors)))
            if c != self.parity:
                out.append(c)
        return out

    def basis(self, character: tuple[float, ...]) -> sp.csc_array:
        """Orthonormal basis ``Q`` of ``{v : S_i v = c_i v}`` (orbit sums, disjoint supports)."""
        n = self.mirrors[0].perm.size
        elems = [(np.arange(n), np.ones(n), 1.0)]
        for m, c in zip(self.mirrors, character, strict=True):
            elems += [(m.perm[p], s * m.sign[p], x * c) for p, s, x in elems]
        reps = np.flatnonzero(np.min([p for p, _, _ in elems], axis=0) == np.arange(n))
        rows = np.concatenate([p[reps] for p, _, _ in elems])
        vals = np.concatenate([x * s[reps] for _, s, x in elems])
        cols = np.tile(np.arange(reps.size), len(elems))
        q = sp.csc_array(sp.coo_array((vals, (rows, cols)), shape=(n, reps.size)))
        q.sum_duplicates()
        q.eliminate_zeros()
        norms = np.sqrt(np.asarray(q.multiply(q).sum(axis=0)).ravel())
        keep = np.flatnonzero(norms > 0)
        return sp.csc_array(q[:, keep] @ sp.diags_array(1.0 / norms[keep]))


def find_symmetry(layout: DofLayout, K: sp.sparray, M: sp.sparray,
                  r: np.ndarray) -> _Symmetry | None:
    """Mirror planes (horizontal mid-planes of the node bounding box) that ``K``, ``M`` obey."""
    coords = layout.coords
    mirrors: list[_Mirror] = []
    parity: list[float] = []
    rnorm = float(np.linalg.norm(r))
    for axis in range(coords.shape[1] - 1):
        mid = 0.5 * (coords[:, axis].min() + coords[:, axis].max())
        mirror = _mirror(layout, axis, mid)
        if mirror is None:
            continue
        image = mirror.apply(r)
        p = 1.0 if float(image @ r) >= 0 else -1.0
        if np.linalg.norm(image - p * r) > _SYMMETRY_RTOL * rnorm:
            continue
        if mirror.commutes(K) and mirror.commutes(M):
            mirrors.append(mirror)
            parity.append(p)
    return _Symmetry(mirrors, tuple(parity)) if mirrors else None


# --------------------------------------------------------------------------------------------
# eigen solution


FACTORISATIONS: tuple[str, ...] = ("pardiso", "cholmod", "superlu")
"""The sparse factorisations of ``K`` in order of preference; the first one installed is
used (design §13.2): PARDISO (``pip install rtdst[pardiso]``: Intel MKL through
``pypardiso``, ~1 GB), CHOLMOD (``cholespy``, if installed), SuperLU (SciPy, always)."""


def factorisation() -> str:
    """The name (of :data:`FACTORISATIONS`) of the factorisation a reduction uses here."""
    for name in FACTORISATIONS:
        if name == "superlu" or importlib.util.find_spec(_MODULES[name]) is not None:
            return name
    return "superlu"


_MODULES = {"pardiso": "pypardiso", "cholmod": "cholespy"}


class _Factor:
    """One factorisation of ``K − σ M``: ``σ = 0``, or just below 0 if K is singular.

    By :func:`factorisation`: PARDISO (symmetric positive definite, nested-dissection
    ordering, both cores, no iterative refinement), CHOLMOD or SuperLU (design §13.2).
    """

    def __init__(self, K: sp.sparray, M: sp.sparray):
        self.sigma = 0.0
        try:
            self._solve = _factorise(K)
        except RuntimeError:    # singular (a rigid-body mode): shift below the spectrum
            self.sigma = -1e-8 * np.abs(K.diagonal()).mean() / np.abs(M.diagonal()).mean()
            self._solve = _factorise(K - self.sigma * M)

    def solve(self, b: np.ndarray) -> np.ndarray:
        return self._solve(np.asarray(b, dtype=float))


def _factorise(A: sp.sparray) -> Callable[[np.ndarray], np.ndarray]:
    """``b ↦ A⁻¹ b`` for a symmetric ``A``; ``RuntimeError`` if it is singular."""
    name = factorisation() if A.shape[0] > _DENSE_LIMIT else "superlu"
    if name == "pardiso":
        return _pardiso(A)
    if name == "cholmod":
        return _cholmod(A)
    lu = spla.splu(sp.csc_array(A), permc_spec="COLAMD")
    return lu.solve


def _pardiso(A: sp.sparray) -> Callable[[np.ndarray], np.ndarray]:
    import pypardiso

    upper = sp.csr_matrix(sp.triu(A, format="csr"))
    upper.sort_indices()
    solver = pypardiso.PyPardisoSolver(mtype=2, size_limit_storage=np.inf)  # real SPD
    try:
        solver.factorize(upper)
    except pypardiso.pardiso_wrapper.PyPardisoError as error:
        raise RuntimeError(f"PARDISO: {error}") from None
    if solver.get_iparm(14) > 0:            # perturbed pivots: singular to working precision
        raise RuntimeError("PARDISO: singular matrix")
    # no iterative refinement: the defaults filled in at factorisation ask for two steps on
    # every solve (each a residual and two more substitutions: 3-4x the solve time), which a
    # Cholesky factor without perturbed pivots does not need (residual 1e-14 either way, §13.2)
    solver.set_iparm(8, 0)

    def solve(b: np.ndarray) -> np.ndarray:
        x = solver.solve(upper, b)
        return x.reshape(b.shape)

    return solve


def _cholmod(A: sp.sparray) -> Callable[[np.ndarray], np.ndarray]:
    import cholespy

    csr = sp.csr_array(A)
    n = csr.shape[0]
    try:
        factor = cholespy.CholeskySolverD(n, csr.indptr.astype(np.int32),
                                          csr.indices.astype(np.int32),
                                          csr.data.astype(np.float64), cholespy.MatrixType.CSR)
    except ValueError as error:             # not positive definite
        raise RuntimeError(f"CHOLMOD: {error}") from None

    def solve(b: np.ndarray) -> np.ndarray:
        rhs = np.ascontiguousarray(b, dtype=np.float64)
        x = np.zeros_like(rhs)
        factor.solve(rhs, x)
        return x

    # CHOLMOD does not report a pivot at round-off: a singular A shows in the residual
    probe = np.random.default_rng(0).standard_normal(n)
    if np.linalg.norm(csr @ solve(probe) - probe) > 1e-8 * np.linalg.norm(probe):
        raise RuntimeError("CHOLMOD: singular matrix")
    return solve


class _Eigen:
    """Lowest eigenpairs of ``(K, M)``, computed incrementally (deflated batches)."""

    def __init__(self, K: sp.sparray, M: sp.sparray, max_size: int | None = None):
        self.K = sp.csc_array(K)
        self.M = sp.csc_array(M)
        self.n = K.shape[0]
        self.max_size = self.n if max_size is None else min(max_size, self.n)
        self.lam = np.zeros(0)
        self.phi = np.zeros((self.n, 0))
        self.factor: _Factor | None = None
        self.factor_seconds = 0.0
        self._dense: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def top(self) -> float:
        """The highest mode computed (the others lie above it); ``inf`` if all are."""
        return np.inf if self.lam.size >= self.n else float(self.lam[-1])

    @property
    def exhausted(self) -> bool:
        return self.lam.size >= self.max_size

    @property
    def known(self) -> int:
        """How many of the lowest modes are known: all computed ones."""
        return int(self.lam.size)

    def dual(self, Y: np.ndarray) -> np.ndarray:
        """``Yᵀ φ`` for every mode (``p × k``)."""
        return np.atleast_2d(np.asarray(Y).T @ self.phi)

    def shapes(self, which: np.ndarray) -> np.ndarray:
        return self.phi[:, which]

    def grow(self, k: int) -> None:
        """Have the ``k`` lowest modes (``k ≤ n``)."""
        k = min(k, self.n)
        have = self.lam.size
        if k <= have:
            return
        if self.n <= _DENSE_LIMIT or k > self.n // 2:      # most of the spectrum: dense
            if self._dense is None:
                self._dense = la.eigh(self.K.toarray(), self.M.toarray())
            lam, phi = self._dense[0][:k], self._dense[1][:, :k]
        else:
            lam, phi = self.lam, self.phi
            while lam.size < k:
                more_lam, more_phi = self._batch(min(_BATCH, k - lam.size), phi)
                lam = np.concatenate([lam, more_lam])
                phi = np.hstack([phi, more_phi])
        order = np.argsort(lam, kind="stable")
        self.lam, self.phi = lam[order], _mass_normalise(phi[:, order], self.M)

    def factorised(self) -> _Factor:
        """The factorisation of ``K − σ M`` (made when first needed)."""
        if self.factor is None:
            t0 = time.perf_counter()
            self.factor = _Factor(self.K, self.M)
            self.factor_seconds = time.perf_counter() - t0
        return self.factor

    def _batch(self, b: int, found: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The ``b`` lowest modes M-orthogonal to ``found``: Lanczos on the deflated operator."""
        factor, M = self.factorised(), self.M
        free = self.n - found.shape[1]
        if b >= free - 1:       # ARPACK needs k < n: finish densely in the complement
            return self._complement_dense(found)

        def opinv(x: np.ndarray) -> np.ndarray:
            y = factor.solve(np.ravel(x))
            if found.shape[1]:
                y -= found @ (found.T @ (M @ y))
            return y

        op = spla.LinearOperator((self.n, self.n), matvec=opinv, dtype=float)
        v0 = opinv(np.random.default_rng(1).standard_normal(self.n))
        ncv = min(free, max(2 * b + 1, b + 24))
        lam, phi = spla.eigsh(self.K, k=b, M=M, sigma=factor.sigma, OPinv=op, which="LM",
                              ncv=ncv, v0=v0)
        return lam, phi

    def _complement_dense(self, found: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        kd, md = self.K.toarray(), self.M.toarray()
        if found.shape[1]:
            basis = la.null_space(found.T @ md)
        else:
            basis = np.eye(self.n)
        lam, x = la.eigh(basis.T @ kd @ basis, basis.T @ md @ basis)
        return lam, basis @ x


class _Krylov:
    """Ritz pairs of ``(K, M)`` in the block Krylov space of the loads (design §13.2).

    The basis ``V`` (``Vᵀ M V = I``) spans ``{K⁻¹P, (K⁻¹M) K⁻¹P, …}`` for the load block ``P``
    (``M r_x`` and the platform loads): the load-dependent Ritz vectors of Wilson, Yuan &
    Dickens (1982), i.e. block Lanczos on ``K⁻¹M`` with full reorthogonalisation (CGS2). Only
    the modes these loads excite enter the space, so none of the modes that carry neither
    x-participation nor platform motion is computed. With ``K⁻¹M V_j = V C_j + V_{j+1} R``,
    ``T = Vᵀ M K⁻¹ M V`` gives Ritz values ``μ = 1/λ`` whose residual is ``‖R s_last‖``; a pair
    is kept (converged) when it is below ``_RITZ_RTOL μ``. One factorisation of ``K``.

    ``lam``/``phi`` hold the converged pairs (frequency order); ``top`` is the lowest
    unconverged Ritz value (the modes the loads still excite lie about there or higher).
    """

    def __init__(self, K: sp.sparray, M: sp.sparray, start: np.ndarray, max_candidates: int):
        self.K = sp.csc_array(K)
        self.M = sp.csc_array(M)
        self.n = K.shape[0]
        self.max_candidates = max_candidates
        self.max_size = min(max(2 * max_candidates, 200), self.n)
        self.start = np.asarray(start, dtype=float).reshape(self.n, -1)
        self.lam = np.zeros(0)
        self.indefinite = False
        self._S = np.zeros((0, 0))
        self.top = 0.0
        self._full = False              # no more vectors: the size limit ...
        self._invariant = False         # ... or an invariant space
        self.factor: _Factor | None = None
        self.factor_seconds = 0.0
        self._store = np.empty((self.n, self.max_size), order="F")   # V, preallocated
        self._m = 0
        self._T = np.zeros((0, 0))
        self._next: np.ndarray | None = None
        self._R = np.zeros((0, 0))
        self._last = 0

    factorised = _Eigen.factorised

    @property
    def exhausted(self) -> bool:
        """No more candidates: ``max_candidates`` converged, or no more vectors."""
        return self.lam.size >= self.max_candidates or self._full or self._invariant

    @property
    def known(self) -> int:
        """How many of the lowest excited modes are known: the converged pairs below the
        lowest Ritz value still converging (which stands for a mode not found yet)."""
        return int(np.searchsorted(self.lam, self.top))

    @property
    def size(self) -> int:
        """Vectors in the Krylov space."""
        return self._m

    @property
    def _V(self) -> np.ndarray:
        return self._store[:, : self._m]

    def dual(self, Y: np.ndarray) -> np.ndarray:
        """``Yᵀ φ`` for every converged pair, from the small space (``p × k``)."""
        Y = np.asarray(Y).reshape(self.n, -1)
        return (Y.T @ self._V[:, : self._S.shape[0]]) @ self._S

    def shapes(self, which: np.ndarray) -> np.ndarray:
        """Mass-normalised Ritz vectors of the pairs ``which``."""
        return self._V[:, : self._S.shape[0]] @ self._S[:, which]

    def _normalise(self, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``Y ≈ X R`` with ``Xᵀ M X = I``; for columns of unit M-norm before they were
        orthogonalised, directions below ``_ORTHO_RTOL`` are dependent and dropped."""
        w, u = la.eigh(Y.T @ (self.M @ Y))
        keep = w > _ORTHO_RTOL
        root = np.sqrt(w[keep])
        return Y @ (u[:, keep] / root), root[:, None] * u[:, keep].T

    def _unit(self, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Columns scaled to unit M-norm (loads of any units), and the scales."""
        d = np.sqrt(np.einsum("ij,ij->j", Y, self.M @ Y))
        d = np.where(d > 0, d, 1.0)
        return Y / d, d

    def _orthogonalise(self, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        C = np.zeros((self._V.shape[1], Y.shape[1]))
        for _ in range(2):
            c = self._V.T @ (self.M @ Y)
            Y = Y - self._V @ c
            C += c
        return Y, C

    def grow(self, k: int) -> None:
        """Extend the space by blocks until ``k`` more vectors are in it (or it is exhausted)."""
        factor = self.factorised()
        target = min(self._V.shape[1] + max(k - self.lam.size, 1), self.max_size)
        if self._V.shape[1] >= self.max_size:
            self._full = True
        if self._next is None and self._V.shape[1] == 0:
            self._next, _ = self._normalise(self._unit(factor.solve(self.start))[0])
        while self._V.shape[1] < target and not (self._full or self._invariant):
            block = self._next
            if block is None or block.shape[1] == 0:
                self._invariant = True
                break
            if self._V.shape[1] + block.shape[1] > self.max_size:
                self._full = True
                break
            Y, d = self._unit(factor.solve(self.M @ block))
            self._store[:, self._m:self._m + block.shape[1]] = block
            self._m += block.shape[1]
            Y, C = self._orthogonalise(Y)
            m = self._V.shape[1]
            T = np.zeros((m, m))
            T[: self._T.shape[0], : self._T.shape[1]] = self._T
            T[:, m - block.shape[1]:] = C * d
            T[m - block.shape[1]:, :] = (C * d).T
            self._T = T
            self._next, R = self._normalise(Y)
            self._R = R * d
            self._last = block.shape[1]
        self._ritz()

    def _ritz(self) -> None:
        mu, S = la.eigh(0.5 * (self._T + self._T.T))
        res = np.linalg.norm(self._R @ S[-self._last:, :], axis=0) if self._R.size else \
            np.zeros(mu.size)
        ok = (mu > 0) & (res <= _RITZ_RTOL * np.abs(mu))
        # a converged negative Ritz value: K − σ M is not positive definite
        self.indefinite = bool(np.any((mu < 0) & (res <= _RITZ_RTOL * np.abs(mu))))
        if self._invariant:                             # an invariant subspace: all exact
            ok = mu > 0
        sigma = self.factorised().sigma             # the operator is (K − σ M)⁻¹ M
        lam = sigma + 1.0 / mu[ok]
        order = np.argsort(lam)
        self.lam = lam[order]
        self._S = S[:, ok][:, order]            # Ritz vectors φ = V S (formed when asked)
        rest = mu[~ok & (mu > 0)]
        if rest.size:
            self.top = float(sigma + 1.0 / rest.max())
        else:
            self.top = np.inf if self._invariant else float(self.lam[-1])


def _inertia_bands(mr: np.ndarray, bands: int = _START_BANDS) -> np.ndarray:
    """``M r_x`` split into ``bands`` loads on consecutive DOFs (they add up to it): a block
    start that spans ``M r_x`` and lets each solve treat several vectors at once."""
    support = np.flatnonzero(mr)
    out = np.zeros((mr.size, min(bands, max(support.size, 1))))
    for k, part in enumerate(np.array_split(support, out.shape[1])):
        out[part, k] = mr[part]
    return out


def _solver(K: sp.sparray, M: sp.sparray, start: np.ndarray, max_candidates: int,
            krylov: bool) -> _Eigen | _Krylov:
    """Block Krylov from the loads ``start``, or shift-invert Lanczos (small problems, a fixed
    mode count, or when asked: design §13.2)."""
    if krylov and K.shape[0] > _DENSE_LIMIT:
        return _Krylov(K, M, start, max_candidates)
    return _Eigen(K, M, max_size=max_candidates)


def _describe(eig: _Eigen | _Krylov) -> str:
    if isinstance(eig, _Krylov):
        fmax = np.sqrt(max(float(eig.lam.max(initial=0.0)), 0.0)) / (2 * np.pi)
        return (f"Krylov space {eig.size} vectors, {eig.lam.size} modes converged "
                f"(up to {fmax:.3g} Hz)")
    return f"{eig.lam.size} lowest modes"


def _ratio(eig: _Eigen | _Krylov, r: np.ndarray) -> np.ndarray:
    """:func:`effective_mass_ratio` of every candidate of ``eig``."""
    mr = eig.M @ r
    return eig.dual(mr)[0] ** 2 / float(r @ mr)


def _mass_normalise(phi: np.ndarray, M: sp.sparray) -> np.ndarray:
    scale = np.sqrt(np.einsum("ij,ij->j", phi, M @ phi))
    return phi / scale


def effective_mass_ratio(phi: np.ndarray, M: sp.sparray, r: np.ndarray) -> np.ndarray:
    """Effective-mass ratio ``Γ_i² / (rᵀ M r)``, ``Γ_i = φ_iᵀ M r`` (mass-normalised φ)."""
    mr = M @ r
    return (phi.T @ mr) ** 2 / float(r @ mr)


def select_modes(ratio: np.ndarray, target: float,
                 modes: int | None = None) -> tuple[np.ndarray, np.ndarray] | None:
    """Indices of the retained modes, largest ratio first, and the cumulative ratio.

    Modes are kept until the cumulative ratio reaches ``target`` or, if given, exactly
    ``modes``; ``None`` if the candidates cannot reach the target (or are fewer than ``modes``).
    """
    order = np.argsort(-ratio, kind="stable")
    cumulative = np.cumsum(ratio[order])
    if modes is not None:
        if modes > ratio.size:
            return None
        n = modes
    else:
        if cumulative.size == 0 or cumulative[-1] < target * (1 - 1e-12):
            return None
        n = int(np.searchsorted(cumulative, target * (1 - 1e-12))) + 1
    return order[:n], cumulative[:n]


def rayleigh_coefficients(zeta: float, f1: float, f2: float) -> tuple[float, float]:
    """``(a0, a1)`` of ``C = a0 M + a1 K`` with ratio ζ at ``f1`` and ``f2`` (Hz)."""
    w1, w2 = 2 * np.pi * f1, 2 * np.pi * f2
    return 2 * zeta * w1 * w2 / (w1 + w2), 2 * zeta / (w1 + w2)


# --------------------------------------------------------------------------------------------
# platform flexibility (design §13.1)


@dataclass
class _Pool:
    """Candidate modes of one mirror subspace (or of the whole model) and the platform loads.

    Per platform DOF, the moments ``m_k = Σ t_i² / ω_i^(2k+2)`` (``t_i = T φ_i``) over *all*
    modes of this subspace, exact from two solves: ``m0 = diag(F_cᵀ K_c⁻¹ F_c)`` (its part of
    the static flexibility ``diag(T K⁻¹ Tᵀ)``), ``m1 = diag(ψ_cᵀ M_c ψ_c)`` and ``m2 =
    diag(ψ_cᵀ M_c K_c⁻¹ M_c ψ_c)``, ``ψ_c = K_c⁻¹ F_c``. ``mr`` is ``M r_x`` (participation
    subspace only): a discarded mode it excites is in the static basis too (design §13.1).
    """

    character: tuple[float, ...]
    eig: _Eigen | _Krylov
    q: sp.csc_array | None
    loads: np.ndarray
    moments: np.ndarray             # (3, s): m0, m1, m2
    keep: np.ndarray
    mr: np.ndarray | None = None
    _t2: np.ndarray | None = None
    _excited: np.ndarray | None = None

    @classmethod
    def of(cls, character: tuple[float, ...], eig: _Eigen | _Krylov, q: sp.csc_array | None,
           F: np.ndarray, keep: np.ndarray | None = None,
           mr: np.ndarray | None = None) -> _Pool:
        loads = F if q is None else np.asarray(q.T @ F)
        solve = eig.factorised().solve
        psi = solve(loads)
        m_psi = eig.M @ psi
        moments = np.stack([np.einsum("ij,ij->j", loads, psi),
                            np.einsum("ij,ij->j", psi, m_psi),
                            np.einsum("ij,ij->j", m_psi, solve(m_psi))])
        keep = np.zeros(eig.lam.size, dtype=bool) if keep is None else keep
        return cls(character, eig, q, loads, moments, keep, mr)

    @property
    def g0(self) -> np.ndarray:
        return self.moments[0]

    def grow(self, k: int) -> None:
        """More candidates; the kept ones stay kept (matched by their eigenvalues)."""
        kept = self.eig.lam[self.keep]
        self.eig.grow(k)
        self._t2 = self._excited = None
        self.keep = np.zeros(self.eig.lam.size, dtype=bool)
        if kept.size:
            self.keep[np.abs(self.eig.lam[:, None] - kept[None, :]).argmin(axis=0)] = True

    def weights(self) -> tuple[np.ndarray, np.ndarray]:
        """``t_i²`` (``s × k``) of every candidate, and which candidates the static loads
        excite (platform flexibility or x-participation not negligible)."""
        if self._t2 is None:
            lam = np.maximum(self.eig.lam, np.finfo(float).tiny)
            self._t2 = self.eig.dual(self.loads) ** 2
            excited = np.any(self._t2 > 1e-12 * self.g0[:, None] * lam, axis=0)
            if self.mr is not None and self.mr.any():
                gamma2 = self.eig.dual(self.mr)[0] ** 2
                excited |= gamma2 > 1e-12 * float(self.mr @ self.eig.factorised().solve(
                    self.mr)) * lam
            self._excited = excited
        return self._t2, self._excited


def _ritz_bound(m: np.ndarray, a: np.ndarray | float, wb2: float,
                g0: np.ndarray) -> np.ndarray:
    """Bound on ``|G(ω) − G_r(ω)| / G(0)`` for ``ω² ≤ wb2`` of a Ritz basis holding the kept
    modes and the static vectors ``K⁻¹ Tᵀ`` (design §13.1).

    ``m`` (``3 × s`` or ``… × 3 × s``) are the discarded modes' moments ``m_k = Σ t_i² x_i^k
    / ω_i²``, ``x_i = 1/ω_i²``, ``a`` the lowest discarded eigenvalue the static loads excite.
    The static vector's Galerkin model of one platform DOF is exact in ``m0`` and ``m1``: it
    is ``m0 / (1 − ω² x̄)`` with ``x̄ = m1/m0``, and the exact residual ``Σ w_i / (1 − ω² x_i)``
    (``w_i = t_i²/ω_i²``) differs from it by ``ω⁴ Σ w_i (x_i − x̄)² / ((1 − ω² x_i)(1 − ω² x̄)²)
    ≤ ω⁴ (m2 − m1²/m0) / ((1 − ω²/a)(1 − ω² x̄)²)``. The whole basis, a larger subspace, does
    at least as well (Galerkin on ``K − ω² M``, positive definite on the discarded modes for
    ``ω² < a``). ``inf`` when ``a ≤ wb2``.
    """
    m0, m1, m2 = m[..., 0, :], m[..., 1, :], m[..., 2, :]
    a = np.asarray(a, dtype=float)[..., None]
    with np.errstate(divide="ignore", invalid="ignore"):
        live = m0 > 1e-12 * g0
        xbar = np.where(live, m1 / m0, 0.0)
        var = np.where(live, np.maximum(m2 - m1 * xbar, 0.0), 0.0)
        value = wb2**2 * var / ((1.0 - wb2 / a) * (1.0 - wb2 * xbar) ** 2) / g0
    return np.where(a > wb2, np.where(live, value, 0.0), np.inf)


class _PlatformBound:
    """The bound of :func:`_ritz_bound` for the pools' current choice, and what keeping one
    more discarded candidate would make of it (vectorised over the candidates)."""

    def __init__(self, pools: Sequence[_Pool], wb2: float):
        self.wb2 = wb2
        self.g0 = sum(p.g0 for p in pools)
        moments = sum(p.moments for p in pools)
        lam, terms, where = [], [], []
        tops = []
        for c, p in enumerate(pools):
            t2, excited = p.weights()
            lam_c = np.maximum(p.eig.lam, np.finfo(float).tiny)
            x = 1.0 / lam_c
            term = np.stack([t2 * x, t2 * x**2, t2 * x**3], axis=1)      # (s, 3, k)
            moments = moments - term[:, :, p.keep].sum(axis=2).T
            free = np.flatnonzero(~p.keep & excited)
            lam.append(lam_c[free])
            terms.append(term[:, :, free])
            where += [(c, int(i)) for i in free]
            tops.append(p.eig.top)
        self.moments = moments
        self.lam = np.concatenate(lam)
        self.terms = np.concatenate(terms, axis=2).transpose(2, 1, 0)       # (n, 3, s)
        self.where = where
        self.tops = np.asarray(tops)
        top = float(self.tops.min(initial=np.inf))
        order = np.argsort(self.lam)
        first = self.lam[order[0]] if order.size else np.inf
        second = self.lam[order[1]] if order.size > 1 else np.inf
        self.a = min(first, top)
        self.value = _ritz_bound(self.moments, self.a, wb2, self.g0)
        # a with candidate i kept as well
        a_without = np.full(self.lam.size, self.a)
        if order.size:
            a_without[order[0]] = min(second, top)
        self._a_without = a_without

    def if_kept(self) -> np.ndarray:
        """Worst platform DOF's bound if candidate ``i`` were kept too (``n``)."""
        if not self.lam.size:
            return np.zeros(0)
        m = self.moments[None, :, :] - self.terms
        return _ritz_bound(m, self._a_without, self.wb2, self.g0).max(axis=1)


def _select_for_platforms(pools: list[_Pool], band_hz: float, tolerance: float,
                          max_candidates: int, progress: Progress) -> np.ndarray:
    """Keep discarded candidates, greedily (the one that lowers the worst bound most), until
    the bound of :func:`_ritz_bound` is at most ``tolerance`` at every platform DOF; grow the
    pool with the lowest unknown modes when no candidate helps. Returns the bound reached."""
    wb2 = (2 * np.pi * band_hz) ** 2
    while True:
        bound = _PlatformBound(pools, wb2)
        worst = float(bound.value.max(initial=0.0))
        _tell(progress, f"platform flexibility bound {worst:.3g} (target {tolerance:g})", 0.6)
        if worst <= tolerance:
            return bound.value
        after = bound.if_kept()
        if after.size and float(after.min()) < worst:
            c, i = bound.where[int(np.argmin(after))]
            pools[c].keep[i] = True
            continue
        if bound.lam.size and float(bound.lam.min()) <= wb2:     # a mode inside the band
            c, i = bound.where[int(np.argmin(bound.lam))]
            pools[c].keep[i] = True
            continue
        growable = [c for c, p in enumerate(pools) if not p.eig.exhausted]
        if not growable:
            raise ReductionError(
                f"the platform criterion needs more than reduction.max_candidates = "
                f"{max_candidates} candidate modes to bound the platforms' dynamic "
                f"flexibility to {tolerance:g} up to {band_hz:g} Hz (reached {worst:.3g}); "
                f"raise reduction.max_candidates, raise reduction.flexibility_tolerance or "
                f"lower reduction.band_hz")
        c = min(growable, key=lambda k: bound.tops[k])
        pools[c].grow(pools[c].eig.lam.size + _BATCH)


def _platform_pools(eig: _Eigen | _Krylov, q: sp.csc_array | None,
                    symmetry: _Symmetry | None, K: sp.sparray, M: sp.sparray, F: np.ndarray,
                    keep: np.ndarray, max_candidates: int, mr: np.ndarray) -> list[_Pool]:
    """The participation subspace's pool (``mr``: its ``M r_x``), then one per other subspace
    the loads reach."""
    if symmetry is None:
        return [_Pool.of((), eig, q, F, keep, mr)]
    pools = [_Pool.of(symmetry.parity, eig, q, F, keep, mr)]
    scale = np.linalg.norm(F)
    for character in symmetry.characters()[1:]:
        qc = symmetry.basis(character)
        if np.linalg.norm(qc.T @ F) <= 1e-12 * scale:
            continue
        other = _solver(qc.T @ K @ qc, qc.T @ M @ qc, qc.T @ F, max_candidates,
                        isinstance(eig, _Krylov))
        other.grow(_BATCH)
        pools.append(_Pool.of(character, other, qc, F))
    return pools


def _static_shares(F: np.ndarray, static: np.ndarray, shapes: np.ndarray,
                   omega: np.ndarray) -> np.ndarray:
    """``diag(T Φ Ω⁻² Φᵀ Tᵀ) / diag(T K⁻¹ Tᵀ)``: the static flexibility the basis carries."""
    t = F.T @ shapes
    with np.errstate(divide="ignore"):
        modal = np.sum(t**2 / np.where(omega > 0, omega, np.inf) ** 2, axis=1)
    return modal / np.einsum("ij,ij->j", F, static)


# --------------------------------------------------------------------------------------------
# static correction


class _StaticSolver:
    """``K⁻¹ F`` assembled from the mirror subspaces (one LU each, made when first needed)."""

    def __init__(self, K: sp.sparray, symmetry: _Symmetry | None,
                 known: Sequence[tuple[tuple[float, ...], sp.csc_array | None, _Factor | None]]
                 = ()):
        self.K = sp.csc_array(K)
        self.symmetry = symmetry
        self._factors: dict[tuple[float, ...], tuple[sp.csc_array | None, Any]] = {}
        for key, basis, factor in known:       # LUs of K (or K_c) itself made already: reuse
            if factor is not None and factor.sigma == 0.0:
                self._factors[key] = (basis, factor)

    def _factor(self, character: tuple[float, ...],
                q: sp.csc_array | None) -> tuple[sp.csc_array | None, Any]:
        if character not in self._factors:
            ks = self.K if q is None else sp.csc_array(q.T @ self.K @ q)
            self._factors[character] = (q, _Factor(ks, ks))
        return self._factors[character]

    def solve(self, F: np.ndarray) -> np.ndarray:
        if self.symmetry is None:
            _, lu = self._factor((), None)
            return lu.solve(F)
        out = np.zeros_like(F)
        scale = np.linalg.norm(F)
        for character in self.symmetry.characters():
            stored = self._factors.get(character)
            q = stored[0] if stored is not None else self.symmetry.basis(character)
            part = q.T @ F
            if np.linalg.norm(part) <= 1e-12 * scale:
                continue
            q, lu = self._factor(character, q)
            out += q @ lu.solve(part)
        return out


def _static_augment(K: sp.sparray, M: sp.sparray, phi: np.ndarray,
                    static: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ritz step on ``[φ, ψ]``, ψ = static vectors M-orthogonalised against φ."""
    norm0 = np.sqrt(np.einsum("ij,ij->j", static, M @ static))
    for _ in range(2):      # classical Gram–Schmidt, twice
        static = static - phi @ (phi.T @ (M @ static))
    norm = np.sqrt(np.einsum("ij,ij->j", static, M @ static))
    new = norm > np.sqrt(_ORTHO_RTOL) * norm0          # not already in the span of φ
    if not np.any(new):
        lam = np.einsum("ij,ij->j", phi, K @ phi)
        return np.sqrt(np.maximum(lam, 0.0)), phi, np.zeros(phi.shape[1], dtype=bool)
    static = static[:, new] / norm[new]                 # unit M-norm: loads of any units
    w, v = la.eigh(static.T @ (M @ static))
    keep = w > _ORTHO_RTOL * max(float(w.max(initial=0.0)), np.finfo(float).tiny)
    psi = static @ (v[:, keep] / np.sqrt(w[keep]))
    basis = np.hstack([phi, psi])
    k_red = basis.T @ (K @ basis)
    m_red = basis.T @ (M @ basis)
    lam, x = la.eigh(0.5 * (k_red + k_red.T), 0.5 * (m_red + m_red.T))
    shapes = _mass_normalise(basis @ x, M)
    # a Ritz vector is "static" when it lies mostly in the span of ψ
    is_static = np.sum(x[phi.shape[1]:, :] ** 2, axis=0) > 0.5 * np.sum(x**2, axis=0)
    return np.sqrt(np.maximum(lam, 0.0)), shapes, is_static


# --------------------------------------------------------------------------------------------
# the reduction


@dataclass(frozen=True)
class PlatformBand:
    """The platform criterion's target (design §13.1): the platforms' dynamic flexibility
    within ``tolerance`` of their static flexibility up to ``band_hz``."""

    band_hz: float = 10.0
    tolerance: float = 0.05


@dataclass(frozen=True)
class SoilRayleigh:
    """Rayleigh damping of the soil (design §2.1): ``ratio`` at ``frequencies`` (Hz; one or
    two values), or, with none, at the lowest and highest retained eigenmode."""

    ratio: float = 0.05
    frequencies: Sequence[float] = ()


def modal_reduction(K: sp.sparray, M: sp.sparray, r_x: np.ndarray,
                    C_boundary: sp.sparray | None = None, *, target: float = 0.95,
                    modes: int | None = None, max_candidates: int = 400,
                    damping: SoilRayleigh = SoilRayleigh(), static_loads: np.ndarray | None = None,
                    layout: DofLayout | None = None,
                    criterion: Criterion = "participation",
                    platform_loads: np.ndarray | None = None,
                    platform_band: PlatformBand = PlatformBand(), solver: Solver = "krylov",
                    progress: Progress = None) -> ModalBasis:
    """Reduce ``(K, M, C_boundary)`` to the retained modes (paper Eq. 1–3, design §2.1, §13).

    ``r_x`` is the influence vector of a unit ``x`` translation. Candidates are the lowest
    modes (in ``r_x``'s mirror subspace when ``layout`` reveals a symmetry), grown up to
    ``max_candidates`` until the target is met; a :class:`ReductionError` says what was
    reached otherwise. ``static_loads`` (``n × s``), if given, switches on the static
    correction with these load patterns plus ``M r_x``. Rayleigh ``damping``: its ratio at its
    frequencies (Hz; one or two values) or else at the lowest and highest retained eigenmode.

    ``criterion = "platform"`` (design §13.1) needs ``platform_loads`` (``T_jᵀ``, ``n × s``):
    beyond the participation modes it keeps the modes (of any mirror subspace) that bring the
    bound on the platforms' dynamic flexibility error up to ``platform_band.band_hz`` within
    ``platform_band.tolerance`` of their static flexibility, and it always applies the static
    correction with ``platform_loads``. With ``platform_loads`` the summary (``info``) gives
    the static flexibility carried by the eigenmodes and by the whole basis.
    """
    t_start = time.perf_counter()
    damping_ratio, damping_frequencies = damping.ratio, damping.frequencies
    band_hz, flexibility_tolerance = platform_band.band_hz, platform_band.tolerance
    K, M = sp.csc_array(K), sp.csc_array(M)
    r_x = np.asarray(r_x, dtype=float)
    if criterion == "platform":
        if platform_loads is None:
            raise ValueError("criterion 'platform' needs the platform loads")
        static_loads = platform_loads
    F = None if platform_loads is None else np.asarray(platform_loads, float).reshape(
        K.shape[0], -1)
    symmetry = find_symmetry(layout, K, M, r_x) if layout is not None else None
    q = symmetry.basis(symmetry.parity) if symmetry is not None else None
    k_sub, m_sub = (K, M) if q is None else (q.T @ K @ q, q.T @ M @ q)
    r_sub = r_x if q is None else q.T @ r_x
    start = _inertia_bands(m_sub @ r_sub)
    if F is not None and criterion == "platform":
        start = np.column_stack([start, F if q is None else q.T @ F])
    eig = _solver(k_sub, m_sub, start, max_candidates, solver == "krylov" and modes is None)
    krylov = isinstance(eig, _Krylov)

    # the candidates are the `pool` lowest modes of the subspace (paper §3.3.2 ranking among
    # them); the pool grows by batches until the target is met, whichever solver finds them
    if modes is not None:
        pool = min(max(modes, min(2 * modes, max_candidates)), eig.n)
    else:
        pool = min(_BATCH, max_candidates, eig.n)
    _tell(progress, f"factorising the soil stiffness ({eig.n} DOFs)", 0.3)
    while True:
        known = eig.known
        if known < pool and not eig.exhausted:
            eig.grow(eig.lam.size + max(_KRYLOV_STEP, eig.size // 10) if krylov else pool)
            _tell(progress, f"{_describe(eig)}; candidates wanted: {pool}", 0.5)
            continue
        if getattr(eig, "indefinite", False) or (
                eig.lam.size and eig.lam.min() < -1e-8 * np.abs(eig.lam).max()):
            raise ReductionError("the soil stiffness is not positive definite (a negative "
                                 "eigenvalue of K φ = λ M φ): check the boundary and the "
                                 "matrices")
        ratio = _ratio(eig, r_sub)[: min(pool, known)]
        chosen = select_modes(ratio, target, modes)
        if chosen is not None:
            _tell(progress, f"{_describe(eig)}: x-participation {float(chosen[1][-1]):.1%}",
                  0.5)
            break
        if ratio.size >= min(max_candidates, eig.n) or (eig.exhausted and known <= pool):
            _short(ratio, eig, target, modes, max_candidates, symmetry)
        pool = min(pool + _BATCH, max_candidates, eig.n)

    keep = np.zeros(eig.lam.size, dtype=bool)
    keep[chosen[0]] = True
    parity = symmetry.parity if symmetry is not None else ()
    pools = [_Pool(parity, eig, q, np.zeros((eig.n, 0)), np.zeros((3, 0)), keep)]
    bound = None
    if criterion == "platform" and modes is None:
        pools = _platform_pools(eig, q, symmetry, K, M, F, keep, max_candidates,
                                m_sub @ r_sub)
        bound = _select_for_platforms(pools, band_hz, flexibility_tolerance, max_candidates,
                                      progress)
    ratio = _ratio(eig, r_sub)                              # candidates may have grown
    t_eigen = time.perf_counter()

    lam = np.concatenate([p.eig.lam[p.keep] for p in pools])
    phi = np.hstack([p.eig.shapes(p.keep) if p.q is None else p.q @ p.eig.shapes(p.keep)
                     for p in pools])
    order = np.argsort(lam, kind="stable")
    lam, phi = lam[order], phi[:, order]
    omega = np.sqrt(np.maximum(lam, 0.0))
    freqs = (np.asarray(damping_frequencies, dtype=float) if len(damping_frequencies)
             else omega[[0, -1]] / (2 * np.pi))
    a0, a1 = rayleigh_coefficients(damping_ratio, float(freqs[0]), float(freqs[-1]))

    is_static = np.zeros(omega.size, dtype=bool)
    summary: dict[str, Any] = {}
    solver = _StaticSolver(K, symmetry, [(p.character, p.q, p.eig.factor) for p in pools])
    if F is not None:
        static = solver.solve(F)
        summary["static_flexibility_modes"] = _static_shares(F, static, phi, omega).tolist()
    if static_loads is not None:
        loads = np.column_stack([np.asarray(static_loads, dtype=float).reshape(K.shape[0], -1),
                                 M @ r_x])
        omega, phi, is_static = _static_augment(K, M, phi, solver.solve(loads))
    if F is not None:
        summary["static_flexibility"] = _static_shares(F, static, phi, omega).tolist()
    if bound is not None:
        summary["flexibility_bound"] = bound.tolist()
    t_static = time.perf_counter()

    c_full = a0 * M + a1 * K
    if C_boundary is not None:
        c_full = c_full + sp.csc_array(C_boundary)
    damping = phi.T @ (c_full @ phi)
    cand = Candidates(eig.lam.clip(min=0.0) ** 0.5 / (2 * np.pi), np.asarray(ratio))
    info: dict[str, Any] = {
        "criterion": criterion,
        "solver_dofs": eig.n,
        "symmetry": symmetry.describe() if symmetry is not None else [],
        "factorisation": factorisation(),
        "factorisation_s": sum(p.eig.factor_seconds for p in pools),
        "eigen_s": t_eigen - t_start,
        "static_s": t_static - t_eigen,
        "n_candidates": int(sum(p.eig.lam.size for p in pools)),
        "lowest_eigenvalue": float(min(p.eig.lam.min(initial=np.inf) for p in pools)),
        "eigenmodes": int(lam.size),
        **({"band_hz": band_hz, "flexibility_tolerance": flexibility_tolerance}
           if criterion == "platform" else {}),
        **summary,
    }
    return ModalBasis(
        omega=omega,
        shapes=phi,
        damping=0.5 * (damping + damping.T),
        rayleigh=(float(a0), float(a1)),
        participation=effective_mass_ratio(phi, M, r_x),
        total_mass=float(r_x @ (M @ r_x)),
        candidates=cand,
        is_static=is_static,
        info=info,
    )


def _tell(progress: Progress, message: str, fraction: float) -> None:
    check_stop()  # a safe point for a stop signal (design §9.3)
    if progress is not None:
        progress(message, fraction)


def _short(ratio: np.ndarray, eig: _Eigen, target: float, modes: int | None,
           max_candidates: int, symmetry: _Symmetry | None) -> NoReturn:
    where = f" (in the mirror subspace {', '.join(symmetry.describe())})" if symmetry else ""
    fmax = np.sqrt(max(float(eig.lam.max(initial=0.0)), 0.0)) / (2 * np.pi)
    if modes is not None:
        raise ReductionError(
            f"reduction.modes = {modes} asks for more modes than the {eig.lam.size} candidates "
            f"that exist{where}; lower reduction.modes")
    raise ReductionError(
        f"the {eig.lam.size} candidate modes computed{where}, up to {fmax:.3g} Hz, reach "
        f"{float(np.sum(ratio)):.2%} x-mass participation, short of the target "
        f"{target:.2%}; raise reduction.max_candidates (now {max_candidates}), lower "
        f"reduction.target_participation, or fix the count with reduction.modes")


# --------------------------------------------------------------------------------------------
# the soil substructure


@dataclass
class ReducedSoil:
    """The reduced soil D as :mod:`rtdst.branch.model` uses it (modes in frequency order).

    ``readout[name] = T_j φ`` (``2 × m``, design §2.2); ``node_mass_modes`` holds the rows of
    ``M P φ`` at each node's ``x`` DOF, so that ``F*_D = −node_mass_modesᵀ · w`` for nodal
    load weights ``w`` (paper Eq. 13); ``participation`` is ``Γ_i² / r_xᵀ M r_x`` per mode,
    ``total_mass = r_xᵀ M r_x`` over the free DOFs.
    """

    omega: np.ndarray
    shapes: np.ndarray
    damping: np.ndarray
    rayleigh: tuple[float, float]
    readout: dict[str, np.ndarray]
    node_x: np.ndarray
    node_mass_modes: np.ndarray
    participation: np.ndarray
    total_mass: float
    candidates: Candidates
    static_correction: bool
    n_dofs: int
    is_static: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)
    #: the modes drawn on a mesh section, made with the reduction (design §10.8)
    section: ModeSection | None = None

    @property
    def n_modes(self) -> int:
        return int(self.omega.size)

    @property
    def frequencies_hz(self) -> np.ndarray:
        return self.omega / (2 * np.pi)

    @property
    def ranking(self) -> np.ndarray:
        """Mode indices by decreasing participation (the paper's ranking, §3.3.2)."""
        return SoilModes.of(self).ranking

    @property
    def cumulative(self) -> np.ndarray:
        """Cumulative participation in ranking order; the last value is the retained total."""
        return SoilModes.of(self).cumulative

    def mode_table(self) -> list[dict[str, Any]]:
        """Rows (rank, index, frequency, ratio, cumulative, static) in ranking order."""
        return SoilModes.of(self).mode_table()


def soil_layout(soil: Any) -> DofLayout | None:
    """The DOF layout of a :class:`~rtdst.substructures.soil.SoilFE` (``None`` if unknown)."""
    layout = DofLayout.from_expansion(soil.node_coords, soil.P)
    if layout is None:
        return None
    r = np.asarray(soil.x_influence, dtype=float)
    if r.shape != layout.component.shape or not np.allclose(r, layout.component == 0):
        return None
    return layout


def reduce_soil(cfg: SystemConfig, soil: Any, readouts: dict[str, np.ndarray],
                progress: Progress = None) -> ReducedSoil:
    """Reduce the FE soil ``soil`` as ``cfg.reduction`` says (paper Eq. 1–3).

    ``readouts[name]`` is ``T_j`` (``2 × n_dofs``) of each platform: the loads ``T_jᵀ e`` of
    the platform criterion and of the static correction (design §13.1). Without platforms
    the criterion is the participation.
    """
    red = cfg.reduction
    loads = np.hstack([_dense(t).T for t in readouts.values()]) if readouts else None
    criterion = red.criterion if loads is not None else "participation"
    try:
        basis = modal_reduction(
            soil.K, soil.M, np.asarray(soil.x_influence, dtype=float), _boundary(soil),
            target=red.target_participation, modes=red.modes,
            max_candidates=red.max_candidates,
            damping=SoilRayleigh(cfg.soil.damping.ratio, tuple(cfg.soil.damping.frequencies)),
            static_loads=loads if red.corrected else None, layout=soil_layout(soil),
            criterion=criterion, platform_loads=loads,
            platform_band=PlatformBand(red.band_hz, red.flexibility_tolerance), solver=red.solver,
            progress=progress,
        )
    except RuntimeError as error:       # PARDISO's or CHOLMOD's Cholesky: K not definite
        if not str(error).startswith(("PARDISO", "CHOLMOD")):
            raise
        raise ReductionError(f"the soil stiffness is singular or not positive definite: its "
                             f"Cholesky factorisation failed ({error}); check the boundary "
                             "and the matrices") from None
    lowest = basis.info["lowest_eigenvalue"]
    if not lowest > 1e-12 * float(np.max(basis.omega, initial=0.0)) ** 2:
        raise ReductionError(f"the soil stiffness is singular or not positive definite (lowest "
                             f"eigenvalue {lowest:.3g} (rad/s)²): check the boundary and the "
                             "matrices")
    basis.info["platform_dofs"] = [f"{name} {dof}" for name in readouts for dof in ("u", "φ")]
    phi = basis.shapes
    return ReducedSoil(
        omega=basis.omega,
        shapes=phi,
        damping=basis.damping,
        rayleigh=basis.rayleigh,
        readout={name: np.asarray(t @ phi) for name, t in readouts.items()},
        node_x=np.asarray(soil.node_coords, dtype=float)[:, 0].copy(),
        node_mass_modes=np.asarray(soil.mass_x_rows(phi)),
        participation=basis.participation,
        total_mass=basis.total_mass,
        candidates=basis.candidates,
        static_correction=loads is not None and red.corrected,
        n_dofs=int(soil.n_dofs),
        is_static=basis.is_static,
        info=basis.info,
    )


def _dense(a: np.ndarray | sp.sparray) -> np.ndarray:
    return a.toarray() if sp.issparse(a) else np.asarray(a, dtype=float)


def _boundary(soil: Any) -> sp.sparray | None:
    c = getattr(soil, "C_boundary", None)
    if c is None or (sp.issparse(c) and c.nnz == 0):
        return None
    return sp.csc_array(c)
