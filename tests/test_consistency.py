"""One model, one answer: every command reads the same rows of the one results table.

On 36 seeded random physical vehicles (:mod:`tests.vehicles`: dual-spin with and without
a passive damper or dedamper, single-axis bodies, sampled controllers, 0-3 flexible
modes), the same numbers must come out of every door:

* ``analyze`` in the library (``dualspin.analyze(...).to_dict()``) and ``analyze --json``
  on the command line, to 1e-9 relative (exactly for booleans and strings);
* a one-point ``sweep --exact --json`` (START = STOP = the design's own value of a key
  that changes from vehicle to vehicle) and analyze's flattened mode columns;
* a Monte Carlo whose only dispersion is a 1e-12 relative spread of the gain: every
  percentile and every worst sample equal analyze's value, ``p_unstable`` = 1 - stable;
* the report (``build_review`` + ``render_html``, on three vehicles): the review's
  analysis is analyze's, the page carries each verdict's advice and a STABLE/UNSTABLE
  headline and card colour that agree with ``verdict.stable``;
* ``tune``'s "before" evaluation: its objective is the number analyze prints;
* a long linear simulation (six dual-spin vehicles and three with a damper): the fitted
  nutation time constant agrees with analyze's exact net root within max(3 sigma, 1 %),
  and ``simulate``'s ``reference`` is that root.

Within analyze itself: ``verdict.stable`` is ``stable``; ``loop_effect`` is the sign of
``loop_rate_per_s``; ``loop.closed_loop_stable`` is consistent with every mode's net
root (each mode's root is a closed-loop eigenvalue, no two modes share one, and a loop
that is unstable with every mode stable has its unstable root outside the modes).

Vehicles with a ``[damper]`` (a degree of freedom of the linear analysis, new) are tested
apart, ``test_damper_*``, so their status shows on its own; they join the simulation check.
"""

from __future__ import annotations

import functools
import html
import json
import math
import re

import numpy as np
import pytest

import dualspin
from dualspin.cli import main
from dualspin.config import design_from_dict, to_toml
from dualspin.output import dumps
from dualspin.params import design_parameters

from .vehicles import damper_config, kind_of, random_config

N_VEHICLES = 36
REL = 1e-9                   # "the same number": two paths through one solver
MC_SPREAD = 1e-12            # relative width of the Monte Carlo's gain dispersion

NAMES = [f"v{i:02d}-{kind_of(i)}" for i in range(N_VEHICLES)]
DAMPER_NAMES = [f"damper{i}" for i in range(3)]
REPORT_NAMES = [NAMES[1], NAMES[12], NAMES[15]]     # dual-spin + passive + 3 modes; single-axis; sampled
SIM_CANDIDATES = [n for n in NAMES if n.endswith(("-dual", "-dual_passive"))][:6]

# analyze's per-mode columns that every sweep point and Monte Carlo must carry
SWEEP_COLUMNS = ("tau_published_s", "tau_closed_form_s", "tau_exact_s", "damping_ratio_exact",
                 "tau_net_closed_form_s", "tau_net_exact_s", "damping_ratio_net_exact", "net_root_re",
                 "loop_rate_per_s", "stable")
MC_COLUMNS = ("tau_exact_s", "damping_ratio_exact", "tau_net_exact_s", "damping_ratio_net_exact")


# --- vehicles, cached analyses, the command line ------------------------------------------------

def index(name: str) -> int:
    """The generator index of ``vNN-kind`` (NN) or ``damperK`` (1000 + K)."""
    return 1000 + int(name[len("damper"):]) if name.startswith("damper") else int(name[1:].split("-")[0])


def config(name: str) -> dict:
    i = index(name)
    return damper_config(i - 1000) if i >= 1000 else random_config(i)


@functools.lru_cache(maxsize=None)
def library(name: str):
    """(design, Analysis, analyze's dict) of vehicle ``name``, computed once."""
    d = design_from_dict(config(name))
    a = dualspin.analyze(d.vehicle, d.controller, d.name)
    return d, a, a.to_dict()


