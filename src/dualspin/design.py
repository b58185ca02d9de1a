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
:func:`~dualspin.core.margins.batch_margins` (:func:`loop_margin_metrics`). Without a
``crossover`` constraint, :func:`default_crossover_constraints` keeps the loop's bandwidth below
the modes. ``over`` boxes of uncertain keys make a design robust: objective and constraints at
the worst of the box's corners and interior points (:func:`scenarios`), the worst case reported.
A result on or within 1 % of a free key's bound is marked (:func:`at_bound`).

:func:`design_notch` adds a stage from one of :data:`FAMILIES` (a notch placed for its phase, a
notch attenuating the band, or a lead/lag biquad only when asked) and tunes it for the worst net
damping of one mode over a band, with guard rails on the loop (see its docstring).
:func:`result_dict` is the ``--json`` object of both commands.

With a digital controller the loop constraints apply to the digital loop
(:func:`~dualspin.core.sampled.batch_digital_margins`, ``analyze``'s ``sampled.loop``), the objective
to the continuous equivalent, and the run says so (:func:`design_warnings`).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import differential_evolution, minimize

from .config import Design, design_from_dict, get_path, set_path
from .core.margins import batch_margins
from .core.sampled import batch_digital_margins
from .core.solve import closed_loop_eigenvalues, mode_names
from .errors import ConfigError
from .params import design_parameters, make_batch, parameter_kind
from .results import evaluate_batch
from .units import check_range, cli_quantity, parse_quantity, registry, shorten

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


def parse_free(design: Design, text: str, option: str = "--free") -> Free:
    """``KEY=LO:HI`` with units (a free key of ``tune``, or an uncertain key of ``--over``)."""
    m = re.match(r"^\s*([^=\s]+)\s*=\s*([^:]+):([^:]+)\s*$", text)
    if not m:
        raise ConfigError(f"{option} {shorten(text)}: expected KEY=LO:HI (e.g. controller.gain=0.1:3)", option)
    key, a, b = m.groups()
    kind = parameter_kind(design, key)
    if kind == "dimensionless" and key.split(".")[-1] in ("num", "den"):
        raise ConfigError("coefficient lists are not free keys; free their entries", key)
    lo, hi = cli_quantity(a.strip(), key, kind), cli_quantity(b.strip(), key, kind)
    if key == "controller.gain" and _bare(a) and _bare(b):
        # the paper's gains are in ft lbf/deg; a bare range for the gain is read in the unit of the file
        lo, hi = (check_range(_in_file_unit(design, key, float(x)), key, kind, x.strip()) for x in (a, b))
    if not lo < hi:
        raise ConfigError(f"{option} {shorten(text)}: LO must be below HI", key)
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
        ureg = registry()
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
        unit = {"phase_margin": "deg", "gain_margin": "dB", "crossover": "rad/s", "crossovers": "",
                "hf_gain": "dB", "band_gain": "dB", "band_worst_damping": ""}[self.name]
        return f"{self.name}{self.op}{self.value:.6g}{unit}"


_KINDS = {"phase_margin": "angle", "gain_margin": "dB", "crossover": "angular_rate", "hf_gain": "dB"}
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
    scenarios: dict = field(default_factory=dict)   # the uncertain parameters' grid (key -> (K,) SI)

    def worst_case(self, i: int = 0) -> dict:
        """The uncertain parameters (SI) at which member ``i`` is worst (objective plus violation)."""
        if not self.scenarios:
            return {}
        k = int(self.metrics["worst_scenario"][i])
        return {key: float(v[k]) for key, v in self.scenarios.items()}


OVER_INTERIOR = 4           # interior points of an --over box, besides its corners (Sobol, fixed)


def scenarios(constraints, over=()) -> dict:
    """The uncertain parameters each design is judged at: the ``spin_rate`` constraint's
    :data:`SPIN_POINTS` rates, and for ``--over`` boxes every corner and :data:`OVER_INTERIOR`
    interior points (a scrambled-free Sobol sequence, so a run is reproducible); key -> (K,) SI."""
    out: dict = {}
    spins = [c for c in constraints if c.name == "spin_rate"]
    over = list(over)
    if spins and not any(o.key == "vehicle.spin_rate" for o in over):
        out["vehicle.spin_rate"] = np.linspace(spins[0].lo, spins[0].hi, SPIN_POINTS)
    if over:
        from scipy.stats import qmc
        k = len(over)
        corners = np.array(np.meshgrid(*[[0.0, 1.0]] * k, indexing="ij")).reshape(k, -1).T
        # the first 8 points of the unscrambled sequence (a power of 2), without the corner at 0
        inner = qmc.Sobol(k, scramble=False).random_base2(3)[1:1 + OVER_INTERIOR]
        u = np.vstack([corners, inner])
        box = {o.key: o.lo + u[:, j] * (o.hi - o.lo) for j, o in enumerate(over)}
        if out:                                   # both: every spin rate at every point of the box
            n_s, n_b = out["vehicle.spin_rate"].size, u.shape[0]
            box = {kk: np.repeat(v, n_s) for kk, v in box.items()}
            out = {"vehicle.spin_rate": np.tile(out["vehicle.spin_rate"], n_b)}
        out.update(box)
    return out


def evaluate(design: Design, free: list[Free], X: np.ndarray, objective: str,
             constraints: list[Constraint], expand=None, band=None, extra=None, over=()) -> Evaluation:
    """Objective and constraint violations for the population X (P, len(free)), vectorised.

    ``expand(X)``: the configuration keys' SI values of the population (default: each free key its
    column); ``band`` = (mode, lo_hz, hi_hz) for the objective ``"band"`` (the worst net damping of
    the mode over the band and of every other mode at its own frequency); ``extra(values)``: further
    metrics (dict of arrays) that constraints may name."""
    X = np.atleast_2d(X)
    P = X.shape[0]
    grid = scenarios(constraints, over)
    K = next(iter(grid.values())).size if grid else 1
    base = expand(X) if expand is not None else {f.key: X[:, j] for j, f in enumerate(free)}
    values = {k: np.repeat(np.asarray(v, float), K) for k, v in base.items()}
    for k, g in grid.items():
        values[k] = np.tile(g, P)
    b = make_batch(design, values, n=P * K, collect_invalid=True)
    bad = ~np.broadcast_to(b.valid, (P * K,))
    names = mode_names(b.plant)
    cols, zeta = {}, {}
    if not (objective == "band" and names == [f"flex_modes.{band[0]}"]):   # "band", one mode: its band alone
        cols, _ = evaluate_batch(b, net_only=True)     # the results table's net columns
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
    elif objective == "band":
        mode, lo, hi = band
        worst = _band_worst(design, values, Constraint("stable_band", lo=lo, hi=hi), [mode])
        metrics["band_worst_damping"] = worst
        others = [zeta[n] for n in names if n != f"flex_modes.{mode}"]
        obj = -np.min([worst] + others, axis=0)
    else:
        obj = -np.min([zeta[n] for n in names], axis=0)
    lam = closed_loop_eigenvalues(b, passive=True)
    unstable = np.max(lam.real, axis=1) >= 0
    viol = np.where(unstable | bad, 1.0, 0.0)
    smp = design.controller.sampling
    if smp is None:
        metrics.update(loop_margin_metrics(batch_margins(b.num, b.den, b.delay, b.plant.Izz)))
    else:                        # the loop constraints on the digital loop (Tustin controller, held payload)
        metrics.update(_metrics_of(batch_digital_margins(b.num, b.den, b.delay, b.plant.Izz, smp.sample_time,
                                                         smp.compute_delay, smp.prewarp)))
    if extra is not None:
        metrics.update({k: np.asarray(v, float) for k, v in extra(values).items()})
    for c in constraints:
        if c.name in metrics and c.name != "stable_band_worst_damping":
            viol = viol + margin_violation(c, metrics[c.name])
        elif c.name == "stable_band":
            worst = _band_worst(design, values, c, range(len(design.vehicle.flex_modes)))
            metrics["stable_band_worst_damping"] = worst
            # every mode damped by at least BAND_MIN_DAMPING anywhere in the band
            viol = viol + np.maximum(BAND_MIN_DAMPING - worst, 0) * 100 + np.where(np.isfinite(worst), 0.0, 1.0)
    obj = np.where(np.isfinite(obj), obj, 1e3)
    # worst case over the uncertain parameters (spin-rate range, --over boxes)
    score = (obj + 10.0 * viol).reshape(P, K)
    worst = np.argmax(score, axis=1)
    obj = obj.reshape(P, K).max(axis=1)
    viol = viol.reshape(P, K).max(axis=1)
    metrics["worst_scenario"] = np.repeat(worst, K)
    worst_is_max = ("crossover", "crossovers", "hf_gain", "band_gain", "worst_scenario")
    metrics = {k: np.asarray(v, float).reshape(P, K).max(axis=1) if k in worst_is_max
               else np.asarray(v, float).reshape(P, K).min(axis=1) for k, v in metrics.items()}
    ev = Evaluation(obj, viol, metrics)
    ev.scenarios = grid
    return ev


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
            "crossovers": np.asarray(m.n_crossovers, float),
            "rigid_loop_stable": np.asarray(m.rigid_loop_stable, float)}


