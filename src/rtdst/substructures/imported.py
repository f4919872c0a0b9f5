"""Soil D from another program's matrices, and the same files written (design §2.1.1).

:func:`read_matrices` reads ``[soil.matrices]``: the stiffness, mass and (optional) damping in
Matrix Market (``.mtx``) or Harwell–Boeing (``.hb``, ``.rb``, ``.rsa``) form, the nodes'
coordinates (CSV ``node, x, [y,] z``, z up) and the DOF map (CSV ``[equation,] node,
direction``: row i, or equation i, is the matrices' row i). It returns the same
:class:`~rtdst.substructures.soil_fe.SoilFE` as the built-in block, without a mesh, so the
reduction (paper Eq. 1–3) and the rigid-body readout of the platforms (Eq. 4–6, from their
node sets) run unchanged. :func:`write_matrices` writes a soil in these formats, with a
configuration that reads them back.

Every check that fails is one line naming the file or field: sizes, symmetry, a singular or
indefinite matrix, a DOF map that does not match, units off by a factor 1000, a platform node
set that is empty or not at the surface.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import scipy.io as sio
import scipy.sparse as sp
from scipy.spatial import cKDTree

from rtdst.config import Platform, SystemConfig
from rtdst.config.schema import NodeSet, SoilMatrices
from rtdst.substructures.soil_fe import Progress, SoilFE

MATRIX_SUFFIXES = (".mtx", ".hb", ".rb", ".rsa")
_SYMMETRY_RTOL = 1e-8
#: densities (kg/m³) and wave speeds (m/s) a soil model in SI units lies within
DENSITY_RANGE = (100.0, 3.0e4)
SPEED_RANGE = (15.0, 5.0e3)
#: ``√(K_ii/M_ii)·h`` over the shear-wave speed of bilinear elements of size ``h`` (ν ≈ 0.3)
_SPEED_FACTOR = 2.5
_DIRECTIONS = {"x": 0, "ux": 0, "1": 0, "y": 1, "uy": 1, "2": 1, "z": 2, "uz": 2, "3": 2}


class SoilImportError(ValueError):
    """An imported soil model that cannot be used; the message is one line."""


def read_matrix(path: str | Path, what: str) -> sp.csr_array:
    """A sparse matrix from a Matrix Market or Harwell–Boeing file (by its suffix)."""
    path = Path(path)
    suffix = path.suffix.lower()
    try:
        if suffix == ".mtx":
            a = sio.mmread(path)
        elif suffix in (".hb", ".rb", ".rsa"):
            a = sio.hb_read(path)
        else:
            raise SoilImportError(f"{what} ({path.name}): unknown matrix format {suffix!r}; use "
                                  f"{', '.join(MATRIX_SUFFIXES)}")
    except SoilImportError:
        raise
    except Exception as error:
        raise SoilImportError(f"{what} ({path.name}) cannot be read: {error}") from None
    a = sp.csr_array(a, dtype=float)
    if a.shape[0] != a.shape[1]:
        raise SoilImportError(f"{what} ({path.name}) is {a.shape[0]} x {a.shape[1]}, not square")
    if not np.all(np.isfinite(a.data)):
        raise SoilImportError(f"{what} ({path.name}) holds inf or nan entries")
    return a


def write_matrix(path: str | Path, a: sp.sparray) -> None:
    """Write ``a`` as Matrix Market (``.mtx``, symmetric, 17 digits) or Harwell–Boeing."""
    path = Path(path)
    a = sp.csc_array(a)
    if path.suffix.lower() == ".mtx":
        sio.mmwrite(path, a, symmetry="symmetric", precision=17)
    else:
        sio.hb_write(path, a)


def _read_table(path: str | Path, what: str) -> tuple[list[str], list[list[str]]]:
    """Header (lower case) and rows of a small CSV table; ``#`` lines are comments."""
    path = Path(path)
    try:
        with path.open(encoding="utf-8", newline="") as f:
            lines = [ln for ln in f if ln.strip() and not ln.lstrip().startswith("#")]
    except (OSError, UnicodeDecodeError) as error:
        raise SoilImportError(f"{what} ({path.name}) cannot be read: {error}") from None
    rows = [[c.strip() for c in row] for row in csv.reader(lines)]
    if len(rows) < 2:
        raise SoilImportError(f"{what} ({path.name}) needs a header line and at least one row")
    header, body = [c.lower() for c in rows[0]], rows[1:]
    for i, row in enumerate(body):
        if len(row) != len(header):
            raise SoilImportError(f"{what} ({path.name}) row {i + 2} has {len(row)} columns, "
                                  f"the header {len(header)}")
    return header, body


