"""Transfer functions and the state space of a vehicle: Eqs. (6)-(8), (24) and Eqs. (1)-(4) with modes.

python-control objects built from the core's arrays (:mod:`dualspin.core.plant`,
where the dipoles and the mass-matrix state space are derived): a vehicle
becomes :class:`~dualspin.core.plant.PlantParams` by :func:`plant_params`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .core import plant as core_plant
from .core.plant import MODELS, PlantParams, _combine, dipoles, state_matrices
from .vehicle import DualSpinVehicle

if TYPE_CHECKING:  # pragma: no cover - python-control is imported by the functions that build a system (start-up)
    import control

__all__ = ["MODELS", "plant_params", "stiffness_polynomials", "plant_tf", "eq6_tf", "eq7_tf", "eq8_tf",
           "eq24_tf", "state_space", "state_names", "dipoles"]


def _damper_arrays(dampers) -> tuple:
    """(mass, position, axis, stiffness, damping) of ``dampers`` with a leading axis over them
    (position and axis (d, 3)), or five None."""
    if not dampers:
        return (None,) * 5
    f = np.array
    return (f([d.mass for d in dampers]), f([d.position for d in dampers]), f([d.axis for d in dampers]),
            f([d.stiffness for d in dampers]), f([d.damping for d in dampers]))


def plant_params(vehicle: DualSpinVehicle, passive: bool = True) -> PlantParams:
    """The :class:`PlantParams` of one vehicle (0-d arrays; the dampers' with a leading axis over them,
    payload and rotor dampers apart, each in the order of ``vehicle.dampers``).

    ``passive``: with the passive dissipation, the equivalent damping of ``[passive]`` and the
    dampers' degrees of freedom; without it every damper is locked at rest (its mass stays in the
    inertias, a rotor damper's averaged over a revolution), see
    :meth:`~dualspin.core.plant.PlantParams.without_dissipation`.
    """
    v = vehicle
    nut = v.has_nutation
    sig = v.passive.rate if (passive and v.passive and nut) else 0.0
    f = np.array
    m = v.flex_modes
    on = passive and nut
    return PlantParams(nut, f(v.Izz_payload), f(v.Ixx if nut else np.nan), f(v.Iyy if nut else np.nan),
                       f(v.Ixz_payload), f(v.rotor_momentum), f(sig),
                       f([x.effective_inertia for x in m], float), f([x.zeta for x in m], float),
                       f([x.omega for x in m], float), *_damper_arrays(v.payload_dampers if on else ()),
                       *_damper_arrays(v.rotor_dampers if on else ()), f(v.spin_rate) if nut else None)


def stiffness_polynomials(vehicle: DualSpinVehicle, model: str = "coupled",
                          passive: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Polynomials (W, S) with theta_z/T_z = W / (Izz^P s^2 S) for ``model``."""
    dps = dipoles(plant_params(vehicle, passive))
    return _combine([d.w for d in dps], [d.c for d in dps], model,
                    np.polymul, np.polysub, np.array([1.0]))


def plant_tf(vehicle: DualSpinVehicle, model: str = "coupled", passive: bool = True) -> control.TransferFunction:
    """theta_z / T_z with every mode: exact coupled (default) or Eq. (24)'s product. With a
    ``[damper]`` (and ``passive``) the coupled plant comes from :func:`state_space`, which carries the
    damper's degree of freedom (no dipole form); Eq. (24) is the paper's plant, without it."""
    import control

    if model == "coupled" and passive and vehicle.payload_dampers:
        return control.tf(state_space(vehicle, passive=True))
    W, S = stiffness_polynomials(vehicle, model, passive)
    return control.tf(W, vehicle.Izz_payload * np.polymul([1.0, 0.0, 0.0], S))


def eq6_tf(vehicle: DualSpinVehicle) -> control.TransferFunction:
    """Eq. (6): theta_z/T_z = (s^2 + omega_n^2) / [Izz^P s^2 ((1 - r) s^2 + omega_n^2)]."""
    import control

    _need_nutation(vehicle)
    wn2, r = vehicle.omega_n**2, vehicle.r
    return control.tf([1.0, 0.0, wn2], vehicle.Izz_payload * np.array([1 - r, 0.0, wn2, 0.0, 0.0]))


