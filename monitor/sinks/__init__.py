"""Result sinks: the rerun viewer/recording and the headless (JSON lines + Parquet) log.

``Sink`` is the interface (``open``, ``log_block``, ``log_event``, ``log_speed_trace``,
``log_diagnosis``, ``close``); ``MultiSink`` fans out to several. rerun-sdk is imported only when a
:class:`RerunSink` is opened, so the headless log works without it.
"""
from monitor.sinks.base import (BLOCK_STATUSES, EVENT_LEVELS, MultiSink, MultiSinkError, NullSink, Sink, SinkError,
                                SinkStateError, validate_block, validate_diagnosis, validate_event,
                                validate_speed_trace)
from monitor.sinks.headless import (HeadlessLog, HeadlessLogError, LogReadError, block_from_json, read_blocks,
                                    read_diagnoses, read_events, read_jsonl, read_rows, read_speed_trace, scan_jsonl)
from monitor.sinks.rerun_sink import RerunSink, RerunSinkError
from monitor.sinks.summary import format_summary, summarize_rows

__all__ = [
    "BLOCK_STATUSES", "EVENT_LEVELS", "Sink", "MultiSink", "NullSink", "SinkError", "SinkStateError", "MultiSinkError",
    "validate_block", "validate_event", "validate_speed_trace", "validate_diagnosis",
    "HeadlessLog", "HeadlessLogError", "LogReadError", "read_jsonl", "scan_jsonl", "read_rows", "read_blocks",
    "read_diagnoses", "read_events", "read_speed_trace", "block_from_json",
    "RerunSink", "RerunSinkError", "summarize_rows", "format_summary",
]
