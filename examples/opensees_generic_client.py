"""OpenSees' ``genericClient`` element with the physical building served by rtdst (design §11.13).

An openseespy model of the paper's platform P1 on the soil carries the physical building S1 as
OpenSees' ``genericClient`` element on the platform's translation, served by ``rtdst lab serve
--lab ideal --no-realtime --channels opensees`` (lockstep: the table steps at each
``commitState``) in its own process on 127.0.0.1. The same OpenSees model with S1 modelled in
OpenSees (storeys as ``Steel01`` springs, its Rayleigh damping as dashpots — the
stiffness-proportional part across each storey, the mass-proportional part from each floor to
the platform, as rtdst's damping acts on velocities relative to the base — masses at the
floors) is the reference. Both run in absolute coordinates (the ground node moves with the
record's displacement, so the table command is the platform's absolute acceleration) and are
driven by the same El Centro record at the paper's PGA; the script prints and returns the
NRMS of the platform's displacement relative to the ground and of S1's base shear (the force
S1 puts on the platform, from the platform's equilibrium: the same formula in both models).

The soil is a spring and dashpot: the platform's area as a rigid circular footing (radius
``r = √(A/π)``) on a half-space of the paper's top soil layer (shear modulus ``G = E/(2(1+ν))``,
``V_s = √(G/ρ)``), the lumped parameters of Gazetas (1991) and Wolf (1994): ``K_x = 8 G r /
(2 − ν)``, ``C_x = 4.6 r² ρ V_s / (2 − ν)``.

    python examples/opensees_generic_client.py                  # 6 s of El Centro
    RTDST_EXAMPLE_QUICK=1 python examples/opensees_generic_client.py   # 2 s
"""

from __future__ import annotations

import math
import os
import select
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from rtdst.config import paper_config
from rtdst.motion.records import elcentro
from rtdst.results.criteria import nrms_error
from rtdst.substructures.building import build_building
from rtdst.units import G as GRAVITY

QUICK = os.environ.get("RTDST_EXAMPLE_QUICK") == "1"


def soil_spring(cfg) -> tuple[float, float]:
    """``(K_x, C_x)`` of the platform P1 on the top soil layer (module docstring)."""
    p, layer = cfg.platforms[0], cfg.soil.layers[0]
    nu, rho = layer.poisson_ratio, layer.density
    g = layer.youngs_modulus / (2.0 * (1.0 + nu))
    r = math.sqrt(p.length * p.width / math.pi)
    return 8.0 * g * r / (2.0 - nu), 4.6 * r**2 * rho * math.sqrt(g / rho) / (2.0 - nu)


