"""Many designs at once: vectorised closed forms and exact roots for N design points.

A :class:`Batch` holds every parameter of a design as an array over N
points (broadcast views where a value is shared). On it:

* :func:`closed_forms` evaluates Eqs. (12)-(25) for every mode, pure numpy;
* :func:`exact_roots` finds the exact closed-loop root of every mode:
  seeded by the corrected first-order root, refined by Newton on the
  characteristic function Phi (analytic derivative by dual numbers); where
  Newton fails, lands farther from its seed than the first-order shift
  itself, loses most of the mode's frequency, or finds two modes' roots close
  together, the point falls back to continuation in the coupling (as
  :mod:`dualspin.roots`: vectorised with 32, then 128, then 512 steps, then
  adaptive per point), confirmed on the batched eigenvalues of the closed-loop
  state matrices (``numpy.linalg.eigvals`` on a stack).

Method codes per point and mode: 0 Newton from the closed form,
1 continuation confirmed by eigenvalues, 2 nearest eigenvalue to the seed.
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass, field

import numpy as np

from . import interaction as ix
from .compensators import STAGE_KEYS, horner, poly_mul, stage_coefficients
from .config import Design
from .errors import ConfigError
from .plant import PlantParams, _combine, dipoles, state_matrices

NEWTON, CONTINUATION, NEAREST = 0, 1, 2


# --- parameters ------------------------------------------------------------------------------

def design_parameters(design: Design) -> dict[str, float]:
    """Every numeric parameter of ``design`` as SI floats keyed by dotted config path
    (``frequency`` keys in Hz), the keys a sweep or Monte Carlo may vary."""
    v, c = design.vehicle, design.controller
    out = {"vehicle.Izz_payload": v.Izz_payload}
    if v.has_nutation:
        out.update({"vehicle.Ixx": v.Ixx, "vehicle.Iyy": v.Iyy, "vehicle.Izz_rotor": v.Izz_rotor,
                    "vehicle.Ixz_payload": v.Ixz_payload, "vehicle.spin_rate": v.spin_rate})
    for i, m in enumerate(v.flex_modes):
        out.update({f"flex_modes.{i}.frequency": m.frequency,
                    f"flex_modes.{i}.effective_inertia": m.effective_inertia,
                    f"flex_modes.{i}.zeta": m.zeta})
    if v.passive is not None:
        out["passive.time_constant"] = v.passive.time_constant
    if c.gain is not None:
        out["controller.gain"] = c.gain
    for i, st in enumerate(c.stages):
        for k, val in st.params.items():
            if isinstance(val, list):
                out.update({f"controller.stages.{i}.{k}.{j}": x for j, x in enumerate(val)})
            else:
                out[f"controller.stages.{i}.{k}"] = float(val)
    return out


def parameter_kind(design: Design, key: str) -> str:
    """The quantity kind (units.KINDS) of a variable parameter; ConfigError if it is not one."""
    from .config import FLEX_KEYS, VEHICLE_KEYS

    params = design_parameters(design)
    if key not in params and not (key == "vehicle.Ixz_payload" and design.vehicle.has_nutation):
        raise ConfigError("not a numeric parameter of this configuration; variable keys are "
                          + ", ".join(sorted(params)), key)
    parts = key.split(".")
    if parts[0] == "vehicle":
        return VEHICLE_KEYS[parts[1]]
    if parts[0] == "flex_modes":
        return FLEX_KEYS[parts[2]]
    if parts[0] == "passive":
        return "time"
    if key == "controller.gain":
        return "gain"
    st = design.controller.stages[int(parts[2])]
    kind = STAGE_KEYS[st.type][parts[3]]
    return "dimensionless" if kind == "coefficients" else kind


@dataclass
class Batch:
    """N designs sharing one structure (stage types, number of modes)."""

    n: int
    plant: PlantParams
    num: list                      # controller numerator coefficients (arrays), highest first
    den: list
    delay: np.ndarray
    has_passive: bool = False
    values: dict = field(default_factory=dict)   # the SI parameter arrays it was built from
    valid: np.ndarray | None = None              # physical points (make_batch(collect_invalid=True))
    invalid: dict = field(default_factory=dict)  # key -> number of points that failed its check

    @classmethod
    def of(cls, vehicle, controller) -> "Batch":
        """The one-point batch of a vehicle and a controller (any python-control system too)."""
        from .compensators import as_controller
        from .plant import plant_params

        c = as_controller(controller)
        p = plant_params(vehicle, passive=True)
        one = lambda a: np.asarray(a, float)[..., None]  # noqa: E731
        return cls(1, PlantParams(p.nutation, *[one(x) for x in p[1:]]),
                   [np.array([x]) for x in c.num], [np.array([x]) for x in c.den],
                   np.array([c.delay]), vehicle.passive is not None)

    def take(self, idx) -> "Batch":
        """The sub-batch of points ``idx``."""
        sub = lambda a: np.asarray(a)[..., idx] if np.ndim(a) else a  # noqa: E731
        p = self.plant
        return Batch(len(idx), PlantParams(p.nutation, *[sub(x) for x in p[1:]]),
                     [sub(x) for x in self.num], [sub(x) for x in self.den], sub(self.delay),
                     self.has_passive)


class _Checks:
    """Physical-validity checks: raise on the first failure, or collect a validity mask."""

    def __init__(self, shape, collect: bool):
        self.valid = np.ones(shape, bool)
        self.collect = collect
        self.failed: dict[str, int] = {}

    def __call__(self, mask, key, values, what):
        mask = np.broadcast_to(mask, self.valid.shape)
        bad = ~mask
        if not np.any(bad):
            return
        if self.collect:
            self.valid &= mask
            self.failed[key] = self.failed.get(key, 0) + int(bad.sum())
            return
        i = np.unravel_index(int(np.argmax(bad)), bad.shape) if bad.ndim else ()
        v = np.broadcast_to(values, mask.shape)[i]
        raise ConfigError(f"{what} at {int(bad.sum())} of {bad.size} points (first: {v:.6g} SI)", key)


def make_batch(design: Design, values: dict[str, np.ndarray] | None = None, n: int | None = None,
               collect_invalid: bool = False) -> Batch:
    """A :class:`Batch` of ``design`` with the parameters in ``values`` (SI arrays) varied.

    Non-physical points raise :class:`ConfigError` naming the key and counting
    them; with ``collect_invalid`` they are marked in ``Batch.valid`` instead
    (their results are meaningless) and counted per key in ``Batch.invalid``.
    """
    p = dict(design_parameters(design))
    values = {k: np.asarray(val, float) for k, val in (values or {}).items()}
    for k in values:
        parameter_kind(design, k)
    p.update(values)
    shape = np.broadcast_shapes(*[np.shape(x) for x in values.values()]) if values else ()
    if n is not None and shape == ():
        shape = (n,)
    N = int(np.prod(shape)) if shape else 1
    g = lambda k, default=0.0: np.broadcast_to(np.asarray(p.get(k, default), float), shape)  # noqa: E731
    v = design.vehicle
    nut = v.has_nutation
    _check = _Checks(shape, collect_invalid)
    Izz = g("vehicle.Izz_payload")
    _check(Izz > 0, "vehicle.Izz_payload", Izz, "payload inertia must be positive")
    if nut:
        Ixx, Iyy, Izr, Ixz, spin = (g("vehicle.Ixx"), g("vehicle.Iyy"), g("vehicle.Izz_rotor"),
                                    g("vehicle.Ixz_payload"), g("vehicle.spin_rate"))
        for key, x in (("vehicle.Ixx", Ixx), ("vehicle.Iyy", Iyy), ("vehicle.Izz_rotor", Izr),
                       ("vehicle.spin_rate", spin)):
            _check(x > 0, key, x, "must be positive")
        r = Ixz**2 / (Izz * Ixx)
        _check(r < 1, "vehicle.Ixz_payload", Ixz, "r = Ixz^2/(Izz_payload Ixx) >= 1 (inertia not positive definite)")
    else:
        Ixx = Iyy = Izr = spin = np.full(shape, np.nan)
        Ixz = np.zeros(shape)
        r = 0.0
    has_passive = "passive.time_constant" in p
    if has_passive:
        tp = g("passive.time_constant")
        _check((tp != 0) & np.isfinite(tp), "passive.time_constant", tp, "must be non-zero")
        sigma = 1.0 / tp
    else:
        sigma = np.zeros(shape)
    m = len(v.flex_modes)
    f = np.array([g(f"flex_modes.{i}.frequency") for i in range(m)]).reshape((m,) + shape)
    d2 = np.array([g(f"flex_modes.{i}.effective_inertia") for i in range(m)]).reshape((m,) + shape)
    z = np.array([g(f"flex_modes.{i}.zeta") for i in range(m)]).reshape((m,) + shape)
    for i in range(m):
        _check(f[i] > 0, f"flex_modes.{i}.frequency", f[i], "must be positive")
        _check(d2[i] >= 0, f"flex_modes.{i}.effective_inertia", d2[i], "must be >= 0")
        _check((z[i] >= 0) & (z[i] < 1), f"flex_modes.{i}.zeta", z[i], "must be in [0, 1)")
    if m:
        big = int(np.argmax([np.max(x) for x in d2]))
        _check(r + (d2 / Izz).sum(0) < 1, f"flex_modes.{big}.effective_inertia", d2[big],
               "r + sum(delta_f^2/Izz_payload) >= 1 (mass matrix not positive definite)")
    h = Izr * spin if nut else np.zeros(shape)
    plant = PlantParams(nut, Izz, Ixx, Iyy, Ixz, h, sigma, d2, z, 2 * np.pi * f)
    raw = lambda k, default=0.0: np.asarray(p.get(k, default), float)  # noqa: E731
    num, den, delay = _controller(design, raw, shape, _check)
    flat = lambda a: np.asarray(a).reshape(np.shape(a)[:np.ndim(a) - len(shape)] + (N,))  # noqa: E731
    keep = lambda c: np.asarray(c) if np.ndim(c) == 0 else flat(np.broadcast_to(c, shape))  # noqa: E731
    b = Batch(N, PlantParams(nut, *[flat(x) for x in plant[1:]]), [keep(c) for c in num],
              [keep(c) for c in den], keep(delay), has_passive,
              {k: flat(np.broadcast_to(val, shape)) for k, val in values.items()})
    b.valid = flat(_check.valid)
    b.invalid = _check.failed
    return b


def _controller(design: Design, g, shape, _check):
    """Controller coefficients; constant parameters stay scalars so a sweep over the vehicle
    does not multiply full arrays of identical coefficients."""
    c = design.controller
    if c.gain is None:  # a python-control system: fixed polynomials
        return list(c.num), list(c.den), np.asarray(c.delay)
    gain = g("controller.gain")
    _check((gain != 0) & np.isfinite(gain), "controller.gain", gain, "must be non-zero")
    num, den, delay = [gain], [1.0], np.asarray(0.0)
    for i, st in enumerate(c.stages):
        key = f"controller.stages.{i}"
        prm = {}
        for k, kind in STAGE_KEYS[st.type].items():
            if kind == "coefficients":
                prm[k] = [g(f"{key}.{k}.{j}") for j in range(len(st.params[k]))]
            else:
                prm[k] = g(f"{key}.{k}")
                ok = prm[k] >= 0 if kind in ("dimensionless",) or st.type == "delay" else prm[k] > 0
                _check(ok, f"{key}.{k}", prm[k], "must be positive" if not kind == "dimensionless" else "must be >= 0")
        if st.type == "delay":
            delay = delay + prm["time"]
            continue
        n_, d_ = stage_coefficients(st.type, prm)
        num, den = poly_mul(num, n_), poly_mul(den, d_)
    lead = np.asarray(den[0], float)
    _check(lead != 0, "controller.stages", lead, "leading denominator coefficient is zero")
    lead = np.where(lead == 0, 1.0, lead)
    return [x / lead for x in num], [x / lead for x in den], delay


# --- dual numbers and the characteristic function ---------------------------------------------

class Dual:
    """a + b eps with eps^2 = 0: value and derivative carried through arithmetic."""

    __slots__ = ("v", "d")
    __array_ufunc__ = None  # make numpy arrays defer to Dual arithmetic

    def __init__(self, v, d):
        self.v, self.d = v, d

    def __add__(self, o):
        return Dual(self.v + o.v, self.d + o.d) if isinstance(o, Dual) else Dual(self.v + o, self.d)

    __radd__ = __add__

    def __sub__(self, o):
        return Dual(self.v - o.v, self.d - o.d) if isinstance(o, Dual) else Dual(self.v - o, self.d)

    def __rsub__(self, o):
        return Dual(o - self.v, -self.d)

    def __mul__(self, o):
        if isinstance(o, Dual):
            return Dual(self.v * o.v, self.d * o.v + self.v * o.d)
        return Dual(self.v * o, self.d * o)

    __rmul__ = __mul__


def _plant_terms(b: Batch, s, eps, model, passive, exclude=None):
    p = b.plant if passive else b.plant._replace(sigma=np.zeros_like(b.plant.sigma))
    dps = [d for k, d in enumerate(dipoles(p)) if k != exclude]
    ws = [horner(list(d.w), s) for d in dps]
    cs = [eps * horner(list(d.c), s) for d in dps]
    one = Dual(np.ones_like(s.v), np.zeros_like(s.v)) if isinstance(s, Dual) else np.ones_like(s)
    return _combine(ws, cs, model, operator.mul, operator.sub, one)


def characteristic(b: Batch, s, eps=1.0, model="coupled", passive=False) -> Dual:
    """Phi(s) and Phi'(s) for every point: Izz s^2 D_G S + N_G exp(-s T) W (see :mod:`dualspin.roots`)."""
    S_ = Dual(np.asarray(s, complex), np.ones(np.shape(s), complex))
    W, S = _plant_terms(b, S_, eps, model, passive)
    N, D = horner(b.num, S_), horner(b.den, S_)
    if np.any(b.delay):
        e = np.exp(-S_.v * b.delay)
        N = N * Dual(e, -b.delay * e)
    return b.plant.Izz * S_ * S_ * D * S + N * W


