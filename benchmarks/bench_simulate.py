"""Nonlinear simulation speed: example 1, 900 s, 0.005 rad/s initial nutation.

Times the compiled run (warm, median of 5) at the default tolerance and at
looser ones, each with its fitted tau against a tight-tolerance reference
(the 0.5 % criterion) and its momentum drift, and the baseline:
``scipy.integrate.solve_ivp`` (DOP853) with a plain Python right-hand side
(the same equations with numba disabled, in a subprocess; the same mode fit,
:func:`dualspin.core.fit.fit_mode`), at the default tolerance and at the
loosest one whose tau stays within 0.5 %. The compiled
steps land on the output grid (24 samples per nutation period), which is why
its step count hardly changes with the tolerance. ``main`` returns the figures (benchmarks/README.md).

First, the first run on a fresh install: whole ``dualspin simulate paper_despin --model nonlinear
--duration 900`` processes with an empty ``NUMBA_CACHE_DIR`` (numba compiles the integrator and
caches it), then again with that cache (it loads it), wall and CPU (median of 3, each with a new
cache directory); their difference is the compilation. Then the cold compile of each compiled entry
point alone (CPU seconds, a fresh interpreter and an empty cache each): the single-run integrator
(what example 1 needs), its specialisation for a vehicle with a rotor damper, and the batch
integrator (given the single-run one).

Last, the batch integrator (``core.nonlinear.integrate_batch``, prange over the runs on every core):
256 runs of example 1 for 900 s with the inertias, Ixz^P, the spin rate and the initial nutation
dispersed, at rtol 1e-10 and 1e-8 (atol = rtol * 1e-3), on simulate's output grid (24 samples per
nutation period), keeping the three body rates: wall per run, core-milliseconds per run, and the
speed-up over one ``integrate`` call per run (the same runs, one after another on one core).
"""

from __future__ import annotations

import json
import os
import statistics
import resource
import subprocess
import sys
import tempfile
import time

from dualspin import load_example
from dualspin.simulate import SimOptions, simulate

BASELINE = r"""
import json, sys, time
import numpy as np
from scipy.integrate import solve_ivp
from dualspin import load_example, simulate as sm
from dualspin.core import nonlinear as nl
from dualspin.core.solve import controller_matrices
from dualspin.params import one_point
from dualspin.core.fit import fit_mode
from dualspin.simulate import exact_reference
d = load_example("paper_despin"); v, c = d.vehicle, d.controller
Ac, Cc, Dc = (x[0] for x in controller_matrices(one_point(v, c)))
P = nl.pack(np.array(v.inertia_matrix(rigid=True)), v.Izz_rotor, [], [], [], Ac, Cc, float(Dc), 1.0)
L = P.layout
ref = exact_reference(d)
rtol = float(sys.argv[1])
y0 = np.zeros(L.size); y0[L.quaternion] = 1.0; y0[L.omega] = 0.005; y0[L.rotor_rate] = v.spin_rate
t = np.linspace(0, 900, 5064)
t0 = time.perf_counter()
sol = solve_ivp(nl.rhs, (0, 900), y0, method="DOP853", t_eval=t, rtol=rtol, atol=rtol * 1e-3, args=(P,))
el = time.perf_counter() - t0
fit = fit_mode(sol.t, sol.y[L.omega], ref.roots["nutation"].imag, ref.others("nutation"), 54.0, noise=0.01 * rtol)
print(json.dumps({"seconds": el, "nfev": int(sol.nfev), "tau": fit.tau}))
"""


BATCH_N = 256

# one cold compile in a fresh interpreter on an empty cache: argv[1] = single | rotor | batch
COMPILE = r"""
import json, sys, time
import numpy as np
from dualspin.core import nonlinear as nl
what = sys.argv[1]
D = [[nl.ROTOR, 1.0, 0.8, 0.0, 0.0, 0.0, 0.0, 1.0, 9.0, 1.0]] if what == "rotor" else None
P = nl.pack(np.diag([1400.0, 1400.0, 150.0]), 900.0, [], [], [], np.zeros((1, 1)), [1.0], 0.0, 1.0, dampers=D)
y0 = np.zeros(P.layout.size); y0[0] = 1.0; y0[4] = 0.005; y0[7] = 5.0
t = np.array([0.0, 0.1])
if what == "batch":
    nl.integrate(y0, t, P, 1e-8, 1e-11, 0.01, 1000)         # the single-run entry first (not timed)
cpu = time.process_time()
if what == "batch":
    nl.integrate_batch(y0[None, :], t, [P], 1e-8, 1e-11, 0.01, 1000)
else:
    nl.integrate(y0, t, P, 1e-8, 1e-11, 0.01, 1000)
print(json.dumps({"cpu_s": time.process_time() - cpu}))
"""


