"""``dualspin sweep`` and ``dualspin montecarlo`` through the command line (docs/reference.md, "Command line").

Bad input: exit status 2, exactly one line on stderr naming the offending key or
option, no traceback, nothing on stdout, and no output file (nor a ``.tmp``/``.part``
leftover) when ``--csv``/``--plot`` were given.

Working runs: strict JSON with the contract keys; grid order (first key fastest) and
SI values derived by hand; exact tau checked point by point against ``dualspin.analyze``
on the same design built independently from the raw configuration; the CSV equal to the
JSON; the paper's stability boundary of example 2 (32 Hz with the notch, below the
nominal 15.547 Hz without); Monte Carlo reproducible with its seed and independent of
the number of threads.
"""

from __future__ import annotations

import contextlib
import io
import itertools
import json
import math
import re
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dualspin import analyze
from dualspin.cli import main
from dualspin.config import design_from_dict, load_example, set_path

from . import forkcli
from .conftest import RPM, SLUG_FT2
from .test_cli_errors import names_key

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _main(*argv) -> tuple[int, str, str]:
    """Run the CLI in-process; (exit status, stdout, stderr). argparse errors exit via SystemExit."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main([str(a) for a in argv])
        except SystemExit as e:
            rc = e.code
    return rc, out.getvalue(), err.getvalue()


def _strict_loads(text: str):
    def bad(c):
        raise ValueError(f"non-strict JSON constant {c}")
    return json.loads(text, parse_constant=bad)


def _assert_bad_input(rc, out: str, err: str, key: str | None, *needles: str) -> str:
    """Exit 2, nothing on stdout, one stderr line without traceback naming ``key``."""
    assert rc == 2, f"exit status {rc}, stderr: {err!r}"
    assert out == "", f"something on stdout: {out!r}"
    assert "Traceback" not in err
    assert err.endswith("\n") and err.count("\n") == 1, f"stderr is not one line: {err!r}"
    line = err.rstrip("\n")
    # our own errors start "dualspin: error:", argparse's "dualspin sweep: error:"
    assert line.startswith("dualspin") and "error:" in line, line
    assert "internal error" not in line, line
    if key is not None:
        assert names_key(line, key), f"{key!r} not named in {line!r}"
    for n in needles:
        assert n in line, f"{n!r} not in {line!r}"
    return line


def _assert_no_files(directory: Path) -> None:
    left = sorted(os.listdir(directory))   # os.listdir shows dot files (.F.tmp, .F.part.png)
    assert left == [], f"files left behind: {left}"


SPIN = "vehicle.spin_rate=20rpm:120rpm:3"
IXZ_BAD = "vehicle.Ixz_payload=10slug*ft**2:400slug*ft**2:5"   # r = 400^2/(100*1000) = 1.6 at the end

# (id, CONFIG, sweep arguments after CONFIG ("PLOT": the --plot target), key/option the message
#  names, other substrings, whether --plot may be added to the command)
SWEEP_CASES = [
    ("unknown-key", "paper_despin", ["--vary", "vehicle.bogus=1:2:3"], "vehicle.bogus", [], True),
    ("key-in-no-section", "paper_despin", ["--vary", "controller.stages.9.tau=1s:2s:3"],
     "controller.stages.9.tau", [], True),
    ("flex-key-on-body-without-modes", "paper_despin", ["--vary", "flex_modes.0.frequency=5Hz:10Hz:3"],
     "flex_modes.0.frequency", [], True),
    ("wrong-dimension", "paper_despin", ["--vary", "vehicle.spin_rate=1s:2s:5"],
     "vehicle.spin_rate", ["dimension"], True),
    ("wrong-dimension-stop-only", "paper_despin", ["--vary", "vehicle.spin_rate=20rpm:2s:5"],
     "vehicle.spin_rate", ["dimension"], True),
    ("unparsable-start", "paper_despin", ["--vary", "vehicle.spin_rate=fast:120rpm:5"],
     "vehicle.spin_rate", [], True),
    ("N-is-1", "paper_despin", ["--vary", "vehicle.spin_rate=20rpm:120rpm:1"], "vehicle.spin_rate", ["N"], True),
    ("N-is-0", "paper_despin", ["--vary", "vehicle.spin_rate=20rpm:120rpm:0"], "vehicle.spin_rate", ["N"], True),
    ("N-negative", "paper_despin", ["--vary", "vehicle.spin_rate=20rpm:120rpm:-4"],
     "vehicle.spin_rate", ["N"], True),
    ("N-not-integer", "paper_despin", ["--vary", "vehicle.spin_rate=20rpm:120rpm:2.5"],
     "vehicle.spin_rate", ["N", "integer"], True),
    ("N-not-a-number", "paper_despin", ["--vary", "vehicle.spin_rate=20rpm:120rpm:ten"],
     "vehicle.spin_rate", ["N", "integer"], True),
    ("vary-without-equals", "paper_despin", ["--vary", "vehicle.spin_rate"], "--vary", [], True),
    ("vary-missing-N", "paper_despin", ["--vary", "vehicle.spin_rate=20rpm:120rpm"], "--vary", [], True),
    ("vary-missing-key", "paper_despin", ["--vary", "=20rpm:120rpm:3"], "--vary", [], True),
    ("vary-missing-start", "paper_despin", ["--vary", "vehicle.spin_rate=:120rpm:3"], "--vary", [], True),
    ("vary-missing-stop", "paper_despin", ["--vary", "vehicle.spin_rate=20rpm::3"], "--vary", [], True),
    ("vary-empty", "paper_despin", ["--vary", ""], "--vary", [], True),
    ("vary-unknown-spacing", "paper_despin", ["--vary", "vehicle.spin_rate=20rpm:120rpm:3:cubic"],
     "--vary", [], True),
    ("log-zero-start", "paper_despin", ["--vary", "vehicle.spin_rate=0rpm:120rpm:3:log"],
     "vehicle.spin_rate", ["log"], True),
    ("log-negative-start", "paper_despin", ["--vary", "vehicle.Ixz_payload=-10slug*ft**2:40slug*ft**2:3:log"],
     "vehicle.Ixz_payload", ["log"], True),
    ("grid-non-physical-at-end", "paper_despin", ["--vary", IXZ_BAD], "vehicle.Ixz_payload", ["r "], True),
    # r = 310^2/(100*900) = 1.07 only at the corner (310, 900) of a 2-D grid; the other key is fine alone
    ("grid-non-physical-one-corner", "paper_despin",
     ["--vary", "vehicle.Ixz_payload=10slug*ft**2:310slug*ft**2:3",
      "--vary", "vehicle.Ixx=1000slug*ft**2:900slug*ft**2:3"], "vehicle.Ixz_payload", ["r "], True),
    ("grid-negative-inertia", "paper_despin", ["--vary", "vehicle.Ixx=-10slug*ft**2:1000slug*ft**2:3"],
     "vehicle.Ixx", [], True),
    ("grid-negative-frequency", "paper_pointing", ["--vary", "flex_modes.0.frequency=-5Hz:60Hz:3"],
     "flex_modes.0.frequency", [], True),
    ("same-key-twice", "paper_despin", ["--vary", SPIN, "--vary", "vehicle.spin_rate=30rpm:40rpm:2"],
     "--vary", ["twice"], True),
    ("y-without-plot", "paper_despin", ["--vary", SPIN, "--y", "nutation.tau_exact_s"], "--y", ["--plot"], False),
    ("y-unknown-column", "paper_despin", ["--vary", SPIN, "--exact", "--plot", "PLOT", "--y", "nutation.bogus"],
     "--y", ["nutation.bogus"], True),
    # the exact columns exist only with --exact
    ("y-exact-column-without-exact", "paper_despin",
     ["--vary", SPIN, "--plot", "PLOT", "--y", "nutation.tau_exact_s"], "--y", ["nutation.tau_exact_s"], True),
    ("chunk-zero", "paper_despin", ["--vary", SPIN, "--chunk", "0"], "--chunk", [], True),
    ("chunk-not-integer", "paper_despin", ["--vary", SPIN, "--chunk", "1.5"], "--chunk", ["integer"], True),
    ("workers-zero", "paper_despin", ["--vary", SPIN, "--workers", "0"], "--workers", [], True),
    ("no-vary", "paper_despin", [], "--vary", [], True),
]


@pytest.mark.parametrize("files", [False, True], ids=["stdout", "csv+plot"])
@pytest.mark.parametrize("case_id, config, args, key, needles, may_plot", SWEEP_CASES,
                         ids=[c[0] for c in SWEEP_CASES])
def test_sweep_bad_input(tmp_path, monkeypatch, case_id, config, args, key, needles, may_plot, files):
    monkeypatch.chdir(tmp_path)
    csv, png = tmp_path / "sweep.csv", tmp_path / "sweep.png"
    argv = ["sweep", config, *[png if a == "PLOT" else a for a in args], "--json"]
    if files:
        argv += ["--csv", csv]
        if may_plot and "PLOT" not in args:
            argv += ["--plot", png]
    rc, out, err = _main(*argv)
    _assert_bad_input(rc, out, err, key, *needles)
    assert not csv.exists() and not png.exists()
    _assert_no_files(tmp_path)


def test_sweep_non_physical_grid_message(tmp_path):
    """The message says what is wrong (r >= 1) and quotes a value of the offending key."""
    rc, out, err = _main("sweep", "paper_despin", "--vary", IXZ_BAD)
    line = _assert_bad_input(rc, out, err, "vehicle.Ixz_payload", ">= 1")
    # 400 slug ft^2 in SI
    assert f"{400 * SLUG_FT2:.6g}" in line, line


@pytest.mark.parametrize("plot", ["sweep.xyz", "sweep"], ids=["unknown-extension", "no-extension"])
def test_sweep_bad_plot_format(tmp_path, plot):
    """A file name matplotlib cannot write is bad input (not an internal error), found before the
    sweep runs, and leaves no CSV either."""
    rc, out, err = _main("sweep", "paper_despin", "--vary", SPIN, "--csv", tmp_path / "s.csv",
                         "--plot", tmp_path / plot)
    _assert_bad_input(rc, out, err, "--plot")
    _assert_no_files(tmp_path)


def test_sweep_missing_config(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    f = tmp_path / "does_not_exist.toml"
    rc, out, err = _main("sweep", f, "--vary", SPIN, "--csv", tmp_path / "s.csv", "--plot", tmp_path / "s.png")
    _assert_bad_input(rc, out, err, None, str(f), "not found")
    _assert_no_files(tmp_path)


def test_sweep_bad_input_subprocess(tmp_path):
    """The same for real: a separate process, its real stderr, the CSV target absent."""
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    p = forkcli.run(["sweep", "paper_despin", "--vary", IXZ_BAD, "--csv", "s.csv", "--plot", "s.png"], cwd=tmp_path,
                    env=env, timeout=120)
    _assert_bad_input(p.returncode, p.stdout, p.stderr, "vehicle.Ixz_payload")
    _assert_no_files(tmp_path)


# A real connection attempt to a closed loopback port, with the timeout shortened from the
# CLI's 10 s (connect's default) so the test stays fast.
_DASK_CODE = ("import sys; import dualspin.distributed as dd; dd.connect.__defaults__ = (1.5,); "
              "from dualspin.cli import main; sys.exit(main(sys.argv[1:]))")


@pytest.mark.parametrize("command", [
    ["sweep", "paper_despin", "--vary", SPIN, "--csv", "s.csv"],
    ["montecarlo", "paper_despin", "--samples", "10", "--disperse", "vehicle.spin_rate=uniform(60rpm,80rpm)"],
], ids=["sweep", "montecarlo"])
def test_unreachable_dask_scheduler(tmp_path, command):
    pytest.importorskip("dask.distributed")
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    p = subprocess.run([sys.executable, "-c", _DASK_CODE, *command, "--dask", "tcp://127.0.0.1:1", "--json"],
                       capture_output=True, text=True, check=False, cwd=tmp_path, env=env, timeout=120)
    _assert_bad_input(p.returncode, p.stdout, p.stderr, "--dask", "127.0.0.1:1")
    _assert_no_files(tmp_path)


# --- montecarlo: bad input ------------------------------------------------------------------

UNI = "vehicle.spin_rate=uniform(60rpm,80rpm)"

# (id, --disperse texts, extra arguments, key/option named, other substrings)
MC_CASES = [
    ("unknown-key", ["vehicle.bogus=normal(1,2)"], [], "vehicle.bogus", []),
    ("key-in-no-section", ["controller.stages.9.tau=normal(1 s, 0.1 s)"], [], "controller.stages.9.tau", []),
    ("wrong-dimension", ["vehicle.Ixz_payload=normal(30 s, 5 s)"], [], "vehicle.Ixz_payload", ["dimension"]),
    ("wrong-dimension-trailing-unit", ["vehicle.Ixz_payload=normal(30, 5) s"], [], "vehicle.Ixz_payload",
     ["dimension"]),
    ("wrong-dimension-sd-only", ["vehicle.Ixz_payload=normal(30 slug*ft**2, 5 s)"], [], "vehicle.Ixz_payload",
     ["dimension"]),
    ("sd-zero", ["vehicle.Ixz_payload=normal(30 slug*ft**2, 0 slug*ft**2)"], [], "vehicle.Ixz_payload",
     ["standard deviation"]),
    ("sd-negative", ["vehicle.Ixz_payload=normal(30 slug*ft**2, -5 slug*ft**2)"], [], "vehicle.Ixz_payload",
     ["standard deviation"]),
    ("uniform-lo-above-hi", ["vehicle.spin_rate=uniform(80rpm,60rpm)"], [], "vehicle.spin_rate", ["LO < HI"]),
    ("uniform-lo-equals-hi", ["vehicle.spin_rate=uniform(70rpm,70rpm)"], [], "vehicle.spin_rate", ["LO < HI"]),
    # 1 rad/s = 9.55 rpm < 60 rpm although 60 > 1 as bare numbers
    ("uniform-lo-above-hi-mixed-units", ["vehicle.spin_rate=uniform(60rpm,1rad/s)"], [], "vehicle.spin_rate",
     ["LO < HI"]),
    ("unknown-distribution", ["vehicle.spin_rate=gamma(1,2)"], [], "--disperse", ["gamma"]),
    ("no-equals", ["vehicle.spin_rate"], [], "--disperse", []),
    ("one-argument", ["vehicle.spin_rate=normal(70rpm)"], [], "--disperse", []),
    ("unclosed-parenthesis", ["vehicle.spin_rate=normal(70rpm,5rpm"], [], "--disperse", []),
    ("no-parentheses", ["vehicle.spin_rate=normal 70rpm,5rpm"], [], "--disperse", []),
    ("missing-key", ["=normal(70rpm,5rpm)"], [], "--disperse", []),
    ("empty", [""], [], "--disperse", []),
    ("samples-zero", [UNI], ["--samples", "0"], "--samples", []),
    ("samples-negative", [UNI], ["--samples", "-3"], "--samples", []),
    ("samples-not-integer", [UNI], ["--samples", "2.5"], "--samples", ["integer"]),
    ("samples-not-a-number", [UNI], ["--samples", "ten"], "--samples", ["integer"]),
    # every draw is a negative inertia: nothing to redraw into
    ("mostly-non-physical", ["vehicle.Izz_payload=normal(-100 slug*ft**2, 1 slug*ft**2)"], [],
     "vehicle.Izz_payload", ["non-physical"]),
    ("same-key-twice", [UNI, "vehicle.spin_rate=normal(70rpm,1rpm)"], [], "--disperse", ["twice"]),
    ("chunk-zero", [UNI], ["--chunk", "0"], "--chunk", []),
    ("seed-not-integer", [UNI], ["--seed", "x"], "--seed", []),
    ("no-disperse", [], [], "--disperse", []),
]


@pytest.mark.parametrize("json_flag", [[], ["--json"]], ids=["text", "json"])
@pytest.mark.parametrize("case_id, disperse, extra, key, needles", MC_CASES, ids=[c[0] for c in MC_CASES])
def test_montecarlo_bad_input(tmp_path, monkeypatch, case_id, disperse, extra, key, needles, json_flag):
    monkeypatch.chdir(tmp_path)
    argv = ["montecarlo", "paper_despin"]
    if "--samples" not in extra:
        argv += ["--samples", "50"]
    for x in disperse:
        argv += ["--disperse", x]
    rc, out, err = _main(*argv, *extra, *json_flag)
    _assert_bad_input(rc, out, err, key, *needles)
    _assert_no_files(tmp_path)


def test_montecarlo_missing_config(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    f = tmp_path / "nope.toml"
    rc, out, err = _main("montecarlo", f, "--samples", "10", "--disperse", UNI, "--json")
    _assert_bad_input(rc, out, err, None, str(f), "not found")


def test_montecarlo_bad_input_subprocess(tmp_path):
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    p = forkcli.run(["montecarlo", "paper_despin", "--samples", "100", "--disperse",
                     "vehicle.Izz_payload=normal(-100 slug*ft**2, 1 slug*ft**2)", "--json"], cwd=tmp_path, env=env,
                    timeout=120)
    _assert_bad_input(p.returncode, p.stdout, p.stderr, "vehicle.Izz_payload")


# --- sweep: working runs --------------------------------------------------------------------

SPIN_GRID = "vehicle.spin_rate=20rpm:120rpm:11"
IXZ_GRID = "vehicle.Ixz_payload=10slug*ft**2:40slug*ft**2:4"
SWEEP_2D = ["sweep", "paper_despin", "--vary", SPIN_GRID, "--vary", IXZ_GRID, "--exact"]
SPINS = np.linspace(20, 120, 11) * RPM            # rad/s
IXZS = np.linspace(10, 40, 4) * SLUG_FT2          # kg m^2


@pytest.fixture(scope="module")
def sweep2d():
    rc, out, err = _main(*SWEEP_2D, "--json")
    assert rc == 0, err
    # nothing but progress lines (shown when the run is slow) and, on a fresh install's first exact
    # sweep, the note that the batch kernels are being compiled
    assert all(re.fullmatch(r"sweep: +[\d.]+ % \(\d+/\d+, [\d.]+ s\)", ln)
               or ln.startswith("dualspin: compiling the batch kernels (first run after installation only")
               for ln in err.splitlines()), err
    return _strict_loads(out)


def _design_at(example: str, point: dict, keys):
    """The design at a sweep point, built independently: raw table, dotted keys set to SI numbers."""
    raw = load_example(example).raw
    for k in keys:
        raw = set_path(raw, k, point[k])
    return design_from_dict(raw)


def test_sweep_json_keys_and_grid_order(sweep2d):
    keys = ["vehicle.spin_rate", "vehicle.Ixz_payload"]
    assert sweep2d["keys"] == keys
    assert isinstance(sweep2d["boundaries"], list)
    pts = sweep2d["points"]
    assert len(pts) == 11 * 4
    for p in pts:
        assert set(keys) <= p.keys()
        for k in ("nutation.tau_exact_s", "nutation.tau_closed_form_s"):
            assert isinstance(p[k], float) and math.isfinite(p[k]), (k, p[k])
    assert pts[0]["vehicle.spin_rate"] == pytest.approx(20 * 2 * math.pi / 60, rel=1e-12)
    assert pts[0]["vehicle.Ixz_payload"] == pytest.approx(10 * SLUG_FT2, rel=1e-12)
    # first key fastest
    assert pts[1]["vehicle.spin_rate"] == pytest.approx(30 * RPM, rel=1e-12)
    assert pts[1]["vehicle.Ixz_payload"] == pts[0]["vehicle.Ixz_payload"]
    for i, p in enumerate(pts):
        assert p["vehicle.spin_rate"] == pytest.approx(SPINS[i % 11], rel=1e-12)
        assert p["vehicle.Ixz_payload"] == pytest.approx(IXZS[i // 11], rel=1e-12)
        # r = Ixz^2/(Izz_payload Ixx), omega_n = Izz_rotor/Ixx * spin: units cancel
        ixz = IXZS[i // 11] / SLUG_FT2
        assert p["nutation.r"] == pytest.approx(ixz**2 / (100 * 1000), rel=1e-12)
        assert p["nutation.frequency_rad_s"] == pytest.approx(0.2 * SPINS[i % 11], rel=1e-12)


@pytest.mark.parametrize("i", [0, 1, 10, 11, 17, 29, 43])
def test_sweep_points_agree_with_analyze(sweep2d, i):
    p = sweep2d["points"][i]
    d = _design_at("paper_despin", p, sweep2d["keys"])
    a = analyze(d.vehicle, d.controller).to_dict()["nutation"]
    assert p["nutation.tau_exact_s"] == pytest.approx(a["tau_exact_s"], rel=1e-9)
    assert p["nutation.tau_closed_form_s"] == pytest.approx(a["tau_closed_form_s"], rel=1e-9)
    assert p["nutation.stable"] == a["stable"]


def test_sweep_boundaries_consistent_with_points(sweep2d):
    """A boundary is reported exactly where damping_ratio_exact changes sign along the first key."""
    pts = sweep2d["points"]
    expected = 0
    for j in range(4):
        z = [pts[j * 11 + i]["nutation.damping_ratio_exact"] for i in range(11)]
        expected += sum(1 for a, b in itertools.pairwise(z) if a * b < 0)
    found = [b for b in sweep2d["boundaries"] if b["result"] == "nutation.damping_ratio_exact"]
    assert len(found) == expected


def _float(x):
    if x is None:
        return math.nan
    return float(x)


def test_sweep_csv(tmp_path, sweep2d):
    f = tmp_path / "out" / "sweep.csv"
    rc, out, err = _main(*SWEEP_2D, "--csv", f)
    assert rc == 0, err
    assert str(f) in out
    assert sorted(os.listdir(f.parent)) == ["sweep.csv"]         # no .tmp left
    header = f.read_text(encoding="utf-8").splitlines()[0].split(",")
    result_cols = [k for k in sweep2d["points"][0] if k not in sweep2d["keys"]]
    assert header == sweep2d["keys"] + result_cols
    data = np.genfromtxt(f, delimiter=",", names=True)
    assert data.shape == (44,)
    assert len(data.dtype.names) == len(header)
    for name, col in zip(header, data.dtype.names):
        want = np.array([_float(p[name]) for p in sweep2d["points"]])
        np.testing.assert_allclose(data[col], want, rtol=1e-9, err_msg=name)


def test_sweep_plot_png(tmp_path):
    f = tmp_path / "sweep.png"
    rc, out, err = _main(*SWEEP_2D, "--plot", f)
    assert rc == 0, err
    assert str(f) in out
    data = f.read_bytes()
    assert data.startswith(PNG_MAGIC) and len(data) > 1000
    assert sorted(os.listdir(tmp_path)) == ["sweep.png"]          # no .part left


def test_sweep_plot_and_csv_and_json_together(tmp_path, sweep2d):
    rc, out, err = _main(*SWEEP_2D, "--json", "--csv", tmp_path / "s.csv", "--plot", tmp_path / "s.png",
                         "--y", "nutation.damping_ratio_exact")
    assert rc == 0, err
    assert _strict_loads(out) == sweep2d
    assert sorted(os.listdir(tmp_path)) == ["s.csv", "s.png"]
    assert (tmp_path / "s.png").read_bytes().startswith(PNG_MAGIC)


def _pointing_sweep(example, *extra):
    rc, out, err = _main("sweep", example, "--vary", "flex_modes.0.frequency=5Hz:60Hz:221", "--exact",
                         "--json", *extra)
    assert rc == 0, err
    return _strict_loads(out)


def _exact_boundaries(res):
    return [b for b in res["boundaries"] if b["result"] == "flex_modes.0.damping_ratio_exact"]


def _check_bracketed(res, b):
    """The crossing lies between two neighbouring grid points whose damping has opposite signs."""
    f = [p["flex_modes.0.frequency"] for p in res["points"]]
    z = [p["flex_modes.0.damping_ratio_exact"] for p in res["points"]]
    j = int(np.searchsorted(f, b["crossing"])) - 1
    assert f[j] <= b["crossing"] <= f[j + 1]
    assert z[j] * z[j + 1] < 0
    assert b["direction"] == ("stabilizing" if z[j + 1] > z[j] else "destabilizing")
    return j


@pytest.fixture(scope="module")
def pointing_sweep():
    return _pointing_sweep("paper_pointing")


def test_sweep_boundary_paper_pointing(pointing_sweep):
    res = pointing_sweep
    assert res["keys"] == ["flex_modes.0.frequency"]
    assert len(res["points"]) == 221
    f = [p["flex_modes.0.frequency"] for p in res["points"]]
    np.testing.assert_allclose(f, np.linspace(5, 60, 221), rtol=1e-12)   # Hz
    bs = _exact_boundaries(res)
    assert bs, res["boundaries"]
    assert all(b["key"] == "flex_modes.0.frequency" and b["at"] == {} for b in bs)
    near = [b for b in bs if abs(b["crossing"] - 32.0) < 1.5]   # the paper: stable up to 32 Hz
    assert len(near) == 1, bs
    _check_bracketed(res, near[0])
    # with the notch the nominal 15.547 Hz mode is damped (paper: +0.55 %)
    i = int(np.argmin(np.abs(np.asarray(f) - 15.547)))
    assert res["points"][i]["flex_modes.0.damping_ratio_exact"] > 0


def test_sweep_boundary_paper_pointing_no_notch():
    res = _pointing_sweep("paper_pointing_no_notch")
    bs = _exact_boundaries(res)
    assert bs, res["boundaries"]
    below = [b for b in bs if b["crossing"] < 15.547]
    assert below, bs
    for b in bs:
        _check_bracketed(res, b)
    # the basic loop is unstable at the nominal mode (paper: -0.2 %)
    f = np.array([p["flex_modes.0.frequency"] for p in res["points"]])
    i = int(np.argmin(np.abs(f - 15.547)))
    assert res["points"][i]["flex_modes.0.damping_ratio_exact"] < 0
    assert res["points"][i]["flex_modes.0.stable"] is False


def test_sweep_chunks_and_threads_do_not_change_result(pointing_sweep):
    """Chunk so that the boundary's two grid points fall in different chunks: the boundary is still
    found, and everything equals the one-chunk run."""
    j = _check_bracketed(pointing_sweep, next(b for b in _exact_boundaries(pointing_sweep)
                                               if abs(b["crossing"] - 32.0) < 1.5))
    res = _pointing_sweep("paper_pointing", "--chunk", str(j + 1), "--workers", "2")
    assert res == pointing_sweep


def test_sweep_frequency_in_rad_per_s_and_rpm():
    """Hz trap: frequency keys hold cycles per second whatever the spelling."""
    rc, out, err = _main("sweep", "paper_pointing", "--vary",
                         "flex_modes.0.frequency=31.4159rad/s:62.8319rad/s:3", "--exact", "--json")
    assert rc == 0, err
    pts = _strict_loads(out)["points"]
    np.testing.assert_allclose([p["flex_modes.0.frequency"] for p in pts], [5, 7.5, 10], rtol=1e-5)
    np.testing.assert_allclose([p["flex_modes.0.frequency_hz"] for p in pts], [5, 7.5, 10], rtol=1e-5)
    # 300 rpm = 5 rev/s exactly: the same sweep as 5Hz:10Hz
    by_rpm = _strict_loads(_main("sweep", "paper_pointing", "--vary", "flex_modes.0.frequency=300rpm:600rpm:3",
                                 "--exact", "--json")[1])
    by_hz = _strict_loads(_main("sweep", "paper_pointing", "--vary", "flex_modes.0.frequency=5Hz:10Hz:3",
                                "--exact", "--json")[1])
    np.testing.assert_allclose([p["flex_modes.0.frequency"] for p in by_hz["points"]], [5, 7.5, 10], rtol=1e-12)
    for a, b in zip(by_rpm["points"], by_hz["points"]):
        assert a.keys() == b.keys()
        for k in a:
            if b[k] is None or isinstance(b[k], bool):    # null: infinite (zeta = 0 structural tau)
                assert a[k] == b[k], k
            else:
                assert a[k] == pytest.approx(b[k], rel=1e-9, abs=1e-15), k


def test_sweep_spin_rate_in_hz():
    """Angular-rate keys: 1 Hz = 2 pi rad/s (not pint's stock 1 rad/s)."""
    rc, out, err = _main("sweep", "paper_despin", "--vary", "vehicle.spin_rate=1Hz:2Hz:2", "--json")
    assert rc == 0, err
    pts = _strict_loads(out)["points"]
    np.testing.assert_allclose([p["vehicle.spin_rate"] for p in pts], [2 * math.pi, 4 * math.pi], rtol=1e-12)


def test_sweep_log_spacing():
    rc, out, err = _main("sweep", "paper_despin", "--vary", "vehicle.spin_rate=10rpm:1000rpm:3:log", "--json")
    assert rc == 0, err
    pts = _strict_loads(out)["points"]
    np.testing.assert_allclose([p["vehicle.spin_rate"] for p in pts], np.array([10, 100, 1000]) * RPM, rtol=1e-12)


def test_sweep_text_output():
    rc, out, err = _main(*SWEEP_2D)
    assert rc == 0, err
    assert "44 points" in out and "vehicle.spin_rate[11]" in out and "vehicle.Ixz_payload[4]" in out


# --- montecarlo: working runs ---------------------------------------------------------------

MC = ["montecarlo", "paper_despin", "--samples", "20000",
      "--disperse", "vehicle.Ixz_payload=normal(30 slug*ft**2, 5 slug*ft**2)",
      "--disperse", "vehicle.spin_rate=uniform(60rpm,80rpm)", "--json"]


def _mc(*argv) -> str:
    rc, out, err = _main(*argv)
    assert rc == 0, err
    return out


@pytest.fixture(scope="module")
def mc7():
    return _mc(*MC, "--seed", "7")


def test_montecarlo_json(mc7):
    r = _strict_loads(mc7)
    assert r["samples"] == 20000
    assert r["seed"] == 7
    assert set(r["p_unstable"]) == {"nutation"}                 # paper_despin has no flex mode
    assert 0.0 <= r["p_unstable"]["nutation"] <= 1.0
    q = r["percentiles"]["nutation.tau_exact_s"]
    assert {"5", "50", "95"} <= q.keys()
    assert q["5"] < q["50"] < q["95"]
    # the dispersions echoed in SI
    ixz, spin = r["dispersions"]
    assert ixz["key"] == "vehicle.Ixz_payload" and ixz["distribution"] == "normal"
    assert ixz["mean"] == pytest.approx(30 * SLUG_FT2, rel=1e-12)
    assert ixz["sd"] == pytest.approx(5 * SLUG_FT2, rel=1e-12)
    assert spin["key"] == "vehicle.spin_rate" and spin["distribution"] == "uniform"
    assert spin["low"] == pytest.approx(60 * RPM, rel=1e-12)
    assert spin["high"] == pytest.approx(80 * RPM, rel=1e-12)
    # r >= 1 needs |Ixz| > 316 slug ft^2, 57 SD away: nothing is redrawn
    assert r["rejected"] == {}


def test_montecarlo_percentiles_bracket_the_nominal_design(mc7):
    """The nominal design (mean Ixz, mid-range spin) sits inside the 5-95 % band of tau."""
    q = _strict_loads(mc7)["percentiles"]["nutation.tau_exact_s"]
    d = load_example("paper_despin")
    tau = analyze(d.vehicle, d.controller).nutation.tau_exact
    assert q["5"] < tau < q["95"]


def test_montecarlo_worst_cases_agree_with_analyze(mc7):
    """Each reported worst case, rebuilt from its drawn values, has the reported damping."""
    r = _strict_loads(mc7)
    worst = r["worst"]["nutation"]
    assert len(worst) >= 1
    z = [w["damping_ratio_exact"] for w in worst]
    assert z == sorted(z)
    assert z[0] <= r["percentiles"]["nutation.damping_ratio_exact"]["1"]
    assert (r["p_unstable"]["nutation"] == 0.0) == (z[0] > 0)
    for w in worst[:3]:
        assert 0 <= w["index"] < 20000
        assert 60 * RPM <= w["vehicle.spin_rate"] <= 80 * RPM
        d = _design_at("paper_despin", w, ["vehicle.Ixz_payload", "vehicle.spin_rate"])
        a = analyze(d.vehicle, d.controller).to_dict()["nutation"]
        assert w["damping_ratio_exact"] == pytest.approx(a["damping_ratio_exact"], rel=1e-9)


def test_montecarlo_reproducible(mc7):
    assert _mc(*MC, "--seed", "7") == mc7
    other = _mc(*MC, "--seed", "8")
    assert other != mc7
    assert _strict_loads(other)["seed"] == 8


def test_montecarlo_default_seed_is_reproducible():
    a = _mc(*MC[:3], "2000", *MC[4:])
    assert _strict_loads(a)["seed"] == 0
    assert _mc(*MC[:3], "2000", *MC[4:], "--seed", "0") == a


@pytest.mark.parametrize("workers", [["--workers", "1"], ["--workers", "2"]], ids=["1", "2"])
def test_montecarlo_workers_do_not_change_result(mc7, workers):
    assert _mc(*MC, "--seed", "7", *workers) == mc7


def test_montecarlo_threads_over_several_chunks():
    """Several chunks (so two threads really run at once) give what one thread gives."""
    one = _mc(*MC, "--seed", "7", "--chunk", "3000", "--workers", "1")
    assert _mc(*MC, "--seed", "7", "--chunk", "3000", "--workers", "2") == one
    assert _strict_loads(one)["samples"] == 20000


def test_montecarlo_trailing_unit_form(mc7):
    trailing = ["montecarlo", "paper_despin", "--samples", "20000",
                "--disperse", "vehicle.Ixz_payload=normal(30, 5) slug*ft**2",
                "--disperse", "vehicle.spin_rate=uniform(60, 80) rpm", "--json", "--seed", "7"]
    assert _mc(*trailing) == mc7


def test_montecarlo_redraws_non_physical_draws():
    """A normal that reaches a negative spin rate is truncated: redraws reported, every kept draw
    physical, the sample count kept."""
    r = _strict_loads(_mc("montecarlo", "paper_despin", "--samples", "2000", "--seed", "1",
                          "--disperse", "vehicle.spin_rate=normal(20rpm, 20rpm)", "--json"))
    assert r["samples"] == 2000
    # P(Z < -1) = 0.1587 per draw; redrawing until valid costs N p/(1 - p) = 377 bad draws on average
    assert 250 < r["rejected"]["vehicle.spin_rate"] < 550
    for w in r["worst"]["nutation"]:
        assert w["vehicle.spin_rate"] > 0


def test_montecarlo_text_output(mc7):
    rc, out, err = _main(*[a for a in MC if a != "--json"], "--seed", "7")
    assert rc == 0, err
    assert "20000 samples, seed 7" in out
    assert "P(unstable) nutation" in out