def composite_loop(b: Batch, s, exclude: int):
    """H_k(s) for every point: the loop without dipole ``exclude`` (Eq. 24 product), as in analysis."""
    s = np.asarray(s, complex)
    G = horner(b.num, s) / horner(b.den, s)
    if np.any(b.delay):
        G = G * np.exp(-s * b.delay)
    H = G / (b.plant.Izz * s * s)
    if len(b.plant.delta2) + b.plant.nutation > 1:   # other dipoles in the composite loop
        W, S = _plant_terms(b, s, 1.0, "eq24", False, exclude)
        H = H * W / S
    return H


# --- closed forms ------------------------------------------------------------------------------

@dataclass
class ModeArrays:
    """Closed forms of one mode over the batch (arrays of N)."""

    name: str
    coupling: np.ndarray
    omega: np.ndarray
    H: np.ndarray
    s_o: np.ndarray              # open-loop root j omega / sqrt(1 - coupling), Eq. 12
    uncoupled: np.ndarray        # root at zero coupling (continuation start)
    seed: np.ndarray             # corrected first-order closed-loop root (+ passive/structural shift)
    M: np.ndarray                # M(A-bar, phi), Eq. 17
    tau_published: np.ndarray
    tau_corrected: np.ndarray
    tau_extra: np.ndarray        # structural (flex) or passive (nutation) time constant, inf if none


