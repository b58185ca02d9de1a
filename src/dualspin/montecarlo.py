"""Monte Carlo over uncertain parameters: probability of instability, percentiles, worst cases.

Every number comes from the one results table (:mod:`dualspin.results`):
``p_unstable`` counts the net ``stable`` column, percentiles cover the loop-only
and the net time constants and damping ratios, and ``worst`` lists per mode the
:data:`N_WORST` least **net**-damped samples with their drawn parameters.

``dualspin montecarlo CONFIG --samples N --disperse KEY=normal(MEAN,SD)|uniform(LO,HI) --seed S``.

Samples are drawn per chunk from ``numpy.random.default_rng([seed, chunk index])``,
so a run is reproducible with its seed and chunk size (``--chunk``, reported
as ``chunk``) and identical on any number of threads or on a Dask cluster. **Non-physical draws** (a normal that reaches a negative inertia
or r >= 1) are redrawn: each dispersion is truncated to the physical region,
the number of redraws is reported per key (``rejected``), and a distribution
that is mostly non-physical (more than half of a chunk still invalid after
100 redraws) is an error naming the key.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from .params import design_parameters, make_batch, parameter_kind
from .config import Design
from .errors import ConfigError
from .parallel import ordered_map
from .results import evaluate_batch
from .sweep import CHUNK, evaluate
from .units import cli_quantity, shorten

PERCENTILES = (1, 5, 50, 95, 99)
N_WORST = 5


@dataclass(frozen=True)
class Dispersion:
    """One dispersed key: ``normal`` (a = mean, b = SD) or ``uniform`` (a = low, b = high), SI."""

    key: str
    dist: str
    a: float
    b: float
    unit: str | None = None      # the unit the command line gave (display only)

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        if self.dist == "normal":
            return rng.normal(self.a, self.b, n)
        return rng.uniform(self.a, self.b, n)

    def to_dict(self) -> dict:
        names = ("mean", "sd") if self.dist == "normal" else ("low", "high")
        return {"key": self.key, "distribution": self.dist, names[0]: self.a, names[1]: self.b}


_DISP = re.compile(r"^\s*([^=\s]+)\s*=\s*(normal|uniform)\s*\(([^,]+),([^)]+)\)\s*(.*?)\s*$")


def parse_disperse(design: Design, text: str, kinds: dict[str, str] | None = None) -> Dispersion:
    """Parse ``KEY=normal(MEAN,SD)`` or ``KEY=uniform(LO,HI)``; each argument may carry units,
    or one unit may follow the parentheses (``normal(30, 5) slug*ft**2``).

    ``kinds`` maps further keys (not parameters of the analysis: the time-domain Monte Carlo's
    ``initial.*``, ``motor.*``, ``sensor.*``, :mod:`dualspin.tdmc`) to their quantity kinds."""
    m = _DISP.match(text)
    if not m:
        raise ConfigError(f"--disperse {shorten(text)}: expected KEY=normal(MEAN,SD) or KEY=uniform(LO,HI)",
                          "--disperse")
    key, dist, a, b, unit = m.groups()
    kind = kinds[key] if kinds and key in kinds else parameter_kind(design, key)
    a, b = (f"{x.strip()} {unit}".strip() if unit else x.strip() for x in (a, b))
    x, y = cli_quantity(a, key, kind), cli_quantity(b, key, kind)
    if dist == "normal" and not y > 0:
        raise ConfigError(f"--disperse {shorten(text)}: the standard deviation must be positive", key)
    if dist == "uniform" and not x < y:
        raise ConfigError(f"--disperse {shorten(text)}: uniform(LO, HI) needs LO < HI", key)
    from .display import unit_as_written
    return Dispersion(key, dist, x, y, unit_as_written(a))


MAX_REDRAWS = 100


def draw(design: Design, disps: list[Dispersion], seed: int, index: int, n: int, check=None):
    """The physical samples of chunk ``index``: ``(values, rejected)`` (module docstring).

    ``values`` maps every dispersed key to its SI draws; the analysis keys are checked by
    :func:`~dualspin.params.make_batch`, the others by ``check(values) -> (valid mask, {key:
    count})`` when given. Non-physical draws are redrawn (all keys of that sample), counted per key
    in ``rejected``."""
    values, rejected, _ = _draw(design, disps, seed, index, n, check)
    return values, rejected


def _draw(design: Design, disps: list[Dispersion], seed: int, index: int, n: int, check=None):
    """:func:`draw`, and the :class:`~dualspin.core.charfn.Batch` of the analysis keys' final draws
    (None when the samples still invalid after the redraws were dropped)."""
    rng = np.random.default_rng([seed, index])
    values = {d.key: d.sample(rng, n) for d in disps}
    analysis = [d.key for d in disps if check is None or d.key in design_keys(design)]
    rejected: dict[str, int] = {}
    for _ in range(MAX_REDRAWS):
        b = make_batch(design, {k: values[k] for k in analysis}, n=n, collect_invalid=True)
        invalid = dict(b.invalid)
        valid = np.broadcast_to(b.valid, (n,)).copy()
        if check is not None:
            ok, counts = check(values, valid)
            valid &= ok
            for k, c in counts.items():
                invalid[k] = invalid.get(k, 0) + c
        bad = ~valid
        if not bad.any():
            break
        for k, c in invalid.items():
            rejected[k] = rejected.get(k, 0) + c
        for d in disps:
            values[d.key][bad] = d.sample(rng, int(bad.sum()))
    else:
        if bad.mean() > 0.5:
            key = max(invalid, key=invalid.get)
            raise ConfigError("the dispersion is mostly non-physical (more than half of the draws "
                              f"still invalid after {MAX_REDRAWS} redraws)", key)
        values = {k: v[valid] for k, v in values.items()}
        b = None
    return values, rejected, b


def design_keys(design: Design) -> set[str]:
    """The parameters of the analysis (:func:`~dualspin.params.design_parameters`, plus Ixz)."""
    keys = set(design_parameters(design))
    if design.vehicle.has_nutation:
        keys.add("vehicle.Ixz_payload")
    return keys


def _chunk(design: Design, disps: list[Dispersion], seed: int, index: int, n: int, exact: bool):
    values, rejected, b = _draw(design, disps, seed, index, n)
    cols = evaluate_batch(b, exact)[0] if b is not None and values else evaluate(design, values, exact)
    return values, cols, rejected


@dataclass
class MonteCarloResult:
    samples: int
    seed: int
    exact: bool
    chunk: int
    dispersions: list[Dispersion]
    p_unstable: dict
    percentiles: dict
    worst: dict
    rejected: dict
    percentile_method: str = "exact"

    def to_dict(self) -> dict:
        return {"samples": self.samples, "seed": self.seed, "chunk": self.chunk, "exact": self.exact,
                "dispersions": [d.to_dict() for d in self.dispersions],
                "p_unstable": self.p_unstable, "percentiles": self.percentiles,
                "percentile_method": self.percentile_method,
                "worst": self.worst, "rejected": self.rejected,
                "truncation": "non-physical draws are redrawn (truncated distributions)"}


class Percentiles:
    """Streaming percentiles of one column: exact (``numpy.percentile``, linear interpolation) while at
    most :data:`EXACT_SAMPLES` finite values have been fed, then a deterministic relative-error sketch.

    The sketch is DDSketch's (Masson, Rim & Lee, "DDSketch: a fast and fully-mergeable quantile sketch
    with relative-error guarantees", VLDB 2019): each value x goes to the bucket
    ceil(log_gamma |x|) of its sign, gamma = (1 + a)/(1 - a), and a quantile is the bucket's
    representative 2 gamma^i/(gamma + 1), within relative error a = :data:`SKETCH_ACCURACY` of the
    value of the exact order statistic at the nearest-rank position q (n - 1) (zero and values below
    1e-300 in magnitude are counted exactly). Buckets are counts, so the result does not depend on the
    order of the chunks or on the workers, and memory is bounded by the number of buckets a range
    needs (about 1.2e5 per decade pair at a = 1e-4, whatever the sample count).
    """

    def __init__(self):
        self.n = 0
        self._raw: list[np.ndarray] | None = []
        self._pos = _Buckets()
        self._neg = _Buckets()
        self._zero = 0

    def feed(self, v: np.ndarray) -> None:
        v = np.asarray(v, float)
        v = v[np.isfinite(v)]
        self.n += v.size
        if self._raw is not None:
            self._raw.append(v)
            if self.n <= EXACT_SAMPLES:
                return
            v = np.concatenate(self._raw)          # too many to keep: from here on, the sketch
            self._raw = None
        self._add(v)

    def _add(self, v: np.ndarray) -> None:
        """Count the finite values ``v`` into the sketch's buckets."""
        pos, neg = v[v >= 1e-300], -v[v <= -1e-300]
        self._zero += v.size - pos.size - neg.size
        for store, part in ((self._pos, pos), (self._neg, neg)):
            if part.size:
                k = np.log(part)
                k /= _LOG_GAMMA
                np.ceil(k, out=k)
                store.add(k.astype(np.int64))

    @property
    def method(self) -> str:
        return "exact" if self._raw is not None else f"sketch (relative accuracy {SKETCH_ACCURACY:g})"

    def get(self, q: float) -> float | None:
        """The ``q``-th percentile (0-100), None without a finite value."""
        if self.n == 0:
            return None
        if self._raw is not None:
            return float(np.percentile(np.concatenate(self._raw), q))
        rank = int(round(q / 100 * (self.n - 1)))
        neg, pos = self._neg, self._pos                       # most negative first, then zero, then positive
        keys = np.concatenate([neg.keys[::-1], [0], pos.keys])
        counts = np.concatenate([neg.counts[::-1], [self._zero], pos.counts])
        i = int(np.searchsorted(np.cumsum(counts), rank, side="right"))
        if i == keys.size:
            return float("nan")  # pragma: no cover - the counts add up to n
        sign = -1.0 if i < neg.keys.size else 0.0 if i == neg.keys.size else 1.0
        return sign * 2 * _GAMMA ** int(keys[i]) / (_GAMMA + 1)   # bucket k holds gamma^(k-1) < |x| <= gamma^k


