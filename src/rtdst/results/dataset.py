"""Self-describing result files (design §4): xarray Dataset ↔ NetCDF, peaks, MATLAB export.

A result Dataset has coordinates ``time`` (s), ``platform`` (names) and, per building ``B``,
``B_storey`` (1…n bottom-up); variables ``B_displacement``, ``B_acceleration``, ``B_drift``,
``B_shear`` ``(time, B_storey)`` and ``platform_translation``, ``platform_rocking``,
``ground_acceleration`` ``(time, platform)``, each with ``units`` and ``long_name``. Global
attributes: ``config`` (the TOML text of the run), ``buildings`` (comma-separated names),
``rtdst_version`` (marks an rtdst file), the run's ``meta`` and extra ``attrs`` (booleans
such as ``completed`` as the integers 1/0, read back by :func:`attr_flag`) and, written last,
the completeness marker ``rtdst_complete = 1`` (design §9.1).
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import scipy.io
import xarray as xr

from rtdst.results.files import (
    COMPLETE_ATTR,
    IncompleteResult,
    atomic_path,
    mark_complete,
    write_text,
)
from rtdst.results.history import SimulationResult
from rtdst.version import __version__

_BUILDING_VARIABLES = {
    "displacement": ("m", "floor displacement relative to the moving base"),
    "acceleration": ("m s-2", "absolute floor acceleration"),
    "drift": ("m", "storey drift"),
    "shear": ("N", "storey shear force (spring part)"),
}
_PLATFORM_VARIABLES = {
    "platform_translation": ("m", "platform top translation u_c relative to the bedrock"),
    "platform_rocking": ("rad", "platform rocking angle phi_c about y"),
    "ground_acceleration": ("m s-2", "input ground acceleration at the platform"),
}
_RESERVED = ("config", "buildings", "rtdst_version", COMPLETE_ATTR)
_MATLAB_NAME_LENGTH = 63


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)


def _netcdf_attr(value: Any) -> str | int | float | np.ndarray:
    """A NetCDF-safe attribute: numbers and strings as they are, bools as 1/0, the rest JSON."""
    if isinstance(value, bool | np.bool_):
        return int(bool(value))
    if isinstance(value, str):
        return value
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        return float(value)
    if isinstance(value, list | tuple | np.ndarray):
        array = np.asarray(value)
        if array.ndim == 1 and array.size and array.dtype.kind in "iuf":
            return array
    return json.dumps(value, default=_json_default)


def to_dataset(result: SimulationResult, config_toml: str, attrs: dict[str, Any]) -> xr.Dataset:
    """The Dataset of a run (module docstring); ``result.extra`` is added as given."""
    coords: dict[str, Any] = {
        "time": ("time", np.asarray(result.time, dtype=float),
                 {"units": "s", "long_name": "time"}),
        "platform": ("platform", list(result.platform_names), {"long_name": "platform"}),
    }
    variables: dict[str, Any] = {}
    for name, history in result.buildings.items():
        storey = f"{name}_storey"
        n = np.asarray(history.displacement).shape[1]
        coords[storey] = (storey, np.arange(1, n + 1),
                          {"units": "1", "long_name": f"{name} storey, from the ground up"})
        for key, (units, long_name) in _BUILDING_VARIABLES.items():
            variables[f"{name}_{key}"] = (("time", storey), np.asarray(getattr(history, key)),
                                          {"units": units, "long_name": f"{name} {long_name}"})
    for key, (units, long_name) in _PLATFORM_VARIABLES.items():
        variables[key] = (("time", "platform"), np.asarray(getattr(result, key)),
                          {"units": units, "long_name": long_name})
    for key, (dims, values, var_attrs) in result.extra.items():
        variables[key] = (tuple(dims), np.asarray(values), dict(var_attrs))
    ds = xr.Dataset(variables, coords=coords)
    for key, value in [*result.meta.items(), *attrs.items()]:
        if str(key) not in _RESERVED:
            ds.attrs[str(key)] = _netcdf_attr(value)
    ds.attrs["config"] = config_toml
    ds.attrs["buildings"] = ",".join(result.buildings)
    ds.attrs["rtdst_version"] = __version__
    return ds


def save(ds: xr.Dataset, path: str | Path) -> Path:
    """Write ``ds`` as NetCDF-4 (zlib-compressed numeric data variables), atomically and with
    the completeness marker set last (design §9.1); returns the path."""
    path = Path(path)
    encoding = {name: {"zlib": True, "complevel": 4}
                for name, var in ds.data_vars.items() if var.dtype.kind in "biuf"}
    out = ds.copy(deep=False)
    out.attrs.pop(COMPLETE_ATTR, None)
    with atomic_path(path) as tmp:
        out.to_netcdf(tmp, engine="netcdf4", encoding=encoding)
        mark_complete(tmp)
    return path


def attr_flag(ds: xr.Dataset, name: str, default: bool = False) -> bool:
    """A boolean global attribute (stored as 1/0; older files: ``"true"``/``"false"``)."""
    value = ds.attrs.get(name)
    if value is None:
        return default
    if isinstance(value, str):
        return value.strip().lower() in ("1", "true", "yes")
    return bool(np.asarray(value).ravel()[0])


def open_result(path: str | Path) -> xr.Dataset:
    """Read an rtdst result file fully into memory (the file is closed afterwards).

    Refuses, naming the file, anything that is not a complete rtdst result: not NetCDF, no
    ``rtdst_version``, or no completeness marker (:class:`IncompleteResult`).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such result file")
    try:
        with xr.open_dataset(path, engine="netcdf4") as ds:
            ds.load()
    except (OSError, ValueError, RuntimeError, KeyError) as error:
        raise ValueError(f"{path}: not a NetCDF file ({error})") from None
    if "rtdst_version" not in ds.attrs:
        raise ValueError(f"{path}: not an rtdst result file (no 'rtdst_version' attribute)")
    if not attr_flag(ds, COMPLETE_ATTR):
        raise IncompleteResult(f"{path}: incomplete result file (no completeness marker "
                               f"'{COMPLETE_ATTR}': its write was interrupted); run it again")
    return ds


