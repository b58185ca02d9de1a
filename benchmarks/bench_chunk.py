"""The Python side of one sweep / Monte Carlo chunk, stage by stage (CPU ms per 65536-point chunk).

Prints its figures and returns them (``main``, benchmarks/README.md); run
``python benchmarks/bench_chunk.py [--quick]``. One chunk of the closed-form sweep of example 1
(spin rate x Ixz^P, as the 10^8-point tests) goes through each stage of ``dualspin sweep`` in
turn: the grid values, :func:`~dualspin.params.make_batch`, the closed forms (the compiled kernel),
the results table (:func:`~dualspin.results.mode_table`), the streamed summary and boundary finder
of the command, the Parquet writer (to /dev/null), and the Monte Carlo summary (percentile sketch,
least-damped samples, past 10^6 samples). Times are the calling thread's CPU time (``time.thread_time``), the median
of the repetitions: the kernel's other threads are not counted.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

from dualspin import load_example
from dualspin import montecarlo as mc
from dualspin import sweep as sw
from dualspin.core.solve import closed_forms
from dualspin.output import ParquetSink
from dualspin.params import make_batch
from dualspin.parallel import CHUNK
from dualspin.results import evaluate_batch, mode_table


def _cpu_ms(fn, reps: int) -> float:
    """Median CPU time of ``fn()`` in ms over ``reps`` calls, after one call to warm up."""
    fn()
    times = []
    for _ in range(reps):
        t = time.thread_time()
        fn()
        times.append(1e3 * (time.thread_time() - t))
    return statistics.median(times)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer repetitions")
    a = ap.parse_args(argv)
    reps = 5 if a.quick else 30
    d = load_example("paper_despin")
    axes = [sw.parse_vary(d, "vehicle.spin_rate=20rpm:120rpm:10000"),
            sw.parse_vary(d, "vehicle.Ixz_payload=5slug*ft**2:50slug*ft**2:10000")]
    i0 = 40 * CHUNK
    values = sw.grid_values(axes, i0, i0 + CHUNK)
    b = make_batch(d, values)
    modes = closed_forms(b)
    cols, _ = evaluate_batch(b, exact=False)
    summary, finder, mcs = sw.Summary(), sw.BoundaryFinder(axes), mc.Summary(exact=False)
    while mcs.n <= mc.EXACT_SAMPLES:                       # past the exact limit: the percentile sketch
        mcs.feed(values, cols, {})
    sink = ParquetSink(os.devnull)
    stages = {
        "grid values": lambda: sw.grid_values(axes, i0, i0 + CHUNK),
        "make_batch": lambda: make_batch(d, values),
        "closed forms (kernel)": lambda: closed_forms(b),
        "mode_table": lambda: mode_table(modes),
        "evaluate_batch (closed form)": lambda: evaluate_batch(b, exact=False),
        "sweep Summary.feed": lambda: summary.feed(cols),
        "BoundaryFinder.feed": lambda: finder.feed(i0, cols),
        "ParquetSink.write": lambda: sink.write(values, cols),
        "Monte Carlo Summary.feed": lambda: mcs.feed(values, cols, {}),
    }
    figures = {}
    try:
        for name, fn in stages.items():
            ms = _cpu_ms(fn, reps)
            print(f"{name}: {ms:.3f} ms")
            figures[name] = (ms, "ms")
    finally:
        sink.abort()
    figures["points per chunk"] = {"value": CHUNK, "unit": "points", "better": "none"}
    return figures


if __name__ == "__main__":
    main()
