"""The ``rtdst`` command line (typer + rich).

Every command that takes a configuration accepts none, meaning the built-in paper system
(design §3); ``rtdst init paper.toml`` writes that system as a commented file to edit, and
``--set key=value`` (repeatable) overrides any value of it. Errors are one line with a
documented exit code (:mod:`rtdst.exitcodes`, design §9.2); ``--debug`` adds the traceback.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from fractions import Fraction
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from rtdst import exitcodes, interrupts
from rtdst.cli.common import (
    CpusAwakeOpt,
    ForceOpt,
    SetOpt,
    check_outputs,
    console,
    err,
    fail,
    guarded,
    input_files,
    load,
    parse_sets,
    state,
    warn,
)
from rtdst.cli.identify import identify_command
from rtdst.cli.lab import lab_app
from rtdst.config import ConfigError, SystemConfig, paper_template
from rtdst.interrupts import StopSignal, signal_name
from rtdst.units import G

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="Real-time dynamic substructure testing of soil-adjacent-structure systems "
    "(branch mode method).",
    epilog=exitcodes.help_text(),
)
app.add_typer(lab_app, name="lab")


@app.callback()
def _options(debug: Annotated[bool, typer.Option(
        "--debug", help="Show the Python traceback of an error.")] = False) -> None:
    state["debug"] = debug


ConfigArg = Annotated[
    Path | None,
    typer.Argument(help="System configuration (TOML). Omit for the built-in paper system."),
]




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
        fail(f"--dt {dt!r} is not a number or fraction such as 1/1024")
    if not (math.isfinite(step) and step > 0):
        fail(f"--dt must be a positive, finite step, got {dt}")
    return 1.0 / step


PgaOpt = Annotated[str | None, typer.Option(
    help='Target PGA in g, or "record" for the record as recorded (unscaled).')]


def _pga(text: str | None) -> float | str | None:
    """``--pga``: a positive number of g, or ``record`` (design §13.3)."""
    if text is None or text.strip().lower() == "record":
        return None if text is None else "record"
    try:
        value = float(text)
    except ValueError:
        hint = " (a decimal comma? write 0.2, not 0,2)" if "," in text else ""
        fail(f'--pga {text!r} is neither a number of g nor "record"{hint}')
    if not value > 0:
        fail(f'--pga must be positive (g) or "record", got {text}')
    return value


def _record_inputs(cfg: SystemConfig, config: Path | None) -> list[Path]:
    """The files a run reads: the configuration, a record file, a replay file."""
    base = Path(".") if config is None else config.parent
    paths = [cfg.ground_motion.record, cfg.test.replay_file]
    return input_files(config, *(base / p for p in paths if p))


_RUN_SUFFIXES = {"--out": (".nc",), "--summary": (".json",), "--mat": (".mat",)}
"""What the outputs of ``simulate`` and ``test`` are, by suffix."""


def _warn(warnings: list[str]) -> None:
    for text in warnings:
        warn(text)


@app.command()
@guarded
def init(
    path: Annotated[Path, typer.Argument(help="File to write, e.g. paper.toml")],
    soil: Annotated[str | None, typer.Option(
        help="A soil from outside instead of the block: matrices | mesh | modes.")] = None,
    force: Annotated[bool, typer.Option(help="Overwrite an existing file.")] = False,
) -> None:
    """Write the paper's system, with this project's defaults, as a commented TOML file."""
    from rtdst.config.templates import KINDS, soil_template
    from rtdst.results import write_text

    if soil is not None and soil not in KINDS:
        fail(f"--soil {soil!r}: choose one of {', '.join(KINDS)}")
    check_outputs({"PATH": path}, [], force)
    write_text(path, paper_template() if soil is None else soil_template(soil))
    console.print(f"wrote {path} (the paper's system; every value says where it comes from)"
                  if soil is None else f"wrote {path} (the paper's buildings on a soil "
                  f"imported as {soil}; edit the file names)")


@app.command()
@guarded
def records() -> None:
    """List the built-in ground-motion records."""
    from rtdst.motion.records import known_records

    table = Table("name", "record", title="built-in records")
    for name, text in sorted(known_records().items()):
        table.add_row(name, text)
    console.print(table)
    console.print("Any file works too: PEER NGA .AT2, two-column (time, acc) or one-column text, "
                  "as spreadsheets save it (CSV with commas, semicolons or tabs, decimal "
                  "commas, UTF-16).")


@app.command()
@guarded
def modes(
    config: ConfigArg = None,
    vtk: Annotated[Path | None, typer.Option(help="Write mode shapes (.vtu, ParaView).")] = None,
    json_out: Annotated[Path | None, typer.Option("--json", help="Write the mode table.")] = None,
    export: Annotated[Path | None, typer.Option(
        help="Write the soil for another program or to read back: soil.mtx or soil.hb (the "
             "matrices, nodes, DOF map and a soil.toml that reads them), modes.nc or "
             "modes.npz (the kept modes).")] = None,
    show: Annotated[int, typer.Option(min=0, help="Rows of the table to print (0 = all).")] = 20,
    set_: SetOpt = None,
    force: ForceOpt = False,
) -> None:
    """Soil modes kept by the reduction: frequency, x-participation, cumulative."""
    from rtdst.branch.cache import cached_reduction
    from rtdst.branch.summary import reduction_summary, summary_table
    from rtdst.config.plausible import plausibility_warnings
    from rtdst.config.sizes import check_soil_size
    from rtdst.results import write_text

    cfg = load(config, sets=set_)
    outputs = {"--vtk": vtk, "--json": json_out, "--export": export}
    if export is not None and export.suffix.lower() not in (".nc", ".npz"):
        from rtdst.substructures.imported import SoilImportError, matrix_files

        try:
            outputs.update({f"--export ({k})": p for k, p in matrix_files(export).items()})
        except SoilImportError:
            fail(f"--export {export}: write .mtx or .hb (matrices) or .nc or .npz (modes)")
    check_outputs(outputs, input_files(config, *map(Path, cfg.soil.files().values())), force)
    if cfg.soil.kind == "rigid":
        fail("soil.kind is 'rigid': there is no soil to reduce")
    if vtk is not None and cfg.soil.kind != "fe":
        fail(f"--vtk draws the modes on the built-in block's grid, not on a soil imported as "
             f"{cfg.soil.kind} (--export modes.nc writes its modes)")
    if cfg.soil.kind == "modes" and export is not None and export.suffix.lower() not in (
            ".nc", ".npz"):
        fail("soil.kind is 'modes': there are no matrices to write")
    check_soil_size(cfg)
    _warn(plausibility_warnings(cfg))
    with _progress() as progress:
        reduced = cached_reduction(cfg, progress)
    rows = reduced.mode_table()
    table = Table("mode", "f (Hz)", "x-participation", "cumulative", "kind",
                  title=f"{reduced.n_modes} soil modes kept of {reduced.n_dofs} DOFs")
    for row in rows if show == 0 else rows[:show]:
        table.add_row(str(row["index"]), f"{row['frequency_hz']:.3f}",
                      f"{100 * row['ratio']:.2f} %", f"{100 * row['cumulative']:.2f} %",
                      "static" if row["static"] else "eigen")
    console.print(table)
    if show and len(rows) > show:
        console.print(f"… {len(rows) - show} more rows (--show 0 prints all)")
    summary = reduction_summary(reduced)
    console.print(summary_table(summary))
    if json_out is not None:
        write_text(json_out, json.dumps({"n_dofs": reduced.n_dofs, "summary": summary,
                                         "modes": rows}, indent=2))
        console.print(f"wrote {json_out}")
    if export is not None:
        _export_soil(cfg, reduced, export)
    if vtk is not None:
        from rtdst.results.vtk import write_modes_vtk
        from rtdst.substructures.soil import build_soil

        with _progress() as progress:
            soil = build_soil(cfg, progress)
        write_modes_vtk(soil, reduced.shapes, reduced.frequencies_hz, vtk)
        console.print(f"wrote {vtk}")


def _export_soil(cfg: SystemConfig, reduced: Any, path: Path) -> None:
    """``modes --export``: the kept modes, or the soil's matrices (design §2.1.1)."""
    if path.suffix.lower() in (".nc", ".npz"):
        from rtdst.branch.modes_file import write_modes

        written = [write_modes(reduced, path)]
    else:
        from rtdst.substructures.imported import write_matrices
        from rtdst.substructures.soil import build_soil

        with _progress() as progress:
            soil = build_soil(cfg, progress)
        written = write_matrices(soil, cfg, path)
    console.print(f"wrote {', '.join(str(p) for p in written)}")


