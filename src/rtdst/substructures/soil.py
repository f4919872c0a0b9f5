"""Soil substructure D as finite elements (design §2.1, paper §2.1 and §3.3.2).

:func:`build_soil` meshes the block ``L × W × H`` (``x`` along the excitation, ``y`` across,
``z`` up from the fixed bottom ``z = 0`` to the surface ``z = H``) as a structured tensor grid —
hex8 in 3-D, quad4 plane strain of out-of-plane thickness ``W`` in 2-D — whose grid lines hold
every layer interface and every platform edge and bottom. It assembles linear isotropic
elasticity and the (lumped or consistent) mass with element-wise Lamé constants, applies the
lateral boundary of the configuration and returns the matrices on the free degrees of freedom
``u_full = P u`` (paper Eq. 1: ``K φ = λ M φ`` is then solved by the reduction).

Nodal DOF ordering is node-major: ``dof = node * dim + component`` with components
``(x, y, z)`` in 3-D and ``(x, z)`` in 2-D.
"""

from __future__ import annotations

from itertools import pairwise
from math import ceil

import numpy as np
import scipy.sparse as sp
from skfem import Basis, ElementHex1, ElementQuad1, MeshHex, MeshQuad

from rtdst.config import SystemConfig
from rtdst.interrupts import check_stop
from rtdst.substructures.imported import read_matrices
from rtdst.substructures.mesh_soil import read_mesh
from rtdst.substructures.soil_fe import (
    A_NORMAL,
    A_TANGENTIAL,
    Progress,
    SoilFE,
    _platform_y,
    _tolerance,
    assemble,
    expansion_of,
    lame,
    symmetric,
)


def build_soil(cfg: SystemConfig, progress: Progress = None) -> SoilFE:
    """Mesh and assemble the soil D of ``cfg`` (design §2.1); ``progress(message, fraction)``.

    ``soil.kind = "matrices"`` reads the matrices instead (design §2.1.1).
    """
    if cfg.soil.kind == "matrices":
        return read_matrices(cfg, progress)
    if cfg.soil.kind == "mesh":
        return read_mesh(cfg, progress)
    if cfg.soil.kind != "fe":
        raise ValueError(f"soil.kind = {cfg.soil.kind!r} has no soil matrices to build")
    soil = cfg.soil
    dim = soil.dimension

    def report(message: str, fraction: float) -> None:
        check_stop()  # a safe point for a stop signal (design §9.3)
        if progress is not None:
            progress(message, fraction)

    report("meshing the soil block", 0.0)
    grid = grid_lines(cfg)
    mesh = MeshHex.init_tensor(*grid) if dim == 3 else MeshQuad.init_tensor(*grid)
    coords = np.ascontiguousarray(mesh.p.T)
    node_grid = np.column_stack([np.searchsorted(g, c) for g, c in zip(grid, coords.T,
                                                                        strict=True)])
    lam, mu, rho = _element_materials(cfg, coords[mesh.t].mean(axis=0))

    report("assembling stiffness and mass", 0.2)
    basis = Basis(mesh, ElementHex1() if dim == 3 else ElementQuad1(), intorder=3)
    thickness = soil.width if dim == 2 else 1.0
    k_full, m_full = assemble(basis, lam, mu, rho, soil.mass == "lumped", thickness)

    report("applying the boundary conditions", 0.8)
    p, free_dofs = _expansion(cfg, node_grid, grid)
    k_bnd, c_bnd = _lateral_springs_dashpots(cfg, coords, node_grid, grid, mesh.t,
                                             lam, mu, rho, thickness)
    pt = p.T.tocsr()
    stiffness = (k_full + sp.diags_array(k_bnd)) if k_bnd is not None else k_full
    fe = SoilFE(
        dimension=dim, mesh=mesh, node_coords=coords, grid=grid, node_grid=node_grid,
        length=soil.length, width=soil.width, depth=soil.depth,
        element_lambda=lam, element_mu=mu, element_density=rho,
        K=symmetric(pt @ stiffness @ p), M=symmetric(pt @ m_full @ p),
        C_boundary=(symmetric(pt @ sp.diags_array(c_bnd) @ p) if c_bnd is not None
                    else sp.csr_array((p.shape[1], p.shape[1]))),
        P=p, K_full=k_full, M_full=m_full,
        x_influence=(free_dofs % dim == 0).astype(float),
    )
    report("soil assembled", 1.0)
    return fe


