"""``rtdst identify``: identify the shaking table and write ``[test.table_model]``
(design §12.1)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rtdst.cli.common import (
    ForceOpt,
    SetOpt,
    check_outputs,
    console,
    fail,
    guarded,
    input_files,
    load,
    parse_sets,
    warn,
)
from rtdst.interrupts import interruptible


def _pair(text: str, what: str, nyquist: float) -> tuple[float, float]:
    """``low,high`` (Hz), ``0 ≤ low < high ≤ nyquist``."""
    try:
        lo, hi = (float(x) for x in text.split(","))
    except ValueError:
        fail(f"{what} {text!r}: expected two numbers, low,high (Hz)")
    if not 0.0 <= lo < hi <= nyquist:
        fail(f"{what} {text!r}: needs 0 ≤ low < high ≤ {nyquist:g} Hz (half of "
             "analysis.rate_hz)")
    return lo, hi


@guarded
def identify_command(
    config: Annotated[Path | None, typer.Argument(
        help="System configuration (TOML). Omit for the built-in paper system.")] = None,
    lab: Annotated[str, typer.Option(
        help="virtual (the configured [test.virtual_lab]), a lab kind of [test] lab, or "
             "tcp://host:port (a network lab).")] = "virtual",
    out: Annotated[Path | None, typer.Option(help="TOML file of the [test.table_model] "
                                                  "section.")] = None,
    plot: Annotated[Path | None, typer.Option(help="Bode plot (PNG): measured vs fitted, "
                                                   "coherence.")] = None,
    duration: Annotated[float, typer.Option(min=10.0, max=3600.0,
                                            help="Seconds of drive.")] = 240.0,
    rms: Annotated[float, typer.Option(min=1e-4, help="RMS table acceleration of the drive, "
                                                      "m/s².")] = 0.5,
    band: Annotated[str, typer.Option(help="Drive band low,high (Hz).")] = "0.05,40",
    fit_band: Annotated[str, typer.Option(help="Fit band low,high (Hz).")] = "0.1,30",
    pairs: Annotated[int, typer.Option(min=0, max=6, help="Zero–pole pairs fitted after the "
                                                          "servo and the high-pass.")] = 3,
    highpass: Annotated[bool, typer.Option(help="Fit a high-pass section (a table band's "
                                                "low corner).")] = True,
    segment: Annotated[float, typer.Option(min=1.0, help="Welch segment, s.")] = 32.0,
    seed: Annotated[int, typer.Option(help="Seed of the random drive.")] = 1,
    set_: SetOpt = None,
    force: ForceOpt = False,
) -> None:
    """Drive the table (specimen on) with band-limited noise, estimate its frequency response
    and fit a delay + low-order model; print or write it as [test.table_model]."""
    from rtdst.lab.factory import lab_from_config, table_limits
    from rtdst.lab.identify import (
        check_drive,
        drive_signal,
        frequency_response,
        identify_model,
        plot_fit,
        run_drive,
    )
    from rtdst.workflow import build

    check_outputs({"--out": out, "--plot": plot}, input_files(config), force)
    overrides = ({"test.lab": "network", "test.network.url": lab} if "://" in lab
                 else {"test.lab": lab})
    cfg = load(config, {**overrides, **parse_sets(set_)})
    nyquist = cfg.analysis.rate_hz / 2
    drive_band, fit_range = _pair(band, "--band", nyquist), _pair(fit_band, "--fit-band", nyquist)
    if segment > duration / 2:
        warn(f"--segment {segment:g} s is more than half of --duration {duration:g} s: too few "
             "segments are averaged for the coherence to mean anything")
    model = interruptible(lambda: build(cfg, "reduced"))  # a stop ends it (design §9.3)
    physical = next((b for b in model.buildings if b.role == "physical"), None)
    if physical is None:
        fail("identification needs a building with role = 'physical' (the specimen)")
    dt, limits = model.dt, table_limits(cfg)
    drive = drive_signal(dt, duration, drive_band, rms, seed)
    check_drive(drive, dt, limits)
    the_lab = lab_from_config(cfg, physical, None if config is None else config.parent)
    console.print(f"driving the {lab} table for {duration:g} s (RMS {rms:g} m/s², band "
                  f"{band} Hz) …")
    achieved = run_drive(the_lab, drive, dt, physical.n, limits, physical.name)
    fr = frequency_response(drive, achieved, dt, segment)
    fit = interruptible(lambda: identify_model(fr, fit_range, pairs=pairs, highpass=highpass))
    fit.source = (f"rtdst identify --lab {lab}: {duration:g} s of band-limited noise "
                  f"({band} Hz, RMS {rms:g} m/s², seed {seed}), H1 over {segment:g} s "
                  f"segments, fitted over {fit.band[0]:.3g}–{fit.band[1]:.3g} Hz")
    text = fit.toml()
    console.print(text, highlight=False, markup=False, soft_wrap=True)
    if out is not None:
        from rtdst.results import write_text

        write_text(out, text)
        console.print(f"wrote {out}")
    if plot is not None:
        plot_fit(fr, fit, plot)
        console.print(f"wrote {plot}")
