"""Rerun viewer / collector processes: loopback only, analytics off, no orphans.

Facts this module relies on (rerun-sdk/rerun-cli 0.41, checked on this machine, see
ECOSYSTEM_NOTES.md section 4 and the tests):

* ``rr.spawn()`` and ``rr.serve_grpc()`` listen on 0.0.0.0 and take no bind address, so
  neither is used; the viewer binary is started here with ``--bind 127.0.0.1``.
* The pip ``rerun`` entry point is a Python wrapper around ``rerun_cli/rerun``; killing the
  wrapper orphans the binary. The binary is started directly, in its own session, and
  stopped by process group.
* Usage analytics (PostHog) of the viewer/CLI are controlled only by
  ``$XDG_CONFIG_HOME/rerun/analytics.json`` (``analytics_enabled``), written by
  ``rerun analytics disable``; ``RERUN_TELEMETRY`` is not read by 0.41 (the string is not in
  the binary) and ``TELEMETRY_ENABLED`` is the OpenTelemetry switch. When the user's config
  does not already disable analytics, child processes get ``XDG_CONFIG_HOME`` /
  ``XDG_DATA_HOME`` pointing at a private directory in which analytics were disabled, so
  the user's own rerun settings are left untouched. The logging SDK itself (save/connect)
  sent nothing and wrote no analytics files in an strace'd run.
* ``--headless`` runs the viewer off-screen (egui harness); with the viewer remote control
  (``rerun.experimental.ViewerClient``) it renders screenshots. It needs a Vulkan adapter (Mesa ``lavapipe``: Debian package
  ``mesa-vulkan-drivers``). A windowed viewer needs ``DISPLAY`` or ``WAYLAND_DISPLAY``.
"""
from __future__ import annotations

import json
import os
import pathlib
import signal
import socket
import subprocess
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from monitor.sinks.base import SinkError

LOOPBACK = "127.0.0.1"


class RerunUnavailableError(SinkError):
    """The rerun CLI binary (``rerun_cli`` from rerun-sdk) is not installed."""


class RerunViewerError(SinkError):
    """A rerun viewer/collector process could not be started or did not come up."""


class RerunAnalyticsError(SinkError):
    """Analytics could not be switched off for a rerun child process."""


def rerun_cli_path() -> pathlib.Path:
    """Path of the real rerun binary shipped in the rerun-sdk wheel (not the Python wrapper)."""
    try:
        import rerun_cli
    except ImportError as e:
        raise RerunUnavailableError("rerun-sdk is not installed: pip install 'crank-monitor[viewer]'") from e
    p = pathlib.Path(rerun_cli.__file__).parent / "rerun"
    if not p.is_file() or not os.access(p, os.X_OK):
        raise RerunUnavailableError(f"rerun CLI binary missing or not executable at {p}")
    return p


# --------------------------------------------------------------------------- analytics

def analytics_config_path(env: Mapping[str, str] | None = None) -> pathlib.Path:
    """Where rerun (Linux) keeps ``analytics.json`` for the environment ``env``."""
    env = os.environ if env is None else env
    base = env.get("XDG_CONFIG_HOME") or os.path.join(env.get("HOME") or os.path.expanduser("~"), ".config")
    return pathlib.Path(base) / "rerun" / "analytics.json"


def analytics_disabled(env: Mapping[str, str] | None = None) -> bool:
    """True when rerun's config for ``env`` exists and says ``analytics_enabled: false``."""
    p = analytics_config_path(env)
    try:
        cfg = json.loads(p.read_text())
    except (OSError, ValueError):
        return False
    return isinstance(cfg, dict) and cfg.get("analytics_enabled") is False


def _private_rerun_home(env: Mapping[str, str]) -> pathlib.Path:
    cache = env.get("XDG_CACHE_HOME") or os.path.join(env.get("HOME") or os.path.expanduser("~"), ".cache")
    return pathlib.Path(cache) / "crank-monitor" / "rerun-home"