def _metrics_of(margins: list) -> dict:
    """:func:`loop_margin_metrics` of a list of single-loop :class:`~dualspin.core.margins.Margins`."""
    col = lambda f: np.array([f(m) for m in margins], float)  # noqa: E731

    def min_pm(m):
        if not m.rigid_loop_stable:
            return math.nan
        return min((abs(p) for p in m.phase_margins_deg), default=math.inf)

    return {"gain_margin": col(lambda m: min(m.gain_margin_up_db, m.gain_margin_down_db)),
            "gain_margin_up": col(lambda m: m.gain_margin_up_db),
            "gain_margin_down": col(lambda m: m.gain_margin_down_db),
            "phase_margin": col(min_pm), "crossover": col(lambda m: m.crossover_rad_s),
            "crossovers": col(lambda m: len(m.crossovers_rad_s)),
            "rigid_loop_stable": col(lambda m: float(m.rigid_loop_stable))}


def loop_margins_of(design: Design):
    """The margins the constraints apply to: the rigid-body loop's, or with a digital controller the
    digital loop's (:func:`dualspin.core.sampled.batch_digital_margins`, the same numbers as
    ``analyze``'s ``sampled.loop``)."""
    from .margins import rigid_loop_margins

    c, smp = design.controller, design.controller.sampling
    if smp is None:
        return rigid_loop_margins(design.vehicle.Izz_payload, c)
    return batch_digital_margins(c.num, c.den, c.delay, design.vehicle.Izz_payload, smp.sample_time,
                                 smp.compute_delay, smp.prewarp)[0]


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
    if c.name != "crossovers":            # a count needs no round-off allowance
        d = d + 1e-9 * max(scale, 1.0)
    return np.where(np.isnan(d) | (d == np.inf), 1.0, np.minimum(np.maximum(d, 0.0) / scale, 1.0))


