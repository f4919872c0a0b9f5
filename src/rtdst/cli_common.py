"""What every ``rtdst`` command shares (design §9.2, §9.7): consoles, one-line errors with
the documented exit codes (:mod:`rtdst.exitcodes`), ``--debug``, ``--force`` and the
repeatable ``--set key=value`` override of a configuration.

A command function decorated with :func:`guarded` never shows a Python traceback for a
user's mistake: the error is one line on stderr and the exit code says what kind it was;
``rtdst --debug …`` prints the traceback as well. SIGINT, SIGTERM and SIGHUP are recorded
(:func:`rtdst.interrupts.stop_signals`) and stop the command at its next safe point; one
that came after the command's last safe point still ends it with exit code 130.
"""

from __future__ import annotations

import functools
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, NoReturn, TypeVar

import click
import typer
from rich.console import Console
from rich.markup import escape

from rtdst import exitcodes
from rtdst.interrupts import check_stop, signal_name, stop_signals

console = Console()
err = Console(stderr=True)

state = {"debug": False}
"""Global options of the command line (``--debug``)."""

SetOpt = Annotated[list[str] | None, typer.Option(
    "--set", help="Override a configuration value, key=value (repeatable), e.g. "
                  "soil.dimension=2 or 'buildings[0].role=\"numerical\"'.")]
ForceOpt = Annotated[bool, typer.Option("--force", help="Overwrite existing output files.")]
CpusAwakeOpt = Annotated[bool, typer.Option(
    help="While running in real time, ask Linux to keep idle CPUs polling instead of halting "
         "(/dev/cpu_dma_latency = 0 µs, root only; refused: said so, run goes on).")]

F = TypeVar("F", bound=Callable[..., Any])


def fail(message: str, code: int = exitcodes.BAD_INPUT) -> NoReturn:
    """One error line on stderr, then exit with ``code``."""
    err.print(f"[bold red]error:[/] {escape(message)}", highlight=False, soft_wrap=True)
    raise typer.Exit(code)


def parse_sets(sets: list[str] | None) -> dict[str, Any]:
    """``key=value`` overrides; the value is read as TOML (``2``, ``0.5``, ``"x"``, ``[1, 2]``),
    or taken as text when it is not TOML."""
    out: dict[str, Any] = {}
    for item in sets or []:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            fail(f"--set {item!r}: expected key=value, e.g. soil.dimension=2")
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            value = text
        out[key.strip()] = value
    return out


def _run_failures() -> tuple[type[BaseException], ...]:
    """Errors a configuration causes in a run (an unstable loop, a reduction or a response
    that does not converge, a non-finite result): bad input, not rtdst's fault."""
    from rtdst.branch.reduce import ReductionError
    from rtdst.realtime.partitioned import LoopUnstable
    from rtdst.solvers.monolithic import ConvergenceError

    return LoopUnstable, ReductionError, ConvergenceError, ArithmeticError


def exit_code_of(error: BaseException) -> tuple[int, str]:
    """The exit code and the one-line message for an error that ended a command."""
    from rtdst.config import ConfigError
    from rtdst.lab.base import LabError

    name = type(error).__name__
    text = str(error) or name
    if isinstance(error, KeyboardInterrupt):
        return exitcodes.INTERRUPTED, f"interrupted ({signal_name(error)})"
    if isinstance(error, LabError):
        return exitcodes.LAB_FAILURE, f"laboratory: {text}"
    if isinstance(error, ConnectionError | TimeoutError):
        return exitcodes.LAB_FAILURE, f"connection failed: {text}"
    if isinstance(error, ConfigError | ValueError | FileNotFoundError | IsADirectoryError
                  | NotADirectoryError | PermissionError):
        return exitcodes.BAD_INPUT, text
    if isinstance(error, _run_failures()):
        return exitcodes.BAD_INPUT, f"{text} (the configuration cannot be run as it is)"
    if isinstance(error, MemoryError):
        return exitcodes.BAD_INPUT, ("out of memory: the job is too large for this machine "
                                     "(coarser soil.element_size, lower analysis.rate_hz or "
                                     "a shorter ground_motion.duration)")
    if isinstance(error, OSError):
        where = f"{error.filename}: " if error.filename else ""
        return exitcodes.BAD_INPUT, f"{where}{error.strerror or text}"
    return exitcodes.INTERNAL, (f"internal error: {name}: {text} (run `rtdst --debug …` for "
                                "the traceback and please report it)")


def guarded(command: F) -> F:
    """Run a command with stop signals handled and errors as one line + exit code."""

    @functools.wraps(command)
    def run(*args: Any, **kwargs: Any) -> Any:
        try:
            with stop_signals():
                result = command(*args, **kwargs)
                check_stop()  # the last safe point: a stop is never lost
                return result
        except (typer.Exit, click.exceptions.Exit, click.ClickException, click.Abort):
            raise
        except (Exception, KeyboardInterrupt) as error:
            if state["debug"]:
                err.print_exception()
            code, message = exit_code_of(error)
            fail(message, code)

    return run  # type: ignore[return-value]


def input_files(config: Path | None, *more: str | Path | None) -> list[Path]:
    """The files a command reads (configuration and any others given), for output checks."""
    return [Path(p) for p in (config, *more) if p is not None and Path(p).is_file()]
