"""Physical models: the dual-spin vehicle, its flexible modes, passive damping.

Frozen, validated dataclasses in SI units (kg m^2, rad/s, s, Hz for
``FlexMode.frequency``). Field names are the configuration keys of
``docs/reference.md``; every validation error names the key, its value and the fix.

Symbols follow Slafer & Marbach (1975), nomenclature and Eqs. (5), (9), (12), (24).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .errors import ModelError

SLUG_FT2 = 1.3558179483314004  # kg m^2 per slug ft^2, for messages


def _fmt_inertia(x: float) -> str:
    return f"{x:.6g} kg*m**2 ({x / SLUG_FT2:.6g} slug*ft**2)"


@dataclass(frozen=True)
class Check:
    """One physical-validity condition over N design points: ``ok`` (bool array) and the message at a
    failing point (``message(i)``, i the flat index of the point)."""

    key: str
    ok: np.ndarray
    message: Callable[[int], str]


def value_at(x, i):
    """Element ``i`` of the flattened array ``x`` (its only element for a scalar), for messages."""
    x = np.asarray(x, float)
    return float(x.reshape(-1)[i]) if x.size > 1 else float(x.reshape(-1)[0]) if x.size else math.nan


def _positive_check(key: str, x, what: str) -> Check:
    with np.errstate(invalid="ignore"):
        ok = (np.asarray(x, float) > 0) & np.isfinite(x)
    return Check(key, ok, lambda i: f"{what} must be positive and finite, got {value_at(x, i)!r}")


def mode_checks(prefix: str, frequency, effective_inertia, zeta) -> list[Check]:
    """Validity of a flexible mode (SI arrays; keys ``prefix + name``)."""
    d2, z = np.asarray(effective_inertia, float), np.asarray(zeta, float)
    return [_positive_check(f"{prefix}frequency", frequency, "mode frequency"),
            Check(f"{prefix}effective_inertia", (d2 >= 0) & np.isfinite(d2),
                  lambda i: f"effective inertia delta_f^2 must be >= 0, got {value_at(d2, i)!r}"),
            Check(f"{prefix}zeta", (z >= 0) & (z < 1),
                  lambda i: f"structural damping ratio must be in [0, 1), got {value_at(z, i)!r}")]


def passive_checks(key: str, time_constant) -> list[Check]:
    """Validity of the passive time constant (non-zero, finite; negative for a dedamper)."""
    t = np.asarray(time_constant, float)
    return [Check(key, (t != 0) & np.isfinite(t), lambda i: f"must be non-zero and finite, got {value_at(t, i)!r} s")]


def vehicle_checks(Izz_payload, nutation: bool, Ixx=None, Iyy=None, Izz_rotor=None, Ixz_payload=0.0,
                   spin_rate=None, delta2=()) -> list[Check]:
    """The physical validity of a vehicle's mass properties, for one design or N (SI arrays): the one
    definition used by :class:`DualSpinVehicle` and by the batches of :mod:`dualspin.params`.

    ``delta2``: the flexible modes' effective inertias (each an array). The conditions: positive
    inertias and spin rate, the triangle inequality of the vehicle's inertias (Ixx, Iyy and the spin-axis
    total Izz^P + Izz^R), r = Ixz^2/(Izz^P Ixx) < 1 (the inertia matrix positive definite), and
    r + sum delta_f^2/Izz^P < 1 (the payload mass matrix with the modes positive definite).
    """
    Izz = np.asarray(Izz_payload, float)
    out = [_positive_check("vehicle.Izz_payload", Izz, "payload spin-axis inertia")]
    r = 0.0
    if nutation:
        spin = np.asarray(spin_rate, float)
        out += [_positive_check("vehicle.Ixx", Ixx, "transverse inertia"),
                _positive_check("vehicle.Iyy", Iyy, "transverse inertia"),
                _positive_check("vehicle.Izz_rotor", Izz_rotor, "rotor spin-axis inertia"),
                Check("vehicle.spin_rate", spin != 0, lambda i: "spin rate is 0: a dual-spin vehicle needs a spinning "
                      "rotor (omit the rotor keys for a single-axis body)"),
                _positive_check("vehicle.spin_rate", spin, "rotor spin rate"),
                Check("vehicle.Ixz_payload", np.isfinite(Ixz_payload), lambda i: "must be finite")]
        with np.errstate(all="ignore"):
            r = np.asarray(Ixz_payload, float) ** 2 / (Izz * np.asarray(Ixx, float))
        Izt = Izz + np.asarray(Izz_rotor, float)              # the whole vehicle's spin-axis inertia
        X, Y = np.asarray(Ixx, float), np.asarray(Iyy, float)
        with np.errstate(invalid="ignore"):
            tri = (X + Y >= Izt) & (X + Izt >= Y) & (Y + Izt >= X)
        out.append(Check("vehicle.Ixx", tri, lambda i: (
            f"Ixx = {_fmt_inertia(value_at(X, i))}, Iyy = {_fmt_inertia(value_at(Y, i))} and the spin-axis total "
            f"Izz_payload + Izz_rotor = {_fmt_inertia(value_at(Izt, i))} violate the triangle inequality (each principal "
            "inertia of a rigid body is at most the sum of the other two): not a physical vehicle")))
        out.append(Check("vehicle.Ixz_payload", r < 1, lambda i: (
            f"Ixz_payload = {_fmt_inertia(value_at(Ixz_payload, i))} makes r = Ixz^2/(Izz_payload Ixx) = "
            f"{value_at(r, i):.4g} >= 1: the inertia matrix is not positive definite")))
    if len(delta2):
        d2 = [np.asarray(x, float) for x in delta2]
        with np.errstate(all="ignore"):
            total = r + sum(d2) / Izz
        big = int(np.argmax([np.max(x) for x in d2]))
        out.append(Check(f"flex_modes.{big}.effective_inertia", total < 1, lambda i: (
            f"r + sum(delta_f^2/Izz_payload) = {value_at(total, i):.4g} >= 1: the payload mass matrix is not "
            "positive definite (modal effective inertias exceed the payload inertia)")))
    return out


def damper_checks(prefix: str, mass, stiffness, damping) -> list[Check]:
    """Validity of a damper's scalar parameters (SI arrays; keys ``prefix + name``)."""
    c = np.asarray(damping, float)
    return [_positive_check(f"{prefix}mass", mass, "damper mass"),
            _positive_check(f"{prefix}stiffness", stiffness, "damper stiffness"),
            Check(f"{prefix}damping", (c >= 0) & np.isfinite(c), lambda i: f"must be >= 0, got {value_at(c, i)!r}")]


