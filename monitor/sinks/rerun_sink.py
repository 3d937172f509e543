"""Rerun sink: live view or ``.rrd`` file of blocks, events and the raw speed trace.

Modes (rerun-sdk 0.41 API, explicit ``RecordingStream``, nothing global):

``"save"``
    write ``path`` (.rrd) headless; no process, no socket.
``"connect"``
    stream to a running viewer or collector at ``url`` (default
    ``rerun+http://127.0.0.1:9876/proxy``); with ``path`` also tee into a file.
``"spawn"``
    start a viewer bound to 127.0.0.1 on a free port (or ``port``) and stream to it;
    ``headless_viewer=True`` runs it off-screen. ``rr.spawn()`` is not used: it binds 0.0.0.0.
    With ``keep_viewer=True`` (default) the viewer outlives ``close()`` so the run can be
    inspected; ``keep_viewer=False`` stops it.

What is logged (entity paths in :mod:`monitor.sinks.blueprint`):

* per block at ``bench_time = t_end_ns`` and ``block = block_index``: the averaged cycle's
  measured and simulated speed and the residual over crank angle (2-D line strips, see
  :mod:`monitor.sinks.plot2d` for why), per-cylinder m, duration, CF, IMEP, MFB50 and
  compression ratio, block compression ratio, residual rms, fit time/latency/iterations,
  mean speed, measured vs model pressure when present, and text lines for the block
  outcome, its diagnoses and its warnings;
* per periodic diagnosis (:class:`~monitor.results.DiagnosisResult`) at ``bench_time = t_ns``
  and ``block`` = its newest block: the verdict as a text line in ``/log/diagnostics``
  (WARN for a fault, INFO for ``none``, ERROR for a failed diagnosis), every finding's score
  as a scalar at ``/diagnosis/score/<cause>`` and the wall time at
  ``/diagnosis/wall_time_s`` (not in the default layout; add a time-series view of
  ``/diagnosis`` in the viewer);
* events as text lines at their bench time;
* the raw speed trace with ``send_columns`` (one call per batch, no per-tooth logging).

Non-finite values are not logged as scalars (a gap, not a spike), and curves are split at
non-finite points. Pressure arrays are assumed to lie on an equidistant grid covering
-360..360 deg relative to the cylinder's firing TDC (``BlockResult`` carries no angle grid
for them).
"""
from __future__ import annotations

import math
import os
import pathlib
import urllib.parse

import numpy as np

from monitor.results import BlockResult, DiagnosisResult
from monitor.sinks import blueprint as bp
from monitor.sinks.base import EVENT_LEVELS, Sink, SinkError, finite_or_none
from monitor.sinks.plot2d import PlotFrame, fit_frame, frame_grid, needs_refit, polyline_pieces
from monitor.sinks.viewer import (LOOPBACK, RerunProcess, RerunUnavailableError, grpc_url, port_open,
                                  start_viewer)

DEFAULT_URL = grpc_url(9876)
MODES = ("save", "connect", "spawn")

COLOR_MEAS = (230, 126, 34)
COLOR_SIM = (52, 152, 219)
COLOR_RESIDUAL = (155, 89, 182)
COLOR_GRID = (90, 90, 90)
COLOR_LABEL = (170, 170, 170)
COLOR_SPEED = (236, 240, 241)
CYLINDER_COLORS = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
                   (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207)]
NO_FAULT_CAUSES = frozenset({"none", "ok", "healthy", "normal", "no_fault", "nominal"})


class RerunSinkError(SinkError):
    """The rerun sink was configured wrongly or its target is unreachable."""


def _import_rerun():
    try:
        import rerun as rr
    except ImportError as e:
        raise RerunUnavailableError("the rerun sink (--viewer, --save, --connect) needs rerun-sdk, which is not "
                                    "installed: pip install 'crank-monitor[viewer]'") from e
    return rr


def check_grpc_url(url: str) -> tuple[str, int]:
    """Validate a rerun gRPC proxy URL; return ``(host, port)``."""
    if not isinstance(url, str):
        raise RerunSinkError(f"url must be a string, got {type(url).__name__}")
    u = urllib.parse.urlparse(url)
    if u.scheme not in ("rerun", "rerun+http", "rerun+https"):
        raise RerunSinkError(f"rerun url {url!r}: scheme must be rerun+http, rerun+https or rerun")
    if u.path.rstrip("/") != "/proxy":
        raise RerunSinkError(f"rerun url {url!r}: path must be /proxy")
    if not u.hostname:
        raise RerunSinkError(f"rerun url {url!r} has no host")
    port = u.port or (443 if u.scheme == "rerun+https" else 9876)
    return u.hostname, port


