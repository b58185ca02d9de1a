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
from .hardware import Acquisition, Motor, Sensor
from .units import MAX_STAGES, parse_quantity
from .vehicle import Damper, DualSpinVehicle, FlexMode, PassiveDamping

TOP_KEYS = {"name", "description", "vehicle", "controller", "flex_modes", "passive", "damper", "dampers",
            "motor", "sensor", "acquisition"}
VEHICLE_KEYS = {"Ixx": "inertia", "Iyy": "inertia", "Izz_payload": "inertia",
                "Izz_rotor": "inertia", "Ixz_payload": "inertia", "spin_rate": "angular_rate"}
FLEX_KEYS = {"frequency": "frequency", "effective_inertia": "inertia", "zeta": "dimensionless"}
PASSIVE_KEYS = {"time_constant": "time", "payload_time_constant": "time", "rotor_time_constant": "time"}
# a damper table's keys and their kinds; ``body`` is a string ("payload" default, or "rotor")
DAMPER_KEYS = {"mass": "mass", "position": "length", "axis": "dimensionless",
               "stiffness": "stiffness", "damping": "damping", "body": "body"}
CONTROLLER_KEYS = {"gain", "stages", "sample_time", "compute_delay", "prewarp"}
# the despin hardware and the acquisition scenario (dualspin.hardware); absent tables mean ideal parts
MOTOR_KEYS = {"torque_limit": "torque", "rate_limit": "torque_rate", "friction_viscous": "rotational_damping",
              "friction_coulomb": "torque", "time_constant": "time", "coulomb_rate": "angular_rate"}
SENSOR_KEYS = {"sample_time": "time", "noise": "angle", "quantization": "angle", "bias": "angle", "seed": None}
ACQUISITION_KEYS = {"handover_rate": "angular_rate", "rate_gain": "rotational_damping",
                    "initial_nutation_rate": "angular_rate"}

EXAMPLES = ("paper_despin", "paper_pointing", "paper_pointing_no_notch")


@dataclass(frozen=True)
class Design:
    """A loaded configuration: the vehicle, the controller and the raw table they came from."""

    name: str
    vehicle: DualSpinVehicle
    controller: Controller
    raw: dict
    source: str = ""
    motor: Motor | None = None               # [motor]; None: an ideal motor
    sensor: Sensor | None = None             # [sensor]; None: an ideal, continuous azimuth sensor
    acquisition: Acquisition | None = None   # [acquisition]; None: the defaults of dualspin.hardware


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
        t = _table(d["passive"], "passive")
        if not any(k in t for k in PASSIVE_KEYS):
            raise ConfigError(f"missing required key: give one of {', '.join(PASSIVE_KEYS)}", "passive.time_constant")
        q = _quantities(t, PASSIVE_KEYS, "passive")
        try:
            passive = PassiveDamping(**q)
        except DualSpinError as e:
            raise _with_input(e.rekeyed("passive"), d) from None
    prefixes = damper_prefixes(d)
    dampers = tuple(_damper(get_path(d, pre), pre, d) for pre in prefixes)
    try:
        return DualSpinVehicle(flex_modes=tuple(modes), passive=passive, dampers=dampers, **vq)
    except DualSpinError as e:
        raise _with_input(_damper_key(e, prefixes), d) from None


def damper_prefixes(d: dict) -> list[str]:
    """The dotted prefix of each damper table of a raw configuration, in the order of
    ``DualSpinVehicle.dampers``: ``["damper"]`` for the single ``[damper]`` table, ``dampers.0``,
    ``dampers.1``, ... for ``[[dampers]]`` (the two forms exclude each other)."""
    if "damper" in d and "dampers" in d:
        raise ConfigError("give one [damper] table or a [[dampers]] list, not both", "dampers")
    if "damper" in d:
        return ["damper"]
    lst = d.get("dampers", [])
    if not isinstance(lst, list):
        raise ConfigError("expected an array of tables [[dampers]]", "dampers")
    return [f"dampers.{i}" for i in range(len(lst))]


def _damper_key(e: DualSpinError, prefixes: list[str]) -> DualSpinError:
    """A vehicle error about ``dampers.I.<key>`` keyed by the table it came from (``damper.<key>``)."""
    if prefixes == ["damper"] and e.key and (e.key == "dampers" or e.key.startswith("dampers.0")):
        rest = e.key[len("dampers.0"):] if e.key.startswith("dampers.0") else ""
        return type(e)(e.message, "damper" + rest)
    return e


