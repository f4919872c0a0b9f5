"""Soil from a gmsh mesh (design §2.1.1): the layered block meshed by gmsh is the block, bad
meshes are refused in one line, and an irregular site (sloping bedrock) runs the whole chain
with its first frequency checked against 1-D shear columns and a finer mesh."""

from __future__ import annotations

import json

import numpy as np
import pytest

import rtdst
from rtdst.branch.cache import cached_reduction
from rtdst.config import with_overrides
from rtdst.substructures.imported import SoilImportError
from rtdst.substructures.soil import build_soil
from test_soil_import import _one_line, _small

pytest.importorskip("gmsh")
pytestmark = pytest.mark.usefixtures("private_cache")

def test_gmsh_block_is_the_block(tmp_path) -> None:
    """The layered block meshed by gmsh (transfinite quads on the block's grid lines, physical
    groups per layer and platform, fixed bottom, viscoelastic sides) read as a mesh: kept
    modes within 0.5 % of the built-in block's and simulated peaks within 1 % (the issue's
    bounds; the meshes are the same, so the agreement is to round-off)."""
    from gmsh_sites import block_msh

    cfg = _small()
    mesh_cfg = with_overrides(cfg, block_msh(cfg, tmp_path / "block.msh"))
    ref, back = cached_reduction(cfg), cached_reduction(mesh_cfg)
    assert back.n_modes == ref.n_modes
    np.testing.assert_allclose(back.frequencies_hz, ref.frequencies_hz, rtol=5e-3)
    p_ref = rtdst.results.peaks(rtdst.simulate(rtdst.build(cfg)))
    p_back = rtdst.results.peaks(rtdst.simulate(rtdst.build(mesh_cfg)))
    for name, values in p_ref.items():
        for key, value in values.items():
            assert p_back[name][key] == pytest.approx(value, rel=1e-2), (name, key)


def test_mesh_problems(tmp_path) -> None:
    """A mesh without the named groups, a material off by 1000: one line each."""
    from gmsh_sites import block_msh

    cfg = _small()
    over = block_msh(cfg, tmp_path / "block.msh")
    wrong = dict(over)
    wrong["soil.mesh"] = {**over["soil.mesh"], "boundaries": {"base": "fixed"}}
    with pytest.raises(SoilImportError, match="no 1-D physical group 'base'") as info:
        build_soil(with_overrides(cfg, wrong))
    _one_line(info.value)
    missing = dict(over)
    mats = dict(over["soil.mesh"]["materials"])
    mats.pop("layer2")
    missing["soil.mesh"] = {**over["soil.mesh"], "materials": mats}
    with pytest.raises(SoilImportError, match="'layer2' have no entry"):
        build_soil(with_overrides(cfg, missing))
    for field, value, match in (("density", 2.0, "t/m³"), ("youngs_modulus", 200.0, "MPa")):
        bad = dict(over)
        mats = {**over["soil.mesh"]["materials"]}
        mats["layer1"] = {**mats["layer1"], field: value}
        bad["soil.mesh"] = {**over["soil.mesh"], "materials": mats}
        with pytest.raises(SoilImportError, match=match) as info:
            build_soil(with_overrides(cfg, bad))
        _one_line(info.value)


def _first_frequency(cfg) -> float:
    red = cached_reduction(cfg)
    return float(red.frequencies_hz[~red.is_static].min())


