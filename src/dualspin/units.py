"""The one pint registry of dualspin and quantity parsing at the boundary.

The numeric core is unit-free SI. Quantities enter only through
:func:`parse_quantity`, used by :mod:`dualspin.config` and the command line.

pint's *Hz trap*: in stock pint ``1 Hz`` converts to ``1 rad/s`` (radian is
dimensionless and no 2 pi is inserted) while ``rpm`` converts correctly.
This registry redefines ``hertz = revolution / second`` so that every
spelling of a rate converts correctly to rad/s. Keys named ``frequency``
hold cycles per second; :func:`parse_quantity` with ``kind="frequency"``
returns Hz whichever spelling (``"15.5 Hz"``, ``"97.4 rad/s"``) was used.

Hardening (docs/reference.md, "Representable ranges"): a quantity string is
checked *before* pint parses it (pint's parser is quadratic in the length and
evaluates integer powers exactly, so ``"9**9**9 rpm"`` would never finish):
at most :data:`MAX_QUANTITY_CHARS` characters and :data:`MAX_OPERATORS`
operators, every exponent a plain number of magnitude at most
:data:`MAX_EXPONENT`, no power of a power. Every parsed value must be zero or
within the magnitude range of its kind in :data:`KINDS`.

Start-up: importing pint and building its registry take about half a second, so the registry
(:func:`registry`, also ``units.ureg`` and ``units.Q_``) is built on first use, and a quantity
string of the plain form ``"<number> <unit>"`` with one of the unit spellings of
:data:`SI_PER_UNIT` (those of the examples and of the display) is converted by pint's own
conversion factor, kept here, without pint: the same float, to the bit (``tests/test_startup.py``
checks every factor against the registry). Anything else (another unit, an expression, an error)
goes through pint.
"""

from __future__ import annotations

import math
import re
import reprlib
import threading
from numbers import Real
from typing import TYPE_CHECKING, NamedTuple

from .errors import ConfigError

if TYPE_CHECKING:  # pragma: no cover
    import pint

_REGISTRY = None
_REGISTRY_LOCK = threading.Lock()


def registry() -> "pint.UnitRegistry":
    """The one pint registry of dualspin (``hertz = revolution / second``), built on first use."""
    global _REGISTRY
    if _REGISTRY is None:
        with _REGISTRY_LOCK:            # one registry even if threads ask at once: quantities of two never mix
            if _REGISTRY is None:
                import pint

                reg = pint.UnitRegistry(on_redefinition="ignore")
                reg.define("hertz = revolution / second = Hz")
                _REGISTRY = reg
    return _REGISTRY


def __getattr__(name: str):
    """``ureg`` (the registry) and ``Q_`` (its Quantity), built on first use (PEP 562)."""
    if name == "ureg":
        return registry()
    if name == "Q_":
        return registry().Quantity
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


class Kind(NamedTuple):
    """A quantity kind: the SI unit the core uses, a description, and the representable
    magnitude range ``lo <= |x| <= hi`` of its SI value (zero is always representable)."""

    si: str
    what: str
    lo: float
    hi: float


# kind -> Kind; the ONE table of units and representable ranges (docs/reference.md)
KINDS: dict[str, Kind] = {
    "inertia": Kind("kg * m**2", "a moment of inertia, e.g. '100 slug*ft**2'", 1e-9, 1e12),
    "angular_rate": Kind("rad / s", "an angular rate, e.g. '70 rpm' or '0.1 rad/s'", 1e-9, 1e8),
    "frequency": Kind("rad / s", "a frequency, e.g. '15.5 Hz'", 1e-9, 1e7),        # range in Hz
    "time": Kind("s", "a time, e.g. '3 s'", 1e-9, 1e6),
    "delay": Kind("s", "a delay, e.g. '0.02 s'", 1e-9, 100.0),      # exp(-s T) overflows beyond
    "gain": Kind("N * m / rad", "a torque per angle, e.g. '0.6 ft*lbf/deg'", 1e-12, 1e12),
    "dimensionless": Kind("dimensionless", "a plain number (or a percentage, '1.2 %')", 1e-20, 1e20),
    "angle": Kind("rad", "an angle, e.g. '10 deg'", 1e-9, 1e4),
    "mass": Kind("kg", "a mass, e.g. '2 kg' or '0.1 slug'", 1e-9, 1e9),
    "length": Kind("m", "a length, e.g. '1.2 m' or '3 ft'", 1e-9, 1e6),
    "stiffness": Kind("N / m", "a spring stiffness, e.g. '50 N/m' or '3 lbf/ft'", 1e-9, 1e12),
    "damping": Kind("N * s / m", "a damping coefficient, e.g. '2 N*s/m'", 1e-9, 1e12),
    "torque": Kind("N * m", "a torque, e.g. '0.5 N*m' or '0.4 ft*lbf'", 1e-12, 1e9),
    "torque_rate": Kind("N * m / s", "a torque slew rate, e.g. '2 N*m/s'", 1e-12, 1e12),
    "rotational_damping": Kind("N * m * s / rad", "a torque per angular rate, e.g. '0.01 N*m*s/rad'", 1e-12, 1e12),
}

