"""The report (design §4): paper values, summary CSV/JSON, figures and index.html.

A small 2-D system is simulated once; a runs directory is made of three cases — El Centro
0.07 g with a "test" (the simulation scaled by 1.05 and delayed by two steps, with table and
timing variables) and a rigid-base run, Tianjin 0.07 g as a simulation only, and a failed
Artificial 0.2 g case — and the report is built from it.
"""

from __future__ import annotations

import csv
import json
import math
import re
from dataclasses import replace
from html.parser import HTMLParser
from pathlib import Path
from types import SimpleNamespace
from urllib.parse import unquote, urlparse

import matplotlib.image
import numpy as np
import pytest
import xarray as xr

import rtdst
from conftest import session_cache
from rtdst.branch.cache import cached_reduction
from rtdst.branch.section import SECTION_MODES, SoilModes, mode_section
from rtdst.config import paper_config, with_overrides
from rtdst.motion import G
from rtdst.report import PAPER_CASES, build_report, load_runs, paper_case
from rtdst.report.build import figure_processes
from rtdst.report.figures import plot_soil_modes
from rtdst.report.paper_values import record_key
from rtdst.results import peaks, save, tracking_delay
from rtdst.substructures.building import build_building
from rtdst.substructures.soil import build_soil

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
SCALE, SHIFT = 1.05, 2
RESPONSE_VARS = {"top_displacement": ("displacement", -1),
                 "top_acceleration": ("acceleration", -1), "base_shear": ("shear", 0)}
BAD_ERROR = "RuntimeError: soil <diverged> & \"stopped\""

# design §3 / paper §4.2: numerical peaks of S1 (mm, g, kN).
DESIGN_NUMERICAL = {
    ("elcentro", 0.07): (2.83, 0.101, 3.57), ("elcentro", 0.2): (8.74, 0.294, 11.08),
    ("artificial", 0.07): (8.335, 0.150, 4.78), ("artificial", 0.2): (25.98, 0.407, 13.58),
    ("tianjin", 0.07): (8.54, 0.205, 10.41), ("tianjin", 0.2): (24.91, 0.497, 25.58),
    ("tianjin", 0.3): (40.35, 0.679, 33.41),
}


def small_config() -> rtdst.config.SystemConfig:
    return with_overrides(paper_config(), {"soil.dimension": 2, "soil.element_size": 2.0,
                                           "ground_motion.duration": 3.0,
                                           "analysis.rate_hz": 256.0})


def perturbed_test(sim: xr.Dataset) -> xr.Dataset:
    """A stand-in test: building histories × 1.05, two steps late; table and timing added."""
    test = sim.copy(deep=True)
    for name in test.data_vars:
        if str(name).startswith(("S1_", "S2_")):
            values = SCALE * np.roll(test[name].values, SHIFT, axis=0)
            values[:SHIFT] = 0.0
            test[name] = (test[name].dims, values, test[name].attrs)
    ground = sim["ground_acceleration"].values[:, 0]
    n = ground.size
    rng = np.random.default_rng(4)
    test["table_command"] = ("time", ground, {"units": "m s-2"})
    test["table_achieved"] = ("time", 0.98 * np.roll(ground, 1), {"units": "m s-2"})
    test["table_target"] = ("time", ground, {"units": "m s-2"})
    test["step_compute_us"] = ("time", rng.gamma(4.0, 50.0, n), {"units": "us"})
    test["step_lateness_us"] = ("time", rng.exponential(5.0, n), {"units": "us"})
    test.attrs.update(run_kind="test", coupling="stabilised", lab="virtual", physical="S1",
                      stopped_because="completed", delay_estimate_ms=1.537984172)
    return test


