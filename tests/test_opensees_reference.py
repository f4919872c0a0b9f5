"""Independent reference: the same 2-D system, full order, in OpenSees (design §6).

OpenSees builds the soil from the same grid (``quad`` PlaneStrain of thickness W, lumped mass,
``equalDOF`` tied sides, fixed bottom), makes each platform top rigid with stiff
``elasticBeamColumn``s between ndf-3 twins of its top nodes, and stands each building as a
stick of ``twoNodeLink``s (axial and rotation rigid, shear the storey spring) on the twin at
the platform centre. It shares no code with rtdst's solvers, reduction or coupling: only the
node coordinates and element materials of the mesh are read from rtdst.

Known differences, each small for the paper's light buildings: OpenSees' mass-proportional
building damping acts on velocities relative to the bedrock, rtdst's on velocities relative to
the moving base (design §2.3, about 1 % NRMS); the platform top is exactly rigid in OpenSees
and only stiff in rtdst.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from conftest import opensees
from rtdst.config import paper_config, with_overrides

ops = opensees()

RIGID = 5e10  # N/m or N·m/rad: 1e4 × the storey stiffness, far below the 1e12 precision trap


def _config():
    return with_overrides(paper_config(), {
        "soil.dimension": 2,
        "soil.element_size": 2.0,
        "soil.lateral_boundary": "tied",
        "soil.mass": "lumped",
        "ground_motion.excitation": "uniform",
        "analysis.rate_hz": 256.0,         # both integrate the same Newmark scheme
        "buildings[0].role": "numerical",
        "reduction.criterion": "platform",  # the paper's participation alone: 2.8 % (S1)
    })


def _opensees_run(cfg, fe, model, exc, workdir: Path) -> dict[str, np.ndarray]:
    """Top-floor displacement relative to the rocking base, per building, from OpenSees."""
    ops.wipe()
    ops.model("basic", "-ndm", 2, "-ndf", 2)
    xz = fe.node_coords
    tol = 1e-6
    for i, (x, z) in enumerate(xz):
        ops.node(i + 1, float(x), float(z))
        if z < tol:
            ops.fix(i + 1, 1, 1)
    left = np.flatnonzero((xz[:, 0] < tol) & (xz[:, 1] > tol))
    for i in left:
        j = np.flatnonzero((np.abs(xz[:, 0] - fe.length) < tol)
                           & (np.abs(xz[:, 1] - xz[i, 1]) < tol))[0]
        ops.equalDOF(int(i + 1), int(j + 1), 1, 2)
    lam, mu, rho = fe.element_lambda, fe.element_mu, fe.element_density
    materials: dict[tuple[float, float], int] = {}
    quads = []
    for e, nodes in enumerate(fe.mesh.t.T):
        e_mod = float(mu[e] * (3 * lam[e] + 2 * mu[e]) / (lam[e] + mu[e]))
        nu = float(lam[e] / (2 * (lam[e] + mu[e])))
        key = (round(e_mod, 3), round(nu, 9))
        if key not in materials:
            materials[key] = len(materials) + 1
            ops.nDMaterial("ElasticIsotropic", materials[key], e_mod, nu, 0.0)
        p = xz[nodes]
        area2 = np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1])
        order = nodes if area2 > 0 else nodes[::-1]
        ops.element("quad", e + 1, *[int(n + 1) for n in order], fe.width, "PlaneStrain",
                    materials[key], 0.0, float(rho[e]))
        quads.append(e + 1)
    a0, a1 = model.reduction.rayleigh
    ops.region(1, "-eleOnly", *quads, "-rayleigh", a0, a1, 0.0, 0.0)

    ops.model("basic", "-ndm", 2, "-ndf", 3)
    next_node = len(xz) + 1
    next_ele = len(quads) + 1
    ops.geomTransf("Linear", 1)
    ops.uniaxialMaterial("Elastic", 1, RIGID)
    base: dict[str, int] = {}
    for platform in cfg.platforms:
        top = fe.top_nodes_of(platform)
        top = top[np.argsort(xz[top, 0])]
        twins = []
        for n in top:
            ops.node(next_node, float(xz[n, 0]), float(xz[n, 1]))
            ops.equalDOF(int(n + 1), next_node, 1, 2)
            twins.append(next_node)
            if abs(xz[n, 0] - platform.x) < tol:
                base[platform.name] = next_node
            next_node += 1
        for i, j in itertools.pairwise(twins):
            ops.element("elasticBeamColumn", next_ele, i, j, 1.0, 1e12, 1.0, 1)
            next_ele += 1
    top_floor: dict[str, tuple[int, int, float]] = {}
    mat = 2
    region = 2
    for b in model.buildings:
        below = base[b.platform]
        bx, bz = ops.nodeCoord(below)
        floors, links = [], []
        for i in range(b.n):
            ops.node(next_node, bx, bz + float(b.heights[i]))
            ops.mass(next_node, float(b.masses[i]), 0.0, 0.0)
            ops.uniaxialMaterial("Elastic", mat, float(b.k1[i]))
            ops.element("twoNodeLink", next_ele, below, next_node, "-mat", 1, mat, 1,
                        "-dir", 1, 2, 3, "-doRayleigh")
            floors.append(next_node)
            links.append(next_ele)
            below = next_node
            next_node += 1
            next_ele += 1
            mat += 1
        omega = 2 * np.pi / b.fixed_base_periods()[:2]
        c0 = 2 * b.damping_ratio * omega[0] * omega[1] / (omega[0] + omega[1])
        c1 = 2 * b.damping_ratio / (omega[0] + omega[1])
        ops.region(region, "-nodeOnly", *floors, "-rayleigh", c0, 0.0, 0.0, 0.0)
        ops.region(region + 1, "-eleOnly", *links, "-rayleigh", 0.0, c1, 0.0, 0.0)
        region += 2
        top_floor[b.name] = (floors[-1], base[b.platform], float(b.heights[-1]))

    acc = exc.platform[:, 0]
    ops.timeSeries("Path", 1, "-dt", exc.dt, "-values", *acc.tolist())
    ops.pattern("UniformExcitation", 1, 1, "-accel", 1)
    ops.constraints("Transformation")
    ops.numberer("RCM")
    ops.system("BandGeneral")
    ops.algorithm("Linear", "-factorOnce")          # linear system: one factorisation
    ops.integrator("Newmark", 0.5, 0.25)
    ops.analysis("Transient")
    files = {}
    for name, (top, bnode, _) in top_floor.items():   # recorders: one analyze call, no loop
        files[name] = (workdir / f"{name}_top.txt", workdir / f"{name}_base.txt")
        ops.recorder("Node", "-file", str(files[name][0]), "-node", top, "-dof", 1, "disp")
        ops.recorder("Node", "-file", str(files[name][1]), "-node", bnode, "-dof", 1, 3,
                     "disp")
    assert ops.analyze(acc.size - 1, exc.dt) == 0, "OpenSees failed"
    ops.wipe()                                       # closes the recorders
    out = {}
    for name, (_, _, h) in top_floor.items():
        top = np.loadtxt(files[name][0]).reshape(-1)
        base = np.loadtxt(files[name][1]).reshape(-1, 2)
        # a counter-clockwise base rotation θ moves a point h above it by −h θ in x
        out[name] = np.concatenate([[0.0], top - base[:, 0] + h * base[:, 1]])
    return out


def _errors(ours: np.ndarray, ref: np.ndarray) -> tuple[float, float]:
    """(NRMS error, |peak ratio − 1|) of a history against the reference."""
    nrms = float(np.sqrt(np.mean((ours - ref) ** 2) / np.mean(ref**2)))
    return nrms, abs(float(np.abs(ours).max() / np.abs(ref).max()) - 1.0)


@pytest.mark.slow
def test_reduced_branch_model_matches_full_order_opensees(tmp_path: Path):
    """S1/S2 top-floor displacement of rtdst's reduced model (platform criterion, design
    §13.1) against OpenSees' full-order model over the whole El Centro record (0.07 g,
    256 Hz, 2 m mesh): NRMS within 3 %, peaks within 1.5 % (measured 1.0 / 1.5 % NRMS,
    0.06 / 0.2 % peaks for S1 / S2; the known differences above); rtdst's own full-order
    soil has the same NRMS to within 0.01 %, so the reduction adds nothing measurable.
    About 20 s (OpenSees: one analyze call with recorders, the linear system factorised
    once)."""
    from rtdst.substructures.soil import build_soil
    from rtdst.workflow import build, excitation_for, simulate

    cfg = _config()
    model = build(cfg)
    exc = excitation_for(model)
    assert exc.time[-1] > 30.0                                  # the whole record
    reduced = simulate(model, exc)
    full = simulate(build(cfg, "full"), exc)
    reference = _opensees_run(cfg, build_soil(cfg), model, exc, tmp_path)
    for name, ref in reference.items():
        nrms, peak = _errors(reduced[f"{name}_displacement"].values[:, -1], ref)
        nrms_full, _ = _errors(full[f"{name}_displacement"].values[:, -1], ref)
        assert nrms < 0.03, f"{name}: NRMS error {100 * nrms:.2f} %"
        assert peak < 0.015, f"{name}: peak differs by {100 * peak:.2f} %"
        assert abs(nrms - nrms_full) < 0.002, f"{name}: reduced {nrms:.4f}, full {nrms_full:.4f}"
