"""``rtdst`` and ``python -m rtdst`` — the command line (:mod:`rtdst.cli`).

The stop signals are recorded from the first instant (design §9.3): the command line's
modules take seconds to import, and a stop meanwhile ends the command at once.
"""

from __future__ import annotations

import os
import sys
from typing import Any

from rtdst.exitcodes import INTERRUPTED
from rtdst.interrupts import StopSignal, interruptible, stop_signals


def _app() -> Any:
    from rtdst.cli import app

    return app


def main() -> None:
    """Run the command line with the stop signals recorded. An interrupted command exits at
    once: the interpreter's clean-up of a large heap (or of a compilation abandoned in a
    helper thread) takes seconds, and every file is closed already."""
    try:
        with stop_signals():
            try:
                app = interruptible(_app)
            except StopSignal as stop:
                print(f"error: interrupted ({stop.name})", file=sys.stderr)
                sys.exit(INTERRUPTED)
            app(prog_name="rtdst")
    except SystemExit as done:
        if done.code != INTERRUPTED:
            raise
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(INTERRUPTED)


if __name__ == "__main__":
    main()