MAX_QUANTITY_CHARS = 200   # longest quantity string parsed
MAX_OPERATORS = 32         # most operators (* / ** and implicit products) in one quantity string
MAX_EXPONENT = 100         # largest |exponent| after ** or ^
MAX_STAGES = 16            # most controller stages, and highest order of one tf list

# SI unit of a kind -> {unit as written: SI value of one unit}, each pint's own conversion factor
# (``registry().Quantity(1, unit).to(si).magnitude``; an int where pint's is, as the product is then exact);
# ``"<number> <unit>"`` with one of these is ``number * factor``, pint's very arithmetic (module docstring)
SI_PER_UNIT: dict[str, dict[str, float]] = {
    "kg * m**2": {"kg*m**2": 1, "slug*ft**2": 1.3558179483314006},
    "rad / s": {"rad/s": 1, "rpm": 0.10471975511965977, "Hz": 6.283185307179586, "deg/s": 0.017453292519943295},
    "s": {"s": 1, "ms": 0.001, "min": 60},
    "N * m / rad": {"N*m/rad": 1, "ft*lbf/deg": 77.68264622747554, "ft*lbf/rad": 1.3558179483314001,
                    "N*m/deg": 57.29577951308232},
    "dimensionless": {"%": 0.01},
    "rad": {"rad": 1, "deg": 0.017453292519943295},
    "kg": {"kg": 1, "slug": 14.59390293720637},
    "m": {"m": 1, "ft": 0.30479999999999996},
    "N / m": {"N/m": 1, "lbf/ft": 14.59390293720637},
    "N * s / m": {"N*s/m": 1, "lbf*s/ft": 14.59390293720637},
    "N * m": {"N*m": 1, "ft*lbf": 1.3558179483314001, "mN*m": 0.001},
    "N * m / s": {"N*m/s": 1, "ft*lbf/s": 1.3558179483314001},
    "N * m * s / rad": {"N*m*s/rad": 1, "ft*lbf*s/rad": 1.3558179483314001, "N*m*s": 1},
}
# the other way, for display: base (an SI unit, or Hz) -> {unit: pint's factor of Quantity(x, base).to(unit)}
UNIT_PER_SI: dict[str, dict[str, float]] = {
    "kg * m**2": {"kg*m**2": 1.0, "slug*ft**2": 0.7375621492772655},
    "rad / s": {"rad/s": 1.0, "rpm": 9.549296585513721, "Hz": 0.15915494309189535, "deg/s": 57.29577951308232},
    "Hz": {"Hz": 1.0, "rad/s": 6.283185307179586, "rpm": 60.0},
    "s": {"s": 1.0, "ms": 1000.0, "min": 0.016666666666666666},
    "N * m / rad": {"N*m/rad": 1.0, "ft*lbf/deg": 0.012872887942974197, "ft*lbf/rad": 0.7375621492772655,
                    "N*m/deg": 0.017453292519943295},
    "dimensionless": {"%": 100.0},
    "rad": {"rad": 1.0, "deg": 57.29577951308232},
    "kg": {"kg": 1.0, "slug": 0.06852176585679173},
    "m": {"m": 1.0, "ft": 3.2808398950131235},
    "N / m": {"N/m": 1.0, "lbf/ft": 0.06852176585679173},
    "N * s / m": {"N*s/m": 1.0, "lbf*s/ft": 0.06852176585679173},
    "N * m": {"N*m": 1.0, "ft*lbf": 0.7375621492772655},
    "N * m / s": {"N*m/s": 1.0, "ft*lbf/s": 0.7375621492772655},
    "N * m * s / rad": {"N*m*s/rad": 1.0, "ft*lbf*s/rad": 0.7375621492772655},
}
KNOWN_UNITS = frozenset(u for t in (SI_PER_UNIT, UNIT_PER_SI) for d in t.values() for u in d)
# "<number> <unit>": a number as pint's tokenizer reads it (no leading zeros: pint reads '070 rpm' as 0 rpm)
_SIMPLE = re.compile(r"\s*([-+]?(?:(?:0|[1-9]\d*)(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?)"
                     r"\s*\*?\s*([A-Za-z%][A-Za-z0-9*/%]*)\s*")


