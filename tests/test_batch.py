"""Batch re-analysis (monitor/batch.py, ``monitor batch``).

The recordings are short fired runs of a 1-cylinder variant of the reference engine whose
crank speed is the project's own model at the speed fit's start values (so each fit takes a
fraction of a second) plus one file of random bytes. The same batch runs sequentially (this
process), on a LocalCluster with two spawned workers and on a ``dask scheduler`` + ``dask
worker`` started here as subprocesses on 127.0.0.1; all three must give the same table
(timing and worker columns aside). Identification only in the default run: the real
diagnosis costs ~13 s per recording, it has its own slow test.
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from monitor import batch as B

OPS = [  # speed_rpm, ignition_deg_btdc (each recording reports its model's balancing load torque)
    (2500.0, 30.0),
    (3000.0, 35.0),
    (3500.0, 35.0),
]
NO_DIAG = B.BatchOptions(diagnose=False)


def _strip(rows):
    return [{k: v for k, v in r.items() if k not in B.TIMING_COLUMNS} for r in rows]


# --------------------------------------------------------------------------------------------
# listening sockets of a process tree (from /proc), to check "everything on 127.0.0.1"


def _tree(root: int) -> list[int]:
    kids: dict[int, list[int]] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])
                kids.setdefault(ppid, []).append(int(d))
            except (OSError, ValueError, IndexError):
                pass
    out, todo = [], [root]
    while todo:
        p = todo.pop()
        out.append(p)
        todo.extend(kids.get(p, []))
    return out


def _listening(pids: list[int]) -> list[tuple[str, int]]:
    inodes = set()
    for pid in pids:
        try:
            fds = os.listdir(f"/proc/{pid}/fd")
        except OSError:
            continue
        for fd in fds:
            try:
                link = os.readlink(f"/proc/{pid}/fd/{fd}")
            except OSError:
                continue
            if link.startswith("socket:["):
                inodes.add(int(link[8:-1]))
    found = []
    for fam, fn in ((socket.AF_INET, "/proc/net/tcp"), (socket.AF_INET6, "/proc/net/tcp6")):
        try:
            lines = Path(fn).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            parts = line.split()
            if parts[3] != "0A" or int(parts[9]) not in inodes:  # 0A = LISTEN
                continue
            addr, port = parts[1].split(":")
            raw = bytes.fromhex(addr)
            raw = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))
            found.append((socket.inet_ntop(fam, raw), int(port, 16)))
    return found


def _assert_loopback_only(pids):
    socks = _listening(pids)
    assert socks, "expected the cluster to listen somewhere"
    bad = [s for s in socks if s[0] not in ("127.0.0.1", "::1")]
    assert not bad, f"sockets listening beyond loopback: {bad}"


# --------------------------------------------------------------------------------------------
# fixtures


@pytest.fixture(scope="module")
def recs(tmp_path_factory):
    d = tmp_path_factory.mktemp("recs")
    truth = {}
    for i, (rpm, ign) in enumerate(OPS):
        p = d / f"op{i}.mcap"
        # the recording reports the torque its model trace balances (a dynamometer's reading)
        t = B.synthetic_recording(p, speed_rpm=rpm, load_torque_nm="model", ignition_deg_btdc=ign, cylinders=1)
        truth[str(p.resolve())] = t | {"load": t["load_torque_nm"], "ignition": ign}
    bad = d / "corrupt.mcap"
    bad.write_bytes(np.random.default_rng(7).bytes(4000))
    return d, truth


@pytest.fixture(scope="module")
def seq(recs, tmp_path_factory):
    """The sequential batch; runs first, so it also fills this session's numba cache for the workers."""
    d, _ = recs
    out = tmp_path_factory.mktemp("seq")
    rep = B.run_batch([d], out, scheduler="sequential", options=NO_DIAG, progress=False)
    return rep, B.read_table(rep.table)


