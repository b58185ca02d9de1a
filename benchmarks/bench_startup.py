"""Start-up: wall time of whole ``dualspin`` processes, against ``python -c "import control"``.

Each command runs ``--runs`` times (default 10, after one warm-up run each), the three in turn
(A B C A B C ...) so that a change in the machine's load shifts all of them alike; every run is a
fresh process, timed from outside (``time.perf_counter`` around ``subprocess.run``), with its CPU
time (user + system) from ``resource.getrusage(RUSAGE_CHILDREN)``. Printed: min and median of each.
On a loaded machine the wall time exceeds the CPU time; quote the medians, and the ratio to
``import control`` measured in the same run.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path


def dualspin_command() -> list[str]:
    """The installed ``dualspin`` script beside this interpreter, else ``python -m dualspin.cli``."""
    script = Path(sys.executable).with_name("dualspin")
    return [str(script)] if script.exists() else [sys.executable, "-m", "dualspin.cli"]


def run_once(cmd: list[str]) -> tuple[float, float]:
    """(wall s, cpu s) of one run of ``cmd``; it must succeed."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({p.returncode}): {p.stderr.decode()[-500:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10, help="timed runs of each command (default 10)")
    ap.add_argument("--quick", action="store_true", help="3 runs of each command")
    args = ap.parse_args(argv)
    if args.quick:
        args.runs = 3
    ds = dualspin_command()
    commands = {
        "dualspin --version": ds + ["--version"],
        "dualspin analyze paper_despin --json": ds + ["analyze", "paper_despin", "--json"],
        'python -c "import control"': [sys.executable, "-c", "import control"],
    }
    for cmd in commands.values():          # warm-up: the file cache, __pycache__
        run_once(cmd)
    times: dict[str, list[tuple[float, float]]] = {name: [] for name in commands}
    for _ in range(args.runs):
        for name, cmd in commands.items():
            times[name].append(run_once(cmd))
    print(f"start-up, {args.runs} runs each (fresh processes, interleaved); seconds")
    if sys.flags.dont_write_bytecode:
        print("  (PYTHONDONTWRITEBYTECODE is set: each run compiles dualspin's sources, about 0.1 s more; "
              "set PYTHONPYCACHEPREFIX and unset it for an installed package's figures)")
    print(f"  {'command':<40} {'wall min':>9} {'wall median':>12} {'cpu median':>11}")
    for name, t in times.items():
        wall, cpu = [w for w, _ in t], [c for _, c in t]
        print(f"  {name:<40} {min(wall):>9.3f} {statistics.median(wall):>12.3f} {statistics.median(cpu):>11.3f}")
    ref = statistics.median(w for w, _ in times['python -c "import control"'])
    for name in list(commands)[:2]:
        print(f"  {name}: {statistics.median(w for w, _ in times[name]) / ref:.2f} x import control (median wall)")
    figures = {}
    for name, t in times.items():
        figures[f"{name}: wall median"] = (statistics.median(w for w, _ in t), "s")
        figures[f"{name}: cpu median"] = (statistics.median(c for _, c in t), "s")
    return figures


if __name__ == "__main__":
    main()
