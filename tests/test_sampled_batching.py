"""The batched continuation of dualspin.core.sampled.z_roots: every path point's closed-loop matrix and
eigenvalues are those of the point on its own, bit for bit, and the path is computed only when a mode
is tracked."""

from __future__ import annotations

import numpy as np
import pytest

from dualspin import load_example
from dualspin.config import design_from_dict, set_path
from dualspin.core import sampled as zcore
from dualspin.core.plant import rotate_repeated
from dualspin.plant import plant_params
from dualspin.sampled import controller_arrays, discrete_controller


def _loop(base: str, T: float, td: float):
    raw = set_path(set_path(load_example(base).raw, "controller.sample_time", f"{T} s"),
                   "controller.compute_delay", f"{td} s")
    d = design_from_dict(raw)
    p, _ = rotate_repeated(plant_params(d.vehicle, passive=True))
    return p, controller_arrays(discrete_controller(d.controller, d.controller.sampling))


def _bits(x: np.ndarray):
    return x.dtype, x.shape, x.tobytes()


@pytest.mark.parametrize("base, T, td", [("paper_despin", 0.1, 0.0), ("paper_despin", 0.1, 0.04),
                                         ("paper_pointing", 0.005, 0.0), ("paper_pointing", 0.005, 0.005)])
def test_the_batched_path_is_each_point_on_its_own(base, T, td):
    p, ctrl = _loop(base, T, td)
    path = np.linspace(0, 1, 13)[1:]
    M = zcore.closed_loop_z(zcore._scaled(p, path), ctrl, T, td)
    ev = zcore._eigvals(M)
    assert M.shape[0] == len(ev) == path.size
    for j, eps in enumerate(path):
        Mj = zcore.closed_loop_z(zcore._scaled(p, float(eps)), ctrl, T, td)
        assert _bits(M[j]) == _bits(Mj)
        assert _bits(ev[j]) == _bits(np.linalg.eigvals(Mj))
    assert _bits(M[-1]) == _bits(zcore.closed_loop_z(p, ctrl, T, td))       # eps = 1 is the plant itself


def test_eigvals_of_a_stack_keeps_numpy_real_convention_per_matrix():
    c, s = np.cos(0.3), np.sin(0.3)
    stack = np.array([[[0.5, 0.0], [1.0, -0.2]], [[c, -s], [s, c]]])
    real, rot = zcore._eigvals(stack)
    assert _bits(real) == _bits(np.linalg.eigvals(stack[0])) and real.dtype == float
    assert _bits(rot) == _bits(np.linalg.eigvals(stack[1])) and rot.dtype == complex


def test_the_path_is_computed_once_and_only_for_a_tracked_mode(monkeypatch):
    p, ctrl = _loop("paper_despin", 0.1, 0.05)
    calls = []
    batched = zcore._eigvals
    monkeypatch.setattr(zcore, "_eigvals", lambda M: calls.append(M.shape) or batched(M))
    s, modes = zcore.z_roots(p, ctrl, 0.1, 0.05, [], steps=20)
    assert modes == {} and calls == [] and s.size
    T = 0.1
    zcore.z_roots(p, ctrl, T, 0.05, zcore.uncoupled_starts(p, T) * 2, steps=20)
    assert len(calls) == 1 and calls[0][0] == 20
