"""Soil substructure D as finite elements (design §2.1): physics checks against independent
references (1-D shear-beam transfer matrix, shear-column statics, scikit-fem's own assembly,
hand-computed boundary coefficients, closed-form masses)."""

from __future__ import annotations

import time
import xml.etree.ElementTree as ET
from base64 import b64decode

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.optimize import brentq
from scipy.sparse.linalg import eigsh, spsolve
from skfem import Basis, BilinearForm, ElementHex1, ElementQuad1, ElementVector, asm
from skfem.helpers import dot
from skfem.models.elasticity import linear_elasticity

from rtdst.config import Building, Layer, Platform, Soil, SystemConfig, paper_config
from rtdst.results.vtk import write_modes_vtk
from rtdst.substructures.soil import build_soil, grid_lines
from rtdst.substructures.soil_fe import A_NORMAL, A_TANGENTIAL, lame

#: Paper Table 2 soil layers, top down: (thickness m, E Pa, ρ kg/m³), ν = 0.3.
PAPER_LAYERS = [(3.6, 2.1e8, 1730.0), (8.4, 3.6e8, 1950.0), (3.0, 4.3e8, 2030.0)]
BOUNDARIES = ["free", "fixed", "tied", "viscous", "viscoelastic"]


def make_config(dim: int, length: float, width: float, layers, h: float,
                boundary: str = "tied", mass: str = "lumped",
                platforms: tuple[Platform, ...] = ()) -> SystemConfig:
    """A system with the given soil (layers as (thickness, E, ρ), ν = 0.3) and platforms."""
    depth = sum(t for t, _, _ in layers)
    soil = Soil(dimension=dim, length=length, width=width, depth=depth, element_size=h,
                lateral_boundary=boundary, mass=mass,
                layers=[Layer(thickness=t, youngs_modulus=e, density=r, poisson_ratio=0.3)
                        for t, e, r in layers])
    dummy = Building(name="B", platform="P", floor_masses=[1.0], storey_heights=[1.0],
                     storey_stiffness=[1.0])
    return SystemConfig(soil=soil, platforms=list(platforms), buildings=[dummy])


def small_platforms() -> tuple[Platform, Platform]:
    return (Platform(name="P1", x=2.0, y=1.0, length=1.0, width=1.0, thickness=0.5),
            Platform(name="P2", x=4.0, length=1.0, width=1.0, thickness=0.5))


def shear_beam_frequency(layers) -> float:
    """First natural frequency (Hz) of a layered shear column on a rigid base.

    Independent reference: Haskell–Thomson transfer matrix of vertically propagating SH
    waves. State ``(u, τ)``, ``τ = G du/dz``; across a layer of thickness ``h``, shear wave
    number ``k = ω/c_s``: ``u' = cos(kh) u + sin(kh)/(Gk) τ``, ``τ' = −Gk sin(kh) u + cos(kh) τ``.
    Rigid base ``u = 0``; the first root of the surface stress ``τ(ω) = 0`` is the mode.
    """

    def surface_stress(omega: float) -> float:
        u, tau = 0.0, 1.0
        for h, e, rho in reversed(layers):  # bottom up
            g = e / (2 * 1.3)
            k = omega / np.sqrt(g / rho)
            c, s = np.cos(k * h), np.sin(k * h)
            u, tau = c * u + s / (g * k) * tau, -g * k * s * u + c * tau
        return tau

    omegas = np.linspace(0.1, 2 * np.pi * 50, 20000)
    values = np.array([surface_stress(w) for w in omegas])
    i = int(np.flatnonzero(np.sign(values[:-1]) != np.sign(values[1:]))[0])
    return brentq(surface_stress, omegas[i], omegas[i + 1], xtol=1e-12) / (2 * np.pi)


