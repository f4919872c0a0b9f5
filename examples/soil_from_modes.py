"""Soil from modes alone: a modal analysis done elsewhere (design §2.1.1).

For a site too big to bring as matrices, the branch model needs only the soil's kept modes:
frequencies, damping, the mode shapes at the platforms' top nodes and the participation
factors ``Γ = φᵀ M r_x`` (a uniform soil load). Here the paper's 2-D soil stands in for the
other program: its modes are written to ``modes.npz`` in that form, read back with
``soil.kind = "modes"`` and simulated beside the block.

    python examples/soil_from_modes.py [output folder]

``RTDST_EXAMPLE_QUICK=1`` meshes at 2 m and runs 4 s of record.
"""

import os
import sys
from pathlib import Path

import numpy as np

import rtdst
from rtdst.branch.cache import cached_reduction
from rtdst.config import with_overrides
from rtdst.results import peaks
from rtdst.substructures.soil import build_soil

QUICK = os.environ.get("RTDST_EXAMPLE_QUICK") == "1"
OUT = Path(sys.argv[1] if len(sys.argv) > 1 else "soil_from_modes")
OUT.mkdir(parents=True, exist_ok=True)
cfg = with_overrides(rtdst.paper_config(), {
    "soil.dimension": 2, "soil.element_size": 2.0 if QUICK else 1.0,
    "ground_motion.excitation": "uniform", "ground_motion.duration": 4.0 if QUICK else 10.0})

# what a modal analysis elsewhere gives: mass-normalised shapes at the platforms' top nodes
fe, red = build_soil(cfg), cached_reduction(cfg)
shapes = fe.expand(red.shapes)
owner, x, ux, uz = [], [], [], []
for i, p in enumerate(cfg.platforms):
    top = fe.top_nodes_of(p)
    owner += [i] * top.size
    x += list(fe.node_coords[top, 0])
    ux.append(shapes[top, 0])
    uz.append(shapes[top, -1])
path = OUT / "modes.npz"
np.savez(path, frequency=red.frequencies_hz, damping=red.damping,
         platform_names=np.array([p.name for p in cfg.platforms]),
         platform_node_platform=np.array(owner), platform_node_x=np.array(x),
         platform_node_ux=np.vstack(ux), platform_node_uz=np.vstack(uz),
         participation_factor=red.node_mass_modes.sum(axis=0), is_static=red.is_static)
print(f"wrote {path}: {red.n_modes} modes at {len(x)} platform nodes")

modes_cfg = with_overrides(cfg, {"soil.kind": "modes", "soil.modes": {"file": str(path)}})
for label, c in (("FE block", cfg), ("modes file", modes_cfg)):
    result = peaks(rtdst.simulate(rtdst.build(c)))
    print(f"{label}: S1 top displacement {1e3 * result['S1']['top_displacement']:.4f} mm, "
          f"S2 base shear {1e-3 * result['S2']['base_shear']:.3f} kN")
