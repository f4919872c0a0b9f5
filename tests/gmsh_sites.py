"""Soil meshes made with gmsh's Python API for the tests of ``soil.kind = "mesh"``.

:func:`block_msh` meshes the built-in layered block (2-D) as gmsh transfinite quads on the
block's own grid lines (one patch between each pair of required lines), so that a mesh soil
and the block can be compared; :func:`sloping_msh` an irregular site: bedrock sloping across
the model, unstructured triangles.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from rtdst.config import SystemConfig
from rtdst.substructures.soil import grid_lines


def _materials(cfg: SystemConfig) -> dict[str, dict]:
    """The ``[soil.mesh] materials`` of the block's layers and platforms, by group name."""
    out = {f"layer{i + 1}": la.model_dump(exclude={"thickness"})
           for i, la in enumerate(cfg.soil.layers)}
    out |= {p.name: {"youngs_modulus": p.youngs_modulus, "density": p.density,
                     "poisson_ratio": p.poisson_ratio} for p in cfg.platforms}
    return out


def _start(name: str):
    import gmsh

    gmsh.initialize(interruptible=False)
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.model.add(name)
    return gmsh


def block_msh(cfg: SystemConfig, path: Path) -> dict[str, Any]:
    """Write the 2-D block of ``cfg`` as ``path``; returns the ``[soil.mesh]`` and platform
    overrides that read it as the block (materials by layer and platform, fixed bottom,
    the block's lateral boundary on the sides)."""
    soil = cfg.soil
    x, z = grid_lines(cfg)
    bottoms = soil.depth - np.cumsum([la.thickness for la in soil.layers])
    xr = sorted({0.0, soil.length,
                 *[p.x + s * p.length / 2 for p in cfg.platforms for s in (-1, 1)]})
    zr = sorted({0.0, soil.depth, *[b for b in bottoms if b > 1e-9],
                 *[soil.depth - p.thickness for p in cfg.platforms]})
    gmsh = _start("block")
    g = gmsh.model.geo
    pt = {(i, j): g.addPoint(a, b, 0.0) for i, a in enumerate(xr) for j, b in enumerate(zr)}
    hl = {(i, j): g.addLine(pt[i, j], pt[i + 1, j])
          for j in range(len(zr)) for i in range(len(xr) - 1)}
    vl = {(i, j): g.addLine(pt[i, j], pt[i, j + 1])
          for i in range(len(xr)) for j in range(len(zr) - 1)}
    surf = {(i, j): g.addPlaneSurface([g.addCurveLoop(
        [hl[i, j], vl[i + 1, j], -hl[i, j + 1], -vl[i, j]])])
        for i in range(len(xr) - 1) for j in range(len(zr) - 1)}
    g.synchronize()

    def count(grid: np.ndarray, a: float, b: float) -> int:
        return int(np.sum((grid > a + 1e-9) & (grid < b - 1e-9))) + 2

    for (i, _), tag in hl.items():
        gmsh.model.mesh.setTransfiniteCurve(tag, count(x, xr[i], xr[i + 1]))
    for (_, j), tag in vl.items():
        gmsh.model.mesh.setTransfiniteCurve(tag, count(z, zr[j], zr[j + 1]))
    groups: dict[str, list[int]] = {}
    for (i, j), tag in surf.items():
        gmsh.model.mesh.setTransfiniteSurface(tag)
        gmsh.model.mesh.setRecombine(2, tag)
        xc, zc = (xr[i] + xr[i + 1]) / 2, (zr[j] + zr[j + 1]) / 2
        name = f"layer{int(np.sum(bottoms > zc)) + 1}"
        for p in cfg.platforms:
            if abs(xc - p.x) < p.length / 2 and zc > soil.depth - p.thickness:
                name = p.name
        groups.setdefault(name, []).append(tag)
    for name, tags in groups.items():
        gmsh.model.addPhysicalGroup(2, tags, name=name)
    n = len(xr) - 1
    gmsh.model.addPhysicalGroup(1, [hl[i, 0] for i in range(n)], name="bottom")
    gmsh.model.addPhysicalGroup(1, [vl[0, j] for j in range(len(zr) - 1)], name="left")
    gmsh.model.addPhysicalGroup(1, [vl[n, j] for j in range(len(zr) - 1)], name="right")
    gmsh.model.mesh.generate(2)
    gmsh.write(str(path))
    gmsh.finalize()
    materials = _materials(cfg)
    side = soil.lateral_boundary
    return {"soil.kind": "mesh",
            "soil.mesh": {"file": str(path), "materials": materials,
                          "boundaries": {"bottom": "fixed", "left": side, "right": side}},
            **{f"platforms[{i}].nodes": {"group": p.name}
               for i, p in enumerate(cfg.platforms)}}


