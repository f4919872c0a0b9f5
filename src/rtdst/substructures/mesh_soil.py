"""Soil D from a mesh: gmsh ``.msh`` (or any file meshio reads), design §2.1.1.

:func:`read_mesh` reads ``[soil.mesh]``: elements (quad4 or tri3 plane strain of thickness
``soil.width`` in 2-D, in the x–y plane with y up; hex8 or tet4 in 3-D) whose physical groups
name their materials, and boundary lines (2-D) or faces (3-D) whose physical groups name
their kind — the block's five: ``free``, ``fixed`` (all DOFs removed), ``tied`` (a node on
the model's far side in x (and y) takes the DOFs of its twin on the near side), ``viscous``
(Lysmer dashpots) and ``viscoelastic`` (dashpots and springs, ``a_N G/R``, ``a_T G/R``). It
assembles elasticity and mass with scikit-fem exactly as the block is assembled
(:func:`~rtdst.substructures.soil_fe.assemble`) and returns the same
:class:`~rtdst.substructures.soil.SoilFE`. On a face of any orientation the dashpots and springs
act along its normal ``n`` and in its plane: ``A ρ (c_p n nᵀ + c_s (I − n nᵀ))``, the block's
diagonal ones on faces normal to an axis.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree
from skfem import (
    Basis,
    ElementHex1,
    ElementQuad1,
    ElementTetP1,
    ElementTriP1,
    MeshHex,
    MeshQuad,
    MeshTet,
    MeshTri,
)

from rtdst.config import SystemConfig
from rtdst.substructures.imported import (
    DENSITY_RANGE,
    SPEED_RANGE,
    SoilImportError,
    platform_node_sets,
)
from rtdst.substructures.soil_fe import (
    A_NORMAL,
    A_TANGENTIAL,
    Progress,
    SoilFE,
    assemble,
    expansion_of,
    lame,
    symmetric,
)

_DOMAIN = {2: {"quad": (MeshQuad, ElementQuad1), "triangle": (MeshTri, ElementTriP1)},
           3: {"hexahedron": (MeshHex, ElementHex1), "tetra": (MeshTet, ElementTetP1)}}
_FACETS = {2: ("line",), 3: ("quad", "triangle")}


def _read(path: str):
    import meshio

    try:
        return meshio.read(path)
    except Exception as error:
        raise SoilImportError(f"soil.mesh.file ({Path(path).name}) cannot be read: "
                              f"{error}") from None


def read_mesh(cfg: SystemConfig, progress: Progress = None) -> SoilFE:
    """The soil of ``[soil.mesh]`` (module docstring) on its free DOFs."""
    spec, soil = cfg.soil.mesh, cfg.soil
    dim = soil.dimension
    where = f"soil.mesh.file ({Path(spec.file).name})"
    report = progress or (lambda message, fraction: None)
    report("reading the soil mesh", 0.0)
    m = _read(spec.file)
    physical = m.cell_data.get("gmsh:physical")
    if physical is None:
        raise SoilImportError(f"{where} has no physical groups (gmsh:physical): name the "
                              "materials and boundaries in gmsh")
    names = {(int(tag), int(gdim)): name for name, (tag, gdim) in
             ((n, v[:2]) for n, v in m.field_data.items())}
    known = sorted(name for (_, gdim), name in names.items() if gdim == dim)
    blocks = [(b.type, b.data, np.asarray(tags)) for b, tags in zip(m.cells, physical,
                                                                     strict=True)]
    kinds = {t for t, _, _ in blocks if t in _DOMAIN[dim]}
    if len(kinds) != 1:
        raise SoilImportError(f"{where}: a {dim}-D soil needs elements of one kind of "
                              f"{', '.join(_DOMAIN[dim])}; found {', '.join(sorted(kinds))}")
    kind = kinds.pop()
    t_all = np.vstack([d for t, d, _ in blocks if t == kind])
    tags = np.concatenate([g for t, _, g in blocks if t == kind])
    group = np.array([names.get((int(g), dim), "") for g in tags], dtype=object)
    for name in spec.materials:
        if name not in known:
            raise SoilImportError(f"{where} has no {dim}-D physical group {name!r} of "
                                  f"soil.mesh.materials (its groups: {', '.join(known)})")
    unnamed = sorted(str(g) for g in set(group) - set(spec.materials))
    if unnamed:
        raise SoilImportError(f"{where}: elements of physical group {unnamed[0] or '(none)'!r}"
                              " have no entry in soil.mesh.materials")
    facet_known = sorted(name for (_, gdim), name in names.items() if gdim == dim - 1)
    for name in spec.boundaries:
        if name not in facet_known:
            raise SoilImportError(f"{where} has no {dim - 1}-D physical group {name!r} of "
                                  f"soil.mesh.boundaries (its groups: "
                                  f"{', '.join(facet_known) or 'none'})")

    used, t = np.unique(t_all, return_inverse=True)
    t = t.reshape(t_all.shape)
    coords = np.ascontiguousarray(m.points[used, :dim], dtype=float)
    renumber = np.full(m.points.shape[0], -1)
    renumber[used] = np.arange(used.size)
    props = {n: (*lame(p.youngs_modulus, p.poisson_ratio), p.density)
             for n, p in spec.materials.items()}
    _check_materials(spec)
    lam, mu, rho = (np.array([props[g][i] for g in group]) for i in range(3))
    mesh_cls, element = _DOMAIN[dim][kind]
    if kind == "hexahedron":
        from skfem.io.meshio import INV_HEX_MAPPING

        t = t[:, INV_HEX_MAPPING[:8]]
    mesh = mesh_cls(coords.T.copy(), t.T.copy())
    report("assembling stiffness and mass", 0.2)
    thickness = soil.width if dim == 2 else 1.0
    basis = Basis(mesh, element(), intorder=3)
    k_full, m_full = assemble(basis, lam, mu, rho, soil.mass == "lumped", thickness)

    facets = {name: _facets_of(blocks, _tag(names, name, dim - 1), dim, renumber)
              for name in spec.boundaries}
    node_groups = {name: np.unique(t[group == name]) for name in spec.materials}
    node_groups.update({name: np.unique(f[f >= 0]) for name, f in facets.items()})
    ids = used + 1
    report("applying the boundary conditions", 0.8)
    P, first = _expansion(coords, facets, spec.boundaries, dim)
    k_bnd, c_bnd = _springs_dashpots(cfg, coords, mesh.t, facets, spec.boundaries, lam, mu,
                                     rho, thickness, ids, node_groups)
    pt = P.T.tocsr()
    stiffness = k_full + k_bnd if k_bnd is not None else k_full
    extent = np.ptp(coords, axis=0)
    fe = SoilFE(
        dimension=dim, node_coords=coords, length=float(extent[0]),
        width=float(extent[1]) if dim == 3 else soil.width, depth=float(extent[-1]),
        K=symmetric(pt @ stiffness @ P), M=symmetric(pt @ m_full @ P),
        C_boundary=(symmetric(pt @ c_bnd @ P) if c_bnd is not None
                    else sp.csr_array((P.shape[1], P.shape[1]))),
        P=P, x_influence=(first % dim == 0).astype(float), K_full=k_full, M_full=m_full,
        mesh=mesh, element_lambda=lam, element_mu=mu, element_density=rho, node_ids=ids,
        node_groups=node_groups,
    )
    fe.platform_nodes = platform_node_sets(fe, cfg)
    report("soil assembled", 1.0)
    return fe


def _tag(names: dict[tuple[int, int], str], name: str, gdim: int) -> int:
    return next(tag for (tag, d), n in names.items() if n == name and d == gdim)


def _facets_of(blocks: list, tag: int, dim: int, renumber: np.ndarray) -> np.ndarray:
    """Node indices ``(facets, nodes)`` of a boundary group (one facet kind)."""
    parts = [(tp, renumber[d[g == tag]]) for tp, d, g in blocks if tp in _FACETS[dim]]
    parts = [(tp, f) for tp, f in parts if f.size]
    if len({tp for tp, _ in parts}) != 1 or any(np.any(f < 0) for _, f in parts):
        raise SoilImportError(f"soil.mesh.boundaries: physical group {tag} must hold facets "
                              f"of one kind ({', '.join(_FACETS[dim])}) of the elements")
    return np.vstack([f for _, f in parts])

def _check_materials(spec) -> None:
    """Densities and shear-wave speeds in soils' SI ranges (a factor 1000 off is refused)."""
    for name, p in spec.materials.items():
        lo, hi = DENSITY_RANGE
        if not lo <= p.density <= hi:
            raise SoilImportError(f"soil.mesh.materials.{name}.density = {p.density:g} kg/m³ is "
                                  f"outside {lo:g}-{hi:g}: is it in t/m³ or g/cm³?")
        vs = float(np.sqrt(lame(p.youngs_modulus, p.poisson_ratio)[1] / p.density))
        lo, hi = SPEED_RANGE
        if not lo <= vs <= hi:
            raise SoilImportError(f"soil.mesh.materials.{name}.youngs_modulus = "
                                  f"{p.youngs_modulus:g} Pa gives a shear-wave speed of "
                                  f"{vs:.3g} m/s, outside {lo:g}-{hi:g} m/s: is it in kPa or "
                                  "MPa?")


