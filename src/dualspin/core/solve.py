"""The one root solver: closed forms, exact closed-loop roots and their identification, for N designs.

For a :class:`~dualspin.core.charfn.Batch` of N designs:

* :func:`closed_forms` evaluates Eqs. (12)-(25) for every mode (the seeds);
* :func:`exact_roots` finds the exact closed-loop root of every mode, seeded
  by the corrected first-order root and refined by Newton on the
  characteristic function Phi (analytic derivative by dual numbers). Where
  Newton fails, lands farther from its seed than the first-order shift itself,
  loses most of the mode's frequency, or finds two modes' roots close
  together, the point falls back to **continuation in the coupling**: at
  eps = 0 each mode's root is exactly its uncoupled root, whatever the loop
  does, and the path eps: 0 -> 1 is followed by a tangent predictor and a
  Newton corrector (32, then 128, then 512 fixed steps, each point's path in
  the fused kernel of :mod:`dualspin.core.kernels`, then adaptive steps per
  point, each step accepted only if Newton converges and its correction is
  small against the step, so the path cannot jump to a neighbouring root). The end point is confirmed on the eigenvalues of the
  closed-loop state matrices; if that fails the nearest eigenvalue is taken and
  the method code says so. A single design (``analyze``) is the case N = 1.
* :func:`closed_loop_eigenvalues`: every closed-loop root (a transport delay by
  its Pade approximant, refined by Newton on the exact transcendental Phi);
* :func:`open_loop_roots`: each mode's root with the loop open (the plant
  alone, passive damping included; :func:`exact_roots` with G = 0), the
  reference of the loop's effect.

**Payload dampers** are degrees of freedom of the plant (:mod:`dualspin.core.plant`).
They belong to the passive dissipation: with ``passive`` the damper moves (Phi from the
plant's polynomial matrix, :func:`~dualspin.core.charfn.characteristic_matrix`), without
it the damper is locked at rest and the loop-only roots are those of the damper-free
plant. The continuation parameter eps scales the couplings of the despin axis (Ixz, each
delta_i, each damper's g_z), so at eps = 0 the nutation root is the root of the nutation-
with-dampers block nearest j omega_n (:func:`uncoupled_nutation`), whatever the loop
does; the seed adds the closed forms' shifts to it. The paper's Eq. (24) plant has no
damper.

Method codes per point and mode: 0 Newton from the closed form,
1 continuation confirmed by eigenvalues, 2 nearest eigenvalue to the seed.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from . import closedform as ix
from . import kernels
from .charfn import Batch, characteristic, composite_loop, uses_matrix
from .controller import PADE_ORDER, canonical_matrices
from .plant import REPEATED, rotate_repeated, state_matrices

NEWTON, CONTINUATION, NEAREST = 0, 1, 2
METHOD_NAMES = {NEWTON: "newton from the closed form", CONTINUATION: "continuation in the coupling",
                NEAREST: "nearest eigenvalue (continuation failed)"}


# --- closed forms (the seeds) ------------------------------------------------------------------

@dataclass
class ModeArrays:
    """Closed forms of one mode over the batch (arrays of N)."""

    name: str
    coupling: np.ndarray
    omega: np.ndarray
    H: np.ndarray
    s_o: np.ndarray              # open-loop root j omega / sqrt(1 - coupling), Eq. 12
    uncoupled: np.ndarray        # root at zero coupling (continuation start)
    seed: np.ndarray             # corrected first-order closed-loop root (+ structural shift)
    M: np.ndarray                # M(A-bar, phi), Eq. 17
    tau_published: np.ndarray
    tau_corrected: np.ndarray
    tau_extra: np.ndarray        # structural (flex) or passive (nutation) time constant, inf if none
    zeta: np.ndarray             # structural damping ratio (0 for nutation)
    uncoupled_net: np.ndarray | None = None   # root at zero coupling with the passive dissipation
                                              # (sigma and dampers) of the coupled model
    tau_sink: np.ndarray | None = None        # energy-sink estimate of the dampers, both bodies (inf: none)
    sink_coupling: np.ndarray | None = None   # its validity parameter q (nan: no damper)
    sink_payload_rate: np.ndarray | None = None   # the payload dampers' share of 1/tau_sink (1/s)
    sink_rotor_rate: np.ndarray | None = None     # the rotor dampers' share (signed; 1/s)

    @property
    def is_nutation(self) -> bool:
        return self.name == "nutation"


def use_kernels(kernel: bool | None = None) -> bool:
    """Whether the fused kernels (:mod:`dualspin.core.kernels`) compute the closed forms and the
    ordinary points' Newton: ``kernel`` if given, else yes unless ``DUALSPIN_KERNELS=numpy``."""
    return kernels.enabled() if kernel is None else bool(kernel)