def _simple_si(text: str, si: str) -> float | None:
    """The SI value of ``text`` when it is ``"<number> <unit>"`` with a unit of :data:`SI_PER_UNIT` for ``si``
    (pint's result, to the bit), else None."""
    m = _SIMPLE.fullmatch(text)
    f = SI_PER_UNIT.get(si, {}).get(m.group(2)) if m else None
    if f is None:
        return None
    t = m.group(1)
    number = int(t) if t.lstrip("+-").isdigit() else float(t)     # pint's magnitude: an int for an integer
    return float(number * f)


def from_si(x: float, base: str, unit: str) -> float:
    """``x`` in ``base`` (an SI unit of :data:`KINDS`, or Hz) converted to ``unit``: pint's
    ``Quantity(x, base).to(unit)``, without pint for the units of :data:`UNIT_PER_SI`."""
    f = UNIT_PER_SI.get(base, {}).get(unit)
    if f is not None:
        return float(x * f)
    return float(registry().Quantity(x, base).to(unit).magnitude)


def convertible(unit: str, base: str) -> bool:
    """Whether ``unit`` converts to ``base`` (an SI unit of :data:`KINDS`, or Hz)."""
    if unit in UNIT_PER_SI.get(base, {}):
        return True
    try:
        registry().Quantity(1.0, unit).to(base)
        return True
    except Exception:  # noqa: BLE001
        return False


_EXPONENT = re.compile(r"\s*(\()?\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)(?![\w.])\s*(?(1)\))")


def shorten(text: str, n: int = 80) -> str:
    """``repr(text)``, cut to a short prefix (``'1111...' (100000 characters)``) when long."""
    if len(text) <= n:
        return repr(text)
    return f"{text[:n]!r}... ({len(text)} characters)"


def _check_complexity(text: str, key: str) -> None:
    """Refuse, before pint parses it, a string that is too long, too complex or a power tower."""
    if len(text) > MAX_QUANTITY_CHARS:
        raise ConfigError(f"{shorten(text)} is too long for a quantity (at most {MAX_QUANTITY_CHARS} "
                          "characters)", key)
    from pint.util import string_preprocessor

    s = string_preprocessor(text)       # what pint will parse: '^' -> '**', superscripts -> '**(n)'
    if s.count("*") + s.count("/") > MAX_OPERATORS:
        raise ConfigError(f"{shorten(text)} is too complex for a quantity (at most {MAX_OPERATORS} "
                          "operators)", key)
    for m in re.finditer(r"\*\*", s):
        e = _EXPONENT.match(s, m.end())
        if not e:
            raise ConfigError(f"{shorten(text)}: an exponent must be a plain number", key)
        if abs(float(e.group(2))) > MAX_EXPONENT:
            raise ConfigError(f"{shorten(text)}: exponent {e.group(2)} is beyond the bound "
                              f"|exponent| <= {MAX_EXPONENT}", key)
        if s[e.end():].lstrip().startswith("**"):
            raise ConfigError(f"{shorten(text)}: chained powers (a**b**c) are not accepted", key)
        base = s[:m.start()].rstrip()
        if base.endswith(")"):
            depth, j = 0, len(base) - 1
            while j >= 0:
                depth += {")": 1, "(": -1}.get(base[j], 0)
                if depth == 0:
                    break
                j -= 1
            if "**" in base[j:]:
                raise ConfigError(f"{shorten(text)}: a power of a power ((a**b)**c) is not accepted", key)


