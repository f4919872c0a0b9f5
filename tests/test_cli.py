"""The command line end to end on a small 2-D system (what a lab user types)."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from rtdst.cli import app
from rtdst.config import paper_template

runner = CliRunner()


def _small_config(tmp_path: Path) -> Path:
    """The paper's system in 2-D on a 2 m mesh, 4 s of El Centro: seconds, not minutes."""
    text = paper_template()
    text = text.replace("dimension = 3 ", "dimension = 2 ").replace(
        "element_size = 1.0 ", "element_size = 2.0 ")
    text = text.replace('[ground_motion]\n', '[ground_motion]\nduration = 4.0\n')
    path = tmp_path / "small.toml"
    path.write_text(text)
    cfg = tomllib.loads(text)
    assert cfg["soil"]["dimension"] == 2 and cfg["ground_motion"]["duration"] == 4.0
    return path


@pytest.fixture(autouse=True)
def _private_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setenv("RTDST_CACHE_DIR", str(tmp_path / "cache"))


def test_init_writes_the_paper_system_and_refuses_to_overwrite(tmp_path: Path):
    path = tmp_path / "paper.toml"
    result = runner.invoke(app, ["init", str(path)])
    assert result.exit_code == 0, result.output
    assert path.read_text() == paper_template()
    again = runner.invoke(app, ["init", str(path)])
    assert again.exit_code == 2
    assert "exists; pass --force" in again.output


def test_bad_config_gives_one_line_per_problem(tmp_path: Path):
    path = tmp_path / "bad.toml"
    path.write_text(paper_template().replace('platform = "P2"', 'platform = "P7"')
                    .replace("thickness = 3.0\n", "thickness = 2.0\n"))
    result = runner.invoke(app, ["simulate", str(path)])
    assert result.exit_code == 2
    assert "2 problem(s)" in result.output
    assert "buildings[1].platform: building 'S2' stands on platform 'P7'" in result.output
    assert "soil.layers: layer thicknesses add up to 14 m" in result.output


def test_records_lists_the_built_in_waves():
    result = runner.invoke(app, ["records"])
    assert result.exit_code == 0
    for name in ("elcentro", "artificial", "tianjin"):
        assert name in result.output


def test_modes_and_simulate(tmp_path: Path):
    config = _small_config(tmp_path)
    table = tmp_path / "modes.json"
    vtk = tmp_path / "modes.vtu"
    result = runner.invoke(app, ["modes", str(config), "--json", str(table), "--vtk", str(vtk)])
    assert result.exit_code == 0, result.output
    rows = json.loads(table.read_text())["modes"]
    assert rows[-1]["cumulative"] >= 0.95
    assert vtk.stat().st_size > 0

    out, summary = tmp_path / "run.nc", tmp_path / "run.json"
    result = runner.invoke(app, ["simulate", str(config), "--pga", "0.1", "--out", str(out),
                                 "--summary", str(summary), "--dt", "1/512"])
    assert result.exit_code == 0, result.output
    peaks = json.loads(summary.read_text())
    assert set(peaks) == {"S1", "S2"}
    assert peaks["S1"]["top_displacement"] > 0

    from rtdst.results import open_result

    ds = open_result(out)
    assert ds.attrs["soil_order"] == "reduced"
    assert ds.sizes["time"] == 4 * 512 + 1
    assert np.isclose(np.abs(ds["S1_displacement"].values[:, -1]).max(),
                      peaks["S1"]["top_displacement"])
    assert "S1" in result.output and "top displacement" in result.output
