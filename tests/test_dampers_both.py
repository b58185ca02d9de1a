"""Dampers on both bodies: configuration, the periodic linear model, Floquet exponents, the energy sink.

* ``[[dampers]]`` with ``body``, the rotor damper's validity rules, ``[passive]`` per body, the
  variable keys ``dampers.I.*``;
* the periodic linear model (:func:`dualspin.core.plant.periodic_matrices`) against a finite-difference
  Jacobian of the nonlinear equations of motion written out here (independently of both the model
  and the compiled simulation), and against :func:`~dualspin.core.plant.state_matrices` without rotor
  dampers;
* Floquet exponents (:mod:`dualspin.core.floquet`): equal to the eigenvalues without rotor dampers
  (any period), equal to the rotor-frame time-invariant model's for an axisymmetric payload, the
  monodromy against DOP853 on the matrix equation, and against the compiled nonlinear simulation;
* the energy-sink criterion with dampers on both bodies against the exact loop-open contribution on
  generated oblate and prolate vehicles: the sign always, the error first order in the damper masses.
"""

from __future__ import annotations

import copy
import inspect
import json
import math
from dataclasses import replace

import numpy as np
import pytest

from dualspin import analyze
from dualspin.config import design_from_dict
from dualspin.core import closedform as ix
from dualspin.core import floquet as fq
from dualspin.core.charfn import Batch
from dualspin.core.plant import PlantParams, periodic_matrices, rotor_state_names, state_matrices, state_names
from dualspin.core.solve import closed_forms, closed_loop_eigenvalues, exact_roots, open_loop_roots
from dualspin.errors import ConfigError, ModelError
from dualspin.params import design_parameters, make_batch, one_point, parameter_kind
from dualspin.plant import plant_params
from dualspin.textout import analysis_text
from dualspin.vehicle import Damper, DualSpinVehicle, FlexMode

SPIN = 30 * 2 * math.pi / 60                                     # rad/s
IXX, IYY, IZZ, IZR, IXZ = 1400.0, 1300.0, 150.0, 1800.0, 40.0     # kg m^2: an oblate vehicle (Izz^R > I_T)
LAM_R = IZR * SPIN / math.sqrt(IXX * IYY) - SPIN                   # nutation seen in the rotor (> 0: oblate)
LOOP = {"gain": 50.0, "stages": [{"type": "lead", "tau": 3.0}, {"type": "integral", "omega": 0.1},
                                 {"type": "lowpass2", "omega": 15.0, "zeta": 0.7}]}
N_AXIS = (-0.36, 0.48, 0.8)                                        # no radial part for a rest point along (0.8, 0.6, 0)
ROTOR = {"body": "rotor", "mass": 3.0, "position": [0.8, 0.6, 0.0], "axis": list(N_AXIS),
         "stiffness": 3.0 * LAM_R**2 + 3.0 * SPIN**2 * (N_AXIS[0] ** 2 + N_AXIS[1] ** 2),   # tuned to LAM_R
         "damping": 2 * 0.3 * 3.0 * LAM_R}
PAYLOAD = {"mass": 2.0, "position": [0.0, 0.0, 1.0], "axis": [1.0, 0.0, 0.0], "stiffness": 2.0 * 4.0**2,
           "damping": 2 * 0.3 * 2.0 * 4.0}


def raw(dampers=(ROTOR, PAYLOAD), **extra) -> dict:
    d = {"vehicle": {"Ixx": IXX, "Iyy": IYY, "Izz_payload": IZZ, "Izz_rotor": IZR, "Ixz_payload": IXZ,
                     "spin_rate": SPIN}, "controller": copy.deepcopy(LOOP)}
    if dampers:
        d["dampers"] = copy.deepcopy(list(dampers))
    return d | extra


# --- configuration and vehicle ------------------------------------------------------------------

def test_dampers_list_bodies_and_the_single_table():
    d = design_from_dict(raw())
    v = d.vehicle
    assert [x.body for x in v.dampers] == ["rotor", "payload"]
    assert v.rotor_dampers == (v.dampers[0],) and v.payload_dampers == (v.dampers[1],)
    assert v.damper is v.dampers[0]                                   # compatibility: the first damper
    one = design_from_dict(raw(()) | {"damper": PAYLOAD})
    assert one.vehicle.dampers == (one.vehicle.damper,) and one.vehicle.damper.body == "payload"
    with pytest.raises(ConfigError) as e:
        design_from_dict(raw() | {"damper": PAYLOAD})
    assert e.value.key == "dampers"
    with pytest.raises(ModelError) as e:
        design_from_dict(raw([ROTOR | {"body": "stator"}]))
    assert e.value.key == "dampers.0.body"