class _Buckets:
    """The sketch's buckets of one sign: their keys (sorted, distinct) and counts, as arrays."""

    def __init__(self):
        self.keys = np.zeros(0, np.int64)
        self.counts = np.zeros(0, np.int64)

    def add(self, k: np.ndarray) -> None:
        """Count the bucket keys ``k`` (int64, any order)."""
        lo = int(k.min())
        span = int(k.max()) - lo + 1
        if span <= 4 * k.size:
            c = np.bincount(k - lo, minlength=span)
            new = np.flatnonzero(c)
            new_keys, new_counts = new + lo, c[new]
        else:
            new_keys, new_counts = np.unique(k, return_counts=True)
        at = np.searchsorted(self.keys, new_keys)
        hit = at < self.keys.size
        hit[hit] = self.keys[at[hit]] == new_keys[hit]
        self.counts[at[hit]] += new_counts[hit]
        if not hit.all():
            miss = ~hit
            self.keys = np.insert(self.keys, at[miss], new_keys[miss])
            self.counts = np.insert(self.counts, at[miss], new_counts[miss])


EXACT_SAMPLES = 10**6        # percentiles are exact up to this many samples, from a sketch beyond
SKETCH_ACCURACY = 1e-4       # relative accuracy of the sketch's percentiles
_GAMMA = (1 + SKETCH_ACCURACY) / (1 - SKETCH_ACCURACY)
_LOG_GAMMA = float(np.log(_GAMMA))


