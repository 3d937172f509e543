"""Import raw sampled DAQ files (crank-wheel voltage + cylinder-pressure voltage) into a recording.

Input: text tables (tab / whitespace separated, optionally gzip-compressed ``.gz``), one row
per sample at ``sample_rate_hz``, 1-based columns (the TU/e genset files: column 1 time,
then wheel and pressure voltage). Output: one ``crank-monitor/1`` recording
(docs/recording-format.md) with ``/engine/config``, ``/bench/operating_point``,
``/crank/edges`` and ``/cylinder/1/pressure``, as an edge-timer ECU plus an indicating
system would have produced it. The signal processing is in :mod:`monitor.signal.daq`.

Decisions (documented here once):

* **Several files -> one recording, concatenated in the given order.** File k starts
  ``gap_s`` (1 s) of bench time after file k-1 ended; the edge counter jumps by more than
  two cycles of edges (lost edges for the signal chain, which drops the revolution and
  re-syncs), chosen so that the counter stays phase-locked: tooth 0 of every gas-exchange
  revolution has a counter = 0 mod 2 n_teeth across the whole recording. Each file gets its
  own ``/bench/operating_point`` (mode, speed from its edges, ``source_file``).
* **Edges** are the rising (default) or falling voltage edges, timed with a hysteresis
  trigger and sub-sample interpolation, expressed as ticks of an ``sensor.timer_hz`` timer
  (wrapping at ``sensor.timer_bits``). The engine file's ``first_tooth_to_tdc1_deg`` must be
  measured on the same edges; for the genset file it is (rising edges).
* **The weak tooth** after the gap: found by the trigger, or recovered by a search for its
  small pulse inside the gap, or - when neither works - left out as a lost edge (counter
  skip: the signal chain drops that revolution; nothing is invented). Counts per file in
  the report.
* **No cam sensor**: the 720 deg phase comes from the pressure (the compression revolution
  has the peak). The edge stream of each file starts 3 edges before tooth 0 of a
  gas-exchange revolution, so that the signal chain's first revolution (for which it
  assumes cam phase type 0 without a cam) is of type 0, and the counter parity carries
  the phase from there on.
* **Pressure**: ``p = gain * (v - offset_v)``, NOT pegged by default (the sensor offset
  stays: identification estimates offset and TDC shift); ``peg_pa`` shifts each cycle so
  its mean over 185..175 deg BTDC (intake BDC) equals ``peg_pa``. Per complete cycle, on the
  grid -360 .. 360 - step deg ATDC of the firing TDC given by ``first_tooth_to_tdc1_deg``.
* **Mode** per cycle from the data (``firing_indicator``) unless forced; an operating
  point is written whenever it changes (E0FULLOAD4EngineOff: fired -> motored).
"""
from __future__ import annotations

import gzip
import io
import math
import os
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from monitor.acquisition.events import Event, SourceBase
from monitor.engine.config import EngineConfig
from monitor.signal import daq as D
from monitor.signal.types import EdgeBatch, OperatingPoint, PressureCycle
from monitor.errors import MonitorError

__all__ = ["DaqImportError", "DaqOptions", "FileImport", "CycleData", "read_daq_table", "analyse_samples",
           "analyse_file", "import_daq", "write_recording", "DEFAULT_GAIN_BAR_PER_V"]

#: default pressure gain [bar/V]: the 13.0 bar/V quoted for this lab, the one of the two quoted
#: values consistent with CR 8.5 on the motored Group 14 records (51.9 bar/V gives 13 bar rms
#: misfit and -4 bar at intake BDC). The free fit (monitor/realengine/calibration.py) gives
#: 14.45 +- 0.24 bar/V with the cycle model at 1.0 bar intake and 12.6..13.4 at 0.9 bar: the gain
#: is known only as well as the intake pressure. The Training Set files need about 52 bar/V.
DEFAULT_GAIN_BAR_PER_V = 13.0
MODES = ("auto", "fired", "motored")
FIRING_THRESHOLD = 0.15  # firing indicator above this: fired (motored files: < 0.05)