#: the sloping site: 30 m long, surface at z = 15 m, bedrock from z = 5 m (x = 0) to 0 (x = 30)
SLOPE = {"length": 30.0, "top": 15.0, "rock_left": 5.0, "rock_right": 0.0}
SOIL = {"youngs_modulus": 3.0e8, "density": 1900.0, "poisson_ratio": 0.3}


def sloping_msh(cfg: SystemConfig, path: Path, h: float) -> dict[str, Any]:
    """Write the sloping site (:data:`SLOPE`, one soil :data:`SOIL`, ``cfg``'s platforms
    embedded at the surface) meshed with triangles of size ``h``; returns its overrides."""
    length, top = SLOPE["length"], SLOPE["top"]
    gmsh = _start("slope")
    occ = gmsh.model.occ
    corners = [(0.0, SLOPE["rock_left"]), (length, SLOPE["rock_right"]), (length, top),
               (0.0, top)]
    pts = [occ.addPoint(a, b, 0.0) for a, b in corners]
    lines = [occ.addLine(pts[i], pts[(i + 1) % 4]) for i in range(4)]
    soil = occ.addPlaneSurface([occ.addCurveLoop(lines)])
    plates = [occ.addRectangle(p.x - p.length / 2, top - p.thickness, 0.0, p.length,
                               p.thickness) for p in cfg.platforms]
    occ.fragment([(2, soil)], [(2, t) for t in plates])
    occ.synchronize()
    groups: dict[str, list[int]] = {}
    for _, tag in gmsh.model.getEntities(2):
        cx, cz, _ = occ.getCenterOfMass(2, tag)
        name = "soil"
        for p in cfg.platforms:
            if abs(cx - p.x) < p.length / 2 and cz > top - p.thickness:
                name = p.name
        groups.setdefault(name, []).append(tag)
    for name, tags in groups.items():
        gmsh.model.addPhysicalGroup(2, tags, name=name)
    sides: dict[str, list[int]] = {"bottom": [], "left": [], "right": []}
    for _, tag in gmsh.model.getEntities(1):
        cx, cz, _ = occ.getCenterOfMass(1, tag)
        if abs(cx) < 1e-6:
            sides["left"].append(tag)
        elif abs(cx - length) < 1e-6:
            sides["right"].append(tag)
        elif cz < top - 1.0:
            sides["bottom"].append(tag)
    for name, tags in sides.items():
        gmsh.model.addPhysicalGroup(1, tags, name=name)
    gmsh.option.setNumber("Mesh.MeshSizeMax", h)
    gmsh.option.setNumber("Mesh.MeshSizeMin", h / 4)
    gmsh.model.mesh.generate(2)
    gmsh.write(str(path))
    gmsh.finalize()
    materials = {"soil": SOIL} | {p.name: {"youngs_modulus": p.youngs_modulus,
                                           "density": p.density,
                                           "poisson_ratio": p.poisson_ratio}
                                  for p in cfg.platforms}
    return {"soil.kind": "mesh",
            "soil.mesh": {"file": str(path), "materials": materials,
                          "boundaries": {"bottom": "fixed", "left": "viscoelastic",
                                         "right": "viscoelastic"}},
            **{f"platforms[{i}].nodes": {"group": p.name}
               for i, p in enumerate(cfg.platforms)}}


