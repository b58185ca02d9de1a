"""No long first run (issue 13, item 4): on a fresh install (an empty numba cache) the nonlinear
simulation compiles its one entry point in seconds, not the 15-30 s of before, and the freshly
compiled code gives the numbers of the cached code to the last bit."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from dualspin import load_example
from dualspin.simulate import SimOptions, simulate

# one nonlinear simulate in a fresh interpreter: its arrays to argv[1], its figures to stdout
RUN = r"""
import json, sys, time
import numpy as np
from dualspin import load_example
from dualspin.core import nonlinear as nl
from dualspin.simulate import SimOptions, simulate
d = load_example("paper_despin")
cached = nl.is_cached()
cpu = time.process_time()
r = simulate(d, SimOptions(model="nonlinear", duration=900.0))
cpu = time.process_time() - cpu
np.savez(sys.argv[1], omega=r.omega, azimuth=r.azimuth, torque=r.torque, rotor_rate=r.rotor_rate,
         momentum=r.momentum)
print(json.dumps({"cached_before": cached, "cached_after": nl.is_cached(), "cpu_s": cpu,
                  "steps": r.steps, "tau": r.tau_fit}))
"""

KEYS = ("omega", "azimuth", "torque", "rotor_rate", "momentum")

# CPU seconds of the first simulate (compilation included) in a fresh cache: about 2 s now, about
# 12 s before; the bound catches a return of the long compile, not the noise of a busy machine
FIRST_RUN_CPU_LIMIT_S = 8.0


def _run(tmp_path, cache_dir, name):
    out = tmp_path / f"{name}.npz"
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache_dir))
    p = subprocess.run([sys.executable, "-c", RUN, str(out)], capture_output=True, text=True, env=env,
                       timeout=300)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout.strip().splitlines()[-1]), np.load(out)


def test_first_nonlinear_simulate_compiles_in_seconds_and_matches_the_cached_run(tmp_path):
    import numba

    if numba.config.DISABLE_JIT:
        pytest.skip("NUMBA_DISABLE_JIT: nothing is compiled")
    cache_dir = tmp_path / "numba-cache"            # empty: what a fresh install has
    cache_dir.mkdir()
    cold, cold_arrays = _run(tmp_path, cache_dir, "cold")
    assert not cold["cached_before"] and cold["cached_after"]
    assert cold["cpu_s"] < FIRST_RUN_CPU_LIMIT_S, cold
    # one specialisation of one entry point is all that was compiled and cached
    assert [p.name.split("-")[0] for p in cache_dir.rglob("nonlinear.*.nbi")] == ["nonlinear._dop853"]
    assert len(list(cache_dir.rglob("nonlinear.*.nbc"))) == 1

    warm, warm_arrays = _run(tmp_path, cache_dir, "warm")          # loads what the first run cached
    assert warm["cached_before"] and (warm["steps"], warm["tau"]) == (cold["steps"], cold["tau"])
    here = simulate(load_example("paper_despin"), SimOptions(model="nonlinear", duration=900.0))
    assert here.steps == cold["steps"]
    for k in KEYS:   # freshly compiled, loaded from the cache, and this process's: the same bits
        assert np.array_equal(cold_arrays[k], warm_arrays[k]), k
        assert np.array_equal(cold_arrays[k], getattr(here, k)), k


def test_the_plain_vehicle_leaves_the_optional_parts_out_of_its_specialisation():
    """Example 1 (no damper, the ideal motor, a continuous sensor) has none of the optional parts that
    its compiled code would carry; a motor or a sampled sensor brings the hardware terms, at
    IDEAL's numbers for an ideal motor."""
    from dualspin.config import design_from_dict
    from dualspin.core import nonlinear as nl
    from dualspin.params import one_point
    from dualspin.simulate import _nonlinear_params

    d = load_example("paper_despin")
    params = lambda x: _nonlinear_params(x, one_point(x.vehicle, x.controller), True)  # noqa: E731
    P = params(d)
    assert (P.hardware, P.payload_dampers, P.rotor_dampers) == (None, None, None)
    assert (P.torque_limit, P.sensor_bias) == (np.inf, 0.0)          # IDEAL's, as attributes
    motor = params(design_from_dict(dict(d.raw, motor={"torque_limit": 5.0}), "paper_despin.toml"))
    assert motor.hardware == nl.IDEAL._replace(torque_limit=5.0) and motor.torque_limit == 5.0
    sensed = params(design_from_dict(dict(d.raw, sensor={"sample_time": 0.1}), "paper_despin.toml"))
    assert sensed.hardware == nl.IDEAL