@pytest.mark.parametrize("change, key", [
    ({"position": [0.8, 0.6, 0.1]}, "dampers.0.position"),       # off the plane z = 0: a spinning product of inertia
    ({"axis": [0.6, 0.8, 0.0]}, "dampers.0.axis"),               # a radial component: the spin loads the spring
    ({"stiffness": 1.0}, "dampers.0.stiffness"),                  # weaker than the centrifugal softening
    ({"mass": 2000.0, "stiffness": 1e6}, "dampers.0.mass"),       # m |b|^2 beyond the rotor's inertia
])
def test_a_rotor_damper_must_leave_the_nominal_motion_an_equilibrium(change, key):
    with pytest.raises(ModelError) as e:
        design_from_dict(raw([ROTOR | change]))
    assert e.value.key == key
    with pytest.raises(ModelError) as e:                          # the single table names its own key
        design_from_dict(raw(()) | {"damper": ROTOR | change})
    assert e.value.key == key.replace("dampers.0", "damper")


def test_vehicle_inertias_include_the_rotor_damper_averaged_over_a_revolution():
    v = design_from_dict(raw()).vehicle
    rd, pd = v.dampers
    b2 = sum(x * x for x in rd.position)
    J, Jr = np.array(v.inertia_matrix()), np.array(v.inertia_matrix(rigid=True))
    P = np.array(pd.inertia_at_rest())
    np.testing.assert_allclose(J - Jr - P, np.diag([rd.mass * b2 / 2, rd.mass * b2 / 2, 0.0]), atol=1e-12)
    assert v.rotor_inertia() - v.rotor_inertia(rigid=True) == pytest.approx(rd.mass * b2)


def test_passive_time_constants_per_body_add_their_rates():
    d = design_from_dict(raw((), passive={"payload_time_constant": "800 s", "rotor_time_constant": "-3000 s"}))
    assert d.vehicle.passive.rate == pytest.approx(1 / 800 - 1 / 3000)
    assert plant_params(d.vehicle).sigma == pytest.approx(1 / 800 - 1 / 3000)
    n = analyze(d.vehicle, d.controller).to_dict()["nutation"]
    assert n["passive"] == {"time_constant_s": None, "payload_time_constant_s": 800.0,
                            "rotor_time_constant_s": -3000.0, "rate_per_s": pytest.approx(1 / 800 - 1 / 3000)}
    assert n["tau_passive_s"] == pytest.approx(1 / (1 / 800 - 1 / 3000))
    keys = design_parameters(d)
    assert "passive.payload_time_constant" in keys and "passive.time_constant" not in keys
    with pytest.raises(ConfigError) as e:
        design_from_dict(raw((), passive={}))
    assert e.value.key == "passive.time_constant"


def test_damper_keys_of_the_list_vary_like_the_single_table():
    d = design_from_dict(raw())
    p = design_parameters(d)
    assert {f"dampers.{i}.{k}" for i in (0, 1) for k in ("mass", "stiffness", "damping")} <= set(p)
    assert parameter_kind(d, "dampers.1.stiffness") == "stiffness"
    ks = np.array([20.0, 32.0, 50.0])
    cols_b = make_batch(d, {"dampers.1.stiffness": ks})
    assert cols_b.plant.damper_stiffness.shape == (1, 3) and cols_b.plant.rotor_damper_stiffness.shape == (1, 3)
    from dualspin.results import evaluate_batch
    cols, _ = evaluate_batch(cols_b)
    for i, k in enumerate(ks):
        one = design_from_dict(raw((ROTOR, PAYLOAD | {"stiffness": float(k)})))
        c1, _ = evaluate_batch(one_point(one.vehicle, one.controller))
        assert cols["nutation.net_root_re"][i] == pytest.approx(c1["nutation.net_root_re"][0], rel=1e-9)
    bad = make_batch(d, {"dampers.0.stiffness": np.array([ROTOR["stiffness"], 1.0])}, collect_invalid=True)
    assert list(bad.valid) == [True, False] and bad.invalid == {"dampers.0.stiffness": 1}


# --- the periodic linear model against the nonlinear equations ----------------------------------------

