"""Load and check a system configuration (TOML), one message per problem."""

from __future__ import annotations

import re
import tomllib
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from rtdst.config.registry import BUILTIN_RECORDS
from rtdst.config.schema import SystemConfig
from rtdst.textfile import NotText, decode

_TOLERANCE = 1e-6


class ConfigError(ValueError):
    """A configuration that does not make sense; ``problems`` lists ``(field, reason)``."""

    def __init__(self, problems: Iterable[tuple[str, str]], source: str = "configuration"):
        self.problems = list(problems)
        self.source = source
        lines = [f"{source}: {len(self.problems)} problem(s)"]
        lines += [f"  {field}: {reason}" for field, reason in self.problems]
        super().__init__("\n".join(lines))


def _field_name(loc: tuple[Any, ...]) -> str:
    name = ""
    for part in loc:
        if isinstance(part, int):
            name += f"[{part}]"
        elif str(part).isidentifier():      # not a union branch tag such as literal['record']
            name += f".{part}" if name else str(part)
    return name or "(top level)"


def _percent_for_ratio(item: Any) -> bool:
    """A ratio (below 1) given as a percentage (1–100)."""
    bound = (item.get("ctx") or {}).get("lt", (item.get("ctx") or {}).get("le"))
    value = item.get("input")
    return (item["type"] in ("less_than", "less_than_equal") and bound == 1.0
            and isinstance(value, int | float) and 1.0 <= value <= 100.0)


def pydantic_problems(error: ValidationError) -> list[tuple[str, str]]:
    """pydantic's errors as ``(field, reason)`` pairs in this project's wording; the branches
    of a union (``pga_g``: a number or "record") make one problem, their reasons joined."""
    problems: dict[str, list[str]] = {}
    for item in error.errors(include_url=False):
        reason = item["msg"]
        if item["type"] == "extra_forbidden":
            reason = "unknown field (check its spelling and section)"
        elif item["type"] == "string_pattern_mismatch" and item["loc"][-1] == "url":
            reason = f"expected tcp://host:port or udp://host:port, got {item['input']!r}"
        elif _percent_for_ratio(item):
            reason += f" — it is a ratio: {item['input'] / 100:g} for {item['input']:g} %"
        problems.setdefault(_field_name(item["loc"]), []).append(reason)
    return [(name, " or ".join(reasons)) for name, reasons in problems.items()]


Problems = list[tuple[str, str]]


def _layer_problems(cfg: SystemConfig) -> Problems:
    """The layers fill the soil's depth exactly."""
    soil = cfg.soil
    total = sum(layer.thickness for layer in soil.layers)
    if soil.kind != "fe":
        return []                                   # a rigid base or an imported soil
    if not soil.layers:
        return [("soil.layers", "an FE soil (soil.kind = 'fe') needs at least one "
                 "[[soil.layers]]; a fixed base is soil.kind = 'rigid'")]
    if abs(total - soil.depth) > _TOLERANCE * max(1.0, soil.depth):
        return [("soil.layers", f"layer thicknesses add up to {total:g} m but soil.depth is "
                 f"{soil.depth:g} m; the layers must fill the depth exactly")]
    return []


