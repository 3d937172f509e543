"""Batch re-analysis throughput: sequential (baseline) vs a LocalCluster of 2 spawned workers,
and a scaling model for N machines built from the measured pieces.

Recordings: the shipped ``recordings/*.mcap`` (each twice) when present, else (and in quick
mode) fired runs made by the project's model at a few operating points (quick: a 1-cylinder
variant), per-cylinder parameters a few per cent off the fit's start values so the fits
iterate as on real data, 22 cycles each. Identification only; the diagnosis of one recording
is timed separately outside quick mode, for the model.

Measured:
* ``sequential``: one ``run_batch(scheduler="sequential")`` after an in-process warm-up;
* ``local_2``: cluster start and per-worker warm-up (:class:`monitor.batch.BatchWorkerPlugin`)
  timed apart, then ``run_batch`` on it (median of ``repeats`` batches);
* ``dask_overhead_per_task_s``: a no-op mapped over 200 tasks on the same cluster, wall x
  workers / tasks;
* ``client_serial_per_recording_s``: a re-run with every result up to date (content key
  hashing, record reading, table writing: the part the client does alone) per recording.

Model (stated in the output): a batch of R recordings on W = N x c single-threaded workers takes
T = t_setup + t_fixed + R t_client + ceil(R / W) (t_task + t_overhead), so the throughput is
min(W / (t_task + t_overhead), 1 / t_client) recordings per second once set up (t_task: mean
in-process task time, i.e. a core per worker; t_fixed: the client's per-batch work).
"""
from __future__ import annotations

import math
import os
import statistics
import tempfile
import time
from pathlib import Path

FACTORS = [(1.00, 1.00, 1.00), (1.05, 0.97, 1.10), (0.95, 1.02, 0.90), (1.02, 1.00, 1.05)]
POINTS = [(2000.0, 30.0, 28.0), (2500.0, 45.0, 32.0), (3000.0, 60.0, 35.0), (3500.0, 75.0, 38.0),
          (4000.0, 60.0, 40.0), (2800.0, 20.0, 30.0), (3200.0, 80.0, 36.0), (4500.0, 50.0, 42.0)]


def _make(folder: Path, n: int, cylinders: int | None) -> list[Path]:
    from monitor.engine.config import load_engine
    from monitor.engine.cylinder import CycleInputs
    from monitor.identify.pressure import fired_start_values
    from monitor.batch import synthetic_recording

    cfg = load_engine()
    ncyl = cylinders or cfg.engine.cylinders
    paths = []
    for i in range(n):
        rpm, load, ign = POINTS[i % len(POINTS)]
        m0, d0 = fired_start_values(cfg, CycleInputs(speed_rpm=rpm, ignition_deg_btdc=ign))
        params = [(m0 * a, d0 * b, c) for a, b, c in (FACTORS * 2)[:ncyl]]
        p = folder / f"rec{i:02d}.mcap"
        synthetic_recording(p, speed_rpm=rpm, load_torque_nm="model", ignition_deg_btdc=ign, cylinders=cylinders,
                            parameters=params, seed=i + 1, cfg=cfg)
        paths.append(p)
    return paths


def _recordings(folder: Path, quick: bool) -> tuple[list[Path], str]:
    """Full: the shipped recordings (``recordings/*.mcap``, each twice) when present; quick (or
    none shipped): synthetic ones."""
    import shutil

    shipped = sorted((Path(__file__).resolve().parents[1] / "recordings").glob("*.mcap"))
    if quick or not shipped:
        n, cyl = (6, 1) if quick else (8, None)
        return _make(folder, n, cyl), f"synthetic, {cyl or 4} cylinder(s), 22 cycles"
    paths = []
    for k in range(2):
        for p in shipped:
            q = folder / f"{p.stem}-{k}.mcap"
            shutil.copyfile(p, q)
            paths.append(q)
    return paths, "shipped recordings/*.mcap, each twice: " + ", ".join(p.name for p in shipped)


def _noop(x):
    return x


def _timed_analysis(path: str) -> float:
    from monitor.analysis import analyze_recording

    t0 = time.perf_counter()
    analyze_recording(path)
    return time.perf_counter() - t0


