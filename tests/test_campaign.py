"""Campaigns: the spec's messages, the paper's programme, and runs on a local dask cluster.

The numerical work is kept tiny (2-D soil, 3 m elements, 2 s of record at 256 Hz, a private
reduction cache). Runs that monkeypatch ``rtdst.workflow`` use ``processes=False`` (workers
as threads of this process) so that the patches reach the workers.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import rtdst.workflow as workflow
from rtdst.campaign import (
    PAPER_PROGRAMME,
    load_campaign,
    loads_campaign,
    paper_campaign,
    run_campaign,
)
from rtdst.config import ConfigError, dumps_config, paper_config, with_overrides
from rtdst.results import open_result, peaks

SMALL = """
title = "small"
[defaults]
"soil.dimension" = 2
"soil.element_size" = 3.0
"ground_motion.duration" = 2.0
"analysis.rate_hz" = 256.0
"""


pytestmark = pytest.mark.usefixtures("private_cache")


def _campaign(cases: str):
    return loads_campaign(SMALL + cases, "test campaign")


def _problems(text: str, base_dir: Path | None = None) -> list[str]:
    with pytest.raises(ConfigError) as info:
        loads_campaign(text, "c.toml", base_dir)
    return [f"{field}: {reason}" for field, reason in info.value.problems]


def _mtimes(root: Path) -> dict[str, int]:
    return {str(p.relative_to(root)): p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file()}


def _perturbed_test(model, motion=None, *, realtime: bool = False, progress=None):
    """Stand-in for the real-time test: the simulation with S1's responses 5 % larger."""
    if model.config.ground_motion.pga_g > 0.1:
        raise ValueError("virtual lab lost the table")
    ds = workflow.simulate(model, motion).copy()
    for name in ("S1_displacement", "S1_acceleration", "S1_shear"):
        ds[name] = ds[name] * 1.05
    return ds


# --- the spec -------------------------------------------------------------------------------

def test_structural_problems_are_reported_together():
    problems = _problems("""
        sytem = "paper"
        [[cases]]
        record = "elcentro"
        pga = 0.2
        [[cases]]
        id = "a/b"
        record = "elcentro"
        pga_g = -0.1
    """)
    assert problems == [
        "cases[0].pga_g: Field required",
        "cases[0].pga: unknown field (check its spelling and section)",
        "cases[1].id: Value error, must be filesystem-safe: letters, digits, '.', '_', '-', '=', "
        "starting with a letter or digit, at most 120 characters",
        "cases[1].pga_g: Input should be greater than 0",
        "sytem: unknown field (check its spelling and section)",
    ]
    assert _problems("title = 'empty'") == [
        "cases: the campaign has no cases: give [[cases]] or [[sweeps]]"]


def test_every_case_problem_is_reported_before_anything_runs(tmp_path: Path):
    problems = _problems(SMALL + """
        [[cases]]
        record = "nosuch"
        pga_g = 0.07
        [[cases]]
        record = "elcentro"
        pga_g = 0.2
        overrides = { "ground_motion.travelling_wave.velocity" = -5 }
        [[cases]]
        id = "x"
        record = "tianjin"
        pga_g = 0.3
        overrides = { "soil.nosuch" = 1 }
        [[cases]]
        id = "x"
        record = "tianjin"
        pga_g = 0.07
        overrides = { "ground_motion.pga_g" = 0.3 }
        [[sweeps]]
        records = ["artificial"]
        pga_g = [0.07]
        overrides = { "soil.layers[0].youngs_modulus" = "soft" }
    """, tmp_path)
    assert problems == [
        "cases[0].record: 'nosuch' is neither a built-in record (artificial, elcentro, tianjin) "
        f"nor an existing file (looked for {tmp_path / 'nosuch'})",
        "cases[1] (elcentro-0.2g-ground_motion.travelling_wave.velocity=-5): "
        "ground_motion.travelling_wave.velocity: Input should be greater than 0",
        "cases[2] (x): soil.nosuch: unknown field (check its spelling and section)",
        "cases[3].id: case id 'x' is also that of cases[2]",
        "cases[3].overrides.ground_motion.pga_g: set it with the case's 'pga_g', not as an "
        "override",
        "sweeps[0] (artificial-0.07g-soil.layers0.youngs_modulus=soft): "
        "soil.layers[0].youngs_modulus: Input should be a valid number, unable to parse string "
        "as a number",
    ]
    assert _problems("system = 'none.toml'\n[[cases]]\nrecord = 'elcentro'\npga_g = 0.1",
                     tmp_path) == [
        f"system: 'none.toml' is neither 'paper' nor an existing system file "
        f"(looked for {tmp_path / 'none.toml'})"]
    assert _problems("[defaults]\n'soil.depth' = 0\n[[cases]]\nrecord = 'elcentro'\n"
                     "pga_g = 0.1") == ["defaults: soil.depth: Input should be greater than 0"]