def _band_worst(design: Design, values: dict, c: Constraint, modes) -> np.ndarray:
    """Smallest exact net damping ratio of the flexible modes ``modes``, each moved over BAND_POINTS
    frequencies of the band."""
    modes = list(modes)
    if not modes:
        raise ConfigError("stable_band needs flexible modes", "--constraint")
    n = next(iter(values.values())).size
    band = np.geomspace(c.lo, c.hi, BAND_POINTS)
    worst = np.full(n, np.inf)
    for i in modes:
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
    at_bound: list = field(default_factory=list)     # per free key: "lower", "upper" or "" (within AT_BOUND)

    def failed_constraints(self) -> list[str]:
        """Each constraint the result misses, with its value, its limit and the shortfall (enough digits
        to see it)."""
        out = []
        m = self.after.metrics
        for c in self.constraints:
            if c.name == "stable_band":
                v = float(m["stable_band_worst_damping"][0])
                if v < BAND_MIN_DAMPING:
                    out.append(f"a mode is not damped inside {c.describe()}: worst damping {100 * v:.5g} %, needs "
                               f"{100 * BAND_MIN_DAMPING:g} % (short by {100 * (BAND_MIN_DAMPING - v):.3g} %)")
            elif c.name in m and margin_violation(c, m[c.name])[0] > 0:
                v = float(m[c.name][0])
                if c.name in ("phase_margin", "gain_margin") and not m["rigid_loop_stable"][0]:
                    out.append(f"{c.name}: the rigid-body loop is unstable (needs {c.op} {c.value:g})")
                elif not math.isfinite(v):
                    out.append(f"{c.name}: none (needs {c.op} {c.value:.6g})")
                elif c.name == "gain_margin":
                    out.append(f"gain_margin = {v:.5g} dB (up {float(m['gain_margin_up'][0]):.5g}, down "
                               f"{float(m['gain_margin_down'][0]):.5g}; needs both {c.op} {c.value:g}, short by "
                               f"{abs(c.value - v):.3g} dB)")
                else:
                    off = abs(c.value - v)
                    digits = max(6, int(math.ceil(math.log10(max(abs(v), 1e-300) / max(off, 1e-300)))) + 2)
                    out.append(f"{c.name} = {v:.{min(digits, 17)}g} (needs {c.op} {c.value:.6g}, off by {off:.3g})")
        if self.after.violation[0] > 0 and not out:
            out.append("the closed loop is unstable")
        return out


CROSSOVER_NUTATION = 0.5   # default: the rigid-loop crossover at most this fraction of the nutation frequency
CROSSOVER_MODE = 0.5       # ... and of the lowest flexible mode's