def _platform_problems(cfg: SystemConfig) -> Problems:
    """Platform names unique; on an FE soil, each inside the block, thinner than it, apart."""
    problems: Problems = []
    soil = cfg.soil
    names = [p.name for p in cfg.platforms]
    for i, p in enumerate(cfg.platforms):
        if names.count(p.name) > 1 and names.index(p.name) != i:
            problems.append((f"platforms[{i}].name", f"platform name {p.name!r} is used twice"))
    if soil.kind in ("matrices", "mesh"):
        for i, p in enumerate(cfg.platforms):
            if p.nodes is None or not (p.nodes.nodes or p.nodes.box or p.nodes.group):
                problems.append((f"platforms[{i}].nodes", f"platform {p.name!r} on an imported "
                                 f"{soil.kind} needs its node set: nodes = [...], box = [...]"
                                 " or group = \"name\""))
    if soil.kind != "fe":
        return problems
    for i, p in enumerate(cfg.platforms):
        y = soil.width / 2 if p.y is None else p.y
        if (p.x - p.length / 2 < -_TOLERANCE or p.x + p.length / 2 > soil.length + _TOLERANCE
                or y - p.width / 2 < -_TOLERANCE or y + p.width / 2 > soil.width + _TOLERANCE):
            problems.append(
                (f"platforms[{i}]", f"platform {p.name!r} ({p.length:g} x {p.width:g} m at "
                 f"x={p.x:g}, y={y:g}) reaches outside the soil block "
                 f"{soil.length:g} x {soil.width:g} m"))
        if p.thickness >= soil.depth:
            problems.append(
                (f"platforms[{i}].thickness", "platform is as thick as the soil block or more"))
    for i, a in enumerate(cfg.platforms):
        ya = soil.width / 2 if a.y is None else a.y
        for j in range(i + 1, len(cfg.platforms)):
            b = cfg.platforms[j]
            yb = soil.width / 2 if b.y is None else b.y
            if (abs(a.x - b.x) < (a.length + b.length) / 2 - _TOLERANCE
                    and abs(ya - yb) < (a.width + b.width) / 2 - _TOLERANCE):
                problems.append(
                    (f"platforms[{j}]", f"platform {b.name!r} overlaps platform {a.name!r}"))
    return problems


def _building_problems(cfg: SystemConfig) -> Problems:
    """Names unique, on existing platforms, one positive value per storey, one physical."""
    problems: Problems = []
    names = [p.name for p in cfg.platforms]
    bnames = [b.name for b in cfg.buildings]
    for i, b in enumerate(cfg.buildings):
        where = f"buildings[{i}]"
        if bnames.count(b.name) > 1 and bnames.index(b.name) != i:
            problems.append((f"{where}.name", f"building name {b.name!r} is used twice"))
        if b.platform is None and cfg.soil.kind != "rigid":
            problems.append(
                (f"{where}.platform", f"building {b.name!r} needs a platform on an FE soil "
                 "(only a rigid base, soil.kind = 'rigid', takes buildings without one)"))
        elif b.platform is not None and b.platform not in names:
            known = ", ".join(repr(n) for n in names) or "none defined"
            problems.append(
                (f"{where}.platform", f"building {b.name!r} stands on platform {b.platform!r}, "
                 f"which does not exist (platforms: {known})"))
        n = len(b.floor_masses)
        lists = {"storey_heights": b.storey_heights, "storey_stiffness": b.storey_stiffness}
        if b.yield_force is not None:
            lists["yield_force"] = b.yield_force
        for key, values in lists.items():
            if len(values) != n:
                problems.append(
                    (f"{where}.{key}", f"has {len(values)} entries but floor_masses has {n}; "
                     "give one value per storey, bottom-up"))
        for key, values in [("floor_masses", b.floor_masses), *lists.items()]:
            bad = [k for k, v in enumerate(values) if not v > 0]
            if bad:
                problems.append(
                    (f"{where}.{key}", f"must be positive; entries {bad} are not "
                     f"({[values[k] for k in bad]})"))
    physical = [b.name for b in cfg.buildings if b.role == "physical"]
    if len(physical) > 1:
        problems.append(
            ("buildings", f"only one building can be physical (on the shaking table); "
             f"found {physical}"))
    return problems


def _record_problems(cfg: SystemConfig, base_dir: Path | None) -> Problems:
    """The record is a built-in name or an existing file."""
    record = cfg.ground_motion.record
    if record.lower() in BUILTIN_RECORDS:
        return []
    path = Path(record)
    if base_dir is not None and not path.is_absolute():
        path = base_dir / path
    try:
        if path.is_file():
            return []
    except (OSError, ValueError):  # a name no file system accepts (NUL, too long)
        pass
    return [("ground_motion.record", f"{record!r} is neither a built-in record "
             f"({', '.join(BUILTIN_RECORDS)}) nor an existing file")]


def _soil_file_problems(cfg: SystemConfig) -> Problems:
    """An imported soil names its section and files that exist (design §2.1.1)."""
    soil = cfg.soil
    if not soil.imported:
        return []
    if getattr(soil, soil.kind) is None:
        return [(f"soil.{soil.kind}", f"soil.kind = {soil.kind!r} needs a [soil.{soil.kind}] "
                 "section naming its files")]
    problems: Problems = []
    for name, value in soil.files().items():
        try:
            exists = Path(value).is_file()
        except (OSError, ValueError):
            exists = False
        if not exists:
            problems.append((name, f"{value!r} is not an existing file"))
    return problems


