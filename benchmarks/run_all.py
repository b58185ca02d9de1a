"""Run every benchmark of this folder and the baselines; keep the score in ``benchmarks/results.json``.

``python benchmarks/run_all.py [--quick] [--only NAME ...] [--no-baselines] [-o FILE]`` (``make bench``).

Each ``bench_*.py`` runs in a fresh interpreter of its own (no imports, caches or threads carried
over from the one before), prints its figures for a reader as it goes, and hands them back by the
convention of ``benchmarks/README.md``: its ``main(argv=None)`` returns a dict
``{figure: {"value": number, "unit": "s"}}`` (a ``(value, unit)`` pair or a bare number will do);
a ``main`` that returns ``None`` is read from its printed lines of the form ``name: value unit``.

The baselines are measured in the same run, each in its own interpreter too: python-control's
loop per design (``control.feedback`` then ``.poles()``, for 200 designs), ``scipy.integrate.solve_ivp``
(DOP853) with the nonlinear model's right-hand side in plain Python (numba disabled; a short run,
per step and per right-hand-side call), and the per-row CSV text writer (``"%.10g"`` row by row).

``results.json`` holds the machine (cores, CPU model, python and library versions), a timestamp,
the commit, every benchmark's figures and the baselines; each figure also carries the value of the
previous ``results.json`` it replaces and their ratio, and the run ends with a table of the figures
that moved by more than 10 %, so that a regression shows.
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import platform
import re
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
RESULTS = HERE / "results.json"
SCHEMA = 1

# ``name: value unit`` (the fallback for a main that returns nothing): the whole line, one number
PRINTED = re.compile(r"^\s*(?P<name>[^:\s][^:]*?):\s+(?P<value>[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)"
                     r"(?:\s+(?P<unit>[^\s,;=()]+))?\s*$")
HIGHER_IS_BETTER = {"x", "points/s", "rows/s", "MB/s", "steps/s", "1/s"}

# The child that runs one benchmark: import it as a module (not as __main__), call its main, save
# what it returns. Its stdout stays the benchmark's own (the reader's figures).
DRIVER = textwrap.dedent(r"""
    import inspect, json, os, runpy, sys
    path, out, argv = sys.argv[1], sys.argv[2], sys.argv[3:]
    sys.path.insert(0, os.path.dirname(path))
    sys.argv = [path]
    ns = runpy.run_path(path, run_name="benchmark")
    main = ns["main"]
    if inspect.signature(main).parameters:        # main(argv): it is handed run_all's --quick
        sys.argv = [path] + argv
        result = main(argv)
    else:
        result = main()
    sys.stdout.flush()
    with open(out, "w") as f:
        json.dump(result, f, default=float)
""")


# -- figures ----------------------------------------------------------------------------------------

def normalise(raw) -> dict:
    """A benchmark's figures as ``{name: {"value": float, "unit": str, ...}}``."""
    out = {}
    for name, v in (raw or {}).items():
        if isinstance(v, dict):
            fig = dict(v)
            if "value" not in fig:
                raise ValueError(f"figure {name!r} has no 'value'")
        elif isinstance(v, (tuple, list)):
            fig = {"value": v[0], "unit": v[1] if len(v) > 1 else ""}
        else:
            fig = {"value": v, "unit": ""}
        value = fig["value"]
        fig["value"] = None if value is None or (isinstance(value, float) and not math.isfinite(value)) else (
            value if isinstance(value, (bool, int)) else float(value))
        fig.setdefault("unit", "")
        out[str(name)] = fig
    return out


def from_printed(text: str) -> dict:
    figs = {}
    for line in text.splitlines():
        m = PRINTED.match(line)
        if m:
            figs[m.group("name").strip()] = {"value": float(m.group("value")), "unit": m.group("unit") or ""}
    return figs


def better(fig: dict) -> str:
    return fig.get("better") or ("higher" if fig.get("unit") in HIGHER_IS_BETTER else "lower")


# -- running a benchmark ----------------------------------------------------------------------------

def run_child(cmd, env=None, timeout=None) -> tuple[int, str, float]:
    """Run ``cmd``, echoing its stdout line by line, killed after ``timeout`` s; (status, stdout, seconds)."""
    import threading

    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, env=env, cwd=ROOT, bufsize=1)
    timer = threading.Timer(timeout, p.kill) if timeout else None
    if timer:
        timer.start()
    lines = []
    try:
        for line in p.stdout:
            if not line.startswith("JSON "):            # a baseline's machine-readable line
                sys.stdout.write(line)
                sys.stdout.flush()
            lines.append(line)
        rc = p.wait()
    finally:
        if timer:
            timer.cancel()
        if p.poll() is None:
            p.kill()
            p.wait()
    return rc, "".join(lines), time.perf_counter() - t0


