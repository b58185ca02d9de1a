"""The one pint registry of dualspin and quantity parsing at the boundary.

The numeric core is unit-free SI. Quantities enter only through
:func:`parse_quantity`, used by :mod:`dualspin.config` and the command line.

pint's *Hz trap*: in stock pint ``1 Hz`` converts to ``1 rad/s`` (radian is
dimensionless and no 2 pi is inserted) while ``rpm`` converts correctly.
This registry redefines ``hertz = revolution / second`` so that every
spelling of a rate converts correctly to rad/s. Keys named ``frequency``
hold cycles per second; :func:`parse_quantity` with ``kind="frequency"``
returns Hz whichever spelling (``"15.5 Hz"``, ``"97.4 rad/s"``) was used.
"""

from __future__ import annotations

import math
from numbers import Real

import pint

from .errors import ConfigError

ureg = pint.UnitRegistry(on_redefinition="ignore")
ureg.define("hertz = revolution / second = Hz")
Q_ = ureg.Quantity

# kind -> (SI unit the core uses, human description of the dimension)
KINDS: dict[str, tuple[str, str]] = {
    "inertia": ("kg * m**2", "a moment of inertia, e.g. '100 slug*ft**2'"),
    "angular_rate": ("rad / s", "an angular rate, e.g. '70 rpm' or '0.1 rad/s'"),
    "frequency": ("rad / s", "a frequency, e.g. '15.5 Hz'"),
    "time": ("s", "a time, e.g. '3 s'"),
    "gain": ("N * m / rad", "a torque per angle, e.g. '0.6 ft*lbf/deg'"),
    "dimensionless": ("dimensionless", "a plain number"),
    "angle": ("rad", "an angle, e.g. '10 deg'"),
    "mass": ("kg", "a mass, e.g. '2 kg' or '0.1 slug'"),
    "length": ("m", "a length, e.g. '1.2 m' or '3 ft'"),
    "stiffness": ("N / m", "a spring stiffness, e.g. '50 N/m' or '3 lbf/ft'"),
    "damping": ("N * s / m", "a damping coefficient, e.g. '2 N*s/m'"),
}


def parse_quantity(value, key: str, kind: str) -> float:
    """Return ``value`` as an SI float for a quantity of ``kind``.

    ``value`` is a number (already SI: kg m^2, N m/rad, rad/s, s, and Hz
    for ``kind="frequency"``) or a string with units parsed by pint.
    Raises :class:`ConfigError` naming ``key`` on a wrong dimension or an
    unparsable string.
    """
    si_unit, what = KINDS[kind]
    if isinstance(value, bool):
        raise ConfigError(f"expected {what}, got {value!r}", key)
    if isinstance(value, Real):
        x = float(value)
    elif isinstance(value, str):
        try:
            q = ureg.Quantity(value)
        except Exception:
            raise ConfigError(f"cannot parse {value!r} as {what}", key) from None
        if not isinstance(q, pint.Quantity):
            q = Q_(float(q), "dimensionless")
        try:
            x = float(q.to(si_unit).magnitude)
        except pint.DimensionalityError:
            raise ConfigError(
                f"{value!r} has dimension {q.dimensionality}; expected {what}", key
            ) from None
        if kind == "frequency":
            x /= 2.0 * math.pi  # rad/s -> Hz
    else:
        raise ConfigError(f"expected {what}, got {type(value).__name__} {value!r}", key)
    if not math.isfinite(x):
        raise ConfigError(f"{value!r} is not finite", key)
    return x



def si_unit(kind: str) -> str:
    """The unit of the SI value the core uses for ``kind`` (Hz for ``frequency``)."""
    return "Hz" if kind == "frequency" else KINDS[kind][0].replace(" ", "")


def cli_quantity(text: str, key: str, kind: str) -> float:
    """A command-line quantity: a bare number is SI (as in the configuration), else a string with units."""
    try:
        return parse_quantity(float(text), key, kind)
    except ValueError:
        return parse_quantity(text, key, kind)
