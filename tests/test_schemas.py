"""The JSON Schemas shipped in ``dualspin/data/schema/``: the configuration and every ``--json`` output.

* every example configuration validates against ``config.schema.json``, and so do the generated
  vehicles of :mod:`tests.vehicles`; broken configurations (a missing key, a wrong type, an
  unknown key or stage type) fail it, and the loader rejects them too;
* the schema's tables, keys and stage types are the loader's (``dualspin.config``,
  ``dualspin.compensators.STAGE_KEYS``);
* ``analyze --json`` of every example and of vehicles of every kind (dual-spin, passive damping,
  single-axis, sampled, a damper, repeated modes, an uncoupled nutation mode, an unstable rigid
  loop) validates against ``analyze.schema.json``, and the schema names every key emitted;
* the ``--json`` of ``sweep``, ``montecarlo``, ``simulate``, ``tune`` and ``notch``, ``reproduce``
  (short runs of the examples and of generated vehicles) validates against its schema, which
  names every key emitted; a hand-broken output fails it.
"""

from __future__ import annotations

import copy
import json
import tomllib
from importlib import resources
from pathlib import Path

import pytest

jsonschema = pytest.importorskip("jsonschema")

from dualspin import analyze, config  # noqa: E402
from dualspin.compensators import STAGE_KEYS  # noqa: E402
from dualspin.config import design_from_dict  # noqa: E402
from dualspin.errors import DualSpinError  # noqa: E402
from dualspin.output import dumps  # noqa: E402

from .vehicles import damper_config, kind_of, random_config  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CONFIG_FILES = sorted(
    [*(ROOT / "src" / "dualspin" / "data").glob("*.toml"), *(ROOT / "examples").glob("*.toml"),
     *(ROOT / "docs" / "examples").glob("*.toml")], key=str)
VEHICLES = range(9)       # one full cycle of tests.vehicles.kind_of: every kind of vehicle


def _schema(name: str) -> dict:
    return json.loads((resources.files("dualspin") / "data" / "schema" / f"{name}.schema.json").read_text("utf-8"))


@pytest.fixture(scope="module")
def config_validator():
    s = _schema("config")
    jsonschema.Draft202012Validator.check_schema(s)
    return jsonschema.Draft202012Validator(s)


def _closed(s):
    """The schema with every object closed (``additionalProperties: false`` where an object schema
    lists properties or property patterns and sets nothing else), to check that it names every key
    emitted. Only schemas typed ``object`` are closed: the ``if``/``then`` conditions that merely
    constrain a property stay open."""
    if isinstance(s, dict):
        s = {k: _closed(v) for k, v in s.items()}
        if (s.get("type") == "object" and ("properties" in s or "patternProperties" in s)
                and "additionalProperties" not in s):
            s["additionalProperties"] = False
        return s
    if isinstance(s, list):
        return [_closed(v) for v in s]
    return s


@pytest.fixture(scope="module")
def analyze_validators():
    s = _schema("analyze")
    jsonschema.Draft202012Validator.check_schema(s)
    return jsonschema.Draft202012Validator(s), jsonschema.Draft202012Validator(_closed(s))


def _errors(validator, instance) -> list[str]:
    return [f"{e.json_path}: {e.message}" for e in validator.iter_errors(instance)]


# --- the configuration -------------------------------------------------------------------------

def test_the_example_configurations_are_found():
    names = {p.name for p in CONFIG_FILES}
    assert {"paper_despin.toml", "paper_pointing.toml", "paper_pointing_no_notch.toml", "satellite.toml"} <= names