def building_names(ds: xr.Dataset) -> list[str]:
    """The buildings of a result Dataset, in order."""
    return [name for name in str(ds.attrs.get("buildings", "")).split(",") if name]


#: The paper's three responses (§4.2, Figs. 11–17): name → (history, storey index).
RESPONSES: dict[str, tuple[str, int]] = {
    "top_displacement": ("displacement", -1),
    "top_acceleration": ("acceleration", -1),
    "base_shear": ("shear", 0),
}


def response(ds: xr.Dataset, building: str, name: str) -> np.ndarray:
    """One of :data:`RESPONSES` of ``building`` as a 1-D history."""
    quantity, storey = RESPONSES[name]
    return ds[f"{building}_{quantity}"].values[:, storey]


def peaks(ds: xr.Dataset) -> dict[str, dict[str, float]]:
    """Per building, the absolute maxima of top-floor displacement (m), top-floor absolute
    acceleration (m/s²) and ground-storey shear (N) — the peaks of the paper's Figs. 11–17."""
    return {name: {key: float(np.abs(response(ds, name, key)).max()) for key in RESPONSES}
            for name in building_names(ds)}


def write_summary(summary: dict[str, Any], path: str | Path) -> Path:
    """Write a summary (e.g. :func:`peaks`) as JSON, indent 2; returns the path."""
    return write_text(path, json.dumps(summary, indent=2, default=_json_default) + "\n")


def _matlab_name(name: str, taken: set[str]) -> str:
    """A valid, unused MATLAB identifier for ``name`` (letters, digits, _; ≤ 63 characters)."""
    base = re.sub(r"\W", "_", name, flags=re.ASCII)
    if not base or not base[0].isalpha():
        base = "v_" + base
    base = base[:_MATLAB_NAME_LENGTH]
    candidate, k = base, 1
    while candidate in taken:
        suffix = f"_{k}"
        candidate, k = base[:_MATLAB_NAME_LENGTH - len(suffix)] + suffix, k + 1
    taken.add(candidate)
    return candidate


def _matlab_value(values: np.ndarray) -> np.ndarray:
    return values.astype(object) if values.dtype.kind in "USO" else values


def export_mat(ds: xr.Dataset, path: str | Path) -> Path:
    """Write ``ds`` as a MATLAB ``.mat`` file (v5, compressed) for lab users.

    Every coordinate and variable becomes a MATLAB variable (names made MATLAB-safe; string
    coordinates become cell arrays); ``units`` and ``long_name`` are structs of their
    attributes, ``attrs`` a struct of the global attributes (``attrs.config`` the TOML).
    """
    path = Path(path)
    taken = {"units", "long_name", "attrs"}
    data: dict[str, Any] = {}
    units: dict[str, str] = {}
    long_names: dict[str, str] = {}
    for name, var in [*ds.coords.items(), *ds.data_vars.items()]:
        key = _matlab_name(str(name), taken)
        data[key] = _matlab_value(var.values)
        units[key] = str(var.attrs.get("units", ""))
        long_names[key] = str(var.attrs.get("long_name", ""))
    attr_names: set[str] = set()
    data["units"] = units
    data["long_name"] = long_names
    data["attrs"] = {_matlab_name(str(k), attr_names): v for k, v in ds.attrs.items()}
    with atomic_path(path) as tmp:
        scipy.io.savemat(tmp, data, do_compression=True, oned_as="column", appendmat=False)
    return path