def rerun_child_env(base: Mapping[str, str] | None = None, *, private_home: str | os.PathLike | None = None
                    ) -> dict[str, str]:
    """Environment for a rerun child process with usage analytics disabled.

    Keeps ``base`` (default ``os.environ``) if its rerun config already disables analytics;
    otherwise points ``XDG_CONFIG_HOME``/``XDG_DATA_HOME`` at ``private_home`` (default
    ``$XDG_CACHE_HOME/crank-monitor/rerun-home``) and runs ``rerun analytics disable`` there
    once. Raises :class:`RerunAnalyticsError` if the config does not say disabled afterwards.
    """
    env = dict(os.environ if base is None else base)
    env.setdefault("TELEMETRY_ENABLED", "false")  # OpenTelemetry of the viewer (off by default anyway)
    if analytics_disabled(env):
        return env
    home = pathlib.Path(private_home) if private_home is not None else _private_rerun_home(env)
    env["XDG_CONFIG_HOME"] = str(home / "config")
    env["XDG_DATA_HOME"] = str(home / "data")
    if not analytics_disabled(env):
        home.mkdir(parents=True, exist_ok=True, mode=0o700)
        res = subprocess.run([str(rerun_cli_path()), "analytics", "disable"], env=env, stdin=subprocess.DEVNULL,
                             capture_output=True, text=True, timeout=60)
        if res.returncode != 0 or not analytics_disabled(env):
            raise RerunAnalyticsError(f"'rerun analytics disable' in {home} failed (rc {res.returncode}): "
                                      f"{(res.stderr or res.stdout)[-500:]}")
    return env


# --------------------------------------------------------------------------- processes