def modes(ad: dict) -> list[tuple[str, dict]]:
    """(flattened prefix, mode dict) of every mode of an analyze dict, in order."""
    out = [("nutation", ad["nutation"])] if ad["nutation"] else []
    return out + [(f"flex_modes.{i}", f) for i, f in enumerate(ad["flex_modes"])]


def as_json(x):
    """``x`` as the JSON contract writes it (non-finite numbers -> null)."""
    return json.loads(dumps(x))


@pytest.fixture(scope="module")
def toml_file(tmp_path_factory):
    folder = tmp_path_factory.mktemp("vehicles")

    @functools.lru_cache(maxsize=None)
    def write(name: str) -> str:
        path = folder / f"{name}.toml"
        path.write_text(to_toml(config(name)), encoding="utf-8")
        return str(path)
    return write


def cli_json(capsys, *argv) -> dict:
    """``dualspin ARGV`` in-process: exit status 0 and its stdout as JSON."""
    argv = [str(a) for a in argv]
    capsys.readouterr()
    rc = main(argv)
    out, err = capsys.readouterr()
    assert rc == 0, f"dualspin {' '.join(argv)} exited {rc}: {err.strip()}"
    return json.loads(out)


_SWEEPS: dict = {}


def sweep_key(name: str, d) -> str:
    """The key a vehicle's one-point sweep varies: a different one from vehicle to vehicle."""
    keys = sorted(design_parameters(d))
    return keys[(2 * index(name) + 1) % len(keys)] if index(name) < 1000 else "controller.gain"


def one_point_sweep(name: str, capsys, toml_file) -> tuple[str, float, dict]:
    """``dualspin sweep CONFIG --vary KEY=V:V:2 --exact --json`` at the design's own value V (cached)."""
    if name not in _SWEEPS:
        d, _, _ = library(name)
        key = sweep_key(name, d)
        value = design_parameters(d)[key]
        out = cli_json(capsys, "sweep", toml_file(name), "--vary", f"{key}={value!r}:{value!r}:2",
                       "--exact", "--json")
        _SWEEPS[name] = (key, value, out)
    return _SWEEPS[name]


def differences(x, y, where: str = "", rel: float = REL, out: list | None = None) -> list[str]:
    """Every place where the JSON-like values x and y differ: numbers beyond ``rel``, anything
    else (booleans, strings, null, keys, lengths) exactly."""
    out = [] if out is None else out
    if isinstance(x, dict) and isinstance(y, dict):
        if set(x) != set(y):
            out.append(f"{where}: keys only on the left {sorted(set(x) - set(y))}, "
                       f"only on the right {sorted(set(y) - set(x))}")
        for k in x.keys() & y.keys():
            differences(x[k], y[k], f"{where}.{k}" if where else str(k), rel, out)
    elif isinstance(x, list) and isinstance(y, list):
        if len(x) != len(y):
            out.append(f"{where}: {len(x)} items != {len(y)} items")
        for k, (a, b) in enumerate(zip(x, y)):
            differences(a, b, f"{where}[{k}]", rel, out)
    elif (isinstance(x, (int, float)) and isinstance(y, (int, float))
          and not isinstance(x, bool) and not isinstance(y, bool)):
        if not math.isclose(x, y, rel_tol=rel, abs_tol=0.0):
            out.append(f"{where}: {x!r} != {y!r} (relative difference {abs(x - y) / max(abs(x), abs(y)):.2e})")
    elif not (type(x) is type(y) and x == y):
        out.append(f"{where}: {x!r} != {y!r}")
    return out


def assert_same(x, y, what: str, rel: float = REL) -> None:
    diff = differences(x, y, rel=rel)
    assert not diff, f"{what}: {len(diff)} differences:\n  " + "\n  ".join(diff[:25])


# --- the generator ------------------------------------------------------------------------------