def write_case(runs: Path, case_id: str, record: str, pga: float, status: str = "done",
               error: str | None = None, **files: xr.Dataset) -> None:
    directory = runs / case_id
    directory.mkdir(parents=True)
    meta = {"id": case_id, "record": record, "pga_g": pga, "overrides": {}, "status": status}
    if error is not None:
        meta["error"] = error
    (directory / "case.json").write_text(json.dumps(meta), encoding="utf-8")
    for kind, ds in files.items():
        save(ds, directory / f"{kind}.nc")


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> SimpleNamespace:
    root = tmp_path_factory.mktemp("report")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("RTDST_CACHE_DIR", str(session_cache()))
        cfg = small_config()
        sim = rtdst.simulate(rtdst.build(cfg))
        rigid = rtdst.simulate(rtdst.build(with_overrides(cfg, {"soil.kind": "rigid"})))
        test = perturbed_test(sim)
        runs = root / "runs"
        write_case(runs, "elcentro-0.07g", "elcentro", 0.07, simulation=sim, test=test,
                   rigid=rigid)
        write_case(runs, "tianjin-0.07g", "tianjin", 0.07, simulation=sim)
        write_case(runs, "artificial-0.2g", "artificial", 0.2, status="failed", error=BAD_ERROR)
        out = root / "out"
        index = build_report(runs, out, cfg)
    return SimpleNamespace(sim=sim, test=test, out=out, index=index, runs=runs, cfg=cfg,
                           cache=session_cache(), html=index.read_text(encoding="utf-8"),
                           json=json.loads((out / "summary.json").read_text(encoding="utf-8")))


# --- paper values -------------------------------------------------------------------------

def test_paper_cases_hold_the_design_numbers() -> None:
    assert len(PAPER_CASES) == 7
    for (record, pga), expected in DESIGN_NUMERICAL.items():
        case = paper_case(record, pga)
        assert case is not None and (case.record, case.pga_g) == (record, pga)
        got = tuple(case.numerical[k] for k in RESPONSE_VARS)
        assert got == expected
    errors = [e for c in PAPER_CASES for e in c.error_pct.values()]
    assert min(errors) == 1.4 and max(errors) == 14.3        # design §3: 1.4 %–14.3 %
    assert [c.figure for c in PAPER_CASES] == list(range(11, 18))


def test_paper_rtdst_values_and_stated_errors_agree() -> None:
    el = paper_case("elcentro", 0.07)
    assert el is not None
    assert el.rtdst == {"top_displacement": 2.96, "top_acceleration": 0.104, "base_shear": 3.78}
    assert paper_case("tianjin", 0.3).rtdst["top_displacement"] == 46.13
    for case in PAPER_CASES:   # the printed errors follow from the printed peaks (rounding)
        for key, stated in case.error_pct.items():
            implied = 100 * (case.rtdst[key] - case.numerical[key]) / case.numerical[key]
            assert abs(implied - stated) < 0.3, (case.label, key)


def test_paper_case_lookup() -> None:
    assert paper_case("El_Centro.AT2", 0.0695) is paper_case("elcentro", 0.07)
    assert paper_case("data/Tianjin1976.txt", 0.2) is paper_case("tianjin", 0.2)
    assert paper_case("elcentro", 0.3) is None
    assert paper_case("kobe", 0.07) is None
    assert paper_case("artificial", None) is None
    assert record_key("ARTIFICIAL") == "artificial"
    el = paper_case("elcentro", 0.2)
    assert el is not None
    si = el.numerical_si()
    assert si["top_displacement"] == pytest.approx(8.74e-3)
    assert si["top_acceleration"] == pytest.approx(0.294 * G)
    assert si["base_shear"] == pytest.approx(11.08e3)


# --- the built report ---------------------------------------------------------------------

EXPECTED_FIGURES = {
    "records_history.png", "records_spectrum.png", "soil_modes.png",
    "elcentro-0.07g_response.png", "elcentro-0.07g_hysteresis_S1.png",
    "elcentro-0.07g_hysteresis_S2.png", "elcentro-0.07g_ssi.png", "elcentro-0.07g_table.png",
    "elcentro-0.07g_timing.png", "elcentro-0.07g_tracking.png",
    "tianjin-0.07g_response.png", "tianjin-0.07g_hysteresis_S1.png",
    "tianjin-0.07g_hysteresis_S2.png",
}