def free_port(host: str = LOOPBACK) -> int:
    """A TCP port that was free on ``host`` a moment ago (bind to port 0, read, close)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def port_open(port: int, host: str = LOOPBACK, timeout_s: float = 0.2) -> bool:
    """True if something accepts TCP connections on ``host:port``."""
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            return True
    except OSError:
        return False


def grpc_url(port: int, host: str = LOOPBACK) -> str:
    return f"rerun+http://{host}:{port}/proxy"


@dataclass
class RerunProcess:
    """A rerun binary started by :func:`start_rerun`; ``stop()`` ends its process group."""

    popen: subprocess.Popen
    port: int | None
    args: list[str]
    log_path: pathlib.Path | None = None
    env: dict[str, str] = field(default_factory=dict, repr=False)
    save_path: pathlib.Path | None = None

    @property
    def pid(self) -> int:
        return self.popen.pid

    @property
    def url(self) -> str | None:
        return None if self.port is None else grpc_url(self.port)

    def alive(self) -> bool:
        return self.popen.poll() is None

    def log_tail(self, n: int = 2000) -> str:
        if self.log_path is None:
            return ""
        try:
            return self.log_path.read_text(errors="replace")[-n:]
        except OSError:
            return ""

    def wait(self, timeout_s: float | None = None) -> int:
        return self.popen.wait(timeout_s)

    def wait_saved(self, quiet_s: float = 0.5, timeout_s: float = 30.0) -> bool:
        """For a collector: wait until its ``.rrd`` has not grown for ``quiet_s`` (what it
        received is on disk; rerun offers no acknowledgement). False on timeout."""
        if self.save_path is None:
            return True
        t_end = time.monotonic() + timeout_s
        last, since = -1, time.monotonic()
        while time.monotonic() < t_end:
            try:
                size = self.save_path.stat().st_size
            except FileNotFoundError:
                size = -1
            now = time.monotonic()
            if size != last:
                last, since = size, now
            elif size >= 0 and now - since >= quiet_s:
                return True
            time.sleep(0.05)
        return False

    def stop(self, timeout_s: float = 10.0, *, wait_saved: bool = True) -> int | None:
        """SIGTERM to the process group, then SIGKILL after ``timeout_s``; returns the exit code.
        A collector first gets time to write what it received (:meth:`wait_saved`)."""
        if self.popen.poll() is not None:
            return self.popen.returncode
        if wait_saved and self.save_path is not None:
            self.wait_saved()
        for sig, wait_s in ((signal.SIGTERM, timeout_s), (signal.SIGKILL, 5.0)):
            try:
                os.killpg(self.popen.pid, sig)
            except ProcessLookupError:
                break
            try:
                return self.popen.wait(wait_s)
            except subprocess.TimeoutExpired:
                continue
        return self.popen.poll()


def start_rerun(args: Sequence[str], *, port: int | None = None, env: Mapping[str, str] | None = None,
                log_path: str | os.PathLike | None = None, wait_listening_s: float | None = 30.0) -> RerunProcess:
    """Start the rerun binary with ``args`` (``--bind 127.0.0.1 --port PORT`` prepended when
    ``port`` is given), in its own session, analytics disabled (:func:`rerun_child_env`).

    With ``wait_listening_s`` and a port, waits until the port accepts connections; raises
    :class:`RerunViewerError` with the log tail if the process exits or times out first.
    """
    exe = rerun_cli_path()
    env = rerun_child_env(env)
    full = [str(exe)]
    if port is not None:
        full += ["--bind", LOOPBACK, "--port", str(int(port))]
    full += [str(a) for a in args]
    log_file = None
    lp = pathlib.Path(log_path) if log_path is not None else None
    if lp is not None:
        lp.parent.mkdir(parents=True, exist_ok=True)
        log_file = open(lp, "ab")
    try:
        popen = subprocess.Popen(full, env=env, stdin=subprocess.DEVNULL,
                                 stdout=log_file if log_file else subprocess.DEVNULL,
                                 stderr=subprocess.STDOUT if log_file else subprocess.DEVNULL,
                                 start_new_session=True)
    finally:
        if log_file:
            log_file.close()
    proc = RerunProcess(popen, port, full, lp, env)
    if port is not None and wait_listening_s:
        t_end = time.monotonic() + wait_listening_s
        while not port_open(port):
            if not proc.alive():
                raise RerunViewerError(f"rerun exited with code {popen.returncode} before listening on "
                                       f"{LOOPBACK}:{port} ({' '.join(full)}):\n{proc.log_tail()}")
            if time.monotonic() > t_end:
                proc.stop()
                raise RerunViewerError(f"rerun did not listen on {LOOPBACK}:{port} within {wait_listening_s} s:\n"
                                       f"{proc.log_tail()}")
            time.sleep(0.05)
    return proc


def has_display(env: Mapping[str, str] | None = None) -> bool:
    env = os.environ if env is None else env
    return bool(env.get("DISPLAY") or env.get("WAYLAND_DISPLAY") or env.get("WAYLAND_SOCKET"))


def start_viewer(*, port: int | None = None, headless: bool = False, memory_limit: str | None = None,
                 window_size: tuple[int, int] | None = None, env: Mapping[str, str] | None = None,
                 log_path: str | os.PathLike | None = None, wait_listening_s: float = 30.0) -> RerunProcess:
    """Start a rerun viewer listening on 127.0.0.1 (a free port unless ``port`` is given).

    A windowed viewer needs a display; ``headless=True`` needs a Vulkan adapter instead.
    """
    if not headless and not has_display(env):
        raise RerunViewerError("no display (DISPLAY/WAYLAND_DISPLAY unset): a windowed rerun viewer cannot start; "
                               "save an .rrd (mode='save'), connect to a viewer elsewhere, or use headless_viewer=True")
    port = free_port() if port is None else int(port)
    args = ["--expect-data-soon"]
    if headless:
        args.append("--headless")
    if memory_limit:
        args += ["--memory-limit", memory_limit]
    if window_size:
        args += ["--window-size", f"{int(window_size[0])}x{int(window_size[1])}"]
    return start_rerun(args, port=port, env=env, log_path=log_path, wait_listening_s=wait_listening_s)


def start_collector(save_path: str | os.PathLike, *, port: int | None = None, env: Mapping[str, str] | None = None,
                    log_path: str | os.PathLike | None = None, wait_listening_s: float = 30.0) -> RerunProcess:
    """Start a display-less rerun gRPC server on 127.0.0.1 that streams everything it
    receives into ``save_path`` (.rrd). Several processes may connect to it.

    Stopped by a signal (the only way), rerun 0.41 leaves the file without its footer:
    readable, but ``rerun rrd verify`` complains until :func:`finalize_rrd` rewrites it."""
    port = free_port() if port is None else int(port)
    proc = start_rerun(["--save", str(save_path)], port=port, env=env, log_path=log_path,
                       wait_listening_s=wait_listening_s)
    proc.save_path = pathlib.Path(save_path)
    return proc


@dataclass
class ScreenshotResult:
    """What :func:`render_screenshot` saw: the PNG, the views of the active blueprint with
    their visualizer error reports, the viewer's warnings/errors, the timelines shown."""

    png: pathlib.Path
    views: list[dict]
    problems: list[str]
    timelines: dict[str, tuple[int | None, int | None]]


