"""Sampled-data (digital) despin controllers: the discrete controller and the ``sampled`` section.

The compensator G(s) is discretised by Tustin's rule (optionally prewarped) with
python-control's ``sample_system``; its output drives a zero-order hold after a
computation delay. The exact z-domain closed loop, its roots and the sampled
closed form are computed in :mod:`dualspin.core.sampled` (derivation in
``docs/sampled-data.md``).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .compensators import Controller, Sampling
from .core import sampled as zcore
from .core.margins import Margins, discrete_loop_margins
from .core.plant import rotate_repeated
from .core.solve import damping_ratio_of_root, tau_of_root
from .errors import ConfigError
from .margins import loop_dict
from .plant import plant_params
from .vehicle import DualSpinVehicle

if TYPE_CHECKING:  # pragma: no cover - python-control discretises the controller, imported there (start-up)
    import control


class AliasingWarning(UserWarning):
    """A mode lies near or above the Nyquist frequency: aliasing can flip the phase rule."""


def check_nyquist(vehicle: DualSpinVehicle, sampling: Sampling) -> list[str]:
    """Raise if the nutation frequency is above Nyquist; warn for modes near or above it."""
    T = sampling.sample_time
    nyq = math.pi / T
    notes = []
    if vehicle.has_nutation and abs(vehicle.s_o) >= nyq:
        raise ConfigError(f"sample time {T:g} s puts the nutation frequency {abs(vehicle.s_o):.4g} rad/s above the "
                          f"Nyquist frequency pi/T = {nyq:.4g} rad/s", "controller.sample_time")
    for i, (m, rho) in enumerate(zip(vehicle.flex_modes, vehicle.rhos)):
        w = m.omega / math.sqrt(1 - rho)
        if w >= 0.5 * nyq:
            msg = (f"flexible mode {i} at {w:.4g} rad/s is {'above' if w >= nyq else 'near'} the Nyquist frequency "
                   f"{nyq:.4g} rad/s of sample time {T:g} s: aliasing can flip the phase rule")
            warnings.warn(msg, AliasingWarning, stacklevel=2)
            notes.append(msg)
    if vehicle.has_nutation and abs(vehicle.s_o) >= 0.5 * nyq:
        msg = f"the nutation frequency is above half the Nyquist frequency ({abs(vehicle.s_o):.4g} of {nyq:.4g} rad/s)"
        warnings.warn(msg, AliasingWarning, stacklevel=2)
        notes.append(msg)
    return notes


def discrete_controller(controller: Controller, sampling: Sampling) -> control.StateSpace:
    """G(s) by Tustin's rule (prewarped if asked); a transport delay of G enters by its Pade form."""
    import control

    G = control.ss(controller.pade_tf(6))        # discretise the state space: well conditioned as T -> 0
    return control.sample_system(G, sampling.sample_time, method="tustin", prewarp_frequency=sampling.prewarp)


def controller_arrays(Gd: control.StateSpace):
    """(Ac, Bc, Cc, Dc) of a discrete python-control system as 2-d float arrays (the core's form)."""
    k = Gd.nstates
    Ac = np.asarray(Gd.A, float).reshape(k, k)
    return Ac, np.asarray(Gd.B, float).reshape(k, 1), np.asarray(Gd.C, float).reshape(1, k), \
        np.asarray(Gd.D, float).reshape(1, 1)


def exact_z_roots(vehicle: DualSpinVehicle, controller: Controller, sampling: Sampling, passive: bool = False):
    """All closed-loop roots (s = ln z / T), each mode's root by continuation in the coupling, and the
    discrete controller (:func:`dualspin.core.sampled.z_roots`)."""
    Gd = discrete_controller(controller, sampling)
    p, _ = rotate_repeated(plant_params(vehicle, passive=passive))
    T = sampling.sample_time
    s_all, modes = zcore.z_roots(p, controller_arrays(Gd), T, sampling.compute_delay, zcore.uncoupled_starts(p, T))
    return s_all, modes, Gd


def sampled_closed_form(vehicle: DualSpinVehicle, controller: Controller, sampling: Sampling, mode: int,
                        Gd: control.StateSpace | None = None) -> float:
    """First-order time constant of a mode of the sampled loop (:func:`dualspin.core.sampled.sampled_closed_form`)."""
    Gd = Gd if Gd is not None else discrete_controller(controller, sampling)
    return zcore.sampled_closed_form(rotate_repeated(plant_params(vehicle, passive=False))[0], controller_arrays(Gd),
                                     sampling.sample_time, sampling.compute_delay, mode)


