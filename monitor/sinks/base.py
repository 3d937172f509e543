"""Sink interface: where identification results, events and the raw speed trace go.

A sink receives, from the identification worker or the replay driver:

* ``log_block(block)`` - one :class:`~monitor.results.BlockResult` per averaged block;
* ``log_event(kind, text, t_ns)`` - discrete events (warnings, worker failures, operating
  point changes) at bench time ``t_ns``;
* ``log_speed_trace(t_ns, omega_rad_s)`` - the raw per-tooth speed, in batches;
* ``log_diagnosis(result)`` - a :class:`~monitor.results.DiagnosisResult` of the node's
  periodic diagnosis (optional for subclasses: the default ignores it);
* ``open()`` before the first call and ``close(summary)`` after the last.

Every sink is a context manager (``with HeadlessLog(d) as log: ...``) and serialises its
calls with a lock, so several threads may share one. :class:`MultiSink` fans the calls out
to several sinks; input is validated once, up front, so a bad call reaches no sink and a
failing sink does not keep the others from their data.
"""
from __future__ import annotations

import math
import threading
from abc import ABC, abstractmethod
from collections.abc import Iterable

import numpy as np

from monitor.results import DIAGNOSIS_STATUSES, BlockResult, DiagnosisResult
from monitor.errors import MonitorError

#: Block states a worker may report (see ``BlockResult.status``).
BLOCK_STATUSES = ("ok", "failed", "skipped", "merged")

#: Event kinds with a defined meaning; other non-empty kinds are accepted and logged as info.
EVENT_LEVELS = {
    "warning": "WARN",
    "misfire": "WARN",
    "worker_failure": "ERROR",
    "diagnosis_failure": "ERROR",
    "error": "ERROR",
    "operating_point": "INFO",
    "info": "INFO",
    "debug": "DEBUG",
}


class SinkError(MonitorError):
    """A sink was given something it cannot log, or used out of order."""


class SinkStateError(SinkError):
    """A sink was used before ``open()`` or after ``close()``."""


class MultiSinkError(RuntimeError):
    """One or more sinks of a :class:`MultiSink` raised; the others got the call.

    ``errors`` is a list of ``(sink, exception)``.
    """

    def __init__(self, method: str, errors: list[tuple["Sink", BaseException]]):
        self.method = method
        self.errors = errors
        what = "; ".join(f"{type(s).__name__}: {type(e).__name__}: {e}" for s, e in errors)
        super().__init__(f"{len(errors)} sink(s) failed in {method}(): {what}")


# --------------------------------------------------------------------------- validation

def validate_block(block: object) -> BlockResult:
    """Check that ``block`` is a loggable :class:`BlockResult`; return it.

    Raises :class:`SinkError` naming the field and the reason: wrong type, unknown status,
    non-integer times, curves of different lengths or of more than one dimension.
    """
    if not isinstance(block, BlockResult):
        raise SinkError(f"log_block() needs a BlockResult, got {type(block).__name__}")
    if block.status not in BLOCK_STATUSES:
        raise SinkError(f"block {block.block_index}: status {block.status!r} is not one of {BLOCK_STATUSES}")
    for name in ("block_index", "t_start_ns", "t_end_ns"):
        v = getattr(block, name)
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
            raise SinkError(f"block {block.block_index}: {name} must be an integer, got {type(v).__name__}")
    if block.t_end_ns < block.t_start_ns:
        raise SinkError(f"block {block.block_index}: t_end_ns {block.t_end_ns} is before t_start_ns {block.t_start_ns}")
    angle = np.asarray(block.crank_angle_deg)
    if angle.ndim != 1:
        raise SinkError(f"block {block.block_index}: crank_angle_deg must be 1-D, got shape {angle.shape}")
    n = angle.shape[0]
    for name in ("omega_meas_rad_s", "omega_sim_rad_s", "residual_rad_s"):
        v = getattr(block, name)
        if v is None:
            continue
        a = np.asarray(v)
        if a.shape != (n,):
            raise SinkError(f"block {block.block_index}: {name} has shape {a.shape}, crank_angle_deg has ({n},)")
    for name in ("pressure_meas_pa", "pressure_model_pa"):
        for cyl, v in getattr(block, name).items():
            a = np.asarray(v)
            if a.ndim != 1 or a.size == 0:
                raise SinkError(f"block {block.block_index}: {name}[{cyl}] must be a non-empty 1-D array, got shape {a.shape}")
    for i, d in enumerate(block.diagnostics):
        if not isinstance(d, dict) or "cause" not in d:
            raise SinkError(f"block {block.block_index}: diagnostics[{i}] must be a dict with at least 'cause'")
    return block