def first_x_mode_frequency(fe) -> float:
    """Lowest FE frequency (Hz) whose mode (or degenerate cluster) has > 50 % x mass."""
    lam, phi = eigsh(fe.K.tocsc(), k=8, M=fe.M.tocsc(), sigma=0.0, which="LM")
    order = np.argsort(lam)
    lam, phi = lam[order], phi[:, order]
    share = (phi.T @ (fe.M @ fe.x_influence)) ** 2 / fe.total_x_mass
    i = 0
    while i < lam.size:
        cluster = np.abs(lam - lam[i]) <= 1e-6 * lam[i]
        if share[cluster].sum() > 0.5:
            return float(np.sqrt(lam[i]) / (2 * np.pi))
        i = int(np.flatnonzero(cluster)[-1]) + 1
    raise AssertionError("no x mode among the lowest eight")


def test_transfer_matrix_reference_homogeneous():
    """The reference itself: homogeneous layer gives f = c_s/(4H) (to 1e-9)."""
    e, rho, h = 1.0e8, 1800.0, 12.0
    cs = np.sqrt(e / 2.6 / rho)
    f = shear_beam_frequency([(5.0, e, rho), (h - 5.0, e, rho)])
    assert f == pytest.approx(cs / (4 * h), rel=1e-9)


@pytest.mark.parametrize("dim", [2, 3])
def test_tied_column_first_mode_equals_shear_beam(dim):
    """Paper Table 2 profile as a tied (free-field) column, 2 m × 1 m, 0.25 m elements.

    First x mode within 0.1 % (brief: 1 %) of the transfer-matrix frequency 4.676 Hz
    (measured: lumped −2.4e-5, consistent +3.7e-5 relative), and lumped (below) / consistent
    (above) mass bracket it, as linear elements do for a shear wave."""
    exact = shear_beam_frequency(PAPER_LAYERS)
    freqs = {}
    for mass in ("lumped", "consistent"):
        fe = build_soil(make_config(dim, 2.0, 1.0, PAPER_LAYERS, 0.25, "tied", mass))
        freqs[mass] = first_x_mode_frequency(fe)
        assert freqs[mass] == pytest.approx(exact, rel=1e-3)
    assert freqs["lumped"] < exact < freqs["consistent"]


@pytest.mark.parametrize("mass", ["lumped", "consistent"])
def test_static_shear_column(mass):
    """Homogeneous tied 2-D column under a uniform horizontal body force ρ g_x.

    Equilibrium: the bottom reactions sum to minus the total load ρ g_x L H W (1e-9), and the
    free DOFs are in equilibrium. Surface displacement equals the shear-column closed form
    ``ρ g_x H²/(2G)`` (brief: 1 %; linear elements are nodally exact in 1-D, so 1e-8 here).
    """
    e, rho, length, width, depth, g_x = 1.0e8, 2000.0, 2.0, 3.0, 10.0, 1.0
    fe = build_soil(make_config(2, length, width, [(depth, e, rho)], 0.5, "tied", mass))
    f_full = fe.M_full[:, 0::2] @ np.full(fe.n_nodes, g_x)  # body force ρ g_x, x only
    u = spsolve(fe.K.tocsc(), fe.nodal_load_matrix(np.full((fe.n_nodes, 1), g_x))[:, 0])
    reaction = fe.K_full @ (fe.P @ u) - f_full
    total = rho * g_x * length * depth * width
    assert f_full.sum() == pytest.approx(total, rel=1e-12)
    bottom = np.flatnonzero(fe.node_coords[:, 1] == 0.0)
    assert reaction[2 * bottom].sum() == pytest.approx(-total, rel=1e-9)
    assert np.abs(fe.P.T @ reaction).max() <= 1e-9 * total
    ux = fe.expand(u)[:, 0]
    top = fe.node_coords[:, 1] == depth
    expected = rho * g_x * depth**2 / (2 * lame(e, 0.3)[1])
    np.testing.assert_allclose(ux[top], expected, rtol=1e-8)