def closed_forms(b: Batch) -> list[ModeArrays]:
    """Eqs. (12)-(25) for nutation (if any) and each flexible mode, vectorised over the batch."""
    p = b.plant
    modes = []
    specs = []
    if p.nutation:
        tp = 1.0 / p.sigma if b.has_passive else np.full(b.n, np.inf)
        specs.append(("nutation", p.r, p.omega_n, np.zeros(b.n), tp))
    for i in range(len(p.delta2)):
        rho = p.rho[i]
        specs.append((f"flex_modes.{i}", rho, p.omega_f[i], p.zeta[i],
                      ix.structural_tau(rho, p.omega_f[i], p.zeta[i])))
    for k, (name, cpl, w, zeta, extra) in enumerate(specs):
        cpl, w = np.broadcast_to(cpl, (b.n,)), np.broadcast_to(w, (b.n,))
        so = ix.open_loop_root(cpl, w)
        H = composite_loop(b, so, k)
        M = ix.m_from_loop(H, cpl)
        with np.errstate(divide="ignore", invalid="ignore"):
            ds = ix.root_shift(cpl, w, H)
        unc = -zeta * w + 1j * w * np.sqrt(1 - zeta**2)
        seed = so + np.nan_to_num(ds)
        if name != "nutation":  # structural damping shifts the open-loop root by -zeta w/(1 - rho)
            seed = seed - zeta * w / (1 - cpl)
        modes.append(ModeArrays(name, cpl, w, H, so, unc, seed, M, ix.tau_published_from_m(cpl, w, M),
                                ix.tau_corrected_from_m(cpl, w, M), extra))
    return modes