#: engine speeds an import may produce [rpm]: from a starter's cranking to a racing engine; a
#: speed outside is a wrong sample rate (issue 19 item 10: --sample-rate-hz 1 wrote 0.029 rpm)
PLAUSIBLE_SPEED_RPM = (20.0, 25_000.0)
#: pressure gains a piezo chain may have [bar/V]: charge amplifiers are set to 1-1000 bar/V
PLAUSIBLE_GAIN_BAR_PER_V = (1e-3, 1e4)


class DaqImportError(MonitorError):
    """A DAQ file or option that cannot be imported (what and why, with the file name).
    ``option``: the :class:`DaqOptions` field at fault (None for a file problem); ``why``:
    the reason alone (a command line names its own flag with it)."""

    def __init__(self, message: str, option: str | None = None, why: str | None = None):
        super().__init__(message)
        self.option = option
        self.why = why if why is not None else message


@dataclass(frozen=True)
class DaqOptions:
    """Import options (see the module docstring). Columns are 1-based; ``time_column`` None:
    no time column to check; ``pressure_column`` None: no pressure (then no phase either:
    ``phase_parity`` must be given, 0 or 1 = the compression revolution is the first /
    second complete revolution)."""

    wheel_column: int = 2
    pressure_column: int | None = 3
    time_column: int | None = 1
    sample_rate_hz: float = 100_000.0
    pressure_gain_bar_per_v: float = DEFAULT_GAIN_BAR_PER_V
    pressure_offset_v: float = 0.0
    peg_pa: float | None = None
    polarity: str = "rising"
    threshold_v: float | None = None
    hysteresis_v: float | None = None
    timing_fraction: float = 0.5
    weak_min_amplitude_v: float | None = None
    mode: str = "auto"
    step_deg: float = 0.5
    gap_s: float = 1.0
    start_time_s: float = 0.0
    phase_parity: int | None = None

    def __post_init__(self) -> None:
        def bad(name: str, why: str) -> None:
            raise DaqImportError(f"option {name}: {why}", option=name, why=why)

        for name in ("wheel_column", "pressure_column", "time_column"):
            v = getattr(self, name)
            if v is None and name != "wheel_column":
                continue
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                bad(name, f"must be a 1-based column number, got {v!r}")
        cols = [c for c in (self.wheel_column, self.pressure_column, self.time_column) if c is not None]
        if len(set(cols)) != len(cols):
            bad("columns", f"wheel, pressure and time columns must differ, got {cols}")
        if not (math.isfinite(self.sample_rate_hz) and self.sample_rate_hz > 0):
            bad("sample_rate_hz", f"must be > 0, got {self.sample_rate_hz!r}")
        if not (math.isfinite(self.pressure_gain_bar_per_v) and self.pressure_gain_bar_per_v > 0):
            bad("pressure_gain_bar_per_v", f"must be > 0, got {self.pressure_gain_bar_per_v!r}")
        lo_g, hi_g = PLAUSIBLE_GAIN_BAR_PER_V
        if not lo_g <= self.pressure_gain_bar_per_v <= hi_g:
            bad("pressure_gain_bar_per_v", f"{self.pressure_gain_bar_per_v:g} bar/V is outside [{lo_g:g}, {hi_g:g}] "
                                           f"(a charge amplifier's range): check the unit")
        if not math.isfinite(self.pressure_offset_v):
            bad("pressure_offset_v", "must be finite")
        if self.peg_pa is not None and not (math.isfinite(self.peg_pa) and self.peg_pa > 0):
            bad("peg_pa", f"must be > 0 Pa, got {self.peg_pa!r}")
        if self.polarity not in D.POLARITIES:
            bad("polarity", f"must be one of {D.POLARITIES}, got {self.polarity!r}")
        if self.mode not in MODES:
            bad("mode", f"must be one of {MODES}, got {self.mode!r}")
        if not (math.isfinite(self.step_deg) and 0 < self.step_deg <= 10 and abs(720.0 / self.step_deg
                                                                                - round(720.0 / self.step_deg)) < 1e-9):
            bad("step_deg", f"must divide 720 deg and be in (0, 10], got {self.step_deg!r}")
        if not (math.isfinite(self.gap_s) and self.gap_s >= 0.01):
            bad("gap_s", f"must be >= 0.01 s, got {self.gap_s!r}")
        if not (math.isfinite(self.start_time_s) and self.start_time_s >= 0):
            bad("start_time_s", f"must be >= 0, got {self.start_time_s!r}")
        if self.phase_parity not in (None, 0, 1):
            bad("phase_parity", f"must be 0, 1 or None, got {self.phase_parity!r}")
        if self.pressure_column is None and self.phase_parity is None:
            bad("phase_parity", "without a pressure column the 720 deg phase must be given (0 or 1)")
        if not 0.0 <= self.timing_fraction < 1.0:
            bad("timing_fraction", f"must be in [0, 1), got {self.timing_fraction!r}")
        if self.timing_fraction == 0.0 and self.threshold_v is None:
            bad("timing_fraction", "0 (fixed-level timing) needs threshold_v")


