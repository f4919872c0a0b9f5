"""``rtdst`` and ``python -m rtdst`` — the command line (:mod:`rtdst.cli`).

The stop signals are recorded from the first instant (design §9.3): the command line's
modules take seconds to import, and a stop meanwhile ends the command at once; a stop that
came after the command's last safe point still makes its exit code 130.
"""

from __future__ import annotations

import os
import sys

from rtdst.exitcodes import COMPLETE, INTERNAL, INTERRUPTED
from rtdst.interrupts import StopSignal, interruptible, stop_requested, stop_signals


def _load_app() -> object:
    from rtdst.cli import app

    return app


def run(args: list[str] | None = None) -> int:
    """Run one command (``args``, default the process's) with the stop signals recorded;
    returns its exit code."""
    with stop_signals():
        try:
            app = interruptible(_load_app)
            app(args, prog_name="rtdst")  # type: ignore[operator]
            code = COMPLETE
        except StopSignal as stop:  # during the imports
            print(f"error: interrupted ({stop.name})", file=sys.stderr)
            return INTERRUPTED
        except SystemExit as done:
            code = (COMPLETE if done.code is None
                    else done.code if isinstance(done.code, int) else INTERNAL)
        if code == COMPLETE and stop_requested():
            print("error: interrupted (a stop signal came as the command ended)",
                  file=sys.stderr)
            return INTERRUPTED
        return code


def main() -> None:
    """``rtdst``. An interrupted command exits at once: the interpreter's clean-up of a
    large heap (or of a compilation abandoned in a helper thread) takes seconds, and every
    file is closed already."""
    code = run()
    if code == INTERRUPTED:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    main()
