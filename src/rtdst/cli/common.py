"""What every ``rtdst`` command shares (design §9.2, §9.7): consoles, one-line errors with
the documented exit codes (:mod:`rtdst.exitcodes`), ``--debug``, ``--force`` and the
repeatable ``--set key=value`` override of a configuration.

A command function decorated with :func:`guarded` never shows a Python traceback for a
user's mistake: the error is one line on stderr and the exit code says what kind it was;
``rtdst --debug …`` prints the traceback as well. SIGINT, SIGTERM and SIGHUP are recorded
(:func:`rtdst.interrupts.stop_signals`) and stop the command at its next safe point; one
that came after the command's last safe point still ends it with exit code 130.

A warning, the command's own or a Python warning raised on the way, is one ``warning:`` line,
each text once (:func:`warn`, :func:`console_warnings`).
"""

from __future__ import annotations

import functools
import re
import tomllib
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any, NoReturn, TypeVar

import click
import typer
from rich.console import Console
from rich.markup import escape

from rtdst import exitcodes
from rtdst.config import ConfigError, SystemConfig, load_config, paper_config, with_overrides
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


_DECIMAL_COMMA = re.compile(r"[-+]?\d+,\d+")

_shown: set[str] = set()
"""The warnings shown by the command running (each text once)."""


def warn(text: str) -> None:
    """One warning line on stderr; a text already shown by this command is not repeated."""
    if text in _shown:
        return
    _shown.add(text)
    err.print(f"[bold yellow]warning:[/] {escape(text)}", highlight=False, soft_wrap=True)


@contextmanager
def console_warnings() -> Iterator[None]:
    """Python warnings raised inside shown by :func:`warn`: once, as a clean line, without
    the source path and line Python would print."""

    def show(message: Warning | str, category: type[Warning], *_: Any, **__: Any) -> None:
        prefix = "" if issubclass(category, UserWarning) else f"{category.__name__}: "
        warn(f"{prefix}{message}")

    _shown.clear()
    with warnings.catch_warnings():
        warnings.showwarning = show
        yield


def _showing_warnings(command: F) -> F:
    @functools.wraps(command)
    def run(*args: Any, **kwargs: Any) -> Any:
        with console_warnings():
            return command(*args, **kwargs)

    return run  # type: ignore[return-value]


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
            if _DECIMAL_COMMA.fullmatch(text.strip()):
                fail(f"--set {item!r}: a decimal comma? write {text.strip().replace(',', '.')}")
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
    """Run a command with stop signals handled, errors as one line + exit code and
    warnings as one line each (:func:`console_warnings`)."""
    command = _showing_warnings(command)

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


def load(path: Path | None, overrides: dict[str, Any] | None = None,
         sets: list[str] | None = None) -> SystemConfig:
    """The configuration (or the paper's), with the command's options and ``--set`` applied
    (``--set`` last: it wins)."""
    updates = {**(overrides or {}), **parse_sets(sets)}
    try:
        cfg = paper_config() if path is None else load_config(path)
        if updates:
            cfg = with_overrides(cfg, updates, None if path is None else path.parent)
        return cfg
    except ConfigError as error:
        fail(str(error))


def check_outputs(outputs: dict[str, Path | None], inputs: list[Path], force: bool,
                  suffixes: dict[str, tuple[str, ...]] | None = None) -> None:
    """Outputs checked before a run starts (design §9.1): never overwritten without
    ``--force``, never one of the inputs; a warning for a suffix that is not the format's
    (``suffixes``: option → the usual suffixes)."""
    from rtdst.results import OutputPathError
    from rtdst.results import check_outputs as check

    try:
        check(outputs, inputs, force)
    except OutputPathError as error:
        fail(str(error))
    for option, path in outputs.items():
        usual = (suffixes or {}).get(option)
        if path is not None and usual and path.suffix.lower() not in usual:
            warn(f"{option} {path}: written as {usual[0]} (the format of {option}), whatever "
                 "its name says")
