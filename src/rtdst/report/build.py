"""``build_report``: a campaign's run directory → figures, summary and ``index.html``.

Output layout::

    <out_dir>/index.html            the page (open it in a browser; no server needed)
    <out_dir>/summary.csv|json      every peak and error (see ``rtdst.report.summary``)
    <out_dir>/figures/*.png         the figures (see ``rtdst.report.figures``)

The page links the runs' NetCDF files where they are (relative links), so keep the run
directory beside (or inside) the report when moving it.
"""

from __future__ import annotations

import platform
import re
from collections import Counter
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path

from rtdst.branch.section import SoilModes
from rtdst.config import SystemConfig
from rtdst.motion.record import Record
from rtdst.report import figures
from rtdst.report.html import FigureEntry, ReportContent, write_index
from rtdst.report.paper_values import record_label
from rtdst.report.runs import CaseRun, load_runs
from rtdst.report.summary import (
    CaseSummary,
    summarise,
    summary_data,
    write_summary_csv,
    write_summary_json,
)
from rtdst.results import building_names
from rtdst.version import __version__

_PACKAGES = ("numpy", "scipy", "numba", "xarray", "netCDF4", "scikit-fem", "matplotlib",
             "pydantic")


def versions(cases: list[CaseRun]) -> dict[str, str]:
    """Versions of Python, rtdst and the scientific stack, and of rtdst in the run files."""
    out = {"python": platform.python_version(), "rtdst (report)": __version__}
    for name in _PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    made = sorted({str(ds.attrs.get("rtdst_version", "?"))
                   for case in cases for ds in case.runs.values()})
    if made:
        out["rtdst (runs)"] = ", ".join(made)
    return out


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]", "_", name)


def used_records(cases: list[CaseRun]) -> list[Record]:
    """The input at the first platform of the first case of each record, as it was applied."""
    out: dict[str, Record] = {}
    for case in cases:
        ds = case.simulation
        if ds is None or case.record in out:
            continue
        time = ds["time"].values
        out[case.record] = Record(
            f"{record_label(case.record)}: case {case.id}, input at {ds['platform'].values[0]}",
            float(time[1] - time[0]), ds["ground_acceleration"].values[:, 0],
            source=str(ds.attrs.get("record_source", "")))
    return list(out.values())


def _case_figures(item: CaseSummary, fig_dir: Path) -> list[FigureEntry]:
    """The figures of one case (those its files allow)."""
    case, sim, test = item.case, item.case.simulation, item.case.test
    if sim is None:
        return []
    stem = fig_dir / _safe(case.id)
    name = item.physical or building_names(sim)[0]
    paper = case.paper
    where = record_label(case.record) + (f", {case.pga_g:.3g} g" if case.pga_g else "")
    shown_test = test if test is not None and name in building_names(test) else None
    against = ("test over numerical simulation" if shown_test is not None
               else "numerical simulation")
    ref = f"; the peaks of {paper.label} in grey" if paper is not None else ""
    entries = [FigureEntry(
        figures.plot_case_response(sim, name, Path(f"{stem}_response.png"), shown_test, paper,
                                   f"Seismic response of {name} under {where} "
                                   f"(case {case.id})"),
        f"Case {case.id}: {name} top-floor displacement, top-floor acceleration and "
        f"ground-storey shear, {against}{ref}.")]
    cfg = case.config
    for b in building_names(sim):
        spec = None if cfg is None else next((x for x in cfg.buildings if x.name == b), None)
        with_test = test if test is not None and b in building_names(test) else None
        entries.append(FigureEntry(
            figures.plot_hysteresis(sim, b, Path(f"{stem}_hysteresis_{_safe(b)}.png"),
                                    with_test, None if spec is None else spec.yield_force),
            f"Case {case.id}: storey shear against storey drift of {b}."))
    if case.rigid is not None:
        entries.append(FigureEntry(
            figures.plot_ssi_effect(sim, case.rigid, name, Path(f"{stem}_ssi.png")),
            f"Case {case.id}: SSI effect on {name}, the same case on the soil and on a "
            "rigid base."))
    if test is not None and "table_command" in test and "table_achieved" in test:
        entries.append(FigureEntry(
            figures.plot_table_tracking(test, Path(f"{stem}_table.png")),
            f"Case {case.id}: shaking-table command and achieved acceleration."))
    if test is not None and "table_target" in test:
        entries.append(FigureEntry(
            figures.plot_tracking(test, Path(f"{stem}_tracking.png")),
            f"Case {case.id}: table tracking scored by the RTHS benchmark criteria — target "
            "against achieved acceleration, and the spectrum of the tracking error."))
    if test is not None and "updating_factor" in test:
        entries.append(FigureEntry(
            figures.plot_model_updating(test, Path(f"{stem}_updating.png")),
            f"Case {case.id}: on-line model updating — the physical building's estimated "
            "parameters over nominal with ±2σ, and the factors the numerical buildings "
            "took."))
    if test is not None and item.timing is not None:
        entries.append(FigureEntry(
            figures.plot_step_timing(test, Path(f"{stem}_timing.png")),
            f"Case {case.id}: per-step compute time of the real-time loop."))
    return entries


