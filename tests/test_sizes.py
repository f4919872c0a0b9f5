"""Sizes are checked before anything large is allocated (design §9.6): the soil's DOFs and
the run's steps × channels against the memory available, with a message saying what to
change; records with an implausible time step are flagged."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from rtdst.cli import app
from rtdst.config import paper_config, with_overrides
from rtdst.config.sizes import (
    SizeError,
    available_bytes,
    check_soil_size,
    check_steps,
    record_warnings,
    soil_bytes,
    soil_dofs,
)
from rtdst.workflow import check_run_size

GB = 1e9


def test_dof_estimate_brackets_the_meshes_built():
    """Measured meshes (this project's soil builder): paper 3-D soil at 1 m, 30 294 DOFs; at
    0.75 m, 62 436; 2-D at 0.5 m, 3 906; at 0.25 m, 15 006. The estimate may be high (it
    counts a grid line per layer interface and platform edge) but never low."""
    measured = {(1.0, 3): 30_294, (0.75, 3): 62_436, (0.5, 2): 3_906, (0.25, 2): 15_006}
    for (h, dim), dofs in measured.items():
        cfg = with_overrides(paper_config(), {"soil.element_size": h, "soil.dimension": dim})
        assert dofs <= soil_dofs(cfg) <= 1.5 * dofs


def test_a_tiny_element_size_is_refused_with_what_to_change():
    cfg = with_overrides(paper_config(), {"soil.element_size": 0.1})
    assert soil_bytes(cfg) > 100 * GB
    with pytest.raises(SizeError, match=r"soil\.element_size = 0\.1 m .* use soil\.element_size"
                                        r" ≥ [0-9.]+ m") as error:
        check_soil_size(cfg, available=16 * GB)
    suggested = float(str(error.value).split("≥ ")[1].split(" m")[0])
    check_soil_size(with_overrides(paper_config(), {"soil.element_size": suggested}),
                    available=16 * GB)  # the advice is enough
    assert check_soil_size(paper_config(), available=16 * GB) < 1 * GB


@pytest.mark.parametrize(("overrides", "what"), [
    ({"analysis.rate_hz": 1e5}, "analysis.rate_hz"),
    ({"ground_motion.time_scale": 1e3}, "ground_motion.time_scale = 1000"),
    ({"ground_motion.duration": 1e5}, "ground_motion.duration"),
])
def test_too_many_steps_are_refused_before_allocating(overrides, what):
    cfg = with_overrides(paper_config(), overrides)
    with pytest.raises(SizeError, match=r"steps .* need about .* GB") as error:
        check_run_size(cfg, test=True, available=8 * GB)
    assert what in str(error.value)
    assert check_steps(paper_config(), 31.0, test=True, available=8 * GB) == 31 * 1024 + 1


def test_a_record_with_its_time_in_milliseconds_is_flagged_and_refused(tmp_path: Path):
    rng = np.random.default_rng(3)
    path = tmp_path / "ms.txt"
    t_ms = np.arange(8000) * 5.0  # 40 s at 5 ms, the time column written in ms
    np.savetxt(path, np.column_stack([t_ms, 0.1 * rng.standard_normal(8000)]))
    cfg = with_overrides(paper_config(), {"ground_motion.record": str(path)})
    assert record_warnings("ms", 5.0, 40_000.0)[0].endswith("in milliseconds?")
    assert record_warnings("ok", 0.01, 40.0) == []
    with pytest.raises(SizeError, match=r"39995 s at analysis\.rate_hz"):  # 7999 × 5 s
        check_run_size(cfg, test=False, available=8 * GB)
    short = with_overrides(cfg, {"ground_motion.duration": 10.0})
    (warning,) = check_run_size(short, test=False, available=8 * GB)
    assert "time step 5 s" in warning and "milliseconds" in warning


def test_the_command_line_refuses_with_one_line():
    result = CliRunner().invoke(app, ["modes", "--set", "soil.element_size=0.02"])
    assert result.exit_code == 2 and "soil.element_size" in result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)
    assert available_bytes() > 0


def test_a_run_reads_its_record_once(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """``rtdst simulate`` reads the configured record once: the size check and the excitation
    share it (a record file is read, decoded and parsed each time); so does
    :func:`~rtdst.workflow.excitation_for` alone (it checks the raw record, then prepares it)."""
    import rtdst.motion.processing
    import rtdst.workflow

    reads: list[str] = []

    def counting(name, *args, **kwargs):
        reads.append(str(name))
        return load(name, *args, **kwargs)

    load = rtdst.workflow.load_record
    monkeypatch.setattr(rtdst.workflow, "load_record", counting)
    monkeypatch.setattr(rtdst.motion.processing, "load_record", counting)
    path = tmp_path / "r.txt"
    np.savetxt(path, np.column_stack([0.01 * np.arange(200), 0.05 * np.sin(np.arange(200) / 7)]))
    result = CliRunner().invoke(app, ["simulate", "--set", "soil.kind=rigid", "--set",
                                      "analysis.rate_hz=256", "--record", str(path)])
    assert result.exit_code == 0, result.output
    assert reads == [str(path)]
    cfg = with_overrides(paper_config(), {"soil.kind": "rigid", "ground_motion.record": str(path)})
    reads.clear()
    exc = rtdst.workflow.excitation_for(rtdst.workflow.build(cfg))
    assert reads == [str(path)] and exc.platform.shape[0] == exc.time.size > 1000
