"""Batch re-analysis of archived recordings, sequentially or on a Dask cluster (issue 8).

Each recording gets the same analysis as the single-file commands:
:func:`monitor.analysis.analyze_recording` (identification from the crank speed, shaped by
:func:`monitor.results.summary_json`) and, unless switched off, the diagnosis
``monitor.diagnose.run.diagnose_recording`` (imported lazily in the worker; when it cannot be
imported the record says so and the batch goes on). Identification and diagnosis of one
recording are two independent tasks, so a cluster balances the long diagnoses against the
short fits.

Outputs in ``out_dir``:

* ``records/<stem>-<hash of path>.json``: one JSON per recording (status, error, content key,
  identification summary, diagnosis, timing), written atomically as soon as both parts of that
  recording are done, so an interrupted batch keeps what it finished;
* ``results.parquet``: one row per recording, fired segment and cylinder (:data:`SCHEMA`); a
  recording that failed has one error row, one without a fitted fired segment one ``no_fit`` row;
* ``plots/*.png``: parameters vs speed, parameters vs load, verdict counts (matplotlib Agg);
* ``batch.json``: what this run did (:class:`BatchReport`).

Resumable: a recording is skipped when its JSON exists, was written with the same options and
code version, is not older than the recording (mtime) and holds the recording's current content
key (SHA-256 of the file bytes; catches a file replaced by one with an older mtime). Records
that failed because a worker was lost are retried; analysis errors are kept unless
``retry_failed``.

Cluster rules: workers are spawned (never forked: numba + GNU OpenMP), single-threaded, and a
:class:`BatchWorkerPlugin` sets ``NUMBA_CACHE_DIR`` before the project is imported and warms each
worker once (numba caches loaded, gas-property tables built) by analysing a tiny synthetic
recording, so no task pays for that. A local cluster listens on 127.0.0.1 only (scheduler,
workers, nannies, dashboard on a random loopback port).
"""
from __future__ import annotations

import asyncio
import dataclasses
import functools
import glob
import hashlib
import importlib
import importlib.util
import json
import math
import os
import socket
import sys
import tempfile
import time
import traceback
import uuid
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from .errors import MonitorError, import_extra

__all__ = [
    "BatchError", "BatchInputError", "BatchOptions", "BatchReport", "BatchWorkerPlugin", "COLUMNS",
    "DEFAULT_DIAGNOSE_TARGET", "RECORD_SCHEMA", "TIMING_COLUMNS", "content_key", "diagnose_task",
    "expand_inputs", "identify_task", "parse_scheduler", "read_table", "record_path", "rows_from_record",
    "run_batch", "summary_plots", "synthetic_recording", "worker_state", "write_table",
]

RECORD_SCHEMA = "crank-monitor/batch-record/1"
DEFAULT_DIAGNOSE_TARGET = "monitor.diagnose.run:diagnose_recording"
TABLE_NAME = "results.parquet"
_GLOB_CHARS = set("*?[")


class BatchError(MonitorError):
    """The batch itself could not run (cluster unreachable, output not writable)."""


class BatchInputError(MonitorError):
    """Bad batch input: a path or pattern that names no recording, a bad scheduler address, ..."""


# ------------------------------------------------------------------------------------------------
# inputs


def expand_inputs(items: Iterable[str | os.PathLike]) -> list[Path]:
    """Recordings named by paths, directories (every ``*.mcap`` below) and glob patterns
    (``**`` recursive), resolved, de-duplicated, in the order given (each pattern sorted).

    Raises :class:`BatchInputError` for an item that names no file, so a typo does not silently
    shrink the batch.
    """
    out: list[Path] = []
    seen: set[Path] = set()

    def add(p: Path) -> None:
        r = p.resolve()
        if r not in seen:
            seen.add(r)
            out.append(r)

    items = list(items)
    if not items:
        raise BatchInputError("no recordings given (need at least one path, directory or glob pattern)")
    for item in items:
        s = os.fspath(item)
        if not s:
            raise BatchInputError("empty path in the recording list")
        p = Path(s)
        if _GLOB_CHARS & set(s) and not p.exists():
            hits = sorted(glob.glob(s, recursive=True))
            files = []
            for h in hits:
                hp = Path(h)
                if hp.is_dir():
                    files.extend(sorted(hp.rglob("*.mcap")))
                elif hp.is_file():
                    files.append(hp)
            if not files:
                raise BatchInputError(f"pattern {s!r} matches no recording")
            for f in files:
                add(f)
        elif p.is_dir():
            files = sorted(f for f in p.rglob("*.mcap") if f.is_file())
            if not files:
                raise BatchInputError(f"directory {s!r} holds no *.mcap recording")
            for f in files:
                add(f)
        elif p.is_file():
            add(p)
        elif p.exists():
            raise BatchInputError(f"{s!r} is neither a file nor a directory")
        else:
            raise BatchInputError(f"no such recording: {s!r}")
    return out


