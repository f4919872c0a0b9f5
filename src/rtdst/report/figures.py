"""The report's figures, in the style of the paper's Figs. 9–17 (PNG, matplotlib Agg).

One function per figure, each ``(…, path) -> Path``. Figures are drawn on a
``matplotlib.figure.Figure`` with an Agg canvas, so pyplot's global state and the user's
backend are never touched. Units as in the paper: displacement mm, acceleration g, force kN.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure

from rtdst.branch.section import SoilModes
from rtdst.motion.record import Record
from rtdst.report.paper_values import PAPER_UNITS, RESPONSE_LABELS, PaperCase
from rtdst.report.summary import timing
from rtdst.results import RESPONSES, atomic_path, response
from rtdst.units import G

NUMERICAL = {"color": "tab:blue", "linestyle": "-", "linewidth": 1.0}
TEST = {"color": "tab:red", "linestyle": "--", "linewidth": 1.0}
DPI = 120


def _figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=DPI, format=path.suffix.lstrip(".") or "png")
    return path


def fourier_amplitude(acceleration: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Fourier amplitude spectrum ``dt·|FFT(a)|`` (m/s for a in m/s²) and its frequencies (Hz)."""
    acc = np.asarray(acceleration, dtype=float)
    return np.fft.rfftfreq(acc.size, dt), dt * np.abs(np.fft.rfft(acc))


def _record_title(rec: Record) -> str:
    synthetic = " — synthetic substitute" if "SYNTHETIC" in rec.source.upper() else ""
    return f"{rec.name}{synthetic} (PGA {rec.pga / G:.3g} g, {rec.duration:.1f} s)"


def plot_record_histories(records: Sequence[Record], path: Path) -> Path:
    """Acceleration time histories of the records used, one panel each (paper Fig. 9)."""
    if not records:
        raise ValueError("plot_record_histories: no records")
    fig = _figure(9.0, 2.2 * len(records) + 0.6)
    axes = fig.subplots(len(records), 1, squeeze=False)[:, 0]
    for ax, rec in zip(axes, records, strict=True):
        ax.plot(rec.time, rec.acceleration / G, color="k", linewidth=0.7)
        ax.set_title(_record_title(rec), fontsize=10)
        ax.set_ylabel("acceleration (g)")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle("Time histories of the earthquake waves (cf. paper Fig. 9)")
    return _save(fig, path)


def plot_record_spectra(records: Sequence[Record], path: Path, f_max: float = 25.0) -> Path:
    """Fourier amplitude spectra of the records used, one panel each (paper Fig. 10)."""
    if not records:
        raise ValueError("plot_record_spectra: no records")
    fig = _figure(9.0, 2.2 * len(records) + 0.6)
    axes = fig.subplots(len(records), 1, squeeze=False)[:, 0]
    for ax, rec in zip(axes, records, strict=True):
        freq, amp = fourier_amplitude(rec.acceleration, rec.dt)
        keep = freq <= f_max
        ax.plot(freq[keep], amp[keep], color="k", linewidth=0.7)
        peak = int(np.argmax(amp[keep]))
        ax.plot(freq[keep][peak], amp[keep][peak], "v", color="tab:red",
                label=f"largest at {freq[keep][peak]:.2f} Hz")
        ax.set_title(_record_title(rec), fontsize=10)
        ax.set_ylabel("Fourier amplitude (m/s)")
        ax.set_xlim(0.0, f_max)
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("frequency (Hz)")
    fig.suptitle("Fourier spectra of the earthquake waves (cf. paper Fig. 10)")
    return _save(fig, path)


