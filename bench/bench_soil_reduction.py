"""Benchmark: build and reduce the paper's 3-D soil D at growing mesh density (design §13.2).

    .venv/bin/python bench/bench_soil_reduction.py [--sizes 1.0 0.75 0.5] [--solver krylov]
        [--criterion participation] [--compare] [--factorisations pardiso,cholmod,superlu]
        [--json PATH | --no-json]

For every element size a *symmetric* case (the paper's platforms on the centre line: the
mirror subspaces apply) and an *asymmetric* one (platform P2 moved to y = 6.5 m: no mirror
in y, and the x mirror no longer maps the platforms onto each other, so the whole model is
solved) are meshed, assembled and reduced, each in its own process, so that its peak
resident memory (``ru_maxrss``, which counts the sparse factorisation's native memory that
``tracemalloc`` cannot see) is its own. ``--compare`` also runs the shift-invert Lanczos
solver (the one before design §13.2) on the cases of at most 40 k DOFs and checks that both
keep the same modes (frequencies within 0.1 %). ``--factorisations`` runs each case with
each sparse factorisation of ``K`` listed (design §13.2; each must be installed) and checks
that they keep the same modes; CPU time (all threads) is recorded beside the wall time. The
machine is shared: each case records the load average and a bare CPU baseline (a fixed dense
product timed just before it).

``--imported DOFS`` (design §2.1.1) instead sizes the paper's soil (``--dim``, default 2) to
about DOFS free DOFs, reduces it as the built-in block, writes it with ``rtdst modes --export``
(``--format mtx`` or ``hb``) and reduces the files as ``soil.kind = "matrices"``, each in its
own process: time and peak memory of both, and whether they keep the same modes; figures in
``bench/results/soil_import.json`` by default.

    .venv/bin/python bench/bench_soil_reduction.py --imported 200000
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _common import add_json_option, machine, write_json

_COMPARE_LIMIT = 40_000     # Lanczos on larger asymmetric models takes many minutes


def baseline_s() -> float:
    """Seconds of a fixed workload (five 800 × 800 dense products): the machine's state."""
    a = np.random.default_rng(0).standard_normal((800, 800))
    t0 = time.perf_counter()
    for _ in range(5):
        a = a @ a / 800.0
    return time.perf_counter() - t0


def case(size: float, symmetric: bool, solver: str, criterion: str,
         factorisation: str) -> dict[str, object]:
    """One reduction, timed by stage (run in a child process: its own peak memory and CPU
    time, all threads counted), with the sparse factorisation ``factorisation``."""
    from rtdst.branch import reduce
    from rtdst.branch.reduce import reduce_soil
    from rtdst.config import paper_config, with_overrides
    from rtdst.substructures.platform import platform_readout
    from rtdst.substructures.soil import build_soil

    reduce.FACTORISATIONS = (factorisation,)
    if reduce.factorisation() != factorisation:
        raise SystemExit(f"{factorisation} is not installed")
    base = baseline_s()
    updates = {"soil.element_size": size, "reduction.solver": solver,
               "reduction.criterion": criterion}
    if not symmetric:
        updates["platforms[1].y"] = 6.5
    cfg = with_overrides(paper_config(), updates)
    t0 = time.perf_counter()
    soil = build_soil(cfg)
    t_built = time.perf_counter()
    readouts = {p.name: platform_readout(soil, p) for p in cfg.platforms}
    reduced = reduce_soil(cfg, soil, readouts)
    t_reduced = time.perf_counter()
    info = reduced.info
    eigen = ~reduced.is_static
    return {
        "element_size": size, "symmetric": symmetric, "solver": solver,
        "criterion": criterion, "factorisation": factorisation, "free_dofs": int(soil.n_dofs),
        "solver_dofs": int(info["solver_dofs"]), "symmetry": info["symmetry"],
        "candidates": int(info["n_candidates"]), "eigenmodes": int(eigen.sum()),
        "modes": reduced.n_modes, "participation": float(reduced.cumulative[-1]),
        "frequencies_hz": [float(f) for f in reduced.frequencies_hz[eigen]],
        "seconds": {"mesh_and_assembly": t_built - t0,
                    "factorisation": float(info["factorisation_s"]),
                    "eigen_incl_factorisation": float(info["eigen_s"]),
                    "static_correction": float(info["static_s"]),
                    "reduction": t_reduced - t_built, "total": t_reduced - t0},
        "cpu_s": sum(resource.getrusage(resource.RUSAGE_SELF)[:2]),
        "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6,
        "baseline_s": base, "load_average": machine()["load_average"],
    }


