"""How big a run will be, checked before anything large is allocated (design §9.6).

- :func:`soil_dofs` — degrees of freedom of the soil mesh from ``soil.element_size`` and the
  block's dimensions (the grid also runs through every layer interface and platform edge);
- :func:`soil_bytes` — memory of its reduction: the candidate eigenvectors
  (``8 · max_candidates`` bytes per DOF) plus the sparse factorisation, whose fill per DOF
  grows like ``n^{1/3}`` on a 3-D grid (constants from the peak memory measured on the
  paper's soil: 30 294 DOFs → 0.30 GB, 62 436 → 0.65 GB in 3-D; 15 006 → 0.06 GB in 2-D;
  the DOF count runs 10–45 % high, so the estimate is 1.0–1.3 × the measured peak);
- :func:`run_steps` / :func:`history_bytes` — steps ``duration · rate`` (the record as
  time-scaled, or ``ground_motion.duration``) times the channels recorded, with the copies a
  run makes (result Dataset, NetCDF encoding, the test's record and timing arrays);
- :func:`available_bytes` — the machine's available memory (psutil, else /proc/meminfo).

:func:`check_soil_size` and :func:`check_steps` refuse a run whose estimate exceeds what is
available with a :class:`SizeError` saying what to change (``rtdst.workflow.check_run_size``
applies both with the record loaded and returns the run's warnings: the configuration's
implausible values, :mod:`rtdst.config.plausible`), :func:`record_warnings` flags a record
whose time step is implausible for a ground motion (a two-column file with its time in ms),
and :func:`record_fit_warnings` a duration past the record's end and an analysis step coarser
than the record's.
"""

from __future__ import annotations

import math
import os

from rtdst.config.schema import SystemConfig
from rtdst.units import G

#: bytes per DOF of the factorisation ≈ C · n^{1/3} (3-D, 2-D), fitted with a margin
_FILL = {3: 140.0, 2: 40.0}
#: copies of the histories a run holds at its peak (arrays, Dataset, NetCDF, comparison)
_COPIES = 6
#: a ground motion's time step is normally 1 ms … 50 ms
PLAUSIBLE_RECORD_DT = (1e-4, 0.1)
_MARGIN = 0.8  # of the available memory a run may use


class SizeError(ValueError):
    """A run too large for this machine; the message says what to change."""


def available_bytes() -> int:
    """Memory available to a new allocation now (bytes)."""
    try:
        import psutil

        return int(psutil.virtual_memory().available)
    except ImportError:  # pragma: no cover - psutil comes with dask.distributed
        pass
    try:  # pragma: no cover
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_AVPHYS_PAGES"))  # pragma: no cover


def _lines(length: float, h: float, breaks: int) -> int:
    return math.ceil(length / h - 1e-9) + 1 + breaks


def soil_dofs(cfg: SystemConfig) -> int:
    """Estimated DOFs of the soil mesh (0 for a rigid soil)."""
    soil = cfg.soil
    if soil.kind != "fe":
        return 0
    h = soil.element_size
    n_pl = len(cfg.platforms)
    nx = _lines(soil.length, h, 2 * n_pl)
    nz = _lines(soil.depth, h, len(soil.layers) + n_pl)
    if soil.dimension == 2:
        return 2 * nx * nz
    ny = _lines(soil.width, h, 2 * n_pl)
    return 3 * nx * ny * nz


def soil_bytes(cfg: SystemConfig, order: str = "reduced") -> float:
    """Estimated peak memory (bytes) of building the soil (``full``: kept unreduced)."""
    n = soil_dofs(cfg)
    if n == 0:
        return 0.0
    per_dof = 8.0 * cfg.reduction.max_candidates + _FILL[cfg.soil.dimension] * n ** (1 / 3)
    return n * per_dof * (2.0 if order == "full" else 1.0)


def channels(cfg: SystemConfig, test: bool) -> int:
    """Values recorded per step: every floor's four histories, the platforms', the test's."""
    floors = sum(len(b.floor_masses) for b in cfg.buildings)
    npl = max(1, len(cfg.platforms))
    n = 4 * floors + 3 * npl + 2
    if test:
        n += 2 * n + 6 * npl + 7  # the loop's record, the test's Dataset, timing
    return n


def run_steps(cfg: SystemConfig, record_duration: float) -> int:
    """Steps of a run: the configured duration, else the (time-scaled) record's, at the rate."""
    gm = cfg.ground_motion
    duration = gm.duration if gm.duration is not None else record_duration * gm.time_scale
    return math.floor(duration * cfg.analysis.rate_hz) + 1


