"""TOML configuration <-> model objects, per the contract in ``docs/reference.md``.

Quantities are strings with units (pint) or bare SI numbers. Every error
names the dotted key and the expected dimension or range. Dotted paths
(``vehicle.spin_rate``, ``flex_modes.0.frequency``, ``controller.stages.0.tau``)
address any value, for overrides and sweeps.
"""

from __future__ import annotations

import copy
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from .compensators import STAGE_KEYS, Controller, Sampling, Stage
from .errors import ConfigError, ConfigFileError, DualSpinError
from .units import MAX_STAGES, parse_quantity
from .vehicle import Damper, DualSpinVehicle, FlexMode, PassiveDamping

TOP_KEYS = {"name", "description", "vehicle", "controller", "flex_modes", "passive", "damper"}
VEHICLE_KEYS = {"Ixx": "inertia", "Iyy": "inertia", "Izz_payload": "inertia",
                "Izz_rotor": "inertia", "Ixz_payload": "inertia", "spin_rate": "angular_rate"}
FLEX_KEYS = {"frequency": "frequency", "effective_inertia": "inertia", "zeta": "dimensionless"}
PASSIVE_KEYS = {"time_constant": "time"}
DAMPER_KEYS = {"mass": "mass", "position": "length", "axis": "dimensionless",
               "stiffness": "stiffness", "damping": "damping"}
CONTROLLER_KEYS = {"gain", "stages", "sample_time", "compute_delay", "prewarp"}

EXAMPLES = ("paper_despin", "paper_pointing", "paper_pointing_no_notch")


@dataclass(frozen=True)
class Design:
    """A loaded configuration: the vehicle, the controller and the raw table they came from."""

    name: str
    vehicle: DualSpinVehicle
    controller: Controller
    raw: dict
    source: str = ""


def _table(d, key: str) -> dict:
    if not isinstance(d, dict):
        raise ConfigError(f"expected a table, got {type(d).__name__}", key)
    return d


def _check_keys(d: dict, allowed, key: str) -> None:
    for k in d:
        if k not in allowed:
            where = f"{key}.{k}" if key else k
            raise ConfigError(f"unknown key; expected one of {', '.join(sorted(allowed))}", where)


def _quantities(d: dict, spec: dict, key: str, required=()) -> dict:
    _check_keys(d, spec, key)
    for k in required:
        if k not in d:
            raise ConfigError("missing required key", f"{key}.{k}")
    return {k: parse_quantity(v, f"{key}.{k}", spec[k]) for k, v in d.items()}


def _stage(d, i: int) -> Stage:
    key = f"controller.stages.{i}"
    d = _table(d, key)
    if "type" not in d:
        raise ConfigError("missing required key", f"{key}.type")
    stype = d["type"]
    if not isinstance(stype, str) or stype not in STAGE_KEYS:
        raise ConfigError(f"unknown stage type {stype!r}; expected one of {', '.join(STAGE_KEYS)}",
                          f"{key}.type")
    spec = STAGE_KEYS[stype]
    rest = {k: v for k, v in d.items() if k != "type"}
    _check_keys(rest, spec, key)
    params = {}
    for k, kind in spec.items():
        if k not in rest:
            raise ConfigError(f"stage {stype!r} needs this key", f"{key}.{k}")
        v = rest[k]
        if kind == "coefficients":
            if not isinstance(v, list) or not v:
                raise ConfigError("expected a non-empty list of SI coefficients, highest power first",
                                  f"{key}.{k}")
            if len(v) > MAX_STAGES + 1:
                raise ConfigError(f"at most {MAX_STAGES + 1} coefficients (order {MAX_STAGES}), got {len(v)}",
                                  f"{key}.{k}")
            params[k] = [parse_quantity(x, f"{key}.{k}.{j}", "dimensionless") for j, x in enumerate(v)]
        else:
            params[k] = parse_quantity(v, f"{key}.{k}", kind)
    return Stage(stype, params)