def _expansion(coords: np.ndarray, facets: dict[str, np.ndarray], kinds: dict[str, str],
               dim: int) -> tuple[sp.csr_array, np.ndarray]:
    """``P`` and the nodal DOF of each free DOF: fixed faces removed, tied faces paired."""
    n = coords.shape[0]
    fixed = np.zeros(n, dtype=bool)
    tied = np.zeros(n, dtype=bool)
    for name, kind in kinds.items():
        nodes = np.unique(facets[name])
        if kind == "fixed":
            fixed[nodes] = True
        elif kind == "tied":
            tied[nodes] = True
    master = np.arange(n)
    if tied.any():
        tol = 1e-6 * max(float(np.ptp(coords, axis=0).max()), 1.0)
        for axis in range(dim - 1):
            lo, hi = coords[:, axis].min(), coords[:, axis].max()
            near = np.flatnonzero(tied & (np.abs(coords[:, axis] - lo) <= tol))
            far = np.flatnonzero(tied & (np.abs(coords[:, axis] - hi) <= tol))
            if far.size == 0:
                continue
            others = [a for a in range(dim) if a != axis]
            dist, idx = cKDTree(coords[near][:, others]).query(coords[far][:, others])
            if near.size == 0 or np.any(dist > tol):
                raise SoilImportError(f"soil.mesh.boundaries: a tied node at {'xy'[axis]} = "
                                      f"{hi:g} has no twin at {'xy'[axis]} = {lo:g} (the two "
                                      "sides' meshes must match)")
            master[far] = master[near[idx]]
        master = master[master]
    return expansion_of(master, fixed, dim)


