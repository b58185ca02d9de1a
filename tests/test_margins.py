"""Rigid-body loop margins: every crossover, upward and downward gain margins, the Nyquist count.

The margins of :mod:`dualspin.core.margins` are checked against an independent
method: the closed-loop roots of ``Izz s^2 D_G(s) + K N_G(s) exp(-s T) = 0`` for
the loop scaled by K, computed directly (polynomial roots without a delay, the
argument principle on a right-half-plane rectangle with one), at gains 0.1 dB
inside and outside each reported margin.
"""

from __future__ import annotations

import json
import math

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

from dualspin import analyze, load_example
from dualspin.config import design_from_dict, set_path
from dualspin.core.controller import stage_coefficients
from dualspin.core.margins import batch_margins, loop_margins
from dualspin.margins import rigid_loop_margins
from dualspin.output import dumps
from dualspin.params import make_batch

from . import forkcli

STEP_DB = 0.1     # the root checks sit this far inside and outside each margin


# --- the independent reference: closed-loop roots of the scaled loop -------------------------------

def rhp_roots(num, den, delay, Izz, K) -> int:
    """Roots with Re > 0 of Izz s^2 den(s) + K num(s) exp(-s T) = 0.

    Without a delay: polynomial roots. With one: the argument principle on the rectangle
    [0, R] x [-R, R], R large enough that |Izz s^2 den| > |K num| >= |K num exp(-sT)| outside it
    in the right half plane (so no root is outside). The imaginary-axis side is sampled at 2e-4 rad/s
    (and 64 points per delay period) wherever |K num/(Izz s^2 den)| > 0.1, so a root 1e-3 off the
    axis is resolved; elsewhere the delay term cannot wind the argument.
    """
    a = Izz * np.polymul(den, [1.0, 0.0, 0.0])
    b = K * np.asarray(num, float)
    if not delay:
        return int(np.sum(np.roots(np.polyadd(a, b)).real > 0))
    R = 1.0 + (np.sum(np.abs(a[1:])) + np.sum(np.abs(b))) / abs(a[0])

    def F(s):
        return np.polyval(a, s) + np.polyval(b, s) * np.exp(-s * delay)

    wq = np.geomspace(1e-4, R, 200001)
    big = np.abs(np.polyval(b, 1j * wq) / np.polyval(a, 1j * wq)) > 0.1
    wf = 2.0 * wq[np.nonzero(big)[0].max()] if np.any(big) else 1.0
    h = min(2e-4, math.pi / (64 * delay))
    w = np.unique(np.concatenate([np.arange(0.0, wf, h), np.geomspace(wf, R, 20001)]))
    x = np.linspace(0.0, R, 20001)
    path = np.concatenate([1j * np.concatenate([w[::-1], -w[1:]]),       # +jR down to -jR
                           x[1:] - 1j * R, R + 1j * np.linspace(-R, R, 40001)[1:], x[::-1][1:] + 1j * R])
    ang = np.unwrap(np.angle(F(path)))
    return int(round((ang[-1] - ang[0]) / (2 * math.pi)))


def check_against_roots(num, den, delay, Izz, m):
    """Z(1) and both gain margins of ``m`` against the closed-loop roots of the scaled loop."""
    assert m.rhp_roots == rhp_roots(num, den, delay, Izz, 1.0)
    assert m.rigid_loop_stable == (m.rhp_roots == 0)
    if not m.rigid_loop_stable:
        assert math.isnan(m.gain_margin_up_db) and math.isnan(m.gain_margin_down_db)
        return
    for margin, sign in ((m.gain_margin_up_db, 1), (m.gain_margin_down_db, -1)):
        assert margin > 0
        if math.isinf(margin):                 # stable however far the gain moves that way
            for db in (20.0, 60.0):
                assert rhp_roots(num, den, delay, Izz, 10 ** (sign * db / 20)) == 0, (sign, db)
            continue
        d = min(STEP_DB, margin / 2)
        assert rhp_roots(num, den, delay, Izz, 10 ** (sign * (margin - d) / 20)) == 0, (sign, margin)
        assert rhp_roots(num, den, delay, Izz, 10 ** (sign * (margin + d) / 20)) > 0, (sign, margin)


# --- loops --------------------------------------------------------------------------------------------

def _chain(stages, gain):
    num, den = np.array([gain]), np.array([1.0])
    for t, p in stages:
        n, d = stage_coefficients(t, p)
        num, den = np.polymul(num, n), np.polymul(den, d)
    return num, den


