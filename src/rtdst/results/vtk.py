"""Soil mode shapes as a VTK XML unstructured grid (``.vtu``) for ParaView.

Hand-written (no dependency): points, cells (hex8 = VTK type 12, quad4 = 9, in VTK's node
order) and one point-data vector per mode, base64-encoded little-endian binary with a UInt64
byte-count header (the VTK XML "binary" inline format). 2-D models are drawn in the ``x–z``
plane (``y = 0``) with vectors ``(u_x, 0, u_z)``.
"""

from __future__ import annotations

import base64
from collections.abc import Sequence
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from rtdst.results.files import write_text
from rtdst.substructures.soil_fe import SoilFE

VTK_HEXAHEDRON = 12
VTK_QUAD = 9

# Corner offsets (grid-index steps along x, y, z or x, z) of VTK's hexahedron and quad.
_HEX_CORNERS = np.array([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0),
                         (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)])
_QUAD_CORNERS = np.array([(0, 0), (1, 0), (1, 1), (0, 1)])


def write_modes_vtk(soil: SoilFE, shapes: np.ndarray, frequencies_hz: Sequence[float],
                    path: str | Path) -> Path:
    """Write the mesh and the mode ``shapes`` (``n_dofs × m``) to ``path`` (``.vtu``).

    Each mode is a point-data vector named ``mode_001_2.345Hz`` (number, frequency).
    """
    shapes = np.asarray(shapes, dtype=float).reshape(soil.n_dofs, -1)
    freqs = np.asarray(frequencies_hz, dtype=float)
    if freqs.size != shapes.shape[1]:
        raise ValueError(f"{shapes.shape[1]} mode shapes but {freqs.size} frequencies")
    points = _to_3d(soil.node_coords, soil.dimension)
    connectivity, cell_type = _cells(soil)
    n_cells, n_corners = connectivity.shape
    modes = soil.expand(shapes)  # (n_nodes, dim, m)

    arrays = [
        f'<PointData Vectors="{_mode_name(0, freqs[0])}">' if freqs.size else "<PointData>"
    ]
    for k in range(freqs.size):
        arrays.append(_data_array(_mode_name(k, freqs[k]), _to_3d(modes[:, :, k], soil.dimension),
                                  3))
    arrays.append("</PointData>")
    piece = [
        f'<Piece NumberOfPoints="{points.shape[0]}" NumberOfCells="{n_cells}">',
        *arrays,
        "<Points>", _data_array("Points", points, 3), "</Points>",
        "<Cells>",
        _data_array("connectivity", connectivity.astype("<i8")),
        _data_array("offsets", np.arange(1, n_cells + 1, dtype="<i8") * n_corners),
        _data_array("types", np.full(n_cells, cell_type, dtype="u1")),
        "</Cells>",
        "</Piece>",
    ]
    text = "\n".join([
        '<?xml version="1.0"?>',
        '<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" '
        'header_type="UInt64">',
        "<UnstructuredGrid>", *piece, "</UnstructuredGrid>", "</VTKFile>", "",
    ])
    return write_text(path, text)  # atomic (design §9.1)


def _mode_name(k: int, frequency: float) -> str:
    return f"mode_{k + 1:03d}_{frequency:.3f}Hz"


def _to_3d(values: np.ndarray, dim: int) -> np.ndarray:
    """``(n, 3)``: 2-D ``(x, z)`` columns become ``(x, 0, z)``."""
    if dim == 3:
        return values
    out = np.zeros((values.shape[0], 3))
    out[:, 0], out[:, 2] = values[:, 0], values[:, 1]
    return out


def _cells(soil: SoilFE) -> tuple[np.ndarray, int]:
    """Cell connectivity in VTK order, from the structured grid indices of the nodes."""
    lookup = np.empty(tuple(g.size for g in soil.grid), dtype=np.int64)
    lookup[tuple(soil.node_grid.T)] = np.arange(soil.n_nodes)
    lower = soil.node_grid[soil.mesh.t].min(axis=0)  # (n_cells, dim)
    corners = _HEX_CORNERS if soil.dimension == 3 else _QUAD_CORNERS
    index = lower[:, None, :] + corners[None, :, :]  # (n_cells, n_corners, dim)
    connectivity = lookup[tuple(np.moveaxis(index, -1, 0))]
    return connectivity, (VTK_HEXAHEDRON if soil.dimension == 3 else VTK_QUAD)


def _data_array(name: str, values: np.ndarray, components: int = 1) -> str:
    """A ``<DataArray format="binary">``: base64 of UInt64 byte count + little-endian data."""
    data = np.ascontiguousarray(values)
    if data.dtype.kind == "f":
        data = data.astype("<f8")
    vtk_type = {"f": "Float64", "i": "Int64", "u": "UInt8"}[data.dtype.kind]
    raw = data.tobytes()
    encoded = base64.b64encode(np.uint64(len(raw)).astype("<u8").tobytes() + raw).decode()
    return (f'<DataArray type="{vtk_type}" Name={quoteattr(name)} '
            f'NumberOfComponents="{components}" format="binary">{encoded}</DataArray>')