def controller_from_dict(d) -> Controller:
    d = _table(d, "controller")
    _check_keys(d, CONTROLLER_KEYS, "controller")
    if "gain" not in d:
        raise ConfigError("missing required key", "controller.gain")
    gain = parse_quantity(d["gain"], "controller.gain", "gain")
    stages = d.get("stages", [])
    if not isinstance(stages, list):
        raise ConfigError("expected an array of stage tables", "controller.stages")
    if len(stages) > MAX_STAGES:
        raise ConfigError(f"at most {MAX_STAGES} stages, got {len(stages)}", "controller.stages")
    sampling = None
    if "sample_time" in d:
        sampling = Sampling(
            parse_quantity(d["sample_time"], "controller.sample_time", "time"),
            parse_quantity(d.get("compute_delay", 0.0), "controller.compute_delay", "time"),
            parse_quantity(d["prewarp"], "controller.prewarp", "angular_rate") if "prewarp" in d else None)
    elif "compute_delay" in d or "prewarp" in d:
        raise ConfigError("needs controller.sample_time", "compute_delay" in d and "controller.compute_delay"
                          or "controller.prewarp")
    return Controller.from_stages(gain, [_stage(s, i) for i, s in enumerate(stages)], sampling)


def vehicle_from_dict(d: dict) -> DualSpinVehicle:
    """Build the vehicle (with flex modes and passive damping) from a whole configuration table."""
    if "vehicle" not in d:
        raise ConfigError("missing required table [vehicle]", "vehicle")
    vq = _quantities(_table(d["vehicle"], "vehicle"), VEHICLE_KEYS, "vehicle", ("Izz_payload",))
    modes_raw = d.get("flex_modes", [])
    if not isinstance(modes_raw, list):
        raise ConfigError("expected an array of tables [[flex_modes]]", "flex_modes")
    modes = []
    for i, m in enumerate(modes_raw):
        key = f"flex_modes.{i}"
        q = _quantities(_table(m, key), FLEX_KEYS, key, ("frequency", "effective_inertia"))
        try:
            modes.append(FlexMode(**q))
        except DualSpinError as e:
            raise _with_input(e.rekeyed(key), d) from None
    passive = None
    if "passive" in d:
        q = _quantities(_table(d["passive"], "passive"), PASSIVE_KEYS, "passive", ("time_constant",))
        try:
            passive = PassiveDamping(**q)
        except DualSpinError as e:
            raise _with_input(e.rekeyed("passive"), d) from None
    damper = _damper(d) if "damper" in d else None
    try:
        return DualSpinVehicle(flex_modes=tuple(modes), passive=passive, damper=damper, **vq)
    except DualSpinError as e:
        raise _with_input(e, d) from None


def _damper(d: dict) -> Damper:
    t = _table(d["damper"], "damper")
    _check_keys(t, DAMPER_KEYS, "damper")
    q = {}
    for k, kind in DAMPER_KEYS.items():
        if k not in t:
            raise ConfigError("missing required key", f"damper.{k}")
        if k in ("position", "axis"):
            v = t[k]
            if not isinstance(v, list) or len(v) != 3:
                raise ConfigError("expected a list of three components [x, y, z]", f"damper.{k}")
            q[k] = tuple(parse_quantity(x, f"damper.{k}.{j}", kind) for j, x in enumerate(v))
        else:
            q[k] = parse_quantity(t[k], f"damper.{k}", kind)
    try:
        return Damper(**q)
    except DualSpinError as e:
        raise _with_input(e.rekeyed("damper"), d) from None


def _with_input(e: DualSpinError, d: dict) -> DualSpinError:
    """The error with the value as the user wrote it appended (messages quote SI values)."""
    try:
        raw = get_path(d, e.key) if e.key else None
    except ConfigError:
        raw = None
    if isinstance(raw, str):
        return type(e)(f"{e.message} (given {raw!r})", e.key)
    return e


def design_from_dict(d: dict, source: str = "") -> Design:
    """Validate a configuration table and build the :class:`Design`."""
    d = _table(d, "")
    _check_keys(d, TOP_KEYS, "")
    if "controller" not in d:
        raise ConfigError("missing required table [controller]", "controller")
    name = d.get("name", Path(source).stem if source else "")
    if not isinstance(name, str):
        raise ConfigError("expected a string", "name")
    return Design(name, vehicle_from_dict(d), controller_from_dict(d["controller"]), d, source)


