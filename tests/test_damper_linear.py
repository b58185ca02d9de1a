"""The payload damper as degrees of freedom of the linear model, against the nonlinear model.

The vehicle (SI): Ixx = Iyy = 1400, Izz_payload = 150, Izz_rotor = 900, Ixz = 40 kg m^2 at 50 rpm
(omega_n = 3.366 rad/s, r = 0.0076), a despin loop that damps nutation by itself (phase 244 deg,
tau_dcs = 239 s), and a 2 kg damper 1 m up the spin axis sliding along x, tuned to omega_n with
30 % damping: the damper alone would give about 245 s, loop and damper together 121 s.
"""

from __future__ import annotations

import copy
import json
import math
from dataclasses import replace

import numpy as np
import pytest

from dualspin import analyze
from dualspin.config import design_from_dict, set_path
from dualspin.core import nonlinear as nl
from dualspin.core.charfn import characteristic, characteristic_matrix, uses_matrix
from dualspin.core.plant import state_matrices
from dualspin.core.solve import (
    NEWTON,
    closed_forms,
    closed_loop_eigenvalues,
    controller_matrices,
    exact_roots,
    open_loop_roots,
)
from dualspin.errors import ConfigError, ModelError
from dualspin.params import design_parameters, make_batch, one_point, parameter_kind
from dualspin.plant import plant_params, state_names
from dualspin.results import evaluate_batch
from dualspin.simulate import SimOptions, simulate
from dualspin.vehicle import point_mass_inertia

from . import forkcli

OMEGA_N = 900 * 50 * 2 * math.pi / 60 / 1400          # rad/s, Eq. 5
BASE = {
    "name": "SI dual spinner with a payload nutation damper",
    "vehicle": {"Ixx": 1400.0, "Iyy": 1400.0, "Izz_payload": 150.0, "Izz_rotor": 900.0, "Ixz_payload": 40.0,
                "spin_rate": "50 rpm"},
    "controller": {"gain": 50.0, "stages": [{"type": "lead", "tau": 3.0}, {"type": "integral", "omega": 0.1},
                                            {"type": "lowpass2", "omega": 15.0, "zeta": 0.7}]},
}


def damper(mass=2.0, position=(0.0, 0.0, 1.0), axis=(1.0, 0.0, 0.0), tuning=1.0, zeta=0.3):
    """A damper table: frequency sqrt(k/m) = tuning * omega_n, damping ratio zeta on the payload."""
    w = tuning * OMEGA_N
    return {"mass": mass, "position": list(position), "axis": list(axis), "stiffness": mass * w * w,
            "damping": 2 * zeta * mass * w}


def design(dmp=None, **extra):
    raw = copy.deepcopy(BASE) | extra
    if dmp is not None:
        raw["damper"] = dmp
    return design_from_dict(raw)


GENERAL = damper(3.0, (0.4, -0.6, 0.9), (0.6, 0.3, 0.5), tuning=0.9, zeta=0.4)   # g has x, y and z parts


# --- the linear equations against the nonlinear right-hand side ---------------------------------------

def _params(d, controller_on):
    """The nonlinear model's parameters of design ``d`` (the damper at rest removed from J)."""
    v, dm = d.vehicle, d.vehicle.damper
    Ac, Cc, Dc = controller_matrices(one_point(v, d.controller))
    return nl.pack(np.array(v.inertia_matrix(rigid=True)), v.Izz_rotor,
                   np.sqrt([m.effective_inertia for m in v.flex_modes]), [m.zeta for m in v.flex_modes],
                   [m.omega for m in v.flex_modes], Ac[0], Cc[0], float(Dc[0]), 1.0 if controller_on else 0.0,
                   0.0, damper_mass=dm.mass, damper_position=dm.position, damper_axis=dm.axis,
                   damper_stiffness=dm.stiffness, damper_damping=dm.damping)


def _jacobian(P, y0, h=1e-6):
    n = y0.size
    J = np.zeros((n, n))
    for j in range(n):
        e = np.zeros(n)
        e[j] = h
        J[:, j] = (nl.rhs(0.0, y0 + e, P) - nl.rhs(0.0, y0 - e, P)) / (2 * h)
    return J


