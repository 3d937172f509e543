"""Headless log: round trip (JSONL, full JSON, Parquet, summary), torn lines, crash by SIGKILL."""
from __future__ import annotations

import io
import json
import math
import os
import pathlib
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest

pq = pytest.importorskip("pyarrow.parquet", reason="the headless log writes Parquet at close (pip install pyarrow)")

from monitor.sinks import (HeadlessLog, HeadlessLogError, LogReadError, block_from_json, read_blocks, read_events,  # noqa: E402 - after the importorskip
                           read_rows, read_speed_trace, scan_jsonl)
from monitor.sinks import headless as hl  # noqa: E402 - after the importorskip
from monitor.sinks.demo import synthetic_block, synthetic_speed_trace  # noqa: E402 - after the importorskip
from monitor.sinks.summary import SUMMARY_PARAMETERS, format_summary, summarize_rows  # noqa: E402 - after the importorskip

REPO = pathlib.Path(__file__).resolve().parents[1]


def _blocks():
    bs = [synthetic_block(k) for k in range(6)]
    bs[2] = synthetic_block(2, status="failed")
    bs[4] = synthetic_block(4, status="skipped")
    bs[3].cylinders[1].form_factor_stderr = float("nan")
    bs[3].cylinders[0].imep_pa = float("nan")  # a NaN parameter must not enter the statistics
    bs[5].diagnostics = []
    return bs


def _strict_loads(line: str):
    def no_constant(name):
        raise AssertionError(f"non-standard JSON constant {name}")
    return json.loads(line, parse_constant=no_constant)


def _same(a, b) -> bool:
    """Equality where NaN (written as JSON null) equals None."""
    if isinstance(a, float) and math.isnan(a):
        return b is None or (isinstance(b, float) and math.isnan(b))
    return a == b


