"""Nonlinear simulation speed: example 1, 900 s, 0.005 rad/s initial nutation.

Times the compiled run (warm, median of 5) at the default tolerance and at
looser ones, each with its fitted tau against a tight-tolerance reference
(the 0.5 % criterion) and its momentum drift, and the baseline:
``scipy.integrate.solve_ivp`` (DOP853) with a plain Python right-hand side
(the same equations with numba disabled, in a subprocess; the same mode fit,
:func:`dualspin.core.fit.fit_mode`), at the default tolerance and at the
loosest one whose tau stays within 0.5 %. The compiled
steps land on the output grid (24 samples per nutation period), which is why
its step count hardly changes with the tolerance.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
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


def run(rtol):
    opt = SimOptions(model="nonlinear", duration=900.0, rtol=rtol, atol=rtol * 1e-3)
    simulate(load_example("paper_despin"), opt)            # warm (numba cache, imports)
    times, r = [], None
    for _ in range(5):
        t0 = time.perf_counter()
        r = simulate(load_example("paper_despin"), opt)
        times.append(time.perf_counter() - t0)
    return statistics.median(times), r


def baseline(rtol):
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    out = subprocess.run([sys.executable, "-c", BASELINE, str(rtol)], capture_output=True, text=True, env=env,
                         check=True)
    return json.loads(out.stdout)


def main():
    t_ref, ref = run(1e-13)
    print(f"reference (rtol 1e-13): tau = {ref.tau_fit:.6f} s, {ref.steps} steps, {t_ref:.3f} s")
    for rtol in (1e-10, 1e-6, 1e-3):
        el, r = run(rtol)
        err = abs(r.tau_fit / ref.tau_fit - 1)
        print(f"compiled, rtol {rtol:.0e}: {el:.3f} s wall, tau {r.tau_fit:.6f} s ({100 * err:.5f} % off), "
              f"{r.steps} steps, momentum drift {r.momentum_drift:.1e}")
        if rtol == 1e-10:
            t_default = el
    for rtol in (1e-10, 1e-3):
        b = baseline(rtol)
        err = abs(b["tau"] / ref.tau_fit - 1)
        print(f"solve_ivp + Python rhs, rtol {rtol:.0e}: {b['seconds']:.2f} s ({b['nfev']} rhs calls), "
              f"tau {b['tau']:.4f} s ({100 * err:.3f} % off); ratio to compiled default {b['seconds'] / t_default:.0f}x")


if __name__ == "__main__":
    main()