def default_crossover_constraints(design: Design) -> list[Constraint]:
    """``crossover <= 0.5 |s_o|`` (nutation, Eq. 12) and ``<= 0.5 omega_f`` (the lowest flexible mode):
    the first-order interaction theory and the rigid-body margins assume the loop's bandwidth below
    the modes; near them a tuner can trade margin it cannot see. Overridden by any ``crossover``
    constraint."""
    v = design.vehicle
    limits = ([CROSSOVER_NUTATION * abs(v.s_o)] if v.has_nutation else []) + \
        ([CROSSOVER_MODE * min(m.omega for m in v.flex_modes)] if v.flex_modes else [])
    return [Constraint("crossover", "<=", min(limits))] if limits else []


AT_BOUND = 0.01     # a result within 1 % of a bound (of the bound's value; of the range for a bound at 0)


def at_bound(f: Free, x: float) -> str:
    """``"lower"`` / ``"upper"`` when ``x`` is on or within :data:`AT_BOUND` of that bound, else ``""``."""
    span = f.hi - f.lo
    for side, b in (("lower", f.lo), ("upper", f.hi)):
        tol = min(AT_BOUND * (abs(b) if b != 0 else span), 0.1 * span)    # a narrow range: a tenth of it
        if abs(x - b) <= tol:
            return side
    return ""


def tune(design: Design, free: list[Free], objective: str = "nutation", constraints=(), seed: int = 0,
         maxiter: int = 60, popsize: int = 12, progress=None, expand=None, band=None, extra=None,
         x0=None, write=None, read=None, default_crossover: bool = True, over=()) -> TuneResult:
    """Global (differential evolution) then local (Nelder-Mead) search; see the module docstring.

    ``expand``, ``band``, ``extra`` and ``over`` (:class:`Free` boxes of uncertain keys: objective and
    constraints hold at the worst of :func:`scenarios`) as in :func:`evaluate`; ``x0`` the starting values of the free
    variables (default: the design's values of the free keys); ``write(raw, x, digits)`` the
    configuration table of the result (default: each free key set to its value, in the unit of the
    file, to ``digits`` significant digits) and ``read(raw)`` the free variables back from it: the
    result is the design written, with the fewest digits (from :data:`DIGITS`) that keep the optimum's
    constraints and objective (to :data:`OBJECTIVE_RTOL`), and ``after`` is evaluated on it. Without a
    ``crossover`` constraint, ``default_crossover`` adds :func:`default_crossover_constraints`."""
    if objective not in OBJECTIVES + ("band",):
        raise ConfigError(f"objective must be one of {', '.join(OBJECTIVES)}, got {objective!r}", "--objective")
    if not free:
        raise ConfigError("give at least one --free KEY=LO:HI", "--free")
    if len({f.key for f in free}) != len(free):
        raise ConfigError("the same key is free twice", "--free")
    constraints = list(constraints)
    if default_crossover and not any(c.name == "crossover" for c in constraints):
        constraints += default_crossover_constraints(design)
    if x0 is None:
        params = design_parameters(design)
        x0 = np.array([params.get(f.key, 0.0) for f in free])
    x0 = np.asarray(x0, float)
    kw = dict(expand=expand, band=band, extra=extra, over=tuple(over))
    lo = np.array([f.lo for f in free])
    hi = np.array([f.hi for f in free])
    log = (lo > 0) & (hi / np.where(lo > 0, lo, 1) > 10)          # search wide positive ranges in log space
    to_x = lambda u: np.where(log, np.exp(u), u)  # noqa: E731
    ulo, uhi = np.where(log, np.log(np.where(lo > 0, lo, 1)), lo), np.where(log, np.log(np.where(hi > 0, hi, 1)), hi)
    before = evaluate(design, free, x0[None, :], objective, constraints, **kw)   # bad combinations fail here, early
    count = [0]

    def penalised(U):
        U = np.atleast_2d(U)
        count[0] += U.shape[0]
        ev = evaluate(design, free, to_x(U), objective, constraints, **kw)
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
    best = evaluate(design, free, x[None, :], objective, constraints, **kw)
    write = write or (lambda raw, x, digits: write_free(raw, free, x, digits))
    read = read or (lambda raw: read_free(raw, free))
    for digits in range(DIGITS, MAX_DIGITS + 1):      # the fewest digits that keep the design found
        raw = write(design.raw, x, digits)
        xw = np.asarray(read(raw), float)
        after = evaluate(design, free, xw[None, :], objective, constraints, **kw)
        if (after.violation[0] <= best.violation[0] and
                abs(after.objective[0] - best.objective[0]) <= OBJECTIVE_RTOL * abs(best.objective[0])):
            break
    x = xw
    return TuneResult(free, x0, x, before, after, objective, constraints, raw, bool(after.violation[0] == 0),
                      count[0], [at_bound(f, float(v)) for f, v in zip(free, x)])


