"""The comparison table of the paper's §4.2, for every case and building, as CSV and JSON.

For each case and building, the peaks of the three responses of Figs. 11–17 (top-floor
displacement, top-floor absolute acceleration, ground-storey shear) from the numerical
simulation and from the test, the test's peak error %, its normalised RMS error % and its
tracking delay (``rtdst.results.compare``), and — for the physical building (the paper's S1)
in a case the paper ran — the paper's own numerical and RTDST peaks and stated error.

- ``summary.json`` holds SI values (m, m/s², N; the paper's converted to SI), plus every run's
  raw peaks (``rtdst.results.peaks``), the loop's timing and every case's status and error.
- ``summary.csv`` has one row per case × building × response, in the paper's units
  (mm, g, kN; column ``unit``), for reading beside the paper.

When the test stopped early, peaks and errors are over the span both runs cover, and the case
says so (``partial``); when the two runs have different steps, only the peaks are compared
(NRMS and delay are left blank). Every tested case also carries the RTHS benchmark's criteria
J1–J9 (``criteria`` in ``summary.json``, the ``J*`` columns of ``summary.csv``;
:mod:`rtdst.results.criteria`, design §12.4).
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from rtdst.report.paper_values import PAPER_UNITS, SOURCE
from rtdst.report.runs import CaseRun
from rtdst.results import RESPONSES, building_names, compare, criteria_block, peaks, write_text
from rtdst.results.criteria import STRUCTURE_CRITERIA
from rtdst.version import __version__

NAN = float("nan")

SI_UNITS = {"top_displacement": "m", "top_acceleration": "m s-2", "base_shear": "N"}
"""SI units of the three responses, as in ``summary.json``."""

CSV_COLUMNS = (
    "case", "record", "pga_g", "status", "building", "physical", "response", "unit",
    "numerical", "test", "error_pct", "nrms_pct", "delay_ms",
    "paper_numerical", "paper_rtdst", "paper_error_pct",
    "J_nrms_pct", "J_peak_pct", "table_J1_ms", "table_J2_pct", "table_J3_pct", "partial",
)
"""Columns of ``summary.csv``; ``paper_*`` are the paper's values (§4.2), blank elsewhere."""

_SCALED = ("numerical", "test", "paper_numerical", "paper_rtdst")
_BENCHMARK = {resp: {kind: key for key, (r, kind) in STRUCTURE_CRITERIA.items() if r == resp}
              for resp in RESPONSES}

TEST_ATTRS = ("coupling", "lab", "stopped_because", "delay_estimate_ms")
"""Attributes of a test file that the summary and the report show."""


@dataclass
class Row:
    """One case × building × response in SI units; NaN where there is no value."""

    case: str
    record: str
    pga_g: float | None
    status: str
    building: str
    physical: bool
    response: str
    numerical: float
    test: float = NAN
    error_pct: float = NAN
    nrms_pct: float = NAN
    delay_ms: float = NAN
    paper_numerical: float = NAN
    paper_rtdst: float = NAN
    paper_error_pct: float = NAN


def comparison(test: xr.Dataset, sim: xr.Dataset
               ) -> tuple[dict[str, dict[str, dict[str, float]]], str | None]:
    """``rtdst.results.compare(test, sim)`` and a note; peak errors only at different steps."""
    try:
        return compare(test, sim), None
    except ValueError as error:
        p_t, p_s = peaks(test), peaks(sim)
        out = {
            name: {key: {"test": p_t[name][key], "numerical": p_s[name][key],
                         "error_pct": 100.0 * (p_t[name][key] - p_s[name][key]) / p_s[name][key]
                         if p_s[name][key] else NAN,
                         "nrms_pct": NAN, "delay_ms": NAN}
                   for key in RESPONSES}
            for name in building_names(sim) if name in p_t
        }
        return out, f"histories not compared ({error}); peak errors only"


def timing(test: xr.Dataset) -> dict[str, float | int] | None:
    """The loop's per-step compute time and lateness (µs) and its overruns, if recorded.

    An overrun is a step that finished more than one period after its deadline
    (lateness + compute > period), as ``rtdst.realtime.executive`` counts them.
    """
    if "step_compute_us" not in test:
        return None
    compute = np.asarray(test["step_compute_us"].values, dtype=float)
    late = (np.asarray(test["step_lateness_us"].values, dtype=float)
            if "step_lateness_us" in test else np.zeros_like(compute))
    done = np.isfinite(compute)
    if not done.any():
        return None
    compute, late = compute[done], np.nan_to_num(late[done])
    budget = 1e6 * float(test["time"][1] - test["time"][0])
    out = {"steps": int(compute.size), "period_us": budget,
           "compute_median_us": float(np.median(compute)),
           "compute_p99_us": float(np.percentile(compute, 99)),
           "compute_max_us": float(compute.max()),
           "lateness_max_us": float(late.max()),
           "overruns": int(np.count_nonzero(late + compute > budget))}
    if "link_round_trip_us" in test and test["link_round_trip_us"].size:  # design §11.6
        rtt = np.asarray(test["link_round_trip_us"].values, dtype=float)
        out.update({"link_round_trip_median_us": float(np.median(rtt)),
                    "link_round_trip_p999_us": float(np.percentile(rtt, 99.9)),
                    "link_round_trip_max_us": float(rtt.max())})
    return out