def read_toml(path) -> dict:
    """Read a TOML file into a dict; one-line errors for a missing or malformed file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        hint = "" if (p.suffix or "/" in str(path)) else f" (nor a packaged example: {', '.join(EXAMPLES)})"
        raise ConfigFileError(f"CONFIG: configuration file not found: {p}{hint}") from None
    except IsADirectoryError:
        raise ConfigFileError(f"CONFIG: configuration path is a directory: {p}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigFileError(f"CONFIG: cannot read {p}: {e}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{p}: invalid TOML: {e}") from None
    except RecursionError:      # tomllib parses nested arrays and inline tables recursively
        raise ConfigError(f"{p}: invalid TOML: arrays or inline tables nested too deeply") from None


def load(path) -> Design:
    """Load a configuration file, or a packaged example by name (``paper_despin``)."""
    p = Path(path)
    if not p.exists() and str(path) in EXAMPLES:
        return load_example(str(path))
    return design_from_dict(read_toml(p), str(p))


def example_path(name: str):
    """Path-like of a packaged example (``paper_despin``, ``paper_pointing``, ``paper_pointing_no_notch``)."""
    if name not in EXAMPLES:
        raise ConfigError(f"unknown example {name!r}; expected one of {', '.join(EXAMPLES)}")
    return resources.files("dualspin") / "data" / f"{name}.toml"


def load_example(name: str) -> Design:
    """Load one of the paper's examples shipped as package data."""
    f = example_path(name)
    return design_from_dict(tomllib.loads(f.read_text(encoding="utf-8")), f"{name}.toml")


def _split(path: str) -> list:
    parts = []
    for p in path.split("."):
        if not p:
            raise ConfigError(f"malformed dotted key {path!r}", path)
        parts.append(int(p) if p.isdigit() else p)
    return parts


def get_path(d: dict, path: str):
    """Value at dotted ``path`` in a raw configuration table."""
    cur = d
    for p in _split(path):
        if not isinstance(cur, (dict, list)):  # a string is not a container: "vehicle.Ixx.0"
            raise ConfigError("no such key in the configuration", path)
        try:
            cur = cur[p]
        except (KeyError, IndexError, TypeError):
            raise ConfigError("no such key in the configuration", path) from None
    return cur


def set_path(d: dict, path: str, value) -> dict:
    """A deep copy of ``d`` with the value at dotted ``path`` replaced (the key must exist
    or its parent table must, e.g. ``passive.time_constant``)."""
    out = copy.deepcopy(d)
    parts = _split(path)
    cur = out
    for p in parts[:-1]:
        try:
            cur = cur[p]
        except (KeyError, IndexError, TypeError):
            raise ConfigError("no such key in the configuration", path) from None
    last = parts[-1]
    if isinstance(cur, list):
        if not isinstance(last, int) or last >= len(cur):
            raise ConfigError("no such key in the configuration", path)
    elif not isinstance(cur, dict):
        raise ConfigError("no such key in the configuration", path)
    cur[last] = value
    return out


def _toml_value(v) -> str:
    import json

    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(float(v)) if isinstance(v, float) else str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise ConfigError(f"cannot write {type(v).__name__} to TOML")


def to_toml(d: dict) -> str:
    """A configuration table as TOML text that :func:`load` reads back (the subset dualspin uses)."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in d.items() if not isinstance(v, (dict, list)) or
             (isinstance(v, list) and not all(isinstance(x, dict) for x in v))]
    for k, v in d.items():
        if isinstance(v, dict):
            lines += ["", f"[{k}]"]
            for kk, vv in v.items():
                if isinstance(vv, list) and vv and all(isinstance(x, dict) for x in vv):
                    lines.append(f"{kk} = [")
                    lines += [f"  {_toml_value(x)}," for x in vv]
                    lines.append("]")
                else:
                    lines.append(f"{kk} = {_toml_value(vv)}")
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for x in v:
                lines += ["", f"[[{k}]]"] + [f"{kk} = {_toml_value(vv)}" for kk, vv in x.items()]
    return "\n".join(lines) + "\n"