def validate_diagnosis(result: object) -> DiagnosisResult:
    """Check that ``result`` is a loggable :class:`DiagnosisResult`; return it."""
    if not isinstance(result, DiagnosisResult):
        raise SinkError(f"log_diagnosis() needs a DiagnosisResult, got {type(result).__name__}")
    i = result.diagnosis_index
    if result.status not in DIAGNOSIS_STATUSES:
        raise SinkError(f"diagnosis {i}: status {result.status!r} is not one of {DIAGNOSIS_STATUSES}")
    for name in ("diagnosis_index", "t_start_ns", "t_ns", "op_id"):
        v = getattr(result, name)
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
            raise SinkError(f"diagnosis {i}: {name} must be an integer, got {type(v).__name__}")
    if result.t_ns < result.t_start_ns:
        raise SinkError(f"diagnosis {i}: t_ns {result.t_ns} is before t_start_ns {result.t_start_ns}")
    if result.status == "ok" and not isinstance(result.verdict, str):
        raise SinkError(f"diagnosis {i}: an ok diagnosis needs a verdict (str), got {result.verdict!r}")
    for k, f in enumerate(result.findings):
        if not isinstance(f, dict) or "cause" not in f:
            raise SinkError(f"diagnosis {i}: findings[{k}] must be a dict with at least 'cause'")
    return result


def validate_event(kind: object, text: object, t_ns: object) -> tuple[str, str, int]:
    """Check an event; return ``(kind, text, t_ns)`` with ``t_ns`` as a Python int."""
    if not isinstance(kind, str) or not kind.strip():
        raise SinkError(f"event kind must be a non-empty string, got {kind!r}")
    if not isinstance(text, str):
        raise SinkError(f"event text must be a string, got {type(text).__name__}")
    if isinstance(t_ns, bool) or not isinstance(t_ns, (int, np.integer)):
        raise SinkError(f"event t_ns must be integer nanoseconds, got {type(t_ns).__name__} {t_ns!r}")
    return kind, text, int(t_ns)


def validate_speed_trace(t_ns: object, omega_rad_s: object) -> tuple[np.ndarray, np.ndarray]:
    """Check a raw speed batch; return ``(int64 t_ns, float64 omega_rad_s)`` views/copies.

    Timestamps must be integers (float64 cannot hold bench nanoseconds exactly); both arrays
    1-D and of equal length. Non-finite speeds are allowed (a sink may drop them).
    """
    t = np.asarray(t_ns)
    w = np.asarray(omega_rad_s)
    if t.ndim != 1 or w.ndim != 1:
        raise SinkError(f"speed trace must be 1-D arrays, got shapes {t.shape} and {w.shape}")
    if t.shape != w.shape:
        raise SinkError(f"speed trace: t_ns has {t.shape[0]} samples, omega_rad_s has {w.shape[0]}")
    if t.size and not np.issubdtype(t.dtype, np.integer):
        raise SinkError(f"speed trace t_ns must be an integer array (ns), got dtype {t.dtype}")
    if w.size and not (np.issubdtype(w.dtype, np.floating) or np.issubdtype(w.dtype, np.integer)):
        raise SinkError(f"speed trace omega_rad_s must be numeric, got dtype {w.dtype}")
    return t.astype(np.int64, copy=False), w.astype(np.float64, copy=False)


def finite_or_none(x: object) -> float | None:
    """``float(x)`` when finite, else None (for JSON and the viewer)."""
    if x is None:
        return None
    try:
        f = float(x)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


# --------------------------------------------------------------------------- interface

