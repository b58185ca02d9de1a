"""Exact closed-loop roots and their identification with the vehicle's modes.

The closed-loop characteristic equation (Eq. 11 generalised to any number
of modes) is, with theta_z/T_z = W / (Izz^P s^2 S) from :mod:`dualspin.plant`
and G(s) = N_G(s)/D_G(s) exp(-s T_d):

    Phi(s; eps) = Izz^P s^2 D_G(s) S(s; eps) + N_G(s) exp(-s T_d) W(s) = 0

For a single nutation dipole this is Izz^P s^2 D_G [(1 - r) s^2 + omega_n^2]
+ N_G (s^2 + omega_n^2) = 0, i.e. Eq. (11) times Izz^P s^2 D_G.

**Root identification by continuation in the coupling.** ``eps`` scales
every coupling parameter (r and each rho). At eps = 0 each mode's root is
exactly its uncoupled root (j omega_n; the cantilever root of a flexible
mode), whatever the loop does, and the rigid loop's roots sit where
1 + H = 0. The path eps: 0 -> 1 is followed by a tangent predictor and a
Newton corrector on Phi. The paper's first-order theory is an expansion in
the same small parameter. A step is accepted only if Newton converges *and*
the correction is small against the step just taken, so the path cannot
jump to a neighbouring root; otherwise the step is halved (down to 1e-9).
This is robust when roots come close: the path is resolved finely exactly
there. The end point is then matched against the eigenvalues of the
closed-loop state space (:func:`closed_loop_eigenvalues`); the distance to
the nearest *other* root is reported as ``separation`` so a user can see
when identification was delicate. If continuation fails the nearest
eigenvalue to the open-loop root is used and ``method`` says so.

A transport delay is handled exactly: Phi carries exp(-s T_d); the state
space uses a Pade approximant whose eigenvalues are refined by Newton on the
exact transcendental Phi.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control
import numpy as np

from .compensators import as_controller
from .plant import dipoles, state_space
from .vehicle import DualSpinVehicle

PADE_ORDER = 8


class CharacteristicFunction:
    """Phi(s; eps) of the closed loop for one design; callable on complex scalars or arrays.

    A thin wrapper of :func:`dualspin.batch.characteristic` on a one-point batch,
    so the scalar and vectorised solvers share one characteristic function.
    """

    def __init__(self, vehicle: DualSpinVehicle, controller, model: str = "coupled",
                 passive: bool = True):
        from .batch import Batch

        self.vehicle = vehicle
        self.controller = as_controller(controller)
        self.model = model
        self.passive = passive
        self._batch = Batch.of(vehicle, self.controller)

    def __call__(self, s, eps=1.0):
        from .batch import characteristic

        s = np.asarray(s, complex)
        out = characteristic(self._batch, s.reshape(-1), eps, self.model, self.passive).v
        return out.reshape(s.shape) if s.ndim else complex(out[0])


def newton(f, s0: complex, tol: float = 1e-13, maxiter: int = 40) -> tuple[complex, bool, int]:
    """Newton's method on a holomorphic scalar ``f`` (central-difference derivative)."""
    s = complex(s0)
    for it in range(1, maxiter + 1):
        h = 1e-7 * max(abs(s), 1e-6)
        fs = complex(f(s))
        d = complex(f(s + h) - f(s - h)) / (2 * h)
        if d == 0 or not (math.isfinite(d.real) and math.isfinite(d.imag)):
            return s, False, it
        ds = fs / d
        s -= ds
        if not (math.isfinite(s.real) and math.isfinite(s.imag)):
            return s, False, it
        if abs(ds) <= tol * max(abs(s), 1e-9):
            return s, True, it
    return s, False, maxiter


def continue_root(F: CharacteristicFunction, s0: complex, h0: float = 0.05,
                  h_min: float = 1e-9, max_steps: int = 5000) -> tuple[complex, bool, int]:
    """Follow the root of F(s; eps) from (s0, eps=0) to eps=1. Returns (root, ok, steps)."""
    s, eps, h = complex(s0), 0.0, h0
    steps = 0
    while eps < 1.0 and steps < max_steps:
        steps += 1
        h = min(h, 1.0 - eps)
        # tangent ds/deps = -F_eps / F_s by central differences
        dh = 1e-7 * max(abs(s), 1e-6)
        Fs = complex(F(s + dh, eps) - F(s - dh, eps)) / (2 * dh)
        de = 1e-6
        Fe = complex(F(s, eps + de) - F(s, eps - de)) / (2 * de)
        t = -Fe / Fs if Fs != 0 else 0.0
        pred = s + h * t
        new, ok, its = newton(lambda z: F(z, eps + h), pred)
        if ok and abs(new - pred) <= 0.3 * abs(new - s) + 1e-10 * abs(s):
            s, eps = new, eps + h
            if its <= 3:
                h *= 2.0
        else:
            h /= 2.0
            if h < h_min:
                return s, False, steps
    return s, eps >= 1.0, steps