@pytest.mark.parametrize("dim", [2, 3])
def test_assembly_matches_scikit_fem(dim):
    """Homogeneous block: our vectorised K_full and consistent M_full equal scikit-fem's
    ``asm(linear_elasticity(λ, G))`` and ``asm(ρ u·v)`` (× W in 2-D) to 1e-12 relative."""
    e, rho, width = 2.0e8, 1900.0, 1.5
    fe = build_soil(make_config(dim, 2.0, width, [(1.5, e, rho)], 0.5, "free", "consistent"))
    element = ElementVector(ElementHex1() if dim == 3 else ElementQuad1())
    basis = Basis(fe.mesh, element)
    lam, mu = lame(e, 0.3)

    @BilinearForm
    def mass_form(u, v, w):
        return rho * dot(u, v)

    scale = width if dim == 2 else 1.0
    k_ref = scale * asm(linear_elasticity(lam, mu), basis)
    m_ref = scale * asm(mass_form, basis)
    assert abs(fe.K_full - k_ref).max() <= 1e-12 * abs(k_ref).max()
    assert abs(fe.M_full - m_ref).max() <= 1e-12 * abs(m_ref).max()


def test_paper_grid_lines():
    """Paper block: grid lines hold every layer interface, platform edge and bottom; every
    element edge ≤ 1 m."""
    cfg = paper_config()
    x, y, z = grid_lines(cfg)
    for line in (0.0, 10.9, 13.1, 16.9, 19.1, 30.0):
        assert np.min(np.abs(x - line)) < 1e-9
    for line in (0.0, 6.4, 8.6, 15.0):
        assert np.min(np.abs(y - line)) < 1e-9
    for line in (0.0, 3.0, 11.4, 14.6, 15.0):  # base, interfaces (from 3.6 and 12 m), platform
        assert np.min(np.abs(z - line)) < 1e-9
    for g in (x, y, z):
        assert np.all(np.diff(g) > 0) and np.diff(g).max() <= 1.0 + 1e-12
    x2, z2 = grid_lines(cfg.model_copy(update={"soil": cfg.soil.model_copy(
        update={"dimension": 2})}))
    np.testing.assert_array_equal(x2, x)
    np.testing.assert_array_equal(z2, z)


def test_paper_block_builds_fast():
    """The paper's 3-D block (30 × 15 × 15 m, 1 m, viscoelastic) meshes and assembles in a few
    seconds (measured ≈ 0.5 s; bound 20 s for loaded machines)."""
    start = time.perf_counter()
    fe = build_soil(paper_config())
    elapsed = time.perf_counter() - start
    assert elapsed < 20.0
    assert fe.mesh.nelements == 32 * 17 * 17
    assert fe.n_dofs == 33 * 18 * 17 * 3  # all nodes above the fixed bottom
    assert fe.K.shape == fe.M.shape == fe.C_boundary.shape == (fe.n_dofs, fe.n_dofs)


@pytest.mark.parametrize("dim", [2, 3])
def test_materials(dim):
    """Element materials: volume with platform density = Σ platform volumes; each layer's
    density fills its layer volume less the embedded platforms (to 1e-12)."""
    layers = [(1.0, 1.0e8, 1700.0), (2.0, 2.0e8, 1900.0)]
    width = 2.0
    cfg = make_config(dim, 6.0, width, layers, 0.5, "free", platforms=small_platforms())
    fe = build_soil(cfg)
    coords = fe.node_coords[fe.mesh.t]  # (n_loc, n_el, dim)
    volume = np.prod(coords.max(axis=0) - coords.min(axis=0), axis=1)
    if dim == 2:
        volume = volume * width
    p_vol = sum(p.length * (p.width if dim == 3 else width) * p.thickness for p in cfg.platforms)
    assert volume[fe.element_density == 2650.0].sum() == pytest.approx(p_vol, rel=1e-12)
    assert volume[fe.element_density == 1700.0].sum() == pytest.approx(
        6.0 * width * 1.0 - p_vol, rel=1e-12)
    assert volume[fe.element_density == 1900.0].sum() == pytest.approx(
        6.0 * width * 2.0, rel=1e-12)
    lam_p, mu_p = lame(3.5e10, 0.2)
    stiff = fe.element_density == 2650.0
    np.testing.assert_allclose(fe.element_lambda[stiff], lam_p)
    np.testing.assert_allclose(fe.element_mu[stiff], mu_p)


