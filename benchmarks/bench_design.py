"""Design tools: wall time of ``notch`` and ``tune`` (in process, after one warm-up call).

Prints its figures and returns them (``main``, benchmarks/README.md); run ``python benchmarks/bench_design.py``. The cases are those of the issue
on design tools: ``notch`` on the paper's pointing example without its notch (band 10-14 Hz with
the default phase notch, 10-30 Hz with the paper's lead family and 12 dB, and 10-30 Hz with the phase
notch and the loop's low-pass tuned with it, ``--free``), and ``tune`` of two free
keys of example 1, alone and robust over a spin-rate x Ixz box.
"""

from __future__ import annotations

import time

from dualspin import load_example
from dualspin import design as dz

FIGURES: dict = {}


def timed(label, fn):
    t = time.perf_counter()
    out = fn()
    FIGURES[label] = {"value": time.perf_counter() - t, "unit": "s"}
    print(f"  {label}: {FIGURES[label]['value']:.2f} s", flush=True)
    tune = getattr(out, "tune", out)                 # a notch result holds its tune
    FIGURES[f"{label}: candidates"] = {"value": tune.evaluations, "unit": "candidates", "better": "none"}
    return out


def main() -> dict:
    pointing = load_example("paper_pointing_no_notch")
    despin = load_example("paper_despin")
    dz.design_notch(pointing, 0, (10.0, 14.0), maxiter=2)            # warm-up (imports, caches)
    n = timed("notch phase family, 10-14 Hz", lambda: dz.design_notch(pointing, 0, (10.0, 14.0)))
    print(f"    feasible {n.tune.feasible}, {n.tune.evaluations} candidates")
    n = timed("notch leadlag family (12 dB), 10-30 Hz",
              lambda: dz.design_notch(pointing, 0, (10.0, 30.0), family="leadlag", max_hf_gain_db=12.0))
    print(f"    feasible {n.tune.feasible}, {n.tune.evaluations} candidates")
    lp = [dz.parse_free(pointing, "controller.stages.2.omega=40rad/s:800rad/s")]
    n = timed("notch phase family with the low-pass free (12 dB), 10-30 Hz",
              lambda: dz.design_notch(pointing, 0, (10.0, 30.0), max_hf_gain_db=12.0, loop_free=lp))
    print(f"    feasible {n.tune.feasible}, {n.tune.evaluations} candidates")
    free = [dz.parse_free(despin, "controller.gain=0.1:3"), dz.parse_free(despin, "controller.stages.0.tau=0.3:10")]
    cons = [dz.parse_constraint("phase_margin>=30deg")]
    r = timed("tune, two free keys (60 generations)", lambda: dz.tune(despin, free, "nutation", cons))
    print(f"    {r.evaluations} candidates")
    over = [dz.parse_free(despin, "vehicle.spin_rate=60rpm:80rpm", "--over"),
            dz.parse_free(despin, "vehicle.Ixz_payload=20slug*ft**2:40slug*ft**2", "--over")]
    r = timed("tune robust over a 2-key box (8 scenarios)", lambda: dz.tune(despin, free, "nutation", cons, over=over))
    print(f"    {r.evaluations} candidates")
    return FIGURES


if __name__ == "__main__":
    main()