def write_free(raw: dict, free: list[Free], x, digits: int = None) -> dict:
    """``raw`` with each free key set to its value, in the unit the file used for it."""
    out = raw
    for f, val in zip(free, x):
        out = set_path(out, f.key, _format_like(get_path(raw, f.key) if _has(raw, f.key) else None, val, f.kind,
                                                digits or DIGITS))
    return out


def read_free(raw: dict, free: list[Free]) -> list[float]:
    """The SI values of the free keys as written in ``raw``."""
    return [parse_quantity(get_path(raw, f.key), f.key, f.kind) for f in free]


def _has(raw, key) -> bool:
    try:
        get_path(raw, key)
        return True
    except ConfigError:
        return False


DIGITS = 6            # significant digits of a written result, at least ...
MAX_DIGITS = 12       # ... and at most: more where rounding would lose the design's constraints
OBJECTIVE_RTOL = 1e-6  # ... or change its objective by more than this, relative


def _format_like(original, x: float, kind: str, digits: int = DIGITS):
    """The SI value ``x`` written in the unit of ``original`` (a quantity string, its unit as the user
    wrote it), to :data:`DIGITS` significant digits; a number (SI) when ``original`` was one."""
    from .display import unit_as_written

    unit = unit_as_written(original)
    if unit:
        ureg = registry()
        base = "Hz" if kind == "frequency" else ureg.Quantity(1.0, unit).to_base_units().units
        try:
            return f"{ureg.Quantity(x, base).to(unit).magnitude:.{digits}g} {unit}"
        except Exception:  # noqa: BLE001 - fall back to SI
            pass
    return float(f"{x:.{digits}g}")


FAMILIES = ("phase", "gain", "leadlag")
CROSSOVER_RATIO = 1.25     # notch: every crossover within this ratio of the original's, both ways
MAX_HF_GAIN_DB = 6.0       # leadlag family: largest gain the stage may add above the band
ATTENUATION_DB = 6.0       # gain family: the least attenuation of the stage across the band
SHALLOW = 10 ** (-1 / 20)  # a notch whose deepest point is above -1 dB does next to nothing: notch says so


@dataclass
class NotchResult:
    """A notch design: the family, the added stage (configuration table), its zeros and poles, the
    tuning run behind it, and the design with the stage."""

    family: str
    stage: dict
    zeros: list                 # [(frequency Hz, damping ratio)] of the upper half plane
    poles: list
    tune: TuneResult
    design: Design
    band: tuple
    mode: int = 0
    hints: list = field(default_factory=list)    # what a notch cannot undo (see :func:`in_band_lag`)


def in_band_lag(design: Design, band: tuple[float, float]) -> list[str]:
    """The loop's own stages that lag it inside ``band`` (Hz): a low-pass or lag pole in the band,
    or a delay whose lag at the band's top exceeds 30 deg. A unit-gain notch only moves phase from
    below its frequency to above it, so it cannot undo such lag across a wide band; retuning the
    stage can (``notch --free``)."""
    lo, hi = band
    out = []
    for i, st in enumerate(design.controller.stages):
        p = st.params
        poles = {"lowpass1": ("omega",), "lowpass2": ("omega",), "biquad": ("omega_den",)}.get(st.type, ())
        for k in poles:
            f = p[k] / (2 * math.pi)
            if lo / 2 <= f <= hi:
                out.append(f"controller.stages.{i} ({st.type}, poles at {f:.4g} Hz) lags the loop inside the band, "
                           f"which a notch cannot undo; retune it with --free controller.stages.{i}.{k}=LO:HI")
        if st.type == "leadlag" and p["tau2"] > p["tau1"] and lo / 2 <= 1 / (2 * math.pi * p["tau2"]) <= hi:
            out.append(f"controller.stages.{i} (leadlag, a lag pole at {1 / (2 * math.pi * p['tau2']):.4g} Hz) lags "
                       f"the loop inside the band; retune it with --free controller.stages.{i}.tau2=LO:HI")
    T = design.controller.delay + (design.controller.sampling.sample_time / 2 if design.controller.sampling else 0.0)
    if math.degrees(2 * math.pi * hi * T) > 30:
        out.append(f"the loop's delay (with half a sample) lags it {math.degrees(2 * math.pi * hi * T):.0f} deg at "
                   f"{hi:g} Hz, which a notch cannot undo")
    return out


def _stage_params(family: str, X: np.ndarray) -> dict:
    """The stage's parameters (SI) from the search variables of ``family`` (columns of X)."""
    if family == "leadlag":
        return {"omega_num": X[:, 0], "zeta_num": X[:, 1], "omega_den": X[:, 2], "zeta_den": X[:, 3]}
    w, zd, q = X[:, 0], X[:, 1], X[:, 2]
    return {"omega": w, "zeta_num": q * zd, "zeta_den": zd}      # zeros less damped than poles: a notch