def test_round_trip(tmp_path):
    blocks = _blocks()
    out = io.StringIO()
    d = tmp_path / "log"
    with HeadlessLog(d, stream=out, speed_trace=True) as log:
        for b in blocks:
            log.log_speed_trace(*synthetic_speed_trace(b.block_index))
            log.log_block(b)
        log.log_event("operating_point", "3000 -> 2400 rpm", 123_456_789_012_345_678)
        log.close({"run": "test", "note": "ünïcode ok"})

    # rows: exactly to_rows() plus rows_in_block, NaN -> null
    rows = read_rows(d)
    expected = [dict(r, rows_in_block=len(b.to_rows())) for b in blocks for r in b.to_rows()]
    assert len(rows) == len(expected)
    for got, exp in zip(rows, expected):
        assert got.keys() == exp.keys()
        assert all(_same(exp[k], got[k]) for k in exp), (got, exp)
    # every line is strict RFC 8259 JSON (no NaN tokens)
    for f in (hl.ROWS_FILE, hl.FULL_FILE, hl.EVENTS_FILE):
        for line in (d / f).read_text().splitlines():
            _strict_loads(line)

    # full records rebuild the BlockResult exactly (NaN where null)
    full = read_blocks(d)
    assert [r["block_index"] for r in full] == [b.block_index for b in blocks]
    for rec, b in zip(full, blocks):
        rb = block_from_json(rec)
        np.testing.assert_array_equal(rb.crank_angle_deg, b.crank_angle_deg)
        np.testing.assert_array_equal(rb.omega_meas_rad_s, b.omega_meas_rad_s)
        if b.omega_sim_rad_s is None:
            assert rb.omega_sim_rad_s is None and rb.residual_rad_s is None
        else:
            np.testing.assert_array_equal(rb.omega_sim_rad_s, b.omega_sim_rad_s)
            np.testing.assert_array_equal(rb.residual_rad_s, b.residual_rad_s)
        assert rb.status == b.status and rb.error == b.error and rb.warnings == b.warnings
        assert rb.diagnostics == b.diagnostics
        assert rb.t_end_ns == b.t_end_ns and isinstance(rb.t_end_ns, int)
        assert len(rb.cylinders) == len(b.cylinders)
        for c1, c2 in zip(rb.cylinders, b.cylinders):
            for k, v in c2.__dict__.items():
                assert _same(v, getattr(c1, k)) or (isinstance(v, float) and math.isnan(v) and math.isnan(getattr(c1, k)))
        assert rb.pressure_meas_pa.keys() == b.pressure_meas_pa.keys()
        for c in b.pressure_meas_pa:
            np.testing.assert_array_equal(rb.pressure_meas_pa[c], b.pressure_meas_pa[c])
            np.testing.assert_array_equal(rb.pressure_model_pa[c], b.pressure_model_pa[c])

    # events with exact ns
    ev = read_events(d)
    assert ev == [{"t_ns": 123_456_789_012_345_678, "kind": "operating_point", "text": "3000 -> 2400 rpm"}]

    # raw speed trace
    t, w = read_speed_trace(d)
    t_exp = np.concatenate([synthetic_speed_trace(b.block_index)[0] for b in blocks])
    w_exp = np.concatenate([synthetic_speed_trace(b.block_index)[1] for b in blocks])
    np.testing.assert_array_equal(t, t_exp)
    np.testing.assert_array_equal(w, w_exp)

    # parquet = JSONL rows, typed
    tab = pq.read_table(d / hl.ROWS_PARQUET)
    assert tab.num_rows == len(rows)
    assert str(tab.schema.field("t_end_ns").type) == "int64"
    assert str(tab.schema.field("form_factor").type) == "double"
    assert tab.column("block_index").to_pylist() == [r["block_index"] for r in rows]
    assert tab.column("imep_pa").to_pylist() == [r.get("imep_pa") for r in rows]
    assert tab.column("verdict").to_pylist() == [r["verdict"] for r in rows]

    # summary: independent computation from the BlockResult objects
    ok = [b for b in blocks if b.status == "ok"]
    summ = pq.read_table(d / hl.SUMMARY_PARQUET).to_pylist()
    by_cyl = {r["cylinder"]: r for r in summ}
    assert sorted(by_cyl) == [0, 1, 2, 3, 4]
    for cyl in (1, 2, 3, 4):
        for p in SUMMARY_PARAMETERS:
            vals = np.array([getattr(b.cylinders[cyl - 1], p) for b in ok])
            vals = vals[np.isfinite(vals)]
            assert by_cyl[cyl][f"n_{p}"] == vals.size
            assert by_cyl[cyl][f"{p}_mean"] == pytest.approx(vals.mean(), rel=1e-12)
            assert by_cyl[cyl][f"{p}_std"] == pytest.approx(vals.std(ddof=1), rel=1e-12)
        assert by_cyl[cyl]["blocks_ok"] == len(ok)
    assert by_cyl[1]["n_imep_pa"] == len(ok) - 1  # the NaN IMEP was left out
    eng = by_cyl[0]
    assert (eng["blocks_ok"], eng["blocks_failed"], eng["blocks_skipped"], eng["blocks_total"]) == (4, 1, 1, 6)
    # text: printed once, also on disk, shows the counts
    text = (d / hl.SUMMARY_TXT).read_text()
    assert out.getvalue() == text
    assert text.splitlines()[-1].split()[:4] == ["all", "4", "1", "1"]
    sj = json.loads((d / hl.SUMMARY_JSON).read_text())
    assert sj["run"] == {"run": "test", "note": "ünïcode ok"} and sj["blocks_logged_this_session"] == 6


def test_fsync_per_block_and_event(tmp_path, monkeypatch):
    calls = []
    real = os.fsync
    monkeypatch.setattr(hl.os, "fsync", lambda fd: (calls.append(fd), real(fd))[1])
    with HeadlessLog(tmp_path / "a", print_summary=False, parquet=False) as log:
        for k in range(3):
            log.log_block(synthetic_block(k))
        log.log_event("warning", "w", 1)
        n_open = len(calls)
    assert n_open == 3 * 2 + 1  # rows + full per block, one per event
    calls.clear()
    with HeadlessLog(tmp_path / "b", print_summary=False, parquet=False, fsync=False) as log:
        log.log_block(synthetic_block(0))
    assert calls == []