def _springs_dashpots(cfg: SystemConfig, coords: np.ndarray, elements: np.ndarray,
                      facets: dict[str, np.ndarray], kinds: dict[str, str], lam: np.ndarray,
                      mu: np.ndarray, rho: np.ndarray, thickness: float, ids: np.ndarray,
                      node_groups: dict[str, np.ndarray]
                      ) -> tuple[sp.csr_array | None, sp.csr_array | None]:
    """Nodal blocks of the viscous/viscoelastic faces' dashpots and springs (or ``None``)."""
    faces = [(facets[n], k) for n, k in kinds.items() if k in ("viscous", "viscoelastic")]
    if not faces:
        return None, None
    n, dim = coords.shape
    owner = _facet_owner(elements, np.vstack([f for f, _ in faces]))
    centre = _centre(cfg, coords, ids, node_groups)
    rows, cols, c_vals, k_vals = [], [], [], []
    start = 0
    for nodes, kind in faces:
        el = owner[start:start + nodes.shape[0]]
        start += nodes.shape[0]
        area, normal = _facet_geometry(coords, nodes, thickness)
        cs = np.sqrt(mu[el] / rho[el])
        cp = np.sqrt((lam[el] + 2 * mu[el]) / rho[el])
        nn = normal[:, :, None] * normal[:, None, :]
        tangent = np.eye(dim) - nn
        share = area / nodes.shape[1]
        c_block = (rho[el] * share)[:, None, None] * (cp[:, None, None] * nn
                                                      + cs[:, None, None] * tangent)
        for j in range(nodes.shape[1]):
            node = nodes[:, j]
            dof_r = node[:, None, None] * dim + np.arange(dim)[None, :, None]
            dof_c = node[:, None, None] * dim + np.arange(dim)[None, None, :]
            rows.append(np.broadcast_to(dof_r, c_block.shape).ravel())
            cols.append(np.broadcast_to(dof_c, c_block.shape).ravel())
            c_vals.append(c_block.ravel())
            if kind == "viscoelastic":
                r = np.linalg.norm(coords[node] - centre, axis=1)
                if np.any(r <= 0):
                    raise SoilImportError("soil.mesh.boundaries: a boundary node lies at the "
                                          "platforms' centre (R = 0)")
                g = mu[el] * share / r
                k_block = g[:, None, None] * (A_NORMAL * nn + A_TANGENTIAL * tangent)
                k_vals.append(k_block.ravel())
            else:
                k_vals.append(np.zeros(c_block.size))
    r_all, c_all = np.concatenate(rows), np.concatenate(cols)
    shape = (n * dim, n * dim)
    c_mat = sp.csr_array(sp.coo_array((np.concatenate(c_vals), (r_all, c_all)), shape=shape))
    k_mat = sp.csr_array(sp.coo_array((np.concatenate(k_vals), (r_all, c_all)), shape=shape))
    k_mat.eliminate_zeros()
    return (k_mat if k_mat.nnz else None), c_mat