def mode_names(p) -> list[str]:
    """The modes of the plant ``p`` in the order of :func:`closed_forms` (and of every results table):
    ``nutation`` on a dual-spin vehicle, then ``flex_modes.0``, ``flex_modes.1``, ..."""
    return (["nutation"] if p.nutation else []) + [f"flex_modes.{i}" for i in range(len(p.delta2))]


def closed_forms(b: Batch, kernel: bool | None = None) -> list[ModeArrays]:
    """Eqs. (12)-(25) for nutation (if any) and each flexible mode, vectorised over the batch: one
    fused loop over the points per mode (:func:`dualspin.core.kernels.closed_form_mode`), or with
    ``kernel=False`` the numpy expressions below (the same values: bit for bit but for the last
    bit of tau_published)."""
    if not use_kernels(kernel):
        return _closed_forms_numpy(b)
    p = b.plant
    pk = kernels.pack(b)
    modes = []
    for k, name in enumerate(mode_names(p)):
        o = kernels.closed_form_mode(pk, k)
        zeta = np.zeros(b.n) if name == "nutation" else np.broadcast_to(p.zeta[k - p.nutation], (b.n,))
        # no damper: tau_sink inf (only ever read through arithmetic: a read-only view), q nan (a column)
        unc_net, tau_sink, q = o["uncoupled_net"], np.broadcast_to(np.inf, (b.n,)), np.full(b.n, np.nan)
        sink = (tau_sink, q, None, None)
        if name == "nutation" and (p.has_damper or p.has_rotor_damper):
            if p.has_damper:
                unc_net = uncoupled_nutation(b)
            sink = nutation_energy_sink(p, o["H"], b.n)
        modes.append(ModeArrays(name, o["coupling"], o["omega"], o["H"], o["s_o"], o["uncoupled"], o["seed"],
                                o["M"], o["tau_published"], o["tau_corrected"], o["tau_extra"], zeta, unc_net,
                                *sink))
    return modes


def _closed_forms_numpy(b: Batch) -> list[ModeArrays]:
    """:func:`closed_forms` stage by stage in numpy (the reference of the kernel)."""
    p = b.plant
    modes = []
    specs = []
    if p.nutation:
        with np.errstate(divide="ignore"):
            tp = np.broadcast_to(1.0 / p.sigma, (b.n,)) if b.has_passive else np.full(b.n, np.inf)
        specs.append(("nutation", p.r, p.omega_n, np.zeros(b.n), tp))
    for i in range(len(p.delta2)):
        rho = p.rho[i]
        specs.append((f"flex_modes.{i}", rho, p.omega_f[i], p.zeta[i],
                      ix.structural_tau(rho, p.omega_f[i], p.zeta[i])))
    for k, (name, cpl, w, zeta, extra) in enumerate(specs):
        cpl, w = np.broadcast_to(cpl, (b.n,)), np.broadcast_to(w, (b.n,))
        zeta = np.broadcast_to(zeta, (b.n,))
        so = ix.open_loop_root(cpl, w)
        H = composite_loop(b, so, k)
        M = ix.m_from_loop(H, cpl)
        with np.errstate(divide="ignore", invalid="ignore"):
            ds = ix.root_shift(cpl, w, H)
        unc = -zeta * w + 1j * w * np.sqrt(1 - zeta**2)
        seed = so + np.nan_to_num(ds)
        if name != "nutation":  # structural damping shifts the open-loop root by -zeta w/(1 - rho)
            seed = seed - zeta * w / (1 - cpl)
        unc_net, sink = unc, (np.full(b.n, np.inf), np.full(b.n, np.nan), None, None)
        if name == "nutation":
            unc_net = unc - np.broadcast_to(p.sigma, (b.n,))
            if p.has_damper:
                unc_net = uncoupled_nutation(b)
            if p.has_damper or p.has_rotor_damper:
                sink = nutation_energy_sink(p, H, b.n)
        modes.append(ModeArrays(name, cpl, w, H, so, unc, seed, M, ix.tau_published_from_m(cpl, w, M),
                                ix.tau_corrected_from_m(cpl, w, M), np.broadcast_to(extra, (b.n,)), zeta,
                                unc_net, *sink))
    return modes