def grid_lines(cfg: SystemConfig) -> tuple[np.ndarray, ...]:
    """Grid lines ``(x, y, z)`` (3-D) or ``(x, z)`` (2-D) of the soil mesh (design §2.1).

    Required lines: block faces, layer interfaces, platform edges and bottoms; between them,
    uniform subdivision with every element edge ``≤ soil.element_size``.
    """
    soil = cfg.soil
    h = soil.element_size
    x_req = [0.0, soil.length]
    y_req = [0.0, soil.width]
    z_req = [0.0, soil.depth, *(soil.depth - np.cumsum([la.thickness for la in soil.layers]))]
    for p in cfg.platforms:
        x_req += [p.x - p.length / 2, p.x + p.length / 2]
        y = _platform_y(p, soil.width)
        y_req += [y - p.width / 2, y + p.width / 2]
        z_req.append(soil.depth - p.thickness)
    tol = _tolerance(soil.length, soil.width, soil.depth)
    x = _subdivide(x_req, soil.length, h, tol, "x")
    z = _subdivide(z_req, soil.depth, h, tol, "z")
    if soil.dimension == 2:
        return x, z
    return x, _subdivide(y_req, soil.width, h, tol, "y"), z


def _subdivide(required: list[float], extent: float, h: float, tol: float,
               axis: str) -> np.ndarray:
    req = np.sort(np.asarray(required, dtype=float))
    if req[0] < -tol or req[-1] > extent + tol:
        raise ValueError(f"a required {axis} grid line lies outside the block [0, {extent:g}]")
    req = np.clip(req, 0.0, extent)
    keep = np.r_[True, np.diff(req) > tol]
    req = req[keep]
    req[-1] = extent
    pieces = [np.linspace(a, b, max(1, ceil((b - a) / h - 1e-9)), endpoint=False)
              for a, b in pairwise(req)]
    return np.r_[np.concatenate(pieces), extent]