def test_the_generated_vehicles_are_physical_and_cover_the_space():
    """The 36 vehicles are physical (r < 0.2, triangle inequality, modal inertia <= 20 % of the
    payload's, nutation below half the Nyquist rate) and span every kind; most loops are stable,
    not all."""
    kinds, n_modes, passive, stable = {}, set(), set(), []
    for name in NAMES:
        c = config(name)
        v = c["vehicle"]
        kinds[kind_of(index(name))] = kinds.get(kind_of(index(name)), 0) + 1
        n_modes.add(len(c.get("flex_modes", [])))
        rho = sum(m["effective_inertia"] for m in c.get("flex_modes", [])) / v["Izz_payload"]
        assert rho <= 0.2 and all(0.5 <= m["frequency"] <= 20 and 0 <= m["zeta"] <= 0.01
                                  for m in c.get("flex_modes", []))
        if "Ixx" in v:
            assert v["Ixz_payload"] ** 2 / (v["Izz_payload"] * v["Ixx"]) < 0.2
            Iz = v["Izz_payload"] + v["Izz_rotor"]
            assert Iz <= v["Ixx"] + v["Iyy"] and v["Ixx"] <= v["Iyy"] + Iz and v["Iyy"] <= v["Ixx"] + Iz
            assert 20 <= v["spin_rate"] * 60 / (2 * math.pi) <= 120
        if "sample_time" in c["controller"]:
            d = design_from_dict(c)
            assert abs(d.vehicle.s_o) < 0.5 * math.pi / c["controller"]["sample_time"]
        if "passive" in c:
            passive.add(math.copysign(1, c["passive"]["time_constant"]))
        stable.append(library(name)[2]["loop"]["closed_loop_stable"])
    assert len(NAMES) >= 30 and set(kinds) == {"dual", "dual_passive", "single", "sampled"}
    assert min(kinds.values()) >= 4
    assert n_modes == {0, 1, 2, 3} and passive == {-1.0, 1.0}
    assert sum(stable) >= 2 * len(stable) // 3 and not all(stable)


# --- analyze: library and command line ------------------------------------------------------------

@pytest.mark.parametrize("name", NAMES)
def test_cli_analyze_json_is_the_library_analysis(name, capsys, toml_file):
    _, _, ad = library(name)
    cli = cli_json(capsys, "analyze", toml_file(name), "--json")
    assert_same(as_json(ad), cli, f"library analyze vs `dualspin analyze {name}.toml --json`")
    assert (cli["sampled"] is not None) == ("sample_time" in config(name)["controller"])


# --- analyze: the rows and verdicts agree with themselves ----------------------------------------

@pytest.mark.parametrize("name", NAMES)
def test_each_verdict_reads_its_own_row(name):
    _, _, ad = library(name)
    for prefix, m in modes(ad):
        v = m["verdict"]
        assert set(v) >= {"stable", "loop_effect", "limited_by", "advice"}
        assert v["stable"] is m["stable"], prefix
        coupling = m["r" if prefix == "nutation" else "rho"]
        assert coupling > 0, prefix                       # every generated mode is coupled
        rate = m["loop_rate_per_s"]
        expected = "damps" if rate > 0 else "drives" if rate < 0 else "none"
        assert v["loop_effect"] == expected, f"{prefix}: loop_rate_per_s {rate!r} but loop_effect {v['loop_effect']!r}"
        assert isinstance(v["limited_by"], str) and v["limited_by"]
        assert all(isinstance(x, str) and x for x in v["advice"])
        # stable is net: the sign of the net exact root, and the net time constant says the same
        s = complex(m["net_root_re"], m["net_root_im"])
        assert m["stable"] == (s.real < -1e-12 * abs(s)), prefix
        assert m["tau_net_exact_s"] == pytest.approx(-1 / s.real, rel=1e-12), prefix
        assert m["damping_ratio_net_exact"] == pytest.approx(-s.real / abs(s), rel=1e-12), prefix
        assert m["stable"] == (m["tau_net_exact_s"] > 0), prefix
        assert m["net_root"] == {"re": s.real, "im": s.imag}


