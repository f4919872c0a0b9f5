"""Real-time scheduling of this process (``SCHED_FIFO``), opt-in and restorable."""

from __future__ import annotations

import os
from collections.abc import Callable


def realtime_priority(priority: int, notes: list[str] | None = None
                      ) -> Callable[[], None] | None:
    """Switch this process to ``SCHED_FIFO`` at ``priority``; returns a function restoring
    the previous policy, or ``None`` (with a note) when the OS refuses."""
    try:
        old_policy = os.sched_getscheduler(0)
        old_param = os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
    except (AttributeError, OSError, ValueError) as exc:
        if notes is not None:
            notes.append(f"real-time priority {priority} not granted: {exc}")
        return None

    def restore() -> None:
        try:
            os.sched_setscheduler(0, old_policy, old_param)
        except OSError:  # pragma: no cover
            pass

    return restore