def nutation_energy_sink(p, H, n: int):
    """The energy-sink estimate of the dampers on both bodies for the plant ``p`` at the composite
    loop ``H`` = H(s_o) (:func:`dualspin.core.closedform.energy_sink_terms`): ``(tau_sink, q,
    payload_rate, rotor_rate)`` over the ``n`` points; the one place it is computed (the results
    table reads it from the nutation's :class:`ModeArrays`)."""
    rotor = {}
    if p.has_rotor_damper:
        rotor = dict(spin=p.spin, rotor_mass=p.rotor_damper_mass, rotor_position=p.rotor_damper_position,
                     rotor_axis=p.rotor_damper_axis, rotor_stiffness=p.rotor_damper_stiffness,
                     rotor_damping=p.rotor_damper_damping)
    d = (p.damper_coupling, p.damper_omega2, p.damper_rate) if p.has_damper else (None, None, None)
    pr, pq, rr, rq = ix.energy_sink_terms(p.Ixx, p.Iyy, p.Izz, p.Ixz, p.h, *d, H, **rotor)
    q = np.concatenate([np.broadcast_to(pq, pq.shape[:1] + (n,)), np.broadcast_to(rq, rq.shape[:1] + (n,))])
    payload, rotor_rate = np.broadcast_to(np.sum(pr, axis=0), (n,)), np.broadcast_to(np.sum(rr, axis=0), (n,))
    return (np.broadcast_to(ix.energy_sink_tau(payload + rotor_rate), (n,)), np.broadcast_to(np.max(q, axis=0), (n,)),
            payload, rotor_rate)


def uncoupled_nutation(b: Batch) -> np.ndarray:
    """The nutation root at zero coupling (eps = 0) with the passive dissipation on, for every point:
    the eigenvalue of the plant with its despin axis decoupled (:func:`~dualspin.core.plant.state_matrices`
    at eps = 0: nutation, sigma and the dampers) nearest j omega_n - sigma, upper half plane. Without
    a damper it is j omega_n - sigma exactly."""
    p = b.plant
    A, _, _ = state_matrices(p, eps=0.0)
    lam = np.linalg.eigvals(np.broadcast_to(A, (b.n,) + A.shape[-2:])).astype(complex)
    lam = lam.real + 1j * np.abs(lam.imag)
    target = np.broadcast_to(1j * p.omega_n - p.sigma, (b.n,))
    k = np.argmin(np.abs(lam - target[:, None]), axis=1)
    return lam[np.arange(b.n), k]


def _start(b: Batch, m: ModeArrays, model: str, passive: bool, idx=None) -> np.ndarray:
    """Each point's root of mode ``m`` at eps = 0 in the model solved (continuation start); at the
    points ``idx`` only if given."""
    at = (lambda a: a) if idx is None else (lambda a: np.asarray(a)[idx])  # noqa: E731
    if not (passive and m.is_nutation):
        return at(m.uncoupled)
    if uses_matrix(b, model, passive):
        return at(m.uncoupled_net)
    return at(m.uncoupled) - at(np.broadcast_to(b.plant.sigma, (b.n,)))


# --- repeated modes ----------------------------------------------------------------------------

def uncoupled_mask(m: ModeArrays) -> np.ndarray:
    """The points where flexible mode ``m`` has no coupling to the despin axis (rho = 0: zero effective
    inertia, or an uncoupled member of a repeated group, :func:`repeated_modes`). Its root is then its
    uncoupled root exactly, whatever the loop does, and its dipole is a factor of Phi that the
    characteristic function divides out (:func:`~dualspin.core.charfn.characteristic`)."""
    return np.zeros(np.shape(m.coupling), bool) if m.is_nutation else np.asarray(m.coupling) == 0


