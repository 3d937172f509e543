"""Decoding and checking of the ``crank-monitor/1`` payloads (JSON messages of each topic)
into the event types; a payload that breaks its schema raises ``_SchemaViolation``."""
from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from monitor.engine.config import EngineConfig, EngineConfigError, engine_from_dict
from monitor.signal.types import EdgeBatch, OperatingPoint, PressureCycle
from replay.format import RecordingError, _default_tables

# --------------------------------------------------------------------------------------------
# reader: payload decoding


class _SchemaViolation(RecordingError):
    pass


def _reject_constant(name: str):
    raise ValueError(f"{name} is not valid JSON")


#: strict JSON: NaN / Infinity / -Infinity tokens are malformed (made once: json.loads(**kw) builds one per call)
_JSON = json.JSONDecoder(parse_constant=_reject_constant)


def _is_int(v: Any) -> bool:
    return type(v) is int


def _is_num(v: Any) -> bool:
    return (type(v) is int) or (type(v) is float and math.isfinite(v))


def _engine_from_payload(obj: Any, source: str) -> tuple[EngineConfig, list[str]]:
    """Merge an ``/engine/config`` payload on the project's default engine."""
    if not isinstance(obj, dict):
        raise _SchemaViolation(f"must be a JSON object of tables, got {type(obj).__name__}")
    base = {t: dict(v) for t, v in _default_tables().items()}
    notes: list[str] = []
    for tname, table in obj.items():
        if tname not in base:
            notes.append(f"unknown table {tname!r} ignored")
            continue
        if not isinstance(table, dict):
            raise _SchemaViolation(f"table {tname!r} must be a JSON object, got {type(table).__name__}")
        for key, value in table.items():
            if key not in base[tname]:
                notes.append(f"unknown key {tname}.{key} ignored")
                continue
            default = base[tname][key]
            if type(default) is int and type(value) is float and value.is_integer():
                value = int(value)  # JSON does not distinguish 4 from 4.0
            base[tname][key] = value
    try:
        return engine_from_dict(base, source=source), notes
    except EngineConfigError as exc:
        raise _SchemaViolation(f"invalid engine description: {exc}") from exc


def _decode_edges(obj: Any, log_time: int, timer_bits: int) -> EdgeBatch:
    if not isinstance(obj, dict):
        raise _SchemaViolation(f"must be a JSON object, got {type(obj).__name__}")
    counter = obj.get("counter")
    if not _is_int(counter) or not 0 <= counter < 65536:
        raise _SchemaViolation(f"counter must be an integer in 0..65535, got {counter!r}")
    ticks = obj.get("ticks")
    if type(ticks) is not list:
        raise _SchemaViolation(f"ticks must be an array of integers, got {type(ticks).__name__}")
    if ticks:
        if not set(map(type, ticks)) <= {int}:
            raise _SchemaViolation("ticks must hold integers only")
        limit = min(1 << timer_bits, 1 << 63)
        lo, hi = min(ticks), max(ticks)
        if lo < 0 or hi >= limit:
            raise _SchemaViolation(f"ticks must be raw {timer_bits}-bit timer values (0..{limit - 1}), "
                                   f"got range {lo}..{hi}")
    cam = obj.get("cam")
    if cam is not None:
        if type(cam) is not list or len(cam) != len(ticks):
            raise _SchemaViolation(f"cam must be an array with one 0/1 value per edge ({len(ticks)})")
        if cam and not (set(map(type, cam)) <= {int} and set(cam) <= {0, 1}):
            raise _SchemaViolation("cam values must be 0 or 1")
        cam = np.array(cam, dtype=np.int8)
    return EdgeBatch(counter=counter, ticks=np.array(ticks, dtype=np.int64), cam=cam, log_time_ns=log_time)


def _decode_can(obj: Any) -> tuple[int, bool, bytes]:
    if not isinstance(obj, dict):
        raise _SchemaViolation(f"must be a JSON object, got {type(obj).__name__}")
    cid, ext, hexdata = obj.get("id"), obj.get("extended"), obj.get("data")
    if type(ext) is not bool:
        raise _SchemaViolation(f"extended must be true or false, got {ext!r}")
    limit = 0x1FFFFFFF if ext else 0x7FF
    if not _is_int(cid) or not 0 <= cid <= limit:
        raise _SchemaViolation(f"id must be an integer in 0..{limit:#x}, got {cid!r}")
    if type(hexdata) is not str or len(hexdata) > 128:
        raise _SchemaViolation("data must be a hex string of at most 64 bytes")
    try:
        data = bytes.fromhex(hexdata)
    except ValueError as exc:
        raise _SchemaViolation(f"data is not a hex string ({exc})") from exc
    if len(data) * 2 != len(hexdata):
        raise _SchemaViolation("data hex string must have two digits per byte, no spaces")
    return cid, ext, data


def _decode_pressure(obj: Any, cylinder: int, log_time: int) -> PressureCycle:
    if not isinstance(obj, dict):
        raise _SchemaViolation(f"must be a JSON object, got {type(obj).__name__}")
    cycle, a0, step, p = obj.get("cycle"), obj.get("angle_start_deg"), obj.get("step_deg"), obj.get("pressure_pa")
    if not _is_int(cycle):
        raise _SchemaViolation(f"cycle must be an integer, got {cycle!r}")
    if not _is_num(a0):
        raise _SchemaViolation(f"angle_start_deg must be a finite number, got {a0!r}")
    if not _is_num(step) or not step > 0:
        raise _SchemaViolation(f"step_deg must be a finite number > 0, got {step!r}")
    if type(p) is not list or not all(map(_is_num, p)):
        raise _SchemaViolation("pressure_pa must be an array of finite numbers")
    return PressureCycle(cylinder=cylinder, cycle=cycle, angle_start_deg=float(a0), step_deg=float(step),
                         pressure_pa=np.array(p, dtype=float), log_time_ns=log_time)


def _decode_operating_point(obj: Any, log_time: int) -> OperatingPoint:
    if not isinstance(obj, dict):
        raise _SchemaViolation(f"must be a JSON object, got {type(obj).__name__}")
    for k, v in obj.items():
        if type(v) is float and not math.isfinite(v):
            raise _SchemaViolation(f"{k} must be finite, got {v!r}")
    try:
        return OperatingPoint.from_json(obj, log_time_ns=log_time)
    except (ValueError, TypeError) as exc:
        raise _SchemaViolation(str(exc)) from exc