def _peaks_table(summary: dict[str, dict[str, float]], title: str) -> Table:
    table = Table("building", "top displacement (mm)", "top acceleration (g)",
                  "base shear (kN)", title=title)
    for name, p in summary.items():
        table.add_row(name, f"{1e3 * p['top_displacement']:.3f}",
                      f"{p['top_acceleration'] / G:.4f}", f"{1e-3 * p['base_shear']:.3f}")
    return table


def _option_overrides(**values: Any) -> dict[str, Any]:
    """Dotted-key overrides of the options given (``None``: not given)."""
    keys = {"record": "ground_motion.record", "pga": "ground_motion.pga_g",
            "duration": "ground_motion.duration", "rate": "analysis.rate_hz",
            "lab": "test.lab", "coupling": "test.coupling"}
    out = {keys[k]: v for k, v in values.items() if v is not None}
    if "://" in str(out.get("test.lab", "")):  # a SimApp lab server (design §11)
        out["test.network.url"], out["test.lab"] = out["test.lab"], "network"
    return out


@app.command()
@guarded
def simulate(
    config: ConfigArg = None,
    record: Annotated[str | None, typer.Option(help="Record name or file.")] = None,
    pga: PgaOpt = None,
    out: Annotated[Path | None, typer.Option(help="NetCDF file of every history.")] = None,
    summary: Annotated[Path | None, typer.Option(help="JSON file of the peaks.")] = None,
    mat: Annotated[Path | None, typer.Option(help="MATLAB .mat file of every history.")] = None,
    full_order: Annotated[bool, typer.Option(help="Do not reduce the soil (reference).")] = False,
    dt: Annotated[str | None, typer.Option(help="Analysis step, e.g. 1/1024.")] = None,
    duration: Annotated[float | None, typer.Option(help="Seconds of record to use.")] = None,
    set_: SetOpt = None,
    force: ForceOpt = False,
) -> None:
    """Monolithic numerical simulation of the coupled system (paper §4.2)."""
    from rtdst.results import export_mat, peaks, save, write_summary
    from rtdst.workflow import build, check_run_size, configured_record, excitation_for
    from rtdst.workflow import simulate as run_simulation

    cfg = load(config, _option_overrides(record=record, pga=_pga(pga), duration=duration,
                                          rate=_rate(dt)), set_)
    check_outputs({"--out": out, "--summary": summary, "--mat": mat},
                   _record_inputs(cfg, config), force, _RUN_SUFFIXES)
    base_dir = None if config is None else config.parent
    raw = configured_record(cfg, base_dir)
    _warn(check_run_size(cfg, base_dir, "full" if full_order else "reduced", test=False,
                         loaded=raw))
    with _progress() as progress:
        model = build(cfg, "full" if full_order else "reduced", progress)
        ds = run_simulation(model, excitation_for(model, base_dir=base_dir, loaded=raw),
                            progress)
    result = peaks(ds)
    order = ds.attrs.get("soil_order", "")
    console.print(_peaks_table(result, f"peaks — {ds.attrs.get('record', '')} "
                                       f"(PGA {ds.attrs.get('pga_g', 0):.3g} g), {order} soil"))
    for path, write in ((out, save), (mat, export_mat)):
        if path is not None:
            write(ds, path)
            console.print(f"wrote {path}")
    if summary is not None:
        write_summary(result, summary)
        console.print(f"wrote {summary}")


