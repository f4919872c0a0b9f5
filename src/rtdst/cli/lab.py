"""``rtdst lab serve`` and ``rtdst lab ping`` (design §11): the lab side of a networked test."""

from __future__ import annotations

import dataclasses
import functools
import inspect
import json
import os
import typing
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from rtdst import exitcodes
from rtdst.cli.common import CpusAwakeOpt, SetOpt, console, err, fail, guarded, load

lab_app = typer.Typer(no_args_is_help=True, add_completion=False,
                      help="The lab side of a networked test (OpenFresco SimApp protocol).")

ConfigOpt = Annotated[Path | None, typer.Argument(
    help="System configuration (TOML): the physical building, the virtual lab, the loop rate "
         "and [test.network]. Omit for the built-in paper system.")]


def bundled(command: Callable[..., Any]) -> Callable[..., Any]:
    """``command`` as typer sees it: each field of a parameter typed by a dataclass of typer
    options (:class:`Listen`, :class:`Scheduling`) is an option of its own, so the command
    line is flat while the command takes the bundle."""
    hints = typing.get_type_hints(command, include_extras=True)
    flat: list[inspect.Parameter] = []
    groups: dict[str, tuple[type, list[str]]] = {}
    for p in inspect.signature(command).parameters.values():
        kind = hints[p.name]
        if not dataclasses.is_dataclass(kind):
            flat.append(p.replace(kind=inspect.Parameter.KEYWORD_ONLY, annotation=kind))
            continue
        fields = typing.get_type_hints(kind, include_extras=True)
        names = [f.name for f in dataclasses.fields(kind)]
        flat += [inspect.Parameter(f.name, inspect.Parameter.KEYWORD_ONLY, default=f.default,
                                   annotation=fields[f.name]) for f in dataclasses.fields(kind)]
        groups[p.name] = (kind, names)

    @functools.wraps(command)
    def run(**options: Any) -> Any:
        for name, (kind, names) in groups.items():
            options[name] = kind(**{n: options.pop(n) for n in names})
        return command(**options)

    run.__signature__ = inspect.Signature(flat)  # type: ignore[attr-defined]
    run.__annotations__ = {p.name: p.annotation for p in flat}
    return run


@dataclasses.dataclass(frozen=True)
class Listen:
    """Where the server listens and whom it serves."""

    host: Annotated[str, typer.Option(help="Address to bind (loopback unless told).")] = (
        "127.0.0.1")
    port: Annotated[int, typer.Option(min=0, max=65535,
                                      help="Port (0: any free one, printed).")] = 8090
    udp: Annotated[bool, typer.Option("--udp", help="Serve over UDP instead of TCP.")] = False
    allow: Annotated[list[str] | None, typer.Option(
        help="Client address allowed to connect (repeatable; default: any).")] = None


@dataclasses.dataclass(frozen=True)
class Scheduling:
    """How the server process holds its CPU."""

    cpu: Annotated[int | None, typer.Option(
        help="Pin the server to this CPU (keep the numerical side on another).")] = None
    rt_priority: Annotated[int | None, typer.Option(
        min=1, max=99, help="SCHED_FIFO priority where the OS allows it (root or "
                            "CAP_SYS_NICE); refused: ordinary scheduling, logged.")] = None
    spin_us: Annotated[float, typer.Option(
        help="Busy-wait this long before each controller tick instead of sleeping (µs).")] = 0.0
    cpus_awake: CpusAwakeOpt = True


def _physical(cfg):
    from rtdst.substructures.building import build_building

    spec = next((b for b in cfg.buildings if b.role == "physical"), None)
    if spec is None:
        fail("the configuration has no building with role = 'physical'")
    return build_building(spec)


def _load(config: Path | None, sets: list[str] | None):
    """The configuration with ``--set`` applied, as every rtdst command reads it."""
    return load(config, None, sets)


