"""Sweeps over any configuration parameter: full grids, chunked, vectorised, in parallel.

``dualspin sweep CONFIG --vary KEY=START:STOP:N [...]`` evaluates every grid
point with the closed forms (always) and the exact roots (``--exact``), in
chunks of :data:`CHUNK` points so memory stays bounded whatever the grid
size, on a thread pool (numpy releases the GIL) or a Dask cluster
(:mod:`dualspin.distributed`). The **first** varied key varies fastest, so a
chunk holds whole runs along it and stability boundaries (sign changes of a
damping ratio along the first key) are found while streaming.

Result columns are those of the one results table (:mod:`dualspin.results`), named
as in ``analyze --json`` and flattened with dots (``nutation.tau_exact_s``,
``flex_modes.0.damping_ratio_net_exact``); boundaries are found for the loop-only
and the net damping columns.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np

from .params import make_batch, parameter_kind
from .results import evaluate_batch, stability_columns
from .config import Design
from .errors import ConfigError
from .parallel import CHUNK, ordered_map
from .units import cli_quantity, shorten


class Axis:
    """One varied key and its SI grid values (Hz for ``frequency`` keys): given explicitly
    (``values``), or a linear / logarithmic grid of ``n`` points from ``lo`` to ``hi`` generated on
    demand (:meth:`at`), so an axis of 10^9 points takes no memory until a chunk asks for its values."""

    def __init__(self, key: str, kind: str, values=None, *, lo: float | None = None, hi: float | None = None,
                 n: int | None = None, log: bool = False, unit: str | None = None):
        self.key, self.kind = key, kind
        self.unit = unit               # the unit the command line gave START in (display only), None: a bare number
        self._values = None if values is None else np.asarray(values, float)
        self.lo, self.hi, self.log = lo, hi, log
        self._n = self._values.size if self._values is not None else int(n)

    @property
    def n(self) -> int:
        return self._n

    def at(self, idx) -> np.ndarray:
        """The values at grid indices ``idx`` (as ``numpy.linspace`` / a geometric grid; the end points
        exact)."""
        idx = np.asarray(idx)
        if self._values is not None:
            return self._values[idx]
        if idx.ndim == 0:
            return self.at(idx[None])[0]
        if self.log:
            a, b = math.log(self.lo), math.log(self.hi)
            out = np.multiply(idx, (b - a) / (self._n - 1), dtype=float)
            out += a
            np.exp(out, out=out)
        else:
            out = np.multiply(idx, (self.hi - self.lo) / (self._n - 1), dtype=float)
            out += self.lo
        out[idx == 0] = self.lo
        out[idx == self._n - 1] = self.hi
        return out

    @property
    def values(self) -> np.ndarray:
        """Every value of the axis (built here for a generated grid: for sweeps held in memory)."""
        return self._values if self._values is not None else self.at(np.arange(self._n))

    def __repr__(self) -> str:
        return f"Axis({self.key!r}, {self.n} points)"


MAX_AXIS_POINTS = 10**15     # most points of one --vary axis (generated lazily; the grid's flat index is int64)
MAX_GRID_POINTS = 2**62
_VARY = re.compile(r"^\s*([^=\s]+)\s*=\s*([^:]+):([^:]+):([^:]+?)(?::(lin|log))?\s*$")


def parse_vary(design: Design, text: str) -> Axis:
    """Parse ``KEY=START:STOP:N[:log]`` (START/STOP with units) into an :class:`Axis`."""
    m = _VARY.match(text)
    if not m:
        raise ConfigError(f"--vary {shorten(text)}: expected KEY=START:STOP:N (e.g. vehicle.spin_rate=20rpm:120rpm:101)",
                          "--vary")
    key, a, b, n, spacing = m.groups()
    kind = parameter_kind(design, key)
    lo, hi = cli_quantity(a.strip(), key, kind), cli_quantity(b.strip(), key, kind)
    try:
        n = int(n)
    except ValueError:
        raise ConfigError(f"--vary {shorten(text)}: N must be an integer, got {n!r}", key) from None
    if n < 2:
        raise ConfigError(f"--vary {shorten(text)}: N must be at least 2, got {n}", key)
    if n > MAX_AXIS_POINTS:
        raise ConfigError(f"--vary {shorten(text)}: N must be at most {MAX_AXIS_POINTS} points per axis, "
                          f"got {n}", key)
    if spacing == "log" and (lo <= 0 or hi <= 0):
        raise ConfigError(f"--vary {shorten(text)}: log spacing needs positive START and STOP", key)
    from .display import unit_as_written
    return Axis(key, kind, lo=lo, hi=hi, n=n, log=spacing == "log", unit=unit_as_written(a.strip()))


def evaluate(design: Design, values: dict, exact: bool = False, n: int | None = None,
             collect_invalid: bool = False) -> dict[str, np.ndarray]:
    """Result columns for the design points ``values`` (key -> SI array); ``exact`` adds the roots."""
    b = make_batch(design, values, n, collect_invalid=collect_invalid)
    out, _ = evaluate_batch(b, exact)
    if collect_invalid:
        out["valid"] = b.valid
    return out


@dataclass
class BoundaryFinder:
    """Streams chunks of a grid (first axis fastest) and interpolates zero crossings along axis 0."""

    axes: list[Axis]
    found: list = field(default_factory=list)
    _prev: tuple | None = None     # (flat index, {column: value}) of the last row seen

    def feed(self, i0: int, columns: dict) -> None:
        cols = stability_columns(columns)
        m = len(next(iter(columns.values())))
        joined = self._prev is not None and self._prev[0] == i0 - 1
        for c in cols:
            y = np.asarray(columns[c], float)
            if joined:
                self._cross(c, i0 - 1, np.float64(self._prev[1][c]), y[0])
            pos, neg = y > 0, y < 0
            for k in np.flatnonzero((pos[:-1] & neg[1:]) | (neg[:-1] & pos[1:])):
                self._cross(c, i0 + k, y[k], y[k + 1])
        self._prev = (i0 + m - 1, {c: float(np.asarray(columns[c], float)[-1]) for c in cols})

    def _cross(self, c: str, i, a, b) -> None:
        """Record the zero crossing of column ``c`` between flat indices ``i`` and ``i + 1`` (values
        ``a``, ``b`` of opposite signs) when both are finite and in the same run along axis 0."""
        n0 = self.axes[0].n
        if i % n0 == n0 - 1 or not (np.isfinite(a) and np.isfinite(b) and np.sign(a) * np.sign(b) < 0):
            return
        x = self.axes[0].at
        j = i % n0
        x0, x1 = float(x(j)), float(x(j + 1))
        xc = x0 + (x1 - x0) * a / (a - b)
        at = {}
        rest = i // n0
        for ax in self.axes[1:]:
            at[ax.key] = float(ax.at(rest % ax.n))
            rest //= ax.n
        self.found.append({"key": self.axes[0].key, "result": c, "crossing": float(xc),
                           "direction": "stabilizing" if b > a else "destabilizing", "at": at})


def grid_values(axes: list[Axis], i0: int, i1: int) -> dict[str, np.ndarray]:
    """SI values of the varied keys at flat grid indices i0..i1 (first axis fastest)."""
    shape = tuple(a.n for a in axes)
    sub = np.unravel_index(np.arange(i0, i1), shape, order="F")
    return {a.key: a.at(s) for a, s in zip(axes, sub)}


def _chunk_task(design, axes, i0, i1, exact):
    values = grid_values(axes, i0, i1)
    return i0, values, evaluate(design, values, exact)


def check_corners(design: Design, axes: list[Axis]) -> None:
    """Fail fast on a non-physical grid: every validity condition is monotone or convex in each
    key, so the grid's corners are its extreme points."""
    corners = np.array(np.meshgrid(*[[0, a.n - 1] for a in axes], indexing="ij")).reshape(len(axes), -1)
    try:
        make_batch(design, {a.key: a.at(c) for a, c in zip(axes, corners)})
    except ConfigError as e:
        msg = e.message                                   # "message (at k of N points)"
        if msg.endswith(" points)") and " (at " in msg:
            msg = msg.rsplit(" (at ", 1)[0] + " at a corner of the grid"
        raise ConfigError(msg, e.key) from None


