"""Modal reduction of the soil (paper Eq. 1–3, design §2.1) and its cache.

References are independent of the code under test: the closed-form modes of a uniform
fixed–free shear chain and the continuum shear-beam effective masses ``8/((2k−1)²π²)``,
direct sparse solves of the full static problem, dense ``scipy.linalg.eigh`` of the full
(unsymmetrised) model, and the definition of Rayleigh damping.
"""

from __future__ import annotations

import sys
import types
import warnings
from dataclasses import dataclass

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.linalg import eigh
from skfem import (
    Basis,
    BilinearForm,
    ElementHex1,
    ElementQuad1,
    ElementVector,
    MeshHex,
    MeshQuad,
    asm,
)
from skfem.helpers import dot
from skfem.models.elasticity import lame_parameters, linear_elasticity

from rtdst.branch import cache, reduce
from rtdst.branch.reduce import (
    FACTORISATIONS,
    DofLayout,
    PlatformBand,
    ReductionError,
    SoilRayleigh,
    _Factor,
    modal_reduction,
    rayleigh_coefficients,
    reduce_soil,
    select_modes,
)
from rtdst.config import paper_config

# --------------------------------------------------------------------------------------------
# test models


@BilinearForm
def vector_mass(u, v, w):
    return dot(u, v)


def shear_chain(n: int, k: float = 1.0e6, m: float = 1.0e3) -> tuple[sp.csc_array, ...]:
    """Fixed–free chain of ``n`` equal masses and springs: ``(K, M)``."""
    main = np.full(n, 2 * k)
    main[-1] = k
    K = sp.diags_array([main, np.full(n - 1, -k), np.full(n - 1, -k)], offsets=[0, -1, 1])
    return sp.csc_array(K), sp.csc_array(sp.diags_array(np.full(n, m)))


def chain_exact(n: int, k: float = 1.0e6, m: float = 1.0e3):
    """Closed form: ``ω_j = 2√(k/m) sin θ_j``, ``u_j(i) = sin(2 i θ_j)``.

    ``θ_j = (2j−1)π/(2(2n+1))``; returns ``ω`` and the effective-mass ratios.
    """
    j = np.arange(1, n + 1)
    theta = (2 * j - 1) * np.pi / (2 * (2 * n + 1))
    omega = 2 * np.sqrt(k / m) * np.sin(theta)
    shapes = np.sin(2 * np.outer(np.arange(1, n + 1), theta))
    gamma = m * shapes.sum(axis=0) / np.sqrt(m * (shapes**2).sum(axis=0))
    return omega, gamma**2 / (m * n)


@dataclass
class Block:
    """A small plane-strain (2-D) or hex8 (3-D) soil block, bottom fixed, ``r_x`` etc."""

    K: sp.csc_array
    M: sp.csc_array
    r: np.ndarray
    coords: np.ndarray
    free: np.ndarray
    layout: DofLayout
    P: sp.csc_array
    M_full: sp.csc_array
    C_side: sp.csc_array

    def readout(self, xc: float, half: float) -> np.ndarray:
        """``T`` (2 × n) of a rigid platform on the top nodes ``|x − xc| ≤ half`` (design §2.2)."""
        dim = self.coords.shape[1]
        top = self.coords[:, -1] == self.coords[:, -1].max()
        nodes = np.flatnonzero(top & (np.abs(self.coords[:, 0] - xc) <= half + 1e-9))
        dx = self.coords[nodes, 0] - xc
        t = np.zeros((2, self.coords.size))
        t[0, nodes * dim] = 1.0 / nodes.size
        t[1, nodes * dim + dim - 1] = -dx / np.sum(dx**2)
        return np.asarray(self.P.T @ t.T).T


