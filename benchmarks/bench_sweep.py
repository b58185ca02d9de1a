"""Sweep speed: vectorised exact roots and closed forms against a python-control loop.

Prints its figures and returns them (``main``, benchmarks/README.md); run
``python benchmarks/bench_sweep.py [--quick]``.
Baseline: for each design point, build the plant and controller with
python-control, close the loop with ``control.feedback(...)``, take
``.poles()`` and pick the nutation root (nearest to the open-loop root).
"""

from __future__ import annotations

import argparse
import time

import control
import numpy as np

from dualspin import load_example
from dualspin import sweep as sw
from dualspin.plant import eq6_tf


def baseline(design, spins, ixzs) -> tuple[float, np.ndarray]:
    """Per-point python-control loop; returns (seconds per point, nutation roots)."""
    from dataclasses import replace
    v0, c = design.vehicle, design.controller
    out = []
    t = time.perf_counter()
    for spin, ixz in zip(spins, ixzs):
        v = replace(v0, spin_rate=float(spin), Ixz_payload=float(ixz))
        cl = control.feedback(eq6_tf(v) * c.tf, 1)
        p = cl.poles()
        out.append(p[np.argmin(np.abs(p - v.s_o))])
    return (time.perf_counter() - t) / len(spins), np.array(out)


def timed_sweep(design, axes, exact):
    t = time.perf_counter()
    n = 0
    last = None
    for _, values, cols in sw.run(design, axes, exact):
        n += len(next(iter(values.values())))
        last = cols
    return time.perf_counter() - t, n, last


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="10x smaller (for a smoke test)")
    a = ap.parse_args(argv)
    scale = 10 if a.quick else 1
    d = load_example("paper_despin")

    n_side = int(1000 / np.sqrt(scale))
    axes = [sw.parse_vary(d, f"vehicle.spin_rate=20rpm:120rpm:{n_side}"),
            sw.parse_vary(d, f"vehicle.Ixz_payload=5slug*ft**2:50slug*ft**2:{n_side}")]
    figures = {}
    t_exact, n_exact, cols = timed_sweep(d, axes, exact=True)
    methods = np.bincount(cols["nutation.root_method"], minlength=3)
    print(f"exact nutation roots + closed forms: {n_exact:.3g} points in {t_exact:.3f} s "
          f"({1e9 * t_exact / n_exact:.0f} ns/point); last chunk methods newton/continuation/nearest = {methods.tolist()}")
    figures["exact roots + closed forms"] = (1e9 * t_exact / n_exact, "ns/point")
    figures["exact roots + closed forms: points"] = {"value": n_exact, "unit": "points", "better": "none"}

    rng = np.random.default_rng(0)
    nb = 300 // scale + 20
    spins = rng.uniform(20, 120, nb) * 2 * np.pi / 60
    ixzs = rng.uniform(5, 50, nb) * 1.3558179483314004
    per_point, roots = baseline(d, spins, ixzs)
    print(f"python-control loop (feedback + poles): {1e6 * per_point:.0f} us/point over {nb} points")
    print(f"speed-up per point: {per_point / (t_exact / n_exact):.0f}x")
    figures["python-control loop (feedback + poles)"] = (1e6 * per_point, "us/point")
    figures["speed-up per point"] = (per_point / (t_exact / n_exact), "x")
    # the same points through the vectorised solver agree with the baseline
    from dualspin.core.solve import exact_roots
    from dualspin.params import make_batch
    b = make_batch(d, {"vehicle.spin_rate": spins, "vehicle.Ixz_payload": ixzs})
    mine = exact_roots(b)[0].root
    print(f"max relative difference to the python-control roots: {np.max(np.abs(mine - roots) / np.abs(roots)):.2e}")
    figures["max relative difference to the python-control roots"] = (np.max(np.abs(mine - roots) / np.abs(roots)), "")

    n_cf = int(10_000_000 / scale)
    k = int(round(n_cf ** 0.5))
    axes = [sw.parse_vary(d, f"vehicle.spin_rate=20rpm:120rpm:{k}"),
            sw.parse_vary(d, f"vehicle.Ixz_payload=5slug*ft**2:50slug*ft**2:{n_cf // k}")]
    t_cf, n, _ = timed_sweep(d, axes, exact=False)
    print(f"closed form: {n:.3g} points in {t_cf:.3f} s ({1e9 * t_cf / n:.0f} ns/point)")
    figures["closed form"] = (1e9 * t_cf / n, "ns/point")
    figures["closed form: points"] = {"value": n, "unit": "points", "better": "none"}
    return figures


if __name__ == "__main__":
    main()
