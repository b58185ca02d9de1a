"""The rigid-body despin loop of a controller: H(s) = G(s)/(Izz^P s^2) and its margins.

The margins themselves are computed in :mod:`dualspin.core.margins`.
"""

from __future__ import annotations

import control
import numpy as np

from .compensators import as_controller
from .core.margins import Margins, loop_margins

__all__ = ["Margins", "rigid_loop_tf", "rigid_loop_margins"]


def rigid_loop_tf(Izz_payload: float, controller) -> control.TransferFunction:
    """H(s) = G(s) / (Izz^P s^2), rational part (delay excluded)."""
    c = as_controller(controller)
    return control.tf(c.num, Izz_payload * np.polymul(c.den, [1.0, 0.0, 0.0]))


def rigid_loop_margins(Izz_payload: float, controller) -> Margins:
    """Margins of H(s) = G(s) exp(-s T) / (Izz^P s^2) from its exact frequency response."""
    c = as_controller(controller)
    return loop_margins(c.num, c.den, c.delay, Izz_payload)