ROTOR_PLANE_TOL = 1e-9     # |b_z| and |n . b| relative to |b| below which a rotor damper is "in the plane"


def rotor_damper_checks(prefix: str, position, axis) -> list[Check]:
    """Validity of a rotor damper's geometry (keys ``prefix + name``): the rest point b in the plane
    z = 0 through the centre of mass and the unit axis n without a radial component (n . b = 0, to
    ``ROTOR_PLANE_TOL`` |b|). Otherwise the spin loads the spring (centrifugal force along n) or
    spins a product of inertia m b_z b_perp with the rotor, and the nominal motion (payload at
    rest, rotor spinning steadily, damper at rest) is not an equilibrium."""
    b, n = np.asarray(position, float), np.asarray(axis, float)
    size = np.sqrt(np.sum(b * b, axis=0))
    radial = np.sum(n * b, axis=0)
    return [Check(f"{prefix}position", np.abs(b[2]) <= ROTOR_PLANE_TOL * size, lambda i: (
                "a rotor damper's rest point must lie in the plane z = 0 through the centre of mass (z = "
                f"{value_at(b[2], i):.6g} m): off it the spinning mass is a rotating product of inertia")),
            Check(f"{prefix}axis", np.abs(radial) <= ROTOR_PLANE_TOL * size, lambda i: (
                "a rotor damper's axis must have no radial component (axis . position = "
                f"{value_at(radial, i):.6g} m): the spin would load its spring"))]