def test_ids_sweeps_system_file_and_record_file(tmp_path: Path):
    (tmp_path / "sys").mkdir()
    system = with_overrides(paper_config(), {"soil.dimension": 2, "title": "my system"})
    (tmp_path / "sys" / "system.toml").write_text(dumps_config(system), encoding="utf-8")
    (tmp_path / "my wave.txt").write_text("0 0\n0.01 0.1\n0.02 -0.05\n", encoding="utf-8")
    path = tmp_path / "study.toml"
    path.write_text("""
        system = "sys/system.toml"
        [defaults]
        "analysis.rate_hz" = 256.0
        [[cases]]
        record = "ElCentro"
        pga_g = 0.2
        rigid = true
        [cases.overrides]
        "soil.layers[0].youngs_modulus" = 3e8
        [[sweeps]]
        records = ["elcentro", "my wave.txt"]
        pga_g = [0.07, 0.1]
        test = false
        [sweeps.overrides.ground_motion.travelling_wave]
        velocity = 500
    """, encoding="utf-8")
    campaign = load_campaign(path)
    assert [c.id for c in campaign.cases] == [
        "elcentro-0.2g-soil.layers0.youngs_modulus=3e08",
        "elcentro-0.07g-ground_motion.travelling_wave.velocity=500",
        "elcentro-0.1g-ground_motion.travelling_wave.velocity=500",
        "my_wave-0.07g-ground_motion.travelling_wave.velocity=500",
        "my_wave-0.1g-ground_motion.travelling_wave.velocity=500",
    ]
    first, *swept = campaign.cases
    assert first.config.title == "my system" and first.config.soil.dimension == 2
    assert first.config.soil.layers[0].youngs_modulus == 3e8
    assert first.overrides == {"analysis.rate_hz": 256.0, "soil.layers[0].youngs_modulus": 3e8}
    assert first.record == first.config.ground_motion.record == "elcentro"  # was "ElCentro"
    assert (first.test, first.rigid) == (True, True)
    assert first.rigid_config.soil.kind == "rigid" and first.config.soil.kind == "fe"
    assert [c.test for c in swept] == [False] * 4 and [c.rigid_config for c in swept] == [None] * 4
    assert {c.config.ground_motion.travelling_wave.velocity for c in swept} == {500.0}
    assert swept[2].record == "my wave.txt"
    assert swept[2].config.ground_motion.record == str(tmp_path / "my wave.txt")
    assert [c.config.ground_motion.pga_g for c in swept] == [0.07, 0.1, 0.07, 0.1]
    assert len({c.fingerprint for c in campaign.cases}) == 5