def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _nonlinear_rhs(y, v, Tz=0.0):
    """d/dt of y = [w (3), w_s, phi, q (m), q' (m), u (nd), u' (nd)] by the nonlinear equations of motion
    (Kane and Levinson 1985, ch. 2), loop open with the torque T_z on the payload (-T_z on the rotor):

        J w' + e_z (Izz^R w_s' + d.q'') + w x (J w + e_z (Izz^R w_s + d.q')) + sum m r x a = 0
        Izz^R w_s' + sum_rotor m e_z . (r x a) = -T_z,   q'' + 2 zeta w q' + w^2 q + d w_z' = 0
        m n_p . a = -k u - c u',  r = C (b + u n), n_p = C n, C = I or R_z(phi), phi' = w_s - w_z
        a = dOmega x r + u'' n_p + Omega x ((Omega - w) x r) + w x (Omega x r) + 2 u' Omega x n_p

    with Omega = w (payload) or (w_x, w_y, w_s) (rotor); J and Izz^R the rigid parts. The equations
    are linear in the accelerations: their matrix by unit vectors, then one solve."""
    nm, nd = v["nm"], len(v["dampers"])
    w, ws, phi = y[0:3], y[3], y[4]
    q, qd = y[5:5 + nm], y[5 + nm:5 + 2 * nm]
    u, ud = y[5 + 2 * nm:5 + 2 * nm + nd], y[5 + 2 * nm + nd:]
    ez = np.array([0.0, 0.0, 1.0])

    def residual(X):
        dw, dws, qdd, udd = X[0:3], X[3], X[4:4 + nm], X[4 + nm:]
        mom = v["J"] @ dw + ez * (v["Izr"] * dws + v["delta"] @ qdd) + np.cross(
            w, v["J"] @ w + ez * (v["Izr"] * ws + v["delta"] @ qd))
        ax, damp = v["Izr"] * dws + Tz, []
        for j, dm in enumerate(v["dampers"]):
            rot = dm.on_rotor
            C = _rz(phi) if rot else np.eye(3)
            Om = np.array([w[0], w[1], ws]) if rot else w
            dOm = np.array([dw[0], dw[1], dws]) if rot else dw
            r = C @ (np.array(dm.position) + u[j] * np.array(dm.axis))
            n_p = C @ np.array(dm.axis)
            a = (np.cross(dOm, r) + udd[j] * n_p + np.cross(Om, np.cross(Om - w, r)) + np.cross(w, np.cross(Om, r))
                 + 2 * ud[j] * np.cross(Om, n_p))
            mom = mom + dm.mass * np.cross(r, a)
            ax = ax + (dm.mass * np.cross(r, a) @ ez if rot else 0.0)
            damp.append(dm.mass * (n_p @ a) + dm.stiffness * u[j] + dm.damping * ud[j])
        flex = qdd + 2 * v["zeta"] * v["omega"] * qd + v["omega"] ** 2 * q + v["delta"] * dw[2]
        return np.concatenate([mom, [ax], flex, damp])

    n_acc = 4 + nm + nd
    r0 = residual(np.zeros(n_acc))
    M = np.stack([residual(e) - r0 for e in np.eye(n_acc)], axis=1)
    X = np.linalg.solve(M, -r0)
    return np.concatenate([X[0:3], [X[3]], [ws - w[2]], qd, X[4:4 + nm], ud, X[4 + nm:]])


GENERAL = DualSpinVehicle(
    Izz_payload=IZZ, Ixx=IXX, Iyy=IYY, Izz_rotor=900.0, Ixz_payload=IXZ, spin_rate=50 * 2 * math.pi / 60,
    flex_modes=(FlexMode(1.5, 3.0, 0.01),),
    dampers=(Damper(3.0, (0.4, -0.6, 0.9), (0.6, 0.3, 0.5), 20.0, 2.0),
             Damper(2.0, (0.8, 0.5, 0.0), (-0.5, 0.8, 0.7), 300.0, 3.0, body="rotor"),
             Damper(1.0, (-0.2, 0.5, -0.8), (0.0, 0.8, -0.6), 9.0, 0.5),
             Damper(1.5, (-0.3, 0.7, 0.0), (0.0, 0.0, 1.0), 120.0, 1.0, body="rotor")))