@pytest.mark.parametrize("name", NAMES)
def test_closed_loop_stable_agrees_with_every_mode(name):
    """closed_loop_stable is "every closed-loop root (net) strictly in the left half plane":
    True implies every mode stable and max_real_part < 0; an unstable mode implies False; False
    with every mode stable means the unstable root is a root of no mode (the loop's own)."""
    _, a, ad = library(name)
    lp = ad["loop"]
    lam = np.asarray(a.loop.eigenvalues, complex)
    assert lp["n_roots"] == lam.size
    assert lp["max_real_part"] == float(np.max(lam.real))
    unstable_roots = lam[lam.real >= -1e-12 * np.maximum(np.abs(lam), 1e-12)]
    assert lp["closed_loop_stable"] == (unstable_roots.size == 0)
    ms = modes(ad)
    roots = {p: complex(m["net_root_re"], m["net_root_im"]) for p, m in ms}
    if lp["closed_loop_stable"]:
        assert all(m["stable"] for _, m in ms)
        assert lp["max_real_part"] < 0
    else:
        assert lp["max_real_part"] >= -1e-12 * float(np.max(np.abs(lam)))
        for p, m in ms:
            if not m["stable"]:        # an unstable mode's root is one of the unstable closed-loop roots
                assert np.min(np.abs(unstable_roots - roots[p])) <= 1e-6 * abs(roots[p]), p
        if all(m["stable"] for _, m in ms):
            for u in unstable_roots:  # the unstable root belongs to no mode
                assert all(min(abs(u - s), abs(u - s.conjugate())) > 1e-6 * abs(u) for s in roots.values()), \
                    f"closed loop unstable at {u} although every mode is stable"
    for p, s in roots.items():
        assert s.real <= lp["max_real_part"] + 1e-12 * abs(s), p


@pytest.mark.parametrize("name", NAMES)
def test_each_mode_owns_a_distinct_closed_loop_root(name):
    """Each mode's net root is an eigenvalue of the net closed loop and no two modes claim the
    same one: otherwise a mode is reported twice (and another root by no mode). v27 has the
    nutation (8.58 rad/s uncoupled) and a 1.46 Hz mode (9.19 rad/s) close together."""
    _, a, ad = library(name)
    lam = np.asarray(a.loop.eigenvalues, complex)
    roots = [(p, complex(m["net_root_re"], m["net_root_im"])) for p, m in modes(ad)]
    for p, s in roots:
        assert np.min(np.abs(lam - s)) <= 1e-6 * abs(s), f"{p}: root {s} is not a closed-loop eigenvalue"
    for j, (p, s) in enumerate(roots):
        for q, z in roots[:j]:
            assert abs(s - z) > 1e-6 * abs(s), (
                f"{q} and {p} report the same closed-loop root {s} (tau_net_exact_s {-1 / s.real:.6g} s); "
                f"closed-loop roots near it: {np.sort_complex(lam[np.abs(lam - s) < 0.2 * abs(s)]).tolist()}")


@pytest.mark.parametrize("name", [n for n in NAMES if n.endswith("sampled")])
def test_sampled_section_agrees_with_itself(name):
    _, _, ad = library(name)
    smp = ad["sampled"]
    assert [m["name"] for m in smp["modes"]] == [p for p, _ in modes(ad)]
    for m in smp["modes"]:
        s = complex(m["root"]["re"], m["root"]["im"])
        assert m["tau_exact_s"] == pytest.approx(-1 / s.real, rel=1e-12)
        assert m["stable"] == (m["tau_net_exact_s"] > 0)
    if smp["closed_loop_stable"]:
        assert all(m["stable"] for m in smp["modes"])
    if not all(m["stable"] for m in smp["modes"]):
        assert not smp["closed_loop_stable"]
    assert smp["nyquist_rad_s"] == pytest.approx(math.pi / smp["sample_time_s"], rel=1e-15)