class _Worst:
    """The :data:`N_WORST` least net-damped samples of one mode, kept across chunks."""

    def __init__(self):
        self.rows: list[tuple] = []        # (net damping, index, loop damping, {key: value})

    def feed(self, offset: int, net, loop, values: dict) -> None:
        net = np.where(np.isfinite(net), net, np.inf)
        for i in _smallest(net, N_WORST):
            self.rows.append((float(net[i]), offset + int(i), float(loop[i]),
                              {k: float(v[i]) for k, v in values.items()}))
        self.rows = sorted(self.rows, key=lambda r: (r[0], r[1]))[:N_WORST]


def _smallest(x: np.ndarray, k: int) -> np.ndarray:
    """Indices of the ``k`` smallest values of ``x`` (no NaN), ties by index: as
    ``numpy.argsort(x, kind="stable")[:k]``, sorting only the candidates at or below the k-th value."""
    if x.size <= k:
        return np.argsort(x, kind="stable")
    cand = np.flatnonzero(x <= np.partition(x, k - 1)[k - 1])
    return cand[np.argsort(x[cand], kind="stable")[:k]]


def _metric_columns(cols: dict, exact: bool) -> list[str]:
    """Columns summarised by percentiles: loop-only and net time constants and damping ratios."""
    kind = "exact" if exact else "closed_form"
    suffix = (f"tau_{kind}_s", f"damping_ratio_{kind}", f"tau_net_{kind}_s", f"damping_ratio_net_{kind}")
    return [k for k in cols if k.endswith(suffix)]


