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

from .params import make_batch, parameter_kind
from .config import Design
from .errors import ConfigError
from .parallel import ordered_map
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

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        if self.dist == "normal":
            return rng.normal(self.a, self.b, n)
        return rng.uniform(self.a, self.b, n)

    def to_dict(self) -> dict:
        names = ("mean", "sd") if self.dist == "normal" else ("low", "high")
        return {"key": self.key, "distribution": self.dist, names[0]: self.a, names[1]: self.b}


_DISP = re.compile(r"^\s*([^=\s]+)\s*=\s*(normal|uniform)\s*\(([^,]+),([^)]+)\)\s*(.*?)\s*$")


def parse_disperse(design: Design, text: str) -> Dispersion:
    """Parse ``KEY=normal(MEAN,SD)`` or ``KEY=uniform(LO,HI)``; each argument may carry units,
    or one unit may follow the parentheses (``normal(30, 5) slug*ft**2``)."""
    m = _DISP.match(text)
    if not m:
        raise ConfigError(f"--disperse {shorten(text)}: expected KEY=normal(MEAN,SD) or KEY=uniform(LO,HI)",
                          "--disperse")
    key, dist, a, b, unit = m.groups()
    kind = parameter_kind(design, key)
    a, b = (f"{x.strip()} {unit}".strip() if unit else x.strip() for x in (a, b))
    x, y = cli_quantity(a, key, kind), cli_quantity(b, key, kind)
    if dist == "normal" and not y > 0:
        raise ConfigError(f"--disperse {shorten(text)}: the standard deviation must be positive", key)
    if dist == "uniform" and not x < y:
        raise ConfigError(f"--disperse {shorten(text)}: uniform(LO, HI) needs LO < HI", key)
    return Dispersion(key, dist, x, y)


def _chunk(design: Design, disps: list[Dispersion], seed: int, index: int, n: int, exact: bool):
    rng = np.random.default_rng([seed, index])
    values = {d.key: d.sample(rng, n) for d in disps}
    rejected: dict[str, int] = {}
    for _ in range(100):
        b = make_batch(design, values, collect_invalid=True)
        bad = ~b.valid
        if not bad.any():
            break
        for k, c in b.invalid.items():
            rejected[k] = rejected.get(k, 0) + c
        for d in disps:
            values[d.key][bad] = d.sample(rng, int(bad.sum()))
    else:
        if (~b.valid).mean() > 0.5:
            key = max(b.invalid, key=b.invalid.get)
            raise ConfigError("the dispersion is mostly non-physical (more than half of the draws "
                              "still invalid after 100 redraws)", key)
        keep = b.valid
        values = {k: v[keep] for k, v in values.items()}
    return values, evaluate(design, values, exact), rejected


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

    def to_dict(self) -> dict:
        return {"samples": self.samples, "seed": self.seed, "chunk": self.chunk, "exact": self.exact,
                "dispersions": [d.to_dict() for d in self.dispersions],
                "p_unstable": self.p_unstable, "percentiles": self.percentiles,
                "worst": self.worst, "rejected": self.rejected,
                "truncation": "non-physical draws are redrawn (truncated distributions)"}


def _metric_columns(cols: dict, exact: bool) -> list[str]:
    """Columns summarised by percentiles: loop-only and net time constants and damping ratios."""
    kind = "exact" if exact else "closed_form"
    suffix = (f"tau_{kind}_s", f"damping_ratio_{kind}", f"tau_net_{kind}_s", f"damping_ratio_net_{kind}")
    return [k for k in cols if k.endswith(suffix)]


def run(design: Design, disps: list[Dispersion], samples: int, seed: int, exact: bool = True,
        chunk: int = CHUNK, workers: int | None = None, client=None, progress=None) -> MonteCarloResult:
    """Draw ``samples`` designs, analyse each, and summarise (see module docstring)."""
    if samples < 1:
        raise ConfigError(f"--samples must be at least 1, got {samples}", "--samples")
    if len({d.key for d in disps}) != len(disps):
        raise ConfigError("the same key is dispersed twice", "--disperse")
    tasks = [(design, disps, seed, i, min(chunk, samples - i * chunk), exact)
             for i in range((samples + chunk - 1) // chunk)]
    results = ordered_map(_chunk, tasks, workers, client, progress, size=lambda t: t[4])
    keep_vals, keep_cols, stable, rejected = {}, {}, {}, {}
    for values, cols, rej in results:
        for k, v in rej.items():
            rejected[k] = rejected.get(k, 0) + v
        for k, v in values.items():
            keep_vals.setdefault(k, []).append(v)
        for k in _metric_columns(cols, exact):
            keep_cols.setdefault(k, []).append(cols[k])
        for k in cols:
            if k.endswith(".stable"):
                stable.setdefault(k[:-7], []).append(cols[k])
    vals = {k: np.concatenate(v) for k, v in keep_vals.items()}
    metrics = {k: np.concatenate(v) for k, v in keep_cols.items()}
    p_unstable = {k: float(1.0 - np.concatenate(v).astype(bool).mean()) for k, v in stable.items()}
    pct = {}
    for k, v in metrics.items():
        fin = v[np.isfinite(v)]
        pct[k] = {str(p): (float(np.percentile(fin, p)) if fin.size else None) for p in PERCENTILES}
    worst = {}
    kind = "exact" if exact else "closed_form"
    for mode in stable:
        net = metrics[f"{mode}.damping_ratio_net_{kind}"]          # ranked by net damping (the verdict's)
        loop = metrics[f"{mode}.damping_ratio_{kind}"]
        order = np.argsort(np.where(np.isfinite(net), net, np.inf), kind="stable")[:N_WORST]
        worst[mode] = [{"index": int(i), f"damping_ratio_net_{kind}": float(net[i]),
                        f"damping_ratio_{kind}": float(loop[i]),
                        **{key: float(x[i]) for key, x in vals.items()}} for i in order]
    return MonteCarloResult(int(next(iter(metrics.values())).size) if metrics else 0, seed, exact, chunk, disps,
                            p_unstable, pct, worst, rejected)
