"""Repeated and near-repeated flexible modes, and any number of modes.

Two modes with one uncoupled root used to report the open-loop root for both, while the
coupled closed loop had a damped root that no mode reported. Now a group of repeated modes
is rotated (one member carries the group's coupling, the others are uncoupled) and reported
as a group with every root; the answer is continuous with the near-repeated one that the
continuation finds, and every mode's root is a closed-loop eigenvalue.
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

import dualspin
from dualspin.cli import main
from dualspin.config import design_from_dict

POINTING = {
    "name": "pointing with two modes",
    "vehicle": {"Izz_payload": "35 slug*ft**2"},
    "controller": {"gain": "85 ft*lbf/deg", "stages": [
        {"type": "lead", "tau": "0.12 s"}, {"type": "integral", "omega": "1 rad/s"},
        {"type": "lowpass2", "omega": "80 rad/s", "zeta": 1.0},
        {"type": "biquad", "omega_num": "80 rad/s", "zeta_num": 0.3, "omega_den": "160 rad/s",
         "zeta_den": 0.6}]},
}


def _design(freqs, inertias=None, zetas=None, extra=None):
    inertias = inertias or ["4.55 slug*ft**2"] * len(freqs)
    zetas = zetas or [0.0] * len(freqs)
    d = json.loads(json.dumps(POINTING))
    d["flex_modes"] = [{"frequency": f"{f!r} Hz", "effective_inertia": i, "zeta": z}
                       for f, i, z in zip(freqs, inertias, zetas)]
    if extra:
        d["controller"].update(extra)
    return design_from_dict(d)


def _roots(a):
    return [complex(m.to_dict()["net_root"]["re"], m.to_dict()["net_root"]["im"]) for m in a.flex_modes]


def _is_eigenvalue(z, eig, rel=1e-8):
    return np.min(np.abs(eig - z)) <= rel * abs(z)


def test_identical_pair_reports_both_closed_loop_roots():
    d = _design([15.547, 15.547])
    a = dualspin.analyze(d.vehicle, d.controller)
    eig = dualspin.closed_loop_eigenvalues(d.vehicle, d.controller)
    r0, r1 = _roots(a)
    assert abs(r0 - r1) > 1.0                          # two roots, not one reported twice
    assert _is_eigenvalue(r0, eig) and _is_eigenvalue(r1, eig)
    coupled = min((r0, r1), key=lambda z: z.real)
    assert coupled.real < -1.0 and coupled.imag > 110   # the damped coupled combination (-1.198+114.25j)
    uncoupled = max((r0, r1), key=lambda z: z.real)
    assert uncoupled == pytest.approx(2j * np.pi * 15.547, abs=1e-9)
    rep = a.flex_modes[0].to_dict()["repeated"]
    assert rep == a.flex_modes[1].to_dict()["repeated"]
    assert rep["modes"] == ["flex_modes.0", "flex_modes.1"]
    assert rep["rho_total"] == pytest.approx(2 * 4.55 / 35, rel=1e-12)
    assert sorted(complex(z["re"], z["im"]).imag for z in rep["net_roots"]) == sorted([r0.imag, r1.imag])


def test_the_coupled_member_of_a_pair_is_one_mode_with_the_summed_inertia():
    """Rotating a repeated pair is exact: its coupled root is the root of one mode with delta^2 summed."""
    pair = _design([12.0, 12.0], ["3 slug*ft**2", "1.5 slug*ft**2"], [0.004, 0.004])
    one = _design([12.0], ["4.5 slug*ft**2"], [0.004])
    a, b = (dualspin.analyze(x.vehicle, x.controller) for x in (pair, one))
    coupled = [m for m in a.flex_modes if m.data["rho"] > 0]
    assert len(coupled) == 1
    assert coupled[0].to_dict()["net_root"] == pytest.approx(b.flex_modes[0].to_dict()["net_root"], rel=1e-10)
    other = [m for m in a.flex_modes if m.data["rho"] == 0][0]
    w = 2 * np.pi * 12.0
    assert complex(other.data["net_root_re"], other.data["net_root_im"]) == pytest.approx(
        -0.004 * w + 1j * w * np.sqrt(1 - 0.004**2), rel=1e-12)
    assert other.verdict["loop_effect"] == "none"


@pytest.mark.parametrize("rel", [1e-12, 1e-10, 3e-9, 1e-7, 1e-5])
def test_near_repeated_pair_is_continuous_with_the_repeated_one(rel):
    """Inside the rotation's tolerance (1e-9) and outside it (continuation), the same two roots."""
    exact = _roots(dualspin.analyze(*_vc(_design([15.547, 15.547]))))
    near_d = _design([15.547, 15.547 * (1 + rel)])
    near = _roots(dualspin.analyze(*_vc(near_d)))
    eig = dualspin.closed_loop_eigenvalues(near_d.vehicle, near_d.controller)
    assert all(_is_eigenvalue(z, eig) for z in near)
    assert abs(near[0] - near[1]) > 1.0
    tol = max(1e-8, 30 * rel) * abs(exact[0])
    assert abs(near[0] - exact[0]) < tol and abs(near[1] - exact[1]) < tol