def _peak_line(ax: Axes, time: np.ndarray, values: np.ndarray, style: dict[str, Any],
               label: str, unit: str) -> None:
    """Plot a history and mark its absolute peak (NaN samples, e.g. after a stop, ignored)."""
    finite = np.isfinite(values)
    if not finite.any():
        ax.plot(time, values, label=f"{label}: no finite values", **style)
        return
    k = int(np.nanargmax(np.where(finite, np.abs(values), np.nan)))
    ax.plot(time, values, label=f"{label}: peak {abs(values[k]):.3g} {unit}", **style)
    ax.plot(time[k], values[k], "o", color=style["color"], markersize=5)


def plot_case_response(sim: xr.Dataset, building: str, path: Path, test: xr.Dataset | None = None,
                       paper: PaperCase | None = None, title: str | None = None) -> Path:
    """Top-floor displacement, top-floor acceleration and ground-storey shear, test over
    numerical, peaks marked (paper Figs. 11–17); the paper's peaks in a box when given."""
    fig = _figure(9.0, 8.0)
    axes = fig.subplots(3, 1, sharex=True)
    for ax, key in zip(axes, RESPONSES, strict=True):
        unit, scale = PAPER_UNITS[key]
        _peak_line(ax, sim["time"].values, scale * response(sim, building, key), NUMERICAL,
                   "numerical simulation", unit)
        if test is not None:
            _peak_line(ax, test["time"].values, scale * response(test, building, key), TEST,
                       "test (RTDST)", unit)
        if paper is not None:
            ax.set_title(f"paper: numerical {paper.numerical[key]:.4g} {unit}, RTDST "
                         f"{paper.rtdst[key]:.4g} {unit} ({paper.error_pct[key]:.1f} %)",
                         loc="left", fontsize=8, color="0.3")
        ax.set_ylabel(f"{RESPONSE_LABELS[key]} ({unit})")
        ax.legend(loc="lower right", bbox_to_anchor=(1.0, 1.0), ncols=2, fontsize=8,
                  frameon=False, borderaxespad=0.1)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(title or f"Seismic response of {building}")
    return _save(fig, path)


