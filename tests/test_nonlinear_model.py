"""The compiled nonlinear model with dampers on both bodies, a real despin motor, a sampled sensor, the
acquisition rate loop and the batch integrator (:mod:`dualspin.core.nonlinear`).

The checks are physical identities that hold at every state, not fitted numbers: the inertial angular
momentum does not change (no external torque), the energy changes by the power of the motor and of the
dissipative elements alone, and the model linearised about the nominal motion is the linear plant of
:func:`dualspin.core.plant.state_matrices`. The vehicle is SI throughout: total inertias
Ixx = Iyy = 1400, Izz_payload = 150, Ixz = 40 kg m^2, rotor 900 kg m^2 at 50 rpm (rotor "prolate":
Izz_R < I_t) or 2200 kg m^2 (rotor "oblate"), with example 1's despin loop.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dualspin import load_example
from dualspin.core import nonlinear as nl
from dualspin.core.plant import PlantParams, state_matrices, state_names
from dualspin.core.solve import controller_matrices
from dualspin.params import one_point

SPIN = 50 * 2 * math.pi / 60
IXX, IZZ_P, IXZ = 1400.0, 150.0, 40.0
LOOP = [x[0] for x in controller_matrices(one_point(load_example("paper_despin").vehicle,
                                                    load_example("paper_despin").controller))]


def point_inertia(m, b):
    """m (|b|^2 I - b b^T)."""
    b = np.asarray(b, float)
    return m * (b @ b * np.eye(3) - np.outer(b, b))


def damper(body, mass, position, axis, stiffness, damping):
    n = np.asarray(axis, float)
    return [body, mass, *position, *(n / np.linalg.norm(n)), stiffness, damping]


def vehicle(dampers=(), Izz_rotor=900.0, modes=(), loop=True, sigma=0.0, Ixz=IXZ, **kw):
    """Params of the test vehicle: total inertias as the module docstring says, each payload damper's
    point mass at rest and each rotor damper's rotor-averaged one removed (the zz part of a rotor
    damper from the rotor's Izz)."""
    J = np.array([[IXX, 0.0, -Ixz], [0.0, IXX, 0.0], [-Ixz, 0.0, IZZ_P]])
    Izz_R = Izz_rotor
    for body, m, *rest in dampers:
        b = np.array(rest[:3])
        if body == nl.PAYLOAD:
            J = J - point_inertia(m, b)
        else:
            rho2 = b[0] ** 2 + b[1] ** 2
            J = J - m * np.diag([b[2] ** 2 + rho2 / 2, b[2] ** 2 + rho2 / 2, 0.0])
            Izz_R -= m * rho2
    Ac, Cc, Dc = LOOP
    return nl.pack(J, Izz_R, [math.sqrt(d2) for d2, _, _ in modes], [z for _, z, _ in modes],
                   [w for _, _, w in modes], Ac, Cc, float(Dc), 1.0 if loop else 0.0, sigma,
                   dampers=np.array(dampers, float) if dampers else None, **kw)


def initial(P, nutation=0.005, rotor=SPIN, rng=None):
    L = P.layout
    y = np.zeros(L.size)
    y[L.quaternion] = 1.0
    y[L.omega] = nutation
    y[L.rotor_rate] = rotor
    if rng is not None:                         # a general state: every block away from rest
        q = rng.normal(size=4)
        y[L.span("quaternion")] = q / np.linalg.norm(q)
        y[L.span("omega")] = rng.normal(scale=0.2, size=3)
        for b in ("q", "qdot", "controller", "dampers", "rotor_angle", "motor_torque"):
            s = L.span(b)
            y[s] = rng.normal(scale=0.05, size=len(range(L.size)[s]))
        y[L.span("rotor_angle")] *= 40.0
    return y


def inertial_momentum(Y, P):
    return nl.series(np.atleast_2d(Y), P)[:, :3]