def test_torn_last_line_and_damage(tmp_path):
    p = tmp_path / "x.jsonl"
    p.write_text('{"a": 1}\n{"a": 2}\n{"a": 3, "b": [1, 2')
    s = scan_jsonl(p)
    assert s.records == [{"a": 1}, {"a": 2}] and s.torn_tail and s.bad_lines == []
    # a complete last record without its newline is kept
    p.write_text('{"a": 1}\n{"a": 2}')
    s = scan_jsonl(p)
    assert s.records == [{"a": 1}, {"a": 2}] and not s.torn_tail
    # damage in the middle is an error unless skipped
    p.write_text('{"a": 1}\n{"a": \n{"a": 3}\n')
    with pytest.raises(LogReadError, match="line 2"):
        scan_jsonl(p)
    s = scan_jsonl(p, on_bad_line="skip")
    assert s.records == [{"a": 1}, {"a": 3}] and s.bad_lines == [2]
    assert scan_jsonl(tmp_path / "missing.jsonl").records == []
    with pytest.raises(ValueError, match="on_bad_line"):
        scan_jsonl(p, on_bad_line="ignore")


def test_incomplete_block_rows_are_dropped(tmp_path):
    d = tmp_path / "log"
    with HeadlessLog(d, print_summary=False, parquet=False) as log:
        log.log_block(synthetic_block(0))
        log.log_block(synthetic_block(1))
    lines = (d / hl.ROWS_FILE).read_text().splitlines(keepends=True)
    (d / hl.ROWS_FILE).write_text("".join(lines[:6]))  # block 1 lost its last 2 rows
    assert {r["block_index"] for r in read_rows(d)} == {0}
    assert len(read_rows(d, complete_blocks_only=False)) == 6


def test_existing_log_policies(tmp_path):
    d = tmp_path / "log"
    with HeadlessLog(d, print_summary=False) as log:
        log.log_block(synthetic_block(0))
    with pytest.raises(HeadlessLogError, match="already holds a log"):
        HeadlessLog(d).open()
    # append after a torn tail: the torn line stays separate, new blocks are readable
    with open(d / hl.ROWS_FILE, "a") as f:
        f.write('{"block_index": 99, "cyl')
    with HeadlessLog(d, if_exists="append", print_summary=False) as log:
        log.log_block(synthetic_block(1))
    assert sorted({r["block_index"] for r in read_rows(d, on_bad_line="skip")}) == [0, 1]
    assert pq.read_table(d / hl.ROWS_PARQUET).num_rows == 8
    with HeadlessLog(d, if_exists="overwrite", print_summary=False) as log:
        log.log_block(synthetic_block(5))
    assert {r["block_index"] for r in read_rows(d)} == {5}
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(HeadlessLogError, match="not a directory"):
        HeadlessLog(f).open()
    with pytest.raises(HeadlessLogError, match="if_exists"):
        HeadlessLog(d, if_exists="keep")


def test_the_running_table_and_the_table_of_the_rows_are_one_computation():
    """The node's running table (block by block) and the log's at close (from the rows)
    are the same numbers; the statistics are numpy's to rounding; blocks are counted once
    each, also when a log appended to another repeats block indices."""
    from monitor.sinks.summary import SummaryTable

    blocks = [synthetic_block(k, seed=3) for k in range(6)] + [synthetic_block(6, status="failed")]
    running = SummaryTable()
    for b in blocks:
        running.add(b)
    rows = [r for b in blocks for r in b.to_rows()]
    assert json.dumps(running.table()) == json.dumps(summarize_rows(rows))
    cyl1 = summarize_rows(rows)[0]
    ff = np.array([r["form_factor"] for r in rows if r["cylinder"] == 1 and r["status"] == "ok"])
    assert cyl1["n_form_factor"] == ff.size == 6 and cyl1["blocks_ok"] == 6
    assert cyl1["form_factor_mean"] == pytest.approx(ff.mean(), rel=1e-12)
    assert cyl1["form_factor_std"] == pytest.approx(ff.std(ddof=1), rel=1e-9)
    eng = summarize_rows(rows + rows)[-1]  # if_exists="append": the same indices again
    assert eng["blocks_ok"] == 12 and eng["blocks_failed"] == 2 and eng["blocks_total"] == 14