@pytest.mark.parametrize("t", [0.0, 0.37, 1.1])
def test_periodic_model_is_the_jacobian_of_the_nonlinear_equations(t):
    """periodic_matrices(t) = d(rhs)/dy along the nominal motion (payload at rest, rotor at Omega, phi =
    Omega t), every entry; B(t) = d(rhs)/dT_z; the rotor rate and angle feed back nowhere; the nominal
    motion is an equilibrium (two payload dampers anywhere, two rotor dampers with a tangential and an
    axial axis component, given interleaved)."""
    v = GENERAL
    W = v.spin_rate
    ref = {"nm": 1, "J": np.array(v.inertia_matrix(rigid=True)), "Izr": v.rotor_inertia(rigid=True),
           "delta": np.sqrt([3.0]), "zeta": np.array([0.01]), "omega": np.array([2 * math.pi * 1.5]),
           "dampers": list(v.dampers)}
    y0 = np.zeros(15)
    y0[3], y0[4] = W, W * t
    f0 = _nonlinear_rhs(y0, ref)
    assert np.max(np.abs(np.delete(f0, 4))) < 1e-12 and f0[4] == pytest.approx(W)
    h = 1e-6
    Jn = np.stack([(_nonlinear_rhs(y0 + h * e, ref) - _nonlinear_rhs(y0 - h * e, ref)) / (2 * h)
                   for e in np.eye(15)], axis=1)
    names = state_names(True, 1, 2) + rotor_state_names(2)
    # the nonlinear state has the dampers in the vehicle's order (payload, rotor, payload, rotor)
    where = {"omega_x": 0, "omega_y": 1, "omega_z": 2, "q0": 5, "q0_dot": 6, "u0": 7, "u0_dot": 11,
             "ur0": 8, "ur0_dot": 12, "u1": 9, "u1_dot": 13, "ur1": 10, "ur1_dot": 14}
    keep = [i for i, n in enumerate(names) if n != "theta_z"]     # the loop is open: theta_z feeds back nowhere
    idx = [where[names[i]] for i in keep]
    A, B, iz = periodic_matrices(plant_params(v), t)
    assert names[iz] == "theta_z" and not np.any(A[:, iz])
    np.testing.assert_allclose(Jn[np.ix_(idx, idx)], A[np.ix_(keep, keep)], rtol=0, atol=1e-8 * np.max(np.abs(A)))
    assert np.max(np.abs(Jn[np.ix_(idx, [3, 4])])) < 1e-8 * np.max(np.abs(A))       # w_s and phi
    bT = (_nonlinear_rhs(y0, ref, 1e-3) - _nonlinear_rhs(y0, ref, -1e-3)) / 2e-3
    np.testing.assert_allclose(bT[idx], B[keep], rtol=0, atol=1e-12 * np.max(np.abs(B)))
    A2, _, _ = periodic_matrices(plant_params(v), t + 2 * math.pi / W)              # one revolution later
    np.testing.assert_allclose(A2, A, rtol=0, atol=1e-9 * np.max(np.abs(A)))


def test_without_rotor_dampers_the_periodic_model_is_the_time_invariant_one():
    """Built independently: payload dampers, modes and passive damping give state_matrices at any time."""
    v = replace(GENERAL, dampers=GENERAL.payload_dampers, passive=None)
    p = plant_params(v)._replace(sigma=np.array(0.002))
    A, B, iz = state_matrices(p)
    At, Bt, izt = periodic_matrices(p, np.array([0.0, 0.3, 7.0]))
    assert iz == izt
    np.testing.assert_allclose(At, np.broadcast_to(A, At.shape), rtol=1e-13, atol=1e-13 * np.max(np.abs(A)))
    np.testing.assert_allclose(Bt, np.broadcast_to(B, Bt.shape), rtol=1e-13, atol=0)
    # at zero rotor-damper coupling: the time-invariant model plus decoupled rotor dampers
    A0, _, _ = periodic_matrices(plant_params(GENERAL), np.array([0.0, 0.5]), coupling=0.0)
    n = A.shape[0]
    A_ref, _, _ = state_matrices(plant_params(GENERAL))
    np.testing.assert_allclose(A0[:, :n, :n], np.broadcast_to(A_ref, (2, n, n)), rtol=1e-13, atol=1e-14)
    assert not np.any(A0[:, :n, n:]) and not np.any(A0[:, n:, :n])


# --- Floquet exponents ------------------------------------------------------------------------------

def test_vectorised_expm_is_scipys():
    from scipy.linalg import expm

    rng = np.random.default_rng(2)
    A = rng.normal(size=(40, 7, 7)) * rng.choice([0.01, 0.5, 3.0, 12.0], size=40)[:, None, None]
    A -= np.eye(7) * np.max(np.abs(np.linalg.eigvals(A)), axis=1)[:, None, None]
    E, Es = fq.expm(A), np.stack([expm(a) for a in A])
    assert np.max(np.abs(E - Es) / np.max(np.abs(Es), axis=(1, 2), keepdims=True)) < 1e-12


@pytest.mark.parametrize("spin", [0.7, 7.3, 40.0])
def test_floquet_equals_the_eigenvalue_without_rotor_dampers(spin):
    """Payload dampers only: the model is time-invariant, the Floquet exponent of any period
    T = 2 pi / spin on the branch of the eigenvalue is the eigenvalue (1e-9), and every multiplier is
    e^{lambda T} of a closed-loop eigenvalue."""
    d = design_from_dict(raw((PAYLOAD, PAYLOAD | {"position": [0.5, 0.4, -0.7], "axis": [0.0, 0.6, 0.8]})))
    b = one_point(d.vehicle, d.controller)
    b = replace(b, plant=b.plant._replace(spin=np.array([spin])))
    net = exact_roots(b, passive=True)[0].root
    fr = fq.exponents(b, net)
    assert abs(fr.root[0] - net[0]) < 1e-9 * abs(net[0]) and fr.ok[0]
    lam = closed_loop_eigenvalues(b, passive=True)[0]
    T = 2 * math.pi / spin
    z = np.exp(fr.exponents[0] * T)
    assert all(np.min(np.abs(z_ - np.exp(lam * T))) < 1e-9 * max(1.0, abs(z_)) for z_ in z)