def cold_compile(what, repeats=3):
    """Median CPU seconds of compiling one entry point (``COMPILE``) on an empty numba cache."""
    times = []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as d:
            out = subprocess.run([sys.executable, "-c", COMPILE, what], capture_output=True, text=True, check=True,
                                 env=dict(os.environ, NUMBA_CACHE_DIR=d))
            times.append(json.loads(out.stdout)["cpu_s"])
    return statistics.median(times)


def batch_runs(n, seed=1):
    """n dispersed copies of example 1 (core parameters and initial states) and the output grid of
    simulate (900 s, 24 samples per nominal nutation period)."""
    import math

    import numpy as np

    from dualspin.core import nonlinear as nl
    from dualspin.core.solve import controller_matrices
    from dualspin.params import one_point

    d = load_example("paper_despin")
    v = d.vehicle
    Ac, Cc, Dc = (x[0] for x in controller_matrices(one_point(v, d.controller)))
    rng = np.random.default_rng(seed)
    J0 = np.array(v.inertia_matrix(rigid=True))
    params, Y0 = [], []
    for _ in range(n):
        J = J0 * rng.uniform(0.98, 1.02, (3, 3))
        J = 0.5 * (J + J.T)
        J[0, 2] = J[2, 0] = J0[0, 2] * rng.uniform(0.8, 1.2)
        P = nl.pack(J, v.Izz_rotor, [], [], [], Ac, Cc, float(Dc), 1.0)
        y0 = np.zeros(P.layout.size)
        y0[P.layout.quaternion] = 1.0
        y0[P.layout.omega] = rng.uniform(0.002, 0.01)
        y0[P.layout.rotor_rate] = v.spin_rate * rng.uniform(0.95, 1.05)
        params.append(P)
        Y0.append(y0)
    period = 2 * math.pi / (v.Izz_rotor * v.spin_rate / math.sqrt(v.Ixx * v.Iyy))
    t = np.linspace(0.0, 900.0, int(math.ceil(900.0 / period * 24)) + 1)
    return params, np.array(Y0), t


def batch_cost(rtol, n=BATCH_N, sequential=32):
    """integrate_batch of ``n`` dispersed runs: (wall per run, CPU per run, speed-up over one
    integrate call per run (``sequential`` of them, one core), all ok, mean steps per run)."""
    from dualspin.core import nonlinear as nl

    params, Y0, t = batch_runs(n)
    args = (rtol, rtol * 1e-3, (t[1] - t[0]) / 4, 10**7)
    omega = list(range(params[0].layout.omega, params[0].layout.omega + 3))
    nl.integrate_batch(Y0[:2], t[:3], params[:2], *args, signals=omega)          # warm (compile, cache)
    wall, cpu = time.perf_counter(), time.process_time()
    Y, steps, ok = nl.integrate_batch(Y0, t, params, *args, signals=omega)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    one = time.perf_counter()
    for i in range(sequential):
        nl.integrate(Y0[i], t, params[i], *args)
    one = (time.perf_counter() - one) / sequential
    return wall / n, cpu / n, one / (wall / n), bool(ok.all()), float(steps.mean())


def run(rtol):
    opt = SimOptions(model="nonlinear", duration=900.0, rtol=rtol, atol=rtol * 1e-3)
    simulate(load_example("paper_despin"), opt)            # warm (numba cache, imports)
    times, r = [], None
    for _ in range(5):
        t0 = time.perf_counter()
        r = simulate(load_example("paper_despin"), opt)
        times.append(time.perf_counter() - t0)
    return statistics.median(times), r


FIRST_RUN = ["-m", "dualspin.cli", "simulate", "paper_despin", "--model", "nonlinear", "--duration", "900"]