def test_paper_campaign_has_the_seven_cases():
    campaign = paper_campaign()
    assert [(c.record, c.pga_g) for c in campaign.cases] == [
        ("elcentro", 0.07), ("elcentro", 0.2), ("artificial", 0.07), ("artificial", 0.2),
        ("tianjin", 0.07), ("tianjin", 0.2), ("tianjin", 0.3)] == list(PAPER_PROGRAMME)
    assert [c.id for c in campaign.cases] == [
        "elcentro-0.07g", "elcentro-0.2g", "artificial-0.07g", "artificial-0.2g",
        "tianjin-0.07g", "tianjin-0.2g", "tianjin-0.3g"]
    for case in campaign.cases:
        gm = case.config.ground_motion
        assert (gm.record, gm.pga_g) == (case.record, case.pga_g)
        assert case.test and case.rigid and case.overrides == {}
        assert case.config.soil.kind == "fe" and case.config.soil.dimension == 3
        assert case.rigid_config.soil.kind == "rigid"
    assert campaign.case("tianjin-0.3g").pga_g == 0.3
    with pytest.raises(KeyError, match=r"no case 'tianjin-0\.4g'"):
        campaign.case("tianjin-0.4g")
    small = paper_campaign({"soil.dimension": 2}, test=False)
    assert all(c.config.soil.dimension == 2 and not c.test for c in small.cases)


# --- running ----------------------------------------------------------------------------------

def test_two_cases_on_a_local_cluster_write_their_files_and_resume_reruns_nothing(
        tmp_path: Path):
    campaign = _campaign("""
        [[cases]]
        record = "elcentro"
        pga_g = 0.07
        rigid = true
        [[cases]]
        record = "artificial"
        pga_g = 0.2
        test = false
    """)
    out = tmp_path / "runs"
    calls: list[tuple[int, int, int, int]] = []
    result = run_campaign(campaign, out, workers=2, progress=lambda *a: calls.append(a))
    assert result.done == ["elcentro-0.07g", "artificial-0.2g"] and result.failed == []
    assert result.ran == result.done and result.skipped == []
    assert calls[0] == (0, 0, 0, 2) and calls[-1] == (2, 0, 0, 2)
    assert max(running for _, running, _, _ in calls) == 2
    assert sorted(p.name for p in (out / "elcentro-0.07g").iterdir()) == [
        "case.json", "rigid.nc", "simulation.nc", "test.nc"]
    assert sorted(p.name for p in (out / "artificial-0.2g").iterdir()) == [
        "case.json", "simulation.nc"]

    assert result.case_dir("elcentro-0.07g") == out.resolve() / "elcentro-0.07g"
    record = json.loads((out / "elcentro-0.07g" / "case.json").read_text())
    assert record["status"] == "done" and record["seconds"] > 0
    assert (record["record"], record["pga_g"]) == ("elcentro", 0.07)
    assert record["overrides"]["soil.dimension"] == 2
    simulation = open_result(out / "elcentro-0.07g" / "simulation.nc")
    rigid = open_result(out / "elcentro-0.07g" / "rigid.nc")
    assert record["peaks"]["simulation"] == peaks(simulation)
    assert record["peaks"]["rigid"] == peaks(rigid)
    test = open_result(out / "elcentro-0.07g" / "test.nc")  # the real test, virtual lab
    assert record["peaks"]["test"] == peaks(test) and test.attrs["run_kind"] == "test"
    assert abs(record["comparison"]["S1"]["top_displacement"]["error_pct"]) < 5.0
    assert rigid.attrs["soil_order"] == "rigid" and simulation.attrs["soil_order"] == "reduced"
    top = record["peaks"]["simulation"]["S1"]["top_displacement"]
    assert 1e-4 < top < 0.1  # m: a few millimetres at 0.07 g
    assert record["peaks"]["rigid"]["S1"]["top_displacement"] != pytest.approx(top, rel=1e-3)

    summary = json.loads((out / "campaign.json").read_text())
    assert (summary["total"], summary["done"], summary["failed"]) == (2, 2, 0)
    assert [c["id"] for c in summary["cases"]] == result.done
    assert summary["cases"][0] == record

    before = _mtimes(out / "elcentro-0.07g") | _mtimes(out / "artificial-0.2g")
    calls.clear()
    again = run_campaign(campaign, out, workers=2, progress=lambda *a: calls.append(a))
    assert again.ran == [] and again.skipped == result.done and again.done == result.done
    assert "cluster" not in again.timings  # nothing to run: no cluster started
    assert calls[-1] == (2, 0, 0, 2)
    assert _mtimes(out / "elcentro-0.07g") | _mtimes(out / "artificial-0.2g") == before


