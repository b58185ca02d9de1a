"""Exceptions of dualspin.

Every exception subclasses a builtin (``ValueError``, ``FileNotFoundError``)
so that callers can catch it the usual way, and carries the configuration
key it concerns, so the command line can print one line that names it.
An unstable design is a *result*, never an exception.
"""

from __future__ import annotations


class DualSpinError(Exception):
    """Base class of every error raised by dualspin."""

    def __init__(self, message: str, key: str | None = None):
        super().__init__(message)
        self.message = message
        self.key = key

    def rekeyed(self, prefix: str) -> "DualSpinError":
        """The same error with its key prefixed (``frequency`` -> ``flex_modes.0.frequency``)."""
        key = f"{prefix}.{self.key}" if self.key else prefix
        return type(self)(self.message, key)

    def __str__(self) -> str:  # one line, key first
        msg = super().__str__()
        if self.key and not msg.startswith(self.key):
            return f"{self.key}: {msg}"
        return msg


class ConfigError(DualSpinError, ValueError):
    """A configuration value is missing, unknown, of the wrong dimension or malformed."""


class ModelError(DualSpinError, ValueError):
    """A physical model is not physical (negative inertia, r >= 1, ...)."""


class ControllerError(ModelError):
    """A controller is malformed or not proper."""


class ConfigFileError(DualSpinError, FileNotFoundError):
    """The configuration file cannot be read."""