def _process(cache_dir):
    """Wall and CPU seconds of one whole ``dualspin simulate`` process on the numba cache ``cache_dir``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, *FIRST_RUN], env=dict(os.environ, NUMBA_CACHE_DIR=str(cache_dir)),
                   capture_output=True, check=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def first_run(repeats=3):
    """Median (wall, cpu) of the process on an empty numba cache, and of the next one on that cache."""
    cold, cached = [], []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as d:
            cold.append(_process(d))
            cached.append(_process(d))
    med = lambda runs, i: statistics.median(r[i] for r in runs)  # noqa: E731
    return (med(cold, 0), med(cold, 1)), (med(cached, 0), med(cached, 1))


def baseline(rtol):
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    out = subprocess.run([sys.executable, "-c", BASELINE, str(rtol)], capture_output=True, text=True, env=env,
                         check=True)
    return json.loads(out.stdout)


def main():
    figures = {}
    (cold_wall, cold_cpu), (cached_wall, cached_cpu) = first_run()
    print(f"first nonlinear simulate, empty numba cache (`dualspin {' '.join(FIRST_RUN[2:])}`, whole "
          f"process): {cold_wall:.2f} s wall, {cold_cpu:.2f} s CPU; with the cache: {cached_wall:.2f} s wall, "
          f"{cached_cpu:.2f} s CPU; compilation about {cold_cpu - cached_cpu:.2f} s CPU")
    figures["first simulate, empty numba cache: wall"] = (cold_wall, "s")
    figures["first simulate, empty numba cache: cpu"] = (cold_cpu, "s")
    figures["simulate with the numba cache: wall"] = (cached_wall, "s")
    figures["simulate with the numba cache: cpu"] = (cached_cpu, "s")
    t_ref, ref = run(1e-13)
    print(f"reference (rtol 1e-13): tau = {ref.tau_fit:.6f} s, {ref.steps} steps, {t_ref:.3f} s")
    figures["reference rtol 1e-13: wall"] = (t_ref, "s")
    for rtol in (1e-10, 1e-6, 1e-3):
        el, r = run(rtol)
        err = abs(r.tau_fit / ref.tau_fit - 1)
        print(f"compiled, rtol {rtol:.0e}: {el:.3f} s wall, tau {r.tau_fit:.6f} s ({100 * err:.5f} % off), "
              f"{r.steps} steps, momentum drift {r.momentum_drift:.1e}")
        figures[f"compiled rtol {rtol:.0e}: wall"] = (el, "s")
        figures[f"compiled rtol {rtol:.0e}: tau error"] = {"value": 100 * err, "unit": "%"}
        figures[f"compiled rtol {rtol:.0e}: steps"] = {"value": r.steps, "unit": "steps", "better": "none"}
        figures[f"compiled rtol {rtol:.0e}: us/step"] = (1e6 * el / r.steps, "us")
        figures[f"compiled rtol {rtol:.0e}: momentum drift"] = (r.momentum_drift, "")
        if rtol == 1e-10:
            t_default = el
            print(f"warm 900 s run (default tolerance, in-process simulate): {el:.3f} s")
            figures["warm 900 s run: wall"] = (el, "s")
    for rtol in (1e-10, 1e-3):
        b = baseline(rtol)
        err = abs(b["tau"] / ref.tau_fit - 1)
        print(f"solve_ivp + Python rhs, rtol {rtol:.0e}: {b['seconds']:.2f} s ({b['nfev']} rhs calls), "
              f"tau {b['tau']:.4f} s ({100 * err:.3f} % off); ratio to compiled default {b['seconds'] / t_default:.0f}x")
        figures[f"solve_ivp + Python rhs rtol {rtol:.0e}: wall"] = (b["seconds"], "s")
        figures[f"solve_ivp + Python rhs rtol {rtol:.0e}: rhs calls"] = {"value": b["nfev"], "unit": "calls",
                                                                       "better": "none"}
        figures[f"solve_ivp + Python rhs rtol {rtol:.0e}: ratio to compiled default"] = (
            b["seconds"] / t_default, "x")
    labels = {"single": "single-run integrator", "rotor": "single-run integrator, rotor-damper specialisation",
              "batch": "batch integrator"}
    for what, label in labels.items():
        c = cold_compile(what)
        print(f"cold compile, {label} (empty numba cache): {c:.2f} s CPU")
        figures[f"cold compile {what}: cpu"] = (c, "s")
    for rtol in (1e-10, 1e-8):
        wall, cpu, speedup, ok, steps = batch_cost(rtol)
        print(f"integrate_batch, example 1, 900 s, N = {BATCH_N}, rtol {rtol:.0e}: {1e3 * wall:.2f} ms per run "
              f"(wall, {os.cpu_count()} cores), {1e3 * cpu:.2f} core-ms per run, {steps:.0f} steps per run, "
              f"{speedup:.1f}x one integrate per run{'' if ok else ' (SOME RUNS FAILED)'}")
        figures[f"integrate_batch rtol {rtol:.0e}: wall per run"] = (1e3 * wall, "ms")
        figures[f"integrate_batch rtol {rtol:.0e}: cpu per run"] = (1e3 * cpu, "ms")
        figures[f"integrate_batch rtol {rtol:.0e}: speed-up over integrate per run"] = (speedup, "x")
    return figures


if __name__ == "__main__":
    main()
