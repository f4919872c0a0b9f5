"""The names a configuration may use for things built by higher stages (design §10.5).

The configuration is validated at its own level: it names the built-in ground-motion records
(built by :mod:`rtdst.motion.records`) and the table compensators (:mod:`rtdst.realtime.
compensation`) without importing either stage. Each stage refuses to register a name that is
not listed here, so the two lists cannot drift apart silently.
"""

from __future__ import annotations

#: the built-in records (``ground_motion.record``), name → what the stage builds
BUILTIN_RECORDS: tuple[str, ...] = ("artificial", "elcentro", "tianjin")

#: the table compensators (``[test.compensation] method``)
COMPENSATION_METHODS: tuple[str, ...] = ("model", "none", "polynomial")


def check_listed(kind: str, name: str, names: tuple[str, ...]) -> None:
    """Refuse to register ``name`` as a ``kind`` that the configuration does not list."""
    if name not in names:
        raise ValueError(f"{kind} {name!r} is not listed in rtdst.config.registry "
                         f"({', '.join(names)}): add it there so that configurations may use it")