@pytest.fixture(scope="module")
def cluster(seq):
    from distributed import Client

    lc = B._local_cluster(2, os.environ["NUMBA_CACHE_DIR"])
    client = Client(lc)
    yield lc, client
    client.close()
    lc.close()


@pytest.fixture(scope="module")
def local_run(recs, cluster, tmp_path_factory):
    d, _ = recs
    _, client = cluster
    out = tmp_path_factory.mktemp("local")
    rep = B.run_batch([str(d / "*.mcap")], out, client=client, options=NO_DIAG, progress=False)
    return rep, B.read_table(rep.table), out


# --------------------------------------------------------------------------------------------
# inputs


def test_expand_inputs(recs, tmp_path):
    d, truth = recs
    files = sorted(str(p.resolve()) for p in d.glob("*.mcap"))
    assert [str(p) for p in B.expand_inputs([d])] == files
    # a pattern, a duplicate through another spelling, a file: each recording once, order kept
    got = B.expand_inputs([str(d / "op1.mcap"), str(d / "*.mcap"), str(d / ".." / d.name / "op1.mcap")])
    assert [str(p) for p in got] == [str((d / "op1.mcap").resolve())] + [f for f in files if not f.endswith("op1.mcap")]
    with pytest.raises(B.BatchInputError, match="no such recording"):
        B.expand_inputs([d / "missing.mcap"])
    with pytest.raises(B.BatchInputError, match="matches no recording"):
        B.expand_inputs([str(d / "*.nothing")])
    (tmp_path / "empty").mkdir()
    with pytest.raises(B.BatchInputError, match="holds no"):
        B.expand_inputs([tmp_path / "empty"])
    with pytest.raises(B.BatchInputError, match="no recordings given"):
        B.expand_inputs([])


def test_parse_scheduler(monkeypatch):
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    assert B.parse_scheduler(None) == "local"
    assert B.parse_scheduler("sequential") == "sequential"
    assert B.parse_scheduler("tcp://127.0.0.1:8786") == "tcp://127.0.0.1:8786"
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", "tcp://127.0.0.1:9999")
    assert B.parse_scheduler(None) == "tcp://127.0.0.1:9999"
    for bad in ("tcp://127.0.0.1", "tcp://:80", "tcp://h:0", "tcp://h:70000", "127.0.0.1:8786", "threads"):
        with pytest.raises(B.BatchInputError):
            B.parse_scheduler(bad)
    with pytest.raises(B.BatchInputError, match="workers"):
        B.run_batch([__file__], "/nonexistent-never-created", scheduler="sequential", workers=0)
    with pytest.raises(B.BatchInputError, match="source"):
        B.BatchOptions(source="pressure")


# --------------------------------------------------------------------------------------------
# the sequential path: what the table holds


