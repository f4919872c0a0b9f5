"""The channel map: which entry of which SimApp vector carries which quantity, in which unit
(``[test.network]``, design §11.2).

Both ends resolve the same map for the physical building's ``n`` floors into flat index and
factor arrays; small compiled kernels then move numbers between a message and rtdst's
buffers without allocating (the client's whole step is two of them: :func:`next_trial`,
:func:`read_reply`):

- ctrl sources (SI): ``[table_displacement, table_velocity, table_acceleration,
  rocking_acceleration, time, 0, platform_rotation, rocking_velocity]``;
- daq destinations: the :class:`~rtdst.lab.base.Measurement` buffer ``[a_floor (n), a_table,
  x_table, v_table, u_floor (n)]`` followed by the storey shears ``(n)``, the lab's time and
  the specimen's base shear and base moment beyond its rigid-body inertia
  (:class:`BaseInertia`, design §11.13).

``value_SI = value_wire × factor``: the kind's unit (``[test.network.units]``), but rad,
rad/s and rad/s² for the rotational channels and force × length for ``base_moment``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import njit

from rtdst.config.schema import NetworkLabConfig
from rtdst.lab.base import reference_step
from rtdst.lab.network.simapp import KINDS, Action, Sizes
from rtdst.units import GAL, G

INCH = 0.0254
LBF = 4.4482216152605
#: wire unit → SI factor, per vector kind (the names ``WireUnits`` accepts)
UNIT_FACTORS: dict[str, dict[str, float]] = {
    "disp": {"m": 1.0, "mm": 1e-3, "cm": 1e-2, "in": INCH},
    "vel": {"m/s": 1.0, "mm/s": 1e-3, "cm/s": 1e-2, "in/s": INCH},
    "accel": {"m/s2": 1.0, "g": G, "cm/s2": GAL, "gal": GAL, "mm/s2": 1e-3, "in/s2": INCH},
    "force": {"N": 1.0, "kN": 1e3, "kip": 1e3 * LBF, "lbf": LBF},
    "time": {"s": 1.0, "ms": 1e-3},
}
CTRL_SOURCES = ("table_displacement", "table_velocity", "table_acceleration",
                "rocking_acceleration", "time", "zero", "platform_rotation", "rocking_velocity")
N_SOURCES = len(CTRL_SOURCES)
PER_FLOOR = frozenset({"floor_displacement", "floor_acceleration", "storey_shear"})
ROTATIONAL = frozenset({"platform_rotation", "rocking_velocity", "rocking_acceleration"})
#: the basic DOF a ctrl displacement entry is (genericClient's layout): translation, rotation
BASE_DOF = {"table_displacement": 0, "platform_rotation": 1}
_COMMIT = float(Action.COMMIT_STATE)


@dataclass(frozen=True)
class ChannelMap:
    """A resolved map for ``n`` floors: :attr:`sizes`, ``ctrl_code``/``ctrl_factor`` (one per
    ctrl entry, in wire order) and ``daq_dest``/``daq_factor`` (one per daq entry; −1 =
    ignored)."""

    n_floors: int
    sizes: Sizes
    ctrl_code: np.ndarray
    ctrl_factor: np.ndarray
    daq_dest: np.ndarray
    daq_factor: np.ndarray
    #: the basic DOFs (``BASE_DOF``) of genericClient's layout, in its order: each ctrl
    #: displacement entry the platform's translation or rotation, the daq force entries the
    #: base shear and moment in the same order; empty for any other layout
    base_dofs: tuple[int, ...] = ()
    #: wire → SI of a basic DOF's displacement, acceleration and force (``base_dofs``'s order)
    base_factors: np.ndarray = field(default_factory=lambda: np.zeros((3, 0)))

    @property
    def ext_size(self) -> int:
        return 3 * self.n_floors + 6

    @property
    def time_slot(self) -> int:
        """Where the lab's time is in the readings (then base shear, base moment)."""
        return 3 * self.n_floors + 3

    @property
    def step_at_commit(self) -> bool:
        """genericClient's layout: OpenSees sends a step's trial twice (its predictor, then the
        solved state) and commits it once, so a lockstep table steps at ``commitState``."""
        return bool(self.base_dofs)

    @property
    def carries_rocking(self) -> bool:
        return bool(np.any(self.ctrl_code == CTRL_SOURCES.index("rocking_acceleration")))

    @property
    def carries_shear(self) -> bool:
        n = self.n_floors
        return bool(np.all(np.isin(np.arange(2 * n + 3, 3 * n + 3), self.daq_dest)))

    @classmethod
    def resolve(cls, cfg: NetworkLabConfig, n_floors: int) -> ChannelMap:
        n = int(n_floors)
        ctrl, daq = cfg.vectors()
        force_unit = UNIT_FACTORS["force"][cfg.units.force]
        disp_unit = UNIT_FACTORS["disp"][cfg.units.disp]

        def factor(kind: str, name: str) -> float:
            if name in ROTATIONAL:
                return 1.0
            if name == "base_moment":
                return force_unit * disp_unit
            return UNIT_FACTORS[kind][getattr(cfg.units, kind)]

        codes: list[int] = []
        cfac: list[float] = []
        ctrl_sizes = []
        for kind in KINDS:
            names = getattr(ctrl, kind)
            for name in names:
                codes.append(CTRL_SOURCES.index(name))
                cfac.append(factor(kind, name))
            ctrl_sizes.append(len(names))
        dest: list[int] = []
        dfac: list[float] = []
        daq_sizes = []
        t = 3 * n + 3
        where = {"table_acceleration": n, "table_displacement": n + 1, "table_velocity": n + 2,
                 "time": t, "base_shear": t + 1, "base_moment": t + 2}
        start = {"floor_acceleration": 0, "floor_displacement": n + 3, "storey_shear": 2 * n + 3}
        for kind in KINDS:
            size = 0
            for name in getattr(daq, kind):
                if name in PER_FLOOR:
                    dest.extend(range(start[name], start[name] + n))
                    dfac.extend([factor(kind, name)] * n)
                    size += n
                else:
                    dest.append(where.get(name, -1))
                    dfac.append(factor(kind, name))
                    size += 1
            daq_sizes.append(size)
        dofs: tuple[int, ...] = ()
        base = [BASE_DOF.get(name, -1) for name in ctrl.disp]
        forces = ["base_shear", "base_moment"]
        if base and -1 not in base and daq.force == [forces[d] for d in base]:
            dofs = tuple(base)
        accel_unit = UNIT_FACTORS["accel"][cfg.units.accel]
        base_factors = np.array([[disp_unit, 1.0][d] for d in dofs] + [
            [accel_unit, 1.0][d] for d in dofs] + [[force_unit, force_unit * disp_unit][d]
                                                   for d in dofs]).reshape(3, len(dofs))
        sizes = Sizes.of(ctrl_sizes, daq_sizes, cfg.data_size)
        return cls(n, sizes, np.array(codes, np.int64), np.array(cfac),
                   np.array(dest, np.int64), np.array(dfac), dofs, base_factors)

    def require_floor_readings(self) -> None:
        """rtdst's own client needs the floors' and the table's accelerations back."""
        dest = set(self.daq_dest.tolist())
        if self.n_floors not in dest:
            raise ValueError("test.network.daq.accel must carry 'table_acceleration'")
        if not set(range(self.n_floors)) <= dest:
            raise ValueError("test.network.daq.accel must carry 'floor_acceleration' (the "
                             "physical building's absolute floor accelerations)")

    def wire_matrices(self, inertia: BaseInertia) -> tuple[np.ndarray, np.ndarray]:
        """The replies to ``getInitialStiff``/``getTangentStiff`` and to ``getMass``: the
        specimen's stiffness and mass at the basic DOFs (:attr:`base_dofs`), in wire units,
        column-major as genericClient reads them; empty without genericClient's layout."""
        d = list(self.base_dofs)
        disp, accel, force = self.base_factors
        k = inertia.stiffness[np.ix_(d, d)] * disp[None, :] / force[:, None]
        m = inertia.mass[np.ix_(d, d)] * accel[None, :] / force[:, None]
        return k.ravel(order="F"), m.ravel(order="F")


