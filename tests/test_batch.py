"""The vectorised solver against the per-point solvers: eigenvalues, continuation, closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dualspin import analyze, closed_loop_eigenvalues, load_example, mode_roots
from dualspin.core.solve import CONTINUATION, NEWTON, closed_forms, exact_roots
from dualspin.params import make_batch
from dualspin.config import design_from_dict, set_path

from .conftest import SLUG_FT2, run_with_peak


def _design_at(d, values: dict, i: int):
    raw = d.raw
    for k, v in values.items():
        raw = set_path(raw, k, float(v[i]))
    return design_from_dict(raw)


def _nearest_eigenvalue(d, s):
    lam = closed_loop_eigenvalues(d.vehicle, d.controller, passive=False)
    return lam[np.argmin(np.abs(lam - s))]


RNG = np.random.default_rng(12345)
CASES = {
    "paper_despin": {"vehicle.spin_rate": RNG.uniform(2, 12.5, 60),
                     "vehicle.Ixz_payload": RNG.uniform(1, 60, 60) * SLUG_FT2,
                     "controller.gain": RNG.uniform(5, 300, 60),
                     "controller.stages.0.tau": RNG.uniform(0.3, 10, 60)},
    "paper_pointing": {"flex_modes.0.frequency": RNG.uniform(4, 60, 60),
                       "flex_modes.0.effective_inertia": RNG.uniform(0.5, 8, 60) * SLUG_FT2,
                       "flex_modes.0.zeta": RNG.uniform(0, 0.02, 60)},
}


@pytest.mark.parametrize("name", list(CASES))
def test_batch_roots_equal_per_point_eigenvalues(name):
    d = load_example(name)
    values = CASES[name]
    b = make_batch(d, values)
    roots = exact_roots(b)
    for i in range(b.n):
        di = _design_at(d, values, i)
        for r in roots:
            lam = _nearest_eigenvalue(di, r.root[i])
            assert abs(r.root[i] - lam) <= 1e-9 * abs(lam), (name, i, r.name, r.method[i])


@pytest.mark.parametrize("name", list(CASES))
def test_batch_closed_forms_equal_analyze(name):
    d = load_example(name)
    values = {k: v[:15] for k, v in CASES[name].items()}
    b = make_batch(d, values)
    modes = closed_forms(b)
    for i in range(b.n):
        a = analyze(*(lambda x: (x.vehicle, x.controller))(_design_at(d, values, i)))
        ms = ([a.nutation] if a.nutation else []) + a.flex_modes
        for m, arr in zip(ms, modes):
            assert arr.tau_corrected[i] == pytest.approx(m.closed_form.tau_corrected, rel=1e-12)
            assert arr.tau_published[i] == pytest.approx(m.closed_form.tau_published, rel=1e-12)
            assert arr.M[i] == pytest.approx(m.closed_form.M, rel=1e-10)


def test_fallback_path_agrees_with_newton_path():
    """Forcing every point through the continuation + batched-eigenvalue fallback gives the same roots."""
    d = load_example("paper_despin")
    b = make_batch(d, CASES["paper_despin"])
    fast = exact_roots(b)[0]
    slow = exact_roots(b, force_fallback=True)[0]
    assert np.all(fast.method == NEWTON)
    assert np.all(slow.method == CONTINUATION)
    np.testing.assert_allclose(slow.root, fast.root, rtol=1e-9)


def test_close_modes_fall_back_and_match_continuation():
    """Two nearly coincident flexible modes: flagged, solved by continuation, same as mode_roots."""
    d = load_example("paper_pointing")
    raw = d.raw | {"flex_modes": [{"frequency": "15.547 Hz", "effective_inertia": "2 slug*ft**2"},
                                  {"frequency": "15.548 Hz", "effective_inertia": "1.5 slug*ft**2"}]}
    d2 = design_from_dict(raw)
    b = make_batch(d2, n=1)
    roots = exact_roots(b, close=0.2)
    ref = mode_roots(d2.vehicle, d2.controller, passive=False)
    for r, m in zip(roots, ref):
        assert r.method[0] == CONTINUATION
        assert r.root[0] == pytest.approx(m.root, rel=1e-9)


@pytest.mark.parametrize("model", ["coupled", "eq24"])
@pytest.mark.parametrize("kernel", [False, True], ids=["numpy", "kernel"])
def test_the_continuations_path_tolerance_gives_the_roots_of_a_tight_one(model, kernel, monkeypatch):
    """The continuation's corrector stops at a Newton step of PATH_TOL (1e-10) before the last step
    (where it stops at 1e-13): the roots and their ok flags are those of 1e-13 on every step, to
    round-off, across a crossing of two modes (32, 128 and 512 steps), with fewer evaluations of Phi;
    in the numpy steps (evaluations counted by a wrapper of Phi) and in the fused kernel (which
    counts its own)."""
    from dualspin.core import kernels, solve

    d = load_example("paper_pointing")
    d2 = design_from_dict(d.raw | {"flex_modes": [
        {"frequency": "15.547 Hz", "effective_inertia": "2 slug*ft**2", "zeta": 0.002},
        {"frequency": "15.5 Hz", "effective_inertia": "1.5 slug*ft**2", "zeta": 0.003}]})
    b = make_batch(d2, {"flex_modes.1.frequency": np.linspace(15.3, 15.8, 25)})
    modes = closed_forms(b)
    calls = []
    real = solve.characteristic
    monkeypatch.setattr(solve, "characteristic", lambda *a, **k: calls.append(1) or real(*a, **k))
    out, evaluations = {}, {}
    for tol in (1e-10, 1e-13):
        monkeypatch.setattr(solve, "PATH_TOL", tol)
        calls.clear()
        if kernel:
            runs = [kernels.continuation_points(kernels.pack(b), solve._start(b, m, model, False), False, model,
                                                steps, solve.PATH_TOL) for m in modes for steps in (32, 128, 512)]
            out[tol] = [r[:2] for r in runs]
            evaluations[tol] = sum(int(r[2].sum()) for r in runs)
            assert not calls
        else:
            out[tol] = [solve.continuation(b, solve._start(b, m, model, False), model, False, steps, kernel=False)
                        for m in modes for steps in (32, 128, 512)]
            evaluations[tol] = len(calls)
    for (a, oka), (t, okt) in zip(out[1e-10], out[1e-13]):
        assert np.array_equal(oka, okt) and oka.sum() >= 20
        np.testing.assert_allclose(a[oka], t[okt], rtol=1e-13)
    assert evaluations[1e-10] < 0.95 * evaluations[1e-13], evaluations


def test_batch_with_delay_matches_scalar_exact_root():
    raw = set_path(load_example("paper_despin").raw, "controller.stages",
                   load_example("paper_despin").raw["controller"]["stages"] + [{"type": "delay", "time": "0.2 s"}])
    d = design_from_dict(raw)
    b = make_batch(d, {"vehicle.spin_rate": np.array([5.0, 7.33, 10.0])})
    r = exact_roots(b)[0]
    for i, spin in enumerate([5.0, 7.33, 10.0]):
        di = design_from_dict(set_path(raw, "vehicle.spin_rate", spin))
        assert r.root[i] == pytest.approx(mode_roots(di.vehicle, di.controller, passive=False)[0].root, rel=1e-10)


def test_batch_passive_root_matches_analyze():
    raw = load_example("paper_despin").raw | {"passive": {"time_constant": "-400 s"}}
    d = design_from_dict(raw)
    b = make_batch(d, n=1)
    r = exact_roots(b, passive=True)[0]
    n = analyze(d.vehicle, d.controller).nutation
    assert r.root[0] == pytest.approx(n.net.root, rel=1e-10)


def test_non_physical_points_are_reported_by_key():
    from dualspin import ConfigError
    d = load_example("paper_despin")
    with pytest.raises(ConfigError) as e:
        make_batch(d, {"vehicle.Ixz_payload": np.array([10.0, 1e4])})
    assert e.value.key == "vehicle.Ixz_payload" and "1 of 2" in str(e.value)
    b = make_batch(d, {"vehicle.Ixx": np.array([-1.0, 1000.0])}, collect_invalid=True)
    assert b.valid.tolist() == [False, True] and b.invalid == {"vehicle.Ixx": 1}


def test_closed_form_summary_sweep_streams_in_bounded_memory():
    """A summary-only sweep of 10^7 points (no output file) peaks under 512 MB (about 230 MB): kept
    whole, its 23 float columns alone would take 1.8 GB. The same sweep with the Parquet writer added
    is ``test_parquet_output.test_1e7_point_closed_form_sweep_to_parquet_streams_within_1_GB``."""
    rc, stdout, stderr, peak_kb = run_with_peak("sweep", "paper_despin",
                                                "--vary", "vehicle.spin_rate=20rpm:120rpm:10000",
                                                "--vary", "vehicle.Ixz_payload=5slug*ft**2:50slug*ft**2:1000")
    assert rc == 0, stderr
    assert "10000000 points" in stdout
    assert peak_kb < 512 * 1024, f"peak RSS {peak_kb / 1024:.0f} MB"
    assert math.isfinite(float(stdout.split("nutation.tau_closed_form_s: ")[1].split(" ..")[0]))


def test_strong_coupling_roots_match_per_point_continuation():
    """r from 0.3 to 0.97: the first-order seed is poor, the fallback paths carry the points."""
    d = load_example("paper_despin")
    r = np.array([0.3, 0.6, 0.8, 0.9, 0.97])
    ixz = np.sqrt(r * d.vehicle.Izz_payload * d.vehicle.Ixx)
    b = make_batch(d, {"vehicle.Ixz_payload": ixz})
    roots = exact_roots(b)[0]
    for i, x in enumerate(ixz):
        di = design_from_dict(set_path(d.raw, "vehicle.Ixz_payload", float(x)))
        ref = mode_roots(di.vehicle, di.controller, passive=False, force_continuation=True)[0]
        assert ref.method == "continuation in the coupling"
        assert roots.root[i] == pytest.approx(ref.root, rel=1e-9), (r[i], roots.method[i])
