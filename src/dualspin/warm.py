"""Compile numba's code once, at set-up: ``python -m dualspin.warm`` (``make demo`` runs it).

Two pieces of dualspin are compiled by numba on their first use after installation and then loaded
from numba's cache: the batch kernels of sweeps and Monte Carlo (:mod:`dualspin.core.kernels`,
about 30 s on 2 cores) and the nonlinear simulation (:mod:`dualspin.core.nonlinear`: the single run,
compiled per kind of vehicle, about 2-3 s each, here the plain vehicle's and that of a vehicle with a
motor or a sampled sensor; and the batch integrator of the time-domain Monte Carlo, about 3 s more; a
vehicle with dampers compiles its own specialisation on its first run).
Running this module after installing compiles both, so that no user command waits for them. It
prints what it did and how long each took.
"""

from __future__ import annotations

import time


def main() -> None:
    from .core import kernels, nonlinear

    for name, cached, run in (("batch kernels", kernels.is_cached, kernels.warm),
                              ("nonlinear model", _simulate_cached, _simulate_once),
                              ("batch nonlinear model (time-domain Monte Carlo)",
                               lambda: nonlinear.is_cached(batch=True), _monte_carlo_once)):
        if cached():
            print(f"dualspin: {name}: already compiled")
            continue
        t = time.perf_counter()
        run()
        print(f"dualspin: {name}: compiled in {time.perf_counter() - t:.1f} s")


def _designs() -> tuple:
    """The paper's example 1 as it is and with a motor: the plain vehicle and one with hardware."""
    from . import load_example
    from .config import design_from_dict

    d = load_example("paper_despin")
    return d, design_from_dict(dict(d.raw, motor={"torque_limit": 5.0}), "paper_despin.toml")


def _simulate_cached() -> bool:
    """Whether numba's cache holds the single-run integrator of both :func:`_designs`."""
    from .core import nonlinear
    from .params import one_point
    from .simulate import _nonlinear_params

    return all(nonlinear.is_cached(_nonlinear_params(d, one_point(d.vehicle, d.controller), True))
               for d in _designs())


def _simulate_once() -> None:
    """One-second nonlinear runs of :func:`_designs` (compiles the integrator for each)."""
    from .simulate import SimOptions, simulate

    for design in _designs():
        simulate(design, SimOptions(model="nonlinear", duration=1.0))


def _monte_carlo_once() -> None:
    """Two short batch runs of the paper's example 1 (compiles the batch integrator)."""
    from . import load_example
    from .tdmc import _compile_once

    _compile_once(load_example("paper_despin"))


if __name__ == "__main__":
    main()
