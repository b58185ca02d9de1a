"""The rigid-body despin loop of a controller: H(s) = G(s)/(Izz^P s^2) and its margins.

The margins themselves are computed in :mod:`dualspin.core.margins`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .compensators import as_controller
from .core.margins import Margins, loop_margins
from .core.solve import is_stable

if TYPE_CHECKING:  # pragma: no cover - python-control is imported by rigid_loop_tf only (start-up)
    import control

__all__ = ["Margins", "rigid_loop_tf", "rigid_loop_margins", "loop_dict"]


def rigid_loop_tf(Izz_payload: float, controller) -> control.TransferFunction:
    """H(s) = G(s) / (Izz^P s^2), rational part (delay excluded)."""
    import control

    c = as_controller(controller)
    return control.tf(c.num, Izz_payload * np.polymul(c.den, [1.0, 0.0, 0.0]))


def rigid_loop_margins(Izz_payload: float, controller) -> Margins:
    """Margins of H(s) = G(s) exp(-s T) / (Izz^P s^2) from its exact frequency response.

    Parameters
    ----------
    Izz_payload : float
        Izz^P (kg m^2).
    controller : Controller or python-control system
        G(s), T_z = -G(s) theta_z, with its transport delay.

    Returns
    -------
    Margins
        Every crossover, both gain margins and the Nyquist stability verdict
        (:func:`dualspin.core.margins.loop_margins`; conventions in that module's docstring).
    """
    c = as_controller(controller)
    return loop_margins(c.num, c.den, c.delay, Izz_payload)


def loop_dict(eigenvalues, m: Margins) -> dict:
    """The ``loop`` object of ``analyze --json`` (and ``sampled.loop``): the closed-loop verdict from
    ``eigenvalues`` (s-plane roots of the coupled loop) and the rigid-loop margins ``m``.

    The keys are documented on :class:`dualspin.analysis.LoopResult`; NaN and inf become ``null``
    in the JSON.
    """
    ev = np.asarray(eigenvalues, complex)
    return {
        "closed_loop_stable": bool(is_stable(ev)),
        "gain_margin_db": m.gain_margin_db,
        "phase_margin_deg": m.phase_margin_deg,
        "crossover_rad_s": m.crossover_rad_s,
        "phase_crossover_rad_s": m.phase_crossover_rad_s,
        "upper_gain_margin_db": m.upper_gain_margin_db,
        "lower_gain_margin_db": m.lower_gain_margin_db,
        "max_real_part": float(np.max(ev.real)) if ev.size else None,
        "n_roots": int(ev.size),
        "rigid_loop_stable": m.rigid_loop_stable,
        "rigid_loop_rhp_roots": m.rhp_roots,
        "gain_margin_up_db": m.gain_margin_up_db,
        "gain_margin_down_db": m.gain_margin_down_db,
        "crossovers_rad_s": list(m.crossovers_rad_s),
        "phase_margins_deg": list(m.phase_margins_deg),
        "phase_crossovers_rad_s": list(m.phase_crossovers_rad_s),
        "phase_crossover_gains_db": list(m.phase_crossover_gains_db),
    }
