"""Headless log: crash-tolerant line-delimited JSON per block, Parquet tables at close.

Files in the log directory:

``blocks.jsonl``
    the flat rows of each block (``BlockResult.to_rows()``, one line per cylinder) plus
    ``rows_in_block``, the number of rows the block wrote, so a reader can tell a complete
    block from one cut short;
``blocks_full.jsonl``
    one line per block with the full record (``BlockResult.to_json()``: curves, pressures,
    diagnostics, warnings);
``events.jsonl``
    ``{"t_ns", "kind", "text"}`` per event;
``diagnoses.jsonl``
    one line per periodic diagnosis of the node (``DiagnosisResult.to_json()``): ``"type":
    "diagnosis"``, ``diagnosis_index``, ``t_start_ns`` / ``t_ns`` (bench time of the oldest
    block's start / newest block's end), ``op_id``, ``operating_point``, ``mean_speed_rpm``,
    ``block_indices`` / ``blocks_used``, ``cycles_used``, ``cranking_blocks``,
    ``motored_blocks``, ``wheel_learned``, ``status`` (``ok`` | ``failed``), ``verdict``,
    ``findings`` (per cause: ``cause``, ``score``, ``accepted``, ``evidence``, ``extension``,
    ``residual_rms_before_rad_s``, ``residual_rms_after_rad_s``, ``parameters_before``,
    ``parameters_after``; best score first), ``noise_rad_s``, ``residual_rms_base_rad_s``,
    ``model_evaluations``, ``wall_time_s``, ``latency_s``, ``error``;
``speed_trace.i8f8`` (only with ``speed_trace=True``)
    raw per-tooth speed as little-endian records ``(int64 t_ns, float64 omega_rad_s)``;
``blocks.parquet``, ``summary.parquet``, ``summary.txt``, ``summary.json``
    written by ``close()``: all rows, the per-cylinder summary
    (:func:`monitor.sinks.summary.summarize_rows`) and the caller's run summary;
``diagnoses.parquet``
    written by ``close()`` when ``diagnoses.jsonl`` holds records: one row per diagnosis and
    finding (``DiagnosisResult.to_rows()``: the scalar fields above plus ``first_block_index``,
    ``last_block_index``, ``finding_rank`` (1 = best score; 0 and null finding columns for a
    failed diagnosis), ``cause``, ``score``, ``accepted``, ``residual_rms_before_rad_s``,
    ``residual_rms_after_rad_s``, ``evidence``). The block tables are unchanged.

Each block is one ``write`` per file, flushed straight to the kernel (no user-space
buffer) and, with ``fsync=True`` (default), ``fsync``'d before ``log_block`` returns: a crash
loses at most the block in flight. JSON is strict (RFC 8259): non-finite floats are written
as ``null``, and read back as None (rows) or NaN (curves, via :func:`block_from_json`).
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import pathlib
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import IO

import numpy as np

from monitor.results import BlockResult, CylinderResult, DiagnosisResult
from monitor.sinks.base import Sink, SinkError
from monitor.sinks.summary import format_summary, summarize_rows
from monitor.errors import MonitorError

ROWS_FILE = "blocks.jsonl"
FULL_FILE = "blocks_full.jsonl"
EVENTS_FILE = "events.jsonl"
SPEED_FILE = "speed_trace.i8f8"
DIAG_FILE = "diagnoses.jsonl"
DIAG_PARQUET = "diagnoses.parquet"
ROWS_PARQUET = "blocks.parquet"
SUMMARY_PARQUET = "summary.parquet"
SUMMARY_TXT = "summary.txt"
SUMMARY_JSON = "summary.json"

SPEED_DTYPE = np.dtype([("t_ns", "<i8"), ("omega_rad_s", "<f8")])

_LOG_FILES = (ROWS_FILE, FULL_FILE, EVENTS_FILE, SPEED_FILE, ROWS_PARQUET, SUMMARY_PARQUET, SUMMARY_TXT, SUMMARY_JSON,
              DIAG_FILE, DIAG_PARQUET)


class HeadlessLogError(SinkError):
    """The log directory cannot be used as asked (exists, not a directory, no pyarrow)."""


class LogReadError(MonitorError):
    """A log file is damaged somewhere other than a torn last line."""


# --------------------------------------------------------------------------- JSON encoding

def to_jsonable(obj: object) -> object:
    """Strict-JSON form of ``obj``: numpy scalars/arrays to Python, non-finite floats to None."""
    if obj is None or isinstance(obj, (str, bool)):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, int):
        return obj
    if isinstance(obj, np.generic):
        return to_jsonable(obj.item())
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind == "f":
            return [None if not math.isfinite(v) else v for v in obj.astype(np.float64).ravel().tolist()] \
                if obj.ndim == 1 else [to_jsonable(x) for x in obj]
        return to_jsonable(obj.tolist())
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        if obj and all(type(v) is float for v in obj):  # curves: skip the per-element dispatch
            return list(obj) if all(map(math.isfinite, obj)) else [v if math.isfinite(v) else None for v in obj]
        return [to_jsonable(v) for v in obj]
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return to_jsonable(dataclasses.asdict(obj))
    raise SinkError(f"cannot write {type(obj).__name__} to the JSON log")


def _dumps(obj: object) -> str:
    return json.dumps(to_jsonable(obj), allow_nan=False, separators=(",", ":"))


def _write_all(fd: int, data: bytes) -> None:
    """``os.write`` until every byte is out (a regular file may take a short write)."""
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        view = view[n:]


# --------------------------------------------------------------------------- reading

@dataclass
class JsonlScan:
    """What :func:`scan_jsonl` found: the records, whether the last line was torn, bad lines."""

    records: list[dict] = field(default_factory=list)
    torn_tail: bool = False
    bad_lines: list[int] = field(default_factory=list)  # 1-based line numbers (not the tail)


def scan_jsonl(path: str | os.PathLike, *, on_bad_line: str = "raise") -> JsonlScan:
    """Read a JSON-lines file written by this module, tolerating a torn last line.

    The last line is torn when it lacks its newline and does not parse (a write cut short by
    a crash); it is dropped. A line that does not parse elsewhere is damage:
    ``on_bad_line="raise"`` raises :class:`LogReadError`, ``"skip"`` drops and lists it.
    A missing file reads as empty.
    """
    if on_bad_line not in ("raise", "skip"):
        raise ValueError(f"on_bad_line must be 'raise' or 'skip', got {on_bad_line!r}")
    p = pathlib.Path(path)
    out = JsonlScan()
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        return out
    if not data:
        return out
    lines = data.split(b"\n")
    complete_tail = data.endswith(b"\n")
    if complete_tail:
        lines = lines[:-1]
    last = len(lines) - 1
    for i, raw in enumerate(lines):
        is_tail = i == last and not complete_tail
        if not raw.strip():
            continue
        try:
            rec = json.loads(raw)
            if not isinstance(rec, dict):
                raise ValueError("not a JSON object")
        except (ValueError, UnicodeDecodeError) as e:
            if is_tail:
                out.torn_tail = True
                continue
            if on_bad_line == "raise":
                raise LogReadError(f"{p}: line {i + 1} is not a JSON object ({e}); "
                                   f"use on_bad_line='skip' to read around it") from None
            out.bad_lines.append(i + 1)
            continue
        out.records.append(rec)
    return out


def read_jsonl(path: str | os.PathLike, *, on_bad_line: str = "raise") -> list[dict]:
    """JSON-lines file -> list of dicts; a torn last line is dropped (see :func:`scan_jsonl`)."""
    return scan_jsonl(path, on_bad_line=on_bad_line).records


def _log_path(path: str | os.PathLike, name: str) -> pathlib.Path:
    p = pathlib.Path(path)
    return p / name if p.is_dir() else p


def read_rows(path: str | os.PathLike, *, complete_blocks_only: bool = True, on_bad_line: str = "raise") -> list[dict]:
    """The per-block rows of a log directory (or of a ``blocks.jsonl`` path).

    With ``complete_blocks_only`` (default) rows of a block that wrote fewer rows than its
    ``rows_in_block`` (a crash between lines) are dropped, so every block returned is whole.
    """
    rows = read_jsonl(_log_path(path, ROWS_FILE), on_bad_line=on_bad_line)
    if not complete_blocks_only:
        return rows
    count: dict[object, int] = {}
    for r in rows:
        count[r.get("block_index")] = count.get(r.get("block_index"), 0) + 1
    return [r for r in rows if r.get("rows_in_block") is None or count[r.get("block_index")] >= r["rows_in_block"]]


def read_blocks(path: str | os.PathLike, *, on_bad_line: str = "raise") -> list[dict]:
    """Full per-block records of a log directory (or of a ``blocks_full.jsonl`` path)."""
    return read_jsonl(_log_path(path, FULL_FILE), on_bad_line=on_bad_line)


def read_events(path: str | os.PathLike, *, on_bad_line: str = "raise") -> list[dict]:
    """Events of a log directory (or of an ``events.jsonl`` path)."""
    return read_jsonl(_log_path(path, EVENTS_FILE), on_bad_line=on_bad_line)


def read_diagnoses(path: str | os.PathLike, *, on_bad_line: str = "raise") -> list[dict]:
    """Diagnosis records of a log directory (or of a ``diagnoses.jsonl`` path)."""
    return read_jsonl(_log_path(path, DIAG_FILE), on_bad_line=on_bad_line)


def read_speed_trace(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """``(t_ns int64, omega_rad_s float64)`` of a log directory's speed trace; a torn last
    record (fewer than 16 bytes) is dropped."""
    p = _log_path(path, SPEED_FILE)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        return np.zeros(0, np.int64), np.zeros(0, np.float64)
    n = len(data) // SPEED_DTYPE.itemsize
    rec = np.frombuffer(data[: n * SPEED_DTYPE.itemsize], dtype=SPEED_DTYPE)
    return rec["t_ns"].astype(np.int64), rec["omega_rad_s"].astype(np.float64)


def _nan_array(v: object) -> np.ndarray:
    return np.array([np.nan if x is None else x for x in v], dtype=np.float64)


def _float(v: object) -> float:
    return float("nan") if v is None else float(v)


def block_from_json(d: dict) -> BlockResult:
    """Rebuild a :class:`BlockResult` from a ``blocks_full.jsonl`` record (nulls -> NaN)."""
    cyl_fields = {f.name for f in dataclasses.fields(CylinderResult)}
    cyls = []
    for c in d.get("cylinders", []):
        kw = {k: v for k, v in c.items() if k in cyl_fields}
        for k in ("form_factor", "duration_deg", "cf_heat", "imep_pa", "mfb50_deg_atdc",
                  "form_factor_stderr", "duration_deg_stderr", "cf_heat_stderr"):
            if k in kw:
                kw[k] = _float(kw[k])
        cyls.append(CylinderResult(**kw))
    blk_fields = {f.name for f in dataclasses.fields(BlockResult)}
    kw = {k: v for k, v in d.items() if k in blk_fields}
    kw["cylinders"] = cyls
    kw["crank_angle_deg"] = _nan_array(d["crank_angle_deg"])
    kw["omega_meas_rad_s"] = _nan_array(d["omega_meas_rad_s"])
    for k in ("omega_sim_rad_s", "residual_rad_s"):
        if d.get(k) is not None:
            kw[k] = _nan_array(d[k])
    for k in ("mean_speed_rpm", "residual_rms_rad_s", "fit_wall_time_s", "latency_s"):
        if k in kw:
            kw[k] = _float(kw[k])
    for k in ("pressure_meas_pa", "pressure_model_pa"):
        kw[k] = {int(c): _nan_array(v) for c, v in (d.get(k) or {}).items()}
    return BlockResult(**kw)


# --------------------------------------------------------------------------- parquet

_ROW_TYPES = {
    "block_index": "int64", "t_start_ns": "int64", "t_end_ns": "int64", "cycles_used": "int64",
    "mode": "string", "mean_speed_rpm": "float64", "residual_rms_rad_s": "float64",
    "compression_ratio": "float64", "iterations": "int64", "model_evaluations": "int64",
    "fit_wall_time_s": "float64", "latency_s": "float64", "warm_start": "bool_", "status": "string",
    "error": "string", "verdict": "string", "cylinder": "int64", "form_factor": "float64",
    "duration_deg": "float64", "cf_heat": "float64", "imep_pa": "float64", "mfb50_deg_atdc": "float64",
    "form_factor_stderr": "float64", "duration_deg_stderr": "float64", "cf_heat_stderr": "float64",
    "rows_in_block": "int64",
}


_DIAG_TYPES = {
    "diagnosis_index": "int64", "t_start_ns": "int64", "t_ns": "int64", "op_id": "int64",
    "mean_speed_rpm": "float64", "blocks_used": "int64", "first_block_index": "int64", "last_block_index": "int64",
    "cycles_used": "int64", "cranking_blocks": "int64", "motored_blocks": "int64", "wheel_learned": "bool_",
    "status": "string", "verdict": "string", "noise_rad_s": "float64", "residual_rms_base_rad_s": "float64",
    "model_evaluations": "int64", "wall_time_s": "float64", "latency_s": "float64", "error": "string",
    "finding_rank": "int64", "cause": "string", "score": "float64", "accepted": "bool_",
    "residual_rms_before_rad_s": "float64", "residual_rms_after_rad_s": "float64", "evidence": "string",
}


def _import_pyarrow():
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError as e:  # pragma: no cover - pyarrow comes with rerun-sdk
        raise HeadlessLogError("the headless log writes Parquet at close and needs pyarrow "
                               "(pip install pyarrow), or pass parquet=False") from e
    return pa, pq


def rows_to_table(rows: Sequence[dict], types: dict | None = None):
    """pyarrow Table of rows with the known columns typed (unknown ones inferred, else JSON text).

    Known float columns keep None as null; their NaN values arrive as null already (JSON log).
    ``types``: column -> pyarrow type name (default: the block rows' columns).
    """
    pa, _ = _import_pyarrow()
    _types = _ROW_TYPES if types is None else types
    names: list[str] = []
    for r in rows:
        for k in r:
            if k not in names:
                names.append(k)
    cols = {}
    for k in names:
        vals = [r.get(k) for r in rows]
        t = _types.get(k)
        if t is not None:
            if t == "float64":
                vals = [None if v is None else float(v) for v in vals]
            cols[k] = pa.array(vals, type=getattr(pa, t)())
        else:
            try:
                cols[k] = pa.array(vals)
            except (pa.ArrowInvalid, pa.ArrowTypeError):
                cols[k] = pa.array([None if v is None else json.dumps(v) for v in vals], type=pa.string())
    return pa.table(cols) if cols else pa.table({k: pa.array([], type=getattr(pa, t)()) for k, t in _types.items()})


def diagnosis_rows(records: Sequence[dict]) -> list[dict]:
    """Flat rows (as ``DiagnosisResult.to_rows()``) of ``diagnoses.jsonl`` records."""
    keys = {f.name for f in dataclasses.fields(DiagnosisResult)}
    out = []
    for r in records:
        kw = {k: v for k, v in r.items() if k in keys}
        for k in ("mean_speed_rpm", "noise_rad_s", "residual_rms_base_rad_s"):
            kw[k] = _float(kw.get(k))
        out.extend(DiagnosisResult(**kw).to_rows())
    return out


def summary_to_table(table: Sequence[dict]):
    pa, _ = _import_pyarrow()
    if not table:
        return pa.table({})
    cols = {}
    for k in table[0]:
        vals = [r.get(k) for r in table]
        if all(isinstance(v, int) and not isinstance(v, bool) for v in vals):
            cols[k] = pa.array(vals, type=pa.int64())
        else:
            cols[k] = pa.array([float(v) for v in vals], type=pa.float64())
    return pa.table(cols)


# --------------------------------------------------------------------------- the sink

class HeadlessLog(Sink):
    """Log sink for runs without a viewer: JSON lines per block, Parquet + text at close.

    Parameters
    ----------
    directory:
        created if missing. An existing log in it is refused unless ``if_exists`` is
        ``"overwrite"`` (its log files are removed) or ``"append"`` (new blocks follow the old
        ones; the tables at close cover both).
    fsync:
        ``fsync`` the JSON files after every block and event (default True). Without it a
        block is still handed to the kernel before ``log_block`` returns, which survives a
        process crash but not a power cut.
    full_json:
        also write ``blocks_full.jsonl`` (default True).
    speed_trace:
        write the raw speed trace to ``speed_trace.i8f8`` (default False: the recording
        already holds the raw edges).
    parquet:
        write ``blocks.parquet`` and ``summary.parquet`` at close (default True; needs pyarrow,
        checked at ``open()``).
    print_summary:
        print the summary text to ``stream`` (default ``sys.stdout``) at close.
    exists_hint:
        what the refusal of an existing log tells the user to do (default: the ``if_exists``
        values; a command line passes its flags, e.g. ``give --overwrite-log ...``).
    """

    def __init__(self, directory: str | os.PathLike, *, if_exists: str = "error", fsync: bool = True,
                 full_json: bool = True, speed_trace: bool = False, parquet: bool = True,
                 print_summary: bool = True, stream: IO[str] | None = None, exists_hint: str | None = None):
        super().__init__()
        if if_exists not in ("error", "overwrite", "append"):
            raise HeadlessLogError(f"if_exists must be 'error', 'overwrite' or 'append', got {if_exists!r}")
        self.directory = pathlib.Path(directory)
        self.if_exists = if_exists
        self.fsync = bool(fsync)
        self.full_json = bool(full_json)
        self.speed_trace = bool(speed_trace)
        self.parquet = bool(parquet)
        self.print_summary = bool(print_summary)
        self.stream = stream
        self.exists_hint = exists_hint or "pass if_exists='overwrite' or 'append', or use another directory"
        self._fds: dict[str, int] = {}
        self.blocks_written = 0
        self.diagnoses_written = 0
        self.summary_table: list[dict] | None = None


    def _do_open(self) -> None:
        if self.parquet:
            _import_pyarrow()
        d = self.directory
        if d.exists() and not d.is_dir():
            raise HeadlessLogError(f"{d} exists and is not a directory")
        d.mkdir(parents=True, exist_ok=True)
        present = [n for n in _LOG_FILES if (d / n).exists()]
        if present:
            if self.if_exists == "error":
                raise HeadlessLogError(f"{d} already holds a log ({', '.join(present)}); {self.exists_hint}")
            if self.if_exists == "overwrite":
                for n in present:
                    (d / n).unlink()
        names = [ROWS_FILE, EVENTS_FILE, DIAG_FILE] + ([FULL_FILE] if self.full_json else []) + ([SPEED_FILE] if self.speed_trace else [])
        try:
            for n in names:
                fd = os.open(d / n, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
                self._fds[n] = fd
                if n != SPEED_FILE:
                    self._end_torn_line(fd, d / n)
                else:
                    self._drop_torn_record(fd)
        except OSError:
            self._close_fds()
            raise

    @staticmethod
    def _end_torn_line(fd: int, path: pathlib.Path) -> None:
        """Appending after a crash: end a torn last line so new records start on their own."""
        size = os.fstat(fd).st_size
        if size:
            with open(path, "rb") as f:
                f.seek(size - 1)
                if f.read(1) != b"\n":
                    _write_all(fd, b"\n")

    @staticmethod
    def _drop_torn_record(fd: int) -> None:
        size = os.fstat(fd).st_size
        rem = size % SPEED_DTYPE.itemsize
        if rem:
            os.ftruncate(fd, size - rem)

    def _sync(self, *names: str) -> None:
        if self.fsync:
            for n in names:
                os.fsync(self._fds[n])

    def _do_log_block(self, block: BlockResult) -> None:
        rows = block.to_rows()
        n = len(rows)
        text = "".join(_dumps(dict(r, rows_in_block=n)) + "\n" for r in rows)
        _write_all(self._fds[ROWS_FILE], text.encode())
        self._sync(ROWS_FILE)
        if self.full_json:
            _write_all(self._fds[FULL_FILE], (_dumps(block.to_json()) + "\n").encode())
            self._sync(FULL_FILE)
        self.blocks_written += 1

    def _do_log_diagnosis(self, result: DiagnosisResult) -> None:
        _write_all(self._fds[DIAG_FILE], (_dumps(result.to_json()) + "\n").encode())
        self._sync(DIAG_FILE)
        self.diagnoses_written += 1

    def _do_log_event(self, kind: str, text: str, t_ns: int) -> None:
        _write_all(self._fds[EVENTS_FILE], (_dumps({"t_ns": t_ns, "kind": kind, "text": text}) + "\n").encode())
        self._sync(EVENTS_FILE)

    def _do_log_speed_trace(self, t_ns: np.ndarray, omega_rad_s: np.ndarray) -> None:
        if not self.speed_trace:
            return
        rec = np.empty(t_ns.shape[0], dtype=SPEED_DTYPE)
        rec["t_ns"] = t_ns
        rec["omega_rad_s"] = omega_rad_s
        _write_all(self._fds[SPEED_FILE], rec.tobytes())  # not fsync'd: high rate, the recording has it

    def _close_fds(self) -> None:
        for fd in self._fds.values():
            try:
                os.close(fd)
            except OSError:
                pass
        self._fds.clear()

    def _do_close(self, summary: dict | None) -> None:
        try:
            self._sync(*[n for n in self._fds if n != SPEED_FILE])
        finally:
            self._close_fds()
        rows = read_rows(self.directory, on_bad_line="skip")
        table = summarize_rows(rows)
        self.summary_table = table
        text = format_summary(table)
        d = self.directory
        if self.parquet:
            _, pq = _import_pyarrow()
            pq.write_table(rows_to_table(rows), d / ROWS_PARQUET)
            pq.write_table(summary_to_table(table), d / SUMMARY_PARQUET)
            diag = read_diagnoses(d, on_bad_line="skip")
            if diag:
                pq.write_table(rows_to_table(diagnosis_rows(diag), _DIAG_TYPES), d / DIAG_PARQUET)
        (d / SUMMARY_TXT).write_text(text)
        (d / SUMMARY_JSON).write_text(json.dumps(to_jsonable({"run": summary, "cylinders": table,
                                                              "blocks_logged_this_session": self.blocks_written,
                                                              "diagnoses_logged_this_session": self.diagnoses_written}),
                                                 indent=2, allow_nan=False) + "\n")
        if self.print_summary:
            print(text, end="", file=self.stream or sys.stdout, flush=True)