def run_benchmark(path: Path, argv: list[str], timeout: float | None) -> dict:
    print(f"== {path.name}", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "figures.json"
        rc, text, seconds = run_child([sys.executable, "-c", DRIVER, str(path), str(out), *argv],
                                      timeout=timeout)
        entry = {"seconds": round(seconds, 3), "status": "ok" if rc == 0 else f"failed (exit {rc})"}
        returned = json.loads(out.read_text()) if rc == 0 and out.exists() else None
    if returned is not None:
        try:
            entry["figures"], entry["source"] = normalise(returned), "returned"
        except (AttributeError, TypeError, ValueError, IndexError) as e:
            entry["figures"], entry["source"] = {}, "returned"
            entry["status"] = f"failed (main returned no figures dict: {e})"
    else:
        entry["figures"], entry["source"] = from_printed(text), "printed"
    if rc != 0:
        print(f"   {path.name} failed (exit {rc})", flush=True)
    elif entry["status"] == "ok" and not entry["figures"]:
        entry["status"] = "ok, no figures"
        print(f"   {path.name}: no figures (its main returned nothing and printed no `name: value unit` "
              "line): see benchmarks/README.md", flush=True)
    return entry


# -- baselines --------------------------------------------------------------------------------------

PYTHON_CONTROL = r"""
import json, time
from dataclasses import replace
import control
import numpy as np
from dualspin import load_example
from dualspin.plant import eq6_tf
n = int(__import__("sys").argv[1])
d = load_example("paper_despin")
v0, c = d.vehicle, d.controller
rng = np.random.default_rng(0)
spins = rng.uniform(20, 120, n) * 2 * np.pi / 60
ixzs = rng.uniform(5, 50, n) * 1.3558179483314004
G = c.tf
control.feedback(eq6_tf(v0) * G, 1).poles()                # warm (imports, caches)
t0 = time.perf_counter()
for spin, ixz in zip(spins, ixzs):
    v = replace(v0, spin_rate=float(spin), Ixz_payload=float(ixz))
    p = control.feedback(eq6_tf(v) * G, 1).poles()
    root = p[np.argmin(np.abs(p - v.s_o))]
el = time.perf_counter() - t0
print(f"  python-control loop (feedback + poles): {1e6 * el / n:.0f} us/point over {n} designs")
NONE = {"better": "none"}
print("JSON " + json.dumps({"python_control_us_per_design": [1e6 * el / n, "us"],
                            "python_control_seconds": [el, "s"], "designs": {"value": n, "unit": "", **NONE}}))
"""

SOLVE_IVP = r"""
import json, sys, time
import numpy as np
from scipy.integrate import solve_ivp
from dualspin import load_example
from dualspin.core import nonlinear as nl
from dualspin.core.solve import controller_matrices
from dualspin.params import one_point
duration, rtol = float(sys.argv[1]), float(sys.argv[2])
d = load_example("paper_despin"); v, c = d.vehicle, d.controller
Ac, Cc, Dc = (x[0] for x in controller_matrices(one_point(v, c)))
P = nl.pack(np.array(v.inertia_matrix(rigid=True)), v.Izz_rotor, [], [], [], Ac, Cc, float(Dc), 1.0)
L = P.layout
y0 = np.zeros(L.size); y0[L.quaternion] = 1.0; y0[L.omega] = 0.005; y0[L.rotor_rate] = v.spin_rate
nl.rhs(0.0, y0, P)                                          # warm
t0 = time.perf_counter()
sol = solve_ivp(nl.rhs, (0, duration), y0, method="DOP853", rtol=rtol, atol=rtol * 1e-3, args=(P,))
el = time.perf_counter() - t0
steps = len(sol.t) - 1
assert sol.success, sol.message
print(f"  solve_ivp (DOP853) + Python rhs, {duration:g} s at rtol {rtol:g}: {el:.2f} s, {steps} steps, "
      f"{sol.nfev} rhs calls: {1e6 * el / steps:.0f} us/step, {1e6 * el / sol.nfev:.1f} us/rhs call")
NONE = {"better": "none"}
print("JSON " + json.dumps({"solve_ivp_us_per_step": [1e6 * el / steps, "us"],
                            "solve_ivp_us_per_rhs_call": [1e6 * el / sol.nfev, "us"],
                            "solve_ivp_seconds": [el, "s"],
                            "solve_ivp_steps": {"value": steps, "unit": "steps", **NONE},
                            "solve_ivp_rhs_calls": {"value": int(sol.nfev), "unit": "calls", **NONE},
                            "simulated_seconds": {"value": duration, "unit": "s", **NONE},
                            "rtol": {"value": rtol, "unit": "", **NONE}}))
"""

CSV_PER_ROW = r"""
import io, json, sys, time
import numpy as np
rows = int(sys.argv[1])
rng = np.random.default_rng(0)
# a sweep chunk's shape: two varied keys, 24 float result columns, 2 boolean columns
cols = [np.linspace(2.0, 12.5, rows), rng.uniform(1, 60, rows)]
cols += [rng.standard_normal(rows) * 10.0 ** rng.integers(-6, 6, rows) for _ in range(24)]
cols += [rng.random(rows) < 0.9 for _ in range(2)]
def per_row(arrays):
    # the CSV text one row at a time: floats "%.10g", booleans and integers "%d"
    fmt = ",".join("%d" if a.dtype == bool or a.dtype.kind in "iu" else "%.10g" for a in arrays)
    data = zip(*[a.astype(int).tolist() if a.dtype == bool else a.tolist() for a in arrays])
    return "\n".join(fmt % r for r in data) + "\n"
per_row([c[:1000] for c in cols])                           # warm
buf = io.StringIO()
t0 = time.perf_counter()
text = per_row(cols)
buf.write(text)
el = time.perf_counter() - t0
mb = len(text.encode()) / 1e6
print(f"  CSV per-row text writer: {rows} rows x {len(cols)} columns in {el:.2f} s: "
      f"{1e6 * el / rows:.2f} us/row, {mb / el:.1f} MB/s")
NONE = {"better": "none"}
print("JSON " + json.dumps({"csv_per_row_us_per_row": [1e6 * el / rows, "us"], "csv_per_row_MB_per_s": [mb / el, "MB/s"],
                            "rows": {"value": rows, "unit": "", **NONE},
                            "columns": {"value": len(cols), "unit": "", **NONE}}))
"""


def baseline(name: str, code: str, args: list[str], env=None, timeout=None) -> dict:
    print(f"== baseline: {name}", flush=True)
    rc, text, seconds = run_child([sys.executable, "-c", code, *map(str, args)], env=env, timeout=timeout)
    figs = {}
    for line in text.splitlines():
        if line.startswith("JSON "):
            figs = normalise(json.loads(line[5:]))
    return {"seconds": round(seconds, 3), "status": "ok" if rc == 0 and figs else f"failed (exit {rc})",
            "figures": figs}


def baselines(quick: bool, timeout) -> dict:
    nojit = dict(os.environ, NUMBA_DISABLE_JIT="1")
    return {
        "python_control_loop": baseline("python-control loop", PYTHON_CONTROL, [200], timeout=timeout),
        "solve_ivp_python_rhs": baseline("solve_ivp + Python rhs", SOLVE_IVP, [60.0 if quick else 300.0, 1e-10],
                                         env=nojit, timeout=timeout),
        "csv_per_row_writer": baseline("CSV per-row writer", CSV_PER_ROW, [20_000 if quick else 200_000],
                                       timeout=timeout),
    }


# -- the machine ------------------------------------------------------------------------------------

def _version(dist: str) -> str | None:
    from importlib import metadata
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith(("model name", "hardware", "processor\t: ")) and ":" in line:
                name = line.split(":", 1)[1].strip()
                if name and not name.isdigit():
                    return name
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _git(*args) -> str | None:
    try:
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, check=True,
                              timeout=30).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None


