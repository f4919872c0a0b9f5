"""The shaking table's limits (design §9.4, §12.3): what every lab guards and every safe stop
plans within. At the bottom of the lab stage: the lab interface and the safe stop both use it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TableLimits:
    """Shaking-table limits (``inf`` = none): peak acceleration (m/s²), velocity (m/s),
    displacement (m); ``stop_time`` (s): a safe stop takes the acceleration from the limit to
    zero in this time (its jerk bound, ``acceleration / stop_time``). ``high_pass`` (Hz, 0 =
    none): corner of the 2nd-order Butterworth high-pass the table applies to its command;
    the limits then act on the motion the table makes, ``x'' + √2 ω x' + ω² x = c``
    (design §12.3), not on the command's plain double integral."""

    acceleration: float = math.inf
    velocity: float = math.inf
    displacement: float = math.inf
    stop_time: float = 0.5
    high_pass: float = 0.0

    def __post_init__(self) -> None:
        for name in ("acceleration", "velocity", "displacement", "stop_time"):
            value = getattr(self, name)
            if not value > 0.0:
                raise ValueError(f"table {name} limit must be positive, got {value}")
        if not (math.isfinite(self.high_pass) and self.high_pass >= 0.0):
            raise ValueError(f"table high_pass must be a finite frequency ≥ 0 Hz, got "
                             f"{self.high_pass}")

    @property
    def jerk(self) -> float:
        return self.acceleration / self.stop_time

    @property
    def reference_filter(self) -> tuple[float, float]:
        """``(2ζω, ω²)`` of the reference ``x'' + 2ζω x' + ω² x = c`` (ζ = 1/√2)."""
        w = 2.0 * math.pi * self.high_pass
        return math.sqrt(2.0) * w, w * w

    def as_array(self) -> np.ndarray:
        """``[acceleration, velocity, displacement, jerk, 2ζω, ω²]`` for :func:`limit_check`."""
        return np.array([self.acceleration, self.velocity, self.displacement, self.jerk,
                         *self.reference_filter])