# --- sweep: a one-point sweep is analyze ---------------------------------------------------------

@pytest.mark.parametrize("name", NAMES)
def test_one_point_sweep_is_analyze(name, capsys, toml_file):
    _, _, ad = library(name)
    key, value, sw = one_point_sweep(name, capsys, toml_file)
    assert sw["keys"] == [key]
    assert len(sw["points"]) == 2 and sw["boundaries"] == []
    ms = modes(ad)
    for point in sw["points"]:
        assert point[key] == value
        prefixes = {k.rsplit(".", 1)[0] for k in point if k != key}
        assert prefixes == {p for p, _ in ms}, f"sweep modes {sorted(prefixes)}"
        compared = 0
        for p, m in ms:
            mj = as_json(m)
            for col in SWEEP_COLUMNS:
                assert f"{p}.{col}" in point, f"{p}.{col} missing from the sweep point"
            for k in point:        # the sweep has no column analyze lacks
                if k != key and k.rsplit(".", 1)[0] == p:
                    assert k[len(p) + 1:] in mj, f"sweep column {k} is not in analyze's {p}"
            for col, x in mj.items():
                if isinstance(x, (int, float)) and f"{p}.{col}" in point:   # numbers and booleans
                    assert_same(x, point[f"{p}.{col}"], f"analyze {p}.{col} vs the sweep at {key} = {value!r}")
                    compared += 1
        assert compared >= len(SWEEP_COLUMNS) * len(ms)


def test_a_column_analyze_reports_as_null_is_null_in_the_sweep(capsys, toml_file):
    """Where analyze says a column does not apply (null), the sweep's same column must not hold a
    number or a boolean (over every vehicle)."""
    found = []
    for name in NAMES:
        _, _, ad = library(name)
        key, value, sw = one_point_sweep(name, capsys, toml_file)
        point = sw["points"][0]
        for p, m in modes(ad):
            for col, x in m.items():
                if x is None and point.get(f"{p}.{col}") is not None:
                    found.append(f"{name}: analyze {p}.{col} = null, sweep {p}.{col} = {point[f'{p}.{col}']!r}")
    assert not found, f"{len(found)} columns differ:\n  " + "\n  ".join(found[:12])


# --- Monte Carlo: a zero-width dispersion is analyze ---------------------------------------------

@pytest.mark.parametrize("name", NAMES)
def test_zero_width_montecarlo_is_analyze(name, capsys, toml_file):
    d, _, ad = library(name)
    g = design_parameters(d)["controller.gain"]
    hi = g * (1 + MC_SPREAD)
    mc = cli_json(capsys, "montecarlo", toml_file(name), "--samples", 3, "--seed", index(name),
                  "--disperse", f"controller.gain=uniform({g!r},{hi!r})", "--json")
    assert mc["samples"] == 3
    ms = modes(ad)
    assert set(mc["p_unstable"]) == {p for p, _ in ms}
    assert set(mc["worst"]) == {p for p, _ in ms}
    for p, m in ms:
        mj = as_json(m)
        assert mc["p_unstable"][p] == (0.0 if m["stable"] else 1.0), f"{p}: stable {m['stable']}"
        for col in MC_COLUMNS:
            q = mc["percentiles"][f"{p}.{col}"]
            assert q, f"no percentiles for {p}.{col}"
            for pct, x in q.items():
                assert_same(x, mj[col], f"percentile {pct} of {p}.{col} vs analyze")
        assert len(mc["worst"][p]) == 3
        for w in mc["worst"][p]:
            assert g <= w["controller.gain"] <= hi
            assert_same(w["damping_ratio_net_exact"], mj["damping_ratio_net_exact"], f"worst {p} net damping")
            assert_same(w["damping_ratio_exact"], mj["damping_ratio_exact"], f"worst {p} loop-only damping")


# --- tune's "before" ----------------------------------------------------------------------------