def test_axisymmetric_payload_is_time_invariant_in_the_rotor_frame():
    """Ixx = Iyy, Ixz = 0, rotor dampers only, the loop closed: with P(t) = R_z(Omega t) on (w_x, w_y),
    A(t) = P A_R P^-1 + P' P^-1 with A_R = A(0) - P'(0) constant, so the monodromy is expm(A_R T)
    exactly (the Magnus product converges to it at fourth order), and the Floquet exponents are the
    eigenvalues of A_R modulo j Omega."""
    d = design_from_dict(raw((ROTOR, ROTOR | {"position": [0.0, -1.1, 0.0], "axis": [0.0, 0.0, 1.0],
                                              "stiffness": 50.0, "damping": 1.0}),
                             vehicle={"Ixx": IXX, "Iyy": IXX, "Izz_payload": IZZ, "Izz_rotor": IZR,
                                      "spin_rate": SPIN}))
    b = one_point(d.vehicle, d.controller)
    n = fq.closed_loop_periodic(b, 0.0).shape[-1]
    S = np.zeros((n, n))
    S[0, 1], S[1, 0] = -SPIN, SPIN                                  # P'(0) = Omega [e_z x] on (w_x, w_y)
    AR = fq.closed_loop_periodic(b, 0.0)[0] - S
    for t in (0.2, 1.3, 2.9):
        P = np.eye(n)
        P[:2, :2] = _rz(SPIN * t)[:2, :2]
        At = fq.closed_loop_periodic(b, t)[0]
        np.testing.assert_allclose(At, P @ AR @ P.T + S, rtol=0, atol=1e-12 * np.max(np.abs(AR)))
    T = 2 * math.pi / SPIN
    from scipy.linalg import expm

    Phi = expm(AR * T)
    err = [np.max(np.abs(fq.monodromy(b, K)[0] - Phi)) / np.max(np.abs(Phi)) for K in (64, 128, 256, 512)]
    assert all(12 < e0 / e1 < 20 for e0, e1 in zip(err, err[1:]))      # fourth order: 16 per halving of h
    assert err[-1] < 1e-9
    net = exact_roots(b, passive=True)[0].root
    fr = fq.exponents(b, net)
    lam = np.linalg.eigvals(AR)
    k = np.round((fr.root[0].imag - lam.imag) / SPIN)
    assert np.min(np.abs(lam + 1j * k * SPIN - fr.root[0])) < 1e-9 * abs(fr.root[0])


def test_monodromy_against_dop853_on_the_matrix_equation():
    """No frame makes it time-invariant (Ixx != Iyy, Ixz, payload and rotor dampers, a flexible mode,
    the loop closed): the Magnus monodromy equals scipy's DOP853 integration of Phi' = A(t) Phi."""
    from scipy.integrate import solve_ivp

    d = design_from_dict(raw(flex_modes=[{"frequency": "0.9 Hz", "effective_inertia": 3.0, "zeta": 0.01}]))
    b = one_point(d.vehicle, d.controller)
    n = fq.closed_loop_periodic(b, 0.0).shape[-1]
    T = 2 * math.pi / SPIN
    sol = solve_ivp(lambda t, y: (fq.closed_loop_periodic(b, t)[0] @ y.reshape(n, n)).ravel(), (0.0, T),
                    np.eye(n).ravel(), method="DOP853", rtol=1e-12, atol=1e-12)
    ref = sol.y[:, -1].reshape(n, n)
    Phi = fq.monodromy(b, 512)[0]
    np.testing.assert_allclose(Phi, ref, rtol=0, atol=1e-9 * np.max(np.abs(ref)))
    fr = fq.exponents(b, exact_roots(b, passive=True)[0].root)
    zr = np.linalg.eigvals(ref)
    assert np.min(np.abs(zr - np.exp(fr.root[0] * T))) < 1e-9 and fr.error[0] < 1e-10 * abs(fr.root[0])


def test_analyze_reports_the_floquet_exponent():
    d = design_from_dict(raw())
    a = analyze(d.vehicle, d.controller)
    n = a.to_dict()["nutation"]
    assert n["net_root_method"] == "floquet"
    assert n["floquet"]["period_s"] == pytest.approx(2 * math.pi / SPIN)
    b = one_point(d.vehicle, d.controller)
    fr = fq.exponents(b, exact_roots(b, passive=True)[0].root)
    assert n["net_root"]["re"] == pytest.approx(fr.root[0].real, rel=1e-9)
    assert n["tau_net_exact_s"] == pytest.approx(-1 / fr.root[0].real, rel=1e-9)
    assert n["open_root_re"] == pytest.approx(fq.exponents(b, open_loop_roots(b)[0], loop=False)
                                              .root[0].real, rel=1e-9)
    assert a.loop.closed_loop_stable == (n["floquet"]["max_multiplier"] < 1)
    text = analysis_text(a)
    assert f"Floquet exponent of the periodic linear model (rotor damper, period {2 * math.pi / SPIN:.4g} s" in text
    p = design_from_dict(raw((PAYLOAD,)))
    assert analyze(p.vehicle, p.controller).to_dict()["nutation"]["net_root_method"] == "eigenvalue"


