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

from collections.abc import Callable
from dataclasses import dataclass
from itertools import pairwise
from math import ceil

import numpy as np
import scipy.sparse as sp
from skfem import Basis, ElementHex1, ElementQuad1, Mesh, MeshHex, MeshQuad

from rtdst.config import Platform, SystemConfig
from rtdst.interrupts import check_stop

Progress = Callable[[str, float], None] | None

#: Coefficients of the viscoelastic artificial boundary (design §2.1): normal, tangential.
A_NORMAL = 4.0 / 3.0
A_TANGENTIAL = 2.0 / 3.0


@dataclass
class SoilFE:
    """The assembled soil D on its free DOFs (``u_full = P u``); see the module docstring.

    ``K`` includes the springs of a viscoelastic boundary, ``C_boundary`` its (or the viscous
    boundary's) dashpots. ``K_full`` and ``M_full`` are the unconstrained elastic stiffness and
    mass (no boundary conditions, no springs) on all ``n_nodes * dim`` nodal DOFs. A soil
    imported as matrices (design §2.1.1) has neither, nor a mesh: its nodal mass rows are those
    of ``M`` shared equally among the nodes of a tied equation.
    """

    dimension: int
    node_coords: np.ndarray
    length: float
    width: float
    depth: float
    K: sp.csr_array
    M: sp.csr_array
    C_boundary: sp.csr_array
    P: sp.csr_array
    x_influence: np.ndarray
    K_full: sp.csr_array | None = None
    M_full: sp.csr_array | None = None
    mesh: Mesh | None = None
    grid: tuple[np.ndarray, ...] | None = None
    node_grid: np.ndarray | None = None
    element_lambda: np.ndarray | None = None
    element_mu: np.ndarray | None = None
    element_density: np.ndarray | None = None
    #: the imported model's node numbers (``None``: the built-in block, numbered from 0)
    node_ids: np.ndarray | None = None
    #: a mesh's physical groups: the nodes of each (design §2.1.1)
    node_groups: dict[str, np.ndarray] | None = None

    @property
    def n_dofs(self) -> int:
        """Number of free DOFs."""
        return self.P.shape[1]

    @property
    def n_nodes(self) -> int:
        return self.node_coords.shape[0]

    @property
    def total_x_mass(self) -> float:
        """``r_xᵀ M r_x``: the mass moving with a unit rigid ``x`` translation (paper Eq. 3)."""
        r = self.x_influence
        return float(r @ (self.M @ r))

    def expand(self, u: np.ndarray) -> np.ndarray:
        """Nodal displacements ``(n_nodes, dim[, m])`` of free-DOF vector(s) ``u``."""
        full = self.P @ u
        return full.reshape((self.n_nodes, self.dimension, *np.shape(u)[1:]))

    def nodal_load_matrix(self, weights: np.ndarray) -> np.ndarray:
        """``Pᵀ M_full R`` (``n_dofs × k``); ``R`` puts ``weights[node]`` on each node's x DOF.

        The earthquake load of ``k`` ground-acceleration groups ``g(t)`` is ``F = −(this) g``
        (design §2.6, paper Eq. 13).
        """
        weights = np.asarray(weights, dtype=float)
        if self.M_full is None:
            w = weights.reshape(self.n_nodes, -1)
            rw = np.zeros((self.n_nodes * self.dimension, w.shape[1]))
            rw[0::self.dimension] = w
            out = self.M @ (self._share()[:, None] * (self.P.T @ rw))
            return np.asarray(out).reshape(self.n_dofs, *weights.shape[1:])
        mr = self.M_full[:, 0::self.dimension] @ weights
        return np.asarray(self.P.T @ mr)

    def mass_x_rows(self, phi: np.ndarray) -> np.ndarray:
        """Rows of ``M_full P Φ`` at each node's x DOF (``n_nodes × m``).

        ``nodal_load_matrix(w).T @ Φ == w.T @ mass_x_rows(Φ)`` for any weights ``w``, so modal
        loads can be cached per node.
        """
        if self.M_full is None:
            mphi = self.M @ phi
            share = self._share().reshape(-1, *([1] * (np.ndim(phi) - 1)))
            return np.asarray(self.P @ (share * mphi))[0::self.dimension]
        return np.asarray(self.M_full @ (self.P @ phi))[0::self.dimension]

    def _share(self) -> np.ndarray:
        """``1 / (nodal DOFs of each free DOF)``: a tied equation's mass split among its nodes."""
        return 1.0 / np.asarray(self.P.sum(axis=0)).ravel()

    def top_nodes_of(self, platform: Platform) -> np.ndarray:
        """Node indices on the top surface of ``platform`` (``z = H``, footprint incl. edges).

        A platform given by its node set (an imported soil, design §2.1.1): the set's nodes at
        its highest level.
        """
        if platform.nodes is not None:
            from rtdst.substructures.imported import platform_top_nodes

            return platform_top_nodes(self, platform)
        tol = _tolerance(self.length, self.width, self.depth)
        xyz = self.node_coords
        mask = np.abs(xyz[:, -1] - self.depth) <= tol
        mask &= np.abs(xyz[:, 0] - platform.x) <= platform.length / 2 + tol
        if self.dimension == 3:
            mask &= np.abs(xyz[:, 1] - _platform_y(platform, self.width)) \
                <= platform.width / 2 + tol
        return np.flatnonzero(mask)


