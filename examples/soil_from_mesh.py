"""An irregular site from gmsh: sloping bedrock and a basement pit beside a platform.

The paper's two buildings stand on a 40 m long 2-D site (design §2.1.1): clay over sand,
the bedrock (the fixed bottom) sloping from 3 m above the datum at x = 0 to 0 at x = 40 m,
and a 4 m wide, 3 m deep open pit 1.4 m beside platform P2. gmsh's Python API draws and
meshes it (triangles); the physical groups name the materials and the boundaries, and the
TOML gives their properties. rtdst reduces it by the branch mode method and simulates it;
the first soil frequency is printed beside the 1-D shear columns f = Vs/(4H) of the deep
and shallow ends.

    python examples/soil_from_mesh.py [output folder]

Needs gmsh (``pip install gmsh``) to make the mesh; reading one needs only meshio.
``RTDST_EXAMPLE_QUICK=1`` meshes at 2 m and runs 4 s of record.
"""

import os
import sys
from pathlib import Path

import gmsh
import numpy as np

import rtdst
from rtdst.config import SystemConfig, with_overrides
from rtdst.results import peaks

QUICK = os.environ.get("RTDST_EXAMPLE_QUICK") == "1"
OUT = Path(sys.argv[1] if len(sys.argv) > 1 else "soil_from_mesh")
LENGTH, TOP, INTERFACE = 40.0, 15.0, 11.0
ROCK = (3.0, 0.0)                         # bedrock height at x = 0 and x = LENGTH, m
PIT = (21.5, 25.5, 3.0)                   # x from, x to, depth, m
PLATFORMS = {"P1": 12.0, "P2": 18.0}      # 2.2 m wide, 0.4 m thick (the paper's)
CLAY = {"youngs_modulus": 2.1e8, "density": 1730.0, "poisson_ratio": 0.3}
SAND = {"youngs_modulus": 3.6e8, "density": 1950.0, "poisson_ratio": 0.3}


def make_mesh(path: Path, h: float) -> None:
    """Draw the site with OpenCASCADE, name its parts, mesh it with triangles of size h."""
    gmsh.initialize(interruptible=False)
    gmsh.option.setNumber("General.Terminal", 0)
    occ = gmsh.model.occ
    corners = [(0.0, ROCK[0]), (LENGTH, ROCK[1]), (LENGTH, TOP), (0.0, TOP)]
    pts = [occ.addPoint(x, z, 0.0) for x, z in corners]
    site = occ.addPlaneSurface([occ.addCurveLoop(
        [occ.addLine(pts[i], pts[(i + 1) % 4]) for i in range(4)])])
    pit = occ.addRectangle(PIT[0], TOP - PIT[2], 0.0, PIT[1] - PIT[0], PIT[2])
    (site_cut, _) = occ.cut([(2, site)], [(2, pit)])
    tools = [occ.addRectangle(0.0, INTERFACE, 0.0, LENGTH, TOP - INTERFACE)]
    tools += [occ.addRectangle(x - 1.1, TOP - 0.4, 0.0, 2.2, 0.4) for x in PLATFORMS.values()]
    occ.fragment(site_cut, [(2, t) for t in tools])
    occ.synchronize()
    groups: dict[str, list[int]] = {}
    for _, tag in gmsh.model.getEntities(2):
        x, z, _ = occ.getCenterOfMass(2, tag)
        inside_pit = PIT[0] < x < PIT[1] and z > TOP - PIT[2]
        if inside_pit or z > TOP:
            gmsh.model.removeEntities([(2, tag)], recursive=False)
            continue
        name = next((n for n, px in PLATFORMS.items() if abs(x - px) < 1.1 and z > TOP - 0.4),
                    "clay" if z > INTERFACE else "sand")
        groups.setdefault(name, []).append(tag)
    for name, tags in groups.items():
        gmsh.model.addPhysicalGroup(2, tags, name=name)
    sides: dict[str, list[int]] = {"bottom": [], "left": [], "right": []}
    for _, tag in gmsh.model.getEntities(1):
        x, z, _ = occ.getCenterOfMass(1, tag)
        if abs(x) < 1e-6:
            sides["left"].append(tag)
        elif abs(x - LENGTH) < 1e-6:
            sides["right"].append(tag)
        elif z < INTERFACE - 1.0:                      # the bedrock line
            sides["bottom"].append(tag)
    for name, tags in sides.items():
        gmsh.model.addPhysicalGroup(1, tags, name=name)
    gmsh.option.setNumber("Mesh.MeshSizeMax", h)
    gmsh.model.mesh.generate(2)
    gmsh.write(str(path))
    gmsh.finalize()


def site_config(mesh: Path) -> SystemConfig:
    """The paper's system with this soil: materials and boundaries by physical group."""
    plate = {"youngs_modulus": 3.5e10, "density": 2650.0, "poisson_ratio": 0.2}
    soil = {"kind": "mesh", "dimension": 2, "width": 15.0,
            "mesh": {"file": str(mesh.resolve()),
                     "materials": {"clay": CLAY, "sand": SAND, "P1": plate, "P2": plate},
                     "boundaries": {"bottom": "fixed", "left": "viscoelastic",
                                    "right": "viscoelastic"}}}
    platforms = [{"name": n, "x": x, "nodes": {"group": n}} for n, x in PLATFORMS.items()]
    updates = {"title": "paper buildings on a sloping site with a pit", "soil": soil,
               "platforms": platforms}
    if QUICK:
        updates["ground_motion.duration"] = 4.0
    return with_overrides(rtdst.paper_config(), updates)


OUT.mkdir(parents=True, exist_ok=True)
mesh = OUT / "site.msh"
make_mesh(mesh, 2.0 if QUICK else 1.0)
cfg = site_config(mesh)
model = rtdst.build(cfg)
red = model.reduction
f1 = float(red.frequencies_hz[~red.is_static].min())
vs = np.sqrt(CLAY["youngs_modulus"] / (2 * 1.3) / CLAY["density"]), np.sqrt(
    SAND["youngs_modulus"] / (2 * 1.3) / SAND["density"])
print(f"{red.n_dofs} soil DOFs, {red.n_modes} kept modes; first soil frequency {f1:.3f} Hz")
for end, rock in zip(("shallow (x = 0)", "deep (x = 40 m)"), ROCK, strict=True):
    clay, sand = TOP - INTERFACE, INTERFACE - rock
    vs_mean = (clay + sand) / (clay / vs[0] + sand / vs[1])  # travel-time average
    print(f"  1-D shear column at the {end} end: H = {clay + sand:g} m, "
          f"f = Vs/(4H) = {vs_mean / (4 * (clay + sand)):.3f} Hz")
for name, p in peaks(rtdst.simulate(model)).items():
    print(f"{name}: top displacement {1e3 * p['top_displacement']:.2f} mm, "
          f"base shear {1e-3 * p['base_shear']:.1f} kN")