def _comparison_table(comparison: dict[str, dict[str, dict[str, float]]], title: str) -> Table:
    table = Table("building", "response", "test", "numerical", "peak error", "NRMS error",
                  "delay (ms)", title=title)
    scale = {"top_displacement": (1e3, "mm"), "top_acceleration": (1 / G, "g"),
             "base_shear": (1e-3, "kN")}
    for name, rows in comparison.items():
        for key, m in rows.items():
            f, unit = scale[key]
            table.add_row(name, key.replace("_", " "), f"{f * m['test']:.4g} {unit}",
                          f"{f * m['numerical']:.4g} {unit}", f"{m['error_pct']:+.2f} %",
                          f"{m['nrms_pct']:.2f} %", f"{m['delay_ms']:.2f}")
    return table


def _timing_table(timing: dict[str, Any]) -> Table:
    table = Table("per step (µs)", "median", "p99", "p99.9", "max",
                  title=f"loop timing — {timing['steps']} steps at {timing['rate_hz']:g} Hz, "
                        f"{'real time' if timing['realtime'] else 'real time off'}, "
                        f"{timing['overruns']} overrun(s)")
    rows = [(key.replace("_us", ""), timing[key]) for key in ("compute_us", "lateness_us")]
    if "link" in timing:  # network lab (design §11.6)
        rows.append((f"link round trip ({timing['link']['transport']})",
                     timing["link"]["round_trip_us"]))
    for name, t in rows:
        table.add_row(name, *(f"{t[q]:.1f}" for q in ("median", "p99", "p999", "max")))
    return table