nl = pytest.importorskip("dualspin.core.nonlinear")
HAS_DAMPERS = "dampers" in inspect.signature(nl.pack).parameters


@pytest.mark.skipif(not HAS_DAMPERS, reason="core.nonlinear.pack(dampers=) not available")
@pytest.mark.parametrize("vehicle", ["oblate", "prolate"])
def test_floquet_exponent_against_the_nonlinear_simulation(vehicle):
    """The compiled nonlinear model (payload and rotor dampers, the loop closed) decays (oblate: the rotor
    damper damps) or grows (prolate, example 1's vehicle: it drives nutation) at the Floquet exponent's
    rate, within 1 %."""
    from dualspin.core.fit import fit_decay
    from dualspin.core.solve import controller_matrices
    from dualspin.simulate import set_inertial_frame

    if vehicle == "oblate":
        d, duration = design_from_dict(raw()), 300.0
    else:
        w = 70 * 2 * math.pi / 60
        lam_r = abs(200 / 1000 * w - w)
        d = design_from_dict(raw((ROTOR | {"position": [1.0, 0.0, 0.0], "axis": [0.0, 0.0, 1.0], "mass": 2.0,
                                           "stiffness": 2.0 * lam_r**2, "damping": 2 * 0.3 * 2.0 * lam_r},),
                                 vehicle={"Ixx": "1000 slug*ft**2", "Iyy": "1000 slug*ft**2",
                                          "Izz_payload": "100 slug*ft**2", "Izz_rotor": "200 slug*ft**2",
                                          "Ixz_payload": "30 slug*ft**2", "spin_rate": "70 rpm"}))
        duration = 600.0
    v = d.vehicle
    n = analyze(v, d.controller).to_dict()["nutation"]
    assert n["net_root_method"] == "floquet" and (n["tau_net_exact_s"] > 0) == (vehicle == "oblate")
    Ac, Cc, Dc = controller_matrices(one_point(v, d.controller))
    rows = [[1.0 if x.on_rotor else 0.0, x.mass, *x.position, *x.axis, x.stiffness, x.damping] for x in v.dampers]
    P = nl.pack(np.array(v.inertia_matrix(rigid=True)), v.rotor_inertia(rigid=True), [], [], [], Ac[0], Cc[0],
                float(Dc[0]), 1.0, 0.0, dampers=np.array(rows))
    L = P.layout
    y0 = np.zeros(L.size)
    y0[L.omega], y0[L.rotor_rate] = 1e-3, v.spin_rate
    set_inertial_frame(y0, P)
    t = np.arange(0.0, duration, 0.05)
    Y, _, ok, _ = nl.integrate(y0, t, P, 1e-10, 1e-13, 0.01, 10**8)
    assert ok
    fit = fit_decay(t, Y[:, L.omega], 50.0)
    assert fit.tau == pytest.approx(n["tau_net_exact_s"], rel=0.01)


# --- the energy-sink criterion with dampers on both bodies -----------------------------------------

