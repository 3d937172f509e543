"""The ``monitor`` command line. Each sub-command lives in ``monitor/commands/<name>.py``
with ``add_arguments(parser)`` and ``run(args) -> int``; modules are imported only when
their command runs, so a missing optional dependency only affects its own command.

Exit status (docs/bad-input.md): 0 a result, 1 no result from valid input, 2 bad input
(one line on stderr naming the flag or key, no traceback), 130 interrupted by SIGINT
(Ctrl-C), 143 by SIGTERM, 129 by SIGHUP. For the commands in :data:`CLEAN_SHUTDOWN`,
SIGTERM and SIGHUP end the run as Ctrl-C does (logs and recordings finished); a SIGHUP
inherited as ignored (``nohup``) stays ignored.

Helpers shared by the commands: :func:`number` (an argparse ``type`` with bounds),
:func:`check_output_file` (a writable output path, refused if it exists unless overwriting
is asked for) and :func:`interrupt_exit_code`.
"""
from __future__ import annotations

import argparse
import contextlib
import importlib
import math
import os
import signal
import sys
import threading

COMMANDS: dict[str, str] = {
    "simulate": "Simulate one operating point: cylinder pressure, IMEP, crank speed.",
    "sensitivity": "The paper's one-at-a-time sensitivity study around a reference point.",
    "bench": "Virtual test bench: write a recording with injectable effects.",
    "identify": "Identify Wiebe parameters, heat-transfer factor and compression ratio from a recording.",
    "experiment": "The paper's virtual identification experiments.",
    "replay": "Replay a recording through the node.",
    "live": "Run the node on a live CAN bus.",
    "diagnose": "Name what the model gets wrong in a recording, extend it, measure the gain.",
    "batch": "Re-analyse many recordings on Dask.",
    "import-daq": "Import raw sampled wheel/pressure voltages into a recording.",
}


def _available() -> dict[str, object]:
    mods = {}
    for name in COMMANDS:
        modname = "monitor.commands." + name.replace("-", "_")
        if importlib.util.find_spec(modname) is not None:
            mods[name] = modname
    return mods


#: commands whose run ends cleanly on SIGTERM / SIGHUP (as on Ctrl-C)
CLEAN_SHUTDOWN = frozenset({"simulate", "bench", "replay", "live", "batch", "import-daq", "identify", "diagnose"})


class UsageError(SystemExit):
    """A command line argparse refused (exit status 2; the message is already printed)."""


class CliParser(argparse.ArgumentParser):
    """argparse with a one-line error: ``monitor bench: error: argument --seconds: ...``."""

    def error(self, message: str):  # type: ignore[override]
        sys.stderr.write(f"{self.prog}: error: {' '.join(message.split())} (see: {self.prog} --help)\n")
        raise UsageError(2)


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
    ValueError naming ``flag`` (and ``overwrite_flag``)."""
    p = os.fspath(path)
    if not p:
        raise ValueError(f"{flag}: empty path")
    if os.path.isdir(p):
        raise ValueError(f"{flag} {p}: is a directory")
    exists = os.path.lexists(p)
    if exists and overwrite is False:
        raise ValueError(f"{flag} {p}: the file exists; give {overwrite_flag} to replace it")
    parent = os.path.dirname(p) or "."
    if not os.path.isdir(parent):
        raise ValueError(f"{flag} {p}: no such directory {parent!r}")
    try:
        if exists:
            fd = os.open(p, os.O_WRONLY)  # no truncation: the file is replaced only at the end
            os.close(fd)
        else:
            fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            os.close(fd)
            os.unlink(p)
    except OSError as exc:
        raise ValueError(f"{flag} {p}: cannot write there ({exc.strerror or exc})") from None


class Interrupted(KeyboardInterrupt):
    """SIGTERM or SIGHUP turned into the clean shutdown of a Ctrl-C; ``signum`` is the signal."""

    def __init__(self, signum: int):
        self.signum = int(signum)
        super().__init__(signal.Signals(signum).name)


def interrupt_exit_code(exc: BaseException | None) -> int:
    """128 + the signal that interrupted the run: 130 (SIGINT), 143 (SIGTERM), 129 (SIGHUP)."""
    return 128 + int(getattr(exc, "signum", signal.SIGINT))


def interrupt_name(exc: BaseException | None) -> str:
    return signal.Signals(getattr(exc, "signum", signal.SIGINT)).name


@contextlib.contextmanager
def shutdown_signals():
    """SIGTERM and SIGHUP raise :class:`Interrupted` in the main thread (once: a repeated
    signal during the shutdown does not cut it short); previous handlers are restored."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    fired: list[int] = []

    def handler(signum, frame):
        if fired:
            return
        fired.append(signum)
        raise Interrupted(signum)

    saved = {}
    for sig in (getattr(signal, "SIGTERM", None), getattr(signal, "SIGHUP", None)):
        if sig is None:
            continue
        current = signal.getsignal(sig)
        if current is signal.SIG_IGN:  # nohup and friends: stay ignored
            continue
        saved[sig] = current
        signal.signal(sig, handler)
    try:
        yield
    finally:
        for sig, h in saved.items():
            signal.signal(sig, h)


def build_parser() -> argparse.ArgumentParser:
    parser = CliParser(prog="monitor", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, modname in _available().items():
        p = sub.add_parser(name, help=COMMANDS[name], description=COMMANDS[name])
        mod = importlib.import_module(modname)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except UsageError as exc:
        return int(exc.code)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    guard = shutdown_signals() if args.command in CLEAN_SHUTDOWN else contextlib.nullcontext()
    try:
        with guard:
            return int(args._run(args) or 0)
    except KeyboardInterrupt as exc:
        print(f"monitor {args.command}: interrupted ({interrupt_name(exc)})", file=sys.stderr)
        return interrupt_exit_code(exc)
    except (ValueError, OSError) as exc:  # bad input: a clear message, no traceback
        print(f"monitor {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return 2


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