@app.command("test")
@guarded
def run_test_command(
    config: ConfigArg = None,
    record: Annotated[str | None, typer.Option(help="Record name or file.")] = None,
    pga: PgaOpt = None,
    lab: Annotated[str | None, typer.Option(help="virtual | ideal | replay | network | "
                                                 "tcp://host:port | udp://host:port")] = None,
    rate: Annotated[float | None, typer.Option(help="Loop rate, Hz.")] = None,
    coupling: Annotated[str | None, typer.Option(help="paper | stabilised")] = None,
    realtime: Annotated[bool, typer.Option(help="Pace the loop at the rate (off: rehearsal, "
                                                "as fast as it goes).")] = True,
    out: Annotated[Path | None, typer.Option(help="NetCDF file of every history.")] = None,
    summary: Annotated[Path | None, typer.Option(help="JSON summary.")] = None,
    mat: Annotated[Path | None, typer.Option(help="MATLAB .mat file of every history.")] = None,
    duration: Annotated[float | None, typer.Option(help="Seconds of record to use.")] = None,
    rt_priority: Annotated[int | None, typer.Option(min=1, max=99, help="SCHED_FIFO priority "
                                                    "(Linux, root) for the loop.")] = None,
    cpus_awake: CpusAwakeOpt = True,
    set_: SetOpt = None,
    force: ForceOpt = False,
) -> None:
    """The real-time test (paper §3.4) against the lab, compared with the simulation.

    Exit code 0 when every step ran, 3 when the test stopped early (limit, overrun, NaN,
    signal), 4 when the lab failed or stopped answering; the file is written either way.
    """
    from rtdst.results import attr_flag, export_mat, save
    from rtdst.workflow import build, check_run_size, configured_record, excitation_for, run_test
    from rtdst.workflow import simulate as run_simulation

    base_dir = None if config is None else config.parent

    def prepare() -> tuple[SystemConfig, Any, Any, Any]:
        cfg = load(config, _option_overrides(record=record, pga=_pga(pga), duration=duration,
                                              rate=rate, lab=lab, coupling=coupling), set_)
        check_outputs({"--out": out, "--summary": summary, "--mat": mat},
                       _record_inputs(cfg, config), force, _RUN_SUFFIXES)
        raw = configured_record(cfg, base_dir)
        _warn(check_run_size(cfg, base_dir, "reduced", test=True, loaded=raw))
        with _progress() as progress:
            model = build(cfg, "reduced", progress)
            exc = excitation_for(model, base_dir=base_dir, loaded=raw)
            return cfg, model, exc, run_simulation(model, exc, progress)

    cfg, model, exc, sim = interrupts.interruptible(prepare)  # a stop ends it within 20 ms
    if realtime:  # everything slow first: the line is printed as the clock starts
        err.print("preparing the test (compiling the loop, connecting the lab) …",
                  highlight=False)
        ts = run_test(model, exc, realtime=True, base_dir=base_dir, rt_priority=rt_priority,
                      cpus_awake=cpus_awake, on_start=lambda: console.print(
                          f"running the test in real time at {cfg.analysis.rate_hz:g} Hz …"))
    else:
        with _progress() as progress:
            progress("preparing the test (compiling the loop)", 0.0)
            ts = run_test(model, exc, realtime=False, progress=progress, base_dir=base_dir)
    late = interrupts.pending()
    if late:  # after the last step: the file is complete and says that the stop came
        interrupts.honour()
        ts.attrs["stop_requested"] = (f"{signal_name(StopSignal(late))} after the last step "
                                      "(every step ran)")
    for path, write in ((out, save), (mat, export_mat)):
        if path is not None:
            write(ts, path)
            console.print(f"wrote {path}")
    _report_test(ts, sim, cfg, summary)
    if late:
        raise StopSignal(late)
    if not attr_flag(ts, "completed"):
        cause = str(ts.attrs.get("stop_cause", ""))
        raise typer.Exit(exitcodes.LAB_FAILURE if cause in ("lab", "watchdog")
                         else exitcodes.STOPPED)