def _equilibrium(d, P):
    L = P.layout
    y0 = np.zeros(L.size)
    y0[L.quaternion] = 1.0
    y0[L.rotor_rate] = d.vehicle.spin_rate
    return y0


def test_linear_plant_is_the_jacobian_of_the_nonlinear_model():
    """state_matrices (with the damper) = d(rhs)/dy at the nominal motion, loop open, every entry."""
    d = design(GENERAL, flex_modes=[{"frequency": "1.5 Hz", "effective_inertia": 3.0, "zeta": 0.01}])
    A, _, _ = state_matrices(plant_params(d.vehicle))
    names = state_names(d.vehicle)
    assert names[-2:] == ["u0", "u0_dot"]
    P = _params(d, controller_on=False)
    L = P.layout
    Jn = _jacobian(P, _equilibrium(d, P))
    # linear state -> nonlinear state: theta_z is twice the quaternion's z part at first order
    where = {"omega_x": L.omega, "omega_y": L.omega + 1, "omega_z": L.omega + 2, "theta_z": L.quaternion + 3,
             "q0": L.q, "q0_dot": L.qdot, "u0": L.damper_u, "u0_dot": L.damper_udot}
    idx = [where[n] for n in names]
    scale = np.array([2.0 if n == "theta_z" else 1.0 for n in names])
    lin = Jn[np.ix_(idx, idx)] * scale[:, None] / scale[None, :]
    np.testing.assert_allclose(lin, A, rtol=1e-7, atol=1e-9 * np.max(np.abs(A)))
    # and the omitted states do not feed back: transverse attitude, rotor rate, quaternion scalar
    others = [i for i in range(L.size) if i not in idx]
    assert np.max(np.abs(Jn[np.ix_(idx, others)])) < 1e-9 * np.max(np.abs(A))
    # the point mass's products of inertia at rest cancel against the rigid remainder's: the total inertia
    # at rest is the [vehicle] matrix, with Ixz alone (what the linear model uses)
    dm = d.vehicle.damper
    P_mass = np.array(point_mass_inertia(dm.mass, dm.position))
    J_total = np.array(d.vehicle.inertia_matrix(rigid=True)) + P_mass
    np.testing.assert_allclose(J_total, d.vehicle.inertia_matrix(), atol=1e-12)
    assert J_total[0, 1] == 0 and J_total[1, 2] == 0 and abs(P_mass[0, 1]) > 0.1


def test_closed_loop_roots_are_eigenvalues_of_the_nonlinear_jacobian():
    """With the loop closed, every root of closed_loop_eigenvalues is an eigenvalue of the nonlinear
    model's Jacobian (which adds only zeros: transverse attitude, rotor rate, quaternion scalar)."""
    d = design(GENERAL)
    P = _params(d, controller_on=True)
    mu = np.linalg.eigvals(_jacobian(P, _equilibrium(d, P)))
    b = one_point(d.vehicle, d.controller)
    lam = closed_loop_eigenvalues(b, passive=True)[0]
    assert lam.size == mu.size - 4
    for z in lam:
        assert np.min(np.abs(mu - z)) < 1e-6 * max(abs(z), 1e-3)
    nut = exact_roots(b, passive=True)[0].root[0]
    assert np.min(np.abs(mu - nut)) < 1e-6 * abs(nut)


# --- the characteristic function ------------------------------------------------------------------

def test_matrix_path_equals_dipole_path_without_a_damper():
    """Phi and Phi' from the polynomial matrix equal the dipole form (to round-off) for every point of a
    batch with nutation, two flexible modes and a dedamper, at several s and eps (negative too)."""
    d = design(flex_modes=[{"frequency": "0.9 Hz", "effective_inertia": 4.0, "zeta": 0.02},
                           {"frequency": "4 Hz", "effective_inertia": 2.0}],
               passive={"time_constant": "-700 s"})
    rng = np.random.default_rng(3)
    b = make_batch(d, {"vehicle.spin_rate": rng.uniform(2, 12, 25), "vehicle.Ixz_payload": rng.uniform(5, 60, 25)})
    assert not uses_matrix(b, "coupled", True)
    for s in (0.3 + 1.4j, -0.02 + 3.3j, 2.0 + 25j, 0.1j):
        z = np.full(b.n, s)
        for eps in (0.0, 0.37, 1.0, -0.2):
            for passive in (False, True):
                a, m = characteristic(b, z, eps, "coupled", passive), characteristic_matrix(b, z, eps, passive)
                np.testing.assert_allclose(m.v, a.v, rtol=1e-12)
                np.testing.assert_allclose(m.d, a.d, rtol=1e-12)


