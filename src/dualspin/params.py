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

from .compensators import STAGE_KEYS, as_controller
from .config import FLEX_KEYS, VEHICLE_KEYS, Design
from .core.charfn import Batch
from .core.controller import poly_mul, stage_coefficients
from .core.plant import PlantParams
from .errors import ConfigError
from .plant import plant_params


def one_point(vehicle, controller) -> Batch:
    """The one-point batch of a vehicle and a controller (any python-control system too)."""
    c = as_controller(controller)
    p = plant_params(vehicle, passive=True)
    one = lambda a: np.asarray(a, float)[..., None]  # noqa: E731
    return Batch(1, PlantParams(p.nutation, *[one(x) for x in p[1:]]),
                 [np.array([x]) for x in c.num], [np.array([x]) for x in c.den],
                 np.array([c.delay]), vehicle.passive is not None and vehicle.has_nutation)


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
