"""Configuration without detours (design §13.3): the record as recorded, a fixed base without
soil data, a soil-only study, an explicit uniform or travelling excitation.

Each case is checked through the file a user writes (``rtdst init``'s template edited as a
user would) and, where a command is involved, through the command line.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from rtdst import exitcodes
from rtdst.cli import app
from rtdst.config import ConfigError, loads_config, paper_config, paper_template, with_overrides
from rtdst.motion import G, load_record, prepare
from rtdst.motion.travelling import platform_waves, soil_load_groups

runner = CliRunner()

# A fixed-base building alone: no [[soil.layers]], no [[platforms]], no platform named.
_RIGID = """
title = "fixed-base S2"
[soil]
kind = "rigid"
[[buildings]]
name = "S2"
floor_masses = [1700.0, 1700.0, 1700.0, 1540.0]
storey_heights = [0.68, 0.63, 0.63, 0.63]
storey_stiffness = [3.87e6, 4.86e6, 4.86e6, 4.86e6]
[ground_motion]
duration = 3.0
[analysis]
rate_hz = 256.0
"""


pytestmark = pytest.mark.usefixtures("private_cache")


def _without_buildings(text: str) -> str:
    """The template with every [[buildings]] table (and what follows it up to the next
    top-level table) removed: the soil and its platforms only."""
    head, _, rest = text.partition("\n[[buildings]]\n")
    _, _, tail = rest.partition("\n[ground_motion]\n")
    return head + "\n[ground_motion]\n" + tail


# --- the record as recorded -----------------------------------------------------------------

def test_pga_record_in_a_file_keeps_the_recorded_amplitude():
    """``pga_g = "record"``: the prepared input has El Centro's own PGA (the stored samples,
    not 0.07 g); only resampling to the analysis step (a linear interpolation) may lower it."""
    text = paper_template().replace("pga_g = 0.07 ", 'pga_g = "record" ')
    cfg = loads_config(text)
    assert cfg.ground_motion.pga_g == "record" and cfg.ground_motion.scale_to_pga_g is None
    raw = load_record("elcentro")
    rec = prepare(cfg.ground_motion, raw.dt)            # same step: no interpolation
    assert rec.pga == pytest.approx(raw.pga, rel=1e-12)
    assert raw.pga / G > 0.2                            # far from the 0.07 g default
    assert not any("scaled" in step for step in rec.processing)


def test_pga_must_be_a_positive_number_or_record():
    with pytest.raises(ConfigError) as info:
        with_overrides(paper_config(), {"ground_motion.pga_g": "recorded"})
    assert info.value.problems[0][0].startswith("ground_motion.pga_g")


def test_cli_pga_record_and_bad_values(tmp_path: Path):
    path = tmp_path / "rigid.toml"
    path.write_text(_RIGID)
    raw_pga = load_record("elcentro").pga / G
    def shown_pga(output: str) -> float:
        return float(output.split("(PGA ")[1].split(" g)")[0])

    # 3 s of El Centro hold its peak (at 2.1 s); 256 Hz resampling keeps it to 1 %
    scaled = runner.invoke(app, ["simulate", str(path), "--pga", "0.1"])
    assert scaled.exit_code == 0, scaled.output
    assert shown_pga(scaled.output) == pytest.approx(0.1, rel=0.01)
    result = runner.invoke(app, ["simulate", str(path), "--pga", "record"])
    assert result.exit_code == 0, result.output
    assert shown_pga(result.output) == pytest.approx(raw_pga, rel=0.01)
    for bad in ("recorded", "-0.2", "0"):
        out = runner.invoke(app, ["simulate", str(path), "--pga", bad])
        assert out.exit_code == 2 and "--pga" in out.output, out.output


# --- a rigid base needs no soil data --------------------------------------------------------

def test_rigid_base_needs_no_layers_or_platforms():
    cfg = loads_config(_RIGID)
    assert cfg.soil.layers == [] and cfg.platforms == []
    assert cfg.buildings[0].platform is None


def test_fe_soil_still_needs_layers_and_platforms():
    text = _RIGID.replace('kind = "rigid"', 'kind = "fe"')
    with pytest.raises(ConfigError) as info:
        loads_config(text)
    fields = dict(info.value.problems)
    assert "at least one [[soil.layers]]" in fields["soil.layers"]
    assert "needs a platform on an FE soil" in fields["buildings[0].platform"]


def test_building_without_platform_takes_the_record_itself():
    """On a rigid base a building without a platform moves exactly as the same building on
    the first platform under uniform excitation (both take ü_g1 unchanged)."""
    from rtdst.workflow import build, simulate

    alone = simulate(build(loads_config(_RIGID)))
    on_platform = with_overrides(paper_config(), {
        "soil.kind": "rigid", "ground_motion.excitation": "uniform",
        "ground_motion.duration": 3.0, "analysis.rate_hz": 256.0,
        "buildings[1].platform": "P1"})
    ref = simulate(build(on_platform))
    np.testing.assert_allclose(alone["S2_displacement"].values, ref["S2_displacement"].values,
                               rtol=0, atol=1e-12 * np.abs(ref["S2_displacement"].values).max())


# --- a soil study needs no building ---------------------------------------------------------

def test_modes_on_a_soil_only_configuration(tmp_path: Path):
    text = _without_buildings(paper_template()).replace(
        "dimension = 3 ", "dimension = 2 ").replace("element_size = 1.0 ", "element_size = 2.0 ")
    path = tmp_path / "soil.toml"
    path.write_text(text)
    assert loads_config(text).buildings == []
    result = runner.invoke(app, ["modes", str(path)])
    assert result.exit_code == 0, result.output
    assert "soil modes kept" in result.output
    sim = runner.invoke(app, ["simulate", str(path)])
    assert sim.exit_code == exitcodes.BAD_INPUT
    assert "no [[buildings]]" in sim.output


# --- uniform or travelling excitation -------------------------------------------------------

def test_uniform_excitation_is_one_undelayed_input():
    cfg = with_overrides(paper_config(), {"ground_motion.excitation": "uniform"})
    waves = platform_waves(cfg)
    np.testing.assert_array_equal(waves.delay, [0.0, 0.0])
    np.testing.assert_array_equal(waves.amplitude, [1.0, 1.0])
    groups, soil = soil_load_groups(cfg, np.linspace(0, 30, 7))     # soil_load = "zones"
    assert len(soil) == 1 and np.all(groups == 0)


def test_travelling_is_the_default_and_infinite_velocity_means_no_delay():
    cfg = paper_config()
    assert cfg.ground_motion.excitation == "travelling"
    waves = platform_waves(cfg)
    assert waves.delay[1] == pytest.approx(6.0 / 250.0)               # d / v (Eq. 14)
    text = paper_template().replace("velocity = 250.0 ", "velocity = inf ")
    cfg = loads_config(text)
    assert math.isinf(cfg.ground_motion.travelling_wave.velocity)
    waves = platform_waves(cfg)
    np.testing.assert_array_equal(waves.delay, [0.0, 0.0])
    assert waves.amplitude[1] == pytest.approx(0.95)                  # γ still applies


def test_template_documents_each_choice():
    text = paper_template()
    for phrase in ('"record" = as recorded', 'excitation = "travelling"', '"uniform" = the same',
                   "inf = no delay", "no [[soil.layers]] or [[platforms]] needed",
                   "With no [[buildings]] at all"):
        assert phrase in text, phrase