def resolve_soil_files(cfg: SystemConfig, base_dir: Path | None) -> SystemConfig:
    """``cfg`` with an imported soil's relative file names made absolute from ``base_dir``
    (the configuration file's folder), so that the files are found from anywhere."""
    soil = cfg.soil
    section = getattr(soil, soil.kind, None) if soil.imported else None
    if base_dir is None or section is None:
        return cfg
    updates = {}
    for field in soil.files():
        key = field.rsplit(".", 1)[1]
        path = Path(getattr(section, key))
        if not path.is_absolute():
            updates[key] = str((base_dir / path).resolve())
    if not updates:
        return cfg
    new_soil = soil.model_copy(update={soil.kind: section.model_copy(update=updates)})
    return cfg.model_copy(update={"soil": new_soil})


def _updating_problems(cfg: SystemConfig) -> Problems:
    """``[model_updating]`` fits the buildings: the parameters the physical building has, a
    twin map onto existing storeys; the specimen's post-yield ratio stays a ratio."""
    problems: Problems = []
    physical = next((b for b in cfg.buildings if b.role == "physical"), None)
    for b in cfg.buildings:
        alpha = b.hardening_ratio * cfg.test.virtual_lab.specimen_hardening_scale
        if b.role == "physical" and alpha > 1.0:
            problems.append(("test.virtual_lab.specimen_hardening_scale",
                             f"makes {b.name!r}'s post-yield ratio {alpha:g}, above 1"))
    mu = cfg.model_updating
    if not mu.enabled:
        return problems
    if physical is None:
        return [*problems, ("model_updating.enabled", "needs a building with role = "
                            "'physical' whose measurements update the model")]
    n1 = len(physical.floor_masses)
    missing = [p for p in ("yield_force", "hardening_ratio") if p in mu.parameters]
    if physical.yield_force is None and missing:
        problems.append(("model_updating.parameters", f"{physical.name!r} has no "
                         f"{' or '.join(missing)} (it is elastic: no yield_force); "
                         f"estimate {['stiffness']}"))
    numerical = {b.name: b for b in cfg.buildings if b.role == "numerical"}
    for name, storeys in mu.twin.items():
        where = f"model_updating.twin.{name}"
        if name not in numerical:
            problems.append((where, f"{name!r} is not a numerical building (numerical: "
                             f"{', '.join(numerical) or 'none'})"))
            continue
        n2 = len(numerical[name].floor_masses)
        if len(storeys) != n2:
            problems.append((where, f"gives {len(storeys)} storeys but {name!r} has {n2}; "
                             "one physical storey (1-based) per storey, bottom-up"))
        bad = [s for s in storeys if s > n1]
        if bad:
            problems.append((where, f"storeys {bad} do not exist in {physical.name!r} "
                             f"({n1} storeys)"))
    for name, b in numerical.items():
        if name not in mu.twin and len(b.floor_masses) != n1:
            problems.append(("model_updating.twin", f"{name!r} has {len(b.floor_masses)} "
                             f"storeys, {physical.name!r} {n1}: give model_updating.twin."
                             f"{name}, the physical storey each of its storeys follows"))
    return problems


def system_problems(cfg: SystemConfig, base_dir: Path | None = None) -> Problems:
    """Cross-field checks of a system; every problem found, as ``(field, reason)``."""
    from rtdst.config.plausible import plausibility_problems

    return [*_layer_problems(cfg), *_platform_problems(cfg), *_building_problems(cfg),
            *_soil_file_problems(cfg), *_record_problems(cfg, base_dir),
            *_updating_problems(cfg), *plausibility_problems(cfg)]


def validate(data: dict[str, Any], source: str = "configuration",
             base_dir: Path | None = None) -> SystemConfig:
    """Validate a parsed configuration; raise :class:`ConfigError` with every problem."""
    try:
        cfg = SystemConfig.model_validate(data)
    except ValidationError as error:
        raise ConfigError(pydantic_problems(error), source) from None
    cfg = resolve_soil_files(cfg, base_dir)
    problems = system_problems(cfg, base_dir)
    if problems:
        raise ConfigError(problems, source)
    return cfg


