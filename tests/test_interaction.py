"""Closed forms (Eqs. 15-25): analytic special cases and properties of M(A, phi)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dualspin.core import closedform as ix

gains = st.floats(1e-3, 1e3)
phases = st.floats(0.01, 2 * math.pi - 0.01).filter(lambda p: abs(math.sin(p)) > 1e-3)


@given(gains, phases)
def test_m_symmetric_in_gain_inverse(A, phi):
    """M(A, phi) = M(1/A, phi) (docs/theory.md)."""
    assert math.isclose(ix.m_function(A, phi), ix.m_function(1 / A, phi), rel_tol=1e-9)


@given(gains, phases)
def test_m_smallest_at_unit_gain(A, phi):
    """For fixed phi, |M| is least at A = 1, where |M| = 2 |cot(phi/2)|."""
    m1 = abs(float(ix.m_function(1.0, phi)))
    assert math.isclose(m1, 2 * abs(1 / math.tan(phi / 2)), rel_tol=1e-9, abs_tol=1e-12)
    assert abs(float(ix.m_function(A, phi))) >= m1 * (1 - 1e-12)


@given(phases)
def test_m_sign_is_the_quadrant_rule(phi):
    """tau > 0 (damping) iff 180 deg < phi < 360 deg, whatever the gain or mass properties."""
    for A in (0.01, 0.5, 1.0, 3.0, 100.0):
        tau = ix.tau_corrected(0.01, 2.0, A, phi)
        assert (tau > 0) == bool(ix.phase_stabilizes(phi)) == (math.sin(phi) < 0)


def test_high_and_low_gain_limits():
    """Eqs. (18)/(19) are the A >> 1 and A << 1 limits of Eq. (15)."""
    r, w, phi = 0.02, 1.5, math.radians(230)
    for A_bar, limit in ((1e4, ix.tau_high_gain), (1e-4, ix.tau_low_gain)):
        A = A_bar * (1 - r)
        assert math.isclose(ix.tau_published(r, w, A, phi), limit(r, w, A_bar, phi), rel_tol=1e-3)
    # and both decouple: tau grows without bound at the extremes of gain
    taus = [ix.tau_corrected(r, w, A, phi) for A in (1e-6, 1e-3, 1.0, 1e3, 1e6)]
    assert taus[0] > taus[1] > taus[2] < taus[3] < taus[4]


def test_phase_180_decouples_away_from_unit_gain():
    """Sec. III: for A-bar != 1 with phi = 180 deg, tau_dcs is infinite."""
    assert abs(ix.tau_corrected(0.01, 1.0, 0.5, math.pi)) > 1e15   # sin(float pi) ~ 1e-16


def test_published_is_low_by_one_minus_r():
    r = np.linspace(0.001, 0.5, 7)
    ratio = ix.tau_published(r, 2.0, 0.7, 4.0) / ix.tau_corrected(r, 2.0, 0.7, 4.0)
    np.testing.assert_allclose(ratio, 1 - r, rtol=1e-12)


def test_corrected_tau_is_real_part_of_root_shift():
    """tau_1 = -1/Re(delta s), delta s = -r s_o H / (2 (1 - r + H))."""
    r, w = 0.03, 2.5
    H = 0.8 * np.exp(1j * np.radians(np.linspace(190, 350, 9)))
    ds = ix.root_shift(r, w, H)
    np.testing.assert_allclose(-1 / ds.real, ix.tau_corrected(r, w, abs(H), np.angle(H)), rtol=1e-12)


def test_zero_coupling_is_infinite_tau():
    with np.errstate(divide="ignore"):
        assert math.isinf(ix.tau_corrected(0.0, 1.0, 0.7, math.radians(220)))


def test_tau_net_and_gyrostat_condition():
    """Eqs. (20)-(23)."""
    assert math.isclose(ix.tau_net(100.0, 300.0), 75.0)
    assert math.isclose(ix.tau_net(100.0, -300.0), 150.0)     # dedamper, loop dominates
    assert ix.tau_net(100.0, -50.0) < 0                        # dedamper dominates: unstable
    assert ix.gyrostat_stable(100.0, -300.0) and not ix.gyrostat_stable(100.0, -50.0)
    assert not ix.gyrostat_stable(-100.0, -300.0)              # tau_dcs must be positive
    assert ix.tau_net(100.0, math.inf) == 100.0
    assert math.isinf(ix.tau_net(100.0, -100.0))


def test_functions_broadcast():
    A = np.linspace(0.1, 3, 5)[:, None]
    phi = np.radians(np.linspace(190, 350, 4))[None, :]
    out = ix.tau_corrected(0.01, 1.4, A, phi)
    assert out.shape == (5, 4)
    assert out[2, 1] == ix.tau_corrected(0.01, 1.4, A[2, 0], phi[0, 1])


@settings(max_examples=50)
@given(st.floats(0.0, 0.9), st.floats(0.1, 100.0), st.complex_numbers(max_magnitude=50, allow_nan=False,
                                                                      allow_infinity=False))
def test_frozen_loop_root_solves_eq11_for_constant_H(r, w, H):
    """s = j w sqrt((1+H)/(1+H-r)) solves s^2 (1 - r/(1+H)) + w^2 = 0 exactly."""
    if abs(1 + H) < 1e-3 or abs(1 + H - r) < 1e-3:
        return
    s = complex(ix.frozen_loop_root(r, w, H))
    assert abs(s * s * (1 - r / (1 + H)) + w * w) <= 1e-9 * max(w * w, abs(s) ** 2)


@pytest.mark.parametrize("zeta", [0.0, 0.01])
def test_structural_tau(zeta):
    tau = ix.structural_tau(0.13, 100.0, zeta)
    if zeta == 0:
        assert math.isinf(tau)
    else:
        root = np.roots([1 - 0.13, 2 * zeta * 100.0, 100.0**2])[0]
        assert math.isclose(-1 / root.real, tau, rel_tol=1e-12)