# --------------------------------------------------------------------------------------------
# reading


def read_daq_table(path: str | os.PathLike, min_columns: int = 1) -> tuple[np.ndarray, list[str]]:
    """A numeric text table (``.gz`` read transparently) -> (rows x columns float array, warnings).

    Accepts tab / whitespace separated decimal-point numbers, or decimal commas with tab /
    semicolon separators. A last line that is cut short (file truncated while written) is
    dropped with a warning; any other malformed line is an error naming the line.
    """
    p = Path(path)
    warnings: list[str] = []
    try:
        if p.suffix == ".gz":
            with gzip.open(p, "rb") as f:
                raw = f.read()
        else:
            raw = p.read_bytes()
    except (EOFError, gzip.BadGzipFile) as exc:
        raise DaqImportError(f"{p}: damaged gzip file ({exc})") from exc
    except OSError as exc:
        if isinstance(exc, FileNotFoundError):
            raise DaqImportError(f"{p}: no such file") from exc
        raise DaqImportError(f"{p}: cannot read ({exc.strerror or exc})") from exc
    if b"\x00" in raw[:4096]:
        raise DaqImportError(f"{p}: binary data, not a text table")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise DaqImportError(f"{p}: not a UTF-8 text table (byte {exc.start})") from exc
    if not text.strip():
        raise DaqImportError(f"{p}: empty file")
    # fast path: a clean table
    try:
        data = np.loadtxt(io.StringIO(text), dtype=np.float64, ndmin=2)
    except ValueError:
        data = None
    if data is not None and data.shape[1] >= min_columns:
        bad = np.argwhere(~np.isfinite(data))
        if bad.size:
            raise DaqImportError(f"{p}: non-finite value at line {int(bad[0][0]) + 1}, column {int(bad[0][1]) + 1}")
        return data, warnings
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise DaqImportError(f"{p}: empty file")
    sample = lines[0]
    if "," in sample and ("\t" in sample or ";" in sample) and "." not in sample:
        lines = [ln.replace(";", "\t").replace(",", ".") for ln in lines]
        warnings.append("decimal commas converted to points")
    fields0 = len(lines[0].split())
    if fields0 < min_columns:
        raise DaqImportError(f"{p}: line 1 has {fields0} column(s), need at least {min_columns}")
    if len(lines[-1].split()) != fields0 and len(lines) > 1:
        warnings.append(f"last line has {len(lines[-1].split())} fields instead of {fields0} (file cut off?); dropped")
        lines = lines[:-1]
    try:
        data = np.loadtxt(io.StringIO("\n".join(lines)), dtype=np.float64, ndmin=2)
    except ValueError:
        for i, ln in enumerate(lines):
            parts = ln.split()
            if len(parts) != fields0:
                raise DaqImportError(f"{p}: line {i + 1} has {len(parts)} fields, expected {fields0}") from None
            try:
                [float(x) for x in parts]
            except ValueError:
                raise DaqImportError(f"{p}: line {i + 1} is not numeric: {ln[:60]!r}") from None
        raise DaqImportError(f"{p}: not a numeric table") from None
    bad = np.argwhere(~np.isfinite(data))
    if bad.size:
        raise DaqImportError(f"{p}: non-finite value at line {int(bad[0][0]) + 1}, column {int(bad[0][1]) + 1}")
    return data, warnings