def test_every_figure_is_a_valid_png(built: SimpleNamespace) -> None:
    files = {p.name: p for p in (built.out / "figures").iterdir()}
    assert set(files) == EXPECTED_FIGURES
    for path in files.values():
        assert path.read_bytes()[:8] == PNG_SIGNATURE, path.name
        image = matplotlib.image.imread(path)
        assert image.ndim == 3 and image.shape[0] > 300 and image.shape[1] > 500, path.name
        assert image.std() > 0.01, f"{path.name} is blank"


def test_criteria_in_the_summary_and_the_page(built: SimpleNamespace) -> None:
    """The RTHS benchmark block of the tested case: the table achieves 0.98 × its target one
    step late, so J1 is one step and J2 follows from the record (computed here directly)."""
    case = next(c for c in built.json["cases"] if c["id"] == "elcentro-0.07g")
    crit = case["criteria"]
    dt = float(built.sim["time"][1] - built.sim["time"][0])
    target = built.test["table_target"].values
    achieved = built.test["table_achieved"].values
    assert crit["J1"] == pytest.approx(1e3 * dt, rel=0.05)
    nrms = 100 * np.sqrt(np.mean((achieved - target) ** 2)) / np.sqrt(np.mean(target**2))
    assert crit["J2"] == pytest.approx(nrms, rel=1e-9)
    assert crit["partial"] is False and crit["building"] == "S1"
    assert "Tracking: RTHS benchmark criteria" in built.html
    header = (built.out / "summary.csv").read_text(encoding="utf-8").splitlines()[0]
    assert "table_J1_ms" in header and "J_peak_pct" in header


