"""The lab a configuration asks for (``[test]``, ``[test.virtual_lab]``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rtdst.config import SystemConfig
from rtdst.lab.base import Lab, LabError, TableLimits
from rtdst.lab.replay import ReplayLab
from rtdst.lab.virtual import Specimen, TableModel, VirtualLab
from rtdst.substructures.building import ShearBuilding, build_building
from rtdst.units import G


def specimen_for(cfg: SystemConfig, building: ShearBuilding) -> Specimen:
    """The emulated physical building: the numerical model scaled by ``specimen_*``."""
    v = cfg.test.virtual_lab
    return Specimen.shear(
        building.masses * v.specimen_mass_scale,
        building.k1 * v.specimen_stiffness_scale,
        building.fy * v.specimen_yield_scale,
        building.alpha * v.specimen_hardening_scale,
        building.damping_ratio if v.specimen_damping_ratio is None else v.specimen_damping_ratio,
        heights=building.heights,
    )


def true_config(cfg: SystemConfig) -> SystemConfig:
    """The system at the virtual specimen's parameters, every building: what a test with a
    known specimen should find (design §14). The numerical buildings, built to the same
    design as the physical one, carry its factors on their own nominal storeys; the
    stiffness as built (after any period scaling), the mass, the yield force and the
    post-yield ratio scaled by ``specimen_*``, the damping ratio the specimen's."""
    v = cfg.test.virtual_lab
    buildings = []
    for b in cfg.buildings:
        built = build_building(b)
        update = {"storey_stiffness": [float(k) for k in built.k1 * v.specimen_stiffness_scale],
                  "fixed_base_period": None,
                  "floor_masses": [m * v.specimen_mass_scale for m in b.floor_masses],
                  "hardening_ratio": min(1.0, b.hardening_ratio * v.specimen_hardening_scale)}
        if b.yield_force is not None:
            update["yield_force"] = [f * v.specimen_yield_scale for f in b.yield_force]
        if v.specimen_damping_ratio is not None:
            update["damping_ratio"] = v.specimen_damping_ratio
        buildings.append(b.model_copy(update=update))
    return cfg.model_copy(update={"buildings": buildings})


def table_model(cfg: SystemConfig) -> TableModel:
    """The emulated shaking table of ``[test.virtual_lab]`` (paper §3.4: 60 kN, 0.1–50 Hz)."""
    v = cfg.test.virtual_lab
    return TableModel(
        delay=v.delay, servo=v.servo, servo_frequency=v.servo_frequency,
        servo_damping=v.servo_damping, band=tuple(v.band) if len(v.band) == 2 else None,
        csi=v.csi, table_mass=v.table_weight / G,
        csi_loop_frequency=v.csi_loop_frequency, csi_loop_damping=v.csi_loop_damping,
        noise_rms=v.noise_rms, lsb=v.lsb, seed=v.seed,
    )


def table_limits(cfg: SystemConfig) -> TableLimits:
    """The table's limits; a safe stop releases the acceleration over ``test.ramp_down``; the
    limits act on the command through ``high_pass``, the motion the table makes (design
    §12.3). Default: for the virtual lab its band's lower edge; for a network lab the table
    it drives — the identified ``[test.table_model]``'s high-pass where it has one, else the
    configured ``[test.virtual_lab]`` band (rtdst's own lab server runs that table) — so that
    the numerical side does not guard a drifting double integral the table never makes
    (design §11.2); other labs none."""
    lim = cfg.test.limits
    high_pass = lim.high_pass
    if high_pass is None:
        band = cfg.test.virtual_lab.band
        configured = band[0] if len(band) == 2 else 0.0
        high_pass = 0.0
        if cfg.test.lab == "virtual":
            high_pass = configured
        elif cfg.test.lab == "network":
            model = getattr(cfg.test, "table_model", None)
            identified = model.highpass if model is not None else []
            high_pass = float(identified[0][0]) if identified else configured
    return TableLimits(lim.acceleration, lim.velocity, lim.displacement, cfg.test.ramp_down,
                       high_pass)


def lab_from_config(cfg: SystemConfig, building: ShearBuilding,
                    base_dir: Path | None = None, kind: str | None = None) -> Lab:
    """``virtual`` (emulated table), ``ideal`` (no lab effects, exact rocking), ``replay``,
    ``network`` (a SimApp lab server, design §11) or ``module:Class`` (a callable taking
    ``(cfg, building)`` and returning a :class:`Lab`); ``kind`` overrides ``test.lab``."""
    kind = cfg.test.lab if kind is None else kind
    if kind == "network":
        from rtdst.lab.network import NetworkLab

        return NetworkLab(cfg.test.network)
    if ":" in kind:
        return _user_lab(kind, cfg, building)
    if kind == "ideal":
        return VirtualLab.ideal(specimen_for(cfg, building), exact_rocking=True)
    if kind == "virtual":
        return VirtualLab(specimen_for(cfg, building), table_model(cfg),
                          exact_rocking=cfg.test.virtual_lab.exact_rocking)
    if kind == "replay":
        return replay_lab(cfg.test.replay_file, building.name, base_dir)
    raise LabError(f"unknown lab {kind!r}: virtual, ideal, replay, network or module:Class")


def _user_lab(spec: str, cfg: SystemConfig, building: ShearBuilding) -> Lab:
    import importlib

    module, _, attr = spec.partition(":")
    try:
        factory = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as exc:
        raise LabError(f"lab {spec!r}: cannot import {attr!r} from {module!r} ({exc})") from None
    lab = factory(cfg, building)
    if not isinstance(lab, Lab):
        raise LabError(f"lab {spec!r}: {attr}(cfg, building) returned {type(lab).__name__}, "
                       "not a rtdst.lab.Lab")
    return lab


def replay_lab(path: str | Path | None, building: str, base_dir: Path | None = None) -> Lab:
    """A :class:`ReplayLab` driven by the measurements of a recorded test file."""
    from rtdst.results import open_result

    if path is None:
        raise LabError("test.lab = 'replay' needs test.replay_file (a test's NetCDF file)")
    path = Path(path)
    if base_dir is not None and not path.is_absolute():
        path = base_dir / path
    ds = open_result(path)
    key = f"{building}_measured_acceleration"
    if key not in ds or "table_achieved" not in ds:
        raise LabError(f"{path}: not a test file with measurements of {building!r} "
                       f"(needs {key} and table_achieved)")
    return ReplayLab(np.asarray(ds[key].values), np.asarray(ds["table_achieved"].values),
                     floor_displacement=np.asarray(ds[f"{building}_displacement"].values))