def parse_scheduler(spec: str | None) -> str:
    """``"sequential"`` (in this process, no Dask), ``"local"`` (a LocalCluster on 127.0.0.1) or a
    ``tcp://HOST:PORT`` scheduler address. None: ``DASK_SCHEDULER_ADDRESS`` if set, else local."""
    if spec is None:
        spec = os.environ.get("DASK_SCHEDULER_ADDRESS") or "local"
    s = str(spec).strip()
    if s in ("local", "sequential"):
        return s
    if s.startswith("tcp://"):
        hostport = s[len("tcp://"):]
        host, sep, port = hostport.rpartition(":")
        if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise BatchInputError(f"scheduler address must be tcp://HOST:PORT with a port in 1..65535, got {s!r}")
        return s
    raise BatchInputError(f"scheduler must be 'local', 'sequential' or tcp://HOST:PORT, got {s!r}")


def content_key(path: str | os.PathLike, *, chunk_bytes: int = 1 << 20) -> str:
    """``sha256:<hex>`` of the file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while True:
            b = f.read(chunk_bytes)
            if not b:
                break
            h.update(b)
    return "sha256:" + h.hexdigest()


def record_path(out_dir: str | os.PathLike, recording: str | os.PathLike) -> Path:
    """Where the per-recording JSON of ``recording`` goes (name + hash of the absolute path,
    so equal file names in different folders do not collide)."""
    r = Path(recording).resolve()
    tag = hashlib.sha1(str(r).encode("utf-8")).hexdigest()[:12]
    return Path(out_dir) / "records" / f"{r.stem}-{tag}.json"


def _code_version() -> str:
    try:
        from importlib.metadata import version

        return version("crank-monitor")
    except Exception:  # noqa: BLE001 - not installed as a distribution: still usable
        return "unknown"


@dataclass(frozen=True)
class BatchOptions:
    """What each recording gets. ``diagnose_target``: ``"module:function"`` of the diagnosis
    (called with the recording path, must return a dict with ``findings`` and ``verdict``)."""

    diagnose: bool = True
    diagnose_target: str = DEFAULT_DIAGNOSE_TARGET
    source: str = "speed"
    cycles_per_block: int = 20

    def __post_init__(self) -> None:
        if isinstance(self.cycles_per_block, bool) or not isinstance(self.cycles_per_block, int) \
                or not 1 <= self.cycles_per_block <= 1000:
            raise BatchInputError(f"cycles_per_block must be an integer in 1..1000, got {self.cycles_per_block!r}")
        if self.source != "speed":
            raise BatchInputError(f"the batch identifies from the crank speed only (source 'speed'), got {self.source!r}")
        mod, sep, fn = self.diagnose_target.partition(":")
        if not sep or not mod or not fn:
            raise BatchInputError(f"diagnose_target must be 'module:function', got {self.diagnose_target!r}")

    def fingerprint(self) -> dict:
        """What a stored record must match to be reused."""
        return {"source": self.source, "diagnose": self.diagnose, "cycles_per_block": self.cycles_per_block,
                "diagnose_target": self.diagnose_target if self.diagnose else None, "version": _code_version()}


# ------------------------------------------------------------------------------------------------
# tasks (run on workers; never raise for a bad recording)

_WORKER_STATE: dict[str, Any] = {"tasks": 0, "identify_tasks": 0, "diagnose_tasks": 0, "warmups": 0,
                                 "warmup_s": None, "warmup_error": None, "numba_cache_dir": None,
                                 "monitor_imported_before_setup": None}


def worker_state() -> dict:
    """This process's batch counters (tasks run, warm-ups done) and the gas-table cache figures."""
    st = dict(_WORKER_STATE)
    st["pid"] = os.getpid()
    st["numba_cache_dir_env"] = os.environ.get("NUMBA_CACHE_DIR")
    try:  # how this process's Dask starts worker processes (must be spawn, never fork)
        import dask

        st["multiprocessing_method"] = dask.config.get("distributed.worker.multiprocessing-method", None)
    except Exception:  # noqa: BLE001 - no dask: the sequential path
        st["multiprocessing_method"] = None
    st["spawned"] = _spawned()
    try:
        from monitor.engine import properties

        ci = properties._build_cached.cache_info()
        st["gas_tables"] = {"hits": ci.hits, "misses": ci.misses, "size": ci.currsize}
    except Exception:  # noqa: BLE001 - informational
        st["gas_tables"] = None
    return st


def _spawned() -> bool | None:
    """True if this process was started by multiprocessing's spawn method (its command line is
    ``spawn_main``), False if not, None where /proc is unavailable."""
    try:
        with open("/proc/self/cmdline", "rb") as f:
            return b"spawn_main" in f.read()
    except OSError:
        return None


def _worker_id() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _jsonable(o: Any) -> Any:
    """Plain JSON values: numpy to Python, NaN/inf to None, private ``_`` keys dropped."""
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items() if not str(k).startswith("_")}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if hasattr(o, "tolist") and not isinstance(o, (str, bytes)):
        return _jsonable(o.tolist())
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, (str, int, float, bool)) or o is None:
        return o
    if isinstance(o, os.PathLike):
        return os.fspath(o)
    return str(o)