@lab_app.command()
@guarded
@bundled
def serve(
    config: ConfigOpt = None,
    lab: Annotated[str, typer.Option(help="virtual | ideal | replay | module:Class (a callable"
                                          " (cfg, building) → Lab)")] = "virtual",
    listen: Listen = Listen(),
    channels: Annotated[str | None, typer.Option(
        help="A named channel map in the place of [test.network]'s ctrl and daq: opensees "
             "(OpenSees' genericClient on the platform's translation), opensees-rocking (and "
             "its rotation).")] = None,
    rate: Annotated[float | None, typer.Option(
        help="Controller rate, Hz (a whole multiple of the loop rate; default 2×).")] = None,
    realtime: Annotated[bool, typer.Option(
        help="Run the table on the server's clock with the predictor–corrector; off: one "
             "table step per update (rehearsal, reproduces an in-process test).")] = True,
    budget: Annotated[float | None, typer.Option(
        help="Loop periods without an update before the watchdog ramps the table down "
             "(default: 25 ms or 3 periods, the longer; a lab link on dedicated machines: "
             "3).")] = None,
    timeout_ms: Annotated[float, typer.Option(
        help="Longest wait for the handshake and the first update (and for any update "
             "without --realtime).")] = 5000.0,
    records: Annotated[Path, typer.Option(help="Folder of the session records (NetCDF).")]
    = Path("lab-records"),
    max_sessions: Annotated[int | None, typer.Option(
        help="Stop after this many client sessions (default: serve until Ctrl-C).")] = None,
    sched: Scheduling = Scheduling(),
    set_: SetOpt = None,
) -> None:
    """Serve a lab over SimApp: one client at a time, watchdog, a record of every session."""
    from rtdst.lab.base import LabError
    from rtdst.lab.factory import lab_from_config, table_limits
    from rtdst.lab.network import ChannelMap, LabServer, ServeOptions
    from rtdst.lab.network.channels import BaseInertia

    cfg = load(config, None if channels is None else {"test.network.channels": channels}, set_)
    building = _physical(cfg)
    base_dir = None if config is None else config.parent
    cpu, host, port, udp = sched.cpu, listen.host, listen.port, listen.udp
    if cpu is not None and hasattr(os, "sched_getaffinity") and cpu not in (
            cpus := sorted(os.sched_getaffinity(0))):
        fail(f"--cpu {cpu}: not a CPU this process may run on ({', '.join(map(str, cpus))})")
    try:
        channel_map = ChannelMap.resolve(cfg.test.network, building.n)
        options = ServeOptions(loop_dt=1.0 / cfg.analysis.rate_hz, host=host, port=port,
                               udp=udp, allow=tuple(listen.allow or ()), realtime=realtime,
                               controller_rate=rate, budget_periods=budget,
                               ramp_down=cfg.test.ramp_down, timeout_s=timeout_ms * 1e-3,
                               record_dir=records, max_sessions=max_sessions,
                               spin_us=sched.spin_us, cpu=cpu,
                               rt_priority=sched.rt_priority, cpus_awake=sched.cpus_awake)
        lab_from_config(cfg, building, base_dir, lab)  # fail now on a bad --lab
    except (ValueError, LabError) as error:
        fail(str(error))

    def log(line: str) -> None:
        err.print(line, highlight=False, soft_wrap=True, markup=False)

    from rtdst.config import dumps_config

    server = LabServer(lambda: lab_from_config(cfg, building, base_dir, lab), channel_map,
                       options, limits=table_limits(cfg), building=building.name,
                       inertia=BaseInertia.of(building.masses, building.heights), log=log,
                       config_toml=dumps_config(cfg))
    try:
        bound_host, bound_port = server.bind()
    except OSError as error:
        fail(f"cannot bind {host}:{port}: {error}", exitcodes.BAD_INPUT)
    server.prepare()
    scheme = "udp" if udp else "tcp"
    mode = (f"real time, controller {options.controller_rate:g} Hz, watchdog "
            f"{options.budget_periods:g} loop periods "
            f"({options.budget_periods * options.loop_dt * 1e3:.3g} ms)" if realtime
            else "lockstep (no clock)")
    print(f"listening on {scheme}://{bound_host}:{bound_port}", flush=True)
    log(f"lab {lab!r} for {building.name} ({building.n} floors), loop {cfg.analysis.rate_hz:g}"
        f" Hz, {mode}; sizes {channel_map.sizes.describe()}; records in {records}")
    sessions = server.serve()
    failed = [s for s in sessions if not s.completed]
    log(f"server stopped after {len(sessions)} session(s), {len(failed)} not completed")
    if server.interrupted:
        raise typer.Exit(exitcodes.INTERRUPTED)


@lab_app.command()
@guarded
def ping(
    url: Annotated[str, typer.Argument(help="tcp://host:port or udp://host:port")],
    config: Annotated[Path | None, typer.Option(
        help="Configuration giving the building and [test.network] (default: paper).")]
    = None,
    count: Annotated[int, typer.Option(help="Round trips.", min=1, max=10_000_000)] = 1000,
    rate: Annotated[float | None, typer.Option(help="Round trips per second (default: the "
                                                    "loop rate).")] = None,
    json_out: Annotated[Path | None, typer.Option("--json", help="Write the figures.")]
    = None,
    cpus_awake: CpusAwakeOpt = True,
    set_: SetOpt = None,
) -> None:
    """Handshake and round trips with a zero command: latency table and channel sizes. Exits
    4 (lab failure) when any round trip was lost or the link dropped."""
    from rtdst.lab.base import LabError
    from rtdst.lab.network.link import Address
    from rtdst.realtime.ping import ping as run_ping

    try:
        Address.parse(url)
    except ValueError as error:
        fail(str(error))
    cfg = _load(config, set_)
    building = _physical(cfg)
    try:
        result = run_ping(url, building.n, cfg.test.network, count=count,
                          rate_hz=rate or cfg.analysis.rate_hz, cpus_awake=cpus_awake)
    except (LabError, ValueError) as error:
        fail(str(error), exitcodes.LAB_FAILURE)
    rt = result["round_trip_us"]
    table = Table("round trip (µs)", "median", "p99", "p99.9", "max",
                  title=f"{url}: {result['round_trips']} round trips at {result['rate_hz']:g}"
                        f" Hz, {result['late_replies']} longer than a period")
    table.add_row("", *(f"{rt[q]:.1f}" for q in ("median", "p99", "p999", "max")))
    console.print(table)
    console.print(f"channel sizes: {result['sizes']}; idle CPUs: {result['cpu_idle']}",
                  markup=False)
    if json_out is not None:
        from rtdst.results import write_text

        write_text(json_out, json.dumps(result, indent=2))
        console.print(f"wrote {json_out}")
    if result["lost"] is not None or result["round_trips"] < count:
        fail(f"the link failed: {result['round_trips']} of {count} round trips, then "
             f"{result['lost'] or result['stopped_because']}", exitcodes.LAB_FAILURE)