@pytest.mark.parametrize("name", NAMES)
def test_tune_before_objective_is_the_analyzed_damping(name):
    """``evaluate`` at the design's own gain: 'all' is -min over modes of damping_ratio_net_exact,
    'flex' the same over the flexible modes, 'nutation' the nutation's net root real part (the
    quantity whose minimum is the fastest tau_net); no constraints: feasible iff closed-loop stable."""
    from dualspin.design import evaluate, parse_free

    d, _, ad = library(name)
    g = design_parameters(d)["controller.gain"]
    free = [parse_free(d, f"controller.gain={g / 2!r}:{2 * g!r}")]
    ms = modes(ad)
    expected = {"all": -min(m["damping_ratio_net_exact"] for _, m in ms)}
    flex = [m for p, m in ms if p != "nutation"]
    if flex:
        expected["flex"] = -min(m["damping_ratio_net_exact"] for m in flex)
    if ad["nutation"]:
        expected["nutation"] = ad["nutation"]["net_root_re"]
    for objective, want in expected.items():
        ev = evaluate(d, free, np.array([[g]]), objective, [])
        assert float(ev.objective[0]) == pytest.approx(want, rel=REL), objective
        assert (float(ev.violation[0]) == 0.0) == ad["loop"]["closed_loop_stable"]


def test_tune_before_margins_are_the_analyzed_margins():
    """tune's "before" loop metrics, by the definitions of docs/reference.md, against analyze's ``loop``
    (with a digital controller its ``sampled.loop``, the loop tune constrains):
    ``gain_margin_up/down`` = ``gain_margin_up_db/down_db``, ``gain_margin`` = the smaller of the two,
    ``phase_margin`` = the smallest |phase margin| over ``phase_margins_deg``, ``crossover`` =
    ``crossover_rad_s`` (over every vehicle)."""
    from dualspin.design import evaluate, parse_free

    found = []
    for name in NAMES:
        d, _, ad = library(name)
        g = design_parameters(d)["controller.gain"]
        ev = evaluate(d, [parse_free(d, f"controller.gain={g / 2!r}:{2 * g!r}")], np.array([[g]]), "all", [])
        lp = ad["sampled"]["loop"] if ad.get("sampled") else ad["loop"]
        want = {"gain_margin_up": lp["gain_margin_up_db"], "gain_margin_down": lp["gain_margin_down_db"],
                "gain_margin": min(lp["gain_margin_up_db"], lp["gain_margin_down_db"]),
                "phase_margin": min(abs(x) for x in lp["phase_margins_deg"]), "crossover": lp["crossover_rad_s"]}
        for k, y in want.items():
            x = float(ev.metrics[k][0])
            y = math.nan if y is None else y
            if not (math.isclose(x, y, rel_tol=REL) or (math.isnan(x) and math.isnan(y))):   # nan: unstable
                found.append(f"{name}: tune {k} {x!r} vs analyze {y!r} ({x - y:+.2e})")
    assert not found, f"{len(found)} margins differ:\n  " + "\n  ".join(found[:12])


# --- the report ---------------------------------------------------------------------------------

def _table(page: str, header: str) -> tuple[list[str], dict[str, list[str]]]:
    """The report's table whose header row has the column ``header``: its column names and
    its rows (raw cell HTML) keyed by the first cell."""
    for t in re.findall(r"<table>(.*?)</table>", page, re.S):
        heads = [html.unescape(h) for h in re.findall(r"<th[^>]*>(.*?)</th>", t)]
        if header in heads:
            body = t.split("</thead>")[1]
            rows = [re.findall(r"<td[^>]*>(.*?)</td>", r) for r in re.findall(r"<tr>(.*?)</tr>", body)]
            return heads, {html.unescape(r[0]): r for r in rows}
    raise AssertionError(f"no table with a column {header!r}")