def _damper(t, pre: str, d: dict) -> Damper:
    t = _table(t, pre)
    _check_keys(t, DAMPER_KEYS, pre)
    q = {}
    for k, kind in DAMPER_KEYS.items():
        if k == "body":
            body = t.get("body", "payload")
            if not isinstance(body, str):
                raise ConfigError('expected "payload" or "rotor"', f"{pre}.body")
            q[k] = body
            continue
        if k not in t:
            raise ConfigError("missing required key", f"{pre}.{k}")
        if k in ("position", "axis"):
            v = t[k]
            if not isinstance(v, list) or len(v) != 3:
                raise ConfigError("expected a list of three components [x, y, z]", f"{pre}.{k}")
            q[k] = tuple(parse_quantity(x, f"{pre}.{k}.{j}", kind) for j, x in enumerate(v))
        else:
            q[k] = parse_quantity(t[k], f"{pre}.{k}", kind)
    try:
        return Damper(**q)
    except DualSpinError as e:
        raise _with_input(e.rekeyed(pre), d) from None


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
    """Validate a configuration table and build the :class:`Design`.

    Parameters
    ----------
    d : dict
        The configuration as a table (what ``tomllib`` gives for a file; ``docs/reference.md``):
        ``vehicle``, ``controller``, optional ``flex_modes``, ``passive``, ``damper``, ``name``.
        Quantities are strings with units (``"35 slug*ft**2"``) or bare SI numbers.
    source : str
        Where the table came from (its file); its stem is the default name.

    Returns
    -------
    Design
        The name, the vehicle, the controller and the raw table.

    Raises
    ------
    ConfigError
        An unknown or missing key, a wrong unit, or a value out of range; the message names the dotted
        key (``ModelError`` and ``ControllerError``, its subclasses, for a non-physical vehicle or
        controller).

    Examples
    --------
    >>> from dualspin import design_from_dict
    >>> d = design_from_dict({"vehicle": {"Izz_payload": "35 slug*ft**2"},
    ...                       "controller": {"gain": "85 ft*lbf/deg",
    ...                                      "stages": [{"type": "lowpass1", "omega": "80 rad/s"}]}})
    >>> round(d.vehicle.Izz_payload, 3), round(d.controller.gain, 1)
    (47.454, 6603.0)
    >>> design_from_dict({"vehicle": {"Izz_payload": "-3 kg*m**2"}, "controller": {"gain": 1}})
    Traceback (most recent call last):
    ...
    dualspin.errors.ModelError: vehicle.Izz_payload: payload spin-axis inertia must be positive and finite, got -3.0 (given '-3 kg*m**2')
    """
    d = _table(d, "")
    _check_keys(d, TOP_KEYS, "")
    if "controller" not in d:
        raise ConfigError("missing required table [controller]", "controller")
    name = d.get("name", Path(source).stem if source else "")
    if not isinstance(name, str):
        raise ConfigError("expected a string", "name")
    vehicle, controller = vehicle_from_dict(d), controller_from_dict(d["controller"])
    motor, sensor, acquisition = hardware_from_dict(d, controller)
    return Design(name, vehicle, controller, d, source, motor, sensor, acquisition)


def hardware_from_dict(d: dict, controller: Controller | None = None) -> tuple:
    """The ``[motor]``, ``[sensor]`` and ``[acquisition]`` tables of a configuration as
    (:class:`~dualspin.hardware.Motor` | None, :class:`~dualspin.hardware.Sensor` | None,
    :class:`~dualspin.hardware.Acquisition` | None); an absent table is None (an ideal part, the
    default acquisition). ``controller`` (its sample time) validates the sensor: noise and
    quantization need ``sensor.sample_time`` or a digital controller.

    Raises
    ------
    ConfigError
        An unknown key, a wrong unit or a value out of range, naming the dotted key
        (``motor.torque_limit``, ``sensor.noise``, ...).
    """
    motor = sensor = acq = None
    if "motor" in d:
        motor = _part(Motor, d, "motor", MOTOR_KEYS)
    if "sensor" in d:
        t = _table(d["sensor"], "sensor")
        _check_keys(t, SENSOR_KEYS, "sensor")
        q = {k: parse_quantity(v, f"sensor.{k}", SENSOR_KEYS[k]) for k, v in t.items() if k != "seed"}
        if "seed" in t:
            seed = t["seed"]
            if isinstance(seed, bool) or not isinstance(seed, int):
                raise ConfigError(f"expected an integer seed, got {seed!r}", "sensor.seed")
            q["seed"] = seed
        try:
            sensor = Sensor(**q)
            sensor.check(controller.sampling.sample_time if controller is not None and controller.sampling
                         else None)
        except DualSpinError as e:
            raise _with_input(e, d) from None
    if "acquisition" in d:
        acq = _part(Acquisition, d, "acquisition", ACQUISITION_KEYS)
    return motor, sensor, acq


