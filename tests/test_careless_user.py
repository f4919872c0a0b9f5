"""Every input of ``rtdst`` tried as a careless user would (design §9.7): the files editors
and spreadsheets save, values in the wrong unit, empty inputs, options asking for more than
the machine has. Each case is one table row — the command, the files it reads, the exit code
(README: 0 ran, 2 bad input, 4 lab) and a substring of the one line that says what and where
— so that the sweep stays swept. Cases that must build a model run the 2-D paper system on a
2 m mesh for half a second of record; most fail in validation before any model is built.
"""

from __future__ import annotations

import codecs
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from rtdst.campaign.runner import WORKER_BYTES, check_workers
from rtdst.cli import app
from rtdst.config import paper_template
from rtdst.config.sizes import SizeError
from rtdst.motion import load_record

runner = CliRunner()
pytestmark = pytest.mark.usefixtures("private_cache")

SMALL = ["--set", "soil.dimension=2", "--set", "soil.element_size=2.0", "--duration", "0.5"]
"""The 2-D paper system on a 2 m mesh, half a second: a model built in about a second."""

_ACC = [0.05 * math.sin(k / 7) for k in range(200)]
_ROWS = [(0.01 * k, a) for k, a in enumerate(_ACC)]


def _two_column(sep: str = "\t", comma: bool = False, end: str = "\n") -> str:
    lines = [f"{t:.2f}{sep}{a:.5f}" for t, a in _ROWS]
    if comma:
        lines = [line.replace(".", ",") for line in lines]
    return end.join(lines) + end


def _one_column(comma: bool = False, header: str = "") -> str:
    values = [f"{a:.5f}" for a in _ACC]
    text = "\n".join(values) + "\n"
    return header + (text.replace(".", ",") if comma else text)


def _at2(npts_line: str, body: str) -> str:
    return ("PEER NGA STRONG MOTION DATABASE RECORD\nImperial Valley 1940, El Centro\n"
            f"ACCELERATION TIME SERIES IN UNITS OF G\n{npts_line}\n{body}\n\n")


_AT2_BODY = "\n".join(" ".join(f"{a:.6E}" for a in _ACC[i:i + 5]) for i in range(0, 200, 5))
_EXCEL = (codecs.BOM_UTF8 + b'"Time";"Acc (g)"\r\n'
          + _two_column(";", comma=True, end="\r\n").encode() + b";\r\n;\r\n")
_CAMPAIGN = ('[defaults]\n"soil.dimension" = 2\n"soil.element_size" = 2.0\n'
             '"ground_motion.duration" = 0.5\n[[cases]]\nrecord = "elcentro"\npga_g = 0.07\n'
             'test = false\n')


def _config(old: str = "", new: str = "") -> str:
    text = paper_template()
    assert old in text
    return text.replace(old, new, 1)


@dataclass
class Case:
    """One careless input: ``args`` of ``rtdst``, the ``files`` it reads (name → text or
    bytes, written in the working folder), the exit ``code`` and what the output says."""

    id: str
    args: list[str]
    code: int
    says: str
    files: dict[str, str | bytes] = field(default_factory=dict)
    folders: tuple[str, ...] = ()
    keeps: tuple[str, ...] = ()
    """Files that must be as they were: nothing already recorded is lost."""