@pytest.mark.parametrize("boundary", BOUNDARIES)
@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("mass", ["lumped", "consistent"])
def test_matrix_properties(dim, boundary, mass):
    """K, M, C symmetric (1e-14 relative); M positive definite; K positive definite (no rigid
    modes with the bottom fixed): smallest eigenvalue of K > 1e-9 × largest."""
    cfg = make_config(dim, 6.0, 2.0, [(1.0, 1.0e8, 1700.0), (1.0, 2.0e8, 1900.0)], 0.5,
                      boundary, mass, small_platforms())
    fe = build_soil(cfg)
    for a in (fe.K, fe.M, fe.C_boundary):
        assert a.shape == (fe.n_dofs, fe.n_dofs)
        assert abs(a - a.T).max() <= 1e-14 * max(abs(a).max(), 1.0)
    k, m = fe.K.toarray(), fe.M.toarray()
    assert np.linalg.eigvalsh(m).min() > 0.0
    ev = np.linalg.eigvalsh(k)
    assert ev.min() > 1e-9 * ev.max()
    has_dashpots = boundary in ("viscous", "viscoelastic")
    assert (fe.C_boundary.nnz > 0) == has_dashpots


def _single_element(dim: int, boundary: str):
    e, rho = 1.0e8, 1800.0
    lam, mu = lame(e, 0.3)
    width = 2.0
    h = 1.0 if dim == 2 else 2.0  # 3-D: one element 1 × 2 × 1 m
    fe = build_soil(make_config(dim, 1.0, width, [(1.0, e, rho)], h, boundary))
    return fe, rho, lam, mu, width


@pytest.mark.parametrize("dim", [2, 3])
def test_single_element_boundary_coefficients(dim):
    """One element, no platforms (R from the block centre), hand-computed (1e-12):
    2-D (1 × 1 m, W = 2): each top node has A = (H/2)·W = 1 m² on its face:
    C_x = ρ c_p A, C_z = ρ c_s A; K_x = a_N G/R A, K_z = a_T G/R A, R = √0.5.
    3-D (1 × 2 × 1 m): each top node is a corner with A_x = (W/2)(H/2) = 0.5 on face x and
    A_y = (L/2)(H/2) = 0.25 on face y; each face adds its normal/tangential part; R = √1.5."""
    fe, rho, lam, mu, width = _single_element(dim, "viscous")
    fe_ve = _single_element(dim, "viscoelastic")[0]
    fe_free = _single_element(dim, "free")[0]
    cs, cp = np.sqrt(mu / rho), np.sqrt((lam + 2 * mu) / rho)
    if dim == 2:
        area, r = 0.5 * width, np.sqrt(0.5)
        c_node = [rho * cp * area, rho * cs * area]
        k_node = [A_NORMAL * mu / r * area, A_TANGENTIAL * mu / r * area]
    else:
        ax, ay, r = 0.5, 0.25, np.sqrt(1.5)
        c_node = [rho * (cp * ax + cs * ay), rho * (cs * ax + cp * ay), rho * cs * (ax + ay)]
        k_node = [mu / r * (A_NORMAL * ax + A_TANGENTIAL * ay),
                  mu / r * (A_TANGENTIAL * ax + A_NORMAL * ay),
                  mu / r * A_TANGENTIAL * (ax + ay)]
    n_top = 2 if dim == 2 else 4
    assert fe.n_dofs == n_top * dim
    expected_c = np.tile(c_node, n_top)
    expected_k = np.tile(k_node, n_top)
    # free DOFs are the top nodes' DOFs in node-major order
    np.testing.assert_allclose(fe.C_boundary.toarray(), np.diag(expected_c), rtol=1e-12,
                               atol=1e-12 * expected_c.max())
    np.testing.assert_allclose(fe_ve.C_boundary.toarray(), fe.C_boundary.toarray(), rtol=1e-12)
    springs = (fe_ve.K - fe_free.K).toarray()
    np.testing.assert_allclose(springs, np.diag(expected_k), rtol=1e-12,
                               atol=1e-12 * expected_k.max())


