"""The streaming summaries give the same bits as their plain definitions.

Each reference below is the direct numpy (or Python) statement of what the streamed version
computes: the sweep's ranges, unstable counts and boundaries, the generated axes, the loop phase, the
Monte Carlo's least-damped samples and percentile sketch. The streamed versions take shortcuts
(reductions without masks, sign changes found on the few candidates, sorted bucket arrays); these
tests feed both the same awkward data (NaN, +-inf, +-0, ties, chunk joins, wide ranges) and compare
exactly.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import dualspin
from dualspin import montecarlo as mc
from dualspin import sweep as sw
from dualspin.core.closedform import loop_phase


def _awkward(rng, n, zeros=True):
    """Values of both signs over many decades, with NaN, +-inf and (``zeros``) +-0 sprinkled in."""
    x = rng.choice([-1.0, 1.0], n) * 10.0 ** rng.uniform(-5, 5, n)
    k = rng.integers(0, n, max(n // 50, 1))
    x[k] = rng.choice([np.nan, np.inf, -np.inf] + ([0.0, -0.0] if zeros else []), k.size)
    return x


def _ref_ranges(chunks):
    lo, hi = {}, {}
    for v in chunks:
        fin = v[np.isfinite(v)]
        if fin.size:
            lo["c"] = min(lo.get("c", math.inf), float(fin.min()))
            hi["c"] = max(hi.get("c", -math.inf), float(fin.max()))
    return lo, hi


@pytest.mark.parametrize("kind", ["awkward", "finite", "nan", "constant", "strided"])
def test_summary_ranges_and_counts(kind):
    rng = np.random.default_rng(1)
    chunks = []
    for m in (1, 7, 1000, 4096):
        if kind == "awkward":
            v = _awkward(rng, m)
        elif kind == "finite":
            v = rng.normal(size=m)
        elif kind == "nan":
            v = np.full(m, np.nan)
        elif kind == "constant":
            v = np.broadcast_to(rng.normal(), (m,))
        else:
            z = np.empty(m, complex)
            z.real, z.imag = rng.normal(size=m), _awkward(rng, m)
            v = z.imag
        chunks.append(v)
    s = sw.Summary()
    stable = []
    for v in chunks:
        st = rng.random(v.size) < 0.7
        stable.append(st)
        s.feed({"c": v, "nutation.stable": st})
    lo, hi = _ref_ranges(chunks)
    assert s.lo == lo and s.hi == hi
    assert {k: np.signbit(v) for k, v in s.lo.items()} == {k: np.signbit(v) for k, v in lo.items()}
    assert s.unstable == {"nutation": int(sum((~x).sum() for x in stable))}
    assert s.n == sum(v.size for v in chunks)


def _ref_boundaries(axes, chunks):
    """The boundary finder's definition: every sign change of a finite pair along axis 0."""
    found, n0, x = [], axes[0].n, axes[0].at
    cols = sorted({c for _, ch in chunks for c in ch})
    flat = {c: np.concatenate([ch[c] for _, ch in chunks]) for c in cols}
    i0 = chunks[0][0]
    for c in cols:
        y = flat[c]
        a, b = y[:-1], y[1:]
        ia = np.arange(i0, i0 + y.size - 1)
        with np.errstate(invalid="ignore"):
            cross = ((ia % n0) != n0 - 1) & np.isfinite(a) & np.isfinite(b) & (np.sign(a) * np.sign(b) < 0)
        for k in np.nonzero(cross)[0]:
            j = ia[k] % n0
            x0, x1 = float(x(j)), float(x(j + 1))
            at, rest = {}, ia[k] // n0
            for ax in axes[1:]:
                at[ax.key] = float(ax.at(rest % ax.n))
                rest //= ax.n
            found.append({"key": axes[0].key, "result": c, "crossing": float(x0 + (x1 - x0) * a[k] / (a[k] - b[k])),
                          "direction": "stabilizing" if b[k] > a[k] else "destabilizing", "at": at})
    return found


@pytest.mark.parametrize("chunk", [1, 2, 5, 64, 1000])
def test_boundaries_match_their_definition(chunk):
    d = dualspin.load_example("paper_despin")
    axes = [sw.parse_vary(d, "vehicle.spin_rate=20rpm:120rpm:7:log"),
            sw.parse_vary(d, "vehicle.Ixz_payload=5slug*ft**2:50slug*ft**2:4"),
            sw.parse_vary(d, "controller.gain=0.1:2:3")]
    total = 7 * 4 * 3
    rng = np.random.default_rng(chunk)
    names = ["nutation.damping_ratio_exact", "nutation.damping_ratio_net_closed_form"]
    data = {c: _awkward(rng, total) for c in names}
    data[names[1]][::5] = 0.0
    chunks = [(i, {c: data[c][i:i + chunk] for c in names}) for i in range(0, total, chunk)]
    bf = sw.BoundaryFinder(axes)
    for i0, cols in chunks:
        bf.feed(i0, cols)
    ref = _ref_boundaries(axes, chunks)
    key = lambda f: (f["result"], f["crossing"], f["direction"], tuple(f["at"].items()))  # noqa: E731
    assert sorted(map(key, bf.found)) == sorted(map(key, ref)) and len(ref) > 5
    for c in names:                       # per column, in grid order
        assert [f for f in bf.found if f["result"] == c] == [f for f in ref if f["result"] == c]