# --- exact roots -------------------------------------------------------------------------------

def newton(b: Batch, s0, model="coupled", passive=False, eps=1.0, maxiter=30, tol=1e-13):
    """Vectorised Newton on Phi from ``s0``; returns (roots, converged mask, |Phi'| at the root)."""
    s = np.array(s0, complex)
    conv = np.zeros(s.shape, bool)
    active = np.ones(s.shape, bool)
    sub, idx = b, np.arange(s.size)
    for _ in range(maxiter):
        if active.sum() < 0.5 * idx.size:
            keep = active[idx]
            idx = idx[keep]
            sub = sub.take(np.nonzero(keep)[0])
            eps_ = eps[idx] if np.ndim(eps) else eps
        else:
            eps_ = eps[idx] if np.ndim(eps) else eps
        if idx.size == 0:
            break
        f = characteristic(sub, s[idx], eps_, model, passive)
        with np.errstate(all="ignore"):
            ds = f.v / f.d
        s[idx] -= np.where(active[idx], ds, 0)
        with np.errstate(invalid="ignore"):
            done = np.abs(ds) <= tol * np.abs(s[idx])
        bad = ~np.isfinite(s[idx])
        conv[idx[done & ~bad & active[idx]]] = True
        active[idx[done | bad]] = False
        if not active.any():
            break
    return s, conv


