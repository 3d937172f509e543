"""The root of every error a user can cause (bad input, a recording without a result).

Every package's error classes derive from :class:`MonitorError`; the command line catches
it (and ``OSError``) and prints one line, so anything else is a bug and shows its
traceback. It derives from ``ValueError`` so that callers catching ``ValueError`` keep
working.
"""
from __future__ import annotations


class MonitorError(ValueError):
    """An error the user's input caused; its message says what is wrong and what to do."""
