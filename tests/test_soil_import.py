"""Soil from outside (design §2.1.1): matrices and modes read back, and bad input refused.

The round trip is the acceptance check of the import: the built-in block written as Matrix
Market, as Harwell–Boeing and as modes, and read back, must give the same kept modes
(frequencies to 1e-10 relative) and the same simulation (S1, S2 histories to 1e-9 of their
peak) as the block itself — the files hold every digit, so any difference is a bug of the
reader (DOF map, boundary, platform nodes, loads), not of round-off.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.io as sio
import scipy.sparse as sp

import rtdst
from rtdst.branch.cache import cached_reduction
from rtdst.branch.modes_file import ModesFileError, write_modes
from rtdst.config import ConfigError, SystemConfig, load_config, paper_config, with_overrides
from rtdst.results import response
from rtdst.substructures.imported import SoilImportError, read_matrices, write_matrices
from rtdst.substructures.soil import build_soil

pytestmark = pytest.mark.usefixtures("private_cache")

RESPONSES = ("top_displacement", "top_acceleration", "base_shear")


def _small(dim: int = 2, **more) -> SystemConfig:
    """The paper's system, coarse and short: 2-D (or 3-D) soil, 2 s of El Centro."""
    updates = {"soil.dimension": dim, "ground_motion.duration": 2.0, "analysis.rate_hz": 256.0}
    if dim == 3:
        updates.update({"soil.element_size": 2.5, "soil.width": 10.0})
    return with_overrides(paper_config(), {**updates, **more})


def _histories(cfg) -> dict[str, np.ndarray]:
    ds = rtdst.simulate(rtdst.build(cfg))
    return {f"{b} {k}": np.asarray(response(ds, b, k)) for b in ("S1", "S2") for k in RESPONSES}


def _same_run(cfg, other) -> None:
    """Same kept modes (1e-10 relative) and histories (1e-9 of each peak)."""
    ref, back = cached_reduction(cfg), cached_reduction(other)
    np.testing.assert_allclose(back.frequencies_hz, ref.frequencies_hz, rtol=1e-10)
    assert back.n_modes == ref.n_modes
    h_ref, h_back = _histories(cfg), _histories(other)
    for key, a in h_ref.items():
        peak = np.abs(a).max()
        assert peak > 0
        assert np.abs(h_back[key] - a).max() <= 1e-9 * peak, key


@pytest.fixture(scope="module")
def exported(tmp_path_factory) -> tuple[SystemConfig, Path]:
    cfg = _small()
    folder = tmp_path_factory.mktemp("export")
    fe = build_soil(cfg)
    for suffix in (".mtx", ".hb"):
        write_matrices(fe, cfg, folder / f"soil{suffix}")
    return cfg, folder


@pytest.mark.parametrize("suffix", [".mtx", ".hb"])
def test_matrices_round_trip_2d(exported, tmp_path, suffix) -> None:
    cfg, folder = exported
    # the written soil.toml carries the platforms as node sets; .hb overwrote the .toml
    # of .mtx, so point it at this format's files
    other = load_config(folder / "soil.toml")
    other = with_overrides(other, {f"soil.matrices.{k}": str(folder / f"soil_{k}{suffix}")
                                   for k in ("stiffness", "mass", "damping")})
    fe, back = build_soil(cfg), build_soil(other)
    assert (back.K != fe.K).nnz == 0 and (back.M != fe.M).nnz == 0
    _same_run(cfg, other)


@pytest.mark.slow
def test_matrices_round_trip_3d(tmp_path) -> None:
    cfg = _small(3)
    write_matrices(build_soil(cfg), cfg, tmp_path / "soil.mtx")
    _same_run(cfg, load_config(tmp_path / "soil.toml"))


@pytest.mark.parametrize("suffix", [".nc", ".npz"])
def test_modes_round_trip(tmp_path, suffix) -> None:
    cfg = _small()
    write_modes(cached_reduction(cfg), tmp_path / f"modes{suffix}")
    other = with_overrides(cfg, {"soil.kind": "modes",
                                 "soil.modes": {"file": str(tmp_path / f"modes{suffix}")}})
    _same_run(cfg, other)