def _generated(rng, n: int, body: str) -> Batch:
    """``n`` random dual-spin vehicles, loop open, alternately oblate (Izz^R / I_T 1.2-1.7) and prolate
    (0.2-0.8), Ixx != Iyy, r 0.0005-0.03, 20-100 rpm, each with a damper on ``body`` ("payload",
    "rotor" or "both"): 0.5-3 kg, tuned to 0.8-1.25 times the nutation frequency its body sees, damping
    ratio 0.1-0.5; a payload damper anywhere along any axis, a rotor damper at 0.5-1.5 m in the plane
    z = 0 along a random mix of the tangential and axial directions."""
    cols = {k: [] for k in ("Ixx", "Iyy", "Izz", "Izr", "Ixz", "spin")}
    pd, rd = [], []
    for i in range(n):
        IT = rng.uniform(800, 2000)
        Ixx, Iyy = IT * rng.uniform(0.85, 1.15, 2)
        Izz = rng.uniform(0.05, 0.15) * IT
        Izr = min(rng.uniform(1.2, 1.7) if i % 2 == 0 else rng.uniform(0.2, 0.8), 1.7) * math.sqrt(Ixx * Iyy)
        Izr = min(Izr, Ixx + Iyy - Izz - 1.0)                      # the triangle inequality
        r = rng.uniform(0.0005, 0.03)
        Ixz = math.sqrt(r * Izz * Ixx) * rng.choice([-1.0, 1.0])
        spin = rng.uniform(20, 100) * 2 * math.pi / 60
        for k, x in zip(cols, (Ixx, Iyy, Izz, Izr, Ixz, spin)):
            cols[k].append(x)
        lam = Izr * spin / math.sqrt(Ixx * Iyy * (1 - r))
        m, w, z = rng.uniform(0.5, 3.0), lam * rng.uniform(0.8, 1.25), rng.uniform(0.1, 0.5)
        ax = rng.normal(size=3)
        pd.append((m, rng.normal(size=3), ax / np.linalg.norm(ax), m * w * w, 2 * z * m * w))
        th, a = rng.uniform(0, 2 * math.pi), rng.uniform(0.3, 1.0) * math.pi / 2 * rng.choice([-1.0, 1.0])
        b = rng.uniform(0.5, 1.5) * np.array([math.cos(th), math.sin(th), 0.0])
        axis = math.cos(a) * np.array([-math.sin(th), math.cos(th), 0.0]) + math.sin(a) * np.array([0.0, 0.0, 1.0])
        m, w, z = rng.uniform(0.5, 3.0), abs(lam - spin) * rng.uniform(0.8, 1.25), rng.uniform(0.1, 0.5)
        rd.append((m, b, axis, m * w * w + m * spin**2 * (axis[0] ** 2 + axis[1] ** 2), 2 * z * m * w))

    def arrays(rows):
        return (np.array([x[0] for x in rows])[None], np.array([x[1] for x in rows]).T[None],
                np.array([x[2] for x in rows]).T[None], np.array([x[3] for x in rows])[None],
                np.array([x[4] for x in rows])[None])
    f = lambda k: np.array(cols[k])  # noqa: E731
    e = np.zeros((0, n))
    p = PlantParams(True, f("Izz"), f("Ixx"), f("Iyy"), f("Ixz"), f("Izr") * f("spin"), np.zeros(n), e, e, e,
                    *(arrays(pd) if body != "rotor" else (None,) * 5),
                    *(arrays(rd) if body != "payload" else (None,) * 5),
                    f("spin"))
    return Batch(n, p, [np.zeros(n)], [np.ones(n)], np.zeros(n), True)


def _sink_and_exact(b: Batch):
    """(energy-sink rate, its coupling, the dampers' exact loop-open contribution -(Re s - Re s_free))."""
    modes = closed_forms(b)
    free = open_loop_roots(b, passive=False)[0]
    s = open_loop_roots(b, passive=True)[0]
    p = b.plant
    if p.has_rotor_damper:
        s = fq.exponents(b, s, loop=False).root
    rotor = dict(spin=p.spin, rotor_mass=p.rotor_damper_mass, rotor_position=p.rotor_damper_position,
                 rotor_axis=p.rotor_damper_axis, rotor_stiffness=p.rotor_damper_stiffness,
                 rotor_damping=p.rotor_damper_damping) if p.has_rotor_damper else {}
    d = (p.damper_coupling, p.damper_omega2, p.damper_rate) if p.has_damper else (None,) * 3
    rate, q = ix.energy_sink(p.Ixx, p.Iyy, p.Izz, p.Ixz, p.h, *d, 0.0, **rotor)
    return rate, q, -(s.real - free.real)


def _lighter(b: Batch, f: float) -> Batch:
    """The dampers' masses, springs and dashpots scaled by ``f`` (same tuning and damping ratio)."""
    p, rep = b.plant, {}
    for pre in ("damper_", "rotor_damper_"):
        if getattr(p, pre + "mass") is not None:
            rep.update({pre + k: getattr(p, pre + k) * f for k in ("mass", "stiffness", "damping")})
    return replace(b, plant=p._replace(**rep))


@pytest.mark.parametrize("body", ["payload", "rotor", "both"])
def test_energy_sink_sign_and_first_order_error_on_generated_vehicles(body):
    """14 generated vehicles per body (42 in all), oblate and prolate: the energy sink has the sign of the
    dampers' exact loop-open contribution (the Floquet exponent with a rotor damper, the eigenvalue
    otherwise) at every one; a rotor damper damps an oblate vehicle and drives a prolate one (Likins'
    criterion); the estimate's error is first order in the damper masses (halving them halves it, where
    the coupling q is small), so the estimate is the exact first-order root shift."""
    b = _generated(np.random.default_rng({"payload": 141, "rotor": 142, "both": 143}[body]), 14, body)
    rate, q, exact = _sink_and_exact(b)
    assert np.all(np.sign(rate) == np.sign(exact))
    oblate = np.arange(b.n) % 2 == 0
    if body == "rotor":
        assert np.all(exact[oblate] > 0) and np.all(exact[~oblate] < 0)
    if body == "payload":
        assert np.all(exact > 0)
    err = (rate - exact) / np.abs(exact)
    rate2, q2, exact2 = _sink_and_exact(_lighter(b, 0.5))
    err2 = (rate2 - exact2) / np.abs(exact2)
    weak = q < 0.05
    assert weak.sum() >= 9
    ratio = np.abs(err2[weak]) / np.abs(err[weak])
    assert np.all((ratio >= 0.3) & (ratio <= 0.65))                 # first order: 0.5
    assert np.all(q2 == pytest.approx(q / 2, rel=1e-12))


