"""The fixed-base bilinear S1 that `bench/diagnose_yielding_tracking.py` drives to attribute a
yielding case's error to bands of the table's error (design §13.5.4) — the interaction
feed-forward's shadow (design §12.6.2) — against the reference: the monolithic simulation of
the same building on a rigid base (`soil.kind = "rigid"`, Newmark–Newton of
`rtdst.solvers`), which integrates the same discrete equations by another route.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from rtdst.config import paper_config, with_overrides
from rtdst.realtime.compensation.interaction import InteractionFeedForward, interaction_step
from rtdst.results.dataset import response
from rtdst.workflow import build, excitation_for, simulate

pytestmark = pytest.mark.usefixtures("private_cache")


def test_the_shadow_is_the_rigid_base_simulation_through_yielding():
    """S1 alone on a rigid base under Tianjin at 0.3 g (16 s; its ground storey passes its
    yield force 35.9 kN and keeps a plastic set): the shadow under the record's acceleration
    gives the simulation's top displacement to 1e-9 of its peak, plastic set included (both
    are average-acceleration Newmark on the bilinear storeys; measured 1e-11)."""
    cfg = paper_config()
    s1 = cfg.model_dump(mode="python", exclude_none=True)["buildings"][0]
    s1.pop("platform")
    s1["role"] = "numerical"
    cfg = with_overrides(cfg, {"soil.kind": "rigid", "platforms": [], "buildings": [s1],
                               "ground_motion.record": "tianjin", "ground_motion.pga_g": 0.3,
                               "ground_motion.duration": 16.0})
    model = build(cfg)
    exc = excitation_for(model)
    sim = simulate(model, exc)
    reference = response(sim, "S1", "top_displacement")
    assert np.abs(sim["S1_shear"].values[:, 0]).max() > 35.9e3  # it yields
    unused = SimpleNamespace(mass=1.0, loop_frequency=1.0, loop_damping=1.0)
    arr = InteractionFeedForward.design(model.building("S1"), unused, model.dt).new_arrays()
    top = np.empty(reference.size)
    for k, a in enumerate(exc.platform[:, 0]):
        interaction_step(arr, float(a), k == 0)
        top[k] = arr.now.u[-1]
    peak = np.abs(reference).max()
    assert np.abs(top - reference).max() < 1e-9 * peak
    assert abs(reference[-1]) > 0.05 * peak  # a plastic set, not a return to zero