def repeated_modes(b: Batch, tol: float = REPEATED) -> tuple[Batch, np.ndarray]:
    """:func:`~dualspin.core.plant.rotate_repeated` on a batch: ``(batch, group)``, the batch with
    every group of repeated flexible modes rotated so that one member (the last in order of
    frequency, then index) carries the group's coupling (``b`` itself when there is none), and ``group`` (m, N) the index of that member for
    every mode."""
    p, group = rotate_repeated(b.plant, b.n, tol)
    return (b if p is b.plant else replace(b, plant=p)), group


# --- Newton and continuation -------------------------------------------------------------------

def newton(b: Batch, s0, model="coupled", passive=False, eps=1.0, maxiter=30, tol=1e-13,
           return_iterations=False, return_last=False):
    """Vectorised Newton on Phi from ``s0``; returns (roots, converged mask[, iterations][, last]).

    ``return_last``: also each point's last evaluation, ``(z, Phi(z), Phi'(z))`` with z the iterate
    it was made at (the root less the last Newton step)."""
    s = np.array(s0, complex)
    conv = np.zeros(s.shape, bool)
    active = np.ones(s.shape, bool)
    its = np.zeros(s.shape, int)
    sub, idx = b, np.arange(s.size)
    if return_last:
        last = (s.copy(), np.zeros_like(s), np.zeros_like(s))
    for _ in range(maxiter):
        if active.sum() < 0.5 * idx.size:
            keep = active[idx]
            idx = idx[keep]
            sub = sub.take(np.nonzero(keep)[0])
        eps_ = eps[idx] if np.ndim(eps) else eps
        if idx.size == 0:
            break
        f = characteristic(sub, s[idx], eps_, model, passive)
        if return_last:
            on = active[idx]
            at = idx[on]
            last[0][at], last[1][at], last[2][at] = s[at], f.v[on], f.d[on]
        with np.errstate(all="ignore"):
            ds = f.v / f.d
        s[idx] -= np.where(active[idx], ds, 0)
        its[idx] += active[idx]
        with np.errstate(invalid="ignore"):
            done = np.abs(ds) <= tol * np.abs(s[idx])
        bad = ~np.isfinite(s[idx])
        conv[idx[done & ~bad & active[idx]]] = True
        active[idx[done | bad]] = False
        if not active.any():
            break
    return (s, conv) + ((its,) if return_iterations else ()) + ((last,) if return_last else ())


def _eps_derivative(b: Batch, s, eps, model, passive, de=1e-6, at=None):
    """dPhi/deps at ``s``. The coupled model's Phi is linear in eps (:mod:`~dualspin.core.charfn`:
    each coupling enters the dipoles' S, or the polynomial matrix's determinant, once): with its value
    ``at`` eps given, Phi(s; eps + 1) - Phi(s; eps) is the derivative, one evaluation and no small
    step's cancellation. Otherwise (the Eq. 24 plant, a polynomial in eps) central differences."""
    if model == "coupled" and at is not None:
        return characteristic(b, s, eps + 1.0, model, passive, derivative=False) - at
    return (characteristic(b, s, eps + de, model, passive, derivative=False)
            - characteristic(b, s, eps - de, model, passive, derivative=False)) / (2 * de)


PATH_TOL = 1e-10      # Newton's stopping step on the continuation's way, relative (the last step: 1e-13)


