"""rtdst — real-time dynamic substructure testing of soil–adjacent-structure systems.

The data flow, one package per stage: ``config`` → ``substructures`` (soil, platforms,
buildings) → ``branch`` (reduced branch model) → ``solvers`` (monolithic simulation) /
``realtime`` + ``lab`` (partitioned test) → ``results`` → ``report``.
"""

__version__ = "0.1.0"