def _cell(x, fmt: str, unit: str) -> str:
    """A number as the report prints it (bool: yes / no; non-finite: a dash or infinity)."""
    if isinstance(x, bool):
        return "yes" if x else "<b>no</b>"
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "&ndash;"
    if math.isinf(x):
        return "&infin;" if x > 0 else "&minus;&infin;"
    return html.escape(fmt.format(x) + f" {unit}".rstrip())


@pytest.mark.parametrize("name", REPORT_NAMES)
def test_report_reads_the_analyze_rows(name):
    from dualspin.report import render_html
    from dualspin.review import build_review

    d, _, ad = library(name)
    review = build_review(d)
    assert_same(as_json(review.analysis.to_dict()), as_json(ad), "the review's analysis vs analyze")
    ms = modes(ad)
    assert len(review.verdicts) == len(ms)
    page = render_html(review)
    for (label, md), (p, m) in zip(review.verdicts, ms):
        assert_same(as_json(md), as_json(m), f"the review's {label!r} vs analyze's {p}")
        stable = m["verdict"]["stable"]
        card = re.search(r"<div class='card (ok|bad)'><h3>" + re.escape(html.escape(label))
                         + r": (STABLE|UNSTABLE)\b", page)
        assert card, f"no verdict card for {label!r}"
        assert card.groups() == (("ok", "STABLE") if stable else ("bad", "UNSTABLE")), (label, stable)
        for advice in m["verdict"]["advice"]:
            assert html.escape(advice) in page, f"{label}: advice missing from the page: {advice!r}"
        heads, rows = _table(page, "tau net exact")
        row = rows["Nutation" if p == "nutation" else f"Mode {p.split('.')[1]} ({m['frequency_hz']:.5g} Hz)"]
        want = {"tau exact": _cell(m["tau_exact_s"], "{:.5g}", "s"),
                "tau net exact": _cell(m["tau_net_exact_s"], "{:.5g}", "s"),
                "zeta net exact": _cell(100 * m["damping_ratio_net_exact"], "{:.4f}", "%"),
                "loop": m["verdict"]["loop_effect"], "stable (net)": _cell(m["stable"], "", "")}
        assert {k: row[heads.index(k)] for k in want} == want, label
    if ad["sampled"]:
        heads, rows = _table(page, "tau net exact, z-domain")
        for sm in ad["sampled"]["modes"]:
            want = {"tau exact, z-domain": _cell(sm["tau_exact_s"], "{:.5g}", "s"),
                    "tau net exact, z-domain": _cell(sm["tau_net_exact_s"], "{:.5g}", "s"),
                    "stable (net)": _cell(sm["stable"], "", "")}
            assert {k: rows[sm["name"]][heads.index(k)] for k in want} == want, sm["name"]
    whole = re.search(r"<div class='card (ok|bad)'><h3>Whole closed loop", page)
    assert whole and whole.group(1) == ("ok" if ad["loop"]["closed_loop_stable"] else "bad")


# --- a long linear simulation -------------------------------------------------------------------

