"""JSON schemas (MCAP schema encoding ``jsonschema``) of the ``crank-monitor/1`` topics.

They document each payload of docs/recording-format.md for other tools (Foxglove, mcap CLI).
The reader does not run a JSON-schema validator: it checks the same constraints by hand in
:mod:`replay.codecs` (faster, and with messages that say what is wrong).
"""
from __future__ import annotations

import json

from monitor.acquisition.events import OPERATING_POINT_TOPIC, TRUTH_TOPIC_PREFIX

PROFILE = "crank-monitor/1"
_DRAFT = "https://json-schema.org/draft/2020-12/schema"

TOPIC_ENGINE_CONFIG = "/engine/config"
TOPIC_OPERATING_POINT = OPERATING_POINT_TOPIC
TOPIC_EDGES = "/crank/edges"
TOPIC_CAN_FRAMES = "/can/frames"
TOPIC_PRESSURE_FMT = "/cylinder/{cylinder}/pressure"
TOPIC_TRUTH_PREFIX = TRUTH_TOPIC_PREFIX

_TABLES = ("engine", "valves", "masses", "inertia", "wheel", "sensor", "fuel", "walls", "friction", "model")
_num = {"type": "number"}

ENGINE_CONFIG = {
    "$schema": _DRAFT,
    "title": "crank-monitor engine description",
    "description": "Tables of the engine TOML as JSON; any key may be absent (the project default applies).",
    "type": "object",
    "properties": {t: {"type": "object"} for t in _TABLES},
}

OPERATING_POINT = {
    "$schema": _DRAFT,
    "title": "crank-monitor bench operating point",
    "type": "object",
    "properties": {
        "mode": {"enum": ["fired", "motored", "cranking"]},
        "speed_rpm": _num,
        "load_torque_nm": _num,
        "ignition_deg_btdc": _num,
        "lambda": _num,
        "intake_pressure_pa": _num,
        "intake_temperature_k": _num,
        "coolant_temperature_k": _num,
    },
}

CRANK_EDGES = {
    "$schema": _DRAFT,
    "title": "crank-monitor crank edge batch",
    "description": "Raw edge-timer values at successive falling tooth edges, oldest first.",
    "type": "object",
    "required": ["counter", "ticks"],
    "properties": {
        "counter": {"type": "integer", "minimum": 0, "maximum": 65535},
        "ticks": {"type": "array", "items": {"type": "integer", "minimum": 0}},
        "cam": {"type": "array", "items": {"enum": [0, 1]}},
    },
}

CAN_FRAME = {
    "$schema": _DRAFT,
    "title": "crank-monitor CAN frame",
    "type": "object",
    "required": ["id", "extended", "data"],
    "properties": {
        "id": {"type": "integer", "minimum": 0, "maximum": 0x1FFFFFFF},
        "extended": {"type": "boolean"},
        "data": {"type": "string", "pattern": "^([0-9a-fA-F]{2}){0,64}$"},
    },
}

PRESSURE_CYCLE = {
    "$schema": _DRAFT,
    "title": "crank-monitor cylinder pressure cycle",
    "type": "object",
    "required": ["cycle", "angle_start_deg", "step_deg", "pressure_pa"],
    "properties": {
        "cycle": {"type": "integer"},
        "angle_start_deg": _num,
        "step_deg": {"type": "number", "exclusiveMinimum": 0},
        "pressure_pa": {"type": "array", "items": _num},
    },
}

TRUTH = {
    "$schema": _DRAFT,
    "title": "crank-monitor synthetic ground truth",
    "description": "Whatever the generator knew; never used for identification or diagnosis.",
}

#: schema name -> schema, as registered by the writer
SCHEMAS: dict[str, dict] = {
    "crank_monitor.EngineConfig": ENGINE_CONFIG,
    "crank_monitor.OperatingPoint": OPERATING_POINT,
    "crank_monitor.CrankEdges": CRANK_EDGES,
    "crank_monitor.CanFrame": CAN_FRAME,
    "crank_monitor.PressureCycle": PRESSURE_CYCLE,
    "crank_monitor.Truth": TRUTH,
}


def schema_bytes(name: str) -> bytes:
    return json.dumps(SCHEMAS[name], separators=(",", ":")).encode("utf-8")