def continuation(b: Batch, s_start, model="coupled", passive=False, steps=32):
    """Vectorised continuation in the coupling eps: 0 -> 1 in ``steps`` fixed steps,
    tangent predictor and Newton corrector; returns (roots, ok mask)."""
    s = np.array(s_start, complex)
    ok = np.ones(s.shape, bool)
    h = 1.0 / steps
    for k in range(steps):
        eps = k * h
        f = characteristic(b, s, eps, model, passive)
        de = 1e-6
        fe = (characteristic(b, s, eps + de, model, passive).v - characteristic(b, s, eps - de, model, passive).v) / (2 * de)
        with np.errstate(all="ignore"):
            pred = s - h * fe / f.d
        new, conv = newton(b, pred, model, passive, eps + h, maxiter=20)
        with np.errstate(invalid="ignore"):
            small = np.abs(new - pred) <= 0.3 * np.abs(new - s) + 1e-10 * np.abs(s)
        ok &= conv & small
        s = np.where(conv, new, s)
    return s, ok


def controller_matrices(b: Batch, pade_order: int = 6):
    """The controllers of the batch in controllable canonical form, stacked:
    (Ac (N, k, k), Cc (N, k), Dc (N,)) with Bc = e_1, i.e. x_c' = Ac x_c + e_1 theta and
    G theta = Cc x_c + Dc theta; a delay enters by its Pade approximant of ``pade_order``."""
    num, den = list(b.num), list(b.den)
    if np.any(b.delay):
        pn, pd = pade_coefficients(b.delay, pade_order)
        num, den = poly_mul(num, pn), poly_mul(den, pd)
        lead = den[0]
        num, den = [x / lead for x in num], [x / lead for x in den]
    N, k = b.n, len(den) - 1
    num = [np.broadcast_to(x, (N,)) for x in [0.0] * (len(den) - len(num)) + num]
    den = [np.broadcast_to(x, (N,)) for x in den]
    Dc = np.array(num[0], float)
    Ac = np.zeros((N, k, k))
    if k:
        Ac[:, 0, :] = -np.stack(den[1:], axis=-1)
        Ac[:, 1:, :-1] = np.eye(k - 1)
    # strictly proper remainder num - Dc den: coefficients of s^{k-1} .. s^0
    Cc = np.stack([num[i] - Dc * den[i] for i in range(1, k + 1)], axis=-1) if k else np.zeros((N, 0))
    return Ac, Cc, Dc


def closed_loop_matrices(b: Batch, passive=False, pade_order=6) -> np.ndarray:
    """Stacked closed-loop A matrices (N, n, n): plant (:func:`plant.state_matrices`) with the
    controller of :func:`controller_matrices`, T_z = -(Cc x_c + Dc theta_z)."""
    p = b.plant if passive else b.plant._replace(sigma=np.zeros_like(b.plant.sigma))
    Ap, Bp, iz = state_matrices(p)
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


