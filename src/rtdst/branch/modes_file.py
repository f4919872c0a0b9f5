"""Soil D as modes alone: the file ``soil.kind = "modes"`` reads (design §2.1.1).

A NetCDF (``.nc``) or NumPy (``.npz``) file over the dimensions ``mode`` (m kept modes),
``platform``, ``platform_dof`` (``u``, ``φ``) and ``load_node``:

- ``frequency`` (mode, Hz), mass-normalised modes (``φᵀ M φ = I``);
- damping: ``damping`` (mode × mode: ``C* = φᵀ C φ``, paper Eq. 3) or ``damping_ratio``
  (mode: ``C* = diag 2ζω``);
- the platforms (attribute or variable ``platform_names``), and either ``readout``
  (platform × platform_dof × mode: ``T_j φ``, Eq. 4–6) or the mode shapes at the platforms'
  top nodes: ``platform_node_platform`` (index), ``platform_node_x``, ``platform_node_ux``,
  ``platform_node_uz`` (node × mode), read by the same least squares as a mesh (design §2.2);
- the earthquake load (Eq. 13): ``load_x`` (load_node, m) and ``load_mass`` (load_node ×
  mode, the rows of ``M φ`` at the nodes' x DOFs), or ``participation_factor`` (mode,
  ``Γ = φᵀ M r_x``) for a uniform soil load only;
- optional: ``is_static`` (mode, 1 for a static-correction vector), ``total_mass``
  (``r_xᵀ M r_x``, kg; else ``Σ Γ²``), ``n_dofs``, ``rayleigh`` (a0, a1).

:func:`write_modes` writes a reduction in this form (``rtdst modes --export modes.nc``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from rtdst.branch.reduce import Candidates, ReducedSoil
from rtdst.config import SystemConfig


class ModesFileError(ValueError):
    """A modes file that cannot be used; the message is one line."""


def write_modes(reduced: ReducedSoil, path: str | Path) -> Path:
    """Write ``reduced`` as a modes file (``.nc`` or ``.npz`` by the suffix)."""
    path = Path(path)
    names = list(reduced.readout)
    arrays: dict[str, tuple[tuple[str, ...], np.ndarray]] = {
        "frequency": (("mode",), reduced.frequencies_hz),
        "damping": (("mode", "mode_b"), reduced.damping),
        "readout": (("platform", "platform_dof", "mode"),
                    np.stack([reduced.readout[n] for n in names]) if names
                    else np.zeros((0, 2, reduced.n_modes))),
        "load_x": (("load_node",), reduced.node_x),
        "load_mass": (("load_node", "mode"), reduced.node_mass_modes),
        "participation": (("mode",), reduced.participation),
        "is_static": (("mode",), reduced.is_static.astype(np.int8)),
        "rayleigh": (("rayleigh_term",), np.asarray(reduced.rayleigh, dtype=float)),
    }
    attrs = {"platform_names": json.dumps(names), "total_mass": float(reduced.total_mass),
             "n_dofs": int(reduced.n_dofs), "static_correction": int(reduced.static_correction),
             "info": json.dumps(reduced.info, default=jsonable),
             "what": "rtdst soil modes (paper Eq. 1-3): frequency in Hz, mass-normalised"}
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".npz":
        np.savez(path, **{k: v for k, (_, v) in arrays.items()},
                 attrs=np.asarray(json.dumps(attrs)))
    elif path.suffix.lower() == ".nc":
        import xarray as xr

        xr.Dataset({k: (d, v) for k, (d, v) in arrays.items()}, attrs=attrs).to_netcdf(path)
    else:
        raise ModesFileError(f"{path.name}: a modes file is .nc or .npz")
    return path


def _load(path: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    try:
        if path.suffix.lower() == ".npz":
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
            attrs = json.loads(str(data.pop("attrs"))) if "attrs" in data else {}
        else:
            import xarray as xr

            with xr.open_dataset(path) as ds:
                data = {k: ds[k].values for k in ds.data_vars}
                attrs = dict(ds.attrs)
    except Exception as error:
        raise ModesFileError(f"soil.modes.file ({path.name}) cannot be read: {error}") from None
    return data, attrs


def read_modes(cfg: SystemConfig) -> ReducedSoil:
    """The reduced soil of ``[soil.modes]`` (module docstring), checked against ``cfg``."""
    path = Path(cfg.soil.modes.file)
    data, attrs = _load(path)
    where = f"soil.modes.file ({path.name})"

    def need(name: str) -> np.ndarray:
        if name not in data:
            raise ModesFileError(f"{where} has no {name!r}")
        return np.asarray(data[name], dtype=float)

    f = need("frequency")
    m = f.size
    if m == 0 or np.any(~np.isfinite(f)) or np.any(f < 0):
        raise ModesFileError(f"{where}: frequencies must be finite and non-negative")
    omega = 2 * np.pi * f
    if "damping" in data:
        damping = need("damping")
    elif "damping_ratio" in data:
        damping = np.diag(2 * need("damping_ratio") * omega)
    else:
        raise ModesFileError(f"{where} has neither 'damping' (mode x mode) nor 'damping_ratio'")
    if damping.shape != (m, m) or not np.allclose(damping, damping.T, rtol=1e-10, atol=0):
        raise ModesFileError(f"{where}: damping must be a symmetric {m} x {m} matrix")
    names = _platform_names(data, attrs, where)
    readout = _readouts(data, names, m, where)
    missing = [p.name for p in cfg.platforms if p.name not in readout]
    if missing:
        raise ModesFileError(f"{where} has no mode shapes for platform {missing[0]!r} "
                             f"(it has {', '.join(names) or 'none'})")
    if "load_mass" in data:
        node_x, load = need("load_x"), need("load_mass")
        if load.shape != (node_x.size, m):
            raise ModesFileError(f"{where}: load_mass is {load.shape}, not ({node_x.size}, {m})")
    elif "participation_factor" in data:
        gm = cfg.ground_motion
        if gm.excitation != "uniform" and gm.travelling_wave.soil_load != "uniform":
            raise ModesFileError(f"{where} gives participation factors only, the soil load of "
                                 "a uniform input: set ground_motion.travelling_wave.soil_load "
                                 "= 'uniform' (or give load_x and load_mass)")
        node_x = np.zeros(1)
        load = need("participation_factor").reshape(1, m)
    else:
        raise ModesFileError(f"{where} has neither load_mass nor participation_factor")
    gamma = load.sum(axis=0)
    total = float(attrs.get("total_mass", np.sum(gamma**2)))
    participation = (np.asarray(data["participation"], dtype=float) if "participation" in data
                     else gamma**2 / total)
    is_static = (np.asarray(data["is_static"]).astype(bool) if "is_static" in data
                 else np.zeros(m, dtype=bool))
    rayleigh = tuple(float(v) for v in data.get("rayleigh", (0.0, 0.0)))
    order = np.argsort(omega, kind="stable")
    return ReducedSoil(
        omega=omega[order], shapes=np.zeros((0, m)), damping=damping[np.ix_(order, order)],
        rayleigh=(rayleigh[0], rayleigh[1]),
        readout={n: readout[n][:, order] for n in readout},
        node_x=node_x, node_mass_modes=load[:, order], participation=participation[order],
        total_mass=total, candidates=Candidates(f[order], participation[order]),
        static_correction=bool(int(attrs.get("static_correction", is_static.any()))),
        n_dofs=int(attrs.get("n_dofs", 0)), is_static=is_static[order],
        info={**_info(attrs), "source": str(path), "imported_modes": m},
    )


def _platform_names(data: dict[str, np.ndarray], attrs: dict[str, Any], where: str
                    ) -> list[str]:
    raw = attrs.get("platform_names", data.get("platform_names"))
    if raw is None:
        raise ModesFileError(f"{where} does not name its platforms (platform_names)")
    if isinstance(raw, str):
        try:
            return [str(n) for n in json.loads(raw)]
        except json.JSONDecodeError:
            return [n.strip() for n in raw.split(",") if n.strip()]
    return [str(n) for n in np.atleast_1d(raw)]


def _readouts(data: dict[str, np.ndarray], names: list[str], m: int, where: str
              ) -> dict[str, np.ndarray]:
    """``T_j φ`` per platform: given, or the least squares of design §2.2 at its nodes."""
    if "readout" in data:
        t = np.asarray(data["readout"], dtype=float)
        if t.shape != (len(names), 2, m):
            raise ModesFileError(f"{where}: readout is {t.shape}, not ({len(names)}, 2, {m})")
        return {n: t[i] for i, n in enumerate(names)}
    keys = ("platform_node_platform", "platform_node_x", "platform_node_ux",
            "platform_node_uz")
    if not all(k in data for k in keys):
        raise ModesFileError(f"{where} has neither 'readout' nor the mode shapes at the "
                             f"platform nodes ({', '.join(keys)})")
    owner = np.asarray(data[keys[0]]).astype(int)
    x, ux, uz = (np.asarray(data[k], dtype=float) for k in keys[1:])
    out = {}
    for i, name in enumerate(names):
        sel = owner == i
        arm = x[sel] - x[sel].mean() if sel.any() else x[sel]
        spread = float(arm @ arm)
        if spread <= 0:
            raise ModesFileError(f"{where}: platform {name!r} has too few nodes to read its "
                                 "rocking")
        out[name] = np.vstack([ux[sel].mean(axis=0), -(arm @ uz[sel]) / spread])
    return out


def _info(attrs: dict[str, Any]) -> dict[str, Any]:
    """The reduction's summary a file written by :func:`write_modes` keeps (else none)."""
    try:
        info = json.loads(attrs.get("info", "{}"))
    except (TypeError, json.JSONDecodeError):
        return {}
    return info if isinstance(info, dict) else {}


def jsonable(obj: Any) -> Any:
    """A numpy scalar or array as JSON can hold it (``json.dumps(…, default=jsonable)``)."""
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")