def _stage_gain(stype: str, p: dict, w: np.ndarray) -> np.ndarray:
    """|G_stage(j w)| (P, len(w)) of a population of stages (elementwise, in
    :func:`~dualspin.core.margins.row_blocks`: the values of the whole at once)."""
    from .core.controller import horner, stage_coefficients
    from .core.margins import row_blocks

    num, den = stage_coefficients(stype, {k: np.asarray(v, float)[:, None] for k, v in p.items()})
    s = 1j * np.asarray(w, float)[None, :]
    P = max(np.shape(c)[0] if np.ndim(c) else 1 for c in num + den)
    rows = lambda cs, q: [np.broadcast_to(c, (P, 1))[q] if np.ndim(c) else c for c in cs]  # noqa: E731
    out = np.empty((P, s.shape[1]))
    for q in row_blocks(P, s.shape[1]):
        out[q] = np.abs(horner(rows(num, q), s) / horner(rows(den, q), s))
    return out


def _added_gain(design: Design, values: dict, w: np.ndarray, cache: dict | None = None) -> np.ndarray:
    """|G_new(j w) / G(j w)| (P, len(w)): the gain a population of candidates adds to ``design``'s
    controller, from the values of its controller keys (``controller.gain``, ``controller.stages.i.k``;
    a stage index past the last is an added stage). ``cache`` (a dict, the same ``design`` and ``w``
    at every call) keeps the original stages' gains between calls."""
    cache = {} if cache is None else cache
    c = design.controller
    P = max(np.size(v) for v in values.values())
    out = np.ones((P, w.size))
    if "controller.gain" in values and c.gain:
        out *= np.abs(np.asarray(values["controller.gain"], float))[:, None] / abs(c.gain)
    stages: dict[int, dict] = {}
    for k, v in values.items():
        parts = k.split(".")
        if len(parts) == 4 and parts[:2] == ["controller", "stages"] and parts[2].isdigit():
            stages.setdefault(int(parts[2]), {})[parts[3]] = np.broadcast_to(np.asarray(v, float), (P,))
    for i, new in stages.items():
        if i < len(c.stages):
            old = c.stages[i]
            if old.type in ("delay", "tf"):
                continue
            out *= _stage_gain(old.type, {**{k: np.full(P, float(x)) for k, x in old.params.items()}, **new}, w)
            if i not in cache:
                cache[i] = _stage_gain(old.type, {k: np.array([float(x)]) for k, x in old.params.items()}, w)
            out /= cache[i]
        else:
            out *= _stage_gain(_ADDED_TYPE[frozenset(new)], new, w)
    return out


_ADDED_TYPE = {frozenset(("omega", "zeta_num", "zeta_den")): "notch",
               frozenset(("omega_num", "zeta_num", "omega_den", "zeta_den")): "biquad"}


def _roots_hz(coefs) -> list:
    r = np.roots(np.asarray(coefs, float))
    r = r[r.imag >= 0]
    return [(float(abs(z) / (2 * math.pi)), float(-z.real / abs(z)) if abs(z) else 1.0) for z in r]


