"""Errors raised by the signal chain. All are ``ValueError`` subclasses that say what and why."""
from __future__ import annotations

from ..errors import MonitorError


class SignalError(MonitorError):
    """Base class of every error the signal chain raises on bad input or configuration."""


class EdgeInputError(SignalError):
    """Structurally invalid edge input (wrong shape, dtype or length); the chain state is untouched."""


class SignalConfigError(SignalError):
    """An engine description or option set the signal chain cannot work with."""