def finalize_rrd(path: str | os.PathLike, *, keep_backup: bool = False, env: Mapping[str, str] | None = None,
                 timeout_s: float = 300.0) -> pathlib.Path:
    """Rewrite an ``.rrd`` that lacks its footer (a collector stopped by a signal, a crashed
    writer) with ``rerun rrd migrate``, so that ``rerun rrd verify`` and indexed readers
    accept it. The data was readable before too (by a whole-file scan)."""
    p = pathlib.Path(path)
    if not p.is_file():
        raise RerunViewerError(f"no recording at {p}")
    res = subprocess.run([str(rerun_cli_path()), "rrd", "migrate", str(p)], env=rerun_child_env(env),
                         stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=timeout_s)
    if res.returncode != 0:
        raise RerunViewerError(f"rerun rrd migrate {p} failed (rc {res.returncode}): {(res.stderr or res.stdout)[-500:]}")
    backup = p.with_name(p.stem + ".backup" + p.suffix)
    if backup.exists() and not keep_backup:
        backup.unlink()
    return p


def render_screenshot(rrd_path: str | os.PathLike, png_path: str | os.PathLike, *,
                      window_size: tuple[int, int] = (1600, 1000), timeline: str = "bench_time",
                      time_ns: int | None = None, load_timeout_s: float = 60.0, settle_s: float = 1.5,
                      env: Mapping[str, str] | None = None, log_path: str | os.PathLike | None = None
                      ) -> ScreenshotResult:
    """Open ``rrd_path`` (with the blueprint saved in it) in a headless viewer bound to
    127.0.0.1, wait until it has loaded, put the time cursor on ``time_ns`` of ``timeline``
    (default: its end) and save a PNG of the whole window.

    Uses ``rerun.experimental.ViewerClient`` (viewer remote control, 0.41): the CLI's
    ``--screenshot-to`` shoots after a fixed delay, often while the views still say
    "Loading". Needs a Vulkan adapter (Debian ``mesa-vulkan-drivers`` provides a CPU one);
    raises :class:`RerunViewerError` otherwise.
    """
    try:
        from rerun.experimental import ViewerClient
    except ImportError as e:
        raise RerunUnavailableError("render_screenshot needs rerun-sdk>=0.41 (rerun.experimental.ViewerClient)") from e
    rrd = pathlib.Path(rrd_path).resolve()
    if not rrd.is_file():
        raise RerunViewerError(f"no recording at {rrd}")
    png = pathlib.Path(png_path).resolve()
    png.parent.mkdir(parents=True, exist_ok=True)
    if png.exists():
        png.unlink()
    proc = start_viewer(headless=True, window_size=window_size, env=env, log_path=log_path)
    try:
        client = ViewerClient.connect(proc.url)
        client.open(str(rrd))
        t_end = time.monotonic() + load_timeout_s
        while True:
            state = client.get_state()
            rec = next((r for r in state.recordings if r.store_id == state.active_recording), None)
            if not state.loading and rec is not None and rec.timelines:
                break
            if time.monotonic() > t_end or not proc.alive():
                raise RerunViewerError(f"viewer did not finish loading {rrd} within {load_timeout_s} s:\n"
                                       f"{proc.log_tail()}")
            time.sleep(0.1)
        timelines = {t.name: (t.start, t.end) for t in rec.timelines}
        if timeline not in timelines:
            raise RerunViewerError(f"{rrd} has no timeline {timeline!r} (has {sorted(timelines)})")
        t = timelines[timeline][1] if time_ns is None else int(time_ns)
        if t is not None:
            client.set_time(timeline, duration=np.timedelta64(int(t), "ns"), play_state="paused")
        time.sleep(settle_s)  # let lazily fetched chunks arrive and a few frames paint
        state = client.get_state()
        client.save_screenshot(str(png))
        problems = [f"{e.level} {e.target}: {e.message}" for e in client.get_logs()
                    if e.level in ("WARN", "ERROR") and "rasterizer" not in e.message]
        views = [{"name": v.name, "class": v.view_class, "origin": v.origin, "visible": v.visible,
                  "reports": [str(r) for r in v.reports]} for v in state.views]
    finally:
        proc.stop()
    if not png.is_file():
        raise RerunViewerError(f"the viewer reported no error but wrote no PNG at {png}:\n{proc.log_tail()}")
    return ScreenshotResult(png, views, problems, timelines)
