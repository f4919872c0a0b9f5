"""Magnitudes that are legal but implausible, and the few that are nonsense (design §9.7).

The schema bounds every number by physical sense (finite, signed, within a generous range);
this module looks at what those bounds let through that a careless unit makes: a modulus in
MPa, a density in t/m³, a storey height in mm, a PGA in m/s², a wave speed in km/s.

- :func:`plausibility_problems` — nonsense that no run can mean (an element larger than the
  soil block, a duration shorter than one step): errors, part of
  :func:`rtdst.config.loader.system_problems`;
- :func:`plausibility_warnings` — legal but implausible values, one line each naming the
  field, the value, the usual range and the likely slip; shown by the commands before a
  run, which then goes on.
"""

from __future__ import annotations

import math

import numpy as np

from rtdst.config.registry import BUILTIN_RECORDS
from rtdst.config.schema import Building, SystemConfig
from rtdst.units import G

Problems = list[tuple[str, str]]

#: usual ranges (SI) of what a soil–structure test models
SOIL_MODULUS = (1e6, 1e11)  # Pa: soft clay … rock
SOIL_DENSITY = (1000.0, 3500.0)  # kg/m³
SHEAR_WAVE_SPEED = (30.0, 5000.0)  # m/s
PLATFORM_DENSITY = (500.0, 10_000.0)  # kg/m³
STOREY_HEIGHT_MAX = 20.0  # m
BUILDING_MASS = (10.0, 1e8)  # kg, whole building
FIXED_BASE_PERIOD = (0.01, 10.0)  # s
DAMPING_MAX = 0.3  # damping ratio of a building or of the soil
PGA_MAX_G = 1.5
WAVE_SPEED_MIN = 30.0  # m/s, apparent velocity of a travelling wave
RATE_MIN_HZ = 100.0
ELEMENTS_PER_WAVELENGTH = 5  # at reduction.band_hz, for linear elements


def _range_warning(field: str, value: float, unit: str, usual: tuple[float, float],
                   low_hint: str, high_hint: str) -> list[str]:
    lo, hi = usual
    if lo <= value <= hi:
        return []
    hint = low_hint if value < lo else high_hint
    return [f"{field} = {value:g} {unit} is implausible (usually {lo:g}–{hi:g} {unit}){hint}"]


def shear_wave_speed(youngs_modulus: float, density: float, poisson_ratio: float) -> float:
    """``√(G/ρ)`` with ``G = E / (2 (1 + ν))`` (m/s)."""
    return math.sqrt(youngs_modulus / (2.0 * (1.0 + poisson_ratio) * density))


def _soil_warnings(cfg: SystemConfig) -> list[str]:
    out: list[str] = []
    soil = cfg.soil
    if soil.kind != "fe":
        return out
    if soil.damping.ratio > DAMPING_MAX:
        out.append(f"soil.damping.ratio = {soil.damping.ratio:g} is implausible for a soil "
                   f"(usually 0.02–0.1, at most {DAMPING_MAX:g})")
    speeds = []
    for i, layer in enumerate(soil.layers):
        where = f"soil.layers[{i}]"
        material = _range_warning(f"{where}.youngs_modulus", layer.youngs_modulus, "Pa",
                                  SOIL_MODULUS, " — is it in kPa or MPa? (SI: Pa)",
                                  " — stiffer than rock")
        material += _range_warning(f"{where}.density", layer.density, "kg/m³", SOIL_DENSITY,
                                   " — is it in t/m³ or g/cm³? (SI: kg/m³, × 1000)",
                                   " — denser than rock")
        vs = shear_wave_speed(layer.youngs_modulus, layer.density, layer.poisson_ratio)
        speeds.append(vs)
        if not material:
            material = _range_warning(f"{where}: shear-wave speed √(E/2(1+ν)ρ)", vs, "m/s",
                                      SHEAR_WAVE_SPEED, " — check youngs_modulus and density",
                                      " — check youngs_modulus and density")
        out += material
    if speeds:
        wavelength = min(speeds) / cfg.reduction.band_hz
        if soil.element_size > wavelength / ELEMENTS_PER_WAVELENGTH:
            out.append(f"soil.element_size = {soil.element_size:g} m resolves the shortest "
                       f"shear wavelength at reduction.band_hz = {cfg.reduction.band_hz:g} Hz "
                       f"({wavelength:.3g} m) with fewer than {ELEMENTS_PER_WAVELENGTH} "
                       f"elements: use ≤ {wavelength / ELEMENTS_PER_WAVELENGTH:.3g} m")
    stiffest = max((layer.youngs_modulus for layer in soil.layers), default=0.0)
    for i, p in enumerate(cfg.platforms):
        if p.youngs_modulus < stiffest:
            out.append(f"platforms[{i}].youngs_modulus = {p.youngs_modulus:g} Pa is below the "
                       f"soil's {stiffest:g} Pa: the platform is modelled as rigid — is it in "
                       "MPa or GPa? (SI: Pa)")
        out += _range_warning(f"platforms[{i}].density", p.density, "kg/m³", PLATFORM_DENSITY,
                              " — is it in t/m³? (SI: kg/m³, × 1000)", "")
    return out