def _report_test(ts: Any, sim: Any, cfg: SystemConfig, summary: Path | None) -> None:
    """Print the test's peaks, comparison and timing; write its summary JSON — first what
    needs no post-processing (the stop, the timing), then again with every metric, each one
    that cannot be computed recorded as ``{"unavailable": reason}`` (design §9.2)."""
    from rtdst.results import compare, criteria_block, peaks, write_summary

    timing = json.loads(ts.attrs["timing"])
    unavailable = json.loads(str(ts.attrs.get("unavailable", "{}")))
    base = {"stopped_because": ts.attrs["stopped_because"],
            "completed": bool(ts.attrs.get("completed", True)), "timing": timing,
            "unavailable": unavailable}
    if summary is not None:
        write_summary(base, summary)

    def metric(name: str, compute: Callable[[], Any]) -> Any:
        try:
            return compute()
        except (ValueError, KeyError, ZeroDivisionError, IndexError) as exc:
            unavailable[name] = f"{type(exc).__name__}: {exc}"
            return {"unavailable": unavailable[name]}

    result = metric("peaks", lambda: peaks(ts))
    comparison = (metric("comparison", lambda: compare(ts, sim)) if ts.sizes["time"] > 1
                  else {})
    crit = metric("criteria", lambda: criteria_block(ts, sim)) if comparison else {}
    if "unavailable" not in result:
        console.print(_peaks_table(result, f"test peaks — {ts.attrs['record']} (PGA "
                                           f"{ts.attrs['pga_g']:.3g} g), lab {cfg.test.lab}, "
                                           f"coupling {cfg.test.coupling} (spectral radius "
                                           f"{ts.attrs['spectral_radius']:.5f})"))
    if comparison and "unavailable" not in comparison:
        console.print(_comparison_table(comparison, "test vs monolithic numerical simulation"))
        if "unavailable" not in crit:
            console.print(_criteria_line(crit))
    console.print(_timing_table(timing))
    delay = float(ts.attrs["delay_xcorr_ms"])
    delay_text = (f"{delay:.2f} ms" if math.isfinite(delay) else
                  f"unavailable ({unavailable.get('delay_xcorr_ms', 'not computed')})")
    console.print(f"delay by cross-correlation of command and table: {delay_text}; stopped: "
                  f"{ts.attrs['stopped_because']}", markup=False)
    for name, why in unavailable.items():
        if name != "delay_xcorr_ms":
            console.print(f"{name}: unavailable ({why})", markup=False)
    if summary is not None:
        write_summary({**result, **base, "comparison": comparison,
                       "numerical": metric("numerical", lambda: peaks(sim)),
                       "criteria": crit}, summary)
        console.print(f"wrote {summary}")


