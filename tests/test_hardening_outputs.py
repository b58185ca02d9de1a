"""Issue 10, outputs: no file system makes dualspin crash or touch what it was not asked to.

Every file goes through ``dualspin.output``: a regular target through an unpredictable
``O_EXCL`` temporary file beside it and an atomic rename (a planted file or symlink beside
the target is never followed); a device or FIFO target is written in place, never replaced;
a symlink target is followed (the file it points to is written, the link stays). Targets are
validated before any computation, several outputs of one command commit together,
``reproduce --out DIR`` swaps a staging folder in whole, SIGTERM cleans up like Ctrl-C, and a
design name is drawn literally (no mathtext).

Device tests never touch ``/dev``: they use device nodes made with ``mknod`` inside
``tmp_path`` (root only), so even the old code that replaced the node only harms a copy.
"""

from __future__ import annotations

import os
import signal
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import dualspin.analysis
import dualspin.cli
import dualspin.design
import dualspin.output
import dualspin.paper
import dualspin.review
import dualspin.simulate
import dualspin.sweep

from .conftest import cpu_seconds, without_progress
from .test_sweep_cli import PNG_MAGIC, _assert_bad_input, _main

SPIN = ["sweep", "paper_despin", "--vary", "vehicle.spin_rate=20rpm:120rpm:5"]
SIM = ["simulate", "paper_despin", "--model", "linear", "--duration", "20"]
EXAMPLE = Path(dualspin.__file__).parent / "data" / "paper_despin.toml"
ROOT = hasattr(os, "geteuid") and os.geteuid() == 0


def _device(tmp_path: Path, name: str, minor: int) -> Path:
    """A character device node inside tmp_path: 1,7 is a full device, 1,3 a null device."""
    if not ROOT:
        pytest.skip("making a device node needs root")
    p = tmp_path / name
    try:
        os.mknod(p, stat.S_IFCHR | 0o666, os.makedev(1, minor))
        with open(p, "wb"):
            pass
    except OSError as e:
        pytest.skip(f"no device nodes here: {e}")
    return p


def _bad(rc, out, err, opt, *needles):
    """:func:`_assert_bad_input` on stderr without the simulation's fit warnings."""
    err = "".join(ln for ln in err.splitlines(keepends=True) if not ln.startswith("dualspin: warning:"))
    return _assert_bad_input(rc, out, err, opt, *needles)


def _is_device(p: Path) -> bool:
    return stat.S_ISCHR(os.lstat(p).st_mode)


@pytest.fixture
def no_compute(monkeypatch):
    """Every computation a command starts raises: a bad output must fail before it."""
    def boom(*a, **k):
        raise AssertionError("the computation started before the output was validated")
    for mod, name in [(dualspin.sweep, "run"), (dualspin.review, "build_review"), (dualspin.design, "tune"),
                      (dualspin.design, "stable_bands"), (dualspin.simulate, "simulate"),
                      (dualspin.analysis, "analyze"), (dualspin.paper, "reproduce")]:
        monkeypatch.setattr(mod, name, boom)


# -- 1. one output layer ----------------------------------------------------------------------------

