"""Stage 5 — results: time histories, self-describing files and peaks (DESIGN §4)."""

from rtdst.results.dataset import (
    building_names,
    export_mat,
    open_result,
    peaks,
    save,
    to_dataset,
    write_summary,
)
from rtdst.results.history import BuildingHistory, SimulationResult

__all__ = [
    "BuildingHistory",
    "SimulationResult",
    "building_names",
    "export_mat",
    "open_result",
    "peaks",
    "save",
    "to_dataset",
    "write_summary",
]