def _element_materials(cfg: SystemConfig, centroid: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Element-wise ``(λ, G, ρ)``: layer by centroid depth, platform material inside platforms."""
    soil = cfg.soil
    below = soil.depth - centroid[:, -1]
    bottoms = np.cumsum([la.thickness for la in soil.layers])
    layer = np.minimum(np.searchsorted(bottoms, below), len(soil.layers) - 1)
    props = np.array([(*lame(la.youngs_modulus, la.poisson_ratio), la.density)
                      for la in soil.layers])[layer]
    for p in cfg.platforms:
        inside = (np.abs(centroid[:, 0] - p.x) < p.length / 2) & (below < p.thickness)
        if soil.dimension == 3:
            inside &= np.abs(centroid[:, 1] - _platform_y(p, soil.width)) < p.width / 2
        props[inside] = (*lame(p.youngs_modulus, p.poisson_ratio), p.density)
    return props[:, 0].copy(), props[:, 1].copy(), props[:, 2].copy()


def _lateral_nodes(node_grid: np.ndarray, grid: tuple[np.ndarray, ...]) -> np.ndarray:
    """Mask of nodes on the lateral faces (x = 0, L and, in 3-D, y = 0, W)."""
    mask = np.zeros(node_grid.shape[0], dtype=bool)
    for axis in range(len(grid) - 1):
        mask |= (node_grid[:, axis] == 0) | (node_grid[:, axis] == grid[axis].size - 1)
    return mask


def _expansion(cfg: SystemConfig, node_grid: np.ndarray,
               grid: tuple[np.ndarray, ...]) -> tuple[sp.csr_array, np.ndarray]:
    """``P`` (``n_nodes·dim × n_free``) and the nodal DOF that each free DOF stands for.

    Fixed bottom; lateral ``fixed`` (all DOFs) or ``tied`` (periodic: a node on the far face
    x = L or y = W takes the DOFs of its twin on x = 0 or y = 0).
    """
    dim = len(grid)
    n_nodes = node_grid.shape[0]
    shape = tuple(g.size for g in grid)
    fixed = node_grid[:, -1] == 0
    boundary = cfg.soil.lateral_boundary
    if boundary == "fixed":
        fixed |= _lateral_nodes(node_grid, grid)
    master = np.arange(n_nodes)
    if boundary == "tied":
        lookup = np.empty(shape, dtype=np.int64)
        lookup[tuple(node_grid.T)] = np.arange(n_nodes)
        wrapped = node_grid.copy()
        for axis in range(dim - 1):
            wrapped[:, axis] %= shape[axis] - 1
        master = lookup[tuple(wrapped.T)]
    return expansion_of(master, fixed, dim)


def _lateral_springs_dashpots(
    cfg: SystemConfig, coords: np.ndarray, node_grid: np.ndarray, grid: tuple[np.ndarray, ...],
    elements: np.ndarray, lam: np.ndarray, mu: np.ndarray, rho: np.ndarray, thickness: float,
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Diagonals (all nodal DOFs) of the lateral springs and dashpots, or ``None``.

    Lysmer dashpots ``C = ρ c_p A`` (normal), ``ρ c_s A`` (tangential) and, for
    ``viscoelastic``, springs ``K = a_N G/R A``, ``a_T G/R A`` (design §2.1). Each lateral face
    element gives a quarter (3-D) or half (2-D) of its face area, with its own material, to
    each of its face nodes; edge nodes collect the contributions of both faces.
    """
    boundary = cfg.soil.lateral_boundary
    if boundary not in ("viscous", "viscoelastic"):
        return None, None
    dim = len(grid)
    n_nodes = coords.shape[0]
    cs = np.sqrt(mu / rho)
    cp = np.sqrt((lam + 2 * mu) / rho)
    centre = _platform_centre(cfg)
    distance = np.linalg.norm(coords - centre, axis=1)
    c_diag = np.zeros(n_nodes * dim)
    k_diag = np.zeros(n_nodes * dim)
    el_lower = node_grid[elements].min(axis=0)  # (n_elems, dim) grid index of lower corner
    extents = np.column_stack([np.diff(g)[el_lower[:, a]] for a, g in enumerate(grid)])
    for axis in range(dim - 1):
        for side in (0, grid[axis].size - 1):
            on_face = el_lower[:, axis] == (0 if side == 0 else side - 1)
            area = np.prod(np.delete(extents[on_face], axis, axis=1), axis=1) * thickness
            local = elements[:, on_face]
            at_face = node_grid[local, axis] == side  # (n_loc, n_face_elems)
            share = np.broadcast_to(area / at_face.sum(axis=0), at_face.shape)[at_face]
            face_el = np.broadcast_to(np.flatnonzero(on_face), at_face.shape)[at_face]
            # tributary[node, element]: the part of the element's face area given to the node
            tributary = sp.csr_array((share, (local[at_face], face_el)),
                                     shape=(n_nodes, elements.shape[1]))
            tangential = [a for a in range(dim) if a != axis]
            c_diag[axis::dim] += tributary @ (rho * cp)
            for t in tangential:
                c_diag[t::dim] += tributary @ (rho * cs)
            if boundary == "viscoelastic":
                g_area = tributary @ mu
                face = g_area > 0
                if np.any(distance[face] <= 0):
                    raise ValueError("a boundary node lies at the platforms' centre (R = 0)")
                g_over_r = np.divide(g_area, distance, out=np.zeros(n_nodes), where=face)
                k_diag[axis::dim] += A_NORMAL * g_over_r
                for t in tangential:
                    k_diag[t::dim] += A_TANGENTIAL * g_over_r
    return (k_diag if boundary == "viscoelastic" else None), c_diag


def _platform_centre(cfg: SystemConfig) -> np.ndarray:
    """Mean of the platforms' centroids (block centre without platforms), in node coordinates."""
    soil = cfg.soil
    if cfg.platforms:
        pts = np.array([(p.x, _platform_y(p, soil.width), soil.depth - p.thickness / 2)
                        for p in cfg.platforms]).mean(axis=0)
    else:
        pts = np.array([soil.length / 2, soil.width / 2, soil.depth / 2])
    return pts if soil.dimension == 3 else pts[[0, 2]]