@pytest.mark.parametrize("log", [False, True])
def test_axis_values_are_the_endpoint_exact_formula(log):
    d = dualspin.load_example("paper_despin")
    ax = sw.parse_vary(d, "vehicle.spin_rate=20rpm:120rpm:1001" + (":log" if log else ""))
    idx = np.arange(1001)
    if log:
        a, b = math.log(ax.lo), math.log(ax.hi)
        ref = np.exp(a + idx * ((b - a) / 1000))
    else:
        ref = ax.lo + idx * ((ax.hi - ax.lo) / 1000)
    ref = np.where(idx == 1000, ax.hi, np.where(idx == 0, ax.lo, ref))
    assert np.array_equal(ax.at(idx), ref)
    assert np.array_equal(ax.at(idx[::-7]), ref[::-7])
    assert all(float(ax.at(i)) == ref[i] for i in (0, 1, 500, 999, 1000))
    assert all(float(ax.at(np.int64(i))) == ref[i] for i in (0, 3, 1000))


def test_phase_is_angle_mod_two_pi():
    rng = np.random.default_rng(2)
    H = (rng.normal(size=10000) + 1j * rng.normal(size=10000)) * 10.0 ** rng.uniform(-300, 300, 10000)
    H[:8] = [0, -0.0, complex(0, -0.0), complex(-0.0, -0.0), complex(-1, -0.0), complex(1, -1e-300),
             complex(np.nan, 1), complex(-1, 1e-320)]
    assert np.array_equal(loop_phase(H).view(np.int64), np.mod(np.angle(H), 2 * np.pi).view(np.int64))


@pytest.mark.parametrize("n", [1, 4, 5, 6, 50, 5000])
def test_least_damped_samples_are_the_stable_sort_prefix(n):
    rng = np.random.default_rng(n)
    x = rng.integers(-3, 4, n).astype(float)          # many ties
    x[rng.integers(0, n, n // 3)] = np.inf
    x[rng.integers(0, n, n // 7)] = -0.0
    assert np.array_equal(mc._smallest(x, mc.N_WORST), np.argsort(x, kind="stable")[:mc.N_WORST])
    y = rng.normal(size=n)
    assert np.array_equal(mc._smallest(y, mc.N_WORST), np.argsort(y, kind="stable")[:mc.N_WORST])


class _RefSketch:
    """The percentile sketch as dictionaries of bucket counts (the definition in mc.Percentiles)."""

    def __init__(self):
        self.pos, self.neg, self.zero, self.n = {}, {}, 0, 0

    def add(self, v):
        tiny = np.abs(v) < 1e-300
        self.zero += int(tiny.sum())
        self.n += v.size
        for store, part in ((self.pos, v[(v > 0) & ~tiny]), (self.neg, -v[(v < 0) & ~tiny])):
            if part.size:
                keys, counts = np.unique(np.ceil(np.log(part) / mc._LOG_GAMMA).astype(np.int64), return_counts=True)
                for k, c in zip(keys.tolist(), counts.tolist()):
                    store[k] = store.get(k, 0) + c

    def get(self, q):
        rank = int(round(q / 100 * (self.n - 1)))
        buckets = [(k, c, -1.0) for k, c in sorted(self.neg.items(), reverse=True)] + [(0, self.zero, 0.0)] + \
                  [(k, c, 1.0) for k, c in sorted(self.pos.items())]
        seen = 0
        for k, c, sign in buckets:
            seen += c
            if seen > rank:
                return sign * 2 * mc._GAMMA ** k / (mc._GAMMA + 1)
        return float("nan")


@pytest.mark.parametrize("spread", [0.01, 3.0, 600.0])
def test_percentile_sketch_matches_bucket_dictionaries(spread, monkeypatch):
    monkeypatch.setattr(mc, "EXACT_SAMPLES", 100)
    rng = np.random.default_rng(3)
    p, ref = mc.Percentiles(), _RefSketch()
    for m in (60, 60, 1, 3000, 20000):
        v = rng.choice([-1.0, 1.0, 1.0], m) * 10.0 ** np.clip(rng.normal(0, spread, m), -300, 300)
        v[rng.integers(0, m, max(m // 40, 1))] = rng.choice([0.0, -0.0, 1e-310, -1e-305, np.nan, np.inf], max(m // 40, 1))
        p.feed(v)
        ref.add(v[np.isfinite(v)])
    assert p.method.startswith("sketch") and p.n == ref.n
    for q in (0, 0.5, 1, 5, 25, 50, 75, 95, 99, 99.9, 100):
        assert p.get(q) == ref.get(q), q
