"""Dotted configuration keys -> the core's arrays, for one design or N.

The only module that knows the dotted keys of the configuration
(``vehicle.spin_rate``, ``flex_modes.0.frequency``, ``controller.stages.0.tau``)
as parameters: :func:`design_parameters` lists them with their SI values,
:func:`parameter_kind` gives each one's quantity kind, and :func:`make_batch`
builds the :class:`~dualspin.core.charfn.Batch` of N design points with any of
them varied, checking each point is physical. :func:`one_point` is the batch of
a single vehicle and controller.
"""

from __future__ import annotations

import numpy as np

from .compensators import STAGE_KEYS, as_controller, gain_check, stage_checks
from .config import DAMPER_KEYS, FLEX_KEYS, VEHICLE_KEYS, Design, damper_prefixes
from .core.charfn import Batch
from .core.controller import poly_mul, stage_coefficients
from .core.plant import PlantParams
from .errors import ConfigError
from .plant import plant_params
from .vehicle import (
    PASSIVE_SOURCES,
    Check,
    damper_checks,
    mode_checks,
    passive_checks,
    rotor_damper_spin_checks,
    value_at,
    vehicle_checks,
)


def one_point(vehicle, controller) -> Batch:
    """The one-point batch of a vehicle and a controller (any python-control system too)."""
    c = as_controller(controller)
    p = plant_params(vehicle, passive=True)
    one = lambda a: None if a is None else np.asarray(a, float)[..., None]  # noqa: E731
    return Batch(1, PlantParams(p.nutation, *[one(x) for x in p[1:]]),
                 [np.array([x]) for x in c.num], [np.array([x]) for x in c.den],
                 np.array([c.delay]), _has_passive(vehicle.passive is not None, bool(vehicle.dampers),
                                                   vehicle.has_nutation))


# the damper's variable keys (a sweep or Monte Carlo may vary them); position and axis stay fixed
DAMPER_VARIABLE = ("mass", "stiffness", "damping")


def _has_passive(passive_table: bool, damper: bool, nutation: bool) -> bool:
    """The batch has passive dissipation (``[passive]`` or a damper): the results table then
    carries net roots beside the loop-only ones (a damper is locked in the loop-only model)."""
    return nutation and (passive_table or damper)


def damper_keys(design: Design) -> list[str]:
    """The dotted prefix of each of the vehicle's dampers (``vehicle.dampers`` order): ``damper`` for
    the single ``[damper]`` table, ``dampers.0``, ``dampers.1``, ... for ``[[dampers]]``
    (:func:`dualspin.config.damper_prefixes`); a design built in Python with one damper uses
    ``damper``, with several ``dampers.I``."""
    n = len(design.vehicle.dampers)
    pre = damper_prefixes(design.raw) if isinstance(design.raw, dict) else []
    if len(pre) == n:
        return pre
    return ["damper"] if n == 1 else [f"dampers.{i}" for i in range(n)]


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
        out.update({f"passive.{k}": t for k, t in v.passive.sources.items()})
    for pre, dm in zip(damper_keys(design), v.dampers):
        out.update({f"{pre}.{k}": getattr(dm, k) for k in DAMPER_VARIABLE})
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
    if parts[0] == "damper":
        return DAMPER_KEYS[parts[1]]
    if parts[0] == "dampers":
        return DAMPER_KEYS[parts[2]]
    if key == "controller.gain":
        return "gain"
    st = design.controller.stages[int(parts[2])]
    kind = STAGE_KEYS[st.type][parts[3]]
    return "dimensionless" if kind == "coefficients" else kind


