"""The stages joined: configuration → model → excitation → solver → Dataset.

This is the Python face of ``rtdst simulate``::

    cfg = rtdst.load_config("paper.toml")
    model = rtdst.build(cfg)                  # cached reduction of the soil
    ds = rtdst.simulate(model)                # record, PGA, travelling wave from cfg
    ds = rtdst.simulate(model, rtdst.load_record("my.AT2"))
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import xarray as xr

from rtdst.branch.model import Progress, SystemModel, build
from rtdst.config import SystemConfig, dumps_config
from rtdst.motion import Excitation, G, Record, make_excitation, prepare
from rtdst.motion.processing import resample, trimmed
from rtdst.results import to_dataset
from rtdst.solvers import simulate_monolithic

__all__ = ["build", "excitation_for", "simulate"]


def excitation_for(model: SystemModel, motion: Record | None = None,
                   base_dir: Path | None = None) -> Excitation:
    """The excitation of ``model``: the configured record (or ``motion``) at the analysis step.

    A ``Record`` given here is used as it is (no PGA scaling): resampled to the analysis step
    and trimmed to the configured duration.
    """
    cfg = model.config
    gm = cfg.ground_motion
    if motion is None:
        record = prepare(gm, model.dt, base_dir)
    else:
        record = resample(motion, model.dt)
        if gm.duration is not None:
            record = trimmed(record, gm.duration)
    soil_waves = None if model.soil is None else model.soil.waves
    return make_excitation(record, model.platform_waves, soil_waves, model.dt, gm.duration)


def simulate(model: SystemModel, motion: Record | Excitation | None = None,
             progress: Progress = None, base_dir: Path | None = None) -> xr.Dataset:
    """Monolithic numerical simulation of the coupled system (paper §4.2, DESIGN §2.4)."""
    exc = motion if isinstance(motion, Excitation) else excitation_for(model, motion, base_dir)
    result = simulate_monolithic(model, exc, progress)
    return to_dataset(result, dumps_config(model.config), _run_attrs(model, exc, "simulation"))


def _run_attrs(model: SystemModel, exc: Excitation, kind: str) -> dict[str, object]:
    cfg: SystemConfig = model.config
    soil = model.soil
    order: Literal["reduced", "full", "rigid"] = "rigid" if soil is None else soil.kind
    attrs: dict[str, object] = {
        "run_kind": kind,
        "title": cfg.title,
        "soil_order": order,
        "record": exc.record.name,
        "record_source": exc.record.source,
        "pga_g": float(exc.record.pga / G),
        "dt": float(exc.dt),
    }
    if soil is not None:
        attrs.update({f"soil_{k}": v for k, v in soil.info.items()})
    return attrs
