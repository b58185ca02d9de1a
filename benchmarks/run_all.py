"""Run every benchmark in this folder; each prints its own figures."""

import runpy
import sys
from pathlib import Path

here = Path(__file__).parent
for f in sorted(here.glob("bench_*.py")):
    print(f"== {f.name}", flush=True)
    sys.argv = [str(f)] + sys.argv[1:]
    runpy.run_path(str(f), run_name="__main__")
