"""Exact closed-loop roots: identification by continuation, eigenvalues, limits, delays, properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from dualspin import (
    Controller,
    DualSpinVehicle,
    FlexMode,
    analyze,
    closed_loop_eigenvalues,
    mode_roots,
)
from dualspin.core import closedform as ix
from dualspin.core.charfn import characteristic
from dualspin.core.charfn import composite_loop as _composite_loop
from dualspin.params import one_point

from .conftest import SLUG_FT2, example1_controller, example1_vehicle, pointing_vehicle


def composite_loop(v, c, s, exclude):
    """H_k(s) of one design: the loop without dipole ``exclude``."""
    return _composite_loop(one_point(v, c), np.atleast_1d(np.asarray(s, complex)), exclude)[0]


def phi(v, c, s):
    """The characteristic function Phi(s) of one design (passive damping included)."""
    return characteristic(one_point(v, c), np.array([s], complex), 1.0, "coupled", True).v[0]


def test_tracked_roots_are_eigenvalues(despin, pointing):
    for d in (despin, pointing):
        eig = closed_loop_eigenvalues(d.vehicle, d.controller)
        for m in mode_roots(d.vehicle, d.controller):
            assert m.method in ("newton from the closed form", "continuation in the coupling")
            assert m.eigen_mismatch < 1e-9
            assert np.min(np.abs(eig - m.root)) < 1e-9 * abs(m.root)


def test_nutation_root_satisfies_eq11(despin):
    """(1 - r) s^2 + omega_n^2 + H(s)(s^2 + omega_n^2) = 0 at the exact root."""
    v, c = despin.vehicle, despin.controller
    s = mode_roots(v, c)[0].root
    H = complex(composite_loop(v, c, s, exclude=0))
    lhs = (1 - v.r) * s * s + v.omega_n**2 + H * (s * s + v.omega_n**2)
    assert abs(lhs) < 1e-10 * v.omega_n**2


def test_no_product_of_inertia_means_no_coupling():
    v = example1_vehicle(Ixz_payload=0.0)
    n = analyze(v, example1_controller()).nutation
    assert math.isinf(n.tau_exact)
    assert np.isclose(n.exact.root, 1j * v.omega_n, rtol=1e-12)
    assert abs(n.closed_form.tau_corrected) == math.inf
    assert not n.stable          # undamped: not asymptotically stable


def test_small_and_large_loop_gain_decouple():
    """H -> 0 and H -> infinity both decouple the loop from nutation (Eqs. 18, 19)."""
    v = example1_vehicle()
    tau = {k: analyze(v, example1_controller(k)).nutation for k in (1e-4, 1e-3, 1e3, 1e4)}
    # tau ~ 1/A at low gain (Eq. 19), ~ A at high gain (Eq. 18)
    assert math.isclose(tau[1e-4].tau_exact / tau[1e-3].tau_exact, 10, rel_tol=0.01)
    assert math.isclose(tau[1e4].tau_exact / tau[1e3].tau_exact, 10, rel_tol=0.01)
    # and at those gains the exact root tends to s_o resp. j omega_n
    assert abs(tau[1e-4].exact.root - v.s_o) < 1e-5 * abs(v.s_o)
    assert abs(tau[1e4].exact.root - 1j * v.omega_n) < 1e-5 * v.omega_n
    # the limiting forms agree with the exact root there (r = 0.009)
    lo, hi = tau[1e-4].to_dict(), tau[1e4].to_dict()
    assert math.isclose(lo["tau_low_gain_s"], lo["tau_exact_s"], rel_tol=0.02)
    assert math.isclose(hi["tau_high_gain_s"], hi["tau_exact_s"], rel_tol=0.02)


def test_close_modes_are_told_apart():
    """Two flexible modes 0.05 % apart: each path ends on its own eigenvalue."""
    v = DualSpinVehicle(Izz_payload=35 * SLUG_FT2, flex_modes=(
        FlexMode(15.547, 2.0 * SLUG_FT2), FlexMode(15.555, 1.5 * SLUG_FT2)))
    from dualspin import load_example
    c = load_example("paper_pointing").controller
    a, b = mode_roots(v, c, force_continuation=True)
    assert a.method == b.method == "continuation in the coupling"
    a2, b2 = mode_roots(v, c)                     # the default path lands on the same roots
    assert abs(a2.root - a.root) < 1e-9 * abs(a.root) and abs(b2.root - b.root) < 1e-9 * abs(b.root)
    assert abs(a.root - b.root) > 1e-6 * abs(a.root)
    for m in (a, b):
        assert m.eigen_mismatch < 1e-9
    # the coupled modes hybridise: one takes the coupling, one stays near its zero
    assert all(math.isfinite(m.separation) for m in (a, b))


def test_delay_root_solves_the_transcendental_equation():
    v = example1_vehicle()
    c = example1_controller(delay=0.2)
    m = mode_roots(v, c)[0]
    scale = abs(v.Izz_payload * m.root**2 * np.polyval(c.den, m.root) * m.root**4)
    assert abs(phi(v, c, m.root)) < 1e-10 * scale
    # the delay rotates the loop phase by -omega T: the closed form sees it
    n0 = analyze(v, example1_controller()).nutation.closed_form
    n1 = analyze(v, c).nutation.closed_form
    dphi = (n1.phase - n0.phase) % (2 * math.pi) - 2 * math.pi
    assert math.isclose(dphi, -n0.root_frequency * 0.2, rel_tol=1e-9)
    # and the Pade-based eigenvalue refined by Newton is the same root
    eig = closed_loop_eigenvalues(v, c)
    assert np.min(np.abs(eig - m.root)) < 1e-9 * abs(m.root)


def test_delay_shifts_stability_of_the_rigid_loop():
    """A large delay destabilises the rigid loop; the exact roots see it."""
    v = example1_vehicle()
    assert analyze(v, example1_controller(delay=0.05)).loop.closed_loop_stable
    assert not analyze(v, example1_controller(delay=1.5)).loop.closed_loop_stable


def test_eq24_and_coupled_roots_differ_by_cross_terms_only():
    v = example1_vehicle(flex_modes=(FlexMode(3.0, 5 * SLUG_FT2, 0.0),))
    c = example1_controller()
    a = mode_roots(v, c, "coupled")
    b = mode_roots(v, c, "eq24")
    for x, y in zip(a, b):
        assert abs(x.root - y.root) / abs(x.root) < 0.01
    v1 = example1_vehicle()
    assert mode_roots(v1, c, "coupled")[0].root == pytest.approx(mode_roots(v1, c, "eq24")[0].root, rel=1e-12)


# --- hypothesis: random physical vehicles and controllers ------------------------------------

@st.composite
def designs(draw):
    """A dual-spin vehicle (coupling set later) and a lead/low-pass controller around omega_n."""
    Ixx = draw(st.floats(200, 5000))
    Iyy = Ixx * draw(st.floats(0.7, 1.4))
    Izz = draw(st.floats(20, 500))
    Izr = draw(st.floats(50, 4000))
    # a physical vehicle: the inertia triangle inequality (Ixx, Iyy and the spin-axis total Izz + Izr)
    assume(Izz + Izr <= Ixx + Iyy and abs(Ixx - Iyy) <= Izz + Izr)
    spin = draw(st.floats(2.0, 12.0))
    wn = Izr * spin / math.sqrt(Ixx * Iyy)
    tau = draw(st.floats(0.05, 10)) / wn
    wl = wn * draw(st.floats(2, 30))
    zl = draw(st.floats(0.3, 1.0))
    A_target = draw(st.floats(0.05, 20))
    base = Controller.from_stages(1.0, [{"type": "lead", "tau": tau},
                                        {"type": "lowpass2", "omega": wl, "zeta": zl}])
    Hn = abs(complex(base(1j * wn))) / (Izz * wn * wn)
    c = Controller.from_stages(A_target / Hn, base.stages)
    return dict(Ixx=Ixx, Iyy=Iyy, Izz_payload=Izz, Izz_rotor=Izr, spin_rate=spin), c


def _nutation(params, c, r):
    v = DualSpinVehicle(Ixz_payload=math.sqrt(r * params["Izz_payload"] * params["Ixx"]), **params)
    H = complex(composite_loop(v, c, v.s_o, exclude=0))
    return v, H, mode_roots(v, c)[0]


@settings(max_examples=40, deadline=None)
@given(designs())
def test_corrected_closed_form_converges_to_exact_root_as_r_vanishes(design):
    params, c = design
    errs = []
    for r in (1e-3, 1e-4):
        v, H, m = _nutation(params, c, r)
        assume(abs(1 + H) > 0.2 and abs(math.sin(np.angle(H))) > 0.05)
        tau1 = ix.tau_corrected(v.r, v.omega_n, abs(H), np.angle(H))
        errs.append(abs(tau1 / m.tau - 1))
    # first order in r: the error falls at least about tenfold with r
    assert errs[1] < 0.2 * errs[0] + 1e-7


@settings(max_examples=40, deadline=None)
@given(designs(), st.floats(1e-4, 2e-3))
def test_phase_quadrant_rule_holds_for_small_perturbations(design, r):
    params, c = design
    v, H, m = _nutation(params, c, r)
    assume(abs(1 + H) > 0.2 and abs(math.sin(np.angle(H))) > 0.05)
    damped = m.root.real < 0
    assert damped == bool(ix.phase_stabilizes(np.angle(H)))


@settings(max_examples=25, deadline=None)
@given(st.floats(5.0, 60.0), st.floats(0.5, 8.0), st.floats(0.0, 0.02))
def test_flex_mode_roots_are_eigenvalues(freq, delta2, zeta):
    from dualspin import load_example
    c = load_example("paper_pointing").controller
    v = pointing_vehicle(zeta=zeta, frequency=freq, delta2=delta2)
    m = mode_roots(v, c)[0]
    assert m.method in ("newton from the closed form", "continuation in the coupling")
    assert m.eigen_mismatch < 1e-8


# --- loop margins ------------------------------------------------------------------------------

def _control_margins(v, c):
    import control

    from dualspin.margins import rigid_loop_tf
    gm, pm, _, wpc, wgc, _ = control.stability_margins(rigid_loop_tf(v.Izz_payload, c))
    return 20 * math.log10(gm), pm, wgc, wpc


@pytest.mark.parametrize("name", ["paper_despin", "paper_pointing", "paper_pointing_no_notch"])
def test_margins_match_python_control(name):
    from dualspin import load_example
    from dualspin.margins import rigid_loop_margins
    d = load_example(name)
    m = rigid_loop_margins(d.vehicle.Izz_payload, d.controller)
    gm, pm, wgc, wpc = _control_margins(d.vehicle, d.controller)
    assert m.gain_margin_db == pytest.approx(gm, rel=1e-8)
    assert m.phase_margin_deg == pytest.approx(pm, rel=1e-8)
    assert m.crossover_rad_s == pytest.approx(wgc, rel=1e-8)
    assert m.phase_crossover_rad_s == pytest.approx(wpc, rel=1e-8)


def test_delay_reduces_phase_margin_by_omega_c_T():
    from dualspin.margins import rigid_loop_margins
    v = example1_vehicle()
    m0 = rigid_loop_margins(v.Izz_payload, example1_controller())
    m1 = rigid_loop_margins(v.Izz_payload, example1_controller(delay=0.1))
    assert m1.crossover_rad_s == pytest.approx(m0.crossover_rad_s, rel=1e-10)
    assert m1.phase_margin_deg == pytest.approx(m0.phase_margin_deg - math.degrees(0.1 * m0.crossover_rad_s),
                                                rel=1e-9)


@settings(max_examples=30, deadline=None)
@given(st.floats(5.0, 60.0))
def test_flex_closed_form_converges_to_exact_root_as_rho_vanishes(freq):
    """Eq. 25 (corrected) is first order in rho: its error against the exact root falls tenfold with rho.
    (With structural damping added by Eq. 20 the sum is first order in rho and zeta together, and a
    relative error of order zeta remains; test_passive checks that case at the paper's example.)"""
    zeta = 0.0
    from dualspin import load_example
    c = load_example("paper_pointing").controller
    errs = []
    for delta2 in (0.035, 0.0035):                     # rho = 1e-3 and 1e-4, as the nutation twin's r
        f = analyze(pointing_vehicle(zeta=zeta, frequency=freq, delta2=delta2), c).flex_modes[0].to_dict()
        H = f["gain"] * np.exp(1j * np.radians(f["phase_deg"]))
        # as in the nutation twin above: away from 1 + H = 0, and from sin(alpha) = 0 where the
        # interaction rate itself vanishes and a relative error means nothing
        assume(abs(1 + H) > 0.2 and abs(math.sin(np.radians(f["phase_deg"]))) > 0.05)
        rate_cf, rate_ex = 1 / f["tau_closed_form_s"], 1 / f["tau_exact_s"]
        errs.append(abs(rate_cf - rate_ex) / (abs(rate_ex - zeta * 2 * np.pi * freq) + 1e-300))
        # round-off floor: Newton stops at 1e-13 |s|, so Re(s) is known to about that
        floor = 1e-13 * f["root_frequency_rad_s"] * abs(f["tau_exact_s"])
    assert errs[1] < 0.2 * errs[0] + floor
