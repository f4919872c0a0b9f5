"""Time histories produced by a solver (simulation or test), before they become a Dataset."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class BuildingHistory:
    """Response of one building; arrays are ``(n_steps, n_storeys)``, storeys bottom-up.

    - ``displacement``: floor displacement relative to the building's moving base, ``q_j`` (m)
    - ``acceleration``: absolute floor acceleration ``ü_g + q̈_j + B_j q̈_D`` (m/s²)
    - ``drift``: storey drift ``q_i − q_{i−1}`` (m)
    - ``shear``: storey shear force, spring (bilinear) part only, no damping (N)
    """

    displacement: np.ndarray
    acceleration: np.ndarray
    drift: np.ndarray
    shear: np.ndarray


@dataclass
class SimulationResult:
    """Everything a run records; ``platform_*`` arrays are ``(n_steps, n_platforms)``.

    - ``platform_translation``: ``u_c`` of each platform top, relative to the bedrock (m)
    - ``platform_rocking``: ``φ_c`` about y (rad), positive when the top tilts towards +x
    - ``ground_acceleration``: the input ``ü_g`` at each platform (m/s²)
    ``extra`` holds solver-specific histories (name -> (dims, array, attrs)), e.g. the table
    command of a test; ``meta`` holds scalar facts (solver, iterations, damping reference).
    """

    time: np.ndarray
    buildings: dict[str, BuildingHistory]
    platform_names: list[str]
    platform_translation: np.ndarray
    platform_rocking: np.ndarray
    ground_acceleration: np.ndarray
    extra: dict[str, tuple[tuple[str, ...], np.ndarray, dict[str, str]]] = field(
        default_factory=dict
    )
    meta: dict[str, Any] = field(default_factory=dict)