def energy(y, P):
    """Kinetic + potential energy: rigid body and rotor, modes (hybrid coordinates: the cross term
    w_z delta . q'), every damper mass (1/2 m |v|^2 + 1/2 k u^2)."""
    L = P.layout
    w, ws = y[L.span("omega")], y[L.rotor_rate]
    qd, q = y[L.span("qdot")], y[L.span("q")]
    E = 0.5 * w @ P.J @ w + 0.5 * P.Izz_rotor * ws ** 2 + w[2] * (P.delta @ qd) + 0.5 * qd @ qd
    E += 0.5 * np.sum(P.omega_f ** 2 * q ** 2)
    for j, (body, m, p0, p1, p2, n0, n1, n2, k, _) in enumerate(P.dampers):
        iu, iud = L.damper(j)
        u, ud = y[iu], y[iud]
        C, Om = np.eye(3), w
        if body == nl.ROTOR:
            c, s = math.cos(y[L.rotor_angle]), math.sin(y[L.rotor_angle])
            C, Om = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]), np.array([w[0], w[1], ws])
        r, n = C @ (np.array([p0, p1, p2]) + u * np.array([n0, n1, n2])), C @ np.array([n0, n1, n2])
        v = np.cross(Om, r) + ud * n
        E += 0.5 * m * v @ v + 0.5 * k * u * u
    return E


def power(y, P):
    """dE/dt the model must give: the motor's internal torque (T_z on the payload, -T_z on the rotor),
    the dashpots, the structural damping and the equivalent passive damper."""
    L = P.layout
    w, ws = y[L.span("omega")], y[L.rotor_rate]
    Tz = nl.torque(y, P)
    p = -Tz * (ws - w[2]) - np.sum(2 * P.zeta * P.omega_f * y[L.span("qdot")] ** 2)
    p -= P.sigma * (P.J[0, 0] * w[0] ** 2 + P.J[1, 1] * w[1] ** 2)
    for j in range(L.n_dampers):
        p -= P.dampers[j, 9] * y[L.damper(j)[1]] ** 2
    return p


def along_flow(fun, y, P, h):
    """d fun(y(t)) / dt by central differences along the flow f = rhs(y)."""
    f = nl.rhs(0.0, y, P)
    return (fun(y + h * f, P) - fun(y - h * f, P)) / (2 * h)


# four dampers, two on each body: rest points, axes and tunings of every kind (a rotor damper's rest point
# lies in the plane z = 0 and its axis has no radial component there: the nominal motion is an equilibrium)
BOTH = [damper(nl.PAYLOAD, 2.0, (0.4, -0.6, 0.9), (0.6, 0.3, 0.5), 25.0, 4.0),
        damper(nl.PAYLOAD, 1.5, (0.0, 0.0, 1.0), (1.0, 0.0, 0.0), 18.0, 2.5),
        damper(nl.ROTOR, 1.0, (0.8, 0.0, 0.0), (0.0, 0.0, 1.0), 9.0, 1.2),
        damper(nl.ROTOR, 0.7, (0.0, -0.5, 0.0), (0.6, 0.0, 0.8), 30.0, 0.8)]
MODE = [(3.0, 0.01, 2 * math.pi * 1.5)]
MOTOR = (0.8, 2.0, 0.05, 0.02, 1e-2, 0.3)   # limit, slew rate, viscous, Coulomb, Coulomb rate, lag


# --- identities at any state ------------------------------------------------------------------------------

@pytest.mark.parametrize("Izz_rotor", [900.0, 2200.0])
def test_energy_changes_by_the_power_of_motor_and_dissipation_at_any_state(Izz_rotor):
    """dE/dt along the flow = -T_z w_rel - sum c u'^2 - sum 2 zeta w q'^2 - sigma J_t w_t^2 at random
    states (large rates, the rotor at any angle, the motor saturated or not): every inertial,
    Coriolis and centrifugal term of both damper kinds is in the equations with its right sign."""
    P = vehicle(BOTH, Izz_rotor, MODE, sigma=1e-3, motor=MOTOR, sensor_bias=0.01, rate_gain=3.0, rate_target=0.1)
    L = P.layout
    assert L.has_rotor_angle and L.has_motor_lag and L.n_dampers == 4
    rng = np.random.default_rng(5)
    for _ in range(6):
        y = initial(P, rng=rng)
        dE = along_flow(energy, y, P, 1e-5)
        p = power(y, P)
        assert abs(p) > 1e-3                                  # the balance is not trivially zero
        # central differences: error h^2 |E'''| and eps |E| / h, both below 1e-7 W here
        assert dE == pytest.approx(p, abs=1e-6)


