"""Design tools beyond the paper: automatic loop tuning and notch design.

The paper tunes by hand ("the DCS shaping parameters were adjusted to provide
maximum nutational stability"). :func:`tune` searches free configuration keys
globally (``scipy.optimize.differential_evolution``, whole populations evaluated
at once by the vectorised exact solver) and then locally (Nelder-Mead), for

* ``nutation``: the fastest nutation decay (minimum tau_net, exact root with passive damping);
* ``flex``: the largest smallest flexible-mode damping ratio;
* ``all``: the largest smallest damping ratio over nutation and every mode;

under constraints on the rigid-body loop (``phase_margin>=30deg``,
``gain_margin>=6dB``, ``crossover<=2rad/s``), on robustness of every mode over
a frequency band (``stable_band=10Hz:40Hz``) and over a spin-rate range
(``spin_rate=60rpm:80rpm``: objective and constraints hold at every spin rate
of the range). The closed loop must be stable (all roots) in any case.

The loop constraints use the definitions of :mod:`dualspin.core.margins`, the
same as ``analyze``'s ``loop``: ``gain_margin>=X`` means the rigid loop stays
stable for every gain change within +-X dB (``gain_margin_up_db >= X`` and
``gain_margin_down_db >= X``: a conditionally stable loop with 20 dB down and
25 dB up meets 6 dB); ``phase_margin>=X`` means the phase margin at every gain
crossover is at least X in magnitude (the smallest phase change of either sign
that destabilises there); ``crossover`` is python-control's crossover (of the
phase margin smallest in magnitude). An unstable rigid loop meets no margin
constraint. The population is evaluated by
:func:`~dualspin.core.margins.batch_margins` (:func:`loop_margin_metrics`).
:func:`design_notch` adds a biquad stage and tunes it for one mode over a band.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import differential_evolution, minimize

from .config import Design, design_from_dict, get_path, set_path
from .core.margins import batch_margins
from .core.solve import closed_loop_eigenvalues
from .errors import ConfigError
from .params import design_parameters, make_batch, parameter_kind
from .results import evaluate_batch, mode_names
from .units import check_range, cli_quantity, shorten, ureg

OBJECTIVES = ("nutation", "flex", "all")
BAND_POINTS = 25
BAND_MIN_DAMPING = 2e-4     # a stable band means at least 0.02 % damping at every sampled frequency
SPIN_POINTS = 5


@dataclass(frozen=True)
class Free:
    """A free key and its search range (SI; Hz for frequency keys)."""

    key: str
    kind: str
    lo: float
    hi: float


def parse_free(design: Design, text: str) -> Free:
    """``KEY=LO:HI`` with units."""
    m = re.match(r"^\s*([^=\s]+)\s*=\s*([^:]+):([^:]+)\s*$", text)
    if not m:
        raise ConfigError(f"--free {shorten(text)}: expected KEY=LO:HI (e.g. controller.gain=0.1:3)", "--free")
    key, a, b = m.groups()
    kind = parameter_kind(design, key)
    if kind == "dimensionless" and key.split(".")[-1] in ("num", "den"):
        raise ConfigError("coefficient lists are not free keys; free their entries", key)
    lo, hi = cli_quantity(a.strip(), key, kind), cli_quantity(b.strip(), key, kind)
    if key == "controller.gain" and _bare(a) and _bare(b):
        # the paper's gains are in ft lbf/deg; a bare range for the gain is read in the unit of the file
        lo, hi = (check_range(_in_file_unit(design, key, float(x)), key, kind, x.strip()) for x in (a, b))
    if not lo < hi:
        raise ConfigError(f"--free {shorten(text)}: LO must be below HI", key)
    return Free(key, kind, lo, hi)


def _bare(x: str) -> bool:
    try:
        float(x)
        return True
    except ValueError:
        return False


def _in_file_unit(design: Design, key: str, x: float) -> float:
    """``x`` in the unit the configuration wrote ``key`` in, as SI."""
    raw = get_path(design.raw, key)
    if isinstance(raw, str):
        q = ureg.Quantity(raw)
        return float(ureg.Quantity(x, q.units).to_base_units().magnitude)
    return x


@dataclass(frozen=True)
class Constraint:
    """``name op value`` (phase_margin deg, gain_margin dB, crossover rad/s) or a range
    (stable_band Hz, spin_rate rad/s)."""

    name: str
    op: str = ""
    value: float = math.nan
    lo: float = math.nan
    hi: float = math.nan

    def describe(self) -> str:
        if self.name == "stable_band":
            return f"stable_band={self.lo:g}Hz:{self.hi:g}Hz"
        if self.name == "spin_rate":
            return f"spin_rate={self.lo * 30 / math.pi:g}rpm:{self.hi * 30 / math.pi:g}rpm"
        unit = {"phase_margin": "deg", "gain_margin": "dB", "crossover": "rad/s"}[self.name]
        return f"{self.name}{self.op}{self.value:g}{unit}"


_KINDS = {"phase_margin": "angle", "gain_margin": "dB", "crossover": "angular_rate"}
MAX_DB = 1000.0      # largest |gain margin| a constraint may state, dB


def parse_constraint(text: str) -> Constraint:
    """``phase_margin>=30deg``, ``gain_margin>=6dB``, ``crossover<=2rad/s``, ``stable_band=10Hz:40Hz``,
    ``spin_rate=60rpm:80rpm``."""
    m = re.match(r"^\s*(\w+)\s*(>=|<=|=)\s*(.+?)\s*$", text)
    if not m:
        raise ConfigError(f"--constraint {shorten(text)}: expected e.g. phase_margin>=30deg", "--constraint")
    name, op, rhs = m.groups()
    if name in ("stable_band", "spin_rate"):
        if op != "=" or rhs.count(":") != 1:
            raise ConfigError(f"--constraint {shorten(text)}: expected {name}=LO:HI", "--constraint")
        kind = "frequency" if name == "stable_band" else "angular_rate"
        lo, hi = (cli_quantity(x.strip(), f"--constraint {name}", kind) for x in rhs.split(":"))
        if not 0 < lo < hi:
            raise ConfigError(f"--constraint {shorten(text)}: needs 0 < LO < HI", "--constraint")
        return Constraint(name, lo=lo, hi=hi)
    if name not in _KINDS:
        raise ConfigError(f"--constraint {shorten(text)}: unknown constraint {name!r}; expected phase_margin, "
                          "gain_margin, crossover, stable_band or spin_rate", "--constraint")
    if op == "=":
        raise ConfigError(f"--constraint {shorten(text)}: use >= or <=", "--constraint")
    if _KINDS[name] == "dB":
        mm = re.match(r"^([-+0-9.eE]+)\s*(dB)?$", rhs)
        try:
            value = float(mm.group(1)) if mm else math.nan
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and abs(value) <= MAX_DB):
            raise ConfigError(f"--constraint {shorten(text)}: expected a value in dB between -{MAX_DB:g} "
                              f"and {MAX_DB:g}, e.g. gain_margin>=6dB", "--constraint")
    else:
        value = cli_quantity(rhs, f"--constraint {name}", _KINDS[name])
        if name == "phase_margin":
            value = math.degrees(value)
    return Constraint(name, op, value)


@dataclass
class Evaluation:
    """Objective (to minimise) and constraint values of a population, arrays over its members."""

    objective: np.ndarray
    violation: np.ndarray            # 0 where every constraint holds (normalised sum)
    metrics: dict = field(default_factory=dict)


def evaluate(design: Design, free: list[Free], X: np.ndarray, objective: str,
             constraints: list[Constraint]) -> Evaluation:
    """Objective and constraint violations for the population X (P, len(free)), vectorised."""
    X = np.atleast_2d(X)
    P = X.shape[0]
    spins = [c for c in constraints if c.name == "spin_rate"]
    spin_grid = np.linspace(spins[0].lo, spins[0].hi, SPIN_POINTS) if spins else None
    K = spin_grid.size if spin_grid is not None else 1
    values = {f.key: np.repeat(X[:, j], K) for j, f in enumerate(free)}
    if spin_grid is not None:
        values["vehicle.spin_rate"] = np.tile(spin_grid, P)
    b = make_batch(design, values, n=P * K, collect_invalid=True)
    bad = ~np.broadcast_to(b.valid, (P * K,))
    cols, _ = evaluate_batch(b, net_only=True)         # the results table's net columns
    names = mode_names(cols)
    zeta = {n: cols[f"{n}.damping_ratio_net_exact"] for n in names}
    metrics = {}
    if objective == "nutation":
        if "nutation" not in names:
            raise ConfigError("objective 'nutation' needs a dual-spin vehicle", "--objective")
        obj = cols["nutation.net_root_re"]                # -sigma: minimise
    elif objective == "flex":
        flex = [zeta[n] for n in names if n != "nutation"]
        if not flex:
            raise ConfigError("objective 'flex' needs flexible modes", "--objective")
        obj = -np.min(flex, axis=0)
    else:
        obj = -np.min([zeta[n] for n in names], axis=0)
    lam = closed_loop_eigenvalues(b, passive=True)
    unstable = np.max(lam.real, axis=1) >= 0
    bm = batch_margins(b.num, b.den, b.delay, b.plant.Izz)
    viol = np.where(unstable | bad, 1.0, 0.0)
    metrics.update(loop_margin_metrics(bm))
    for c in constraints:
        if c.name in ("phase_margin", "gain_margin", "crossover"):
            viol = viol + margin_violation(c, metrics[c.name])
        elif c.name == "stable_band":
            worst = _band_worst(design, values, c, len(design.vehicle.flex_modes))
            metrics["stable_band_worst_damping"] = worst
            # every mode damped by at least BAND_MIN_DAMPING anywhere in the band
            viol = viol + np.maximum(BAND_MIN_DAMPING - worst, 0) * 100 + np.where(np.isfinite(worst), 0.0, 1.0)
    obj = np.where(np.isfinite(obj), obj, 1e3)
    # worst case over the spin-rate range
    obj = obj.reshape(P, K).max(axis=1)
    viol = viol.reshape(P, K).max(axis=1)
    metrics = {k: np.asarray(v).reshape(P, K).min(axis=1) if k != "crossover" else np.asarray(v).reshape(P, K).max(axis=1)
               for k, v in metrics.items()}
    return Evaluation(obj, viol, metrics)


def loop_margin_metrics(m) -> dict:
    """The loop-constraint quantities of :class:`~dualspin.core.margins.BatchMargins` (or one
    :class:`~dualspin.core.margins.Margins`), with the definitions of :mod:`dualspin.core.margins`.

    Returns
    -------
    dict
        ``gain_margin``: ``min(gain_margin_up_db, gain_margin_down_db)`` (dB; the loop stays stable
        for every gain change within +- this); ``gain_margin_up`` and ``gain_margin_down``;
        ``phase_margin``: the smallest |phase margin| over every gain crossover (deg); ``crossover``:
        python-control's gain crossover (rad/s, of the phase margin smallest in magnitude);
        ``rigid_loop_stable`` (1.0 or 0.0). The margins are NaN where the rigid loop is unstable.
    """
    return {"gain_margin": np.asarray(m.two_sided_gain_margin_db, float),
            "gain_margin_up": np.asarray(m.gain_margin_up_db, float),
            "gain_margin_down": np.asarray(m.gain_margin_down_db, float),
            "phase_margin": np.asarray(m.min_phase_margin_deg, float),
            "crossover": np.asarray(m.crossover_rad_s, float),
            "rigid_loop_stable": np.asarray(m.rigid_loop_stable, float)}


def margin_violation(c: Constraint, x) -> np.ndarray:
    """Normalised violation (0 where met) of a loop constraint by the metric values ``x``.

    A NaN (an unstable rigid loop, or no crossover for a crossover constraint) violates by 1; an
    infinite margin meets a lower bound. An allowance of 1e-9 of the limit (at least 1e-9) covers the
    round-off between the batch's and ``analyze``'s refinement of the same crossings (about 1e-12).
    """
    x = np.asarray(x, float)
    scale = abs(c.value) if c.value else 1.0
    with np.errstate(invalid="ignore"):
        d = (c.value - x) if c.op == ">=" else (x - c.value)
    d = d + 1e-9 * max(scale, 1.0)
    return np.where(np.isnan(d) | (d == np.inf), 1.0, np.minimum(np.maximum(d, 0.0) / scale, 1.0))


def _band_worst(design: Design, values: dict, c: Constraint, nmodes: int) -> np.ndarray:
    """Smallest exact net damping ratio of any flexible mode over BAND_POINTS frequencies of the band."""
    if nmodes == 0:
        raise ConfigError("stable_band needs flexible modes", "--constraint")
    n = next(iter(values.values())).size
    band = np.linspace(c.lo, c.hi, BAND_POINTS)
    worst = np.full(n, np.inf)
    for i in range(nmodes):
        vals = {k: np.repeat(v, band.size) for k, v in values.items()}
        vals[f"flex_modes.{i}.frequency"] = np.tile(band, n)
        cols, _ = evaluate_batch(make_batch(design, vals, collect_invalid=True), net_only=True)
        z = cols[f"flex_modes.{i}.damping_ratio_net_exact"].reshape(n, band.size).min(axis=1)
        worst = np.minimum(worst, z)
    return worst


@dataclass
class TuneResult:
    """Before/after of a tuning run and the tuned configuration table."""

    free: list[Free]
    x0: np.ndarray
    x: np.ndarray
    before: Evaluation
    after: Evaluation
    objective: str
    constraints: list[Constraint]
    raw: dict
    feasible: bool
    evaluations: int

    def failed_constraints(self) -> list[str]:
        out = []
        m = self.after.metrics
        for c in self.constraints:
            if c.name in ("phase_margin", "gain_margin", "crossover"):
                v = float(m[c.name][0])
                ok = v >= c.value if c.op == ">=" else v <= c.value
                if not ok and c.name != "crossover" and not m["rigid_loop_stable"][0]:
                    out.append(f"{c.name}: the rigid-body loop is unstable (needs {c.op} {c.value:g})")
                elif not ok and c.name == "gain_margin":
                    out.append(f"gain_margin = {v:.4g} dB (up {float(m['gain_margin_up'][0]):.4g}, down "
                               f"{float(m['gain_margin_down'][0]):.4g}; needs both {c.op} {c.value:g})")
                elif not ok:
                    out.append(f"{c.name} = {v:.4g} (needs {c.op} {c.value:g})")
            elif c.name == "stable_band":
                v = float(m["stable_band_worst_damping"][0])
                if v < BAND_MIN_DAMPING:
                    out.append(f"a mode is not damped inside {c.describe()} (worst damping {100 * v:.3g} %, "
                               f"needs {100 * BAND_MIN_DAMPING:g} %)")
        if self.after.violation[0] > 0 and not out:
            out.append("the closed loop is unstable")
        return out


def tune(design: Design, free: list[Free], objective: str = "nutation", constraints=(), seed: int = 0,
         maxiter: int = 60, popsize: int = 12, progress=None) -> TuneResult:
    """Global (differential evolution) then local (Nelder-Mead) search; see the module docstring."""
    if objective not in OBJECTIVES:
        raise ConfigError(f"objective must be one of {', '.join(OBJECTIVES)}, got {objective!r}", "--objective")
    if not free:
        raise ConfigError("give at least one --free KEY=LO:HI", "--free")
    if len({f.key for f in free}) != len(free):
        raise ConfigError("the same key is free twice", "--free")
    constraints = list(constraints)
    params = design_parameters(design)
    x0 = np.array([params.get(f.key, 0.0) for f in free])
    lo = np.array([f.lo for f in free])
    hi = np.array([f.hi for f in free])
    log = (lo > 0) & (hi / np.where(lo > 0, lo, 1) > 10)          # search wide positive ranges in log space
    to_x = lambda u: np.where(log, np.exp(u), u)  # noqa: E731
    ulo, uhi = np.where(log, np.log(np.where(lo > 0, lo, 1)), lo), np.where(log, np.log(np.where(hi > 0, hi, 1)), hi)
    before = evaluate(design, free, x0[None, :], objective, constraints)   # bad combinations fail here, early
    count = [0]

    def penalised(U):
        U = np.atleast_2d(U)
        count[0] += U.shape[0]
        ev = evaluate(design, free, to_x(U), objective, constraints)
        return ev.objective + 10.0 * ev.violation

    def de_fun(Ut):                      # differential_evolution(vectorized=True) passes (n, S)
        return penalised(Ut.T)

    cb = (lambda *a, **k: progress.update(1)) if progress else None
    res = differential_evolution(de_fun, list(zip(ulo, uhi)), seed=seed, maxiter=maxiter, popsize=popsize,
                                 tol=1e-8, polish=False, vectorized=True, updating="deferred", callback=cb,
                                 init="sobol")
    u = res.x
    loc = minimize(lambda v: float(penalised(np.clip(v, ulo, uhi))[0]), u, method="Nelder-Mead",
                   options={"xatol": 1e-9, "fatol": 1e-12, "maxfev": 400})
    if loc.fun <= res.fun:
        u = np.clip(loc.x, ulo, uhi)
    x = to_x(u)
    after = evaluate(design, free, x[None, :], objective, constraints)
    raw = design.raw
    for f, val in zip(free, x):
        raw = set_path(raw, f.key, _format_like(get_path(design.raw, f.key) if _has(design.raw, f.key) else None,
                                               val, f.kind))
    return TuneResult(free, x0, x, before, after, objective, constraints, raw, bool(after.violation[0] == 0),
                      count[0])


def _has(raw, key) -> bool:
    try:
        get_path(raw, key)
        return True
    except ConfigError:
        return False


def _format_like(original, x: float, kind: str):
    """The SI value ``x`` written in the unit of ``original`` (a quantity string), else as SI."""
    if isinstance(original, str):
        try:
            q = ureg.Quantity(original)
            if kind == "frequency":
                val = ureg.Quantity(x, "Hz").to(q.units).magnitude
            else:
                val = ureg.Quantity(x, ureg.Quantity(1.0, q.units).to_base_units().units).to(q.units).magnitude
            return f"{val:.8g} {q.units:~}"
        except Exception:  # noqa: BLE001 - fall back to SI
            pass
    return float(x)


def design_notch(design: Design, mode: int, band: tuple[float, float], constraints=(), seed: int = 0,
                 progress=None) -> tuple[Design, TuneResult]:
    """Append a biquad stage and tune it so mode ``mode`` is damped for every frequency in ``band`` (Hz),
    keeping the rigid-body margins (constraints default to phase_margin>=30deg, gain_margin>=6dB and a
    crossover at most 25 % above the original, so the notch leaves the loop's bandwidth alone)."""
    v = design.vehicle
    if not 0 <= mode < len(v.flex_modes):
        raise ConfigError(f"no flexible mode {mode}; the configuration has {len(v.flex_modes)}", "--mode")
    lo, hi = band
    if not 0 < lo < hi:
        raise ConfigError("needs 0 < LO < HI", "--band")
    w_lo, w_hi = 2 * math.pi * lo, 2 * math.pi * hi
    stages = list(design.raw["controller"].get("stages", []))
    i = len(stages)
    wm = math.sqrt(w_lo * w_hi)
    stages.append({"type": "biquad", "omega_num": wm, "zeta_num": 0.5, "omega_den": wm, "zeta_den": 0.5})
    d2 = design_from_dict(set_path(design.raw, "controller.stages", stages), design.source)
    key = f"controller.stages.{i}"
    free = [Free(f"{key}.omega_num", "angular_rate", w_lo / 10, w_hi * 3),
            Free(f"{key}.zeta_num", "dimensionless", 0.05, 1.5),
            Free(f"{key}.omega_den", "angular_rate", w_lo / 10, w_hi * 3),
            Free(f"{key}.zeta_den", "dimensionless", 0.05, 1.5)]
    if not constraints:   # keep the rigid-body margins and, like the paper's notch, the bandwidth
        from .margins import rigid_loop_margins
        m0 = rigid_loop_margins(v.Izz_payload, design.controller)
        constraints = [Constraint("phase_margin", ">=", 30.0), Constraint("gain_margin", ">=", 6.0),
                       Constraint("crossover", "<=", 1.25 * m0.crossover_rad_s)]
    cons = list(constraints)
    cons.append(Constraint("stable_band", lo=lo, hi=hi))
    r = tune(d2, free, "flex", cons, seed=seed, maxiter=40, progress=progress)
    return design_from_dict(r.raw, design.source), r


def stable_bands(design: Design, mode: int, f_lo: float, f_hi: float, n: int = 400) -> list[tuple[float, float]]:
    """Frequency intervals (Hz) over which mode ``mode`` is stable (exact roots), on f_lo..f_hi."""
    from . import sweep as sw

    r = sw.sweep(design, [sw.Axis(f"flex_modes.{mode}.frequency", "frequency", np.geomspace(f_lo, f_hi, n))],
                 exact=True)
    f = r.axes[0].values
    ok = np.asarray(r.columns[f"flex_modes.{mode}.stable"], bool)
    out, start = [], None
    for k in range(f.size):
        if ok[k] and start is None:
            start = f[k]
        if (not ok[k] or k == f.size - 1) and start is not None:
            out.append((float(start), float(f[k] if ok[k] else f[k - 1])))
            start = None
    return out