def closed_loop_eigenvalues(vehicle: DualSpinVehicle, controller, passive: bool = True,
                            pade_order: int = PADE_ORDER) -> np.ndarray:
    """All closed-loop roots of the state-space loop (Eqs. 1-4 + modes + controller).

    With a delay, the eigenvalues of the Pade model are refined by Newton on
    the exact equation where the approximant is accurate (|s| T_d < order).
    """
    c = as_controller(controller)
    P = state_space(vehicle, passive=passive)
    G = control.ss(c.pade_tf(pade_order))
    cl = control.feedback(P, G)
    lam = np.linalg.eigvals(np.asarray(cl.A, float)) if cl.nstates else np.array([], complex)
    if c.delay and lam.size:
        F = CharacteristicFunction(vehicle, c, "coupled", passive)
        out = lam.astype(complex).copy()
        for i, z in enumerate(lam):
            if abs(z) * c.delay < pade_order:
                zz, ok, _ = newton(F, z)
                if ok and abs(zz - z) < 0.1 * max(abs(z), 1e-6):
                    out[i] = zz
        lam = out
    return lam


def uncoupled_root(w: np.ndarray) -> complex:
    """Upper-half-plane root of a mode polynomial w(s) = s^2 + 2 a s + b."""
    rts = np.roots(w)
    return complex(rts[np.argmax(rts.imag)])


@dataclass(frozen=True)
class ModeRoot:
    """The exact closed-loop root of one mode and how it was identified."""

    name: str
    root: complex              # upper half plane
    uncoupled: complex         # root at zero coupling, the path's start
    method: str                # "continuation" or "nearest eigenvalue (continuation failed)"
    steps: int
    separation: float          # distance to the nearest other closed-loop root / |root|
    eigen_mismatch: float      # |root - matched eigenvalue| / |root| (0 if not checked)

    @property
    def tau(self) -> float:
        """-1/Re(root); inf for an undamped root."""
        return tau_of_root(self.root)

    @property
    def damping_ratio(self) -> float:
        """-Re(root)/|root|."""
        return -self.root.real / abs(self.root)


def tau_of_root(s: complex) -> float:
    """Time constant -1/Re(s); inf when Re(s) is zero to round-off."""
    if abs(s.real) <= 1e-13 * abs(s):
        return math.inf
    return -1.0 / s.real


def mode_roots(vehicle: DualSpinVehicle, controller, model: str = "coupled", passive: bool = True,
               eigenvalues: np.ndarray | None = None) -> list[ModeRoot]:
    """Exact closed-loop root of every mode (nutation first, then each flexible mode).

    ``model`` is ``"coupled"`` (the state-space plant, default) or ``"eq24"``
    (the paper's product of dipoles). For the coupled model the roots are
    checked against ``eigenvalues`` (computed if not given).
    """
    F = CharacteristicFunction(vehicle, controller, model, passive)
    if model == "coupled" and eigenvalues is None:
        eigenvalues = closed_loop_eigenvalues(vehicle, controller, passive)
    out = []
    for d in dipoles(vehicle, passive):
        s0 = uncoupled_root(d.w)
        root, ok, steps = continue_root(F, s0)
        method = "continuation"
        sep, mism = math.nan, 0.0
        if eigenvalues is not None and eigenvalues.size:
            dist = np.abs(eigenvalues - root)
            if not ok:
                # fall back: nearest eigenvalue to the open-loop (eps = 1, H = 0) root
                ol = _open_loop_root(vehicle, d)
                i = int(np.argmin(np.abs(eigenvalues - ol)))
                root = complex(eigenvalues[i])
                root = complex(root.real, abs(root.imag))
                method = "nearest eigenvalue (continuation failed)"
                dist = np.abs(eigenvalues - root)
            i = int(np.argmin(dist))
            mism = float(dist[i] / abs(root))
            others = np.delete(eigenvalues, i)
            others = others[np.abs(others - np.conj(root)) > 1e-9 * abs(root)] if others.size else others
            sep = float(np.min(np.abs(others - root)) / abs(root)) if others.size else math.inf
        elif not ok:
            method = "continuation (did not converge)"
        out.append(ModeRoot(d.name, root, s0, method, steps, sep, mism))
    return out


def _open_loop_root(vehicle, d) -> complex:
    """Root of w - c (the mode with coupling, loop open)."""
    return uncoupled_root(np.polysub(d.w, d.c))


def is_stable(roots, tol: float = 1e-12) -> bool:
    """Every root strictly in the left half plane (relative tolerance ``tol``)."""
    roots = np.asarray(roots, complex)
    if roots.size == 0:
        return True
    return bool(np.all(roots.real < -tol * np.maximum(np.abs(roots), 1e-12)))
