"""Entity paths, timelines and the default rerun layout of crank-monitor.

Layout (top to bottom):

1. speed and residual: raw per-tooth speed over the last seconds of bench time | the
   averaged cycle, measured vs simulated speed over crank angle (tab: pressure vs model) |
   the residual over crank angle above its rms history;
2. per-cylinder parameters as time series, one view each, all cylinders overlaid: Wiebe
   form factor m, combustion duration, heat-transfer factor CF, IMEP, MFB50, compression
   ratio;
3. text log (block results, diagnoses, warnings, events) | fit time / effort / operating point.

Names follow NOMENCLATURE.md. Timelines: ``bench_time`` (duration, exact nanoseconds of the
acquisition clock) and ``block`` (sequence, ``BlockResult.block_index``).
"""
from __future__ import annotations

from monitor.sinks.plot2d import PlotFrame

TIMELINE_TIME = "bench_time"
TIMELINE_BLOCK = "block"

SPEED = "/speed/omega_rad_s"

CYCLE = "/cycle"
CYCLE_MEAS = "/cycle/omega_meas_rad_s"
CYCLE_SIM = "/cycle/omega_sim_rad_s"
CYCLE_GRID = "/cycle/grid"

RESIDUAL_CYCLE = "/residual_cycle"
RESIDUAL_CURVE = "/residual_cycle/residual_rad_s"
RESIDUAL_GRID = "/residual_cycle/grid"
RESIDUAL_RMS = "/fit/residual_rms_rad_s"

PRESSURE = "/pressure"
PRESSURE_GRID = "/pressure/grid"

#: Per-cylinder parameters shown as time series (one view each, cylinders overlaid).
CYLINDER_PARAMETERS = ("form_factor", "duration_deg", "cf_heat", "imep_pa", "mfb50_deg_atdc")
PARAMETERS = "/parameters"
COMPRESSION_RATIO = "/parameters/compression_ratio"

FIT_TIME = "/fit/time"
FIT_EFFORT = "/fit/effort"
OPERATING_POINT = "/operating_point"

DIAGNOSIS = "/diagnosis"
DIAGNOSIS_SCORE = "/diagnosis/score"
DIAGNOSIS_WALL_TIME = "/diagnosis/wall_time_s"

LOG = "/log"
LOG_BLOCKS = "/log/blocks"
LOG_DIAGNOSTICS = "/log/diagnostics"
LOG_WARNINGS = "/log/warnings"
LOG_EVENTS = "/log/events"

PARAMETER_TITLES = {
    "form_factor": "Wiebe form factor m (-)",
    "duration_deg": "Combustion duration (deg)",
    "cf_heat": "Heat-transfer factor CF (-)",
    "imep_pa": "IMEP (Pa)",
    "mfb50_deg_atdc": "MFB50 (deg ATDC)",
    "compression_ratio": "Compression ratio (-)",
}

# Plot frames of the 2-D curve views: view-coordinate sizes (see plot2d).
CYCLE_WIDTH, CYCLE_HEIGHT = 720.0, 360.0
RESIDUAL_WIDTH, RESIDUAL_HEIGHT = 720.0, 300.0
PRESSURE_WIDTH, PRESSURE_HEIGHT = 720.0, 360.0


def parameter_path(name: str, cylinder: int) -> str:
    return f"{PARAMETERS}/{name}/cylinder_{int(cylinder)}"


def diagnosis_score_path(cause: str) -> str:
    """Scalar path of one cause's held-out score in the periodic diagnosis."""
    return f"{DIAGNOSIS_SCORE}/{cause}"


def pressure_path(cylinder: int, which: str) -> str:
    """``which`` is ``"pressure_meas_pa"`` or ``"pressure_model_pa"``."""
    return f"{PRESSURE}/cylinder_{int(cylinder)}/{which}"


def _bounds(width: float, height: float):
    import rerun.blueprint as rrb

    x, y = PlotFrame(0.0, 1.0, 0.0, 1.0, width, height).view_bounds()
    return rrb.VisualBounds2D(x_range=list(x), y_range=list(y))


def default_blueprint(*, speed_window_s: float = 0.5, play_state: str | None = None, collapse_panels: bool = True):
    """The default layout as a ``rerun.blueprint.Blueprint``.

    ``speed_window_s``: bench-time window of the raw speed view before the time cursor.
    ``play_state``: None (viewer default), ``"following"`` (jump to and follow the newest
    data, e.g. for screenshots of a finished run), ``"paused"`` or ``"playing"``.
    """
    import rerun.blueprint as rrb

    if not speed_window_s > 0:
        raise ValueError(f"speed_window_s must be > 0, got {speed_window_s}")
    speed = rrb.TimeSeriesView(
        origin="/speed", name="Tooth speed ω (rad/s)",
        time_ranges=[rrb.VisibleTimeRange(TIMELINE_TIME,
                                          start=rrb.TimeRangeBoundary.cursor_relative(seconds=-float(speed_window_s)),
                                          end=rrb.TimeRangeBoundary.cursor_relative())],
        plot_legend=rrb.PlotLegend(visible=False))
    cycle = rrb.Spatial2DView(origin=CYCLE, name="Averaged cycle: ω (rad/s) over crank angle (deg), measured (orange) vs model (blue)",
                              visual_bounds=_bounds(CYCLE_WIDTH, CYCLE_HEIGHT))
    pressure = rrb.Spatial2DView(origin=PRESSURE, name="Pressure (bar) over angle ATDC (deg): measured (solid) vs model (pale), per cylinder",
                                 visual_bounds=_bounds(PRESSURE_WIDTH, PRESSURE_HEIGHT))
    residual = rrb.Spatial2DView(origin=RESIDUAL_CYCLE, name="Residual ω measured − model (rad/s) over crank angle (deg)",
                                 visual_bounds=_bounds(RESIDUAL_WIDTH, RESIDUAL_HEIGHT))
    rms = rrb.TimeSeriesView(origin=RESIDUAL_RMS, name="Residual rms (rad/s)", plot_legend=rrb.PlotLegend(visible=False))
    top = rrb.Horizontal(speed, rrb.Tabs(cycle, pressure, active_tab=0), rrb.Vertical(residual, rms, row_shares=[3, 2]),
                         column_shares=[1.0, 1.4, 1.0])
    params = [rrb.TimeSeriesView(origin=f"{PARAMETERS}/{p}", name=PARAMETER_TITLES[p])
              for p in (*CYLINDER_PARAMETERS, "compression_ratio")]
    middle = rrb.Grid(*params, grid_columns=3)
    text = rrb.TextLogView(origin=LOG, name="Blocks, diagnoses, warnings, events")
    side = rrb.Tabs(rrb.TimeSeriesView(origin=FIT_TIME, name="Fit wall time / latency (s)"),
                    rrb.TimeSeriesView(origin=FIT_EFFORT, name="Iterations / model evaluations"),
                    rrb.TimeSeriesView(origin=OPERATING_POINT, name="Operating point"))
    bottom = rrb.Horizontal(text, side, column_shares=[2.0, 1.0])
    panel_kw = {"timeline": TIMELINE_TIME, "state": "collapsed"}
    if play_state is not None:
        if play_state not in ("following", "paused", "playing"):
            raise ValueError(f"play_state must be None, 'following', 'paused' or 'playing', got {play_state!r}")
        panel_kw["play_state"] = play_state
    return rrb.Blueprint(rrb.Vertical(top, middle, bottom, row_shares=[3.0, 3.0, 2.0]),
                         rrb.TimePanel(**panel_kw), collapse_panels=collapse_panels)