def run(design: Design, axes: list[Axis], exact: bool = False, chunk: int = CHUNK,
        workers: int | None = None, client=None, progress=None):
    """Yield ``(i0, values, columns)`` per chunk, in grid order.

    Work runs on a thread pool of ``workers`` (default: the machine's cores) or
    on a Dask ``client``; at most two chunks per worker are in flight, so
    memory stays bounded.
    """
    if len({a.key for a in axes}) != len(axes):
        raise ConfigError("the same key is varied twice", "--vary")
    total = math.prod(a.n for a in axes)
    if total > MAX_GRID_POINTS:
        raise ConfigError(f"the grid has {total:.3g} points, more than {MAX_GRID_POINTS:.3g}", "--vary")
    check_corners(design, axes)
    tasks = ((design, axes, i, min(i + chunk, total), exact) for i in range(0, total, chunk))   # lazily
    yield from ordered_map(_chunk_task, tasks, workers, client, progress, size=lambda t: t[3] - t[2])


@dataclass
class Summary:
    """Streaming min/max/unstable counts of the result columns."""

    n: int = 0
    lo: dict = field(default_factory=dict)
    hi: dict = field(default_factory=dict)
    unstable: dict = field(default_factory=dict)

    def feed(self, columns: dict) -> None:
        m = len(next(iter(columns.values())))
        self.n += m
        for k, v in columns.items():
            v = np.asarray(v)
            if k.endswith(".stable"):
                mode = k[: -len(".stable")]
                self.unstable[mode] = self.unstable.get(mode, 0) + v.size - int(np.count_nonzero(v))
            elif v.dtype.kind == "f" and v.size:
                lo, hi = _finite_range(v)
                if lo is not None:
                    self.lo[k] = min(self.lo.get(k, math.inf), lo)
                    self.hi[k] = max(self.hi.get(k, -math.inf), hi)

    def to_dict(self) -> dict:
        return {"points": self.n, "unstable_points": self.unstable,
                "ranges": {k: [self.lo[k], self.hi[k]] for k in self.lo}}