_YAML_LINE = re.compile(r"^\s*[A-Za-z_][\w.-]*:(\s|$)", re.MULTILINE)


def _not_toml_hint(text: str) -> str:
    """What a file that is not TOML looks like instead (JSON, YAML), if anything."""
    if text.lstrip().startswith(("{", "[{")):
        return " — it looks like JSON; write TOML (key = value, [sections])"
    if _YAML_LINE.search(text) and "=" not in text:
        return " — it looks like YAML; write TOML (key = value, [sections])"
    return ""


def parse_toml(text: str, source: str, empty: str = "") -> dict[str, Any]:
    """TOML text as a dict, or a :class:`ConfigError` naming ``source`` (configuration and
    campaign files alike); an empty file is refused, ``empty`` saying what to do."""
    if not text.strip():
        raise ConfigError([("(file)", f"is empty{empty}")], source)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ConfigError([("(file)", f"is not valid TOML: {error}{_not_toml_hint(text)}")],
                          source) from None


def loads_config(text: str, source: str = "configuration",
                 base_dir: Path | None = None) -> SystemConfig:
    """Parse and validate TOML text."""
    return validate(parse_toml(text, source, "; `rtdst init paper.toml` writes the paper's "
                               "system to start from"), source, base_dir)


def read_text(path: Path) -> str:
    """A configuration file's text (UTF-8, with or without a BOM, or UTF-16, as editors save
    it), or a :class:`ConfigError` saying why it cannot be read."""
    try:
        return decode(path.read_bytes(), latin1=False)
    except OSError as error:
        raise ConfigError([("(file)", f"cannot be read: {error.strerror}")], str(path)) from None
    except NotText as error:
        raise ConfigError([("(file)", str(error))], str(path)) from None


def load_config(path: str | Path) -> SystemConfig:
    """Read and validate a configuration file (TOML)."""
    path = Path(path)
    return loads_config(read_text(path), str(path), path.parent)


def dumps_config(cfg: SystemConfig) -> str:
    """TOML text of a configuration (no comments); used to store it with results."""
    return to_toml(cfg.model_dump(mode="json", exclude_none=True))


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return str(value)


def to_toml(data: dict[str, Any], prefix: str = "") -> str:
    """TOML text of plain data (tables and arrays of tables nested under ``prefix``)."""
    lines: list[str] = []
    tables: list[tuple[str, Any]] = []
    for key, value in data.items():
        if isinstance(value, dict) or (
            isinstance(value, list) and value and all(isinstance(v, dict) for v in value)
        ):
            tables.append((key, value))
        else:
            lines.append(f"{key} = {_toml_value(value)}")
    out = "\n".join(lines)
    for key, value in tables:
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out += f"\n\n[{name}]\n" + to_toml(value, name + ".")
        else:
            for item in value:
                out += f"\n\n[[{name}]]\n" + to_toml(item, name + ".")
    return out.strip() + "\n"


def with_overrides(cfg: SystemConfig, updates: dict[str, Any],
                   base_dir: Path | None = None) -> SystemConfig:
    """A copy of ``cfg`` with dotted-key overrides applied and validated again.

    ``{"ground_motion.pga_g": 0.2, "buildings[0].role": "numerical"}`` — the form used by the
    command line and by campaign cases. Unknown keys are reported like any other problem.
    """
    data = cfg.model_dump(mode="python", exclude_none=True)
    problems: list[tuple[str, str]] = []
    for key, value in updates.items():
        node: Any = data
        parts = _split_key(key)
        try:
            for part in parts[:-1]:
                node = node[part]
            last = parts[-1]
            if isinstance(node, list):
                node[last] = value
            elif value is None:
                node.pop(last, None)
            else:
                node[last] = value
        except (KeyError, IndexError, TypeError):
            problems.append((key, "no such setting to override"))
    if problems:
        raise ConfigError(problems, "overrides")
    return validate(data, "configuration with overrides", base_dir)


def _split_key(key: str) -> list[str | int]:
    parts: list[str | int] = []
    for piece in key.split("."):
        name, _, rest = piece.partition("[")
        if name:
            parts.append(name)
        while rest:
            index, _, rest = rest.partition("]")
            parts.append(int(index))
            rest = rest.lstrip("[")
    return parts