def ground_motion(cfg, duration: float, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The record at the paper's PGA, resampled to ``dt``, and its velocity and displacement
    (trapezoidal rule, from rest)."""
    rec = elcentro()
    t = np.arange(round(duration / dt) + 1) * dt
    a = np.interp(t, rec.time, rec.acceleration)
    a *= cfg.ground_motion.pga_g * GRAVITY / np.abs(rec.acceleration).max()
    v = np.concatenate([[0.0], np.cumsum(0.5 * (a[1:] + a[:-1]) * dt)])
    d = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)])
    return a, v, d


def run_opensees(ops, cfg, motion, dt: float, port: int | None) -> dict[str, np.ndarray]:
    """The platform on the soil spring, S1 as a ``genericClient`` at ``port`` (or, ``None``,
    modelled in OpenSees); histories of the platform's displacement relative to the ground and
    of S1's base shear."""
    s1 = build_building(next(b for b in cfg.buildings if b.role == "physical"))
    p = cfg.platforms[0]
    m_p = p.length * p.width * p.thickness * p.density
    k_s, c_s = soil_spring(cfg)
    a_g, v_g, d_g = motion
    ops.wipe()
    ops.model("basic", "-ndm", 1, "-ndf", 1)
    ops.node(1, 0.0)  # the ground, moved by the record
    ops.node(2, 0.0, "-mass", m_p)  # the platform
    ops.fix(1, 1)
    ops.uniaxialMaterial("Elastic", 1, k_s)
    ops.uniaxialMaterial("Viscous", 2, c_s, 1.0)
    ops.element("zeroLength", 1, 1, 2, "-mat", 1, 2, "-dir", 1, 1)
    if port is not None:
        ops.element("genericClient", 2, "-node", 2, "-dof", 1, "-server", port, "127.0.0.1")
    else:
        m, k = s1.masses, s1.k1
        c = s1.damping_matrix  # a0 M + a1 K (Rayleigh, rtdst.substructures.building)
        a1 = -c[0, 1] / k[1]
        a0 = (c[0, 0] - a1 * (k[0] + k[1])) / m[0]
        for i in range(s1.n):  # floors 3…, storeys between consecutive nodes
            ops.node(3 + i, 0.0, "-mass", m[i])
            below = 2 if i == 0 else 2 + i
            ops.uniaxialMaterial("Steel01", 10 + i, s1.fy[i], k[i], s1.alpha)
            ops.uniaxialMaterial("Viscous", 20 + i, a1 * k[i], 1.0)
            ops.uniaxialMaterial("Viscous", 30 + i, a0 * m[i], 1.0)
            ops.element("zeroLength", 10 + i, below, 3 + i, "-mat", 10 + i, 20 + i,
                        "-dir", 1, 1)
            ops.element("zeroLength", 30 + i, 2, 3 + i, "-mat", 30 + i, "-dir", 1)
    for tag, values in ((1, d_g), (2, v_g), (3, a_g)):  # held past the end (rounding of t)
        ops.timeSeries("Path", tag, "-dt", dt, "-values", *values, values[-1])
    ops.pattern("MultipleSupport", 1)
    ops.groundMotion(1, "Plain", "-disp", 1, "-vel", 2, "-accel", 3)
    ops.imposedMotion(1, 1, 1)
    ops.constraints("Transformation")
    ops.numberer("Plain")
    ops.system("FullGeneral")
    ops.algorithm("Linear")
    ops.integrator("Newmark", 0.5, 0.25)
    ops.analysis("Transient")
    n = len(a_g) - 1
    x, shear = np.zeros(n), np.zeros(n)
    for i in range(n):
        if ops.analyze(1, dt) != 0:
            raise RuntimeError(f"OpenSees failed at step {i + 1}")
        rel = ops.nodeDisp(2, 1) - ops.nodeDisp(1, 1)
        soil = k_s * rel + c_s * (ops.nodeVel(2, 1) - ops.nodeVel(1, 1))
        x[i] = rel
        shear[i] = -(m_p * ops.nodeAccel(2, 1) + soil)  # S1's force on the platform
    ops.wipe()  # a genericClient says DIE as it goes
    return {"platform_displacement": x, "base_shear": shear}


def serve(work: Path) -> tuple[subprocess.Popen, int]:
    """``rtdst lab serve`` for one OpenSees session, lockstep, on a free port."""
    rtdst = Path(sys.executable).with_name("rtdst")
    server = subprocess.Popen([str(rtdst), "lab", "serve", "--lab", "ideal", "--no-realtime",
                               "--channels", "opensees", "--port", "0", "--max-sessions", "1",
                               "--timeout-ms", "60000", "--records", str(work / "lab")],
                              stdout=subprocess.PIPE, text=True)
    if not select.select([server.stdout], [], [], 120)[0]:
        server.kill()
        raise RuntimeError("the lab server did not start")
    return server, int(server.stdout.readline().rsplit(":", 1)[-1])


def main() -> dict[str, float]:
    try:
        import openseespy.opensees as ops
    except (ImportError, RuntimeError, OSError) as exc:  # RuntimeError: no libblas.so.3
        print(f"openseespy is unavailable ({exc}); it needs Debian's libblas3 liblapack3")
        print("nothing compared")
        return {}
    cfg = paper_config()
    dt = 1.0 / cfg.analysis.rate_hz  # one table step per OpenSees step
    motion = ground_motion(cfg, 2.0 if QUICK else 6.0, dt)
    reference = run_opensees(ops, cfg, motion, dt, None)
    work = Path(tempfile.mkdtemp(prefix="rtdst-opensees-"))
    server, port = serve(work)
    try:
        print(f"lab server on tcp://127.0.0.1:{port}, {len(motion[0]) - 1} steps of {dt:g} s")
        served = run_opensees(ops, cfg, motion, dt, port)
        server.wait(60)
    finally:
        if server.poll() is None:
            server.kill()
            server.wait(10)
    out = {k: nrms_error(reference[k], served[k]) for k in reference}
    for k, v in out.items():
        peak = np.abs(reference[k]).max()
        print(f"{k}: NRMS {v:.3f} % (peak {peak:.4g} {'m' if 'disp' in k else 'N'})")
    return out


if __name__ == "__main__":
    main()