def test_inertial_momentum_is_constant_along_the_flow_at_any_state():
    P = vehicle(BOTH, 900.0, MODE, motor=MOTOR, rate_gain=3.0)
    rng = np.random.default_rng(6)
    for _ in range(6):
        y = initial(P, rng=rng)
        dH = along_flow(lambda x, P: inertial_momentum(x, P)[0], y, P, 1e-5)
        assert np.linalg.norm(dH) < 1e-9 * np.linalg.norm(inertial_momentum(y, P)[0])
    # and with the passive damper the torque is -sigma J_t w_t, inertial
    Ps = P._replace(sigma=2e-3)
    y = initial(Ps, rng=rng)
    dH = along_flow(lambda x, P: inertial_momentum(x, P)[0], y, Ps, 1e-5)
    L = Ps.layout
    w = y[L.span("omega")]
    tau = -Ps.sigma * np.array([Ps.J[0, 0] * w[0], Ps.J[1, 1] * w[1], 0.0])
    qw, qx, qy, qz = y[L.span("quaternion")]
    R = np.array([[1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)],
                  [2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qw * qx)],
                  [2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)]])
    np.testing.assert_allclose(dH, R @ tau, atol=1e-9 * np.linalg.norm(inertial_momentum(y, Ps)[0]))


def test_momentum_is_conserved_through_a_run_with_dampers_on_both_bodies_friction_and_lag():
    """sigma = 0: |H(t) - H(0)| / |H| ~ 1e-10 over a run with the loop on, the motor saturating and
    lagging, bearing friction, and two dampers on each body."""
    P = vehicle(BOTH, 900.0, MODE, motor=MOTOR)
    y0 = initial(P, nutation=0.02)
    t = np.linspace(0.0, 120.0, 1201)
    Y, steps, ok, _ = nl.integrate(y0, t, P, 1e-12, 1e-15, 0.02, 10**7)
    assert ok
    S = nl.series(Y, P)
    H = S[:, :3]
    drift = np.max(np.linalg.norm(H - H[0], axis=1)) / np.linalg.norm(H[0])
    assert drift < 1e-10
    L = P.layout
    assert np.ptp(Y[:, L.damper(2)[0]]) > 1e-5 and np.ptp(Y[:, L.damper(0)[0]]) > 1e-5   # the dampers move
    assert np.max(np.abs(S[:, 5])) > MOTOR[0]                 # the loop asks for more than the motor gives
    assert np.max(np.abs(S[:, 3] - Y[:, L.motor_torque])) > 0  # friction adds to the motor's torque


# --- dampers ---------------------------------------------------------------------------------------------

def test_energy_decays_by_the_dashpot_work_with_a_payload_damper():
    """Loop off, a payload damper, no other dissipation: E(t) never rises and E(0) - E(t) is the
    dashpot's work, the integral of c u'^2 (Simpson's rule on the output grid)."""
    P = vehicle([BOTH[0]], 2200.0, loop=False)
    y0 = initial(P, nutation=0.02)
    t = np.linspace(0.0, 100.0, 10001)      # Simpson's error (omega dt)^4 / 180 ~ 1e-7 of the work
    Y, _, ok, _ = nl.integrate(y0, t, P, 1e-12, 1e-15, 0.02, 10**7)
    assert ok
    E = np.array([energy(y, P) for y in Y])
    ud = Y[:, P.layout.damper_udot]
    assert np.all(np.diff(E) <= 1e-9 * E[0])
    simpson = (t[2] - t[0]) / 6 * (ud[:-2:2] ** 2 + 4 * ud[1:-1:2] ** 2 + ud[2::2] ** 2)
    work = P.dampers[0, 9] * np.concatenate([[0.0], np.cumsum(simpson)])
    lost = E[0] - E[::2]
    assert lost[-1] > 0.1 * (0.5 * IXX * 0.02 ** 2)            # a good part of the nutation energy is gone
    np.testing.assert_allclose(lost, work, atol=1e-6 * lost[-1])