CASES = [
    # --- record files as editors and spreadsheets save them -----------------------------
    Case("record-decimal-comma-no-dt", ["simulate", "--record", "r.txt", *SMALL], 2,
         "one-column record without a time step", {"r.txt": _one_column(comma=True)}),
    Case("record-decimal-comma-dt-header", ["simulate", "--record", "r.txt", *SMALL], 0,
         "peaks", {"r.txt": _one_column(comma=True, header="dt = 0,01\n")}),
    Case("record-excel-semicolon-csv", ["simulate", "--record", "r.csv", *SMALL], 0, "peaks",
         {"r.csv": _EXCEL}),
    Case("record-utf16", ["simulate", "--record", "r.txt", *SMALL], 0, "peaks",
         {"r.txt": _two_column().encode("utf-16")}),
    Case("record-utf8-bom-crlf", ["simulate", "--record", "r.txt", *SMALL], 0, "peaks",
         {"r.txt": codecs.BOM_UTF8 + _two_column(end="\r\n").encode()}),
    Case("record-header-and-blank-lines", ["simulate", "--record", "r.csv", *SMALL], 0, "peaks",
         {"r.csv": "time (s),acc (g)\n" + _two_column(",") + "\n\n\n"}),
    Case("record-empty", ["simulate", "--record", "r.txt", *SMALL], 2,
         "r.txt: contains no acceleration values", {"r.txt": ""}),
    Case("record-header-only", ["simulate", "--record", "r.csv", *SMALL], 2,
         "contains no acceleration values", {"r.csv": "time,acc\n"}),
    Case("record-empty-cells-only", ["simulate", "--record", "r.csv", *SMALL], 2,
         "contains no acceleration values", {"r.csv": ";;\n;;\n"}),
    Case("record-time-repeats", ["simulate", "--record", "r.txt", *SMALL], 2,
         "line 3: time does not increase (0.01 s after 0.01 s on line 2)",
         {"r.txt": "0.00 0.1\n0.01 0.2\n0.01 0.3\n0.02 0.1\n"}),
    Case("record-time-in-ms", ["simulate", "--record", "r.txt", *SMALL], 0,
         "is its time column in milliseconds?",
         {"r.txt": "".join(f"{20 * k} {a:.5f}\n" for k, a in enumerate(_ACC))}),
    Case("record-in-m-s2-read-as-g", ["simulate", "--record", "r.txt", "--pga", "record",
                                      *SMALL], 0, "used as recorded peaks at 5 g",
         {"r.txt": "".join(f"{t:.2f} {100 * a:.4f}\n" for t, a in _ROWS)}),
    Case("record-at2-dt-before-npts", ["simulate", "--record", "r.AT2", *SMALL], 0, "peaks",
         {"r.AT2": _at2("DT= .0100 SEC, NPTS=  200", _AT2_BODY)}),
    Case("record-at2-cm-s2", ["simulate", "--record", "r.AT2", *SMALL], 2,
         "line 3: AT2 values must be in units of g",
         {"r.AT2": _at2("NPTS= 200, DT= .0100 SEC", _AT2_BODY).replace("UNITS OF G",
                                                                        "UNITS OF CM/S/S")}),
    Case("record-at2-decimal-comma", ["simulate", "--record", "r.AT2", *SMALL], 2,
         "a decimal comma?", {"r.AT2": _at2("NPTS= 2, DT= .0100 SEC", "0,1 0,2")}),
    Case("record-binary", ["simulate", "--record", "r.dat", *SMALL], 2,
         "r.dat: is not a text file", {"r.dat": b"\x00\x01\x02"}),
    Case("record-excel-workbook", ["simulate", "--record", "r.xlsx", *SMALL], 2,
         "r.xlsx: is a spreadsheet workbook, not text: save the sheet as CSV",
         {"r.xlsx": b"PK\x03\x04\x14\x00\x06\x00"}),
    Case("record-missing", ["simulate", "--record", "nowhere.txt", *SMALL], 2,
         "'nowhere.txt' is neither a built-in record"),
    # --- configuration files ------------------------------------------------------------
    Case("config-utf8-bom", ["simulate", "c.toml", *SMALL], 0, "peaks",
         {"c.toml": codecs.BOM_UTF8 + paper_template().encode()}),
    Case("config-utf16", ["simulate", "c.toml", *SMALL], 0, "peaks",
         {"c.toml": paper_template().encode("utf-16")}),
    Case("config-crlf-tabs", ["simulate", "c.toml", *SMALL], 0, "peaks",
         {"c.toml": paper_template().replace("\n", "\r\n").replace("  #", "\t#")}),
    Case("config-empty", ["simulate", "c.toml"], 2,
         "(file): is empty; `rtdst init paper.toml` writes", {"c.toml": ""}),
    Case("config-json", ["simulate", "c.toml"], 2, "it looks like JSON",
         {"c.toml": '{"soil": {"dimension": 2}}\n'}),
    Case("config-yaml", ["simulate", "c.yaml"], 2, "it looks like YAML",
         {"c.yaml": "soil:\n  dimension: 2\n"}),
    Case("config-latin1", ["simulate", "c.toml"], 2, "(save it as UTF-8)",
         {"c.toml": _config("# [paper]", "# [paper] °").encode("latin-1", "replace")}),
    Case("config-folder", ["simulate", "sub"], 2, "cannot be read: Is a directory",
         folders=("sub",)),
    Case("config-typo", ["simulate", "--set", "soil.dimensio=2"], 2,
         "soil.dimensio: unknown field"),
    Case("set-without-value", ["simulate", "--set", "soil.dimension"], 2,
         "--set 'soil.dimension': expected key=value"),
    # --- magnitudes in the wrong unit: legal ones warned, nonsense refused ---------------
    Case("soil-modulus-in-mpa", ["simulate", *SMALL, "--set",
                                 "soil.layers[0].youngs_modulus=210"], 0,
         "soil.layers[0].youngs_modulus = 210 Pa is implausible"),
    Case("soil-density-in-t-m3", ["simulate", *SMALL, "--set", "soil.layers[1].density=1.95"],
         0, "soil.layers[1].density = 1.95 kg/m³ is implausible"),
    Case("platform-modulus-in-gpa", ["simulate", *SMALL, "--set",
                                     "platforms[0].youngs_modulus=35"], 0,
         "platforms[0].youngs_modulus = 35 Pa is below the soil's"),
    Case("element-size-in-mm", ["simulate", *SMALL, "--set", "soil.element_size=500"], 2,
         "soil.element_size: 500 m is larger than the soil block's depth"),
    Case("storey-heights-in-mm", ["simulate", *SMALL, "--set",
                                  "buildings[1].storey_heights=[680,630,630,630]"], 0,
         "buildings[1].storey_heights has 680 m"),
    Case("floor-masses-in-tonnes", ["simulate", *SMALL, "--set",
                                    "buildings[1].floor_masses=[1.7,1.7,1.7,1.54]"], 0,
         "are floor_masses in tonnes?"),
    Case("storey-stiffness-in-kn-m", ["simulate", *SMALL, "--set",
                                      "buildings[1].storey_stiffness=[3870,4860,4860,4860]"],
         0, "buildings[1]: fixed-base first period"),
    Case("wave-speed-in-km-s", ["simulate", *SMALL, "--set",
                                "ground_motion.travelling_wave.velocity=0.25"], 0,
         "velocity = 0.25 m/s is implausible"),
    Case("damping-in-percent", ["simulate", "--set", "buildings[0].damping_ratio=5"], 2,
         "buildings[0].damping_ratio: Input should be less than 1 — it is a ratio: 0.05 for 5 %"),
    Case("damping-implausible", ["simulate", *SMALL, "--set", "buildings[0].damping_ratio=0.5"],
         0, "buildings[0].damping_ratio = 0.5 is implausible"),
    Case("pga-in-m-s2", ["simulate", *SMALL, "--pga", "9.81"], 0, "is it in m/s²?"),
    Case("pga-zero", ["simulate", "--pga", "0"], 2, "--pga must be positive"),
    Case("pga-with-unit", ["simulate", "--pga", "0.2g"], 2, "--pga '0.2g' is neither"),
    Case("pga-decimal-comma", ["simulate", "--pga", "0,2"], 2,
         "--pga '0,2' is neither a number of g nor \"record\" (a decimal comma?"),
    Case("set-decimal-comma", ["simulate", "--set", "ground_motion.pga_g=0,2"], 2,
         "--set 'ground_motion.pga_g=0,2': a decimal comma? write 0.2"),
    Case("pga-beyond-range", ["simulate", "--pga", "1e9"], 2, "ground_motion.pga_g"),
    Case("rate-coarse", ["simulate", *SMALL, "--dt", "1/20"], 0,
         "analysis.rate_hz = 20 Hz (a 50 ms step) is coarse"),
    Case("rate-zero", ["test", "--no-realtime", "--rate", "0"], 2, "analysis.rate_hz"),
    Case("dt-division-by-zero", ["simulate", "--dt", "1/0"], 2, "--dt '1/0' is not a number"),
    Case("duration-zero", ["simulate", "--duration", "0"], 2,
         "ground_motion.duration: Input should be greater than 0"),
    Case("duration-under-a-step", ["simulate", "--duration", "0.0001"], 2,
         "0.0001 s is shorter than one analysis step"),
    Case("duration-nan", ["simulate", "--duration", "nan"], 2, "should be a finite number"),
    Case("duration-past-record", ["simulate", *SMALL[:4], "--duration", "40"], 0,
         "runs past the end of record 'elcentro'"),
    Case("record-dt-on-builtin", ["simulate", *SMALL, "--set", "ground_motion.record_dt=0.001"],
         0, "ground_motion.record_dt = 0.001 s is not used"),
    Case("limits-in-g", ["test", "--no-realtime", "--lab", "replay", *SMALL, "--pga", "0.3",
                         "--set", "test.limits.acceleration=2"], 4,
         "test.limits.acceleration = 2 m/s² is below the target PGA"),
    # --- more than the machine has --------------------------------------------------------
    Case("campaign-1024-workers", ["campaign", "c.toml", "--workers", "1024", "--out", "runs"],
         2, "--workers 1024: this machine has", {"c.toml": _CAMPAIGN}),
    Case("duration-too-long-for-memory", ["simulate", "--duration", "100000", *SMALL[:4]], 2,
         "102,400,001 steps (100000 s at analysis.rate_hz = 1024)"),
    Case("soil-too-fine", ["modes", "--set", "soil.element_size=0.01"], 2,
         "use soil.element_size ≥"),
    # --- empty inputs ---------------------------------------------------------------------
    Case("campaign-empty-record", ["campaign", "c.toml"], 2,
         "cases[0].record: ", {"c.toml": _CAMPAIGN.replace('"elcentro"', '"r.txt"'),
                               "r.txt": ""}),
    Case("campaign-empty-file", ["campaign", "c.toml"], 2, "c.toml: 1 problem(s)",
         {"c.toml": ""}),
    Case("campaign-no-cases", ["campaign", "c.toml"], 2, "the campaign has no cases",
         {"c.toml": 'title = "nothing"\n'}),
    Case("report-empty-runs", ["report", "runs", "--out", "rep"], 2,
         "runs: no case runs in it", folders=("runs",)),
    Case("report-not-a-folder", ["report", "runs"], 2, "runs is not a folder of runs",
         {"runs": "x"}),
    Case("compare-empty-files", ["compare", "a.nc", "b.nc"], 2, "a.nc: not a NetCDF file",
         {"a.nc": "", "b.nc": ""}),
    # --- options --------------------------------------------------------------------------
    Case("output-suffix", ["simulate", *SMALL, "--out", "x.csv"], 0,
         "--out x.csv: written as .nc"),
    Case("output-exists", ["simulate", "--out", "x.nc"], 2, "exists; pass --force",
         {"x.nc": "an earlier run"}, keeps=("x.nc",)),
    Case("campaign-workers-keep-runs", ["campaign", "c.toml", "--workers", "99", "--out",
                                        "runs"], 2, "use --workers",
         {"c.toml": _CAMPAIGN, "runs/old/case.json": '{"status": "done"}'},
         keeps=("runs/old/case.json",)),
    Case("output-folder-missing", ["simulate", "--out", "nodir/x.nc"], 2,
         "--out nodir/x.nc: folder nodir does not exist"),
    Case("serve-port-out-of-range", ["lab", "serve", "--port", "70000"], 2,
         "Invalid value for '--port'"),
    Case("serve-on-a-missing-cpu", ["lab", "serve", "--cpu", "4096"], 2,
         "--cpu 4096: not a CPU this process may run on"),
    Case("ping-http-url", ["lab", "ping", "http://lab-pc"], 2,
         "expected tcp://host:port or udp://host:port"),
    Case("lab-url-without-port", ["test", "--lab", "tcp://lab-pc"], 2,
         "test.network.url: expected tcp://host:port or udp://host:port, got 'tcp://lab-pc'"),
    Case("identify-band-reversed", ["identify", "--band", "40,0.05"], 2,
         "--band '40,0.05': needs 0 ≤ low < high"),
]


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_careless_input(case: Case, tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    monkeypatch.chdir(tmp_path)
    for name, content in case.files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, bytes):
            (tmp_path / name).write_bytes(content)
        else:
            (tmp_path / name).write_text(content, encoding="utf-8")
    for name in case.folders:
        (tmp_path / name).mkdir()
    result = runner.invoke(app, case.args)
    output = result.output
    assert result.exit_code == case.code, output
    assert case.says in output, output
    assert "Traceback" not in output and "internal error" not in output, output
    assert "UserWarning" not in output, output        # warnings are clean lines (design §9.7)
    if case.code == 2 and "Usage:" not in output:
        assert output.count("error:") == 1, output
    warnings = [line for line in output.splitlines() if line.startswith("warning:")]
    assert len(warnings) == len(set(warnings)), output  # each warning once
    for name in case.keeps:
        assert (tmp_path / name).read_text(encoding="utf-8") == case.files[name]