def pade_coefficients(T, order: int):
    """Pade approximant of exp(-s T) of ``order``: (num, den) coefficient lists, highest first."""
    c = [math.factorial(2 * order - j) * math.factorial(order)
         / (math.factorial(2 * order) * math.factorial(j) * math.factorial(order - j)) for j in range(order + 1)]
    T = np.asarray(T, float)
    num = [c[j] * (-T) ** j for j in range(order, -1, -1)]
    den = [c[j] * T**j for j in range(order, -1, -1)]
    return num, den


@dataclass
class RootArrays:
    """Exact roots of one mode over the batch."""

    name: str
    root: np.ndarray
    method: np.ndarray           # NEWTON / CONTINUATION / NEAREST per point


def exact_roots(b: Batch, modes: list[ModeArrays] | None = None, passive=False,
                model="coupled", close=1e-3, force_fallback=False) -> list[RootArrays]:
    """Exact closed-loop root of every mode at every point (see the module docstring).

    ``close``: two modes' roots nearer than this (relative) send both to the
    fallback; ``force_fallback`` sends every point there (for checking one path
    against the other).
    """
    modes = modes if modes is not None else closed_forms(b)
    seeds = [m.seed + (np.where(np.isfinite(m.tau_extra), -1.0 / m.tau_extra, 0.0)
                       if (passive and m.name == "nutation") else 0.0) for m in modes]
    out, flags = [], []
    for m, seed in zip(modes, seeds):
        s, conv = newton(b, seed, model, passive)
        with np.errstate(invalid="ignore"):
            jumped = np.abs(s - seed) > 0.5 * np.abs(seed - m.uncoupled) + 1e-9 * np.abs(seed)
        out.append(s)
        # a mode root that lost most of its frequency has likely landed on another root (say the
        # loop's real integrator root): let continuation decide
        lost = s.imag < 0.25 * np.abs(m.uncoupled.imag)
        flags.append(~conv | jumped | lost | force_fallback)
    for i in range(len(out)):                     # two modes on nearly one root: both are suspect
        for j in range(i):
            same = np.abs(out[i] - out[j]) < close * np.abs(out[i])
            flags[i] |= same
            flags[j] |= same
    roots = []
    for m, seed, s, bad in zip(modes, seeds, out, flags):
        method = np.zeros(b.n, np.int8)
        idx = np.nonzero(bad)[0]
        if idx.size:
            s = s.copy()
            s[idx], method[idx] = _fallback(b.take(idx), m.uncoupled[idx], seed[idx], model, passive,
                                            m.name == "nutation")
        roots.append(RootArrays(m.name, s, method))
    return roots


def _fallback(sub: Batch, uncoupled, seed, model, passive, nutation):
    """Continuation (vectorised fixed steps, then adaptive per point where that failed),
    confirmed on the batched eigenvalues of the closed-loop matrices."""
    from .roots import continue_root

    start = uncoupled - (sub.plant.sigma if (passive and nutation) else 0.0)
    sc, ok = continuation(sub, start, model, passive)
    for steps in (128, 512):                 # finer vectorised paths for the points that failed
        bad = np.nonzero(~ok)[0]
        if not bad.size:
            break
        sc2, ok2 = continuation(sub.take(bad), start[bad], model, passive, steps=steps)
        sc[bad], ok[bad] = np.where(ok2, sc2, sc[bad]), ok2
    for i in np.nonzero(~ok)[0]:              # the last resort: adaptive steps, one point at a time
        one = sub.take(np.array([i]))
        F = lambda z, eps, one=one: characteristic(one, np.array([z]), eps, model, passive).v[0]  # noqa: E731
        sc[i], ok[i], _ = continue_root(F, complex(start[i]))
    method = np.where(ok, CONTINUATION, NEAREST).astype(np.int8)
    if model == "coupled":
        lam = np.linalg.eigvals(closed_loop_matrices(sub, passive))
        target = np.where(ok, sc, seed)
        k = np.argmin(np.abs(lam - target[:, None]), axis=1)
        picked = lam[np.arange(sub.n), k]
        confirmed = ok & (np.abs(picked - sc) < 1e-6 * np.abs(sc))
        sc = np.where(confirmed, sc, picked.real + 1j * np.abs(picked.imag))
        method = np.where(confirmed, CONTINUATION, NEAREST).astype(np.int8)
    return sc, method