def _error(exc: BaseException) -> dict:
    return {"type": type(exc).__name__, "message": str(exc) or repr(exc),
            "traceback": "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))[-8000:]}


def identify_task(path: str, cycles_per_block: int = 20) -> dict:
    """Identification of one recording: ``{"status", "content_key", "size", "mtime_ns",
    "summary" | "error", "wall_s", "worker"}``. Errors of the analysis are returned, not raised."""
    _WORKER_STATE["tasks"] += 1
    _WORKER_STATE["identify_tasks"] += 1
    t0 = time.perf_counter()
    out: dict[str, Any] = {"worker": _worker_id()}
    try:
        st = os.stat(path)
        out["size"], out["mtime_ns"] = st.st_size, st.st_mtime_ns
        out["content_key"] = content_key(path)
        from monitor.analysis import NothingIdentifiable, analyze_recording
        from monitor.results import summary_json

        try:
            res = analyze_recording(path, source="speed", cycles_per_block=cycles_per_block)
        except NothingIdentifiable as exc:  # valid, but nothing to fit: say why
            out["status"] = "no_fit"
            out["error"] = _error(exc)
            out["wall_s"] = time.perf_counter() - t0
            return out
        summ = _jsonable(summary_json(res))
        out["summary"] = summ
        out["source_hash"] = _source_hash()
        fitted = any("speed" in f for f in summ.get("segments_fired", []))
        out["status"] = "ok" if fitted else "no_fit"
    except Exception as exc:  # noqa: BLE001 - a bad recording is a result, not a crash
        out["status"] = "error"
        out["error"] = _error(exc)
    out["wall_s"] = time.perf_counter() - t0
    return out


def _resolve(target: str) -> Callable:
    mod, _, fn = target.partition(":")
    return getattr(importlib.import_module(mod), fn)


def diagnose_task(path: str, target: str = DEFAULT_DIAGNOSE_TARGET) -> dict:
    """Diagnosis of one recording: ``{"status": "ok"|"unavailable"|"error", "verdict",
    "findings", ...}``; an import failure of ``target`` gives ``unavailable`` with the reason."""
    _WORKER_STATE["tasks"] += 1
    _WORKER_STATE["diagnose_tasks"] += 1
    t0 = time.perf_counter()
    out: dict[str, Any] = {"worker": _worker_id(), "target": target}
    try:
        fn = _resolve(target)
    except (ImportError, AttributeError) as exc:
        out.update(status="unavailable", note=f"diagnosis not available ({target}): {type(exc).__name__}: {exc}",
                   wall_s=time.perf_counter() - t0)
        return out
    try:
        res = fn(path)
        if not isinstance(res, dict) or not isinstance(res.get("findings"), list) \
                or not isinstance(res.get("verdict"), str):
            raise TypeError(f"{target} returned {type(res).__name__}, expected a dict with a list 'findings' "
                            "and a str 'verdict'")
        d = _jsonable(res)
        out.update(status="ok", verdict=d["verdict"], findings=d["findings"],
                   result={k: v for k, v in d.items() if k not in ("findings", "verdict")})
    except Exception as exc:  # noqa: BLE001
        out.update(status="error", error=_error(exc))
    out["wall_s"] = time.perf_counter() - t0
    return out


# ------------------------------------------------------------------------------------------------
# a tiny synthetic recording (warm-up, tests, benchmark)


def synthetic_recording(path: str | os.PathLike, *, speed_rpm: float = 3000.0,
                        load_torque_nm: float | str | None = "model",
                        ignition_deg_btdc: float = 35.0, lambda_: float = 1.0, cylinders: int | None = None,
                        n_cycles: float = 22.0, jitter_s: float = 5e-9, seed: int = 1,
                        parameters: Sequence[tuple[float, float, float]] | None = None, cfg=None) -> dict:
    """Write a fired recording whose crank speed is the project's own model (``EngineModel``) at
    this operating point, measured as edges of the 80 MHz timer with ``jitter_s`` noise.

    ``cylinders``: use a 1..4-cylinder variant of the engine (first cylinders, their TDCs) to make
    the fit cheap. ``parameters``: per-cylinder (m, duration_deg, cf_heat); default the start
    values of the speed fit (Bonatesta/Lindstrom correlations, CF 1). Returns the truth
    ``{"parameters": [...], "speed_rpm": ..., "load_torque_nm": ...}`` (not written to the file).
    ``load_torque_nm``: the measured mean load torque the recording reports: ``"model"`` (the
    torque that balances the model's cycle, what a dynamometer would measure on this engine),
    None (not measured) or a number (as given: a torque the trace does not have pulls the
    speed fit, which uses it).
    """
    import numpy as np

    from monitor.bench.edges import PeriodicSpeed, synthesize_edges
    from monitor.engine.config import load_engine
    from monitor.engine.cylinder import CycleInputs
    from monitor.identify.pressure import fired_start_values
    from monitor.model import EngineModel
    from monitor.signal.types import OperatingPoint
    from replay.writer import RecordingWriter

    cfg = cfg or load_engine()
    if cylinders is not None:
        n = int(cylinders)
        if not 1 <= n <= cfg.engine.cylinders:
            raise BatchInputError(f"cylinders must be in 1..{cfg.engine.cylinders}, got {cylinders!r}")
        tdc = tuple(cfg.engine.firing_tdc_deg[:n])
        order = tuple(k + 1 for k in sorted(range(n), key=lambda k: tdc[k]))
        cfg = cfg.replace(engine={"cylinders": n, "firing_tdc_deg": tdc, "firing_order": order})
    op = CycleInputs(speed_rpm=float(speed_rpm), ignition_deg_btdc=float(ignition_deg_btdc), lambda_=float(lambda_))
    if parameters is None:
        m0, d0 = fired_start_values(cfg, op)
        parameters = [(m0, d0, 1.0)] * cfg.engine.cylinders
    crank = EngineModel(cfg, op).omega(list(parameters), return_all=True)
    omega = np.asarray(crank.omega_rad_s)
    if isinstance(load_torque_nm, str):
        if load_torque_nm != "model":
            raise BatchInputError(f"load_torque_nm must be 'model', None or a number, got {load_torque_nm!r}")
        load_torque_nm = float(crank.load_torque_nm)
    syn = synthesize_edges(cfg, PeriodicSpeed(omega), n_cycles=n_cycles, jitter_s=jitter_s, seed=seed)
    with RecordingWriter(path) as w:
        w.write_engine_config(cfg, 0)
        w.write_operating_point(OperatingPoint(mode="fired", speed_rpm=float(speed_rpm), load_torque_nm=load_torque_nm,
                                               ignition_deg_btdc=float(ignition_deg_btdc), lambda_=float(lambda_)), 0)
        for b in syn.batches:
            w.write_edges(b)
    return {"parameters": [tuple(map(float, p)) for p in parameters], "speed_rpm": float(speed_rpm),
            "cylinders": cfg.engine.cylinders, "load_torque_nm": load_torque_nm}


# ------------------------------------------------------------------------------------------------
# worker plugin

try:  # a real WorkerPlugin subclass, so Client.register_plugin knows where it goes
    from distributed.diagnostics.plugin import WorkerPlugin as _WorkerPluginBase
except ImportError:  # pragma: no cover - the sequential path works without dask
    _WorkerPluginBase = object

@functools.lru_cache(maxsize=1)
def _source_hash() -> str:
    """SHA-1 (12 hex) of the project's Python sources (``monitor``, ``replay``) as this process sees them."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha1()
    for sub in ("monitor", "replay"):
        for p in sorted((root / sub).rglob("*.py")):
            h.update(p.read_bytes())
    return h.hexdigest()[:12]


def _default_numba_cache_dir() -> str:
    return os.path.join(tempfile.gettempdir(), f"crank-monitor-numba-{_source_hash()}")


def _warm_up(work_dir: str) -> float:
    """Load the numba kernels and build the default gas tables by analysing one tiny recording."""
    t0 = time.perf_counter()
    from monitor.analysis import analyze_recording
    from monitor.engine.config import load_engine
    from monitor.engine.properties import build_gas_tables

    cfg = load_engine()
    build_gas_tables(cfg.fuel, 1.0)
    os.makedirs(work_dir, exist_ok=True)
    p = os.path.join(work_dir, f"warmup-{os.getpid()}.mcap")
    try:
        synthetic_recording(p, cylinders=1, n_cycles=21.0, cfg=cfg)
        analyze_recording(p)
    finally:
        try:
            os.remove(p)
        except OSError:
            pass
    return time.perf_counter() - t0


class BatchWorkerPlugin(_WorkerPluginBase):
    """Per-worker set-up, once per worker process (Dask ``WorkerPlugin`` protocol).

    ``setup``: sets ``NUMBA_CACHE_DIR`` unless the worker's environment has one (the value given,
    else ``<tmp>/crank-monitor-numba-<source hash>``, keyed on the sources because numba's cache
    does not notice a changed callee in another module), then, in a thread so the worker's event
    loop keeps answering heartbeats, warms the worker up (:func:`_warm_up`). A failed warm-up is
    recorded in :func:`worker_state`, not raised: the tasks then pay for it themselves.
    """

    idempotent = True
    name = "crank-monitor-batch"

    def __init__(self, numba_cache_dir: str | None = None, warm_up: bool = True):
        self.numba_cache_dir = numba_cache_dir
        self.warm_up = warm_up

    async def setup(self, worker) -> None:
        _WORKER_STATE["monitor_imported_before_setup"] = "monitor.analysis" in sys.modules
        if not os.environ.get("NUMBA_CACHE_DIR"):
            os.environ["NUMBA_CACHE_DIR"] = self.numba_cache_dir or _default_numba_cache_dir()
        if "numba" in sys.modules:
            import numba

            if not numba.config.CACHE_DIR:
                numba.config.CACHE_DIR = os.environ["NUMBA_CACHE_DIR"]
        _WORKER_STATE["numba_cache_dir"] = os.environ["NUMBA_CACHE_DIR"]
        if not self.warm_up or _WORKER_STATE["warmups"]:
            return
        work = os.path.join(getattr(worker, "local_directory", None) or tempfile.gettempdir(), "crank-batch")
        try:
            _WORKER_STATE["warmup_s"] = await asyncio.get_running_loop().run_in_executor(None, _warm_up, work)
        except Exception as exc:  # noqa: BLE001
            _WORKER_STATE["warmup_error"] = f"{type(exc).__name__}: {exc}"
        _WORKER_STATE["warmups"] += 1

    def teardown(self, worker) -> None:
        pass

    def transition(self, key, start, finish, **kwargs) -> None:
        pass


# ------------------------------------------------------------------------------------------------
# records and table


def _read_record(p: Path) -> dict | None:
    try:
        d = json.loads(p.read_text())
    except (OSError, ValueError):
        return None
    return d if isinstance(d, dict) and d.get("schema") == RECORD_SCHEMA else None


def _write_json_atomic(p: Path, obj: Any) -> None:
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(f".{p.name}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        tmp.write_text(json.dumps(obj, indent=1, allow_nan=False))
        os.replace(tmp, p)
    finally:
        if tmp.exists():
            tmp.unlink()


def _diagnosis_importable(target: str) -> bool:
    mod = target.partition(":")[0]
    try:
        return importlib.util.find_spec(mod) is not None
    except (ImportError, ValueError):
        return False


def _up_to_date(rec_file: Path, recording: Path, options: BatchOptions, retry_failed: bool) -> tuple[dict | None, str]:
    """The stored record if it can be reused, else None, and why."""
    if not rec_file.exists():
        return None, "new"
    d = _read_record(rec_file)
    if d is None:
        return None, "record unreadable"
    if d.get("options") != options.fingerprint():
        return None, "options or code version changed"
    if d.get("retry"):
        return None, "worker lost last time"
    if d.get("status") == "error" and retry_failed:
        return None, "retry failed"
    diag = d.get("diagnosis") or {}
    if options.diagnose and diag.get("status") == "unavailable" and _diagnosis_importable(options.diagnose_target):
        return None, "diagnosis now available"
    try:
        if rec_file.stat().st_mtime_ns < recording.stat().st_mtime_ns:
            return None, "recording newer than its result"
        key = content_key(recording)
    except OSError as exc:
        return None, f"cannot read: {exc}"
    if key != d.get("content_key"):
        return None, "content changed"
    return d, "up to date"


def _assemble(recording: Path, options: BatchOptions, ident: dict, diag: dict | None) -> dict:
    rec = {"schema": RECORD_SCHEMA, "recording": str(recording), "options": options.fingerprint(),
           "status": ident.get("status", "error"), "content_key": ident.get("content_key"),
           "size": ident.get("size"), "mtime_ns": ident.get("mtime_ns"),
           "source_hash": ident.get("source_hash"), "summary": ident.get("summary"), "error": ident.get("error"),
           "diagnosis": diag if diag is not None else {"status": "skipped", "note": "--no-diagnose"},
           "timing": {"identify_wall_s": ident.get("wall_s"),
                      "diagnose_wall_s": diag.get("wall_s") if diag else None,
                      "identify_worker": ident.get("worker"),
                      "diagnose_worker": diag.get("worker") if diag else None}}
    if ident.get("retry") or (diag or {}).get("retry"):
        rec["retry"] = True
    return rec


def _lost(exc: BaseException, part: str) -> dict:
    """A task that did not return (worker died, cancelled): an error that is retried next run."""
    return {"status": "error", "error": _error(exc) | {"message": f"{part} task lost: {type(exc).__name__}: {exc}"},
            "retry": True, "wall_s": None, "worker": None}


# (name, arrow type) of the table; rows_from_record fills exactly these
COLUMNS: tuple[tuple[str, str], ...] = (
    ("recording", "string"), ("status", "string"), ("error_type", "string"), ("error", "string"),
    ("content_key", "string"), ("segment", "int32"), ("cylinder", "int32"),
    ("speed_rpm", "float64"), ("load_torque_nm", "float64"), ("ignition_deg_btdc", "float64"),
    ("lambda", "float64"), ("intake_pressure_pa", "float64"), ("mean_speed_rpm", "float64"), ("cycles", "int32"),
    ("form_factor", "float64"), ("form_factor_stderr", "float64"), ("duration_deg", "float64"),
    ("duration_deg_stderr", "float64"), ("cf_heat", "float64"), ("cf_heat_stderr", "float64"),
    ("imep_pa", "float64"), ("mfb50_deg_atdc", "float64"), ("compression_ratio", "float64"),
    ("compression_ratio_from_cranking", "bool"), ("wheel_learned", "bool"), ("residual_rms_rad_s", "float64"),
    ("noise_rad_s", "float64"), ("iterations", "int32"), ("at_bounds", "string"), ("problems", "int32"),
    ("verdict", "string"), ("findings", "int32"), ("diagnosis_status", "string"), ("diagnosis_note", "string"),
    ("identify_wall_s", "float64"), ("diagnose_wall_s", "float64"), ("worker", "string"),
)
# columns that legitimately differ between runs of the same batch (who ran it and how long)
TIMING_COLUMNS = ("identify_wall_s", "diagnose_wall_s", "worker")


def rows_from_record(rec: dict) -> list[dict]:
    """Table rows of one record: one per fired segment and cylinder, or one ``error``/``no_fit`` row."""
    diag = rec.get("diagnosis") or {}
    timing = rec.get("timing") or {}
    err = rec.get("error") or {}
    dnote = diag.get("note") or ((diag.get("error") or {}).get("message") if diag.get("status") == "error" else None)
    base = {c: None for c, _ in COLUMNS}
    base.update(recording=rec.get("recording"), status=rec.get("status"), content_key=rec.get("content_key"),
                error_type=err.get("type"), error=err.get("message"),
                verdict=diag.get("verdict"), findings=len(diag["findings"]) if isinstance(diag.get("findings"), list) else None,
                diagnosis_status=diag.get("status"), diagnosis_note=dnote,
                identify_wall_s=timing.get("identify_wall_s"), diagnose_wall_s=timing.get("diagnose_wall_s"),
                worker=timing.get("identify_worker"))
    s = rec.get("summary")
    if not s:
        return [base]
    base.update(compression_ratio=s.get("compression_ratio"),
                compression_ratio_from_cranking=s.get("compression_ratio_from_cranking"),
                wheel_learned=(s.get("wheel") or {}).get("learned"), problems=len(s.get("problems") or []))
    rows = []
    for i, seg in enumerate(s.get("segments_fired") or []):
        sp = seg.get("speed")
        if not sp:
            continue
        op = seg.get("operating_point") or {}
        seg_row = dict(base, segment=i, speed_rpm=op.get("speed_rpm"), load_torque_nm=op.get("load_torque_nm"),
                       ignition_deg_btdc=op.get("ignition_deg_btdc"), intake_pressure_pa=op.get("intake_pressure_pa"),
                       cycles=seg.get("cycles"), mean_speed_rpm=sp.get("mean_speed_rpm"),
                       residual_rms_rad_s=sp.get("residual_rms_rad_s"), noise_rad_s=sp.get("noise_rad_s"),
                       iterations=sp.get("iterations"))
        seg_row["lambda"] = op.get("lambda")
        bounds = sp.get("active_bounds") or {}
        for c in sp.get("cylinders") or []:
            k = c.get("cylinder")
            at = [f"{q}:{bounds[f'{q}_{k}']}" for q in ("form_factor", "duration_deg", "cf_heat") if f"{q}_{k}" in bounds]
            at += [f"cf_heat:{bounds['cf_heat']}"] if "cf_heat" in bounds else []  # a shared CF
            rows.append(dict(seg_row, cylinder=k, at_bounds=",".join(at) or None,
                             **{k: c.get(k) for k in ("form_factor", "form_factor_stderr", "duration_deg",
                                                      "duration_deg_stderr", "cf_heat", "cf_heat_stderr",
                                                      "imep_pa", "mfb50_deg_atdc")}))
    return rows or [base]


def _arrow_schema():
    import pyarrow as pa

    return pa.schema([(n, getattr(pa, "bool_" if t == "bool" else t)()) for n, t in COLUMNS])


def write_table(rows: list[dict], path: str | os.PathLike) -> Path:
    """Write rows (keys of :data:`COLUMNS`) as Parquet, atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    table = pa.Table.from_pylist(rows, schema=_arrow_schema())
    tmp = p.with_name(f".{p.name}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        pq.write_table(table, tmp)
        os.replace(tmp, p)
    finally:
        if tmp.exists():
            tmp.unlink()
    return p


def read_table(path: str | os.PathLike) -> list[dict]:
    """The rows of a batch table as dicts."""
    import pyarrow.parquet as pq

    return pq.read_table(path).to_pylist()


def _sort_key(r: dict):
    return (r["recording"] or "", -1 if r["segment"] is None else r["segment"], -1 if r["cylinder"] is None else r["cylinder"])


# ------------------------------------------------------------------------------------------------
# plots


def summary_plots(rows: list[dict], out_dir: str | os.PathLike, records: list[dict] | None = None) -> list[Path]:
    """``params_vs_speed.png``, ``params_vs_load.png`` (m, duration, CF with their standard errors,
    one series per cylinder; load = dynamometer torque, or IMEP when no torque was recorded) and
    ``verdicts.png`` (recordings per diagnosis verdict, failures and undiagnosed ones included)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ok = [r for r in rows if r["status"] == "ok" and r["cylinder"] is not None]
    params = (("form_factor", "form factor m [-]"), ("duration_deg", "duration [deg]"), ("cf_heat", "CF_alpha_w [-]"))
    have_torque = any(r["load_torque_nm"] is not None for r in ok)
    paths = []

    def xval(r, axis):
        if axis == "speed":
            return r["mean_speed_rpm"] if r["mean_speed_rpm"] is not None else r["speed_rpm"]
        if have_torque:
            return r["load_torque_nm"]
        return None if r["imep_pa"] is None else r["imep_pa"] / 1e5

    for axis, fname, xlabel in (("speed", "params_vs_speed.png", "mean speed [rpm]"),
                                ("load", "params_vs_load.png",
                                 "load torque [N m]" if have_torque else "IMEP [bar] (no load torque recorded)")):
        fig = Figure(figsize=(7.0, 8.0), layout="constrained")
        FigureCanvasAgg(fig)
        axs = fig.subplots(3, 1, sharex=True)
        cyls = sorted({r["cylinder"] for r in ok})
        for ax, (p, label) in zip(axs, params):
            for c in cyls:
                pts = [(xval(r, axis), r[p], r[p + "_stderr"]) for r in ok if r["cylinder"] == c]
                pts = [(x, y, e if e is not None else 0.0) for x, y, e in pts if x is not None and y is not None]
                if pts:
                    x, y, e = zip(*sorted(pts))
                    ax.errorbar(x, y, yerr=e, fmt="o", ms=4, capsize=2, label=f"cyl {c}")
            ax.set_ylabel(label)
            ax.grid(True, alpha=0.3)
        if not ok:
            axs[0].text(0.5, 0.5, "no identified recording", transform=axs[0].transAxes, ha="center")
        elif cyls:
            axs[0].legend(fontsize=7, ncol=min(4, len(cyls)))
        axs[-1].set_xlabel(xlabel)
        fig.suptitle(f"identified parameters vs {axis} ({len({r['recording'] for r in ok})} recordings)")
        fig.savefig(out / fname, dpi=90)
        paths.append(out / fname)

    counts: dict[str, int] = {}
    for rec in records if records is not None else []:
        if rec.get("status") == "error":
            v = "analysis failed"
        else:
            d = rec.get("diagnosis") or {}
            v = d.get("verdict") if d.get("status") == "ok" else f"not diagnosed ({d.get('status')})"
        counts[v] = counts.get(v, 0) + 1
    fig = Figure(figsize=(7.0, 4.0), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    if counts:
        names = sorted(counts, key=lambda k: (-counts[k], k))
        ax.barh(range(len(names)), [counts[n] for n in names])
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_yticks(range(len(names)), names)
        ax.invert_yaxis()
    else:
        ax.text(0.5, 0.5, "no recordings", transform=ax.transAxes, ha="center")
    ax.set_xlabel("recordings")
    ax.set_title("diagnosis verdicts")
    fig.savefig(out / "verdicts.png", dpi=90)
    paths.append(out / "verdicts.png")
    return paths


# ------------------------------------------------------------------------------------------------
# the batch


@dataclass
class BatchReport:
    """What one :func:`run_batch` call did."""

    out_dir: str
    scheduler: str
    workers: int
    recordings: int
    run: int
    skipped: int
    failed: int
    tasks_submitted: int
    wall_s: float
    setup_s: float
    table: str
    records: list[str]
    plots: list[str]
    task_wall_s: list[float] = field(default_factory=list)
    skipped_reasons: dict[str, str] = field(default_factory=dict)
    failures: dict[str, str] = field(default_factory=dict)
    warmup: list[dict] = field(default_factory=list)
    #: inputs (paths, directories, patterns) that named no recording -> why; the batch ran without them
    inputs_not_found: dict[str, str] = field(default_factory=dict)

    def to_json(self) -> dict:
        return _jsonable(dataclasses.asdict(self))


def _local_cluster(n_workers: int, numba_cache_dir: str | None):
    import_extra("distributed", "batch", "monitor batch on a Dask cluster")
    import dask
    from distributed import LocalCluster

    env = {"NUMBA_CACHE_DIR": numba_cache_dir} if numba_cache_dir else {}
    for k in ("MPLCONFIGDIR", "XDG_CACHE_HOME", "XDG_CONFIG_HOME", "XDG_DATA_HOME", "MPLBACKEND"):
        if os.environ.get(k):
            env[k] = os.environ[k]
    with dask.config.set({"distributed.worker.multiprocessing-method": "spawn",
                          "distributed.scheduler.allowed-failures": 1}):
        return LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                            dashboard_address="127.0.0.1:0", worker_dashboard_address=None, env=env)


def run_batch(recordings: Iterable[str | os.PathLike], out_dir: str | os.PathLike, *,
              scheduler: str | None = None, workers: int | None = None, options: BatchOptions | None = None,
              client=None, force: bool = False, retry_failed: bool = False, progress: bool | Any = True,
              plots: bool = True, timeout_s: float = 30.0,
              inputs_not_found: dict[str, str] | None = None) -> BatchReport:
    """Identify (and diagnose) every recording, skipping up-to-date ones; write records, table, plots.

    ``recordings``: paths, directories or glob patterns (:func:`expand_inputs`). ``scheduler``:
    see :func:`parse_scheduler`; ignored when a Dask ``client`` is given (it is used and left
    open). ``workers``: size of a local cluster (default: CPU count); for a remote scheduler the
    batch waits until that many workers are connected. ``timeout_s``: for connecting to a
    remote scheduler and for that wait. ``progress``: True (tqdm bar on stderr),
    False, or a file to draw the bar on. A failing recording gives an error record and row, never
    an exception; errors of the batch itself raise :class:`BatchError`. ``inputs_not_found``:
    inputs the caller dropped because they named no recording (input -> reason, see
    ``monitor.commands.batch.expand_each``); listed in the report and ``batch.json``.
    """
    t_start = time.perf_counter()
    missing = {str(k): str(v) for k, v in (inputs_not_found or {}).items()}
    options = options or BatchOptions()
    paths = expand_inputs(recordings)
    mode = "client" if client is not None else parse_scheduler(scheduler)
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise BatchInputError(f"workers must be an integer >= 1, got {workers!r}")
    out = Path(out_dir)
    try:
        (out / "records").mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BatchError(f"cannot create the output folder {out}: {exc}") from exc

    records: dict[Path, dict] = {}
    todo: list[Path] = []
    reasons: dict[str, str] = {}
    if force:
        checks = [(None, "forced")] * len(paths)
    else:  # content keys of many files: hashing releases the GIL, so a few threads help on big archives
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(max_workers=4) as ex:
            checks = list(ex.map(lambda q: _up_to_date(record_path(out, q), q, options, retry_failed), paths))
    for p, (rec, why) in zip(paths, checks):
        if rec is not None:
            records[p] = rec
            reasons[str(p)] = why
        else:
            todo.append(p)
    # longest first (size as the proxy) balances the tail of the batch
    todo.sort(key=lambda p: -p.stat().st_size if p.exists() else 0)

    from tqdm import tqdm

    bar_file = progress if progress not in (True, False, None) else sys.stderr
    bar = tqdm(total=len(todo), desc="batch", unit="rec", file=bar_file, disable=not progress or not todo,
               dynamic_ncols=True)
    task_times: list[float] = []
    n_failed_now = [0]
    n_submitted = 0
    warm: list[dict] = []
    setup_s = 0.0
    own_cluster = own_client = None
    label = mode
    n_workers = 1

    def finish(p: Path, ident: dict, diag: dict | None) -> None:
        rec = _assemble(p, options, ident, diag)
        _write_json_atomic(record_path(out, p), rec)
        records[p] = rec
        for part in (ident, diag):
            if part and part.get("wall_s") is not None:
                task_times.append(float(part["wall_s"]))
        if rec["status"] == "error":
            n_failed_now[0] += 1
        bar.update(1)
        bar.set_postfix(failed=n_failed_now[0], refresh=False)

    try:
        if mode == "sequential" and todo:
            for p in todo:
                ident = identify_task(str(p), options.cycles_per_block)
                diag = diagnose_task(str(p), options.diagnose_target) if options.diagnose else None
                n_submitted += 1 + (diag is not None)
                finish(p, ident, diag)
        elif todo:
            t_setup = time.perf_counter()
            import_extra("distributed", "batch", "monitor batch on a Dask cluster")
            from distributed import Client, as_completed

            if mode == "client":
                cl = client
                label = str(getattr(client.scheduler, "address", None) or "client")
            elif mode == "local":
                n = workers or os.cpu_count() or 1
                own_cluster = _local_cluster(n, os.environ.get("NUMBA_CACHE_DIR"))
                cl = own_client = Client(own_cluster)
                label = f"local {own_cluster.scheduler_address}"
            else:
                try:
                    cl = own_client = Client(mode, timeout=timeout_s)
                except (OSError, TimeoutError) as exc:
                    raise BatchError(f"cannot connect to the Dask scheduler {mode}: {exc}") from exc
                if workers:
                    try:
                        cl.wait_for_workers(workers, timeout=timeout_s)
                    except (OSError, TimeoutError) as exc:
                        own_client.close()
                        own_client = None
                        raise BatchError(f"{mode}: fewer than {workers} workers after {timeout_s:g} s") from exc
                label = mode
            if not cl.scheduler_info().get("workers"):
                try:
                    cl.wait_for_workers(1, timeout=timeout_s)
                except (OSError, TimeoutError) as exc:
                    raise BatchError(f"{label}: no worker connected after {timeout_s:g} s") from exc
            local_env = mode == "local"
            cl.register_plugin(BatchWorkerPlugin(numba_cache_dir=os.environ.get("NUMBA_CACHE_DIR") if local_env else None))
            warm = [dict(v, address=k) for k, v in cl.run(worker_state).items()]
            n_workers = len(warm)
            setup_s = time.perf_counter() - t_setup
            futs = {}
            for p in todo:
                tag = f"{p.stem}-{uuid.uuid4().hex[:8]}"
                f = cl.submit(identify_task, str(p), options.cycles_per_block, key=f"crank-identify-{tag}", pure=False)
                futs[f] = (p, "identify")
                if options.diagnose:
                    g = cl.submit(diagnose_task, str(p), options.diagnose_target, key=f"crank-diagnose-{tag}", pure=False)
                    futs[g] = (p, "diagnose")
            n_submitted = len(futs)
            parts: dict[Path, dict] = {p: {} for p in todo}
            need = 2 if options.diagnose else 1
            for f in as_completed(list(futs)):
                p, part = futs.pop(f)
                try:
                    parts[p][part] = f.result()
                except Exception as exc:  # noqa: BLE001 - worker lost, cancelled: record and go on
                    parts[p][part] = _lost(exc, part)
                f.release()
                if len(parts[p]) == need:
                    got = parts.pop(p)
                    finish(p, got["identify"], got.get("diagnose"))
    finally:
        bar.close()
        if own_client is not None:
            own_client.close()
        if own_cluster is not None:
            own_cluster.close()

    ordered = [records[p] for p in paths if p in records]
    failures = {r["recording"]: (r.get("error") or {}).get("message", "error") for r in ordered
                if r.get("status") == "error"}
    rows = sorted((r for rec in ordered for r in rows_from_record(rec)), key=_sort_key)
    table = write_table(rows, out / TABLE_NAME)
    plot_paths = summary_plots(rows, out / "plots", ordered) if plots else []
    report = BatchReport(out_dir=str(out), scheduler=label, workers=n_workers if mode != "sequential" else 1,
                         recordings=len(paths), run=len(todo), skipped=len(paths) - len(todo),
                         failed=len(failures), tasks_submitted=n_submitted,
                         wall_s=time.perf_counter() - t_start, setup_s=setup_s, table=str(table),
                         records=[str(record_path(out, p)) for p in paths], plots=[str(p) for p in plot_paths],
                         task_wall_s=task_times, skipped_reasons=reasons, failures=failures, warmup=warm,
                         inputs_not_found=missing)
    _write_json_atomic(out / "batch.json", report.to_json())
    return report