class Sink(ABC):
    """Base class: lifecycle checks and a lock around the ``_do_*`` hooks.

    Subclasses implement ``_do_open``, ``_do_log_block``, ``_do_log_event``,
    ``_do_log_speed_trace`` and ``_do_close``; input reaching them is validated.
    """

    def __init__(self) -> None:
        self._lock = threading.RLock()
        self._state = "new"  # new -> open -> closed

    # lifecycle -----------------------------------------------------------
    @property
    def is_open(self) -> bool:
        return self._state == "open"

    def open(self) -> "Sink":
        with self._lock:
            if self._state == "open":
                return self
            if self._state == "closed":
                raise SinkStateError(f"{type(self).__name__} was closed; make a new one")
            self._do_open()
            self._state = "open"
            return self

    def close(self, summary: dict | None = None) -> None:
        """Finish the sink; ``summary`` (JSON-able) is stored/shown where the sink can.

        Closing twice is a no-op; closing a never-opened sink just marks it closed.
        """
        if summary is not None and not isinstance(summary, dict):
            raise SinkError(f"close() summary must be a dict or None, got {type(summary).__name__}")
        with self._lock:
            if self._state != "open":
                self._state = "closed"
                return
            try:
                self._do_close(summary)
            finally:
                self._state = "closed"

    def __enter__(self) -> "Sink":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close(None)

    def _check_open(self, what: str) -> None:
        if self._state != "open":
            raise SinkStateError(f"{type(self).__name__}.{what}() called while the sink is {self._state}; call open() first")

    # logging -------------------------------------------------------------
    def log_block(self, block: BlockResult) -> None:
        validate_block(block)
        with self._lock:
            self._check_open("log_block")
            self._do_log_block(block)

    def log_event(self, kind: str, text: str, t_ns: int) -> None:
        kind, text, t_ns = validate_event(kind, text, t_ns)
        with self._lock:
            self._check_open("log_event")
            self._do_log_event(kind, text, t_ns)

    def log_speed_trace(self, t_ns: np.ndarray, omega_rad_s: np.ndarray) -> None:
        t, w = validate_speed_trace(t_ns, omega_rad_s)
        with self._lock:
            self._check_open("log_speed_trace")
            if t.size:
                self._do_log_speed_trace(t, w)

    def log_diagnosis(self, result: DiagnosisResult) -> None:
        validate_diagnosis(result)
        with self._lock:
            self._check_open("log_diagnosis")
            self._do_log_diagnosis(result)

    def _do_log_diagnosis(self, result: DiagnosisResult) -> None:  # noqa: B027 - optional hook, not abstract
        """Default: sinks that do not know diagnoses ignore them."""

    # hooks ----------------------------------------------------------------
    @abstractmethod
    def _do_open(self) -> None: ...

    @abstractmethod
    def _do_log_block(self, block: BlockResult) -> None: ...

    @abstractmethod
    def _do_log_event(self, kind: str, text: str, t_ns: int) -> None: ...

    @abstractmethod
    def _do_log_speed_trace(self, t_ns: np.ndarray, omega_rad_s: np.ndarray) -> None: ...

    @abstractmethod
    def _do_close(self, summary: dict | None) -> None: ...


class NullSink(Sink):
    """Accepts and validates everything, keeps nothing (for runs without output)."""

    def _do_open(self) -> None:
        pass

    def _do_log_block(self, block: BlockResult) -> None:
        pass

    def _do_log_event(self, kind: str, text: str, t_ns: int) -> None:
        pass

    def _do_log_speed_trace(self, t_ns: np.ndarray, omega_rad_s: np.ndarray) -> None:
        pass

    def _do_close(self, summary: dict | None) -> None:
        pass


class MultiSink(Sink):
    """Fan every call out to several sinks.

    Input is validated once before any sink sees it. Each sink gets every call even when an
    earlier one raised; the failures are then raised together as :class:`MultiSinkError`.
    ``close`` closes all sinks. A sink that failed stays in the fan-out (a transient error,
    such as a full disk or a viewer that went away, should not silence it for good).
    """

    def __init__(self, sinks: Iterable[Sink]):
        super().__init__()
        self.sinks: list[Sink] = list(sinks)
        for s in self.sinks:
            if not isinstance(s, Sink):
                raise SinkError(f"MultiSink takes Sink instances, got {type(s).__name__}")
        if len({id(s) for s in self.sinks}) != len(self.sinks):
            raise SinkError("MultiSink got the same sink twice; it would log everything twice")

    def _fan(self, method: str, *args) -> None:
        errors = []
        for s in self.sinks:
            try:
                getattr(s, method)(*args)
            except Exception as e:  # noqa: BLE001 - collected and re-raised below
                errors.append((s, e))
        if errors:
            raise MultiSinkError(method, errors)

    def _do_open(self) -> None:
        errors = []
        opened = []
        for s in self.sinks:
            try:
                s.open()
                opened.append(s)
            except Exception as e:  # noqa: BLE001
                errors.append((s, e))
        if errors:
            for s in opened:  # all or nothing: do not leave viewers or files half set up
                try:
                    s.close(None)
                except Exception:  # noqa: BLE001
                    pass
            raise MultiSinkError("open", errors)

    def _do_log_block(self, block: BlockResult) -> None:
        self._fan("log_block", block)

    def _do_log_event(self, kind: str, text: str, t_ns: int) -> None:
        self._fan("log_event", kind, text, t_ns)

    def _do_log_speed_trace(self, t_ns: np.ndarray, omega_rad_s: np.ndarray) -> None:
        self._fan("log_speed_trace", t_ns, omega_rad_s)

    def _do_log_diagnosis(self, result: DiagnosisResult) -> None:
        self._fan("log_diagnosis", result)

    def _do_close(self, summary: dict | None) -> None:
        self._fan("close", summary)
