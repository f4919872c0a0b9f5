"""Kernels specialised on other kernels, cached on disk (design §10.3).

The loop step is compiled around the soil's and the compensator's kernels, the model
compensator around the soil's step. numba caches a function on disk by its source file and
its code, not by the functions it calls through its globals, and never caches a closure over
dispatchers (their pickled identity differs in every process), nor a function that takes
one as an argument (the type names the dispatcher). So a specialisation is a module of its
own: :func:`specialise` writes a small file that imports the chosen kernels under the
template's placeholder names, imports everything else the template function uses from the
template's module, and holds the template function's own source (decorator included, with
``cache=True``); numba caches it beside that file like any other. The file's name is a hash
of its text, of every source file of rtdst and of the kernels' modules, and of the Python and
numba versions: a change of any of these is a new file, never a stale kernel.

The files live in ``RTDST_KERNEL_CACHE`` if set, else ``$NUMBA_CACHE_DIR/rtdst-kernels``,
else ``$XDG_CACHE_HOME/rtdst/kernels`` (``~/.cache/rtdst/kernels``). Several processes may
write one at once (pytest-xdist, dask workers): each writes a temporary file and renames it,
with a fixed modification time, so every writer leaves the same file and the same stamp that
numba's cache index checks.

A kernel that cannot be imported by its module and name (a closure, a function of an
interactive session) cannot be named by such a file: the template is then compiled in this
process with the kernels bound as its globals, uncached, and one note is logged.
"""

from __future__ import annotations

import ast
import builtins
import functools
import hashlib
import inspect
import logging
import os
import platform
import sys
import tempfile
import types
from importlib import util
from pathlib import Path

import numba
from numba import njit
from numba.core.registry import CPUDispatcher

from rtdst.version import __version__

log = logging.getLogger(__name__)

#: the modification time every written file gets (numba's cache index checks the stamp)
_STAMP = 1_000_000_000
#: the specialisations compiled uncached (their note given): one built on them says nothing
_UNCACHED: set[CPUDispatcher] = set()


def kernel_dir() -> Path:
    """Where the specialised modules are written (module docstring)."""
    if os.environ.get("RTDST_KERNEL_CACHE"):
        return Path(os.environ["RTDST_KERNEL_CACHE"])
    if os.environ.get("NUMBA_CACHE_DIR"):
        return Path(os.environ["NUMBA_CACHE_DIR"]) / "rtdst-kernels"
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "rtdst" / "kernels"


@functools.cache
def _package_digest() -> str:
    """A hash of every source file of rtdst (a template's callees live anywhere in it)."""
    h = hashlib.sha256()
    root = Path(__file__).resolve().parents[1]
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def _address(kernel: CPUDispatcher) -> tuple[str, str, Path] | None:
    """``(module, name, file)`` by which a fresh import finds ``kernel``, or None."""
    func = kernel.py_func
    module = sys.modules.get(func.__module__)
    name = func.__qualname__
    file = getattr(module, "__file__", None)
    if module is None or file is None or "." in name or getattr(module, name, None) is not kernel:
        return None
    return func.__module__, name, Path(file)


def _used_globals(func: types.FunctionType) -> list[str]:
    """The names ``func``'s source (decorators included) reads that its module defines."""
    tree = ast.parse(inspect.getsource(func))
    names = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
    return sorted(n for n in names if n in func.__globals__ and not hasattr(builtins, n))


def _source(template: CPUDispatcher, addresses: dict[str, tuple[str, str, Path]]) -> str:
    """The text of the specialised module (module docstring)."""
    func = template.py_func
    lines = [f'"""{func.__module__}.{func.__qualname__} specialised on the kernels',
             *(f"{k} = {m}.{n}" for k, (m, n, _) in addresses.items()),
             '(written by rtdst.realtime.specialise, design §10.3)."""', ""]
    for name in _used_globals(func):
        if name in addresses:
            continue
        value = func.__globals__[name]
        if isinstance(value, types.ModuleType):
            lines.append(f"import {value.__name__} as {name}")
        else:
            lines.append(f"from {func.__module__} import {name}")
    lines += [f"from {m} import {n} as {k}" for k, (m, n, _) in addresses.items()]
    return "\n".join([*lines, "", "", inspect.getsource(func)])


def _write(path: Path, text: str) -> None:
    """``text`` into ``path`` unless it holds it already: a temporary file renamed over it,
    with the fixed stamp (module docstring)."""
    try:
        if path.read_text(encoding="utf-8") == text:
            return
    except (OSError, UnicodeDecodeError):
        pass
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.stem, suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.chmod(tmp, 0o644)  # as any cache file: mkstemp makes it private
        os.utime(tmp, (_STAMP, _STAMP))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _import(name: str, path: Path) -> types.ModuleType:
    """The module in ``path`` imported as ``name`` (once per process)."""
    if name in sys.modules:
        return sys.modules[name]
    spec = util.spec_from_file_location(name, path)
    module = util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[name]
        raise
    return module


def _uncached(template: CPUDispatcher, kernels: dict[str, CPUDispatcher]) -> CPUDispatcher:
    """The template compiled in this process with ``kernels`` bound as its globals."""
    func = template.py_func
    scope = {**func.__globals__, **kernels}
    copy = types.FunctionType(func.__code__, scope, func.__name__, func.__defaults__,
                              func.__closure__)
    copy.__qualname__, copy.__doc__ = func.__qualname__, func.__doc__
    options = {k: v for k, v in template.targetoptions.items() if k not in ("cache", "nopython")}
    kernel = njit(**options)(copy)
    _UNCACHED.add(kernel)
    return kernel


@functools.cache
def _specialised(template: CPUDispatcher, kernels: tuple[tuple[str, CPUDispatcher], ...]
                 ) -> CPUDispatcher:
    chosen = dict(kernels)
    func = template.py_func
    missing = [k for k in chosen if k not in func.__globals__]
    if missing:
        raise ValueError(f"{func.__qualname__} has no placeholder {', '.join(missing)}")
    addresses = {k: _address(v) for k, v in chosen.items()}
    unnamed = [f"{k} = {v.py_func.__module__}.{v.py_func.__qualname__}"
               for k, v in chosen.items() if addresses[k] is None]
    if unnamed:
        if not any(v in _UNCACHED for v in chosen.values()):
            log.warning("%s is compiled in this process, not cached: %s cannot be imported by "
                        "module and name (define it at a module's top level; design §10.3)",
                        func.__qualname__, ", ".join(unnamed))
        return _uncached(template, chosen)
    text = _source(template, addresses)
    h = hashlib.sha256(text.encode())
    for part in (__version__, numba.__version__, platform.python_version(), _package_digest()):
        h.update(part.encode())
    for _, _, file in sorted(addresses.values()):
        h.update(file.read_bytes())
    name = f"rtdst_{func.__name__}_{h.hexdigest()[:24]}"
    path = kernel_dir() / f"{name}.py"
    try:
        _write(path, text)
    except OSError as exc:
        log.warning("%s is compiled in this process, not cached: cannot write %s (%s)",
                    func.__qualname__, path, exc)
        return _uncached(template, chosen)
    return getattr(_import(name, path), func.__name__)


def specialise(template: CPUDispatcher, **kernels: CPUDispatcher) -> CPUDispatcher:
    """``template`` (a module-level ``@njit(cache=True)`` function) compiled with each
    placeholder global ``name`` bound to the kernel ``kernels[name]``, from numba's disk
    cache where a process compiled it before (module docstring); one per set of kernels and
    process."""
    return _specialised(template, tuple(kernels.items()))