def _criteria_line(crit: dict[str, Any]) -> str:
    """The RTHS benchmark criteria in one line (design §12.4)."""
    if "error" in crit:
        return f"criteria: {crit['error']}"
    parts = [f"J1 {crit['J1']:.2f} ms"] + [f"J{i} {crit[f'J{i}']:.2f} %" for i in range(2, 10)
                                          if f"J{i}" in crit]
    if "J2_achieved" in crit:  # a virtual lab's true table acceleration (design §12.7)
        parts.append(f"J2_achieved {crit['J2_achieved']:.2f} % (true table)")
    span = f" over {crit['span_s']:.2f} s" + (" (PARTIAL: the test stopped early)"
                                              if crit["partial"] else "")
    return "RTHS benchmark criteria: " + ", ".join(parts) + span


@app.command("compare")
@guarded
def compare_command(
    test_file: Annotated[Path, typer.Argument(help="The test's NetCDF file.")],
    simulation_file: Annotated[Path, typer.Argument(help="The simulation's NetCDF file.")],
    summary: Annotated[Path | None, typer.Option(help="JSON of the comparison.")] = None,
    force: ForceOpt = False,
) -> None:
    """Peak error, normalised RMS error and tracking delay of a test against a simulation.

    The two files must be the same record, scaling and rate; a test shorter than the
    simulation (stopped early) is compared over its span and marked partial.
    """
    from rtdst.results import (
        compare,
        comparison_checks,
        criteria_block,
        open_result,
        write_summary,
    )

    check_outputs({"--summary": summary}, input_files(None, test_file, simulation_file),
                   force)
    test, simulation = open_result(test_file), open_result(simulation_file)
    if test_file.resolve() == simulation_file.resolve():
        fail(f"compare: {test_file} is given twice; compare a test with a simulation")
    if test.attrs.get("run_kind") == "simulation" and simulation.attrs.get("run_kind") == "test":
        fail(f"compare: {test_file} is a simulation and {simulation_file} a test; give the "
             "test first")
    span = comparison_checks(test, simulation)
    comparison = compare(test, simulation)
    title = f"{test_file} vs {simulation_file}, {span.describe()}"
    console.print(_comparison_table(comparison, title))
    if span.partial:
        err.print(f"[yellow]partial comparison:[/] {span.describe()}", highlight=False)
    crit = criteria_block(test, simulation) if "table_achieved" in test else None
    if crit is not None:
        console.print(_criteria_line(crit))
    if summary is not None:
        write_summary({**span.as_dict(), "comparison": comparison, "criteria": crit}, summary)
        console.print(f"wrote {summary}")


def _campaign_warnings(campaign) -> None:
    """Each implausible value of the cases once, with the cases it is in."""
    from rtdst.config.plausible import plausibility_warnings

    where: dict[str, list[str]] = {}
    for case in campaign.cases:
        for text in plausibility_warnings(case.config, case.test):
            where.setdefault(text, []).append(case.id)
    for text, ids in where.items():
        shown = ", ".join(ids[:3]) + (f" and {len(ids) - 3} more" if len(ids) > 3 else "")
        warn(f"{text} (case{'s' if len(ids) > 1 else ''} {shown})")