def run_child(size: float, symmetric: bool, solver: str, criterion: str,
              factorisation: str) -> dict[str, object]:
    out = subprocess.run(
        [sys.executable, __file__, "--child", str(size), "sym" if symmetric else "asym",
         solver, criterion, factorisation], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def same_modes(a: dict[str, object], b: dict[str, object], rtol: float = 1e-3) -> bool:
    fa, fb = np.asarray(a["frequencies_hz"]), np.asarray(b["frequencies_hz"])
    return fa.size == fb.size and bool(np.all(np.abs(fa - fb) <= rtol * fb))


def _sized_config(dofs: int, dim: int):
    """The paper's system (participation criterion) in ``dim``-D with about ``dofs`` DOFs."""
    from rtdst.config import paper_config, with_overrides
    from rtdst.config.sizes import soil_dofs

    cfg = with_overrides(paper_config(), {"soil.dimension": dim,
                                          "reduction.criterion": "participation"})
    lo, hi = 0.01, 2.0
    for _ in range(40):                         # bisection on the element size
        h = (lo * hi) ** 0.5
        n = soil_dofs(with_overrides(cfg, {"soil.element_size": h}))
        lo, hi = (h, hi) if n > dofs else (lo, h)
    return with_overrides(cfg, {"soil.element_size": hi})


def import_case(role: str, dofs: int, dim: int, folder: Path, fmt: str) -> dict[str, object]:
    """``builtin``: mesh, assemble and reduce; ``export``: write the files; ``imported``: read
    the files and reduce (in a child process: its own peak memory)."""
    from rtdst.branch.reduce import reduce_soil
    from rtdst.config import load_config
    from rtdst.substructures.imported import write_matrices
    from rtdst.substructures.platform import platform_readout
    from rtdst.substructures.soil import build_soil

    base = baseline_s()
    cfg = _sized_config(dofs, dim)
    if role == "imported":
        cfg = load_config(folder / "soil.toml")
    t0 = time.perf_counter()
    soil = build_soil(cfg)
    t_built = time.perf_counter()
    if role == "export":
        files = write_matrices(soil, cfg, folder / f"soil.{fmt}")
        return {"files_mb": sum(f.stat().st_size for f in files) / 1e6,
                "seconds": time.perf_counter() - t_built}
    readouts = {p.name: platform_readout(soil, p) for p in cfg.platforms}
    reduced = reduce_soil(cfg, soil, readouts)
    t_reduced = time.perf_counter()
    return {
        "role": role, "free_dofs": int(soil.n_dofs), "modes": reduced.n_modes,
        "element_size": cfg.soil.element_size, "symmetry": reduced.info["symmetry"],
        "frequencies_hz": [float(f) for f in reduced.frequencies_hz],
        "seconds": {"read" if role == "imported" else "mesh_and_assembly": t_built - t0,
                    "reduction": t_reduced - t_built, "total": t_reduced - t0},
        "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6,
        "baseline_s": base, "load_average": machine()["load_average"],
    }


def run_import(dofs: int, dim: int, fmt: str, path: Path) -> int:
    """The ``--imported`` comparison (module docstring); writes ``path``."""
    import tempfile

    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for role in ("builtin", "export", "imported"):
            out = subprocess.run([sys.executable, __file__, "--import-child", role, str(dofs),
                                  str(dim), tmp, fmt], capture_output=True, text=True,
                                 check=True)
            rows[role] = json.loads(out.stdout.strip().splitlines()[-1])
    a, b = rows["builtin"], rows["imported"]
    same = same_modes(a, b, rtol=1e-10)
    for row in (a, b):
        sec = row["seconds"]
        print(f"{row['role']:>9}: {row['free_dofs']} DOFs ({dim}-D, h = "
              f"{row['element_size']:.4f} m), {row['modes']} modes; "
              + ", ".join(f"{k} {v:.2f} s" for k, v in sec.items())
              + f"; peak {row['peak_rss_gb']:.2f} GB (baseline {row['baseline_s']:.3f} s, "
              f"load {row['load_average'][0]:.1f})")
    print(f"files ({fmt}): {rows['export']['files_mb']:.0f} MB written in "
          f"{rows['export']['seconds']:.1f} s; same kept modes (1e-10): {same}")
    write_json({"imported": {"format": fmt, "dimension": dim, "builtin": a, "imported": b,
                             "export": rows["export"], "same_modes": same,
                             "time_ratio": b["seconds"]["total"] / a["seconds"]["total"],
                             "memory_ratio": b["peak_rss_gb"] / a["peak_rss_gb"]},
                "machine": machine()}, path)
    return 0 if same else 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=float, nargs="+", default=[1.0, 0.75, 0.5])
    parser.add_argument("--solver", default="krylov", choices=("krylov", "lanczos"))
    parser.add_argument("--criterion", default="participation",
                        choices=("participation", "platform"))
    parser.add_argument("--compare", action="store_true",
                        help="also run Lanczos (up to 40 k DOFs) and compare the kept modes")
    parser.add_argument("--only", choices=("sym", "asym"), default=None)
    parser.add_argument("--factorisations", default=None,
                        help="comma-separated, of pardiso,cholmod,superlu (default: the one "
                             "rtdst picks here); each case runs with each, same modes checked")
    add_json_option(parser, "soil_reduction")
    parser.add_argument("--child", nargs=5, help=argparse.SUPPRESS)
    parser.add_argument("--imported", type=int, default=None, metavar="DOFS",
                        help="compare an imported model of about DOFS DOFs with the block "
                             "(figures in bench/results/soil_import.json unless --json)")
    parser.add_argument("--dim", type=int, default=2, choices=(2, 3))
    parser.add_argument("--format", default="mtx", choices=("mtx", "hb"))
    parser.add_argument("--import-child", nargs=5, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.import_child:
        role, dofs, dim, folder, fmt = args.import_child
        print(json.dumps(import_case(role, int(dofs), int(dim), Path(folder), fmt)))
        return 0
    if args.imported is not None:
        own = Path(__file__).parent / "results" / "soil_reduction.json"  # --json's default
        path = (Path(__file__).parent / "results" / "soil_import.json"
                if args.json is not None and args.json.resolve() == own.resolve() else args.json)
        return run_import(args.imported, args.dim, args.format, path)
    if args.child:
        size, sym, solver, criterion, fact = args.child
        print(json.dumps(case(float(size), sym == "sym", solver, criterion, fact)))
        return 0
    from rtdst.branch.reduce import factorisation
    factorisations = (args.factorisations.split(",") if args.factorisations
                      else [factorisation()])
    rows = []
    print(f"{'h (m)':>6} {'sym':>5} {'DOFs':>8} {'solver':>8} {'factor.':>8} {'modes':>5} "
          f"{'part.':>7} {'factor s':>9} {'reduce s':>9} {'total s':>8} {'CPU s':>7} "
          f"{'peak GB':>8} {'base s':>7} {'load':>5}")
    for size in args.sizes:
        for symmetric in (True, False):
            if args.only and (args.only == "sym") != symmetric:
                continue
            solvers = [args.solver]
            if args.compare and args.solver != "lanczos":
                solvers.append("lanczos")
            runs = [(solver, fact) for fact in factorisations for solver in solvers]
            first = None
            for solver, fact in runs:
                if (solver != args.solver and not symmetric
                        and rows[-1]["free_dofs"] > _COMPARE_LIMIT):
                    continue
                row = run_child(size, symmetric, solver, args.criterion, fact)
                rows.append(row)
                sec = row["seconds"]
                print(f"{size:6.2f} {'yes' if symmetric else 'no':>5} {row['free_dofs']:8d} "
                      f"{solver:>8} {fact:>8} {row['modes']:5d} {row['participation']:7.2%} "
                      f"{sec['factorisation']:9.2f} {sec['reduction']:9.2f} "
                      f"{sec['total']:8.2f} {row['cpu_s']:7.1f} {row['peak_rss_gb']:8.2f} "
                      f"{row['baseline_s']:7.3f} {row['load_average'][0]:5.1f}", flush=True)
                if solver == "lanczos":
                    same = same_modes(rows[-2], row)
                    rows[-2]["same_modes_as_lanczos"] = same
                    print(f"{'':6} same kept modes as Lanczos (0.1 %): {same}")
                elif first is None:
                    first = row
                else:
                    row["same_modes_as_" + first["factorisation"]] = same_modes(first, row)
                    print(f"{'':6} same kept modes as {first['factorisation']} (0.1 %): "
                          f"{row['same_modes_as_' + first['factorisation']]}")
    write_json({"cases": rows, "machine": machine()}, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