def eq7_tf(vehicle: DualSpinVehicle) -> control.TransferFunction:
    """Eq. (7): omega_x/T_z = (Ixz^P s / Ixx) / [Izz^P ((1 - r) s^2 + omega_n^2)]."""
    import control

    _need_nutation(vehicle)
    wn2, r = vehicle.omega_n**2, vehicle.r
    return control.tf([vehicle.Ixz_payload / vehicle.Ixx, 0.0],
                      vehicle.Izz_payload * np.array([1 - r, 0.0, wn2]))


def eq8_tf(vehicle: DualSpinVehicle) -> control.TransferFunction:
    """Eq. (8): omega_z/omega_x = (s^2 + omega_n^2) / (s^2 Ixz^P / Ixx); needs Ixz^P != 0."""
    import control

    _need_nutation(vehicle)
    if vehicle.Ixz_payload == 0:
        raise ValueError("Eq. 8 is undefined for Ixz_payload = 0 (no coupling path)")
    return control.tf([1.0, 0.0, vehicle.omega_n**2],
                      [vehicle.Ixz_payload / vehicle.Ixx, 0.0, 0.0])


def eq24_tf(vehicle: DualSpinVehicle) -> control.TransferFunction:
    """Eq. (24): D_f(s) = D_R(s) prod_f (s^2 + 2 xi w s + w^2)/((1 - rho) s^2 + 2 xi w s + w^2)."""
    return plant_tf(vehicle, "eq24", passive=False)


def _need_nutation(vehicle):
    if not vehicle.has_nutation:
        raise ValueError("a single-axis body has no nutation mode")


def state_names(vehicle: DualSpinVehicle, rotor: bool = False, passive: bool = True) -> list[str]:
    """State order of :func:`state_space` (:func:`dualspin.core.plant.state_names`); each payload
    damper's displacement ``u{j}`` and rate ``u{j}_dot`` with ``passive`` (a locked damper has no
    state). Rotor dampers are not in this time-invariant model (:func:`periodic_state_space`)."""
    nd = len(vehicle.payload_dampers) if (passive and vehicle.has_nutation) else 0
    names = core_plant.state_names(vehicle.has_nutation, len(vehicle.flex_modes), nd)
    return names + (["omega_s"] if rotor and vehicle.has_nutation else [])


def state_space(vehicle: DualSpinVehicle, passive: bool = True, rotor: bool = False) -> control.StateSpace:
    """Linear state space of Eqs. (1)-(4) plus hybrid-coordinate modes (and the payload damper's
    displacement with ``passive``), input T_z, output theta_z.

    Built from the mass matrix, independently of :func:`plant_tf`::

        Ixx w'x - Ixz w'z              = -h wy - Ixx sigma wx      (1)
        Iyy w'y                        =  h wx - Iyy sigma wy      (2)
        -Ixz w'x + Izz w'z + sum d_i q''_i = T_z                   (3)
        d_i w'z + q''_i + 2 z_i w_i q'_i + w_i^2 q_i = 0            (hybrid coordinates)
        g . w' + m u'' + c u' + k u = 0, g = m (b x n)             (damper; its g u'' enters 1-3)
        Izz^R w's = -T_z                                           (4, only if ``rotor``)

    with h = Izz^R omega_so, d_i = delta_i and sigma = 1/tau_passive (if
    ``passive``). The rotor rate (Eq. 4) does not feed back at first order;
    it is left out unless asked for, since its pole at s = 0 is not part of
    the loop.
    """
    import control

    A, B, iz = state_matrices(plant_params(vehicle, passive).without_rotor_dampers())
    B = B[:, None]
    names = state_names(vehicle, passive=passive)
    C = np.zeros((1, len(names)))
    C[0, iz] = 1.0
    if rotor and vehicle.has_nutation:
        A = np.pad(A, ((0, 1), (0, 1)))
        B = np.vstack([B, [[-1.0 / vehicle.Izz_rotor]]])
        C = np.pad(C, ((0, 0), (0, 1)))
        names = names + ["omega_s"]
    return control.ss(A, B, C, 0, states=names, inputs=["T_z"], outputs=["theta_z"])


def periodic_state_space(vehicle: DualSpinVehicle, t) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """A(t), B(t) (stacked over ``t``, s) and the state names of the plant linearised about the
    nominal motion with every damper, payload and rotor (:func:`dualspin.core.plant.periodic_matrices`:
    periodic at the relative spin rate when a rotor damper is present), input T_z."""
    A, B, _ = core_plant.periodic_matrices(plant_params(vehicle), np.asarray(t, float))
    nr = len(vehicle.rotor_dampers)
    names = state_names(vehicle) + core_plant.rotor_state_names(nr)
    return A, B, names