@pytest.mark.slow
def test_sloping_bedrock_site(tmp_path, monkeypatch) -> None:
    """An irregular site — bedrock sloping from 10 m below the surface to 15 m across the
    model, triangles — runs modes → simulate → test --no-realtime → report, and its first
    frequency lies between the 1-D shear columns' f = Vs/(4H) at its deep and shallow ends
    (the lower bound is exact for a column; the shallow end is stiffer than the whole) and
    within 2 % of a mesh twice as fine (convergence)."""
    from typer.testing import CliRunner

    from gmsh_sites import SLOPE, SOIL, sloping_msh
    from rtdst.cli import app
    from rtdst.config.loader import dumps_config
    from rtdst.substructures.soil_fe import lame

    cfg = _small()
    site = with_overrides(cfg, sloping_msh(cfg, tmp_path / "site.msh", 1.0))
    f1 = _first_frequency(site)
    vs = np.sqrt(lame(SOIL["youngs_modulus"], SOIL["poisson_ratio"])[1] / SOIL["density"])
    deep, shallow = (SLOPE["top"] - SLOPE[k] for k in ("rock_right", "rock_left"))
    assert vs / (4 * deep) < f1 < vs / (4 * shallow), (f1, vs / (4 * deep), vs / (4 * shallow))
    fine = with_overrides(cfg, sloping_msh(cfg, tmp_path / "fine.msh", 0.5))
    assert f1 == pytest.approx(_first_frequency(fine), rel=2e-2)

    monkeypatch.chdir(tmp_path)
    (tmp_path / "site.toml").write_text(dumps_config(site))
    runner = CliRunner()
    runs = tmp_path / "runs" / "site"
    runs.mkdir(parents=True)
    for args in (["modes", "site.toml", "--json", "modes.json"],
                 ["simulate", "site.toml", "--out", str(runs / "simulation.nc")],
                 ["test", "site.toml", "--no-realtime", "--lab", "ideal",
                  "--out", str(runs / "test.nc")],
                 ["report", str(tmp_path / "runs"), "--out", "report"]):
        result = runner.invoke(app, args)
        assert result.exit_code == 0, (args, result.output)
    rows = json.loads((tmp_path / "modes.json").read_text())["modes"]
    assert min(r["frequency_hz"] for r in rows if not r["static"]) == pytest.approx(f1)
    assert (tmp_path / "report" / "index.html").is_file()


@pytest.mark.parametrize("side", ["free", "fixed", "tied", "viscous"])
def test_gmsh_block_boundaries(tmp_path, side) -> None:
    """Each of the other boundary kinds on the gmsh block gives the block's soil: the same
    lowest 8 eigenvalues of (K, M) (to 1e-9) and the same total dashpot (trace of C)."""
    import scipy.linalg as la

    from gmsh_sites import block_msh

    cfg = _small(**{"soil.lateral_boundary": side, "soil.element_size": 2.0})
    fe = build_soil(cfg)
    mesh = build_soil(with_overrides(cfg, block_msh(cfg, tmp_path / "block.msh")))
    assert mesh.n_dofs == fe.n_dofs
    eig = [la.eigh(s.K.toarray(), s.M.toarray(), eigvals_only=True, subset_by_index=[0, 7])
           for s in (fe, mesh)]
    np.testing.assert_allclose(eig[1], eig[0], rtol=1e-9)
    assert mesh.C_boundary.diagonal().sum() == pytest.approx(fe.C_boundary.diagonal().sum(),
                                                             rel=1e-12, abs=0)


@pytest.mark.parametrize("side", ["viscoelastic", "tied"])
def test_gmsh_block_3d_hexahedra(tmp_path, side) -> None:
    """The 3-D block as gmsh hexahedra (extruded transfinite patches): the same lowest 6
    eigenvalues of (K, M) as the built-in block (1e-9) and the same total dashpot — the hex
    node order, the quad faces' normals and areas and the ties in x and y are the block's."""
    import scipy.sparse.linalg as spla

    from gmsh_sites import block_msh_3d

    cfg = _small(3, **{"soil.lateral_boundary": side})
    fe = build_soil(cfg)
    mesh = build_soil(with_overrides(cfg, block_msh_3d(cfg, tmp_path / "block.msh")))
    assert mesh.n_dofs == fe.n_dofs
    eig = [np.sort(spla.eigsh(s.K.tocsc(), k=6, M=s.M.tocsc(), sigma=0,
                              return_eigenvectors=False)) for s in (fe, mesh)]
    np.testing.assert_allclose(eig[1], eig[0], rtol=1e-9)
    assert mesh.C_boundary.diagonal().sum() == pytest.approx(fe.C_boundary.diagonal().sum(),
                                                             rel=1e-12, abs=1e-9)
