"""Automatic tuning and notch design (issue: design tools beyond the paper)."""

from __future__ import annotations

import time
import tomllib

import numpy as np
import pytest

from dualspin import analyze, load, load_example
from dualspin.config import design_from_dict, set_path, to_toml
from dualspin.design import parse_constraint, parse_free, stable_bands
from dualspin.margins import rigid_loop_margins

from . import forkcli
from .conftest import without_progress


def _cli(*args, timeout=300, fresh=False):
    return forkcli.run(args, timeout=timeout, fresh=fresh)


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


def test_tune_keeps_the_default_crossover_limit(detuned, tmp_path):
    """Without a crossover constraint the crossover stays at most 0.5 x the nutation frequency (the
    paper's own design, at 0.74 x, lies beyond it), checked by analyze on the written file."""
    out = tmp_path / "tuned.toml"
    p = _cli("tune", str(detuned), "--free", "controller.gain=0.1:3", "--free", "controller.stages.0.tau=0.3:10",
             "--constraint", "phase_margin>=30deg", "--maxiter", "20", "-o", str(out))
    assert p.returncode == 0, p.stderr
    assert "crossover<=" in p.stdout
    d = load(out)
    a = analyze(d.vehicle, d.controller).to_dict()
    assert max(a["loop"]["crossovers_rad_s"]) <= 0.5 * a["nutation"]["root_frequency_rad_s"] * (1 + 1e-6)
    assert a["loop"]["phase_margin_deg"] >= 30.0


def test_tune_beats_the_paper_under_a_phase_margin_constraint(detuned, tmp_path):
    out = tmp_path / "tuned.toml"
    t0 = time.perf_counter()           # the bound, 60 s, is 10 times the run's: it holds beside the other worker
    p = _cli("tune", str(detuned), "--free", "controller.gain=0.1:3", "--free", "controller.stages.0.tau=0.3:10",
             "--objective", "nutation", "--constraint", "phase_margin>=30deg", "--constraint", "crossover<=1.2rad/s",
             "-o", str(out), fresh=True)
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


@pytest.mark.xdist_group("cli-shared")
def test_notch_makes_the_mode_stable_over_the_band(shared_cli):
    """The paper's own stage for example 2 is a lead biquad adding (160/80)^2 = 12 dB above the band;
    the leadlag family, allowed those 12 dB, damps the mode over 10-30 Hz."""
    # the README's notch command, one run for both (tests/test_readme.py)
    p = shared_cli("notch", "paper_pointing_no_notch", "--band", "10Hz:30Hz", "--family", "leadlag", "--max-hf-gain",
                   "12", "-o", "{out}/out/notched.toml")
    out = p.out / "out" / "notched.toml"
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
    # the one error line, after any progress lines (shown when the search is slow, e.g. under load)
    err = without_progress(p.stderr).strip().splitlines()
    assert len(err) == 1 and ("phase_margin" in err[0] or "crossover" in err[0]), p.stderr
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
    cons = [parse_constraint("spin_rate=60rpm:80rpm"), parse_constraint("phase_margin>=30deg"),
            parse_constraint("crossover<=1.2rad/s")]        # the paper's design (1.10 rad/s) is allowed
    r = tune(d, free, "nutation", cons, maxiter=15)
    assert r.feasible
    tuned = design_from_dict(r.raw)
    taus = [analyze(x.vehicle, x.controller).nutation.tau_exact for x in
            (design_from_dict(set_path(tuned.raw, "vehicle.spin_rate", f"{w} rpm")) for w in (60, 65, 70, 75, 80))]
    worst = -1 / float(r.after.objective[0])
    assert worst == pytest.approx(max(taus), rel=1e-6)
    # and it is no worse than the untuned design's worst case over the same range
    assert worst <= -1 / float(r.before.objective[0]) + 1e-9


# --- loop constraints: the definitions of dualspin.core.margins ---------------------------------------

def _evaluate(d, constraints):
    from dualspin.design import evaluate
    free = [parse_free(d, "controller.gain=1N*m/rad:1e6N*m/rad")]
    return evaluate(d, free, np.array([[d.controller.gain]]), "nutation", [parse_constraint(c) for c in constraints])