def continuation(b: Batch, s_start, model="coupled", passive=False, steps=32, kernel: bool | None = None):
    """Vectorised continuation in the coupling eps: 0 -> 1 in ``steps`` fixed steps,
    tangent predictor and Newton corrector; returns (roots, ok mask).

    By the fused kernel (:func:`dualspin.core.kernels.continuation_kernel`: the same steps, one
    point at a time in one loop, no array operation per evaluation of Phi) but for the
    polynomial-matrix plant (:func:`~dualspin.core.charfn.uses_matrix`) or with ``kernel`` False
    (:func:`use_kernels`); the numpy steps below otherwise. The two agree to round-off, ok flags
    included (tests/test_kernels.py).

    The corrector of each step before the last stops at a Newton step of :data:`PATH_TOL` relative
    (Newton converges quadratically: after that step the point is within about its square, 1e-20,
    of the path), the last one at :func:`newton`'s 1e-13 like every exact root: the iteration that
    only confirmed convergence is saved on the way (about a tenth of the evaluations of Phi), and the roots
    are those of 1e-13 throughout to round-off (tests/test_batch.py). The tangent of each step is
    taken where the corrector evaluated Phi last (its last iterate, within that Newton step of the
    path point): no evaluation of its own."""
    if use_kernels(kernel) and not uses_matrix(b, model, passive):
        s, ok, _ = kernels.continuation_points(kernels.pack(b), s_start, passive, model, steps, PATH_TOL)
        return s, ok
    s = np.array(s_start, complex)
    ok = np.ones(s.shape, bool)
    h = 1.0 / steps
    f = characteristic(b, s, 0.0, model, passive)
    z, fv, fd = s, f.v, f.d          # where the tangent is taken: the start, then each corrector's last iterate
    for k in range(steps):
        eps = k * h
        with np.errstate(all="ignore"):
            pred = s - h * _eps_derivative(b, z, eps, model, passive, at=fv) / fd
        new, conv, (z, fv, fd) = newton(b, pred, model, passive, eps + h, maxiter=20,
                                        tol=PATH_TOL if k < steps - 1 else 1e-13, return_last=True)
        with np.errstate(invalid="ignore"):
            small = np.abs(new - pred) <= 0.3 * np.abs(new - s) + 1e-10 * np.abs(s)
        ok &= conv & small
        s = np.where(conv, new, s)
    return s, ok


def adaptive_continuation(one: Batch, s0: complex, model="coupled", passive=False, h0: float = 0.05,
                          h_min: float = 1e-9, max_steps: int = 5000) -> tuple[complex, bool, int]:
    """Continuation with adaptive steps for one design (the last resort of :func:`exact_roots`):
    a step is halved until Newton converges and its correction is small against the step.
    Returns (root, ok, steps)."""
    s, eps, h = complex(s0), 0.0, h0
    steps = 0
    while eps < 1.0 and steps < max_steps:
        steps += 1
        h = min(h, 1.0 - eps)
        z = np.array([s])
        f = characteristic(one, z, eps, model, passive)
        with np.errstate(all="ignore"):
            t = -_eps_derivative(one, z, eps, model, passive, at=f.v)[0] / f.d[0]
        pred = s + h * (t if np.isfinite(t) else 0.0)
        new, conv, its = newton(one, np.array([pred]), model, passive, eps + h, maxiter=40,
                                return_iterations=True)
        new = complex(new[0])
        if conv[0] and abs(new - pred) <= 0.3 * abs(new - s) + 1e-10 * abs(s):
            s, eps = new, eps + h
            if its[0] <= 3:
                h *= 2.0
        else:
            h /= 2.0
            if h < h_min:
                return s, False, steps
    return s, eps >= 1.0, steps


# --- state matrices and eigenvalues ------------------------------------------------------------

def controller_matrices(b: Batch, pade_order: int = PADE_ORDER):
    """The batch's controllers in controllable canonical form (:func:`~dualspin.core.controller.canonical_matrices`)."""
    return canonical_matrices(b.num, b.den, b.delay, b.n, pade_order)


def closed_loop_matrices(b: Batch, passive=False, pade_order=PADE_ORDER) -> np.ndarray:
    """Stacked closed-loop A matrices (N, n, n): plant (:func:`~dualspin.core.plant.state_matrices`) with
    the controller of :func:`controller_matrices`, T_z = -(Cc x_c + Dc theta_z)."""
    p = b.plant if passive else b.plant.without_dissipation()
    Ap, Bp, iz = state_matrices(p)
    Ap, Bp = np.broadcast_to(Ap, (b.n,) + Ap.shape[-2:]), np.broadcast_to(Bp, (b.n,) + Bp.shape[-1:])
    Ac, Cc, Dc = controller_matrices(b, pade_order)
    N, n, k = b.n, Ap.shape[-1], Ac.shape[-1]
    row = np.zeros(n)
    row[iz] = 1.0
    A = np.zeros((N, n + k, n + k))
    A[:, :n, :n] = Ap - Bp[:, :, None] * Dc[:, None, None] * row[None, None, :]
    A[:, :n, n:] = -Bp[:, :, None] * Cc[:, None, :]
    if k:
        A[:, n, :n] = row
        A[:, n:, n:] = Ac
    return A