def test_energy_sink_columns_and_per_body_rates():
    """analyze's energy_sink: the bodies' rates add to 1/tau_s, the rotor's equals the energy-sink terms of
    the rotor damper alone, first_order_error compares the loop-open estimate with exact_rate_per_s."""
    d = design_from_dict(raw())
    n = analyze(d.vehicle, d.controller).to_dict()["nutation"]
    es = n["energy_sink"]
    assert es["per_body"]["payload"] > 0 and es["per_body"]["rotor"] > 0       # oblate: both damp
    assert 1 / es["tau_s"] == pytest.approx(es["per_body"]["payload"] + es["per_body"]["rotor"], rel=1e-12)
    only = design_from_dict(raw((ROTOR,)))
    n_r = analyze(only.vehicle, only.controller).to_dict()["nutation"]
    assert n_r["energy_sink"]["per_body"] == {"payload": 0.0,
                                              "rotor": pytest.approx(es["per_body"]["rotor"], rel=1e-12)}
    b = one_point(d.vehicle, d.controller)
    rate, _, exact = _sink_and_exact(b)
    assert es["exact_rate_per_s"] == pytest.approx(exact[0], rel=1e-9)
    assert es["first_order_error"] == pytest.approx((rate[0] - exact[0]) / abs(exact[0]), rel=1e-6)


def test_json_and_configuration_validate_against_their_schemas():
    """The configuration with [[dampers]] on both bodies and per-body [passive] validates against
    config.schema.json, and analyze --json (Floquet, energy sink per body) against the closed
    analyze.schema.json (every key named)."""
    jsonschema = pytest.importorskip("jsonschema")
    from dualspin.output import dumps

    from .test_schemas import _closed, _schema

    cfg = raw(passive={"payload_time_constant": "800 s", "rotor_time_constant": "-3000 s"})
    assert list(jsonschema.Draft202012Validator(_schema("config")).iter_errors(cfg)) == []
    d = design_from_dict(cfg)
    out = json.loads(dumps(analyze(d.vehicle, d.controller).to_dict()))
    assert list(jsonschema.Draft202012Validator(_closed(_schema("analyze"))).iter_errors(out)) == []
    bad = copy.deepcopy(cfg)
    bad["dampers"][0]["body"] = "stator"
    assert list(jsonschema.Draft202012Validator(_schema("config")).iter_errors(bad))


@pytest.mark.parametrize("delay", [0.01, 0.1])
def test_floquet_with_a_delay_moves_the_root_as_the_eigenvalue_does(delay):
    """A transport delay (its Pade companion form, coefficients up to delay^-8) in the Floquet model:
    the realisation is balanced, so the monodromy stays finite, and the delay moves the nutation
    exponent as it moves the time-invariant eigenvalue of the same vehicle without its rotor damper
    (whose own share, with or without the delay, is the same to first order in the coupling)."""
    def net(dampers, dl):
        r = raw(dampers)
        r["controller"]["stages"] = r["controller"]["stages"] + ([{"type": "delay", "time": dl}] if dl else [])
        d = design_from_dict(r)
        return complex(analyze(d.vehicle, d.controller).modes[0].net.root)

    light = ROTOR | {"mass": 0.01, "stiffness": ROTOR["stiffness"] / 300, "damping": ROTOR["damping"] / 300}
    shift_floquet = net((light, PAYLOAD), delay) - net((light, PAYLOAD), 0.0)
    shift_eig = net((PAYLOAD,), delay) - net((PAYLOAD,), 0.0)
    assert np.isfinite(shift_floquet) and abs(shift_floquet.real) > 0
    assert shift_floquet == pytest.approx(shift_eig, rel=1e-3)


def test_the_report_lists_every_damper_with_its_body_and_position():
    """The report's vehicle table has a row per damper (body, mass, rest point component by component,
    in the input's units) and each per-body passive time constant: a damper's position is a vector,
    which the table used to hand to the scalar formatter (TypeError with any damper)."""
    from dualspin.display import Display
    from dualspin.report import _vehicle_rows

    r = raw() | {"passive": {"payload_time_constant": "3000 s"}}
    d = design_from_dict(r)
    rows = _vehicle_rows(d, Display(d.raw))
    text = [" ".join(str(c) for c in row) for row in rows]
    assert any(t.startswith("damper 0 (rotor)") and "at (0.8 m, 0.6 m, 0 m)" in t for t in text), text
    assert any(t.startswith("damper 1 (payload)") and "at (0 m, 0 m, 1 m)" in t for t in text), text
    assert any("τ_P" in t and "3000 s" in t for t in text), text
