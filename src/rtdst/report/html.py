"""``index.html`` of a report: one self-contained page (inline CSS, no script, relative links).

Sections: the system (soil block and layers, platforms, buildings with κ, the soil modes
kept), the cases and their status, the comparison table of the paper's §4.2 with the paper's
values beside this project's, the figures (paper Figs. 9–17 and more), and the configuration
and software versions that made it. Every piece of text is escaped (``html.escape``).
"""

from __future__ import annotations

import html
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import quote

from rtdst.branch.section import SoilModes
from rtdst.config import SystemConfig, dumps_config
from rtdst.report.paper_values import PAPER_UNITS, RESPONSE_LABELS, SOURCE, record_label
from rtdst.report.summary import TEST_ATTRS, CaseSummary, Row
from rtdst.results import write_text
from rtdst.substructures.building import build_building

_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; margin: 1.5em auto;
       max-width: 1250px; padding: 0 1em; color: #222; line-height: 1.4; }
h1 { font-size: 1.6em; } h2 { border-bottom: 2px solid #ccc; margin-top: 2em; }
table { border-collapse: collapse; margin: 0.6em 0 1.2em; font-size: 0.9em; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.55em; text-align: right; }
th { background: #eef1f5; } td.text, th.text { text-align: left; }
.paper { background: #fff4dc; } th.paper { background: #f7e3b5; }
.failed { color: #a00; font-weight: bold; } .done { color: #070; }
.note { color: #555; font-size: 0.9em; }
figure { margin: 1em 0 2em; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { color: #444; font-size: 0.9em; }
pre { background: #f6f6f6; border: 1px solid #ddd; padding: 0.6em; overflow-x: auto;
      font-size: 0.85em; }
nav a { margin-right: 1em; }
"""


class Raw(str):
    """Text that is already HTML (not escaped again)."""


def esc(value: Any) -> str:
    """``value`` as escaped HTML text (``Raw`` passes through)."""
    return value if isinstance(value, Raw) else html.escape(str(value), quote=True)


@dataclass
class FigureEntry:
    """A figure file and its caption."""

    path: Path
    caption: str


@dataclass
class ReportContent:
    """Everything the page shows; paths are absolute (links are made relative to the page)."""

    title: str
    cfg: SystemConfig | None
    cfg_origin: str
    modes: SoilModes | None
    summaries: list[CaseSummary]
    figures: list[FigureEntry]
    case_figures: dict[str, list[FigureEntry]]
    data_files: list[Path]
    versions: dict[str, str]
    generated: str
    notes: list[str] = field(default_factory=list)


def _href(path: Path, out_dir: Path) -> str:
    return quote(Path(os.path.relpath(path, out_dir)).as_posix())


def _link(path: Path, out_dir: Path, text: str | None = None) -> Raw:
    return Raw(f'<a href="{esc(_href(path, out_dir))}">{esc(text or path.name)}</a>')


def _table(headers: list[Any], rows: list[list[Any]], text_columns: tuple[int, ...] = (0,),
           header_rows: list[list[Any]] | None = None) -> str:
    """A table; ``Raw`` cells may carry their own ``<td …>`` tag."""
    def cell(value: Any, tag: str, j: int) -> str:
        if isinstance(value, Raw) and value.startswith(("<td", "<th")):
            return value
        cls = ' class="text"' if j in text_columns else ""
        return f"<{tag}{cls}>{esc(value)}</{tag}>"

    head = "".join(f"<tr>{''.join(cell(h, 'th', j) for j, h in enumerate(r))}</tr>"
                   for r in [*(header_rows or []), headers])
    body = "".join(f"<tr>{''.join(cell(v, 'td', j) for j, v in enumerate(r))}</tr>"
                   for r in rows)
    return f"<table><thead>{head}</thead><tbody>{body}</tbody></table>\n"


def _num(value: float | None, fmt: str | None = None, signed: bool = False) -> str:
    """``value`` for a reader: ``fmt`` (a format spec), or by default 4 significant digits
    in fixed notation without trailing zeros (``12345``, ``123.5``, ``2.83``, ``0.01235``;
    not ``1.234e+04``); "–" if absent or not finite."""
    if value is None or not math.isfinite(value):
        return "–"
    sign = "+" if signed else ""
    if fmt is not None:
        return format(value, sign + fmt)
    if value == 0 or not 1e-4 <= abs(value) < 1e9:
        return format(value, sign + ".4g")
    decimals = max(0, 3 - math.floor(math.log10(abs(value))))
    text = format(round(value, decimals), f"{sign}.{decimals}f")
    return text.rstrip("0").rstrip(".") if "." in text else text


_TEST_ATTR_LABELS = {"coupling": ("coupling", ""), "lab": ("lab", ""),
                     "stopped_because": ("ended", ""),
                     "delay_estimate_ms": ("estimated table delay", " ms")}
"""How the cases table names each of ``TEST_ATTRS``, and its unit."""


def _test_info(attrs: dict[str, Any]) -> str:
    """The test's attributes of ``TEST_ATTRS`` for a reader, numbers to 3 digits with units
    (``estimated table delay: 15.2 ms``)."""
    parts = []
    for key in TEST_ATTRS:
        if key not in attrs:
            continue
        label, unit = _TEST_ATTR_LABELS.get(key, (key, ""))
        value = attrs[key]
        if isinstance(value, int | float) and not isinstance(value, bool):
            value = _num(float(value), ".3g")
        parts.append(f"{label}: {value}{unit}")
    return "; ".join(parts)


def _system(content: ReportContent) -> str:
    cfg = content.cfg
    if cfg is None:
        return "<p>No configuration: no case has results.</p>\n"
    soil = cfg.soil
    parts = [f'<p class="note">{esc(content.cfg_origin)}. {esc(cfg.title)}</p>\n']
    if soil.kind == "fe":
        parts.append(f"<h3>Soil D</h3><p>Block {soil.length:g} × {soil.width:g} × "
                     f"{soil.depth:g} m (L × W × H), {soil.dimension}-D "
                     f"{'hex8' if soil.dimension == 3 else 'plane-strain quad4'} elements "
                     f"≤ {soil.element_size:g} m, {esc(soil.lateral_boundary)} sides, fixed "
                     f"bottom, {esc(soil.mass)} mass, Rayleigh ζ = {soil.damping.ratio:g}.</p>\n")
        parts.append(_table(
            ["layer (top down)", "thickness (m)", "E (MPa)", "ρ (kg/m³)", "ν"],
            [[i + 1, f"{la.thickness:g}", _num(la.youngs_modulus / 1e6), f"{la.density:g}",
              f"{la.poisson_ratio:g}"] for i, la in enumerate(soil.layers)]))
    elif soil.imported:
        files = ", ".join(f"{esc(k)} = {esc(Path(v).name)}" for k, v in soil.files().items())
        parts.append(f"<h3>Soil D</h3><p>Imported as {esc(soil.kind)} ({soil.dimension}-D; "
                     f"{files}), Rayleigh ζ = {soil.damping.ratio:g}.</p>\n")
    else:
        parts.append("<h3>Base</h3><p>Rigid base (no soil substructure).</p>\n")
    if cfg.platforms:
        parts.append("<h3>Platforms</h3>" + _table(
            ["platform", "x (m)", "y (m)", "L × W × t (m)", "E (MPa)", "ρ (kg/m³)"],
            [[p.name, f"{p.x:g}", "W/2" if p.y is None else f"{p.y:g}",
              f"{p.length:g} × {p.width:g} × {p.thickness:g}", _num(p.youngs_modulus / 1e6),
              f"{p.density:g}"] for p in cfg.platforms]))
    rows = []
    for b in cfg.buildings:
        sb = build_building(b)
        rows.append([b.name, b.platform, b.role, sb.n, _num(sb.total_mass),
                     " / ".join(f"{k / 1e6:.3g}" for k in sb.k1),
                     f"{sb.fixed_base_periods()[0]:.3f}", f"{sb.kappa:.3f}",
                     "elastic" if b.yield_force is None
                     else " / ".join(f"{f / 1e3:.3g}" for f in b.yield_force),
                     f"{b.hardening_ratio:g}", f"{b.damping_ratio:g}"])
    parts.append("<h3>Buildings</h3>" + _table(
        ["building", "platform", "role", "storeys", "mass (kg)", "K1 (MN/m, bottom up)",
         "T1 fixed base (s)", "κ (m)", "yield (kN)", "α", "ζ"], rows, (0, 1, 2)))
    parts.append('<p class="note">κ = Σ m<sub>i</sub> h<sub>i</sub> / Σ m<sub>i</sub>: the '
                 "height of the uniform rocking inertia in the table command (docs/design.md; "
                 "the paper's equivalence coefficient 1.6 for S1).</p>\n")
    red = content.modes
    if red is not None:
        table = red.mode_table()
        parts.append(
            f"<h3>Soil modes kept (paper Eq. 1–3, Table 3)</h3><p>{red.n_modes} of "
            f"{red.n_dofs} DOFs kept, cumulative x-mass participation "
            f"{100 * red.cumulative[-1]:.1f} % (target "
            f"{100 * cfg.reduction.target_participation:g} %)"
            f"{', with static correction' if red.static_correction else ''}.</p>\n")
        parts.append(_table(
            ["rank", "mode", "f (Hz)", "participation (%)", "cumulative (%)", "kind"],
            [[r["rank"], r["index"], f"{r['frequency_hz']:.3f}", f"{100 * r['ratio']:.2f}",
              f"{100 * r['cumulative']:.2f}", "static" if r["static"] else "mode"]
             for r in table[:12]], ()))
        if len(table) > 12:
            parts.append(f'<p class="note">… {len(table) - 12} more modes in the run '
                         "files (<code>soil_mode_*</code>).</p>\n")
    gm, tw = cfg.ground_motion, cfg.ground_motion.travelling_wave
    parts.append(f"<h3>Input and analysis</h3><p>Travelling wave: v = {tw.velocity:g} m/s, "
                 f"γ = {tw.attenuation:g}, "
                 f"d = {'platform distance' if tw.distance is None else f'{tw.distance:g} m'}, "
                 f"soil load {esc(tw.soil_load)}; time scale {gm.time_scale:g}; "
                 f"loop rate {cfg.analysis.rate_hz:g} Hz.</p>\n")
    return "".join(parts)


def _status(status: str) -> Raw:
    cls = "done" if status == "done" else "failed" if status == "failed" else ""
    return Raw(f'<td class="text {cls}">{esc(status)}</td>')


def _cases(content: ReportContent, out_dir: Path) -> str:
    rows = []
    for item in content.summaries:
        case = item.case
        files = Raw(", ".join(_link(p, out_dir) for p in case.files.values()) or "–")
        test = case.test
        test_info = "–" if test is None else _test_info(test.attrs) or "test present"
        overrides = "; ".join(f"{k} = {v}" for k, v in case.overrides.items()) or "–"
        problem = "; ".join(x for x in (case.error, item.note) if x) or "–"
        rows.append([case.id, record_label(case.record), case.record_source or "–",
                     _num(case.pga_g, ".3g"), overrides, _status(case.status), files, test_info,
                     problem])
    return _table(["case", "record", "record source", "PGA (g)", "overrides", "status",
                   "result files", "test", "error / note"], rows, (0, 1, 2, 4, 6, 7, 8))


def _paper_cells(row: Row, scale: float) -> list[Any]:
    return [Raw(f'<td class="paper">{esc(_num(v))}</td>')
            for v in (scale * row.paper_numerical, scale * row.paper_rtdst)] + [
        Raw(f'<td class="paper">{esc(_num(row.paper_error_pct, ".1f"))}</td>')]


def _comparison(content: ReportContent) -> str:
    head_top = [Raw('<th class="text" colspan="3"></th>'),
                Raw('<th colspan="5">this project</th>'),
                Raw('<th class="paper" colspan="3">paper (He &amp; Jiang §4.2) — '
                    "the paper's values, for reference</th>")]
    headers = ["case", "building", "response", "numerical", "test", "error (%)", "NRMS (%)",
               "delay (ms)", Raw('<th class="paper">paper numerical</th>'),
               Raw('<th class="paper">paper RTDST</th>'),
               Raw('<th class="paper">paper error (%)</th>')]

    def rows_for(items: list[tuple[CaseSummary, list[Row]]]) -> list[list[Any]]:
        out = []
        for item, rows in items:
            paper = item.case.paper
            label = item.case.id + ("" if paper is None else f" (cf. Fig. {paper.figure})")
            for row in rows:
                unit, scale = PAPER_UNITS[row.response]
                out.append([label, row.building, f"{RESPONSE_LABELS[row.response]} "
                            f"({unit})", _num(scale * row.numerical), _num(scale * row.test),
                            _num(row.error_pct, ".1f", True), _num(row.nrms_pct, ".1f"),
                            _num(row.delay_ms, ".2f"), *_paper_cells(row, scale)])
        return out

    physical = [(s, s.rows_of(s.physical)) for s in content.summaries
                if s.physical is not None and s.rows]
    everything = [(s, s.rows) for s in content.summaries if s.rows]
    if not everything:
        return "<p>No case has results.</p>\n"
    substitutes = [s.case.id for s in content.summaries
                   if s.case.paper is not None and "SYNTHETIC" in s.case.record_source.upper()]
    caution = "" if not substitutes else (
        '<p class="note">Cases ' + esc(", ".join(substitutes)) + " ran on a synthetic "
        "substitute of the paper's record (see the record source above), so their peaks are "
        "not expected to match the paper's.</p>\n")
    return (
        "<p>Peaks of the physical building (the paper's S1) in each case, test against "
        "the numerical simulation, as in the paper's §4.2 (Figs. 11–17). Error = "
        "100 (test − numerical) / numerical of the peaks; NRMS = 100 rms(test − numerical) / "
        "rms(numerical); delay = lag of the test behind the simulation by cross-correlation "
        "(RTHS benchmark metrics). Shaded columns are <b>the paper's values</b> "
        f"({esc(SOURCE)}), not results of this project.</p>\n"
        + _table(headers, rows_for(physical), (0, 1, 2), [head_top])
        + "<details><summary>All buildings</summary>\n"
        + _table(headers, rows_for(everything), (0, 1, 2), [head_top]) + "</details>\n"
        + '<p class="note">The same numbers in SI units are in summary.json, in these units '
          "in summary.csv.</p>\n" + caution
    )


def _criteria(content: ReportContent) -> str:
    """One row per tested case: the RTHS benchmark's J1–J9 (design §12.4)."""
    rows = []
    for item in content.summaries:
        crit = item.criteria
        if crit is None:
            continue
        if "error" in crit:
            rows.append([item.case.id, *["–"] * 10, crit["error"]])
            continue
        span = f"{crit['span_s']:.2f} s" + (" (partial: " + crit["stopped_because"] + ")"
                                             if crit["partial"] else "")
        rows.append([item.case.id, crit.get("building", "–"),
                     *[_num(crit.get(f"J{i}"), ".2f") for i in range(1, 10)], span])
    if not rows:
        return "<p>No case has a test.</p>\n"
    return (
        "<p>J1 delay (ms) of the achieved table acceleration behind the target "
        "ü<sub>g1</sub> + ü<sub>c1</sub> + K[φ̈<sub>c1</sub>] (K the rocking equivalence), "
        "J2 NRMS and J3 peak tracking error (%) of the measured table acceleration; J4–J6 "
        "NRMS and J7–J9 peak errors (%) of the physical building's top-floor displacement, "
        "top-floor acceleration and ground-storey shear against the numerical "
        "simulation (peak error = 100 max|y − y<sub>ref</sub>| / max|y<sub>ref</sub>|). A "
        "test that stopped early is compared over the span it covers, marked partial.</p>\n"
        + _table(["case", "building", *[f"J{i}" for i in range(1, 10)], "compared span"],
                 rows, (0, 1, 11)))


def _figure_html(entry: FigureEntry, out_dir: Path) -> str:
    src = esc(_href(entry.path, out_dir))
    return (f'<figure><a href="{src}"><img src="{src}" alt="{esc(entry.caption)}"></a>'
            f"<figcaption>{esc(entry.caption)}</figcaption></figure>\n")


def _figures(content: ReportContent, out_dir: Path) -> str:
    parts = [_figure_html(f, out_dir) for f in content.figures]
    for item in content.summaries:
        entries = content.case_figures.get(item.case.id, [])
        if entries:
            parts.append(f'<h3 id="case-{esc(item.case.id)}">Case {esc(item.case.id)}</h3>\n')
            parts.extend(_figure_html(f, out_dir) for f in entries)
    return "".join(parts) or "<p>No figures: no case has results.</p>\n"


def _configuration(content: ReportContent) -> str:
    parts = []
    if content.cfg is not None:
        parts.append(f"<p>{esc(content.cfg_origin)}:</p><pre>{esc(dumps_config(content.cfg))}"
                     "</pre>\n")
    for item in content.summaries:
        cfg = item.case.config
        if cfg is not None:
            parts.append(f"<details><summary>Configuration of case {esc(item.case.id)}"
                         f"</summary><pre>{esc(dumps_config(cfg))}</pre></details>\n")
    parts.append("<h3>Versions</h3>" + _table(
        ["software", "version"], [[k, v] for k, v in content.versions.items()], (0, 1)))
    return "".join(parts)


def write_index(content: ReportContent, out_dir: Path) -> Path:
    """Write ``out_dir/index.html`` for ``content``; returns its path."""
    out_dir = Path(out_dir)
    data = ", ".join(_link(p, out_dir) for p in content.data_files)
    notes = "".join(f'<p class="note">{esc(n)}</p>\n' for n in content.notes)
    sections = [("system", "System", _system(content)),
                ("cases", "Cases", _cases(content, out_dir)),
                ("comparison", "Comparison with the numerical simulation and the paper",
                 _comparison(content)),
                ("criteria", "Tracking: RTHS benchmark criteria J1–J9", _criteria(content)),
                ("figures", "Figures", _figures(content, out_dir)),
                ("configuration", "Configuration and versions", _configuration(content))]
    nav = "".join(f'<a href="#{key}">{esc(title)}</a>' for key, title, _ in sections)
    body = "".join(f'<section id="{key}"><h2>{esc(title)}</h2>\n{text}</section>\n'
                   for key, title, text in sections)
    page = (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        f"<title>{esc(content.title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
        f"<h1>{esc(content.title)}</h1>\n"
        f'<p class="note">Built {esc(content.generated)}. Data: {data}.</p>\n{notes}'
        f"<nav>{nav}</nav>\n{body}</body>\n</html>\n"
    )
    return write_text(out_dir / "index.html", page)
