"""The ``monitor`` command line. Each sub-command lives in ``monitor/commands/<name>.py``
with ``add_arguments(parser)`` and ``run(args) -> int``; modules are imported only when
their command runs, so a missing optional dependency only affects its own command.

Exit status (docs/bad-input.md): 0 a result, 1 no result from valid input, 2 bad input
(one line on stderr naming the flag or key, no traceback), 130 interrupted by SIGINT
(Ctrl-C), 143 by SIGTERM, 129 by SIGHUP. For the commands in :data:`CLEAN_SHUTDOWN`,
SIGTERM and SIGHUP end the run as Ctrl-C does (logs and recordings finished); a SIGHUP
inherited as ignored (``nohup``) stays ignored.

The helpers the commands share (argument types, output-file checks, the exit code of an
interrupt) are in :mod:`monitor.commands`: the CLI imports the commands, never the reverse.
"""
from __future__ import annotations

import argparse
import contextlib
import importlib
import signal
import sys
import threading

from .commands import interrupt_exit_code, interrupt_name
from .errors import MonitorError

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


class Interrupted(KeyboardInterrupt):
    """SIGTERM or SIGHUP turned into the clean shutdown of a Ctrl-C; ``signum`` is the signal."""

    def __init__(self, signum: int):
        self.signum = int(signum)
        super().__init__(signal.Signals(signum).name)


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
    from . import __version__

    parser = CliParser(prog="monitor", description="crank-monitor: combustion diagnostics from the crank speed "
                       "(identify, diagnose, replay, live, batch, simulate, bench).")
    parser.add_argument("--version", action="version", version=f"monitor (crank-monitor) {__version__}")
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
    except (MonitorError, OSError) as exc:  # bad input: a clear message; anything else is a bug: its traceback
        print(f"monitor {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return 2


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
