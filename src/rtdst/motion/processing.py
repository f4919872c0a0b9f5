"""Processing of a record before a run (design §2.6): amplitude, time scale, rate, length.

Every function returns a new :class:`~rtdst.motion.records.Record` and appends what it did to
``Record.processing``. Between samples a record is taken piecewise linear, as in the
interpolation-of-excitation methods of Chopra, *Dynamics of Structures*, §5.2.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rtdst.motion.record import Record
from rtdst.motion.records import load_record
from rtdst.units import G

if TYPE_CHECKING:
    from rtdst.config.schema import GroundMotion

_STEP_TOLERANCE = 1e-9


def sample_count(duration: float, dt: float) -> int:
    """Samples ``0, dt, …`` up to ``duration`` (a sample within 1e-9 dt of it counts)."""
    return int(np.floor(duration / dt + _STEP_TOLERANCE)) + 1


def scale_to_pga(rec: Record, pga_g: float) -> Record:
    """The record scaled so that its PGA is ``pga_g`` g (paper §4.1: 0.07, 0.2, 0.3 g)."""
    if not pga_g > 0:
        raise ValueError(f"target PGA must be positive, got {pga_g} g")
    if rec.pga == 0.0:
        raise ValueError(f"record {rec.name!r} is all zeros; it cannot be scaled to a PGA")
    factor = pga_g * G / rec.pga
    return replace(rec, acceleration=rec.acceleration * factor,
                   processing=(*rec.processing, f"scaled to PGA {pga_g:g} g (x {factor:.6g})"))


def time_scaled(rec: Record, s_t: float) -> Record:
    """Similitude time scaling (paper Table 1: ``S_t`` = 0.45, ``S_a`` = 1): ``dt → S_t · dt``.

    Accelerations are unchanged, so the PGA is kept and the duration scales by ``S_t``.
    """
    if not s_t > 0:
        raise ValueError(f"time scale factor must be positive, got {s_t}")
    return replace(rec, dt=rec.dt * s_t,
                   processing=(*rec.processing, f"time-scaled by S_t = {s_t:g}"))


def resample(rec: Record, dt: float) -> Record:
    """The record at step ``dt`` by linear interpolation, samples ``0, dt, …`` to its end."""
    if not dt > 0:
        raise ValueError(f"time step must be positive, got {dt}")
    time = np.arange(sample_count(rec.duration, dt)) * dt
    acceleration = np.interp(time, rec.time, rec.acceleration)
    return replace(rec, dt=dt, acceleration=acceleration,
                   processing=(*rec.processing, f"resampled to dt = {dt:g} s (linear)"))


def trimmed(rec: Record, duration: float) -> Record:
    """The record cut to ``duration`` (s), or padded with zeros if it is shorter."""
    if not duration > 0:
        raise ValueError(f"duration must be positive, got {duration}")
    n = sample_count(duration, rec.dt)
    acceleration = rec.acceleration[:n]
    note = f"cut to {duration:g} s"
    if n > acceleration.size:
        acceleration = np.concatenate([acceleration, np.zeros(n - acceleration.size)])
        note = f"padded with zeros to {duration:g} s"
    return replace(rec, acceleration=acceleration, processing=(*rec.processing, note))


def prepare(cfg_ground_motion: GroundMotion, dt: float,
            base_dir: str | Path | None = None, loaded: Record | None = None) -> Record:
    """The record of ``[ground_motion]`` ready for a run at step ``dt`` (design §2.6).

    Order: load → scale to ``pga_g`` (unless ``"record"``) → time scale ``time_scale`` →
    resample to ``dt`` → trim to ``duration`` (if given; in the time-scaled time). The PGA is
    set on the recorded samples, so the resampled record's PGA can be a little lower when the
    new samples miss the recorded peak. ``loaded``: that record as already loaded (it is then
    not read again).
    """
    gm = cfg_ground_motion
    rec = loaded if loaded is not None else load_record(
        gm.record, base_dir=base_dir, units=gm.units, dt=gm.record_dt)
    if gm.scale_to_pga_g is not None:
        rec = scale_to_pga(rec, gm.scale_to_pga_g)
    if gm.time_scale != 1.0:
        rec = time_scaled(rec, gm.time_scale)
    rec = resample(rec, dt)
    if gm.duration is not None:
        rec = trimmed(rec, gm.duration)
    return rec
