"""The ``rtdst`` command line (typer + rich).

Every command that takes a configuration accepts none, meaning the built-in paper system
(DESIGN §3); ``rtdst init paper.toml`` writes that system as a commented file to edit.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from fractions import Fraction
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from rtdst.config import ConfigError, SystemConfig, load_config, paper_config, paper_template
from rtdst.config import with_overrides as _with_overrides
from rtdst.motion.records import G

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="Real-time dynamic substructure testing of soil-adjacent-structure systems "
    "(branch mode method).",
)
console = Console()
err = Console(stderr=True)

ConfigArg = Annotated[
    Path | None,
    typer.Argument(help="System configuration (TOML). Omit for the built-in paper system."),
]


def _fail(message: str, code: int = 2) -> None:
    err.print(f"[bold red]error:[/] {message}", highlight=False, soft_wrap=True)
    raise typer.Exit(code)


def _load(path: Path | None, overrides: dict[str, Any] | None = None) -> SystemConfig:
    try:
        cfg = paper_config() if path is None else load_config(path)
        if overrides:
            cfg = _with_overrides(cfg, overrides, None if path is None else path.parent)
        return cfg
    except ConfigError as error:
        _fail(str(error))
        raise  # unreachable; keeps type checkers happy


@contextmanager
def _progress() -> Iterator[Callable[[str, float], None]]:
    """A rich progress bar driven by ``progress(message, fraction)`` callbacks."""
    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.percentage:>3.0f}%"),
        TimeElapsedColumn(),
        console=err,
        transient=True,
    ) as bar:
        task = bar.add_task("starting", total=1.0)

        def update(message: str, fraction: float) -> None:
            bar.update(task, description=message, completed=max(0.0, min(1.0, fraction)))

        yield update


def _rate(dt: str | None) -> float | None:
    if dt is None:
        return None
    try:
        step = float(Fraction(dt))
    except (ValueError, ZeroDivisionError):
        _fail(f"--dt {dt!r} is not a number or fraction such as 1/1024")
    if step <= 0:
        _fail(f"--dt must be positive, got {dt}")
    return 1.0 / step


@app.command()
def init(
    path: Annotated[Path, typer.Argument(help="File to write, e.g. paper.toml")],
    force: Annotated[bool, typer.Option(help="Overwrite an existing file.")] = False,
) -> None:
    """Write the paper's system (DESIGN §3) as a commented TOML file to edit."""
    if path.exists() and not force:
        _fail(f"{path} exists; pass --force to overwrite it")
    path.write_text(paper_template(), encoding="utf-8")
    console.print(f"wrote {path} (the paper's system; every value says where it comes from)")


@app.command()
def records() -> None:
    """List the built-in ground-motion records."""
    from rtdst.motion.records import known_records

    table = Table("name", "record", title="built-in records")
    for name, text in sorted(known_records().items()):
        table.add_row(name, text)
    console.print(table)
    console.print("Any file works too: PEER NGA .AT2, two-column (time, acc) or one-column text.")


@app.command()
def modes(
    config: ConfigArg = None,
    vtk: Annotated[Path | None, typer.Option(help="Write mode shapes (.vtu, ParaView).")] = None,
    json_out: Annotated[Path | None, typer.Option("--json", help="Write the mode table.")] = None,
    show: Annotated[int, typer.Option(help="Rows of the table to print (0 = all).")] = 20,
) -> None:
    """Soil modes kept by the reduction: frequency, x-participation, cumulative."""
    from rtdst.branch.cache import cached_reduction

    cfg = _load(config)
    if cfg.soil.kind == "rigid":
        _fail("soil.kind is 'rigid': there is no soil to reduce")
    with _progress() as progress:
        reduced = cached_reduction(cfg, progress)
    rows = reduced.mode_table()
    table = Table("mode", "f (Hz)", "x-participation", "cumulative",
                  title=f"{reduced.n_modes} soil modes kept of {reduced.n_dofs} DOFs")
    for row in rows if show == 0 else rows[:show]:
        table.add_row(str(row["index"]), f"{row['frequency_hz']:.3f}",
                      f"{100 * row['ratio']:.2f} %", f"{100 * row['cumulative']:.2f} %")
    console.print(table)
    if show and len(rows) > show:
        console.print(f"… {len(rows) - show} more rows (--show 0 prints all)")
    console.print(f"participation reached: {100 * reduced.cumulative[-1]:.2f} %")
    if json_out is not None:
        json_out.write_text(json.dumps({"n_dofs": reduced.n_dofs, "modes": rows}, indent=2))
        console.print(f"wrote {json_out}")
    if vtk is not None:
        from rtdst.substructures.soil import build_soil
        from rtdst.substructures.vtk import write_modes_vtk

        with _progress() as progress:
            soil = build_soil(cfg, progress)
        write_modes_vtk(soil, reduced.shapes, reduced.frequencies_hz, vtk)
        console.print(f"wrote {vtk}")


def _peaks_table(summary: dict[str, dict[str, float]], title: str) -> Table:
    table = Table("building", "top displacement (mm)", "top acceleration (g)",
                  "base shear (kN)", title=title)
    for name, p in summary.items():
        table.add_row(name, f"{1e3 * p['top_displacement']:.3f}",
                      f"{p['top_acceleration'] / G:.4f}", f"{1e-3 * p['base_shear']:.3f}")
    return table


@app.command()
def simulate(
    config: ConfigArg = None,
    record: Annotated[str | None, typer.Option(help="Record name or file.")] = None,
    pga: Annotated[float | None, typer.Option(help="Target PGA in g.")] = None,
    out: Annotated[Path | None, typer.Option(help="NetCDF file of every history.")] = None,
    summary: Annotated[Path | None, typer.Option(help="JSON file of the peaks.")] = None,
    full_order: Annotated[bool, typer.Option(help="Do not reduce the soil (reference).")] = False,
    dt: Annotated[str | None, typer.Option(help="Analysis step, e.g. 1/1024.")] = None,
    duration: Annotated[float | None, typer.Option(help="Seconds of record to use.")] = None,
) -> None:
    """Monolithic numerical simulation of the coupled system (paper §4.2)."""
    from rtdst.results import peaks, save, write_summary
    from rtdst.workflow import build
    from rtdst.workflow import simulate as run_simulation

    overrides: dict[str, Any] = {}
    if record is not None:
        overrides["ground_motion.record"] = record
    if pga is not None:
        overrides["ground_motion.pga_g"] = pga
    if duration is not None:
        overrides["ground_motion.duration"] = duration
    rate = _rate(dt)
    if rate is not None:
        overrides["analysis.rate_hz"] = rate
    cfg = _load(config, overrides)
    base_dir = None if config is None else config.parent
    try:
        with _progress() as progress:
            model = build(cfg, "full" if full_order else "reduced", progress)
            ds = run_simulation(model, progress=progress, base_dir=base_dir)
    except (ValueError, OSError, RuntimeError) as error:
        _fail(str(error), 1)
    result = peaks(ds)
    order = ds.attrs.get("soil_order", "")
    console.print(_peaks_table(result, f"peaks — {ds.attrs.get('record', '')}, "
                                       f"{ds.attrs.get('pga_g', 0):.3g} g, {order} soil"))
    if out is not None:
        save(ds, out)
        console.print(f"wrote {out}")
    if summary is not None:
        write_summary(result, summary)
        console.print(f"wrote {summary}")