def test_matrix_path_equals_dipole_path_for_a_single_axis_body():
    from dualspin import load_example
    d = load_example("paper_pointing")
    b = one_point(d.vehicle, d.controller)
    z = np.array([3.0 + 100j])
    a, m = characteristic(b, z, 0.6, "coupled", True), characteristic_matrix(b, z, 0.6, True)
    np.testing.assert_allclose(m.v, a.v, rtol=1e-12)
    np.testing.assert_allclose(m.d, a.d, rtol=1e-12)


def test_damper_characteristic_derivative_and_linearity_in_eps():
    """With a damper: Phi' (dual Gaussian elimination) is the derivative of Phi, Phi is linear in eps
    (the continuation's premise), and its roots are the closed-loop eigenvalues."""
    d = design(GENERAL, controller=BASE["controller"] | {"stages": BASE["controller"]["stages"]
                                                         + [{"type": "delay", "time": 0.04}]})
    b = make_batch(d, {"damper.stiffness": np.array([5.0, 20.0, 80.0])})
    assert uses_matrix(b, "coupled", True) and not uses_matrix(b, "coupled", False)
    s = np.array([0.1 + 3.2j, -0.05 + 3.5j, 1.0 + 0.5j])
    h = 1e-6
    f = characteristic(b, s, 0.8, "coupled", True)
    fd = (characteristic(b, s + h, 0.8, "coupled", True).v - characteristic(b, s - h, 0.8, "coupled", True).v) / (2 * h)
    np.testing.assert_allclose(f.d, fd, rtol=1e-7)
    f0, f1, fm = (characteristic(b, s, e, "coupled", True).v for e in (0.0, 1.0, 0.5))
    np.testing.assert_allclose(fm, 0.5 * (f0 + f1), rtol=1e-12)
    lam = closed_loop_eigenvalues(b, passive=True)
    for i in range(b.n):
        phi = characteristic(b.take(np.array([i] * lam.shape[1])), lam[i], 1.0, "coupled", True)
        near = np.abs(lam[i]) * 0.04 < 2          # the Pade approximant holds there
        assert np.all(np.abs(phi.v / phi.d)[near] < 1e-8 * np.abs(lam[i])[near])


# --- the root solver ------------------------------------------------------------------------------

def test_vectorised_damper_roots_newton_equals_continuation_and_eigenvalues():
    """A sweep over spin rate and damper stiffness (with a flexible mode crossing nutation): the Newton
    path, the continuation path and the eigenvalues give the same roots for every point and mode."""
    d = design(GENERAL, flex_modes=[{"frequency": "1.2 Hz", "effective_inertia": 4.0, "zeta": 0.005}])
    n = 160
    rng = np.random.default_rng(7)
    values = {"vehicle.spin_rate": np.linspace(20, 120, n) * 2 * math.pi / 60,
              "damper.stiffness": rng.permutation(np.geomspace(3, 300, n))}
    b = make_batch(d, values)
    modes = closed_forms(b)
    fast = exact_roots(b, modes, passive=True)
    slow = exact_roots(b, modes, passive=True, force_fallback=True)
    lam = closed_loop_eigenvalues(b, passive=True)
    for f, s in zip(fast, slow):
        np.testing.assert_allclose(f.root, s.root, rtol=1e-9)
        assert np.max(np.min(np.abs(lam - f.root[:, None]), axis=1) / np.abs(f.root)) < 1e-9
    assert np.mean(fast[0].method == NEWTON) > 0.8           # the seeds are good: continuation is the exception
    # every point as its own design: the batch is the per-point solver
    for i in (0, 57, 131):
        raw = d.raw
        for k, v in values.items():
            raw = set_path(raw, k, float(v[i]))
        di = design_from_dict(raw)
        one = exact_roots(one_point(di.vehicle, di.controller), passive=True)
        for f, o in zip(fast, one):
            assert o.root[0] == pytest.approx(f.root[i], rel=1e-10)