def closed_loop_eigenvalues(b: Batch, passive=False, pade_order=PADE_ORDER) -> np.ndarray:
    """Every closed-loop root of every design, (N, n). With a transport delay the eigenvalues of the
    Pade model are refined by Newton on the exact Phi where the approximant is accurate (|s| T < order)."""
    lam = np.linalg.eigvals(closed_loop_matrices(b, passive, pade_order)).astype(complex)
    if not np.any(b.delay) or lam.shape[-1] == 0:
        return lam
    N, n = lam.shape
    delay = np.broadcast_to(b.delay, (N,))
    near = np.abs(lam) * delay[:, None] < pade_order
    rows = np.repeat(np.arange(N), n)
    z, conv = newton(b.take(rows), lam.reshape(-1), "coupled", passive)
    z = z.reshape(N, n)
    with np.errstate(invalid="ignore"):
        good = near & conv.reshape(N, n) & (np.abs(z - lam) < 0.1 * np.maximum(np.abs(lam), 1e-6))
    return np.where(good, z, lam)


def is_stable(roots, tol: float = 1e-12, axis=-1):
    """Every root strictly in the left half plane (relative tolerance ``tol``); along ``axis``."""
    roots = np.asarray(roots, complex)
    if roots.size == 0:
        return np.ones(roots.shape[:-1], bool) if roots.ndim > 1 else True
    out = np.all(roots.real < -tol * np.maximum(np.abs(roots), 1e-12), axis=axis)
    return bool(out) if np.ndim(out) == 0 else out


def tau_of_root(s):
    """Time constant -1/Re(s) (inf when Re(s) is zero to round-off); broadcasts."""
    s = np.asarray(s, complex)
    with np.errstate(divide="ignore"):
        out = np.where(np.abs(s.real) <= 1e-13 * np.abs(s), np.inf, -1.0 / np.where(s.real == 0, 1.0, s.real))
    return float(out) if out.ndim == 0 else out


def damping_ratio_of_root(s):
    """-Re(s)/|s|; broadcasts."""
    s = np.asarray(s, complex)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = -s.real / np.abs(s)
    return float(out) if out.ndim == 0 else out


# --- exact roots -------------------------------------------------------------------------------

@dataclass
class RootArrays:
    """Exact roots of one mode over the batch, and how each was identified."""

    name: str
    root: np.ndarray
    method: np.ndarray           # NEWTON / CONTINUATION / NEAREST per point
    separation: np.ndarray | None = None   # distance to the nearest other closed-loop root / |root|
    eigen_mismatch: np.ndarray | None = None  # |root - nearest eigenvalue| / |root|

    @property
    def tau(self):
        return tau_of_root(self.root)

    @property
    def damping_ratio(self):
        return damping_ratio_of_root(self.root)


def exact_roots(b: Batch, modes: list[ModeArrays] | None = None, passive=False,
                model="coupled", close=1e-3, force_fallback=False,
                eigenvalues: np.ndarray | None = None, kernel: bool | None = None) -> list[RootArrays]:
    """Exact closed-loop root of every mode at every point (see the module docstring).

    ``passive``: with the passive damping of the plant (``sigma``); structural damping of the
    flexible modes is always part of the plant. ``close``: two modes' roots nearer than this
    (relative) send both to the fallback; ``force_fallback`` sends every point there (to check one
    path against the other). ``eigenvalues`` (N, n), all closed-loop roots of the same model: each
    root's separation from the others and its mismatch to the nearest are reported. ``kernel``:
    Newton from the seeds and its checks in one fused loop over the points
    (:func:`dualspin.core.kernels.newton_mode`; default, but for the polynomial-matrix plant of a
    damper), or with ``False`` by the vectorised numpy :func:`newton` below; either way the
    doubtful points go to the same fallback, whose fixed-step paths ``kernel`` sends the same way
    (:func:`continuation`).
    """
    modes = modes if modes is not None else closed_forms(b, kernel)
    fixed = [uncoupled_mask(m) for m in modes]
    if use_kernels(kernel) and not uses_matrix(b, model, passive):
        pk = kernels.pack(b)
        out, flags = [], []
        for k, m in enumerate(modes):
            s, bad = kernels.newton_mode(pk, k, m.seed, m.uncoupled, m.coupling, passive, model,
                                         force=force_fallback)
            out.append(s)
            flags.append(bad)
        starts = _Lazy(lambda k, idx: _start(b, modes[k], model, passive, idx))
        seeds = _Lazy(lambda k, idx: modes[k].seed[idx] + (starts[k][idx] - modes[k].uncoupled[idx]))
    else:
        out, flags, starts, seeds = _newton_numpy(b, modes, fixed, passive, model, force_fallback)
    return _identified(b, modes, out, flags, fixed, starts, seeds, passive, model, close, eigenvalues, kernel)