def rotor_damper_spin_checks(prefix: str, mass, stiffness, axis, spin_rate) -> list[Check]:
    """A rotor damper's spring must hold the mass against the spin's centrifugal softening:
    k > m Omega^2 |n_perp|^2 (n_perp the axis's part in the spin plane, Omega the rotor's spin rate),
    else the nominal motion is an unstable equilibrium (the mass runs to its stop)."""
    n = np.asarray(axis, float)
    with np.errstate(invalid="ignore"):
        soft = np.asarray(mass, float) * np.asarray(spin_rate, float) ** 2 * (n[0] ** 2 + n[1] ** 2)
        ok = np.asarray(stiffness, float) > soft
    return [Check(f"{prefix}stiffness", ok, lambda i: (
        f"a rotor damper's stiffness must exceed the centrifugal softening m spin_rate^2 |axis_xy|^2 = "
        f"{value_at(soft, i):.6g} N/m, got {value_at(stiffness, i):.6g} N/m"))]


def raise_first(checks: list[Check], error=ModelError) -> None:
    """Raise ``error`` naming the key of the first failing check of a single design."""
    for c in checks:
        if not np.all(c.ok):
            raise error(c.message(int(np.argmin(np.asarray(c.ok).reshape(-1)))), c.key)


@dataclass(frozen=True)
class FlexMode:
    """One payload flexible mode in hybrid coordinates (Eq. 24).

    ``J theta'' + delta q'' = T``, ``q'' + 2 zeta omega_f q' + omega_f^2 q + delta theta'' = 0``.

    frequency: omega_f / 2 pi in Hz, the *zero* (cantilever) frequency of Eq. 24.
    effective_inertia: delta_f^2 in kg m^2.
    zeta: structural damping ratio (0 is the paper's conservative assumption).
    """

    frequency: float
    effective_inertia: float
    zeta: float = 0.0

    def __post_init__(self):
        raise_first(mode_checks("", self.frequency, self.effective_inertia, self.zeta))

    @property
    def omega(self) -> float:
        """omega_f in rad/s."""
        return 2.0 * math.pi * self.frequency


PASSIVE_SOURCES = ("time_constant", "payload_time_constant", "rotor_time_constant")


@dataclass(frozen=True)
class PassiveDamping:
    """Passive nutation damping expressed by time constants (Eqs. 20-23).

    time_constant: tau_passive in s; negative for a dedamper (a Gyrostat's
    rotor-side dissipation). ``payload_time_constant`` and ``rotor_time_constant``
    (s, signed) give the same for the dissipation on each body separately, e.g. the
    energy-sink estimate of each body's dampers (:func:`dualspin.core.closedform.energy_sink`:
    a rotor sink on a prolate vehicle has a negative one). Any of the three may be
    given (at least one); their rates add: sigma = sum 1/tau. The linear model
    realises sigma as the equivalent transverse-rate damping that gives the
    uncoupled nutation mode the decay rate sigma exactly.

    Examples
    --------
    >>> p = PassiveDamping(payload_time_constant=500.0, rotor_time_constant=-2000.0)
    >>> p.rate, round(p.total_time_constant, 3)
    (0.0015, 666.667)
    """

    time_constant: float | None = None
    payload_time_constant: float | None = None
    rotor_time_constant: float | None = None

    def __post_init__(self):
        given = self.sources
        if not given:
            raise ModelError("give time_constant, payload_time_constant or rotor_time_constant", "time_constant")
        for k, t in given.items():
            raise_first(passive_checks(k, t))
        if self.rate == 0:
            raise ModelError("the time constants' rates cancel: the net passive rate is 0 (omit [passive])",
                             next(iter(given)))

    @property
    def sources(self) -> dict[str, float]:
        """The time constants given, by key (s)."""
        return {k: getattr(self, k) for k in PASSIVE_SOURCES if getattr(self, k) is not None}

    @property
    def rate(self) -> float:
        """sigma = sum of 1/tau over the time constants given, 1/s (negative for a net dedamper)."""
        return sum(1.0 / t for t in self.sources.values())

    @property
    def total_time_constant(self) -> float:
        """1/sigma, the net passive time constant (s)."""
        return 1.0 / self.rate


DAMPER_BODIES = ("payload", "rotor")