# --------------------------------------------------------------------------------------------
# analysis of one file


@dataclass(frozen=True, eq=False)
class CycleData:
    """One complete cycle: sample positions of its start (-360 deg ATDC), firing TDC and end
    (+360), its mean speed, the raw pressure voltage on the ATDC grid, the firing indicator
    and the mode; ``map_index``: the angle map (run) it belongs to, ``tdc_angle_deg``: the
    firing TDC in that map's angle."""

    tdc_position: float
    start_position: float
    end_position: float
    speed_rpm: float
    angle_start_deg: float
    step_deg: float
    pressure_v: np.ndarray
    firing_indicator: float
    mode: str
    map_index: int
    tdc_angle_deg: float


@dataclass(eq=False)
class FileImport:
    """What one file gave: edges with tooth numbers, angle maps, phase, cycles and a report.

    ``edge_position`` / ``edge_seq``: emitted edges (fractional sample index) and their
    phase-locked sequence numbers (tooth 0 of a gas-exchange revolution = 0 mod 2 n_teeth),
    relative to this file (the recording adds a per-file offset). ``maps``: one
    :class:`~monitor.signal.daq.AngleMap` per run of valid revolutions, with the run's
    compression parity in ``parities``.
    """

    source: str
    n_samples: int
    sample_rate_hz: float
    levels: D.SignalLevels
    trigger: D.TriggerSettings
    track: D.ToothTrack
    maps: list
    parities: list
    phases: list
    cycles: list
    edge_position: np.ndarray
    edge_seq: np.ndarray
    report: dict = field(default_factory=dict)
    wheel_v: np.ndarray | None = None
    pressure_v: np.ndarray | None = None

    @property
    def duration_s(self) -> float:
        return self.n_samples / self.sample_rate_hz


def _check_time_column(t: np.ndarray, fs: float, source: str) -> None:
    if t.size < 2:
        return
    dt = np.diff(t)
    med = float(np.median(dt))
    if not abs(med * fs - 1.0) < 1e-3:
        raise DaqImportError(f"{source}: the time column steps by {med:.6g} s, but the sample rate is {fs:g} Hz "
                             f"({1.0 / fs:.6g} s); check --sample-rate-hz or --time-column")
    if np.any(dt <= 0):
        i = int(np.flatnonzero(dt <= 0)[0])
        raise DaqImportError(f"{source}: time goes backwards or repeats at line {i + 2}")