@dataclass
class CaseSummary:
    """A case with its comparison rows (SI), the note on the comparison and the loop timing."""

    case: CaseRun
    physical: str | None
    rows: list[Row]
    note: str | None
    timing: dict[str, float | int] | None
    criteria: dict[str, Any] | None = None

    def rows_of(self, building: str) -> list[Row]:
        return [r for r in self.rows if r.building == building]


def summarise(case: CaseRun) -> CaseSummary:
    """Compare one case's test with its simulation (rows only when there is a simulation)."""
    sim, test = case.simulation, case.test
    physical = case.physical_building()
    if sim is None:
        return CaseSummary(case, physical, [], None, None)
    metrics, note = (None, None) if test is None else comparison(test, sim)
    raw = peaks(sim)
    paper = case.paper
    rows = []
    for name in building_names(sim):
        for key in RESPONSES:
            row = Row(case.id, case.record, case.pga_g, case.status, name, name == physical,
                      key, raw[name][key])
            if metrics is not None and name in metrics:
                m = metrics[name][key]
                row.numerical, row.test = m["numerical"], m["test"]
                row.error_pct, row.nrms_pct, row.delay_ms = (m["error_pct"], m["nrms_pct"],
                                                             m["delay_ms"])
            if paper is not None and name == physical:
                row.paper_numerical = paper.numerical_si()[key]
                row.paper_rtdst = paper.rtdst_si()[key]
                row.paper_error_pct = paper.error_pct[key]
            rows.append(row)
    return CaseSummary(case, physical, rows, note, None if test is None else timing(test),
                       None if test is None else criteria_block(test, sim))


def _finite(value: Any) -> Any:
    """JSON-safe: NaN → ``None``; numpy scalars → Python."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _clean(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    return _finite(obj)


def summary_data(summaries: list[CaseSummary]) -> dict[str, Any]:
    """Everything of ``summary.json`` (module docstring) as plain data."""
    out_cases = []
    for item in summaries:
        case, paper, test = item.case, item.case.paper, item.case.test
        out_cases.append({
            "id": case.id, "record": case.record, "record_source": case.record_source,
            "pga_g": case.pga_g, "overrides": case.overrides, "status": case.status,
            "error": case.error, "note": item.note, "physical_building": item.physical,
            "files": {kind: path.name for kind, path in case.files.items()},
            "peaks": {kind: peaks(ds) for kind, ds in case.runs.items()},
            "comparison": [asdict(r) for r in item.rows],
            "timing": item.timing,
            "criteria": item.criteria,
            "test_attrs": None if test is None else {
                k: test.attrs[k] for k in TEST_ATTRS if k in test.attrs},
            "paper": None if paper is None else {
                "source": f"{SOURCE}, Fig. {paper.figure}", "building": "S1",
                "numerical": paper.numerical_si(), "rtdst": paper.rtdst_si(),
                "error_pct": paper.error_pct},
        })
    return _clean({"rtdst_version": __version__, "units": SI_UNITS,
                   "error_pct": "100 (test - numerical) / numerical, of the peaks",
                   "criteria": "RTHS benchmark J1-J9 (Silva, Dyke et al. 2020): J1 table delay "
                               "ms, J2/J3 table NRMS/peak tracking error %, J4-J6 NRMS and "
                               "J7-J9 peak errors % of the physical building's responses",
                   "cases": out_cases})


def write_summary_json(data: dict[str, Any], path: Path) -> Path:
    """Write :func:`summary_data` as JSON (NaN written as ``null``)."""
    return write_text(path, json.dumps(data, indent=2, allow_nan=False) + "\n")


def _csv_value(value: Any, scale: float = 1.0) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return "" if not math.isfinite(value) else f"{value * scale:.6g}"
    return str(value)


def _criteria_cells(item: CaseSummary, row: Row) -> dict[str, Any]:
    """The ``J*`` and ``partial`` cells of a row (the physical building's rows only)."""
    crit = item.criteria
    if crit is None or "error" in crit or row.building != crit.get("building"):
        return {}
    keys = _BENCHMARK[row.response]
    return {"J_nrms_pct": crit.get(keys["nrms"]), "J_peak_pct": crit.get(keys["peak"]),
            "table_J1_ms": crit["J1"], "table_J2_pct": crit["J2"], "table_J3_pct": crit["J3"],
            "partial": crit["partial"]}


def write_summary_csv(summaries: list[CaseSummary], path: Path) -> Path:
    """Write one row per case × building × response in the paper's units (mm, g, kN)."""
    buffer = io.StringIO(newline="")
    with buffer as f:
        writer = csv.writer(f)
        writer.writerow(CSV_COLUMNS)
        for item in summaries:
            for row in item.rows:
                unit, scale = PAPER_UNITS[row.response]
                values = asdict(row) | {"unit": unit} | _criteria_cells(item, row)
                writer.writerow([_csv_value(values.get(c), scale if c in _SCALED else 1.0)
                                 for c in CSV_COLUMNS])
        text = f.getvalue()
    return write_text(path, text)