def _facet_owner(elements: np.ndarray, facets: np.ndarray) -> np.ndarray:
    """The element each facet belongs to (its nodes all among the element's)."""
    n_el = elements.shape[1]
    incidence = sp.csr_array((np.ones(elements.size), (elements.T.ravel(),
                                                       np.repeat(np.arange(n_el),
                                                                 elements.shape[0]))))
    counts = sp.csr_array(sp.csr_array((np.ones(facets.size), (np.repeat(
        np.arange(facets.shape[0]), facets.shape[1]), facets.ravel())),
        shape=(facets.shape[0], incidence.shape[0])) @ incidence)
    owner = np.full(facets.shape[0], -1)
    coo = sp.coo_array(counts)
    full = coo.data >= facets.shape[1]
    owner[coo.row[full]] = coo.col[full]
    if np.any(owner < 0):
        raise SoilImportError("soil.mesh.boundaries: a boundary facet is not a face of any "
                              "element")
    return owner


def _facet_geometry(coords: np.ndarray, nodes: np.ndarray, thickness: float
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Area (× thickness in 2-D) and unit normal of each facet (a line, triangle or quad)."""
    x = coords[nodes]
    if coords.shape[1] == 2:
        d = x[:, 1] - x[:, 0]
        length = np.linalg.norm(d, axis=1)
        normal = np.column_stack([d[:, 1], -d[:, 0]]) / length[:, None]
        return length * thickness, normal
    if nodes.shape[1] == 3:
        cross = np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]) / 2
    else:
        cross = np.cross(x[:, 2] - x[:, 0], x[:, 3] - x[:, 1]) / 2
    area = np.linalg.norm(cross, axis=1)
    return area, cross / area[:, None]


def _centre(cfg: SystemConfig, coords: np.ndarray, ids: np.ndarray,
            node_groups: dict[str, np.ndarray]) -> np.ndarray:
    """The platforms' mean centroid (their top less half their thickness; the block's
    rule, design §2.1), or the model's bounding-box centre without platforms."""
    from rtdst.substructures.imported import node_set

    if not cfg.platforms:
        return 0.5 * (coords.min(axis=0) + coords.max(axis=0))
    points = []
    for p in cfg.platforms:
        nodes = node_set(coords, ids, p, f"platform {p.name!r} (nodes)", node_groups)
        top = float(coords[nodes, -1].max())
        y = [] if coords.shape[1] == 2 else [
            cfg.soil.width / 2 if p.y is None else p.y]
        points.append([p.x, *y, top - p.thickness / 2])
    return np.mean(points, axis=0)
