"""Shared fixtures and builders for the dualspin test suite."""

from __future__ import annotations

import math

import pytest

from dualspin import Controller, DualSpinVehicle, FlexMode, load_example

SLUG_FT2 = 1.3558179483314004           # kg m^2 per slug ft^2 (by definition of slug and ft)
FT_LBF = 1.3558179483314004             # N m per ft lbf
RPM = 2 * math.pi / 60                  # rad/s per rpm
DEG = math.pi / 180


@pytest.fixture(scope="session")
def despin():
    return load_example("paper_despin")


@pytest.fixture(scope="session")
def pointing():
    return load_example("paper_pointing")


@pytest.fixture(scope="session")
def pointing_no_notch():
    return load_example("paper_pointing_no_notch")


def example1_vehicle(**kw) -> DualSpinVehicle:
    """The paper's example-1 vehicle in SI, built by hand (not from the TOML)."""
    p = dict(Ixx=1000 * SLUG_FT2, Iyy=1000 * SLUG_FT2, Izz_payload=100 * SLUG_FT2,
             Izz_rotor=200 * SLUG_FT2, Ixz_payload=30 * SLUG_FT2, spin_rate=70 * RPM)
    p.update(kw)
    return DualSpinVehicle(**p)


def example1_controller(gain_scale: float = 1.0, delay: float = 0.0) -> Controller:
    """Fig. 5: Kp (1 + 3 s)(1 + 0.1/s) 5^2/(s^2+7s+25) 8^2/(s^2+6.4s+64), built by hand."""
    stages = [{"type": "lead", "tau": 3.0}, {"type": "integral", "omega": 0.1},
              {"type": "lowpass2", "omega": 5.0, "zeta": 0.7},
              {"type": "lowpass2", "omega": 8.0, "zeta": 0.4}]
    if delay:
        stages.append({"type": "delay", "time": delay})
    return Controller.from_stages(gain_scale * 0.6 * FT_LBF / DEG, stages)


def pointing_vehicle(zeta=0.0, frequency=15.547, delta2=4.55) -> DualSpinVehicle:
    return DualSpinVehicle(Izz_payload=35 * SLUG_FT2,
                           flex_modes=(FlexMode(frequency, delta2 * SLUG_FT2, zeta),))