@dataclass(frozen=True)
class BaseInertia:
    """The physical building as the platform carries it (design §11.13), at the platform's
    translation ``x`` and rotation ``φ``: ``weights`` ``(2, n)`` = ``[m_i; m_i h_i]`` (the base
    shear and moment from the floors' absolute accelerations), the rigid-body ``mass`` =
    ``[[Σm, Σmh], [Σmh, Σmh²]]`` and the static ``stiffness`` condensed to the base (zero:
    a rigid motion of the base strains no storey)."""

    weights: np.ndarray
    mass: np.ndarray
    stiffness: np.ndarray

    @classmethod
    def of(cls, masses: np.ndarray, heights: np.ndarray) -> BaseInertia:
        m, h = np.asarray(masses, float), np.asarray(heights, float)
        weights = np.vstack([m, m * h])
        return cls(weights, weights @ np.vstack([np.ones_like(h), h]).T, np.zeros((2, 2)))

    @classmethod
    def none(cls, n_floors: int) -> BaseInertia:
        """No building known: base shear and moment read zero."""
        return cls(np.zeros((2, n_floors)), np.zeros((2, 2)), np.zeros((2, 2)))


@njit(cache=True, nogil=True)
def fill_ctrl(values, src, code, factor) -> None:
    """Client: ctrl entries ``values[1 + i] = src[code[i]] / factor[i]``."""
    for i in range(code.size):
        values[1 + i] = src[code[i]] / factor[i]