def history_bytes(cfg: SystemConfig, steps: int, test: bool) -> float:
    """Estimated peak memory (bytes) of the histories of a run (and of its simulation)."""
    per_step = channels(cfg, False) + (channels(cfg, True) if test else 0)
    return float(steps) * per_step * 8.0 * _COPIES


def _gb(x: float) -> str:
    return f"{x / 1e9:.3g} GB"


def check_soil_size(cfg: SystemConfig, order: str = "reduced",
                    available: int | None = None) -> float:
    """Refuse a soil too fine for this machine; returns the estimate (bytes)."""
    need = soil_bytes(cfg, order)
    free = available_bytes() if available is None else available
    if need > _MARGIN * free:
        n = soil_dofs(cfg)
        soil = cfg.soil
        factor = (need / (_MARGIN * free)) ** (1 / soil.dimension)
        raise SizeError(
            f"soil.element_size = {soil.element_size:g} m makes a {soil.dimension}-D mesh of "
            f"about {n:,} DOFs whose reduction needs about {_gb(need)}, but {_gb(free)} of "
            f"memory are available: use soil.element_size ≥ "
            f"{soil.element_size * factor * 1.1:.3g} m (or soil.dimension = 2)")
    return need


def record_warnings(name: str, dt: float, duration: float) -> list[str]:
    """Warnings about a record whose time step is implausible for a ground motion."""
    lo, hi = PLAUSIBLE_RECORD_DT
    if lo <= dt <= hi:
        return []
    hint = (" — is its time column in milliseconds?" if dt > hi else
            " — is its time column in another unit, or the dt = header wrong?")
    return [f"record {name!r}: time step {dt:g} s ({duration:g} s long) is implausible for a "
            f"ground motion (usually {1e3 * lo:g}–{1e3 * hi:g} ms){hint}"]


#: the peak of a record used as recorded is normally 0.001 g … 2 g
PLAUSIBLE_RECORD_PGA_G = (1e-3, 2.0)


def record_fit_warnings(cfg: SystemConfig, name: str, dt: float, duration: float,
                        pga: float | None = None) -> list[str]:
    """Warnings about how the run uses the record: past its end, coarser than its step, or
    unscaled with a peak (``pga``, m/s²) that suggests the wrong ``ground_motion.units``."""
    gm, rate = cfg.ground_motion, cfg.analysis.rate_hz
    out = []
    lo, hi = PLAUSIBLE_RECORD_PGA_G
    if pga is not None and gm.scale_to_pga_g is None and not lo <= pga / G <= hi:
        out.append(f"record {name!r} used as recorded peaks at {pga / G:.3g} g (read as "
                   f"ground_motion.units = {gm.units!r}), implausible for a ground motion "
                   f"(usually {lo:g}–{hi:g} g) — are its values in another unit?")
    span, step = duration * gm.time_scale, dt * gm.time_scale
    if gm.duration is not None and gm.duration > span + step:
        out.append(f"ground_motion.duration = {gm.duration:g} s runs past the end of record "
                   f"{name!r} ({span:g} s): its last {gm.duration - span:.3g} s are zeros "
                   "(free vibration)")
    if 1.0 / rate > 1.001 * step:
        out.append(f"the analysis step {1 / rate:.3g} s (analysis.rate_hz = {rate:g}) is coarser "
                   f"than the record's {step:.3g} s ({name!r}): its content above "
                   f"{rate / 2:.3g} Hz is lost")
    return out


def check_steps(cfg: SystemConfig, record_duration: float, test: bool,
                available: int | None = None) -> int:
    """Refuse a run whose histories would not fit in memory; returns the steps."""
    steps = run_steps(cfg, record_duration)
    need = history_bytes(cfg, steps, test)
    free = available_bytes() if available is None else available
    if need > _MARGIN * free:
        gm, rate = cfg.ground_motion, cfg.analysis.rate_hz
        span = gm.duration if gm.duration is not None else record_duration * gm.time_scale
        fit = _MARGIN * free / need
        raise SizeError(
            f"{steps:,} steps ({span:g} s at analysis.rate_hz = {rate:g}) × "
            f"{channels(cfg, test)} channels need about {_gb(need)} but {_gb(free)} of "
            f"memory are available: lower analysis.rate_hz to ≤ {rate * fit:.4g}, or "
            f"ground_motion.duration to ≤ {span * fit:.4g} s (check ground_motion.time_scale "
            f"= {gm.time_scale:g} and the record's time step)")
    return steps