def _cyl_color(c: int) -> tuple[int, int, int]:
    return CYLINDER_COLORS[(int(c) - 1) % len(CYLINDER_COLORS)]


_f = finite_or_none


class RerunSink(Sink):
    """See the module docstring. ``app_id`` groups recordings in the viewer;
    ``recording_id`` lets several processes write into one recording."""

    def __init__(self, mode: str = "save", *, path: str | os.PathLike | None = None, url: str | None = None,
                 port: int | None = None, app_id: str = "crank_monitor", recording_id: str | None = None,
                 blueprint=None, headless_viewer: bool = False, keep_viewer: bool = True,
                 viewer_memory_limit: str | None = "2GiB", viewer_log: str | os.PathLike | None = None,
                 flush_timeout_s: float = 10.0, check_server: bool = True, recording_name: str | None = None):
        super().__init__()
        if mode not in MODES:
            raise RerunSinkError(f"mode must be one of {MODES}, got {mode!r}")
        if mode == "save" and path is None:
            raise RerunSinkError("mode='save' needs path= (the .rrd file to write)")
        if path is not None and pathlib.Path(path).suffix != ".rrd":
            raise RerunSinkError(f"rerun recordings end in .rrd, got {path}")
        if url is not None and mode != "connect":
            raise RerunSinkError(f"url= is for mode='connect', not {mode!r}")
        if port is not None and mode != "spawn":
            raise RerunSinkError(f"port= is for mode='spawn', not {mode!r}")
        if mode == "connect":
            url = url or DEFAULT_URL
            check_grpc_url(url)
        if not isinstance(app_id, str) or not app_id:
            raise RerunSinkError(f"app_id must be a non-empty string, got {app_id!r}")
        self.mode = mode
        self.path = None if path is None else pathlib.Path(path)
        self.url = url
        self.port = port
        self.app_id = app_id
        self.recording_id = recording_id
        self.blueprint = blueprint
        self.headless_viewer = bool(headless_viewer)
        self.keep_viewer = bool(keep_viewer)
        self.viewer_memory_limit = viewer_memory_limit
        self.viewer_log = viewer_log
        self.flush_timeout_s = float(flush_timeout_s)
        self.check_server = bool(check_server)
        self.recording_name = recording_name
        self.viewer: RerunProcess | None = None
        self.rec = None
        self._rr = None
        self._frames: dict[str, PlotFrame | None] = {}
        self._styled: set[str] = set()
        self._last_t_ns: int | None = None
        self.blocks_logged = 0
        self.speed_samples_logged = 0

    # ------------------------------------------------------------------ lifecycle
    def _do_open(self) -> None:
        rr = _import_rerun()
        self._rr = rr
        blueprint = self.blueprint if self.blueprint is not None else bp.default_blueprint()
        if self.mode == "spawn":
            self.viewer = start_viewer(port=self.port, headless=self.headless_viewer,
                                       memory_limit=self.viewer_memory_limit, log_path=self.viewer_log)
            self.url = self.viewer.url
        elif self.mode == "connect" and self.check_server:
            host, port = check_grpc_url(self.url)
            if not port_open(port, host, timeout_s=2.0):
                raise RerunSinkError(f"nothing listens at {self.url}; start a viewer (rerun --bind {LOOPBACK} "
                                     f"--port {port}) or a collector first, or pass check_server=False")
        try:
            rec = rr.RecordingStream(self.app_id, recording_id=self.recording_id)
            if self.mode == "save":
                self.path.parent.mkdir(parents=True, exist_ok=True)
                rec.save(str(self.path), default_blueprint=blueprint)
            elif self.path is not None:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                rec.set_sinks(rr.FileSink(str(self.path)), rr.GrpcSink(self.url), default_blueprint=blueprint)
            else:
                rec.connect_grpc(self.url, default_blueprint=blueprint)
            self.rec = rec
            if self.recording_name:
                rr.send_recording_name(self.recording_name, recording=rec)
            self._log_static_styles()
        except Exception:
            if self.viewer is not None and not self.keep_viewer:
                self.viewer.stop()
            raise

    def _log_static_styles(self) -> None:
        rr, rec = self._rr, self.rec
        rec.log(bp.SPEED, rr.SeriesLines(colors=[COLOR_SPEED], names=["omega_rad_s"], widths=[1.0]), static=True)
        rec.log(bp.RESIDUAL_RMS, rr.SeriesLines(colors=[COLOR_RESIDUAL], names=["residual_rms_rad_s"]), static=True)
        rec.log(f"{bp.COMPRESSION_RATIO}/engine", rr.SeriesLines(colors=[COLOR_SPEED], names=["engine"]), static=True)
        for path, name in ((f"{bp.FIT_TIME}/fit_wall_time_s", "fit_wall_time_s"), (f"{bp.FIT_TIME}/latency_s", "latency_s"),
                           (f"{bp.FIT_EFFORT}/iterations", "iterations"),
                           (f"{bp.FIT_EFFORT}/model_evaluations", "model_evaluations"),
                           (f"{bp.OPERATING_POINT}/speed_rpm", "speed_rpm"),
                           (f"{bp.OPERATING_POINT}/cycles_used", "cycles_used")):
            rec.log(path, rr.SeriesLines(names=[name]), static=True)

    def _do_close(self, summary: dict | None) -> None:
        rr, rec = self._rr, self.rec
        try:
            if summary is not None and rec is not None:
                self._set_time(self._last_t_ns or 0, None)
                import json

                text = json.dumps(summary, default=str, sort_keys=True)
                rec.log(bp.LOG_EVENTS, rr.TextLog(f"run summary: {text}", level="INFO"))
            if rec is not None:
                rec.flush(timeout_sec=self.flush_timeout_s)
                rec.disconnect()
        finally:
            if self.viewer is not None and not self.keep_viewer:
                self.viewer.stop()

    # ------------------------------------------------------------------ helpers
    def _set_time(self, t_ns: int, block_index: int | None) -> None:
        rec = self.rec
        self._rr.reset_time(recording=rec)
        rec.set_time(bp.TIMELINE_TIME, duration=np.timedelta64(int(t_ns), "ns"))
        if block_index is not None:
            rec.set_time(bp.TIMELINE_BLOCK, sequence=int(block_index))

    def _scalar(self, path: str, value, *, name: str | None = None, color=None) -> None:
        v = _f(value)
        if v is None:
            return
        rr = self._rr
        if name is not None and path not in self._styled:
            self.rec.log(path, rr.SeriesLines(names=[name], colors=None if color is None else [color]), static=True)
            self._styled.add(path)
        self.rec.log(path, rr.Scalars(v))

    def _text(self, path: str, text: str, level: str) -> None:
        self.rec.log(path, self._rr.TextLog(text, level=level))

    def _curve(self, path: str, frame: PlotFrame, x: np.ndarray, y: np.ndarray, color, width_pt: float = 1.5) -> None:
        rr = self._rr
        pieces = polyline_pieces(frame.to_view(x, y))
        if not pieces:
            self.rec.log(path, rr.Clear(recursive=False))
            return
        self.rec.log(path, rr.LineStrips2D(pieces, colors=[color], radii=rr.Radius.ui_points(width_pt)))

    def _grid(self, path: str, frame: PlotFrame, *, x_ticks, y_scale: float = 1.0) -> None:
        rr = self._rr
        g = frame_grid(frame, x_ticks=x_ticks, y_scale=y_scale)
        self.rec.log(path, rr.LineStrips2D(g.lines, colors=[COLOR_GRID], radii=rr.Radius.ui_points(0.5),
                                           draw_order=-10.0))
        self.rec.log(f"{path}/labels", rr.Points2D(g.label_positions, labels=g.labels, colors=[COLOR_LABEL],
                                                   radii=rr.Radius.ui_points(0.01), show_labels=True))

    def _frame_for(self, key: str, grid_path: str, x_lo: float, x_hi: float, ys, *, width: float, height: float,
                   x_ticks, y_scale: float = 1.0, symmetric: bool = False,
                   include_zero: bool = False) -> PlotFrame | None:
        frame = self._frames.get(key)
        if frame is not None and (frame.x_min, frame.x_max) != (x_lo, x_hi):
            frame = None
        if frame is None or needs_refit(frame, ys):
            new = fit_frame(x_lo, x_hi, ys, symmetric=symmetric, include_zero=include_zero, width=width, height=height)
            if new is None:
                return frame
            frame = new
            self._frames[key] = frame
            self._grid(grid_path, frame, x_ticks=x_ticks, y_scale=y_scale)
        return frame

    # ------------------------------------------------------------------ blocks
    def _do_log_block(self, block: BlockResult) -> None:
        rr = self._rr
        self._set_time(block.t_end_ns, block.block_index)
        self._last_t_ns = int(block.t_end_ns)
        angle = np.asarray(block.crank_angle_deg, dtype=np.float64)
        fin = angle[np.isfinite(angle)]
        if fin.size >= 2:
            x_lo, x_hi = float(fin.min()), float(fin.max())
            if x_hi - x_lo > 360.0:  # a full 720 deg cycle: frame on the whole cycle
                x_lo, x_hi = min(x_lo, 0.0), max(x_hi, 720.0)
            x_ticks = np.arange(math.ceil(x_lo / 90.0) * 90.0, x_hi + 1e-9, 90.0)
            meas = np.asarray(block.omega_meas_rad_s, dtype=np.float64)
            sim = None if block.omega_sim_rad_s is None else np.asarray(block.omega_sim_rad_s, dtype=np.float64)
            frame = self._frame_for("cycle", bp.CYCLE_GRID, x_lo, x_hi, [meas, sim], width=bp.CYCLE_WIDTH,
                                    height=bp.CYCLE_HEIGHT, x_ticks=x_ticks)
            if frame is not None:
                self._curve(bp.CYCLE_MEAS, frame, angle, meas, COLOR_MEAS)
                if sim is not None:
                    self._curve(bp.CYCLE_SIM, frame, angle, sim, COLOR_SIM)
                else:
                    self.rec.log(bp.CYCLE_SIM, rr.Clear(recursive=False))
            res = None if block.residual_rad_s is None else np.asarray(block.residual_rad_s, dtype=np.float64)
            if res is not None:
                rframe = self._frame_for("residual", bp.RESIDUAL_GRID, x_lo, x_hi, [res], width=bp.RESIDUAL_WIDTH,
                                         height=bp.RESIDUAL_HEIGHT, x_ticks=x_ticks, symmetric=True)
                if rframe is not None:
                    self._curve(bp.RESIDUAL_CURVE, rframe, angle, res, COLOR_RESIDUAL)
            else:
                self.rec.log(bp.RESIDUAL_CURVE, rr.Clear(recursive=False))
        self._log_pressure(block)

        # scalars
        self._scalar(bp.RESIDUAL_RMS, block.residual_rms_rad_s)
        self._scalar(f"{bp.COMPRESSION_RATIO}/engine", block.compression_ratio)
        for c in block.cylinders:
            name, color = f"cyl {c.cylinder}", _cyl_color(c.cylinder)
            for p in bp.CYLINDER_PARAMETERS:
                self._scalar(bp.parameter_path(p, c.cylinder), getattr(c, p), name=name, color=color)
            self._scalar(bp.parameter_path("compression_ratio", c.cylinder), c.compression_ratio, name=name, color=color)
        if block.status != "skipped":  # a skipped block had no fit: its zeros are not measurements
            self._scalar(f"{bp.FIT_TIME}/fit_wall_time_s", block.fit_wall_time_s)
            self._scalar(f"{bp.FIT_EFFORT}/iterations", block.iterations)
            self._scalar(f"{bp.FIT_EFFORT}/model_evaluations", block.model_evaluations)
        self._scalar(f"{bp.FIT_TIME}/latency_s", block.latency_s)
        self._scalar(f"{bp.OPERATING_POINT}/speed_rpm", block.mean_speed_rpm)
        self._scalar(f"{bp.OPERATING_POINT}/cycles_used", block.cycles_used)

        # text
        self._text(bp.LOG_BLOCKS, self._block_line(block),
                   {"ok": "INFO", "merged": "INFO", "skipped": "WARN", "failed": "ERROR"}[block.status])
        for i, d in enumerate(block.diagnostics):
            cause = str(d.get("cause"))
            level = "WARN" if i == 0 and cause.lower() not in NO_FAULT_CAUSES else "INFO"
            score = _f(d.get("score"))
            ev = d.get("evidence")
            self._text(bp.LOG_DIAGNOSTICS,
                       f"block {block.block_index} diagnosis{' (verdict)' if i == 0 else ''}: {cause}"
                       f"{'' if score is None else f' score {score:.3g}'}{'' if ev in (None, '') else f' - {ev}'}",
                       level)
        for w in block.warnings:
            self._text(bp.LOG_WARNINGS, f"block {block.block_index}: {w}", "WARN")
        self.blocks_logged += 1

    @staticmethod
    def _block_line(b: BlockResult) -> str:
        parts = [f"block {b.block_index} {b.status}", f"{b.mode}"]
        if _f(b.mean_speed_rpm) is not None:
            parts.append(f"{b.mean_speed_rpm:.0f} rpm")
        parts.append(f"{b.cycles_used} cycles")
        if _f(b.residual_rms_rad_s) is not None:
            parts.append(f"residual rms {b.residual_rms_rad_s:.3g} rad/s")
        if b.iterations or b.model_evaluations:
            parts.append(f"{b.iterations} it / {b.model_evaluations} evals")
        parts.append(f"fit {b.fit_wall_time_s:.3g} s, latency {b.latency_s:.3g} s")
        if b.cylinders:
            parts.append("; ".join(f"cyl {c.cylinder}: m {c.form_factor:.3g}, dur {c.duration_deg:.3g} deg, "
                                   f"CF {c.cf_heat:.3g}, IMEP {c.imep_pa / 1e5:.3g} bar" for c in b.cylinders))
        if b.error:
            parts.append(f"error: {b.error}")
        return " | ".join(parts)

    def _log_pressure(self, block: BlockResult) -> None:
        cyls = sorted(set(block.pressure_meas_pa) | set(block.pressure_model_pa))
        if not cyls:
            return
        curves = []
        for c in cyls:
            for which, d in (("pressure_meas_pa", block.pressure_meas_pa), ("pressure_model_pa", block.pressure_model_pa)):
                if c in d:
                    p = np.asarray(d[c], dtype=np.float64)
                    x = -360.0 + 720.0 * np.arange(p.size) / p.size
                    curves.append((c, which, x, p))
        frame = self._frame_for("pressure", bp.PRESSURE_GRID, -360.0, 360.0, [p for *_, p in curves],
                                width=bp.PRESSURE_WIDTH, height=bp.PRESSURE_HEIGHT,
                                x_ticks=np.arange(-360.0, 361.0, 90.0), y_scale=1e5, include_zero=True)
        if frame is None:
            return
        for c, which, x, p in curves:
            meas = which == "pressure_meas_pa"
            color = _cyl_color(c) if meas else tuple(int(0.55 * v + 0.45 * 255) for v in _cyl_color(c))
            self._curve(bp.pressure_path(c, which), frame, x, p, color, width_pt=1.5 if meas else 1.0)

    # ------------------------------------------------------------------ diagnoses
    def _do_log_diagnosis(self, d: DiagnosisResult) -> None:
        self._set_time(d.t_ns, d.block_indices[-1] if d.block_indices else None)
        self._last_t_ns = max(self._last_t_ns or 0, int(d.t_ns))
        span = f"blocks {d.block_indices[0]}..{d.block_indices[-1]}" if d.block_indices else "no blocks"
        head = (f"diagnosis {d.diagnosis_index} (operating point {d.op_id}, {span}, {d.cycles_used} cycles"
                + (f", {d.mean_speed_rpm:.0f} rpm" if _f(d.mean_speed_rpm) is not None else "") + ")")
        if d.status != "ok":
            self._text(bp.LOG_DIAGNOSTICS, f"{head} failed: {d.error}", "ERROR")
        else:
            top = next((f for f in d.findings if f.get("cause") == d.verdict), None)
            score = None if top is None else _f(top.get("score"))
            ev = None if top is None else top.get("evidence")
            runners = ", ".join(f"{f.get('cause')} {_f(f.get('score')) or 0.0:.3g}" for f in d.findings[:4])
            self._text(bp.LOG_DIAGNOSTICS,
                       f"{head} verdict: {d.verdict}{'' if score is None else f' score {score:.3g}'}"
                       f"{'' if ev in (None, '') else f' - {ev}'} | scores: {runners} | {d.wall_time_s:.3g} s",
                       "INFO" if str(d.verdict).lower() in NO_FAULT_CAUSES else "WARN")
            for f in d.findings:
                self._scalar(bp.diagnosis_score_path(str(f.get("cause"))), f.get("score"), name=str(f.get("cause")))
        self._scalar(bp.DIAGNOSIS_WALL_TIME, d.wall_time_s, name="wall_time_s")

    # ------------------------------------------------------------------ events, trace
    def _do_log_event(self, kind: str, text: str, t_ns: int) -> None:
        self._set_time(t_ns, None)
        self._text(bp.LOG_EVENTS, f"{kind}: {text}", EVENT_LEVELS.get(kind, "INFO"))

    def _do_log_speed_trace(self, t_ns: np.ndarray, omega_rad_s: np.ndarray) -> None:
        rr = self._rr
        ok = np.isfinite(omega_rad_s)
        if not ok.all():
            t_ns, omega_rad_s = t_ns[ok], omega_rad_s[ok]
        if t_ns.size == 0:
            return
        self.rec.send_columns(bp.SPEED, indexes=[rr.TimeColumn(bp.TIMELINE_TIME, duration=t_ns.astype("timedelta64[ns]"))],
                              columns=rr.Scalars.columns(scalars=omega_rad_s))
        self.speed_samples_logged += int(t_ns.size)