def _read_nodes(path: str, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """Node numbers and coordinates ``(n, dim)``: x first, vertical last."""
    what = "soil.matrices.nodes"
    header, body = _read_table(path, what)
    wanted = ["node", "x", "y", "z"] if dim == 3 else ["node", "x"]
    if header[:len(wanted)] != wanted or len(header) != dim + 1:
        expect = "node, x, y, z" if dim == 3 else "node, x, z (or node, x, y: y up)"
        raise SoilImportError(f"{what} ({Path(path).name}): header {', '.join(header)!r} is not "
                              f"{expect!r} (soil.dimension = {dim})")
    try:
        table = np.array(body, dtype=float)
    except ValueError:
        raise SoilImportError(f"{what} ({Path(path).name}) holds a value that is not a number"
                              ) from None
    ids = table[:, 0]
    if np.any(ids != np.rint(ids)) or np.unique(ids).size != ids.size:
        raise SoilImportError(f"{what} ({Path(path).name}): node numbers must be distinct "
                              "integers")
    return ids.astype(np.int64), np.ascontiguousarray(table[:, 1:])


def _read_dofs(path: str, dim: int, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                              np.ndarray]:
    """``(equation, node index, component)`` of every row of the DOF map."""
    what = "soil.matrices.dofs"
    name = Path(path).name
    header, body = _read_table(path, what)
    if header not in (["node", "direction"], ["equation", "node", "direction"]):
        raise SoilImportError(f"{what} ({name}): header {', '.join(header)!r} is not 'node, "
                              "direction' or 'equation, node, direction'")
    cols = list(zip(*body, strict=True))
    try:
        nodes = np.array(cols[-2], dtype=float)
        equation = (np.array(cols[0], dtype=float) - 1 if len(header) == 3
                    else np.arange(len(body), dtype=float))
    except ValueError:
        raise SoilImportError(f"{what} ({name}) holds a node or equation that is not a number"
                              ) from None
    try:
        component = np.array([_DIRECTIONS[d.lower()] for d in cols[-1]])
    except KeyError as error:
        raise SoilImportError(f"{what} ({name}): unknown direction {error.args[0]!r} (x, y, z, "
                              "UX, UY, UZ or 1, 2, 3)") from None
    if dim == 2:
        component = np.minimum(component, 1)        # in 2-D the second axis is the vertical
    order = np.argsort(ids)
    pos = np.searchsorted(ids, nodes, sorter=order)
    pos = np.minimum(pos, ids.size - 1)
    node = order[pos]
    missing = ids[node] != nodes
    if np.any(missing):
        raise SoilImportError(f"{what} ({name}): node {int(nodes[missing][0])} is not in "
                              "soil.matrices.nodes")
    if np.any(equation < 0) or np.any(equation != np.rint(equation)):
        raise SoilImportError(f"{what} ({name}): equations are integers from 1")
    return equation.astype(np.int64), node, component


def _check_symmetric(a: sp.csr_array, what: str) -> sp.csr_array:
    norm = float(np.sqrt(np.sum(a.data**2)))
    diff = sp.csr_array(a - a.T)
    asym = float(np.sqrt(np.sum(diff.data**2))) / norm if norm > 0 else 0.0
    if asym > _SYMMETRY_RTOL:
        raise SoilImportError(f"{what} is not symmetric (relative asymmetry {asym:.2g}); the "
                              "branch mode method needs a symmetric matrix")
    return sp.csr_array((a + a.T) * 0.5)


def node_set(soil_coords: np.ndarray, ids: np.ndarray | None, platform: Platform,
             where: str, groups: dict[str, np.ndarray] | None = None) -> np.ndarray:
    """Indices of the nodes in ``platform.nodes`` (listed, inside its box or in its group)."""
    ns = platform.nodes
    dim = soil_coords.shape[1]
    mask = np.zeros(soil_coords.shape[0], dtype=bool)
    if ns.nodes:
        numbers = np.asarray(ids if ids is not None else np.arange(soil_coords.shape[0]))
        listed = np.isin(numbers, ns.nodes)
        unknown = sorted(set(ns.nodes) - set(numbers[listed].tolist()))
        if unknown:
            raise SoilImportError(f"{where}: node {unknown[0]} is not a node of the soil model")
        mask |= listed
    if ns.box is not None:
        if len(ns.box) != 2 * dim:
            raise SoilImportError(f"{where}.box has {len(ns.box)} values; a {dim}-D model needs "
                                  f"{2 * dim}")
        tol = 1e-9 * max(float(np.ptp(soil_coords, axis=0).max()), 1.0)
        lo, hi = np.array(ns.box[0::2]), np.array(ns.box[1::2])
        mask |= np.all((soil_coords >= lo - tol) & (soil_coords <= hi + tol), axis=1)
    if ns.group is not None:
        if not groups or ns.group not in groups:
            known = ", ".join(sorted(groups or {})) or "none"
            raise SoilImportError(f"{where}: the mesh has no physical group {ns.group!r} "
                                  f"(it has {known})")
        mask[groups[ns.group]] = True
    found = np.flatnonzero(mask)
    if found.size == 0:
        raise SoilImportError(f"{where}: no node of the soil model is in the node set")
    return found


def platform_top_nodes(soil: SoilFE, platform: Platform) -> np.ndarray:
    """The nodes of ``platform``'s node set at its highest level, checked to be at the surface:
    no node of the model stands above them within their footprint."""
    coords = soil.node_coords
    where = f"platform {platform.name!r} (nodes)"
    nodes = node_set(coords, soil.node_ids, platform, where, soil.node_groups)
    tol = 1e-6 * max(float(np.ptp(coords, axis=0).max()), 1.0)
    top_z = float(coords[nodes, -1].max())
    top = nodes[coords[nodes, -1] >= top_z - tol]
    lo, hi = coords[top, :-1].min(axis=0), coords[top, :-1].max(axis=0)
    over = np.all((coords[:, :-1] >= lo - tol) & (coords[:, :-1] <= hi + tol), axis=1)
    over &= coords[:, -1] > top_z + tol
    if np.any(over):
        k = int(np.flatnonzero(over)[0])
        number = int(soil.node_ids[k]) if soil.node_ids is not None else k
        raise SoilImportError(f"{where}: the platform is not at the surface: "
                              f"node {number} lies {coords[k, -1] - top_z:.3g} m above its top "
                              "within its footprint")
    return top


def read_matrices(cfg: SystemConfig, progress: Progress = None) -> SoilFE:
    """The soil of ``[soil.matrices]`` (module docstring) on its free DOFs."""
    spec = cfg.soil.matrices
    if spec is None:
        raise SoilImportError("soil.kind = 'matrices' needs a [soil.matrices] section")
    dim = cfg.soil.dimension
    report = progress or (lambda message, fraction: None)
    report("reading the soil matrices", 0.0)
    K = read_matrix(spec.stiffness, f"soil.matrices.stiffness ({Path(spec.stiffness).name})")
    M = read_matrix(spec.mass, f"soil.matrices.mass ({Path(spec.mass).name})")
    C = (read_matrix(spec.damping, f"soil.matrices.damping ({Path(spec.damping).name})")
         if spec.damping is not None else None)
    n = K.shape[0]
    for what, a in (("mass", M), ("damping", C)):
        if a is not None and a.shape != K.shape:
            raise SoilImportError(f"soil.matrices.{what} is {a.shape[0]} x {a.shape[1]}, the "
                                  f"stiffness {n} x {n}")
    ids, coords = _read_nodes(spec.nodes, dim)
    equation, node, component = _read_dofs(spec.dofs, dim, ids)
    n_eq = int(equation.max()) + 1
    if n_eq != n or np.unique(equation).size != n:
        raise SoilImportError(
            f"soil.matrices.dofs ({Path(spec.dofs).name}) maps {np.unique(equation).size} "
            f"equations (numbered up to {n_eq}), the matrices have {n} rows: the DOF map "
            "does not match")
    nodal = node * dim + component
    if np.unique(nodal).size != nodal.size:
        raise SoilImportError(f"soil.matrices.dofs ({Path(spec.dofs).name}): a node's direction "
                              "is listed twice")
    report("checking the soil matrices", 0.3)
    K = _check_symmetric(K, f"soil.matrices.stiffness ({Path(spec.stiffness).name})")
    M = _check_symmetric(M, f"soil.matrices.mass ({Path(spec.mass).name})")
    if C is not None:
        C = _check_symmetric(C, f"soil.matrices.damping ({Path(spec.damping).name})")

    keep = np.ones(n, dtype=bool)
    if spec.fixed is not None:
        fixed = node_set(coords, ids, Platform(name="fixed", x=0.0, nodes=spec.fixed),
                         "soil.matrices.fixed")
        keep[np.unique(equation[np.isin(node, fixed)])] = False
        if not keep.any():
            raise SoilImportError("soil.matrices.fixed removes every DOF of the model")
    free = np.flatnonzero(keep)
    if free.size < n:
        K, M = K[free][:, free], M[free][:, free]
        C = C[free][:, free] if C is not None else None
    mapped = keep[equation]
    new_eq = np.cumsum(keep) - 1
    P = sp.csr_array((np.ones(int(mapped.sum())), (nodal[mapped], new_eq[equation[mapped]])),
                     shape=(coords.shape[0] * dim, free.size))
    first = np.full(free.size, -1)
    first[new_eq[equation[mapped]][::-1]] = component[mapped][::-1]
    x_influence = (first == 0).astype(float)
    _check_definite(K, M, P, dim)
    _check_units(cfg, coords, K, M, x_influence)
    report("soil matrices read", 1.0)
    extent = np.ptp(coords, axis=0)
    fe = SoilFE(
        dimension=dim, node_coords=coords, length=float(extent[0]),
        width=float(extent[1]) if dim == 3 else cfg.soil.width, depth=float(extent[-1]),
        K=K, M=M, C_boundary=C if C is not None else sp.csr_array((free.size, free.size)),
        P=P, x_influence=x_influence, node_ids=ids,
    )
    fe.platform_nodes = platform_node_sets(fe, cfg)
    return fe


def platform_node_sets(soil: SoilFE, cfg: SystemConfig) -> dict[str, np.ndarray]:
    """The top nodes of every platform of ``cfg`` given by a node set (checked at once)."""
    return {p.name: platform_top_nodes(soil, p) for p in cfg.platforms if p.nodes is not None}


def _check_definite(K: sp.csr_array, M: sp.csr_array, P: sp.csr_array, dim: int) -> None:
    """Diagonals positive; no rigid translation free of strain energy (a boundary left on)."""
    for what, a in (("stiffness", K), ("mass", M)):
        bad = int(np.sum(a.diagonal() <= 0))
        if bad:
            raise SoilImportError(f"soil.matrices.{what} has {bad} zero or negative diagonal "
                                  "entries: it is not positive definite")
    dk = K.diagonal()
    for c, axis in enumerate("xyz"[:dim] if dim == 3 else "xz"):
        r = np.asarray(P[c::dim].sum(axis=0)).ravel() > 0
        r = r.astype(float)
        if not r.any():
            continue
        energy = float(r @ (K @ r))
        if energy <= 1e-9 * float(r @ (dk * r)):
            raise SoilImportError(
                f"soil.matrices.stiffness is singular: a rigid {axis} translation takes no "
                "force — remove the fixed boundary's DOFs (or name them with "
                "soil.matrices.fixed)")


def _check_units(cfg: SystemConfig, coords: np.ndarray, K: sp.csr_array, M: sp.csr_array,
                 r_x: np.ndarray) -> None:
    """Mass per bounding-box volume and the shear-wave speed ``√(K_ii/M_ii)·h / 2.5``
    (median over DOFs, ``h`` the median node spacing) within soils' ranges in SI: a factor
    1000 on the mass moves the first, on the stiffness the second by 31.6."""
    extent = np.ptp(coords, axis=0)
    volume = float(np.prod(extent)) * (cfg.soil.width if coords.shape[1] == 2 else 1.0)
    density = float(r_x @ (M @ r_x)) / volume if volume > 0 else 0.0
    lo, hi = DENSITY_RANGE
    if not lo <= density <= hi:
        raise SoilImportError(
            f"soil.matrices.mass: {density:.3g} kg of mass per m³ of the model's bounding box, "
            f"outside {lo:g}-{hi:g} kg/m³: the matrices look like another unit system than SI "
            "(mass in tonnes, coordinates in mm?)")
    h = float(np.median(cKDTree(coords).query(coords, k=2)[0][:, 1]))
    ratio = K.diagonal() / M.diagonal()
    speed = float(np.sqrt(np.median(ratio))) * h / _SPEED_FACTOR
    lo, hi = SPEED_RANGE
    if not lo <= speed <= hi:
        raise SoilImportError(
            f"soil.matrices.stiffness: its shear-wave speed is about {speed:.3g} m/s "
            f"(sqrt(K_ii/M_ii) x node spacing / {_SPEED_FACTOR:g}), outside {lo:g}-{hi:g} m/s: "
            "is the stiffness in kN/m or MN/m instead of N/m, or the mass in tonnes?")


def matrix_files(path: str | Path) -> dict[str, Path]:
    """The files :func:`write_matrices` writes for ``path`` (``soil.mtx``: ``soil_mass.mtx``,
    …, ``soil.toml``), by role."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in MATRIX_SUFFIXES:
        raise SoilImportError(f"{path.name}: unknown matrix format {suffix!r}; use "
                              f"{', '.join(MATRIX_SUFFIXES)}")
    stem = path.with_suffix("")
    names = {k: Path(f"{stem}_{k}{suffix}") for k in ("stiffness", "mass", "damping")}
    return {**names, "nodes": Path(f"{stem}_nodes.csv"), "dofs": Path(f"{stem}_dofs.csv"),
            "config": Path(f"{stem}.toml")}


def write_matrices(soil: SoilFE, cfg: SystemConfig, path: str | Path) -> list[Path]:
    """Write ``soil`` (a :class:`~rtdst.substructures.soil_fe.SoilFE`) as ``path``'s format.

    ``soil.mtx`` writes ``soil_stiffness.mtx``, ``soil_mass.mtx``, ``soil_damping.mtx`` (the
    boundary dashpots, if any), ``soil_nodes.csv``, ``soil_dofs.csv`` and ``soil.toml``, the
    configuration with ``soil.kind = "matrices"`` and the platforms as node sets (their top
    nodes) that reads them back; ``soil.hb`` the same in Harwell–Boeing. Returns the files.
    """
    from rtdst.config.loader import dumps_config

    names = matrix_files(path)
    written = []
    write_matrix(names["stiffness"], soil.K)
    write_matrix(names["mass"], soil.M)
    written += [names["stiffness"], names["mass"]]
    has_c = soil.C_boundary.nnz > 0
    if has_c:
        write_matrix(names["damping"], soil.C_boundary)
        written.append(names["damping"])
    dim = soil.dimension
    ids = soil.node_ids if soil.node_ids is not None else np.arange(soil.n_nodes) + 1
    axes = ("x", "y", "z") if dim == 3 else ("x", "z")
    with names["nodes"].open("w", encoding="utf-8", newline="") as f:
        w = csv.writer(f)
        w.writerow(["node", *axes])
        w.writerows([int(i), *map(repr, map(float, c))] for i, c in zip(ids, soil.node_coords,
                                                                         strict=True))
    P = sp.coo_array(soil.P)
    order = np.lexsort((P.row, P.col))
    with names["dofs"].open("w", encoding="utf-8", newline="") as f:
        w = csv.writer(f)
        w.writerow(["equation", "node", "direction"])
        w.writerows([int(e) + 1, int(ids[r // dim]), axes[r % dim]]
                    for r, e in zip(P.row[order], P.col[order], strict=True))
    written += [names["nodes"], names["dofs"]]
    platforms = []
    for p in cfg.platforms:
        top = soil.top_nodes_of(p)
        platforms.append(p.model_copy(update={"nodes": NodeSet(nodes=[int(i) for i in ids[top]])}))
    matrices = SoilMatrices(stiffness=names["stiffness"].name, mass=names["mass"].name,
                            damping=names["damping"].name if has_c else None,
                            nodes=names["nodes"].name, dofs=names["dofs"].name)
    soil_cfg = cfg.soil.model_copy(update={"kind": "matrices", "layers": [],
                                           "matrices": matrices})
    out = cfg.model_copy(update={"soil": soil_cfg, "platforms": platforms})
    toml = names["config"]
    toml.write_text(dumps_config(out), encoding="utf-8")
    written.append(toml)
    return written
