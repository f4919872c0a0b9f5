"""A campaign: load cases (record × PGA × configuration overrides) on one base system.

A campaign file (TOML) names a base system, shared overrides and the cases::

    title = "travelling-wave study"
    system = "paper"                  # the built-in system, or a system TOML (relative path)

    [defaults]                        # dotted keys → values, applied to every case
    "soil.dimension" = 2

    [[cases]]
    id = "ec-fast"                    # optional; derived from record, PGA and overrides
    record = "elcentro"               # built-in name or a record file (relative path)
    pga_g = 0.2
    test = true                       # run the real-time test too (default true)
    rigid = true                      # also simulate on a rigid base (default false)
    overrides = { "ground_motion.travelling_wave.velocity" = 500 }

    [[sweeps]]                        # the cartesian product records × pga_g
    records = ["elcentro", "tianjin"]
    pga_g = [0.07, 0.2]

Every case is resolved to a validated :class:`~rtdst.config.SystemConfig` before anything
runs; every problem of every case is reported at once as a :class:`~rtdst.config.ConfigError`
(one ``field: reason`` line each, the field prefixed by the case, e.g.
``cases[1] (elcentro-0.2g): soil.layers[0].youngs_modulus``).
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    PositiveFloat,
    ValidationError,
    field_validator,
)

from rtdst.config import ConfigError, SystemConfig, dumps_config, load_config, paper_config
from rtdst.config.loader import parse_toml, pydantic_problems, read_text, with_overrides
from rtdst.motion.records import known_records

PAPER_SYSTEM = "paper"
"""``system`` value that selects the built-in paper system (:func:`rtdst.config.paper_config`)."""

_ID_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._=-]*")
_ID_MAX = 120
_RESERVED_KEYS = {"ground_motion.record": "record", "ground_motion.pga_g": "pga_g"}


def _flatten(value: Any, prefix: str = "") -> Any:
    """``{"a": {"b": 1}}`` → ``{"a.b": 1}``: TOML sub-tables and quoted dotted keys alike."""
    if not isinstance(value, dict):
        return value
    flat: dict[str, Any] = {}
    for key, item in value.items():
        name = f"{prefix}{key}"
        if isinstance(item, dict):
            flat.update(_flatten(item, name + "."))
        else:
            flat[name] = item
    return flat


Overrides = Annotated[dict[str, Any], BeforeValidator(_flatten)]
RecordName = Annotated[str, Field(min_length=1)]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid")


class CaseSpec(_Section):
    """One ``[[cases]]`` entry as written."""

    id: str | None = None
    record: RecordName
    pga_g: PositiveFloat
    overrides: Overrides = Field(default_factory=dict)
    test: bool = True
    rigid: bool = False

    @field_validator("id")
    @classmethod
    def _safe_id(cls, value: str | None) -> str | None:
        if value is not None and not (_ID_PATTERN.fullmatch(value) and len(value) <= _ID_MAX):
            raise ValueError(f"must be filesystem-safe: letters, digits, '.', '_', '-', '=', "
                             f"starting with a letter or digit, at most {_ID_MAX} characters")
        return value


class SweepSpec(_Section):
    """One ``[[sweeps]]`` entry: every record at every PGA, same overrides and flags."""

    records: list[RecordName] = Field(min_length=1)
    pga_g: list[PositiveFloat] = Field(min_length=1)
    overrides: Overrides = Field(default_factory=dict)
    test: bool = True
    rigid: bool = False


class CampaignSpec(_Section):
    """A campaign file as written."""

    title: str = "rtdst campaign"
    system: str = PAPER_SYSTEM
    defaults: Overrides = Field(default_factory=dict)
    cases: list[CaseSpec] = Field(default_factory=list)
    sweeps: list[SweepSpec] = Field(default_factory=list)


@dataclass(frozen=True)
class Case:
    """A resolved case: its validated configuration (and the rigid-base one when asked).

    ``overrides`` are the campaign defaults and the case's own overrides together, relative
    to the base system; ``record`` and ``pga_g`` are set in ``config.ground_motion``.
    """

    id: str
    record: str
    pga_g: float
    overrides: dict[str, Any]
    test: bool
    rigid: bool
    config: SystemConfig
    rigid_config: SystemConfig | None = None

    @property
    def fingerprint(self) -> str:
        """SHA-256 of what the case computes; a stored case with another one is rerun."""
        material = {"config": dumps_config(self.config), "test": self.test, "rigid": self.rigid}
        text = json.dumps(material, sort_keys=True)
        return hashlib.sha256(text.encode("utf-8")).hexdigest()


@dataclass
class Campaign:
    """Validated cases on one base system, in the order they were given."""

    title: str
    cases: list[Case]
    source: str = "campaign"
    system: str = PAPER_SYSTEM
    defaults: dict[str, Any] = field(default_factory=dict)

    def case(self, case_id: str) -> Case:
        """The case called ``case_id``."""
        for case in self.cases:
            if case.id == case_id:
                return case
        raise KeyError(f"no case {case_id!r} in campaign {self.title!r}")


def load_campaign(path: str | Path) -> Campaign:
    """Read and validate a campaign file; paths in it are relative to its folder."""
    path = Path(path)
    return loads_campaign(read_text(path), str(path), path.parent)


def loads_campaign(text: str, source: str = "campaign", base_dir: Path | None = None) -> Campaign:
    """Parse and validate campaign TOML text."""
    return validate_campaign(parse_toml(text, source), source, base_dir)


def validate_campaign(data: dict[str, Any], source: str = "campaign",
                      base_dir: Path | None = None) -> Campaign:
    """Validate a parsed campaign and resolve every case; :class:`ConfigError` lists all
    problems of all cases (nothing has run)."""
    try:
        spec = CampaignSpec.model_validate(data)
    except ValidationError as error:
        raise ConfigError(pydantic_problems(error), source) from None
    base_dir = Path.cwd() if base_dir is None else Path(base_dir)
    problems: list[tuple[str, str]] = []
    shared = _shared_config(spec, base_dir, problems)
    entries = [(f"cases[{i}]", c.id, c.record, c.pga_g, c.overrides, c.test, c.rigid)
               for i, c in enumerate(spec.cases)]
    entries += [(f"sweeps[{i}]", None, record, pga, s.overrides, s.test, s.rigid)
                for i, s in enumerate(spec.sweeps) for record in s.records for pga in s.pga_g]
    if not entries:
        problems.append(("cases", "the campaign has no cases: give [[cases]] or [[sweeps]]"))
    cases: list[Case] = []
    seen: dict[str, str] = {}
    read: dict[tuple[str, str, float | None], str] = {}
    for where, given_id, record, pga, overrides, test, rigid in entries:
        if record.lower() in known_records():
            record = record.lower()
        case_id = given_id or _derived_id(record, pga, overrides)
        label = f"{where} ({case_id})"
        if case_id in seen:
            hint = "" if given_id else "; give the cases explicit ids"
            problems.append((f"{where}.id" if given_id else where,
                             f"case id {case_id!r} is also that of {seen[case_id]}{hint}"))
        else:
            seen[case_id] = where
        case_problems = _reserved_problems(overrides, f"{where}.overrides")
        resolved = _record_path(record, base_dir)
        if resolved is None:
            case_problems.append((f"{where}.record", _unknown_record(record, base_dir)))
        problems += case_problems
        if shared is None or case_problems:
            continue
        updates = {"ground_motion.record": resolved, "ground_motion.pga_g": pga, **overrides}
        try:
            cfg = with_overrides(shared, updates)
            rigid_cfg = with_overrides(cfg, {"soil.kind": "rigid"}) if rigid else None
        except ConfigError as error:
            problems += [(f"{label}: {f}", reason) for f, reason in error.problems]
            continue
        problems += _readable_record(cfg, f"{where}.record", read)
        cases.append(Case(case_id, record, pga, {**spec.defaults, **overrides}, test, rigid,
                          cfg, rigid_cfg))
    if problems:
        raise ConfigError(problems, source)
    return Campaign(spec.title, cases, source, spec.system, dict(spec.defaults))


def _readable_record(cfg: SystemConfig, where: str,
                     read: dict[tuple[str, str, float | None], str]) -> list[tuple[str, str]]:
    """A record file that cannot be read, as a problem (each file read once, into ``read``:
    its error, or ``""``), so that no case fails on it after the campaign has started."""
    from rtdst.motion.records import RecordError, load_record

    gm = cfg.ground_motion
    if gm.record in known_records():
        return []
    key = (gm.record, gm.units, gm.record_dt)
    if key not in read:
        try:
            load_record(gm.record, units=gm.units, dt=gm.record_dt)
        except RecordError as error:
            read[key] = str(error)
        else:
            read[key] = ""
    return [(where, read[key])] if read[key] else []


def _shared_config(spec: CampaignSpec, base_dir: Path,
                   problems: list[tuple[str, str]]) -> SystemConfig | None:
    """The base system with the campaign defaults applied, or ``None`` (problems noted)."""
    if spec.system == PAPER_SYSTEM:
        base, system_dir = paper_config(), None
    else:
        path = base_dir / spec.system
        if not path.is_file():
            problems.append(("system", f"{spec.system!r} is neither {PAPER_SYSTEM!r} nor an "
                                       f"existing system file (looked for {path})"))
            return None
        try:
            base = load_config(path)
        except ConfigError as error:
            problems += [(f"system ({spec.system}): {f}", r) for f, r in error.problems]
            return None
        system_dir = path.parent
    reserved = _reserved_problems(spec.defaults, "defaults")
    if reserved:
        problems += reserved
        return None
    try:
        return with_overrides(base, spec.defaults, system_dir)
    except ConfigError as error:
        problems += [(f"defaults: {f}", r) for f, r in error.problems]
        return None


def _reserved_problems(overrides: dict[str, Any], where: str) -> list[tuple[str, str]]:
    return [(f"{where}.{key}", f"set it with the case's {name!r}, not as an override")
            for key, name in _RESERVED_KEYS.items() if key in overrides]


def _record_path(record: str, base_dir: Path) -> str | None:
    """A built-in name as it is, a record file as an absolute path; ``None`` if neither."""
    if record in known_records():
        return record
    path = (base_dir / record).resolve()
    return str(path) if path.is_file() else None


def _unknown_record(record: str, base_dir: Path) -> str:
    return (f"{record!r} is neither a built-in record ({', '.join(sorted(known_records()))}) "
            f"nor an existing file (looked for {(base_dir / record).resolve()})")


def _derived_id(record: str, pga_g: float, overrides: dict[str, Any]) -> str:
    """``<record>-<pga>g[-<key>=<value>…]``, filesystem-safe (``elcentro-0.07g``)."""
    name = record if record in known_records() else Path(record).stem.lower()
    parts = [_slug(name), f"{pga_g:g}g"]
    for key, value in overrides.items():
        parts.append(f"{_slug(key.replace('[', '').replace(']', ''))}={_value_label(value)}")
    return "-".join(parts)


def _value_label(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return f"{value:g}".replace("+", "")
    if isinstance(value, str):
        return _slug(value)
    digest = hashlib.sha256(json.dumps(value, sort_keys=True, default=str).encode()).hexdigest()
    return digest[:8]


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("_") or "x"
