"""Automatic tuning and notch design (issue: design tools beyond the paper)."""

from __future__ import annotations

import subprocess
import sys
import time
import tomllib

import numpy as np
import pytest

from dualspin import analyze, load, load_example
from dualspin.config import design_from_dict, set_path, to_toml
from dualspin.design import parse_constraint, parse_free, stable_bands
from dualspin.margins import rigid_loop_margins


def _cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "dualspin.cli", *args], capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope="module")
def detuned(tmp_path_factory):
    """Example 1 with tau = 1 s and Kp = 0.3 ft lbf/deg (the issue's starting point)."""
    d = load_example("paper_despin")
    raw = set_path(set_path(d.raw, "controller.stages.0.tau", "1 s"), "controller.gain", "0.3 ft*lbf/deg")
    p = tmp_path_factory.mktemp("tune") / "detuned.toml"
    p.write_text(to_toml(raw))
    return p


def test_toml_writer_round_trips_every_example(tmp_path):
    for name in ("paper_despin", "paper_pointing", "paper_pointing_no_notch"):
        d = load_example(name)
        back = tomllib.loads(to_toml(d.raw))
        assert back == d.raw
        a, b = analyze(d.vehicle, d.controller), analyze(*(lambda x: (x.vehicle, x.controller))(design_from_dict(back)))
        assert a.to_dict()["loop"] == b.to_dict()["loop"]


def test_tune_beats_the_paper_under_a_phase_margin_constraint(detuned, tmp_path):
    out = tmp_path / "tuned.toml"
    t0 = time.perf_counter()
    p = _cli("tune", str(detuned), "--free", "controller.gain=0.1:3", "--free", "controller.stages.0.tau=0.3:10",
             "--objective", "nutation", "--constraint", "phase_margin>=30deg", "-o", str(out))
    elapsed = time.perf_counter() - t0
    assert p.returncode == 0, p.stderr
    assert elapsed < 60
    assert "before" in p.stdout and "after" in p.stdout
    d = load(out)                                         # a valid config that analyze loads
    a = analyze(d.vehicle, d.controller).to_dict()
    assert a["nutation"]["tau_exact_s"] <= 134.0          # at least as good as the paper's design
    assert a["loop"]["phase_margin_deg"] >= 30.0           # exact margins, not the tuner's grid
    assert a["loop"]["closed_loop_stable"]
    before = load(detuned)
    assert a["nutation"]["tau_exact_s"] < analyze(before.vehicle, before.controller).nutation.tau_exact


def test_notch_makes_the_mode_stable_over_the_band(tmp_path):
    out = tmp_path / "notched.toml"
    p = _cli("notch", "paper_pointing_no_notch", "--band", "10Hz:30Hz", "-o", str(out))
    assert p.returncode == 0, p.stderr
    d = load(out)
    assert d.controller.stages[-1].type == "biquad"
    assert rigid_loop_margins(d.vehicle.Izz_payload, d.controller).phase_margin_deg >= 30.0
    for f in np.linspace(10.0, 30.0, 41):                 # independent check with analyze at 41 frequencies
        dd = design_from_dict(set_path(d.raw, "flex_modes.0.frequency", f"{f} Hz"))
        a = analyze(dd.vehicle, dd.controller)
        assert a.flex_modes[0].stable, f
        assert a.loop.closed_loop_stable
    before = stable_bands(load_example("paper_pointing_no_notch"), 0, 1.0, 100.0)
    assert before[0][1] < 15.547                          # the basic loop was unstable at the nominal mode
    assert "before" in p.stdout and "after" in p.stdout


@pytest.mark.parametrize("args,key", [
    (["--free", "controller.bogus=1:2"], "controller.bogus"),
    (["--free", "controller.stages.0.type=1:2"], "controller.stages.0.type"),
    (["--free", "controller.gain=3:1"], "controller.gain"),
    (["--free", "controller.gain"], "--free"),
    (["--free", "controller.gain=0.1:3", "--constraint", "phase_margin>30deg"], "--constraint"),
    (["--free", "controller.gain=0.1:3", "--constraint", "wobble>=3"], "--constraint"),
    (["--free", "controller.gain=0.1:3", "--constraint", "stable_band=10Hz:40Hz"], "--constraint"),
    (["--free", "controller.gain=0.1:3", "--objective", "flex"], "--objective"),
])
def test_tune_bad_input_is_one_line(detuned, args, key):
    p = _cli("tune", str(detuned), *args)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and key in lines[0] and "Traceback" not in p.stderr


def test_infeasible_constraints_report_the_best_found(detuned, tmp_path):
    out = tmp_path / "never.toml"
    p = _cli("tune", str(detuned), "--free", "controller.gain=0.1:3", "--constraint", "phase_margin>=85deg",
             "--constraint", "crossover>=3rad/s", "--maxiter", "15", "-o", str(out))
    assert p.returncode == 2
    assert "after" in p.stdout                             # the best found is printed
    err = p.stderr.strip().splitlines()
    assert len(err) == 1 and "phase_margin" in err[0] or "crossover" in err[0]
    assert not out.exists()


def test_constraint_parsing():
    assert parse_constraint("phase_margin>=30deg").value == pytest.approx(30.0)
    assert parse_constraint("phase_margin>=0.5rad").value == pytest.approx(28.6478897565)
    assert parse_constraint("gain_margin>=6dB").value == 6.0
    c = parse_constraint("crossover<=2rad/s")
    assert (c.op, c.value) == ("<=", 2.0)
    b = parse_constraint("stable_band=10Hz:40Hz")
    assert (b.lo, b.hi) == (10.0, 40.0)
    s = parse_constraint("spin_rate=60rpm:80rpm")
    assert s.lo == pytest.approx(2 * np.pi) and s.hi == pytest.approx(80 * 2 * np.pi / 60)


def test_bare_gain_range_is_in_the_unit_of_the_file():
    d = load_example("paper_despin")
    f = parse_free(d, "controller.gain=0.1:3")
    ftlbf_per_deg = 1.3558179483314004 * 180 / np.pi
    assert f.lo == pytest.approx(0.1 * ftlbf_per_deg) and f.hi == pytest.approx(3 * ftlbf_per_deg)
    g = parse_free(d, "controller.gain=10N*m/rad:20N*m/rad")
    assert (g.lo, g.hi) == (10.0, 20.0)


def test_tune_robust_over_a_spin_rate_range():
    """spin_rate=60rpm:80rpm: the reported objective is the worst case over the range."""
    from dualspin.design import tune
    d = load_example("paper_despin")
    free = [parse_free(d, "controller.gain=0.2:2")]
    cons = [parse_constraint("spin_rate=60rpm:80rpm"), parse_constraint("phase_margin>=30deg")]
    r = tune(d, free, "nutation", cons, maxiter=15)
    assert r.feasible
    tuned = design_from_dict(r.raw)
    taus = [analyze(x.vehicle, x.controller).nutation.tau_exact for x in
            (design_from_dict(set_path(tuned.raw, "vehicle.spin_rate", f"{w} rpm")) for w in (60, 65, 70, 75, 80))]
    worst = -1 / float(r.after.objective[0])
    assert worst == pytest.approx(max(taus), rel=1e-6)
    # and it is no worse than the untuned design's worst case over the same range
    assert worst <= -1 / float(r.before.objective[0]) + 1e-9
