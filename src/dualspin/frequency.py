"""Frequency responses and root loci for the design plots (results only; drawing is in plots).

* :func:`loop_response`: H(j w) = G(j w)/(Izz^P (j w)^2), the paper's composite
  loop, and the full loop L(j w) = G(j w) theta_z/T_z(j w) with every dipole,
  on a logarithmic grid, with the frequencies of the nutation and flexible-mode
  roots and the rigid-loop margins.
* :func:`root_locus`: the exact closed-loop roots of every mode as one
  parameter moves (the vectorised exact solver of :mod:`dualspin.core.solve`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .core import charfn
from .core.solve import closed_forms, repeated_modes
from .compensators import as_controller
from .config import Design
from .margins import Margins, rigid_loop_margins
from .params import design_parameters, make_batch, parameter_kind
from .results import evaluate_batch, mode_names


@dataclass
class LoopResponse:
    """H(j w) and L(j w) on ``w`` (rad/s); ``marks``: (label, rad/s, H at the mode's open-loop root)."""

    w: np.ndarray
    H: np.ndarray
    L: np.ndarray
    marks: list
    margins: Margins


def loop_response(design: Design, n: int = 4000) -> LoopResponse:
    """The loop's frequency response with the modes marked (see module docstring)."""
    v, c = design.vehicle, as_controller(design.controller)
    freqs = ([abs(v.s_o)] if v.has_nutation else []) + [m.omega / math.sqrt(1 - rho)
                                                       for m, rho in zip(v.flex_modes, v.rhos)]
    corners = np.abs(np.concatenate([np.roots(c.den), np.roots(c.num)]))
    corners = np.concatenate([corners[corners > 0], freqs])
    lo, hi = corners.min() / 30, corners.max() * 30
    w = np.logspace(math.log10(lo), math.log10(hi), n)
    s = 1j * w
    H = c(s) / (v.Izz_payload * s * s)
    b, _ = repeated_modes(make_batch(design, n=1))
    L = charfn.loop_response(b, s)
    marks = [(m.name, float(m.s_o.imag[0]), complex(m.H[0])) for m in closed_forms(b)]
    return LoopResponse(w, H, L, marks, rigid_loop_margins(v.Izz_payload, c))


@dataclass
class RootLocus:
    """Exact closed-loop roots of each mode (name -> complex array) against ``values`` of ``key``."""

    key: str
    kind: str
    values: np.ndarray
    roots: dict
    nominal: float


def root_locus(design: Design, key: str = "controller.gain", factors=(0.1, 10.0), n: int = 81) -> RootLocus:
    """Exact net roots of every mode (the results table's, as the verdicts read them) as ``key`` goes from
    factors[0] to factors[1] times its nominal value."""
    kind = parameter_kind(design, key)
    nominal = design_parameters(design)[key]
    values = nominal * np.geomspace(factors[0], factors[1], n) if nominal else np.linspace(0, 1, n)
    cols, _ = evaluate_batch(make_batch(design, {key: values}))
    roots = {m: cols[f"{m}.net_root_re"] + 1j * cols[f"{m}.net_root_im"] for m in mode_names(cols)}
    return RootLocus(key, kind, values, roots, nominal)
