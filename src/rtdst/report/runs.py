"""A campaign's run directory as the report reads it.

Layout (written by the campaign)::

    runs/<case_id>/case.json        {"id", "record", "pga_g", "overrides", "status", "error"?}
    runs/<case_id>/simulation.nc    the numerical simulation (``rtdst.simulate``)
    runs/<case_id>/test.nc          the real-time test (optional)
    runs/<case_id>/rigid.nc         the same case on a rigid base (optional, SSI figure)

Every file is optional: a failed case keeps its error, a case without ``test.nc`` is shown as
a simulation, and a file that cannot be read turns the case into a failed one with the reason.
A directory with result files but no ``case.json`` (written last by the campaign) is shown
as an incomplete case named after it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import xarray as xr

from rtdst.config import SystemConfig, loads_config
from rtdst.report.paper_values import PAPER_CASES, PaperCase, paper_case
from rtdst.results import building_names, open_result

RUN_KINDS = ("simulation", "test", "rigid")
"""The result files of a case, ``<kind>.nc``."""


@dataclass
class CaseRun:
    """One case of a campaign: its description, status and whatever results it has."""

    id: str
    directory: Path
    record: str
    pga_g: float | None
    overrides: dict[str, Any]
    status: str
    error: str | None = None
    runs: dict[str, xr.Dataset] = field(default_factory=dict)
    files: dict[str, Path] = field(default_factory=dict)

    @property
    def simulation(self) -> xr.Dataset | None:
        return self.runs.get("simulation")

    @property
    def test(self) -> xr.Dataset | None:
        return self.runs.get("test")

    @property
    def rigid(self) -> xr.Dataset | None:
        return self.runs.get("rigid")

    @property
    def paper(self) -> PaperCase | None:
        """The paper's values for this record and PGA (``None`` if the paper has no such case)."""
        return paper_case(self.record, self.pga_g)

    @property
    def record_source(self) -> str:
        """Where the record came from, as the simulation (or test) file says."""
        ds = self.simulation if self.simulation is not None else self.test
        return "" if ds is None else str(ds.attrs.get("record_source", ""))

    @cached_property
    def config(self) -> SystemConfig | None:
        """The configuration the case ran with (from its simulation or test file)."""
        ds = self.simulation if self.simulation is not None else self.test
        text = "" if ds is None else str(ds.attrs.get("config", ""))
        return loads_config(text, f"case {self.id} result file") if text else None

    def physical_building(self) -> str | None:
        """The building tested physically (the paper's S1): role ``physical`` in the run's
        configuration, else the first building; ``None`` without results."""
        ds = self.simulation if self.simulation is not None else self.test
        if ds is None:
            return None
        names = building_names(ds)
        cfg = self.config
        physical = [] if cfg is None else [b.name for b in cfg.buildings
                                           if b.role == "physical" and b.name in names]
        return physical[0] if physical else (names[0] if names else None)


def _read_case_json(directory: Path) -> dict[str, Any]:
    path = directory / "case.json"
    if not path.is_file():
        return {"status": "incomplete",
                "error": "no case.json: the case is still running or was interrupted"}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as error:
        return {"status": "failed", "error": f"case.json cannot be read: {error}"}
    return data if isinstance(data, dict) else {"status": "failed",
                                                "error": "case.json is not a JSON object"}


def load_case(directory: Path) -> CaseRun:
    """Read one case directory (see the module docstring)."""
    meta = _read_case_json(directory)
    case = CaseRun(
        id=str(meta.get("id", directory.name)),
        directory=directory,
        record=str(meta.get("record", "")),
        pga_g=float(meta["pga_g"]) if meta.get("pga_g") is not None else None,
        overrides=dict(meta.get("overrides") or {}),
        status=str(meta.get("status", "done")),
        error=None if meta.get("error") is None else str(meta["error"]),
    )
    problems: list[str] = []
    for kind in RUN_KINDS:
        path = directory / f"{kind}.nc"
        if not path.is_file():
            continue
        try:
            case.runs[kind] = open_result(path)
        except (OSError, ValueError) as error:
            problems.append(f"{kind}.nc cannot be read: {error}")
            continue
        case.files[kind] = path
    if case.status == "done" and "simulation" not in case.runs:
        problems.append("no simulation.nc")
    if problems:
        case.status = "failed"
        case.error = "; ".join([case.error, *problems] if case.error else problems)
    ds = case.simulation if case.simulation is not None else case.test
    if ds is not None:
        case.record = case.record or str(ds.attrs.get("record", ""))
        if case.pga_g is None and "pga_g" in ds.attrs:
            case.pga_g = float(ds.attrs["pga_g"])
    return case


def _order(case: CaseRun) -> tuple[int, str]:
    paper = case.paper
    return (PAPER_CASES.index(paper) if paper is not None else len(PAPER_CASES), case.id)


def load_runs(runs_dir: Path) -> list[CaseRun]:
    """Every case under ``runs_dir``: the paper's cases first, in its order, then by id."""
    runs_dir = Path(runs_dir)
    if not runs_dir.is_dir():
        raise FileNotFoundError(f"{runs_dir}: no such run directory")
    dirs = [d for d in sorted(runs_dir.iterdir()) if d.is_dir() and (
        (d / "case.json").is_file() or any((d / f"{k}.nc").is_file() for k in RUN_KINDS))]
    return sorted((load_case(d) for d in dirs), key=_order)