def analyse_samples(wheel_v: np.ndarray, pressure_v: np.ndarray | None, cfg: EngineConfig, options: DaqOptions,
                    source: str = "<samples>", keep_signals: bool = False) -> FileImport:
    """Edges, teeth, phase and cycles of one record of samples (pure; see the module docstring)."""
    o = options
    wheel = D.WheelSpec(cfg.wheel.teeth, cfg.wheel.missing)
    nt = wheel.n_teeth
    w = np.asarray(wheel_v, dtype=np.float64)
    p = None if pressure_v is None else np.asarray(pressure_v, dtype=np.float64)
    try:
        levels = D.signal_levels(w)
        trig = D.auto_trigger(levels, o.polarity, threshold_v=o.threshold_v, hysteresis_v=o.hysteresis_v,
                              fraction=o.timing_fraction)
        pulses = D.detect_pulses(w, trig)
        track = D.assign_teeth(pulses, wheel, signal_v=w, polarity=o.polarity, fraction=o.timing_fraction,
                               weak_min_amplitude_v=o.weak_min_amplitude_v, noise_v=levels.noise_v)
    except D.DaqSignalError as exc:
        raise DaqImportError(f"{source}: {exc}") from exc
    runs = D.valid_runs(track)
    if not runs:
        hint = "; with falling edges the wide pulse before the gap breaks the pattern, try rising edges" \
            if o.polarity == "falling" else ""
        raise DaqImportError(f"{source}: no revolution fits the {wheel.positions}-{wheel.missing} wheel "
                             f"({track.pattern_errors} pattern errors in {track.n_revolutions} revolutions){hint}")
    f_deg = float(cfg.wheel.first_tooth_to_tdc1_deg) % 360.0
    maps, parities, phases = [], [], []
    cycles: list[CycleData] = []
    n_pts = int(round(720.0 / o.step_deg))
    pos_out: list[np.ndarray] = []
    seq_out: list[np.ndarray] = []
    weak_bias: list[float] = []
    next_seq = 0
    for r0, r1 in runs:
        try:
            amap = D.angle_map(track, r0, r1)
        except D.DaqSignalError as exc:
            raise DaqImportError(f"{source}: {exc}") from exc
        if p is not None:
            try:
                ph = D.find_phase(amap, p, f_deg)
            except D.DaqSignalError:
                ph = None
        else:
            ph = None
        if o.phase_parity is not None:
            q = int(o.phase_parity)
        elif ph is not None:
            q = ph.compression_parity
        else:
            continue  # a run too short for a phase: not emitted
        maps.append(amap)
        parities.append(q)
        phases.append(ph)
        # weak-tooth edge vs its nominal position (deg), for the report
        sel0 = (track.tooth == 0) & (track.revolution >= r0) & (track.revolution <= r1)
        if np.any(sel0):
            a0 = amap.angle_deg(track.position[sel0])
            weak_bias.extend((np.mod(a0 + 180.0, 360.0) - 180.0).tolist())
        # ---- edges: from 3 edges before tooth 0 of the first gas-exchange revolution
        # (revolution r relative to the run is a compression revolution when (r - r0) % 2 == q)
        pre_ok = np.count_nonzero(track.revolution == r0 - 1) >= 3  # edges before the first gap of the run
        start = next(r for r in range(r0 if pre_ok else r0 + 1, r1 + 2) if (r - r0) % 2 != q)
        if start > r1:
            continue
        sel = (track.revolution >= start) & (track.revolution <= r1)
        sel |= (track.revolution == r1 + 1) & (track.tooth <= 2)
        prev = np.flatnonzero(track.revolution == start - 1)
        sel[prev[-3:]] = True
        pos = track.position[sel]
        rel = (track.revolution[sel] - start) * nt + track.tooth[sel]
        # sequence numbers: tooth 0 of revolution `start` (gas exchange) = base = 0 mod 2 nt
        base = int(math.ceil((next_seq + nt + 2 * nt) / (2 * nt)) * 2 * nt) if seq_out else 2 * nt
        pos_out.append(pos)
        seq_out.append(base + rel)
        next_seq = int(base + rel[-1]) + 1
        # ---- cycles (compression revolutions)
        if p is not None:
            for r in range(r0, r1 + 2):
                if (r - r0) % 2 != q:
                    continue
                tdc_ang = 360.0 * (r - r0) + f_deg
                v = D.resample_cycle(amap, p, tdc_ang, -360.0, o.step_deg, n_pts)
                if v is None:
                    continue
                fi = D.firing_indicator(v, -360.0, o.step_deg)
                if o.mode == "auto":
                    mode = "fired" if (math.isfinite(fi) and fi > FIRING_THRESHOLD) else "motored"
                else:
                    mode = o.mode
                p_s, p_t, p_e = (float(x) for x in amap.position_of([tdc_ang - 360.0, tdc_ang, tdc_ang + 360.0]))
                cycles.append(CycleData(tdc_position=p_t, start_position=p_s, end_position=p_e,
                                        speed_rpm=120.0 * o.sample_rate_hz / (p_e - p_s), angle_start_deg=-360.0,
                                        step_deg=o.step_deg, pressure_v=v, firing_indicator=fi, mode=mode,
                                        map_index=len(maps) - 1, tdc_angle_deg=tdc_ang))
    if not pos_out:
        raise DaqImportError(f"{source}: no run of valid revolutions long enough for a 720 deg phase")
    edge_pos = np.concatenate(pos_out)
    edge_seq = np.concatenate(seq_out).astype(np.int64)
    counts = track.counts()
    fs = o.sample_rate_hz
    speed = [(amap.knot_angle_deg[-1] - amap.knot_angle_deg[0]) / ((amap.knots[-1] - amap.knots[0]) / fs) / 6.0
             for amap in maps]
    mean_rpm = float(np.average(speed, weights=[m.n_revolutions for m in maps]))
    if not PLAUSIBLE_SPEED_RPM[0] <= mean_rpm <= PLAUSIBLE_SPEED_RPM[1]:
        raise DaqImportError(f"{source}: the wheel turns at {mean_rpm:.4g} rpm with --sample-rate-hz {fs:g}, outside "
                             f"[{PLAUSIBLE_SPEED_RPM[0]:g}, {PLAUSIBLE_SPEED_RPM[1]:g}] rpm (a cranking starter to a "
                             f"racing engine): check --sample-rate-hz (or --time-column)")
    report = {
        "source": source,
        "samples": int(w.size),
        "duration_s": w.size / fs,
        "levels_v": {"low": levels.low_v, "high": levels.high_v, "noise": levels.noise_v},
        "trigger_v": {"lower": trig.lower_v, "upper": trig.upper_v, "polarity": trig.polarity,
                      "timing": (f"{trig.fraction:g} of own swing" if trig.fraction > 0
                                 else f"fixed {trig.level_v:g} V")},
        **counts,
        "runs": [[int(a), int(b)] for a, b in runs],
        "edges_written": int(edge_pos.size),
        "weak_tooth_bias_deg": ({"mean": float(np.mean(weak_bias)), "std": float(np.std(weak_bias)),
                                 "n": len(weak_bias)} if weak_bias else None),
        "speed_rpm": float(np.average(speed, weights=[m.n_revolutions for m in maps])),
        "phase": [({"compression_parity": ph.compression_parity, "peak_ratio_median": ph.peak_ratio_median,
                    "peak_ratio_min": ph.peak_ratio_min, "agreement": ph.agreement, "cycles": ph.cycles,
                    "peak_offset_deg": ph.peak_offset_deg}
                   if ph is not None else {"compression_parity": q, "given": True})
                  for ph, q in zip(phases, parities)],
        "cycles": len(cycles),
        "modes": {m: sum(c.mode == m for c in cycles) for m in ("fired", "motored")},
        "firing_indicator": [round(c.firing_indicator, 4) for c in cycles],
    }
    warn = []
    for ph in phases:
        if ph is not None and not -15.0 <= ph.peak_offset_deg <= 45.0:
            warn.append(f"the compression peak lies {ph.peak_offset_deg:+.1f} deg from the engine file's TDC "
                        f"(first_tooth_to_tdc1_deg = {cfg.wheel.first_tooth_to_tdc1_deg:g}): that angle does not "
                        f"fit this data (about {(f_deg + ph.peak_offset_deg) % 360.0:.0f} deg would); the pressure "
                        "grid and the fired/motored decision of this file are then not reliable")
            break
    if warn:
        report["warnings"] = warn
    return FileImport(source=source, n_samples=int(w.size), sample_rate_hz=fs, levels=levels, trigger=trig,
                      track=track, maps=maps, parities=parities, phases=phases, cycles=cycles,
                      edge_position=edge_pos, edge_seq=edge_seq, report=report,
                      wheel_v=w if keep_signals else None, pressure_v=p if keep_signals else None)


