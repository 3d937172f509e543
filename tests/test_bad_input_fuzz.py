"""Issue 19, "a fuzz test per entry point": the recording config (a recording's
``/engine/config`` message) and DAQ text import (``monitor import-daq``), as
``tests/test_bad_input_config.py`` does for the engine TOML and ``test_bad_input_cli.py``
for the command-line numbers.

Each example goes through the command (``monitor.cli.main``, in process) and must end with
exit 0, 1 or 2 and no traceback, within a memory bound (tracemalloc peak of the Python and
NumPy allocations: the issue's failure grew to 7.4 GB). Small ``max_examples`` and
``deadline=None``: nothing depends on timing."""
from __future__ import annotations

import contextlib
import gzip
import io
import json
import pathlib
import sys
import tracemalloc

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from monitor.cli import main
from monitor.engine.config import default_engine

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

#: peak of traced allocations of one command (the bound the issue asks for; a clean import
#: of the fuzz DAQ table or an identify of the short recording stays below 40 MB)
MEMORY_BOUND_BYTES = 256 * 2**20


def _run(argv) -> tuple[int, str, str, int]:
    out, err = io.StringIO(), io.StringIO()
    tracemalloc.start()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            rc = main(argv)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return rc, out.getvalue(), err.getvalue(), peak


def _check(rc, err, peak, argv):
    assert rc in (0, 1, 2), (rc, err[-1500:])
    assert "Traceback" not in err, err[-3000:]
    assert peak < MEMORY_BOUND_BYTES, (peak, argv)
    if rc == 2:
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert lines and "error" in lines[-1], err


# ------------------------------------------------------------------ recording config

_DEFAULT = default_engine().to_dict()
_PATHS = sorted(f"{sec}.{key}" for sec, kv in _DEFAULT.items() if isinstance(kv, dict) for key in kv)

_json_leaf = st.one_of(
    st.none(), st.booleans(),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=False, allow_infinity=False),  # JSON has no nan/inf; the reader's JSON may
    st.sampled_from([0, 1, -1, 4, 60, 720, 721, 1e3, 1e12, 1e300, 2**62, 100_000_000, 0.5, 80e6]),
    st.text(max_size=6),
)
_json_value = st.recursive(_json_leaf, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                                st.dictionaries(st.text(max_size=5), inner, max_size=3)),
                           max_leaves=8)