def block_msh_3d(cfg: SystemConfig, path: Path) -> dict[str, Any]:
    """The 3-D block of ``cfg`` as gmsh hexahedra: the 2-D transfinite patches of the (x, z)
    plane extruded along y patch by patch, on the block's own grid lines; returns the
    overrides that read it (the block's lateral boundary on all four sides)."""
    soil = cfg.soil
    x, y, z = grid_lines(cfg)
    bottoms = soil.depth - np.cumsum([la.thickness for la in soil.layers])
    py = [soil.width / 2 if p.y is None else p.y for p in cfg.platforms]
    xr = sorted({0.0, soil.length,
                 *[p.x + s * p.length / 2 for p in cfg.platforms for s in (-1, 1)]})
    yr = sorted({0.0, soil.width,
                 *[c + s * p.width / 2 for p, c in zip(cfg.platforms, py, strict=True)
                   for s in (-1, 1)]})
    zr = sorted({0.0, soil.depth, *[b for b in bottoms if b > 1e-9],
                 *[soil.depth - p.thickness for p in cfg.platforms]})

    def count(grid: np.ndarray, a: float, b: float) -> int:
        return int(np.sum((grid > a + 1e-9) & (grid < b - 1e-9))) + 1

    gmsh = _start("block3d")
    g = gmsh.model.geo
    pt = {(i, j): g.addPoint(a, 0.0, b) for i, a in enumerate(xr) for j, b in enumerate(zr)}
    hl = {(i, j): g.addLine(pt[i, j], pt[i + 1, j])
          for j in range(len(zr)) for i in range(len(xr) - 1)}
    vl = {(i, j): g.addLine(pt[i, j], pt[i, j + 1])
          for i in range(len(xr)) for j in range(len(zr) - 1)}
    for (i, _), tag in hl.items():
        g.mesh.setTransfiniteCurve(tag, count(x, xr[i], xr[i + 1]) + 1)
    for (_, j), tag in vl.items():
        g.mesh.setTransfiniteCurve(tag, count(z, zr[j], zr[j + 1]) + 1)
    groups: dict[str, list[int]] = {}
    sides: dict[str, list[int]] = {k: [] for k in ("bottom", "left", "right", "front", "back")}
    nx, nz = len(xr) - 1, len(zr) - 1
    for i in range(nx):
        for j in range(nz):
            face = g.addPlaneSurface([g.addCurveLoop(
                [hl[i, j], vl[i + 1, j], -hl[i, j + 1], -vl[i, j]])])
            g.mesh.setTransfiniteSurface(face)
            g.mesh.setRecombine(2, face)
            sides["front"].append(face)
            for k in range(len(yr) - 1):
                out = g.extrude([(2, face)], 0.0, yr[k + 1] - yr[k], 0.0,
                                numElements=[count(y, yr[k], yr[k + 1])], recombine=True)
                face = out[0][1]
                xc, yc, zc = ((xr[i] + xr[i + 1]) / 2, (yr[k] + yr[k + 1]) / 2,
                              (zr[j] + zr[j + 1]) / 2)
                name = f"layer{int(np.sum(bottoms > zc)) + 1}"
                for p, c in zip(cfg.platforms, py, strict=True):
                    if (abs(xc - p.x) < p.length / 2 and abs(yc - c) < p.width / 2
                            and zc > soil.depth - p.thickness):
                        name = p.name
                groups.setdefault(name, []).append(out[1][1])
                if j == 0:
                    sides["bottom"].append(out[2][1])
                if i == nx - 1:
                    sides["right"].append(out[3][1])
                if i == 0:
                    sides["left"].append(out[5][1])
            sides["back"].append(face)
    g.synchronize()
    for name, tags in groups.items():
        gmsh.model.addPhysicalGroup(3, tags, name=name)
    for name, tags in sides.items():
        gmsh.model.addPhysicalGroup(2, tags, name=name)
    gmsh.model.mesh.generate(3)
    gmsh.write(str(path))
    gmsh.finalize()
    materials = _materials(cfg)
    side = soil.lateral_boundary
    boundaries = {"bottom": "fixed"} | {k: side for k in ("left", "right", "front", "back")}
    return {"soil.kind": "mesh",
            "soil.mesh": {"file": str(path), "materials": materials, "boundaries": boundaries},
            **{f"platforms[{i}].nodes": {"group": p.name}
               for i, p in enumerate(cfg.platforms)}}