def analyse_file(path: str | os.PathLike, cfg: EngineConfig, options: DaqOptions,
                 keep_signals: bool = False) -> FileImport:
    """Read one DAQ file and analyse it (:func:`analyse_samples`)."""
    o = options
    cols = [c for c in (o.wheel_column, o.pressure_column, o.time_column) if c is not None]
    data, warnings = read_daq_table(path, min_columns=max(cols))
    src = str(path)
    if data.shape[1] < max(cols):
        raise DaqImportError(f"{src}: has {data.shape[1]} columns, column {max(cols)} was asked for")
    if o.time_column is not None:
        _check_time_column(data[:, o.time_column - 1], o.sample_rate_hz, src)
    fi = analyse_samples(data[:, o.wheel_column - 1],
                         None if o.pressure_column is None else data[:, o.pressure_column - 1],
                         cfg, o, source=src, keep_signals=keep_signals)
    if warnings:
        fi.report["warnings"] = warnings + fi.report.get("warnings", [])
    return fi


# --------------------------------------------------------------------------------------------
# writing


def _pressure_pa(c: CycleData, o: DaqOptions) -> np.ndarray:
    p = (c.pressure_v - o.pressure_offset_v) * (o.pressure_gain_bar_per_v * 1e5)
    if o.peg_pa is not None:
        ang = c.angle_start_deg + c.step_deg * np.arange(p.size)
        win = (ang >= -185.0) & (ang <= -175.0)
        p = p + (o.peg_pa - float(p[win].mean()))
    return p


