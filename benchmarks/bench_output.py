"""Output speed and memory: sweeps written to Parquet and CSV, end to end, against the per-row CSV writer.

Prints its figures; run ``python benchmarks/bench_output.py [--quick] [--runs N]``. Every figure is
a whole ``dualspin`` process (start-up, the sweep, the file written and committed), timed from
outside: wall seconds, user + system CPU seconds and the peak resident set of that process alone
(``os.wait4``), the median of ``--runs`` runs (the spread in brackets). Cases:

* 10^6 exact points (spin rate x Ixz^P grid of example 1, ``--exact``) to ``--out s.parquet``;
* the same to ``--csv s.csv``, and in the same run the same command with the CSV written by the
  per-row formatting the CSV writer used before (``csvformat.csv_rows_per_row``: the baseline);
* 10^8 closed-form points to Parquet (about 12 GB, written to /dev/null through a symlink named
  ``.parquet``, unless ``--keep-file``) and its peak memory, which must stay under 1 GB (the
  benchmark fails otherwise; the suite checks the same bound on 10^7 points).

``--quick`` runs every case 10x (the last 100x) smaller.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

EXACT = ["sweep", "paper_despin", "--vary", "vehicle.spin_rate=20rpm:120rpm:{n}",
         "--vary", "vehicle.Ixz_payload=10slug*ft**2:40slug*ft**2:{n}", "--exact"]
CLOSED = ["sweep", "paper_despin", "--vary", "vehicle.spin_rate=20rpm:120rpm:{n}",
          "--vary", "vehicle.Ixz_payload=5slug*ft**2:50slug*ft**2:{n}"]

# the command line with CsvSink writing each chunk through the per-row formatting (the old writer)
PER_ROW = """
import sys
import dualspin.output as o
from dualspin.csvformat import csv_rows_per_row

def write(self, values, cols):
    data = {**values, **cols}
    if self.header is None:
        self.header = list(data)
        self.out.write((",".join(self.header) + "\\n").encode())
    self.out.write(csv_rows_per_row([data[k] for k in self.header]).encode())

o.CsvSink.write = write
from dualspin.cli import main
sys.exit(main(sys.argv[1:]))
"""


def run_once(argv: list[str]) -> tuple[float, float, float]:
    """(wall s, CPU s, peak RSS MB) of one process, waited for with ``os.wait4``."""
    with tempfile.TemporaryFile() as err:
        t = time.perf_counter()
        p = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=err)
        _, status, ru = os.wait4(p.pid, 0)
        wall = time.perf_counter() - t
        p.returncode = os.waitstatus_to_exitcode(status)
        if p.returncode != 0:
            err.seek(0)
            raise SystemExit(f"{' '.join(argv)} failed ({p.returncode}): {err.read().decode()[-2000:]}")
    return wall, ru.ru_utime + ru.ru_stime, ru.ru_maxrss / 1024


def measure(label: str, argv: list[str], runs: int) -> list[float]:
    """Print and return the medians (wall s, CPU s, peak MB) of ``runs`` runs."""
    rows = [run_once(argv) for _ in range(runs)]
    med = [statistics.median(r[i] for r in rows) for i in range(3)]
    lo = [min(r[i] for r in rows) for i in range(3)]
    hi = [max(r[i] for r in rows) for i in range(3)]
    print(f"{label:58s} wall {med[0]:6.2f} s [{lo[0]:.2f}-{hi[0]:.2f}]  cpu {med[1]:6.2f} s  "
          f"peak {med[2]:6.0f} MB [{lo[2]:.0f}-{hi[2]:.0f}]", flush=True)
    return med


def figures(name: str, med: list[float]) -> dict:
    return {f"{name}_wall": {"value": med[0], "unit": "s"}, f"{name}_cpu": {"value": med[1], "unit": "s"},
            f"{name}_peak_rss": {"value": med[2], "unit": "MB"}}


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="every case 10x smaller (the 10^8 case 100x)")
    ap.add_argument("--runs", type=int, default=3, help="runs per case (default 3; the median is printed)")
    ap.add_argument("--keep-file", action="store_true", help="write the 10^8-point Parquet file to disk")
    a = ap.parse_args(argv)
    cli = [sys.executable, "-m", "dualspin.cli"]
    n6 = 316 if a.quick else 1000
    n8 = 1000 if a.quick else 10000
    exact = [x.format(n=n6) for x in EXACT]
    with tempfile.TemporaryDirectory(dir=os.environ.get("TMPDIR", "/tmp")) as tmp:
        tmp = Path(tmp)
        run_once(cli + exact[:3] + ["vehicle.spin_rate=20rpm:120rpm:2"])       # warm: the compiled kernels cached
        run_once(cli + exact + ["--csv", str(tmp / "warm.csv")])
        pts = f"{n6 * n6:.0e}".replace("e+0", "e")
        print(f"== {pts} exact points (the sweep alone, then each output)")
        out = figures("sweep_exact_no_file", measure("no file", cli + exact, a.runs))
        out |= figures("sweep_exact_parquet", measure("--out s.parquet", cli + exact + ["--out", str(tmp / "s.parquet")],
                                                      a.runs))
        size = (tmp / "s.parquet").stat().st_size / 1e6
        out |= figures("sweep_exact_csv", measure("--csv s.csv (whole columns)",
                                                  cli + exact + ["--csv", str(tmp / "s.csv")], a.runs))
        csv_size = (tmp / "s.csv").stat().st_size / 1e6
        out |= figures("sweep_exact_csv_per_row", measure(
            "--csv s.csv, per-row formatting (the old writer)",
            [sys.executable, "-c", PER_ROW] + exact + ["--csv", str(tmp / "old.csv")], a.runs))
        same = (tmp / "s.csv").read_bytes() == (tmp / "old.csv").read_bytes()
        if not same:
            raise SystemExit("the two CSV files differ")
        print(f"   Parquet {size:.0f} MB, CSV {csv_size:.0f} MB; the two CSV files are "
              f"{'identical' if same else 'DIFFERENT'}")
        target = tmp / "big.parquet"
        if not a.keep_file:
            target.symlink_to(os.devnull)
        closed = [x.format(n=n8) for x in CLOSED]
        print(f"== {n8 * n8:.0e} closed-form points to Parquet ({'a file' if a.keep_file else '/dev/null'})")
        big = measure("--out big.parquet", cli + closed + ["--out", str(target)], 1)
        out |= figures("sweep_closed_form_1e8_parquet" if not a.quick else "sweep_closed_form_1e6_parquet", big)
        print(f"   peak {big[2]:.0f} MB: {'within' if big[2] < 1024 else 'OVER'} the 1 GB bound")
        if big[2] >= 1024:      # the bound the suite checks at 10^7 points (tests/test_parquet_output.py)
            raise SystemExit(f"the {n8 * n8:.0e}-point Parquet sweep peaked at {big[2]:.0f} MB, over 1 GB")
        if a.keep_file:
            print(f"   Parquet {target.stat().st_size / 1e9:.1f} GB")
    return out


if __name__ == "__main__":
    main()
