"""Start-up: what the command imports (README, "Start-up"; issue 13, item 1).

``dualspin --version``, ``--help`` and ``COMMAND --help`` import none of the heavy libraries (not numpy
either); ``analyze`` imports numpy and what it computes with, never python-control, scipy.signal,
matplotlib or numba, and no pint for a configuration in the usual unit spellings (their conversion
factors, pint's own, are kept in :mod:`dualspin.units` and checked here to the bit). The imports are
read from ``python -X importtime`` of a fresh interpreter, not timed (timings are noisy; the figures
are ``benchmarks/bench_startup.py``'s).
"""

from __future__ import annotations

import math
import random
import subprocess
import sys

import pytest

from dualspin import units

HEAVY = ("control", "scipy", "scipy.signal", "matplotlib", "numba", "llvmlite", "pint", "numpy", "dask")
ANALYZE_NEVER = ("control", "scipy.signal", "matplotlib", "numba", "llvmlite", "dask")


def imported(code: str) -> set[str]:
    """Every module a fresh interpreter imports running ``code`` (``-X importtime``'s list)."""
    p = subprocess.run([sys.executable, "-X", "importtime", "-c", code], capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    names = {line.rsplit("|", 1)[1].strip() for line in p.stderr.splitlines() if line.startswith("import time:")}
    names.discard("package")            # the header line
    return names


def cli(*argv: str) -> str:
    """Code running ``dualspin ARGV`` as the entry point does (``--help`` exits through SystemExit)."""
    return ("import sys, dualspin.cli\n"
            "try:\n"
            f"    rc = dualspin.cli.main({list(argv)!r})\n"
            "except SystemExit as e:\n"
            "    rc = e.code\n"
            "assert rc == 0, rc\n")


def heavy_in(names: set[str], which=HEAVY) -> list[str]:
    return sorted(n for n in which if n in names)


def test_the_import_list_is_read():
    """The checker sees the imports: python-control pulls in scipy.signal and matplotlib."""
    names = imported("import control")
    assert {"control", "scipy.signal", "numpy"} <= names
    assert "control" in heavy_in(names, ANALYZE_NEVER)


@pytest.mark.parametrize("argv", [["--version"], ["--help"], ["analyze", "--help"], ["sweep", "--help"],
                                  ["montecarlo", "--help"], ["tune", "--help"], ["simulate", "--help"]],
                         ids=" ".join)
def test_version_and_help_import_no_heavy_library(argv):
    names = imported(cli(*argv))
    assert "dualspin.cli" in names
    assert heavy_in(names) == [], f"dualspin {' '.join(argv)} imports {heavy_in(names)}"


@pytest.mark.parametrize("example", ["paper_despin", "paper_pointing"])
@pytest.mark.parametrize("json", [True, False], ids=["json", "text"])
def test_analyze_imports_only_what_it_uses(example, json):
    names = imported(cli("analyze", example, *(["--json"] if json else [])))
    assert {"dualspin.analysis", "numpy"} <= names
    assert heavy_in(names, ANALYZE_NEVER) == [], heavy_in(names, ANALYZE_NEVER)
    assert "pint" not in names, "the examples' units are converted without pint"


@pytest.mark.parametrize("preset", [None, "2"])
def test_the_command_runs_blas_on_one_thread_unless_told(preset):
    """``dualspin`` sets OPENBLAS_NUM_THREADS=1 before numpy loads OpenBLAS (src/dualspin/cli.py);
    a value in the environment is kept. Read from OpenBLAS itself, in the command's process."""
    import os

    code = ("import ctypes, glob, os\n"
            "import dualspin.cli\n"
            "import numpy\n"
            "libs = os.path.join(os.path.dirname(numpy.__file__), '..', 'numpy.libs')\n"
            "blas = ctypes.CDLL(glob.glob(os.path.join(libs, '*openblas*'))[0])\n"
            "get = [n for n in ('scipy_openblas_get_num_threads64_', 'openblas_get_num_threads64_',\n"
            "                   'openblas_get_num_threads') if hasattr(blas, n)][0]\n"
            "print(getattr(blas, get)())\n")
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    if preset:
        env["OPENBLAS_NUM_THREADS"] = preset
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == [preset or "1"]


def test_the_library_analyzes_without_python_control_and_still_speaks_it():
    """The numeric path needs no python-control; ``Controller.tf`` and a user's system import it then."""
    code = ("import sys, dualspin\n"
            "d = dualspin.load_example('paper_despin')\n"
            "a = dualspin.analyze(d.vehicle, d.controller)\n"
            "assert 'control' not in sys.modules and 'scipy.signal' not in sys.modules\n"
            "import control\n"
            "G = control.tf(d.controller.num, d.controller.den)\n"
            "b = dualspin.analyze(d.vehicle, G)\n"
            "assert b.nutation.tau_exact == a.nutation.tau_exact\n"
            "assert d.controller.tf.num[0][0].tolist() == G.num[0][0].tolist()\n")
    assert "control" in imported(code)


# -- the unit factors kept from pint ----------------------------------------------------------------

def _same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or (a == b and math.copysign(1, a) == math.copysign(1, b))


@pytest.mark.parametrize("si", sorted(units.SI_PER_UNIT))
def test_kept_si_factors_are_pints(si):
    ureg = units.registry()
    ureg._build_cache()     # pint's cached conversions depend, to the last bit, on what was converted before
    for unit, f in units.SI_PER_UNIT[si].items():
        m = ureg.Quantity(1, unit).to(si).magnitude
        assert type(m) is type(f) and m == f, f"{unit} -> {si}: pint {m!r}, kept {f!r}: regenerate the table"


@pytest.mark.parametrize("base", sorted(units.UNIT_PER_SI))
def test_kept_display_factors_are_pints(base):
    ureg = units.registry()
    ureg._build_cache()
    for unit, f in units.UNIT_PER_SI[base].items():
        m = ureg.Quantity(1.0, base).to(unit).magnitude
        assert m == f, f"{base} -> {unit}: pint {m!r}, kept {f!r}: regenerate the table"
        for x in (0.0, -0.0, 1e-9, 0.7, 29.5, -3.25, 1.0 / 3.0, 12345.678, 1e12):
            assert _same(units.from_si(x, base, unit), float(ureg.Quantity(x, base).to(unit).magnitude))


def _numbers(rng):
    yield from ("0", "1", "7", "70", "1000", "-5", "+5", "0.6", ".5", "5.", "1e3", "2E-3", "1.2e+2",
                "-0.0", "123456789012345678901", "1e400", "1e-400", "0.1", "3.0000000000000004")
    for _ in range(60):
        x = rng.choice([rng.uniform(-1e3, 1e3), 10 ** rng.uniform(-8, 8), rng.randint(0, 10**6)])
        yield rng.choice([repr(x), f"{x:.6g}", f"{x:.3e}"])


@pytest.mark.parametrize("kind", sorted(units.KINDS))
def test_plain_quantity_strings_parse_as_pint_parses_them(kind):
    """``"<number> <unit>"`` with a kept unit gives pint's float to the bit; each spelling of the number
    and of the separator pint accepts, and the same error where pint refuses."""
    units.registry()._build_cache()     # pint's cache: see test_kept_si_factors_are_pints
    rng = random.Random(kind)
    for unit in units.SI_PER_UNIT[units.KINDS[kind].si]:
        for num in _numbers(rng):
            for sep in (" ", "", "*", " * ", "  "):
                text = f"{num}{sep}{unit}"
                assert units._simple_si(text, units.KINDS[kind].si) is not None, text
                fast = _outcome(units.parse_quantity, text, kind)
                slow = _outcome(_by_pint, text, kind)
                assert _same(fast, slow) if isinstance(fast, float) else fast == slow, (text, fast, slow)


def _by_pint(text, key, kind):
    x = units._pint_si(text, key, kind)
    if kind == "frequency":
        x /= 2.0 * math.pi
    return units.check_range(x, key, kind, text)


def _outcome(fn, text, kind):
    try:
        return fn(text, "k", kind)
    except units.ConfigError as e:
        return str(e)


@pytest.mark.parametrize("text", ["070 rpm", "1_000 s", "0x10 s", "5e rpm", "70 RPM", "70 rpm rpm", "- 5 rpm",
                                  "70 slug * ft**2", "nan rpm", "inf s", "5 rpm/s", "1e3", "3 s**2"])
def test_other_strings_go_through_pint(text):
    """Anything but the plain form falls back to pint (pint reads '070 rpm' as 0 rpm: never guessed)."""
    for kind in ("angular_rate", "time", "inertia"):
        assert units._simple_si(text, units.KINDS[kind].si) is None
        assert _outcome(units.parse_quantity, text, kind) == _outcome(_by_pint, text, kind)