@st.composite
def _configs(draw):
    kind = draw(st.sampled_from(["mutate", "mutate", "sizing", "sizing", "section", "junk"]))
    if kind == "junk":  # not an object, or an object of nonsense
        return draw(_json_value)
    cfg = json.loads(json.dumps(_DEFAULT))
    if kind == "sizing":  # values at and near the bounds: an engine the reader keeps, or just refuses
        teeth = draw(st.sampled_from([4, 12, 36, 58, 60, 60, 120, 720, 3, 721]))
        cfg["wheel"].update(teeth=teeth, missing=draw(st.sampled_from([0, 1, 2, max(0, teeth // 2 - 1), teeth // 2])))
        cfg["sensor"].update(timer_hz=draw(st.sampled_from([1e3, 1e5, 8e7, 8e7, 1e9, 1e12, 999.0, 1.1e12])),
                             timer_bits=draw(st.sampled_from([32, 32, 24, 48, 62, 64, 8, 7, 65])))
        n = draw(st.sampled_from([4, 4, 1, 2, 3, 6, 24, 0, 25]))
        cfg["engine"]["cylinders"] = n
        if n != 4 and draw(st.booleans()):  # a consistent firing order, or the M202's left for n cylinders
            cfg["engine"]["firing_order"] = list(range(1, n + 1))
            cfg["engine"]["firing_tdc_deg"] = [720.0 * k / max(n, 1) for k in range(n)]
        return cfg
    if kind == "section":
        cfg[draw(st.sampled_from(sorted(cfg)))] = draw(_json_value)
    for path in draw(st.lists(st.sampled_from(_PATHS), min_size=1, max_size=4, unique=True)):
        sec, key = path.split(".")
        if isinstance(cfg.get(sec), dict):
            if draw(st.booleans()) and draw(st.booleans()):
                cfg[sec].pop(key, None)
            else:
                cfg[sec][key] = draw(_json_value)
    return cfg


def _edge_messages(n_revolutions=5):
    from monitor.acquisition.testsignal import constant_speed_batches

    out = []
    for b in constant_speed_batches(58 * n_revolutions, 58, log_time0_ns=1_000_000):
        out.append(("/crank/edges", {"counter": int(b.counter), "ticks": [int(t) for t in b.ticks]}, int(b.log_time_ns)))
    return out


_EDGES = None


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                 HealthCheck.too_slow])
@given(_configs())
def test_fuzz_recording_config(tmp_path_factory, config):
    """A recording whose /engine/config is random (sizing keys set to anything, keys removed,
    sections replaced, not an object) and five revolutions of edges: ``monitor identify``
    ends with 1 (no result: too short) or 2, never a traceback, never unbounded memory;
    the reader keeps the engine only when it passes the bounds, else uses the default and
    says so."""
    global _EDGES
    from test_replay_io import write_raw

    from replay.reader import read_recording

    if _EDGES is None:
        _EDGES = _edge_messages()
    d = tmp_path_factory.mktemp("cfgfuzz")
    p = d / "r.mcap"
    write_raw(p, [("/engine/config", config, 0)] + _EDGES)
    argv = ["identify", str(p), "--json"]
    rc, out, err, peak = _run(argv)
    _check(rc, err, peak, argv)
    assert rc != 0  # five revolutions: no block
    rec = read_recording(p)
    if not rec.engine_from_recording:
        assert any(q.kind in ("schema", "missing_config", "malformed_json", "config_key") for q in rec.problems), \
            rec.problems
    assert 4 <= rec.engine.wheel.teeth <= 720 and 1 <= rec.engine.engine.cylinders <= 24


def test_edges_of_the_config_fuzz_are_read(tmp_path):
    """The fuzz recording's edge messages follow the contract (so the fuzz reaches the chain)."""
    from test_replay_io import write_raw

    from replay.reader import read_recording

    p = tmp_path / "r.mcap"
    write_raw(p, [("/engine/config", _DEFAULT, 0)] + _edge_messages())
    rec = read_recording(p)
    assert rec.engine_from_recording and not rec.problems
    assert rec.ticks().size == 58 * 5


# ------------------------------------------------------------------ DAQ text import

def _synth_table(n=20000):
    """A clean 3-column table (time, wheel, pressure) from the DAQ tests' generator: 1500 rpm,
    60-2 wheel, at 100 kHz (0.2 s, 5 revolutions)."""
    from test_daq_synth import FS, Synth, pressure_signal, wheel_signal

    s = Synth(rpm=1500.0, dip=0.06, comp_parity=1, tdc_deg=90.0)
    x, _, _ = wheel_signal(s, n, weak_amp=0.6)
    v, _ = pressure_signal(s, n)
    return np.stack([np.arange(n) / FS, x, v], axis=1)


_TABLE = None
_TOKENS = ["nan", "inf", "-inf", "1e400", "", "x", "1,5", "--", "0x10", "1e-320", "\t\t", "#", ";", "\x00", "é"]


@st.composite
def _daq_texts(draw):
    global _TABLE
    kind = draw(st.sampled_from(["mutated", "mutated", "mutated", "text", "bytes"]))
    if kind == "text":
        return draw(st.text(max_size=400)).encode("utf-8", "surrogatepass")
    if kind == "bytes":
        return draw(st.binary(max_size=400))
    if _TABLE is None:
        _TABLE = _synth_table()
    n = draw(st.integers(min_value=0, max_value=_TABLE.shape[0]))
    rows = _TABLE[:n].copy()
    # damage the signals while the table stays parseable: what the edge and phase analysis sees
    for _ in range(draw(st.integers(min_value=0, max_value=3))):
        if not n:
            break
        col = draw(st.integers(min_value=0, max_value=2))
        a = draw(st.integers(min_value=0, max_value=n - 1))
        b = draw(st.integers(min_value=a, max_value=n))
        op = draw(st.sampled_from(["scale", "flat", "noise", "reverse", "time_jump"]))
        if op == "scale":
            rows[a:b, col] *= draw(st.sampled_from([0.0, 1e-9, -1.0, 1e9, 1e300]))
        elif op == "flat":
            rows[a:b, col] = rows[a, col]
        elif op == "noise":
            rows[a:b, col] += np.random.default_rng(draw(st.integers(0, 9))).normal(0.0, 2.0, b - a)
        elif op == "reverse":
            rows[a:b, col] = rows[a:b, col][::-1]
        elif op == "time_jump":
            rows[a:, 0] += draw(st.sampled_from([-1.0, 1e-5, 10.0]))
    lines = ["\t".join(f"{v:.9g}" for v in r) for r in rows]
    for _ in range(draw(st.integers(min_value=0, max_value=6))):
        if not lines:
            break
        i = draw(st.integers(min_value=0, max_value=len(lines) - 1))
        op = draw(st.sampled_from(["token", "drop_field", "extra_field", "comma", "duplicate", "comment"]))
        parts = lines[i].split("\t")
        if op == "token":
            parts[draw(st.integers(min_value=0, max_value=len(parts) - 1))] = draw(st.sampled_from(_TOKENS))
        elif op == "drop_field":
            parts = parts[:-1]
        elif op == "extra_field":
            parts.append("1.0")
        elif op == "comma":
            parts = [q.replace(".", ",") for q in parts]
        elif op == "duplicate":
            lines.insert(i, lines[i])
        elif op == "comment":
            lines.insert(i, "# " + draw(st.text(max_size=10)))
        if op not in ("duplicate", "comment"):
            lines[i] = draw(st.sampled_from(["\t", " ", ";"])).join(parts)
    data = ("\n".join(lines) + "\n").encode("utf-8", "surrogatepass")
    cut = draw(st.one_of(st.none(), st.integers(min_value=0, max_value=len(data))))
    return data if cut is None else data[:cut]


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                 HealthCheck.too_slow])
@given(_daq_texts(), st.booleans(), st.sampled_from([1, 2, 3, 4]))
def test_fuzz_daq_text_import(tmp_path_factory, data, gz, wheel_column):
    """A DAQ table with damaged cells, fields dropped or added, decimal commas, comment and
    duplicated lines, cut anywhere, or plain random text / bytes, raw or gzipped (and then
    possibly cut inside the gzip stream): ``monitor import-daq`` writes a recording (0) or
    refuses with one error line (2), never a traceback, never unbounded memory, and never
    leaves a partial recording behind when it refuses."""
    d = tmp_path_factory.mktemp("daqfuzz")
    f = d / ("t.txt.gz" if gz else "t.txt")
    f.write_bytes(gzip.compress(data) if gz else data)
    out = d / "o.mcap"
    argv = ["import-daq", str(f), "--out", str(out), "--sample-rate-hz", "100000", "--wheel-column",
            str(wheel_column), "--pressure-column", "3", "--engine", str(ROOT / "monitor/engine/data/m202.toml")]
    if wheel_column == 3:
        argv[argv.index("--pressure-column") + 1] = "2"
    rc, _, err, peak = _run(argv)
    _check(rc, err, peak, argv)
    if rc != 0:
        assert not out.exists(), "a refused import leaves no recording"
        assert not [q for q in d.iterdir() if ".partial" in q.name]


def test_clean_daq_table_of_the_fuzz_imports(tmp_path):
    """The fuzz starts from a table the import takes (so damaged versions test the damage)."""
    table = _synth_table()
    f = tmp_path / "t.txt"
    f.write_text("\n".join("\t".join(f"{v:.9g}" for v in r) for r in table) + "\n")
    out = tmp_path / "o.mcap"
    argv = ["import-daq", str(f), "--out", str(out), "--sample-rate-hz", "100000", "--wheel-column", "2",
            "--pressure-column", "3", "--engine", str(ROOT / "monitor/engine/data/m202.toml")]
    rc, _, err, peak = _run(argv)
    assert rc == 0, err
    assert out.exists() and peak < MEMORY_BOUND_BYTES