class _Lazy:
    """``lazy[k][idx]``: the start (or seed) of mode k at the points idx, computed there only."""

    def __init__(self, f):
        self.f = f

    def __getitem__(self, k):
        return _LazyMode(self.f, k)


class _LazyMode:
    def __init__(self, f, k):
        self.f, self.k = f, k

    def __getitem__(self, idx):
        return self.f(self.k, idx)


def _newton_numpy(b, modes, fixed, passive, model, force_fallback):
    """The ordinary points' Newton and its checks, vectorised in numpy (``exact_roots(kernel=False)``)."""
    starts = [_start(b, m, model, passive) for m in modes]
    # the closed-form seed moved by the passive dissipation's shift of the uncoupled root
    seeds = [m.seed + (st - m.uncoupled) for m, st in zip(modes, starts)]
    refs = [st if (m.is_nutation and uses_matrix(b, model, passive)) else m.uncoupled
            for m, st in zip(modes, starts)]
    out, flags = [], []
    for m, seed, ref, fx in zip(modes, seeds, refs, fixed):
        s, conv = newton(b, seed, model, passive)
        with np.errstate(invalid="ignore"):
            jumped = np.abs(s - seed) > 0.5 * np.abs(seed - ref) + 1e-9 * np.abs(seed)
        # a mode root that lost most of its frequency has likely landed on another root (say the
        # loop's real integrator root): let continuation decide
        lost = s.imag < 0.25 * np.abs(ref.imag)
        out.append(np.where(fx, m.uncoupled, s))
        flags.append((~conv | jumped | lost | force_fallback) & ~fx)
    return out, flags, starts, seeds