def test_resume_reruns_only_incomplete_or_changed_cases(tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch):
    runs: list[str] = []
    simulate = workflow.simulate

    def counting(model, *args, **kwargs):
        runs.append(model.config.ground_motion.record)
        return simulate(model, *args, **kwargs)

    monkeypatch.setattr(workflow, "simulate", counting)
    cases = """
        [[cases]]
        id = "a"
        record = "elcentro"
        pga_g = 0.07
        test = false
        [[cases]]
        id = "b"
        record = "tianjin"
        pga_g = 0.07
        test = false
    """
    out = tmp_path / "runs"
    assert run_campaign(_campaign(cases), out, processes=False).done == ["a", "b"]
    assert len(runs) == 2
    assert run_campaign(_campaign(cases), out, processes=False).ran == []
    assert len(runs) == 2

    (out / "b" / "simulation.nc").unlink()  # an incomplete case
    assert run_campaign(_campaign(cases), out, processes=False).ran == ["b"]
    assert runs[2:] == ["tianjin"]

    # a file that exists but is not complete (no marker: a write killed before the end, as
    # a plain NetCDF write would leave it), and a killed write's temporary file
    sim = out / "b" / "simulation.nc"
    ds = open_result(sim)
    ds.attrs.pop("rtdst_complete")
    sim.unlink()
    ds.to_netcdf(sim)
    leftover = out / "b" / ".simulation.nc.x1y2z3.tmp"
    leftover.write_bytes(b"half a file")
    from rtdst.report.runs import load_case

    assert "simulation.nc cannot be read" in load_case(out / "b").error
    assert "incomplete result file" in load_case(out / "b").error  # the report says why
    assert run_campaign(_campaign(cases), out, processes=False).ran == ["b"]
    assert runs[3:] == ["tianjin"] and not leftover.exists()
    assert open_result(sim).attrs["rtdst_complete"] == 1
    del runs[3]

    changed = cases.replace('id = "a"', 'id = "a"\noverrides = {"analysis.rate_hz" = 128.0}')
    result = run_campaign(_campaign(changed), out, processes=False)
    assert result.ran == ["a"] and result.skipped == ["b"] and len(runs) == 4
    assert open_result(out / "a" / "simulation.nc").attrs["dt"] == 1 / 128


def test_a_failing_case_does_not_stop_the_other(tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch):
    from distributed import LocalCluster

    monkeypatch.setattr(workflow, "run_test", _perturbed_test, raising=False)
    campaign = _campaign("""
        [[cases]]
        record = "elcentro"
        pga_g = 0.07
        [[cases]]
        record = "elcentro"
        pga_g = 0.2
    """)
    out = tmp_path / "runs"
    calls: list[tuple[int, int, int, int]] = []
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                      dashboard_address=None) as cluster:
        result = run_campaign(campaign, out, scheduler=cluster.scheduler_address,
                              progress=lambda *a: calls.append(a))
    assert result.done == ["elcentro-0.07g"] and result.failed == ["elcentro-0.2g"]
    assert calls[-1] == (1, 0, 1, 2)

    good = json.loads((out / "elcentro-0.07g" / "case.json").read_text())
    s1 = good["comparison"]["S1"]
    for key in ("top_displacement", "top_acceleration", "base_shear"):
        assert s1[key]["error_pct"] == pytest.approx(5.0, abs=1e-9)
        assert s1[key]["nrms_pct"] == pytest.approx(5.0, abs=1e-9)
        assert s1[key]["delay_ms"] == pytest.approx(0.0, abs=1e-6)
    assert good["comparison"]["S2"]["base_shear"]["error_pct"] == pytest.approx(0.0, abs=1e-9)
    assert good["peaks"]["test"]["S1"]["top_displacement"] == pytest.approx(
        1.05 * good["peaks"]["simulation"]["S1"]["top_displacement"])
    assert (out / "elcentro-0.07g" / "test.nc").is_file()

    bad = json.loads((out / "elcentro-0.2g" / "case.json").read_text())
    assert bad["status"] == "failed" and bad["error"] == "virtual lab lost the table"
    assert bad["error_type"] == "ValueError" and "_perturbed_test" in bad["traceback"]
    assert "simulation" in bad["peaks"] and "comparison" not in bad
    assert (out / "elcentro-0.2g" / "simulation.nc").is_file()
    assert not (out / "elcentro-0.2g" / "test.nc").exists()
    summary = json.loads((out / "campaign.json").read_text())
    assert [c["status"] for c in summary["cases"]] == ["done", "failed"]

    monkeypatch.setattr(workflow, "run_test",
                        lambda model, motion=None, **kw: workflow.simulate(model, motion))
    again = run_campaign(campaign, out, processes=False)
    assert again.ran == ["elcentro-0.2g"] and again.failed == []