def test_summary_without_results():
    table = summarize_rows([{"block_index": 0, "status": "failed", "cylinder": 0},
                            {"block_index": 1, "status": "skipped", "cylinder": 0}])
    assert len(table) == 1 and table[0]["blocks_failed"] == 1 and table[0]["blocks_skipped"] == 1
    assert "all" in format_summary(table)


_CHILD = textwrap.dedent("""
    import os, signal, sys
    sys.path.insert(0, {repo!r})
    from monitor.sinks import HeadlessLog
    from monitor.sinks import headless as hl
    from monitor.sinks.demo import synthetic_block
    n_ok, mode = int(sys.argv[2]), sys.argv[3]
    log = HeadlessLog(sys.argv[1], print_summary=False).open()
    for k in range(n_ok):
        log.log_block(synthetic_block(k))
        print("logged", k, flush=True)
    if mode == "torn":
        real = hl._write_all
        def half_then_die(fd, data):
            # the kernel has 2 whole rows and part of the 3rd of block n_ok when the process dies
            cut = data.index(b"\\n", data.index(b"\\n") + 1) + 40
            real(fd, data[:cut])
            os.kill(os.getpid(), signal.SIGKILL)
        hl._write_all = half_then_die
        log.log_block(synthetic_block(n_ok))
    else:
        k = n_ok
        while True:  # keep logging until the parent kills us
            log.log_block(synthetic_block(k))
            print("logged", k, flush=True)
            k += 1
""")


def _spawn_child(tmp_path, n_ok, mode):
    script = tmp_path / "child.py"
    script.write_text(_CHILD.format(repo=str(REPO)))
    env = dict(os.environ)
    return subprocess.Popen([sys.executable, str(script), str(tmp_path / "log"), str(n_ok), mode],
                            stdout=subprocess.PIPE, text=True, env=env)


def test_crash_mid_block_loses_only_that_block(tmp_path):
    """SIGKILL while block 5 is half written (2 of its 4 rows and a torn 3rd): blocks 0-4
    whole, the torn line tolerated, the 2 orphan rows of block 5 dropped."""
    p = _spawn_child(tmp_path, 5, "torn")
    out, _ = p.communicate(timeout=60)
    assert p.returncode == -signal.SIGKILL
    assert out.split("\n")[-2] == "logged 4"
    d = tmp_path / "log"
    scan = scan_jsonl(d / hl.ROWS_FILE)
    assert scan.torn_tail and len(scan.records) == 5 * 4 + 2
    assert read_rows(d, complete_blocks_only=False)[-1]["block_index"] == 5
    rows = read_rows(d)
    assert sorted({r["block_index"] for r in rows}) == [0, 1, 2, 3, 4]
    assert len(rows) == 5 * 4
    full = read_blocks(d)
    assert [r["block_index"] for r in full] == [0, 1, 2, 3, 4]
    for r in full:
        np.testing.assert_array_equal(block_from_json(r).omega_meas_rad_s,
                                      synthetic_block(r["block_index"]).omega_meas_rad_s)
    # the crashed log can be continued and summarised
    with HeadlessLog(d, if_exists="append", print_summary=False) as log:
        log.log_block(synthetic_block(9))
    assert pq.read_table(d / hl.ROWS_PARQUET).num_rows == 6 * 4


def test_crash_at_random_moment(tmp_path):
    """SIGKILL at an arbitrary point of a logging loop: every block the child reported as
    logged (it prints after ``log_block`` returns) is on disk, whole and in order; at most
    the one in flight beyond that."""
    p = _spawn_child(tmp_path, 0, "loop")
    for line in p.stdout:
        if int(line.split()[1]) >= 7:
            break
    p.send_signal(signal.SIGKILL)
    rest = p.stdout.read()  # whatever it printed before the kill landed
    p.wait(timeout=30)
    p.stdout.close()
    reported = 8 + len([ln for ln in rest.splitlines() if ln.startswith("logged")])
    rows = read_rows(tmp_path / "log")
    idx = sorted({r["block_index"] for r in rows})
    assert idx == list(range(len(idx)))
    assert reported <= len(idx) <= reported + 1
    assert len(rows) == 4 * len(idx)