def test_sequential_table_and_records(recs, seq):
    from monitor.analysis import analyze_recording
    from monitor.results import summary_json

    d, truth = recs
    rep, rows = seq
    assert (rep.recordings, rep.run, rep.skipped, rep.failed) == (4, 4, 0, 1)
    by = {r["recording"]: r for r in rows}
    assert len(rows) == 4 and set(by) == set(truth) | {str((d / "corrupt.mcap").resolve())}
    # the corrupt file: one error row naming the reader's error, the rest succeeded
    err = by[str((d / "corrupt.mcap").resolve())]
    assert err["status"] == "error" and err["error_type"] == "RecordingFormatError" and "MCAP" in err["error"]
    assert err["cylinder"] is None and err["form_factor"] is None
    assert err["content_key"] == B.content_key(d / "corrupt.mcap")
    for path, t in truth.items():
        r = by[path]
        assert r["status"] == "ok" and r["cylinder"] == 1 and r["segment"] == 0
        assert (r["speed_rpm"], r["load_torque_nm"], r["ignition_deg_btdc"], r["lambda"]) == \
               (t["speed_rpm"], t["load"], t["ignition"], 1.0)
        assert abs(r["mean_speed_rpm"] / t["speed_rpm"] - 1) < 1e-4
        # the recording is the model at these parameters: the fit must find them again
        m, dur, cf = t["parameters"][0]
        assert abs(r["form_factor"] / m - 1) < 0.02, (r["form_factor"], m)
        assert abs(r["duration_deg"] / dur - 1) < 0.01, (r["duration_deg"], dur)
        assert abs(r["cf_heat"] / cf - 1) < 0.01, (r["cf_heat"], cf)
        for k in ("form_factor_stderr", "duration_deg_stderr", "cf_heat_stderr"):
            assert 0 < r[k] < 0.05 * r[k.replace("_stderr", "")]
        assert 3e5 < r["imep_pa"] < 2e6 and r["compression_ratio"] == 9.2 and r["residual_rms_rad_s"] > 0
        assert r["diagnosis_status"] == "skipped" and r["verdict"] is None
        assert r["identify_wall_s"] > 0 and r["worker"].endswith(f":{os.getpid()}")
    # the per-recording JSON holds exactly what the single-file command reports
    p0 = next(iter(truth))
    rec = json.loads(B.record_path(rep.out_dir, p0).read_text())
    assert rec["status"] == "ok" and rec["content_key"] == B.content_key(p0) and rec["source_hash"]
    bounds = rec["summary"]["segments_fired"][0]["speed"]["active_bounds"]
    want = ",".join(f"{q}:{bounds[q + '_1']}" for q in ("form_factor", "duration_deg", "cf_heat") if q + "_1" in bounds)
    assert by[p0]["at_bounds"] == (want or None)
    direct = B._jsonable(summary_json(analyze_recording(p0)))
    got = rec["summary"]
    direct.pop("wall_time_s"), got.pop("wall_time_s")
    for s in direct["segments_fired"] + got["segments_fired"]:
        s["speed"].pop("wall_time_s")
    assert got == direct
    # plots: real PNGs
    assert sorted(Path(p).name for p in rep.plots) == ["params_vs_load.png", "params_vs_speed.png", "verdicts.png"]
    for p in rep.plots:
        b = Path(p).read_bytes()
        assert b[:8] == b"\x89PNG\r\n\x1a\n" and len(b) > 5000
    report = json.loads((Path(rep.out_dir) / "batch.json").read_text())
    assert report["run"] == 4 and report["failed"] == 1


# --------------------------------------------------------------------------------------------
# LocalCluster


def test_local_cluster_same_table(seq, cluster, local_run):
    lc, client = cluster
    rep, rows, _ = local_run
    assert _strip(rows) == _strip(seq[1])
    assert (rep.run, rep.failed, rep.workers, rep.tasks_submitted) == (4, 1, 2, 4)
    # really run on the workers (other processes), 127.0.0.1 only
    worker_pids = {st["pid"] for st in client.run(B.worker_state).values()}
    assert {int(r["worker"].rsplit(":", 1)[1]) for r in rows} <= worker_pids
    assert os.getpid() not in worker_pids
    assert lc.scheduler_address.startswith("tcp://127.0.0.1:")
    _assert_loopback_only(_tree(os.getpid()))


def test_workers_warmed_once_tables_built_once(cluster, local_run):
    """Each worker: NUMBA_CACHE_DIR set, one warm-up, and no task built gas tables again
    (the warm-up's lookup was the only miss of the process-wide table cache)."""
    _, client = cluster
    states = client.run(B.worker_state)
    assert len(states) == 2
    for st in states.values():
        assert st["warmups"] == 1 and st["warmup_error"] is None and st["warmup_s"] > 0
        assert st["numba_cache_dir"] == os.environ["NUMBA_CACHE_DIR"] == st["numba_cache_dir_env"]
        assert st["monitor_imported_before_setup"] is False
        assert st["spawned"] is True and st["multiprocessing_method"] == "spawn"
        assert st["gas_tables"]["misses"] == 1, st["gas_tables"]
    assert sum(st["identify_tasks"] for st in states.values()) == 4
    assert sum(st["gas_tables"]["hits"] for st in states.values()) >= 2 + 3  # warm-ups + the 3 fits


