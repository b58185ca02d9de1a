"""The paper's published numbers (Slafer & Marbach 1975, Sec. V) against dualspin.

Tolerances are the ones the issue fixes: the reconstructed Fig. 5 loop gives
about 2 % below the published 134 s; the published damping ratios follow from
the published formula to the paper's rounding.
"""

from __future__ import annotations

import math
import subprocess
import sys
import time

import pytest

from dualspin import analyze, reproduce


def test_example1_tau_dcs_134s(despin):
    n = analyze(despin.vehicle, despin.controller).nutation.to_dict()
    assert abs(n["tau_exact_s"] / 134.0 - 1) < 0.03
    for key in ("tau_published_s", "tau_closed_form_s"):
        assert abs(n[key] / n["tau_exact_s"] - 1) < 0.01, key
    assert 180 < n["phase_deg"] < 270, "phi must lie in the third quadrant"
    assert n["stable"]
    assert n["root_identification"] in ("newton from the closed form", "continuation in the coupling")


def test_example1_all_closed_loop_roots_stable(despin):
    a = analyze(despin.vehicle, despin.controller)
    assert a.loop.closed_loop_stable
    assert a.to_dict()["loop"]["max_real_part"] < 0


def test_example1_reconstruction_values(despin):
    """docs/theory.md: r = 0.009, omega_n = 1.466 rad/s, A ~ 0.735, phi ~ 220 deg."""
    n = analyze(despin.vehicle, despin.controller).nutation.to_dict()
    assert math.isclose(n["r"], 0.009, rel_tol=1e-12)          # 30^2 / (100 * 1000)
    assert math.isclose(n["frequency_rad_s"], 200 / 1000 * 70 * 2 * math.pi / 60, rel_tol=1e-12)
    assert abs(n["gain"] - 0.735) < 0.005
    assert abs(n["phase_deg"] - 220) < 1.0


def test_example2_published_damping_no_notch(pointing_no_notch):
    f = analyze(pointing_no_notch.vehicle, pointing_no_notch.controller).flex_modes[0].to_dict()
    assert abs(f["damping_ratio_published"] - (-0.002)) < 0.0003   # 0.03 percentage points
    assert not f["stable"] and not f["phase_stabilizes"]
    assert abs(f["damping_ratio_closed_form"] / f["damping_ratio_exact"] - 1) < 0.05


def test_example2_published_damping_with_notch(pointing):
    f = analyze(pointing.vehicle, pointing.controller).flex_modes[0].to_dict()
    assert abs(f["damping_ratio_published"] - 0.0055) < 0.0003
    assert f["stable"] and f["phase_stabilizes"]
    assert 180 < f["phase_deg"] < 270                          # "the phase angle lies in the third quadrant"
    assert abs(f["damping_ratio_closed_form"] / f["damping_ratio_exact"] - 1) < 0.05


def test_example2_corrected_not_published_matches_exact(pointing, pointing_no_notch):
    """docs/theory.md: for rho = 0.13 only the corrected formula agrees with the exact root."""
    for d in (pointing, pointing_no_notch):
        f = analyze(d.vehicle, d.controller).flex_modes[0].to_dict()
        err_pub = abs(f["tau_published_s"] / f["tau_exact_s"] - 1)
        err_cor = abs(f["tau_closed_form_s"] / f["tau_exact_s"] - 1)
        assert err_cor < 0.03 < 0.1 < err_pub
        # the published form is low by the factor (1 - rho) exactly
        assert math.isclose(f["tau_published_s"] / f["tau_closed_form_s"], 1 - f["rho"], rel_tol=1e-12)


def test_reproduce_table_rows():
    rep = reproduce()
    d = rep.to_dict()["rows"]
    assert [r["paper"] for r in d] == [134.0, -0.002, 0.0055, 32.0, 0.012, 0.005]
    assert abs(d[0]["exact_vs_paper"]) < 0.03
    assert abs(d[0]["simulated"] / d[0]["exact"] - 1) < 0.02          # Fig. 7 transient vs exact root
    for r in d[1:3]:
        assert abs(r["published_formula"] - r["paper"]) < 0.0003
        assert abs(r["corrected_vs_exact"]) < 0.05
    assert abs(d[3]["exact"] - 32.0) < 1.5                             # Fig. 9: "stable to 32 Hz"
    for r in d[4:]:                                                    # Fig. 10: simulated vs exact root
        assert abs(r["simulated"] / r["exact"] - 1) < 0.03
    assert abs(d[5]["simulated"] - 0.005) < 1e-4
    text = rep.to_text()
    assert "134.0" in text and "-0.200" in text and "+0.550" in text
    assert rep.to_markdown().startswith("| quantity |")


def test_reproduce_out_writes_every_figure_and_the_table(tmp_path):
    t0 = time.perf_counter()           # the bound, 30 s, is 6 times the run's: it holds beside the other worker
    p = subprocess.run([sys.executable, "-m", "dualspin.cli", "reproduce", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert time.perf_counter() - t0 < 30.0
    for name in ("fig3", "fig6", "fig7", "fig9", "fig10"):
        png = (tmp_path / f"{name}.png").read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
        svg = (tmp_path / f"{name}.svg").read_text()
        assert "<svg" in svg and f"Fig. {name[3:]}" in svg.replace("Fig.&#160;", "Fig. ")
    assert not list(tmp_path.glob(".*"))                       # no temporary files left
    import json
    assert len(json.loads((tmp_path / "table.json").read_text())["rows"]) == 6


@pytest.mark.timing
@pytest.mark.xdist_group("reproduce-timed")
def test_reproduce_command_is_fast(shared_cli):
    p = shared_cli("reproduce", timeout=60, fresh=True)   # the README's first command: one run for both tests
    elapsed = p.seconds
    assert p.returncode == 0, p.stderr
    assert "134.0" in p.stdout
    assert elapsed < 5.0, f"dualspin reproduce took {elapsed:.2f} s"