def _run_campaign_with_progress(campaign, out: Path, scheduler: str | None,
                                workers: int | None):
    from rtdst.campaign import run_campaign
    from rtdst.campaign.runner import check_workers

    if scheduler is not None and workers is not None:
        warn(f"--workers {workers} is not used with --scheduler (the cluster has its own)")
    elif workers is not None:
        check_workers(workers)
    _campaign_warnings(campaign)

    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn(
            "{task.completed:.0f}/{task.total:.0f}"), TimeElapsedColumn(), console=err) as bar:
        task = bar.add_task("cases", total=len(campaign.cases))

        def update(done: int, running: int, failed: int, total: int) -> None:
            bar.update(task, completed=done + failed, total=total,
                       description=f"cases: {done} done, {running} running, {failed} failed")

        return run_campaign(campaign, out, scheduler=scheduler, workers=workers,
                            progress=update)


def _campaign_outcome(result) -> None:
    console.print(f"{len(result.done)} case(s) done, {len(result.failed)} failed, "
                  f"{len(result.skipped)} already done (not rerun); summary in "
                  f"{result.summary_path}")
    for case in result.cases:
        if case.get("status") == "failed":
            err.print(f"[red]failed[/] {case['id']}: {case.get('error', '')}", soft_wrap=True)


def _output_folder(option: str, folder: Path) -> Path:
    from rtdst.results.files import OutputPathError, check_output_folder

    try:
        return check_output_folder(option, folder)
    except OutputPathError as error:
        fail(str(error))


SchedulerOpt = Annotated[str | None, typer.Option(
    help="Address of an existing dask scheduler, e.g. tcp://host:8786 (default: a local "
         "cluster).")]
WorkersOpt = Annotated[int | None, typer.Option(min=1, max=1024,
                                                help="Workers of the local cluster.")]


@app.command()
@guarded
def campaign(
    path: Annotated[Path, typer.Argument(help="Campaign TOML (cases, sweeps, overrides).")],
    out: Annotated[Path, typer.Option(help="Folder of the runs.")] = Path("runs"),
    scheduler: SchedulerOpt = None,
    workers: WorkersOpt = None,
) -> None:
    """Run every case of a campaign (simulation, test, rigid base) in parallel; resumable."""
    from rtdst.campaign import load_campaign

    try:
        spec = load_campaign(path)
    except ConfigError as error:
        fail(str(error))
    result = _run_campaign_with_progress(spec, _output_folder("--out", out), scheduler,
                                         workers)
    _campaign_outcome(result)
    if result.failed:
        raise typer.Exit(exitcodes.CASES_FAILED)


@app.command()
@guarded
def report(
    runs: Annotated[Path, typer.Argument(help="Folder of a campaign's runs.")],
    out: Annotated[Path, typer.Option(help="Folder of the report.")] = Path("report"),
) -> None:
    """Build the HTML report (table, figures, summary CSV/JSON) of a campaign's runs."""
    from rtdst.report import build_report

    if not runs.is_dir():
        fail(f"{runs} is not a folder of runs")
    index = build_report(runs, _output_folder("--out", out), processes=None)
    console.print(f"wrote {index}")


@app.command()
@guarded
def paper(
    out: Annotated[Path, typer.Option(help="Folder of the report (runs go in out/runs).")]
    = Path("report"),
    scheduler: SchedulerOpt = None,
    workers: WorkersOpt = None,
    test: Annotated[bool, typer.Option(help="Run the real-time test of each case.")] = True,
    set_: Annotated[list[str] | None, typer.Option(
        "--set", help="Override for every case, key=value (repeatable), e.g. "
                      "soil.dimension=2")] = None,
) -> None:
    """The paper's whole programme (§4): seven cases tested, simulated, compared, drawn."""
    from rtdst.campaign import paper_campaign
    from rtdst.report import build_report

    try:
        programme = paper_campaign(parse_sets(set_), test=test)
    except ConfigError as error:
        fail(str(error))
    folder = _output_folder("--out", out)
    result = _run_campaign_with_progress(programme, _output_folder("--out", folder / "runs"),
                                         scheduler, workers)
    _campaign_outcome(result)
    index = build_report(folder / "runs", folder, processes=None)
    console.print(f"wrote {index} — open it in a browser")
    if result.failed:
        raise typer.Exit(exitcodes.CASES_FAILED)


app.command("identify")(identify_command)