@pytest.mark.parametrize("down,up,meets", [(20.0, 25.0, True), (41.0, 4.0, False)])
def test_gain_margin_constraint_means_up_and_down(down, up, meets):
    """gain_margin>=6dB: stable for every gain change within +-6 dB. The conditionally stable loop with
    20 dB down and 25 dB up meets it (python-control's single number, the phase crossover closest to
    0 dB, reads -20 dB for it); the same loop 21 dB hotter (4 dB up, 41 dB down) does not."""
    from .test_margins import conditional_design
    d = conditional_design(down, up)
    free_run = _evaluate(d, [])
    assert free_run.violation[0] == 0                      # the coupled loop is stable: any violation is the margin's
    ev = _evaluate(d, ["gain_margin>=6dB"])
    assert ev.metrics["gain_margin_up"][0] == pytest.approx(up, abs=1e-2)
    assert ev.metrics["gain_margin_down"][0] == pytest.approx(down, abs=1e-2)
    assert ev.metrics["gain_margin"][0] == pytest.approx(min(up, down), abs=1e-2)
    assert (ev.violation[0] == 0) == meets
    lp = analyze(d.vehicle, d.controller).to_dict()["loop"]     # analyze reports the same margins
    assert (lp["gain_margin_up_db"], lp["gain_margin_down_db"]) == pytest.approx((up, down), abs=1e-9)
    assert lp["gain_margin_db"] == pytest.approx(-20.0 if meets else 4.0, abs=1e-9)


def test_phase_margin_constraint_checks_every_crossover():
    """Example 1 with a resonant biquad (6 rad/s, zeta 0.02): gain crossovers at 1.13, 5.60 and 6.28
    rad/s with phase margins +50.3, -32.1 and +176.6 deg. The main crossover alone would meet 40 deg;
    the loop does not: a phase change of 32.1 deg at 5.60 rad/s destabilises it."""
    d = load_example("paper_despin")
    stages = list(d.raw["controller"]["stages"]) + [
        {"type": "biquad", "omega_num": 9.0, "zeta_num": 0.5, "omega_den": 6.0, "zeta_den": 0.02}]
    d = design_from_dict(set_path(d.raw, "controller.stages", stages))
    m = rigid_loop_margins(d.vehicle.Izz_payload, d.controller)
    assert len(m.crossovers_rad_s) == 3 and m.phase_margins_deg[0] > 40
    free_run = _evaluate(d, [])
    assert free_run.violation[0] == 0
    assert free_run.metrics["phase_margin"][0] == pytest.approx(m.min_phase_margin_deg, abs=5e-2)
    assert m.min_phase_margin_deg == pytest.approx(32.096, abs=1e-3)
    assert _evaluate(d, ["phase_margin>=30deg"]).violation[0] == 0
    assert _evaluate(d, ["phase_margin>=40deg"]).violation[0] > 0


def test_an_unstable_rigid_loop_meets_no_margin_constraint():
    """Example 1 with a 10 s delay: the rigid loop is unstable, so neither margin constraint holds
    (the wrapped phase at the crossover, +135.6 deg, is no margin) and the failure says why."""
    from dualspin.design import TuneResult
    from .test_margins import with_delay
    d = with_delay(load_example("paper_despin"), 10.0)
    cons = [parse_constraint("phase_margin>=30deg"), parse_constraint("gain_margin>=6dB")]
    ev = _evaluate(d, ["phase_margin>=30deg", "gain_margin>=6dB"])
    assert ev.metrics["rigid_loop_stable"][0] == 0
    assert np.isnan(ev.metrics["phase_margin"][0]) and np.isnan(ev.metrics["gain_margin"][0])
    assert ev.violation[0] >= 3                            # closed loop + both constraints
    x = np.array([d.controller.gain])
    r = TuneResult([], x, x, ev, ev, "nutation", cons, d.raw, False, 1)
    msgs = r.failed_constraints()
    assert len(msgs) == 2 and all("rigid-body loop is unstable" in s for s in msgs)