def design_notch(design: Design, mode: int, band: tuple[float, float], constraints=(), seed: int = 0,
                 family: str = "phase", crossover_ratio: float = CROSSOVER_RATIO,
                 max_hf_gain_db: float = MAX_HF_GAIN_DB, attenuation_db: float = ATTENUATION_DB,
                 maxiter: int = 40, progress=None, over=(), loop_free=()) -> NotchResult:
    """Add a stage that damps mode ``mode`` over ``band`` (Hz), from a family an engineer recognises.

    * ``phase``: a notch (s^2 + 2 z_n w s + w^2)/(s^2 + 2 z_d w s + w^2) with z_n = q z_d, q < 1: zeros
      and poles at one frequency, the zeros less damped, gain 1 at 0 and infinity, at most 1
      anywhere; its phase (lag below w, lead above) stabilises the mode. w within a factor 4 of the
      band.
    * ``gain``: the same notch with w inside the band and at least ``attenuation_db`` of attenuation
      at every frequency of the band: the mode is stabilised by the loop's small gain there.
    * ``leadlag``: a general biquad (lead or lag), only when asked; it may add at most
      ``max_hf_gain_db`` of gain above the band.

    The objective is the worst net damping ratio of the mode over the band (every band frequency,
    structural damping included) and of every other mode at its own frequency. The default
    constraints keep the loop: phase margin >= 30 deg at every crossover, gain margin >= 6 dB up and
    down, no more gain crossovers than the original loop (one for an ordinary loop), and the crossover
    within ``crossover_ratio`` of the original's both ways; ``constraints`` replace the margin defaults.
    ``loop_free`` (:class:`Free`) are keys of the loop tuned together with the stage (``notch --free``),
    for a band the loop's own lag makes out of a notch's reach (:func:`in_band_lag`).
    """
    v = design.vehicle
    if family not in FAMILIES:
        raise ConfigError(f"family must be one of {', '.join(FAMILIES)}, got {family!r}", "--family")
    if not 0 <= mode < len(v.flex_modes):
        raise ConfigError(f"no flexible mode {mode}; the configuration has {len(v.flex_modes)}", "--mode")
    lo, hi = band
    if not 0 < lo < hi:
        raise ConfigError("needs 0 < LO < HI", "--band")
    w_lo, w_hi = 2 * math.pi * lo, 2 * math.pi * hi
    wm = math.sqrt(w_lo * w_hi)
    stages = list(design.raw["controller"].get("stages", []))
    key = f"controller.stages.{len(stages)}"
    stype = "biquad" if family == "leadlag" else "notch"
    if family == "leadlag":
        free = [Free("omega_num", "angular_rate", w_lo / 10, w_hi * 3), Free("zeta_num", "dimensionless", 0.3, 1.5),
                Free("omega_den", "angular_rate", w_lo / 10, w_hi * 3), Free("zeta_den", "dimensionless", 0.3, 1.5)]
        x0 = [wm, 0.5, wm, 0.5]
    else:
        w_range = (w_lo, w_hi) if family == "gain" else (w_lo / 4, w_hi * 4)
        free = [Free("omega", "angular_rate", *w_range), Free("zeta_den", "dimensionless", 0.05, 10.0),
                Free("depth", "dimensionless", 0.01, 0.95)]
        x0 = [wm, 0.5, 1.0]           # depth 1: the stage is 1, so "before" is the original loop
    n_stage = len(free)
    loop_free = list(loop_free)
    params = design_parameters(design)
    free += loop_free
    x0 += [params[f.key] for f in loop_free]
    start = {k: float(x[0]) for k, x in _stage_params(family, np.array([x0])).items()}
    d2 = design_from_dict(set_path(design.raw, "controller.stages", stages + [{"type": stype, **start}]), design.source)

    def expand(X):
        out = {f"{key}.{k}": x for k, x in _stage_params(family, X[:, :n_stage]).items()}
        out.update({f.key: X[:, n_stage + j] for j, f in enumerate(loop_free)})
        return out

    above = np.append(np.geomspace(w_hi, 1e4 * w_hi, 4096), 1e12 * w_hi)     # dense: a peak cannot hide
    inside = 2 * math.pi * np.geomspace(lo, hi, BAND_POINTS)
    gains: dict = {}                  # the original stages' gains at ``above`` (:func:`_added_gain`)

    def extra(values):
        p = {k.rsplit(".", 1)[1]: values[k] for k in values if k.startswith(key + ".")}
        out = {"hf_gain": 20 * np.log10(np.max(_added_gain(design, values, above, gains), axis=1))}
        if family == "gain":
            out["band_gain"] = 20 * np.log10(np.max(_stage_gain(stype, p, inside), axis=1))
        return out

    m0 = loop_margins_of(design)
    cons = list(constraints) or [Constraint("phase_margin", ">=", 30.0), Constraint("gain_margin", ">=", 6.0)]
    names = {c.name for c in cons}
    if "crossover" not in names and np.isfinite(m0.crossover_rad_s):
        cons += [Constraint("crossover", "<=", crossover_ratio * m0.crossover_rad_s),
                 Constraint("crossover", ">=", m0.crossover_rad_s / crossover_ratio)]
    if "crossovers" not in names:
        cons.append(Constraint("crossovers", "<=", float(max(1, len(m0.crossovers_rad_s)))))
    cons.append(Constraint("band_worst_damping", ">=", BAND_MIN_DAMPING))    # the mode damped across the band
    if (family == "leadlag" or loop_free) and "hf_gain" not in names:    # the loop's gain above the band
        cons.append(Constraint("hf_gain", "<=", max_hf_gain_db))
    if family == "gain" and "band_gain" not in names:
        cons.append(Constraint("band_gain", "<=", -attenuation_db))

    def write(raw, x, digits):
        p = {k: float(np.asarray(val)[0]) for k, val in _stage_params(family, x[None, :n_stage]).items()}
        text = {k: (f"{val / (2 * math.pi):.{digits}g} Hz" if k.startswith("omega") else float(f"{val:.{digits}g}"))
                for k, val in p.items()}
        raw = write_free(raw, loop_free, x[n_stage:], digits)
        return set_path(raw, "controller.stages", list(raw["controller"].get("stages", []))[:len(stages)]
                        + [{"type": stype, **text}])

    def read(raw):
        st = raw["controller"]["stages"][len(stages)]
        p = {k: parse_quantity(v, f"{key}.{k}", "angular_rate" if k.startswith("omega") else "dimensionless")
             for k, v in st.items() if k != "type"}
        xs = ([p["omega_num"], p["zeta_num"], p["omega_den"], p["zeta_den"]] if family == "leadlag" else
              [p["omega"], p["zeta_den"], p["zeta_num"] / p["zeta_den"]])
        return xs + read_free(raw, loop_free)

    r = tune(d2, free, "band", cons, seed=seed, maxiter=maxiter, progress=progress, expand=expand,
             band=(mode, lo, hi), extra=extra, x0=x0, write=write, read=read, default_crossover=False, over=over)
    tuned = design_from_dict(r.raw, design.source)
    st = r.raw["controller"]["stages"][-1]
    p = tuned.controller.stages[-1].params
    from .core.controller import stage_coefficients
    num, den = stage_coefficients(stype, p)
    hints = [] if r.feasible else in_band_lag(tuned, (lo, hi))
    if family != "leadlag" and p["zeta_num"] / p["zeta_den"] >= SHALLOW:     # |G| is smallest, z_n/z_d, at w
        hints.append(f"the stage is within {-20 * math.log10(SHALLOW):g} dB of 1 everywhere (deepest "
                     f"{20 * math.log10(p['zeta_num'] / p['zeta_den']):.2g} dB at {p['omega'] / (2 * math.pi):.4g} Hz): "
                     "the loop damps the band without it")
    return NotchResult(family, st, _roots_hz(num), _roots_hz(den), r, tuned, (lo, hi), mode, hints)