def _finite_range(v: np.ndarray) -> tuple:
    """(min, max) of the finite values of the 1-d float array ``v`` as floats, (None, None) without
    any: by the plain reductions when every value is finite (min and max then finite, the array
    contiguous or constant)."""
    lo, hi = v.min(), v.max()
    if not (math.isfinite(lo) and math.isfinite(hi) and (v.flags.c_contiguous or v.strides == (0,))):
        fin = v[np.isfinite(v)]
        if not fin.size:
            return None, None
        lo, hi = fin.min(), fin.max()
    return float(lo), float(hi)


@dataclass
class SweepResult:
    """A sweep held in memory: grid axes, every result column, the boundaries found."""

    axes: list[Axis]
    columns: dict
    boundaries: list
    exact: bool

    @property
    def keys(self) -> list[str]:
        return [a.key for a in self.axes]

    def to_dict(self) -> dict:
        """``{"keys": [...], "points": [...], "boundaries": [...]}`` of ``docs/reference.md``."""
        names = list(self.columns)
        cols = [np.asarray(self.columns[k]) for k in names]
        conv = [(lambda x: bool(x)) if c.dtype == bool else (lambda x: int(x)) if c.dtype.kind in "iu"
                else float for c in cols]
        points = [{k: f(v) for k, f, v in zip(names, conv, row)} for row in zip(*[c.tolist() for c in cols])]
        return {"keys": self.keys, "grid_order": "first key varies fastest", "exact": self.exact,
                "points": points, "boundaries": self.boundaries}


def sweep(design: Design, axes: list[Axis], exact: bool = False, **kw) -> SweepResult:
    """Run a sweep and keep every point in memory (see :func:`run` for streaming)."""
    bf = BoundaryFinder(axes)
    parts = []
    for i0, values, cols in run(design, axes, exact, **kw):
        bf.feed(i0, cols)
        parts.append({**values, **cols})
    columns = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    return SweepResult(axes, columns, bf.found, exact)