def machine() -> dict:
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    try:
        mem = next(int(line.split()[1]) * 1024 for line in Path("/proc/meminfo").read_text().splitlines()
                   if line.startswith("MemTotal:"))
    except (OSError, StopIteration):
        mem = None
    return {
        "cores": os.cpu_count(), "usable_cores": usable, "cpu_model": _cpu_model(),
        "memory_bytes": mem, "platform": platform.platform(),
        "python": platform.python_version(), "python_implementation": platform.python_implementation(),
        "versions": {d: _version(d) for d in ("dualspin", "numpy", "scipy", "numba", "control", "pint",
                                              "matplotlib", "dask")},
        "load_average_at_start": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
    }


# -- the score against the previous run ----------------------------------------------------------------

def compare(new: dict, old: dict | None) -> list[tuple]:
    """Attach ``previous`` and ``ratio`` (new / old) to each figure found in ``old``; the moves > 10 %."""
    if not old:
        return []
    moved = []
    for section in ("benchmarks", "baselines"):
        for bench, entry in new.get(section, {}).items():
            before = old.get(section, {}).get(bench, {}).get("figures", {})
            for name, fig in entry.get("figures", {}).items():
                prev = before.get(name, {}).get("value")
                if not isinstance(prev, (int, float)) or isinstance(prev, bool) or fig["value"] is None:
                    continue
                if fig.get("unit") != before[name].get("unit"):
                    continue
                fig["previous"] = prev
                if prev:
                    fig["ratio"] = round(fig["value"] / prev, 4)
                    way = better(fig)            # "none": context (a count), not a score
                    if way != "none" and abs(fig["ratio"] - 1) > 0.10:
                        how = "worse" if (fig["ratio"] > 1) == (way == "lower") else "better"
                        moved.append((bench, name, prev, fig["value"], fig.get("unit", ""), fig["ratio"], how))
    return moved


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="smaller runs, passed on to the benchmarks that take it")
    ap.add_argument("--only", nargs="*", metavar="NAME", help="only these benchmarks (bench_NAME.py or NAME)")
    ap.add_argument("--no-baselines", action="store_true", help="skip the baselines")
    ap.add_argument("-o", "--output", type=Path, default=RESULTS, help=f"results file (default {RESULTS})")
    ap.add_argument("--timeout", type=float, default=3600.0, help="seconds allowed for each benchmark")
    a = ap.parse_args(argv)

    started = time.time()
    t0 = time.perf_counter()
    result = {"schema": SCHEMA,
              "timestamp": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
              "commit": _git("rev-parse", "HEAD"),
              "work_tree_modified": bool(_git("status", "--porcelain", "--untracked-files=no")),
              "machine": machine(), "argv": sys.argv[1:], "benchmarks": {}, "baselines": {}}
    files = sorted(HERE.glob("bench_*.py"))
    if a.only:
        want = {n.removeprefix("bench_").removesuffix(".py") for n in a.only}
        files = [f for f in files if f.stem.removeprefix("bench_") in want]
    bench_argv = ["--quick"] if a.quick else []
    for f in files:
        result["benchmarks"][f.stem] = run_benchmark(f, bench_argv, a.timeout)
    if not a.no_baselines:
        result["baselines"] = baselines(a.quick, a.timeout)
    result["seconds"] = round(time.perf_counter() - t0, 1)
    result["machine"]["load_average_at_end"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None

    old = None
    if a.output.exists():
        try:
            old = json.loads(a.output.read_text())
        except (OSError, ValueError):
            old = None
    moved = compare(result, old)
    if old:
        result["previous"] = {"timestamp": old.get("timestamp"), "commit": old.get("commit")}
    a.output.parent.mkdir(parents=True, exist_ok=True)
    tmp = a.output.with_name(f".{a.output.name}.tmp")
    tmp.write_text(json.dumps(result, indent=1, sort_keys=False) + "\n")
    os.replace(tmp, a.output)

    failed = [k for s in ("benchmarks", "baselines") for k, e in result[s].items()
              if not e["status"].startswith("ok")]
    quiet = [k for k, e in result["benchmarks"].items() if e["status"] == "ok, no figures"]
    print(f"\n== wrote {a.output} ({result['seconds']:.0f} s, started {time.ctime(started)})")
    if old:
        print(f"   against {old.get('timestamp')} ({(old.get('commit') or '?')[:10]}): "
              + ("no figure moved by more than 10 %" if not moved else f"{len(moved)} figures moved by more than 10 %:"))
        for bench, name, prev, new, unit, ratio, how in moved:
            print(f"   {how:6s} {bench}: {name}: {prev:.4g} -> {new:.4g} {unit} ({ratio:.2f}x)")
    if quiet:
        print(f"   no figures from: {', '.join(quiet)} (benchmarks/README.md, the convention)")
    if failed:
        print(f"   failed: {', '.join(failed)}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
