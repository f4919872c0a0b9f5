"""The soil D on its free DOFs, whatever built it (design §2.1, §2.1.1): the container
:class:`SoilFE` and the finite-element primitives the built-in block (:mod:`~rtdst.
substructures.soil`), a gmsh mesh (:mod:`~rtdst.substructures.mesh_soil`) and imported
matrices (:mod:`~rtdst.substructures.imported`) share. It imports none of them.

Nodal DOF ordering is node-major: ``dof = node * dim + component`` with components
``(x, y, z)`` in 3-D and ``(x, z)`` in 2-D.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from skfem import Basis, Mesh

from rtdst.config import Platform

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
    #: top nodes of the platforms given by node sets, resolved when the soil is read
    platform_nodes: dict[str, np.ndarray] | None = None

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
            if self.platform_nodes is None or platform.name not in self.platform_nodes:
                raise ValueError(f"platform {platform.name!r} is given by a node set that this "
                                 "soil did not resolve when it was read")
            return self.platform_nodes[platform.name]
        tol = _tolerance(self.length, self.width, self.depth)
        xyz = self.node_coords
        mask = np.abs(xyz[:, -1] - self.depth) <= tol
        mask &= np.abs(xyz[:, 0] - platform.x) <= platform.length / 2 + tol
        if self.dimension == 3:
            mask &= np.abs(xyz[:, 1] - _platform_y(platform, self.width)) \
                <= platform.width / 2 + tol
        return np.flatnonzero(mask)


def lame(youngs_modulus: float, poisson_ratio: float) -> tuple[float, float]:
    """Lamé constants ``(λ, G)`` of an isotropic material (also plane strain)."""
    e, nu = youngs_modulus, poisson_ratio
    return e * nu / ((1 + nu) * (1 - 2 * nu)), e / (2 * (1 + nu))


def _tolerance(*sizes: float) -> float:
    return 1e-9 * max(sizes)


def _platform_y(platform: Platform, width: float) -> float:
    return width / 2 if platform.y is None else platform.y


def assemble(basis: Basis, lam: np.ndarray, mu: np.ndarray, rho: np.ndarray, lumped: bool,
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


def symmetric(a: sp.sparray) -> sp.csr_array:
    """``(A + Aᵀ)/2`` as CSR: removes the round-off asymmetry of ``Pᵀ A P``."""
    return sp.csr_array((a + a.T) * 0.5)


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
