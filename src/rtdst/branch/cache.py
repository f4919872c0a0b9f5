"""On-disk cache of the soil's modal reduction (design §2.1).

Meshing and the eigen solution of the 3-D soil take seconds to minutes, and every run of the
same soil needs the same modes, so :func:`cached_reduction` keeps them in
``$RTDST_CACHE_DIR`` (default ``~/.cache/rtdst``) as ``reduction-<key>.npz`` beside a small
``reduction-<key>.json`` that shows what the file is. The key is the SHA-256 of the canonical
JSON of everything that changes the reduction: ``cfg.soil``, ``cfg.platforms``,
``cfg.reduction`` and :data:`FORMAT_VERSION`, and the SHA-256 of each file an imported soil
reads (design §2.1.1), so that a changed file is reduced again. Files are written atomically
(temporary file, then ``os.replace``); an unreadable file is recomputed with a warning.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from rtdst.branch.modes_file import jsonable, read_modes
from rtdst.branch.reduce import Candidates, Progress, ReducedSoil, reduce_soil
from rtdst.branch.section import ModeSection, mode_section
from rtdst.config import SystemConfig
from rtdst.interrupts import check_stop, interruptible

FORMAT_VERSION = 2
"""Bump when the stored arrays or their meaning change: old files are then ignored
(2: the mode section of the report, design §10.8)."""


def cache_dir() -> Path:
    """``$RTDST_CACHE_DIR`` or ``~/.cache/rtdst``."""
    env = os.environ.get("RTDST_CACHE_DIR")
    return Path(env) if env else Path.home() / ".cache" / "rtdst"


def key_material(cfg: SystemConfig) -> dict[str, Any]:
    """What the reduction depends on, as plain JSON data."""
    material = {
        "format": FORMAT_VERSION,
        "soil": cfg.soil.model_dump(mode="json"),
        "platforms": [p.model_dump(mode="json") for p in cfg.platforms],
        "reduction": cfg.reduction.model_dump(mode="json"),
    }
    files = cfg.soil.files()
    if files:
        material["files"] = {name: _file_digest(Path(path)) for name, path in files.items()}
    return material


def _file_digest(path: Path) -> str:
    """SHA-256 (hex) of a file's bytes; ``"missing"`` if it cannot be read."""
    digest = hashlib.sha256()
    try:
        with path.open("rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                digest.update(chunk)
    except OSError:
        return "missing"
    return digest.hexdigest()


def cache_key(cfg: SystemConfig) -> str:
    """SHA-256 (hex) of the canonical JSON of :func:`key_material`."""
    return _digest(key_material(cfg))


def _digest(material: dict[str, Any]) -> str:
    text = json.dumps(material, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def cache_path(cfg: SystemConfig) -> Path:
    """The ``.npz`` file that holds (or will hold) the reduction of ``cfg``."""
    return cache_dir() / f"reduction-{cache_key(cfg)}.npz"


def cached_reduction(cfg: SystemConfig, progress: Progress = None) -> ReducedSoil:
    """The reduced soil of ``cfg``: from the cache, or computed (and stored) if absent.

    ``progress(stage, fraction)`` is told ``"meshing"``, ``"eigen solution"`` and ``"done"``.
    A soil given as modes (``soil.kind = "modes"``) is read from its file (design §2.1.1).
    """
    if cfg.soil.kind == "modes":
        reduced = read_modes(cfg)
        _tell(progress, "done", 1.0)
        return reduced
    path = cache_path(cfg)
    if path.exists():
        try:
            reduced = load_reduction(path, cache_key(cfg))
        except Exception as exc:  # any unreadable file is recomputed
            warnings.warn(f"soil reduction cache {path} is unreadable ({exc}); recomputing it",
                          RuntimeWarning, stacklevel=2)
        else:
            _tell(progress, "done", 1.0)
            return reduced
    reduced = interruptible(lambda: _compute(cfg, progress))  # a stop ends it (design §9.3)
    try:
        save_reduction(path, reduced, key_material(cfg))
    except OSError as exc:
        warnings.warn(f"could not write the soil reduction cache {path} ({exc})",
                      RuntimeWarning, stacklevel=2)
    _tell(progress, "done", 1.0)
    return reduced


def _compute(cfg: SystemConfig, progress: Progress) -> ReducedSoil:
    """Mesh, reduce, and draw the section of the modes while the mesh exists."""
    from rtdst.substructures.platform import platform_readout
    from rtdst.substructures.soil import build_soil

    _tell(progress, "meshing", 0.0)
    soil = build_soil(cfg, progress)
    readouts = {p.name: platform_readout(soil, p) for p in cfg.platforms}
    _tell(progress, "eigen solution", 0.5)
    reduced = reduce_soil(cfg, soil, readouts, progress)
    if soil.node_grid is None:          # imported matrices: no structured mesh to cut
        return reduced
    section = mode_section(soil, reduced, np.array([p.x for p in cfg.platforms]))
    return replace(reduced, section=section)


def _tell(progress: Progress, stage: str, fraction: float) -> None:
    check_stop()  # a safe point for a stop signal (design §9.3)
    if progress is not None:
        progress(stage, fraction)


def save_reduction(path: Path, reduced: ReducedSoil, material: dict[str, Any]) -> None:
    """Write ``reduced`` to ``path`` (``.npz``) and its JSON sidecar, each atomically."""
    names = list(reduced.readout)
    m = reduced.n_modes
    meta = {
        "key": _digest(material),
        "format": FORMAT_VERSION,
        "readout_names": names,
        "info": reduced.info,
    }
    arrays = {
        "omega": reduced.omega,
        "shapes": reduced.shapes,
        "damping": reduced.damping,
        "rayleigh": np.asarray(reduced.rayleigh, dtype=float),
        "readout": (np.stack([reduced.readout[n] for n in names]) if names
                    else np.zeros((0, 2, m))),
        "node_x": reduced.node_x,
        "node_mass_modes": reduced.node_mass_modes,
        "participation": reduced.participation,
        "total_mass": np.asarray(reduced.total_mass),
        "candidate_frequencies_hz": reduced.candidates.frequencies_hz,
        "candidate_ratio": reduced.candidates.ratio,
        "static_correction": np.asarray(reduced.static_correction),
        "n_dofs": np.asarray(reduced.n_dofs),
        "is_static": reduced.is_static,
        "meta": np.asarray(json.dumps(meta, default=jsonable)),
    }
    if reduced.section is not None:
        arrays.update({f"section_{k}": v for k, v in reduced.section.arrays().items()})
    path.parent.mkdir(parents=True, exist_ok=True)
    _atomic_write(path, lambda f: np.savez(f, **arrays))
    sidecar = {"what": "rtdst soil modal reduction (paper Eq. 1-3)", "file": path.name,
               "modes": m, "participation": float(reduced.cumulative[-1]),
               "key": meta["key"], "key_material": material}
    text = json.dumps(sidecar, indent=2, sort_keys=True).encode("utf-8")
    _atomic_write(path.with_suffix(".json"), lambda f: f.write(text))


def load_reduction(path: Path, key: str | None = None) -> ReducedSoil:
    """Read a file written by :func:`save_reduction`; ``key``, if given, must match."""
    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(str(z["meta"]))
        if meta.get("format") != FORMAT_VERSION:
            raise ValueError(f"format {meta.get('format')} is not {FORMAT_VERSION}")
        if key is not None and meta.get("key") != key:
            raise ValueError("the file's key does not match its name")
        omega = z["omega"]
        m = omega.size
        readout = z["readout"]
        reduced = ReducedSoil(
            omega=omega,
            shapes=z["shapes"],
            damping=z["damping"],
            rayleigh=(float(z["rayleigh"][0]), float(z["rayleigh"][1])),
            readout={n: readout[i] for i, n in enumerate(meta["readout_names"])},
            node_x=z["node_x"],
            node_mass_modes=z["node_mass_modes"],
            participation=z["participation"],
            total_mass=float(z["total_mass"]),
            candidates=Candidates(z["candidate_frequencies_hz"], z["candidate_ratio"]),
            static_correction=bool(z["static_correction"]),
            n_dofs=int(z["n_dofs"]),
            is_static=z["is_static"],
            info=meta.get("info", {}),
            section=(ModeSection.from_arrays({k[8:]: z[k] for k in z.files
                                              if k.startswith("section_")})
                     if "section_shapes" in z.files else None),
        )
    expected = {"shapes": (reduced.n_dofs, m), "damping": (m, m),
                "node_mass_modes": (reduced.node_x.size, m), "participation": (m,)}
    for name, shape in expected.items():
        if getattr(reduced, name).shape != shape:
            raise ValueError(f"{name} has shape {getattr(reduced, name).shape}, not {shape}")
    return reduced


def _atomic_write(path: Path, write: Any) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