def conditional_loop(down_db: float, up_db: float, a: float = 0.5):
    """H(s) = K (1 + s/a)^2 / (s^3 (1 + s/b)^2): phase -270 + 2 atan(w/a) - 2 atan(w/b) is -180 deg at the
    two roots of w^2 - (b - a) w + a b = 0; b sets the gain ratio between them to down + up dB, K puts
    |H| = down dB at the lower one. Returns (b, K, w_lower, w_upper)."""
    def crossings(b):
        q = b - a
        r = math.sqrt(q * q - 4 * a * b)
        return (q - r) / 2, (q + r) / 2

    def mag(w, b):
        return (1 + (w / a) ** 2) / (w**3 * (1 + (w / b) ** 2))

    def ratio_db(b):
        lo, hi = crossings(b)
        return 20 * math.log10(mag(lo, b) / mag(hi, b))

    b = brentq(lambda x: ratio_db(x) - (down_db + up_db), a * (3 + 2 * math.sqrt(2)) * (1 + 1e-9), a * 1e6,
               xtol=1e-14, rtol=1e-15)
    lo, hi = crossings(b)
    return b, 10 ** (down_db / 20) / mag(lo, b), lo, hi


def conditional_design(down_db: float, up_db: float, a: float = 0.5):
    """Example 1's vehicle with the controller G = Izz^P s^2 H of :func:`conditional_loop` (one tf stage)."""
    d = load_example("paper_despin")
    b, K, _, _ = conditional_loop(down_db, up_db, a)
    Izz = d.vehicle.Izz_payload
    raw = set_path(d.raw, "controller", {"gain": Izz * K, "stages": [
        {"type": "tf", "num": [1 / a**2, 2 / a, 1.0], "den": [1 / b**2, 2 / b, 1.0, 0.0]}]})
    return design_from_dict(raw)


def with_delay(design, T: float):
    stages = list(design.raw["controller"].get("stages", [])) + [{"type": "delay", "time": f"{T} s"}]
    return design_from_dict(set_path(design.raw, "controller.stages", stages))


def _margins(d):
    return rigid_loop_margins(d.vehicle.Izz_payload, d.controller)


# --- the paper's example 1 ----------------------------------------------------------------------------

def test_paper_despin_is_conditionally_stable_with_both_margins():
    """Example 1 has three integrators (1/s^2 and the integral stage): the lead lifts the phase above
    -180 deg between two phase crossovers, so the loop is unstable for too little gain as well."""
    d = load_example("paper_despin")
    c, Izz = d.controller, d.vehicle.Izz_payload
    m = _margins(d)
    assert m.rigid_loop_stable and m.rhp_roots == 0 and m.open_loop_rhp_poles == 0
    assert len(m.crossovers_rad_s) == 1 and m.crossovers_rad_s[0] == m.crossover_rad_s
    assert m.phase_margins_deg == (m.phase_margin_deg,)
    assert len(m.phase_crossovers_rad_s) == 2
    # the lower phase crossover (|H| = +21 dB) bounds the gain from below, the upper one (-10 dB) from above
    assert m.gain_margin_down_db == pytest.approx(m.phase_crossover_gains_db[0], rel=1e-12)
    assert m.gain_margin_up_db == pytest.approx(-m.phase_crossover_gains_db[1], rel=1e-12)
    assert m.gain_margin_up_db == pytest.approx(10.0105, abs=1e-4)
    assert m.gain_margin_down_db == pytest.approx(21.0088, abs=1e-4)
    assert (m.upper_gain_margin_db, m.lower_gain_margin_db) == (m.gain_margin_up_db, -m.gain_margin_down_db)
    check_against_roots(c.num, c.den, 0.0, Izz, m)


