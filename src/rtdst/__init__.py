"""rtdst — real-time dynamic substructure testing of soil–adjacent-structure systems.

The data flow, one package per stage: ``config`` → ``substructures`` (soil, platforms,
buildings) → ``branch`` (reduced branch model) → ``solvers`` (monolithic simulation) /
``realtime`` + ``lab`` (partitioned test) → ``results`` → ``report``.

The top-level names are loaded on first use, so ``import rtdst`` stays cheap::

    cfg = rtdst.load_config("paper.toml")
    model = rtdst.build(cfg)
    ds = rtdst.simulate(model)
"""

from importlib import import_module
from typing import Any

__version__ = "0.1.0"

_LAZY = {
    "load_config": "rtdst.config",
    "paper_config": "rtdst.config",
    "ConfigError": "rtdst.config",
    "build": "rtdst.workflow",
    "simulate": "rtdst.workflow",
    "load_record": "rtdst.motion",
    "open_result": "rtdst.results",
}

__all__ = [*_LAZY, "__version__"]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'rtdst' has no attribute {name!r}")
