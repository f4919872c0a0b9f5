"""Accuracy of the default reduction over the whole record (design §13.1).

The paper's 2-D system (1 m mesh, tied sides, uniform excitation, soil Rayleigh 5 % at 4 and
20 Hz, El Centro, 1024 Hz, the whole 31 s record), reduced by the default criterion
("platform"), against the same system with the soil unreduced (``build(cfg, "full")``: the
FE matrices themselves, no modal truncation) — elastic (0.07 g) and yielding (0.4 g, on a
2 m mesh to keep the full-order run short). Goal:
NRMS error of each building's top displacement within 3 % and its peak within 1 %. The
paper's participation criterion is run too: it misses by more (its platforms are too stiff),
which shows the comparison can fail.
"""

from __future__ import annotations

import numpy as np
import pytest

from rtdst.config import paper_config, with_overrides


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("RTDST_CACHE_DIR", str(tmp_path / "cache"))


def _config(pga_g: float, criterion: str | None = None, element_size: float = 1.0):
    """The 2-D case; ``criterion`` None: the default one (``"platform"``)."""
    over = {} if criterion is None else {"reduction.criterion": criterion}
    return with_overrides(paper_config(), {**over,
        "soil.dimension": 2,
        "soil.element_size": element_size,
        "soil.lateral_boundary": "tied",
        "soil.damping.frequencies": [4.0, 20.0],
        "ground_motion.excitation": "uniform",
        "ground_motion.pga_g": pga_g,
        "buildings[0].role": "numerical",
    })


def _errors(reduced, full) -> dict[str, tuple[float, float]]:
    """(NRMS, |peak ratio − 1|) of each building's top displacement."""
    out = {}
    for name in ("S1", "S2"):
        ours = reduced[f"{name}_displacement"].values[:, -1]
        ref = full[f"{name}_displacement"].values[:, -1]
        nrms = float(np.sqrt(np.mean((ours - ref) ** 2) / np.mean(ref**2)))
        out[name] = (nrms, abs(float(np.abs(ours).max() / np.abs(ref).max()) - 1.0))
    return out


@pytest.mark.slow
@pytest.mark.parametrize(("pga_g", "element_size"), [(0.07, 1.0), (0.4, 2.0)])
def test_default_reduction_matches_the_full_order_soil_over_the_whole_record(
        pga_g: float, element_size: float):
    from rtdst.workflow import build, excitation_for, simulate

    cfg = _config(pga_g, element_size=element_size)
    assert cfg.reduction.criterion == "platform"
    model = build(cfg)
    exc = excitation_for(model)
    assert exc.time[-1] > 30.0                                  # the whole record
    full = simulate(build(cfg, "full"), exc)
    for name, (nrms, peak) in _errors(simulate(model, exc), full).items():
        assert nrms < 0.03, f"{name}: NRMS {100 * nrms:.2f} %"
        assert peak < 0.01, f"{name}: peak {100 * peak:.2f} %"
    yielded = max(float(np.abs(full[f"{b.name}_shear"].values).max(axis=0)[0] / b.fy[0])
                  for b in model.buildings)
    if pga_g > 0.1:
        assert yielded > 1.0, "the strong case must take a storey past its yield force"
    else:
        assert yielded < 1.0, "the weak case must stay elastic"
    if pga_g < 0.1:
        paper = build(_config(pga_g, "participation"))
        worst = max(n for n, _ in _errors(simulate(paper, exc), full).values())
        assert worst > 0.02, "the participation criterion alone should miss by more"
        assert paper.soil.info["modes"] < model.soil.info["modes"]
