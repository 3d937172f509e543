"""Sub-commands of the monitor CLI (one module each) and the helpers they share:
:func:`number` (an argparse ``type`` with bounds), :func:`check_output_file` (a writable
output path, refused if it exists unless overwriting is asked for),
:func:`prepare_plots_dir` and :func:`interrupt_exit_code`."""
from __future__ import annotations

import argparse
import math
import os
import signal
import sys

from ..errors import MonitorError


class FlagError(MonitorError):
    """A bad flag value or combination found after parsing (the message names the flags)."""


def number(low: float | None = None, high: float | None = None, *, integer: bool = False, low_open: bool = False,
           high_open: bool = False, unit: str = "", also: tuple[float, ...] = (), reason: str = ""):
    """An argparse ``type``: a finite number (``integer``: an integer) in ``low..high``
    (``low_open`` / ``high_open``: that end excluded; None: no bound). ``also``: values accepted besides the
    range (``0`` = off). The error names the bound and ``reason``; argparse adds the flag."""
    def g(x) -> str:
        return str(x) if isinstance(x, int) else f"{x:g}"

    lo = "" if low is None else (f"> {g(low)}" if low_open else f">= {g(low)}")
    hi = "" if high is None else (f"< {g(high)}" if high_open else f"<= {g(high)}")
    if low is not None and high is not None:
        if low_open or high_open:
            span = f"in {'(' if low_open else '['}{g(low)}, {g(high)}{')' if high_open else ']'}"
        else:
            span = f"in {g(low)}..{g(high)}"
    else:
        span = lo or hi
    span += f" {unit}" if unit and span else ""
    if also:
        span += " or " + " or ".join(g(a) for a in also)
    tail = f" ({reason})" if reason else ""
    kind = "an integer" if integer else "a number"

    def parse(text: str):
        try:
            v = int(text) if integer else float(text)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"expected {kind}, got {text!r}") from None
        if v in also:
            return v
        if not integer and not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"must be a finite number{' ' + span if span else ''}, got {text!r}")
        too_low = low is not None and (v <= low if low_open else v < low)
        too_high = high is not None and (v >= high if high_open else v > high)
        if too_low or too_high:
            raise argparse.ArgumentTypeError(f"must be {span}, got {text!r}{tail}")
        return v

    parse.__name__ = "integer" if integer else "number"
    return parse


def check_output_file(path: str | os.PathLike, flag: str, *, overwrite: bool | None = None,
                      overwrite_flag: str = "--overwrite") -> None:
    """Before any work: ``path`` can be written (its directory exists, a file may be created
    there). ``overwrite`` not None: an existing file is refused unless it is True. Raises
    :class:`FlagError` naming ``flag`` (and ``overwrite_flag``)."""
    p = os.fspath(path)
    if not p:
        raise FlagError(f"{flag}: empty path")
    if os.path.isdir(p):
        raise FlagError(f"{flag} {p}: is a directory")
    exists = os.path.lexists(p)
    if exists and overwrite is False:
        raise FlagError(f"{flag} {p}: the file exists; give {overwrite_flag} to replace it")
    parent = os.path.dirname(p) or "."
    if not os.path.isdir(parent):
        raise FlagError(f"{flag} {p}: no such directory {parent!r}")
    try:
        if exists:
            fd = os.open(p, os.O_WRONLY)  # no truncation: the file is replaced only at the end
            os.close(fd)
        else:
            fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            os.close(fd)
            os.unlink(p)
    except OSError as exc:
        raise FlagError(f"{flag} {p}: cannot write there ({exc.strerror or exc})") from None


def interrupt_exit_code(exc: BaseException | None) -> int:
    """128 + the signal that interrupted the run: 130 (SIGINT), 143 (SIGTERM), 129 (SIGHUP)."""
    return 128 + int(getattr(exc, "signum", signal.SIGINT))


def interrupt_name(exc: BaseException | None) -> str:
    return signal.Signals(getattr(exc, "signum", signal.SIGINT)).name


def prepare_plots_dir(value: str | None, flag: str = "--plots") -> None:
    """Create the plot directory ``value`` before a command's work, so a bad path is an error
    that names its flag at once instead of a traceback after minutes of work (None: no plots)."""
    if value is None:
        return
    d = os.path.abspath(value)
    if os.path.exists(d) and not os.path.isdir(d):
        raise FlagError(f"{flag} {value}: exists and is not a directory")
    parent = d if os.path.isdir(d) else os.path.dirname(d)
    if not os.path.isdir(parent) or not os.access(parent, os.W_OK):
        raise FlagError(f"{flag} {value}: cannot be created or written ({parent} is not a writable directory)")
    try:  # created now: a directory the system refuses (e.g. under /proc) fails here
        os.makedirs(d, exist_ok=True)
    except OSError as exc:
        raise FlagError(f"{flag} {value}: cannot be created ({exc.strerror or exc})") from None


def stage_progress(enabled: bool = True):
    """A ``progress(stage, fraction)`` callback that writes ``[ 40.0 %] stage`` lines to stderr;
    None when not ``enabled`` (the long-running functions then report nothing)."""
    def progress(stage: str, frac: float) -> None:
        print(f"  [{frac * 100:5.1f} %] {stage}", file=sys.stderr, flush=True)

    return progress if enabled else None