def test_modes_from_shapes_at_platform_nodes(tmp_path) -> None:
    """Mode shapes at the platforms' top nodes and the participation factors Γ, as a modal
    analysis elsewhere gives them: the readout by the least squares of design §2.2 is the
    mesh's ``T_j φ`` (to 1e-12), and a uniform-load simulation matches the block's."""
    cfg = _small(**{"ground_motion.excitation": "uniform"})
    fe = build_soil(cfg)
    red = cached_reduction(cfg)
    phi = red.shapes
    owner, x, ux, uz = [], [], [], []
    for i, p in enumerate(cfg.platforms):
        top = fe.top_nodes_of(p)
        u = fe.expand(phi)[top]
        owner += [i] * top.size
        x += list(fe.node_coords[top, 0])
        ux.append(u[:, 0])
        uz.append(u[:, -1])
    gamma = red.node_mass_modes.sum(axis=0)
    np.savez(tmp_path / "modes.npz", frequency=red.frequencies_hz, damping=red.damping,
             platform_names=np.array([p.name for p in cfg.platforms]),
             platform_node_platform=np.array(owner), platform_node_x=np.array(x),
             platform_node_ux=np.vstack(ux), platform_node_uz=np.vstack(uz),
             participation_factor=gamma, is_static=red.is_static)
    other = with_overrides(cfg, {"soil.kind": "modes",
                                 "soil.modes": {"file": str(tmp_path / "modes.npz")}})
    back = cached_reduction(other)
    for name, t in red.readout.items():
        np.testing.assert_allclose(back.readout[name], t, rtol=0, atol=1e-12 * np.abs(t).max())
    _same_run(cfg, other)
    travelling = with_overrides(other, {"ground_motion.excitation": "travelling"})
    with pytest.raises(ModesFileError, match="participation factors only"):
        cached_reduction(travelling)


# --------------------------------------------------------------------------------------------
# bad input: one clear line each


@pytest.fixture
def files(tmp_path) -> tuple[SystemConfig, Path]:
    cfg = _small()
    write_matrices(build_soil(cfg), cfg, tmp_path / "soil.mtx")
    return load_config(tmp_path / "soil.toml"), tmp_path


def _one_line(error: Exception) -> str:
    text = str(error)
    assert "\n" not in text
    return text


def test_non_symmetric_stiffness(files) -> None:
    cfg, folder = files
    k = sp.lil_array(sio.mmread(folder / "soil_stiffness.mtx"))
    k[0, 1] += 1e-3 * abs(k[0, 0])
    sio.mmwrite(folder / "bad.mtx", sp.csr_array(k))
    bad = with_overrides(cfg, {"soil.matrices.stiffness": str(folder / "bad.mtx")})
    with pytest.raises(SoilImportError, match="not symmetric") as info:
        read_matrices(bad)
    _one_line(info.value)


def test_floating_model_is_singular(files) -> None:
    """Unit x translation of a model whose base is not fixed takes no force: refused."""
    cfg, folder = files
    dim = 2
    # a free block: the elastic stiffness without boundary, on every nodal DOF
    fe = build_soil(_small(**{"soil.lateral_boundary": "free"}))
    k_free = fe.K_full
    sio.mmwrite(folder / "free_k.mtx", k_free, symmetry="symmetric")
    sio.mmwrite(folder / "free_m.mtx", fe.M_full, symmetry="symmetric")
    rows = ["node,direction"] + [f"{i + 1},{'xz'[c]}" for i in range(fe.n_nodes)
                                 for c in range(dim)]
    (folder / "free_dofs.csv").write_text("\n".join(rows) + "\n")
    bad = with_overrides(cfg, {"soil.matrices.stiffness": str(folder / "free_k.mtx"),
                               "soil.matrices.mass": str(folder / "free_m.mtx"),
                               "soil.matrices.damping": None,
                               "soil.matrices.dofs": str(folder / "free_dofs.csv")})
    with pytest.raises(SoilImportError, match="singular: a rigid x translation") as info:
        read_matrices(bad)
    _one_line(info.value)
    # naming the base (z = 0) as fixed gives the block with free sides back, exactly
    fixed = with_overrides(bad, {"soil.matrices.fixed": {"box": [-1.0, 31.0, 0.0, 0.0]}})
    back = read_matrices(fixed)
    assert back.n_dofs == fe.n_dofs
    assert abs(back.K - fe.K).max() <= 1e-9 * abs(fe.K).max()