def test_rerun_does_no_work(recs, cluster, local_run):
    d, _ = recs
    _, client = cluster
    rep0, rows0, out = local_run
    before = {p: Path(p).stat().st_mtime_ns for p in rep0.records}
    n_tasks = sum(st["tasks"] for st in client.run(B.worker_state).values())
    rep = B.run_batch([d], out, client=client, options=NO_DIAG, progress=False)
    assert (rep.run, rep.skipped, rep.tasks_submitted, rep.failed) == (0, 4, 0, 1)
    assert set(rep.skipped_reasons.values()) == {"up to date"}
    assert sum(st["tasks"] for st in client.run(B.worker_state).values()) == n_tasks
    assert {p: Path(p).stat().st_mtime_ns for p in rep.records} == before
    assert B.read_table(rep.table) == rows0
    # the command line on the same folder: nothing to do, so not even a cluster is started
    from monitor.cli import main

    t0 = time.perf_counter()
    rc = main(["batch", str(d), "--out", str(out), "--scheduler", "local", "--workers", "2", "--no-diagnose",
               "--no-progress", "--json"])
    assert rc == 1  # the corrupt recording is still a failure
    rep2 = json.loads((out / "batch.json").read_text())
    assert (rep2["run"], rep2["tasks_submitted"], rep2["setup_s"]) == (0, 0, 0.0)
    assert time.perf_counter() - t0 < 10.0


# --------------------------------------------------------------------------------------------
# a scheduler and a worker started here (dask CLI), on 127.0.0.1


def _dask_cli() -> str:
    exe = Path(sys.executable).with_name("dask")
    if not exe.exists():
        pytest.skip("the dask command line is not installed next to this Python")
    return str(exe)


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=5)


def test_tcp_scheduler_same_table(recs, seq, tmp_path):
    d, _ = recs
    dask = _dask_cli()
    sfile = tmp_path / "scheduler.json"
    env = dict(os.environ)
    logs = [open(tmp_path / "scheduler.log", "wb"), open(tmp_path / "worker.log", "wb")]
    sched = subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--dashboard-address",
                              "127.0.0.1:0", "--scheduler-file", str(sfile)], env=env, stdout=logs[0],
                             stderr=subprocess.STDOUT, start_new_session=True)
    procs = [sched]
    try:
        t0 = time.monotonic()
        while not sfile.exists() and time.monotonic() - t0 < 30 and sched.poll() is None:
            time.sleep(0.1)
        assert sfile.exists(), (tmp_path / "scheduler.log").read_text()
        time.sleep(0.2)
        addr = json.loads(sfile.read_text())["address"]
        assert addr.startswith("tcp://127.0.0.1:")
        worker = subprocess.Popen([dask, "worker", addr, "--host", "127.0.0.1", "--nworkers", "1", "--nthreads", "1",
                                   "--dashboard-address", "127.0.0.1:0"], env=env, stdout=logs[1],
                                  stderr=subprocess.STDOUT, start_new_session=True)
        procs.append(worker)
        out = tmp_path / "out"
        rep = B.run_batch([d], out, scheduler=addr, workers=1, options=NO_DIAG, progress=False)
        assert rep.scheduler == addr and rep.workers == 1 and rep.run == 4
        assert rep.warmup[0]["warmups"] == 1 and rep.warmup[0]["warmup_error"] is None
        assert rep.warmup[0]["spawned"] is True  # the dask worker's nanny spawned it
        rows = B.read_table(rep.table)
        assert _strip(rows) == _strip(seq[1])
        assert {r["worker"] for r in rows} == {f"{socket.gethostname()}:{rep.warmup[0]['pid']}"}
        _assert_loopback_only(_tree(sched.pid) + _tree(worker.pid))
    finally:
        for p in reversed(procs):
            _stop(p)
        for f in logs:
            f.close()


