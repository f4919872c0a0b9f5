"""Configuration of a soil–adjacent-structure system (design §3), validated by pydantic.

One TOML file describes the whole system: the soil block D and its layers, the rigid bearing
platforms, the buildings standing on them, the ground motion, the analysis and (for a
real-time test) the laboratory. SI units throughout (m, kg, s, N, Pa); accelerations given
in g are named ``*_g``.

Field validation (types, signs, finite numbers in a sane range — design §9.7) is pydantic's;
an ``inf``/``nan`` anywhere or a value beyond physical sense is refused where it enters,
named by its field. The cross-field checks that need the whole
system (layers fill the depth, platforms inside the block and apart, buildings on existing
platforms) are collected by :func:`system_problems` so that a bad file gets one message per
problem, not only the first.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    field_validator,
    model_validator,
)

from rtdst.config.registry import compensation_methods
from rtdst.units import G

Ratio = Annotated[float, Field(ge=0.0, lt=1.0)]
# sane ranges (SI): finite, and far beyond any real soil, structure, table or record
Length = Annotated[float, Field(gt=0.0, le=1e4)]  # m
Coordinate = Annotated[float, Field(ge=-1e4, le=1e4)]  # m
Modulus = Annotated[float, Field(gt=0.0, le=1e13)]  # Pa
Density = Annotated[float, Field(gt=0.0, le=1e5)]  # kg/m³
Frequency = Annotated[float, Field(gt=0.0, le=1e5)]  # Hz
Scale = Annotated[float, Field(gt=0.0, le=1e3)]  # dimensionless factors
Count = Annotated[int, Field(ge=1, le=100_000)]
SectionDamping = Annotated[float, Field(gt=0.0, le=100.0)]  # ζ of a filter section


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True, allow_inf_nan=False)


class Layer(_Section):
    """One horizontal soil layer, listed from the top down (paper Table 2)."""

    thickness: Length
    youngs_modulus: Modulus
    density: Density
    poisson_ratio: Annotated[float, Field(gt=-1.0, lt=0.5)] = 0.3


class SoilDamping(_Section):
    """Rayleigh damping of the soil: ratio ``ratio`` at two frequencies (Hz).

    ``frequencies = []`` (default) takes the first and the highest retained soil mode.
    """

    ratio: Ratio = 0.05
    frequencies: list[Frequency] = Field(default_factory=list, max_length=2)


class NodeSet(_Section):
    """Nodes of an imported soil (design §2.1.1): by their numbers, or by a box around them.

    ``box`` is ``[x_min, x_max, z_min, z_max]`` in 2-D, ``[x_min, x_max, y_min, y_max, z_min,
    z_max]`` in 3-D (m); ``group`` a physical group of a mesh (its elements' nodes); a node is
    in the set if it is listed, inside the box (edges included) or in the group.
    """

    nodes: list[Annotated[int, Field(ge=0)]] = Field(default_factory=list)
    box: list[Coordinate] | None = None
    group: str | None = None

    @field_validator("box")
    @classmethod
    def _box_bounds(cls, value: list[float] | None) -> list[float] | None:
        if value is None:
            return value
        if len(value) not in (4, 6):
            raise ValueError("a box is [x_min, x_max, z_min, z_max] (2-D) or [x_min, x_max, "
                             "y_min, y_max, z_min, z_max] (3-D)")
        if any(lo > hi for lo, hi in zip(value[0::2], value[1::2], strict=True)):
            raise ValueError("a box gives each axis as min, max (min <= max)")
        return value


class SoilMatrices(_Section):
    """Soil D as matrices from another program (``soil.kind = "matrices"``, design §2.1.1).

    ``stiffness``, ``mass`` and optional ``damping`` (added to the Rayleigh damping: boundary
    dashpots; ``soil.damping.ratio = 0`` if it is the whole damping) are Matrix Market
    (``.mtx``) or Harwell–Boeing (``.hb``, ``.rb``, ``.rsa``) files in SI units (N/m, kg,
    N s/m). ``nodes`` is a CSV table ``node, x, [y,] z`` (z up, m); ``dofs`` a CSV table
    ``node, direction`` whose row i is the matrices' row i (an optional first column
    ``equation``, 1-based, lets several nodes share one equation: tied sides). ``fixed``
    names nodes whose DOFs are still in the matrices and are to be removed (a fixed base).
    """

    stiffness: str
    mass: str
    damping: str | None = None
    nodes: str
    dofs: str
    fixed: NodeSet | None = None


Boundary = Literal["free", "fixed", "tied", "viscous", "viscoelastic"]


class MeshMaterial(_Section):
    """An isotropic material of a physical group of the soil mesh."""

    youngs_modulus: Modulus
    density: Density
    poisson_ratio: Annotated[float, Field(gt=-1.0, lt=0.5)] = 0.3


class SoilMesh(_Section):
    """Soil D as a mesh (``soil.kind = "mesh"``, design §2.1.1): a gmsh ``.msh`` (or any
    file meshio reads) whose physical groups name the materials of its elements
    (``materials``: every element in exactly one) and the boundaries (``boundaries``: lines
    in 2-D, faces in 3-D, each one of the block's five kinds; unnamed faces are free).
    2-D meshes lie in the x–y plane with y up (read as x, z)."""

    file: str
    materials: dict[str, MeshMaterial] = Field(min_length=1)
    boundaries: dict[str, Boundary] = Field(default_factory=dict)


class SoilModesFile(_Section):
    """Soil D as modes alone (``soil.kind = "modes"``, design §2.1.1): ``file`` (NetCDF
    ``.nc`` or ``.npz``, as ``rtdst modes --export modes.nc`` writes it)."""

    file: str


class Soil(_Section):
    """Foundation soil substructure D (design §2.1).

    ``kind = "rigid"`` is a fixed base: no layers and no platforms are needed (design §13.3).
    ``"matrices"``, ``"mesh"`` and ``"modes"`` bring the soil from another program (design
    §2.1.1): ``[soil.matrices]``, ``[soil.mesh]`` or ``[soil.modes]`` say where; the block's
    geometry, layers and boundary are then not used (``width`` is still the thickness of a
    2-D model, ``mass`` the mass of a mesh).
    """

    kind: Literal["fe", "rigid", "matrices", "mesh", "modes"] = "fe"
    dimension: Literal[2, 3] = 3
    length: Length = 30.0
    width: Length = 15.0
    depth: Length = 15.0
    element_size: Length = 1.0
    lateral_boundary: Boundary = "viscoelastic"
    mass: Literal["lumped", "consistent"] = "lumped"
    layers: list[Layer] = Field(default_factory=list)
    damping: SoilDamping = Field(default_factory=SoilDamping)
    matrices: SoilMatrices | None = None
    mesh: SoilMesh | None = None
    modes: SoilModesFile | None = None

    @property
    def imported(self) -> bool:
        """Whether the soil comes from files (matrices, mesh, modes), not the built-in block."""
        return self.kind in ("matrices", "mesh", "modes")

    def files(self) -> dict[str, str]:
        """The files an imported soil reads, by field name (``soil.matrices.mass``, …)."""
        section = getattr(self, self.kind) if self.imported else None
        if section is None:
            return {}
        names = ("stiffness", "mass", "damping", "nodes", "dofs", "file")
        return {f"soil.{self.kind}.{n}": getattr(section, n) for n in names
                if getattr(section, n, None) is not None}


class Reduction(_Section):
    """Modal reduction of D (design §2.1, §13, paper Eq. 1–3).

    ``criterion = "platform"`` (default) keeps the paper's modes of largest x-participation up
    to ``target_participation`` (or ``modes``) and the modes that bound the platforms' dynamic
    flexibility error up to ``band_hz`` within ``flexibility_tolerance`` of their static
    flexibility, and adds the static correction (exact static flexibility ``T K⁻¹ Tᵀ``);
    ``static_correction`` then cannot be false. ``"participation"`` is the paper's choice,
    those modes alone (design §13.1, §13.5.5).
    ``static_correction = None`` follows the criterion (on for "platform", off otherwise).
    ``solver``: block Krylov from the loads (default) or shift-invert Lanczos on the lowest
    modes (design §13.2); a fixed ``modes`` count always uses Lanczos.
    """

    criterion: Literal["platform", "participation"] = "platform"
    target_participation: Annotated[float, Field(gt=0.0, le=1.0)] = 0.95
    modes: Count | None = None
    max_candidates: Count = 400
    static_correction: bool | None = None
    band_hz: Frequency = 10.0
    flexibility_tolerance: Annotated[float, Field(gt=0.0, lt=1.0)] = 0.05
    solver: Literal["krylov", "lanczos"] = "krylov"

    @model_validator(mode="after")
    def _platform_has_static_correction(self) -> Reduction:
        if self.criterion == "platform" and self.static_correction is False:
            raise ValueError("criterion 'platform' includes the static correction; set "
                             "static_correction = true (or omit it), or criterion = "
                             "'participation'")
        return self

    @property
    def corrected(self) -> bool:
        """Whether the static correction is applied."""
        return self.criterion == "platform" or bool(self.static_correction)


class Platform(_Section):
    """Rigid bearing platform embedded in the top of the soil (paper §3.3.2).

    On an imported soil (``soil.kind = "matrices"``) ``nodes`` gives the platform's nodes
    (its top surface is read, design §2.1.1) and ``x`` is its centre for the travelling wave;
    the size and material then are the imported model's.
    """

    name: str
    x: Coordinate
    y: Coordinate | None = None
    length: Length = 2.2
    width: Length = 2.2
    thickness: Length = 0.4
    youngs_modulus: Modulus = 3.5e10
    density: Density = 2650.0
    poisson_ratio: Annotated[float, Field(gt=-1.0, lt=0.5)] = 0.2
    nodes: NodeSet | None = None


class Building(_Section):
    """Shear building on a platform (paper §3.2–3.3.1, design §2.3). Lists run bottom-up.

    ``platform = None`` only on a rigid base: the building stands on the fixed base itself.
    """

    name: str
    platform: str | None = None
    role: Literal["numerical", "physical"] = "numerical"
    floor_masses: list[Annotated[float, Field(le=1e10)]] = Field(min_length=1)  # kg
    storey_heights: list[Annotated[float, Field(le=1e3)]]  # m
    storey_stiffness: list[Annotated[float, Field(le=1e16)]]  # N/m (1e16: rigid)
    fixed_base_period: Annotated[float, Field(gt=0.0, le=100.0)] | None = None  # s
    yield_force: list[Annotated[float, Field(le=1e16)]] | None = None  # N
    hardening_ratio: Annotated[float, Field(ge=0.0, le=1.0)] = 0.01
    damping_ratio: Ratio = 0.02


class TravellingWave(_Section):
    """Travelling-wave input (paper Eq. 14, design §2.6).

    ``distance = None`` takes the distance between the first two platforms;
    ``velocity = inf`` means no delay (the attenuation still applies). It is used only with
    ``ground_motion.excitation = "travelling"`` (design §13.3).
    """

    velocity: Annotated[float, Field(gt=0.0, allow_inf_nan=True)] = 250.0  # m/s; inf: no delay
    attenuation: Annotated[float, Field(gt=0.0, le=1.0)] = 0.95
    distance: Length | None = None
    soil_load: Literal["zones", "uniform", "continuous"] = "zones"

    @field_validator("velocity")
    @classmethod
    def _finite_or_infinite(cls, value: float) -> float:
        if math.isfinite(value) and value > 1e12:
            raise ValueError("must be at most 1e12 m/s, or inf for no delay")
        return value


class GroundMotion(_Section):
    """The earthquake record and how it is processed (design §2.6).

    ``record`` is a built-in name or a file; ``units`` and ``record_dt`` apply to text files
    (``record_dt`` to one-column files without a ``dt =`` header). ``pga_g = "record"`` (or
    ``None`` from Python) uses the record as recorded, unscaled. ``excitation`` is
    ``"travelling"`` (paper Eq. 14: each platform's input delayed and attenuated) or
    ``"uniform"`` (the same input everywhere); see design §13.3.
    """

    record: str = "elcentro"
    units: Literal["g", "m/s2", "cm/s2", "gal"] = "g"
    record_dt: Annotated[float, Field(gt=0.0, le=10.0)] | None = None  # s
    pga_g: Annotated[float, Field(gt=0.0, le=10.0)] | Literal["record"] | None = 0.07
    excitation: Literal["travelling", "uniform"] = "travelling"
    time_scale: Annotated[float, Field(ge=1e-3, le=1e3)] = 1.0
    duration: Annotated[float, Field(gt=0.0, le=1e5)] | None = None  # s
    travelling_wave: TravellingWave = Field(default_factory=TravellingWave)

    @property
    def scale_to_pga_g(self) -> float | None:
        """The PGA (g) the record is scaled to, or ``None``: the record as recorded."""
        return None if self.pga_g == "record" else self.pga_g


class Analysis(_Section):
    """Time stepping of the numerical simulation (and the loop rate of a test).

    ``integrator`` of the monolithic simulation (design §10.2): Newmark's average acceleration
    or the generalised-α method with spectral radius ``rho_inf`` at ``ω dt → ∞``.
    """

    rate_hz: Annotated[float, Field(ge=1.0, le=1e5)] = 1024.0
    integrator: Literal["newmark", "generalized-alpha"] = "newmark"
    rho_inf: Annotated[float, Field(ge=0.0, le=1.0)] = 0.8
    newton_tolerance: Annotated[float, Field(gt=0.0, le=1.0)] = 1e-9
    max_newton_iterations: Annotated[int, Field(ge=1, le=1000)] = 25


class TableLimitsConfig(_Section):
    """Safety limits of the shaking table, checked on every command (design §2.7) against
    the motion the table makes: the command through its high-pass ``high_pass`` (Hz, the
    table's band; ``None``: the virtual lab's ``band[0]`` when ``lab = "virtual"``, else 0 =
    the command's plain double integral), integrated twice (design §12.3)."""

    acceleration: Annotated[float, Field(gt=0.0, le=1e4)] = 2.0 * G  # m/s²
    velocity: Annotated[float, Field(gt=0.0, le=1e3)] = 1.0  # m/s
    displacement: Length = 1.0
    high_pass: Annotated[float, Field(ge=0.0, le=1e3)] | None = None  # Hz


class VirtualLabConfig(_Section):
    """The emulated laboratory (design §2.7): table dynamics, delay, CSI, sensors, specimen.

    The specimen is the physical building of the configuration; its ``specimen_*`` factors
    (initial storey stiffness, yield force, mass, post-yield ratio ``α``; every storey) let
    the emulated building differ from the numerical model of it: a known truth.
    """

    delay: Annotated[float, Field(ge=0.0, le=0.2)] = 0.010
    servo: bool = True
    servo_frequency: Frequency = 20.0
    servo_damping: Annotated[float, Field(gt=0.0, le=100.0)] = 0.7
    band: list[Annotated[float, Field(ge=0.0, le=1e5)]] = Field(
        default_factory=lambda: [0.1, 50.0], max_length=2)
    csi: bool = True
    table_weight: Annotated[float, Field(gt=0.0, le=1e10)] = 60e3  # N
    csi_loop_frequency: Annotated[float, Field(ge=0.0, le=1e5)] = 20.0
    csi_loop_damping: Annotated[float, Field(ge=0.0, le=100.0)] = 0.7
    noise_rms: Annotated[float, Field(ge=0.0, le=1e3)] = 0.01
    lsb: Annotated[float, Field(ge=0.0, le=1e3)] = 4.0 * G / 2**16
    seed: Annotated[int, Field(ge=0, lt=2**63)] = 0
    exact_rocking: bool = False
    specimen_stiffness_scale: Scale = 1.0
    specimen_yield_scale: Scale = 1.0
    specimen_mass_scale: Scale = 1.0
    specimen_hardening_scale: Scale = 1.0
    specimen_damping_ratio: Ratio | None = None


_CTRL_DEFAULT = {"disp": ["table_displacement"], "vel": ["table_velocity"],
                 "accel": ["table_acceleration"], "force": [], "time": ["time"]}
_DAQ_DEFAULT = {"disp": ["floor_displacement", "table_displacement"],
                "vel": ["table_velocity"], "accel": ["floor_acceleration", "table_acceleration"],
                "force": ["storey_shear"], "time": []}
#: channel names a SimApp vector may carry, with the vector kind each belongs in (design §11.2);
#: ``floor_*`` and ``storey_shear`` stand for one entry per floor, bottom-up
CTRL_CHANNELS = {"table_displacement": "disp", "table_velocity": "vel",
                 "table_acceleration": "accel", "rocking_acceleration": "accel",
                 "platform_rotation": "disp", "rocking_velocity": "vel",
                 "time": "time", "zero": None}
DAQ_CHANNELS = {"floor_displacement": "disp", "table_displacement": "disp",
                "table_velocity": "vel", "floor_acceleration": "accel",
                "table_acceleration": "accel", "storey_shear": "force", "base_shear": "force",
                "base_moment": "force", "time": "time", "ignore": None}
#: named layouts of ``[test.network]`` (``channels = "…"``, design §11.2): ctrl, daq. OpenSees'
#: ``genericClient`` element on the platform node announces ctrl disp/vel/accel of its basic
#: DOFs and one time, daq force of its basic DOFs: the platform's translation (``opensees``),
#: and its rotation too (``opensees-rocking``)
CHANNEL_PRESETS = {
    "opensees": (
        {"disp": ["table_displacement"], "vel": ["table_velocity"],
         "accel": ["table_acceleration"], "force": [], "time": ["time"]},
        {"disp": [], "vel": [], "accel": [], "force": ["base_shear"], "time": []}),
    "opensees-rocking": (
        {"disp": ["table_displacement", "platform_rotation"],
         "vel": ["table_velocity", "rocking_velocity"],
         "accel": ["table_acceleration", "rocking_acceleration"], "force": [], "time": ["time"]},
        {"disp": [], "vel": [], "accel": [], "force": ["base_shear", "base_moment"],
         "time": []}),
}


class SimAppVectors(_Section):
    """What each SimApp vector (disp, vel, accel, force, time) carries, entry by entry."""

    disp: list[str] = Field(default_factory=list)
    vel: list[str] = Field(default_factory=list)
    accel: list[str] = Field(default_factory=list)
    force: list[str] = Field(default_factory=list)
    time: list[str] = Field(default_factory=list)


class WireUnits(_Section):
    """Units of the numbers on the wire, per vector kind (SI inside rtdst)."""

    disp: Literal["m", "mm", "cm", "in"] = "m"
    vel: Literal["m/s", "mm/s", "cm/s", "in/s"] = "m/s"
    accel: Literal["m/s2", "g", "cm/s2", "gal", "mm/s2", "in/s2"] = "m/s2"
    force: Literal["N", "kN", "kip", "lbf"] = "N"
    time: Literal["s", "ms"] = "s"


class NetworkLabConfig(_Section):
    """A lab at the other end of a socket: OpenFresco's SimApp protocol (design §11).

    ``url`` ``tcp://host:port`` or ``udp://host:port``; ``timeout_ms`` for each reply;
    ``data_size`` the minimum ``dataSize`` announced (OpenFresco's 256); ``ctrl`` what the
    trial response carries, ``daq`` what the DAQ reply carries; ``units`` on the wire;
    ``channels`` a named layout (:data:`CHANNEL_PRESETS`) in the place of ``ctrl`` and ``daq``.
    UDP: ``udp_hello`` the 1-byte hello before the ID message (OpenFresco's and OpenSees'
    clients send it), ``udp_datagram`` the largest datagram a message is split into
    (OpenSees' 9126); replies of any datagram size are gathered (design §11.1).
    """

    url: Annotated[str, Field(pattern=r"^(tcp|udp)://[^:/\s]+:[0-9]{1,5}$")] = (
        "tcp://127.0.0.1:8090")
    timeout_ms: Annotated[float, Field(gt=0.0, le=600e3)] = 1000.0
    data_size: Annotated[int, Field(ge=1, le=1 << 20)] = 256
    ctrl: SimAppVectors = Field(default_factory=lambda: SimAppVectors(**_CTRL_DEFAULT))
    daq: SimAppVectors = Field(default_factory=lambda: SimAppVectors(**_DAQ_DEFAULT))
    units: WireUnits = Field(default_factory=WireUnits)
    channels: str | None = None
    udp_hello: bool = True
    udp_datagram: Annotated[int, Field(ge=64, le=65507)] = 9126  # the ID (44 B) goes whole

    def vectors(self) -> tuple[SimAppVectors, SimAppVectors]:
        """``(ctrl, daq)``: the preset's when ``channels`` names one, else ``ctrl`` and
        ``daq``."""
        if self.channels is None:
            return self.ctrl, self.daq
        ctrl, daq = CHANNEL_PRESETS[self.channels]
        return SimAppVectors(**ctrl), SimAppVectors(**daq)

    @model_validator(mode="after")
    def _channels_fit_their_vectors(self) -> NetworkLabConfig:
        if self.channels is not None:
            if self.channels not in CHANNEL_PRESETS:
                raise ValueError(f"test.network.channels: unknown preset {self.channels!r} "
                                 f"(known: {', '.join(CHANNEL_PRESETS)})")
            given = [side for side, default in (("ctrl", _CTRL_DEFAULT), ("daq", _DAQ_DEFAULT))
                     if getattr(self, side) != SimAppVectors(**default)]
            if given:
                raise ValueError(f"test.network.channels = {self.channels!r} gives ctrl and "
                                 f"daq: leave test.network.{' and '.join(given)} out")
        problems = []
        effective = dict(zip(("ctrl", "daq"), self.vectors(), strict=True))
        for side, table in (("ctrl", CTRL_CHANNELS), ("daq", DAQ_CHANNELS)):
            vectors = effective[side]
            for kind in ("disp", "vel", "accel", "force", "time"):
                for i, name in enumerate(getattr(vectors, kind)):
                    if name not in table:
                        problems.append(f"test.network.{side}.{kind}[{i}]: unknown channel "
                                        f"{name!r} (known: {', '.join(table)})")
                    elif table[name] not in (None, kind):
                        problems.append(f"test.network.{side}.{kind}[{i}]: {name!r} belongs "
                                        f"in the {table[name]} vector, not {kind}")
        if "table_acceleration" not in effective["ctrl"].accel:
            problems.append("test.network.ctrl.accel must carry 'table_acceleration' (the "
                            "table command)")
        if problems:
            raise ValueError("; ".join(problems))
        return self


class ModelCompensation(_Section):
    """Settings of the model-based feed-forward (``method = "model"``, design §12.2).

    ``lowpass`` corner (Hz) of the low-pass that makes the model's inverse proper and
    ``lowpass_shape`` its shape (``"real_pole"``, or ``"butterworth"``: flat in band, tracks
    the platform criterion's 20–40 Hz better, design §13.5);
    ``highpass_floor`` the ratio down to which the table's high-pass is inverted and
    ``floor_damping`` its damping (``highpass_floor = None``: the pair, of a few, that undoes
    the high-pass best in 1–10 Hz while the table's displacement reference (the command
    through the table's high-pass, integrated twice) for the record ahead stays within
    ``stroke`` m — keep it below ``[test.limits] displacement``, which is checked on that
    reference); the buildings' part of the soil input is extrapolated over
    the horizon by a polynomial of ``order`` fitted to ``history`` s of it; ``gain_limits``
    bound the outer loop's gain correction, smoothed over ``gain_time`` s. The disturbance
    observer (design §12.6) of what the model does not predict — a yielding specimen — has
    its resonators' noise ``disturbance_ratio`` times the sensors' (0 = no observer) and
    observes through a low-pass at ``disturbance_lowpass`` Hz (higher follows faster and is
    less robust to a table that is not the identified one). ``interaction`` feeds forward a
    yielding specimen's pull on the table (design §12.6; needs
    ``[test.table_model.force_path]``). ``servo_adaptation`` re-tunes the model's servo pair
    on line (design §12.9; with ``adaptive_delay``, and a model with a pole pair, the first
    taken as the servo): a second-order correction of the inverse fitted to the achieved
    acceleration above ``servo_band`` Hz with forgetting time ``servo_window`` s,
    integrated over ``servo_time`` s, its coefficients within ``±servo_limit`` and leaking
    toward the identified model at ``servo_leak`` per s. ``drift_gain`` (0 = off) feeds the
    table's error against the target back through ``drift_band`` Hz (first order; a second
    pole at ``drift_rolloff`` Hz, 0 = none), the correction within ``drift_limit`` times the
    record's peak (design §12.10).
    """

    lowpass: Annotated[float, Field(gt=0.0, le=1000.0)] = 100.0
    lowpass_shape: Literal["real_pole", "butterworth"] = "real_pole"
    highpass_floor: Annotated[float, Field(gt=0.0, le=1.0)] | None = None
    floor_damping: Annotated[float, Field(gt=0.0, le=1.0)] = 0.15
    stroke: Length = 0.8
    order: Annotated[int, Field(ge=0, le=3)] = 2
    history: Annotated[float, Field(gt=0.0, le=0.5)] = 0.024
    gain_limits: tuple[Scale, Scale] = (0.8, 1.25)
    gain_time: Annotated[float, Field(gt=0.0, le=1e3)] = 2.0
    disturbance_ratio: Annotated[float, Field(ge=0.0, le=1e6)] = 0.03
    disturbance_lowpass: Frequency = 10.0
    interaction: bool = True
    servo_adaptation: bool = True
    servo_window: Annotated[float, Field(gt=0.0, le=100.0)] = 0.5
    servo_time: Annotated[float, Field(gt=0.0, le=1e3)] = 0.5
    servo_limit: Annotated[float, Field(gt=0.0, le=10.0)] = 2.0
    servo_leak: Annotated[float, Field(ge=0.0, le=10.0)] = 0.02
    servo_band: Frequency = 3.0
    drift_gain: Annotated[float, Field(ge=0.0, le=10.0)] = 0.0
    drift_band: Frequency = 1.0
    drift_limit: Annotated[float, Field(gt=0.0, le=1.0)] = 0.05
    drift_rolloff: Annotated[float, Field(ge=0.0, le=1e5)] = 10.0


class TableForcePath(_Section):
    """How the table answers a force on it (design §12.6): its platen's ``mass`` (kg) under a
    tracking loop of ``loop_frequency`` (Hz, 0 = a pure force drive) and ``loop_damping``,
    ``a_t = −s²/(s² + 2ζωs + ω²) F/m`` with the actuator held to its reference. From the
    table's controller: the identification (driven with the specimen on) does not separate
    it."""

    mass: Annotated[float, Field(gt=0.0, le=1e9)]
    loop_frequency: Annotated[float, Field(ge=0.0, le=1e5)]
    loop_damping: Annotated[float, Field(ge=0.0, le=100.0)]


class TableModelConfig(_Section):
    """The identified shaking table (``rtdst identify``, design §12.1): pure ``delay`` (s),
    ``gain`` and second-order sections ``[f (Hz), ζ]`` — ``poles`` ``ω²/(s²+2ζωs+ω²)``,
    ``zeros`` their inverse, ``highpass`` ``s²/(s²+2ζωs+ω²)``; the fit's ``band`` (Hz) and its
    largest magnitude (dB) and phase (°) errors there; ``source`` of the numbers;
    ``force_path`` how the table answers a force on it (not identified: from its controller),
    for the feed-forward of a yielding specimen's pull (design §12.6)."""

    delay: Annotated[float, Field(ge=0.0, le=0.2)]
    gain: Scale = 1.0
    poles: list[tuple[Frequency, SectionDamping]] = Field(default_factory=list)
    zeros: list[tuple[Frequency, SectionDamping]] = Field(default_factory=list)
    highpass: list[tuple[Frequency, SectionDamping]] = Field(default_factory=list)
    band: tuple[Annotated[float, Field(ge=0.0, le=1e5)], Frequency] = (0.0, 1.0)
    max_magnitude_error_db: Annotated[float, Field(ge=0.0, le=1e3)] | None = None
    max_phase_error_deg: Annotated[float, Field(ge=0.0, le=1e4)] | None = None
    source: str = ""
    force_path: TableForcePath | None = None


class Compensation(_Section):
    """Delay compensation of the table command (design §2.7, §10.3).

    ``method`` one of the registered compensators (``rtdst.realtime.compensation``). The
    polynomial's settings: extrapolation ``order``, the ``window`` (s) of past commands it is
    fitted to, the initial ``delay_estimate`` (s) and whether the delay is adapted on line
    (``adaptive_delay``). A new method adds its own fields here.
    """

    method: str = "polynomial"
    order: Annotated[int, Field(ge=1, le=3)] = 2
    window: Annotated[float, Field(gt=0.0, le=0.5)] = 0.02
    delay_estimate: Annotated[float, Field(ge=0.0, le=0.1)] = 0.020
    adaptive_delay: bool = True
    model: ModelCompensation = Field(default_factory=ModelCompensation)

    @field_validator("method")
    @classmethod
    def _registered(cls, value: str) -> str:
        names = compensation_methods()
        if value not in names:
            raise ValueError(f"unknown compensation method {value!r}; choose one of "
                             f"{', '.join(names)}")
        return value


class RealTimeTest(_Section):
    """The real-time test (paper §3.4, design §2.5, §2.7).

    ``rocking_equivalence`` how the horizontal table stands in for the platform's rocking
    (design §2.7, ``rtdst.realtime.rocking``): ``first_storey`` (default) a filter on φ̈ exact
    for storey 1's drift of a linear specimen (high-frequency gain ``h_1``, static gain κ),
    with the readings corrected by the linear model's difference between the rocking base and
    the table (design §13.5.5); ``modal`` a filter on φ̈ exact for the top floor, ``κ_n`` at
    each mode, readings corrected by ``h φ̈ − r`` (design §12.8); both filters' poles damped to
    at least ``rocking_damping_floor`` (0 = exact); ``base_shear`` the paper's
    ``κ = Σ m h / Σ m``; ``first_mode`` ``κ_1``. Ignored by a lab that applies the rocking.
    ``residual_lowpass`` corner (Hz) of a 2nd-order Butterworth low-pass on the ``stabilised``
    coupling's residual, the measured floor accelerations less the model's, which enters the
    soil one step late (design §13.5.3); 0 = off (default).
    """

    coupling: Literal["paper", "stabilised"] = "stabilised"
    residual_lowpass: Annotated[float, Field(ge=0.0)] = 0.0
    rocking_equivalence: Literal["first_storey", "modal", "base_shear", "first_mode"] = (
        "first_storey")
    rocking_damping_floor: Annotated[float, Field(ge=0.0, lt=1.0)] = 0.05
    lab: Literal["virtual", "ideal", "replay", "network"] = "virtual"
    replay_file: str | None = None
    overrun_periods: Annotated[float, Field(gt=0.0, le=1e6)] = 1.0
    max_overruns: Annotated[int, Field(ge=0, le=10**12)] = 0
    ramp_down: Annotated[float, Field(gt=0.0, le=60.0)] = 0.5
    watchdog: Annotated[float, Field(gt=0.0, le=600.0)] = 1.0
    force: bool = False
    limits: TableLimitsConfig = Field(default_factory=TableLimitsConfig)
    compensation: Compensation = Field(default_factory=Compensation)
    table_model: TableModelConfig | None = None
    virtual_lab: VirtualLabConfig = Field(default_factory=VirtualLabConfig)
    network: NetworkLabConfig = Field(default_factory=NetworkLabConfig)


UpdatedParameter = Literal["stiffness", "yield_force", "hardening_ratio"]


class ModelUpdating(_Section):
    """On-line model updating (design §14): a constrained unscented Kalman filter on the
    physical building's measured floor accelerations (the table's as input) estimates its
    ``parameters`` — initial storey stiffness and yield force per storey, the post-yield
    ratio ``α`` of the building — and every ``interval`` s each numerical building follows:
    per storey, its parameter = its nominal × (the estimate / the physical nominal), the
    factor within ``bounds``, once the estimate is known to ``confidence`` (the standard
    deviation of its logarithm; a yield force, and α, once the storey, any storey, has
    yielded). ``twin`` maps a numerical building to the physical storey
    (1-based) each of its storeys follows (default: storey i ↔ i). Noises: the sensors'
    ``measurement_noise`` (m/s² RMS; default the virtual lab's ``noise_rms`` and ``lsb``),
    the model's ``state_noise`` (m/s² RMS on the floors), the parameters' random walk
    ``parameter_noise`` (log-parameter per √s) from the prior ``initial_std`` (log);
    ``spread`` the sigma points' α (Merwe, β = 2, κ = 0).
    """

    enabled: bool = False
    estimator: Literal["ukf"] = "ukf"
    parameters: list[UpdatedParameter] = Field(
        default_factory=lambda: ["stiffness", "yield_force", "hardening_ratio"], min_length=1)
    interval: Annotated[float, Field(gt=0.0, le=1e4)] = 0.01  # s
    start: Annotated[float, Field(ge=0.0, le=1e5)] = 1.0  # s before S2 first follows
    bounds: tuple[Scale, Scale] = (0.5, 2.0)
    confidence: Annotated[float, Field(gt=0.0, le=1.0)] = 0.02
    twin: dict[str, list[Annotated[int, Field(ge=1)]]] = Field(default_factory=dict)
    measurement_noise: Annotated[float, Field(gt=0.0, le=1e3)] | None = None  # m/s²
    state_noise: Annotated[float, Field(ge=0.0, le=1e3)] = 0.05  # m/s²
    parameter_noise: Annotated[float, Field(ge=0.0, le=10.0)] = 1e-3  # 1/√s
    initial_std: Annotated[float, Field(gt=0.0, le=2.0)] = 0.2
    spread: Annotated[float, Field(gt=0.0, le=1.0)] = 1.0

    @field_validator("parameters")
    @classmethod
    def _once_each(cls, value: list[str]) -> list[str]:
        if len(set(value)) != len(value):
            raise ValueError(f"name each parameter once, got {value}")
        return value

    @model_validator(mode="after")
    def _bounds_ordered(self) -> ModelUpdating:
        if not self.bounds[0] <= 1.0 <= self.bounds[1]:
            raise ValueError(f"bounds {list(self.bounds)} must hold 1 (low <= 1 <= high)")
        return self


class SystemConfig(_Section):
    """The whole system: one TOML file.

    No buildings is a soil-only study (``rtdst modes``); a simulation or test needs one.
    """

    title: str = "rtdst system"
    soil: Soil
    reduction: Reduction = Field(default_factory=Reduction)
    platforms: list[Platform] = Field(default_factory=list)
    buildings: list[Building] = Field(default_factory=list)
    ground_motion: GroundMotion = Field(default_factory=GroundMotion)
    analysis: Analysis = Field(default_factory=Analysis)
    test: RealTimeTest = Field(default_factory=RealTimeTest)
    model_updating: ModelUpdating = Field(default_factory=ModelUpdating)