def daq_messages(cfg: EngineConfig, files: list[FileImport], options: DaqOptions
                 ) -> tuple[list[tuple[int, int, object]], list[dict], int]:
    """The analysed files as one time-ordered stream: ((log_time_ns, order, event) sorted,
    per-file placement, pressure cycles); events are OperatingPoint, EdgeBatch, PressureCycle."""
    o = options
    nt = cfg.wheel.teeth - cfg.wheel.missing
    timer_hz = float(cfg.sensor.timer_hz)
    wrap = 1 << int(cfg.sensor.timer_bits)
    msgs: list[tuple[int, int, object]] = []  # (log_time_ns, order, event)
    t_file = float(o.start_time_s)
    seq_offset = 0
    last_seq = 0  # the last edge sequence number of the previous file
    cycle_no = 0
    order = 0
    per_file = []
    for fi in files:
        fs = fi.sample_rate_hz
        # sequence offset: keep the phase lock (multiple of 2 nt) and jump > 2 cycles
        if per_file:
            seq_offset = int(math.ceil((last_seq + 1 + 4 * nt) / (2 * nt)) * 2 * nt)
        seq = fi.edge_seq + seq_offset - int(fi.edge_seq[0] // (2 * nt)) * 2 * nt
        last_seq = int(seq[-1])
        t_edge = t_file + fi.edge_position / fs
        ticks = np.round(t_edge * timer_hz).astype(np.int64) % wrap
        t_ns = np.round(t_edge * 1e9).astype(np.int64)
        # operating points: at the first edge and at every mode change (at that cycle's start)
        modes = [c.mode for c in fi.cycles] or [o.mode if o.mode != "auto" else "motored"]
        change_pos = [float(fi.edge_position[0])]
        change_mode = [modes[0]]
        for c_prev, c in zip(fi.cycles, fi.cycles[1:]):
            if c.mode != c_prev.mode:
                change_pos.append(max(c.start_position, float(fi.edge_position[0])))
                change_mode.append(c.mode)
        bounds = change_pos[1:] + [float(fi.edge_position[-1])]
        for k, (p0, mode) in enumerate(zip(change_pos, change_mode)):
            sel = (fi.edge_position >= p0) & (fi.edge_position <= bounds[k])
            rpm = _span_rpm(fi, sel, nt) or fi.report["speed_rpm"]
            t0 = t_file + p0 / fs
            op = OperatingPoint(mode=mode, speed_rpm=float(rpm),
                                extra={"source_file": os.path.basename(fi.source)})
            msgs.append((int(round(t0 * 1e9)), order, op))
            order += 1
        # edge batches: split at counter discontinuities and at tooth 0 (one revolution each)
        brk = np.flatnonzero((np.diff(seq) != 1) | (np.mod(seq[1:], nt) == 0)) + 1
        for s, e in zip(np.concatenate([[0], brk]), np.concatenate([brk, [seq.size]])):
            b = EdgeBatch(counter=int(seq[s] % 65536), ticks=ticks[s:e], cam=None, log_time_ns=int(t_ns[e - 1]))
            msgs.append((int(t_ns[e - 1]), order, b))
            order += 1
        # pressure cycles
        for c in fi.cycles:
            t_end = t_file + c.end_position / fs  # stamped when the cycle is complete (+360 deg ATDC)
            pc = PressureCycle(cylinder=1, cycle=cycle_no, angle_start_deg=c.angle_start_deg, step_deg=c.step_deg,
                               pressure_pa=_pressure_pa(c, o), log_time_ns=int(round(t_end * 1e9)))
            msgs.append((pc.log_time_ns, order, pc))
            order += 1
            cycle_no += 1
        per_file.append({"source": fi.source, "bench_start_s": t_file, "first_counter": int(seq[0] % 65536)})
        t_file += fi.duration_s + o.gap_s
    msgs.sort(key=lambda m: (m[0], m[1]))
    return msgs, per_file, cycle_no


class DaqSource(SourceBase):
    """DAQ files as a :class:`~monitor.acquisition.events.Source`: the events ``monitor
    import-daq`` would write (the engine first), without the recording file."""

    def __init__(self, paths: list, cfg: EngineConfig, options: DaqOptions):
        if not paths:
            raise DaqImportError("no input files")
        self.paths, self.cfg, self.options = list(paths), cfg, options

    def __iter__(self) -> Iterator[Event]:
        files = [analyse_file(p, self.cfg, self.options) for p in self.paths]
        yield self.cfg
        for _, _, ev in daq_messages(self.cfg, files, self.options)[0]:
            yield ev


def write_recording(out: str | os.PathLike, cfg: EngineConfig, files: list[FileImport], options: DaqOptions,
                    compression: str = "zstd") -> dict:
    """Write the analysed files as one recording (order kept; see the module docstring)."""
    from replay.format import RecordingError
    from replay.writer import RecordingWriter

    msgs, per_file, cycle_no = daq_messages(cfg, files, options)
    try:
        with RecordingWriter(out, compression=compression) as w:
            w.write_engine_config(cfg, log_time_ns=msgs[0][0] if msgs else 0)
            for t, _, ev in msgs:
                if isinstance(ev, OperatingPoint):
                    w.write_operating_point(ev, log_time_ns=t)
                elif isinstance(ev, EdgeBatch):
                    w.write_edges(ev)
                else:
                    w.write_pressure(ev)
            n_msgs = w.message_count
    except RecordingError as exc:
        raise DaqImportError(f"{out}: {exc}") from exc
    return {"out": str(out), "messages": n_msgs, "files": per_file, "pressure_cycles": cycle_no}


def _span_rpm(fi: FileImport, sel: np.ndarray, nt: int) -> float | None:
    """Mean speed over the selected edges from the angle map that holds them."""
    pos = fi.edge_position[sel]
    if pos.size < nt:
        return None
    for amap in fi.maps:
        a, b = max(pos[0], amap.start), min(pos[-1], amap.stop)
        if b - a > 0.5 * (pos[-1] - pos[0]):
            deg = float(amap.angle_deg(b) - amap.angle_deg(a))
            return deg / ((b - a) / fi.sample_rate_hz) / 6.0
    return None


def import_daq(paths: list, out: str | os.PathLike, cfg: EngineConfig, options: DaqOptions,
               compression: str = "zstd") -> dict:
    """Analyse every file, then write one recording; returns the report (JSON-able)."""
    if not paths:
        raise DaqImportError("no input files")
    files = [analyse_file(p, cfg, options) for p in paths]
    summary = write_recording(out, cfg, files, options, compression=compression)
    return {"recording": summary, "options": asdict(options), "engine": cfg.engine.name,
            "files": [f.report for f in files]}