def check_range(x: float, key: str, kind: str, given=None) -> float:
    """Check that ``x`` is representable for ``kind`` (the range of :data:`KINDS`).

    Parameters
    ----------
    x : float
        The SI value (Hz for ``kind="frequency"``).
    key : str
        The configuration key or command-line option, named in the error.
    kind : str
        A key of :data:`KINDS`.
    given : str or float, optional
        The value as the user wrote it, quoted (shortened) in the error.

    Returns
    -------
    float
        ``x``, finite and zero or with ``lo <= |x| <= hi``.

    Raises
    ------
    ConfigError
        Naming ``key`` and the range.
    """
    k = KINDS[kind]
    shown = f"{shorten(given)} = {x:.6g} {si_unit(kind)}" if isinstance(given, str) else f"{x:.6g} {si_unit(kind)}"
    if not math.isfinite(x):
        raise ConfigError(f"{shorten(given) if isinstance(given, str) else repr(x)} is not finite", key)
    if x != 0 and not k.lo <= abs(x) <= k.hi:
        raise ConfigError(f"{shown} is outside the representable range: the magnitude "
                          f"must be 0 or {k.lo:g} to {k.hi:g} {si_unit(kind)}", key)
    return x


def parse_quantity(value, key: str, kind: str) -> float:
    """Return ``value`` as an SI float for a quantity of ``kind``.

    Parameters
    ----------
    value : float or str
        A number (already SI: kg m^2, N m/rad, rad/s, s, and Hz for
        ``kind="frequency"``) or a string with units parsed by pint.
    key : str
        The configuration key or command-line option, named in errors.
    kind : str
        A key of :data:`KINDS`.

    Returns
    -------
    float
        The SI value, zero or within the representable range of ``kind``.

    Raises
    ------
    ConfigError
        Naming ``key``, on a wrong dimension, an unparsable, too long or too
        complex string, a value that is not finite or out of range, and for
        ``kind="dimensionless"`` a string with units other than percent.
    """
    si, what = KINDS[kind].si, KINDS[kind].what
    if isinstance(value, bool):
        raise ConfigError(f"expected {what}, got {value!r}", key)
    if isinstance(value, Real):
        try:
            x = float(value)
        except OverflowError:
            raise ConfigError(f"{value:.6g} is outside the representable range", key) from None
    elif isinstance(value, str):
        x = _simple_si(value, si) if len(value) <= MAX_QUANTITY_CHARS else None
        if x is None:
            x = _pint_si(value, key, kind)
        if kind == "frequency":
            x /= 2.0 * math.pi  # rad/s -> Hz
    else:
        raise ConfigError(f"expected {what}, got {type(value).__name__} {reprlib.repr(value)}", key)
    return check_range(x, key, kind, value)


def _pint_si(value: str, key: str, kind: str) -> float:
    """The SI value of the quantity string ``value`` of ``kind``, parsed by pint (after the checks of
    :func:`_check_complexity`)."""
    import pint

    si, what = KINDS[kind].si, KINDS[kind].what
    _check_complexity(value, key)
    ureg = registry()
    try:
        q = ureg.Quantity(value)
    except Exception:
        raise ConfigError(f"cannot parse {shorten(value)} as {what}", key) from None
    if not isinstance(q, pint.Quantity):
        q = ureg.Quantity(q, "dimensionless")
    if kind == "dimensionless" and not (q.unitless or q.units == ureg.percent):
        # pint takes deg, rad, rpm/Hz ratios... as dimensionless: '0.012 deg' would silently be 2e-4
        raise ConfigError(f"{shorten(value)} has units {q.units:~}; expected a plain number "
                          "or a percentage ('1.2 %')", key)
    try:
        return float(q.to(si).magnitude)
    except pint.DimensionalityError:
        raise ConfigError(
            f"{shorten(value)} has dimension {q.dimensionality}; expected {what}", key
        ) from None
    except (OverflowError, ArithmeticError, ValueError, TypeError):
        raise ConfigError(f"{shorten(value)} is outside the representable range", key) from None


def si_unit(kind: str) -> str:
    """The unit of the SI value the core uses for ``kind`` (Hz for ``frequency``)."""
    return "Hz" if kind == "frequency" else KINDS[kind].si.replace(" ", "")


def cli_quantity(text: str, key: str, kind: str) -> float:
    """A command-line quantity: a bare number is SI (as in the configuration), else a string with units.

    The same checks as :func:`parse_quantity` (length, complexity, range) apply.
    """
    if len(text) <= MAX_QUANTITY_CHARS:
        try:
            x = float(text)
        except ValueError:
            pass
        else:
            return parse_quantity(x, key, kind) if math.isfinite(x) else check_range(x, key, kind, text)
    return parse_quantity(text, key, kind)