def _part(cls, d: dict, name: str, keys: dict):
    """``cls`` built from the quantities of table ``name`` of ``d`` (its keys ``keys``), an error
    naming the key as :func:`_with_input` words it."""
    q = _quantities(_table(d[name], name), keys, name)
    try:
        return cls(**q)
    except DualSpinError as e:
        raise _with_input(e, d) from None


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
    """Load a TOML configuration file, or a packaged example by name (``paper_despin``).

    Parameters
    ----------
    path : str or os.PathLike
        A configuration file (``docs/reference.md``); a name of :data:`EXAMPLES` that is not an
        existing file loads that example.

    Returns
    -------
    Design

    Raises
    ------
    ConfigFileError
        The file is missing, a directory or unreadable.
    ConfigError
        Invalid TOML or an invalid configuration (naming the dotted key).

    Examples
    --------
    >>> import dualspin
    >>> d = dualspin.load("paper_pointing")
    >>> d.name
    'Slafer & Marbach (1975) example 2: precision pointing experiment with notch (Fig. 8)'
    >>> dualspin.load("missing.toml")
    Traceback (most recent call last):
    ...
    dualspin.errors.ConfigFileError: CONFIG: configuration file not found: missing.toml
    """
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
    """Load one of the paper's examples shipped as package data.

    Parameters
    ----------
    name : str
        ``"paper_despin"`` (example 1, Fig. 5: the despin loop and nutation), ``"paper_pointing"``
        (example 2, Fig. 8: a flexible mode, with the notch) or ``"paper_pointing_no_notch"``.

    Returns
    -------
    Design

    Raises
    ------
    ConfigError
        An unknown name.

    Examples
    --------
    >>> import dualspin
    >>> d = dualspin.load_example("paper_despin")
    >>> round(d.vehicle.spin_rate * 60 / (2 * 3.141592653589793), 6)   # rpm
    70.0
    >>> dualspin.load_example("nope")
    Traceback (most recent call last):
    ...
    dualspin.errors.ConfigError: unknown example 'nope'; expected one of paper_despin, paper_pointing, paper_pointing_no_notch
    """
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


def updated_toml(text: str, old: dict, new: dict) -> str:
    """``text``, the TOML of ``old``, with every value that differs in ``new`` replaced, added or
    removed; its comments, order and layout kept (tomlkit). ``tune`` and ``notch`` write with it."""
    import tomlkit

    doc = tomlkit.parse(text)
    _merge(doc, old, new)
    return tomlkit.dumps(doc)


def _merge(node, old, new) -> None:
    import tomlkit

    def item(v):
        if isinstance(v, dict):
            t = tomlkit.inline_table()
            t.update(v)
            return t
        return v

    if isinstance(new, dict):
        for k, v in new.items():
            if k not in old:
                node[k] = item(v)
            elif v != old[k]:
                if isinstance(v, (dict, list)) and type(old[k]) is type(v):
                    _merge(node[k], old[k], v)
                else:
                    node[k] = item(v)
        for k in [k for k in old if k not in new]:
            del node[k]
        return
    for i, v in enumerate(new):
        if i >= len(old):
            node.append(item(v))
        elif v != old[i]:
            if isinstance(v, (dict, list)) and type(old[i]) is type(v):
                _merge(node[i], old[i], v)
            else:
                node[i] = item(v)
    while len(node) > len(new):
        node.pop()


def source_text(design) -> str | None:
    """The TOML text a design was loaded from (a file, or a packaged example), None if it has none."""
    p = Path(design.source) if design.source else None
    try:
        if p is not None and p.is_file():
            return p.read_text(encoding="utf-8")
        if p is not None and p.stem in EXAMPLES and p.suffix == ".toml" and len(p.parts) == 1:
            return example_path(p.stem).read_text(encoding="utf-8")
    except OSError:
        return None
    return None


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