def test_viscoelastic_distance_from_platform_centre():
    """2-D homogeneous block, one platform: a mid-depth node on face x = 0 has
    K_x = a_N G/R · h W, K_z = a_T G/R · h W with R its distance to the platform centroid
    (x_p, H − t/2) (1e-12)."""
    e, rho, width, h = 1.0e8, 1800.0, 2.0, 0.5
    plat = Platform(name="P", x=2.0, length=1.0, thickness=0.5)
    cfg = make_config(2, 6.0, width, [(4.0, e, rho)], h, "viscoelastic", platforms=(plat,))
    fe = build_soil(cfg)
    free = build_soil(make_config(2, 6.0, width, [(4.0, e, rho)], h, "free",
                                  platforms=(plat,)))
    node = int(np.flatnonzero((fe.node_coords[:, 0] == 0.0) & (fe.node_coords[:, 1] == 2.0))[0])
    mu = lame(e, 0.3)[1]
    r = np.hypot(0.0 - 2.0, 2.0 - (4.0 - 0.25))
    springs = fe.P @ ((fe.K - free.K) @ fe.P.T)  # back to nodal DOFs (P is a selection)
    dof = 2 * node
    assert springs[dof, dof] == pytest.approx(A_NORMAL * mu / r * h * width, rel=1e-12)
    assert springs[dof + 1, dof + 1] == pytest.approx(A_TANGENTIAL * mu / r * h * width,
                                                      rel=1e-12)


def test_tied_constraint_and_rigid_translation():
    """Tied sides (3-D): P r_x is 1 on every unfixed x DOF and 0 elsewhere; any free vector
    expands to equal displacements on x = 0 / x = L and y = 0 / y = W twins (exact)."""
    fe = build_soil(make_config(3, 2.0, 1.5, [(2.0, 1.0e8, 1800.0)], 0.5, "tied"))
    unfixed = fe.node_coords[:, 2] > 0.0
    rx = (fe.P @ fe.x_influence).reshape(-1, 3)
    np.testing.assert_array_equal(rx[:, 0], unfixed.astype(float))
    np.testing.assert_array_equal(rx[:, 1:], 0.0)
    u = fe.expand(np.random.default_rng(1).standard_normal(fe.n_dofs))
    key = {tuple(np.round(c, 9)): i for i, c in enumerate(fe.node_coords)}
    for axis, extent in ((0, 2.0), (1, 1.5)):
        far = np.flatnonzero(fe.node_coords[:, axis] == extent)
        assert far.size > 0
        for n in far:
            c = fe.node_coords[n].copy()
            c[axis] = 0.0
            np.testing.assert_array_equal(u[n], u[key[tuple(np.round(c, 9))]])


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("mass", ["lumped", "consistent"])
def test_loads_and_masses(dim, mass):
    """``nodal_load_matrix(w)ᵀ Φ == wᵀ mass_x_rows(Φ)`` (1e-10); ``M_full`` holds Σ ρ V of the
    block with its platforms in x (1e-12); ``r_xᵀ M r_x`` is that less the bottom nodes' share:
    ½ (lumped) or ⅔ (consistent: 1-D mass h/6 [2 1; 1 2] across z) of the bottom element row."""
    layers = [(1.0, 1.0e8, 1700.0), (2.0, 2.0e8, 1900.0)]
    width, length = 2.0, 6.0
    cfg = make_config(dim, length, width, layers, 0.5, "tied", mass, small_platforms())
    fe = build_soil(cfg)
    rng = np.random.default_rng(7)
    w = rng.standard_normal((fe.n_nodes, 2))
    phi = rng.standard_normal((fe.n_dofs, 3))
    np.testing.assert_allclose(fe.nodal_load_matrix(w).T @ phi, w.T @ fe.mass_x_rows(phi),
                               rtol=1e-10)
    p_width = [p.width if dim == 3 else width for p in cfg.platforms]
    block = sum(r * length * width * t for t, _, r in layers) + sum(
        (p.density - 1700.0) * p.length * pw * p.thickness
        for p, pw in zip(cfg.platforms, p_width, strict=True))
    assert fe.M_full[:, 0::dim].sum() == pytest.approx(block, rel=1e-12)
    bottom_row = 1900.0 * length * width * 0.5
    share = 0.5 if mass == "lumped" else 2.0 / 3.0
    assert fe.total_x_mass == pytest.approx(block - share * bottom_row, rel=1e-12)