def build_soil(cfg: SystemConfig, progress: Progress = None) -> SoilFE:
    """Mesh and assemble the soil D of ``cfg`` (design §2.1); ``progress(message, fraction)``.

    ``soil.kind = "matrices"`` reads the matrices instead (design §2.1.1).
    """
    if cfg.soil.kind == "matrices":
        from rtdst.substructures.imported import read_matrices

        return read_matrices(cfg, progress)
    if cfg.soil.kind == "mesh":
        from rtdst.substructures.mesh_soil import read_mesh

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
    k_full, m_full = _assemble(basis, lam, mu, rho, soil.mass == "lumped", thickness)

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
        K=_symmetric(pt @ stiffness @ p), M=_symmetric(pt @ m_full @ p),
        C_boundary=(_symmetric(pt @ sp.diags_array(c_bnd) @ p) if c_bnd is not None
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


def lame(youngs_modulus: float, poisson_ratio: float) -> tuple[float, float]:
    """Lamé constants ``(λ, G)`` of an isotropic material (also plane strain)."""
    e, nu = youngs_modulus, poisson_ratio
    return e * nu / ((1 + nu) * (1 - 2 * nu)), e / (2 * (1 + nu))


def _tolerance(*sizes: float) -> float:
    return 1e-9 * max(sizes)


def _platform_y(platform: Platform, width: float) -> float:
    return width / 2 if platform.y is None else platform.y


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


def _assemble(basis: Basis, lam: np.ndarray, mu: np.ndarray, rho: np.ndarray, lumped: bool,
              thickness: float) -> tuple[sp.csr_array, sp.csr_array]:
    """Elasticity stiffness and mass on all nodal DOFs, vectorised over elements.

    Uses scikit-fem's shape-function gradients and quadrature (2 Gauss points per direction,
    exact on the rectangular elements); the element matrices are
    ``K_e[ia, jb] = ∫ λ ∂_a N_i ∂_b N_j + G (∂_b N_i ∂_a N_j + δ_ab ∇N_i·∇N_j)`` and
    ``M_e[ia, jb] = δ_ab ∫ ρ N_i N_j`` (row sums when lumped).
    """
    dim = basis.mesh.dim()
    nodes = basis.element_dofs  # (n_loc, n_elems) node indices (scalar element)
    n_loc, n_el = nodes.shape
    dx = basis.dx * thickness  # (n_elems, n_qp)
    grads = np.stack([basis.basis[i][0].grad for i in range(n_loc)])  # (loc, dim, el, qp)
    values = np.stack([np.asarray(basis.basis[i][0]) for i in range(n_loc)])  # (loc, el, qp)

    h = np.einsum("eq,iaeq,jbeq->eiajb", dx, grads, grads, optimize=True)
    eye = np.eye(dim)
    lap = np.einsum("eiaja->eij", h)
    ke = (lam[:, None, None, None, None] * h
          + mu[:, None, None, None, None]
          * (h.transpose(0, 1, 4, 3, 2) + lap[:, :, None, :, None] * eye[None, None, :, None, :]))
    ke = 0.5 * (ke + ke.transpose(0, 3, 4, 1, 2))  # exactly symmetric before summation
    n_full = basis.mesh.nvertices * dim
    n_ed = n_loc * dim
    dofs = (nodes.T[:, :, None] * dim + np.arange(dim)).reshape(n_el, n_ed).astype(np.int32)
    rows = np.broadcast_to(dofs[:, :, None], (n_el, n_ed, n_ed)).ravel()
    cols = np.broadcast_to(dofs[:, None, :], (n_el, n_ed, n_ed)).ravel()
    k = sp.csr_array(sp.coo_array((ke.ravel(), (rows, cols)), shape=(n_full, n_full)))

    if lumped:
        lumps = rho[:, None] * np.einsum("eq,ieq->ei", dx, values)  # ∫ρ N_i (Σ_j N_j = 1)
        diag = np.bincount(nodes.T.ravel(), lumps.ravel(), minlength=basis.mesh.nvertices)
        m = sp.diags_array(np.repeat(diag, dim)).tocsr()
    else:
        me = rho[:, None, None] * np.einsum("eq,ieq,jeq->eij", dx, values, values)
        me_full = me[:, :, None, :, None] * eye[None, None, :, None, :]
        m = sp.csr_array(sp.coo_array((me_full.ravel(), (rows, cols)), shape=(n_full, n_full)))
    return k, m


def _symmetric(a: sp.sparray) -> sp.csr_array:
    """``(A + Aᵀ)/2`` as CSR: removes the round-off asymmetry of ``Pᵀ A P``."""
    return sp.csr_array((a + a.T) * 0.5)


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


def expansion_of(master: np.ndarray, fixed: np.ndarray, dim: int
                 ) -> tuple[sp.csr_array, np.ndarray]:
    """``P`` and the free nodal DOFs when node ``i`` takes the DOFs of node ``master[i]``
    (itself unless tied) and the ``fixed`` nodes have none."""
    n_nodes = master.size
    master_dof = (master[:, None] * dim + np.arange(dim)).ravel()
    active = np.repeat(~fixed, dim)
    free = np.unique(master_dof[active])
    rows = np.flatnonzero(active)
    cols = np.searchsorted(free, master_dof[active])
    p = sp.csr_array((np.ones(rows.size), (rows, cols)), shape=(n_nodes * dim, free.size))
    return p, free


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