def _nutation_ratio(P, duration):
    """|w_t(end)| / |w_t(0)| at the peaks of the transverse rate (loop off)."""
    y0 = initial(P, nutation=0.01)
    t = np.linspace(0.0, duration, int(duration * 20) + 1)
    Y, _, ok, _ = nl.integrate(y0, t, P, 1e-10, 1e-13, 0.02, 10**7)
    assert ok
    wt = np.hypot(Y[:, 4], Y[:, 5])
    n = t.size // 10
    return np.max(wt[-n:]) / np.max(wt[:n])


@pytest.mark.parametrize("Izz_rotor,decays,duration", [(2200.0, True, 300.0), (900.0, False, 30.0)])
def test_a_rotor_damper_damps_nutation_only_when_the_rotor_spins_about_a_major_axis(Izz_rotor, decays, duration):
    """The energy sink on the spinning rotor (Likins 1967, Iorillo 1965): with the payload despun and the
    loop off, a rotor damper decays nutation when the nutation frequency seen in the rotor,
    lambda_R = omega_n - omega_s (omega_n = Izz_R omega_s / I_t), is positive (Izz_R > I_t) and drives it
    otherwise; a payload damper (lambda_P = omega_n > 0) always decays it. Each damper is an axial one
    tuned to |lambda| of its body."""
    lam_R = abs(Izz_rotor * SPIN / IXX - SPIN)
    rotor = [damper(nl.ROTOR, 2.0, (1.0, 0.0, 0.0), (0.0, 0.0, 1.0), 2.0 * lam_R ** 2, 2.0 * 2 * 0.2 * lam_R)]
    ratio = _nutation_ratio(vehicle(rotor, Izz_rotor, loop=False), duration)
    assert (ratio < 0.5) if decays else (ratio > 2.0)
    lam_P = Izz_rotor * SPIN / IXX
    payload = [damper(nl.PAYLOAD, 2.0, (0.0, 0.0, 1.0), (1.0, 0.0, 0.0), 2.0 * lam_P ** 2, 2.0 * 2 * 0.2 * lam_P)]
    assert _nutation_ratio(vehicle(payload, Izz_rotor, loop=False), 300.0) < 0.9


def test_stiff_rotor_dampers_at_120_degrees_are_the_rigid_rotor_with_their_averaged_inertia():
    """Three rotor dampers 120 deg apart make an axisymmetric rotor: as their springs stiffen they lock,
    and the motion tends to the damper-free vehicle's with their point masses in J (rotor-averaged:
    3 m diag(rho^2/2, rho^2/2, 0)) and in Izz^R (3 m rho^2); the difference falls as 1/k, the
    quasi-static deflection u = m n . a / k."""
    rho, m = 0.9, 3.0
    t = np.linspace(0.0, 30.0, 601)
    rigid = vehicle([], 900.0)
    y0 = initial(rigid, nutation=0.02)
    Yr, _, ok, _ = nl.integrate(y0, t, rigid, 1e-12, 1e-15, 0.01, 10**7)
    assert ok
    dev = []
    for k in (400.0, 1600.0):
        ring = [damper(nl.ROTOR, m, (rho * math.cos(a), rho * math.sin(a), 0.0), (0.0, 0.0, 1.0), k, 0.5)
                for a in (0.0, 2 * math.pi / 3, 4 * math.pi / 3)]
        P = vehicle(ring, 900.0)
        y = np.zeros(P.layout.size)
        y[:rigid.layout.size] = y0                 # the damper-free blocks first: same initial motion
        Y, _, ok, _ = nl.integrate(y, t, P, 1e-12, 1e-15, 0.01, 10**7)
        assert ok
        dev.append(np.max(np.abs(Y[:, 4:8] - Yr[:, 4:8])))
    assert dev[1] < 0.03 * 0.02                     # a few per cent of the nutation rate, and falling as 1/k
    assert dev[0] / dev[1] == pytest.approx(4.0, rel=0.1)