def _vc(d):
    return d.vehicle, d.controller


def test_three_repeated_modes_and_a_digital_loop():
    d = _design([9.0, 9.0, 9.0], ["1 slug*ft**2", "2 slug*ft**2", "0.5 slug*ft**2"], [0.002] * 3,
                extra={"sample_time": "0.004 s"})
    a = dualspin.analyze(d.vehicle, d.controller)
    roots = _roots(a)
    eig = dualspin.closed_loop_eigenvalues(d.vehicle, d.controller)
    assert all(_is_eigenvalue(z, eig) for z in roots)
    assert sum(m.data["rho"] > 0 for m in a.flex_modes) == 1
    smp = [complex(m["net_root"]["re"], m["net_root"]["im"]) for m in a.sampled["modes"]]
    assert len({round(z.imag, 6) for z in smp}) == 2      # the coupled root and the (double) uncoupled one
    assert sum(abs(z.real + 0.002 * 2 * np.pi * 9) < 1e-9 for z in smp) == 2


def test_repeated_pair_on_the_command_line(tmp_path, capsys):
    d = _design([15.547, 15.547])
    from dualspin.config import to_toml
    f = tmp_path / "pair.toml"
    f.write_text(to_toml(d.raw))
    assert main(["analyze", str(f)]) == 0
    out, err = capsys.readouterr()
    assert err == ""
    assert out.count("repeated mode") == 2 and "-1.198+114.25j" in out
    assert "the loop none it" not in out and "-0.0000%" not in out


def test_repeated_modes_in_a_sweep_cross_without_a_jump(capsys):
    """A sweep of one mode's frequency through the other's: every point's roots are eigenvalues."""
    from dualspin.params import make_batch
    from dualspin.results import evaluate_batch
    from dualspin.core.solve import closed_loop_eigenvalues
    d = _design([15.547, 15.547])
    f = 15.547 * np.array([0.99, 0.999999, 1.0, 1.000001, 1.01])
    b = make_batch(d, {"flex_modes.0.frequency": f})
    cols, _ = evaluate_batch(b)
    eig = closed_loop_eigenvalues(b, passive=False)
    for i in range(len(f)):
        for m in ("flex_modes.0", "flex_modes.1"):
            z = cols[f"{m}.net_root_re"][i] + 1j * cols[f"{m}.net_root_im"][i]
            assert _is_eigenvalue(z, eig[i])
    assert list(cols["flex_modes.0.repeated_group"]) == [0, 0, 1, 0, 0]


@pytest.mark.parametrize("n_modes", [40, pytest.param(200, marks=pytest.mark.slow)])
def test_any_number_of_modes(n_modes):
    """No argument-count limit and no overflow: 200 modes from 5 to 80 Hz, every root an eigenvalue."""
    freqs = [float(x) for x in 5 + 75 * np.arange(n_modes) / n_modes]
    d = _design(freqs, ["0.05 slug*ft**2"] * n_modes, [0.01] * n_modes)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        a = dualspin.analyze(d.vehicle, d.controller)
    eig = dualspin.closed_loop_eigenvalues(d.vehicle, d.controller)
    roots = _roots(a)
    assert len(roots) == n_modes
    assert all(_is_eigenvalue(z, eig, 1e-7) for z in roots)
    assert len({round(z.imag, 6) for z in roots}) == n_modes      # each mode its own root
    assert a.loop.to_dict()["closed_loop_stable"] == all(m.stable for m in a.flex_modes)


def _slopes_by_eigenvalues(d, roots, step=1e-3):
    """d(-Re s)/d(ln K) of each root from the closed-loop eigenvalues at K (1 -+ step): the
    eigenvalue nearest each design root at both gains (an eigenvalue problem, not Phi's Newton)."""
    from dataclasses import replace

    from dualspin.core.solve import closed_loop_eigenvalues
    from dualspin.params import one_point

    b = one_point(d.vehicle, d.controller)
    two = b.take(np.array([0, 0]))
    two = replace(two, num=[np.asarray(x) * np.array([1 - step, 1 + step]) for x in two.num])
    lam = closed_loop_eigenvalues(two, passive=two.has_passive)
    out = []
    for s in roots:
        z = [lam[i][np.argmin(np.abs(lam[i] - s))] for i in (0, 1)]
        out.append(-(z[1].real - z[0].real) / np.log((1 + step) / (1 - step)))
    return out


def _analyzed_slopes(d, monkeypatch):
    """The analysis of ``d`` and the gain slopes it used (``analysis.gain_slopes``' return)."""
    from dualspin import analysis

    seen = []
    real = analysis.gain_slopes
    monkeypatch.setattr(analysis, "gain_slopes", lambda *a, **k: seen.append(real(*a, **k)) or seen[-1])
    a = dualspin.analyze(d.vehicle, d.controller)
    return a, seen[0]


