"""Sampled-data despin controllers: exact z-domain analysis and the sampled closed form.

The compensator G(s) is discretised by Tustin's rule (optionally prewarped)
with python-control's ``sample_system``; its output drives a zero-order hold
after a computation delay tau_d <= T. The plant (Eqs. 1-4 plus modes, the
state matrices of :func:`dualspin.plant.state_matrices`) is discretised
*exactly* under that hold:

    x[k+1] = Phi x[k] + Gamma0 u[k] + Gamma1 u[k-1],
    Phi = e^{AT}, Gamma0 = int_0^{T - tau_d} e^{As} ds B, Gamma1 = e^{A(T - tau_d)} int_0^{tau_d} e^{As} ds B.

The closed-loop roots z map back to s = ln(z)/T. The nutation (or mode) root
is identified by continuation in the coupling, as in continuous time: at zero
coupling it is exactly e^{j omega T} of the uncoupled mode, and the eigenvalues
are tracked as the coupling grows to its real value.

The closed form extended to the sampled loop (derivation in
``docs/sampled-data.md``): split the plant into the rest and the mode's dipole,
P(s) = P_R(s) + c/(s^2 + w0^2), c = kappa/((1 - kappa) Izz^P), w0 = w/sqrt(1 - kappa)
(kappa = r or rho). Under the hold the dipole's pulse transfer function has a
pole at z_o = e^{j w0 T} with residue R; to first order

    delta z = -R G_d(z_o) / (1 + G_d(z_o) P_Rd(z_o)),   s = ln(z_o + delta z) / T,

which tends, as T -> 0, to delta s = -j (kappa/(1 - kappa)) w0 H/(2 (1 + H)), the
corrected continuous form to first order in kappa.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import control
import numpy as np
from scipy.linalg import expm

from .compensators import Controller, Sampling
from .errors import ConfigError
from .plant import PlantParams, plant_params, state_matrices
from .vehicle import DualSpinVehicle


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
    G = control.ss(controller.pade_tf(6))        # discretise the state space: well conditioned as T -> 0
    return control.sample_system(G, sampling.sample_time, method="tustin", prewarp_frequency=sampling.prewarp)


def _gammas(A: np.ndarray, B: np.ndarray, T: float, tau_d: float):
    """Phi, Gamma0, Gamma1 of the hold with computation delay (module docstring)."""
    n = A.shape[0]

    def phi_gamma(t):
        M = np.zeros((n + 1, n + 1))
        M[:n, :n], M[:n, n] = A * t, B * t
        E = expm(M)
        return E[:n, :n], E[:n, n]

    Phi, _ = phi_gamma(T)
    P1, G0 = phi_gamma(T - tau_d)
    _, Gd = phi_gamma(tau_d)
    return Phi, G0, P1 @ Gd


def closed_loop_z(p: PlantParams, Gd: control.StateSpace, sampling: Sampling) -> np.ndarray:
    """Closed-loop transition matrix of [plant, u[k-1] (with a compute delay), controller]."""
    A, B, iz = state_matrices(p)
    T, td = sampling.sample_time, sampling.compute_delay
    Phi, G0, G1 = _gammas(A, B, T, td)
    n = A.shape[0]
    Ac, Bc, Cc, Dc = (np.atleast_2d(np.asarray(x, float)) for x in (Gd.A, Gd.B, Gd.C, Gd.D))
    k = Ac.shape[0] if Gd.nstates else 0
    C = np.zeros(n)
    C[iz] = 1.0
    d = 1 if td > 0 else 0
    N = n + d + k
    M = np.zeros((N, N))
    g_x = float(Dc[0, 0]) * C                            # g = Cc xc + Dc theta, u = -g
    M[:n, :n] = Phi - np.outer(G0, g_x)
    if k:
        M[:n, n + d:] = -np.outer(G0, Cc[0])
        M[n + d:, :n] = np.outer(Bc[:, 0], C)
        M[n + d:, n + d:] = Ac
    if d:
        M[:n, n] = G1
        M[n, :n] = -g_x
        if k:
            M[n, n + d:] = -Cc[0]
    return M


def _scaled(p: PlantParams, eps: float) -> PlantParams:
    return p._replace(Ixz=p.Ixz * math.sqrt(eps), delta2=p.delta2 * eps)


@dataclass(frozen=True)
class SampledMode:
    """One mode of the sampled loop: exact root (s-plane) and the sampled closed form."""

    name: str
    root: complex
    tau_exact: float
    damping_ratio_exact: float
    tau_closed_form: float
    tau_continuous_exact: float

    def to_dict(self) -> dict:
        return {"name": self.name, "root": {"re": self.root.real, "im": self.root.imag},
                "tau_exact_s": self.tau_exact, "damping_ratio_exact": self.damping_ratio_exact,
                "tau_closed_form_s": self.tau_closed_form, "tau_continuous_exact_s": self.tau_continuous_exact,
                "stable": bool(self.root.real < 0)}


def exact_z_roots(vehicle: DualSpinVehicle, controller: Controller, sampling: Sampling, steps: int = 60):
    """All closed-loop roots (s = ln z / T) and each mode's root by continuation in the coupling."""
    T = sampling.sample_time
    Gd = discrete_controller(controller, sampling)
    p = plant_params(vehicle, passive=False)
    lam = np.linalg.eigvals(closed_loop_z(p, Gd, sampling))
    starts = []
    if p.nutation:
        starts.append(("nutation", np.exp(1j * p.omega_n * T)))
    for i in range(len(p.delta2)):
        w, z = float(p.omega_f[i]), float(p.zeta[i])
        starts.append((f"flex_modes.{i}", np.exp((-z * w + 1j * w * math.sqrt(1 - z * z)) * T)))
    modes = {}
    for name, z0 in starts:
        z = z0
        for eps in np.linspace(0, 1, steps + 1)[1:]:
            ev = np.linalg.eigvals(closed_loop_z(_scaled(p, eps), Gd, sampling))
            z = ev[np.argmin(np.abs(ev - z))]
        modes[name] = complex(np.log(z) / T)
    s_all = np.log(lam.astype(complex)) / T
    return s_all, modes, Gd