@njit(cache=True, nogil=True)
def read_ctrl(values, code, factor, src) -> None:
    """Server: ``src[code[i]] = values[1 + i] · factor[i]`` (``src`` SI, 6 slots)."""
    for i in range(code.size):
        src[code[i]] = values[1 + i] * factor[i]


@njit(cache=True, nogil=True)
def read_daq(values, dest, factor, ext) -> None:
    """Client: ``ext[dest[i]] = values[i] · factor[i]`` for every kept daq entry."""
    for i in range(dest.size):
        if dest[i] >= 0:
            ext[dest[i]] = values[i] * factor[i]


@njit(cache=True, nogil=True)
def fill_daq(values, ext, dest, factor) -> None:
    """Server: daq entries ``values[i] = ext[dest[i]] / factor[i]`` (0 where ignored)."""
    for i in range(dest.size):
        values[i] = ext[dest[i]] / factor[i] if dest[i] >= 0 else 0.0


@njit(cache=True, nogil=True)
def next_trial(commit, trial, src, motion, limits, code, factor, command, dt, t,
               first) -> None:
    """Client, one step in place: ``commit`` ← the previous trial as ``commitState`` (not
    before the first), the table's reference motion ``motion = [a, v, x]`` advanced by
    ``command`` through the table's high-pass (:func:`~rtdst.lab.base.reference_step`, the
    motion the limits check; from rest at the first), then the trial's ctrl entries from
    ``src = [x, v, command, rocking, t, 0]``."""
    if first:
        motion[0] = command
        motion[1] = 0.0
        motion[2] = 0.0
    else:
        for i in range(1 + code.size):
            commit[i] = trial[i]
        commit[0] = _COMMIT
        motion[0], motion[1], motion[2] = reference_step(limits, motion[0], motion[1],
                                                         motion[2], command, dt)
    src[0] = motion[2]
    src[1] = motion[1]
    src[2] = command
    src[4] = t
    fill_ctrl(trial, src, code, factor)


@njit(cache=True, nogil=True)
def read_reply(values, dest, factor, ext, head) -> None:
    """Client: :func:`read_daq` into ``ext``, then ``head[:] = ext[:head.size]`` (the
    :class:`~rtdst.lab.base.Measurement` buffer)."""
    read_daq(values, dest, factor, ext)
    for i in range(head.size):
        head[i] = ext[i]


def warmup() -> None:
    """Compile the kernels (before any clock runs)."""
    v = np.zeros(8)
    code = np.zeros(1, np.int64)
    f = np.ones(1)
    src = np.zeros(6)
    fill_ctrl(v, src, code, f)
    read_ctrl(v, code, f, src)
    read_daq(v, code, f, src)
    fill_daq(v, src, code, f)
    for first in (True, False):
        next_trial(v, v.copy(), src, np.zeros(3), np.zeros(6), code, f, 0.0, 1e-3, 0.0, first)
    read_reply(v, code, f, src, np.zeros(2))