def block(lengths: tuple[float, ...], h: float = 1.0, E: float = 2.0e8, nu: float = 0.3,
          rho: float = 1900.0, soft_corner: bool = False) -> Block:
    """Uniform block, lumped (row-sum) mass, bottom fixed, side dashpots available."""
    axes = [np.linspace(0.0, a, round(a / h) + 1) for a in lengths]
    dim = len(lengths)
    mesh = MeshQuad.init_tensor(*axes) if dim == 2 else MeshHex.init_tensor(*axes)
    basis = Basis(mesh, ElementVector(ElementQuad1() if dim == 2 else ElementHex1()))
    lam, mu = lame_parameters(E, nu)
    K = asm(linear_elasticity(lam, mu), basis)
    if soft_corner:     # break the mirror symmetry: one corner element softer
        corner = np.argmin(mesh.p[:, mesh.t].mean(axis=1).sum(axis=0))
        sub = Basis(mesh, basis.elem, elements=np.array([corner]))
        K = K - 0.5 * asm(linear_elasticity(lam, mu), sub)
    M_full = sp.diags_array(rho * np.asarray(asm(vector_mass, basis).sum(axis=1)).ravel())
    coords = mesh.p.T
    fixed_nodes = np.flatnonzero(coords[:, -1] == 0.0)
    fixed = (fixed_nodes[:, None] * dim + np.arange(dim)).ravel()
    free = np.setdiff1d(np.arange(coords.size), fixed)
    P = sp.csc_array((np.ones(free.size), (free, np.arange(free.size))),
                     shape=(coords.size, free.size))
    side = (coords[:, 0] == 0.0) | (coords[:, 0] == lengths[0])
    c_side = np.zeros(coords.size)
    c_side[(np.flatnonzero(side)[:, None] * dim + np.arange(dim)).ravel()] = 3.0e5
    r_full = np.zeros(coords.size)
    r_full[::dim] = 1.0
    return Block(
        K=sp.csc_array(P.T @ K @ P), M=sp.csc_array(P.T @ M_full @ P), r=P.T @ r_full,
        coords=coords, free=free, layout=DofLayout.from_nodes(coords, free // dim, free % dim),
        P=P, M_full=sp.csc_array(M_full), C_side=sp.csc_array(P.T @ sp.diags_array(c_side) @ P),
    )


# --------------------------------------------------------------------------------------------
# modes and participation


def test_chain_modes_and_participation_against_closed_form() -> None:
    n = 300
    K, M = shear_chain(n)
    omega_ex, ratio_ex = chain_exact(n)
    red = modal_reduction(K, M, np.ones(n), modes=n, max_candidates=n)
    np.testing.assert_allclose(red.omega, omega_ex, rtol=1e-9)
    np.testing.assert_allclose(red.participation, ratio_ex, atol=1e-10)
    np.testing.assert_allclose(red.shapes.T @ (M @ red.shapes), np.eye(n), atol=1e-9)
    assert red.participation.sum() == pytest.approx(1.0, abs=1e-10)
    # continuum shear beam: 8/((2k-1)^2 pi^2); the lumped chain of 300 is within 0.3 %
    k = np.arange(1, 6)
    np.testing.assert_allclose(red.participation[:5], 8 / ((2 * k - 1) ** 2 * np.pi**2),
                               rtol=3e-3)


def test_sparse_path_grows_candidates_by_deflated_batches() -> None:
    n = 2000
    K, M = shear_chain(n)
    omega_ex, ratio_ex = chain_exact(n)
    # 99.6 % needs ~51 modes of the chain: more than the first batch of 40 candidates
    red = modal_reduction(K, M, np.ones(n), target=0.996, max_candidates=200,
                          solver="lanczos")
    found = red.candidates.frequencies_hz * 2 * np.pi
    assert found.size == 80
    np.testing.assert_allclose(found, omega_ex[:80], rtol=1e-9)
    np.testing.assert_allclose(red.candidates.ratio, ratio_ex[:80], atol=1e-10)
    need = np.searchsorted(np.cumsum(np.sort(ratio_ex[:80])[::-1]), 0.996 * (1 - 1e-12)) + 1
    assert red.omega.size == need
    assert red.participation.sum() >= 0.996
    np.testing.assert_allclose(red.shapes.T @ (M @ red.shapes), np.eye(need), atol=1e-8)


def test_krylov_from_the_load_finds_the_participating_chain_modes() -> None:
    """Block Krylov from ``M r``: the kept modes are the closed form's largest ratios."""
    n = 2000
    K, M = shear_chain(n)
    omega_ex, ratio_ex = chain_exact(n)
    red = modal_reduction(K, M, np.ones(n), target=0.996, max_candidates=200)
    best = np.sort(np.argsort(-ratio_ex)[: red.omega.size])
    need = np.searchsorted(np.cumsum(np.sort(ratio_ex)[::-1]), 0.996 * (1 - 1e-12)) + 1
    assert red.omega.size == need
    np.testing.assert_allclose(red.omega, omega_ex[best], rtol=1e-9)
    np.testing.assert_allclose(red.participation, ratio_ex[best], atol=1e-9)


@pytest.fixture(params=FACTORISATIONS)
def only_factorisation(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """Each sparse factorisation of design §13.2 alone (skipped where it is not installed)."""
    monkeypatch.setattr(reduce, "FACTORISATIONS", (request.param,))
    if reduce.factorisation() != request.param:
        pytest.skip(f"{request.param} is not installed")
    return request.param


def test_sparse_factor_solves_a_block_of_loads_to_round_off(only_factorisation: str) -> None:
    # the factorisation used by both solvers (PARDISO without iterative refinement, CHOLMOD
    # or SuperLU, design §13.2): its backward error on a 3-D elastic block with 32 loads must
    # stay at round-off, ‖K x − b‖ ≤ 1e-12 ‖b‖ (a Cholesky solve is backward stable: ~n ε)
    b = block((6.0, 4.0, 3.0), soft_corner=True)
    loads = np.random.default_rng(3).standard_normal((b.K.shape[0], 32))
    x = _Factor(b.K, b.M).solve(loads)
    assert x.shape == loads.shape
    residual = np.linalg.norm(b.K @ x - loads, axis=0) / np.linalg.norm(loads, axis=0)
    assert residual.max() <= 1e-12
    one = _Factor(b.K, b.M).solve(loads[:, 0])
    assert one.shape == (b.K.shape[0],)
    np.testing.assert_allclose(one, x[:, 0], rtol=1e-10, atol=1e-14 * np.abs(x).max())


def test_singular_stiffness_rigid_body_mode(only_factorisation: str) -> None:
    # every factorisation must report the singular K (the floating chain) so that it is
    # shifted below the spectrum: the rigid translation is found, with all the participation
    K, M = shear_chain(1000)
    K = sp.csc_array(K - sp.coo_array(([1.0e6], ([0], [0])), shape=K.shape))   # base spring off
    assert _Factor(K, M).sigma < 0
    red = modal_reduction(K, M, np.ones(1000), target=0.95)
    assert red.omega.size == 1 and red.omega[0] < 1e-3          # the rigid translation
    assert red.participation[0] == pytest.approx(1.0, abs=1e-9)


def test_unreachable_target_raises_clear_error() -> None:
    K, M = shear_chain(1000)
    with pytest.raises(ReductionError, match=r"reach 9\d\.\d\d% .*max_candidates \(now 30\)"):
        modal_reduction(K, M, np.ones(1000), target=0.999, max_candidates=30)


def test_select_modes_target_and_count() -> None:
    ratio = np.array([0.1, 0.6, 0.05, 0.2])
    keep, cum = select_modes(ratio, 0.9)
    assert list(keep) == [1, 3, 0] and cum[-1] == pytest.approx(0.9)
    keep, _ = select_modes(ratio, 0.9, modes=2)
    assert list(keep) == [1, 3]
    assert select_modes(ratio, 0.99) is None


def test_static_response_all_modes_exact_truncation_monotone() -> None:
    b = block((12.0, 6.0))
    n = b.K.shape[0]
    f = b.readout(6.0, 1.0)[0]                       # horizontal platform force
    u = spla.spsolve(b.K, f)
    red = modal_reduction(b.K, b.M, b.r, modes=n, max_candidates=n)
    phi, w2 = red.shapes, red.omega**2
    np.testing.assert_allclose(phi @ (phi.T @ f / w2), u, rtol=1e-8, atol=1e-12 * abs(u).max())
    # energy-norm error of the truncated modal solution, modes added in ranking order
    coef = (phi.T @ f) ** 2 / w2
    errors = []
    for m in range(1, n + 1, 10):
        kept = np.argsort(-red.participation, kind="stable")[:m]
        e = u - phi[:, kept] @ (phi[:, kept].T @ f / w2[kept])
        errors.append(e @ (b.K @ e))
        assert errors[-1] == pytest.approx(coef.sum() - coef[kept].sum(), rel=1e-6, abs=1e-18)
    assert np.all(np.diff(errors) <= 1e-12 * errors[0])
    assert errors[-1] < 1e-3 * errors[0]


# --------------------------------------------------------------------------------------------
# damping


def test_damping_full_with_dashpots_diagonal_without() -> None:
    b = block((12.0, 6.0))
    zeta = 0.05
    plain = modal_reduction(b.K, b.M, b.r, target=0.9, damping=SoilRayleigh(zeta))
    a0, a1 = plain.rayleigh
    np.testing.assert_allclose(plain.damping, np.diag(a0 + a1 * plain.omega**2),
                               atol=1e-9 * plain.damping.max())
    # Rayleigh ratio ζ(ω) = a0/(2ω) + a1 ω/2 equals ζ at the lowest and highest retained mode
    ratio = np.diag(plain.damping) / (2 * plain.omega)
    assert ratio[0] == pytest.approx(zeta, rel=1e-10)
    assert ratio[-1] == pytest.approx(zeta, rel=1e-10)
    assert np.all(ratio <= zeta * (1 + 1e-10))
    dashed = modal_reduction(b.K, b.M, b.r, b.C_side, target=0.9, damping=SoilRayleigh(zeta))
    off = dashed.damping - np.diag(np.diag(dashed.damping))
    assert np.abs(off).max() > 1e-3 * np.abs(np.diag(dashed.damping)).max()
    reference = dashed.shapes.T @ ((a0 * b.M + a1 * b.K + b.C_side) @ dashed.shapes)
    np.testing.assert_allclose(dashed.damping, reference, atol=1e-9 * abs(reference).max())
    np.testing.assert_allclose(dashed.damping, dashed.damping.T)


def test_rayleigh_at_given_frequencies() -> None:
    a0, a1 = rayleigh_coefficients(0.05, 2.0, 10.0)
    for f in (2.0, 10.0):
        w = 2 * np.pi * f
        assert a0 / (2 * w) + a1 * w / 2 == pytest.approx(0.05, rel=1e-12)
    b = block((12.0, 6.0))
    red = modal_reduction(b.K, b.M, b.r, target=0.9, damping=SoilRayleigh(frequencies=(2.0, 10.0)))
    assert red.rayleigh == pytest.approx((a0, a1), rel=1e-12)


# --------------------------------------------------------------------------------------------
# static correction


def test_static_correction_cuts_platform_error() -> None:
    b = block((30.0, 15.0))                           # 930 DOFs: sparse path, x mirror
    t = np.vstack([b.readout(12.0, 1.0), b.readout(18.0, 1.0)])
    loads = t.T                                        # unit force / moment on each platform
    exact = t @ spla.spsolve(sp.csc_array(b.K), loads)
    plain = modal_reduction(b.K, b.M, b.r, target=0.9, layout=b.layout)
    fixed = modal_reduction(b.K, b.M, b.r, target=0.9, static_loads=loads, layout=b.layout)
    assert plain.info["symmetry"] == ["x = 15 (odd)"]

    def platform_response(red) -> np.ndarray:
        tp = t @ red.shapes
        return tp @ (tp.T / red.omega[:, None] ** 2)

    err_plain = np.abs(platform_response(plain) - exact).max() / np.abs(exact).max()
    err_fixed = np.abs(platform_response(fixed) - exact).max() / np.abs(exact).max()
    assert err_plain > 0.05
    assert err_fixed < 1e-6 * err_plain
    n = fixed.omega.size
    assert fixed.is_static.sum() == n - plain.omega.size == loads.shape[1] + 1
    np.testing.assert_allclose(fixed.shapes.T @ (b.M @ fixed.shapes), np.eye(n), atol=1e-8)
    k_star = fixed.shapes.T @ (b.K @ fixed.shapes)
    np.testing.assert_allclose(k_star, np.diag(fixed.omega**2), atol=1e-8 * k_star.max())
    assert fixed.participation.sum() > plain.participation.sum()


# --------------------------------------------------------------------------------------------
# mirror symmetry


def test_symmetric_subspace_gives_exactly_the_participating_modes() -> None:
    b = block((6.0, 4.0, 3.0))
    n = b.K.shape[0]
    lam, phi = eigh(b.K.toarray(), b.M.toarray())
    ratio = (phi.T @ (b.M @ b.r)) ** 2 / (b.r @ (b.M @ b.r))
    freq = np.sqrt(lam) / (2 * np.pi)
    every = modal_reduction(b.K, b.M, b.r, target=1.0, max_candidates=n, layout=b.layout)
    assert every.info["symmetry"] == ["x = 3 (odd)", "y = 2 (even)"]
    assert every.info["solver_dofs"] < n / 3
    cand = every.candidates.frequencies_hz
    # each candidate is a mode of the full model ...
    assert np.abs(cand[:, None] - freq[None, :]).min(axis=1).max() < 1e-9 * freq.max()
    # ... and every participating full mode up to the last candidate is a candidate
    upto = freq <= cand.max() * (1 + 1e-12)
    for f in freq[upto & (ratio > 1e-10)]:
        assert np.abs(cand - f).min() < 1e-9 * f
    assert every.candidates.ratio.sum() == pytest.approx(ratio[upto].sum(), abs=1e-10)
    # the 10 retained modes are the full model's 10 largest ratios in the candidates' range
    red = modal_reduction(b.K, b.M, b.r, modes=10, layout=b.layout)
    upto = freq <= red.candidates.frequencies_hz.max() * (1 + 1e-12)
    best = np.sort(np.argsort(-np.where(upto, ratio, -1.0), kind="stable")[:10])
    np.testing.assert_allclose(red.omega / (2 * np.pi), freq[best], rtol=1e-9)
    np.testing.assert_allclose(red.participation, ratio[best], atol=1e-10)
    # same modal static response to the x load pattern (insensitive to degenerate rotations)
    f = b.M @ b.r
    np.testing.assert_allclose(red.shapes @ (red.shapes.T @ f / red.omega**2),
                               phi[:, best] @ (phi[:, best].T @ f / lam[best]), rtol=1e-7,
                               atol=1e-12)


def test_asymmetric_model_falls_back_to_full() -> None:
    b = block((6.0, 4.0, 3.0), soft_corner=True)
    red = modal_reduction(b.K, b.M, b.r, target=0.8, layout=b.layout)
    assert red.info["symmetry"] == []
    assert red.info["solver_dofs"] == b.K.shape[0]


# --------------------------------------------------------------------------------------------
# the soil object and the cache


@dataclass
class FakeSoil:
    """The SoilFE contract (see brief) on a small 2-D block."""

    blk: Block

    def __post_init__(self) -> None:
        b = self.blk
        self.dimension = 2
        self.node_coords = b.coords
        self.n_dofs = b.K.shape[0]
        self.K, self.M, self.C_boundary, self.P = b.K, b.M, b.C_side, b.P
        self.x_influence = b.r
        self.total_x_mass = float(b.M_full.diagonal()[::2].sum())
        # the structured mesh the mode section is cut from (unit spacing: index = coordinate)
        self.n_nodes = b.coords.shape[0]
        self.node_grid = np.rint(b.coords).astype(np.int64)
        self.length, self.depth = (float(v) for v in b.coords.max(axis=0))
        self.width = 1.0

    def expand(self, u: np.ndarray) -> np.ndarray:
        return (self.P @ u).reshape((self.n_nodes, self.dimension, *np.shape(u)[1:]))

    def mass_x_rows(self, phi: np.ndarray) -> np.ndarray:
        return (self.blk.M_full @ (self.P @ phi))[::2]

    def nodal_load_matrix(self, weights: np.ndarray) -> np.ndarray:
        rw = np.zeros((self.node_coords.size, weights.shape[1]))
        rw[::2] = weights
        return self.P.T @ (self.blk.M_full @ rw)


def _small_config(E: float = 2.0e8):
    cfg = paper_config().model_copy(deep=True)
    cfg.soil.dimension = 2
    cfg.soil.layers[0].youngs_modulus = E
    cfg.reduction.target_participation = 0.9
    cfg.reduction.criterion = "participation"          # the paper's choice (platform: below)
    return cfg


@pytest.fixture
def fake_fe(monkeypatch, tmp_path):
    """Fake soil/platform modules (counting calls) and a private cache directory."""
    calls = {"build_soil": 0}
    stages: list[str] = []

    def build_soil(cfg, progress=None):
        calls["build_soil"] += 1
        return FakeSoil(block((12.0, 6.0), E=cfg.soil.layers[0].youngs_modulus))

    def platform_readout(soil, p):
        return soil.blk.readout(6.0 + (p.x - 15.0) / 3.0, 1.0)

    soil_mod = types.ModuleType("rtdst.substructures.soil")
    soil_mod.build_soil = build_soil
    plat_mod = types.ModuleType("rtdst.substructures.platform")
    plat_mod.platform_readout = platform_readout
    monkeypatch.setitem(sys.modules, "rtdst.substructures.soil", soil_mod)
    monkeypatch.setitem(sys.modules, "rtdst.substructures.platform", plat_mod)
    monkeypatch.setenv("RTDST_CACHE_DIR", str(tmp_path))
    return calls, stages


def test_reduce_soil_fields_match_the_model_contract() -> None:
    cfg = _small_config()
    soil = FakeSoil(block((12.0, 6.0)))
    t = soil.blk.readout(6.0, 1.0)
    red = reduce_soil(cfg, soil, {"P1": t})
    m = red.n_modes
    assert red.readout["P1"].shape == (2, m)
    np.testing.assert_allclose(red.readout["P1"], t @ red.shapes)
    assert red.node_mass_modes.shape == (soil.node_coords.shape[0], m)
    # nodal_load_matrix(w).T @ φ == node_mass_modes.T @ w (the load of model.py)
    w = np.random.default_rng(0).random((soil.node_coords.shape[0], 2))
    np.testing.assert_allclose(red.shapes.T @ soil.nodal_load_matrix(w),
                               red.node_mass_modes.T @ w, rtol=1e-10)
    assert red.cumulative[-1] == pytest.approx(red.participation.sum())
    assert red.cumulative[-1] >= 0.9
    assert np.all(np.diff(red.frequencies_hz) >= 0)
    table = red.mode_table()
    assert [row["rank"] for row in table] == list(range(1, m + 1))
    assert table[-1]["cumulative"] == pytest.approx(red.cumulative[-1])
    assert red.n_dofs == soil.n_dofs and not red.static_correction


def test_cache_hit_does_not_recompute(fake_fe, monkeypatch, tmp_path) -> None:
    calls, _ = fake_fe
    cfg = _small_config()
    stages: list[tuple[str, float]] = []
    first = cache.cached_reduction(cfg, lambda s, f: stages.append((s, f)))
    assert calls["build_soil"] == 1
    names = [s for s, _ in stages]
    assert names[:2] == ["meshing", "eigen solution"] and names[-1] == "done"
    assert sorted(p.suffix for p in tmp_path.iterdir()) == [".json", ".npz"]

    def forbidden(*args, **kwargs):
        raise AssertionError("recomputed on a cache hit")

    monkeypatch.setattr(spla, "eigsh", forbidden)
    monkeypatch.setattr("rtdst.branch.reduce.la.eigh", forbidden)
    monkeypatch.setattr(sys.modules["rtdst.substructures.soil"], "build_soil", forbidden)
    second = cache.cached_reduction(cfg)
    np.testing.assert_array_equal(second.omega, first.omega)
    np.testing.assert_array_equal(second.shapes, first.shapes)
    np.testing.assert_array_equal(second.damping, first.damping)
    np.testing.assert_array_equal(second.readout["P2"], first.readout["P2"])
    np.testing.assert_array_equal(second.candidates.ratio, first.candidates.ratio)
    assert second.rayleigh == first.rayleigh and second.mode_table() == first.mode_table()
    # the report's mode section travels with the reduction (design §10.8)
    assert first.section is not None and second.section.where == first.section.where
    for name, value in first.section.arrays().items():
        np.testing.assert_array_equal(second.section.arrays()[name], value, err_msg=name)
    assert first.section.quads.shape == (12 * 6, 4)             # the 12 m × 6 m unit block


def test_cache_key_follows_the_soil() -> None:
    a, b = _small_config(), _small_config(E=2.5e8)
    assert cache.cache_key(a) == cache.cache_key(_small_config())
    assert cache.cache_key(a) != cache.cache_key(b)
    c = _small_config()
    c.ground_motion.pga_g = 0.3        # does not change the soil model
    assert cache.cache_key(c) == cache.cache_key(a)
    c.reduction.static_correction = True
    assert cache.cache_key(c) != cache.cache_key(a)


def test_corrupt_cache_file_is_recomputed(fake_fe) -> None:
    calls, _ = fake_fe
    cfg = _small_config()
    first = cache.cached_reduction(cfg)
    path = cache.cache_path(cfg)
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.warns(RuntimeWarning, match="unreadable"):
        again = cache.cached_reduction(cfg)
    assert calls["build_soil"] == 2
    np.testing.assert_allclose(again.omega, first.omega)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        cache.cached_reduction(cfg)                   # the rewritten file is good
    assert calls["build_soil"] == 2


# --------------------------------------------------------------------------------------------
# integration with the FE soil of rtdst.substructures (paper configuration)


def _paper(dimension: int, element_size: float = 1.0):
    cfg = paper_config().model_copy(deep=True)
    cfg.soil.dimension = dimension
    cfg.soil.element_size = element_size
    cfg.reduction.criterion = "participation"
    return cfg


def test_paper_soil_2d_reduction_through_the_cache(monkeypatch, tmp_path) -> None:
    from rtdst.substructures.platform import platform_readout
    from rtdst.substructures.soil import build_soil

    monkeypatch.setenv("RTDST_CACHE_DIR", str(tmp_path))
    cfg = _paper(2)
    red = cache.cached_reduction(cfg)
    soil = build_soil(cfg)
    assert red.info["symmetry"] == ["x = 15 (odd)"]
    assert red.n_dofs == soil.n_dofs and red.shapes.shape == (soil.n_dofs, red.n_modes)
    assert 0.95 <= red.cumulative[-1] < 0.99
    for p in cfg.platforms:
        np.testing.assert_allclose(red.readout[p.name], platform_readout(soil, p) @ red.shapes,
                                   atol=1e-12)
    # platforms mirrored about x = L/2 move alike in the x-odd (participating) modes
    np.testing.assert_allclose(red.readout["P1"], red.readout["P2"], atol=1e-9)
    np.testing.assert_allclose(red.shapes.T @ soil.nodal_load_matrix(np.ones((soil.n_nodes, 1))),
                               red.node_mass_modes.T @ np.ones((soil.n_nodes, 1)), rtol=1e-9)
    # the mirror subspace gives the modes of the full model
    full = modal_reduction(soil.K, soil.M, soil.x_influence, soil.C_boundary, target=0.95)
    np.testing.assert_allclose(red.omega, full.omega, rtol=1e-9)
    sign = np.sign(np.einsum("ij,ij->j", red.shapes, soil.M @ full.shapes))
    # shapes: Krylov Ritz vectors of relative residual ≤ 1e-4 each (design §13.2)
    np.testing.assert_allclose(sign[:, None] * red.damping * sign[None, :], full.damping,
                               atol=1e-4 * np.abs(full.damping).max())
    assert cache.cached_reduction(cfg).mode_table() == red.mode_table()


def test_paper_soil_3d_coarse_symmetry_and_static_correction() -> None:
    from rtdst.substructures.platform import platform_readout
    from rtdst.substructures.soil import build_soil

    cfg = _paper(3, element_size=2.5)
    soil = build_soil(cfg)
    t = np.vstack([platform_readout(soil, p) for p in cfg.platforms])
    red = reduce_soil(cfg, soil, {"P1": t[:2], "P2": t[2:]})
    assert red.info["symmetry"] == ["x = 15 (odd)", "y = 7.5 (even)"]
    full = modal_reduction(soil.K, soil.M, soil.x_influence, soil.C_boundary, target=0.95)
    assert full.info["symmetry"] == [] and full.info["solver_dofs"] == soil.n_dofs
    # every participating candidate of the full model is a candidate of the mirror subspace
    # (which, for the same count, reaches higher frequencies)
    sym, ful = red.candidates, full.candidates
    for f, ratio in zip(ful.frequencies_hz, ful.ratio, strict=True):
        if ratio > 1e-10:
            i = np.argmin(np.abs(sym.frequencies_hz - f))
            assert sym.frequencies_hz[i] == pytest.approx(f, rel=1e-8)
            assert sym.ratio[i] == pytest.approx(ratio, abs=1e-9)
    # static platform flexibility T K⁻¹ Tᵀ: modal, with and without static correction
    exact = t @ spla.spsolve(sp.csc_array(soil.K), t.T)
    cfg.reduction.static_correction = True
    fixed = reduce_soil(cfg, soil, {"P1": t[:2], "P2": t[2:]})

    def error(r) -> float:
        tp = np.vstack([r.readout["P1"], r.readout["P2"]])
        return float(np.abs(tp @ (tp.T / r.omega[:, None] ** 2) - exact).max()
                     / np.abs(exact).max())

    assert error(red) > 0.05
    assert error(fixed) < 1e-6 * error(red)
    assert fixed.is_static.sum() == 5 and fixed.static_correction


# --------------------------------------------------------------------------------------------
# the platform criterion and the Krylov solver (design §13)


def _two_platforms(b: Block, half: float = 1.0) -> np.ndarray:
    return np.vstack([b.readout(12.0, half), b.readout(18.0, half)])


def test_krylov_keeps_the_modes_lanczos_keeps_without_symmetry() -> None:
    """Block Krylov from the loads (no mirror: soft corner) keeps the same modes as the
    shift-invert Lanczos solver of the lowest modes, to 1e-8 in frequency."""
    b = block((30.0, 15.0), soft_corner=True)
    loads = _two_platforms(b).T
    kw = {"target": 0.95, "layout": b.layout, "platform_loads": loads,
          "criterion": "participation"}
    lanczos = modal_reduction(b.K, b.M, b.r, solver="lanczos", **kw)
    krylov = modal_reduction(b.K, b.M, b.r, solver="krylov", **kw)
    assert krylov.info["symmetry"] == []
    np.testing.assert_allclose(krylov.omega, lanczos.omega, rtol=1e-8)
    np.testing.assert_allclose(krylov.participation, lanczos.participation, atol=1e-8)
    # the Ritz vectors are eigenvectors: K φ = ω² M φ to the convergence tolerance
    res = b.K @ krylov.shapes - (b.M @ krylov.shapes) * krylov.omega**2
    assert np.linalg.norm(res, axis=0).max() < 1e-4 * np.linalg.norm(
        b.K @ krylov.shapes, axis=0).min()


@pytest.mark.parametrize("solver", ["lanczos", "krylov"])
def test_platform_criterion_bounds_the_dynamic_flexibility(solver: str) -> None:
    """The undamped dynamic flexibility ``T (K − ω² M)⁻¹ Tᵀ`` at the platforms, exact (dense
    solve) against the reduced basis, within the reported bound at every ω up to the band;
    the static flexibility exact; x-participation at least the target."""
    b = block((30.0, 16.0), h=2.0)                      # x mirror: two subspaces are used
    t = _two_platforms(b, half=2.0)
    band, tol = 15.0, 0.05
    red = modal_reduction(b.K, b.M, b.r, target=0.9, layout=b.layout, criterion="platform",
                          platform_loads=t.T, platform_band=PlatformBand(band, tol),
                          solver=solver)
    paper = modal_reduction(b.K, b.M, b.r, target=0.9, layout=b.layout)
    bound = np.asarray(red.info["flexibility_bound"])
    assert np.all(bound <= tol)
    np.testing.assert_allclose(red.info["static_flexibility"], 1.0, rtol=1e-9)
    assert np.min(red.info["static_flexibility_modes"]) < 0.9     # modes alone fall short
    assert red.participation.sum() >= 0.9 and red.omega.size > paper.omega.size
    K, M = b.K.toarray(), b.M.toarray()
    g0 = np.diag(t @ np.linalg.solve(K, t.T))
    tp = t @ red.shapes
    for f in np.linspace(0.0, band, 11):
        w2 = (2 * np.pi * f) ** 2
        exact = np.diag(t @ np.linalg.solve(K - w2 * M, t.T))
        reduced = np.sum(tp**2 / (red.omega**2 - w2), axis=1)
        assert np.all(np.abs(reduced - exact) / g0 <= bound * (1 + 1e-6) + 1e-9), f
    # the paper's choice misses by more at the band's edge
    tq = t @ paper.shapes
    w2 = (2 * np.pi * band) ** 2
    exact = np.diag(t @ np.linalg.solve(K - w2 * M, t.T))
    assert np.max(np.abs(np.sum(tq**2 / (paper.omega**2 - w2), axis=1) - exact) / g0) > tol


def test_platform_criterion_refuses_to_drop_the_static_correction() -> None:
    from pydantic import ValidationError

    from rtdst.config.schema import Reduction

    with pytest.raises(ValidationError, match="includes the static correction"):
        Reduction(criterion="platform", static_correction=False)
    assert Reduction(criterion="participation").corrected is False
    assert Reduction(criterion="platform").corrected is True
    assert Reduction().corrected is True  # the default is the platform criterion


def test_reduction_reports_its_progress() -> None:
    """The terminal is told the factorisation, the Krylov space and what it has reached."""
    b = block((30.0, 15.0))                            # sparse: 930 DOFs
    told: list[tuple[str, float]] = []
    modal_reduction(b.K, b.M, b.r, target=0.9, layout=b.layout, criterion="platform",
                    platform_loads=_two_platforms(b).T, platform_band=PlatformBand(tolerance=0.3),
                    progress=lambda message, fraction: told.append((message, fraction)))
    text = " | ".join(m for m, _ in told)
    assert "factorising the soil stiffness" in text
    assert "Krylov space" in text and "modes converged" in text
    assert "x-participation" in text and "platform flexibility bound" in text
    assert all(0.0 <= f <= 1.0 for _, f in told)


@pytest.mark.parametrize("solver", ["lanczos", "krylov"])
def test_platform_criterion_out_of_candidates_says_so(solver: str) -> None:
    """A bound the candidates cannot reach ends with a clear error (it once looped forever
    when the Krylov space hit its size limit)."""
    b = block((30.0, 16.0), h=2.0)
    with pytest.raises(ReductionError, match="max_candidates = 60"):
        modal_reduction(b.K, b.M, b.r, target=0.9, layout=b.layout, criterion="platform",
                        platform_loads=_two_platforms(b, half=2.0).T,
                        platform_band=PlatformBand(15.0, 1e-9), max_candidates=60, solver=solver)


def test_ritz_bound_against_the_one_vector_galerkin_model() -> None:
    """The closed form of design §13.1 on a discrete spectrum (no FE model): the exact
    residual flexibility ``Σ w_i / (1 − ω² x_i)`` minus the static vector's Galerkin model
    ``m0 / (1 − ω² x̄)`` is non-negative and at most the bound at every ω below ``√a``, and
    for two modes the bound is tight within ``(1 − ω² x_min)/(1 − ω² x_max)``."""
    from rtdst.branch.reduce import _ritz_bound

    rng = np.random.default_rng(3)
    lam = (2 * np.pi * rng.uniform(12.0, 80.0, 30)) ** 2
    t2 = rng.uniform(0.0, 1.0, 30)
    x = 1.0 / lam
    m = np.array([[np.sum(t2 * x)], [np.sum(t2 * x**2)], [np.sum(t2 * x**3)]])
    a = float(lam.min())
    g0 = 2.0 * m[0]                                 # a kept part carrying half the flexibility
    for f in (2.0, 6.0, 10.0, 11.5):
        w2 = (2 * np.pi * f) ** 2
        exact = np.sum(t2 * x / (1 - w2 * x)) - m[0, 0] / (1 - w2 * m[1, 0] / m[0, 0])
        bound = float(_ritz_bound(m, a, w2, g0)[0]) * g0[0]
        assert 0.0 <= exact <= bound * (1 + 1e-12), f
    w2 = (2 * np.pi * 10.0) ** 2
    pair = np.array([1.0, 2.0]) / (2 * np.pi * 30.0) ** 2           # 30 and 21.2 Hz
    wt = np.array([1.0, 1.0])
    m2 = np.array([[np.sum(wt * pair**k)] for k in range(3)])
    exact = np.sum(wt / (1 - w2 * pair)) - m2[0, 0] / (1 - w2 * m2[1, 0] / m2[0, 0])
    bound = float(_ritz_bound(m2, 1.0 / pair.max(), w2, m2[0])[0]) * m2[0, 0]
    assert exact <= bound <= exact * (1 - w2 * pair.min()) / (1 - w2 * pair.max())
    assert np.isinf(_ritz_bound(m2, 0.9 * w2, w2, m2[0])[0])   # a mode inside the band
