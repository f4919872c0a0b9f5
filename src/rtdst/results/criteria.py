"""The evaluation criteria of the RTHS benchmark problem (Silva, Dyke et al., MSSP 2020) for a
substructure test (design §12.4).

With ``x_d`` the desired and ``x_a`` the achieved signal (``rms`` over the samples compared)::

    J1 = τ                                    time delay of x_a behind x_d (ms), the lag of
                                              the normalised cross-correlation's peak
    J2 = 100 · rms(x_a − x_d) / rms(x_d)      normalised RMS tracking error (%)
    J3 = 100 · max|x_a − x_d| / max|x_d|      peak tracking error (%)

J2 is the benchmark's, on the *measured* table acceleration (its sensors' noise included).
Where the lab knows the truth (a virtual lab records ``table_achieved_true``),
``J2_achieved`` is the same NRMS of the true table acceleration: the tracking alone
(design §12.7). It is not one of the benchmark's criteria.

J1–J3 are taken on the table: its measured acceleration against the *target* — the motion
the numerical substructures ask for at the same instant, ``ü_g1 + ü_c1 + K[φ̈_c1]`` at ``t_k``
(not the loop's one-step-late ``table_desired``). J4–J9 score the structure against the
reference (monolithic numerical) solution, on the physical building's three responses of the
paper (top-floor displacement, top-floor absolute acceleration, ground-storey shear)::

    J4, J5, J6 = 100 · rms(y − y_ref) / rms(y_ref)        (NRMS errors, %)
    J7, J8, J9 = 100 · max|y − y_ref| / max|y_ref|        (peak errors, %)

The benchmark's J4–J9 are the NRMS and peak errors of its three-storey frame's floors; here
the same measures are taken on the three responses the paper reports (the per-floor
displacement errors are given beside them). A test that stopped early is compared over the
samples it has, and the result says so (``partial``, ``samples``, ``span_s``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import xarray as xr

from rtdst.results.compare import comparison_checks, tracking_delay
from rtdst.results.dataset import attr_flag, response

STRUCTURE_CRITERIA: dict[str, tuple[str, str]] = {
    "J4": ("top_displacement", "nrms"), "J5": ("top_acceleration", "nrms"),
    "J6": ("base_shear", "nrms"), "J7": ("top_displacement", "peak"),
    "J8": ("top_acceleration", "peak"), "J9": ("base_shear", "peak"),
}
"""J4–J9: which response of the physical building and which error measure."""


def _pair(desired: np.ndarray, achieved: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    d = np.asarray(desired, dtype=float).ravel()
    a = np.asarray(achieved, dtype=float).ravel()
    n = min(d.size, a.size)
    if n < 3:
        raise ValueError(f"criteria need at least 3 common samples, got {n}")
    d, a = d[:n], a[:n]
    if not (np.all(np.isfinite(d)) and np.all(np.isfinite(a))):
        raise ValueError("criteria: a signal has non-finite samples")
    return d, a


def nrms_error(desired: np.ndarray, achieved: np.ndarray) -> float:
    """``100 · rms(a − d) / rms(d)`` (%) over the common samples (NaN if ``d`` is zero)."""
    d, a = _pair(desired, achieved)
    ref = float(np.sqrt(np.mean(d**2)))
    return 100.0 * float(np.sqrt(np.mean((a - d) ** 2))) / ref if ref else float("nan")


def peak_error(desired: np.ndarray, achieved: np.ndarray) -> float:
    """``100 · max|a − d| / max|d|`` (%) over the common samples (NaN if ``d`` is zero)."""
    d, a = _pair(desired, achieved)
    ref = float(np.abs(d).max())
    return 100.0 * float(np.abs(a - d).max()) / ref if ref else float("nan")


def tracking_criteria(desired: np.ndarray, achieved: np.ndarray, dt: float,
                      max_lag: float = 0.1) -> dict[str, float]:
    """J1 (ms), J2 (%), J3 (%) of ``achieved`` against ``desired`` sampled at ``dt``."""
    d, a = _pair(desired, achieved)
    return {"J1": 1e3 * tracking_delay(d, a, dt, max_lag), "J2": nrms_error(d, a),
            "J3": peak_error(d, a)}


def table_target(test: xr.Dataset) -> np.ndarray:
    """What the numerical substructures ask the table to do at each step,
    ``ü_g1 + ü_c1 + K[φ̈_c1]`` at ``t_k`` (from the test's own records)."""
    if "table_target" in test:
        return np.asarray(test["table_target"].values, dtype=float)
    raise ValueError("criteria: the test file has no table_target (written by rtdst test)")


def criteria(test: xr.Dataset, reference: xr.Dataset | None = None,
             building: str | None = None) -> dict[str, Any]:
    """J1–J9 of a test (J4–J9 only with a ``reference`` simulation), in a JSON-ready dict.

    ``building`` defaults to the test's physical building (``attrs["physical"]``). Keys:
    ``J1`` … ``J9``, ``J2_achieved`` (virtual lab only: the true table acceleration's NRMS
    against the target), ``floors`` (per-floor displacement NRMS and peak errors), ``samples``,
    ``span_s``, ``partial`` (the test stopped before the reference's end, or is shorter; with
    ``notes`` saying so, :func:`rtdst.results.comparison_checks`), ``stopped_because``. Runs
    that are not comparable (record, scaling, rate) raise ``ValueError``.
    """
    time = np.asarray(test["time"].values, dtype=float)
    if time.size < 3:
        raise ValueError("criteria: the test has fewer than 3 samples")
    dt = float(time[1] - time[0])
    out: dict[str, Any] = tracking_criteria(table_target(test), test["table_achieved"].values,
                                            dt)
    n = time.size
    if "table_achieved_true" in test:
        out["J2_achieved"] = nrms_error(table_target(test), test["table_achieved_true"].values)
    out["samples"] = n
    out["partial"] = not attr_flag(test, "completed", default=True)
    if reference is not None:
        span = comparison_checks(test, reference)
        n = min(n, reference.sizes["time"])
        out.update(samples=n, partial=span.partial, notes=span.notes)
        name = building or str(test.attrs.get("physical", ""))
        if f"{name}_displacement" not in test or f"{name}_displacement" not in reference:
            raise ValueError(f"criteria: building {name!r} is not in both files")
        for key, (resp, kind) in STRUCTURE_CRITERIA.items():
            y, y_ref = response(test, name, resp)[:n], response(reference, name, resp)[:n]
            out[key] = nrms_error(y_ref, y) if kind == "nrms" else peak_error(y_ref, y)
        disp = test[f"{name}_displacement"].values[:n]
        disp_ref = reference[f"{name}_displacement"].values[:n]
        out["building"] = name
        out["floors"] = {"nrms_pct": [nrms_error(disp_ref[:, i], disp[:, i])
                                      for i in range(disp.shape[1])],
                         "peak_pct": [peak_error(disp_ref[:, i], disp[:, i])
                                      for i in range(disp.shape[1])]}
    out["span_s"] = float(n * dt)
    out["stopped_because"] = str(test.attrs.get("stopped_because", ""))
    return out


def criteria_block(test: xr.Dataset, reference: xr.Dataset | None = None) -> dict[str, Any]:
    """:func:`criteria` for a summary: a data problem gives ``{"error": message}`` instead of
    raising, so that a summary of what was recorded is always written."""
    try:
        return criteria(test, reference)
    except (ValueError, KeyError) as error:
        return {"error": str(error)}


__all__ = ["STRUCTURE_CRITERIA", "criteria", "criteria_block", "nrms_error", "peak_error",
           "table_target", "tracking_criteria"]