def test_planted_part_symlink_beside_plot_is_not_followed(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    (tmp_path / ".x.png.part.png").symlink_to(victim)
    rc, out, err = _main(*SPIN, "--plot", tmp_path / "x.png")
    assert rc == 0, err
    assert victim.read_text() == "precious\n"
    assert (tmp_path / "x.png").read_bytes().startswith(PNG_MAGIC)
    assert os.path.islink(tmp_path / ".x.png.part.png")          # not ours: left alone
    assert sorted(os.listdir(tmp_path)) == [".x.png.part.png", "victim.txt", "x.png"]


@pytest.mark.parametrize("opt", ["--csv", "--plot"])
def test_sweep_to_a_null_device_writes_it_and_keeps_the_node(tmp_path, opt):
    null = _device(tmp_path, "null.png" if opt == "--plot" else "null", 3)
    rc, out, err = _main(*SPIN, opt, null)
    assert rc == 0, err
    assert _is_device(null), "the device node was replaced by a regular file"
    assert sorted(os.listdir(tmp_path)) == [null.name]


@pytest.mark.parametrize("argv, opt", [
    (SPIN + ["--csv"], "--csv"),
    (SPIN + ["--plot"], "--plot"),
    (SIM + ["--csv"], "--csv"),
    (["report", "paper_despin", "--model", "linear", "-o"], "-o"),
    (["reproduce", "--out"], "--out"),
], ids=["sweep-csv", "sweep-plot", "simulate-csv", "report", "reproduce-out"])
def test_full_device_is_a_clean_error_and_is_not_replaced(tmp_path, argv, opt, monkeypatch):
    if opt == "--out":   # a folder is staged and swapped, so a device there is "not a directory"
        full = _device(tmp_path, "full", 7)
    else:
        full = _device(tmp_path, "full.png" if opt == "--plot" else "full", 7)
    if argv[0] == "report":   # no need to build a whole report to fill a full device
        monkeypatch.setattr(dualspin.review, "build_review", lambda *a, **k: None)
        monkeypatch.setattr("dualspin.report.render_html", lambda *a, **k: "x" * 100_000)
    rc, out, err = _main(*argv, full)
    _bad(rc, "", err, opt)
    assert _is_device(full), "the device node was replaced by a regular file"
    assert sorted(os.listdir(tmp_path)) == [full.name]


def test_real_dev_full_and_dev_null(tmp_path):
    """The real devices (never replaced: written in place), only with the new code's guarantees."""
    before = os.stat("/dev/full")
    if not stat.S_ISCHR(before.st_mode):
        pytest.skip("no /dev/full")
    rc, out, err = _main(*SPIN, "--csv", "/dev/full")
    _assert_bad_input(rc, "", err, "--csv", "No space left")
    rc, out, err = _main(*SPIN, "--csv", "/dev/null")
    assert rc == 0, err
    for dev in ("/dev/full", "/dev/null"):
        assert stat.S_ISCHR(os.lstat(dev).st_mode)
    assert os.stat("/dev/full").st_ino == before.st_ino


def test_fifo_target_is_written_in_place(tmp_path):
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_text()), daemon=True)
    reader.start()
    rc, out, err = _main(*SPIN, "--csv", fifo)
    reader.join(10)
    assert rc == 0, err
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    assert got and got[0].startswith("vehicle.spin_rate,") and len(got[0].splitlines()) == 6
    assert sorted(os.listdir(tmp_path)) == ["pipe.csv"]


def test_symlink_target_is_followed_and_kept(tmp_path):
    """Decision: a symlink named as the output is followed; the file it points to is written
    (atomically, in its own folder) and the link stays a link."""
    (tmp_path / "real").mkdir()
    real = tmp_path / "real" / "data.csv"
    real.write_text("old\n")
    link = tmp_path / "link.csv"
    link.symlink_to(real)
    rc, out, err = _main(*SPIN, "--csv", link)
    assert rc == 0, err
    assert os.path.islink(link) and link.resolve() == real
    assert real.read_text().startswith("vehicle.spin_rate,")
    assert sorted(os.listdir(tmp_path / "real")) == ["data.csv"]


# -- 2. targets validated before any computation ------------------------------------------------------

