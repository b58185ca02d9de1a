"""The fused kernels (dualspin.core.kernels) against the numpy path, and one code path for every N.

* agreement: closed forms and exact roots by the kernels equal the stage-by-stage numpy path
  (``kernel=False``) to round-off on seeded random designs (nutation, flexible modes, both, passive
  damping, a transport delay, repeated modes, the Eq. 24 plant) and on hypothesis-drawn ones;
* one code path: a point gives the same bits alone (N = 1, the functions interpreted, no numba) as
  in a batch of thousands (compiled), and the compiled kernels give the same bits for N = 1.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from dualspin import Controller, DualSpinVehicle, analyze, load_example
from dualspin.config import design_from_dict
from dualspin.core import kernels
from dualspin.core.solve import closed_forms, exact_roots, repeated_modes
from dualspin.params import make_batch, one_point

from .conftest import SLUG_FT2

FIELDS = ("coupling", "omega", "H", "s_o", "uncoupled", "seed", "M", "tau_published", "tau_corrected",
          "tau_extra", "uncoupled_net")
RNG = np.random.default_rng(20260513)
N = 400


def _dual_with_modes(delay: bool):
    d = load_example("paper_despin")
    raw = d.raw | {"flex_modes": [{"frequency": "3 Hz", "effective_inertia": "5 slug*ft**2", "zeta": 0.01},
                                  {"frequency": "7 Hz", "effective_inertia": "2 slug*ft**2"}],
                   "passive": {"time_constant": "-400 s"}}
    if delay:
        raw = raw | {"controller": raw["controller"] | {
            "stages": raw["controller"]["stages"] + [{"type": "delay", "time": "0.05 s"}]}}
    return design_from_dict(raw)


def _cases():
    despin, pointing = load_example("paper_despin"), load_example("paper_pointing")
    u = lambda lo, hi: RNG.uniform(lo, hi, N)  # noqa: E731
    return {
        "despin": (despin, {"vehicle.spin_rate": u(2, 12.5), "vehicle.Ixz_payload": u(1, 60) * SLUG_FT2,
                            "controller.gain": u(5, 300), "controller.stages.0.tau": u(0.3, 10)}),
        "pointing": (pointing, {"flex_modes.0.frequency": u(4, 60),
                                "flex_modes.0.effective_inertia": u(0.5, 8) * SLUG_FT2,
                                "flex_modes.0.zeta": u(0, 0.02)}),
        "dual_modes_passive": (_dual_with_modes(False), {"vehicle.spin_rate": u(4, 12),
                                                         "flex_modes.0.frequency": u(0.5, 9)}),
        "dual_modes_delay": (_dual_with_modes(True), {"vehicle.Ixz_payload": u(5, 50) * SLUG_FT2,
                                                      "flex_modes.1.frequency": u(2, 12)}),
    }


CASES = _cases()


def _rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    same = (a == b) | (np.isnan(a) & np.isnan(b))
    with np.errstate(all="ignore"):
        d = np.where(same, 0.0, np.abs(a - b) / np.abs(b))
    return float(np.max(d)) if d.size else 0.0


@pytest.mark.parametrize("name", list(CASES))
def test_closed_forms_equal_the_numpy_path(name):
    d, values = CASES[name]
    b, _ = repeated_modes(make_batch(d, values))
    fast, ref = closed_forms(b), closed_forms(b, kernel=False)
    for f, r in zip(fast, ref):
        for field in FIELDS:
            # the same operations as numpy but its pow(1 - r, 1.5) (here (1 - r) sqrt(1 - r)) and, with a
            # delay, its complex exp (here exp(x) (cos y, sin y)), an ulp apart, which M amplifies
            tol = 1e-12 if "delay" in name else 1e-14 if field == "tau_published" else 1e-15
            assert _rel(getattr(f, field), getattr(r, field)) <= tol, (name, f.name, field)
        np.testing.assert_array_equal(f.zeta, r.zeta)


@pytest.mark.parametrize("name", list(CASES))
@pytest.mark.parametrize("passive", [False, True])
def test_exact_roots_equal_the_numpy_path(name, passive):
    d, values = CASES[name]
    b, _ = repeated_modes(make_batch(d, values))
    modes = closed_forms(b, kernel=False)
    fast, ref = exact_roots(b, modes, passive=passive), exact_roots(b, modes, passive=passive, kernel=False)
    for f, r in zip(fast, ref):
        np.testing.assert_array_equal(f.method, r.method)
        assert _rel(f.root, r.root) <= 1e-12, (name, f.name)


def test_eq24_and_the_fallback_equal_the_numpy_path():
    d, values = CASES["dual_modes_passive"]
    b = make_batch(d, {k: v[:60] for k, v in values.items()})
    for kw in ({"model": "eq24"}, {"force_fallback": True}, {"close": 0.5}):
        fast, ref = exact_roots(b, **kw), exact_roots(b, kernel=False, **kw)
        for f, r in zip(fast, ref):
            np.testing.assert_array_equal(f.method, r.method)
            assert _rel(f.root, r.root) <= 1e-12, kw


def test_repeated_and_uncoupled_modes_keep_their_uncoupled_root():
    d = load_example("paper_pointing")
    raw = d.raw | {"flex_modes": [{"frequency": "15.547 Hz", "effective_inertia": "2 slug*ft**2"},
                                  {"frequency": "15.547 Hz", "effective_inertia": "1.5 slug*ft**2"},
                                  {"frequency": "20 Hz", "effective_inertia": "0 slug*ft**2"}]}
    b, _ = repeated_modes(make_batch(design_from_dict(raw), {"controller.gain": RNG.uniform(50, 120, 40)}))
    modes = closed_forms(b)
    fast, ref = exact_roots(b, modes), exact_roots(b, modes, kernel=False)
    for m, f, r in zip(modes, fast, ref):
        np.testing.assert_array_equal(f.method, r.method)
        assert _rel(f.root, r.root) <= 1e-12
        unc = np.asarray(m.coupling) == 0
        np.testing.assert_array_equal(f.root[unc], m.uncoupled[unc])
    assert sum(np.all(np.asarray(m.coupling) == 0) for m in modes) == 2


# --- one code path for every N --------------------------------------------------------------------

def _all_fields(modes, roots):
    out = [getattr(m, f) for m in modes for f in FIELDS]
    return out + [r.root for r in roots] + [r.method for r in roots]


def _same_bits(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and np.array_equal(a.view(np.uint8), b.view(np.uint8))


@pytest.mark.parametrize("name", list(CASES))
def test_a_point_alone_gives_the_bits_it_gives_in_a_big_batch(name, monkeypatch):
    """N = 1 runs the kernels interpreted (no numba), N = 400 compiled: the same bits, every field."""
    d, values = CASES[name]
    b, _ = repeated_modes(make_batch(d, values))
    monkeypatch.setenv("DUALSPIN_KERNELS", "compiled")
    big_modes = closed_forms(b)
    big = _all_fields(big_modes, exact_roots(b, big_modes, passive=b.has_passive))
    for backend in ("python", "compiled"):
        monkeypatch.setenv("DUALSPIN_KERNELS", backend)
        for i in (0, 7, N - 1):
            one = b.take(np.array([i]))
            modes = closed_forms(one)
            alone = _all_fields(modes, exact_roots(one, modes, passive=b.has_passive))
            for x, y in zip(alone, big):
                assert _same_bits(x, np.asarray(y)[i:i + 1]), (name, backend, i)


def test_interpreted_and_compiled_kernels_give_the_same_bits():
    """The kernels themselves on one batch, delay and passive damping included, and non-physical points."""
    d, values = CASES["dual_modes_delay"]
    vals = {k: v[:40].copy() for k, v in values.items()}
    vals["vehicle.Ixz_payload"][:3] = [0.0, -1.0, 1e9]             # uncoupled, and two non-physical points
    b = make_batch(d, vals, collect_invalid=True)
    pk = kernels.pack(b)
    for k in range(pk.n_modes):
        py = kernels.closed_form_mode(pk, k, prefer="python")
        jit = kernels.closed_form_mode(pk, k, prefer="compiled")
        for f in FIELDS:
            assert _same_bits(py[f], jit[f]), f
        for passive in (False, True):
            for model in ("coupled", "eq24"):
                a = kernels.newton_mode(pk, k, py["seed"], py["uncoupled"], py["coupling"], passive, model,
                                        prefer="python")
                c = kernels.newton_mode(pk, k, py["seed"], py["uncoupled"], py["coupling"], passive, model,
                                        prefer="compiled")
                assert _same_bits(a[0], c[0]) and _same_bits(a[1], c[1]), (k, passive, model)
                a = kernels.continuation_points(pk, py["uncoupled"], passive, model, prefer="python")
                c = kernels.continuation_points(pk, py["uncoupled"], passive, model, prefer="compiled")
                assert all(_same_bits(x, y) for x, y in zip(a, c)), ("continuation", k, passive, model)


@pytest.mark.parametrize("name", ["dual_modes_passive", "dual_modes_delay", "pointing"])
def test_continuation_kernel_takes_the_numpy_steps(name):
    """The fused continuation (solve.continuation's default) against its numpy steps
    (``kernel=False``) from every mode's start, both models, with and without the passive
    dissipation, 32 and 128 steps: the same ok flags and the same roots to round-off."""
    from dualspin.core import solve

    d, values = CASES[name]
    b = make_batch(d, {k: v[:60] for k, v in values.items()})
    modes = closed_forms(b)
    checked = 0
    for m in modes:
        for model in ("coupled", "eq24"):
            for passive in (False, True):
                start = solve._start(b, m, model, passive)
                for steps in (32, 128):
                    fast, ok = solve.continuation(b, start, model, passive, steps)
                    ref, ok_ref = solve.continuation(b, start, model, passive, steps, kernel=False)
                    np.testing.assert_array_equal(ok, ok_ref)
                    assert _rel(fast[ok], ref[ok]) <= 1e-12, (m.name, model, passive, steps)
                    checked += int(ok.sum())
    assert checked > 0.9 * 2 * 2 * 2 * len(modes) * 60


_TIER_UP = """
import numpy as np
from dualspin import load_example
from dualspin.config import design_from_dict
from dualspin.params import make_batch
from dualspin.core import kernels, solve
d = load_example("paper_pointing")
d = design_from_dict(d.raw | {"flex_modes": [
    {"frequency": "15.547 Hz", "effective_inertia": "2 slug*ft**2", "zeta": 0.002},
    {"frequency": "15.5 Hz", "effective_inertia": "1.5 slug*ft**2", "zeta": 0.003}]})
b = make_batch(d, n=1)
m = solve.closed_forms(b)[0]
pk, start = kernels.pack(b), solve._start(b, m, "coupled", False)
kernels.TIER_UP_EVALUATIONS = 1000
first = kernels.continuation_points(pk, start, steps=32)
assert kernels.backend(1) == "python" and not kernels.compiled_loaded()
runs = 1
while not kernels.compiled_loaded() and runs < 100:
    again = kernels.continuation_points(pk, start, steps=32)
    assert all(np.array_equal(x, y) for x, y in zip(first, again))
    runs += 1
assert kernels.compiled_loaded() and kernels.backend(1) == "compiled", runs
last = kernels.continuation_points(pk, start, steps=32)
assert all(x.tobytes() == y.tobytes() for x, y in zip(first, last))
assert first[1][0], "the path is ok"
print(runs, int(first[2][0]))
"""


def test_a_process_of_many_small_continuations_loads_the_compiled_kernels():
    """Small batches run interpreted until the process has spent TIER_UP_EVALUATIONS evaluations of
    Phi on continuations; then the compiled kernels (numba's cache, warm in the suite) take over,
    with the same bits."""
    assert kernels.is_cached()
    p = subprocess.run([sys.executable, "-c", _TIER_UP], capture_output=True, text=True, timeout=300,
                       env={k: v for k, v in os.environ.items() if k != "DUALSPIN_KERNELS"})
    assert p.returncode == 0, p.stderr
    runs, evaluations = map(int, p.stdout.split())
    assert runs == -(-1000 // evaluations) + 1 and 32 < evaluations < 400, p.stdout


def test_small_batches_run_interpreted_and_analyze_never_imports_numba():
    assert kernels.backend(1, None) in ("python", "compiled")
    assert kernels.backend(kernels.COMPILED_MIN_POINTS, None) == "compiled"
    assert kernels.backend(1, None, modes=kernels.COMPILED_MIN_MODES) == "compiled"
    code = ("import sys, dualspin; d = dualspin.load_example('paper_despin'); "
            "a = dualspin.analyze(d.vehicle, d.controller); "
            "assert round(a.nutation.tau_exact, 1) == 131.0; assert 'numba' not in sys.modules, 'numba'")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr


# --- hypothesis: random physical vehicles and controllers ----------------------------------------

@st.composite
def designs(draw):
    Ixx = draw(st.floats(200, 5000))
    Iyy = Ixx * draw(st.floats(0.7, 1.4))
    Izz = draw(st.floats(20, 500))
    Izr = draw(st.floats(50, 4000))
    assume(Izz + Izr <= Ixx + Iyy and abs(Ixx - Iyy) <= Izz + Izr)
    spin = draw(st.floats(2.0, 12.0))
    wn = Izr * spin / math.sqrt(Ixx * Iyy)
    r = draw(st.floats(1e-4, 0.3))
    stages = [{"type": "lead", "tau": draw(st.floats(0.05, 10)) / wn},
              {"type": "lowpass2", "omega": wn * draw(st.floats(2, 30)), "zeta": draw(st.floats(0.3, 1.0))}]
    if draw(st.booleans()):
        stages.append({"type": "integral", "omega": wn * draw(st.floats(0.01, 0.5))})
    c = Controller.from_stages(draw(st.floats(0.01, 50)) * Izz * wn * wn, stages)
    v = DualSpinVehicle(Ixx=Ixx, Iyy=Iyy, Izz_payload=Izz, Izz_rotor=Izr, spin_rate=spin,
                        Ixz_payload=math.sqrt(r * Izz * Ixx))
    return v, c


@settings(max_examples=40, deadline=None)
@given(designs())
def test_random_designs_agree_with_the_numpy_path(design):
    b = one_point(*design)
    fast, ref = closed_forms(b), closed_forms(b, kernel=False)
    for f, r in zip(fast, ref):
        for field in FIELDS:
            assert _rel(getattr(f, field), getattr(r, field)) <= 1e-14, field
    rf, rr = exact_roots(b, ref), exact_roots(b, ref, kernel=False)
    for f, r in zip(rf, rr):
        assert f.method.tolist() == r.method.tolist()
        assert _rel(f.root, r.root) <= 1e-12


def test_flops_are_counted():
    pk = kernels.pack(make_batch(load_example("paper_despin"), n=1))
    f = kernels.flops_per_point(pk, iterations=3.0)
    assert 50 < f["closed_form"] < 200 and 200 < f["newton_iteration"] < 400
    assert f["exact_root"] == pytest.approx(f["setup"] + 3.0 * f["newton_iteration"], abs=1)


def test_is_cached_reads_numbas_index(tmp_path):
    """An empty numba cache says "not compiled" (the CLI then warns of the one-off compilation);
    once the kernels are loaded it says "compiled"."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    out = subprocess.run([sys.executable, "-c", "from dualspin.core import kernels; print(kernels.is_cached())"],
                         env=env, capture_output=True, text=True, check=True).stdout.strip()
    assert out == "False"
    kernels.warm()
    assert kernels.is_cached()


def test_a_design_of_many_modes_gives_the_same_bits_compiled_and_interpreted(monkeypatch):
    """A design of COMPILED_MIN_MODES modes or more runs the compiled kernels even alone (its
    interpreted loops cost more than loading them): the analysis is the interpreted one, bit for bit."""
    import json

    from .test_repeated_modes import _design

    n = kernels.COMPILED_MIN_MODES
    freqs = [float(x) for x in 5 + 75 * np.arange(n) / n]
    d = _design(freqs, ["0.05 slug*ft**2"] * n, [0.01] * n)
    out = {}
    for mode in ("python", "compiled"):
        monkeypatch.setenv("DUALSPIN_KERNELS", mode)
        out[mode] = json.dumps(analyze(d.vehicle, d.controller).to_dict(), sort_keys=True, default=repr)
    assert out["python"] == out["compiled"]
