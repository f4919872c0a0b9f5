"""Configuration: the paper template round-trips, and every bad input gets its own message.

The messages are part of the interface (a lab user reads them), so their text is tested.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from rtdst.config import (
    ConfigError,
    dumps_config,
    load_config,
    loads_config,
    paper_config,
    paper_template,
    with_overrides,
)


def _paper_dict() -> dict:
    return tomllib.loads(paper_template())


def _problems(data: dict | str) -> list[tuple[str, str]]:
    text = data if isinstance(data, str) else dumps_config_dict(data)
    with pytest.raises(ConfigError) as info:
        loads_config(text, "test.toml")
    return info.value.problems


def dumps_config_dict(data: dict) -> str:
    from rtdst.config.loader import to_toml

    return to_toml(data)


def test_paper_template_values_match_design():
    """design §3 table: the defaults `rtdst init` writes."""
    cfg = paper_config()
    assert (cfg.soil.length, cfg.soil.width, cfg.soil.depth) == (30.0, 15.0, 15.0)
    assert [la.thickness for la in cfg.soil.layers] == [3.6, 8.4, 3.0]
    assert [la.youngs_modulus for la in cfg.soil.layers] == [2.1e8, 3.6e8, 4.3e8]
    assert [p.x for p in cfg.platforms] == [12.0, 18.0]
    s1, s2 = cfg.buildings
    assert s1.role == "physical" and s2.role == "numerical"
    assert s1.fixed_base_period == 0.42
    assert s2.storey_stiffness == [3.87e6, 4.86e6, 4.86e6, 4.86e6]
    assert s1.floor_masses == [1700.0, 1700.0, 1700.0, 1540.0]
    assert cfg.ground_motion.travelling_wave.velocity == 250.0
    assert cfg.analysis.rate_hz == 1024.0


def test_every_template_value_says_where_it_comes_from():
    for line in paper_template().splitlines():
        code = line.split("#", 1)[0].strip()
        if "=" in code and not code.startswith("["):
            key = code.split("=")[0].strip()
            if key in {"name", "platform", "x", "y", "length", "width", "thickness",
                       "youngs_modulus", "density", "poisson_ratio", "title"}:
                continue  # grouped values documented by the comment above their table
            assert "#" in line, f"no source comment on: {line!r}"


def test_dump_and_load_round_trip():
    cfg = paper_config()
    assert loads_config(dumps_config(cfg)) == cfg


def test_file_that_does_not_parse(tmp_path: Path):
    path = tmp_path / "bad.toml"
    path.write_text("[soil\nlength = 3\n")
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert str(path) in str(info.value)
    assert "is not valid TOML" in str(info.value)


def test_missing_file(tmp_path: Path):
    with pytest.raises(ConfigError, match="cannot be read"):
        load_config(tmp_path / "nope.toml")


def test_layers_that_do_not_fill_the_depth():
    data = _paper_dict()
    data["soil"]["layers"][1]["thickness"] = 5.0
    problems = _problems(data)
    assert problems == [("soil.layers", "layer thicknesses add up to 11.6 m but soil.depth is "
                         "15 m; the layers must fill the depth exactly")]


def test_platform_outside_the_block_and_overlapping():
    data = _paper_dict()
    data["platforms"][0]["x"] = 29.5
    data["platforms"][1]["x"] = 29.0
    fields = dict(_problems(data))
    assert "reaches outside the soil block" in fields["platforms[0]"]
    assert fields["platforms[1]"] == "platform 'P2' overlaps platform 'P1'"


def test_building_on_a_platform_that_does_not_exist():
    data = _paper_dict()
    data["buildings"][1]["platform"] = "P9"
    assert _problems(data) == [(
        "buildings[1].platform",
        "building 'S2' stands on platform 'P9', which does not exist (platforms: 'P1', 'P2')",
    )]


def test_non_positive_masses_and_stiffness_each_reported():
    data = _paper_dict()
    data["buildings"][0]["floor_masses"][2] = 0.0
    data["buildings"][1]["storey_stiffness"][0] = -3.0
    fields = dict(_problems(data))
    assert fields["buildings[0].floor_masses"] == "must be positive; entries [2] are not ([0.0])"
    assert fields["buildings[1].storey_stiffness"] == (
        "must be positive; entries [0] are not ([-3.0])")


def test_unknown_record_name():
    data = _paper_dict()
    data["ground_motion"]["record"] = "kobe-nonexistent"
    field, reason = _problems(data)[0]
    assert field == "ground_motion.record"
    assert reason.startswith("'kobe-nonexistent' is neither a built-in record (")
    assert "elcentro" in reason


def test_field_errors_name_the_field():
    data = _paper_dict()
    data["soil"]["element_size"] = -1.0
    data["soil"]["lateral_boundary"] = "sticky"
    data["soil"]["colour"] = "brown"
    fields = dict(_problems(data))
    assert fields["soil.element_size"] == "Input should be greater than 0"
    assert "'free', 'fixed', 'tied', 'viscous' or 'viscoelastic'" in fields[
        "soil.lateral_boundary"]
    assert fields["soil.colour"] == "unknown field (check its spelling and section)"


def test_storey_lists_of_wrong_length():
    data = _paper_dict()
    data["buildings"][0]["storey_heights"] = [0.68, 0.63]
    assert _problems(data) == [(
        "buildings[0].storey_heights",
        "has 2 entries but floor_masses has 4; give one value per storey, bottom-up",
    )]


def test_overrides_are_validated():
    cfg = with_overrides(paper_config(), {"ground_motion.pga_g": 0.2,
                                          "buildings[0].role": "numerical"})
    assert cfg.ground_motion.pga_g == 0.2 and cfg.buildings[0].role == "numerical"
    with pytest.raises(ConfigError, match="no such setting"):
        with_overrides(paper_config(), {"soil.layers[7].density": 1.0})
    with pytest.raises(ConfigError, match="Input should be greater than 0"):
        with_overrides(paper_config(), {"ground_motion.pga_g": -0.1})


def test_the_configuration_lists_exactly_the_records_and_compensators_the_stages_build():
    """The names `rtdst.config.registry` accepts are the ones motion and the loop build
    (design §10.5): validation at the configuration's level cannot drift from what exists; a
    compensator registered later (a plug-in) becomes a method a configuration may name."""
    from rtdst.config.registry import (
        BUILTIN_COMPENSATORS,
        BUILTIN_RECORDS,
        check_listed,
        compensation_methods,
    )
    from rtdst.config.schema import Compensation
    from rtdst.motion.records import known_records
    from rtdst.realtime.compensation import compensator_names, register
    from rtdst.realtime.compensation.none import NoCompensation

    assert set(known_records()) == set(BUILTIN_RECORDS)
    assert set(BUILTIN_COMPENSATORS) <= set(compensator_names()) == set(compensation_methods())
    with pytest.raises(ValueError, match=r"not listed in rtdst\.config\.registry"):
        check_listed("built-in record", "kobe", BUILTIN_RECORDS)
    with pytest.raises(ValueError, match="unknown compensation method 'plug-in"):
        Compensation(method="plug-in (config test)")
    register("plug-in (config test)")(type("PlugIn", (NoCompensation,), {}))
    assert Compensation(method="plug-in (config test)").method == "plug-in (config test)"
