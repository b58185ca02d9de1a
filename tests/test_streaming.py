"""Bounded memory for any N: generated axes, lazy task lists, streamed Monte Carlo summaries.

The memory caps themselves are measured in ``test_hardening_inputs.py`` (a 10^9-point sweep and
Monte Carlo runs of 10^8 and 10^12 samples under 1 GB); these tests check that streaming changes
no answer.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import dualspin
from dualspin import montecarlo as mc
from dualspin import sweep as sw
from dualspin.parallel import ordered_map


@pytest.mark.parametrize("log", [False, True])
def test_generated_axis_is_numpy_grid(log):
    d = dualspin.load_example("paper_despin")
    ax = sw.parse_vary(d, "vehicle.spin_rate=20rpm:120rpm:1001" + (":log" if log else ""))
    ref = (np.geomspace if log else np.linspace)(ax.lo, ax.hi, 1001)
    got = ax.at(np.arange(1001))
    assert got[0] == ref[0] and got[-1] == ref[-1]
    np.testing.assert_allclose(got, ref, rtol=4e-16 if not log else 1e-15, atol=0)
    assert np.array_equal(ax.values, got)


def test_huge_axis_costs_nothing_until_asked():
    d = dualspin.load_example("paper_despin")
    ax = sw.parse_vary(d, "vehicle.spin_rate=20rpm:120rpm:1000000000000")
    assert ax.n == 10**12
    vals = sw.grid_values([ax], 10**12 - 3, 10**12)["vehicle.spin_rate"]
    assert vals[-1] == pytest.approx(4 * np.pi) and np.all(np.diff(vals) > 0)


def test_ordered_map_consumes_tasks_lazily():
    seen = []

    def tasks():
        for i in itertools.count():
            seen.append(i)
            yield (i,)

    out = ordered_map(lambda i: i * i, tasks(), workers=2)
    first = [next(out) for _ in range(3)]
    assert first == [0, 1, 4]
    assert len(seen) <= 3 + 2 * 2            # the window of in-flight tasks, no more
    out.close()


def test_exact_percentiles_below_the_limit():
    rng = np.random.default_rng(0)
    x = rng.normal(size=5000)
    p = mc.Percentiles()
    for c in np.array_split(x, 7):
        p.feed(np.append(c, [np.nan, np.inf]))
    assert p.method == "exact"
    for q in mc.PERCENTILES:
        assert p.get(q) == np.percentile(x, q)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(-3, 3), st.floats(0.1, 4))
def test_sketch_is_within_its_stated_accuracy_and_order_free(seed, mu, sigma):
    """Beyond EXACT_SAMPLES, each percentile is within the relative accuracy of the nearest-rank order
    statistic, and the result does not depend on how the samples were chunked or ordered."""
    rng = np.random.default_rng(seed)
    n = mc.EXACT_SAMPLES + 20_000
    x = np.where(rng.random(n) < 0.5, rng.normal(mu, sigma, n), rng.lognormal(mu, sigma, n))
    a, b = mc.Percentiles(), mc.Percentiles()
    for c in np.array_split(x, 9):
        a.feed(c)
    for c in np.array_split(rng.permutation(x), 4):
        b.feed(c)
    xs = np.sort(x)
    assert a.method.startswith("sketch")
    for q in mc.PERCENTILES:
        exact = xs[int(round(q / 100 * (n - 1)))]
        assert abs(a.get(q) - exact) <= mc.SKETCH_ACCURACY * abs(exact) * (1 + 1e-9)
        assert a.get(q) == b.get(q)


def test_streamed_monte_carlo_equals_the_summary_of_every_sample():
    """Percentiles, p_unstable and the worst samples from the stream equal those computed from every
    sample at once."""
    d = dualspin.load_example("paper_despin")
    disp = [mc.parse_disperse(d, "vehicle.Ixz_payload=normal(30,12) slug*ft**2"),
            mc.parse_disperse(d, "controller.gain=uniform(0.05,1.2) ft*lbf/deg")]
    r = mc.run(d, disp, 3000, seed=7, exact=True, chunk=256, workers=2)
    parts = [mc._chunk(d, disp, 7, i, min(256, 3000 - 256 * i), True) for i in range(12)]
    vals = {k: np.concatenate([p[0][k] for p in parts]) for k in parts[0][0]}
    cols = {k: np.concatenate([p[1][k] for p in parts]) for k in parts[0][1]}
    st_ = cols["nutation.stable"].astype(bool)
    assert r.p_unstable["nutation"] == pytest.approx(1 - st_.mean(), abs=0)
    for k, q in r.percentiles.items():
        v = cols[k][np.isfinite(cols[k])]
        assert q == {str(p): float(np.percentile(v, p)) for p in mc.PERCENTILES}
    net = np.where(np.isfinite(cols["nutation.damping_ratio_net_exact"]), cols["nutation.damping_ratio_net_exact"],
                   np.inf)
    order = np.argsort(net, kind="stable")[:mc.N_WORST]
    assert [w["index"] for w in r.worst["nutation"]] == order.tolist()
    assert r.worst["nutation"][0]["vehicle.Ixz_payload"] == vals["vehicle.Ixz_payload"][order[0]]
    assert r.percentile_method == "exact" and r.samples == 3000