def test_a_locked_damper_gives_the_damper_free_roots():
    """A very stiff damper (k/m = 1e8 (rad/s)^2) does not move: net root = damper-free root, and the
    loop-only root (damper locked by definition) is the damper-free root exactly."""
    free = analyze(design().vehicle, design().controller).nutation.data
    d = design(damper(2.0, (0.4, -0.6, 0.9), (0.6, 0.3, 0.5)) | {"stiffness": 2e8, "damping": 1.0})
    stiff = analyze(d.vehicle, d.controller).nutation.data
    assert stiff["tau_exact_s"] == pytest.approx(free["tau_exact_s"], rel=1e-12)
    assert stiff["tau_net_exact_s"] == pytest.approx(free["tau_exact_s"], rel=1e-6)


def test_uncoupled_start_is_the_nutation_with_damper_root():
    """At eps = 0 Phi's nutation root is the root of the nutation-and-damper block nearest j omega_n:
    Phi vanishes there, whatever the loop."""
    d = design(damper(zeta=0.05))
    b = one_point(d.vehicle, d.controller)
    m = closed_forms(b)[0]
    s0 = m.uncoupled_net
    assert abs(s0 - 1j * OMEGA_N) < 0.1 * OMEGA_N and s0.real < 0
    f = characteristic(b, s0, 0.0, "coupled", True)
    assert abs(f.v[0] / f.d[0]) < 1e-10 * abs(s0[0])
    g = characteristic(b, s0, 1.0, "coupled", True)
    assert abs(g.v[0] / g.d[0]) > 1e-6 * abs(s0[0])                  # and it is not a root at eps = 1


# --- analyze against the nonlinear simulation -----------------------------------------------------

def test_analyze_with_damper_matches_nonlinear_simulation():
    """tau_net_exact (loop + damper) within 1 % of the decay fitted to the nonlinear simulation."""
    d = design(damper())
    n = analyze(d.vehicle, d.controller).nutation.data
    assert n["loop_rate_per_s"] > 0.3 / n["tau_net_exact_s"]       # the loop is on and matters
    assert n["tau_net_exact_s"] < 0.6 * n["tau_exact_s"]          # and so does the damper
    r = simulate(d, SimOptions(model="nonlinear", duration=600.0))
    assert r.momentum_drift < 1e-9
    assert r.nutation_fit.tau == pytest.approx(n["tau_net_exact_s"], rel=0.01)
    # the damper-free answer is far off: the defect this fixes
    assert abs(r.nutation_fit.tau - n["tau_exact_s"]) > 0.5 * r.nutation_fit.tau


def test_analyze_json_has_the_energy_sink():
    d = design(damper())
    out = json.loads(json.dumps(analyze(d.vehicle, d.controller).to_dict(), default=float))
    sink = out["nutation"]["energy_sink"]
    assert set(sink) >= {"tau_s", "stabilizing", "method"}
    assert sink["stabilizing"] is True and sink["tau_s"] > 0
    assert out["nutation"]["energy_sink_tau_s"] == sink["tau_s"]
    # Eq. 20: 1/tau_net = 1/tau_dcs + 1/tau_sink (no [passive])
    nut = out["nutation"]
    assert 1 / nut["tau_net_closed_form_s"] == pytest.approx(1 / nut["tau_closed_form_s"] + 1 / sink["tau_s"],
                                                             rel=1e-12)
    assert analyze(design().vehicle, design().controller).to_dict()["nutation"]["energy_sink"] is None


# --- the energy-sink estimate ---------------------------------------------------------------------

def _loop_open(b):
    return replace(b, num=[np.zeros(b.n)], den=[np.ones(b.n)], delay=np.zeros(b.n))


@pytest.mark.parametrize("position,axis", [((0, 0, 1.0), (1, 0, 0)),            # transverse coupling only
                                           ((0.4, -0.6, 0.9), (0.6, 0.3, 0.5)),  # every component
                                           ((1.0, 0, 0), (0, 1, 0))])            # spin-axis coupling only