@pytest.mark.parametrize("name", SIM_CANDIDATES + DAMPER_NAMES)
def test_linear_simulation_fits_the_exact_net_nutation_root(name, capsys, toml_file):
    """The envelope fit of a linear transient 5 |tau| long against analyze's tau_net_exact_s:
    within max(3 sigma, 1 %). Skipped for |tau| > 5000 s, and when another closed-loop root
    grows (the transient is then not a nutation decay)."""
    from dualspin.simulate import SimOptions, simulate

    d, _, ad = library(name)
    tau = ad["nutation"]["tau_net_exact_s"]
    if abs(tau) > 5000:
        pytest.skip(f"|tau_net_exact_s| = {abs(tau):.4g} s > 5000 s")
    if not ad["loop"]["closed_loop_stable"]:
        pytest.skip("another closed-loop root grows: the transient is not a nutation decay")
    duration = 5 * abs(tau)
    r = simulate(d, SimOptions(model="linear", duration=duration))
    sd = r.to_dict()
    assert sd["tau_fit_s"] is not None, "no nutation fit"
    sigma = sd["nutation_fit"]["tau_sigma_s"]
    assert sd["nutation_fit"]["tau_s"] == sd["tau_fit_s"] == r.tau_fit
    err = abs(sd["tau_fit_s"] - tau)
    assert err <= max(3 * sigma, 0.01 * abs(tau)), (
        f"fitted tau {sd['tau_fit_s']:.6g} +- {sigma:.2g} s vs exact net {tau:.6g} s "
        f"({err / sigma if sigma else math.inf:.1f} sigma, {err / abs(tau):.1%}); "
        f"fit warning: {sd['nutation_fit'].get('warning')}")
    # docs/reference.md: ``reference`` is the exact root of the model simulated, i.e. analyze's
    assert sd["reference"]["tau_s"] == pytest.approx(tau, rel=REL)
    cli = cli_json(capsys, "simulate", toml_file(name), "--model", "linear", "--duration", repr(duration), "--json")
    assert cli["tau_fit_s"] == pytest.approx(sd["tau_fit_s"], rel=REL)
    assert cli["reference"]["tau_s"] == pytest.approx(tau, rel=REL)
    assert cli["analysis"]["tau_net_exact_s"] == pytest.approx(tau, rel=REL)
    assert cli["analysis"]["tau_exact_s"] == pytest.approx(ad["nutation"]["tau_exact_s"], rel=REL)


# found by running the check above on 150 more seeds (and 40 damper vehicles): another closed-loop
# root within the fit's filter band of the nutation (a lightly damped flexible mode 0.05-0.1 rad/s
# away from a strongly damped nutation; a damper mode 0.06-0.13 rad/s away); the extrema fit quoted
# 4.80 +- 0.50 s for 1.127 s on v99, the per-mode fit must land within its stated error
FIT_CLOSE_COMPONENT = ["v99-dual", "damper5", "damper19"]


@pytest.mark.parametrize("name", FIT_CLOSE_COMPONENT)
def test_fit_uncertainty_covers_its_error_with_a_close_component(name, capsys, toml_file):
    test_linear_simulation_fits_the_exact_net_nutation_root(name, capsys, toml_file)


# --- vehicles with a damper (a new degree of freedom of the linear analysis) --------------------

@pytest.mark.parametrize("name", DAMPER_NAMES)
def test_damper_vehicle_every_command_agrees(name, capsys, toml_file):
    """The same checks as above on a vehicle with a payload ``[damper]``: library and command-line
    analyze, a one-point sweep, a zero-width Monte Carlo, verdicts and the closed loop."""
    test_cli_analyze_json_is_the_library_analysis(name, capsys, toml_file)
    test_each_verdict_reads_its_own_row(name)
    test_closed_loop_stable_agrees_with_every_mode(name)
    test_each_mode_owns_a_distinct_closed_loop_root(name)
    test_one_point_sweep_is_analyze(name, capsys, toml_file)
    test_zero_width_montecarlo_is_analyze(name, capsys, toml_file)


@pytest.mark.parametrize("name", DAMPER_NAMES)
def test_damper_enters_the_net_nutation_root(name):
    """docs/reference.md: dampers enter the linear analysis as degrees of freedom, so the net nutation
    root of a vehicle with a damper differs from the same vehicle's without it, the closed loop has
    the damper's two extra states, and ``nutation.energy_sink`` is reported."""
    _, a, ad = library(name)
    bare = {k: v for k, v in config(name).items() if k != "damper"}
    d0 = design_from_dict(bare)
    n0 = dualspin.analyze(d0.vehicle, d0.controller).to_dict()["nutation"]
    n = ad["nutation"]
    assert abs(n["net_root_re"] - n0["net_root_re"]) > 1e-6 * math.hypot(n0["net_root_re"], n0["net_root_im"])
    assert a.loop.eigenvalues.size > dualspin.analyze(d0.vehicle, d0.controller).loop.eigenvalues.size
    assert "energy_sink" in n