def run(quick: bool = False) -> dict:
    from distributed import Client

    from monitor.analysis import analyze_recording
    from monitor import batch as B

    repeats = 1
    opts = B.BatchOptions(diagnose=False)
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="bench-batch-") as tmp:
        tmp = Path(tmp)
        (tmp / "recs").mkdir()
        t0 = time.perf_counter()
        paths, source = _recordings(tmp / "recs", quick)
        n_rec = len(paths)
        make_s = time.perf_counter() - t0
        analyze_recording(paths[0])  # warm this process (numba cache loaded, tables built)
        probe = tmp / "probe.mcap"  # a cheap recording for the worker-vs-process comparison
        B.synthetic_recording(probe, cylinders=1)

        def batch(out, **kw):
            return B.run_batch(paths, tmp / out, options=opts, force=True, progress=False, plots=False, **kw)

        seq_runs = [batch(f"seq{i}", scheduler="sequential") for i in range(repeats)]
        seq_wall = statistics.median(r.wall_s for r in seq_runs)
        seq_tasks = [t for r in seq_runs for t in r.task_wall_s]
        # client-side serial part: a re-run where everything is up to date
        rerun = B.run_batch(paths, tmp / "seq0", options=opts, progress=False, plots=False, scheduler="sequential")
        assert rerun.run == 0
        t_client = rerun.wall_s / n_rec

        diag_s = None
        if not quick:
            t1 = time.perf_counter()
            d = B.diagnose_task(str(paths[0]))
            diag_s = time.perf_counter() - t1 if d.get("status") == "ok" else None

        t1 = time.perf_counter()
        lc = B._local_cluster(2, os.environ.get("NUMBA_CACHE_DIR"))
        client = Client(lc)
        start_s = time.perf_counter() - t1
        try:
            t1 = time.perf_counter()
            client.register_plugin(B.BatchWorkerPlugin(numba_cache_dir=os.environ.get("NUMBA_CACHE_DIR")))
            warm_s = time.perf_counter() - t1
            warm = [st["warmup_s"] for st in client.run(B.worker_state).values()]
            loc_runs = [batch(f"loc{i}", client=client) for i in range(repeats)]
            loc_wall = statistics.median(r.wall_s for r in loc_runs)
            loc_tasks = [t for r in loc_runs for t in r.task_wall_s]
            # the same analysis in this process and on a worker, one at a time and interleaved,
            # so that whatever else loads the machine affects both alike
            inproc, onworker = [], []
            for _ in range(3 if quick else 5):
                inproc.append(_timed_analysis(str(probe)))
                onworker.append(client.submit(_timed_analysis, str(probe), pure=False).result())
            n_noop = 200
            client.gather(client.map(_noop, range(20), pure=False))
            t1 = time.perf_counter()
            client.gather(client.map(_noop, range(n_noop), pure=False))
            overhead = (time.perf_counter() - t1) * 2 / n_noop
        finally:
            client.close()
            lc.close()
    load_after = os.getloadavg()

    t_task_seq = statistics.median(seq_tasks)
    t_task_loc = statistics.median(loc_tasks)
    mean_seq = statistics.fmean(seq_tasks)
    mean_loc = statistics.fmean(loc_tasks)
    # per-batch fixed cost of the client (expanding inputs, table): the sequential wall minus its parts
    t_fixed = max(0.0, seq_wall - sum(seq_tasks) / repeats - n_rec * t_client)
    per_min = lambda wall: 60.0 * n_rec / wall  # noqa: E731
    speedup = seq_wall / loc_wall

    def model_per_min(workers: int, t_task: float) -> float:
        return 60.0 * min(workers / (t_task + overhead), 1.0 / t_client)

    def model_wall(r: int, workers: int, t_task: float) -> float:
        return t_fixed + r * t_client + math.ceil(r / workers) * (t_task + (overhead if workers > 1 else 0.0))

    out = {
        "recordings": n_rec, "source": source, "repeats": repeats,
        "make_recordings_s": make_s,
        "sequential": {"wall_s": seq_wall, "recordings_per_min": per_min(seq_wall), "task_s_median": t_task_seq,
                       "task_s_mean": mean_seq,
                       "task_s": seq_tasks},
        "local_2_workers": {"cluster_start_s": start_s, "plugin_register_s": warm_s, "warmup_s_per_worker": warm,
                            "wall_s": loc_wall, "recordings_per_min": per_min(loc_wall),
                            "task_s_median": t_task_loc, "task_s_mean": mean_loc, "task_s": loc_tasks,
                            "predicted_wall_s": model_wall(n_rec, 2, mean_loc)},
        "baseline": "sequential", "ratio": speedup, "parallel_efficiency_2": speedup / 2.0,
        "worker_task_slowdown": t_task_loc / t_task_seq,
        "worker_vs_process_one_at_a_time": {"in_process_s": statistics.median(inproc),
                                            "on_worker_s": statistics.median(onworker),
                                            "ratio": statistics.median(onworker) / statistics.median(inproc)},
        "predicted_ratio_idle_machine": seq_wall / model_wall(n_rec, 2, mean_seq),
        "dask_overhead_per_task_s": overhead, "client_serial_per_recording_s": t_client,
        "diagnose_task_s": diag_s,
        "model": {
            "formula": "T(R) = t_setup + t_fixed + R*t_client + ceil(R/W)*(t_task + t_overhead), "
                       "W = machines x cores (one single-threaded worker per core), t_task the mean task time "
                       "with a core per worker; throughput = min(W/(t_task + t_overhead), 1/t_client)",
            "t_task_s": mean_seq, "t_overhead_s": overhead, "t_client_s": t_client, "t_fixed_s": t_fixed,
            "t_setup_s": start_s + warm_s,
            "identify_only_recordings_per_min": {f"{n}x2": model_per_min(2 * n, mean_seq) for n in (1, 2, 4, 8, 16, 64)},
            "client_bound_at_workers": (mean_seq + overhead) / t_client,
        },
        "load_average_1min": [load_before[0], load_after[0]],
        "note": "2 vCPU shared with other work (see load_average_1min): the measured ratio, efficiency and "
                "worker_task_slowdown include that contention; worker_vs_process_one_at_a_time isolates the "
                "cost of running on a worker; predicted_ratio_idle_machine is the model with the in-process "
                "task time, i.e. each worker on a core of its own",
    }
    if diag_s:
        out["model"]["with_diagnosis_recordings_per_min"] = {
            f"{n}x2": model_per_min(2 * n, mean_seq + diag_s) for n in (1, 2, 4, 8, 16, 64)}
    return out


if __name__ == "__main__":  # pragma: no cover
    import json

    print(json.dumps(run(quick=True), indent=2, default=float))