def test_indefinite_stiffness(files) -> None:
    cfg, folder = files
    k = sio.mmread(folder / "soil_stiffness.mtx").tocsr()
    sio.mmwrite(folder / "neg.mtx", k - 1e3 * sp.eye_array(k.shape[0]) * abs(k).max(),
                symmetry="symmetric")
    bad = with_overrides(cfg, {"soil.matrices.stiffness": str(folder / "neg.mtx")})
    with pytest.raises(SoilImportError, match="not positive definite"):
        read_matrices(bad)


def test_dof_map_size_mismatch(files) -> None:
    cfg, folder = files
    lines = (folder / "soil_dofs.csv").read_text().splitlines()
    (folder / "short.csv").write_text("\n".join(lines[:-2]) + "\n")
    bad = with_overrides(cfg, {"soil.matrices.dofs": str(folder / "short.csv")})
    with pytest.raises(SoilImportError, match="DOF map does not match") as info:
        read_matrices(bad)
    _one_line(info.value)


@pytest.mark.parametrize(("which", "factor", "match"), [
    ("mass", 1e-3, "another unit system than SI"),
    ("stiffness", 1e-3, "kN/m or MN/m"),
])
def test_units_off_by_1000(files, which, factor, match) -> None:
    cfg, folder = files
    a = sio.mmread(folder / f"soil_{which}.mtx")
    sio.mmwrite(folder / "scaled.mtx", a * factor, symmetry="symmetric")
    bad = with_overrides(cfg, {f"soil.matrices.{which}": str(folder / "scaled.mtx")})
    with pytest.raises(SoilImportError, match=match) as info:
        read_matrices(bad)
    _one_line(info.value)


def test_platform_node_set_empty_or_buried(files) -> None:
    cfg, _ = files
    empty = with_overrides(cfg, {"platforms[0].nodes": {"box": [100.0, 101.0, 0.0, 1.0]}})
    with pytest.raises(SoilImportError, match="no node of the soil model"):
        cached_reduction(empty)
    buried = with_overrides(cfg, {"platforms[0].nodes": {"box": [7.0, 9.0, 9.5, 10.5]}})
    with pytest.raises(SoilImportError, match="not at the surface") as info:
        cached_reduction(buried)
    _one_line(info.value)
    unknown = with_overrides(cfg, {"platforms[0].nodes": {"nodes": [999999]}})
    with pytest.raises(SoilImportError, match="node 999999 is not a node"):
        cached_reduction(unknown)


def test_configuration_problems(tmp_path) -> None:
    """An imported soil names its section, its files exist, its platforms have node sets."""
    cfg = _small()
    with pytest.raises(ConfigError, match=r"needs a \[soil.matrices\] section"):
        with_overrides(cfg, {"soil.kind": "matrices"})
    spec = {"stiffness": "k.mtx", "mass": "m.mtx", "nodes": "n.csv", "dofs": "d.csv"}
    with pytest.raises(ConfigError) as info:
        with_overrides(cfg, {"soil.kind": "matrices", "soil.matrices": spec}, tmp_path)
    text = str(info.value)
    assert "soil.matrices.stiffness" in text and "is not an existing file" in text
    assert "platforms[0].nodes" in text and "needs its node set" in text


