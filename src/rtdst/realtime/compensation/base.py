"""The compensator seam of the real-time loop (design §10.3).

A compensator turns the desired table acceleration of the next step into the command to
send, knowing what was sent and what the table achieved. It is a compiled kernel over arrays
of its own, around which the loop kernel is built (as around the soil step's kernels):

    kernel(k, desired, achieved, sent, arrays) -> command for step k+1

``desired`` the desired table acceleration for step ``k+1`` the loop just formed,
``achieved`` the measured table acceleration at step ``k``, ``sent`` the command sent at step
``k``; ``arrays[0]`` is a float64 ``diag`` vector (``diag[0]`` current delay estimate in s,
``diag[1]`` gain estimate) that the loop records every step. The kernel must allocate nothing.

A new method is one module: a :class:`Compensator` subclass decorated with
``@register("name")``, imported in ``rtdst.realtime.compensation``; its settings are fields
of the ``[test.compensation]`` section (:class:`rtdst.config.schema.Compensation`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from rtdst.config.registry import add_compensation_method

if TYPE_CHECKING:
    from rtdst.config.schema import Compensation
    from rtdst.motion import Excitation
    from rtdst.realtime.rocking import RockingEquivalence
    from rtdst.realtime.soil_step import SoilStateSpace


@dataclass
class CompensatorContext:
    """What a compensator may know of the test it compensates.

    ``dt`` loop step; ``n_steps`` steps of the test; ``excitation`` the whole input (the
    record ahead is known); ``platform`` index of the physical building's platform;
    ``rocking`` its rocking equivalence (:class:`~rtdst.realtime.rocking.RockingEquivalence`,
    design §2.7); ``soil`` the loop's soil state-space model; ``live`` the loop's live arrays,
    by reference (at least ``state`` soil state, ``u_now`` soil input, ``lag`` the platforms'
    last ``(ü_c, φ̈_c)``, ``cmd`` whose ``[3]`` is the table's rocking term ``r = K[φ̈_c]`` of
    this step, ``rock_state`` the equivalence filter's state after it); ``settings`` the
    ``[test.compensation]``
    section; ``table_model`` the ``[test.table_model]`` section, or None; ``specimen`` the
    physical building's numerical model (the nominal specimen), or None.
    """

    dt: float
    n_steps: int
    excitation: Excitation
    platform: int
    rocking: RockingEquivalence
    soil: SoilStateSpace
    live: dict[str, np.ndarray]
    settings: Compensation
    table_model: Any = None
    specimen: Any = None


class Compensator(ABC):
    """A delay compensator: its compiled :attr:`kernel` and the :attr:`arrays` it works on.

    Subclasses set both in ``__init__(context)``; ``arrays[0]`` is the ``diag`` vector.
    """

    name: ClassVar[str] = ""
    arrays: tuple
    kernel: Callable[[int, float, float, float, tuple], float]

    @abstractmethod
    def __init__(self, context: CompensatorContext) -> None: ...

    @property
    def delay(self) -> float:
        """Current delay estimate (s)."""
        return float(self.arrays[0][0])

    @property
    def gain(self) -> float:
        """Current gain estimate of the table."""
        return float(self.arrays[0][1])


_REGISTRY: dict[str, type[Compensator]] = {}


def register(name: str) -> Callable[[type[Compensator]], type[Compensator]]:
    """Class decorator: make a :class:`Compensator` available as ``method = name``."""

    add_compensation_method(name)  # a configuration may name it now (design §10.5)

    def decorate(cls: type[Compensator]) -> type[Compensator]:
        if name in _REGISTRY and _REGISTRY[name] is not cls:
            raise ValueError(f"compensator {name!r} is already registered "
                             f"({_REGISTRY[name].__qualname__})")
        cls.name = name
        _REGISTRY[name] = cls
        return cls

    return decorate


def compensator_names() -> list[str]:
    """The registered method names, sorted."""
    return sorted(_REGISTRY)


def compensator_class(name: str) -> type[Compensator]:
    """The class registered as ``name``; the error lists the known names."""
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown compensation method {name!r}; known: "
                         f"{', '.join(compensator_names())}") from None