@pytest.mark.parametrize("rel", [1e-5, 1e-3, 3e-2])
def test_gain_slopes_follow_each_modes_own_root(rel, monkeypatch):
    """Two modes near one frequency: each slope of the exact root locus (followed from the design
    root by Newton at K (1 -+ 1e-3)) is that of the mode's own closed-loop eigenvalue, and equals
    the slope from both gains solved from the start (closed forms, continuation)."""
    from dualspin.analysis import GAIN_STEP, gain_slopes
    from dualspin.params import one_point

    d = _design([15.547, 15.547 * (1 + rel)], zetas=[0.002, 0.003])
    a, slopes = _analyzed_slopes(d, monkeypatch)
    want = _slopes_by_eigenvalues(d, _roots(a), GAIN_STEP)
    scratch = gain_slopes(one_point(d.vehicle, d.controller))     # without the roots: from the start
    assert len(slopes) == len(want) == len(scratch) == 2
    assert slopes == pytest.approx(want, rel=1e-4, abs=1e-12)
    assert scratch == pytest.approx(want, rel=1e-4, abs=1e-12)
    assert all(abs(x) > 1e-6 for x in want)                   # slopes that say something


def test_an_uncoupled_member_of_a_repeated_pair_has_no_gain_slope(monkeypatch):
    """Its root is the uncoupled root at every gain: slope 0, and no advice about the gain."""
    a, slopes = _analyzed_slopes(_design([15.547, 15.547], zetas=[0.002, 0.002]), monkeypatch)
    k = [i for i, m in enumerate(a.flex_modes) if m.data["rho"] == 0][0]
    assert slopes[k] == 0.0 and slopes[1 - k] != 0.0
    assert not any("ln K" in x for x in a.flex_modes[k].verdict["advice"])


TWIN = {
    "name": "twin panels",
    "vehicle": {"Ixx": "900 kg*m**2", "Iyy": "860 kg*m**2", "Izz_payload": "150 kg*m**2",
                "Izz_rotor": "420 kg*m**2", "Ixz_payload": "18 kg*m**2", "spin_rate": "55 rpm"},
    "controller": {"gain": "120 N*m/rad", "stages": [
        {"type": "lead", "tau": "2.5 s"}, {"type": "integral", "omega": "0.08 rad/s"},
        {"type": "lowpass2", "omega": "7 rad/s", "zeta": 0.6}]},
    "flex_modes": [{"frequency": "2.2 Hz", "effective_inertia": "12 kg*m**2", "zeta": 0.003},
                   {"frequency": "2.203 Hz", "effective_inertia": "9 kg*m**2", "zeta": 0.003}],
    "passive": {"payload_time_constant": "3000 s"},
}


def test_loop_open_roots_of_a_close_pair_beside_nutation_are_each_modes_own():
    """Found on a dual-spin vehicle with two panel modes 0.003 Hz apart: with the loop open, a Newton
    from each mode's own dipole put mode 0 on the nutation root and mode 1 on mode 0's, and the
    loop's contribution (loop_rate_per_s) and the verdicts were read against them. Independently:
    the eigenvalues of the loop-open plant followed from each mode's uncoupled root as the couplings
    grow from 0 (Ixz and each delta scaled by sqrt(eps), 400 steps, nearest eigenvalue each step)
    end where ``analyze --json`` puts each mode's loop-open root."""
    from dataclasses import replace

    from dualspin.core import solve
    from dualspin.params import make_batch

    d = design_from_dict(TWIN)
    eps = np.linspace(0.0, 1.0, 401)
    b = make_batch(d, {"vehicle.Ixz_payload": np.sqrt(eps) * 18.0,
                       "flex_modes.0.effective_inertia": eps * 12.0, "flex_modes.1.effective_inertia": eps * 9.0})
    off = replace(b, num=[np.zeros(b.n)], den=[np.ones(b.n)], delay=np.zeros(b.n))
    lam = solve.closed_loop_eigenvalues(off, passive=True)
    tracked = []
    for m in solve.closed_forms(b.take(np.array([0]))):
        z = complex(m.uncoupled_net[0] if m.uncoupled_net is not None else m.uncoupled[0])
        for row in lam:
            z = row[np.argmin(np.abs(row - z))]
        tracked.append(z)
    assert min(abs(x - y) for i, x in enumerate(tracked) for y in tracked[:i]) > 1e-3 * abs(tracked[0])
    j = dualspin.analyze(d.vehicle, d.controller, d.name, motor=d.motor).to_dict()     # what analyze --json prints
    rows = [j["nutation"]] + j["flex_modes"]
    for z, row in zip(tracked, rows):
        assert abs(complex(row["open_root_re"], row["open_root_im"]) - z) <= 1e-9 * abs(z), (row, z)
