"""Kernel speed: closed forms and exact nutation roots per design point, fused kernels against numpy.

Run ``python benchmarks/bench_kernels.py [--quick] [--sizes 1e6 1e7] [--repeat 10]``.

For each N (paper example 1, spin rate 20-120 rpm and Ixz^P 5-50 slug ft^2 drawn at random) it
prints, in one run:

* closed forms: ``core.solve.closed_forms`` (every field of ``ModeArrays``: H(s_o), M, both time
  constants, the seed, ...) through the fused kernel, in one call over the N points;
* exact nutation roots: ``core.solve.exact_roots`` given the closed forms (Newton from the seed and
  its checks in the fused kernel; the fallback for doubtful points: its continuation in the fused
  kernel too, the eigenvalues in numpy), one call;
* the same two by the old numpy path (``kernel=False``), in chunks of 65536 points as a sweep runs it
  (numpy is at its best on cache-sized chunks);
* ns per point (wall, best of ``--repeat`` / ``--repeat-numpy``; the cpu per point of that run beside
  it: two busy threads show as twice the wall time, a core taken by another process as less),
  the kernels also on one thread (per-core cost), flops per point counted from the kernels'
  formulas (``core.kernels.flops_per_point``, Newton iterations measured), the Gflop/s achieved;
* the largest relative differences of the kernel path against the numpy path (every point) and,
  on a sample of 100 points, against python-control (``feedback(eq6_tf(v) * G, 1).poles()``,
  the root nearest s_o) and against the eigenvalues of the closed-loop state matrix
  (``core.solve.closed_loop_eigenvalues``);
* the fallback's continuation in the coupling (32 fixed steps) of a flexible mode beside another of
  nearly its frequency, for 1 and 10^4 paths: the fused kernel against the numpy steps, per path.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import replace

import numpy as np

from dualspin import load_example
from dualspin.core import kernels
from dualspin.core.solve import closed_forms, closed_loop_eigenvalues, exact_roots, newton
from dualspin.params import make_batch

SLUG_FT2 = 1.3558179483314004
RPM = 2 * np.pi / 60
CHUNK = 1 << 16


def points(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    return {"vehicle.spin_rate": rng.uniform(20, 120, n) * RPM,
            "vehicle.Ixz_payload": rng.uniform(5, 50, n) * SLUG_FT2}


def best(f, repeat: int):
    """(best wall seconds, cpu seconds of that run, result of the last call)."""
    wall, cpu, out = np.inf, np.inf, None
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        out = f()
        t, c = time.perf_counter() - t, time.process_time() - c
        if t < wall:
            wall, cpu = t, c
    return wall, cpu, out


def numpy_path(b, n: int):
    """The old path: closed forms, then exact roots, chunk by chunk. Returns (t_cf, t_exact, modes, roots)."""
    t_cf = t_ex = 0.0
    seed, tc, root, method = (np.empty(n, complex), np.empty(n), np.empty(n, complex), np.empty(n, np.int8))
    for i in range(0, n, CHUNK):
        sub = b.take(np.arange(i, min(n, i + CHUNK)))
        t = time.perf_counter()
        m = closed_forms(sub, kernel=False)
        t_cf += time.perf_counter() - t
        t = time.perf_counter()
        r = exact_roots(sub, m, kernel=False)[0]
        t_ex += time.perf_counter() - t
        seed[i:i + sub.n], tc[i:i + sub.n] = m[0].seed, m[0].tau_corrected
        root[i:i + sub.n], method[i:i + sub.n] = r.root, r.method
    return t_cf, t_ex, seed, tc, root, method


def rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    with np.errstate(all="ignore"):
        d = np.where(a == b, 0.0, np.abs(a - b) / np.abs(b))
    return float(np.nanmax(d))


def python_control_roots(design, spins, ixzs):
    import control

    from dualspin.plant import eq6_tf
    v0, c = design.vehicle, design.controller
    out = []
    for spin, ixz in zip(spins, ixzs):
        v = replace(v0, spin_rate=float(spin), Ixz_payload=float(ixz))
        p = control.feedback(eq6_tf(v) * c.tf, 1).poles()
        out.append(p[np.argmin(np.abs(p - v.s_o))])
    return np.array(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="N = 10^5 and 10^6 (a smoke test)")
    ap.add_argument("--sizes", type=float, nargs="*", help="the N to run (default 1e6 1e7)")
    ap.add_argument("--repeat", type=int, default=10, help="best of this many runs of the kernels")
    ap.add_argument("--repeat-numpy", type=int, default=2, help="best of this many runs of the numpy path")
    a = ap.parse_args(argv)
    sizes = [int(x) for x in (a.sizes or ([1e5, 1e6] if a.quick else [1e6, 1e7]))]
    d = load_example("paper_despin")
    figures = {}

    import numba
    t = time.perf_counter()
    small = make_batch(d, points(kernels.COMPILED_MIN_POINTS))
    exact_roots(small, closed_forms(small))
    threads = numba.get_num_threads()
    first = time.perf_counter() - t
    print(f"kernels: numba {numba.__version__}, {threads} threads ({numba.threading_layer()}); import, "
          f"cache load and first call {first:.2f} s (a compilation, first time only, ~20-60 s)")
    figures["import, cache load and first call"] = (first, "s")

    for n in sizes:
        b = make_batch(d, points(n))
        pk = kernels.pack(b)
        t_cf, c_cf, modes = best(lambda: closed_forms(b), a.repeat)
        t_ex, c_ex, roots = best(lambda: exact_roots(b, modes), a.repeat)
        r = roots[0]
        numba.set_num_threads(1)
        t_cf1, _, _ = best(lambda: closed_forms(b), a.repeat)
        t_ex1, _, _ = best(lambda: exact_roots(b, modes), a.repeat)
        numba.set_num_threads(threads)
        n_cf = n_ex = np.inf
        for _ in range(a.repeat_numpy):
            t1, t2, seed_np, tc_np, root_np, method_np = numpy_path(b, n)
            n_cf, n_ex = min(n_cf, t1), min(n_ex, t2)

        sub = b.take(np.arange(min(n, CHUNK)))                   # mean Newton iterations, on one chunk
        its = newton(sub, closed_forms(sub, kernel=False)[0].seed, return_iterations=True)[2].mean()
        fl = kernels.flops_per_point(pk, its)

        ns = lambda t: 1e9 * t / n  # noqa: E731
        counts = [np.bincount(x, minlength=3).tolist() for x in (r.method, method_np)]
        print(f"\nN = {n:.0e} points (paper_despin, nutation; Newton/continuation/nearest = {counts[0]}, "
              f"numpy path {counts[1]})")
        print(f"  {'':28s} {'kernel ns/pt':>12s} {'cpu ns/pt':>10s} {'1 thread':>9s} {'numpy ns/pt':>12s} "
              f"{'speed-up':>9s} {'flops/pt':>9s} {'Gflop/s':>8s}")
        for name, t, c, t1, tn, f in (("closed forms", t_cf, c_cf, t_cf1, n_cf, fl["closed_form"]),
                                      ("exact nutation roots", t_ex, c_ex, t_ex1, n_ex, fl["exact_root"]),
                                      ("closed forms + exact roots", t_cf + t_ex, c_cf + c_ex, t_cf1 + t_ex1,
                                       n_cf + n_ex, fl["closed_form"] + fl["exact_root"])):
            print(f"  {name:28s} {ns(t):12.1f} {ns(c):10.1f} {ns(t1):9.1f} {ns(tn):12.1f} {tn / t:8.1f}x "
                  f"{f:9d} {f / ns(t):8.2f}")
            figures[f"{name}, N={n:.0e}"] = (ns(t), "ns/point")
            figures[f"{name}, N={n:.0e}, numpy path"] = (ns(tn), "ns/point")
        figures["flops per point, closed forms"] = (fl["closed_form"], "flops")
        figures["flops per point, exact nutation root"] = (fl["exact_root"], "flops")
        print(f"  flops: closed form {fl['closed_form']}; exact root {fl['setup']} + {its:.2f} Newton "
              f"iterations x {fl['newton_iteration']} (counted from the formulas: + - * / sqrt one each)")
        print(f"  max relative difference to the numpy path (all {n:.0e} points): roots {rel(r.root, root_np):.1e}, "
              f"seeds {rel(modes[0].seed, seed_np):.1e}, tau_corrected {rel(modes[0].tau_corrected, tc_np):.1e}")

    n = sizes[0]
    vals = points(n)
    idx = np.random.default_rng(1).choice(n, 100, replace=False)
    sample = make_batch(d, {k: v[idx] for k, v in vals.items()})
    mine = exact_roots(sample)[0].root
    ref = python_control_roots(d, vals["vehicle.spin_rate"][idx], vals["vehicle.Ixz_payload"][idx])
    lam = closed_loop_eigenvalues(sample)
    eig = lam[np.arange(100), np.argmin(np.abs(lam - mine[:, None]), axis=1)]
    print(f"\n100 sample points: max relative difference to python-control (feedback + poles) {rel(mine, ref):.1e}, "
          f"to the closed-loop eigenvalues {rel(mine, eig):.1e}")
    figures["max relative difference to python-control"] = (rel(mine, ref), "")
    figures.update(continuation_paths(a.repeat))
    return figures


def continuation_paths(repeat: int) -> dict:
    """The fallback's continuation in the coupling (``core.solve.continuation``, 32 fixed steps) of a
    flexible mode beside another of nearly its frequency (paper example 2 with a second mode swept
    across it): the fused kernel against the numpy steps, per path, for 1 and 10^4 paths."""
    from dualspin.config import design_from_dict
    from dualspin.core import solve

    d = load_example("paper_pointing")
    d = design_from_dict(d.raw | {"flex_modes": [
        {"frequency": "15.547 Hz", "effective_inertia": "2 slug*ft**2", "zeta": 0.002},
        {"frequency": "15.5 Hz", "effective_inertia": "1.5 slug*ft**2", "zeta": 0.003}]})
    figures = {}
    print("\ncontinuation in the coupling, 32 steps (mode 0 at 15.547 Hz, mode 1 at 15.3-15.8 Hz; mode 0's paths)")
    print(f"  {'paths':>8s} {'compiled us/path':>17s} {'interpreted':>12s} {'numpy us/path':>14s} {'speed-up':>9s} "
          f"{'Phi evals/path':>15s} {'max rel diff':>13s}")
    for n in (1, 10_000):
        b = make_batch(d, {"flex_modes.1.frequency": np.linspace(15.3, 15.8, n) if n > 1 else np.array([15.5])})
        start = solve._start(b, closed_forms(b)[0], "coupled", False)
        pk = kernels.pack(b)
        run = lambda prefer: kernels.continuation_points(pk, start, steps=32, path_tol=solve.PATH_TOL,  # noqa: E731
                                                         prefer=prefer)
        t_k, _, (s_k, ok_k, ev) = best(lambda: run("compiled"), repeat)
        t_p = best(lambda: run("python"), 2)[0] if n == 1 else math.nan
        t_n, _, (s_n, ok_n) = best(lambda: solve.continuation(b, start, steps=32, kernel=False), max(2, repeat // 5))
        both = ok_k & ok_n
        us = lambda t: 1e6 * t / n  # noqa: E731
        interp = f"{us(t_p):12.0f}" if n == 1 else f"{'-':>12s}"
        print(f"  {n:8d} {us(t_k):17.2f} {interp} {us(t_n):14.1f} {t_n / t_k:8.0f}x {ev.mean():15.1f} "
              f"{rel(s_k[both], s_n[both]):13.1e}  (ok flags equal: {bool(np.array_equal(ok_k, ok_n))})")
        figures[f"continuation, 32 steps, {n} path{'s' * (n > 1)}"] = (us(t_k), "us/path")
        figures[f"continuation, 32 steps, {n} path{'s' * (n > 1)}, numpy steps"] = (us(t_n), "us/path")
        if n == 1:
            figures["continuation, 32 steps, 1 path, interpreted"] = (us(t_p), "us/path")
    return figures


if __name__ == "__main__":
    main()
