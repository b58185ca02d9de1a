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
"""

from __future__ import annotations

import math
import re
import reprlib
from numbers import Real
from typing import NamedTuple

import pint
from pint.util import string_preprocessor

from .errors import ConfigError

ureg = pint.UnitRegistry(on_redefinition="ignore")
ureg.define("hertz = revolution / second = Hz")
Q_ = ureg.Quantity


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
}

MAX_QUANTITY_CHARS = 200   # longest quantity string parsed
MAX_OPERATORS = 32         # most operators (* / ** and implicit products) in one quantity string
MAX_EXPONENT = 100         # largest |exponent| after ** or ^
MAX_STAGES = 16            # most controller stages, and highest order of one tf list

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
        _check_complexity(value, key)
        try:
            q = ureg.Quantity(value)
        except Exception:
            raise ConfigError(f"cannot parse {shorten(value)} as {what}", key) from None
        if not isinstance(q, pint.Quantity):
            q = Q_(q, "dimensionless")
        if kind == "dimensionless" and not (q.unitless or q.units == ureg.percent):
            # pint takes deg, rad, rpm/Hz ratios... as dimensionless: '0.012 deg' would silently be 2e-4
            raise ConfigError(f"{shorten(value)} has units {q.units:~}; expected a plain number "
                              "or a percentage ('1.2 %')", key)
        try:
            x = float(q.to(si).magnitude)
        except pint.DimensionalityError:
            raise ConfigError(
                f"{shorten(value)} has dimension {q.dimensionality}; expected {what}", key
            ) from None
        except (OverflowError, ArithmeticError, ValueError, TypeError):
            raise ConfigError(f"{shorten(value)} is outside the representable range", key) from None
        if kind == "frequency":
            x /= 2.0 * math.pi  # rad/s -> Hz
    else:
        raise ConfigError(f"expected {what}, got {type(value).__name__} {reprlib.repr(value)}", key)
    return check_range(x, key, kind, value)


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
