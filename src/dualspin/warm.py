"""Compile numba's code once, at set-up: ``python -m dualspin.warm`` (``make demo`` runs it).

Two pieces of dualspin are compiled by numba on their first use after installation and then loaded
from numba's cache: the batch kernels of sweeps and Monte Carlo (:mod:`dualspin.core.kernels`,
about 30 s on 2 cores) and the nonlinear simulation (:mod:`dualspin.core.nonlinear`: the single run,
about 3 s, and the batch integrator of the time-domain Monte Carlo, about 3 s more; a vehicle with
a rotor damper compiles one more specialisation on its first run).
Running this module after installing compiles both, so that no user command waits for them. It
prints what it did and how long each took.
"""

from __future__ import annotations

import time


def main() -> None:
    from .core import kernels, nonlinear

    for name, cached, run in (("batch kernels", kernels.is_cached, kernels.warm),
                              ("nonlinear model", nonlinear.is_cached, _simulate_once),
                              ("batch nonlinear model (time-domain Monte Carlo)",
                               lambda: nonlinear.is_cached(batch=True), _monte_carlo_once)):
        if cached():
            print(f"dualspin: {name}: already compiled")
            continue
        t = time.perf_counter()
        run()
        print(f"dualspin: {name}: compiled in {time.perf_counter() - t:.1f} s")


def _simulate_once() -> None:
    """A one-second nonlinear run of the paper's example 1 (compiles the integrator)."""
    from . import load_example
    from .simulate import SimOptions, simulate

    simulate(load_example("paper_despin"), SimOptions(model="nonlinear", duration=1.0))


def _monte_carlo_once() -> None:
    """Two short batch runs of the paper's example 1 (compiles the batch integrator)."""
    from . import load_example
    from .tdmc import _compile_once

    _compile_once(load_example("paper_despin"))


if __name__ == "__main__":
    main()