BAD_TARGETS = [
    ("sweep-csv-proc", SPIN + ["--csv", "/proc/x.csv"], "--csv"),
    ("sweep-csv-dir", SPIN + ["--csv", "{tmp}"], "--csv"),
    ("sweep-csv-root", SPIN + ["--csv", "/"], "--csv"),
    ("sweep-plot-dir", SPIN + ["--plot", "{tmp}/d.png"], "--plot"),
    ("sweep-csv-under-a-file", SPIN + ["--csv", "{tmp}/f/x.csv"], "--csv"),
    ("report-proc", ["report", "paper_despin", "-o", "/proc/x.html"], "-o"),
    ("report-dir", ["report", "paper_despin", "-o", "{tmp}"], "-o"),
    ("tune-dir", ["tune", "paper_despin", "--free", "controller.gain=0.1:2", "-o", "{tmp}"], "-o"),
    ("tune-proc", ["tune", "paper_despin", "--free", "controller.gain=0.1:2", "-o", "/proc/t.toml"], "-o"),
    ("notch-dir", ["notch", "paper_pointing", "--band", "10Hz:30Hz", "-o", "{tmp}"], "-o"),
    ("simulate-plot-format", SIM + ["--plot", "{tmp}/x.txt"], "--plot"),
    ("simulate-csv-dir", SIM + ["--csv", "{tmp}"], "--csv"),
    ("simulate-csv-proc", SIM + ["--csv", "/proc/x.csv"], "--csv"),
    ("reproduce-out-file", ["reproduce", "--out", "{tmp}/f"], "--out"),
    ("reproduce-out-proc", ["reproduce", "--out", "/proc/new_dir"], "--out"),
]


@pytest.mark.parametrize("argv, opt", [c[1:] for c in BAD_TARGETS], ids=[c[0] for c in BAD_TARGETS])
def test_bad_target_fails_before_the_computation(tmp_path, no_compute, argv, opt):
    (tmp_path / "d.png").mkdir()
    (tmp_path / "f").write_text("a file\n")
    before = sorted(os.listdir(tmp_path))
    rc, out, err = _main(*[a.replace("{tmp}", str(tmp_path)) for a in argv])
    _assert_bad_input(rc, out, err, opt)
    assert sorted(os.listdir(tmp_path)) == before
    assert (tmp_path / "f").read_text() == "a file\n"


def test_csv_and_plot_to_the_same_file_is_refused(tmp_path, no_compute):
    rc, out, err = _main(*SPIN, "--csv", tmp_path / "x.png", "--plot", tmp_path / "x.png")
    _assert_bad_input(rc, out, err, "--plot", "--csv")
    assert os.listdir(tmp_path) == []


def test_dangling_symlink_target_creates_no_folders(tmp_path, no_compute):
    (tmp_path / "link.csv").symlink_to(tmp_path / "nowhere" / "x.csv")
    rc, out, err = _main(*SPIN, "--csv", tmp_path / "link.csv")
    _assert_bad_input(rc, out, err, "--csv", "symlink")
    assert os.listdir(tmp_path) == ["link.csv"]


def test_simulate_outputs_commit_together(tmp_path, no_compute):
    """``--csv out.csv --plot x.txt``: the bad plot fails first and out.csv keeps its content."""
    csv = tmp_path / "out.csv"
    csv.write_text("old\n")
    rc, out, err = _main(*SIM, "--csv", csv, "--plot", tmp_path / "x.txt")
    _assert_bad_input(rc, out, err, "--plot")
    assert csv.read_text() == "old\n"
    assert sorted(os.listdir(tmp_path)) == ["out.csv"]


def test_simulate_plot_failure_leaves_the_csv_untouched(tmp_path):
    """A plot that fails while it is written (a full device) leaves the CSV as it was."""
    full = _device(tmp_path, "full.png", 7)
    csv = tmp_path / "out.csv"
    csv.write_text("old\n")
    rc, out, err = _main(*SIM, "--csv", csv, "--plot", full)
    _bad(rc, "", err, "--plot")
    assert csv.read_text() == "old\n"
    assert sorted(os.listdir(tmp_path)) == ["full.png", "out.csv"]


# -- 3. reproduce --out DIR: the old set or the new set ---------------------------------------------

class _FakeReproduction:
    figures: dict = {}

    def to_markdown(self):
        return "new table\n"

    def to_dict(self):
        return {"rows": []}

    def to_text(self):
        return "text"


def _old_set(d: Path) -> dict:
    d.mkdir()
    files = {"table.md": "old table\n", "table.json": "{}\n", "fig3.png": "old png"}
    for k, v in files.items():
        (d / k).write_text(v)
    return files