class Summary:
    """What a Monte Carlo run keeps while the chunks stream past: percentiles of the analysis's time
    constants and damping ratios (and of any further ``metrics``), the stability counts, the
    :data:`N_WORST` least net-damped samples per mode, the redraw counts. Nothing per sample."""

    def __init__(self, exact: bool, metrics: tuple[str, ...] = ()):
        self.exact, self.metrics = exact, tuple(metrics)
        self.kind = "exact" if exact else "closed_form"
        self.pct: dict[str, Percentiles] = {}
        self.counts: dict[str, list[int]] = {}        # mode -> [stable, total]
        self.worst: dict[str, _Worst] = {}
        self.rejected: dict[str, int] = {}
        self.n = 0

    def feed(self, values: dict, cols: dict, rejected: dict) -> None:
        """One chunk: its drawn ``values``, result columns ``cols`` and redraw counts."""
        for k, v in rejected.items():
            self.rejected[k] = self.rejected.get(k, 0) + v
        for k in _metric_columns(cols, self.exact) + [m for m in self.metrics if m in cols]:
            self.pct.setdefault(k, Percentiles()).feed(cols[k])
        kind = self.kind
        for k in cols:
            if k.endswith(".stable"):
                mode, st = k[:-7], np.asarray(cols[k], bool)
                c = self.counts.setdefault(mode, [0, 0])
                c[0] += int(st.sum())
                c[1] += st.size
                self.worst.setdefault(mode, _Worst()).feed(self.n, cols[f"{mode}.damping_ratio_net_{kind}"],
                                                           cols[f"{mode}.damping_ratio_{kind}"], values)
        self.n += len(next(iter(values.values())))

    def result(self, seed: int, chunk: int, disps: list[Dispersion]) -> MonteCarloResult:
        kind = self.kind
        p_unstable = {k: float(1.0 - c[0] / c[1]) for k, c in self.counts.items()}
        percentiles = {k: {str(p): q.get(p) for p in PERCENTILES} for k, q in self.pct.items()}
        method = next(iter(self.pct.values())).method if self.pct else "exact"
        worst_out = {m: [{"index": i, f"damping_ratio_net_{kind}": net, f"damping_ratio_{kind}": loop, **vals}
                         for net, i, loop, vals in w.rows] for m, w in self.worst.items()}
        return MonteCarloResult(self.n, seed, self.exact, chunk, disps, p_unstable, percentiles, worst_out,
                                self.rejected, method)


def check_dispersions(disps: list[Dispersion], samples: int) -> None:
    """At least one sample, each key dispersed once."""
    if samples < 1:
        raise ConfigError(f"--samples must be at least 1, got {samples}", "--samples")
    if len({d.key for d in disps}) != len(disps):
        raise ConfigError("the same key is dispersed twice", "--disperse")


def run(design: Design, disps: list[Dispersion], samples: int, seed: int, exact: bool = True,
        chunk: int = CHUNK, workers: int | None = None, client=None, progress=None,
        sink=None) -> MonteCarloResult:
    """Draw ``samples`` designs, analyse each, and summarise (see module docstring).

    ``sink(i0, values, columns)``, when given, is called for every chunk in sample order as it is
    summarised: the per-sample rows, ``values`` the drawn parameters (key -> SI array) and
    ``columns`` the result columns of samples ``i0, i0 + 1, ...`` (the indices of ``worst``)."""
    check_dispersions(disps, samples)
    tasks = ((design, disps, seed, i, min(chunk, samples - i * chunk), exact)
             for i in range((samples + chunk - 1) // chunk))             # lazily: any number of chunks
    results = ordered_map(_chunk, tasks, workers, client, progress, size=lambda t: t[4])
    summary = Summary(exact)
    for values, cols, rej in results:        # streamed: nothing per sample is kept beyond a chunk
        if sink is not None:
            sink(summary.n, values, cols)
        summary.feed(values, cols, rej)
    return summary.result(seed, chunk, disps)
