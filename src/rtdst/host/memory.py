"""Memory a real-time loop touches: pages faulted in before the clock, the collector paused."""

from __future__ import annotations

import gc
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np


def prefaulted(*shape: int) -> np.ndarray:
    """``np.zeros(shape)`` with every page touched now, not on first write in the loop.

    ``np.zeros`` maps its pages lazily; the first write to each then faults inside a step —
    with transparent huge pages that is a 2 MB zeroing (or a compaction), long enough for an
    overrun. Arrays the loop writes are made with this before the clock starts.
    """
    out = np.empty(shape)
    out.fill(0.0)
    return out


@contextmanager
def paused_gc(pause: bool = True) -> Iterator[None]:
    """The garbage collector paused (``pause``) and restored after: a collection of a large
    heap stalls a fixed-rate loop for milliseconds; a loop that makes no reference cycles
    frees everything by reference counting anyway."""
    was = gc.isenabled()
    if pause:
        gc.disable()
    try:
        yield
    finally:
        if pause and was:
            gc.enable()