def test_reproduce_out_interrupted_keeps_the_old_set(tmp_path, monkeypatch):
    d = tmp_path / "out"
    old = _old_set(d)
    monkeypatch.setattr(dualspin.paper, "reproduce", lambda: _FakeReproduction())
    real = dualspin.output.write_atomic

    def killed(path, text, *a, **k):
        if Path(path).name == "table.json":
            raise KeyboardInterrupt
        return real(path, text, *a, **k)
    monkeypatch.setattr(dualspin.output, "write_atomic", killed)
    rc, out, err = _main("reproduce", "--out", d)
    assert rc == 130 and err == "dualspin: interrupted\n"
    assert {p.name: p.read_text() for p in d.iterdir()} == old
    assert sorted(os.listdir(tmp_path)) == ["out"]                  # no staging folder left


def test_reproduce_out_swaps_in_the_new_set(tmp_path, monkeypatch):
    d = tmp_path / "out"
    _old_set(d)
    monkeypatch.setattr(dualspin.paper, "reproduce", lambda: _FakeReproduction())
    rc, out, err = _main("reproduce", "--out", d)
    assert rc == 0, err
    assert sorted(os.listdir(d)) == ["table.json", "table.md"]
    assert (d / "table.md").read_text() == "new table\n"
    assert sorted(os.listdir(tmp_path)) == ["out"]


def test_reproduce_out_refuses_a_folder_with_other_files(tmp_path, no_compute):
    d = tmp_path / "out"
    d.mkdir()
    (d / "notes.txt").write_text("mine\n")
    rc, out, err = _main("reproduce", "--out", d)
    _assert_bad_input(rc, out, err, "--out", "notes.txt")
    assert os.listdir(d) == ["notes.txt"] and sorted(os.listdir(tmp_path)) == ["out"]


# -- 4. signals ------------------------------------------------------------------------------------