# --------------------------------------------------------------------------------------------
# resumability, diagnosis plumbing, command line (sequential: cheap)


def test_resume_by_mtime_and_content_key(recs, tmp_path):
    d, _ = recs
    src = tmp_path / "src"
    src.mkdir()
    for n in ("op0.mcap", "op1.mcap"):
        shutil.copy2(d / n, src / n)
    out = tmp_path / "out"
    r1 = B.run_batch([src], out, scheduler="sequential", options=NO_DIAG, progress=False, plots=False)
    assert (r1.run, r1.skipped) == (2, 0)
    assert B.run_batch([src], out, scheduler="sequential", options=NO_DIAG, progress=False, plots=False).run == 0
    # a recording rewritten (newer than its result): only that one again, with its new content
    time.sleep(0.01)
    B.synthetic_recording(src / "op0.mcap", speed_rpm=2800.0, load_torque_nm=40.0, cylinders=1)
    r3 = B.run_batch([src], out, scheduler="sequential", options=NO_DIAG, progress=False, plots=False)
    assert (r3.run, r3.skipped) == (1, 1)
    rows = {Path(r["recording"]).name: r for r in B.read_table(r3.table)}
    assert rows["op0.mcap"]["speed_rpm"] == 2800.0 and rows["op1.mcap"]["speed_rpm"] == 3000.0
    # a recording replaced by other content with an old mtime: caught by the content key
    rec1 = B.record_path(out, src / "op1.mcap")
    shutil.copyfile(d / "op2.mcap", src / "op1.mcap")
    old = rec1.stat().st_mtime_ns - 10**9
    os.utime(src / "op1.mcap", ns=(old, old))
    assert B._up_to_date(rec1, (src / "op1.mcap").resolve(), NO_DIAG, False)[1] == "content changed"
    r4 = B.run_batch([src], out, scheduler="sequential", options=NO_DIAG, progress=False, plots=False)
    assert r4.run == 1 and B.read_table(r4.table)[1]["speed_rpm"] == 3500.0
    # other options: analysed again; force: analysed although up to date
    one = [src / "op0.mcap"]
    opts = B.BatchOptions(diagnose=True, diagnose_target="monitor.diagnose.no_such_module:diagnose_recording")
    r5 = B.run_batch(one, out, scheduler="sequential", options=opts, progress=False, plots=False)
    assert r5.run == 1 and r5.skipped_reasons == {}
    assert B.run_batch(one, out, scheduler="sequential", options=opts, progress=False, plots=False).run == 0
    assert B.run_batch(one, out, scheduler="sequential", options=opts, progress=False, plots=False,
                       force=True).run == 1
    # a damaged record file is not trusted
    rec1.write_text("{not json")
    assert B._up_to_date(rec1, (src / "op1.mcap").resolve(), NO_DIAG, False) == (None, "record unreadable")


def test_diagnosis_unavailable_or_broken_is_noted(recs, tmp_path):
    d, _ = recs
    p = d / "op1.mcap"
    un = B.run_batch([p], tmp_path / "a", scheduler="sequential", progress=False,
                     options=B.BatchOptions(diagnose_target="monitor.diagnose.no_such_module:diagnose_recording"))
    row = B.read_table(un.table)[0]
    assert row["status"] == "ok" and row["form_factor"] is not None
    assert row["diagnosis_status"] == "unavailable" and "no_such_module" in row["diagnosis_note"]
    assert row["verdict"] is None
    # a diagnosis that breaks its contract (returns a number): an error note, identification kept
    br = B.run_batch([p], tmp_path / "b", scheduler="sequential", progress=False,
                     options=B.BatchOptions(diagnose_target="os.path:getsize"))
    row = B.read_table(br.table)[0]
    assert row["status"] == "ok" and row["diagnosis_status"] == "error" and "returned int" in row["diagnosis_note"]
    assert br.failed == 0
    with pytest.raises(B.BatchInputError, match="module:function"):
        B.BatchOptions(diagnose_target="no_colon")