class _Checks:
    """Physical-validity checks: raise on the first failure, or collect a validity mask."""

    def __init__(self, shape, collect: bool):
        self.valid = np.ones(shape, bool)
        self.collect = collect
        self.failed: dict[str, int] = {}

    def __call__(self, mask, key, values, what):
        """An ad hoc condition: ``what`` at the failing points, quoting the value of ``values`` there."""
        vals = np.broadcast_to(values, self.valid.shape)
        self.apply([Check(key, mask, lambda i: f"{what} (value {value_at(vals, i):.6g} SI)")])

    def _reject(self, key, mask) -> None:
        """Mark the failing points invalid; each point is counted once, under the first key it fails."""
        new = self.valid & ~mask
        if new.any():
            self.failed[key] = self.failed.get(key, 0) + int(new.sum())
        self.valid &= mask

    def apply(self, checks) -> None:
        """Apply :class:`~dualspin.vehicle.Check` conditions (the models' own definitions)."""
        for c in checks:
            if np.all(c.ok):
                continue
            mask = np.broadcast_to(c.ok, self.valid.shape)
            bad = ~mask
            if not np.any(bad):
                continue
            if self.collect:
                self._reject(c.key, mask)
                continue
            i = int(np.argmax(bad.reshape(-1)))
            raise ConfigError(f"{c.message(i)} (at {int(bad.sum())} of {bad.size} points)", c.key)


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
    # the checks see a constant parameter as its one value (their masks broadcast over the points)
    checked = lambda k: np.asarray(p[k], float) if np.size(p[k]) == 1 else g(k)  # noqa: E731
    v = design.vehicle
    nut = v.has_nutation
    _check = _Checks(shape, collect_invalid)
    Izz = g("vehicle.Izz_payload")
    m = len(v.flex_modes)
    f = np.array([g(f"flex_modes.{i}.frequency") for i in range(m)]).reshape((m,) + shape)
    d2 = np.array([g(f"flex_modes.{i}.effective_inertia") for i in range(m)]).reshape((m,) + shape)
    z = np.array([g(f"flex_modes.{i}.zeta") for i in range(m)]).reshape((m,) + shape)
    if nut:
        Ixx, Iyy, Izr, Ixz, spin = (g("vehicle.Ixx"), g("vehicle.Iyy"), g("vehicle.Izz_rotor"),
                                    g("vehicle.Ixz_payload"), g("vehicle.spin_rate"))
    else:
        Ixx = Iyy = Izr = spin = np.full(shape, np.nan)
        Ixz = np.zeros(shape)
    modes = [[checked(f"flex_modes.{i}.{k}") for k in ("frequency", "effective_inertia", "zeta")] for i in range(m)]
    for i, (fi, d2i, zi) in enumerate(modes):
        _check.apply(mode_checks(f"flex_modes.{i}.", fi, d2i, zi))
    rigid = [checked(f"vehicle.{k}") for k in ("Ixx", "Iyy", "Izz_rotor", "Ixz_payload", "spin_rate")] if nut \
        else [Ixx, Iyy, Izr, Ixz, spin]
    _check.apply(vehicle_checks(checked("vehicle.Izz_payload"), nut, *rigid, [d2i for _, d2i, _ in modes]))
    passive_keys = [f"passive.{k}" for k in PASSIVE_SOURCES if f"passive.{k}" in p]
    has_passive = bool(passive_keys)
    sigma = np.zeros(shape)
    for k in passive_keys:
        tp = g(k)
        _check.apply(passive_checks(k, tp))
        with np.errstate(divide="ignore"):
            sigma = sigma + 1.0 / tp
    if has_passive:
        _check(sigma != 0, passive_keys[0], sigma, "the passive time constants' rates cancel (net rate 0)")
    h = Izr * spin if nut else np.zeros(shape)
    dampers = _dampers(design, g, shape, _check, Ixx, Iyy, Izz, Ixz, Izr, spin) if (v.dampers and nut) \
        else (None,) * 10
    plant = PlantParams(nut, Izz, Ixx, Iyy, Ixz, h, sigma, d2, z, 2 * np.pi * f, *dampers,
                        spin if nut else None)
    raw = lambda k, default=0.0: np.asarray(p.get(k, default), float)  # noqa: E731
    num, den, delay = _controller(design, raw, shape, _check)

    def flat(a):
        return None if a is None else np.asarray(a).reshape(np.shape(a)[:np.ndim(a) - len(shape)] + (N,))
    keep = lambda c: np.asarray(c) if np.ndim(c) == 0 else flat(np.broadcast_to(c, shape))  # noqa: E731
    b = Batch(N, PlantParams(nut, *[flat(x) for x in plant[1:]]), [keep(c) for c in num],
              [keep(c) for c in den], keep(delay),
              _has_passive(has_passive, plant.has_damper or plant.has_rotor_damper, nut),
              {k: flat(np.broadcast_to(val, shape)) for k, val in values.items()})
    b.valid = flat(_check.valid)
    b.invalid = _check.failed
    return b