@pytest.mark.parametrize("dim", [2, 3])
def test_modes_vtk(tmp_path, dim):
    """The .vtu parses (xml.etree); counts, cell types, names, VTK corner order (positive
    edge vectors along x, y/z, z) and decoded values match the model exactly."""
    cfg = make_config(dim, 2.0, 1.0, [(1.5, 1.0e8, 1800.0)], 0.5, "free")
    fe = build_soil(cfg)
    shapes = np.random.default_rng(3).standard_normal((fe.n_dofs, 2))
    path = write_modes_vtk(fe, shapes, [2.3456, 10.0], tmp_path / "modes.vtu")
    root = ET.parse(path).getroot()
    assert root.get("type") == "UnstructuredGrid"
    piece = root.find("UnstructuredGrid/Piece")
    assert int(piece.get("NumberOfPoints")) == fe.n_nodes
    assert int(piece.get("NumberOfCells")) == fe.mesh.nelements

    def decode(elem, dtype):
        raw = b64decode(elem.text)
        n = int(np.frombuffer(raw[:8], "<u8")[0])
        assert n == len(raw) - 8
        return np.frombuffer(raw[8:], dtype)

    names = [a.get("Name") for a in piece.find("PointData")]
    assert names == ["mode_001_2.346Hz", "mode_002_10.000Hz"]
    points = decode(piece.find("Points/DataArray"), "<f8").reshape(-1, 3)
    cells = {a.get("Name"): a for a in piece.find("Cells")}
    types = decode(cells["types"], "u1")
    n_corners = 8 if dim == 3 else 4
    assert np.all(types == (12 if dim == 3 else 9))
    conn = decode(cells["connectivity"], "<i8").reshape(-1, n_corners)
    offsets = decode(cells["offsets"], "<i8")
    np.testing.assert_array_equal(offsets, n_corners * np.arange(1, fe.mesh.nelements + 1))
    corners = points[conn]  # (cells, corners, 3)
    ex = corners[:, 1] - corners[:, 0]
    ez = corners[:, 4] - corners[:, 0] if dim == 3 else corners[:, 3] - corners[:, 0]
    assert np.all(ex[:, 0] > 0) and np.all(ex[:, 1:] == 0)
    assert np.all(ez[:, 2] > 0) and np.all(ez[:, :2] == 0)
    if dim == 3:
        ey = corners[:, 3] - corners[:, 0]
        assert np.all(ey[:, 1] > 0) and np.all(ey[:, [0, 2]] == 0)
        np.testing.assert_array_equal(points, fe.node_coords)
    else:
        np.testing.assert_array_equal(points[:, [0, 2]], fe.node_coords)
        assert np.all(points[:, 1] == 0)
    mode2 = decode(piece.find("PointData")[1], "<f8").reshape(-1, 3)
    nodal = fe.expand(shapes[:, 1])
    if dim == 3:
        np.testing.assert_array_equal(mode2, nodal)
    else:
        np.testing.assert_array_equal(mode2[:, [0, 2]], nodal)
        assert np.all(mode2[:, 1] == 0)


def test_progress_reported():
    """``progress(message, fraction)`` is called with fractions rising from 0 to 1."""
    calls: list[tuple[str, float]] = []
    build_soil(make_config(2, 2.0, 1.0, [(1.0, 1.0e8, 1800.0)], 0.5),
               lambda message, fraction: calls.append((message, fraction)))
    fractions = [f for _, f in calls]
    assert fractions[0] == 0.0 and fractions[-1] == 1.0 and fractions == sorted(fractions)
    assert all(isinstance(m, str) and m for m, _ in calls)


def test_sparse_types():
    """The matrices are scipy CSR arrays."""
    fe = build_soil(make_config(2, 2.0, 1.0, [(1.0, 1.0e8, 1800.0)], 0.5, "viscous"))
    for a in (fe.K, fe.M, fe.C_boundary, fe.P):
        assert isinstance(a, sp.csr_array)
