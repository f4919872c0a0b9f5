"""The stages of the data flow import downwards only, and no files import each other in a
cycle (design §10.5). Read from the code's own imports (an ``ast`` walk of ``src/``),
including those inside functions and under ``TYPE_CHECKING``: a lazy import is still a
dependency, only a later one.

Also: no function takes more than 15 parameters (kernels take bundles, design §10.4).
"""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"

#: the stages, lowest first (design §10.5); a module may import its own stage and below
STAGES = [
    ("base", ["rtdst.version", "rtdst.units", "rtdst.status", "rtdst.exitcodes", "rtdst.textfile",
              "rtdst.spd", "rtdst.interrupts", "rtdst.host"]),
    ("configuration", ["rtdst.config"]),
    ("ground motion", ["rtdst.motion"]),
    ("substructures", ["rtdst.substructures"]),
    ("branch model", ["rtdst.branch"]),
    ("results", ["rtdst.results"]),
    ("solvers", ["rtdst.solvers"]),
    ("lab", ["rtdst.lab"]),
    ("real-time loop", ["rtdst.realtime"]),
    ("workflow", ["rtdst.workflow"]),
    ("campaign", ["rtdst.campaign"]),
    ("report", ["rtdst.report"]),
    ("command line", ["rtdst.cli", "rtdst.__main__"]),
    ("public API", ["rtdst"]),
]


def _modules() -> dict[str, Path]:
    out = {}
    for path in SRC.rglob("*.py"):
        parts = list(path.relative_to(SRC).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def _stage(module: str) -> int:
    best, level = -1, -1
    for i, (_, prefixes) in enumerate(STAGES):
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > best:
                best, level = len(prefix), i
    assert level >= 0, f"{module} belongs to no stage: add it to STAGES and design §10.5"
    return level


def _imports(module: str) -> set[str]:
    """The rtdst modules ``module`` imports (the module itself, not its package, where the
    name is a module; the package where it is a name defined in the package)."""
    path = MODULES[module]
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                origin = ".".join([*base, node.module] if node.module else base)
            else:
                origin = node.module or ""
            names = [f"{origin}.{a.name}" if f"{origin}.{a.name}" in MODULES else origin
                     for a in node.names]
        for name in names:
            while name and name not in MODULES:
                name = name.rpartition(".")[0]
            if name.startswith("rtdst") and name != module:
                found.add(name)
    return found


GRAPH = {m: _imports(m) for m in MODULES}


def test_every_module_belongs_to_a_stage():
    for module in MODULES:
        _stage(module)


def test_no_import_runs_from_a_lower_stage_to_a_higher_one():
    upward = [f"{m} ({STAGES[_stage(m)][0]}) imports {t} ({STAGES[_stage(t)][0]})"
              for m, targets in GRAPH.items() for t in sorted(targets)
              if _stage(t) > _stage(m)]
    assert not upward, "\n".join(upward)


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_no_files_import_each_other_in_a_cycle():
    assert _cycles(GRAPH) == []


def test_the_cycle_finder_finds_a_cycle():
    """The check above can fail: a made-up graph with a cycle is caught."""
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_function_takes_more_than_15_parameters():
    wide = []
    for module, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                a = node.args
                n = (len(a.posonlyargs) + len(a.args) + len(a.kwonlyargs)
                     + (a.vararg is not None) + (a.kwarg is not None))
                if a.args and a.args[0].arg in ("self", "cls"):
                    n -= 1
                if n > 15:
                    wide.append(f"{module}.{node.name}")
    assert wide == []