def _dampers(design, g, shape, _check, Ixx, Iyy, Izz, Ixz, Izr, spin):
    """The dampers' arrays for :class:`PlantParams`: payload dampers then rotor dampers, each five
    arrays with a leading axis over them (position and axis fixed, broadcast over the points), each
    point checked: mass and stiffness positive, damping >= 0, a rotor damper's spring stronger than
    the spin's centrifugal softening, the rigid remainder J - sum m (|b|^2 I - b b^T) positive
    definite (the vehicle inertias include the damper masses at rest, a rotor damper's averaged
    over a revolution) and the rotor's rigid part Izz_rotor - sum m |b|^2 positive."""
    v = design.vehicle
    J = np.zeros(shape + (3, 3))
    J[..., 0, 0], J[..., 1, 1], J[..., 2, 2] = Ixx, Iyy, Izz
    J[..., 0, 2] = J[..., 2, 0] = -Ixz
    rotor_rigid = np.array(Izr, float)
    parts = {"payload": [], "rotor": []}
    heaviest, mmax = None, None
    for pre, dm in zip(damper_keys(design), v.dampers):
        mass, k, c = g(f"{pre}.mass"), g(f"{pre}.stiffness"), g(f"{pre}.damping")
        _check.apply(damper_checks(f"{pre}.", mass, k, c))
        b = np.asarray(dm.position, float)
        n = np.asarray(dm.axis, float)
        if dm.on_rotor:
            _check.apply(rotor_damper_spin_checks(f"{pre}.", mass, k, n, spin))
            half = 0.5 * (b @ b)
            J[..., 0, 0] -= mass * half
            J[..., 1, 1] -= mass * half
            rotor_rigid = rotor_rigid - mass * (b @ b)
        else:
            J = J - mass[..., None, None] * (b @ b * np.eye(3) - np.outer(b, b))
        if mmax is None or np.max(mass) > mmax:
            heaviest, mmax = pre, np.max(mass)
        parts[dm.body].append((pre, mass, b, n, k, c))
    with np.errstate(invalid="ignore"):
        pd = np.linalg.eigvalsh(np.where(np.isfinite(J), J, 0.0))[..., 0] > 0
    _check(pd, f"{heaviest}.mass", g(f"{heaviest}.mass"), "leaves a rigid remainder J - sum m(|b|^2 I - b b^T) "
           "that is not positive definite (the vehicle inertias must include the damper masses)")
    if parts["rotor"]:
        pre = max(parts["rotor"], key=lambda x: np.max(x[1] * (x[2] @ x[2])))[0]
        _check(rotor_rigid > 0, f"{pre}.mass", g(f"{pre}.mass"), "with the other rotor dampers, m |b|^2 exceeds "
               "Izz_rotor (the rotor inertia must include the rotor dampers' masses)")
    vec = lambda x: np.broadcast_to(x.reshape((1, 3) + (1,) * len(shape)), (1, 3) + shape)  # noqa: E731
    out = []
    for body in ("payload", "rotor"):
        if not parts[body]:
            out += [None] * 5
            continue
        # points that failed a check (collected, not raised) get harmless stand-ins: their results are
        # meaningless anyway, and sqrt(m) of a negative mass must not poison the whole batch
        ms = [np.where(m > 0, m, 1.0) for _, m, _, _, _, _ in parts[body]]
        ks = [np.where(k > 0, k, 1.0) for *_, k, _ in parts[body]]
        cs = [np.where(c >= 0, c, 0.0) for *_, c in parts[body]]
        out += [np.stack(ms), np.concatenate([vec(b) for _, _, b, _, _, _ in parts[body]]),
                np.concatenate([vec(n) for _, _, _, n, _, _ in parts[body]]), np.stack(ks), np.stack(cs)]
    return tuple(out)


def _controller(design: Design, g, shape, _check):
    """Controller coefficients; constant parameters stay scalars so a sweep over the vehicle
    does not multiply full arrays of identical coefficients."""
    c = design.controller
    if c.gain is None:  # a python-control system: fixed polynomials
        return list(c.num), list(c.den), np.asarray(c.delay)
    gain = g("controller.gain")
    _check.apply([gain_check(gain)])
    num, den, delay = [gain], [1.0], np.asarray(0.0)
    for i, st in enumerate(c.stages):
        key = f"controller.stages.{i}"
        prm = {}
        for k, kind in STAGE_KEYS[st.type].items():
            if kind == "coefficients":
                prm[k] = [g(f"{key}.{k}.{j}") for j in range(len(st.params[k]))]
            else:
                prm[k] = g(f"{key}.{k}")
        _check.apply(stage_checks(st.type, prm, key))
        if st.type == "delay":
            delay = delay + prm["time"]
            continue
        n_, d_ = stage_coefficients(st.type, prm)
        num, den = poly_mul(num, n_), poly_mul(den, d_)
    lead = np.asarray(den[0], float)
    _check(lead != 0, "controller.stages", lead, "leading denominator coefficient is zero")
    lead = np.where(lead == 0, 1.0, lead)
    return [x / lead for x in num], [x / lead for x in den], delay