@dataclass(frozen=True)
class Damper:
    """A spring-mass-dashpot nutation damper on the despun payload or on the spinning rotor.

    A point mass ``mass`` (kg) slides along the unit ``axis`` through its rest point
    ``position`` (m, from the vehicle's centre of mass), restrained by ``stiffness`` (N/m) and
    ``damping`` (N s/m). ``body`` is ``"payload"`` (axes of the payload frame) or ``"rotor"``
    (axes of the rotor frame, which coincides with the payload's at relative rotor angle 0).
    The vehicle inertias of ``[vehicle]`` *include* the damper mass at rest: on the payload its
    point-mass inertia m (|b|^2 I - b b^T), so the rigid remainder J minus it must stay positive
    definite; on the rotor the point mass's inertia averaged over a relative revolution,
    m |b|^2 in ``Izz_rotor`` and m |b|^2 / 2 in ``Ixx`` and ``Iyy`` (the rotor's rigid part stays
    axisymmetric; the rotating difference is in the periodic linear model and the simulation).
    A rotor damper's rest point must lie in the plane z = 0 through the centre of mass and its
    axis must have no radial component (axis . position = 0), so that the spin loads neither the
    spring nor the bearing: the nominal motion (payload at rest, rotor spinning steadily, damper
    at rest) is then an equilibrium (:class:`DualSpinVehicle` checks it). The vehicle rotates
    about its fixed centre of mass (the damper mass is small against the vehicle's), so the
    angular momentum about it is conserved exactly.
    """

    mass: float
    position: tuple[float, float, float]
    axis: tuple[float, float, float]
    stiffness: float
    damping: float
    body: str = "payload"

    def __post_init__(self):
        raise_first(damper_checks("", self.mass, self.stiffness, self.damping))
        if self.body not in DAMPER_BODIES:
            raise ModelError(f"expected one of {', '.join(map(repr, DAMPER_BODIES))}, got {self.body!r}", "body")
        for name in ("position", "axis"):
            v = tuple(float(x) for x in getattr(self, name))
            if len(v) != 3 or not all(math.isfinite(x) for x in v):
                raise ModelError("expected three finite components (x, y, z)", name)
            object.__setattr__(self, name, v)
        n = math.sqrt(sum(x * x for x in self.axis))
        if n == 0:
            raise ModelError("the damper axis must not be zero", "axis")
        object.__setattr__(self, "axis", tuple(x / n for x in self.axis))
        if self.on_rotor:
            raise_first(rotor_damper_checks("", self.position, self.axis))

    @property
    def on_rotor(self) -> bool:
        """True for a damper on the spinning rotor."""
        return self.body == "rotor"

    def inertia_at_rest(self) -> "list[list[float]]":
        """The point mass's inertia at rest that the vehicle inertias include (kg m^2, payload frame):
        m (|b|^2 I - b b^T) on the payload; on the rotor its average over a relative revolution,
        diag(m |b|^2 / 2, m |b|^2 / 2, 0) in the payload's matrix (its m |b|^2 about the spin axis is
        the rotor's, in ``Izz_rotor``)."""
        if not self.on_rotor:
            return point_mass_inertia(self.mass, self.position)
        half = 0.5 * self.mass * sum(x * x for x in self.position)
        return [[half, 0.0, 0.0], [0.0, half, 0.0], [0.0, 0.0, 0.0]]

    def spin_inertia(self) -> float:
        """m |b|^2, the rotor damper's share of ``Izz_rotor`` (0 for a payload damper), kg m^2."""
        return self.mass * sum(x * x for x in self.position) if self.on_rotor else 0.0

    @property
    def frequency(self) -> float:
        """Natural frequency sqrt(k/m) of the damper mass on a non-rotating body, rad/s."""
        return math.sqrt(self.stiffness / self.mass)


def point_mass_inertia(mass: float, r) -> "list[list[float]]":
    """m (|r|^2 I - r r^T): the inertia of a point mass about the origin."""
    r2 = sum(x * x for x in r)
    return [[mass * ((r2 if i == j else 0.0) - r[i] * r[j]) for j in range(3)] for i in range(3)]