def test_cli_bad_input(tmp_path, capsys):
    from monitor.cli import main

    assert main(["batch", str(tmp_path / "nope.mcap"), "--out", str(tmp_path / "o"), "--scheduler", "sequential"]) == 2
    assert "no such recording" in capsys.readouterr().err
    assert main(["batch", __file__, "--out", str(tmp_path / "o"), "--scheduler", "udp://x:1"]) == 2
    assert "scheduler must be" in capsys.readouterr().err
    # nothing listens there: a clear error, not a traceback
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    assert main(["batch", __file__, "--out", str(tmp_path / "o"), "--scheduler", f"tcp://127.0.0.1:{port}", "--timeout", "2",
                 "--no-progress"]) == 2
    assert "cannot connect" in capsys.readouterr().err


# --------------------------------------------------------------------------------------------
# slow: the real diagnosis; a task that kills its worker


@pytest.mark.slow
def test_real_diagnosis_in_the_batch(recs, tmp_path):
    from monitor.diagnose.run import diagnose_recording, public_json

    d, _ = recs
    p = d / "op1.mcap"
    rep = B.run_batch([p], tmp_path / "o", scheduler="sequential", progress=False)
    row = B.read_table(rep.table)[0]
    direct = public_json(diagnose_recording(p))
    assert row["diagnosis_status"] == "ok"
    assert row["verdict"] == direct["verdict"] and row["findings"] == len(direct["findings"])
    rec = json.loads(B.record_path(rep.out_dir, p).read_text())
    assert [f["cause"] for f in rec["diagnosis"]["findings"]] == [f["cause"] for f in direct["findings"]]


@pytest.mark.slow
def test_worker_crash_is_an_error_row_and_retried(recs, cluster, tmp_path):
    """A diagnosis that kills its worker process (``os._exit``, as a crash in native code
    would): the task is lost twice (allowed-failures 1), the batch finishes, the record notes
    it and asks to be retried."""
    d, _ = recs
    _, client = cluster
    helper = tmp_path / "batch_crash_helper.py"
    helper.write_text("import os\n\ndef diagnose(path):\n    os._exit(70)\n")
    client.upload_file(str(helper))
    opts = B.BatchOptions(diagnose_target="batch_crash_helper:diagnose")
    rep = B.run_batch([d / "op0.mcap", d / "op1.mcap"], tmp_path / "o", client=client, options=opts, progress=False)
    rows = B.read_table(rep.table)
    assert [r["status"] for r in rows] == ["ok", "ok"] and all(r["form_factor"] is not None for r in rows)
    assert all(r["diagnosis_status"] == "error" and "lost" in r["diagnosis_note"] for r in rows)
    rec = json.loads(B.record_path(rep.out_dir, d / "op0.mcap").read_text())
    assert rec["retry"] is True
    assert B._up_to_date(B.record_path(rep.out_dir, d / "op0.mcap"), (d / "op0.mcap").resolve(), opts,
                         False)[1] == "worker lost last time"


def test_scheduler_without_workers_is_a_clear_error(recs, tmp_path):
    """A scheduler (in this process, 127.0.0.1) that no worker ever joins: BatchError after the timeout."""
    from distributed import LocalCluster

    d, _ = recs
    with LocalCluster(n_workers=0, host="127.0.0.1", dashboard_address="127.0.0.1:0") as lc:
        with pytest.raises(B.BatchError, match="no worker connected"):
            B.run_batch([d / "op0.mcap"], tmp_path / "o", scheduler=lc.scheduler_address, options=NO_DIAG,
                        progress=False, timeout_s=1.0)
    assert not B.record_path(tmp_path / "o", d / "op0.mcap").exists()