def _pulse(A, B, C, T, td, z):
    """Pulse transfer function C (zI - Phi)^-1 (Gamma0 + Gamma1 / z) of (A, B, C) under the delayed hold."""
    Phi, G0, G1 = _gammas(A, B, T, td)
    return complex(C @ np.linalg.solve(z * np.eye(A.shape[0]) - Phi, G0 + G1 / z))


def sampled_closed_form(vehicle: DualSpinVehicle, controller: Controller, sampling: Sampling, mode: int,
                        Gd: control.StateSpace | None = None) -> float:
    """First-order time constant of a mode of the sampled loop (module docstring), structural damping
    of a flexible mode added by Eq. (20)."""
    from .interaction import structural_tau, tau_net

    T, td = sampling.sample_time, sampling.compute_delay
    Gd = Gd if Gd is not None else discrete_controller(controller, sampling)
    p = plant_params(vehicle, passive=False)
    if p.nutation and mode == 0:
        kappa, w, zeta = float(p.r), float(p.omega_n), 0.0
        rest = p._replace(Ixz=p.Ixz * 0.0)
    else:
        i = mode - (1 if p.nutation else 0)
        kappa, w, zeta = float(p.rho[i]), float(p.omega_f[i]), float(p.zeta[i])
        d2 = p.delta2.copy()
        d2[i] = 0.0
        rest = p._replace(delta2=d2)
    if kappa == 0:
        return math.inf
    w0 = w / math.sqrt(1 - kappa)
    c = kappa / ((1 - kappa) * float(p.Izz))
    zo = np.exp(1j * w0 * T)
    # residue of the dipole's pulse transfer function at z_o
    Ad, Bd, Cd = np.array([[0.0, 1.0], [-w0 * w0, 0.0]]), np.array([0.0, c]), np.array([1.0, 0.0])
    Phi, G0, G1 = _gammas(Ad, Bd, T, td)
    ev, V = np.linalg.eig(Phi)
    k = int(np.argmin(np.abs(ev - zo)))
    Wl = np.linalg.inv(V)
    R = complex((Cd @ V[:, k]) * (Wl[k] @ (G0 + G1 / zo)))
    A, B, iz = state_matrices(rest)
    C = np.zeros(A.shape[0])
    C[iz] = 1.0
    PR = _pulse(A, B, C, T, td, zo)
    G = complex(np.asarray(Gd(zo)).reshape(-1)[0])
    dz = -R * G / (1 + G * PR)
    s = np.log(zo + dz) / T
    tau = -1.0 / s.real if s.real != 0 else math.inf
    return float(tau_net(tau, structural_tau(kappa, w, zeta))) if zeta else float(tau)


def analyze_sampled(vehicle: DualSpinVehicle, controller: Controller, continuous_taus: list[float]) -> dict:
    """The ``sampled`` section of ``analyze``: z-domain exact roots and the sampled closed form."""
    smp = controller.sampling
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", AliasingWarning)
        notes = check_nyquist(vehicle, smp)
    s_all, modes, Gd = exact_z_roots(vehicle, controller, smp)
    out = []
    for k, (name, s) in enumerate(modes.items()):
        tau = -1.0 / s.real if s.real != 0 else math.inf
        out.append(SampledMode(name, s, tau, -s.real / abs(s), sampled_closed_form(vehicle, controller, smp, k, Gd),
                               continuous_taus[k]).to_dict())
    return {"sample_time_s": smp.sample_time, "compute_delay_s": smp.compute_delay, "prewarp_rad_s": smp.prewarp,
            "nyquist_rad_s": math.pi / smp.sample_time, "modes": out,
            "closed_loop_stable": bool(np.all(np.abs(np.exp(s_all * smp.sample_time)) < 1 - 1e-12)),
            "warnings": notes or [str(w.message) for w in caught]}