class _Refs(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.refs: list[str] = []
        self.ids: set[str] = set()

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        for key, value in attrs:
            if key in ("src", "href") and value is not None:
                self.refs.append(value)
            if key == "id" and value is not None:
                self.ids.add(value)


def test_html_references_only_existing_files(built: SimpleNamespace) -> None:
    parser = _Refs()
    parser.feed(built.html)
    assert parser.refs
    files = set()
    for ref in parser.refs:
        if ref.startswith("#"):
            assert ref[1:] in parser.ids, ref
            continue
        url = urlparse(ref)
        assert not url.scheme and not url.netloc and not ref.startswith("/"), ref
        target = (built.out / unquote(url.path)).resolve()
        assert target.is_file(), ref
        files.add(target)
    shown = {p.resolve() for p in (built.out / "figures").iterdir()}
    assert shown <= files                                      # every figure is on the page
    for name in ("summary.csv", "summary.json"):
        assert (built.out / name).resolve() in files
    case = built.out.parent / "runs" / "elcentro-0.07g"
    assert {(case / f"{k}.nc").resolve() for k in ("simulation", "test", "rigid")} <= files


def _independent(test: xr.Dataset, sim: xr.Dataset, building: str, key: str
                 ) -> tuple[float, float, float, float]:
    quantity, storey = RESPONSE_VARS[key]
    t = test[f"{building}_{quantity}"].values[:, storey]
    s = sim[f"{building}_{quantity}"].values[:, storey]
    p_t, p_s = np.max(np.abs(t)), np.max(np.abs(s))
    nrms = 100 * np.sqrt(np.mean((t - s) ** 2)) / np.sqrt(np.mean(s**2))
    return p_t, p_s, 100 * (p_t - p_s) / p_s, nrms


def test_summary_json_holds_peaks_and_errors(built: SimpleNamespace) -> None:
    data = built.json
    cases = {c["id"]: c for c in data["cases"]}
    assert list(cases) == ["elcentro-0.07g", "artificial-0.2g", "tianjin-0.07g"]  # paper order
    el = cases["elcentro-0.07g"]
    assert el["status"] == "done" and el["physical_building"] == "S1"
    for kind, ds in (("simulation", built.sim), ("test", built.test)):
        for building, values in peaks(ds).items():
            for key, value in values.items():
                assert el["peaks"][kind][building][key] == pytest.approx(value, rel=1e-12)
    dt = float(built.sim["time"][1] - built.sim["time"][0])
    assert len(el["comparison"]) == 6
    for row in el["comparison"]:
        p_t, p_s, error, nrms = _independent(built.test, built.sim, row["building"],
                                             row["response"])
        assert row["numerical"] == pytest.approx(p_s, rel=1e-12)
        assert row["test"] == pytest.approx(p_t, rel=1e-12)
        assert row["error_pct"] == pytest.approx(error, rel=1e-9)
        assert row["nrms_pct"] == pytest.approx(nrms, rel=1e-9)
        quantity, storey = RESPONSE_VARS[row["response"]]
        delay = 1e3 * tracking_delay(built.sim[f"{row['building']}_{quantity}"].values[:, storey],
                                     built.test[f"{row['building']}_{quantity}"].values[:, storey],
                                     dt)
        assert row["delay_ms"] == pytest.approx(delay, rel=1e-9)
        assert 0.0 < row["delay_ms"] <= 1e3 * (SHIFT + 0.5) * dt   # the test lags two steps
        assert row["physical"] == (row["building"] == "S1")
        if row["building"] == "S1":
            paper = paper_case("elcentro", 0.07)
            assert row["paper_numerical"] == pytest.approx(paper.numerical_si()[row["response"]])
            assert row["paper_error_pct"] == paper.error_pct[row["response"]]
        else:
            assert row["paper_numerical"] is None
    assert el["paper"]["source"].startswith("He & Jiang") and "Fig. 11" in el["paper"]["source"]
    assert el["timing"]["steps"] == built.sim.sizes["time"] and el["timing"]["overruns"] == 0
    assert el["test_attrs"]["coupling"] == "stabilised"
    tj = cases["tianjin-0.07g"]
    assert all(r["test"] is None and r["error_pct"] is None for r in tj["comparison"])
    assert tj["paper"]["numerical"]["base_shear"] == pytest.approx(10.41e3)
    failed = cases["artificial-0.2g"]
    assert failed["status"] == "failed" and failed["error"] == BAD_ERROR
    assert failed["comparison"] == [] and failed["peaks"] == {}


def test_summary_csv_is_in_the_papers_units(built: SimpleNamespace) -> None:
    with (built.out / "summary.csv").open(encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 12                                     # 2 cases × 2 buildings × 3
    assert {r["case"] for r in rows} == {"elcentro-0.07g", "tianjin-0.07g"}
    units = {"top_displacement": ("mm", 1e3), "top_acceleration": ("g", 1 / G),
             "base_shear": ("kN", 1e-3)}
    for row in rows:
        unit, scale = units[row["response"]]
        assert row["unit"] == unit
        test = built.test if row["case"] == "elcentro-0.07g" else None
        p_t, p_s, error, _ = _independent(built.test, built.sim, row["building"],
                                          row["response"])
        assert float(row["numerical"]) == pytest.approx(scale * p_s, rel=1e-5)
        if test is None:
            assert row["test"] == row["error_pct"] == row["delay_ms"] == ""
        else:
            assert float(row["test"]) == pytest.approx(scale * p_t, rel=1e-5)
            assert float(row["error_pct"]) == pytest.approx(error, rel=1e-5)
        paper = paper_case(row["record"], float(row["pga_g"]))
        if row["building"] == "S1":
            assert row["physical"] == "yes"
            assert float(row["paper_numerical"]) == pytest.approx(paper.numerical[row["response"]])
            assert float(row["paper_rtdst"]) == pytest.approx(paper.rtdst[row["response"]])
        else:
            assert row["paper_numerical"] == row["paper_rtdst"] == ""


class _PaperCells(HTMLParser):
    """Text of the cells of class ``paper``."""

    def __init__(self) -> None:
        super().__init__()
        self.cells: list[str] = []
        self._open = False

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self._open = tag in ("td", "th") and ("class", "paper") in attrs
        if self._open:
            self.cells.append("")

    def handle_endtag(self, tag: str) -> None:
        self._open = False

    def handle_data(self, data: str) -> None:
        if self._open:
            self.cells[-1] += data


def test_html_labels_the_papers_values(built: SimpleNamespace) -> None:
    parser = _PaperCells()
    parser.feed(built.html)
    headers = [c for c in parser.cells if "paper" in c]
    assert any("paper (He & Jiang §4.2)" in c and "the paper's values" in c for c in headers)
    values = set(parser.cells)
    for number in ("2.83", "2.96", "4.7", "0.101", "3.57", "10.41", "13.8"):  # Fig. 11, 15
        assert number in values, number


def test_html_shows_system_cases_and_escapes_text(built: SimpleNamespace) -> None:
    page = built.html
    assert "<script" not in page.lower()
    assert "soil &lt;diverged&gt; &amp; &quot;stopped&quot;" in page   # the failed case's error
    assert 'class="text failed">failed' in page
    kappa = build_building(small_config().buildings[0]).kappa
    assert f"{kappa:.3f}" in page                              # κ of S1 in the buildings table
    for text in ("Soil modes kept", "30 × 15 × 15 m", "numpy", "scipy", "numba", "xarray",
                 "python", "[ground_motion]", "stabilised"):
        assert text in page, text


def test_html_numbers_are_formatted_for_a_reader(built: SimpleNamespace) -> None:
    """Outside the configuration's TOML, no number on the page carries more than 4
    significant digits' worth of decimals or an exponent (the cases table once printed
    ``delay_estimate_ms: 1.537984172``); the test's delay reads with its unit."""
    assert "estimated table delay: 1.54 ms" in built.html
    text = re.sub(r"<pre>.*?</pre>", "", built.html, flags=re.S)
    text = re.sub(r"<[^>]+>", " ", text)
    assert not re.findall(r"\d\.\d{5,}", text)
    assert not re.findall(r"\de[+-]\d", text)


def test_unreadable_result_file_makes_a_failed_case(tmp_path: Path) -> None:
    directory = tmp_path / "runs" / "broken"
    directory.mkdir(parents=True)
    (directory / "case.json").write_text(json.dumps(
        {"id": "broken", "record": "elcentro", "pga_g": 0.07, "status": "done"}))
    (directory / "simulation.nc").write_bytes(b"not a netcdf file")
    (case,) = load_runs(tmp_path / "runs")
    assert case.status == "failed" and "simulation.nc cannot be read" in case.error
    assert case.simulation is None and case.paper is paper_case("elcentro", 0.07)
    assert math.isclose(case.pga_g, 0.07)


def test_soil_modes_of_a_3d_model_are_drawn_on_a_section(tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    """The section made with the reduction is the node plane nearest y = W/2, and its shapes
    are the reduction's modes expanded on the mesh there (recomputed here from the mesh)."""
    monkeypatch.setenv("RTDST_CACHE_DIR", str(tmp_path / "cache"))
    cfg = with_overrides(paper_config(), {"soil.element_size": 3.0})
    reduced = cached_reduction(cfg)
    sec = reduced.section
    soil = build_soil(cfg)
    j = int(np.argmin(np.abs(soil.grid[1] - soil.width / 2)))
    nodes = np.flatnonzero(soil.node_grid[:, 1] == j)
    assert f"y = {soil.grid[1][j]:.2f} m" in sec.where
    np.testing.assert_array_equal(sec.x, soil.node_coords[nodes, 0])
    np.testing.assert_array_equal(sec.z, soil.node_coords[nodes, 2])
    assert sec.surface.sum() == soil.grid[0].size                     # one row of nodes
    for c, i in enumerate(sec.modes):
        u = soil.expand(reduced.shapes[:, i])[nodes]
        np.testing.assert_allclose(sec.shapes[:, :, c], u[:, [0, 2]], rtol=0, atol=0)
    ranked = [i for i in reduced.ranking if not reduced.is_static[i]]
    assert list(sec.modes) == ranked[:SECTION_MODES]
    # every quad is a rectangle of four section nodes (structured mesh)
    corners = np.stack([sec.x[sec.quads], sec.z[sec.quads]], axis=-1)
    assert np.allclose(corners[:, 0, 1], corners[:, 1, 1])
    assert np.allclose(corners[:, 1, 0], corners[:, 2, 0])
    path = plot_soil_modes(SoilModes.of(reduced), tmp_path / "modes.png", n_modes=2)
    assert path.read_bytes()[:8] == PNG_SIGNATURE
    assert matplotlib.image.imread(path).shape[1] > 500


def _mode_rows(html: str) -> str:
    start = html.index("<h3>Soil modes kept")
    return html[start:html.index("<h3>", start + 4)]


def test_report_reads_the_soil_modes_from_the_runs(built: SimpleNamespace, tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    """With the cache empty and the mesher and eigen-solver refusing to run, the report
    draws the same mode figure (pixel for pixel) as one drawn from a freshly meshed section,
    and the same mode table as the reduction's."""
    monkeypatch.setenv("RTDST_CACHE_DIR", str(built.cache))
    reduced = cached_reduction(built.cfg)
    fresh = mode_section(build_soil(built.cfg), reduced, [p.x for p in built.cfg.platforms])
    ref = plot_soil_modes(SoilModes.of(replace(reduced, section=fresh)), tmp_path / "ref.png")
    table = reduced.mode_table()

    empty = tmp_path / "empty-cache"
    monkeypatch.setenv("RTDST_CACHE_DIR", str(empty))

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("the report re-meshed the soil or re-solved its modes")

    for target in ("rtdst.substructures.soil.build_soil", "rtdst.branch.cache.reduce_soil",
                   "rtdst.branch.reduce.reduce_soil"):
        monkeypatch.setattr(target, refuse)
    for cfg in (built.cfg, None):                     # given, and read from the first case
        out = tmp_path / f"report-{cfg is None}"
        html = build_report(built.runs, out, cfg).read_text(encoding="utf-8")
        drawn = matplotlib.image.imread(out / "figures" / "soil_modes.png")
        np.testing.assert_array_equal(drawn, matplotlib.image.imread(ref))
        rows = _mode_rows(html)
        assert rows == _mode_rows(built.html)
        assert f"{reduced.n_modes} of {reduced.n_dofs} DOFs kept" in rows
        for r in table[:12]:
            assert f"<td>{r['frequency_hz']:.3f}</td>" in rows
    assert not empty.exists() or not any(empty.iterdir())


def test_case_without_case_json_is_incomplete(built: SimpleNamespace, tmp_path: Path) -> None:
    directory = tmp_path / "running"
    directory.mkdir()
    save(built.sim, directory / "simulation.nc")
    (case,) = load_runs(tmp_path)
    assert case.status == "incomplete" and "no case.json" in case.error
    assert case.id == "running" and case.record == "elcentro" and case.simulation is not None
    assert case.paper is paper_case("elcentro", 0.07)        # PGA read from the file


def test_figures_drawn_in_worker_processes_are_those_drawn_here(built: SimpleNamespace
                                                                  ) -> None:
    """The cases' figures drawn in two worker processes (as the command line does for the
    paper's seven cases) are byte for byte those drawn in this process, and the page is the
    same but for the time it was made; one process per two cases, at most one per core."""
    out = built.out.parent / "out-parallel"  # beside the first: the same links to the runs
    html = build_report(built.runs, out, built.cfg, processes=2).read_text(encoding="utf-8")
    here = sorted(p.name for p in (built.out / "figures").iterdir())
    assert sorted(p.name for p in (out / "figures").iterdir()) == here and len(here) > 8
    for name in here:
        assert (out / "figures" / name).read_bytes() == (built.out / "figures" / name
                                                          ).read_bytes(), name
    made = re.compile(r"\d{4}-\d\d-\d\d \d\d:\d\d UTC")
    assert made.sub("", html) == made.sub("", built.html)
    assert [figure_processes(n, cores=2) for n in (1, 2, 3, 7)] == [1, 1, 1, 2]
    assert figure_processes(7, cores=1) == 1 and figure_processes(12, cores=8) == 6