def plot_hysteresis(sim: xr.Dataset, building: str, path: Path, test: xr.Dataset | None = None,
                    yield_force: Sequence[float] | None = None) -> Path:
    """Storey shear against storey drift of every storey of ``building`` (bilinear storeys,
    paper Fig. 7), numerical and (when given) test; ``yield_force`` (N) drawn as ± lines."""
    drift_unit, drift_scale = PAPER_UNITS["top_displacement"]
    force_unit, force_scale = PAPER_UNITS["base_shear"]
    n = sim[f"{building}_drift"].shape[1]
    ncols = 1 if n == 1 else 2
    nrows = -(-n // ncols)
    fig = _figure(4.5 * ncols, 3.4 * nrows + 0.5)
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    runs = [(sim, NUMERICAL, "numerical simulation")]
    if test is not None:
        runs.append((test, TEST, "test (RTDST)"))
    for i in range(n):
        ax = axes[i]
        for ds, style, label in runs:
            ax.plot(drift_scale * ds[f"{building}_drift"].values[:, i],
                    force_scale * ds[f"{building}_shear"].values[:, i], label=label,
                    **(style | {"linewidth": 0.8}))
        if yield_force is not None:
            fy = force_scale * float(yield_force[i])
            for sign in (1.0, -1.0):
                ax.axhline(sign * fy, color="0.4", linestyle=":", linewidth=0.8,
                           label=f"yield ±{fy:.3g} {force_unit}" if sign > 0 else None)
        ax.set_title(f"storey {i + 1}", fontsize=10)
        ax.set_xlabel(f"storey drift ({drift_unit})")
        ax.set_ylabel(f"storey shear ({force_unit})")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", fontsize=8)
    for ax in axes[n:]:
        ax.set_visible(False)
    fig.suptitle(f"Storey hysteresis loops of {building}")
    return _save(fig, path)


def plot_soil_modes(modes: SoilModes, path: Path, n_modes: int | None = None) -> Path:
    """Deformed soil mesh section of the modes of largest x-mass participation that
    ``modes.section`` holds (paper Eq. 1–3, Table 3; all of them, or the first ``n_modes``):
    drawn from a run's files, no re-meshing (design §10.8)."""
    sec = modes.section
    if sec is None:
        raise ValueError("plot_soil_modes: no mode section (a rigid base, or a run file "
                         "written without one)")
    ranked = list(sec.modes[:n_modes])
    xz = np.column_stack([sec.x, sec.z])
    ncols = 2 if len(ranked) > 1 else 1
    nrows = -(-len(ranked) // ncols)
    fig = _figure(6.0 * ncols, 3.3 * nrows + 0.8)
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    collection = None
    for c, (ax, i) in enumerate(zip(axes, ranked, strict=False)):
        u = sec.shapes[:, :, c]
        if u[sec.surface, 0].sum() < 0:
            u = -u
        magnitude = np.linalg.norm(u, axis=1)
        peak = max(float(magnitude.max()), 1e-300)
        deformed = xz + 0.08 * max(sec.length, sec.depth) / peak * u
        collection = PolyCollection(deformed[sec.quads],
                                    array=magnitude[sec.quads].mean(axis=1) / peak,
                                    cmap="viridis", clim=(0.0, 1.0), edgecolors="k",
                                    linewidths=0.15)
        ax.add_collection(collection)
        ax.plot([0, sec.length, sec.length, 0, 0], [0, 0, sec.depth, sec.depth, 0],
                color="0.5", linestyle=":", linewidth=0.8)
        for x in sec.platform_x:
            ax.plot(x, sec.depth, "v", color="tab:red", markersize=7)
        ax.set_xlim(-0.1 * sec.length, 1.1 * sec.length)
        ax.set_ylim(-0.1 * sec.depth, 1.25 * sec.depth)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("z (m)")
        ax.set_title(f"mode {i + 1}: f = {modes.frequencies_hz[i]:.2f} Hz, "
                     f"participation {100 * modes.participation[i]:.1f} %", fontsize=10)
    for ax in axes[len(ranked):]:
        ax.set_visible(False)
    if collection is not None:
        fig.colorbar(collection, ax=axes[:len(ranked)].tolist(),
                     label="|u| / max |u| (mode shape)", shrink=0.8)
    fig.suptitle(f"Soil modes of largest x-mass participation ({sec.where}; ▼ platforms); "
                 f"{modes.n_modes} modes kept, {100 * modes.cumulative[-1]:.1f} %",
                 fontsize=10)
    return _save(fig, path)


def plot_ssi_effect(soil_run: xr.Dataset, rigid_run: xr.Dataset, building: str,
                    path: Path) -> Path:
    """The same case on the soil and on a rigid base: top-floor displacement histories and
    the peak floor displacement and storey shear of every storey."""
    d_unit, d_scale = PAPER_UNITS["top_displacement"]
    f_unit, f_scale = PAPER_UNITS["base_shear"]
    runs = [(soil_run, NUMERICAL, "on soil (SSI)"),
            (rigid_run, {"color": "k", "linestyle": "-.", "linewidth": 1.0}, "rigid base")]
    fig = _figure(9.0, 7.5)
    grid = fig.add_gridspec(2, 2, height_ratios=[1.0, 1.1])
    ax_t = fig.add_subplot(grid[0, :])
    ax_d, ax_v = fig.add_subplot(grid[1, 0]), fig.add_subplot(grid[1, 1])
    for ds, style, label in runs:
        _peak_line(ax_t, ds["time"].values, d_scale * response(ds, building, "top_displacement"),
                   style, label, d_unit)
        disp = d_scale * np.abs(ds[f"{building}_displacement"].values).max(axis=0)
        shear = f_scale * np.abs(ds[f"{building}_shear"].values).max(axis=0)
        floors = np.arange(1, disp.size + 1)
        ax_d.plot(disp, floors, marker="o", label=label, **style)
        ax_v.plot(shear, floors, marker="s", label=label, **style)
    ax_t.set_xlabel("time (s)")
    ax_t.set_ylabel(f"top-floor displacement ({d_unit})")
    ax_d.set_xlabel(f"peak floor displacement ({d_unit})")
    ax_v.set_xlabel(f"peak storey shear ({f_unit})")
    for ax in (ax_d, ax_v):
        ax.set_ylabel("storey")
        ax.set_yticks(floors)
    for ax in (ax_t, ax_d, ax_v):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    fig.suptitle(f"SSI effect on {building}: the same case on the soil and on a rigid base")
    return _save(fig, path)


def plot_table_tracking(test: xr.Dataset, path: Path) -> Path:
    """The shaking table's command and achieved acceleration, and their difference (§3.4)."""
    if "table_command" not in test or "table_achieved" not in test:
        raise ValueError("plot_table_tracking: the test has no table_command/table_achieved")
    t = test["time"].values
    command = test["table_command"].values / G
    achieved = test["table_achieved"].values / G
    fig = _figure(9.0, 6.0)
    ax_a, ax_e = fig.subplots(2, 1, sharex=True, height_ratios=[2.0, 1.0])
    ax_a.plot(t, command, label="command", **NUMERICAL)
    ax_a.plot(t, achieved, label="achieved", **TEST)
    ax_a.set_ylabel("table acceleration (g)")
    error = achieved - command
    finite = np.isfinite(error)
    rms = float(np.sqrt(np.mean(error[finite] ** 2))) if finite.any() else float("nan")
    ax_e.plot(t, error, color="k", linewidth=0.7, label=f"achieved − command (RMS {rms:.3g} g)")
    ax_e.set_ylabel("difference (g)")
    ax_e.set_xlabel("time (s)")
    for ax in (ax_a, ax_e):
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    delay = test.attrs.get("delay_estimate_ms")
    extra = "" if delay is None else f" (estimated table delay {float(delay):.2f} ms)"
    fig.suptitle(f"Shaking table: command and achieved acceleration{extra}")
    return _save(fig, path)


def plot_tracking(test: xr.Dataset, path: Path) -> Path:
    """Table tracking as the RTHS benchmark scores it (design §12.4): the target
    ``ü_g1 + ü_c1 + K[φ̈_c1]`` against the achieved acceleration, and the Fourier amplitude
    of the target and of the tracking error."""
    from rtdst.results.criteria import table_target, tracking_criteria

    t = test["time"].values
    target = table_target(test)
    achieved = test["table_achieved"].values
    j = tracking_criteria(target, achieved, float(t[1] - t[0]))
    fig = _figure(9.0, 6.5)
    ax_t, ax_f = fig.subplots(2, 1, height_ratios=[1.3, 1.0])
    ax_t.plot(t, target / G, label="target", **NUMERICAL)
    ax_t.plot(t, achieved / G, label="achieved", **TEST)
    ax_t.set_xlabel("time (s)")
    ax_t.set_ylabel("table acceleration (g)")
    dt = float(t[1] - t[0])
    f, amp_d = fourier_amplitude(target, dt)
    _, amp_e = fourier_amplitude(achieved - target, dt)
    ax_f.loglog(f[1:], amp_d[1:], label="target", **NUMERICAL)
    ax_f.loglog(f[1:], amp_e[1:], color="k", linewidth=0.7, label="achieved − target")
    ax_f.set_xlim(0.1, 0.5 / dt)
    ax_f.set_xlabel("frequency (Hz)")
    ax_f.set_ylabel("Fourier amplitude (m/s)")
    for ax in (ax_t, ax_f):
        ax.grid(alpha=0.3, which="both")
        ax.legend(loc="upper right", fontsize=8)
    fig.suptitle(f"Table tracking: J1 {j['J1']:.2f} ms, J2 {j['J2']:.2f} %, "
                 f"J3 {j['J3']:.2f} %")
    return _save(fig, path)


def plot_step_timing(test: xr.Dataset, path: Path) -> Path:
    """Histogram of the loop's per-step compute time (and lateness) against the period."""
    stats = timing(test)
    if stats is None:
        raise ValueError("plot_step_timing: the test recorded no step_compute_us")
    compute = np.asarray(test["step_compute_us"].values, dtype=float)
    panels = [("compute time per step (µs)", compute[np.isfinite(compute)])]
    if "step_lateness_us" in test:
        late = np.asarray(test["step_lateness_us"].values, dtype=float)
        panels.append(("lateness of the step start (µs)", late[np.isfinite(late)]))
    if "link_round_trip_us" in test and test["link_round_trip_us"].size:  # network lab
        panels.append(("round trip of the link to the lab (µs)",
                       np.asarray(test["link_round_trip_us"].values, dtype=float)))
    fig = _figure(9.0, 3.2 * len(panels) + 0.6)
    axes = fig.subplots(len(panels), 1, squeeze=False)[:, 0]
    for ax, (label, values) in zip(axes, panels, strict=True):
        ax.hist(values, bins=80, color="tab:blue", alpha=0.8, label=f"{values.size} steps")
        ax.axvline(stats["period_us"], color="tab:red", linestyle="--",
                   label=f"period {stats['period_us']:.0f} µs")
        ax.set_yscale("log")
        ax.set_xlabel(label)
        ax.set_ylabel("steps")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    fig.suptitle(f"Loop timing: compute median {stats['compute_median_us']:.1f} µs, "
                 f"p99 {stats['compute_p99_us']:.1f} µs, max {stats['compute_max_us']:.1f} µs; "
                 f"{stats['overruns']} overruns", fontsize=10)
    return _save(fig, path)


def plot_model_updating(test: xr.Dataset, path: Path) -> Path:
    """The model updating's estimates (design §14): each of the physical building's
    parameters over its nominal, with its ±2σ band (from the variance of its logarithm), one
    panel per kind (stiffness, yield force, post-yield ratio), and the factors the numerical
    buildings took."""
    phys = str(test.attrs.get("physical", "S1"))
    key = f"{phys}_estimate"
    if key not in test:
        raise ValueError(f"plot_model_updating: the test has no {key} (updating was off)")
    t = test["time"].values
    names = [str(n) for n in test["updated_parameter"].values]
    est = np.asarray(test[key].values, float)
    std = np.sqrt(np.asarray(test[f"{phys}_estimate_log_variance"].values, float))
    kinds = [(p, label) for p, label in (("k1_", "initial stiffness"), ("fy_", "yield force"),
                                         ("alpha", "post-yield ratio α"))
             if any(n.startswith(p) for n in names)]
    fig = _figure(9.0, 2.6 * len(kinds) + 0.8)
    axes = fig.subplots(len(kinds), 1, sharex=True, squeeze=False)[:, 0]
    factor = test["updating_factor"].values if "updating_factor" in test else None
    for row, (ax, (prefix, label)) in enumerate(zip(axes, kinds, strict=True)):
        for j, name in enumerate(names):
            if not name.startswith(prefix):
                continue
            ratio = est[:, j] / est[0, j]  # over the prior: the nominal
            line = ax.plot(t, ratio, linewidth=0.9, label=name)[0]
            ax.fill_between(t, ratio * np.exp(-2 * std[:, j]), ratio * np.exp(2 * std[:, j]),
                            color=line.get_color(), alpha=0.15, linewidth=0)
        if factor is not None:
            ax.plot(t, factor[:, row], color="k", linestyle="--", linewidth=0.8,
                    label="applied to the numerical storeys")
        ax.set_ylabel(f"{label}\n/ nominal")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=7, ncol=3)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(f"Model updating: {phys}'s estimates over nominal (±2σ)", fontsize=10)
    return _save(fig, path)
