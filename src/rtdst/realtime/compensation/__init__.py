"""Delay compensation of the shaking-table command (design §2.7, §10.3).

A table does not follow its command at once: servo-hydraulic dynamics and the I/O chain make
the achieved acceleration lag the command by a few to tens of milliseconds, which in a
real-time substructure test feeds energy into the loop. The loop calls a compensator kernel
every step (:mod:`~rtdst.realtime.compensation.base` states the contract); the method is
chosen by ``[test.compensation] method``:

- ``"polynomial"`` — :mod:`~rtdst.realtime.compensation.polynomial`: polynomial
  extrapolation by an adaptively estimated delay (:mod:`~rtdst.realtime.compensation.delay`);
- ``"model"`` — :mod:`~rtdst.realtime.compensation.model`: the inverse of the identified
  table model fed with the target predicted by the soil model (design §12.2), less a
  yielding specimen's pull (:mod:`~rtdst.realtime.compensation.interaction`) and what
  :mod:`~rtdst.realtime.compensation.disturbance` observes the model to miss (§12.6),
  optionally with the table's low-frequency error fed back
  (:mod:`~rtdst.realtime.compensation.drift`, §12.10);
- ``"none"`` — :mod:`~rtdst.realtime.compensation.none`: the desired command as it is.

A new method: one module with a ``@register("name")`` :class:`Compensator`, imported below.
"""

from rtdst.realtime.compensation.base import (
    Compensator,
    CompensatorContext,
    compensator_class,
    compensator_names,
    register,
)
from rtdst.realtime.compensation.delay import (
    AdaptiveDelayEstimator,
    adaptive_delay_update,
    estimate_delay_xcorr,
)
from rtdst.realtime.compensation.model import ModelCompensator
from rtdst.realtime.compensation.none import NoCompensation
from rtdst.realtime.compensation.polynomial import (
    PolynomialCompensator,
    PolynomialExtrapolator,
    extrapolate_eval,
    extrapolate_push,
    polynomial_fit_matrix,
)


def build_compensator(context: CompensatorContext) -> Compensator:
    """The compensator of ``context.settings.method`` for this test."""
    return compensator_class(context.settings.method)(context)


__all__ = [
    "AdaptiveDelayEstimator",
    "Compensator",
    "CompensatorContext",
    "ModelCompensator",
    "NoCompensation",
    "PolynomialCompensator",
    "PolynomialExtrapolator",
    "adaptive_delay_update",
    "build_compensator",
    "compensator_class",
    "compensator_names",
    "estimate_delay_xcorr",
    "extrapolate_eval",
    "extrapolate_push",
    "polynomial_fit_matrix",
    "register",
]