def test_energy_sink_is_the_first_order_damper_decay_with_the_loop_open(position, axis):
    """Loop open, weak damper (coupling q < 0.005): the energy-sink rate is the exact damper-induced
    decay rate of the open-loop nutation root within 1 %."""
    b = _loop_open(one_point(design(damper(2.0, position, axis)).vehicle, design().controller))
    m = closed_forms(b)[0]
    assert m.sink_coupling[0] < 0.005
    exact_rate = -open_loop_roots(b, passive=True)[0][0].real
    assert exact_rate * m.tau_sink[0] == pytest.approx(1.0, rel=0.01)


def test_energy_sink_error_is_first_order_in_the_coupling():
    """Transverse damper, loop open: a quarter of the mass (coupling q / 4) gives a quarter of the error."""
    err = []
    for mass in (0.5, 2.0):
        b = _loop_open(one_point(design(damper(mass)).vehicle, design().controller))
        m = closed_forms(b)[0]
        err.append(abs(-open_loop_roots(b, passive=True)[0][0].real * m.tau_sink[0] - 1))
    assert err[0] == pytest.approx(err[1] / 4, rel=0.1)


def test_energy_sink_with_the_loop_on_transverse_damper():
    """Loop on, a damper with no spin-axis coupling (b x n along y): within 2 % of the damper's exact
    contribution 1/tau_net_exact - 1/tau_exact (loop on, damper free vs locked)."""
    d = design(damper())
    n = analyze(d.vehicle, d.controller).nutation.data
    contribution = 1 / n["tau_net_exact_s"] - 1 / n["tau_exact_s"]
    assert contribution * n["energy_sink_tau_s"] == pytest.approx(1.0, rel=0.02)
    assert n["tau_net_closed_form_s"] == pytest.approx(n["tau_net_exact_s"], rel=0.02)


def test_a_payload_damper_always_damps_nutation_with_the_loop_open():
    """No payload damper destabilises the nutation of the despun vehicle with the loop open: the
    quadratic energy is positive definite, the gyroscopic terms do no work, the dashpot only dissipates
    (Lyapunov). Random dampers (orientation, mass, tuning, damping): the open-loop nutation root decays
    and the energy sink says so."""
    rng = np.random.default_rng(11)
    tried = 0
    while tried < 40:
        dm = damper(rng.uniform(0.5, 20), rng.normal(scale=0.8, size=3), rng.normal(size=3), rng.uniform(0.3, 3),
                    rng.uniform(0.01, 2))
        try:
            d = design(dm)
        except (ConfigError, ModelError):   # more damper inertia than the payload's Izz holds: not a vehicle
            continue
        tried += 1
        b = _loop_open(one_point(d.vehicle, d.controller))
        m = closed_forms(b)[0]
        lam = np.linalg.eigvals(state_matrices(b.plant)[0][0])
        osc = lam[np.abs(lam) > 1e-9 * OMEGA_N]
        assert np.all(osc.real < 0)                       # every non-rigid plant root decays
        assert open_loop_roots(b, passive=True)[0][0].real < 0
        assert m.tau_sink[0] > 0


def test_a_spin_axis_damper_can_lower_the_loops_nutation_damping():
    """What the energy sink cannot see: a damper coupled only to the despin axis (b x n along z), tuned
    near omega_n and lightly damped, *lowers* the net nutation damping with the loop on (it changes the
    loop's phase at nutation, like a flexible mode of the despin axis). The exact root says so and the
    nonlinear simulation agrees within 1 %; the energy sink (passive dissipation only) says it adds
    damping. Scans found no case where such a damper turns a loop-stable nutation unstable."""
    d = design({"mass": 2.0, "position": [1.0, 0.0, 0.0], "axis": [0.0, 1.0, 0.0], "stiffness": 23.6,
                "damping": 0.135})
    n = analyze(d.vehicle, d.controller).nutation.data
    assert n["tau_net_exact_s"] > 1.15 * n["tau_exact_s"]          # less damping with the damper free
    assert n["energy_sink"]["stabilizing"] and n["energy_sink_coupling"] < 0.1
    assert n["tau_net_closed_form_s"] < 0.6 * n["tau_net_exact_s"]  # the first-order estimate is wrong here
    r = simulate(d, SimOptions(model="nonlinear", duration=900.0))
    assert r.nutation_fit.tau == pytest.approx(n["tau_net_exact_s"], rel=0.01)


# --- params: sweeps over the damper ---------------------------------------------------------------

