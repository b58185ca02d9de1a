"""Time-domain Monte Carlo: 10^4 nonlinear 900 s runs of the paper's example 1, end to end.

``dualspin montecarlo paper_despin --simulate nonlinear --duration 900 --samples 10000`` with the
inertias (Ixx, Iyy, Izz^P, Izz^R), Ixz^P, the spin rate and the initial nutation rate dispersed
(:data:`DISPERSE`), as a whole process on all cores (a pool of one worker process per core, the
runs of each 64-sample chunk in one compiled ``integrate_batch`` call): wall time, the
cost per run (core-milliseconds: wall x cores / runs), and the median fitted tau against the
median exact net root of the same samples (the 0.5 % criterion).

Then, in this process on one core, what a run costs (64 runs, warm): the compiled batch
(:func:`dualspin.core.nonlinear.integrate_batch`, one thread) against one
:func:`dualspin.core.nonlinear.integrate` call per run (what the Monte Carlo ran before the
batch existed), and the whole chunk (draw, analysis, integration, fits, metrics) per run, CPU time.

Last, the accuracy the Monte Carlo's defaults buy (:data:`dualspin.tdmc.DEFAULT_RTOL`, 8 samples
per period): the fitted tau of 32 dispersed samples against the same runs at rtol 1e-11 and 24
samples per period, beside the fit's own standard error and the nonlinear model's departure from
the linear root. ``--quick``: 10^3 runs end to end. ``main`` returns the figures (benchmarks/README.md).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

DISPERSE = [
    "vehicle.Ixx=normal(1000, 20) slug*ft**2",
    "vehicle.Iyy=normal(1000, 20) slug*ft**2",
    "vehicle.Izz_payload=normal(100, 2) slug*ft**2",
    "vehicle.Izz_rotor=normal(200, 4) slug*ft**2",
    "vehicle.Ixz_payload=normal(30, 3) slug*ft**2",
    "vehicle.spin_rate=normal(70, 1) rpm",
    "initial.nutation_rate=uniform(0.002, 0.008) rad/s",
]
SEED = 1


def end_to_end(samples: int) -> dict:
    cmd = [sys.executable, "-m", "dualspin.cli", "montecarlo", "paper_despin", "--simulate", "nonlinear",
           "--duration", "900", "--samples", str(samples), "--seed", str(SEED), "--json",
           "--require", "cone_angle_deg<=0.05 at 600s", "--require", "tau_fit_s<=150"]
    for d in DISPERSE:
        cmd += ["--disperse", d]
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, check=True)
    wall = time.perf_counter() - t0
    out = json.loads(p.stdout)
    cores = os.cpu_count() or 1
    rel = out["median_tau_relative_difference"]
    print(f"  {samples} nonlinear 900 s runs of example 1 on {cores} cores: {wall:.1f} s wall "
          f"(load average {load0:.2f} at the start, {os.getloadavg()[0]:.2f} at the end)")
    print(f"  cost per run: {1e3 * wall * cores / samples:.1f} core-ms (wall x cores / runs); "
          f"{out['integrator_steps'] / samples:.0f} steps per run")
    print(f"  median fitted tau {out['median_tau_fit_s']:.6g} s, median exact net root "
          f"{out['median_tau_net_exact_s']:.6g} s: "
          f"{100 * rel:+.4f} % (criterion 0.5 %); fit failures {out['fit_failures']}, "
          f"incomplete runs {out['incomplete_runs']}; P(fail) {out['p_fail']}")
    NONE = {"better": "none"}
    return {"td_mc_wall_s": {"value": wall, "unit": "s", "note": f"{samples} runs, limit 120 s for 10^4 on 2 cores"},
            "td_mc_core_ms_per_run": {"value": 1e3 * wall * cores / samples, "unit": "ms"},
            "td_mc_median_tau_relative_difference_pct": {"value": 100 * abs(rel), "unit": "%"},
            "td_mc_samples": {"value": samples, "unit": "", **NONE},
            "td_mc_steps_per_run": {"value": out["integrator_steps"] / samples, "unit": "steps", **NONE}}


def per_call(Y0, t_out, params, rtol, atol, h0, max_steps):
    """The baseline: one :func:`dualspin.core.nonlinear.integrate` call per run (what the Monte Carlo
    ran before the compiled batch existed)."""
    import numpy as np

    from dualspin.core import nonlinear as nl

    steps = np.zeros(len(params), np.int64)
    ok = np.zeros(len(params), bool)
    for i, P in enumerate(params):
        _, steps[i], ok[i], _ = nl.integrate(Y0[i], t_out, P, rtol, atol, h0, max_steps)
    return None, steps, ok


def per_run() -> dict:
    import numba
    import numpy as np

    from dualspin import load_example, tdmc
    from dualspin.core import nonlinear as nl
    from dualspin.montecarlo import draw
    from dualspin.params import make_batch
    from dualspin.results import evaluate_batch

    numba.set_num_threads(1)
    d = load_example("paper_despin")
    disps = [tdmc.parse_disperse(d, x) for x in DISPERSE]
    n = 64
    values, _ = draw(d, disps, SEED, 0, n, tdmc._check_td(d))
    keys = tdmc.design_keys(d)
    b = make_batch(d, {k: v for k, v in values.items() if k in keys})
    cols, _ = evaluate_batch(b, True)
    opt = tdmc.TDOptions()
    t, _ = tdmc.output_grid(cols, values, d, opt, n)
    Y0, params = tdmc.initial_state(d, b, values, values["initial.nutation_rate"], np.zeros(n))
    args = (Y0, t, params, opt.rtol, opt.atol, (t[1] - t[0]) / 4, 200 * t.size)
    out = {}
    for name, f in (("batch", nl.integrate_batch), ("per_run_calls", per_call)):
        f(Y0[:2], t[:3], params[:2], *args[3:])                  # warm
        t0 = time.process_time()
        _, steps, ok = f(*args)[:3]
        out[name] = (time.process_time() - t0) / n
        assert ok.all()
    tdmc._td_chunk(d, disps, SEED, 0, 4, opt, ())
    t0 = time.process_time()
    tdmc._td_chunk(d, disps, SEED, 0, n, opt, ())
    chunk = (time.process_time() - t0) / n
    print(f"  one core, per run ({t.size} output samples, {steps.mean():.0f} steps): integrate_batch "
          f"{1e3 * out['batch']:.1f} ms, one integrate call per run {1e3 * out['per_run_calls']:.1f} ms; "
          f"the whole chunk (draw, exact roots, integration, fit, metrics) {1e3 * chunk:.1f} ms CPU")
    return {"td_integrate_batch_ms_per_run": {"value": 1e3 * out["batch"], "unit": "ms"},
            "td_integrate_per_call_ms_per_run": {"value": 1e3 * out["per_run_calls"], "unit": "ms"},
            "td_chunk_cpu_ms_per_run": {"value": 1e3 * chunk, "unit": "ms"}}


def accuracy() -> dict:
    import numba
    import numpy as np

    from dualspin import load_example, tdmc

    numba.set_num_threads(1)
    d = load_example("paper_despin")
    disps = [tdmc.parse_disperse(d, x) for x in DISPERSE]
    _, ref, _ = tdmc._td_chunk(d, disps, SEED, 1, 32, tdmc.TDOptions(rtol=1e-11, atol=1e-14, samples_per_period=24), ())
    _, mc, _ = tdmc._td_chunk(d, disps, SEED, 1, 32, tdmc.TDOptions(), ())
    err = np.abs(mc["tau_fit_s"] / ref["tau_fit_s"] - 1)
    sigma = np.median(mc["tau_fit_error_s"] / mc["tau_fit_s"])
    model = np.median(np.abs(ref["tau_fit_relative_difference"]))
    print(f"  accuracy of the defaults (rtol {tdmc.DEFAULT_RTOL:g}, {tdmc.DEFAULT_SAMPLES_PER_PERIOD} samples per "
          f"period) against rtol 1e-11 and 24 per period, 32 samples: fitted tau within {err.max():.2g} relative "
          f"(median {np.median(err):.2g}); the fit's standard error {sigma:.2g}; the nonlinear model's departure "
          f"from the linear root {model:.2g}")
    return {"td_tau_integration_error_max": {"value": float(err.max()), "unit": ""},
            "td_tau_integration_error_median": {"value": float(np.median(err)), "unit": ""},
            "td_tau_fit_sigma_median": {"value": float(sigma), "unit": "", "better": "none"},
            "td_tau_nonlinear_vs_linear_median": {"value": float(model), "unit": "", "better": "none"}}


def main(argv=None) -> dict:
    argv = sys.argv[1:] if argv is None else argv
    quick = "--quick" in argv
    figures = {}
    figures.update(end_to_end(1_000 if quick else 10_000))
    figures.update(per_run())
    figures.update(accuracy())
    return figures


if __name__ == "__main__":
    main()
