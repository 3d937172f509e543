"""The root of every error a user can cause (bad input, a recording without a result).

Every package's error classes derive from :class:`MonitorError`; the command line catches
it (and ``OSError``) and prints one line, so anything else is a bug and shows its
traceback. It derives from ``ValueError`` so that callers catching ``ValueError`` keep
working.
"""
from __future__ import annotations


class MonitorError(ValueError):
    """An error the user's input caused; its message says what is wrong and what to do."""


class MissingExtraError(MonitorError):
    """An optional dependency a command needs is not installed."""


def import_extra(module: str, extra: str, what: str):
    """Import an optional dependency, or say which extra of the package installs it.

    Parameters
    ----------
    module : str
        The module to import (``"can"``, ``"distributed"``, ...).
    extra : str
        The extra of ``crank-monitor`` that installs it (``"live"``, ``"viewer"``, ``"batch"``).
    what : str
        What needs it, for the message (``"monitor live"``).

    Returns
    -------
    module
        The imported module.
    """
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingExtraError(f"{what} needs the Python package '{module}', which is not installed: "
                                f"pip install 'crank-monitor[{extra}]'") from exc
