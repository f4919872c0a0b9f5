"""On-line model updating (design §14): its settings, the compiled UKF against filterpy's, the
estimates on a simulated specimen of known parameters, and the loop with updating on and off."""

from __future__ import annotations

import pytest

from rtdst.config import ConfigError, paper_config, with_overrides


def _one_problem(updates: dict) -> tuple[str, str]:
    with pytest.raises(ConfigError) as info:
        with_overrides(paper_config(), updates)
    assert len(info.value.problems) == 1, info.value.problems
    return info.value.problems[0]


def test_bad_updating_settings_get_one_clear_line_each():
    """A parameter S1 does not have, a twin map that does not fit, a negative noise."""
    field, reason = _one_problem({"model_updating.enabled": True,
                                  "model_updating.parameters": ["stiffness", "damping"]})
    assert field == "model_updating.parameters[1]" and "'stiffness'" in reason
    field, reason = _one_problem({"model_updating.enabled": True,
                                  "buildings[0].yield_force": None})
    assert field == "model_updating.parameters"
    assert "'S1' has no yield_force or hardening_ratio (it is elastic" in reason
    field, reason = _one_problem({"model_updating.enabled": True,
                                  "model_updating.twin": {"S2": [1, 2, 3]}})
    assert field == "model_updating.twin.S2" and "gives 3 storeys but 'S2' has 4" in reason
    field, reason = _one_problem({"model_updating.enabled": True,
                                  "model_updating.twin": {"S2": [1, 2, 5, 4]}})
    assert field == "model_updating.twin.S2" and "storeys [5] do not exist in 'S1'" in reason
    field, reason = _one_problem({"model_updating.enabled": True,
                                  "model_updating.twin": {"S1": [1, 2, 3, 4]}})
    assert "'S1' is not a numerical building (numerical: S2)" in reason
    field, reason = _one_problem({"model_updating.state_noise": -0.1})
    assert field == "model_updating.state_noise" and "greater than or equal to 0" in reason
    field, reason = _one_problem({"model_updating.measurement_noise": -1.0})
    assert field == "model_updating.measurement_noise"
    field, reason = _one_problem({"test.virtual_lab.specimen_hardening_scale": 200.0})
    assert field == "test.virtual_lab.specimen_hardening_scale" and "above 1" in reason


def test_a_fitting_twin_map_and_the_specimen_ratios_are_taken():
    cfg = with_overrides(paper_config(), {
        "model_updating.enabled": True, "model_updating.twin": {"S2": [1, 1, 2, 4]},
        "test.virtual_lab.specimen_hardening_scale": 2.0})
    assert cfg.model_updating.twin == {"S2": [1, 1, 2, 4]}
    from rtdst.lab.factory import specimen_for
    from rtdst.substructures.building import build_building

    s1 = build_building(cfg.buildings[0])
    assert specimen_for(cfg, s1).alpha == pytest.approx(2.0 * s1.alpha, rel=1e-15)