def test_sigterm_removes_the_temporary_file(tmp_path):
    out = tmp_path / "big.csv"
    p = subprocess.Popen([sys.executable, "-m", "dualspin.cli", "sweep", "paper_despin", "--vary",
                          "vehicle.spin_rate=20rpm:120rpm:3000000", "--csv", str(out)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        t0 = time.monotonic()
        while not [f for f in os.listdir(tmp_path) if f.endswith(".tmp") and os.path.getsize(tmp_path / f)]:
            assert p.poll() is None, p.communicate()
            assert time.monotonic() - t0 < 60, "no temporary file appeared"
            time.sleep(0.05)
        p.send_signal(signal.SIGTERM)
        stdout, stderr = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode in (130, 143), (p.returncode, stderr)
    assert without_progress(stderr) == "dualspin: interrupted\n" and stdout == ""
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("sig, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)], ids=["INT", "TERM"])
@pytest.mark.parametrize("entry", [["-m", "dualspin.cli"],
                                   ["-c", "import sys; from dualspin.cli import main; sys.exit(main())"]],
                         ids=["module", "entry-point"])
def test_signal_during_start_up_is_one_line(tmp_path, entry, sig, status):
    """Ctrl-C (or SIGTERM) while the numerical libraries load: "interrupted", no traceback. The
    ``dualspin`` entry point imports ``dualspin.cli`` (and the package): both are light, the
    heavy imports run inside ``main`` after its handlers are installed."""
    # A sitecustomize (loaded by every interpreter start-up) holds the first numpy import, the
    # command's first heavy one, for 30 s and says so in a file: the signal lands while it loads.
    hook = tmp_path / "hook"
    hook.mkdir()
    marker = tmp_path / "loading"
    (hook / "sitecustomize.py").write_text(
        "import sys, time\n"
        "class Hold:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name == 'numpy':\n"
        "            sys.meta_path.remove(self)\n"
        f"            open({str(marker)!r}, 'w').close()\n"
        "            time.sleep(30)\n"
        "        return None\n"
        "sys.meta_path.insert(0, Hold())\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(hook), os.environ.get("PYTHONPATH", "")])}
    p = subprocess.Popen([sys.executable, *entry, "analyze", "paper_despin"], cwd=tmp_path, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 30
    while not marker.exists() and p.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert marker.exists(), "the command did not reach its numerical imports"
    p.send_signal(sig)
    stdout, stderr = p.communicate(timeout=60)
    assert "Traceback" not in stderr
    assert (p.returncode, stderr) == (status, "dualspin: interrupted\n")


@pytest.mark.skipif(not os.path.exists("/proc/self/stat"), reason="needs /proc")
def test_signal_during_the_compiled_integrator_stops_it_within_a_second(tmp_path):
    """The nonlinear integrator is compiled and cannot see a signal; it runs in segments of about
    0.1 s, so Ctrl-C stops a run of minutes at once, with one line (it used to run on for 21 s and
    end in ``SystemError: CPUDispatcher(...)``). SIGINT and SIGTERM go to two runs side by side, each
    when it has used 4 CPU-s: start-up and the cached compilation take about 1.8, so it is then well
    into the integration, on a busy machine as on an idle one."""
    argv = [sys.executable, "-m", "dualspin.cli", "simulate", "paper_despin", "--model", "nonlinear",
            "--duration", "1000000", "--json"]
    runs = [(sig, status, subprocess.Popen(argv, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                           text=True))
            for sig, status in ((signal.SIGINT, 130), (signal.SIGTERM, 143))]
    try:
        for sig, status, p in runs:
            t0 = time.monotonic()
            while p.poll() is None and cpu_seconds(p.pid) < 4.0 and time.monotonic() - t0 < 300:
                time.sleep(0.05)
            assert p.poll() is None, p.communicate()
            t0 = time.monotonic()
            p.send_signal(sig)
            stdout, stderr = p.communicate(timeout=60)
            took = time.monotonic() - t0
            assert (p.returncode, stderr, stdout) == (status, "dualspin: interrupted\n", ""), sig
            assert took < 2.0, sig    # the segment (0.1 s), the clean-up and the interpreter's exit, on a busy machine
    finally:
        for _, _, p in runs:
            if p.poll() is None:
                p.kill()


def test_integrator_segments_take_the_steps_of_one_call():
    from dualspin.core import nonlinear as nl
    from dualspin.simulate import SimOptions, _nonlinear, integrate_run
    from dualspin.params import one_point
    import dualspin

    d = dualspin.load_example("paper_despin")
    t = np.linspace(0.0, 60.0, 601)
    proto = _nonlinear(d, one_point(d.vehicle, d.controller), t[:2], SimOptions())
    P, y0 = proto.params, proto.state0
    one, n1, ok1, _ = nl.integrate(y0, t, P, 1e-10, 1e-12, 0.025, 10**7)
    opt = SimOptions(rtol=1e-10, atol=1e-12, max_steps=10**7)
    seg, n2, ok2, _, _ = integrate_run(y0, t, P, opt, seconds=1e-5)
    assert ok1 and ok2 and n1 == n2
    assert np.array_equal(one, seg)


def test_main_restores_the_signal_handlers():
    before = signal.getsignal(signal.SIGTERM)
    rc, out, err = _main("analyze", "paper_despin")
    assert rc == 0, err
    assert signal.getsignal(signal.SIGTERM) is before


# -- 5. user text is not mathtext --------------------------------------------------------------------

@pytest.mark.parametrize("argv", [SPIN[:1], SIM[:1]], ids=["sweep", "simulate"])
def test_mathtext_in_the_name_is_drawn_literally(tmp_path, argv):
    cfg = tmp_path / "design.toml"
    text = EXAMPLE.read_text(encoding="utf-8")
    start = text.index("\nname = ") + 1
    end = text.index("\n", start)
    cfg.write_text(text[:start] + 'name = "$\\\\frac{$ and $x^$"' + text[end:], encoding="utf-8")
    rest = SPIN[2:] if argv[0] == "sweep" else SIM[2:]
    png = tmp_path / "x.png"
    rc, out, err = _main(argv[0], cfg, *rest, "--plot", png)
    assert rc == 0, err
    assert png.read_bytes().startswith(PNG_MAGIC)