def rigid_loop_z(Izz_payload: float, controller: Controller, sampling: Sampling) -> control.StateSpace:
    """The discrete rigid-body loop L(z) = G_d(z) P_d(z): the Tustin controller and the payload
    1/(Izz^P s^2) discretised exactly under the zero-order hold with the computation delay tau_d
    (the hold of :mod:`dualspin.core.sampled`: Phi = [[1, T], [0, 1]],
    Gamma0 = [h^2/2, h]/Izz^P with h = T - tau_d, Gamma1 = [[1, h], [0, 1]] [tau_d^2/2, tau_d]/Izz^P)."""
    import control

    T, td = sampling.sample_time, sampling.compute_delay
    h = T - td
    Phi = np.array([[1.0, T], [0.0, 1.0]])
    G0 = np.array([h * h / 2, h]) / Izz_payload
    G1 = np.array([[1.0, h], [0.0, 1.0]]) @ np.array([td * td / 2, td]) / Izz_payload
    if td > 0:                                       # the held u[k-1] is a state
        A = np.zeros((3, 3))
        A[:2, :2], A[:2, 2] = Phi, G1
        Pd = control.ss(A, np.array([[G0[0]], [G0[1]], [1.0]]), [[1.0, 0.0, 0.0]], [[0.0]], T)
    else:
        Pd = control.ss(Phi, G0.reshape(2, 1), [[1.0, 0.0]], [[0.0]], T)
    return discrete_controller(controller, sampling) * Pd


def sampled_loop_margins(Izz_payload: float, controller: Controller, sampling: Sampling) -> Margins:
    """Margins of the discrete rigid-body loop (:func:`rigid_loop_z`), with the keys and conventions of
    :mod:`dualspin.core.margins`; frequencies in rad/s up to the Nyquist frequency pi/T
    (:func:`dualspin.core.margins.discrete_loop_margins`)."""
    L = rigid_loop_z(Izz_payload, controller, sampling)
    roots = np.concatenate([np.roots(controller.num), np.roots(controller.den)])
    mags = np.abs(roots)[np.abs(roots) > 0]
    w_lo = 1e-4 * min(float(mags.min()) if mags.size else 1.0, 1.0)
    return discrete_loop_margins(np.asarray(L.A), np.asarray(L.B), np.asarray(L.C), np.asarray(L.D),
                                 sampling.sample_time, w_lo)


@dataclass(frozen=True)
class SampledMode:
    """One mode of the sampled loop: exact roots (s-plane, loop only and net) and the sampled closed form."""

    name: str
    root: complex                 # the digital loop alone (no passive damping; a mode's structural damping in)
    net_root: complex             # with passive damping
    tau_closed_form: float
    tau_continuous_exact: float
    tau_continuous_net_exact: float

    def to_dict(self) -> dict:
        tau, tau_net = float(tau_of_root(self.root)), float(tau_of_root(self.net_root))
        tcf = self.tau_closed_form
        return {"name": self.name, "root": {"re": self.root.real, "im": self.root.imag},
                "net_root": {"re": self.net_root.real, "im": self.net_root.imag},
                "tau_exact_s": tau, "damping_ratio_exact": float(damping_ratio_of_root(self.root)),
                "tau_net_exact_s": tau_net, "damping_ratio_net_exact": float(damping_ratio_of_root(self.net_root)),
                "tau_closed_form_s": tcf, "tau_continuous_exact_s": self.tau_continuous_exact,
                "tau_continuous_net_exact_s": self.tau_continuous_net_exact,
                "stable": bool(self.net_root.real < -1e-12 * abs(self.net_root))}


def analyze_sampled(vehicle: DualSpinVehicle, controller: Controller, continuous: list[tuple[float, float]]) -> dict:
    """The ``sampled`` section of ``analyze``: z-domain exact roots (loop only and net) and the sampled
    closed form; ``continuous`` holds each mode's (loop-only, net) continuous exact time constants."""
    smp = controller.sampling
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", AliasingWarning)
        notes = check_nyquist(vehicle, smp)
    _, modes, Gd = exact_z_roots(vehicle, controller, smp, passive=False)
    s_all, modes_net, _ = exact_z_roots(vehicle, controller, smp, passive=True)
    out = []
    for k, (name, s) in enumerate(modes.items()):
        out.append(SampledMode(name, s, modes_net[name], sampled_closed_form(vehicle, controller, smp, k, Gd),
                               *continuous[k]).to_dict())
    loop = loop_dict(s_all, sampled_loop_margins(vehicle.Izz_payload, controller, smp))
    return {"sample_time_s": smp.sample_time, "compute_delay_s": smp.compute_delay, "prewarp_rad_s": smp.prewarp,
            "nyquist_rad_s": math.pi / smp.sample_time, "modes": out,
            "closed_loop_stable": bool(np.all(np.abs(np.exp(s_all * smp.sample_time)) < 1 - 1e-12)),
            "loop": loop,
            "warnings": notes or [str(w.message) for w in caught]}
