"""N designs at once and their closed-loop characteristic function.

A :class:`Batch` holds every parameter of N designs that share one structure
(number of modes, controller order) as arrays over the N points: the plant's
:class:`~dualspin.core.plant.PlantParams` and the controller's coefficients.

The closed-loop characteristic equation (Eq. 11 generalised to any number
of modes) is, with theta_z/T_z = W / (Izz^P s^2 S) (:mod:`dualspin.core.plant`)
and G(s) = N_G(s)/D_G(s) exp(-s T_d):

    Phi(s; eps) = Izz^P s^2 D_G(s) S(s; eps) + N_G(s) exp(-s T_d) W(s) = 0

For a single nutation dipole this is Izz^P s^2 D_G [(1 - r) s^2 + omega_n^2]
+ N_G (s^2 + omega_n^2) = 0, i.e. Eq. (11) times Izz^P s^2 D_G. ``eps`` scales
every coupling (r and each rho): the continuation parameter of
:mod:`dualspin.core.solve`. Phi and its derivative come together by dual numbers.
"""

from __future__ import annotations

import operator
from dataclasses import dataclass, field

import numpy as np

from .controller import horner
from .plant import PlantParams, _combine, dipoles


@dataclass
class Batch:
    """N designs sharing one structure (stage types, number of modes)."""

    n: int
    plant: PlantParams
    num: list                      # controller numerator coefficients (arrays), highest first
    den: list
    delay: np.ndarray
    has_passive: bool = False
    values: dict = field(default_factory=dict)   # the SI parameter arrays it was built from (by name)
    valid: np.ndarray | None = None              # physical points (where the builder collected them)
    invalid: dict = field(default_factory=dict)  # parameter name -> number of points that failed its check

    def take(self, idx) -> "Batch":
        """The sub-batch of points ``idx``."""
        sub = lambda a: np.asarray(a)[..., idx] if np.ndim(a) else a  # noqa: E731
        p = self.plant
        return Batch(len(idx), PlantParams(p.nutation, *[sub(x) for x in p[1:]]),
                     [sub(x) for x in self.num], [sub(x) for x in self.den], sub(self.delay),
                     self.has_passive)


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
    """Phi(s) and Phi'(s) for every point: Izz s^2 D_G S + N_G exp(-s T) W (module docstring)."""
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