def test_linearised_model_with_two_payload_dampers_is_the_linear_plant():
    """d(rhs)/dy at the nominal motion (payload at rest, rotor at omega_so, dampers at rest; loop open) is
    state_matrices of the same plant with two payload dampers and a mode, entry by entry."""
    dampers = BOTH[:2]
    P = vehicle(dampers, 900.0, MODE, loop=False)
    L = P.layout
    y0 = initial(P, nutation=0.0)
    n = L.size
    Jn = np.zeros((n, n))
    for j in range(n):
        e = np.zeros(n)
        e[j] = 1e-6
        Jn[:, j] = (nl.rhs(0.0, y0 + e, P) - nl.rhs(0.0, y0 - e, P)) / 2e-6
    D = np.array(dampers)
    p = PlantParams(True, np.array(IZZ_P), np.array(IXX), np.array(IXX), np.array(IXZ), np.array(900.0 * SPIN),
                    np.array(0.0), np.array([MODE[0][0]]), np.array([MODE[0][1]]), np.array([MODE[0][2]]),
                    D[:, 1], D[:, 2:5], D[:, 5:8], D[:, 8], D[:, 9])
    A, _, _ = state_matrices(p)
    names = state_names(True, 1, 2)
    where = {"omega_x": L.omega, "omega_y": L.omega + 1, "omega_z": L.omega + 2, "theta_z": L.quaternion + 3,
             "q0": L.q, "q0_dot": L.qdot, "u0": L.damper(0)[0], "u0_dot": L.damper(0)[1], "u1": L.damper(1)[0],
             "u1_dot": L.damper(1)[1]}
    idx = [where[k] for k in names]
    scale = np.array([2.0 if k == "theta_z" else 1.0 for k in names])     # theta_z = 2 q_z at first order
    lin = Jn[np.ix_(idx, idx)] * scale[:, None] / scale[None, :]
    np.testing.assert_allclose(lin, A, rtol=1e-7, atol=1e-9 * np.max(np.abs(A)))


def test_single_damper_keywords_and_the_table_are_one_model():
    d = BOTH[0]
    one = nl.pack(np.eye(3) * 100, 50.0, [], [], [], np.zeros((1, 1)), [1.0], 0.0, 1.0, damper_mass=d[1],
                  damper_position=d[2:5], damper_axis=d[5:8], damper_stiffness=d[8], damper_damping=d[9])
    tab = nl.pack(np.eye(3) * 100, 50.0, [], [], [], np.zeros((1, 1)), [1.0], 0.0, 1.0, dampers=[d])
    assert one.layout == tab.layout and np.array_equal(one.dampers, tab.dampers)
    assert one.damper_mass == d[1] and np.array_equal(one.damper_axis, d[5:8])
    y = initial(one)
    assert np.array_equal(nl.rhs(0.0, y, one), nl.rhs(0.0, y, tab))


@pytest.mark.parametrize("bad,word", [
    ({"dampers": [[2, 1.0, 0, 0, 0, 1, 0, 0, 1.0, 1.0]]}, "dampers"),            # no such body
    ({"dampers": [[0, -1.0, 0, 0, 0, 1, 0, 0, 1.0, 1.0]]}, "dampers"),           # negative mass
    ({"dampers": [[0, 1.0, 0, 0, 0, 1, 1, 0, 1.0, 1.0]]}, "axis"),               # not a unit axis
    ({"dampers": [[0, 1.0, 0, 0, 0, 1, 0, 0, 1.0]]}, "dampers"),                 # a short row
    ({"motor": (1.0, 5.0, 0, 0, 1e-3, 0.0)}, "rate_limit"),                      # slew limit without a lag
    ({"motor": (0.0, math.inf, 0, 0, 1e-3, 0.0)}, "torque_limit"),
    ({"motor": (1.0, math.inf, -1.0, 0, 1e-3, 0.0)}, "friction"),
    ({"damper_mass": 1.0, "dampers": [[0, 1.0, 0, 0, 0, 1, 0, 0, 1.0, 1.0]]}, "not both"),
])
def test_pack_rejects_bad_numbers_naming_them(bad, word):
    with pytest.raises(ValueError, match=word):
        nl.pack(np.eye(3), 1.0, [], [], [], np.zeros((1, 1)), [1.0], 0.0, 1.0, **bad)