def result_dict(r: TuneResult, before: Design, after: Design, notch: NotchResult | None = None) -> dict:
    """The ``tune --json`` / ``notch --json`` object: before and after (objective, margins, every
    crossover), each free variable with its range and ``at_bound``, every constraint with its value
    and limit, and for ``notch`` the added stage with its zeros and poles (Hz, damping ratio)."""
    def side(ev, d):
        m = loop_margins_of(d)
        return {"objective": float(ev.objective[0]), "constraints_met": bool(ev.violation[0] == 0),
                "worst_case": ev.worst_case() or None,
                "metrics": {k: _num(v[0]) for k, v in ev.metrics.items() if k != "worst_scenario"},
                "crossovers_rad_s": list(m.crossovers_rad_s), "phase_margins_deg": list(m.phase_margins_deg),
                "gain_margin_up_db": _num(m.gain_margin_up_db), "gain_margin_down_db": _num(m.gain_margin_down_db)}

    out = {"objective": r.objective, "feasible": r.feasible, "evaluations": r.evaluations,
           "warnings": design_warnings(before) + (notch.hints if notch is not None else []),
           "before": side(r.before, before), "after": side(r.after, after),
           "free": {f.key: {"value": float(x), "start": float(x0), "lo": f.lo, "hi": f.hi, "at_bound": ab or None}
                    for f, x, x0, ab in zip(r.free, r.x, r.x0, r.at_bound)},
           "crossovers_rad_s": list(loop_margins_of(after).crossovers_rad_s),
           "constraints": [_constraint_dict(c, r.after.metrics) for c in r.constraints],
           "failed": r.failed_constraints()}
    if notch is not None:
        zp = {"zeros_hz": [{"frequency_hz": f, "damping_ratio": z} for f, z in notch.zeros],
              "poles_hz": [{"frequency_hz": f, "damping_ratio": z} for f, z in notch.poles]}
        out["notch"] = {"family": notch.family, "stage": notch.stage, "band_hz": list(notch.band), **zp}
        out["stage"] = {**notch.stage, **zp}
    return out


def design_warnings(design: Design) -> list[str]:
    """What a reviewer must know about a tuning run's constraints."""
    if design.controller.sampling is not None:
        return [f"the controller is digital (T = {design.controller.sampling.sample_time:g} s): the loop constraints "
                "apply to the digital loop (Tustin controller, payload under the zero-order hold), the objective and "
                "the modes' damping to the continuous equivalent; check the z-domain roots with analyze (its sampled "
                "section)"]
    return []


def _num(x):
    x = float(x)
    return x if math.isfinite(x) else None


def _constraint_dict(c: Constraint, metrics: dict) -> dict:
    if c.name in ("stable_band", "spin_rate"):
        return {"constraint": c.describe()}
    v = metrics.get(c.name)
    value = None if v is None else _num(v[0])
    met = bool(margin_violation(c, v)[0] == 0) if v is not None else None
    return {"constraint": c.describe(), "name": c.name, "op": c.op, "limit": c.value, "value": value, "met": met}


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
