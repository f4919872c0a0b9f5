"""The kept soil modes as a report shows them (design §10.8): the mode table (paper Table 3)
and the modes of largest x-mass participation on a plane section of the mesh (paper Eq. 1–3).

Made where the mesh exists — when the reduction is computed — and kept with it in the
reduction cache and in every run's result file, so that a report reads them from the runs
and never re-meshes the soil or re-solves the eigenproblem.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

if TYPE_CHECKING:
    import xarray as xr


class ReducedModes(Protocol):
    """What a section and a summary read of a reduction (``branch.reduce.ReducedSoil`` is
    one; this module is below it, so it names only the fields it reads)."""

    n_dofs: int
    shapes: np.ndarray
    frequencies_hz: np.ndarray
    participation: np.ndarray
    is_static: np.ndarray
    ranking: np.ndarray
    static_correction: bool
    section: ModeSection | None

SECTION_MODES = 4
"""Modes drawn on the section: the eigenmodes of largest x-mass participation."""

_SECTION_ARRAYS = ("x", "z", "quads", "surface", "shapes", "modes", "platform_x")


@dataclass(frozen=True)
class ModeSection:
    """A plane (x, z) section of the soil mesh — the 2-D model, or the node plane nearest
    ``y = W/2`` of a 3-D one — and mode shapes on it.

    ``x``, ``z`` node coordinates (m); ``quads`` (``q × 4``) the section's elements as
    indices into them; ``surface`` the nodes at ``z = depth``; ``shapes`` (``nodes × 2 ×
    k``) the x and z displacements of the modes ``modes`` (indices into the reduction's
    modes); ``platform_x`` (m) where the platforms stand; ``length``, ``depth`` (m) of the
    soil; ``where`` says which section it is.
    """

    x: np.ndarray
    z: np.ndarray
    quads: np.ndarray
    surface: np.ndarray
    shapes: np.ndarray
    modes: np.ndarray
    platform_x: np.ndarray
    length: float
    depth: float
    where: str

    def arrays(self) -> dict[str, np.ndarray]:
        """The section as named arrays (``.npz`` of the reduction cache)."""
        out = {name: np.asarray(getattr(self, name)) for name in _SECTION_ARRAYS}
        out["extent"] = np.array([self.length, self.depth])
        out["where"] = np.asarray(self.where)
        return out

    @classmethod
    def from_arrays(cls, z: Any) -> ModeSection:
        """Inverse of :meth:`arrays` (``z`` a mapping such as an open ``.npz``)."""
        length, depth = (float(v) for v in z["extent"])
        return cls(**{name: np.asarray(z[name]) for name in _SECTION_ARRAYS},
                   length=length, depth=depth, where=str(z["where"]))


def _section_quads(node_grid: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """Quads ``(q, 4)`` of a structured (x, z) section given by sorted ``nodes``, as
    positions in ``nodes``."""
    ix, iz = node_grid[nodes, 0], node_grid[nodes, -1]
    index = np.full((ix.max() + 1, iz.max() + 1), -1)
    index[ix, iz] = np.arange(nodes.size)
    quads = np.stack([index[:-1, :-1], index[1:, :-1], index[1:, 1:], index[:-1, 1:]],
                     axis=-1).reshape(-1, 4)
    return quads[(quads >= 0).all(axis=1)]


def mode_section(soil: Any, reduced: ReducedModes, platform_x: np.ndarray,
                 n_modes: int = SECTION_MODES) -> ModeSection:
    """The :class:`ModeSection` of the ``n_modes`` eigenmodes of largest participation of
    ``reduced`` on the mesh of ``soil`` (a :class:`~rtdst.substructures.soil.SoilFE`)."""
    if reduced.n_dofs != soil.n_dofs:
        raise ValueError(f"mode section: the reduction has {reduced.n_dofs} DOFs, the soil "
                         f"mesh {soil.n_dofs}")
    ranked = np.array([i for i in reduced.ranking if not reduced.is_static[i]][:n_modes],
                      dtype=np.int64)
    if soil.dimension == 3:
        j = int(np.argmin(np.abs(soil.grid[1] - soil.width / 2)))
        nodes = np.flatnonzero(soil.node_grid[:, 1] == j)
        where = f"3-D model, section y = {soil.grid[1][j]:.2f} m"
    else:
        nodes = np.arange(soil.n_nodes)
        where = f"2-D plane strain, thickness {soil.width:g} m"
    xz = soil.node_coords[nodes][:, [0, -1]]
    shapes = soil.expand(reduced.shapes[:, ranked])[nodes][:, [0, -1], :]
    return ModeSection(x=xz[:, 0].copy(), z=xz[:, 1].copy(),
                       quads=_section_quads(soil.node_grid, nodes),
                       surface=np.isclose(xz[:, 1], soil.depth), shapes=shapes, modes=ranked,
                       platform_x=np.asarray(platform_x, dtype=float),
                       length=float(soil.length), depth=float(soil.depth), where=where)


@dataclass(frozen=True)
class SoilModes:
    """What a report shows of a reduction: per kept mode the frequency (Hz), the
    x-participation and whether it is a static vector; the soil's free DOFs, whether the
    static correction is on, and the :class:`ModeSection` (``None`` if none was made)."""

    frequencies_hz: np.ndarray
    participation: np.ndarray
    is_static: np.ndarray
    n_dofs: int
    static_correction: bool
    section: ModeSection | None = None

    @classmethod
    def of(cls, reduced: ReducedModes) -> SoilModes:
        return cls(reduced.frequencies_hz, reduced.participation, reduced.is_static,
                   reduced.n_dofs, reduced.static_correction, reduced.section)

    @property
    def n_modes(self) -> int:
        return int(self.frequencies_hz.size)

    @property
    def ranking(self) -> np.ndarray:
        """Mode indices by decreasing participation (the paper's ranking, §3.3.2)."""
        return np.argsort(-self.participation, kind="stable")

    @property
    def cumulative(self) -> np.ndarray:
        """Cumulative participation in ranking order; the last value is the retained total."""
        return np.cumsum(self.participation[self.ranking])

    def mode_table(self) -> list[dict[str, Any]]:
        """Rows (rank, index, frequency, ratio, cumulative, static) in ranking order."""
        f, cum = self.frequencies_hz, self.cumulative
        return [
            {"rank": rank + 1, "index": int(i) + 1, "frequency_hz": float(f[i]),
             "ratio": float(self.participation[i]), "cumulative": float(cum[rank]),
             "static": bool(self.is_static[i])}
            for rank, i in enumerate(self.ranking)
        ]

    def dataset_parts(self) -> tuple[dict[str, tuple], dict[str, Any]]:
        """``(variables, attrs)`` for a run's Dataset: ``soil_mode_*`` over ``soil_mode``,
        ``section_*`` over the section's nodes, quads and modes."""
        variables: dict[str, tuple] = {
            "soil_mode_frequency": ("soil_mode", self.frequencies_hz,
                                    {"units": "Hz", "long_name": "kept soil mode frequency"}),
            "soil_mode_participation": ("soil_mode", self.participation, {
                "units": "1", "long_name": "x-mass participation of the kept soil mode"}),
            "soil_mode_static": ("soil_mode", self.is_static.astype(np.int8), {
                "units": "1", "long_name": "1 for a static correction vector"}),
        }
        attrs: dict[str, Any] = {"soil_dofs": int(self.n_dofs),
                                 "soil_static_correction": int(self.static_correction)}
        sec = self.section
        if sec is not None:
            variables.update({
                "section_x": ("section_node", sec.x, {"units": "m"}),
                "section_z": ("section_node", sec.z, {"units": "m"}),
                "section_surface": ("section_node", sec.surface.astype(np.int8),
                                    {"units": "1", "long_name": "1 on the soil surface"}),
                "section_quads": (("section_quad", "quad_corner"), sec.quads.astype(np.int32),
                                  {"long_name": "section elements (section_node indices)"}),
                "section_shape": (("section_node", "section_component", "section_mode"),
                                  sec.shapes, {"units": "1", "long_name":
                                               "x, z displacement of the mode shape"}),
                "section_mode_index": ("section_mode", sec.modes.astype(np.int32),
                                       {"long_name": "soil_mode index of the drawn mode"}),
                "section_platform_x": ("section_platform", sec.platform_x, {"units": "m"}),
            })
            attrs.update(section_length=sec.length, section_depth=sec.depth,
                         section_where=sec.where)
        return variables, attrs

    @classmethod
    def from_dataset(cls, ds: xr.Dataset) -> SoilModes | None:
        """The soil modes a run's Dataset holds (``None`` if it holds none: a rigid base)."""
        if "soil_mode_frequency" not in ds:
            return None
        section = None
        if "section_shape" in ds:
            section = ModeSection(
                x=ds["section_x"].values, z=ds["section_z"].values,
                quads=ds["section_quads"].values.astype(np.int64),
                surface=ds["section_surface"].values.astype(bool),
                shapes=ds["section_shape"].values,
                modes=ds["section_mode_index"].values.astype(np.int64),
                platform_x=ds["section_platform_x"].values,
                length=float(ds.attrs["section_length"]),
                depth=float(ds.attrs["section_depth"]), where=str(ds.attrs["section_where"]))
        return cls(ds["soil_mode_frequency"].values, ds["soil_mode_participation"].values,
                   ds["soil_mode_static"].values.astype(bool), int(ds.attrs["soil_dofs"]),
                   bool(ds.attrs["soil_static_correction"]), section)