def test_state_layout_names_every_block_once_with_every_option():
    L = nl.state_layout(2, 3, 3, rotor_angle=True, motor_lag=True)
    blocks = ["quaternion", "omega", "rotor_rate", "q", "qdot", "controller", "dampers", "rotor_angle",
              "motor_torque"]
    idx = np.concatenate([np.arange(L.size)[L.span(b)] for b in blocks])
    assert np.array_equal(idx, np.arange(L.size))
    u = np.arange(L.size)
    assert list(u[L.span("damper_u")]) == [L.damper(j)[0] for j in range(3)]
    assert list(u[L.span("damper_udot")]) == [L.damper(j)[1] for j in range(3)]
    assert L.n_unknowns == 3 + 2 + 3 + 1
    assert nl.state_layout(2, 3, 0).size == 15 and nl.state_layout(2, 3, True) == nl.state_layout(2, 3, 1)


# --- motor -----------------------------------------------------------------------------------------------

def _run(P, duration=200.0, nutation=0.005, rtol=1e-10):
    t = np.linspace(0.0, duration, int(duration * 10) + 1)
    Y, steps, ok, _ = nl.integrate(initial(P, nutation), t, P, rtol, rtol * 1e-3, 0.025, 10**7)
    assert ok
    return t, Y


def test_a_torque_limit_above_the_demand_changes_nothing_to_the_bit():
    """An ideal motor given explicitly, or a limit far above the loop's demand, is the unlimited motor
    (the clip is the identity and no other term is added)."""
    P = vehicle([BOTH[0]], 900.0)
    _, Y = _run(P)
    peak = np.max(np.abs(nl.series(Y, P)[:, 3]))
    for motor in (nl.NO_MOTOR, (1e3 * peak, math.inf, 0.0, 0.0, 1e-3, 0.0)):     # with the hardware terms compiled in
        _, Ym = _run(P._replace(hardware=nl.Hardware(*motor, 0.0, 0.0, 0.0)))
        assert np.array_equal(Y, Ym)
    assert vehicle([BOTH[0]], 900.0, motor=nl.NO_MOTOR).layout == P.layout


def test_saturation_clips_the_applied_torque_and_the_slew_limit_the_lagged_one():
    P = vehicle([], 900.0)
    _, Y = _run(P, 100.0, nutation=0.02)
    demand = np.max(np.abs(nl.series(Y, P)[:, 3]))
    limit = 0.3 * demand
    Ps = vehicle([], 900.0, motor=(limit, math.inf, 0.0, 0.0, 1e-3, 0.0))
    t, Ys = _run(Ps, 100.0, nutation=0.02)
    S = nl.series(Ys, Ps)
    sat = np.abs(S[:, 5]) > limit
    assert sat.any() and (~sat).any()
    assert np.array_equal(S[sat, 3], np.sign(S[sat, 5]) * limit)    # clipped exactly while saturated
    assert np.array_equal(S[~sat, 3], S[~sat, 5])                   # the command itself otherwise
    rate = 0.05 * demand
    Pl = vehicle([], 900.0, motor=(limit, rate, 0.0, 0.0, 1e-3, 0.5))
    t, Yl = _run(Pl, 100.0, nutation=0.02)
    Tm = Yl[:, Pl.layout.motor_torque]
    slope = np.abs(np.diff(Tm)) / np.diff(t)
    assert np.max(slope) <= rate * (1 + 1e-9) and np.max(slope) > 0.99 * rate   # the slew limit binds
    assert np.max(np.abs(Tm)) <= limit * (1 + 1e-12)


def test_a_short_motor_lag_tends_to_the_ideal_motor():
    P = vehicle([], 900.0)
    _, Y = _run(P, 60.0)
    err = []
    for tau in (0.02, 0.01):
        _, Yl = _run(vehicle([], 900.0, motor=(math.inf, math.inf, 0.0, 0.0, 1e-3, tau)), 60.0)
        err.append(np.max(np.abs(Yl[:, 4] - Y[:, 4])))
    assert err[0] / err[1] == pytest.approx(2.0, rel=0.1)     # first order in tau


