"""rtdst — real-time dynamic substructure testing of soil–adjacent-structure systems.

The data flow, one package per stage: ``config`` → ``substructures`` (soil, platforms,
buildings) → ``branch`` (reduced branch model) → ``solvers`` (monolithic simulation) /
``realtime`` + ``lab`` (partitioned test) → ``results`` → ``report``.

The top-level names are loaded on first use, so ``import rtdst`` stays cheap::

    cfg = rtdst.load_config("paper.toml")
    model = rtdst.build(cfg)
    ds = rtdst.simulate(model)
    ts = rtdst.run_test(model)          # the partitioned test against the configured lab
"""

from importlib import import_module
from typing import TYPE_CHECKING, Any

from rtdst.version import __version__

if TYPE_CHECKING:  # the lazy names below, for type checkers and IDEs
    from rtdst.config import ConfigError, load_config, paper_config
    from rtdst.motion import load_record
    from rtdst.results import open_result
    from rtdst.workflow import build, excitation_for, run_test, simulate, simulate_truth

_LAZY = {
    "load_config": "rtdst.config",
    "paper_config": "rtdst.config",
    "ConfigError": "rtdst.config",
    "build": "rtdst.workflow",
    "simulate": "rtdst.workflow",
    "run_test": "rtdst.workflow",
    "simulate_truth": "rtdst.workflow",
    "excitation_for": "rtdst.workflow",
    "load_record": "rtdst.motion",
    "open_result": "rtdst.results",
}

__all__ = ["ConfigError", "__version__", "build", "excitation_for", "load_config",
           "load_record", "open_result", "paper_config", "run_test", "simulate",
           "simulate_truth"]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'rtdst' has no attribute {name!r}")