def test_a_record_warning_is_shown_once_without_a_source_path(tmp_path: Path,
                                                              monkeypatch: pytest.MonkeyPatch):
    """The record check warns before the run and the excitation warns again as a Python
    warning: the console shows it once, as its own line."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "ms.txt").write_text("".join(f"{20 * k} {a}\n" for k, a in enumerate(_ACC)))
    result = runner.invoke(app, ["simulate", "--record", "ms.txt", *SMALL])
    assert result.exit_code == 0, result.output
    assert result.output.count("time step 20 s") == 1, result.output
    assert "cli.py" not in result.output and "UserWarning" not in result.output


def test_a_run_compared_with_itself_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """``rtdst compare sim.nc sim.nc`` gave 0 % errors, exit 0: now a one-line error."""
    monkeypatch.chdir(tmp_path)
    assert runner.invoke(app, ["simulate", *SMALL, "--out", "sim.nc"]).exit_code == 0
    result = runner.invoke(app, ["compare", "sim.nc", "./sim.nc"])
    assert result.exit_code == 2, result.output
    assert "compare: sim.nc is given twice" in result.output


@pytest.mark.parametrize(
    ("content", "name"),
    [
        (_EXCEL, "excel.csv"),
        (_two_column().encode("utf-16"), "utf16.txt"),
        (_two_column().encode("utf-16-le"), "utf16le-no-bom.txt"),
        (codecs.BOM_UTF8 + _two_column(end="\r\n").encode(), "bom.txt"),
        (_two_column(";", comma=True).encode(), "semicolon.csv"),
        (_two_column("\t", comma=True).encode(), "tab-comma.txt"),
        (_one_column(comma=True, header="dt = 0,01\n").encode(), "one.txt"),
        (_at2("DT= .0100 SEC, NPTS=  200", _AT2_BODY).encode(), "odd.AT2"),
    ],
)
def test_spreadsheet_formats_lose_no_sample(tmp_path: Path, content: bytes, name: str):
    """Every sample is read, the first one too (a BOM once made it a header line), at the
    step of the file (0.01 s) and with the values written (5 decimals: 5e-6 g)."""
    path = tmp_path / name
    path.write_bytes(content)
    rec = load_record(path)
    assert rec.acceleration.size == len(_ACC)
    assert rec.dt == pytest.approx(0.01, rel=1e-9)
    np.testing.assert_allclose(rec.acceleration / 9.80665, _ACC, atol=5e-6)


def test_integer_columns_with_commas_stay_columns(tmp_path: Path):
    """Commas between integers whose first column increases are separators, not decimals."""
    path = tmp_path / "ints.csv"
    path.write_text("".join(f"{k},{k % 3}\n" for k in range(10)))
    rec = load_record(path)
    assert rec.dt == 1.0 and rec.acceleration.size == 10


def test_workers_bounded_by_cores_and_memory():
    """Worker processes beyond the cores, or workers beyond the memory, are refused with the
    number that fits; threads (processes=False) are bounded by memory only."""
    with pytest.raises(SizeError, match=r"--workers 3: this machine has 2 CPU core\(s\)"):
        check_workers(3, cores=2, available=10**12)
    check_workers(2, cores=2, available=10**12)
    with pytest.raises(SizeError, match=r"use --workers 5 or fewer"):
        check_workers(8, processes=False, cores=64, available=int(5 * WORKER_BYTES / 0.8) + 1)


def _numbers(node: object, path: str = "") -> list[str]:
    """Dotted names of every number (not bool) of a configuration's data."""
    if isinstance(node, dict):
        return [n for k, v in node.items() for n in _numbers(v, f"{path}.{k}" if path else k)]
    if isinstance(node, list):
        return [n for i, v in enumerate(node) for n in _numbers(v, f"{path}[{i}]")]
    return [path] if isinstance(node, int | float) and not isinstance(node, bool) else []


def test_plausibility_never_fails_on_a_valid_configuration():
    """Every number of the paper system set to an extreme (1e-300, 1e-9, 1e9): where the
    configuration is still valid, the warnings are lines of text, never an exception."""
    from rtdst.config import ConfigError, paper_config, with_overrides
    from rtdst.config.plausible import plausibility_warnings

    base = paper_config()
    valid = 0
    for name in _numbers(base.model_dump(mode="python", exclude_none=True)):
        for value in (1e-300, 1e-9, 1e9):
            try:
                cfg = with_overrides(base, {name: value})
            except ConfigError:
                continue
            valid += 1
            lines = plausibility_warnings(cfg, test=True)
            assert all(isinstance(line, str) and line for line in lines), name
    assert valid > 50