def test_rate_loop_despins_an_all_spun_vehicle_under_the_torque_limit():
    """Acquisition: payload and rotor spinning together, the pointing loop off, the rate loop
    T_c = -K_r (w_z - 0) under the limit: the payload rate falls at limit / Izz_payload while saturated
    (Izz_P w_z' = T_z: no product of inertia, so no nutation), then exponentially to the target, the
    momentum conserved and handed to the rotor."""
    limit, K = 0.5, 20.0
    P = vehicle([], 900.0, loop=False, motor=(limit, math.inf, 0.0, 0.0, 1e-3, 0.0), rate_gain=K, rate_target=0.0,
                Ixz=0.0)
    L = P.layout
    w0 = 0.3
    y0 = initial(P, nutation=0.0, rotor=SPIN)
    y0[L.omega + 2] = w0
    y0[L.rotor_rate] = w0                          # all spun: the rotor turns with the payload
    t = np.linspace(0.0, 300.0, 3001)
    Y, _, ok, _ = nl.integrate(y0, t, P, 1e-11, 1e-14, 0.02, 10**7)
    assert ok
    wz = Y[:, L.omega + 2]
    t_despin = IZZ_P * w0 / limit                  # saturated all the way to |w_z| < limit / K
    mid = (t > 0.2 * t_despin) & (t < 0.8 * t_despin)
    slope = np.polyfit(t[mid], wz[mid], 1)[0]
    assert slope == pytest.approx(-limit / IZZ_P, rel=0.02)
    assert abs(wz[-1]) < 1e-9 * w0                 # exp(-K / Izz_P (300 s - t_despin)) = 1e-12
    H = nl.series(Y, P)[:, :3]
    assert np.max(np.linalg.norm(H - H[0], axis=1)) < 1e-9 * np.linalg.norm(H[0])
    assert Y[-1, L.rotor_rate] > w0 * (1 + IZZ_P / 900.0) * 0.99   # the momentum went to the rotor


# --- sensor ----------------------------------------------------------------------------------------------

def test_sampled_sensor_tends_to_the_continuous_loop_as_the_sample_time_falls():
    """every = 1, no noise, no quantisation: the zero-order hold's error is first order in the sample
    time (halving it halves the error)."""
    P = vehicle([], 900.0)
    y0 = initial(P, 0.01)
    err = []
    for dt in (0.02, 0.01):
        t = np.arange(0.0, 40.0 + dt / 2, dt)
        Yc, _, ok, _ = nl.integrate(y0, t, P, 1e-11, 1e-14, dt / 4, 10**7)
        Ys, _, oks, _, U = nl.integrate_sensed(y0, t, P, 1e-11, 1e-14, dt / 4, 10**7, 1)
        assert ok and oks
        assert np.array_equal(U, nl.series(Ys, P)[:, 4])          # the held sample is psi at each grid point
        err.append(np.max(np.abs(Ys[:, 4] - Yc[:, 4])))
    assert err[1] < 0.01 * 0.01
    assert err[0] / err[1] == pytest.approx(2.0, rel=0.1)


