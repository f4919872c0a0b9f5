"""Rigid bearing platforms: the rigid-body readout ``T_j`` (design §2.2, paper Eq. 4–5).

A building j stands on the top-surface centre of its platform; the platform's translation
``u_c`` and rocking angle ``φ_c`` about ``y`` give the rigid-body motion of the floors,
``u_hi = u_c + h_i φ_c`` (paper Eq. 4), i.e. ``R_j = [1  h_i]`` (Eq. 5).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from rtdst.config import Platform
from rtdst.substructures.soil_fe import SoilFE


def platform_readout(soil: SoilFE, platform: Platform) -> np.ndarray:
    """``T_j`` (``2 × n_dofs``): ``[u_c, φ_c] = T_j u`` from the platform's top-surface nodes.

    Least squares over the top nodes (design §2.2): ``u_c = mean(u_x)`` and
    ``φ_c = −Σ(x − x̄) u_z / Σ(x − x̄)²``, so that the rigid rotation ``u_x = (z − z_top) φ``,
    ``u_z = −(x − x_c) φ`` (plus any translation) reads back ``(u_c, φ_c)`` exactly. ``x̄``, the
    mean node abscissa, equals the platform centre ``x_c`` on the grid of
    :func:`~rtdst.substructures.soil.grid_lines` (platform edges are grid lines, uniformly
    subdivided) and makes ``φ_c`` insensitive to a vertical translation. Rows are in free-DOF
    space (the nodal readout times ``P``). On an imported soil the top nodes are the highest of
    the platform's node set (design §2.1.1); the same formula then holds for any spacing.
    """
    nodes = soil.top_nodes_of(platform)
    x = soil.node_coords[nodes, 0]
    arm = x - x.mean() if nodes.size else x
    spread = float(arm @ arm)
    if spread <= 0.0:
        raise ValueError(f"platform {platform.name!r} has too few top-surface nodes to read "
                         "its rocking")
    dim = soil.dimension
    rows = np.r_[np.zeros(nodes.size, dtype=int), np.ones(nodes.size, dtype=int)]
    cols = np.r_[nodes * dim, nodes * dim + dim - 1]
    vals = np.r_[np.full(nodes.size, 1.0 / nodes.size), -arm / spread]
    nodal = sp.csr_array((vals, (rows, cols)), shape=(2, soil.n_nodes * dim))
    return (nodal @ soil.P).toarray()