def test_damper_keys_are_variable_parameters():
    d = design(damper())
    p = design_parameters(d)
    assert {"damper.mass", "damper.stiffness", "damper.damping"} <= set(p)
    assert [parameter_kind(d, f"damper.{k}") for k in ("mass", "stiffness", "damping")] == \
        ["mass", "stiffness", "damping"]
    with pytest.raises(ConfigError) as e:
        parameter_kind(d, "damper.position")
    assert e.value.key == "damper.position"
    with pytest.raises(ConfigError) as e:
        make_batch(d, {"damper.stiffness": np.array([10.0, -1.0])})
    assert e.value.key == "damper.stiffness"
    b = make_batch(d, {"damper.mass": np.array([2.0, 3000.0, -1.0])}, collect_invalid=True)
    assert list(b.valid) == [True, False, False] and b.invalid == {"damper.mass": 2}
    cols, _ = evaluate_batch(b)                 # the invalid points do not poison the valid one
    assert cols["nutation.tau_net_exact_s"][0] == pytest.approx(
        analyze(d.vehicle, d.controller).nutation.tau_net_exact, rel=1e-9)


def test_sweep_over_damper_stiffness_agrees_with_analyze():
    d = design(damper())
    ks = np.linspace(5.0, 60.0, 6)
    cols, _ = evaluate_batch(make_batch(d, {"damper.stiffness": ks}))
    for i, k in enumerate(ks):
        di = design(damper() | {"stiffness": float(k)})
        n = analyze(di.vehicle, di.controller).nutation.data
        for key in ("tau_net_exact_s", "tau_exact_s", "tau_net_closed_form_s", "energy_sink_tau_s",
                    "loop_rate_per_s"):
            assert cols[f"nutation.{key}"][i] == pytest.approx(n[key], rel=1e-9), key
    # the damper tuned near omega_n (k = m omega_n^2 = 22.7 N/m) damps most
    best = ks[np.argmin(cols["nutation.tau_net_exact_s"])]
    assert abs(best - 2.0 * OMEGA_N**2) < 11.0


def test_cli_sweep_varies_damper_stiffness(tmp_path):
    from dualspin.config import to_toml
    d = design(damper())
    path = tmp_path / "damper.toml"
    path.write_text(to_toml(d.raw))
    out = forkcli.run(["sweep", str(path), "--vary", "damper.stiffness=10N/m:40N/m:4", "--exact", "--json"], check=True)
    pts = json.loads(out.stdout)["points"]
    assert [p["damper.stiffness"] for p in pts] == pytest.approx([10.0, 20.0, 30.0, 40.0])
    di = design(damper() | {"stiffness": 30.0})
    assert pts[2]["nutation.tau_net_exact_s"] == pytest.approx(
        analyze(di.vehicle, di.controller).nutation.tau_net_exact, rel=1e-9)


@pytest.mark.parametrize("index", range(6))
def test_the_coupled_phi_is_linear_in_the_coupling(index):
    """The continuation's tangent reads dPhi/deps as Phi(s; eps + 1) - Phi(s; eps): the coupled
    model's Phi is linear in eps, in the dipole form and in the polynomial matrix of a damper with
    its dissipation (a generated damper vehicle and a generated vehicle with flexible modes and
    passive damping), at points s off and near the roots."""
    from .vehicles import damper_config, random_config

    for cfg, passive in ((damper_config(index), True), (random_config(index), True), (random_config(index), False)):
        d = design_from_dict(cfg)
        b = one_point(d.vehicle, d.controller)
        rng = np.random.default_rng(index)
        s = np.concatenate([rng.normal(0, 1, 4) + 1j * rng.uniform(0.1, 60, 4), [0.01 + 2.7j, -0.3 + 20j]])
        bb = b.take(np.zeros(s.size, int))
        phi = {e: characteristic(bb, s, e, "coupled", passive, derivative=False) for e in (0.0, 0.3, 0.7, 1.0)}
        scale = np.maximum.reduce([np.abs(v) for v in phi.values()])
        for e in (0.3, 0.7):
            np.testing.assert_allclose((phi[e] - ((1 - e) * phi[0.0] + e * phi[1.0])) / scale, 0, atol=1e-12)
    d = design_from_dict(damper_config(index))
    assert uses_matrix(one_point(d.vehicle, d.controller), "coupled", True)      # the matrix path was tried
