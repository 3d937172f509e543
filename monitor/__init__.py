"""crank-monitor: combustion diagnostics from crank-tooth timestamps.

The functions a user needs, imported on first use (``import monitor`` stays light):

* :func:`identify` (``monitor.analysis.analyze_recording``): compression ratio from cranking,
  per-cylinder Wiebe form factor, duration and heat-transfer factor from the crank speed (or the
  pressure channel); an :class:`~monitor.analysis.AnalysisResult` (``to_dict()``,
  ``cylinder_rows()``);
* :func:`diagnose` (``monitor.diagnose.run.diagnose_recording``): what the model gets wrong,
  named, extended and measured (a dict: ``verdict``, ``findings``);
* :func:`open_recording` (``replay.reader.read_recording``): a recording's events, engine and
  problems;
* :func:`load_engine` (``monitor.engine.config.load_engine``): an engine file (default: the
  shipped reference engine); :func:`simulate_engine` with :class:`CycleInputs`: one operating
  point, cylinder pressures and crank speed.

Example (``tests/test_api.py`` runs the README's copy of it)::

    import monitor

    res = monitor.identify("recordings/m202_2000rpm_part.mcap")
    print(res.compression_ratio)
    for row in res.cylinder_rows():
        print(row["cylinder"], row["form_factor"], row["mfb50_deg_atdc"])
"""
from __future__ import annotations

import importlib

__version__ = "0.1.0"

_API = {
    "identify": ("monitor.analysis", "analyze_recording"),
    "diagnose": ("monitor.diagnose.run", "diagnose_recording"),
    "open_recording": ("replay.reader", "read_recording"),
    "load_engine": ("monitor.engine.config", "load_engine"),
    "simulate_engine": ("monitor.simulation", "simulate_engine"),
    "CycleInputs": ("monitor.engine.cylinder", "CycleInputs"),
    "MonitorError": ("monitor.errors", "MonitorError"),
}
__all__ = ["__version__", *_API]


def __getattr__(name: str):
    try:
        module, attr = _API[name]
    except KeyError:
        raise AttributeError(f"module 'monitor' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_API))