def test_command_line_round_trip(tmp_path, monkeypatch) -> None:
    """``rtdst modes --export`` then the written soil.toml and a modes configuration: the
    same mode table, and `init --soil` templates that load."""
    from typer.testing import CliRunner

    from rtdst.cli import app

    runner = CliRunner()
    monkeypatch.chdir(tmp_path)
    assert runner.invoke(app, ["init", "p.toml"]).exit_code == 0
    sets = ["--set", "soil.dimension=2"]
    first = runner.invoke(app, ["modes", "p.toml", *sets, "--export", "soil.mtx",
                                "--json", "a.json"])
    assert first.exit_code == 0, first.output
    back = runner.invoke(app, ["modes", "soil.toml", "--json", "b.json", "--export",
                               "modes.nc"])
    assert back.exit_code == 0, back.output
    # writing beside the configuration it reads would overwrite it: refused
    clash = runner.invoke(app, ["modes", "soil.toml", "--export", "soil.hb"])
    assert clash.exit_code == 2 and "soil.toml" in clash.output
    result = runner.invoke(app, ["init", "--soil", "modes", "m.toml"])
    assert result.exit_code == 0, result.output
    again = runner.invoke(app, ["modes", "m.toml", "--json", "c.json"])
    assert again.exit_code == 0, again.output
    import json

    tables = [json.loads(Path(f).read_text())["modes"] for f in ("a.json", "b.json", "c.json")]
    for rows in tables[1:]:
        np.testing.assert_allclose([r["frequency_hz"] for r in rows],
                                   [r["frequency_hz"] for r in tables[0]], rtol=1e-10)
    assert runner.invoke(app, ["init", "--soil", "matrices", "k.toml"]).exit_code == 0
    # the matrices template's names and boxes fit the 2-D block just exported
    assert runner.invoke(app, ["modes", "k.toml", "--show", "1"]).exit_code == 0
    wrong = runner.invoke(app, ["init", "--soil", "ansys", "x.toml"])
    assert wrong.exit_code == 2 and "choose one of" in wrong.output
    for args, message in ((["modes", "soil.toml", "--vtk", "x.vtu"], "--vtk draws"),
                          (["modes", "m.toml", "--export", "z.mtx"], "no matrices to write"),
                          (["modes", "m.toml", "--export", "z.txt"], "write .mtx or .hb")):
        refused = runner.invoke(app, args)
        assert refused.exit_code == 2 and message in refused.output, refused.output


def test_mesh_template_is_valid_but_for_its_file(tmp_path) -> None:
    """`rtdst init --soil mesh` writes a configuration whose only problem is the mesh file
    it names, which the user makes (the example soil_from_mesh.py shows how)."""
    from rtdst.config import loads_config
    from rtdst.config.templates import soil_template

    with pytest.raises(ConfigError) as info:
        loads_config(soil_template("mesh"), "template", tmp_path)
    assert [f for f, _ in info.value.problems] == ["soil.mesh.file"]


def test_full_order_imported_matrices(tmp_path) -> None:
    """`simulate --full-order` on imported matrices (the unreduced reference of the
    reduction error) is the block's: the loads and readouts of the import are exact."""
    cfg = _small(**{"soil.element_size": 2.0})
    write_matrices(build_soil(cfg), cfg, tmp_path / "soil.mtx")
    other = load_config(tmp_path / "soil.toml")
    a = rtdst.simulate(rtdst.build(cfg, "full"))
    b = rtdst.simulate(rtdst.build(other, "full"))
    for name in ("S1", "S2"):
        x, y = (np.asarray(response(d, name, "top_displacement")) for d in (a, b))
        assert np.abs(y - x).max() <= 1e-9 * np.abs(x).max()


@pytest.mark.parametrize("solver", ["pardiso", "cholmod", "superlu"])
def test_indefinite_stiffness_with_a_positive_diagonal(files, monkeypatch, solver) -> None:
    """``K − 2000 M`` (the spectrum shifted below its first mode, ω₁² ≈ 990 (rad/s)², the
    diagonal still positive): refused in one line by the reduction, whichever sparse solver
    finds it (PARDISO's or CHOLMOD's failed Cholesky, or SuperLU and then a negative
    eigenvalue)."""
    from rtdst.branch import reduce
    from rtdst.branch.reduce import ReductionError

    if solver != "superlu":
        pytest.importorskip({"pardiso": "pypardiso", "cholmod": "cholespy"}[solver])
    monkeypatch.setattr(reduce, "factorisation", lambda: solver)
    cfg, folder = files
    k = sio.mmread(folder / "soil_stiffness.mtx").tocsr()
    m = sio.mmread(folder / "soil_mass.mtx").tocsr()
    sio.mmwrite(folder / "shifted.mtx", k - 2000.0 * m, symmetry="symmetric")
    bad = with_overrides(cfg, {"soil.matrices.stiffness": str(folder / "shifted.mtx")})
    with pytest.raises(ReductionError, match="not positive definite") as info:
        cached_reduction(bad)
    _one_line(info.value)
