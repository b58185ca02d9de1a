"""Transfer functions (Eqs. 6-8, 24) against the independently built state space (Eqs. 1-4 + modes)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dualspin import (
    DualSpinVehicle,
    FlexMode,
    PassiveDamping,
    eq6_tf,
    eq7_tf,
    eq8_tf,
    eq24_tf,
    plant_tf,
    state_space,
)
from dualspin.plant import state_names

from .conftest import SLUG_FT2, example1_vehicle

S_POINTS = np.array([0.3j, 1.1j, 2.7j, 0.2 + 1.9j, -0.05 + 0.7j, 40j, 97j, 0.5 + 150j])


def ss_response(sys, s, out=0):
    A, B, C = np.asarray(sys.A), np.asarray(sys.B), np.asarray(sys.C)
    n = A.shape[0]
    return np.array([(C[out] @ np.linalg.solve(z * np.eye(n) - A, B[:, 0])) for z in s])


def tf_response(tf, s):
    return np.array([complex(tf(z)) for z in s])


def with_output(sys, name):
    """State space with output = the named state."""
    C = np.zeros((1, sys.nstates))
    C[0, sys.find_state(name)] = 1.0
    import control
    return control.ss(sys.A, sys.B, C, 0)


def test_eq6_matches_state_space():
    v = example1_vehicle()
    np.testing.assert_allclose(tf_response(eq6_tf(v), S_POINTS), ss_response(state_space(v), S_POINTS),
                               rtol=1e-9)


def test_eq7_and_eq8_match_state_space():
    v = example1_vehicle(Iyy=1300 * SLUG_FT2)           # unequal transverse inertias
    ss = state_space(v)
    wx = ss_response(with_output(ss, "omega_x"), S_POINTS)
    wz = ss_response(with_output(ss, "omega_z"), S_POINTS)
    np.testing.assert_allclose(tf_response(eq7_tf(v), S_POINTS), wx, rtol=1e-9)
    np.testing.assert_allclose(tf_response(eq8_tf(v), S_POINTS), wz / wx, rtol=1e-9)


def test_nutation_pole_zero_cancel_without_product_of_inertia():
    """Ixz = 0: theta_z/T_z = 1/(Izz s^2), no coupling path (Sec. II)."""
    v = example1_vehicle(Ixz_payload=0.0)
    resp = tf_response(plant_tf(v), S_POINTS)
    np.testing.assert_allclose(resp, 1 / (v.Izz_payload * S_POINTS**2), rtol=1e-12)


def test_eq24_single_mode_matches_state_space():
    v = DualSpinVehicle(Izz_payload=35 * SLUG_FT2, flex_modes=(FlexMode(15.547, 4.55 * SLUG_FT2, 0.01),))
    np.testing.assert_allclose(tf_response(eq24_tf(v), S_POINTS), ss_response(state_space(v), S_POINTS),
                               rtol=1e-9)


def test_eq24_is_an_approximation_with_nutation_and_modes():
    """With both dipoles the product of Eq. 24 differs from the coupled plant by O(r rho)."""
    v = example1_vehicle(flex_modes=(FlexMode(0.5, 5 * SLUG_FT2, 0.0),))
    s = np.array([1.0j, 2.0j, 3.5j])
    exact = ss_response(state_space(v), s)
    np.testing.assert_allclose(tf_response(plant_tf(v), s), exact, rtol=1e-9)
    rel = np.abs(tf_response(eq24_tf(v), s) / exact - 1)
    assert rel.max() > 1e-5                     # it is not the same model ...
    assert rel.max() < 0.05                     # ... but close: r = 0.009, rho = 0.05


def _vehicle(Ixx, ky, Izz, Izr, r, spin, fs, rhos, zetas, tp):
    """A random vehicle, or None where its inertias violate the triangle inequality."""
    Iyy = Ixx * ky
    if Izz + Izr > Ixx + Iyy or abs(Ixx - Iyy) > Izz + Izr:
        return None
    return DualSpinVehicle(
        Ixx=Ixx, Iyy=Iyy, Izz_payload=Izz, Izz_rotor=Izr,
        Ixz_payload=np.sqrt(r * Izz * Ixx), spin_rate=spin,
        flex_modes=tuple(FlexMode(f, rho * Izz, z) for f, rho, z in zip(fs, rhos, zetas)),
        passive=PassiveDamping(tp) if tp else None)


vehicles = st.builds(
    _vehicle,
    st.floats(100, 5000), st.floats(0.5, 2.0), st.floats(20, 500), st.floats(20, 3000),
    st.floats(0, 0.3), st.floats(0.5, 15.0),
    st.lists(st.floats(0.5, 50), min_size=0, max_size=3), st.lists(st.floats(0.001, 0.15), min_size=3, max_size=3),
    st.lists(st.floats(0, 0.05), min_size=3, max_size=3), st.sampled_from([None, 300.0, -500.0])
).filter(lambda v: v is not None)


@pytest.mark.filterwarnings("ignore:underflow encountered:RuntimeWarning")   # inside python-control's polyval
@settings(max_examples=60, deadline=None)
@given(vehicles)
def test_coupled_tf_equals_state_space_for_random_vehicles(v):
    scale = max(v.omega_n, *(m.omega for m in v.flex_modes)) if v.flex_modes else v.omega_n
    s = scale * np.array([0.37j, 0.81 + 1.3j, -0.2 + 0.55j, 2.1j])
    np.testing.assert_allclose(tf_response(plant_tf(v), s), ss_response(state_space(v), s), rtol=1e-7)


def test_rotor_state_obeys_eq4():
    v = example1_vehicle()
    ss = state_space(v, rotor=True)
    assert state_names(v, rotor=True)[-1] == "omega_s"
    ws = ss_response(with_output(ss, "omega_s"), S_POINTS)
    np.testing.assert_allclose(ws, -1 / (v.Izz_rotor * S_POINTS), rtol=1e-12)


def test_passive_damper_gives_uncoupled_decay_rate():
    """The equivalent linear damper gives the uncoupled nutation mode the rate 1/tau_passive."""
    v = example1_vehicle(Ixz_payload=0.0, passive=PassiveDamping(250.0))
    eig = np.linalg.eigvals(np.asarray(state_space(v).A))
    nut = eig[np.argmin(np.abs(eig - 1j * v.omega_n))]
    assert np.isclose(nut.real, -1 / 250.0, rtol=1e-9)
    assert np.isclose(nut.imag, v.omega_n, rtol=1e-9)


@pytest.mark.parametrize("fn", [eq6_tf, eq7_tf, eq8_tf])
def test_nutation_tfs_need_a_rotor(fn):
    with pytest.raises(ValueError):
        fn(DualSpinVehicle(Izz_payload=10.0))