def _identified(b, modes, out, flags, fixed, starts, seeds, passive, model, close, eigenvalues, kernel=None):
    """The rest of :func:`exact_roots`: modes on one root, the fallback of the doubtful points,
    crossings, separations."""
    step = max(1, (1 << 16) // max(b.n, 1))      # modes j compared with mode i at a time, (step, N) arrays
    for i in range(1, len(out)):                  # two modes on nearly one root: both are suspect
        for j0 in range(0, i, step):
            same = np.abs(out[i] - np.asarray(out[j0:min(i, j0 + step)])) < close * np.abs(out[i])
            flags[i] |= same.any(axis=0) & ~fixed[i]
            for j in np.nonzero(same.any(axis=1))[0]:
                flags[j0 + j] |= same[j] & ~fixed[j0 + j]
    eig = {}                # the closed-loop eigenvalues of the points idx, once for all the modes there

    def fallback(k, idx):
        sub = b.take(idx)
        lam = None
        if model == "coupled":
            key = idx.tobytes()
            if key not in eig:
                eig[key] = closed_loop_eigenvalues(sub, passive)
            lam = eig[key]
        return _fallback(sub, starts[k][idx], seeds[k][idx], model, passive, lam, kernel)

    final, methods = [], []
    for k, (s, bad) in enumerate(zip(out, flags)):
        method = np.zeros(b.n, np.int8)
        idx = np.nonzero(bad)[0]
        if idx.size:
            s = s.copy()
            s[idx], method[idx] = fallback(k, idx)
        final.append(s)
        methods.append(method)
    # a Newton root that another mode's continuation has ended on belongs to that mode (near a
    # crossing of two modes' frequencies): follow this one's own path too
    followed = [bool(np.any(m != NEWTON)) for m in methods]     # modes with a point off Newton's root
    for i in range(len(final)):
        for j in range(len(final)):
            if i == j or not followed[j]:       # (no point of j off Newton: no idx below)
                continue
            with np.errstate(invalid="ignore"):
                same = np.abs(final[i] - final[j]) < close * np.abs(final[i])
            idx = np.nonzero(same & (methods[i] == NEWTON) & (methods[j] != NEWTON) & ~fixed[i])[0]
            if idx.size:
                final[i][idx], methods[i][idx] = fallback(i, idx)
                followed[i] = True
    roots = []
    for m, s, method in zip(modes, final, methods):
        r = RootArrays(m.name, s, method)
        if eigenvalues is not None:
            r.separation, r.eigen_mismatch = _separation(s, eigenvalues)
        roots.append(r)
    return roots


def _separation(s, lam):
    """(distance from each root to the nearest *other* closed-loop root, distance to the nearest) / |s|."""
    lam = np.asarray(lam, complex).reshape(s.size, -1)
    if lam.shape[1] == 0:
        return np.full(s.size, np.inf), np.zeros(s.size)
    d = np.abs(lam - s[:, None])
    i = np.argmin(d, axis=1)
    mism = d[np.arange(s.size), i] / np.abs(s)
    d[np.arange(s.size), i] = np.inf
    d[np.abs(lam - np.conj(s)[:, None]) <= 1e-9 * np.abs(s)[:, None]] = np.inf   # the root's own conjugate
    return np.min(d, axis=1) / np.abs(s), mism


def _fallback(sub: Batch, start, seed, model, passive, lam=None, kernel=None):
    """Continuation from the roots ``start`` at eps = 0 (vectorised fixed steps, then adaptive per
    point where that failed), confirmed on the batched eigenvalues of the closed-loop matrices
    (``lam``, :func:`closed_loop_eigenvalues` of ``sub``: computed here if not given)."""
    start = np.broadcast_to(start, (sub.n,)).astype(complex)
    sc, ok = continuation(sub, start, model, passive, kernel=kernel)
    for steps in (128, 512):                 # finer vectorised paths for the points that failed
        bad = np.nonzero(~ok)[0]
        if not bad.size:
            break
        sc2, ok2 = continuation(sub.take(bad), start[bad], model, passive, steps=steps, kernel=kernel)
        sc[bad], ok[bad] = np.where(ok2, sc2, sc[bad]), ok2
    for i in np.nonzero(~ok)[0]:              # the last resort: adaptive steps, one point at a time
        sc[i], ok[i], _ = adaptive_continuation(sub.take(np.array([i])), complex(start[i]), model, passive)
    method = np.where(ok, CONTINUATION, NEAREST).astype(np.int8)
    if model == "coupled":
        lam = closed_loop_eigenvalues(sub, passive) if lam is None else lam
        target = np.where(ok, sc, seed)
        k = np.argmin(np.abs(lam - target[:, None]), axis=1)
        picked = lam[np.arange(sub.n), k]
        confirmed = ok & (np.abs(picked - sc) < 1e-6 * np.abs(sc))
        sc = np.where(confirmed, sc, picked.real + 1j * np.abs(picked.imag))
        method = np.where(confirmed, CONTINUATION, NEAREST).astype(np.int8)
    return sc, method


# --- the loop open -----------------------------------------------------------------------------

def open_loop_roots(b: Batch, passive=True) -> list[np.ndarray]:
    """Each mode's root with the loop open (G = 0): the plant's own roots, S(s) = 0 (passive damping
    and structural damping included with ``passive``; without it sigma is 0 and the dampers are
    locked), found and assigned to the modes as the closed-loop roots are: :func:`exact_roots` of
    the loop-open batch, Newton from its closed forms (H = 0) and continuation in the coupling from
    each mode's uncoupled root wherever Newton's root is in doubt. (A Newton from each mode's own
    dipole alone could land on another mode's root: of two modes of nearly one frequency, one on
    the nutation root.)"""
    off = replace(b, num=[np.zeros(b.n)], den=[np.ones(b.n)], delay=np.zeros(b.n))
    return [r.root for r in exact_roots(off, passive=passive)]