def fixed_base_period(b: Building) -> float:
    """First period (s) of the fixed-base shear stick (its ``fixed_base_period`` if given)."""
    if b.fixed_base_period is not None:
        return b.fixed_base_period
    k = np.asarray(b.storey_stiffness, dtype=float)
    m = np.asarray(b.floor_masses, dtype=float)
    n = len(m)
    stiffness = np.diag(k + np.append(k[1:], 0.0)) - np.diag(k[1:], 1) - np.diag(k[1:], -1)
    with np.errstate(all="ignore"):
        scaled = stiffness / np.sqrt(np.outer(m, m))
    if n == 0 or not np.all(np.isfinite(scaled)):
        return math.nan
    lowest = float(np.linalg.eigvalsh(scaled)[0])
    return 2.0 * math.pi / math.sqrt(lowest) if lowest > 0 else math.inf


def _building_warnings(cfg: SystemConfig) -> list[str]:
    out: list[str] = []
    for i, b in enumerate(cfg.buildings):
        where = f"buildings[{i}]"
        tall = [h for h in b.storey_heights if h > STOREY_HEIGHT_MAX]
        if tall:
            out.append(f"{where}.storey_heights has {tall[0]:g} m, more than "
                       f"{STOREY_HEIGHT_MAX:g} m a storey — is it in mm or cm? (SI: m)")
        out += _range_warning(f"{where}: total floor mass", sum(b.floor_masses), "kg",
                              BUILDING_MASS, " — are floor_masses in tonnes? (SI: kg)", "")
        if b.damping_ratio > DAMPING_MAX:
            out.append(f"{where}.damping_ratio = {b.damping_ratio:g} is implausible for a "
                       f"building (usually 0.01–0.1, at most {DAMPING_MAX:g})")
        lists_agree = len(b.storey_stiffness) == len(b.floor_masses)
        period = (fixed_base_period(b) if lists_agree and all(
            v > 0 for v in (*b.storey_stiffness, *b.floor_masses)) else math.nan)
        if not math.isnan(period):
            out += _range_warning(f"{where}: fixed-base first period", period, "s",
                                  FIXED_BASE_PERIOD, " — check storey_stiffness (N/m) and "
                                  "floor_masses (kg)", " — check storey_stiffness (N/m, not "
                                  "kN/m) and floor_masses (kg)")
    return out


def _motion_warnings(cfg: SystemConfig, test: bool) -> list[str]:
    out: list[str] = []
    gm = cfg.ground_motion
    pga = gm.scale_to_pga_g
    if pga is not None and pga > PGA_MAX_G:
        out.append(f"ground_motion.pga_g = {pga:g} g is implausible for a test (strong "
                   f"records peak below {PGA_MAX_G:g} g) — is it in m/s²? ({pga:g} m/s² = "
                   f"{pga / G:.3g} g)")
    if gm.record_dt is not None and gm.record.strip().lower() in BUILTIN_RECORDS:
        out.append(f"ground_motion.record_dt = {gm.record_dt:g} s is not used: it is the step "
                   f"of a one-column record file, and {gm.record!r} is built in (the analysis "
                   "step is analysis.rate_hz)")
    wave = gm.travelling_wave
    if gm.excitation == "travelling" and wave.velocity < WAVE_SPEED_MIN:
        out.append(f"ground_motion.travelling_wave.velocity = {wave.velocity:g} m/s is "
                   f"implausible (apparent velocities are {WAVE_SPEED_MIN:g} m/s and more) — "
                   "is it in km/s? (SI: m/s)")
    rate = cfg.analysis.rate_hz
    if rate < RATE_MIN_HZ:
        out.append(f"analysis.rate_hz = {rate:g} Hz (a {1e3 / rate:.4g} ms step) is coarse for "
                   f"a structure's response (usually {RATE_MIN_HZ:g} Hz or more; the paper's "
                   "test runs at 1024 Hz)")
    limit = cfg.test.limits.acceleration
    if test and pga is not None and limit < pga * G:
        out.append(f"test.limits.acceleration = {limit:g} m/s² is below the target PGA "
                   f"{pga:g} g ({pga * G:.3g} m/s²): the table's command will reach the limit "
                   "and stop the test — is it in g? (SI: m/s²)")
    return out


def plausibility_warnings(cfg: SystemConfig, test: bool = False) -> list[str]:
    """One line per legal but implausible value (``test``: also the table's limits)."""
    return [*_soil_warnings(cfg), *_building_warnings(cfg), *_motion_warnings(cfg, test)]


def plausibility_problems(cfg: SystemConfig) -> Problems:
    """Values no run can mean, as ``(field, reason)``."""
    problems: Problems = []
    soil = cfg.soil
    if soil.kind == "fe":
        sides = {"length": soil.length, "depth": soil.depth}
        if soil.dimension == 3:
            sides["width"] = soil.width
        smallest = min(sides, key=lambda k: sides[k])
        if soil.element_size > sides[smallest]:
            problems.append(("soil.element_size", f"{soil.element_size:g} m is larger than the "
                             f"soil block's {smallest} ({sides[smallest]:g} m): no mesh fits — "
                             "is it in mm or cm? (SI: m)"))
    duration, rate = cfg.ground_motion.duration, cfg.analysis.rate_hz
    if duration is not None and duration * rate < 1.0:
        problems.append(("ground_motion.duration", f"{duration:g} s is shorter than one "
                         f"analysis step ({1 / rate:.3g} s at analysis.rate_hz = {rate:g}): "
                         "nothing to run"))
    return problems
