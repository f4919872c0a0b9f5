"""Kernel arguments in bundles: numba-typable named tuples of arrays (design §10.4).

The compiled kernels of the monolithic solver, the loop and the virtual lab take these instead
of long positional lists: each list is written once, here, and packed once, by one builder.
Every field is a numpy array (named tuples of arrays are numba types; attribute access
compiles to a field load).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import NamedTuple

import numpy as np
import scipy.linalg

from rtdst.substructures.building import ShearBuilding

#: rows of the buildings' work array (see :mod:`rtdst.solvers.kernels`)
WORK_ROWS = 10


class BuildingArrays(NamedTuple):
    """All buildings' constant arrays, storeys bottom-up, buildings one after another.

    ``m`` floor masses, ``k1`` initial storey stiffness, ``fy`` storey yield force, ``alpha``
    each building's hardening ratio, ``start`` each building's first storey (and the total
    at the end), ``plat`` each storey's platform index, ``h`` floor heights above the base,
    ``c`` the block-diagonal damping matrix (relative velocities).
    """

    m: np.ndarray
    k1: np.ndarray
    fy: np.ndarray
    alpha: np.ndarray
    start: np.ndarray
    plat: np.ndarray
    h: np.ndarray
    c: np.ndarray

    @property
    def nb(self) -> int:
        """Total storeys."""
        return int(self.start[-1])

    def slices(self, names: Sequence[str]) -> Iterator[tuple[str, slice]]:
        """``(name, storeys)`` of each building (``names`` in packing order)."""
        for j, name in enumerate(names):
            yield name, slice(int(self.start[j]), int(self.start[j + 1]))


class BuildingState(NamedTuple):
    """The buildings' state and Newton scratch: floor displacement ``u``, velocity ``v`` and
    acceleration ``a`` relative to the base, plastic drift, ``work`` rows (kernels module) and
    the Newton matrix ``kmat``."""

    u: np.ndarray
    v: np.ndarray
    a: np.ndarray
    plastic: np.ndarray
    work: np.ndarray
    kmat: np.ndarray


def pack_buildings(buildings: Sequence[ShearBuilding],
                   platform_names: Sequence[str]) -> BuildingArrays:
    """The :class:`BuildingArrays` of ``buildings`` (possibly none) on ``platform_names``."""
    index = {p: i for i, p in enumerate(platform_names)}
    sizes = [b.n for b in buildings]
    start = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)

    def cat(values: list[np.ndarray], dtype: type = float) -> np.ndarray:
        return np.ascontiguousarray(np.concatenate(values), dtype=dtype) if values \
            else np.zeros(0, dtype)

    nb = int(start[-1])
    damping = scipy.linalg.block_diag(*[b.damping_matrix for b in buildings]) if buildings \
        else np.zeros((0, 0))
    return BuildingArrays(
        m=cat([np.asarray(b.masses, float) for b in buildings]),
        k1=cat([np.asarray(b.k1, float) for b in buildings]),
        fy=cat([np.asarray(b.fy, float) for b in buildings]),
        alpha=np.array([b.alpha for b in buildings], float),
        start=start,
        plat=cat([np.full(b.n, index[b.platform]) for b in buildings], np.int64),
        h=cat([np.asarray(b.heights, float) for b in buildings]),
        c=np.ascontiguousarray(damping.reshape(nb, nb), dtype=float),
    )


def building_state(nb: int) -> BuildingState:
    """A :class:`BuildingState` at rest for ``nb`` storeys."""
    return BuildingState(u=np.zeros(nb), v=np.zeros(nb), a=np.zeros(nb), plastic=np.zeros(nb),
                         work=np.zeros((WORK_ROWS, nb)), kmat=np.zeros((nb, nb)))


class CondensedSoil(NamedTuple):
    """The linear soil condensed out of the monolithic step (kernels module): ``pt`` the
    stacked right-hand-side operator, ``gt = Gᵀ``, ``mbb = M_b B``, ``bb = B`` and
    ``tread`` the platform readout rows; ``kt = −A_F (A_ss⁻¹ K_s)ᵀ`` for the generalised-α
    stiffness history (no rows for Newmark)."""

    pt: np.ndarray
    gt: np.ndarray
    mbb: np.ndarray
    bb: np.ndarray
    tread: np.ndarray
    kt: np.ndarray


class SoilState(NamedTuple):
    """Soil coordinates ``u`` (``q_D``), velocities ``v`` and accelerations ``a``."""

    u: np.ndarray
    v: np.ndarray
    a: np.ndarray


class DenseScratch(NamedTuple):
    """Work vectors of the dense monolithic step (kernels module): ``xs`` the stacked
    right-hand-side history ``[W_s; Z_s; W_b − ü_g; −g]``, ``y`` the soil's predictor,
    ``soil_rhs`` ``M_b B W_s`` and ``ug_eff`` the platforms' effective ground acceleration."""

    xs: np.ndarray
    y: np.ndarray
    soil_rhs: np.ndarray
    ug_eff: np.ndarray


class Records(NamedTuple):
    """Histories the monolithic kernel writes (rows = steps): floor displacement, absolute
    acceleration, drift, shear, platform readout; soil ``us``/``vs`` and building velocities
    ``vb`` only when they have rows (``record_state``)."""

    u: np.ndarray
    a: np.ndarray
    drift: np.ndarray
    shear: np.ndarray
    plat: np.ndarray
    us: np.ndarray
    vs: np.ndarray
    vb: np.ndarray
