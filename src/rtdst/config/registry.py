"""The names a configuration may use for things built by higher stages (design §10.5).

The configuration is validated at its own level: it knows the built-in ground-motion records
(built by :mod:`rtdst.motion.records`) and the table compensators (:mod:`rtdst.realtime.
compensation`) without importing either stage. The record loaders refuse a name not listed
here; a compensator registered at run time (a plug-in, ``@register("name")``) adds its name
here, so a configuration that names it validates once its module has been imported.
"""

from __future__ import annotations

#: the built-in records (``ground_motion.record``)
BUILTIN_RECORDS: tuple[str, ...] = ("artificial", "elcentro", "tianjin")

#: the built-in table compensators (``[test.compensation] method``)
BUILTIN_COMPENSATORS: tuple[str, ...] = ("model", "none", "polynomial")

_compensators: set[str] = set(BUILTIN_COMPENSATORS)


def compensation_methods() -> list[str]:
    """Every compensation method a configuration may name: the built-in ones and those
    registered since (sorted)."""
    return sorted(_compensators)


def add_compensation_method(name: str) -> None:
    """Make ``name`` a method a configuration may name (the compensators' ``register``)."""
    if not (isinstance(name, str) and name.strip()):
        raise ValueError(f"a compensation method needs a name, not {name!r}")
    _compensators.add(name)


def check_listed(kind: str, name: str, names: tuple[str, ...]) -> None:
    """Refuse to register ``name`` as a ``kind`` that the configuration does not list."""
    if name not in names:
        raise ValueError(f"{kind} {name!r} is not listed in rtdst.config.registry "
                         f"({', '.join(names)}): add it there so that configurations may use it")
