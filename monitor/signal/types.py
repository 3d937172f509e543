"""Plain data types shared by acquisition, replay and the signal chain."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import EdgeInputError, SignalError


@dataclass(frozen=True)
class EdgeBatch:
    """Successive falling tooth edges as latched by the edge timer.

    ``ticks``: raw timer values (int64 array holding the unsigned ``sensor.timer_bits``-bit
    values, wrapping modulo 2**timer_bits), oldest first. ``counter``: 16-bit edge counter
    of the first edge (wraps at 65536); edge i has counter (counter + i) % 65536.
    ``cam``: cam-sensor level (0/1) per edge, or None when the engine has no cam sensor.
    ``log_time_ns``: bench time of the batch (acquisition clock), for bookkeeping only.
    """

    counter: int
    ticks: np.ndarray
    cam: np.ndarray | None = None
    log_time_ns: int = 0

    def __post_init__(self) -> None:
        t = np.asarray(self.ticks, dtype=np.int64)
        object.__setattr__(self, "ticks", t)
        if t.ndim != 1:
            raise EdgeInputError(f"EdgeBatch.ticks must be 1-D, got shape {t.shape}")
        if not 0 <= int(self.counter) < 65536:
            raise EdgeInputError(f"EdgeBatch.counter must be in 0..65535, got {self.counter}")
        if self.cam is not None:
            c = np.asarray(self.cam, dtype=np.int8)
            if c.shape != t.shape:
                raise EdgeInputError(f"EdgeBatch.cam has {c.size} values for {t.size} edges")
            if c.size and (c.min() < 0 or c.max() > 1):
                raise EdgeInputError("EdgeBatch.cam values must be 0 or 1")
            object.__setattr__(self, "cam", c)

    def __len__(self) -> int:
        return int(self.ticks.size)


@dataclass(frozen=True)
class OperatingPoint:
    """A bench set point (``/bench/operating_point``); None = unknown."""

    mode: str = "fired"  # "fired" | "motored" | "cranking"
    speed_rpm: float | None = None
    load_torque_nm: float | None = None
    ignition_deg_btdc: float | None = None
    lambda_: float | None = None
    intake_pressure_pa: float | None = None
    intake_temperature_k: float | None = None
    coolant_temperature_k: float | None = None
    log_time_ns: int = 0
    extra: dict = field(default_factory=dict)

    MODES = ("fired", "motored", "cranking")

    def __post_init__(self) -> None:
        if self.mode not in self.MODES:
            raise SignalError(f"operating point mode must be one of {self.MODES}, got {self.mode!r}")

    @classmethod
    def from_json(cls, obj: dict, log_time_ns: int = 0) -> "OperatingPoint":
        if not isinstance(obj, dict):
            raise SignalError(f"operating point must be a JSON object, got {type(obj).__name__}")
        known = {"mode", "speed_rpm", "load_torque_nm", "ignition_deg_btdc", "lambda", "intake_pressure_pa",
                 "intake_temperature_k", "coolant_temperature_k"}
        kw = {}
        for k in known - {"mode", "lambda"}:
            if k in obj and obj[k] is not None:
                v = obj[k]
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    raise SignalError(f"operating point {k} must be a number, got {v!r}")
                kw[k] = float(v)
        if "lambda" in obj and obj["lambda"] is not None:
            v = obj["lambda"]
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise SignalError(f"operating point lambda must be a number, got {v!r}")
            kw["lambda_"] = float(v)
        return cls(mode=obj.get("mode", "fired"), log_time_ns=log_time_ns,
                   extra={k: v for k, v in obj.items() if k not in known}, **kw)

    def to_json(self) -> dict:
        out: dict = {"mode": self.mode}
        for k in ("speed_rpm", "load_torque_nm", "ignition_deg_btdc", "intake_pressure_pa",
                  "intake_temperature_k", "coolant_temperature_k"):
            v = getattr(self, k)
            if v is not None:
                out[k] = v
        if self.lambda_ is not None:
            out["lambda"] = self.lambda_
        return out


@dataclass(frozen=True)
class PressureCycle:
    """One cycle of in-cylinder pressure of one cylinder (``/cylinder/<k>/pressure``)."""

    cylinder: int
    cycle: int
    angle_start_deg: float
    step_deg: float
    pressure_pa: np.ndarray
    log_time_ns: int = 0


@dataclass(frozen=True)
class DataLoss:
    """Recording data lost at this point of the stream (a corrupt chunk or record, an
    operating-point message that could not be read): whatever it held, an operating-point
    change among it, is unknown. ``reason``: the reader's problem; ``log_time_ns`` where known."""

    reason: str
    log_time_ns: int | None = None
