"""Soil from another program's matrices: Harwell–Boeing (ANSYS HBMAT) or Matrix Market.

A lab's soil model often exists already as an FE model in ANSYS or Abaqus. rtdst needs only
its mass and stiffness (damping optional), the nodes' coordinates, the DOF map and where the
platforms sit (design §2.1.1). This script stands in for that program: it writes the paper's
2-D soil with ``rtdst modes --export soil.hb`` (the matrices, ``soil_nodes.csv``,
``soil_dofs.csv`` and a ``soil.toml`` that reads them), reads the files back as
``soil.kind = "matrices"`` and shows that the kept modes and the buildings' peaks are the
block's own.

    python examples/soil_from_matrices.py [output folder]

``RTDST_EXAMPLE_QUICK=1`` meshes at 2 m and runs 4 s of record.
"""

import os
import sys
from pathlib import Path

from typer.testing import CliRunner

import rtdst
from rtdst.cli import app
from rtdst.config import load_config, with_overrides
from rtdst.results import peaks

QUICK = os.environ.get("RTDST_EXAMPLE_QUICK") == "1"
OUT = Path(sys.argv[1] if len(sys.argv) > 1 else "soil_from_matrices")
OUT.mkdir(parents=True, exist_ok=True)
updates = {"soil.dimension": 2, "ground_motion.duration": 4.0 if QUICK else 10.0}
if QUICK:
    updates["soil.element_size"] = 2.0
block = with_overrides(rtdst.paper_config(), updates)

sets = [a for k, v in updates.items() for a in ("--set", f"{k}={v}")]
done = CliRunner().invoke(app, ["modes", *sets, "--export", str(OUT / "soil.hb"), "--show",
                                "0", "--force"])
assert done.exit_code == 0, done.output
print(f"wrote {', '.join(p.name for p in sorted(OUT.iterdir()))}")
imported = load_config(OUT / "soil.toml")       # soil.kind = "matrices", platforms as nodes
print(f"platform P1 reads {len(imported.platforms[0].nodes.nodes)} top nodes")

for label, cfg in (("built-in block", block), ("imported matrices", imported)):
    model = rtdst.build(cfg)
    red = model.reduction
    result = peaks(rtdst.simulate(model))
    print(f"{label}: {red.n_modes} modes of {red.n_dofs} DOFs, first "
          f"{red.frequencies_hz[0]:.4f} Hz; S1 top displacement "
          f"{1e3 * result['S1']['top_displacement']:.4f} mm, S2 "
          f"{1e3 * result['S2']['top_displacement']:.4f} mm")