def test_a_test_that_stopped_early_fails_its_case_but_is_kept(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    def stopped(model, motion=None, *, realtime: bool = False, progress=None):
        ds = workflow.simulate(model, motion)
        ds.attrs.update(completed=0, stopped_because="non-finite soil state at step 100")
        return ds

    monkeypatch.setattr(workflow, "run_test", stopped)
    campaign = _campaign("[[cases]]\nrecord = 'elcentro'\npga_g = 0.07\n")
    (record,) = run_campaign(campaign, tmp_path / "runs", processes=False).cases
    assert record["status"] == "failed"
    assert record["error"] == "the test stopped early: non-finite soil state at step 100"
    assert record["comparison"]["S1"]["base_shear"]["error_pct"] == 0.0
    assert (tmp_path / "runs" / "elcentro-0.07g" / "test.nc").is_file()


def test_a_failed_reduction_fails_its_cases_before_the_cluster_starts(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    import rtdst.branch.cache

    def broken(cfg, progress=None):
        raise RuntimeError("eigen solution did not converge")

    monkeypatch.setattr(rtdst.branch.cache, "cached_reduction", broken)
    campaign = _campaign("""
        [[sweeps]]
        records = ["elcentro"]
        pga_g = [0.07, 0.2]
        test = false
        [[cases]]
        id = "fixed-base"
        record = "elcentro"
        pga_g = 0.07
        test = false
        overrides = { "soil.kind" = "rigid" }
    """)
    result = run_campaign(campaign, tmp_path / "runs", processes=False)
    assert result.failed == ["elcentro-0.07g", "elcentro-0.2g"] and result.done == ["fixed-base"]
    fixed, *on_soil = result.cases  # [[cases]] come before [[sweeps]]
    assert {r["error"] for r in on_soil} == {
        "soil reduction failed: eigen solution did not converge"}
    assert not (tmp_path / "runs" / "elcentro-0.07g" / "simulation.nc").exists()
    assert np.isfinite(fixed["peaks"]["simulation"]["S1"]["top_displacement"])


def test_a_soil_too_fine_for_the_machine_fails_its_cases_before_anything_runs(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    import rtdst.config.sizes

    monkeypatch.setattr(rtdst.config.sizes, "available_bytes", lambda: int(1e8))  # 100 MB
    campaign = _campaign("""
        [[cases]]
        id = "fine"
        record = "elcentro"
        pga_g = 0.07
        test = false
        overrides = { "soil.element_size" = 0.1 }
    """)
    (record,) = run_campaign(campaign, tmp_path / "runs", processes=False).cases
    assert record["status"] == "failed"
    assert record["error"].startswith("soil reduction failed: soil.element_size = 0.1 m")
    assert "use soil.element_size ≥" in record["error"]