@pytest.mark.parametrize("path", CONFIG_FILES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_example_configuration_validates(path, config_validator):
    assert _errors(config_validator, tomllib.loads(path.read_text("utf-8"))) == []


@pytest.mark.parametrize("index", [*VEHICLES, 1000, 1001])
def test_generated_vehicles_validate(index, config_validator):
    d = damper_config(index - 1000) if index >= 1000 else random_config(index)
    assert _errors(config_validator, d) == []


def test_the_schema_has_the_loaders_tables_keys_and_stage_types():
    s = _schema("config")
    defs = s["$defs"]
    assert set(s["properties"]) == config.TOP_KEYS
    assert set(s["required"]) == {"vehicle", "controller"}
    assert set(defs["vehicle"]["properties"]) == set(config.VEHICLE_KEYS)
    assert set(defs["flex_mode"]["properties"]) == set(config.FLEX_KEYS)
    assert set(defs["passive"]["properties"]) == set(config.PASSIVE_KEYS)
    assert set(defs["damper"]["properties"]) == set(config.DAMPER_KEYS)
    assert set(defs["controller"]["properties"]) == config.CONTROLLER_KEYS
    assert defs["stage"]["properties"]["type"]["enum"] == list(STAGE_KEYS)
    branches = {b["if"]["properties"]["type"]["const"]: b["then"] for b in defs["stage"]["allOf"]}
    assert set(branches) == set(STAGE_KEYS)
    for stype, keys in STAGE_KEYS.items():
        assert set(branches[stype]["properties"]) == {"type", *keys}, stype
        assert set(branches[stype]["required"]) == {"type", *keys}, stype


def _edit(path: str, value=None, delete: bool = False) -> dict:
    d = tomllib.loads((ROOT / "examples" / "paper_despin.toml").read_text("utf-8"))
    d["flex_modes"] = [{"frequency": "2 Hz", "effective_inertia": "3 slug*ft**2"}]
    *parents, last = [int(p) if p.isdigit() else p for p in path.split(".")]
    cur = d
    for p in parents:
        cur = cur[p]
    if delete:
        del cur[last]
    else:
        cur[last] = value
    return d


BROKEN = {
    "missing controller.gain": dict(path="controller.gain", delete=True),
    "missing vehicle.Izz_payload": dict(path="vehicle.Izz_payload", delete=True),
    "missing a dual-spin key": dict(path="vehicle.spin_rate", delete=True),
    "missing a stage key": dict(path="controller.stages.0.tau", delete=True),
    "missing flex_modes.0.frequency": dict(path="flex_modes.0.frequency", delete=True),
    "a boolean inertia": dict(path="vehicle.Ixx", value=True),
    "a table for a quantity": dict(path="vehicle.Ixx", value={"value": 1000}),
    "stages not an array": dict(path="controller.stages", value={"type": "lead", "tau": 3}),
    "flex_modes a table": dict(path="flex_modes", value={"frequency": 2.0, "effective_inertia": 3.0}),
    "an unknown stage type": dict(path="controller.stages.0.type", value="pid"),
    "a key of another stage type": dict(path="controller.stages.0.omega", value=1.0),
    "an unknown top-level key": dict(path="vehicles", value={}),
    "an unknown vehicle key": dict(path="vehicle.Izz", value=100.0),
    "tf coefficients not a list": dict(path="controller.stages.0", value={"type": "tf", "num": 1.0, "den": [1.0, 2.0]}),
    "a compute delay without sample time": dict(path="controller.compute_delay", value="0.01 s"),
    "an empty quantity string": dict(path="vehicle.Iyy", value=""),
}


@pytest.mark.parametrize("case", BROKEN)
def test_a_broken_configuration_fails_validation_and_loading(case, config_validator):
    d = _edit(**BROKEN[case])
    assert _errors(config_validator, d), f"{case}: the schema accepts it"
    with pytest.raises(DualSpinError):
        design_from_dict(d)


def test_the_unedited_base_of_the_broken_cases_is_valid(config_validator):
    d = _edit("name", "valid")
    assert _errors(config_validator, d) == []
    design_from_dict(d)


# --- analyze --json ----------------------------------------------------------------------------

def _analyze_json(d: dict) -> dict:
    """``analyze --json`` of a configuration table (the command's own path: analyze, to_dict, dumps)."""
    des = design_from_dict(d)
    return json.loads(dumps(analyze(des.vehicle, des.controller, des.name).to_dict()))


def _special_cases() -> dict[str, dict]:
    base = random_config(0)
    rep = copy.deepcopy(base)
    rep["flex_modes"] = [{"frequency": 3.0, "effective_inertia": 5.0, "zeta": 0.002},
                         {"frequency": 3.0, "effective_inertia": 3.0, "zeta": 0.002}]
    sampled = copy.deepcopy(base)
    sampled["controller"].update(sample_time=0.05, compute_delay=0.01, prewarp=1.0)
    uncoupled = copy.deepcopy(base)
    uncoupled["vehicle"]["Ixz_payload"] = 0.0
    unstable = copy.deepcopy(base)
    unstable["controller"]["gain"] *= 100.0
    return {"repeated modes": rep, "sampled with delay and prewarp": sampled,
            "uncoupled nutation": uncoupled, "unstable rigid loop": unstable, "damper": damper_config(0),
            **{f"vehicle {i} ({kind_of(i)})": random_config(i) for i in VEHICLES}}


SPECIAL = _special_cases()


@pytest.mark.parametrize("name", [*config.EXAMPLES, "docs/examples/satellite.toml"])
def test_analyze_json_of_every_example_validates(name, analyze_validators, capsys):
    from dualspin.cli import main

    arg = str(ROOT / name) if "/" in name else name
    assert main(["analyze", arg, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    schema, closed = analyze_validators
    assert _errors(schema, out) == []
    assert _errors(closed, out) == [], "keys emitted that analyze.schema.json does not name"


@pytest.mark.parametrize("name", SPECIAL)
def test_analyze_json_of_generated_vehicles_validates(name, analyze_validators):
    out = _analyze_json(SPECIAL[name])
    schema, closed = analyze_validators
    assert _errors(schema, out) == []
    assert _errors(closed, out) == [], "keys emitted that analyze.schema.json does not name"


def test_the_special_cases_are_what_they_claim():
    """The vehicles above reach the schema's optional branches: a repeated group, a sampled
    section, null time constants and null margins."""
    rep = _analyze_json(SPECIAL["repeated modes"])
    assert any(m["repeated"] for m in rep["flex_modes"])
    assert _analyze_json(SPECIAL["sampled with delay and prewarp"])["sampled"]["prewarp_rad_s"] == 1.0
    assert _analyze_json(SPECIAL["uncoupled nutation"])["nutation"]["tau_exact_s"] is None
    assert _analyze_json(SPECIAL["unstable rigid loop"])["loop"]["gain_margin_up_db"] is None
    assert _analyze_json(SPECIAL["damper"])["nutation"]["energy_sink"] is not None
    assert _analyze_json(SPECIAL["vehicle 3 (single)"])["nutation"] is None


def test_a_wrong_analyze_output_fails(analyze_validators):
    schema, _ = analyze_validators
    good = _analyze_json(SPECIAL["vehicle 0 (dual)"])
    assert _errors(schema, good) == []
    for edit in (lambda o: o["nutation"].pop("tau_exact_s"),
                 lambda o: o["nutation"].update(stable="yes"),
                 lambda o: o["loop"].update(n_roots=None),
                 lambda o: o["nutation"]["verdict"].update(loop_effect="helps"),
                 lambda o: o.pop("models")):
        bad = copy.deepcopy(good)
        edit(bad)
        assert _errors(schema, bad)


# --- sweep, montecarlo, simulate, tune / notch, reproduce --json ---------------------------------

OUTPUTS = ("sweep", "montecarlo", "simulate", "tune", "reproduce")


def _unstable_loop() -> dict:
    d = random_config(0)
    d["controller"]["gain"] *= 100.0
    return d


# generated vehicles written to TOML (config.to_toml), passed as CONFIG by "{name}"
VEHICLE_FILES = {"v1": lambda: random_config(1), "v3": lambda: random_config(3), "v6": lambda: random_config(6),
                 "damper": lambda: damper_config(0), "unstable": _unstable_loop}
SPIN = "vehicle.spin_rate=20rpm:120rpm:5"
# run name -> (schema, arguments before --json, exit status): short runs (a few seconds in all, notch the longest)
RUNS = {
    "sweep paper_despin": ("sweep", ["sweep", "paper_despin", "--vary", SPIN], 0),
    "sweep paper_pointing --exact": ("sweep", ["sweep", "paper_pointing", "--vary", "controller.gain=0.1:3:5",
                                               "--exact"], 0),
    "sweep paper_pointing_no_notch, two keys": (
        "sweep", ["sweep", "paper_pointing_no_notch", "--vary", "flex_modes.0.frequency=5Hz:30Hz:5", "--vary",
                  "controller.gain=40ft*lbf/deg:120ft*lbf/deg:2", "--exact"], 0),
    "sweep vehicle 1 (dual_passive)": ("sweep", ["sweep", "{v1}", "--vary", SPIN, "--exact"], 0),
    "sweep vehicle 3 (single)": ("sweep", ["sweep", "{v3}", "--vary", "flex_modes.0.zeta=0:0.01:5", "--exact"], 0),
    "sweep vehicle 6 (sampled)": ("sweep", ["sweep", "{v6}", "--vary", SPIN], 0),
    "sweep a damper": ("sweep", ["sweep", "{damper}", "--vary", "damper.mass=2:10:5", "--exact"], 0),
    "montecarlo paper_despin": ("montecarlo", ["montecarlo", "paper_despin", "--samples", "50", "--disperse",
                                               "vehicle.Ixz_payload=normal(30,5) slug*ft**2"], 0),
    "montecarlo paper_despin, closed form": (
        "montecarlo", ["montecarlo", "paper_despin", "--samples", "50", "--closed-form", "--disperse",
                       "vehicle.Ixz_payload=uniform(-60,60) slug*ft**2", "--disperse",
                       "controller.gain=uniform(0.01,40)"], 0),
    "montecarlo paper_pointing_no_notch": (
        "montecarlo", ["montecarlo", "paper_pointing_no_notch", "--samples", "50", "--seed", "3", "--disperse",
                       "flex_modes.0.effective_inertia=normal(0,30)"], 0),
    "montecarlo vehicle 1 (dual_passive)": (
        "montecarlo", ["montecarlo", "{v1}", "--samples", "50", "--disperse",
                       "vehicle.spin_rate=uniform(20rpm,120rpm)"], 0),
    **{f"simulate {name}": ("simulate", ["simulate", arg, "--model", "linear", "--duration", "200"], 0)
       for name, arg in (("paper_despin", "paper_despin"), ("paper_pointing", "paper_pointing"),
                         ("vehicle 1 (dual_passive, flex modes)", "{v1}"), ("vehicle 6 (digital loop)", "{v6}"),
                         ("a damper", "{damper}"), ("an unstable loop", "{unstable}"))},
    "simulate paper_pointing_no_notch, nonlinear": (
        "simulate", ["simulate", "paper_pointing_no_notch", "--model", "nonlinear", "--duration", "100"], 0),
    "tune paper_despin": ("tune", ["tune", "paper_despin", "--free", "controller.gain=0.2:2", "--maxiter", "4"], 0),
    "tune paper_despin, spin_rate range": (
        "tune", ["tune", "paper_despin", "--free", "controller.gain=0.2:2", "--maxiter", "2", "--constraint",
                 "spin_rate=60rpm:80rpm"], 0),
    "tune paper_despin, infeasible": (   # the JSON is printed, then the run fails (exit 2)
        "tune", ["tune", "paper_despin", "--free", "controller.gain=0.2:2", "--maxiter", "3", "--constraint",
                 "phase_margin>=170deg"], 2),
    "notch paper_pointing_no_notch": ("tune", ["notch", "paper_pointing_no_notch", "--band", "10Hz:14Hz"], 0),
    "reproduce": ("reproduce", ["reproduce"], 0),
}


@pytest.fixture(scope="module")
def output_validators():
    out = {}
    for name in OUTPUTS:
        s = _schema(name)
        jsonschema.Draft202012Validator.check_schema(s)
        out[name] = jsonschema.Draft202012Validator(s), jsonschema.Draft202012Validator(_closed(s))
    return out


@pytest.fixture(scope="module")
def cli_json(tmp_path_factory):
    """``run(name)``: the ``--json`` output of ``RUNS[name]`` (each run once per module; a copy)."""
    import contextlib
    import io

    from dualspin.cli import main

    folder = tmp_path_factory.mktemp("vehicles")
    paths = {}
    for name, make in VEHICLE_FILES.items():
        paths[name] = str(folder / f"{name}.toml")
        Path(paths[name]).write_text(config.to_toml(make()), "utf-8")
    cache: dict[str, dict] = {}

    def run(name: str) -> dict:
        if name not in cache:
            _, argv, status = RUNS[name]
            out = io.StringIO()
            with contextlib.redirect_stdout(out):
                assert main([a.format(**paths) for a in argv] + ["--json"]) == status, name
            cache[name] = json.loads(out.getvalue())
        return copy.deepcopy(cache[name])

    return run


@pytest.mark.parametrize("name", RUNS)
def test_cli_json_validates(name, cli_json, output_validators):
    schema, closed = output_validators[RUNS[name][0]]
    out = cli_json(name)
    assert _errors(schema, out) == []
    assert _errors(closed, out) == [], f"keys emitted that {RUNS[name][0]}.schema.json does not name"


def test_the_runs_reach_the_schemas_branches(cli_json):
    """The runs above reach the optional branches: exact and closed-form sweeps, boundaries with
    other keys, redrawn draws, a single-axis and a digital simulation, a diverging one, a worst
    case and a range constraint, an infeasible tune, a notch stage."""
    two = cli_json("sweep paper_pointing_no_notch, two keys")
    assert two["exact"] and any(b["at"] for b in two["boundaries"])
    assert not cli_json("sweep paper_despin")["exact"]
    assert any("nutation.gyrostat_condition_met" in p for p in cli_json("sweep vehicle 1 (dual_passive)")["points"])
    assert cli_json("sweep a damper")["points"][0]["nutation.energy_sink_tau_s"] is not None
    assert not cli_json("montecarlo paper_despin, closed form")["exact"]
    assert cli_json("montecarlo paper_pointing_no_notch")["rejected"]
    assert "flex_modes.0" in cli_json("montecarlo vehicle 1 (dual_passive)")["worst"]
    assert cli_json("simulate paper_pointing")["nutation_fit"] is None
    assert cli_json("simulate paper_pointing")["reference"]["root"] is None
    assert "sampled-data" in cli_json("simulate vehicle 6 (digital loop)")["model"]
    assert cli_json("simulate vehicle 1 (dual_passive, flex modes)")["flex_fits"]
    assert any("diverged" in w for w in cli_json("simulate an unstable loop")["warnings"])
    assert cli_json("simulate paper_pointing_no_notch, nonlinear")["model"].startswith("nonlinear")
    spin = cli_json("tune paper_despin, spin_rate range")
    assert spin["after"]["worst_case"] and any(set(c) == {"constraint"} for c in spin["constraints"])
    bad = cli_json("tune paper_despin, infeasible")
    assert not bad["feasible"] and bad["failed"] and any(c["met"] is False for c in bad["constraints"])
    n = cli_json("notch paper_pointing_no_notch")
    assert n["objective"] == "band" and n["notch"]["stage"]["type"] == n["stage"]["type"]
    assert any(r["simulated"] is None for r in cli_json("reproduce")["rows"])


def _set(*path, value=None, delete: bool = False):
    """An edit of an output: set (or delete) the item at ``path`` (keys and list indices)."""
    def edit(o):
        for key in path[:-1]:
            o = o[key]
        if delete:
            del o[path[-1]]
        else:
            o[path[-1]] = value
    return edit


PERCENTILES = ("1", "5", "50", "95", "99")
SWEEP, EXACT, TWO = "sweep paper_despin", "sweep paper_pointing --exact", "sweep paper_pointing_no_notch, two keys"
MC, SIM, TUNE = "montecarlo paper_despin", "simulate paper_despin", "tune paper_despin"
NOTCH = "notch paper_pointing_no_notch"
BROKEN_OUTPUTS = {   # case -> (run, edit)
    "sweep: a point without a column": (EXACT, _set("points", 0, "flex_modes.0.tau_exact_s", delete=True)),
    "sweep: a point without its mode's exact columns": (EXACT, _set("points", 0, "flex_modes.0.root_re", delete=True)),
    "sweep: an exact column without --exact": (SWEEP, _set("points", 0, "nutation.tau_exact_s", value=1.0)),
    "sweep: stable as a number": (SWEEP, _set("points", 0, "nutation.stable", value=1)),
    "sweep: a null damping ratio": (SWEEP, _set("points", 0, "nutation.damping_ratio_published", value=None)),
    "sweep: a varied key as a string": (SWEEP, _set("points", 0, "vehicle.spin_rate", value="70 rpm")),
    "sweep: an unknown varied key": (SWEEP, _set("keys", 0, value="vehicle.Izz")),
    "sweep: a boundary without its direction": (TWO, _set("boundaries", 0, "direction", delete=True)),
    "sweep: a boundary on a time constant": (TWO, _set("boundaries", 0, "result", value="flex_modes.0.tau_exact_s")),
    "sweep: no boundaries": (SWEEP, _set("boundaries", delete=True)),
    "montecarlo: p_unstable above 1": (MC, _set("p_unstable", "nutation", value=1.5)),
    "montecarlo: a normal dispersion with bounds": (
        MC, _set("dispersions", 0, value={"key": "vehicle.Ixz_payload", "distribution": "normal",
                                          "low": 1.0, "high": 2.0})),
    "montecarlo: a closed-form percentile of an exact run": (
        MC, _set("percentiles", "nutation.tau_closed_form_s", value=dict.fromkeys(PERCENTILES, 1.0))),
    "montecarlo: a percentile missing": (MC, _set("percentiles", "nutation.tau_exact_s", "99", delete=True)),
    "montecarlo: a worst sample without its net damping": (
        MC, _set("worst", "nutation", 0, "damping_ratio_net_exact", delete=True)),
    "montecarlo: no seed": (MC, _set("seed", delete=True)),
    "simulate: a dual-spin run without a nutation fit": (SIM, _set("nutation_fit", value=None)),
    "simulate: a fit without its warning": (SIM, _set("nutation_fit", "warning", delete=True)),
    "simulate: samples as a string": (SIM, _set("samples", value="1127")),
    "simulate: a root as a list": (SIM, _set("reference", "root", value=[-0.0076, 1.47])),
    "simulate: a single-axis body with a nutation fit": ("simulate paper_pointing", _set("tau_fit_s", value=131.0)),
    "simulate: a dual-spin analysis without its time constants": (SIM, _set("analysis", "tau_exact_s", delete=True)),
    "simulate: an unknown model": (SIM, _set("model", value="exact")),
    "tune: at_bound both": (TUNE, _set("free", "controller.gain", "at_bound", value="both")),
    "tune: a free key without its start": (TUNE, _set("free", "controller.gain", "start", delete=True)),
    "tune: no free key": (TUNE, _set("free", value={})),
    "tune: metrics without the phase margin": (TUNE, _set("after", "metrics", "phase_margin", delete=True)),
    "tune: a constraint without its limit": (TUNE, _set("constraints", 0, "limit", delete=True)),
    "tune: an unknown objective": (TUNE, _set("objective", value="damping")),
    "tune: feasible as a string": (TUNE, _set("feasible", value="yes")),
    "notch: the notch without its stage": (NOTCH, _set("stage", delete=True)),
    "notch: an unknown family": (NOTCH, _set("notch", "family", value="comb")),
    "notch: a pole without its damping ratio": (NOTCH, _set("stage", "poles_hz", 0, "damping_ratio", delete=True)),
    "notch: a tune objective": (NOTCH, _set("objective", value="flex")),
    "reproduce: an unknown example": ("reproduce", _set("rows", 0, "example", value="paper")),
    "reproduce: a number as a string": ("reproduce", _set("rows", 0, "paper", value="134")),
    "reproduce: no rows": ("reproduce", _set("rows", value=[])),
}


@pytest.mark.parametrize("case", BROKEN_OUTPUTS)
def test_a_broken_output_fails(case, cli_json, output_validators):
    run, edit = BROKEN_OUTPUTS[case]
    schema, _ = output_validators[RUNS[run][0]]
    out = cli_json(run)
    assert _errors(schema, out) == []
    edit(out)
    assert _errors(schema, out), f"{case}: the schema accepts it"


NEW_KEYS = {
    EXACT: _set("points", 0, "flex_modes.0.new_column", value=1.0),
    MC: _set("worst", "nutation", 0, "new", value=1.0),
    SIM: _set("reference", "new", value=1.0),
    TUNE: _set("before", "metrics", "new_metric", value=1.0),
    NOTCH: _set("notch", "new", value=1.0),
    "reproduce": _set("rows", 0, "new", value=""),
}


@pytest.mark.parametrize("run", NEW_KEYS)
def test_a_new_key_is_allowed_but_must_be_named(run, cli_json, output_validators):
    """Objects allow further keys (the outputs are extended); the closed copy the tests use
    fails until the schema names them."""
    schema, closed = output_validators[RUNS[run][0]]
    out = cli_json(run)
    NEW_KEYS[run](out)
    assert _errors(schema, out) == []
    assert _errors(closed, out)


def test_the_parameter_pattern_matches_every_variable_key():
    """The dotted keys of sweep, montecarlo and tune are those of dualspin.params, one pattern."""
    import re

    from dualspin.params import design_parameters

    defs = [_schema(n)["$defs"]["parameter"] for n in ("sweep", "montecarlo", "tune")]
    assert defs[0] == defs[1] == defs[2]
    assert defs[0]["pattern"] in _schema("sweep")["$defs"]["point"]["patternProperties"]
    assert defs[0]["pattern"] in _schema("montecarlo")["$defs"]["sample"]["patternProperties"]
    pattern = re.compile(defs[0]["pattern"])
    tf = random_config(0)
    tf["controller"]["stages"] = [
        {"type": "tf", "num": [1.0, 2.0], "den": [1.0, 3.0]}, {"type": "delay", "time": 0.01},
        {"type": "leadlag", "tau1": 2.0, "tau2": 0.5},
        {"type": "biquad", "omega_num": 3.0, "zeta_num": 0.1, "omega_den": 3.0, "zeta_den": 0.5}]
    designs = [config.load(n) for n in config.EXAMPLES] + [design_from_dict(d) for d in (*SPECIAL.values(), tf)]
    keys = {k for d in designs for k in design_parameters(d)}
    assert {"controller.stages.0.num.1", "damper.mass", "passive.time_constant"} <= keys
    assert [k for k in keys if not pattern.match(k)] == []
    for bad in ("vehicle.Izz", "controller.stages.0.type", "flex_modes.x.frequency", "damper.position", "controller"):
        assert not pattern.match(bad), bad


def test_the_sweep_schema_requires_each_modes_columns():
    """A sweep point requires, per mode, the columns of the results table: the closed forms always,
    the exact columns with --exact (the same lists for every flexible mode)."""
    from dualspin.sweep import evaluate

    dep = _schema("sweep")["$defs"]["point"]["dependentRequired"]
    d = design_from_dict(random_config(1))                      # dual-spin, passive damping, 3 flexible modes
    closed_form, exact = set(evaluate(d, {}, False, n=1)), set(evaluate(d, {}, True, n=1))
    optional = {"nutation.gyrostat_condition_met"}             # with passive damping only
    modes = ["nutation", "flex_modes.0", "flex_modes.1", "flex_modes.2"]
    assert {k.rsplit(".", 1)[0] for k in exact} == set(modes)
    for p in modes:
        own = {k for k in closed_form - optional if k.startswith(p + ".")}
        assert {f"{p}.stable", *dep[f"{p}.stable"]} == own, p
        assert {f"{p}.root_re", *dep[f"{p}.root_re"]} == {k for k in exact - closed_form if k.startswith(p + ".")}, p
    flex = [k for k in dep if k.startswith("flex_modes.") and k.endswith(".stable")]
    for k in flex:
        i = k.split(".")[1]
        for trigger in (f"flex_modes.{i}.stable", f"flex_modes.{i}.root_re"):
            assert dep[trigger] == [c.replace("flex_modes.0.", f"flex_modes.{i}.")
                                    for c in dep[trigger.replace(f".{i}.", ".0.")]]