def soil_modes(cases: list[CaseRun], cfg: SystemConfig | None) -> SoilModes | None:
    """The soil modes of ``cfg`` as the runs' files hold them (a case whose reduction is the
    same); the reduction cache only for a system no case ran (design §10.8)."""
    if cfg is None or cfg.soil.kind == "rigid":
        return None
    from rtdst.branch.cache import cache_key, cached_reduction

    key = cache_key(cfg)
    for case in cases:
        if (case.config is None or case.config.soil.kind == "rigid"
                or cache_key(case.config) != key):
            continue
        for ds in case.runs.values():
            modes = SoilModes.from_dataset(ds)
            if modes is not None:
                return modes
    return SoilModes.of(cached_reduction(cfg))


def build_report(runs_dir: Path, out_dir: Path, cfg: SystemConfig | None = None) -> Path:
    """Build the report of the runs under ``runs_dir`` in ``out_dir``; returns index.html.

    ``cfg`` is the system described on the page and whose soil modes are drawn; by default
    the configuration of the first case with results. Cases that failed are listed with
    their error; cases without a test are shown as simulations. A folder without a case is
    refused (``FileNotFoundError``), not reported empty.
    """
    runs_dir, out_dir = Path(runs_dir), Path(out_dir)
    cases = load_runs(runs_dir)
    if not cases:
        raise FileNotFoundError(f"{runs_dir}: no case runs in it (a campaign writes one folder "
                                "per case, each with case.json; run `rtdst campaign` first)")
    out_dir.mkdir(parents=True, exist_ok=True)
    fig_dir = out_dir / "figures"
    summaries = [summarise(case) for case in cases]
    origin = "The system as given to the report"
    if cfg is None:
        first = next((c for c in cases if c.config is not None), None)
        if first is not None:
            cfg, origin = first.config, f"The configuration of case {first.id}"
    modes = soil_modes(cases, cfg)
    data_files = [write_summary_csv(summaries, out_dir / "summary.csv"),
                  write_summary_json(summary_data(summaries), out_dir / "summary.json")]
    shown: list[FigureEntry] = []
    records = used_records(cases)
    if records:
        shown.append(FigureEntry(figures.plot_record_histories(records,
                                                               fig_dir / "records_history.png"),
                                 "Input accelerations of the records used (cf. paper Fig. 9)."))
        shown.append(FigureEntry(figures.plot_record_spectra(records,
                                                             fig_dir / "records_spectrum.png"),
                                 "Fourier amplitude spectra of the records used "
                                 "(cf. paper Fig. 10)."))
    if modes is not None and modes.section is not None:
        shown.append(FigureEntry(figures.plot_soil_modes(modes, fig_dir / "soil_modes.png"),
                                 "The soil modes of largest x-mass participation, "
                                 "deformed mesh."))
    content = ReportContent(
        title=f"rtdst report: {cfg.title if cfg is not None else runs_dir.name}",
        cfg=cfg, cfg_origin=origin, modes=modes, summaries=summaries, figures=shown,
        case_figures={s.case.id: _case_figures(s, fig_dir) for s in summaries},
        data_files=data_files, versions=versions(cases),
        generated=datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
        notes=[f"Runs read from {runs_dir}: {len(cases)} case(s)"
               + "".join(f", {n} {status}" for status, n in
                         sorted(Counter(c.status for c in cases).items())) + "."],
    )
    return write_index(content, out_dir)