def test_every_crossing_matches_python_control_returnall():
    """A lightly damped biquad (6 rad/s, zeta 0.02) lifts |H| above 0 dB again: three gain crossovers,
    one with a negative phase margin, in a stable loop. python-control's ``returnall`` lists every
    crossing of a rational loop: the same frequencies and margins."""
    d = load_example("paper_despin")
    c, Izz = d.controller, d.vehicle.Izz_payload
    n, dd = stage_coefficients("biquad", dict(omega_num=9.0, zeta_num=0.5, omega_den=6.0, zeta_den=0.02))
    num, den = np.polymul(c.num, n), np.polymul(c.den, dd)
    m = loop_margins(num, den, 0.0, Izz)
    GM, PM, _, w180, wc, _ = control.stability_margins(control.tf(num, Izz * np.polymul(den, [1, 0, 0])),
                                                       returnall=True)
    assert len(m.crossovers_rad_s) == 3 and len(m.phase_crossovers_rad_s) == 2
    np.testing.assert_allclose(m.crossovers_rad_s, np.sort(wc), rtol=1e-9)
    np.testing.assert_allclose(m.phase_margins_deg, PM[np.argsort(wc)], rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(m.phase_crossovers_rad_s, np.sort(w180), rtol=1e-9)
    np.testing.assert_allclose(m.phase_crossover_gains_db, -20 * np.log10(GM[np.argsort(w180)]), rtol=1e-9)
    assert m.rigid_loop_stable and min(m.phase_margins_deg) < 0
    assert m.min_phase_margin_deg == pytest.approx(min(abs(p) for p in PM))
    assert abs(m.phase_margin_deg) == m.min_phase_margin_deg
    check_against_roots(num, den, 0.0, Izz, m)


# --- a conditionally stable loop built on purpose -------------------------------------------------------

def test_conditional_loop_20_db_down_25_db_up():
    d = conditional_design(20.0, 25.0)
    c, Izz = d.controller, d.vehicle.Izz_payload
    _, _, lo, hi = conditional_loop(20.0, 25.0)
    m = _margins(d)
    assert m.rigid_loop_stable
    assert m.gain_margin_down_db == pytest.approx(20.0, abs=1e-9)
    assert m.gain_margin_up_db == pytest.approx(25.0, abs=1e-9)
    assert m.two_sided_gain_margin_db == pytest.approx(20.0, abs=1e-9)
    np.testing.assert_allclose(m.phase_crossovers_rad_s, [lo, hi], rtol=1e-10)
    # python-control's single number is the crossover closest to 0 dB: here the *lower* margin, as -20 dB
    assert m.gain_margin_db == pytest.approx(-20.0, abs=1e-9)
    check_against_roots(c.num, c.den, 0.0, Izz, m)


@pytest.mark.parametrize("down,up", [(20.0, 25.0), (6.0, 4.0), (30.0, 1.0)])
def test_conditional_loops_against_roots(down, up):
    d = conditional_design(down, up)
    m = _margins(d)
    assert (m.gain_margin_down_db, m.gain_margin_up_db) == pytest.approx((down, up), abs=1e-9)
    check_against_roots(d.controller.num, d.controller.den, 0.0, d.vehicle.Izz_payload, m)


def _random_loop(draw_or_rng):
    """Example-1-like structures: gain, lead, optional integral, one or two low-pass stages, optional
    resonance; from a numpy Generator."""
    r = draw_or_rng
    stages = [("lead", dict(tau=float(np.exp(r.uniform(np.log(0.3), np.log(10.0))))))]
    if r.uniform() < 0.6:
        stages.append(("integral", dict(omega=float(np.exp(r.uniform(np.log(0.01), np.log(0.5)))))))
    stages.append(("lowpass2", dict(omega=float(r.uniform(2.0, 20.0)), zeta=float(r.uniform(0.2, 1.0)))))
    if r.uniform() < 0.5:
        stages.append(("lowpass2", dict(omega=float(r.uniform(4.0, 40.0)), zeta=float(r.uniform(0.2, 1.0)))))
    if r.uniform() < 0.3:
        w0 = float(r.uniform(2.0, 20.0))
        stages.append(("biquad", dict(omega_num=1.5 * w0, zeta_num=0.5, omega_den=w0,
                                      zeta_den=float(r.uniform(0.02, 0.3)))))
    Izz = 135.58
    gain = Izz * float(np.exp(r.uniform(np.log(0.05), np.log(20.0))))
    num, den = _chain(stages, gain)
    return num, den, Izz


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_random_rational_loops_against_roots(seed):
    """About 60 % of these loops are stable (half of them conditionally, with a finite downward
    margin), a few have several crossovers."""
    num, den, Izz = _random_loop(np.random.default_rng(seed))
    check_against_roots(num, den, 0.0, Izz, loop_margins(num, den, 0.0, Izz))


def test_random_delayed_loops_against_the_argument_principle():
    """12 random loops with delays of 0.01 to 0.5 s (log-uniform); the sample has stable and unstable
    loops, finite and infinite downward margins and a loop with three crossovers."""
    verdicts = []
    for seed in range(12):
        rng = np.random.default_rng(1000 + seed)
        num, den, Izz = _random_loop(rng)
        T = float(np.exp(rng.uniform(np.log(0.01), np.log(0.5))))
        m = loop_margins(num, den, T, Izz)
        check_against_roots(num, den, T, Izz, m)
        verdicts.append((m.rigid_loop_stable, math.isfinite(m.gain_margin_down_db)))
    assert {(True, True), (True, False), (False, False)} <= set(verdicts)


# --- the margins and the stability verdict come from the same loop ------------------------------------

def test_ten_second_delay_margins_do_not_read_healthy():
    """Example 1 with a 10 s delay: 10.96 rad of extra lag at the crossover. The phase wrapped mod 360
    reads +135.6 deg, but the rigid loop has four right-half-plane roots: no margin is reported."""
    d = with_delay(load_example("paper_despin"), 10.0)
    a = analyze(d.vehicle, d.controller)
    lp = a.loop.to_dict()
    assert not lp["closed_loop_stable"] and not lp["rigid_loop_stable"]
    assert lp["rigid_loop_rhp_roots"] == rhp_roots(d.controller.num, d.controller.den, 10.0,
                                                   d.vehicle.Izz_payload, 1.0) == 4
    js = json.loads(dumps(a.to_dict()))["loop"]
    for k in ("gain_margin_db", "phase_margin_deg", "upper_gain_margin_db", "lower_gain_margin_db",
              "gain_margin_up_db", "gain_margin_down_db"):
        assert js[k] is None, k
    assert js["phase_margins_deg"] == [None] and js["crossovers_rad_s"] == [pytest.approx(1.0961125, rel=1e-6)]
    assert len(js["phase_crossovers_rad_s"]) == len(js["phase_crossover_gains_db"]) > 0


@pytest.mark.parametrize("T", [0.0, 0.1, 0.3, 0.5, 0.7, 2.0, 10.0])
def test_rigid_verdict_and_margins_agree_with_the_roots_for_delays(T):
    """For example 1 and the 20/25 dB loop with a delay T: the Nyquist verdict equals the argument
    principle's, the margins sit on the gains where the roots cross, and an unstable rigid loop is
    never reported with a stable coupled closed loop."""
    for base in (load_example("paper_despin"), conditional_design(20.0, 25.0)):
        d = with_delay(base, T) if T else base
        a = analyze(d.vehicle, d.controller)
        m = a.loop.margins
        check_against_roots(d.controller.num, d.controller.den, T, d.vehicle.Izz_payload, m)
        assert a.loop.rigid_loop_stable or not a.loop.closed_loop_stable
        if m.rigid_loop_stable:
            assert all(math.isfinite(p) for p in m.phase_margins_deg)


def test_loop_keys_extend_the_contract():
    lp = analyze(*(lambda d: (d.vehicle, d.controller))(load_example("paper_despin"))).loop.to_dict()
    old = {"closed_loop_stable", "gain_margin_db", "phase_margin_deg", "crossover_rad_s", "phase_crossover_rad_s",
           "upper_gain_margin_db", "lower_gain_margin_db", "max_real_part", "n_roots"}
    new = {"crossovers_rad_s", "phase_margins_deg", "phase_crossovers_rad_s", "gain_margin_up_db",
           "gain_margin_down_db", "rigid_loop_stable"}
    assert old | new <= set(lp)
    assert lp["crossover_rad_s"] in lp["crossovers_rad_s"] and lp["phase_margin_deg"] in lp["phase_margins_deg"]
    assert lp["phase_crossover_rad_s"] in lp["phase_crossovers_rad_s"]
    assert lp["upper_gain_margin_db"] == lp["gain_margin_up_db"]
    assert lp["lower_gain_margin_db"] == -lp["gain_margin_down_db"]


def test_double_integrator_with_lead_has_no_lower_margin():
    """H = K (1 + tau s)/(s^2 (1 + s/w)): stable down to K -> 0 (no integral stage), so the downward
    margin is infinite while the upward one is finite."""
    num, den = _chain([("lead", dict(tau=2.0)), ("lowpass2", dict(omega=5.0, zeta=0.5))], 100.0)
    m = loop_margins(num, den, 0.0, 100.0)
    assert m.rigid_loop_stable and math.isinf(m.gain_margin_down_db) and math.isfinite(m.gain_margin_up_db)
    assert m.lower_gain_margin_db == -math.inf
    check_against_roots(num, den, 0.0, 100.0, m)


def test_positive_feedback_counts_the_semicircle_midpoint():
    """A negative controller gain: H(w_lo) is real and negative at the midpoint of the semicircle around
    the origin, which is counted once; s^2 - K (1 + tau s) has one root in the right half plane."""
    num, den = _chain([("lead", dict(tau=2.0)), ("lowpass2", dict(omega=5.0, zeta=0.5))], -100.0)
    m = loop_margins(num, den, 0.0, 100.0)
    assert not m.rigid_loop_stable and m.rhp_roots == 1
    check_against_roots(num, den, 0.0, 100.0, m)


@pytest.mark.parametrize("K,stable", [(1.0, False), (100.0, True), (1000.0, True), (1e4, False)])
def test_open_loop_unstable_controller(K, stable):
    """G = K (1 + 2s)^2 / ((5s - 1)(1 + 0.1s)^2) has a pole at +0.2 rad/s (P = 1): the loop is stable
    only for a band of gains, which the count Z = P + N finds."""
    num = K * np.polymul([2.0, 1.0], [2.0, 1.0])
    den = np.polymul([5.0, -1.0], np.polymul([0.1, 1.0], [0.1, 1.0]))
    m = loop_margins(num, den, 0.0, 100.0)
    assert m.open_loop_rhp_poles == 1 and m.rigid_loop_stable == stable
    check_against_roots(num, den, 0.0, 100.0, m)


# --- the batch path (tune's populations) agrees with the exact one ------------------------------------

def test_batch_margins_agree_with_the_exact_ones_on_random_designs():
    """60 random variations of example 1 (gain, lead, integral, both low-pass stages, a delay) through
    make_batch and batch_margins against loop_margins one by one: the batch brackets the crossings on
    a coarser grid (3000 points over 8 decades) but refines them on the same exact response, so every
    number agrees to round-off (1e-9 relative, against a grid-interpolation error of order 1e-4).
    Designs within 0.05 dB of a stability boundary are skipped (there the verdict is a matter of
    round-off)."""
    d = with_delay(load_example("paper_despin"), 0.05)
    rng = np.random.default_rng(7)
    N = 60
    vals = {"controller.gain": d.controller.gain * np.exp(rng.uniform(np.log(0.1), np.log(5.0), N)),
            "controller.stages.0.tau": rng.uniform(0.5, 8.0, N),
            "controller.stages.1.omega": rng.uniform(0.02, 0.4, N),
            "controller.stages.2.omega": rng.uniform(3.0, 12.0, N),
            "controller.stages.2.zeta": rng.uniform(0.3, 1.0, N),
            "controller.stages.3.zeta": rng.uniform(0.3, 1.0, N),
            "controller.stages.4.time": rng.uniform(0.0, 0.3, N)}
    b = make_batch(d, vals)
    bm = batch_margins(b.num, b.den, b.delay, b.plant.Izz)
    compared = stable = 0
    for i in range(N):
        num = np.array([np.broadcast_to(x, (N,))[i] for x in b.num])
        den = np.array([np.broadcast_to(x, (N,))[i] for x in b.den])
        T = float(np.broadcast_to(b.delay, (N,))[i])
        Izz = float(np.broadcast_to(b.plant.Izz, (N,))[i])
        m = loop_margins(num, den, T, Izz)
        if m.rigid_loop_stable and min(m.gain_margin_up_db, m.gain_margin_down_db) < 0.05:
            continue
        if not m.rigid_loop_stable and any(rhp_roots(num, den, T, Izz, 10 ** (s * 0.05 / 20)) == 0
                                           for s in (-1, 1)):
            continue
        compared += 1
        assert bool(bm.rigid_loop_stable[i]) == m.rigid_loop_stable, i
        assert bm.rhp_roots[i] == m.rhp_roots, i
        assert bm.n_crossovers[i] == len(m.crossovers_rad_s), i
        assert bm.crossover_rad_s[i] == pytest.approx(m.crossover_rad_s, rel=1e-9), i
        assert bm.phase_crossover_rad_s[i] == pytest.approx(m.phase_crossover_rad_s, rel=1e-9), i
        if not m.rigid_loop_stable:
            assert np.isnan(bm.two_sided_gain_margin_db[i]) and np.isnan(bm.min_phase_margin_deg[i])
            continue
        stable += 1
        for got, want in ((bm.gain_margin_up_db[i], m.gain_margin_up_db),
                          (bm.gain_margin_down_db[i], m.gain_margin_down_db),
                          (bm.gain_margin_db[i], m.gain_margin_db),
                          (bm.min_phase_margin_deg[i], m.min_phase_margin_deg),
                          (bm.phase_margin_deg[i], m.phase_margin_deg)):
            assert got == pytest.approx(want, rel=1e-9), i
    assert compared >= 50 and stable >= 20        # the sample exercises both verdicts


# --- the sampled (digital) loop -------------------------------------------------------------------------

def _sampled(T: float, td_fraction: float = 0.0, base=None):
    d = base or load_example("paper_despin")
    raw = set_path(set_path(d.raw, "controller.sample_time", f"{T} s"), "controller.compute_delay",
                   f"{td_fraction * T} s")
    return design_from_dict(raw)


def _z_unstable(d, K: float) -> int:
    """Closed-loop roots with |z| >= 1 of the rigid body alone (a single-axis vehicle without modes) under
    the digital controller with its gain scaled by K: the transition matrix of dualspin.core.sampled,
    independent of the loop's frequency response."""
    from dualspin import DualSpinVehicle
    from dualspin.core import sampled as zcore
    from dualspin.plant import plant_params
    from dualspin.sampled import controller_arrays, discrete_controller
    smp = d.controller.sampling
    Ac, Bc, Cc, Dc = controller_arrays(discrete_controller(d.controller, smp))
    p = plant_params(DualSpinVehicle(Izz_payload=d.vehicle.Izz_payload), passive=False)
    M = zcore.closed_loop_z(p, (Ac, Bc, K * Cc, K * Dc), smp.sample_time, smp.compute_delay)
    return int(np.sum(np.abs(np.linalg.eigvals(M)) >= 1.0))


def test_sampled_loop_tends_to_the_continuous_one():
    """T = 0.1 ms: the hold's half-sample delay costs w_c T/2 of phase at the crossover (0.003 deg)."""
    d, dd = load_example("paper_despin"), _sampled(1e-4)
    c = analyze(d.vehicle, d.controller).to_dict()["loop"]
    s = analyze(dd.vehicle, dd.controller).to_dict()["sampled"]["loop"]
    assert set(c) == set(s)
    assert s["rigid_loop_stable"] and s["crossovers_rad_s"] == pytest.approx(c["crossovers_rad_s"], rel=1e-6)
    lag = math.degrees(c["crossover_rad_s"] * 1e-4 / 2)
    assert s["phase_margin_deg"] == pytest.approx(c["phase_margin_deg"] - lag, abs=1e-4)
    assert s["gain_margin_up_db"] == pytest.approx(c["gain_margin_up_db"], abs=3e-3)
    assert s["gain_margin_down_db"] == pytest.approx(c["gain_margin_down_db"], abs=3e-3)


@pytest.mark.parametrize("T,td", [(0.01, 0.0), (0.1, 0.5), (0.3, 1.0), (1.0, 0.0), (1.0, 0.5)])
def test_sampled_margins_against_z_roots(T, td):
    """Each margin of the discrete loop sits where the closed-loop z-roots cross the unit circle; at
    T = 1 s with half a sample of computation delay the rigid loop is unstable and no margin is given."""
    from dualspin.sampled import sampled_loop_margins
    d = _sampled(T, td)
    m = sampled_loop_margins(d.vehicle.Izz_payload, d.controller, d.controller.sampling)
    assert m.rhp_roots == _z_unstable(d, 1.0)
    expected = (T, td) != (1.0, 0.5)
    assert m.rigid_loop_stable == (m.rhp_roots == 0) == expected
    assert m.open_loop_rhp_poles == 0
    if not m.rigid_loop_stable:
        assert math.isnan(m.gain_margin_up_db) and all(math.isnan(p) for p in m.phase_margins_deg)
        return
    for margin, sign in ((m.gain_margin_up_db, 1), (m.gain_margin_down_db, -1)):
        assert _z_unstable(d, 10 ** (sign * (margin - STEP_DB) / 20)) == 0
        assert _z_unstable(d, 10 ** (sign * (margin + STEP_DB) / 20)) > 0


@pytest.mark.filterwarnings("ignore:stability_margins. Falling back:UserWarning")   # python-control's own note
@pytest.mark.parametrize("T", [0.1, 0.2])
def test_digital_margins_against_python_control_on_the_discretised_loop(T):
    """Example 1 with a digital controller: the discrete loop's crossovers, phase margins and gain
    margins are python-control's ``stability_margins`` (``returnall``) of the same discretised loop
    (Tustin controller, payload under the zero-order hold)."""
    import control
    from dualspin.sampled import rigid_loop_z, sampled_loop_margins
    d = _sampled(T)
    c, smp = d.controller, d.controller.sampling
    m = sampled_loop_margins(d.vehicle.Izz_payload, c, smp)
    gm, pm, _, wpc, wgc, _ = control.stability_margins(rigid_loop_z(d.vehicle.Izz_payload, c, smp), returnall=True)
    keep = np.asarray(wgc) > 0
    assert sorted(m.crossovers_rad_s) == pytest.approx(sorted(np.asarray(wgc)[keep]), rel=1e-6)
    assert sorted(m.phase_margins_deg) == pytest.approx(sorted(np.asarray(pm)[keep]), abs=1e-4)
    gm = np.asarray(gm)[np.asarray(wpc) > 0]
    up, down = gm[gm > 1], gm[gm < 1]
    assert m.gain_margin_up_db == pytest.approx(20 * np.log10(up.min()), abs=1e-4)
    assert m.gain_margin_down_db == pytest.approx(-20 * np.log10(down.max()), abs=1e-4)


@pytest.mark.parametrize("T,td,gain", [(0.1, 0.0, 1.0), (0.2, 0.0, 0.5), (0.1, 0.05, 2.0), (0.3, 0.1, 1.0),
                                       (1.0, 0.5, 1.0)])
def test_batch_digital_margins_equal_the_single_loop_ones(T, td, gain):
    """The tuner's vectorised digital margins (z-polynomials, Tustin by substitution) are the margins
    of ``analyze``'s ``sampled.loop`` (python-control's discretisation, state space)."""
    from dualspin.core.sampled import batch_digital_margins
    from dualspin.sampled import sampled_loop_margins
    d = _sampled(T, td / T)
    d = design_from_dict(set_path(d.raw, "controller.gain", f"{0.6 * gain} ft*lbf/deg"))
    c = d.controller
    m = sampled_loop_margins(d.vehicle.Izz_payload, c, c.sampling)
    b = batch_digital_margins(c.num, c.den, c.delay, d.vehicle.Izz_payload, T, td, c.sampling.prewarp)[0]
    assert b.rigid_loop_stable == m.rigid_loop_stable
    if not m.rigid_loop_stable:
        return
    for x, y in ((b.gain_margin_up_db, m.gain_margin_up_db), (b.gain_margin_down_db, m.gain_margin_down_db)):
        assert x == pytest.approx(y, abs=1e-6)
    assert b.crossovers_rad_s == pytest.approx(m.crossovers_rad_s, rel=1e-8)
    assert b.phase_margins_deg == pytest.approx(m.phase_margins_deg, abs=1e-6)


def test_tune_constrains_the_digital_loop(tmp_path):
    """With a digital controller the constraints hold on the digital loop: analyze's sampled.loop of
    the written design meets them, with the tuner's own numbers."""
    from dualspin import load
    from dualspin.config import to_toml
    f = tmp_path / "digital.toml"
    f.write_text(to_toml(_sampled(0.2).raw))
    out = tmp_path / "tuned.toml"
    p = forkcli.run(["tune", str(f), "--free", "controller.gain=0.1:3",
                        "--free", "controller.stages.0.tau=0.3:10", "--constraint", "phase_margin>=35deg",
                        "--constraint", "gain_margin>=6dB", "--maxiter", "15", "--json", "-o", str(out)], timeout=300)
    assert p.returncode == 0, p.stderr
    res = json.loads(p.stdout)
    assert any("digital" in w for w in res["warnings"])
    d = load(out)
    s = analyze(d.vehicle, d.controller).to_dict()["sampled"]["loop"]
    assert min(abs(x) for x in s["phase_margins_deg"]) >= 35.0 - 1e-6
    assert min(s["gain_margin_up_db"], s["gain_margin_down_db"]) >= 6.0 - 1e-6
    assert res["after"]["phase_margins_deg"] == pytest.approx(s["phase_margins_deg"], abs=1e-5)
    assert res["after"]["gain_margin_up_db"] == pytest.approx(s["gain_margin_up_db"], abs=1e-5)