@dataclass(frozen=True)
class DualSpinVehicle:
    """A dual-spin spacecraft with despun payload, or a single-axis body.

    All inertias in kg m^2, spin rate in rad/s. With ``Ixx``, ``Iyy``,
    ``Izz_rotor`` and ``spin_rate`` all ``None`` the vehicle is a single-axis
    body (the paper's second example): no nutation mode, flexible modes only.
    """

    Izz_payload: float
    Ixx: float | None = None
    Iyy: float | None = None
    Izz_rotor: float | None = None
    Ixz_payload: float = 0.0
    spin_rate: float | None = None
    flex_modes: tuple[FlexMode, ...] = field(default_factory=tuple)
    passive: PassiveDamping | None = None
    dampers: tuple[Damper, ...] = field(default_factory=tuple)

    def __post_init__(self):
        object.__setattr__(self, "flex_modes", tuple(self.flex_modes))
        if isinstance(self.dampers, Damper):
            object.__setattr__(self, "dampers", (self.dampers,))
        object.__setattr__(self, "dampers", tuple(self.dampers))
        raise_first(vehicle_checks(self.Izz_payload, False))
        spin_keys = {"vehicle.Ixx": self.Ixx, "vehicle.Iyy": self.Iyy,
                     "vehicle.Izz_rotor": self.Izz_rotor, "vehicle.spin_rate": self.spin_rate}
        given = [k for k, v in spin_keys.items() if v is not None]
        if given and len(given) < len(spin_keys):
            missing = [k for k in spin_keys if k not in given]
            raise ModelError(
                f"a dual-spin vehicle needs {', '.join(spin_keys)}; missing "
                f"{', '.join(missing)} (omit all four for a single-axis body)",
                missing[0],
            )
        if self.has_nutation:
            raise_first(vehicle_checks(self.Izz_payload, True, self.Ixx, self.Iyy, self.Izz_rotor,
                                       self.Ixz_payload, self.spin_rate))
        elif self.Ixz_payload != 0:
            raise ModelError("a single-axis body has no product of inertia coupling; "
                             "give Ixx, Iyy, Izz_rotor and spin_rate too", "vehicle.Ixz_payload")
        for i, m in enumerate(self.flex_modes):
            if not isinstance(m, FlexMode):
                raise ModelError(f"expected a FlexMode, got {type(m).__name__}", f"flex_modes.{i}")
        if self.passive is not None and not self.has_nutation:
            raise ModelError("a single-axis body has no nutation for passive damping to act on; [passive] "
                             "needs a dual-spin vehicle (Ixx, Iyy, Izz_rotor, spin_rate)", "passive")
        for i, dm in enumerate(self.dampers):
            if not isinstance(dm, Damper):
                raise ModelError(f"expected a Damper, got {type(dm).__name__}", f"dampers.{i}")
        if self.dampers:
            if not self.has_nutation:
                raise ModelError("a nutation damper needs a dual-spin vehicle (Ixx, Iyy, Izz_rotor, "
                                 "spin_rate)", "dampers")
            self._check_dampers()
        raise_first(vehicle_checks(self.Izz_payload, self.has_nutation, self.Ixx, self.Iyy, self.Izz_rotor,
                                   self.Ixz_payload, self.spin_rate, [m.effective_inertia for m in self.flex_modes]))

    @property
    def damper(self) -> Damper | None:
        """The first damper, or None (compatibility with the single ``[damper]`` table; read-only)."""
        return self.dampers[0] if self.dampers else None

    @property
    def payload_dampers(self) -> tuple[Damper, ...]:
        """The dampers on the despun payload, in order."""
        return tuple(d for d in self.dampers if not d.on_rotor)

    @property
    def rotor_dampers(self) -> tuple[Damper, ...]:
        """The dampers on the spinning rotor, in order."""
        return tuple(d for d in self.dampers if d.on_rotor)

    def _check_dampers(self) -> None:
        for i, dm in enumerate(self.dampers):
            if dm.on_rotor:
                raise_first(rotor_damper_spin_checks(f"dampers.{i}.", dm.mass, dm.stiffness, dm.axis,
                                                     self.spin_rate))
        J = self.inertia_matrix(rigid=True)
        # positive definite iff all leading principal minors are positive
        m1 = J[0][0]
        m2 = J[0][0] * J[1][1] - J[0][1] * J[1][0]
        m3 = (J[0][0] * (J[1][1] * J[2][2] - J[1][2] * J[2][1]) - J[0][1] * (J[1][0] * J[2][2] - J[1][2] * J[2][0])
              + J[0][2] * (J[1][0] * J[2][1] - J[1][1] * J[2][0]))
        big = max(range(len(self.dampers)), key=lambda i: self.dampers[i].mass)
        if not (m1 > 0 and m2 > 0 and m3 > 0):
            dm = self.dampers[big]
            raise ModelError(
                f"damper mass {dm.mass:.6g} kg at {dm.position} m (with the other dampers' masses) leaves a "
                "rigid remainder J - sum m(|b|^2 I - b b^T) that is not positive definite: the vehicle "
                "inertias must include the damper masses", f"dampers.{big}.mass")
        if self.rotor_inertia(rigid=True) <= 0:
            i = max((i for i, d in enumerate(self.dampers) if d.on_rotor), key=lambda i: self.dampers[i].spin_inertia())
            raise ModelError(
                f"the rotor dampers' m |b|^2 exceed Izz_rotor = {_fmt_inertia(self.Izz_rotor)}: the rotor "
                "inertia must include the rotor dampers' masses", f"dampers.{i}.mass")

    def inertia_matrix(self, rigid: bool = False) -> "list[list[float]]":
        """Spin-axis-despun inertia matrix [[Ixx, 0, -Ixz], [0, Iyy, 0], [-Ixz, 0, Izz^P]] (kg m^2);
        ``rigid`` subtracts every damper mass at rest (:meth:`Damper.inertia_at_rest`: a payload
        damper's point-mass inertia, a rotor damper's average over a revolution)."""
        J = [[self.Ixx, 0.0, -self.Ixz_payload], [0.0, self.Iyy, 0.0], [-self.Ixz_payload, 0.0, self.Izz_payload]]
        if rigid:
            for dm in self.dampers:
                P = dm.inertia_at_rest()
                J = [[J[i][j] - P[i][j] for j in range(3)] for i in range(3)]
        return J

    def rotor_inertia(self, rigid: bool = False) -> float:
        """Izz_rotor (kg m^2); ``rigid``: less the rotor dampers' m |b|^2 (the rotor's rigid part)."""
        return self.Izz_rotor - (sum(d.spin_inertia() for d in self.dampers) if rigid else 0.0)

    # --- derived quantities -------------------------------------------------
    @property
    def has_nutation(self) -> bool:
        """True for a dual-spin vehicle, False for a single-axis body."""
        return self.spin_rate is not None

    @property
    def I_T(self) -> float:
        """Effective transverse inertia sqrt(Ixx Iyy) (nomenclature)."""
        return math.sqrt(self.Ixx * self.Iyy) if self.has_nutation else math.nan

    @property
    def rotor_momentum(self) -> float:
        """h = Izz^R omega_so, the rotor's spin angular momentum (N m s)."""
        return self.Izz_rotor * self.spin_rate if self.has_nutation else 0.0

    @property
    def omega_n(self) -> float:
        """Uncoupled nutation frequency omega_n = Izz^R omega_so / I_T (Eq. 5), rad/s."""
        return self.rotor_momentum / self.I_T if self.has_nutation else math.nan

    @property
    def r(self) -> float:
        """Inertial coupling parameter r = (Ixz^P)^2 / (Izz^P Ixx) (nomenclature; Eq. 9 corrected)."""
        if not self.has_nutation:
            return 0.0
        return self.Ixz_payload**2 / (self.Izz_payload * self.Ixx)

    @property
    def s_o(self) -> complex:
        """Open-loop nutation root j omega_n / sqrt(1 - r) (Eq. 12), upper half plane."""
        return 1j * self.omega_n / math.sqrt(1.0 - self.r)

    @property
    def rhos(self) -> tuple[float, ...]:
        """rho_f = delta_f^2 / Izz^P for each flexible mode (Eq. 24)."""
        return tuple(m.effective_inertia / self.Izz_payload for m in self.flex_modes)

    @property
    def is_gyrostat(self) -> bool:
        """Rotor spins about the axis of minimum inertia: Izz^R < I_T (Sec. I)."""
        return self.has_nutation and self.Izz_rotor < self.I_T