def test_sensor_noise_quantisation_and_bias():
    P = vehicle([], 900.0, sensor_bias=0.002)
    y0 = initial(P, 0.01)
    t = np.linspace(0.0, 300.0, 3001)
    every, q = 5, 1e-4
    noise = np.random.default_rng(1).normal(scale=3e-4, size=(t.size - 1) // every + 1)
    Y, _, ok, _, U = nl.integrate_sensed(y0, t, P, 1e-10, 1e-13, 0.025, 10**7, every, noise, q)
    assert ok
    assert np.allclose(U / q, np.round(U / q), rtol=0, atol=1e-9)          # quantised
    held = U[:-1].reshape(-1, every)                                        # (t.size - 1) / every samples
    assert np.all(held == held[:, :1]) and not np.all(held[:, 0] == held[0, 0])   # held between samples
    psi = nl.series(Y, P)[:, 4]
    k = np.arange(0, t.size, every)
    expect = q * np.rint((psi[k] + 0.002 + noise) / q)
    assert np.array_equal(U[k], expect)                                     # psi + bias + noise, quantised
    again = nl.integrate_sensed(y0, t, P, 1e-10, 1e-13, 0.025, 10**7, every, noise, q)
    assert np.array_equal(again[0], Y)                                      # the same noise: the same run
    S = nl.series(Y, P, U)
    assert np.array_equal(S[:, 6], U)
    # the bias alone (continuous): the integral loop holds psi + bias at zero, so psi is shifted by -bias
    Yc, _, ok, _ = nl.integrate(y0, t, P, 1e-10, 1e-13, 0.025, 10**7)
    unbiased = P._replace(hardware=P.hardware._replace(sensor_bias=0.0))
    Y0, _, ok0, _ = nl.integrate(y0, t, unbiased, 1e-10, 1e-13, 0.025, 10**7)
    shift = nl.series(Yc, P)[:, 4] - nl.series(Y0, P)[:, 4]
    assert ok and ok0 and abs(shift[0]) == 0 and np.max(np.abs(shift[t > 200.0] + 0.002)) < 0.01 * 0.002


# --- the batch integrator --------------------------------------------------------------------------------

def _runs(n):
    rng = np.random.default_rng(9)
    Ps, Y0 = [], []
    for i in range(n):
        d = [list(x) for x in BOTH[:3]]
        d[0][8] *= rng.uniform(0.5, 2)
        d[2][1] *= rng.uniform(0.5, 2)
        P = vehicle(d, rng.uniform(800, 1000), MODE, motor=(rng.uniform(0.3, 2), 5.0, 0.02, 0.01, 1e-2, 0.2))
        Ps.append(P)
        Y0.append(initial(P, rng.uniform(0.002, 0.02)))
    return Ps, np.array(Y0)


def test_batch_runs_equal_single_runs_to_the_bit_in_any_split():
    Ps, Y0 = _runs(5)
    t = np.linspace(0.0, 30.0, 301)
    args = (1e-10, 1e-13, 0.025, 10**7)
    Y, steps, ok = nl.integrate_batch(Y0, t, Ps, *args)
    assert ok.all() and Y.shape == (5, t.size, Ps[0].layout.size)
    for i, P in enumerate(Ps):
        Yi, si, oki, _ = nl.integrate(Y0[i], t, P, *args)
        assert oki and si == steps[i] and np.array_equal(Yi, Y[i])
    order = [3, 0, 4]
    Ya, sa, _ = nl.integrate_batch(Y0[order], t, [Ps[i] for i in order], *args)
    Yb, sb, _ = nl.integrate_batch(Y0[1:2], t, Ps[1:2], *args)
    assert np.array_equal(Ya, Y[order]) and np.array_equal(Yb, Y[1:2]) and list(sa) == list(steps[order])
    cols = [4, 5, Ps[0].layout.damper(2)[0]]
    Yc, _, _ = nl.integrate_batch(Y0, t, Ps, *args, signals=cols)
    assert np.array_equal(Yc, Y[:, :, cols])


def test_batch_with_the_sampled_sensor_equals_integrate_sensed():
    Ps, Y0 = _runs(3)
    t = np.linspace(0.0, 30.0, 301)
    every = 2
    noise = np.random.default_rng(2).normal(scale=1e-4, size=(3, 151))
    quant = np.array([0.0, 1e-4, 5e-5])
    args = (1e-10, 1e-13, 0.025, 10**7)
    Y, steps, ok, U = nl.integrate_batch(Y0, t, Ps, *args, every=every, noise=noise, quantization=quant,
                                         loop_input=True)
    assert ok.all()
    for i in range(3):
        Yi, si, _, _, Ui = nl.integrate_sensed(Y0[i], t, Ps[i], *args, every, noise[i], quant[i])
        assert si == steps[i] and np.array_equal(Yi, Y[i]) and np.array_equal(Ui, U[i])


def test_batch_marks_a_failed_run_and_keeps_the_others():
    Ps, Y0 = _runs(3)
    t = np.linspace(0.0, 30.0, 301)
    Y, steps, ok = nl.integrate_batch(Y0, t, Ps, 1e-10, 1e-13, 0.025, 400)
    Yf, sf, okf = nl.integrate_batch(Y0, t, Ps, 1e-10, 1e-13, 0.025, 10**7)
    assert not ok.any() and okf.all() and np.all(steps == 400)
    stopped = np.isnan(Y[:, :, 0])
    assert stopped.any() and not stopped[:, 0].any()
    assert np.array_equal(Y[~stopped], Yf[~stopped])            # what was reached is the full run's
    with pytest.raises(ValueError, match="layout"):             # one compiled call: one state layout
        nl.integrate_batch(Y0[:2], t, [Ps[0], vehicle([])], 1e-10, 1e-13, 0.025, 100)
